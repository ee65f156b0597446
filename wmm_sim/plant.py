r"""MuJoCo plant: the robot file simulated with contacts, behind the same contract as the ideal plant.

The chassis is a free body on a plane; the wheels roll on it through frictional contact (no kinematic
constraint: the no-slip assumption of (1)-(2) holds only as well as friction makes it hold, see
``extra_metrics()``); casters are frictionless spheres; steering and arm joints are hinges. A Swedish (omni)
wheel touches the floor through an anisotropic-friction contact pair (friction along its rolling direction,
none along its axle: ideal free rollers, see the robot files). Motors: one ``<motor>`` per actuator,
ctrlrange ±``limits.torque``. Every type (m, s) whose robot file is marked ``wmm_mujoco`` runs here.

Read-out, in the controller's coordinates (:mod:`wmm_control.model.kinematics`), after every control period:

- q = [x, y, φ, γ, q_r]: (x, y) [m] the world position of P_o (chassis body origin, at wheel-centre height),
  φ [rad] the chassis yaw (Z-Y-X Euler, kept continuous: not wrapped to ±π), γ [rad] the steering joint
  angles (``steer_*``, file order), q_r [rad] the arm joint angles;
- v = [η, γ̇, q̇_r]: η = P(γ) ξ, the no-slip least-squares projection
  (:class:`wmm_sim.mujoco_model.TwistProjection`) of the chassis twist ξ = [u_x, u_y, φ̇] (u [m/s] the
  velocity of P_o in the chassis frame, φ̇ [rad/s] the yaw rate) onto the type's basis A(γ) = [Q(γ); bᵀ(γ)]
  of (8); exact (P A = I) when the wheels do not slip. For (2,0): η = [v, ω], v = u_x the forward speed of
  P_o, ω = φ̇. γ̇, q̇_r [rad/s] are the steering and arm joint rates;
- wheel_angles [rad]: wheel spin angles, description order, 0 at reset.

Timing: MuJoCo steps ``physics_dt`` (the model's timestep is set from it); one ``step(tau)`` holds τ for
``dt = n_sub · physics_dt`` (a dt that is not a whole multiple is refused, as dm_control does).

The paper's disturbance τ_da (4) acts in pseudo-velocity space as in (3): M_a v̇ = B_a τ_a − … − τ_da.
Generalized forces f on the actuated joints enter (3) as B_a f (B_a(γ) = S(γ)ᵀ E_act), so the plant applies

.. math::  f_{act} = -B_a^{-1}(\gamma)\, \tau_{da}(t, v)

through ``qfrc_applied``, re-evaluated at every physics step from the current (t, γ, v). B_a is the plant
robot's (constant for s = 0). τ_a is saturated to ±limits.torque; τ_da is not (it is external).
"""

from __future__ import annotations

import math

import numpy as np

from wmm_control.errors import ConfigError, ModelError, PlantError
from wmm_control.model.robot import build_robot
from wmm_sim.disturbance import Disturbance
from wmm_sim.mujoco_model import MujocoIndex, TwistProjection, compile_model

__all__ = ["MujocoPlant", "SETTLE_S"]

SETTLE_S = 0.3  # [s] of zero-torque physics before t = 0, so the wheels and casters rest on the floor
_TWO_PI = 2.0 * math.pi


