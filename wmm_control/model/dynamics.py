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

For s = 0 (types (2,0), (3,0)) S is constant and Ṡ = 0: D_a, B_a are cached, and Sᵀ M S, Sᵀ nle and the
solve of (3) are one compiled kernel each (:func:`_reduce_s0`, :func:`_forward_s0`) on Pinocchio's output.

Model (constant) and data (scratch) are kept apart as in Pinocchio. ``scale`` multiplies every mass, inertia,
armature and damping: the designer's guess D̂ of (26) is this computation with ``model.nominal_scale``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit

from wmm_control.errors import ModelError
from wmm_control.model.description import RobotDescription
from wmm_control.model.platform import _complex_step

__all__ = ["ReducedDynamics", "DynamicsTerms", "build_pinocchio", "scaled_pinocchio"]


@dataclass
class DynamicsTerms:
    """M_a (p×p) [kg, kg m, kg m²], n_a = C_a v (p), D_a (p×p), B_a (p×p) at one (q, v)."""

    M_a: np.ndarray
    n_a: np.ndarray
    D_a: np.ndarray
    B_a: np.ndarray


@njit(cache=True)
def _reduce_s0(M, S, M_a):
    """M_a = Sᵀ M S (5) into M_a, reading only the upper triangle of M (what CRBA fills); S is the constant
    basis for s = 0, or S(γ) at the current γ."""
    nv, p = S.shape
    MS = np.zeros((nv, p))
    for k in range(nv):
        for l in range(nv):
            Mkl = M[k, l] if k <= l else M[l, k]
            for j in range(p):
                MS[k, j] += Mkl * S[l, j]
    for i in range(p):
        for j in range(p):
            acc = 0.0
            for k in range(nv):
                acc += S[k, i] * MS[k, j]
            M_a[i, j] = acc


@njit(cache=True)
def _forward_s0(M, nle, S, D_a, B_a, v, tau_a, tau_da, v_dot):
    """v̇ of (3) for s = 0 into v_dot: M_a v̇ = B_a τ_a − Sᵀ nle − D_a v − τ_da, M_a = Sᵀ M S."""
    p = S.shape[1]
    M_a = np.empty((p, p))
    _reduce_s0(M, S, M_a)
    rhs = B_a @ tau_a - S.T @ nle - D_a @ v - tau_da
    v_dot[:] = np.linalg.solve(M_a, rhs)


@njit(cache=True)
def _fill_q_full(q, s, z, iq_steer, iq_arm, qf):
    """Pinocchio configuration from q = [x, y, φ, γ, q_r] into qf (wheel entries left as they are)."""
    qf[0], qf[1], qf[2] = q[0], q[1], z
    qf[3], qf[4], qf[5], qf[6] = 0.0, 0.0, math.sin(q[2] / 2.0), math.cos(q[2] / 2.0)  # x y z w
    for k in range(iq_steer.size):
        qf[iq_steer[k]] = q[3 + k]
    for k in range(iq_arm.size):
        qf[iq_arm[k]] = q[3 + s + k]


def build_pinocchio(path: Path):
    """Pinocchio's model of the MJCF robot file ``path`` (ModelError when it cannot read it)."""
    import pinocchio as pin

    try:
        return pin.buildModelFromMJCF(str(path))
    except Exception as err:
        raise ModelError(f"Pinocchio cannot read {path}: {err}") from err


def scaled_pinocchio(model, scale: float):
    """A copy of ``model`` with every mass, inertia, armature and damping × ``scale`` (the designer's guess D̂ of
    (26) with ``model.nominal_scale``)."""
    import pinocchio as pin

    model = model.copy()
    for i in range(1, model.njoints):
        I = model.inertias[i]
        model.inertias[i] = pin.Inertia(I.mass * scale, I.lever.copy(), I.inertia * scale)
    model.damping = model.damping * scale
    model.armature = model.armature * scale  # rotor inertia reflected through the gears
    return model


