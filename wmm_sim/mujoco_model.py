r"""The MuJoCo side of the robot file: compile it for the plant, and map its coordinates to the controller's.

One robot file (MJCF) is simulated by MuJoCo and read by Pinocchio (:mod:`wmm_control.model.dynamics`).
This module sets the compiled model (:mod:`wmm_control.model.loaded`: the file is parsed once) up with the sim's own settings (physics step, actuator limits, the unmodelled payload)
and holds the index maps between MuJoCo's generalized coordinates and the controller's.

Frames and coordinates (world z up; chassis body origin = P_o, body x forward, y left):

- MuJoCo ``qpos`` of the chassis free joint: [p (world, m), quaternion (w, x, y, z)]; ``qvel``:
  [ṗ in the **world** frame (m/s), ω in the **body** frame (rad/s)]; hinge joints: angle [rad], rate [rad/s].
- Pinocchio's free-flyer (the controller's model): ``q_full`` = [p, quaternion (x, y, z, w)], ``v_full`` =
  [ṗ in the **body** frame, ω in the body frame], joints in Pinocchio's order (matched here by name).

Hence ``qvel = T P v_full`` with P the dof permutation and T = blockdiag(R, I) (R: body → world), and the
joint-space mass matrices satisfy :math:`M_{pin} = P^T T^T M_{mj} T P` (same kinetic energy).

The controller's η is not a MuJoCo coordinate: the chassis is free, so its planar twist ξ = [u_x, u_y, φ̇]
(u: body-frame velocity of P_o) has 3 entries and η ∈ R^m only m. :class:`TwistProjection` maps ξ to η by
the no-slip least-squares projection onto the type's basis A(γ) = [Q(γ); bᵀ(γ)] of (8).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from wmm_control.errors import ConfigError, ModelError
from wmm_control.model.description import RobotDescription
from wmm_control.model.loaded import LoadedRobot, load_robot

__all__ = ["MujocoIndex", "TwistProjection", "compile_model", "pinocchio_maps", "qpos_from_pinocchio", "velocity_map",
           "PAYLOAD_BODY"]

PAYLOAD_BODY = "wmm_payload"


def compile_model(robot: LoadedRobot | RobotDescription, *, physics_dt: float, payload_mass: float,
                  tau_max: np.ndarray):
    """The robot's MuJoCo model set up for simulation: a copy of the one the LoadedRobot compiled (with a payload,
    compiled from a copy of its spec), never the file parsed again.

    Parameters
    ----------
    robot:
        The loaded robot (a RobotDescription: its file is loaded now).
    physics_dt:
        MuJoCo's timestep [s] (sim parameter ``physics_dt``); overrides the file's ``<option timestep>``.
    payload_mass:
        ``payload.mass`` [kg]: a point mass (zero rotational inertia) added at the end-effector site, welded
        to the last arm link. The controller's model (Pinocchio, from the unmodified file) does not know it.
    tau_max:
        Per actuator |τ| limit [N m] (robot-file actuator order): becomes each motor's ctrlrange.
    """
    loaded = load_robot(robot)
    desc = loaded.description
    if payload_mass > 0.0:
        spec = loaded.spec.copy()
        spec.option.timestep = float(physics_dt)
        ee_body = _end_effector_body(spec, desc)
        site = ee_body.sites[0]
        ee_body.add_body(name=PAYLOAD_BODY, pos=np.array(site.pos, dtype=float), ipos=[0.0, 0.0, 0.0],
                         mass=float(payload_mass), inertia=[0.0, 0.0, 0.0], explicitinertial=True)
        try:
            model = spec.compile()
        except Exception as err:
            raise ModelError(f"robot file {desc.path}: MuJoCo cannot compile it for the plant: {err}") from err
    else:  # byte for byte the model the spec compiles with this timestep
        model = copy.deepcopy(loaded.mj_model)
        model.opt.timestep = float(physics_dt)
    if model.nu != len(tau_max):
        raise ModelError(f"robot file {desc.path}: {model.nu} actuators, expected {len(tau_max)}")
    model.actuator_ctrllimited[:] = 1
    model.actuator_ctrlrange[:, 0] = -np.asarray(tau_max, dtype=float)
    model.actuator_ctrlrange[:, 1] = np.asarray(tau_max, dtype=float)
    return model


def _end_effector_body(spec, desc: RobotDescription):
    """The spec body of the last arm joint (which carries the end-effector site, see description.py)."""
    joint = spec.joint(desc.arm_joints[-1])
    body = joint.parent if joint is not None else None
    if body is None or not body.sites:
        raise ConfigError(f"payload.mass: robot file {desc.path} has no end-effector site on the last arm body")
    return body


@dataclass(frozen=True)
class MujocoIndex:
    """Addresses in MuJoCo's qpos / qvel of the controller's coordinates, and fixed chassis-frame geometry.

    Attributes
    ----------
    free_q, free_v:
        qpos / qvel address of the chassis free joint.
    steer_q, steer_v:
        qpos / qvel addresses of the steering joints γ (description order; empty for s = 0).
    arm_q, arm_v:
        qpos / qvel addresses of the arm joints q_r (description order).
    wheel_q, wheel_v:
        qpos / qvel addresses of the wheel spin joints (description order).
    act_v:
        qvel (= qfrc_applied) address of each actuator's joint, robot-file actuator order.
    wheel_center:
        (n_wheels, 3) wheel centres in the chassis frame [m].
    chassis_body:
        MuJoCo body id of the chassis.
    """

    free_q: int
    free_v: int
    steer_q: tuple[int, ...]
    steer_v: tuple[int, ...]
    arm_q: tuple[int, ...]
    arm_v: tuple[int, ...]
    wheel_q: tuple[int, ...]
    wheel_v: tuple[int, ...]
    act_v: tuple[int, ...]
    wheel_center: np.ndarray
    chassis_body: int

    def write_pose(self, data, q: np.ndarray, *, z: float, tilt: np.ndarray, wheel_angles=None) -> None:
        """qpos at the controller's q = [x, y, φ, γ, q_r]: P_o = (x, y, z), orientation yaw(φ) ⊗ tilt, γ, q_r; the
        wheel spin angles given (default 0)."""
        import mujoco

        fq, s = self.free_q, len(self.steer_q)
        data.qpos[fq:fq + 3] = (q[0], q[1], z)
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, np.array([math.cos(q[2] / 2), 0.0, 0.0, math.sin(q[2] / 2)]), tilt)
        data.qpos[fq + 3:fq + 7] = quat
        data.qpos[list(self.steer_q)] = q[3:3 + s]
        data.qpos[list(self.arm_q)] = q[3 + s:]
        data.qpos[list(self.wheel_q)] = 0.0 if wheel_angles is None else wheel_angles

    @classmethod
    def build(cls, model, desc: RobotDescription) -> "MujocoIndex":
        """Read the addresses by joint name (a missing joint is a ModelError)."""
        import mujoco

        def joint(name: str) -> int:
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if j < 0:
                raise ModelError(f"{desc.path}: joint {name} not in the MuJoCo model")
            return j

        free = [j for j in range(model.njnt) if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE)]
        if len(free) != 1:
            raise ModelError(f"{desc.path}: expected one free joint (the chassis), found {len(free)}")
        steer = [joint(n) for n in desc.steer_joints]
        arm = [joint(n) for n in desc.arm_joints]
        wheels = [joint(w.joint) for w in desc.wheels]
        acts = [joint(n) for n in desc.actuator_joints]
        chassis = int(model.jnt_bodyid[free[0]])
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)  # reference pose: chassis at qpos0 (identity orientation)
        R0 = data.xmat[chassis].reshape(3, 3)
        centers = np.array([R0.T @ (data.xpos[model.jnt_bodyid[j]] - data.xpos[chassis]) for j in wheels])
        return cls(free_q=int(model.jnt_qposadr[free[0]]), free_v=int(model.jnt_dofadr[free[0]]),
                   steer_q=tuple(int(model.jnt_qposadr[j]) for j in steer),
                   steer_v=tuple(int(model.jnt_dofadr[j]) for j in steer),
                   arm_q=tuple(int(model.jnt_qposadr[j]) for j in arm),
                   arm_v=tuple(int(model.jnt_dofadr[j]) for j in arm),
                   wheel_q=tuple(int(model.jnt_qposadr[j]) for j in wheels),
                   wheel_v=tuple(int(model.jnt_dofadr[j]) for j in wheels),
                   act_v=tuple(int(model.jnt_dofadr[j]) for j in acts),
                   wheel_center=centers, chassis_body=chassis)


def pinocchio_maps(model, pin_model) -> tuple[np.ndarray, np.ndarray]:
    """Index maps Pinocchio → MuJoCo: (qpos index of each Pinocchio q entry beyond the free-flyer,
    qvel index of each Pinocchio v entry); matched by joint name, free-flyer first.

    Returns
    -------
    iq:
        ``qpos[iq[k]] = q_full[k]`` for the hinge entries k ≥ 7 (entries 0..6 are the free-flyer; −1 there).
    iv:
        ``P`` as an index array: qvel dof ``iv[k]`` is Pinocchio's velocity entry k.
    """
    import mujoco

    iq = -np.ones(pin_model.nq, dtype=int)
    iv = -np.ones(pin_model.nv, dtype=int)
    iv[0:6] = np.arange(6)
    names = list(pin_model.names)
    for j in range(model.njnt):
        if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE):
            continue
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        if name not in names:
            raise ModelError(f"joint {name} is in the MuJoCo model but not in Pinocchio's")
        pj = names.index(name)
        iq[pin_model.idx_qs[pj]] = model.jnt_qposadr[j]
        iv[pin_model.idx_vs[pj]] = model.jnt_dofadr[j]
    return iq, iv


def qpos_from_pinocchio(q_full: np.ndarray, iq: np.ndarray, nq: int) -> np.ndarray:
    """MuJoCo qpos of a Pinocchio configuration (quaternion x y z w → w x y z)."""
    qpos = np.zeros(nq)
    qpos[0:3] = q_full[0:3]
    qpos[3] = q_full[6]
    qpos[4:7] = q_full[3:6]
    for k in range(7, len(q_full)):
        qpos[iq[k]] = q_full[k]
    return qpos


def velocity_map(R: np.ndarray, iv: np.ndarray, nv: int) -> np.ndarray:
    """The matrix T P with qvel = T P v_full (Pinocchio free-flyer velocity is body-frame, MuJoCo's linear
    part world-frame; R: chassis body → world)."""
    TP = np.zeros((nv, len(iv)))
    TP[iv, np.arange(len(iv))] = 1.0
    TP[0:3, 0:3] = R
    return TP


class TwistProjection:
    r"""η from the chassis twist: the no-slip least-squares projection onto the type's basis (8).

    Without slip the planar twist ξ = [u_x, u_y, φ̇] of the chassis (u [m/s]: velocity of P_o in the chassis
    frame, φ̇ [rad/s]: yaw rate) lies in the range of A(γ) = [Q(γ); bᵀ(γ)] ∈ R^{3×m}: ξ = A(γ) η. MuJoCo's wheels
    slip a little, so ξ is in general not in that range; the read-out takes the η whose rigid motion best
    matches the measured one at the wheel centres c_w (the points where the no-slip constraints act):

    .. math::
       \eta = \arg\min_\eta \sum_w \lVert W_w (\xi - A(\gamma)\eta) \rVert^2
             = (A^T G A)^{-1} A^T G\, \xi =: P(\gamma)\, \xi,
       \qquad W_w = \begin{bmatrix} 1 & 0 & -c_{w,y} \\ 0 & 1 & c_{w,x} \end{bmatrix},
       \quad G = \sum_w W_w^T W_w,

    i.e. the least-squares fit in the metric of the wheel-centre velocities [m/s] (consistent units; G is
    positive definite for two or more distinct wheel centres). P(γ) A(γ) = I, so a no-slip twist reads back
    exactly (ξ = A η ⇒ P ξ = η) whatever the metric. For (2,0) and (3,0) P is constant (for (2,0): η = [u_x, φ̇],
    the lateral slip u_y drops out); for the steered types it depends on γ and is evaluated at the measured γ.
    """

    def __init__(self, desc: RobotDescription):
        self._platform, self._params = desc.platform, desc.params
        G = np.zeros((3, 3))
        for w in desc.wheels:
            cx, cy = w.center
            W = np.array([[1.0, 0.0, -cy], [0.0, 1.0, cx]])
            G += W.T @ W
        if np.linalg.cond(G) > 1e12:
            raise ModelError(f"{desc.path}: the wheel centres do not fix a planar twist (need two distinct ones)")
        self.G = G
        self._G_rows = G.tolist()
        self.m, self.s = desc.platform.m, desc.platform.s
        self._P_const = None
        if self.s == 0:
            self._P_const = self.P(np.zeros(0))

    def A(self, gamma: np.ndarray) -> np.ndarray:
        """A(γ) = [Q(γ); bᵀ(γ)] (3×m): ξ = A η without slip (accepts complex γ)."""
        return np.vstack([self._platform.Q(gamma, self._params), self._platform.b(gamma, self._params)])

    def P(self, gamma: np.ndarray) -> np.ndarray:
        """P(γ) = (AᵀGA)⁻¹AᵀG (m×3), a left inverse of A(γ) (accepts complex γ)."""
        if self._P_const is not None:
            return self._P_const
        A = self.A(gamma)
        AtG = A.T @ self.G
        return np.linalg.solve(AtG @ A, AtG)

    def rows(self, A: list[list[float]]) -> list[list[float]]:
        """P = (AᵀGA)⁻¹AᵀG as nested lists from A(γ) as nested lists (3×m): the read-out's fast path for
        m ≤ 2 (plain floats, no array overhead); the same numbers as :meth:`P` to rounding."""
        G, m = self._G_rows, len(A[0])
        AtG = [[A[0][i] * G[0][j] + A[1][i] * G[1][j] + A[2][i] * G[2][j] for j in range(3)] for i in range(m)]
        N = [[AtG[i][0] * A[0][j] + AtG[i][1] * A[1][j] + AtG[i][2] * A[2][j] for j in range(m)] for i in range(m)]
        if m == 1:
            return [[x / N[0][0] for x in AtG[0]]]
        if m == 2:
            det = N[0][0] * N[1][1] - N[0][1] * N[1][0]
            inv = ((N[1][1] / det, -N[0][1] / det), (-N[1][0] / det, N[0][0] / det))
            return [[inv[i][0] * AtG[0][j] + inv[i][1] * AtG[1][j] for j in range(3)] for i in range(2)]
        return np.linalg.solve(np.array(N), np.array(AtG)).tolist()

    def dP(self, gamma: np.ndarray) -> np.ndarray:
        """∂P/∂γ_k stacked as (s, m, 3) (complex step, exact to rounding)."""
        from wmm_control.model.platform import _complex_step

        return _complex_step(self.P, np.asarray(gamma, dtype=float))
