r"""The paper's own plant: the reduced model (1)-(6), no slip, integrated with classical RK4 at a fixed step.

State: q = [x, y, φ, γ, q_r], v = [η, γ̇, q̇_r] and the wheel angles (for /joint_states). The input is held
over a step (zero-order hold); saturation |τ| ≤ limits.torque is applied here, as on a real drive.

.. math::  \dot q = H(q) v,\qquad M_a(q)\dot v = B_a(\mathrm{sat}(\tau_a)) - C_a v - D_a v - \tau_d(t, v).
"""

from __future__ import annotations

import numpy as np

from wmm_control.errors import ConfigError, PlantError
from wmm_control.model.robot import RobotModel
from wmm_sim.disturbance import Disturbance

__all__ = ["IdealPlant"]


class IdealPlant:
    """Plant contract: ``reset()``, ``step(tau) -> tau_applied``, ``t``, ``q``, ``v``, ``wheel_angles``."""

    name = "ideal"

    def __init__(self, robot: RobotModel, params: dict):
        self.robot = robot
        self.dt = float(params["dt"])
        self.tau_max = np.minimum(float(params["limits.torque"]), np.asarray(robot.desc.ctrl_limit))
        self.disturbance = Disturbance.from_params(params)
        q0 = np.asarray(params["q0"], dtype=float)
        if q0.shape != (robot.desc.nq,):
            raise ConfigError(f"q0: expected {robot.desc.nq} values {robot.desc.q_names()}, got {q0.size}")
        self.q0 = q0
        if params.get("payload.mass", 0.0):
            raise ConfigError("payload.mass: the ideal plant has no payload model; use plant: mujoco")
        self.reset()

    def reset(self) -> None:
        """Back to q0 at rest, t = 0."""
        self.t = 0.0
        self.q = self.q0.copy()
        self.v = np.zeros(self.robot.p)
        self.wheel_angles = np.zeros(len(self.robot.desc.wheels))

    def _f(self, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray):
        dyn = self.robot.dynamics
        qd = self.robot.outputs.H(q) @ v
        vd = dyn.forward(q, v, tau, self.disturbance(t, v))
        return qd, vd, dyn.wheel_rates(q, v)

    def step(self, tau: np.ndarray) -> np.ndarray:
        """Advance one dt under the (saturated) torque; returns the torque actually applied."""
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (self.robot.p,) or not np.all(np.isfinite(tau)):
            tau = np.zeros(self.robot.p)  # never integrate a non-finite effort
        tau = np.clip(tau, -self.tau_max, self.tau_max)
        h, t, q, v = self.dt, self.t, self.q, self.v
        k1 = self._f(t, q, v, tau)
        k2 = self._f(t + h / 2, q + h / 2 * k1[0], v + h / 2 * k1[1], tau)
        k3 = self._f(t + h / 2, q + h / 2 * k2[0], v + h / 2 * k2[1], tau)
        k4 = self._f(t + h, q + h * k3[0], v + h * k3[1], tau)
        self.q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        self.v = v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        self.wheel_angles = self.wheel_angles + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        self.t = t + h
        if not (np.all(np.isfinite(self.q)) and np.all(np.isfinite(self.v))):
            raise PlantError(f"ideal plant state became non-finite at t = {self.t:.4f} s")
        return tau
