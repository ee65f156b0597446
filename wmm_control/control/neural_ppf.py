r"""The proposed controller (52): neural adaptive feedback-linearising PID on the PPF-transformed error.

Contract (every controller here: :class:`wmm_control.control.Controller`):
``step(t, q, v, y_d, yd_dot, yd_ddot) -> (tau_a, Diagnostics)`` with the adaptive state explicit in
``self.state`` (save / restore / compare) and advanced by one control period per call. ``tau_a`` is in the
robot file's actuator order, saturated at ``limits.torque`` (at most the robot's lowest actuator rating:
:meth:`~wmm_control.model.description.RobotDescription.torque_cap`), always finite.

Per step:

1. y = h(q), e = y − y_d, ė = J v − ẏ_d; the PPF gives ε, ε̇, R_T, … (17)-(24);
2. Z = ε̇ + β1 ε + β2 ∫ε (47); u_PID = K_P ε + K_I ∫ε + K_D ε̇ (52);
3. the MLNN estimate Ŵᵀσ(V̂ᵀx_w), the robustifying k_n h Z, the adaptive robust Yα̂ Tanh(νYα̂Z/γ_t) (33);
4. optionally (``nominal_compensation``) N̂, the model-known part of N(x_w) (31) from the nominal model;
5. τ_ℓ = ÿ_d − R_T⁻¹(u_PID + NN + k_n h Z + ARC + N̂) and τ_a = D̂⁻¹ τ_ℓ (26), (52), so that (30) becomes
   ε̈ = −u_PID − NN − … + (N − N̂) + R_T L_η L_f h: the network learns only the residual N − N̂;
6. Euler steps of (34)-(36) and of ∫ε.

The paper's (32) writes the PID on e; (44) and (52) need it on ε: we implement (52) (README).

A step whose τ_a came out non-finite returns zero effort with ``ok = False`` and does not advance the adaptive
state; :attr:`Diagnostics.failure` then names the first signal of the law, in the order (52) computes them
(:data:`LAW_SIGNALS`), that is non-finite: the inputs, the PPF's ε, Ŵ, Ŵᵀσ, h, α̂, …, or τ_a itself.

Speed: steps 1-6 are one compiled kernel, :func:`wmm_control.control.kernels.law52`, on arrays preallocated
by :meth:`NeuralPPFController.configure`; the model's terms come from :mod:`wmm_control.model` (compiled for
s = 0). The adaptive state's arrays are advanced in place: keep ``state.copy()``, not ``state``, as a snapshot.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from wmm_control.control import kernels as K
from wmm_control.control.gains import PIDGains
from wmm_control.control.inputs import InputBuilder
from wmm_control.control.kernels import NU
from wmm_control.control.mlnn import MLNN
from wmm_control.control.ppf import CLAMP, PPF
from wmm_control.errors import ConfigError
from wmm_control.model.robot import RobotModel
from wmm_control.params import vector

__all__ = ["NeuralPPFController", "AdaptiveState", "Diagnostics", "NU", "LAW_SIGNALS"]

#: The law's signals in the order a step computes them: name → the paper's symbol (and equation). A failed
#: step's :attr:`Diagnostics.failure` is the first of them that is non-finite.
LAW_SIGNALS = {
    "q": "q", "v": "v", "y_d": "y_d, ẏ_d, ÿ_d", "y": "y = h(q) (9)", "J": "J (11)", "Jdot_v": "J̇v (12)",
    "n_a": "Ĉ_a v (3)", "D_a": "D̂_a (3)", "M_a": "M̂_a (5)", "B_a": "B̂_a (5)", "e": "e", "e_dot": "ė",
    "mu": "μ (18)", "eps": "ε (25)", "eps_dot": "ε̇ (22)", "R_T": "R_T (23)", "R_T_dot": "Ṙ_T", "Phi": "Φ (24)",
    "Phi_dot": "Φ̇", "int_eps": "∫ε", "Z": "Z (47)", "u_pid": "u_PID (52)", "x_w": "x_w (37)",
    "V_hat": "V̂ (35)", "W_hat": "Ŵ (34)", "nn_out": "Ŵᵀσ(V̂ᵀx_w) (16)", "h": "h (52)", "kn_h_Z": "k_n h Z (52)",
    "alpha_hat": "α̂ (36)", "arc": "Yα̂ Tanh(νYα̂Z/γ_t) (32)", "u": "u (52)", "tau_l": "τ_ℓ (52)",
    "tau_a": "τ_a = D̂⁻¹τ_ℓ (26)",
}

@dataclass
class AdaptiveState:
    """Everything (52) integrates: Ŵ (34), V̂ (35), α̂ (36) and ∫ε (the comparison law (71) has its own,
    :class:`~wmm_control.control.passivity_arc.PassivityARCState`).

    (52) advances these arrays in place each step (C-contiguous float64); ``copy()`` gives a snapshot.
    """

    W: np.ndarray
    V: np.ndarray
    alpha: np.ndarray
    int_eps: np.ndarray

    def copy(self) -> "AdaptiveState":
        """A deep copy."""
        return AdaptiveState(self.W.copy(), self.V.copy(), self.alpha.copy(), self.int_eps.copy())


@dataclass(slots=True)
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
    failure: str = ""  # not ok: the first non-finite signal (a key of LAW_SIGNALS; "" when not traced)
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
            return vector(params, key, n, "output" if n == p else "entry")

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
        self.tau_max = self.robot.desc.torque_cap(params["limits.torque"])  # ≤ the robot's rating
        self.gamma_alpha = vec("arc.gamma_alpha", 2)
        self.alpha0 = vec("arc.alpha0", 2)
        self._pack()

    def _pack(self) -> None:
        """Parameters and scratch arrays in the layouts of :mod:`wmm_control.control.kernels`."""
        P, g, p = self.params, self.gains, self.p
        self._gains = np.ascontiguousarray(np.vstack([g.kp, g.ki, g.kd, g.beta1, g.beta2]))
        c = np.zeros(K.N_CONSTS)
        for idx, key in ((K.C_KN, "nn.kn"), (K.C_GAMMA_T, "arc.gamma_t"), (K.C_GAMMA_W, "nn.gamma_w"),
                         (K.C_GAMMA_V, "nn.gamma_v"), (K.C_DELTA_W, "nn.delta_w"), (K.C_DELTA_V, "nn.delta_v"),
                         (K.C_DELTA_ALPHA, "arc.delta_alpha"), (K.C_W_MAX, "nn.w_max"), (K.C_V_MAX, "nn.v_max"),
                         (K.C_ALPHA_MAX, "arc.alpha_max")):
            c[idx] = float(P[key])
        c[K.C_DT], c[K.C_TAU_MAX], c[K.C_CLAMP] = self.dt, self.tau_max, CLAMP
        self._c = c
        self._flags = np.array([bool(P["nn.enabled"]), bool(P["arc.enabled"]), bool(P["nominal_compensation"]),
                                bool(P["nn.projection"]), bool(P["arc.projection"]),
                                P["limits.saturation"] == "scale", bool(P["limits.anti_windup"])], dtype=np.bool_)
        self._nominal = bool(P["nominal_compensation"])
        self._tokens = np.array([K.TOKEN_CODES[t] for t in self.inputs.tokens], dtype=np.int64)
        N_i, N_h = self.inputs.N_i, int(P["nn.hidden"])
        self._x_w = np.empty(N_i + 1)
        self._nn_buf = np.zeros((4, max(N_h + 1, p)))
        self._W_dot, self._V_dot = np.empty((N_h + 1, p)), np.empty((N_i + 1, N_h))
        self._S = np.empty((12, p))
        self._y, self._J, self._Jdv = np.empty(p), np.empty((p, p)), np.zeros(p)
        self._zeros_p, self._zeros_pp = np.zeros(p), np.zeros((p, p))
        self._out = np.empty(K.out_size(p, 2))
        self._blocks = tuple(slice(i * p, (i + 1) * p) for i in (K.O_Y, K.O_E, K.O_MU, K.O_EPS, K.O_Z, K.O_TAU_CMD,
                                                                 K.O_TAU, K.O_VIOLATED))
        self._work, self._LU = np.zeros((K.WORK_ROWS, p)), np.empty((p, p))

    @property
    def n_alpha(self) -> int:
        """The entries of α̂ (36), one per entry of Y = [‖R_T‖, 1] (33): what ``Diagnostics.alpha`` carries."""
        return self.alpha0.size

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
        st, p = self.state, self.p
        robot = self.robot
        y, J, Jdv = self._y, self._J, self._Jdv
        robot.outputs.evaluate_into(q, v, y, J, Jdv, with_Jdot_v=self._nominal)  # (9), (11), (12)
        if self._nominal:
            T = robot.dynamics.terms(q, v)  # M̂_a, Ĉ_a v, D̂_a, B̂_a (3)-(5)
            M_a, n_a, D_a, B_a = T.M_a, T.n_a, T.D_a, T.B_a
        else:  # (52) needs only D̂ = J M̂_a⁻¹ B̂_a: no Ĉ_a v, no D̂_a
            (M_a, B_a), n_a, D_a = robot.dynamics.mass_and_input(q), self._zeros_p, self._zeros_pp
        out = self._out
        K.law52(float(t) - self.ppf.t0, q, v, y, J, Jdv, y_d, yd_dot, yd_ddot, M_a, n_a, D_a, B_a, self._gains, self.ppf.packed,
                self._c, self._flags, self._tokens, robot.desc.platform.s, st.W, st.V, st.alpha, st.int_eps,
                self.alpha0, self.gamma_alpha, self._S, self._x_w, self._nn_buf, self._W_dot, self._V_dot, self._work,
                self._LU, out)
        b = out.copy()  # one fresh block per step; the diagnostics are views of it (layout K.OUT_BLOCKS)
        s_y, s_e, s_mu, s_eps, s_z, s_cmd, s_tau, s_viol = self._blocks
        k = 8 * p  # then α̂ (2), ‖Ŵ‖, ‖V̂‖, ok
        ok = bool(b[k + 4])
        failure = "" if ok else self._first_nonfinite(q, v, (y_d, yd_dot, yd_ddot), (Jdv, n_a, D_a, M_a, B_a))
        diag = Diagnostics(y=b[s_y], e=b[s_e], mu=b[s_mu], eps=b[s_eps], z=b[s_z], W_norm=float(b[k + 2]),
                           V_norm=float(b[k + 3]), alpha=b[k:k + 2], tau_cmd=b[s_cmd], violated=b[s_viol] != 0.0,
                           ok=ok, failure=failure)
        return b[s_tau], diag

    def _first_nonfinite(self, q, v, ref: tuple, model: tuple) -> str:
        """The first key of :data:`LAW_SIGNALS` whose value in the step just computed is non-finite (only after a
        failed step: the kernel then left its scratch arrays and the adaptive state as the step used them)."""
        st, S, w, g, F = self.state, self._S, self._work, self._gains, self._flags
        nominal, P = bool(F[K.F_NOMINAL]), self.params
        with np.errstate(all="ignore"):
            eps, eps_dot = S[K.EPS], S[K.EPS_DOT]
            u_pid = g[K.KP] * eps + g[K.KI] * st.int_eps + g[K.KD] * eps_dot  # (52)
            signals = [("q", q), ("v", v), ("y_d", np.concatenate(ref)), ("y", self._y), ("J", self._J)]
            signals += list(zip(("Jdot_v", "n_a", "D_a"), model[:3])) if nominal else []
            signals += [("M_a", model[3]), ("B_a", model[4]), ("e", w[K.W_E]), ("e_dot", w[K.W_EDOT]),
                        ("mu", S[K.MU]), ("eps", eps), ("eps_dot", eps_dot), ("R_T", S[K.R_T])]
            signals += [("R_T_dot", S[K.R_T_DOT]), ("Phi", S[K.PHI]), ("Phi_dot", S[K.PHI_DOT])] if nominal else []
            signals += [("int_eps", st.int_eps), ("Z", w[K.W_Z]), ("u_pid", u_pid)]
            Z = w[K.W_Z]
            if F[K.F_NN]:
                N_h = st.V.shape[1]
                s_hat, sig, dsig, nn_out = np.empty(N_h), np.empty(N_h + 1), np.empty(N_h), np.empty(self.p)
                h = K.mlnn_forward(self._x_w, st.W, st.V, s_hat, sig, dsig, nn_out)  # as the step did
                signals += [("x_w", self._x_w), ("V_hat", st.V), ("W_hat", st.W), ("nn_out", nn_out), ("h", h),
                            ("kn_h_Z", float(P["nn.kn"]) * h * Z)]
            if F[K.F_ARC]:
                Ya = float(np.max(np.abs(S[K.R_T]))) * st.alpha[0] + st.alpha[1]  # Y α̂, Y = [‖R_T‖, 1] (33)
                signals += [("alpha_hat", st.alpha), ("arc", Ya * np.tanh(NU * Ya * Z / float(P["arc.gamma_t"])))]
            signals += [("u", w[K.W_U]), ("tau_l", w[K.W_TAUL])]
            for name, value in signals:
                if not np.all(np.isfinite(value)):
                    return name
        return "tau_a"
