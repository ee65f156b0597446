r"""The paper's own plant: the reduced model (1)-(6), no slip, integrated with classical RK4 at a fixed step.

State: q = [x, y, φ, γ, q_r], v = [η, γ̇, q̇_r] and the wheel angles (for /joint_states). The input is held
over a step (zero-order hold); saturation |τ| ≤ tau_max = min(limits.torque, the file's limit) is the sim's
one clip (:meth:`wmm_sim.stepper.SimStepper.apply`), not the plant's.

.. math::  \dot q = H(q) v,\qquad M_a(q)\dot v = B_a(\mathrm{sat}(\tau_a)) - C_a v - D_a v - \tau_d(t, v).

The integrator works on the stacked state X = [q, v, wheel angles] (each RK4 combination is then one array
operation, the same arithmetic per entry as on the pieces); q, v, wheel_angles are views of a fresh X per step.
"""

from __future__ import annotations

import math

import numpy as np

from wmm_control.errors import ConfigError, PlantError
from wmm_control.model.robot import RobotModel
from wmm_sim.disturbance import Disturbance

__all__ = ["IdealPlant"]


class IdealPlant:
    """The exact-model plant; contract :class:`wmm_sim.plants.Plant` (``reset()``, ``step(tau) -> tau_applied``,
    ``t``, ``q``, ``v``, ``wheel_angles``, ``dt``, ``tau_max``, ``robot``, ``name``)."""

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
        nq, p, nw = self.q0.size, self.robot.p, len(self.robot.desc.wheels)
        self._slices = (slice(0, nq), slice(nq, nq + p), slice(nq + p, nq + p + nw))
        self._K = np.empty((4, nq + p + nw))  # k1..k4 of RK4, stacked like X
        self._Xs = np.empty(nq + p + nw)  # a stage's state
        dyn = self.robot.dynamics
        S = dyn.S(self.q0[3:3 + self.robot.desc.platform.s]) if self.robot.desc.platform.s == 0 else None
        self._S_wheel = None if S is None else np.ascontiguousarray(S[dyn._iv_wheel])
        self._zeros_p = np.zeros(p)
        self._set_state(np.concatenate([self.q0, np.zeros(p), np.zeros(nw)]))
        self.t = 0.0

    def _set_state(self, X: np.ndarray) -> None:
        sq, sv, sw = self._slices
        self._X = X
        self.q, self.v, self.wheel_angles = X[sq], X[sv], X[sw]

    def _f(self, t: float, X: np.ndarray, tau: np.ndarray, k: np.ndarray) -> None:
        """k ← Ẋ = [H(q) v, v̇ (3), wheel rates] at the stacked state X."""
        sq, sv, sw = self._slices
        q, v = X[sq], X[sv]
        dyn = self.robot.dynamics
        self.robot.outputs.qdot(q, v, out=k[sq])
        dyn.forward(q, v, tau, self.disturbance(t, v), out=k[sv])
        if self._S_wheel is not None:
            np.dot(self._S_wheel, v, out=k[sw])
        else:
            k[sw] = dyn.wheel_rates(q, v)

    def step(self, tau: np.ndarray) -> np.ndarray:
        """Advance one dt under τ_a as given (the one clip to ±tau_max is the caller's,
        :meth:`wmm_sim.stepper.SimStepper.apply`); returns the torque applied (zero for a non-finite one)."""
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (self.robot.p,) or not all(map(math.isfinite, tau.tolist())):
            tau = self._zeros_p  # never integrate a non-finite effort
        h, t, X, K, Xs = self.dt, self.t, self._X, self._K, self._Xs
        try:  # a diverging stage state makes the solve of (3) raise: the plant has gone unstable
            self._f(t, X, tau, K[0])
            np.add(X, h / 2 * K[0], out=Xs)
            self._f(t + h / 2, Xs, tau, K[1])
            np.add(X, h / 2 * K[1], out=Xs)
            self._f(t + h / 2, Xs, tau, K[2])
            np.add(X, h * K[2], out=Xs)
            self._f(t + h, Xs, tau, K[3])
        except (np.linalg.LinAlgError, FloatingPointError) as err:
            raise PlantError(f"ideal plant state became non-finite at t = {t + h:.4f} s ({err})") from err
        X_new = X + h / 6 * (K[0] + 2 * K[1] + 2 * K[2] + K[3])
        self.t = t + h
        sq, sv, _ = self._slices
        if not math.isfinite(float(X_new[sq].sum() + X_new[sv].sum())):
            raise PlantError(f"ideal plant state became non-finite at t = {self.t:.4f} s")
        self._set_state(X_new)
        return tau
