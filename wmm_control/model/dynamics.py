r"""Reduced dynamics (3)-(5) of a type (m, s) WMM from Pinocchio on the robot file.

The multibody model (chassis free-flyer, steering, wheel and arm joints) is built by Pinocchio from the same
MJCF that MuJoCo simulates. The no-slip and planar constraints leave the velocity basis

.. math::  \dot q_{full} = S(q)\, v ,

with the chassis twist in its own frame [u_x, u_y, 0, 0, 0, φ̇] = [Q η, 0, 0, 0, bᵀη] (Pinocchio's free-flyer
velocity is body-frame), the steering rates γ̇, each wheel's spin rate fᵀ(u + φ̇ ẑ × c_w)/r_w (rolling without
slip along its heading f), and the arm rates. Projecting M q̈ + nle(q, q̇) + D q̇ = τ + Aᵀλ onto S (A S = 0):

.. math::
   M_a = S^T M S,\qquad C_a v = S^T (M \dot S v + \mathrm{nle}(q, S v)),\qquad
   D_a = S^T D S,\qquad B_a = S^T E_{act}.

Model (constant) and data (scratch) are kept apart as in Pinocchio. ``scale`` multiplies every mass, inertia,
armature and damping: the designer's guess D̂ of (26) is this computation with ``model.nominal_scale``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmm_control.errors import ModelError
from wmm_control.model.description import RobotDescription
from wmm_control.model.platform import _complex_step

__all__ = ["ReducedDynamics", "DynamicsTerms"]


@dataclass
class DynamicsTerms:
    """M_a (p×p) [kg, kg m, kg m²], n_a = C_a v (p), D_a (p×p), B_a (p×p) at one (q, v)."""

    M_a: np.ndarray
    n_a: np.ndarray
    D_a: np.ndarray
    B_a: np.ndarray


class ReducedDynamics:
    """M_a, C_a v, D_a, B_a (5) for one robot description."""

    def __init__(self, desc: RobotDescription, scale: float = 1.0):
        import pinocchio as pin

        if not scale > 0:
            raise ModelError(f"dynamics scale must be > 0, got {scale}")
        self.desc = desc
        self.scale = float(scale)
        try:
            model = pin.buildModelFromMJCF(str(desc.path))
        except Exception as err:
            raise ModelError(f"Pinocchio cannot read {desc.path}: {err}") from err
        for i in range(1, model.njoints):
            I = model.inertias[i]
            model.inertias[i] = pin.Inertia(I.mass * scale, I.lever.copy(), I.inertia * scale)
        model.damping = model.damping * scale
        model.armature = model.armature * scale  # rotor inertia reflected through the gears
        self._pin = pin
        self.model = model
        self.data = model.createData()
        if model.joints[1].shortname() != "JointModelFreeFlyer":
            raise ModelError(f"{desc.path}: the chassis must be the root free-flyer (got {model.joints[1].shortname()})")
        names = list(model.names)

        def idx_v(joint: str) -> int:
            if joint not in names:
                raise ModelError(f"{desc.path}: joint {joint} not in the Pinocchio model")
            return model.idx_vs[names.index(joint)]

        def idx_q(joint: str) -> int:
            return model.idx_qs[names.index(joint)]

        self._iv_steer = [idx_v(j) for j in desc.steer_joints]
        self._iq_steer = [idx_q(j) for j in desc.steer_joints]
        self._iv_arm = [idx_v(j) for j in desc.arm_joints]
        self._iq_arm = [idx_q(j) for j in desc.arm_joints]
        self._iv_wheel = [idx_v(w.joint) for w in desc.wheels]
        self._iq_wheel = [idx_q(w.joint) for w in desc.wheels]
        self.E_act = np.zeros((model.nv, len(desc.actuator_joints)))
        for a, j in enumerate(desc.actuator_joints):
            self.E_act[idx_v(j), a] = 1.0
        self.D_full = np.diag(model.damping)
        self.p = desc.p
        self._q0 = pin.neutral(model)
        self._il = np.tril_indices(model.nv, -1)
        # (2,0), (3,0): S, hence D_a and B_a, are constant and Ṡ = 0; cache them.
        self._S_const = self.S(np.zeros(0)) if desc.platform.s == 0 else None
        if self._S_const is not None:
            St = self._S_const.T
            self._D_a_const = St @ self.D_full @ self._S_const
            self._B_a_const = St @ self.E_act

    # -- velocity basis -----------------------------------------------------------------------------
    def S(self, gamma: np.ndarray) -> np.ndarray:
        """S(γ) ∈ R^{nv×p}: q̇_full = S v (accepts complex γ for complex-step derivatives)."""
        desc = self.desc
        m, s = desc.platform.m, desc.platform.s
        dtype = np.result_type(gamma, float)
        Q = desc.platform.Q(gamma, desc.params)
        b = desc.platform.b(gamma, desc.params)
        Sm = np.zeros((self.model.nv, self.p), dtype=dtype)
        Sm[0:2, 0:m] = Q
        Sm[5, 0:m] = b
        for k, iv in enumerate(self._iv_steer):
            Sm[iv, m + k] = 1.0
        for w, iv in zip(desc.wheels, self._iv_wheel):
            f = np.asarray(w.forward, dtype=dtype)
            if w.steer >= 0:
                c, sn = np.cos(gamma[w.steer]), np.sin(gamma[w.steer])
                f = np.array([c * f[0] - sn * f[1], sn * f[0] + c * f[1]])
            cx, cy = w.center
            # wheel-centre velocity (chassis frame) per unit η: Q + (ẑ × c_w) bᵀ
            vel = Q + np.outer(np.array([-cy, cx]), b)
            Sm[iv, 0:m] = (f @ vel) / w.radius
        for k, iv in enumerate(self._iv_arm):
            Sm[iv, m + s + k] = 1.0
        return Sm

    def Sdot_v(self, gamma: np.ndarray, gamma_dot: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Ṡ v = Σ_k ∂S/∂γ_k γ̇_k v (exact, by complex step)."""
        if not len(gamma):
            return np.zeros(self.model.nv)
        dS = _complex_step(self.S, gamma)
        return np.einsum("kij,k,j->i", dS, gamma_dot, v)

    def q_full(self, q: np.ndarray, wheel_angles: np.ndarray | None = None) -> np.ndarray:
        """Pinocchio configuration from the controller's q = [x, y, φ, γ, q_r]."""
        s = self.desc.platform.s
        qf = self._q0.copy()
        qf[0:3] = (q[0], q[1], self.desc.chassis_height)
        qf[3:7] = (0.0, 0.0, np.sin(q[2] / 2.0), np.cos(q[2] / 2.0))  # x y z w
        for k, iq in enumerate(self._iq_steer):
            qf[iq] = q[3 + k]
        for k, iq in enumerate(self._iq_arm):
            qf[iq] = q[3 + s + k]
        if wheel_angles is not None:
            for k, iq in enumerate(self._iq_wheel):
                qf[iq] = wheel_angles[k]
        return qf

    # -- dynamics -----------------------------------------------------------------------------------
    def mass_matrix_full(self, qf: np.ndarray) -> np.ndarray:
        """Joint-space mass matrix of the unconstrained multibody (symmetrised CRBA)."""
        M = np.array(self._pin.crba(self.model, self.data, qf))  # CRBA fills the upper triangle
        M[self._il] = M.T[self._il]
        return M

    def terms(self, q: np.ndarray, v: np.ndarray) -> DynamicsTerms:
        """M_a, C_a v, D_a, B_a of (3)-(5) at (q, v)."""
        qf = self.q_full(q)
        M = self.mass_matrix_full(qf)
        if self._S_const is not None:
            Sm = self._S_const
            nle = self._pin.nonLinearEffects(self.model, self.data, qf, Sm @ v)
            return DynamicsTerms(M_a=Sm.T @ M @ Sm, n_a=Sm.T @ nle, D_a=self._D_a_const, B_a=self._B_a_const)
        s, m = self.desc.platform.s, self.desc.platform.m
        gamma = q[3:3 + s]
        Sm = self.S(gamma)
        nle = self._pin.nonLinearEffects(self.model, self.data, qf, Sm @ v)
        Sdv = self.Sdot_v(gamma, v[m:m + s], v)
        St = Sm.T
        return DynamicsTerms(M_a=St @ M @ Sm, n_a=St @ (M @ Sdv + nle), D_a=St @ self.D_full @ Sm, B_a=St @ self.E_act)

    def wheel_rates(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Spin rates [rad/s] of the wheels (description order) for pseudo-velocity v."""
        Sm = self._S_const if self._S_const is not None else self.S(q[3:3 + self.desc.platform.s])
        return Sm[self._iv_wheel] @ v

    def forward(self, q: np.ndarray, v: np.ndarray, tau_a: np.ndarray, tau_da: np.ndarray) -> np.ndarray:
        """v̇ from (3): M_a v̇ = B_a τ_a − C_a v − D_a v − τ_da."""
        T = self.terms(q, v)
        return np.linalg.solve(T.M_a, T.B_a @ tau_a - T.n_a - T.D_a @ v - tau_da)
