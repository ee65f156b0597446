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

The read-out (and v at every physics step, for τ_da) runs as small numba kernels on preallocated arrays, in
the same floating-point operations as the formulas they implement.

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
from numba import njit

from wmm_control.errors import ConfigError, ModelError, PlantError
from wmm_control.model.loaded import LoadedRobot, load_robot
from wmm_control.model.robot import build_robot
from wmm_sim.disturbance import Disturbance
from wmm_sim.mujoco_model import MujocoIndex, TwistProjection, compile_model

__all__ = ["MujocoPlant", "SETTLE_S"]

SETTLE_S = 0.3  # [s] of zero-torque physics before t = 0, so the wheels and casters rest on the floor
_TWO_PI = 2.0 * math.pi


class MujocoPlant:
    """Contract :class:`wmm_sim.plants.Plant` and :class:`~wmm_sim.plants.PlantMetrics`: ``reset()``,
    ``step(tau) -> tau_applied``, ``t``, ``q``, ``v``, ``wheel_angles``, ``dt``, ``robot`` (the true model,
    without the payload), ``name``, ``tau_max``, ``extra_metrics()``.

    Parameters
    ----------
    sim_params:
        The sim node's flat parameters (``dt``, ``physics_dt``, ``model.description``, ``q0``,
        ``limits.torque``, ``disturbance.*``, ``payload.mass``).
    robot:
        The robot file loaded already, used when it is the one ``model.description`` names (else it is loaded
        here): the plant's MuJoCo model is a copy of its compiled model, its true model its Pinocchio model.
    """

    name = "mujoco"

    def __init__(self, sim_params: dict, *, robot: LoadedRobot | None = None):
        import mujoco

        self._mj = mujoco
        loaded = load_robot(sim_params["model.description"], share=robot)
        robot = build_robot(loaded, [0.0] * loaded.description.n)  # θ_d does not matter for the plant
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

        self.model = compile_model(loaded, physics_dt=self.physics_dt, payload_mass=self.payload_mass,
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
        self._fq, self._fv = idx.free_q, idx.free_v
        self._steer_q, self._steer_v = list(idx.steer_q), list(idx.steer_v)
        self._arm_q, self._arm_v = list(idx.arm_q), list(idx.arm_v)
        self._wheel_q, self._wheel_v = list(idx.wheel_q), list(idx.wheel_v)
        # the read-out kernels' addresses: q = [x, y, φ, qpos[_q_idx]], v = [η, qvel[_v_idx]]
        self._q_idx = np.array(idx.steer_q + idx.arm_q, dtype=np.int64)
        self._v_idx = np.array(idx.steer_v + idx.arm_v, dtype=np.int64)
        self._wheel_q_idx = np.array(idx.wheel_q, dtype=np.int64)
        self._act_v = np.array(idx.act_v)
        # f_act goes straight into qfrc_applied: when the actuated dofs are one block of qvel (in every robot
        # file here), one matrix-vector product with the rows of −B_a⁻¹ in dof order (``_act_order``) writes it
        # into a view of that block; otherwise it is scattered through ``_act_v``.
        lo, n_act = min(idx.act_v), len(idx.act_v)
        self._act_order = np.argsort(self._act_v)
        self._qfrc_act = (self.data.qfrc_applied[lo:lo + n_act]
                          if sorted(idx.act_v) == list(range(lo, lo + n_act)) else None)
        self._ctrl = self.data.ctrl  # a view: the saturated τ is written into it
        self._d_buf = np.empty(p)  # τ_da(t, v) of one physics step
        self._maps_const = None
        if self._s == 0:
            F = -np.linalg.inv(B_a)
            self._maps_const = (np.ascontiguousarray(self.projection.P(np.zeros(0))), F, F[self._act_order])
        # per wheel: [centre (chassis frame), heading f at γ = 0, radius], [steering index or -1, omni, qvel address]
        centres = idx.wheel_center.tolist()
        self._wheel_geom = np.array([[*c, *w.forward, w.radius] for c, w in zip(centres, desc.wheels)])
        self._wheel_int = np.array([[w.steer, w.omni, iv] for w, iv in zip(desc.wheels, idx.wheel_v)], dtype=np.int64)
        self._n_wheels, self._n_conventional = len(desc.wheels), sum(not w.omni for w in desc.wheels)
        self._q_buf, self._v_buf, self._angles_buf = np.empty(desc.nq), np.empty(p), np.empty(len(desc.wheels))
        self._v_sub = np.empty(p)  # v at a later physics step of a control period
        self._slip = np.zeros(2)  # Σ rolling², Σ lateral² slip since reset (see _readout)
        # the kernels' arguments after P(γ), bound once (qpos / qvel are views of MuJoCo's arrays, like _warnings)
        qpos, qvel, fq, fv = self.data.qpos, self.data.qvel, idx.free_q, idx.free_v
        self._velocity_args = (qpos, qvel, fq, fv, self._v_idx, self._v_sub)
        self._readout_args = (qpos, qvel, fq, fv, self._q_idx, self._v_idx, self._wheel_q_idx, self._wheel_geom,
                              self._wheel_int, self._q_buf, self._v_buf, self._angles_buf, self._slip)
        self._zero_p = np.zeros(p)

        self._warnings = self.data.warning.number  # a view: MuJoCo's warning counters
        self._settle()
        self._state_size = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_INTEGRATION)
        self._state0 = np.empty(self._state_size)
        mujoco.mj_getState(self.model, self.data, self._state0, mujoco.mjtState.mjSTATE_INTEGRATION)
        self.reset()
        # compile (or load from numba's cache) the per-physics-step kernels now rather than in a step (τ_d's also
        # with the disturbance off: the sim node can switch it on while running)
        Disturbance(True, 0.0, 0.0, 0.0).fill(0.0, self._velocity()[1], self._d_buf)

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
        self.index.write_pose(self.data, q, z=z, tilt=tilt)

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
        self._slip[:] = 0.0
        self._lat_n, self._roll_n = 0, 0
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
        """Advance one dt under τ_a as given (zero-order hold; the one clip to ±tau_max is the caller's,
        :meth:`wmm_sim.stepper.SimStepper.apply`); returns the torque applied."""
        mj, model, data = self._mj, self.model, self.data
        tau = np.asarray(tau, dtype=float)
        if tau.shape != self.tau_max.shape or not math.isfinite(sum(tau.tolist())):
            tau = self._zero_p  # never integrate a non-finite effort
        ctrl = self._ctrl
        ctrl[:] = tau
        applied = ctrl.copy()
        if self.disturbance.enabled:
            k0, h = self._k * self.n_sub, self.physics_dt
            # the first physics step starts from the state just read out (nothing moves qpos / qvel between steps)
            maps, v = self._maps_now, self._v_buf
            for i in range(self.n_sub):  # τ_da(t, v) re-evaluated at every physics step
                if i:
                    maps, v = self._velocity()
                self._apply_disturbance((k0 + i) * h, v, maps)
                mj.mj_step(model, data)
        else:
            mj.mj_step(model, data, self.n_sub)
        self._k += 1
        self.t = self._k * self.dt
        if any(self._warnings.tolist()):
            self._check_warnings(f"at t = {self.t:.4f} s")
        self._readout()
        return applied

    def _apply_disturbance(self, t: float, v: np.ndarray, maps) -> None:
        """qfrc_applied on the actuated joints ← f_act = −B_a⁻¹(γ) τ_da(t, v) (3) (maps: _gamma_maps at γ)."""
        d = self._d_buf
        self.disturbance.fill(t, v, d)  # τ_da(t, v) (4)
        if self._qfrc_act is not None:
            np.dot(maps[2], d, out=self._qfrc_act)  # −B_a⁻¹'s rows in dof order: f_act straight into MuJoCo's
        else:
            self.data.qfrc_applied[self._act_v] = maps[1] @ d

    # -- read-out -----------------------------------------------------------------------------------
    def _maps_at_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """_gamma_maps at the current state's γ."""
        if self._maps_const is not None:
            return self._maps_const
        return self._gamma_maps(self.data.qpos[self._steer_q].tolist())

    def _velocity(self) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
        """(maps at γ, v = [η, γ̇, q̇_r]) of the current state: the lean part of the read-out, for τ_da at a
        physics step (v is a scratch array, overwritten at the next call)."""
        maps = self._maps_at_state()
        _velocity_into(maps[0], *self._velocity_args)
        return maps, self._v_sub

    def _gamma_maps(self, gamma) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P(γ), −B_a⁻¹(γ), and the latter's rows in qvel order of the actuated dofs) at the steering angles γ
        (None or any for s = 0); the last γ's maps are cached, so the read-out and the next physics step's
        disturbance share one evaluation."""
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
            self._maps_key, self._maps = key, (np.array(rows), F, F[self._act_order])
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
        """Update q, v, wheel_angles and the slip statistics from the MuJoCo state (see _readout_into)."""
        maps = self._maps_now = self._maps_at_state()
        q, v = self._q_buf, self._v_buf
        total, yaw = _readout_into(maps[0], *self._readout_args)
        if not math.isfinite(total):  # any NaN or ±inf makes the sum of q and v non-finite
            raise PlantError(f"mujoco plant: the state became non-finite at t = {self.t:.4f} s "
                             f"(q = {q.tolist()}, v = {v.tolist()})")
        phi = yaw + _TWO_PI * round((self._phi - yaw) / _TWO_PI)  # continuous heading
        self._phi = q[2] = phi
        self.q, self.v = q.copy(), v.copy()  # fresh arrays: callers may keep them (v_buf stays for τ_da)
        self.wheel_angles = self._angles_buf.copy()
        self._roll_n += self._n_wheels
        self._lat_n += self._n_conventional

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
        r"""MuJoCo's instantaneous v̇ [m/s², rad/s², …] at the current state under ``tau`` as given
        (and τ_da(t, v) if ``disturbance``), in the controller's coordinates; does not advance the state.

        From qacc: u̇ = Rᵀ p̈ − ω × u (body-frame acceleration of P_o), φ̈ ≈ (ω̇_y R₂₁ + ω̇_z R₂₂)/(R₂₁² + R₂₂²)
        (exact for a level chassis; the tilt here is µrad), ξ̇ = [u̇_x, u̇_y, φ̈] and the time derivative of the
        read-out η = P(γ) ξ: η̇ = P(γ) ξ̇ + Σ_k ∂P/∂γ_k γ̇_k ξ; then γ̈, q̈_r.
        """
        mj, model, data = self._mj, self.model, self.data
        ctrl, qfrc = data.ctrl.copy(), data.qfrc_applied.copy()
        data.ctrl[:] = np.asarray(tau, dtype=float)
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
        return math.sqrt(self._slip[1] / self._lat_n) if self._lat_n else 0.0

    def rolling_slip_rms(self) -> float:
        """RMS [m/s] over the control steps since reset of every wheel's (omni wheels included) contact-point
        velocity along its heading, fᵀ v_centre − r ψ̇: 0 when the rolling constraints hold exactly."""
        return math.sqrt(self._slip[0] / self._roll_n) if self._roll_n else 0.0

    def extra_metrics(self) -> dict:
        """Plant-specific entries of metrics.json: ``lateral_slip_rms`` (conventional wheels, sideways) and
        ``rolling_slip_rms`` (every wheel, along its heading) [m/s]."""
        return {"lateral_slip_rms": self.lateral_slip_rms(), "rolling_slip_rms": self.rolling_slip_rms()}


def _yaw_of(quat: np.ndarray) -> float:
    """Z-Y-X Euler yaw [rad] of a unit quaternion (w, x, y, z)."""
    w, a, b, c = (float(x) for x in quat)
    return math.atan2(2 * (a * b + w * c), 1 - 2 * (b * b + c * c))


# -- read-out kernels (numba; every one they call lives in this file, see wmm_control.control.kernels) ----------
@njit(cache=True)
def _chassis_twist(qpos, qvel, fq, fv):
    """(x, y, yaw, u_x, u_y, ω_x, ω_y, ω_z, φ̇) of the chassis from its free joint's qpos / qvel at addresses
    fq / fv (not from MuJoCo's derived quantities, which after mj_step still describe the previous state):
    u = Rᵀ ṗ the body-frame velocity of P_o, ω the body-frame angular velocity."""
    x, y = qpos[fq], qpos[fq + 1]
    w, a, b, c = qpos[fq + 3], qpos[fq + 4], qpos[fq + 5], qpos[fq + 6]
    vx, vy, vz = qvel[fv], qvel[fv + 1], qvel[fv + 2]
    wx, wy, wz = qvel[fv + 3], qvel[fv + 4], qvel[fv + 5]
    # R (body → world) from the unit quaternion (w, a, b, c)
    r00, r01 = 1 - 2 * (b * b + c * c), 2 * (a * b - w * c)
    r10, r11 = 2 * (a * b + w * c), 1 - 2 * (a * a + c * c)
    r20, r21, r22 = 2 * (a * c - w * b), 2 * (b * c + w * a), 1 - 2 * (a * a + b * b)
    ux, uy = r00 * vx + r10 * vy + r20 * vz, r01 * vx + r11 * vy + r21 * vz
    # Z-Y-X Euler yaw and its exact rate: φ̇ = (ω_y sin r + ω_z cos r) / cos θ
    phi_dot = (wy * r21 + wz * r22) / (r21 * r21 + r22 * r22)
    return x, y, math.atan2(r10, r00), ux, uy, wx, wy, wz, phi_dot


@njit(cache=True)
def _velocity_into(P, qpos, qvel, fq, fv, v_idx, v):
    """v ← [η, qvel[v_idx]] with η = P(γ) [u_x, u_y, φ̇], the no-slip least-squares projection onto the basis
    A(γ) of (8) (TwistProjection): the part of the read-out τ_da needs at every physics step."""
    _, _, _, ux, uy, _, _, _, phi_dot = _chassis_twist(qpos, qvel, fq, fv)
    _v_into(P, ux, uy, phi_dot, qvel, v_idx, v)


@njit(cache=True)
def _v_into(P, ux, uy, phi_dot, qvel, v_idx, v):
    """v ← [η, qvel[v_idx]], η = P(γ) [u_x, u_y, φ̇] (the projection onto the basis A(γ) of (8))."""
    m = P.shape[0]
    for i in range(m):
        v[i] = P[i, 0] * ux + P[i, 1] * uy + P[i, 2] * phi_dot
    for i in range(v_idx.size):
        v[m + i] = qvel[v_idx[i]]


@njit(cache=True)
def _readout_into(P, qpos, qvel, fq, fv, q_idx, v_idx, wheel_q, wheel_geom, wheel_int, q, v, angles, slip):
    """The read-out: q ← [x, y, yaw, qpos[q_idx]] (γ first, then q_r), v ← [η, qvel[v_idx]] (η = P(γ) ξ),
    angles ← qpos[wheel_q], and slip += [Σ rolling², Σ lateral²] over the wheels; returns (Σq + Σv, yaw), the
    sum for the finiteness test (the caller makes the heading continuous).

    Wheel tables, one row per wheel: wheel_geom = [centre c (chassis frame), heading f at γ = 0, radius r],
    wheel_int = [steering index k or -1, omni, qvel address of the spin joint]."""
    x, y, yaw, ux, uy, wx, wy, wz, phi_dot = _chassis_twist(qpos, qvel, fq, fv)
    q[0], q[1], q[2] = x, y, yaw
    for i in range(q_idx.size):
        q[3 + i] = qpos[q_idx[i]]
    _v_into(P, ux, uy, phi_dot, qvel, v_idx, v)
    for j in range(wheel_q.size):
        angles[j] = qpos[wheel_q[j]]
    roll_sq, lat_sq = slip[0], slip[1]
    for j in range(wheel_geom.shape[0]):  # the no-slip constraints of (1)-(2), wheel by wheel
        cx, cy, cz = wheel_geom[j, 0], wheel_geom[j, 1], wheel_geom[j, 2]
        fx, fy, r = wheel_geom[j, 3], wheel_geom[j, 4], wheel_geom[j, 5]
        k = wheel_int[j, 0]
        if k >= 0:  # steered wheel: heading f(γ) = Rot(γ_k) f(0)
            g = q[3 + k]
            cg, sg = math.cos(g), math.sin(g)
            fx, fy = cg * fx - sg * fy, sg * fx + cg * fy
        # wheel-centre velocity in the chassis frame, u + ω × c [m/s]
        vcx, vcy = ux + wy * cz - wz * cy, uy + wz * cx - wx * cz
        roll = fx * vcx + fy * vcy - r * qvel[wheel_int[j, 2]]  # contact point's velocity along f (rolling slip)
        roll_sq += roll * roll
        if wheel_int[j, 1] == 0:  # across the wheel, n = ẑ × f (lateral slip; an omni wheel's rollers allow it)
            lat = fx * vcy - fy * vcx
            lat_sq += lat * lat
    slip[0], slip[1] = roll_sq, lat_sq
    total = 0.0
    for i in range(q.size):
        total += q[i]
    for i in range(v.size):
        total += v[i]
    return total, yaw
