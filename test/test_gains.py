"""SPR check of (48): exact conditions vs a numerical Re H(jω) sweep; the paper's gains pass, bad ones fail."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wmm_control.control.gains import PIDGains, re_H, spr_reason
from wmm_control.errors import ConfigError

OMEGA = np.concatenate(([0.0], np.logspace(-4, 5, 4000)))


def sweep_is_spr(kp, ki, kd, b1, b2):
    """Numerical Lemma 1: Hurwitz denominator, Re H(jω) > 0 on a dense grid, ω² Re H(jω) > 0 at large ω."""
    if not np.all(np.real(np.roots([1, kd, kp, ki])) < 0):
        return False
    re = re_H(kp, ki, kd, b1, b2, OMEGA)
    big = 1e6
    return bool(np.all(re > 0) and big**2 * re_H(kp, ki, kd, b1, b2, np.array([big]))[0] > 0)


def test_paper_gains_pass():
    """Section 4: K_P = K_D = 50, K_I = 4, β1 = 1, β2 = 0.08 satisfy (48)."""
    g = PIDGains.build([50.0] * 4, [4.0] * 4, [50.0] * 4, [1.0] * 4, [0.08] * 4)
    assert np.allclose(g.beta1, 1.0) and np.allclose(g.beta2, 0.08)
    assert spr_reason(50, 4, 50, 1, 0.08) is None
    assert sweep_is_spr(50, 4, 50, 1, 0.08)


def test_paper_conditions_are_sufficient_not_necessary():
    """With the paper's β, k_p² ≤ 2 k_i k_d can still be SPR: the exact test accepts it, and so does the sweep."""
    assert spr_reason(10, 40, 10, 1, 4) is None and sweep_is_spr(10, 40, 10, 1, 4)


def test_default_betas_are_derived_from_48():
    """Empty β lists give β1 = k_p/k_d and β2 = k_i/k_d."""
    g = PIDGains.build([30.0], [2.0], [10.0])
    assert g.beta1[0] == pytest.approx(3.0) and g.beta2[0] == pytest.approx(0.2)


@pytest.mark.parametrize("kp,ki,kd,b1,b2,why", [
    (50, 4, 5, 10, 0.8, "k_p < k_d"),          # k_p ≥ k_d²
    (1, 4, 1, 1, 4, "Hurwitz"),                # k_p k_d ≤ k_i
    (10, 5, 10, 1, 10, "Re H(jω) < 0"),        # β2 too large: Re H < 0 in a band of ω
    (0, 4, 50, 1, 0.08, "> 0"),
])
def test_bad_gains_fail_with_the_reason(kp, ki, kd, b1, b2, why):
    """Gains breaking (48) are refused, and the message names the failing condition."""
    with pytest.raises(ConfigError, match="not SPR") as err:
        PIDGains.build([kp], [ki], [kd], [b1], [b2], names=["x_R"])
    assert why in str(err.value) and "x_R" in str(err.value)
    assert not sweep_is_spr(kp, ki, kd, b1, b2) or kp <= 0


@given(kp=st.floats(0.1, 200), ki=st.floats(0.01, 50), kd=st.floats(0.1, 100),
       b1=st.floats(0.01, 50), b2=st.floats(0.001, 20))
@settings(max_examples=300, deadline=None)
def test_exact_check_agrees_with_numerical_sweep(kp, ki, kd, b1, b2):
    """spr_reason(...) is None exactly when the frequency sweep finds H SPR (away from the boundary)."""
    exact = spr_reason(kp, ki, kd, b1, b2) is None
    # skip near-boundary cases, where a finite grid cannot decide
    c2, c1, c0 = kd - b1, b1 * kp - b2 * kd - ki, b2 * ki
    disc = c1 * c1 - 4 * c2 * c0
    if abs(c2) < 1e-3 or abs(kp * kd - ki) < 1e-3 or (c1 < 0 and abs(disc) < 1e-3 * max(1.0, c1 * c1)):
        return
    assert exact == sweep_is_spr(kp, ki, kd, b1, b2)
