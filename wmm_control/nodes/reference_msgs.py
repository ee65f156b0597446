"""/reference (trajectory_msgs/JointTrajectory) ↔ the controller's preview window, through rclpy's messages.

joint_names = output names; header.stamp = window start; points carry positions / velocities / accelerations =
y_d, ẏ_d, ÿ_d and time_from_start. The messages the stack writes by hand (state, commands, internals, /clock)
are :mod:`wmm_control.wire`; this one is written and read as an rclpy message object (one per preview window,
not per step).
"""

from __future__ import annotations

import array

import numpy as np
from builtin_interfaces.msg import Duration
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from wmm_control.nodes.preview import PreviewWindow
from wmm_control.protocol import NS, Reason, stamp_ok
from wmm_control.wire.clock import set_stamp, stamp_ns

__all__ = ["reference_message", "read_reference"]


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
    """(window, None) from a JointTrajectory whose joint_names are the controller's outputs (any order),
    or (None, reason) when it is malformed or non-finite."""
    jn = list(msg.joint_names)
    if sorted(jn) != sorted(names) or len(jn) != len(names):
        return None, Reason.REFERENCE_WRONG_NAMES
    perm = [jn.index(nm) for nm in names]
    pts = msg.points
    if not pts:
        return None, Reason.REFERENCE_EMPTY
    k = len(jn)
    if not stamp_ok(msg.header.stamp.sec, msg.header.stamp.nanosec):
        return None, Reason.BAD_STAMP
    start = stamp_ns(msg.header.stamp)
    t_ns, rows = [], ([], [], [])
    for pt in pts:
        if len(pt.positions) != k or len(pt.velocities) != k or len(pt.accelerations) != k or \
                not stamp_ok(pt.time_from_start.sec, pt.time_from_start.nanosec):
            return None, Reason.REFERENCE_MALFORMED
        t_ns.append(start + pt.time_from_start.sec * NS + pt.time_from_start.nanosec)
        rows[0].append(pt.positions)
        rows[1].append(pt.velocities)
        rows[2].append(pt.accelerations)
    Y, Yd, Ydd = (np.array(r, dtype=float)[:, perm] for r in rows)
    if not (np.all(np.isfinite(Y)) and np.all(np.isfinite(Yd)) and np.all(np.isfinite(Ydd))):
        return None, Reason.REFERENCE_NONFINITE
    try:
        return PreviewWindow(t_ns, Y, Yd, Ydd), None
    except ValueError:
        return None, Reason.REFERENCE_MALFORMED
