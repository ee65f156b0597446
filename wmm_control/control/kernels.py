r"""Compiled kernels of the proposed law: PPF (17)-(25), MLNN (15)-(16), (34)-(35), ARC (32), (33), (36), and (52).

One control step of :class:`~wmm_control.control.neural_ppf.NeuralPPFController` is one call of
:func:`law52` (numba, ``cache=True``), on preallocated arrays, with the model's terms (y, J, J̇v, M̂_a, n̂_a,
D̂_a, B̂_a) computed before by :mod:`wmm_control.model`. The classes :class:`~wmm_control.control.ppf.PPF` and
:class:`~wmm_control.control.mlnn.MLNN` call the same kernels, so each equation is written once, here.

Every kernel of the law lives in this one module on purpose: numba's on-disk cache checks only the source
file of the function it caches, so a cached kernel that called a kernel of another file would keep running
that file's old code after an edit.

Layouts (row indices are module constants, so the kernels read like the equations):

- PPF parameters ``prm`` (6×p): rows A, B, P, MU0, MU_INF, LAMBDA of (18), (25);
- PPF state ``S`` (12×p): rows MU … VIOLATED, the fields of :class:`~wmm_control.control.ppf.PPFState`;
- PID gains ``gains`` (5×p): rows KP, KI, KD, BETA1, BETA2 of (47), (52);
- scalars ``c``: C_KN … C_TAU_MAX; switches ``flags``: F_NN … F_ARC_PROJ;
- the step's result ``out``: blocks O_Y … O_OK (see :data:`OUT_BLOCKS`).
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["ppf_evaluate", "mlnn_forward", "mlnn_rates", "project_", "clip_norm_", "law52", "build_x_w",
           "solve_small", "matvec", "WORK_ROWS", "TOKEN_CODES", "OUT_BLOCKS", "out_size", "NU"]

# -- layouts ---------------------------------------------------------------------------------------------
A, B, P, MU0, MU_INF, LAMBDA = range(6)
MU, MU_DOT, MU_DDOT, E_HAT, EPS, EPS_DOT, R_T, R_T_DOT, LAM, PHI, PHI_DOT, VIOLATED = range(12)
KP, KI, KD, BETA1, BETA2 = range(5)
(C_KN, C_GAMMA_T, C_GAMMA_W, C_GAMMA_V, C_DELTA_W, C_DELTA_V, C_DELTA_ALPHA, C_W_MAX, C_V_MAX, C_ALPHA_MAX,
 C_DT, C_TAU_MAX, C_CLAMP) = range(13)
N_CONSTS = 13
F_NN, F_ARC, F_NOMINAL, F_NN_PROJ, F_ARC_PROJ, F_SCALE_SAT, F_ANTI_WINDUP = range(7)

#: x_w tokens (:mod:`wmm_control.control.inputs`) as integer codes for the kernel.
TOKEN_CODES = {"cos_phi": 0, "sin_phi": 1, "q_r": 2, "gamma": 3, "v": 4, "e": 5, "e_dot": 6, "eps": 7,
               "eps_dot": 8, "mu": 9, "ppf_clock": 10, "y_d_ddot": 11}

#: Blocks of ``out`` in order: (name, length in units of p, or -1 for one value, -2 for the α̂ size).
OUT_BLOCKS = (("y", 1), ("e", 1), ("mu", 1), ("eps", 1), ("z", 1), ("tau_cmd", 1), ("tau", 1), ("violated", 1),
              ("alpha", -2), ("W_norm", -1), ("V_norm", -1), ("ok", -1))
O_Y, O_E, O_MU, O_EPS, O_Z, O_TAU_CMD, O_TAU, O_VIOLATED = range(8)  # × p


def out_size(p: int, n_alpha: int) -> int:
    """Length of ``out`` for p outputs and an α̂ of n_alpha entries."""
    return 8 * p + n_alpha + 3


#: ν of Lemma 3: the root of ν = e^{−(ν+1)}.
NU = 0.2785


# -- PPF (17)-(25) ---------------------------------------------------------------------------------------
@njit(cache=True)
def ppf_evaluate(t, e, e_dot, prm, clamp, S):
    r"""μ, ε, ε̇, R_T, Ṙ_T, Λ, Φ, Φ̇ (18)-(24) into S (12×p) for the error e and its rate ė at time t.

    ê is clamped to (−a + clamp (a+b), b − clamp (a+b)) when e leaves the open envelope (S[VIOLATED] = 1).
    """
    for j in range(e.size):
        a, b, k = prm[A, j], prm[B, j], 1.0 / (2.0 * prm[P, j])
        ab = a * b
        lam = prm[LAMBDA, j]
        x = (prm[MU0, j] - prm[MU_INF, j]) * math.exp(-lam * t)
        mu, mu_dot, mu_ddot = x + prm[MU_INF, j], -lam * x, lam * lam * x  # (18)
        e_hat = e[j] / mu
        S[VIOLATED, j] = 0.0 if (e_hat > -a and e_hat < b) else 1.0  # (17)
        margin = clamp * (a + b)
        e_hat = min(max(e_hat, -a + margin), b - margin)
        eps = k * (math.log(b * e_hat + ab) - math.log(ab - a * e_hat))  # ε = T(ê) (25)
        dT = k * (1.0 / (e_hat + a) + 1.0 / (b - e_hat))
        d2T = k * (1.0 / (b - e_hat) ** 2 - 1.0 / (e_hat + a) ** 2)
        R = dT / mu  # (23)
        Lam = -mu_dot / mu  # (24)
        Phi = R * Lam
        e_hat_dot = (e_dot[j] * mu - e_hat * mu * mu_dot) / mu**2
        R_dot = d2T * e_hat_dot / mu - dT * mu_dot / mu**2
        Lam_dot = -(mu_ddot * mu - mu_dot**2) / mu**2
        S[MU, j], S[MU_DOT, j], S[MU_DDOT, j], S[E_HAT, j] = mu, mu_dot, mu_ddot, e_hat
        S[EPS, j] = eps
        S[EPS_DOT, j] = R * e_dot[j] + Phi * (e_hat * mu)  # (22), with the clamped e when violated
        S[R_T, j], S[R_T_DOT, j], S[LAM, j], S[PHI, j] = R, R_dot, Lam, Phi
        S[PHI_DOT, j] = R_dot * Lam + R * Lam_dot


# -- MLNN (15)-(16), (34)-(35), (38)-(43) ------------------------------------------------------------------
@njit(cache=True)
def mlnn_forward(x_w, W, V, s_hat, sig, dsig, out):
    r"""ŝ = V̂ᵀx_w, σ = [1, σ̄(ŝ)], σ̄' (42), Ŵᵀσ (16) into the given arrays; returns h of (52),
    h = ‖Ŵᵀσ'‖_F² ‖x_w‖² + ‖σ'V̂ᵀx_w‖²."""
    N_h = V.shape[1]
    for i in range(N_h):
        acc = 0.0
        for r in range(x_w.size):
            acc += x_w[r] * V[r, i]
        s_hat[i] = acc  # V̂ᵀ x_w
    sig[0] = 1.0
    h_W = 0.0
    h_s = 0.0
    for i in range(N_h):
        sb = 0.5 * (1.0 + math.tanh(0.5 * s_hat[i]))  # logistic σ̄, overflow-safe
        sig[i + 1] = sb
        dsig[i] = sb * (1.0 - sb)  # (42)
        h_s += (dsig[i] * s_hat[i]) ** 2
        for o in range(W.shape[1]):
            h_W += (W[i + 1, o] * dsig[i]) ** 2  # Ŵᵀσ' = (W[1:] diag σ̄')ᵀ
    for o in range(W.shape[1]):
        acc = 0.0
        for i in range(N_h + 1):
            acc += sig[i] * W[i, o]
        out[o] = acc  # Ŵᵀσ
    return h_W * (x_w @ x_w) + h_s


@njit(cache=True)
def mlnn_rates(x_w, W, V, s_hat, sig, dsig, Z, gamma_w, gamma_v, delta_w, delta_v, W_dot, V_dot):
    r"""Ŵ̇ = Γ_W((σ − σ'V̂ᵀx_w) Zᵀ − δ_W Ŵ) (34) and V̂̇ = Γ_V(x_w Zᵀ Ŵᵀσ' − δ_V V̂) (35), before projection."""
    N_h = V.shape[1]
    for o in range(W.shape[1]):
        W_dot[0, o] = gamma_w * (sig[0] * Z[o] - delta_w * W[0, o])
    for i in range(N_h):
        s_lin = sig[i + 1] - dsig[i] * s_hat[i]  # σ − σ'V̂ᵀx_w
        ZWs = 0.0  # (Zᵀ Ŵᵀ σ')_i = (W[1:] @ Z)_i σ̄'_i
        for o in range(W.shape[1]):
            W_dot[i + 1, o] = gamma_w * (s_lin * Z[o] - delta_w * W[i + 1, o])
            ZWs += W[i + 1, o] * Z[o]
        ZWs *= dsig[i]
        for r in range(x_w.size):
            V_dot[r, i] = gamma_v * (x_w[r] * ZWs - delta_v * V[r, i])


@njit(cache=True)
def project_(theta, theta_dot, radius):
    r"""Proj of (34)-(36) onto ‖θ‖_F ≤ radius, in place on θ̇: on or outside the boundary with an outward update
    (tr(θᵀθ̇) > 0), θ̇ ← θ̇ − θ tr(θᵀθ̇)/‖θ‖²; inside, θ̇ unchanged."""
    th, thd = theta.ravel(), theta_dot.reshape(-1)
    nrm2 = th @ th
    if nrm2 >= radius * radius and nrm2 > 0.0:
        radial = th @ thd
        if radial > 0.0:
            thd -= th * (radial / nrm2)


@njit(cache=True)
def clip_norm_(theta, radius):
    """θ back onto the ball ‖θ‖_F ≤ radius after a discrete step, in place."""
    th = theta.reshape(-1)
    nrm = math.sqrt(th @ th)
    if nrm > radius:
        th *= radius / nrm


# -- the law (52) ----------------------------------------------------------------------------------------
@njit(cache=True)
def build_x_w(tokens, s, q, v, e, e_dot, S, yd_ddot, x_w):
    """x_w = [1, tokens…] of (37) (layout: :mod:`wmm_control.control.inputs`)."""
    x_w[0] = 1.0
    i = 1
    for tok in tokens:
        if tok == 0:
            x_w[i] = math.cos(q[2]); i += 1
        elif tok == 1:
            x_w[i] = math.sin(q[2]); i += 1
        elif tok == 10:
            x_w[i], x_w[i + 1], x_w[i + 2] = S[MU, 0], S[MU_DOT, 0], S[MU_DDOT, 0]; i += 3
        else:
            if tok == 2:
                src = q[3 + s:]
            elif tok == 3:
                src = q[3:3 + s]
            elif tok == 4:
                src = v
            elif tok == 5:
                src = e
            elif tok == 6:
                src = e_dot
            elif tok == 7:
                src = S[EPS]
            elif tok == 8:
                src = S[EPS_DOT]
            elif tok == 9:
                src = S[MU]
            else:
                src = yd_ddot
            x_w[i:i + src.size] = src
            i += src.size


@njit(cache=True)
def solve_small(A, b, x, LU):
    """x = A⁻¹ b by Gaussian elimination with partial pivoting (what LAPACK's getrf/getrs do), for the
    small p×p systems of (26), (31); LU is scratch (p×p). Allocation-free."""
    n = b.size
    LU[:, :] = A
    x[:] = b
    for k in range(n):
        piv = k
        big = abs(LU[k, k])
        for i in range(k + 1, n):
            if abs(LU[i, k]) > big:
                big, piv = abs(LU[i, k]), i
        if piv != k:
            for j in range(n):
                LU[k, j], LU[piv, j] = LU[piv, j], LU[k, j]
            x[k], x[piv] = x[piv], x[k]
        for i in range(k + 1, n):
            f = LU[i, k] / LU[k, k]
            for j in range(k + 1, n):
                LU[i, j] -= f * LU[k, j]
            x[i] -= f * x[k]
    for k in range(n - 1, -1, -1):
        acc = x[k]
        for j in range(k + 1, n):
            acc -= LU[k, j] * x[j]
        x[k] = acc / LU[k, k]


@njit(cache=True)
def matvec(A, x, out):
    """out = A x (allocation-free)."""
    for i in range(A.shape[0]):
        acc = 0.0
        for j in range(A.shape[1]):
            acc += A[i, j] * x[j]
        out[i] = acc


#: Rows of the law's scratch ``work`` (k×p): e, ė, Z, u, τ_ℓ and temporaries of (26), (31).
W_E, W_EDOT, W_Z, W_U, W_TAUL, W_T1, W_T2, W_T3 = range(8)
WORK_ROWS = 8


@njit(cache=True)
def law52(t, q, v, y, J, Jdv, y_d, yd_dot, yd_ddot, M_a, n_a, D_a, B_a, gains, prm, c, flags, tokens, s,
          W, V, alpha, int_eps, alpha0, gamma_alpha, S, x_w, nn_buf, W_dot, V_dot, work, LU, out):
    r"""One period of (52) with the adaptation (34)-(36); the adaptive state (Ŵ, V̂, α̂, ∫ε) is advanced in place.

    The model's terms come in: y = h(q), J(q), J̇v (12), M̂_a, n̂_a = Ĉ_a v, D̂_a, B̂_a (3)-(5) (J̇v, n̂_a, D̂_a
    only read when ``flags[F_NOMINAL]``). Results go to ``out`` (:data:`OUT_BLOCKS`): τ_a saturated at ±τ_max,
    or zero with ok = 0 when anything non-finite appeared (then the state is not advanced). Scratch: S (12×p),
    x_w, nn_buf, W_dot, V_dot, work (WORK_ROWS×p), LU (p×p).
    """
    p = y.size
    dt = c[C_DT]
    e, e_dot, Z, u, tau_l = work[W_E], work[W_EDOT], work[W_Z], work[W_U], work[W_TAUL]
    t1, t2, t3 = work[W_T1], work[W_T2], work[W_T3]
    matvec(J, v, e_dot)
    for j in range(p):
        e[j] = y[j] - y_d[j]
        e_dot[j] -= yd_dot[j]  # ė = J v − ẏ_d
    ppf_evaluate(t, e, e_dot, prm, c[C_CLAMP], S)
    eps, eps_dot, R = S[EPS], S[EPS_DOT], S[R_T]
    R_max = 0.0
    for j in range(p):
        Z[j] = eps_dot[j] + gains[BETA1, j] * eps[j] + gains[BETA2, j] * int_eps[j]  # (47)
        u[j] = gains[KP, j] * eps[j] + gains[KI, j] * int_eps[j] + gains[KD, j] * eps_dot[j]  # u_PID (52)
        R_max = max(R_max, abs(R[j]))
    N_h = V.shape[1]
    s_hat, sig, dsig, nn_out = nn_buf[0, :N_h], nn_buf[1, :N_h + 1], nn_buf[2, :N_h], nn_buf[3, :p]
    if flags[F_NN]:
        build_x_w(tokens, s, q, v, e, e_dot, S, yd_ddot, x_w)
        h = mlnn_forward(x_w, W, V, s_hat, sig, dsig, nn_out)
        for j in range(p):
            u[j] = u[j] + nn_out[j] + c[C_KN] * h * Z[j]  # Ŵᵀσ + k_n h Z (52)
    Y0, Y1 = R_max, 1.0  # Y of (33): [‖R_T‖, 1] (spectral norm of a diagonal matrix)
    if flags[F_ARC]:
        Ya = Y0 * alpha[0] + Y1 * alpha[1]
        for j in range(p):
            u[j] = u[j] + Ya * math.tanh(NU * Ya * Z[j] / c[C_GAMMA_T])  # Yα̂ Tanh(νYα̂Z/γ_t) (32)
    if flags[F_NOMINAL]:
        # R_T⁻¹ N̂: drift J̇v − J M̂⁻¹(Ĉv + D̂_a v) and the PPF terms of (31), in output coordinates
        matvec(D_a, v, t1)
        for j in range(p):
            t1[j] = n_a[j] + t1[j]
        solve_small(M_a, t1, t2, LU)
        matvec(J, t2, t3)
        for j in range(p):
            drift = Jdv[j] - t3[j]
            ppf_terms = (S[R_T_DOT, j] * e_dot[j] + S[PHI_DOT, j] * e[j] + S[PHI, j] * e_dot[j]) / R[j]
            tau_l[j] = yd_ddot[j] - u[j] / R[j] - drift - ppf_terms  # u + N̂ in place of u: ε̈ = −u + (N − N̂)
    else:
        for j in range(p):
            tau_l[j] = yd_ddot[j] - u[j] / R[j]  # (52)
    # τ_a = D̂⁻¹ τ_ℓ = B̂_a⁻¹ M̂_a J⁻¹ τ_ℓ (26)
    tau_cmd = out[O_TAU_CMD * p:(O_TAU_CMD + 1) * p]
    solve_small(J, tau_l, t1, LU)
    matvec(M_a, t1, t2)
    solve_small(B_a, t2, tau_cmd, LU)
    ok = True
    for j in range(p):
        ok = ok and math.isfinite(tau_cmd[j])
    tau_max = c[C_TAU_MAX]
    # saturation (wmm_control.control.saturation): ratio > 1 means some |τ_aj| exceeds τ_max
    ratio = 0.0
    for j in range(p):
        ratio = max(ratio, abs(tau_cmd[j]) / tau_max) if ok else ratio
    saturated = ratio > 1.0
    if ok:
        # (34), (35), projected on Ω_W, Ω_V; rates from the weights of this step, then the Euler steps
        if flags[F_NN]:
            mlnn_rates(x_w, W, V, s_hat, sig, dsig, Z, c[C_GAMMA_W], c[C_GAMMA_V], c[C_DELTA_W], c[C_DELTA_V],
                       W_dot, V_dot)
            if flags[F_NN_PROJ]:
                project_(W, W_dot, c[C_W_MAX])
                project_(V, V_dot, c[C_V_MAX])
            W += dt * W_dot
            V += dt * V_dot
            if flags[F_NN_PROJ]:
                clip_norm_(W, c[C_W_MAX])
                clip_norm_(V, c[C_V_MAX])
        if flags[F_ARC]:
            nZ = math.sqrt(Z @ Z)
            a_dot = t3[:2]
            a_dot[0] = gamma_alpha[0] * (Y0 * nZ - c[C_DELTA_ALPHA] * (alpha[0] - alpha0[0]))  # (36)
            a_dot[1] = gamma_alpha[1] * (Y1 * nZ - c[C_DELTA_ALPHA] * (alpha[1] - alpha0[1]))
            if flags[F_ARC_PROJ]:
                project_(alpha, a_dot, c[C_ALPHA_MAX])
            alpha[0] += dt * a_dot[0]
            alpha[1] += dt * a_dot[1]
            if flags[F_ARC_PROJ]:
                clip_norm_(alpha, c[C_ALPHA_MAX])
        if not (saturated and flags[F_ANTI_WINDUP]):  # anti-windup: hold ∫ε while saturated
            for j in range(p):
                int_eps[j] += dt * eps[j]
    for j in range(p):
        out[O_Y * p + j] = y[j]
        out[O_E * p + j] = e[j]
        out[O_MU * p + j] = S[MU, j]
        out[O_EPS * p + j] = eps[j]
        out[O_Z * p + j] = Z[j]
        if not ok:
            out[O_TAU * p + j] = 0.0
        elif saturated and flags[F_SCALE_SAT]:
            out[O_TAU * p + j] = tau_cmd[j] / ratio  # one factor for all: keeps D̂⁻¹'s direction
        else:
            out[O_TAU * p + j] = min(max(tau_cmd[j], -tau_max), tau_max)
        out[O_VIOLATED * p + j] = S[VIOLATED, j]
    k = 8 * p
    out[k:k + alpha.size] = alpha
    k += alpha.size
    Wf, Vf = W.reshape(-1), V.reshape(-1)
    out[k] = math.sqrt(Wf @ Wf)
    out[k + 1] = math.sqrt(Vf @ Vf)
    out[k + 2] = 1.0 if ok else 0.0
