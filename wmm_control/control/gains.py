r"""PID gains on ε and the SPR condition of (48).

The filtered error (47) z = ε̇ + β1 ε + β2 ∫ε and the error dynamics (46) give, per output,

.. math::  H(s) = \frac{s^2 + \beta_1 s + \beta_2}{s^3 + k_d s^2 + k_p s + k_i}.

Lemma 1 (n* = 1): H is SPR iff (i) the denominator is Hurwitz (k_d, k_i > 0, k_p k_d > k_i), (ii)
Re H(jω) > 0 for all ω, (iii) lim ω² Re H(jω) > 0. With N(jω) conj D(jω),

.. math::  \mathrm{Re}\,H(j\omega)\,|D|^2 = (k_d-\beta_1)\,\omega^4 + (\beta_1 k_p - \beta_2 k_d - k_i)\,\omega^2 + \beta_2 k_i,

a quadratic c2 w² + c1 w + c0 in w = ω² ≥ 0, so (ii)-(iii) hold iff c2 > 0, c0 > 0 and (c1 ≥ 0 or c1² < 4 c2 c0).
With the paper's choice β1 = k_p/k_d, β2 = k_i/k_d, its conditions k_p < k_d², k_p k_d > k_i,
k_p² > 2 k_i k_d imply c2 > 0, Hurwitz and c1 > 0: they are sufficient, not necessary (c1 < 0 with
c1² < 4 c2 c0 is SPR too). We check the exact conditions, so every SPR gain set is accepted.

Every gain and β (given, or derived as k_p/k_d, k_i/k_d) is first checked to be finite and ≤ GAIN_MAX
(wmm_control.params: 1e6): then every product below is at most ~1e25, with no overflow (and no RuntimeWarning).
A derived β beyond it is never SPR anyway: c2 > 0 needs β1 < k_d, and Hurwitz gives β2 = k_i/k_d < k_p.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmm_control.errors import ConfigError
from wmm_control.params import GAIN_MAX

__all__ = ["PIDGains", "spr_reason", "re_H"]


def re_H(kp: float, ki: float, kd: float, beta1: float, beta2: float, omega: np.ndarray) -> np.ndarray:
    """Re H(jω) of (48), evaluated directly from the complex transfer function."""
    s = 1j * np.asarray(omega, dtype=float)
    return np.real((s**2 + beta1 * s + beta2) / (s**3 + kd * s**2 + kp * s + ki))


def spr_reason(kp: float, ki: float, kd: float, beta1: float, beta2: float) -> str | None:
    """None if H(s) of (48) is SPR, else the reason (naming the paper's condition where it applies)."""
    if not (kd > 0 and ki > 0 and kp > 0):
        return f"k_p, k_i, k_d must be > 0 (got k_p={kp}, k_i={ki}, k_d={kd})"
    big = [f"{n} = {x:g}" for n, x in (("k_p", kp), ("k_i", ki), ("k_d", kd), ("β1", beta1), ("β2", beta2))
           if not x <= GAIN_MAX]  # (also NaN)
    if big:
        return f"{', '.join(big)} above GAIN_MAX = {GAIN_MAX:g} (the bound that keeps this check finite)"
    if not kp * kd > ki:
        return f"k_p k_d > k_i fails ({kp * kd:g} ≤ {ki:g}): the closed loop (46) is not Hurwitz"
    if not (beta1 > 0 and beta2 > 0):
        return f"β1, β2 must be > 0 (got {beta1}, {beta2})"
    c2 = kd - beta1
    c1 = beta1 * kp - beta2 * kd - ki
    c0 = beta2 * ki
    if not c2 > 0:
        return (f"lim ω² Re H(jω) = k_d − β1 = {c2:g} ≤ 0 (Lemma 1 iii; with β1 = k_p/k_d this is k_p < k_d²: "
                f"{kp:g} vs {kd**2:g})")
    if not (c1 >= 0 or c1 * c1 < 4.0 * c2 * c0):
        w = -c1 / (2 * c2)
        return f"Re H(jω) < 0 near ω = {np.sqrt(w):.3g} rad/s (Lemma 1 ii: c1² ≥ 4 c2 c0 with c1 < 0)"
    return None


@dataclass
class PIDGains:
    """K_P, K_I, K_D and β1, β2 (vectors over outputs), checked against (48) on construction."""

    kp: np.ndarray
    ki: np.ndarray
    kd: np.ndarray
    beta1: np.ndarray
    beta2: np.ndarray

    @classmethod
    def build(cls, kp, ki, kd, beta1=(), beta2=(), names=None) -> "PIDGains":
        """Gains from lists; empty β lists derive β1 = k_p/k_d, β2 = k_i/k_d (48). Refuses non-SPR gains."""
        kp, ki, kd = (np.asarray(x, dtype=float) for x in (kp, ki, kd))
        if not (kp.shape == ki.shape == kd.shape) or kp.ndim != 1:
            raise ConfigError(f"gains.kp/ki/kd must have one length, got {kp.size}, {ki.size}, {kd.size}")
        with np.errstate(over="ignore"):  # a tiny k_d: the quotient is inf, refused by spr_reason with its value
            b1 = np.asarray(beta1, dtype=float) if len(beta1) else kp / np.where(kd > 0, kd, np.nan)
            b2 = np.asarray(beta2, dtype=float) if len(beta2) else ki / np.where(kd > 0, kd, np.nan)
        if b1.shape != kp.shape or b2.shape != kp.shape:
            raise ConfigError(f"gains.beta1/beta2 must have length {kp.size} (or be empty), got {b1.size}, {b2.size}")
        for j in range(kp.size):
            reason = spr_reason(kp[j], ki[j], kd[j], b1[j], b2[j])
            if reason:
                label = names[j] if names else str(j)
                raise ConfigError(f"gains for output {label}: H(s) of (48) is not SPR: {reason}")
        return cls(kp, ki, kd, b1, b2)