class MujocoPlant:
    """Plant contract: ``reset()``, ``step(tau) -> tau_applied``, ``t``, ``q``, ``v``, ``wheel_angles``, ``dt``,
    ``robot`` (the true model, without the payload), ``name``, ``tau_max``, ``extra_metrics()``.

    Parameters
    ----------
    sim_params:
        The sim node's flat parameters (``dt``, ``physics_dt``, ``model.description``, ``q0``,
        ``limits.torque``, ``disturbance.*``, ``payload.mass``).
    """

    name = "mujoco"

    def __init__(self, sim_params: dict):
        import mujoco

        self._mj = mujoco
        desc_path = sim_params["model.description"]
        robot = build_robot(desc_path, [0.0] * _n_arm(desc_path))  # θ_d does not matter for the plant
        desc = robot.desc
        self.robot = robot
        self.dt = float(sim_params["dt"])
        self.physics_dt = float(sim_params["physics_dt"])
        n_sub = round(self.dt / self.physics_dt)
        if n_sub < 1 or abs(n_sub * self.physics_dt - self.dt) > 1e-9 * self.dt:
            raise ConfigError(f"wmm_sim: dt = {self.dt} s must be a whole multiple of physics_dt = "
                              f"{self.physics_dt} s (got dt/physics_dt = {self.dt / self.physics_dt:.6g})")
        self.n_sub = int(n_sub)
        self.tau_max = np.minimum(float(sim_params["limits.torque"]), np.asarray(desc.ctrl_limit, dtype=float))
        self.disturbance = Disturbance.from_params(sim_params)
        q0 = np.asarray(sim_params["q0"], dtype=float)
        if q0.shape != (desc.nq,):
            raise ConfigError(f"q0: expected {desc.nq} values {desc.q_names()}, got {q0.size}")
        self.q0 = q0
        self.payload_mass = float(sim_params.get("payload.mass", 0.0))
        if not self.payload_mass >= 0.0:
            raise ConfigError(f"payload.mass: expected >= 0 kg, got {self.payload_mass}")

        self.model = compile_model(desc, physics_dt=self.physics_dt, payload_mass=self.payload_mass,
                                   tau_max=self.tau_max)
        self.data = mujoco.MjData(self.model)
        self.index = idx = MujocoIndex.build(self.model, desc)
        p, self._m, self._s = desc.p, desc.platform.m, desc.platform.s

        # η = P(γ) [u_x, u_y, φ̇] (exact when there is no slip) and τ_da → joint forces (3): f_act = −B_a⁻¹(γ) τ_da.
        # Both constant for s = 0; for s > 0 evaluated from one Q(γ), b(γ) per state (see _gamma_maps).
        self.projection = TwistProjection(desc)
        self._B_a_wheels = [(a, w) for a, j in enumerate(desc.actuator_joints) for w in desc.wheels if w.joint == j]
        self._B_a_units = np.array(robot.dynamics.S(np.zeros(self._s)).T @ robot.dynamics.E_act)  # steer / arm entries
        for a, _ in self._B_a_wheels:
            self._B_a_units[:, a] = 0.0
        self._maps_key, self._maps = None, None
        B_a = self.B_a(q0[3:3 + self._s])
        if np.linalg.cond(B_a) > 1e12:
            raise ModelError(f"{desc.path}: B_a is singular at q0; the disturbance cannot be mapped to the actuators")
        self._maps_const = None
        if self._s == 0:
            self._maps_const = (self.projection.P(np.zeros(0)).tolist(), -np.linalg.inv(B_a))
        self._fq, self._fv = idx.free_q, idx.free_v
        self._steer_q, self._steer_v = list(idx.steer_q), list(idx.steer_v)
        self._arm_q, self._arm_v = list(idx.arm_q), list(idx.arm_v)
        self._wheel_q, self._wheel_v = list(idx.wheel_q), list(idx.wheel_v)
        self._act_v = np.array(idx.act_v)
        # per wheel: centre (chassis frame), heading f at γ = 0, steering index or -1, radius, omni
        self._wheels = [(tuple(c), tuple(w.forward), w.steer, w.radius, w.omni)
                        for c, w in zip(idx.wheel_center.tolist(), desc.wheels)]
        self._zero_p = np.zeros(p)
        self._neg_tau_max = -self.tau_max

        self._warnings = self.data.warning.number  # a view: MuJoCo's warning counters
        self._settle()
        self._state_size = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_INTEGRATION)
        self._state0 = np.empty(self._state_size)
        mujoco.mj_getState(self.model, self.data, self._state0, mujoco.mjtState.mjSTATE_INTEGRATION)
        self.reset()

    # -- start-up -----------------------------------------------------------------------------------
    def _settle(self) -> None:
        """Rest the robot on its wheels and casters at q0, deterministically.

        Zero-torque physics for SETTLE_S from the robot file's wheel-centre height; then the planar
        coordinates (x, y, φ, γ, q_r) are put back to q0 exactly, wheel angles and velocities to zero, time to 0.
        The settled height and tilt (contact penetration, a few µm and µrad) are kept, in ``_z`` / ``_tilt``.
        """
        mj, model, data, q0 = self._mj, self.model, self.data, self.q0
        mj.mj_resetData(model, data)
        self._write_pose(q0, z=self.robot.desc.chassis_height, tilt=np.array([1.0, 0.0, 0.0, 0.0]))
        mj.mj_step(model, data, max(1, int(round(SETTLE_S / self.physics_dt))))
        self._check_warnings("while settling on the floor before t = 0")
        fq = self._fq
        quat = data.qpos[fq + 3:fq + 7].copy()
        yaw = _yaw_of(quat)
        tilt = np.empty(4)
        mj.mju_mulQuat(tilt, np.array([math.cos(-yaw / 2), 0.0, 0.0, math.sin(-yaw / 2)]), quat)
        self._z, self._tilt = float(data.qpos[fq + 2]), tilt
        self._write_pose(q0, z=self._z, tilt=tilt)
        data.qvel[:] = 0.0
        data.qacc[:] = 0.0
        data.time = 0.0
        mj.mj_forward(model, data)

    def _write_pose(self, q: np.ndarray, *, z: float, tilt: np.ndarray) -> None:
        """qpos at the controller's q: P_o = (x, y, z), orientation yaw(φ) ⊗ tilt, γ, q_r, wheels = 0."""
        data, fq, s = self.data, self._fq, self._s
        data.qpos[fq:fq + 3] = (q[0], q[1], z)
        quat = np.empty(4)
        self._mj.mju_mulQuat(quat, np.array([math.cos(q[2] / 2), 0.0, 0.0, math.sin(q[2] / 2)]), tilt)
        data.qpos[fq + 3:fq + 7] = quat
        data.qpos[self._steer_q] = q[3:3 + s]
        data.qpos[self._arm_q] = q[3 + s:]
        data.qpos[self._wheel_q] = 0.0

    def reset(self, *, q: np.ndarray | None = None, v: np.ndarray | None = None) -> None:
        """Back to the settled start at t = 0 (bitwise the same state every time; MuJoCo warnings cleared).

        ``q`` (default q0) places the robot at another pose [x, y, φ, γ, q_r] with the settled height and tilt;
        ``v`` (default 0) gives it the rolling velocity v = [η, γ̇, q̇_r] with no slip (wheel rates from S(γ)).
        """
        mj, model, data = self._mj, self.model, self.data
        mj.mj_setState(model, data, self._state0, mj.mjtState.mjSTATE_INTEGRATION)
        if q is not None or v is not None:
            q = self.q0 if q is None else np.asarray(q, dtype=float)
            v = self._zero_p if v is None else np.asarray(v, dtype=float)
            self._write_pose(q, z=self._z, tilt=self._tilt)
            self._write_rolling_velocity(q, v)
            mj.mj_forward(model, data)
        data.ctrl[:] = 0.0
        data.qfrc_applied[:] = 0.0
        data.warning.number[:] = 0  # warnings are not part of MuJoCo's state; a reset clears them too
        data.time = 0.0
        self._k = 0
        self.t = 0.0
        self._phi = float(self.q0[2] if q is None else q[2])
        self._lat_sq, self._lat_n, self._roll_sq, self._roll_n = 0.0, 0, 0.0, 0
        self._readout()

    def _write_rolling_velocity(self, q: np.ndarray, v: np.ndarray) -> None:
        """qvel of the no-slip motion with pseudo-velocity v at q (body twist [Q(γ) η, 0; 0, 0, bᵀ(γ) η])."""
        desc, data, fv, m, s = self.robot.desc, self.data, self._fv, self._m, self._s
        gamma = q[3:3 + s]
        Q = desc.platform.Q(gamma, desc.params)
        b = desc.platform.b(gamma, desc.params)
        u_body = np.array([*(Q @ v[:m]), 0.0])
        R = np.empty(9)
        self._mj.mju_quat2Mat(R, data.qpos[self._fq + 3:self._fq + 7])
        R = R.reshape(3, 3)
        data.qvel[:] = 0.0
        data.qvel[fv:fv + 3] = R @ u_body  # world-frame linear velocity
        data.qvel[fv + 3:fv + 6] = R.T @ np.array([0.0, 0.0, float(b @ v[:m])])  # body-frame angular velocity
        data.qvel[self._steer_v] = v[m:m + s]
        data.qvel[self._arm_v] = v[m + s:]
        data.qvel[self._wheel_v] = self.robot.dynamics.wheel_rates(q, v)

    # -- stepping -----------------------------------------------------------------------------------
    def step(self, tau: np.ndarray) -> np.ndarray:
        """Advance one dt under the saturated torque (zero-order hold); returns the torque applied."""
        mj, model, data = self._mj, self.model, self.data
        tau = np.asarray(tau, dtype=float)
        if tau.shape != self.tau_max.shape or not math.isfinite(sum(tau.tolist())):
            tau = self._zero_p  # never integrate a non-finite effort
        tau = np.minimum(np.maximum(tau, self._neg_tau_max), self.tau_max)
        data.ctrl[:] = tau
        if self.disturbance.enabled:
            k0, h, act_v, sq = self._k * self.n_sub, self.physics_dt, self._act_v, self._steer_q
            for i in range(self.n_sub):  # τ_da(t, v) re-evaluated at every physics step
                gamma = data.qpos[sq]
                data.qfrc_applied[act_v] = self.disturbance_forces((k0 + i) * h, self._velocity(), gamma=gamma)  # (3)
                mj.mj_step(model, data)
        else:
            mj.mj_step(model, data, self.n_sub)
        self._k += 1
        self.t = self._k * self.dt
        if any(self._warnings.tolist()):
            self._check_warnings(f"at t = {self.t:.4f} s")
        self._readout()
        return tau

    # -- read-out -----------------------------------------------------------------------------------
    def _twist(self, qp: list[float], qv: list[float]):
        """Chassis pose and body-frame twist from qpos / qvel (as float lists; not from MuJoCo's derived
        quantities, which after mj_step still describe the previous state)."""
        fq, fv = self._fq, self._fv
        x, y, _, w, a, b, c = qp[fq:fq + 7]
        vx, vy, vz, wx, wy, wz = qv[fv:fv + 6]
        # R (body → world) from the unit quaternion (w, a, b, c)
        r00, r01, r02 = 1 - 2 * (b * b + c * c), 2 * (a * b - w * c), 2 * (a * c + w * b)
        r10, r11, r12 = 2 * (a * b + w * c), 1 - 2 * (a * a + c * c), 2 * (b * c - w * a)
        r20, r21, r22 = 2 * (a * c - w * b), 2 * (b * c + w * a), 1 - 2 * (a * a + b * b)
        u = (r00 * vx + r10 * vy + r20 * vz, r01 * vx + r11 * vy + r21 * vz, r02 * vx + r12 * vy + r22 * vz)
        # Z-Y-X Euler yaw and its exact rate: φ̇ = (ω_y sin r + ω_z cos r) / cos θ
        phi_dot = (wy * r21 + wz * r22) / (r21 * r21 + r22 * r22)
        return x, y, math.atan2(r10, r00), u, (wx, wy, wz), phi_dot

    def _velocity(self) -> np.ndarray:
        """v = [η, γ̇, q̇_r] only (the lean part of the read-out, for the disturbance at every physics step)."""
        fq, fv = self._fq, self._fv
        qp = self.data.qpos
        w, a, b, c = qp[fq + 3:fq + 7].tolist()
        qv = self.data.qvel.tolist()
        vx, vy, vz, _, wy, wz = qv[fv:fv + 6]
        r21, r22 = 2 * (b * c + w * a), 1 - 2 * (a * a + b * b)
        u = ((1 - 2 * (b * b + c * c)) * vx + 2 * (a * b + w * c) * vy + 2 * (a * c - w * b) * vz,
             2 * (a * b - w * c) * vx + (1 - 2 * (a * a + c * c)) * vy + r21 * vz)
        phi_dot = (wy * r21 + wz * r22) / (r21 * r21 + r22 * r22)
        gamma = qp[self._steer_q].tolist()
        return np.array(self._eta(gamma, u, phi_dot) + [qv[j] for j in self._steer_v] + [qv[j] for j in self._arm_v])

    def _eta(self, gamma, u, phi_dot) -> list[float]:
        """η = P(γ) [u_x, u_y, φ̇] (the no-slip least-squares projection, see TwistProjection)."""
        rows = self._gamma_maps(gamma)[0]
        return [r[0] * u[0] + r[1] * u[1] + r[2] * phi_dot for r in rows]

    def _gamma_maps(self, gamma) -> tuple[list[list[float]], np.ndarray]:
        """(P(γ) as nested lists, −B_a⁻¹(γ)) at the steering angles γ (None or any for s = 0); the last γ's
        pair is cached, so the read-out and the next physics step's disturbance share one evaluation."""
        if self._maps_const is not None:
            return self._maps_const
        key = tuple(float(g) for g in gamma)
        if key != self._maps_key:
            desc, g = self.robot.desc, np.array(key)
            Q, b = desc.platform.Q(g, desc.params), desc.platform.b(g, desc.params)
            rows = self.projection.rows([*Q.tolist(), b.tolist()])
            try:
                F = -np.linalg.inv(self._B_a_of(g, Q, b))
            except np.linalg.LinAlgError as err:
                raise PlantError(f"mujoco plant: B_a(γ) is singular at γ = {list(key)} (t = {self.t:.4f} s); "
                                 f"the disturbance cannot be mapped to the actuators") from err
            self._maps_key, self._maps = key, (rows, F)
        return self._maps

    def _B_a_of(self, gamma: np.ndarray, Q: np.ndarray, b: np.ndarray) -> np.ndarray:
        """B_a(γ) = S(γ)ᵀ E_act (5): the actuated rows of S; a driven wheel's is its spin rate per unit η,
        f(γ)ᵀ(Q + (ẑ × c) bᵀ) / r (as in ReducedDynamics.S), steering and arm rows are unit vectors."""
        B_a = self._B_a_units.copy()
        m = self._m
        for a, w in self._B_a_wheels:
            f = w.heading(gamma)
            cx, cy = w.center
            B_a[:m, a] = (f @ (Q + np.outer(np.array([-cy, cx]), b))) / w.radius
        return B_a

    def _readout(self) -> None:
        """Update q, v, wheel_angles and the slip statistics from the MuJoCo state."""
        qp, qv = self.data.qpos.tolist(), self.data.qvel.tolist()
        x, y, yaw, u, w, phi_dot = self._twist(qp, qv)
        phi = yaw + _TWO_PI * round((self._phi - yaw) / _TWO_PI)  # continuous heading
        self._phi = phi
        gamma = [qp[i] for i in self._steer_q]
        q = [x, y, phi] + gamma + [qp[i] for i in self._arm_q]
        v = (self._eta(gamma, u, phi_dot) + [qv[i] for i in self._steer_v]
             + [qv[i] for i in self._arm_v])
        if not math.isfinite(sum(q) + sum(v)):  # any NaN or ±inf makes the sum non-finite
            raise PlantError(f"mujoco plant: the state became non-finite at t = {self.t:.4f} s "
                             f"(q = {q}, v = {v})")
        self.q, self.v = np.array(q), np.array(v)  # fresh arrays: callers may keep them
        self.wheel_angles = np.array([qp[i] for i in self._wheel_q])
        for ((cx, cy, cz), (fx, fy), k, r, omni), iv in zip(self._wheels, self._wheel_v):
            if k >= 0:  # steered wheel: heading f(γ) = Rot(γ_k) f(0)
                cg, sg = math.cos(gamma[k]), math.sin(gamma[k])
                fx, fy = cg * fx - sg * fy, sg * fx + cg * fy
            # wheel-centre velocity in the chassis frame, u + ω × c [m/s]
            vcx, vcy = u[0] + w[1] * cz - w[2] * cy, u[1] + w[2] * cx - w[0] * cz
            roll = fx * vcx + fy * vcy - r * qv[iv]  # contact point's velocity along f (rolling slip)
            self._roll_sq += roll * roll
            self._roll_n += 1
            if not omni:  # across the wheel, n = ẑ × f (lateral slip; an omni wheel's rollers allow it)
                lat = fx * vcy - fy * vcx
                self._lat_sq += lat * lat
                self._lat_n += 1

    def _check_warnings(self, when: str) -> None:
        """Any MuJoCo warning (bad qacc → MuJoCo silently resets the state, contact buffer full, …) is an
        error (dm_control's PhysicsError pattern)."""
        counts = self.data.warning.number
        if counts.any():
            mj = self._mj
            named = [f"{mj.mjtWarning(i).name} x{int(n)} (info {int(self.data.warning[i].lastinfo)})"
                     for i, n in enumerate(counts) if n]
            raise PlantError(f"mujoco plant: MuJoCo warning {when}: {', '.join(named)}; the simulation is "
                             f"no longer valid (check torques, physics_dt and the robot file)")

    # -- diagnostics (tests, model-vs-plant studies) -------------------------------------------------
    def B_a(self, gamma: np.ndarray) -> np.ndarray:
        """B_a(γ) = S(γ)ᵀ E_act (5) of the plant robot: how joint forces on the actuated joints enter (3)."""
        desc, g = self.robot.desc, np.asarray(gamma, dtype=float)
        return self._B_a_of(g, desc.platform.Q(g, desc.params), desc.platform.b(g, desc.params))

    def disturbance_forces(self, t: float, v: np.ndarray, *, gamma: np.ndarray | None = None) -> np.ndarray:
        """Joint forces f_act = −B_a⁻¹(γ) τ_da(t, v) [N m] (actuator order) that make τ_da enter as in (3).

        ``gamma`` defaults to the last read-out's γ (irrelevant for s = 0)."""
        if gamma is None:
            gamma = self.q[3:3 + self._s]
        return self._gamma_maps(gamma)[1] @ self.disturbance(t, np.asarray(v, dtype=float))

    def acceleration(self, tau: np.ndarray, *, disturbance: bool = True) -> np.ndarray:
        r"""MuJoCo's instantaneous v̇ [m/s², rad/s², …] at the current state under the saturated ``tau``
        (and τ_da(t, v) if ``disturbance``), in the controller's coordinates; does not advance the state.

        From qacc: u̇ = Rᵀ p̈ − ω × u (body-frame acceleration of P_o), φ̈ ≈ (ω̇_y R₂₁ + ω̇_z R₂₂)/(R₂₁² + R₂₂²)
        (exact for a level chassis; the tilt here is µrad), ξ̇ = [u̇_x, u̇_y, φ̈] and the time derivative of the
        read-out η = P(γ) ξ: η̇ = P(γ) ξ̇ + Σ_k ∂P/∂γ_k γ̇_k ξ; then γ̈, q̈_r.
        """
        mj, model, data = self._mj, self.model, self.data
        ctrl, qfrc = data.ctrl.copy(), data.qfrc_applied.copy()
        data.ctrl[:] = np.clip(np.asarray(tau, dtype=float), -self.tau_max, self.tau_max)
        data.qfrc_applied[:] = 0.0
        if disturbance and self.disturbance.enabled:
            data.qfrc_applied[self._act_v] = self.disturbance_forces(self.t, self.v)
        mj.mj_forward(model, data)
        fv, s = self._fv, self._s
        R = data.xmat[self.index.chassis_body].reshape(3, 3)
        w = data.qvel[fv + 3:fv + 6]
        u = R.T @ data.qvel[fv:fv + 3]
        udot = R.T @ data.qacc[fv:fv + 3] - np.cross(w, u)
        wdot = data.qacc[fv + 3:fv + 6]
        den = R[2, 1] ** 2 + R[2, 2] ** 2
        phi_dot = (w[1] * R[2, 1] + w[2] * R[2, 2]) / den
        phi_ddot = (wdot[1] * R[2, 1] + wdot[2] * R[2, 2]) / den
        gamma = data.qpos[self._steer_q]
        proj = self.projection
        eta_dot = proj.P(gamma) @ np.array([udot[0], udot[1], phi_ddot])
        if s:
            xi = np.array([u[0], u[1], phi_dot])
            eta_dot += np.einsum("kij,k,j->i", proj.dP(gamma), data.qvel[self._steer_v], xi)
        out = np.concatenate([eta_dot, data.qacc[self._steer_v], data.qacc[self._arm_v]])
        data.ctrl[:], data.qfrc_applied[:] = ctrl, qfrc
        return out

    # -- metrics ------------------------------------------------------------------------------------
    def lateral_slip_rms(self) -> float:
        """RMS [m/s] over the control steps since reset (and the start state) of the conventional wheels'
        centre velocity across the wheel (ẑ × heading), all such wheels together: 0 when the sliding
        constraints of (1)-(2) hold exactly. 0.0 for a type without conventional wheels ((3,0))."""
        return math.sqrt(self._lat_sq / self._lat_n) if self._lat_n else 0.0

    def rolling_slip_rms(self) -> float:
        """RMS [m/s] over the control steps since reset of every wheel's (omni wheels included) contact-point
        velocity along its heading, fᵀ v_centre − r ψ̇: 0 when the rolling constraints hold exactly."""
        return math.sqrt(self._roll_sq / self._roll_n) if self._roll_n else 0.0

    def extra_metrics(self) -> dict:
        """Plant-specific entries of metrics.json: ``lateral_slip_rms`` (conventional wheels, sideways) and
        ``rolling_slip_rms`` (every wheel, along its heading) [m/s]."""
        return {"lateral_slip_rms": self.lateral_slip_rms(), "rolling_slip_rms": self.rolling_slip_rms()}


def _n_arm(desc_path: str) -> int:
    from wmm_control.model.description import load_description

    return load_description(desc_path).n


def _yaw_of(quat: np.ndarray) -> float:
    """Z-Y-X Euler yaw [rad] of a unit quaternion (w, x, y, z)."""
    w, a, b, c = (float(x) for x in quat)
    return math.atan2(2 * (a * b + w * c), 1 - 2 * (b * b + c * c))
