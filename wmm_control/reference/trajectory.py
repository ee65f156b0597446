r"""Reference trajectories for the outputs y = [P_R, γ¹ | φ, q_r] (9).

The circle: P_R,d(t) = c + r [cos(ω t + φ_0), sin(ω t + φ_0)], with exact ẏ_d and ÿ_d; the other outputs
(γ¹ or the heading of (3,0), then the arm joints) hold constant targets (θ_d for the arm). The other shapes
(figure-eight, Lissajous, polyline, waypoints, speed step, and an arm path) are in
:mod:`wmm_control.reference.shapes`; :func:`make_trajectory` is the one factory (reference node, runner, render).

:class:`Trajectory` is the contract every shape keeps (the reference parameter ``shape``'s choices), checked
in test/test_contracts.py by name, signature and one real sample.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

from wmm_control.errors import ConfigError
from wmm_control.reference import shapes

__all__ = ["Trajectory", "CircleTrajectory", "SHAPES", "make_trajectory"]


@runtime_checkable
class Trajectory(Protocol):
    """A desired output trajectory y_d(t) (p outputs, the order of (9)) with exact first and second derivatives."""

    p: int  #: number of outputs

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """y_d(t), ẏ_d(t), ÿ_d(t), (p,) each, at t [s] (fresh arrays: callers may keep them)."""

    def sample_many(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The samples at times (N,) [s] stacked, (N, p) each (a preview window)."""


class CircleTrajectory:
    """A circle for P_R plus constant targets for the remaining outputs; ``sample(t)`` → (y_d, ẏ_d, ÿ_d)."""

    def __init__(self, center, radius: float, omega: float, phase0: float, targets):
        self.center = np.asarray(center, dtype=float)
        if self.center.shape != (2,):
            raise ConfigError(f"center: expected 2 values [m], got {self.center.size}")
        if not radius >= 0:
            raise ConfigError(f"radius: expected ≥ 0, got {radius}")
        self.radius, self.omega, self.phase0 = float(radius), float(omega), float(phase0)
        self.targets = np.asarray(targets, dtype=float)
        self.p = 2 + self.targets.size
        # sample()'s constants: the rows' fixed parts (copied per call) and the circle's amplitudes r ω, −r ω²
        self._y0 = np.concatenate((self.center, self.targets))
        self._zeros = np.zeros(self.p)
        self._cx, self._cy = self.center.tolist()
        r, w = self.radius, self.omega
        self._rw, self._rww = r * w, -r * w * w

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """y_d(t), ẏ_d(t), ÿ_d(t) (fresh arrays: callers may keep them)."""
        th = self.omega * t + self.phase0
        c, s = math.cos(th), math.sin(th)
        r, rw, rww = self.radius, self._rw, self._rww
        y, yd, ydd = self._y0.copy(), self._zeros.copy(), self._zeros.copy()
        y[0], y[1] = self._cx + r * c, self._cy + r * s  # P_R,d = c + r [cos θ, sin θ]
        yd[0], yd[1] = rw * -s, rw * c  # r ω [−sin θ, cos θ]
        ydd[0], ydd[1] = rww * c, rww * s  # −r ω² [cos θ, sin θ]
        return y, yd, ydd

    def sample_many(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Stacked samples (N×p each) for a preview window."""
        out = [self.sample(float(t)) for t in times]
        return tuple(np.array([o[i] for o in out]) for i in range(3))  # type: ignore[return-value]


#: shape → the trajectory of P_R from the reference parameters P and the constant targets of the other outputs
SHAPES = {
    "circle": lambda P, tg: CircleTrajectory(P["center"], P["radius"], P["omega"], P["phase0"], tg),
    "figure_eight": lambda P, tg: shapes.FigureEight(P["center"], P["size"], P["omega"], P["phase0"], tg),
    "lissajous": lambda P, tg: shapes.Lissajous(P["center"], P["size"], P["frequencies"], P["omega"], P["phase0"],
                                                tg),
    "polyline": lambda P, tg: shapes.Polyline(P["points"], P["speed"], tg),
    "waypoints": lambda P, tg: shapes.Waypoints(P["points"], P["times"], tg),
    "speed_step": lambda P, tg: shapes.SpeedStep(P["center"], P["radius"], P["omega"], P["omega1"], P["t_step"],
                                                 P["blend_s"], P["phase0"], tg),
}


def make_trajectory(params: dict, n_extra: int, n_arm: int) -> Trajectory:
    """The reference node's trajectory from its parameters: ``shape`` picks the path of P_R (only that shape's
    parameters are checked), the γ¹/φ outputs hold extra_targets, the arm joints arm_targets, or follow
    arm_points at arm_times when those are given (docs/trajectories.md)."""
    build = SHAPES.get(params["shape"])
    if build is None:
        raise ConfigError(f"shape: expected one of {', '.join(SHAPES)}, got {params['shape']!r}")
    arm = list(params["arm_targets"])
    if len(arm) != n_arm:
        raise ConfigError(f"arm_targets: expected {n_arm} angles (one per arm joint), got {len(arm)}")
    extra = list(params["extra_targets"]) or [0.0] * n_extra
    if len(extra) != n_extra:
        raise ConfigError(f"extra_targets: expected {n_extra} values (the γ¹/φ outputs), got {len(extra)}")
    traj = build(params, extra + arm)
    arm_points = params.get("arm_points", [])
    if not arm_points:  # arm_times is read only with arm_points (so it may be set first, live)
        return traj
    if n_arm == 0:
        raise ConfigError("arm_points: expected none, the robot has no arm joints")
    return shapes.ArmPath(traj, params["arm_times"], arm_points, n_arm)
