r"""A preview window of the reference: samples (t_i, y_d, ẏ_d, ÿ_d) and their exact or interpolated value.

ROS-free: the controller node fills it from a serialized trajectory_msgs/JointTrajectory (:func:`read_reference_raw`),
the bag analysis from the recorded /reference; tests use it directly.
Times are integer nanoseconds (what the messages carry), so a tick that falls on a sample reads that
sample exactly (the default preview_dt divides the control period's grid). Between samples the window is
the quintic Hermite interpolant of positions, velocities and accelerations at both ends, exact for
polynomials of degree ≤ 5: with h = t_{i+1} − t_i and s = (t − t_i)/h,

.. math::  y(s) = H_0 y_i + h H_1 \dot y_i + h^2 H_2 \ddot y_i
                 + h^2 H_3 \ddot y_{i+1} + h H_4 \dot y_{i+1} + H_5 y_{i+1}.

For the circle (r = 2 m, ω = 0.2 rad/s) at preview_dt = 0.01 s its error is far below 1e-12.
"""

from __future__ import annotations

from bisect import bisect_right

import numpy as np

from wmm_control.protocol import NS, Reason, stamp_ok
from wmm_control.wire.errors import CdrError
from wmm_control.wire.trajectory import JointTrajectoryData, read_joint_trajectory, trajectory_stamp

__all__ = ["PreviewWindow", "hermite5", "read_reference_raw", "window_of"]


def _basis(s: float) -> np.ndarray:
    """Rows H, dH/ds, d²H/ds² of the six quintic Hermite basis functions at s."""
    s2, s3 = s * s, s * s * s
    s4, s5 = s3 * s, s3 * s2
    return np.array((
        (1 - 10 * s3 + 15 * s4 - 6 * s5, s - 6 * s3 + 8 * s4 - 3 * s5, 0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5,
         0.5 * s3 - s4 + 0.5 * s5, -4 * s3 + 7 * s4 - 3 * s5, 10 * s3 - 15 * s4 + 6 * s5),
        (-30 * s2 + 60 * s3 - 30 * s4, 1 - 18 * s2 + 32 * s3 - 15 * s4, s - 4.5 * s2 + 6 * s3 - 2.5 * s4,
         1.5 * s2 - 4 * s3 + 2.5 * s4, -12 * s2 + 28 * s3 - 15 * s4, 30 * s2 - 60 * s3 + 30 * s4),
        (-60 * s + 180 * s2 - 120 * s3, -36 * s + 96 * s2 - 60 * s3, 1 - 9 * s + 18 * s2 - 10 * s3,
         3 * s - 12 * s2 + 10 * s3, -24 * s + 84 * s2 - 60 * s3, 60 * s - 180 * s2 + 120 * s3)))


def _coefficients(h: float, y0, v0, a0, y1, v1, a1) -> np.ndarray:
    """The 6×p data the basis multiplies: [y0, h v0, h² a0, h² a1, h v1, y1]."""
    return np.vstack((y0, h * v0, h * h * a0, h * h * a1, h * v1, y1))


