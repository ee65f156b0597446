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
"""

from __future__ import annotations

import numpy as np

from wmm_control.errors import SingularityError
from wmm_control.model.description import RobotDescription

__all__ = ["OutputMap", "rot_T"]

E = np.array([[0.0, -1.0], [1.0, 0.0]])


def rot_T(phi: float) -> np.ndarray:
    """R^T(φ): body-frame vectors to the world frame (R is world → body)."""
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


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

    # -- pieces --------------------------------------------------------------------------------------
    def d(self, gamma: np.ndarray) -> np.ndarray:
        """d(ℓ_d, θ_d, γ²) of (10) [m], chassis frame."""
        if self.g2 < 0:
            return self.c_b + self.d0
        c, s = np.cos(gamma[self.g2]), np.sin(gamma[self.g2])
        return self.c_b + np.array([c * self.d0[0] - s * self.d0[1], s * self.d0[0] + c * self.d0[1]])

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
