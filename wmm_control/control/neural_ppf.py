r"""The proposed controller (52): neural adaptive feedback-linearising PID on the PPF-transformed error.

Contract (every controller here): ``step(t, q, v, y_d, yd_dot, yd_ddot) -> (tau_a, Diagnostics)`` with the
adaptive state explicit in ``self.state`` (save / restore / compare) and advanced by one control period
per call. ``tau_a`` is in the robot file's actuator order, saturated at ``limits.torque``, always finite.

Per step:

1. y = h(q), e = y − y_d, ė = J v − ẏ_d; the PPF gives ε, ε̇, R_T, … (17)-(24);
2. Z = ε̇ + β1 ε + β2 ∫ε (47); u_PID = K_P ε + K_I ∫ε + K_D ε̇ (52);
3. the MLNN estimate Ŵᵀσ(V̂ᵀx_w), the robustifying k_n h Z, the adaptive robust Yα̂ Tanh(νYα̂Z/γ_t) (33);
4. optionally (``nominal_compensation``) N̂, the model-known part of N(x_w) (31) from the nominal model;
5. τ_ℓ = ÿ_d − R_T⁻¹(u_PID + NN + k_n h Z + ARC + N̂) and τ_a = D̂⁻¹ τ_ℓ (26), (52), so that (30) becomes
   ε̈ = −u_PID − NN − … + (N − N̂) + R_T L_η L_f h: the network learns only the residual N − N̂;
6. Euler steps of (34)-(36) and of ∫ε.

The paper's (32) writes the PID on e; (44) and (52) need it on ε: we implement (52) (README).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from wmm_control.control.gains import PIDGains
from wmm_control.control.inputs import InputBuilder
from wmm_control.control.mlnn import MLNN, clip_norm, project
from wmm_control.control.ppf import PPF
from wmm_control.errors import ConfigError
from wmm_control.model.robot import RobotModel

__all__ = ["NeuralPPFController", "AdaptiveState", "Diagnostics", "NU"]

#: ν of Lemma 3: the root of ν = e^{−(ν+1)}.
NU = 0.2785


@dataclass
class AdaptiveState:
    """Everything the controller integrates: Ŵ, V̂, α̂ and ∫ε (baseline (71): θ̂ and ∫e in the same slots)."""

    W: np.ndarray
    V: np.ndarray
    alpha: np.ndarray
    int_eps: np.ndarray

    def copy(self) -> "AdaptiveState":
        """A deep copy."""
        return AdaptiveState(self.W.copy(), self.V.copy(), self.alpha.copy(), self.int_eps.copy())


@dataclass
class Diagnostics:
    """Signals of one step (Figs 5-10): output, error, envelope, ε, Z, weight norms, α̂, torques."""

    y: np.ndarray
    e: np.ndarray
    mu: np.ndarray
    eps: np.ndarray
    z: np.ndarray
    W_norm: float
    V_norm: float
    alpha: np.ndarray
    tau_cmd: np.ndarray  # before saturation
    violated: np.ndarray
    ok: bool = True  # False: non-finite intermediate, safe (zero) output was returned
    extra: dict = field(default_factory=dict)


class NeuralPPFController:
    """The law (52) for one robot; parameters from the controller node's flat parameter dict."""

    name = "neural_ppf"

    def __init__(self, params: dict, nominal: RobotModel):
        self.robot = nominal
        self.p = nominal.p
        self.configure(params)
        self.reset()

    # -- parameters -----------------------------------------------------------------------------------
    def configure(self, params: dict) -> None:
        """Validate and apply a full parameter set (all or nothing). Raises ConfigError."""
        p = self.p
        names = self.robot.outputs.output_names

        def vec(key: str, n: int = p) -> np.ndarray:
            x = np.asarray(params[key], dtype=float)
            if x.shape != (n,):
                raise ConfigError(f"{key}: expected {n} values (one per {'output' if n == p else 'entry'}), "
                                  f"got {x.size}")
            return x

        gains = PIDGains.build(vec("gains.kp"), vec("gains.ki"), vec("gains.kd"), params["gains.beta1"],
                               params["gains.beta2"], names)
        ppf = PPF(vec("ppf.a"), vec("ppf.b"), vec("ppf.p"), vec("ppf.mu0"), vec("ppf.mu_inf"), vec("ppf.lambda"))
        desc = self.robot.desc
        builder = InputBuilder(list(params["nn.inputs"]), desc.n, desc.platform.s, p)
        if params["rate_hz"] <= 0:
            raise ConfigError(f"rate_hz: expected > 0, got {params['rate_hz']}")
        vec("arc.gamma_alpha", 2)
        vec("arc.alpha0", 2)
        old = getattr(self, "params", None)
        if old is not None:
            for key in ("nn.hidden", "nn.inputs", "nn.seed", "nn.v0_scale", "rate_hz"):
                if params[key] != old[key]:
                    raise ConfigError(f"{key}: cannot change while running (reset the controller instead)")
        self.params = dict(params)
        self.gains, self.ppf, self.inputs = gains, ppf, builder
        self.dt = 1.0 / float(params["rate_hz"])
        self.tau_max = float(params["limits.torque"])
        self.gamma_alpha = vec("arc.gamma_alpha", 2)
        self.alpha0 = vec("arc.alpha0", 2)

    def reset(self) -> None:
        """Adaptive state to its initial value: Ŵ(0) = 0, V̂(0) seeded, α̂(0) = α_0, ∫ε = 0."""
        rng = np.random.default_rng(int(self.params["nn.seed"]))
        nn = MLNN(self.inputs.N_i, int(self.params["nn.hidden"]), self.p, rng, float(self.params["nn.v0_scale"]))
        self.state = AdaptiveState(nn.W, nn.V, self.alpha0.copy(), np.zeros(self.p))
        self._nn = nn

    # -- the law --------------------------------------------------------------------------------------
    def step(self, t: float, q: np.ndarray, v: np.ndarray, y_d: np.ndarray, yd_dot: np.ndarray,
             yd_ddot: np.ndarray) -> tuple[np.ndarray, Diagnostics]:
        """One control period: τ_a (saturated, finite) and the diagnostics; advances the adaptive state."""
        P, st, g = self.params, self.state, self.gains
        om = self.robot.outputs
        y = om.h(q)
        J = om.J(q)
        e = y - y_d
        e_dot = J @ v - yd_dot
        pp = self.ppf.evaluate(t, e, e_dot)
        eps, eps_dot, R_T = pp.eps, pp.eps_dot, pp.R_T
        Z = eps_dot + g.beta1 * eps + g.beta2 * st.int_eps  # (47)
        u = g.kp * eps + g.ki * st.int_eps + g.kd * eps_dot  # u_PID (52)
        nn = self._nn
        nn.W, nn.V = st.W, st.V
        ev = None
        if P["nn.enabled"]:
            ev = nn.evaluate(self.inputs.build(q, v, e, e_dot, pp, yd_ddot))
            u = u + ev.out + P["nn.kn"] * ev.h * Z  # Ŵᵀσ + k_n h Z (52)
        Y = np.array([np.max(np.abs(R_T)), 1.0])  # (33): ‖R_T‖ (spectral norm of a diagonal matrix)
        if P["arc.enabled"]:
            Ya = float(Y @ st.alpha)
            u = u + Ya * np.tanh(NU * Ya * Z / P["arc.gamma_t"])  # Yα̂ Tanh(νYα̂Z/γ_t) (32)
        T = self.robot.dynamics.terms(q, v)
        if P["nominal_compensation"]:
            # R_T⁻¹ N̂: drift J̇v − J M̂⁻¹(Ĉv + D̂_a v) and the PPF terms of (31), in output coordinates
            drift = om.Jdot_v(q, v) - J @ np.linalg.solve(T.M_a, T.n_a + T.D_a @ v)
            ppf_terms = (pp.R_T_dot * e_dot + pp.Phi_dot * e + pp.Phi * e_dot) / R_T
            tau_l = yd_ddot - u / R_T - drift - ppf_terms  # u + N̂ in place of u: ε̈ = −u + (N − N̂)
        else:
            tau_l = yd_ddot - u / R_T  # (52)
        # τ_a = D̂⁻¹ τ_ℓ = B̂_a⁻¹ M̂_a J⁻¹ τ_ℓ (26)
        tau_cmd = np.linalg.solve(T.B_a, T.M_a @ np.linalg.solve(J, tau_l))
        ok = bool(np.all(np.isfinite(tau_cmd)))
        tau = np.clip(tau_cmd, -self.tau_max, self.tau_max) if ok else np.zeros(self.p)
        if ok:
            self._adapt(Z, Y, ev, eps)
        diag = Diagnostics(y=y, e=e, mu=pp.mu, eps=eps, z=Z, W_norm=float(np.linalg.norm(st.W)),
                           V_norm=float(np.linalg.norm(st.V)), alpha=st.alpha.copy(), tau_cmd=tau_cmd,
                           violated=pp.violated, ok=ok)
        return tau, diag

    def _adapt(self, Z: np.ndarray, Y: np.ndarray, ev, eps: np.ndarray) -> None:
        P, st, dt = self.params, self.state, self.dt
        if ev is not None:
            W_dot, V_dot = self._nn.weight_rates(ev, Z, P["nn.gamma_w"], P["nn.gamma_v"], P["nn.delta_w"],
                                                  P["nn.delta_v"])  # (34), (35)
            if P["nn.projection"]:
                W_dot = project(st.W, W_dot, P["nn.w_max"])
                V_dot = project(st.V, V_dot, P["nn.v_max"])
            st.W = st.W + dt * W_dot
            st.V = st.V + dt * V_dot
            if P["nn.projection"]:
                st.W = clip_norm(st.W, P["nn.w_max"])
                st.V = clip_norm(st.V, P["nn.v_max"])
        if P["arc.enabled"]:
            a_dot = self.gamma_alpha * (Y * np.linalg.norm(Z) - P["arc.delta_alpha"] * (st.alpha - self.alpha0))  # (36)
            if P["arc.projection"]:
                a_dot = project(st.alpha, a_dot, P["arc.alpha_max"])
            st.alpha = st.alpha + dt * a_dot
            if P["arc.projection"]:
                st.alpha = clip_norm(st.alpha, P["arc.alpha_max"])
        st.int_eps = st.int_eps + dt * eps
