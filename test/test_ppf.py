"""PPF (17)-(25): the transformation, its inverse and the exact time derivatives used in (29)-(31)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import fd_time
from wmm_control.control.ppf import PPF
from wmm_control.errors import ConfigError


def paper_ppf():
    return PPF([4, 4, 2.5, 2.5], [4, 4, 2.5, 2.5], [2, 2, 2, 2], [1, 1, 1, 1], [0.05] * 4, [0.2] * 4)


def test_envelope_matches_18_and_its_derivatives():
    """μ(0) = μ0, μ(∞) = μ∞, and μ̇, μ̈ are the derivatives of (18)."""
    f = paper_ppf()
    mu, mu_d, mu_dd = f.envelope(0.0)
    assert np.allclose(mu, 1.0)
    assert np.allclose(f.envelope(1e3)[0], 0.05)
    t = 3.7
    assert np.allclose(f.envelope(t)[1], fd_time(lambda s: f.envelope(s)[0], t), rtol=1e-7)
    assert np.allclose(f.envelope(t)[2], fd_time(lambda s: f.envelope(s)[1], t), rtol=1e-7)


@given(st.floats(-0.999, 0.999))
@settings(max_examples=50, deadline=None)
def test_T_inverts_S_and_is_zero_at_zero(x):
    """S(T(ê)) = ê on (−a, b), T(0) = 0 (20), T strictly increasing."""
    f = paper_ppf()
    e_hat = np.array([4 * x, -4 * x, 2.5 * x, 2.5 * x * 0.5])
    assert np.allclose(f.S(f.T(e_hat)), e_hat, atol=1e-9)
    assert np.allclose(f.T(np.zeros(4)), 0.0)
    assert np.all(f.dT(e_hat) > 0)


def test_dT_d2T_against_finite_differences():
    """∂T/∂ê and ∂²T/∂ê² agree with finite differences, also for a ≠ b."""
    f = PPF([1.5, 4], [3.0, 2.0], [2, 0.7], [1, 1], [0.1, 0.1], [0.2, 0.2])
    for e_hat in (np.array([0.3, -1.0]), np.array([-1.2, 1.5])):
        h = 1e-6
        assert np.allclose(f.dT(e_hat), (f.T(e_hat + h) - f.T(e_hat - h)) / (2 * h), rtol=1e-6)
        assert np.allclose(f.d2T(e_hat), (f.dT(e_hat + h) - f.dT(e_hat - h)) / (2 * h), rtol=1e-5)


def test_eps_dot_R_T_dot_and_Phi_dot_along_a_trajectory():
    """Along e(t): ε̇ = R_T ė + Φ e (22) is dε/dt, and Ṙ_T, Φ̇ are dR_T/dt, dΦ/dt (29)."""
    f = PPF([4, 2.5], [3, 2.5], [2, 1.5], [1, 0.8], [0.05, 0.1], [0.2, 0.5])
    e = lambda t: np.array([0.6 * np.cos(1.3 * t) * np.exp(-0.1 * t), -0.3 + 0.2 * np.sin(2 * t)])
    e_dot = lambda t: fd_time(e, t, 1e-7)
    ev = lambda t: f.evaluate(t, e(t), e_dot(t))
    for t in (0.1, 1.0, 2.5):
        s = ev(t)
        assert not s.violated.any()
        assert np.allclose(s.eps_dot, fd_time(lambda u: ev(u).eps, t, 1e-5), rtol=1e-5, atol=1e-8)
        assert np.allclose(s.R_T_dot, fd_time(lambda u: ev(u).R_T, t, 1e-5), rtol=1e-4, atol=1e-7)
        assert np.allclose(s.Phi_dot, fd_time(lambda u: ev(u).Phi, t, 1e-5), rtol=1e-4, atol=1e-7)
        assert np.allclose(s.Phi, s.R_T * s.Lam)


def test_violation_is_clamped_and_flagged_never_nan():
    """An error on or beyond the envelope gives finite ε and a violation flag (17)."""
    f = paper_ppf()
    e = np.array([4.0, -4.0, 1e9, np.nextafter(-2.5, 0)])
    s = f.evaluate(0.0, e, np.zeros(4))
    assert np.all(np.isfinite(s.eps)) and np.all(np.isfinite(s.R_T))
    assert s.violated.tolist() == [True, True, True, False]
    assert f.inside(0.0, np.array([3.9, -3.9, 2.4, -2.4])).all()
    assert not f.inside(0.0, np.array([4.0, 0, 0, 0])).all()


def test_bad_ppf_parameters_are_refused():
    """Non-positive a, b, μ, and μ∞ > μ0 are refused with the parameter's name."""
    with pytest.raises(ConfigError, match="ppf.a"):
        PPF([0.0], [1.0], [1.0], [1.0], [0.1], [0.1])
    with pytest.raises(ConfigError, match="μ∞ ≤ μ0"):
        PPF([1.0], [1.0], [1.0], [0.1], [0.2], [0.1])
    with pytest.raises(ConfigError, match="one length"):
        PPF([1.0, 1.0], [1.0], [1.0], [1.0], [0.1], [0.1])
