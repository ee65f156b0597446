r"""Prescribed performance function (17)-(25).

Per output j: the envelope μ_j(t) (18), the normalised error ê = e/μ, the transformation ε = T(ê) (25)

.. math::  T(\hat e) = \frac{1}{2p}\ln\frac{b\hat e + ab}{ab - a\hat e},\qquad
           S(\varepsilon) = T^{-1}(\varepsilon) = \frac{ab\,(e^{2p\varepsilon} - 1)}{b + a e^{2p\varepsilon}},

and the quantities of (22)-(24): ε̇ = R_T ė + Φ e with R_T = diag(T'(ê)/μ), Λ = diag(−μ̇/μ), Φ = R_T Λ.
The time derivatives Ṙ_T and Φ̇ that (29)-(31) need are exact (tested against finite differences).

An error on or outside the envelope (where T diverges) is clamped to a margin inside it and flagged, so no
NaN ever leaves this module; the caller reports the violation.

:meth:`PPF.evaluate` runs the compiled kernel :func:`wmm_control.control.kernels.ppf_evaluate` (the one the
controller's step uses); T, S, ∂T, ∂²T below are the same formulas for arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmm_control.control import kernels
from wmm_control.errors import ConfigError

__all__ = ["PPF", "PPFState"]

#: ê is clamped to (−a + CLAMP·(a+b), b − CLAMP·(a+b)) when it leaves the open envelope.
CLAMP = 1e-6


@dataclass
class PPFState:
    """Everything (17)-(24) gives at one instant (vectors over outputs; diagonal matrices as vectors)."""

    mu: np.ndarray
    mu_dot: np.ndarray
    mu_ddot: np.ndarray
    e_hat: np.ndarray
    eps: np.ndarray
    eps_dot: np.ndarray
    R_T: np.ndarray
    R_T_dot: np.ndarray
    Lam: np.ndarray
    Phi: np.ndarray
    Phi_dot: np.ndarray
    violated: np.ndarray  # bool per output: e was outside (−a μ, b μ)


class PPF:
    """Envelope and error transformation for p outputs; parameters are arrays of length p."""

    def __init__(self, a, b, p, mu0, mu_inf, lam):
        self.a, self.b, self.p = (np.asarray(x, dtype=float) for x in (a, b, p))
        self.mu0, self.mu_inf, self.lam = (np.asarray(x, dtype=float) for x in (mu0, mu_inf, lam))
        sizes = {x.shape for x in (self.a, self.b, self.p, self.mu0, self.mu_inf, self.lam)}
        if len(sizes) != 1 or len(next(iter(sizes))) != 1:
            raise ConfigError(f"PPF parameters must be vectors of one length, got shapes {sorted(sizes)}")
        for nm, x in (("a", self.a), ("b", self.b), ("p", self.p), ("mu0", self.mu0), ("mu_inf", self.mu_inf)):
            if not np.all(x > 0):
                raise ConfigError(f"ppf.{nm}: every entry must be > 0 (18), got {x.tolist()}")
        if not np.all(self.lam >= 0):
            raise ConfigError(f"ppf.lambda: every entry must be ≥ 0, got {self.lam.tolist()}")
        if not np.all(self.mu_inf <= self.mu0):
            raise ConfigError(f"ppf: μ∞ ≤ μ0 is required (μ decreasing, (18)), got μ∞ = {self.mu_inf.tolist()}, "
                              f"μ0 = {self.mu0.tolist()}")
        self.packed_mu0_base = self.mu0.copy()  # the configured μ0 (an epoch widens it, never narrows it)
        self._k = 1.0 / (2.0 * self.p)
        self._ab = self.a * self.b
        self._margin = CLAMP * (self.a + self.b)
        self.packed = np.ascontiguousarray(np.vstack([self.a, self.b, self.p, self.mu0, self.mu_inf, self.lam]))
        """Rows a, b, p, μ0, μ∞, λ: the parameter layout of :mod:`wmm_control.control.kernels`."""
        self.t0 = 0.0
        """[s] the start of the envelope's epoch: μ(t) of (18) runs from t0 (0 until :meth:`rearm`)."""
        self.epochs = 0

    def rearm(self, t0: float, mu0: np.ndarray) -> None:
        """A new epoch (a live goal's switch): μ(t) = (μ0' − μ∞) e^{−λ (t − t0)} + μ∞ from t0 on, μ0' = ``mu0``
        (≥ μ∞; the caller picks it so that (17) holds for the error at the switch). The paper's guarantee holds
        within an epoch, restarting at each (docs/trajectories.md, "Live goals")."""
        mu0 = np.maximum(np.asarray(mu0, dtype=float), self.mu_inf)
        self.mu0 = mu0
        self.packed[3] = mu0
        self.t0 = float(t0)
        self.epochs += 1

    def reset_epoch(self) -> None:
        """Back to the configured envelope from t = 0 (the sim was reset)."""
        self.mu0 = self.packed_mu0_base.copy()
        self.packed[3] = self.mu0
        self.t0, self.epochs = 0.0, 0

    def carry_epoch(self, old: "PPF") -> None:
        """Take over the epoch of ``old`` (this one replaces it after a parameter change): its t0, and its μ0
        where wider than this one's."""
        if old.epochs:
            self.rearm(old.t0, np.maximum(self.mu0, old.mu0))
            self.epochs = old.epochs

    def epoch_mu0(self, e: np.ndarray, room: float = 0.5) -> np.ndarray:
        """μ0' for an epoch starting at the error e: the configured μ0, widened where e would lie beyond
        ``room`` of the way to the bound of (17) (ê = e/μ0' ∈ [−room·a, room·b])."""
        e = np.asarray(e, dtype=float)
        need = np.where(e >= 0, e / (room * self.b), -e / (room * self.a))
        return np.maximum(self.packed_mu0_base, need)

    @property
    def size(self) -> int:
        """Number of outputs p."""
        return self.a.size

    def envelope(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """μ(t), μ̇(t), μ̈(t) of (18) (in the current epoch: t − t0)."""
        x = (self.mu0 - self.mu_inf) * np.exp(-self.lam * (t - self.t0))
        return x + self.mu_inf, -self.lam * x, self.lam**2 * x

    def T(self, e_hat: np.ndarray) -> np.ndarray:
        """ε = T(ê) of (25)."""
        return self._k * (np.log(self.b * e_hat + self._ab) - np.log(self._ab - self.a * e_hat))

    def S(self, eps: np.ndarray) -> np.ndarray:
        """ê = S(ε) = T⁻¹(ε), in (−a, b) for every finite ε (19)."""
        r = np.exp(np.clip(2.0 * self.p * eps, -700.0, 700.0))
        return self._ab * (r - 1.0) / (self.b + self.a * r)

    def dT(self, e_hat: np.ndarray) -> np.ndarray:
        """∂T/∂ê."""
        return self._k * (1.0 / (e_hat + self.a) + 1.0 / (self.b - e_hat))

    def d2T(self, e_hat: np.ndarray) -> np.ndarray:
        """∂²T/∂ê²."""
        return self._k * (1.0 / (self.b - e_hat) ** 2 - 1.0 / (e_hat + self.a) ** 2)

    def inside(self, t: float, e: np.ndarray) -> np.ndarray:
        """Per output: −a μ(t) < e < b μ(t) (17)."""
        mu = self.envelope(t)[0]
        return (e > -self.a * mu) & (e < self.b * mu)

    def evaluate(self, t: float, e: np.ndarray, e_dot: np.ndarray) -> PPFState:
        """ε, ε̇, R_T, Ṙ_T, Λ, Φ, Φ̇ at time t for the error e and its rate ė (20)-(24)."""
        S = np.empty((12, self.size))
        kernels.ppf_evaluate(float(t) - self.t0, np.ascontiguousarray(e, dtype=float), np.ascontiguousarray(e_dot, dtype=float),
                             self.packed, CLAMP, S)
        return PPFState(*S[:11], S[11] != 0.0)
