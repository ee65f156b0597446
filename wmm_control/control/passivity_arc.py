r"""The comparison controller (71): passivity-based adaptive robust control, inspired by the paper's [37, 43].

.. math::
   s = \dot e + \Lambda_0 e + \Lambda_1 \textstyle\int e,\quad \dot y_r = \dot y_d - \Lambda_0 e - \Lambda_1\int e,
   \quad Y = [1, \|\dot y_r\|, \|\dot y_r\|^2, \|\ddot y_r\|],

   \tau_a = B^{-1}(q)\big(-K s - (Y\hat\theta)^2 s / (Y\hat\theta\,\|s\| + \gamma_t)\big),\quad
   \dot{\hat\theta} = \Gamma_\theta Y^T \|s\| - \sigma \hat\theta,\ \sigma = 0.5\,\Gamma_\theta,

with B(q) = J^{-T}(q) B_a(q), so B^{-1} = B_a^{-1} Jᵀ, and ÿ_r = ÿ_d − Λ0 ė − Λ1 e. Same contract as
:class:`~wmm_control.control.neural_ppf.NeuralPPFController` (:class:`wmm_control.control.Controller`); its
adaptive state is its own, :class:`PassivityARCState` (θ̂, ∫e). Its ε and envelope are computed with the
scenario's PPF for the figures and metrics only (they do not enter the law); it has no network, so its
:class:`~wmm_control.control.neural_ppf.Diagnostics` carry ‖Ŵ‖ = ‖V̂‖ = 0 and θ̂ in ``alpha``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmm_control.control.neural_ppf import Diagnostics
from wmm_control.control.ppf import PPF
from wmm_control.errors import ConfigError
from wmm_control.model.robot import RobotModel
from wmm_control.params import vector

__all__ = ["PassivityARCController", "PassivityARCState", "N_THETA"]

N_THETA = 4  # θ̂ weighs Y = [1, ‖ẏ_r‖, ‖ẏ_r‖², ‖ÿ_r‖]


@dataclass
class PassivityARCState:
    """Everything (71) integrates: θ̂ (N_THETA,) and ∫e (p,) [m·s, rad·s] (the error's, not ε's: no PPF)."""

    theta_hat: np.ndarray
    int_e: np.ndarray

    def copy(self) -> "PassivityARCState":
        """A deep copy."""
        return PassivityARCState(self.theta_hat.copy(), self.int_e.copy())


class PassivityARCController:
    """The law (71)."""

    name = "passivity_arc"

    def __init__(self, params: dict, nominal: RobotModel):
        self.robot = nominal
        self.p = nominal.p
        self.configure(params)
        self.reset()

    def configure(self, params: dict) -> None:
        """Validate and apply the baseline.* parameters (and rate, limits, PPF for the metrics), all or nothing.
        Raises ConfigError."""
        p = self.p
        gains = tuple(vector(params, k, p) for k in ("baseline.lambda0", "baseline.lambda1", "baseline.k"))
        Gamma_theta = vector(params, "baseline.gamma_theta", N_THETA, "entry of Y")
        ppf = PPF(*(vector(params, f"ppf.{k}", p) for k in ("a", "b", "p", "mu0", "mu_inf", "lambda")))
        if params["rate_hz"] <= 0:
            raise ConfigError(f"rate_hz: expected > 0, got {params['rate_hz']}")
        (self.Lam0, self.Lam1, self.K), self.Gamma_theta, self.ppf = gains, Gamma_theta, ppf
        self.params = dict(params)
        self.dt = 1.0 / float(params["rate_hz"])
        self.tau_max = self.robot.desc.torque_cap(params["limits.torque"])  # ≤ the robot's rating

    @property
    def n_alpha(self) -> int:
        """The entries of θ̂ (what :attr:`Diagnostics.alpha` carries for this law)."""
        return N_THETA

    def reset(self) -> None:
        """θ̂(0) = 0, ∫e = 0."""
        self.state = PassivityARCState(theta_hat=np.zeros(N_THETA), int_e=np.zeros(self.p))

    def step(self, t: float, q: np.ndarray, v: np.ndarray, y_d: np.ndarray, yd_dot: np.ndarray,
             yd_ddot: np.ndarray) -> tuple[np.ndarray, Diagnostics]:
        """One control period of (71): τ_a (saturated, finite) and the diagnostics; advances θ̂ and ∫e."""
        P, st = self.params, self.state
        om = self.robot.outputs
        y = om.h(q)
        J = om.J(q)
        e = y - y_d
        e_dot = J @ v - yd_dot
        s = e_dot + self.Lam0 * e + self.Lam1 * st.int_e
        yr_dot = yd_dot - self.Lam0 * e - self.Lam1 * st.int_e
        yr_ddot = yd_ddot - self.Lam0 * e_dot - self.Lam1 * e
        nyr = float(np.linalg.norm(yr_dot))
        Y = np.array([1.0, nyr, nyr * nyr, float(np.linalg.norm(yr_ddot))])
        rho = float(Y @ st.theta_hat)
        ns = float(np.linalg.norm(s))
        f = -self.K * s - rho * rho * s / (rho * ns + P["baseline.gamma_t"])
        B_a = self.robot.dynamics.terms(q, v).B_a
        tau_cmd = np.linalg.solve(B_a, J.T @ f)  # B⁻¹ = B_a⁻¹ Jᵀ
        ok = bool(np.all(np.isfinite(tau_cmd)))
        tau = np.clip(tau_cmd, -self.tau_max, self.tau_max) if ok else np.zeros(self.p)
        pp = self.ppf.evaluate(t, e, e_dot)
        if ok:
            sigma_scale = P["baseline.sigma_scale"]  # σ = sigma_scale Γ_θ
            st.theta_hat = st.theta_hat + self.dt * self.Gamma_theta * (Y * ns - sigma_scale * st.theta_hat)
            st.int_e = st.int_e + self.dt * e
        diag = Diagnostics(y=y, e=e, mu=pp.mu, eps=pp.eps, z=s, W_norm=0.0, V_norm=0.0, alpha=st.theta_hat.copy(),
                           tau_cmd=tau_cmd, violated=pp.violated, ok=ok)
        return tau, diag
