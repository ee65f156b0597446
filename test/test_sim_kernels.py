"""The in-place fast paths give the numbers of the plain formulas: τ_d (Disturbance.fill vs __call__, sgn
as np.sign at ±0, NaN and ±inf) and the circle (sample vs sample_many, against the analytic expressions)."""

import math

import numpy as np
import pytest

from wmm_control.reference.trajectory import CircleTrajectory
from wmm_sim.disturbance import Disturbance


@pytest.mark.parametrize("enabled", [True, False])
def test_disturbance_fill_equals_call(enabled):
    rng = np.random.default_rng(7)
    dist = Disturbance(enabled, 0.7, 3.1, 0.8)
    special = np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 1e-300, -1e-300])
    for t in [0.0, 0.0123, 1.7, 123.456]:
        for v in (rng.normal(size=4), special):
            out = np.full(v.size, 99.0)
            dist.fill(t, v, out)
            np.testing.assert_array_equal(out, dist(t, v))  # bit for bit, NaN where the formula gives NaN


def test_circle_sample_is_exact_and_fresh():
    traj = CircleTrajectory(center=[0.3, -0.2], radius=2.0, omega=0.4, phase0=0.1, targets=[0.5, -0.25])
    times = np.linspace(0.0, 30.0, 101)
    Y, Yd, Ydd = traj.sample_many(times)
    for i, t in enumerate(times):
        y, yd, ydd = traj.sample(float(t))
        th = 0.4 * t + 0.1
        np.testing.assert_allclose(y, [0.3 + 2 * math.cos(th), -0.2 + 2 * math.sin(th), 0.5, -0.25], rtol=0,
                                   atol=1e-15)
        np.testing.assert_allclose(yd[:2], [-0.8 * math.sin(th), 0.8 * math.cos(th)], rtol=0, atol=1e-15)
        np.testing.assert_allclose(ydd[:2], [-0.32 * math.cos(th), -0.32 * math.sin(th)], rtol=0, atol=1e-15)
        assert np.all(yd[2:] == 0) and np.all(ydd[2:] == 0)
        np.testing.assert_allclose(np.stack([y, yd, ydd]), np.stack([Y[i], Yd[i], Ydd[i]]), rtol=0, atol=1e-15)
    a, b = traj.sample(1.0), traj.sample(1.0)
    a[0][0] = 1e9  # callers may keep and modify what they get
    assert b[0][0] != 1e9 and traj.sample(1.0)[0][0] != 1e9