class ReducedDynamics:
    """M_a, C_a v, D_a, B_a (5) for one robot description."""

    def __init__(self, desc: RobotDescription, scale: float = 1.0, *, model=None):
        """``model``: Pinocchio's model of ``desc``'s file already scaled by ``scale`` (constant, shared:
        :meth:`wmm_control.model.loaded.LoadedRobot.pinocchio`); None builds it from the file here."""
        import pinocchio as pin

        if not scale > 0:
            raise ModelError(f"dynamics scale must be > 0, got {scale}")
        self.desc = desc
        self.scale = float(scale)
        if model is None:
            model = scaled_pinocchio(build_pinocchio(desc.path), self.scale)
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
        self._qf = self._q0.copy()  # scratch configuration (wheel angles at their neutral value)
        self._iq_steer_a = np.array(self._iq_steer, dtype=np.int64)
        self._iq_arm_a = np.array(self._iq_arm, dtype=np.int64)
        self._z = float(desc.chassis_height)

    @property
    def B_a_const(self) -> np.ndarray | None:
        """B_a (5) when it is constant (s = 0), else None."""
        return self._B_a_const if self._S_const is not None else None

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
    def _q_full_scratch(self, q: np.ndarray) -> np.ndarray:
        """q_full(q) in the scratch array (overwritten by the next call)."""
        _fill_q_full(q, self.desc.platform.s, self._z, self._iq_steer_a, self._iq_arm_a, self._qf)
        return self._qf

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M_a(q) = Sᵀ M S of (5) alone."""
        return self.mass_and_input(q)[0]

    def input_matrix(self, q: np.ndarray) -> np.ndarray:
        """B_a(q) = Sᵀ E_act of (5) alone (constant, and cached, for s = 0)."""
        return self._B_a_const if self._S_const is not None else self.mass_and_input(q)[1]

    def mass_and_input(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M_a(q), B_a(q)) of (5): what D̂ = J M̂_a⁻¹ B̂_a of (26) needs, without C_a v and D_a."""
        if self._S_const is not None:
            Sm, B_a = self._S_const, self._B_a_const
        else:
            Sm = self.S(q[3:3 + self.desc.platform.s])
            B_a = Sm.T @ self.E_act
        M_a = np.empty((self.p, self.p))
        _reduce_s0(self._pin.crba(self.model, self.data, self._q_full_scratch(q)), Sm, M_a)
        return M_a, B_a

    def mass_matrix_full(self, qf: np.ndarray) -> np.ndarray:
        """Joint-space mass matrix of the unconstrained multibody (symmetrised CRBA)."""
        M = np.array(self._pin.crba(self.model, self.data, qf))  # CRBA fills the upper triangle
        M[self._il] = M.T[self._il]
        return M

    def terms(self, q: np.ndarray, v: np.ndarray) -> DynamicsTerms:
        """M_a, C_a v, D_a, B_a of (3)-(5) at (q, v)."""
        if self._S_const is not None:
            Sm, pin = self._S_const, self._pin
            qf = self._q_full_scratch(q)
            M_a = np.empty((self.p, self.p))
            _reduce_s0(pin.crba(self.model, self.data, qf), Sm, M_a)
            nle = pin.nonLinearEffects(self.model, self.data, qf, Sm @ v)
            return DynamicsTerms(M_a=M_a, n_a=Sm.T @ nle, D_a=self._D_a_const, B_a=self._B_a_const)
        qf = self.q_full(q)
        M = self.mass_matrix_full(qf)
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

    def forward(self, q: np.ndarray, v: np.ndarray, tau_a: np.ndarray, tau_da: np.ndarray, *,
                out: np.ndarray | None = None) -> np.ndarray:
        """v̇ from (3): M_a v̇ = B_a τ_a − C_a v − D_a v − τ_da (into ``out`` when given, which is returned)."""
        if self._S_const is not None:
            Sm, pin = self._S_const, self._pin
            qf = self._q_full_scratch(q)
            M = pin.crba(self.model, self.data, qf)
            nle = pin.nonLinearEffects(self.model, self.data, qf, Sm @ v)
            v_dot = np.empty(self.p) if out is None else out
            _forward_s0(M, nle, Sm, self._D_a_const, self._B_a_const, v, tau_a, tau_da, v_dot)
            return v_dot
        T = self.terms(q, v)
        v_dot = np.linalg.solve(T.M_a, T.B_a @ tau_a - T.n_a - T.D_a @ v - tau_da)
        if out is not None:
            out[:] = v_dot
            return out
        return v_dot
