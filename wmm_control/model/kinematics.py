r"""Platform kinematics (1), (2), (7), (8) and the output map (9)-(13) for a type (m, s) WMM.

Coordinates (the controller's): q = [x, y, φ, γ (s), q_r (n)] ∈ R^{n+s+3}, v = [η (m), γ̇ (s), q̇_r (n)] ∈ R^p.
(x, y) [m] is P_o in the world frame, φ [rad] the heading; η as in :mod:`wmm_control.model.platform`.

Output (9): y = [P_R (2), γ¹ (m+s-2) | φ for (3,0), q_r (n)], with the virtual point

.. math::  P_R = \zeta + R^T(\varphi)\, d(\gamma^2), \qquad
           d = c_b + \mathrm{Rot}(\gamma^2) \sum_j \ell_{dj} [\cos\Theta_j, \sin\Theta_j]^T,\quad
           \Theta_j = \sum_{k \le j} \theta_{dk},

which is (10) with c_b = (x_b, y_b) (the arm base in the chassis frame). Its derivative in the body frame,
u_b = Q η + E d bᵀη + E (d − c_b) γ̇², gives ẏ_P = R^T(φ) u_b, hence J (11); J̇v is u_b's drift (12)-(13).
E = [[0, -1], [1, 0]] is the planar cross product ẑ ×.

Constant-basis platforms (s = 0: types (2,0), (3,0)) have Q, b and d constant; h, J, J̇v and q̇ = H v are then
one compiled kernel each (:func:`_outputs_s0`, :func:`_qdot_s0`) with K = Q + E d bᵀ precomputed.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from wmm_control.errors import SingularityError
from wmm_control.model.description import RobotDescription

__all__ = ["OutputMap", "rot_T"]

E = np.array([[0.0, -1.0], [1.0, 0.0]])


def rot_T(phi: float) -> np.ndarray:
    """R^T(φ): body-frame vectors to the world frame (R is world → body)."""
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


@njit(cache=True)
def _outputs_s0(q, v, m, K, d, heading, y, J, Jdv):
    r"""y = h(q) (9), J(q) (11) and J̇v (12) for s = 0 into y, J, Jdv: with u_b = K η, K = Q + E d bᵀ,
    ẏ_P = R^T(φ) K η, J̇v = R^T(φ) φ̇ E u_b (the chassis turns u_b at φ̇ = bᵀη; Q, b, d are constant)."""
    c, sn = math.cos(q[2]), math.sin(q[2])
    y[0] = q[0] + (c * d[0] - sn * d[1])
    y[1] = q[1] + (sn * d[0] + c * d[1])
    J[:, :] = 0.0
    Jdv[:] = 0.0
    u0 = 0.0
    u1 = 0.0
    for i in range(m):
        J[0, i] = c * K[0, i] - sn * K[1, i]
        J[1, i] = sn * K[0, i] + c * K[1, i]
        u0 += K[0, i] * v[i]
        u1 += K[1, i] * v[i]
    i = 2
    if heading >= 0:  # (3,0): φ is an output, φ̇ = bᵀη with b = e_heading
        y[2] = q[2]
        J[2, heading] = 1.0
        i = 3
    for k in range(y.size - i):
        y[i + k] = q[3 + k]
        J[i + k, m + k] = 1.0
    phidot = 0.0
    for k in range(m):
        phidot += K[2, k] * v[k]  # K's third row holds b
    # J̇v = R^T φ̇ E u_b, E u_b = [-u1, u0]
    Jdv[0] = phidot * (c * -u1 - sn * u0)
    Jdv[1] = phidot * (sn * -u1 + c * u0)


@njit(cache=True)
def _qdot_s0(q, v, m, Qb, qd):
    """q̇ = H(q) v (7) for s = 0: [R^T(φ) Q η, bᵀη, q̇_r] (Qb = [Q; bᵀ])."""
    c, sn = math.cos(q[2]), math.sin(q[2])
    ux = 0.0
    uy = 0.0
    w = 0.0
    for i in range(m):
        ux += Qb[0, i] * v[i]
        uy += Qb[1, i] * v[i]
        w += Qb[2, i] * v[i]
    qd[0] = c * ux - sn * uy
    qd[1] = sn * ux + c * uy
    qd[2] = w
    qd[3:] = v[m:]


class OutputMap:
    """h(q), J(q), J̇(q, v) v and H(q) for one robot and one desired arm configuration θ_d (10)."""

    def __init__(self, desc: RobotDescription, theta_d: np.ndarray, link_lengths: np.ndarray | None = None):
        self.desc = desc
        self.platform = desc.platform
        self.n, self.s, self.m = desc.n, desc.platform.s, desc.platform.m
        self.p = desc.p
        theta_d = np.asarray(theta_d, dtype=float)
        if theta_d.shape != (self.n,):
            raise ValueError(f"theta_d: expected {self.n} angles, got shape {theta_d.shape}")
        ell = np.asarray(desc.link_lengths if link_lengths is None else link_lengths, dtype=float)
        Theta = np.cumsum(theta_d)
        self.theta_d = theta_d
        self.ell_d = ell
        self.c_b = np.array(desc.arm_base)
        self.d0 = np.array([np.sum(ell * np.cos(Theta)), np.sum(ell * np.sin(Theta))])  # (10) at γ² = 0
        self.g2 = desc.platform.gamma2[0] if desc.platform.gamma2 else -1
        self.g1 = list(desc.platform.gamma1)
        names = ["x_R", "y_R"]
        if desc.platform.heading_output:
            names.append("phi")
        names += [desc.steer_joints[k] for k in self.g1]
        names += list(desc.arm_joints)
        self.output_names = names
        # Row index of each output block
        self._i_extra = 2
        self._i_arm = self.p - self.n
        # s = 0: Q, b, d constant; K = [Q + E d bᵀ; bᵀ] for the compiled kernels
        self._s0 = self.s == 0
        if self._s0:
            g0 = np.zeros(0)
            Q0, b0 = self.platform.Q(g0, desc.params), self.platform.b(g0, desc.params)
            self._d_s0 = self.c_b + self.d0
            self._K_s0 = np.vstack([Q0 + np.outer(E @ self._d_s0, b0), b0])
            self._Qb_s0 = np.vstack([Q0, b0])
            self._heading_s0 = int(np.flatnonzero(b0)[0]) if self.platform.heading_output else -1
            if self.platform.heading_output and not np.array_equal(b0, np.eye(self.m)[self._heading_s0]):
                raise ValueError(f"{desc.path}: heading output needs b = a unit vector, got {b0}")
            self._y_buf, self._J_buf, self._Jdv_buf = np.empty(self.p), np.empty((self.p, self.p)), np.empty(self.p)

    # -- pieces --------------------------------------------------------------------------------------
    def d(self, gamma: np.ndarray) -> np.ndarray:
        """d(ℓ_d, θ_d, γ²) of (10) [m], chassis frame."""
        if self.g2 < 0:
            return self.c_b + self.d0
        c, s = np.cos(gamma[self.g2]), np.sin(gamma[self.g2])
        return self.c_b + np.array([c * self.d0[0] - s * self.d0[1], s * self.d0[0] + c * self.d0[1]])

    def evaluate_into(self, q: np.ndarray, v: np.ndarray, y: np.ndarray, J: np.ndarray, Jdv: np.ndarray,
                      *, with_Jdot_v: bool = True) -> None:
        """h(q), J(q) and (if ``with_Jdot_v``) J̇v into preallocated arrays (p, p×p, p): the controller's call."""
        if self._s0:
            _outputs_s0(q, v, self.m, self._K_s0, self._d_s0, self._heading_s0, y, J, Jdv)
            return
        y[:] = self.h(q)
        J[:] = self.J(q)
        if with_Jdot_v:
            Jdv[:] = self.Jdot_v(q, v)

    def qdot(self, q: np.ndarray, v: np.ndarray, *, out: np.ndarray | None = None) -> np.ndarray:
        """q̇ = H(q) v (7), into ``out`` when given (and returned), else a fresh array."""
        if self._s0:
            qd = np.empty(q.size) if out is None else out
            _qdot_s0(q, v, self.m, self._Qb_s0, qd)
            return qd
        if out is None:
            return self.H(q) @ v
        np.dot(self.H(q), v, out=out)
        return out

    def H(self, q: np.ndarray) -> np.ndarray:
        """H(q_v) of (7): q̇ = H v."""
        m, s, n = self.m, self.s, self.n
        gamma = q[3:3 + s]
        prm = self.desc.params
        Hm = np.zeros((3 + s + n, self.p))
        Hm[0:2, 0:m] = rot_T(q[2]) @ self.platform.Q(gamma, prm)
        Hm[2, 0:m] = self.platform.b(gamma, prm)
        Hm[3:, m:] = np.eye(s + n)
        return Hm

    def h(self, q: np.ndarray) -> np.ndarray:
        """y = h(q) of (9)."""
        if self._s0:
            _outputs_s0(q, np.zeros(self.p), self.m, self._K_s0, self._d_s0, self._heading_s0, self._y_buf,
                        self._J_buf, self._Jdv_buf)
            return self._y_buf.copy()
        gamma = q[3:3 + self.s]
        y = np.empty(self.p)
        y[0:2] = q[0:2] + rot_T(q[2]) @ self.d(gamma)
        i = 2
        if self.platform.heading_output:
            y[i] = q[2]
            i += 1
        for k in self.g1:
            y[i] = gamma[k]
            i += 1
        y[i:] = q[3 + self.s:]
        return y

    def J(self, q: np.ndarray) -> np.ndarray:
        """J(q) of (11): ẏ = J v."""
        if self._s0:
            _outputs_s0(q, np.zeros(self.p), self.m, self._K_s0, self._d_s0, self._heading_s0, self._y_buf,
                        self._J_buf, self._Jdv_buf)
            return self._J_buf.copy()
        m, s = self.m, self.s
        gamma = q[3:3 + s]
        prm = self.desc.params
        d = self.d(gamma)
        Jm = np.zeros((self.p, self.p))
        Rt = rot_T(q[2])
        Jm[0:2, 0:m] = Rt @ (self.platform.Q(gamma, prm) + np.outer(E @ d, self.platform.b(gamma, prm)))
        if self.g2 >= 0:
            Jm[0:2, m + self.g2] = Rt @ (E @ (d - self.c_b))
        i = 2
        if self.platform.heading_output:
            Jm[i, 0:m] = self.platform.b(gamma, prm)
            i += 1
        for k in self.g1:
            Jm[i, m + k] = 1.0
            i += 1
        Jm[i:, m + s:] = np.eye(self.n)
        return Jm

    def Jdot_v(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """J̇(q, q̇) v, the velocity-product part of ÿ in (12): ÿ = J v̇ + J̇v."""
        if self._s0:
            _outputs_s0(q, v, self.m, self._K_s0, self._d_s0, self._heading_s0, self._y_buf, self._J_buf,
                        self._Jdv_buf)
            return self._Jdv_buf.copy()
        m, s = self.m, self.s
        gamma = q[3:3 + s]
        prm = self.desc.params
        eta, gdot = v[0:m], v[m:m + s]
        Q, b = self.platform.Q(gamma, prm), self.platform.b(gamma, prm)
        d = self.d(gamma)
        phidot = b @ eta
        u_b = Q @ eta + (E @ d) * phidot
        if self.g2 >= 0:
            u_b = u_b + (E @ (d - self.c_b)) * gdot[self.g2]
        du = np.zeros(2)
        out = np.zeros(self.p)
        if s:
            dQ, db = self.platform.dQ(gamma, prm), self.platform.db(gamma, prm)
            dphidot = 0.0
            for k in range(s):
                dd = E @ (d - self.c_b) if k == self.g2 else np.zeros(2)
                du_k = dQ[k] @ eta + (E @ dd) * phidot + (E @ d) * (db[k] @ eta)
                if self.g2 >= 0:
                    du_k = du_k + (E @ dd) * gdot[self.g2]
                du += du_k * gdot[k]
                dphidot += (db[k] @ eta) * gdot[k]
            if self.platform.heading_output:
                out[2] = dphidot
        out[0:2] = rot_T(q[2]) @ (phidot * (E @ u_b) + du)
        return out

    def check_regular(self, q: np.ndarray, tol: float = 1e-6) -> None:
        """Raise SingularityError where J(q) loses rank (the look-ahead point cannot move in some direction)."""
        sv = np.linalg.svd(self.J(q), compute_uv=False)
        if sv[-1] < tol * max(sv[0], 1.0):
            raise SingularityError(f"J(q) is singular at q = {np.array2string(q, precision=3)} "
                                   f"(smallest singular value {sv[-1]:.2e}): the output point P_R cannot move "
                                   "in every direction here")