def hermite5(s: float, h: float, y0, v0, a0, y1, v1, a1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic Hermite value, first and second time derivative at s ∈ [0, 1] of an interval of length h."""
    out = _basis(s) @ _coefficients(h, y0, v0, a0, y1, v1, a1)
    return out[0], out[1] / h, out[2] / (h * h)


class PreviewWindow:
    """Samples of y_d, ẏ_d, ÿ_d at increasing times ``t_ns`` (N), rows of ``Y``, ``Yd``, ``Ydd`` (N×p)."""

    def __init__(self, t_ns: list[int], Y: np.ndarray, Yd: np.ndarray, Ydd: np.ndarray):
        self.t_ns = list(t_ns)
        self.Y, self.Yd, self.Ydd = Y, Yd, Ydd
        if len(self.t_ns) < 1 or any(b <= a for a, b in zip(self.t_ns, self.t_ns[1:])):
            raise ValueError("preview window: sample times must be strictly increasing")
        self.start_ns, self.end_ns = self.t_ns[0], self.t_ns[-1]
        self.made_ns: int | None = None  # when the trajectory it samples was made (a /reference window's tag)
        self._interval = -1
        self._C = np.zeros((6, Y.shape[1] if Y.ndim == 2 else 0))

    def covers(self, t_ns: int) -> bool:
        """Whether t lies in [first sample, last sample]."""
        return self.start_ns <= t_ns <= self.end_ns

    def hold(self, t_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The point held at a t the window does not cover: its nearest end's y_d with ẏ_d = ÿ_d = 0 (the robot is
        asked to stop there; zero effort is not a safe state for a moving mobile manipulator)."""
        y = self.Y[0] if t_ns < self.start_ns else self.Y[-1]
        zero = np.zeros_like(y)
        return y.copy(), zero, zero.copy()

    def sample(self, t_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(y_d, ẏ_d, ÿ_d) at t, or None when the window does not cover t."""
        if not self.start_ns <= t_ns <= self.end_ns:
            return None
        i = bisect_right(self.t_ns, t_ns) - 1
        t0 = self.t_ns[i]
        if t0 == t_ns:
            return self.Y[i], self.Yd[i], self.Ydd[i]
        t1 = self.t_ns[i + 1]
        h = (t1 - t0) * 1e-9
        if self._interval != i:  # consecutive ticks mostly fall in one interval: keep its coefficients
            self._interval = i
            self._C = _coefficients(h, self.Y[i], self.Yd[i], self.Ydd[i], self.Y[i + 1], self.Yd[i + 1],
                                    self.Ydd[i + 1])
        out = _basis((t_ns - t0) / (t1 - t0)) @ self._C
        return out[0], out[1] / h, out[2] / (h * h)


def read_reference_raw(raw: bytes, names: list[str]) -> tuple[PreviewWindow | None, str | None]:
    """The window of a serialized JointTrajectory for the outputs ``names`` (:mod:`wmm_control.wire.trajectory`:
    no rclpy object per point; a 10 s horizon in ~7 ms), or (None, reason)."""
    try:
        data = read_joint_trajectory(raw)
    except CdrError:
        return None, Reason.REFERENCE_MALFORMED
    return window_of(data, names)


def window_of(data: JointTrajectoryData, names: list[str]) -> tuple[PreviewWindow | None, str | None]:
    """The preview window a decoded JointTrajectory holds for the outputs ``names``, or (None, reason)."""
    jn = data.names
    if sorted(jn) != sorted(names) or len(jn) != len(names):
        return None, Reason.REFERENCE_WRONG_NAMES
    perm = [jn.index(nm) for nm in names]
    if not data.times:
        return None, Reason.REFERENCE_EMPTY
    k = len(jn)
    if not stamp_ok(*data.stamp):
        return None, Reason.BAD_STAMP
    start = data.stamp[0] * NS + data.stamp[1]
    t_ns = []
    for (sec, nsec), y, v, a in zip(data.times, data.positions, data.velocities, data.accelerations):
        if len(y) != k or len(v) != k or len(a) != k or not stamp_ok(sec, nsec):
            return None, Reason.REFERENCE_MALFORMED
        t_ns.append(start + sec * NS + nsec)
    Y, Yd, Ydd = (np.array(r, dtype=float).reshape(len(t_ns), k)[:, perm]
                  for r in (data.positions, data.velocities, data.accelerations))
    if not (np.all(np.isfinite(Y)) and np.all(np.isfinite(Yd)) and np.all(np.isfinite(Ydd))):
        return None, Reason.REFERENCE_NONFINITE
    try:
        window = PreviewWindow(t_ns, Y, Yd, Ydd)
    except ValueError:
        return None, Reason.REFERENCE_MALFORMED
    window.made_ns = trajectory_stamp(data.frame_id)
    return window, None
