"""Closed loops on the exact-model plant: the error dynamics (44), determinism, the paper's scenarios."""

import numpy as np
import pytest
from scipy.linalg import expm

from wmm_control.runner import build_experiment, run
from wmm_control.scenario import load_scenario

EXACT_LINEAR = ["sim.disturbance.enabled=false", "sim.q0=[1.5, -0.8, 0.0, 0.7, 0.9]", "reference.omega=0.05",
                "controller.model.nominal_scale=1.0", "controller.nominal_compensation=true",
                "controller.nn.enabled=false", "controller.arc.enabled=false"]


def run_scenario(path, duration, extra=()):
    exp = build_experiment(load_scenario(path, list(extra)), duration=duration)
    return run(exp, progress=False)


def test_exact_model_eps_obeys_44_with_u_R_zero():
    """Exact D̂ = D, nominal compensation on, NN/ARC off, no τ_d, unsaturated: ε̈ = −K_P ε − K_D ε̇ − K_I ∫ε.

    ε(t) must follow the linear ODE's solution from the same initial state, per output, up to the
    zero-order-hold error of a 1 kHz loop. A sign or a term wrong in (26), (31) or (52) breaks this by O(1).
    """
    ts, m = run_scenario("config/paper_fig5_9.yaml", 1.0, EXACT_LINEAR)
    assert m["saturation_fraction"] == 0.0  # the robot file caps |τ| at 20 N m: start close enough
    t, eps, z = ts["t"], ts["eps"], ts["z"]
    kp, ki, kd, b1 = 50.0, 4.0, 50.0, 1.0
    A = np.array([[0, 1, 0], [0, 0, 1], [-ki, -kp, -kd]])
    for j in range(4):
        X0 = np.array([0.0, eps[0, j], z[0, j] - b1 * eps[0, j]])
        lin = np.array([(expm(A * tk) @ X0)[1] for tk in t[::50]])
        err = np.abs(eps[::50, j] - lin).max()
        assert err < 3e-3 * np.abs(eps[:, j]).max(), (j, err)  # O(dt) ZOH error: ~1e-3 at 1 kHz
    assert m["ppf_violations"] == 0


def test_same_seed_same_numbers_other_seed_other_numbers():
    """Determinism: the same config gives bitwise identical time series; nn.seed changes V̂(0) and the run."""
    a, _ = run_scenario("config/paper_fig5_9.yaml", 0.3)
    b, _ = run_scenario("config/paper_fig5_9.yaml", 0.3)
    c, _ = run_scenario("config/paper_fig5_9.yaml", 0.3, ["controller.nn.seed=1"])
    for key in ("q", "v", "tau", "eps", "W_norm"):
        assert np.array_equal(a[key], b[key]), key
    assert not np.array_equal(a["V_norm"], c["V_norm"])


def test_paper_scenario_short_run_keeps_the_envelope():
    """Section 4 (Figs 5-9), first 3 s: inside (17) throughout, finite, |τ| ≤ 20 N m."""
    ts, m = run_scenario("config/paper_fig5_9.yaml", 3.0)
    assert m["ppf_violations"] == 0 and m["finite"]
    assert max(m["max_abs_torque"]) <= 20.0 + 1e-12
    assert m["ppf_min_margin"] > 0.05
    assert m["steps"] == 3000 and m["dt_s"] == pytest.approx(1e-3)


def test_comparison_controller_71_runs_and_reduces_the_error():
    """(71) on the same scenario: finite, saturated torques, and the P_R error shrinks within 3 s."""
    ts, m = run_scenario("config/paper_fig10_baseline.yaml", 3.0)
    assert m["finite"] and m["controller"] == "passivity_arc"
    e = np.linalg.norm(ts["e"][:, :2], axis=1)
    assert e[-1] < 0.5 * e[0]
