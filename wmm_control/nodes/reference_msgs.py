"""/reference (trajectory_msgs/JointTrajectory) ↔ the controller's preview window, through rclpy's messages.

joint_names = output names; header.stamp = window start; points carry positions / velocities / accelerations =
y_d, ẏ_d, ÿ_d and time_from_start. The messages the stack writes by hand (state, commands, internals, /clock)
are :mod:`wmm_control.wire`; this one is written as an rclpy message object (one per preview window, not per
step) and read raw by the controller (:mod:`wmm_control.wire.trajectory`) or from a message object.
"""

from __future__ import annotations

import array

import numpy as np
from builtin_interfaces.msg import Duration
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from wmm_control.nodes.preview import PreviewWindow
from wmm_control.protocol import NS, Reason, stamp_ok
from wmm_control.wire.clock import set_stamp
from wmm_control.wire.errors import CdrError
from wmm_control.wire.trajectory import JointTrajectoryData, read_joint_trajectory

__all__ = ["reference_message", "read_reference", "read_reference_raw", "window_of"]


def reference_message(names: list[str], start_ns: int, t_ns: list[int], Y: np.ndarray, Yd: np.ndarray,
                      Ydd: np.ndarray) -> JointTrajectory:
    """A preview window as a JointTrajectory (header.stamp = window start, time_from_start = offsets)."""
    msg = JointTrajectory()
    set_stamp(msg.header.stamp, start_ns)
    msg.joint_names = list(names)
    points = []
    for k, t in enumerate(t_ns):
        pt = JointTrajectoryPoint()
        pt.positions = array.array("d", Y[k].tobytes())
        pt.velocities = array.array("d", Yd[k].tobytes())
        pt.accelerations = array.array("d", Ydd[k].tobytes())
        sec, nsec = divmod(int(t - start_ns), NS)
        pt.time_from_start = Duration(sec=sec, nanosec=nsec)
        points.append(pt)
    msg.points = points
    return msg


def read_reference(msg: JointTrajectory, names: list[str]) -> tuple[PreviewWindow | None, str | None]:
    """(window, None) from a JointTrajectory message object whose joint_names are the controller's outputs (any
    order), or (None, reason) when it is malformed or non-finite."""
    data = JointTrajectoryData((msg.header.stamp.sec, msg.header.stamp.nanosec), list(msg.joint_names),
                               [(p.time_from_start.sec, p.time_from_start.nanosec) for p in msg.points],
                               [p.positions for p in msg.points], [p.velocities for p in msg.points],
                               [p.accelerations for p in msg.points])
    return window_of(data, names)


def read_reference_raw(raw: bytes, names: list[str]) -> tuple[PreviewWindow | None, str | None]:
    """:func:`read_reference` of the serialized message (:mod:`wmm_control.wire.trajectory`: no rclpy object per
    point, the controller reads a 10 s horizon in ~2 ms)."""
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
        return PreviewWindow(t_ns, Y, Yd, Ydd), None
    except ValueError:
        return None, Reason.REFERENCE_MALFORMED
