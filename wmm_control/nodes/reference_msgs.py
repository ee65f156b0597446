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

from wmm_control.reference.preview import PreviewWindow, window_of
from wmm_control.protocol import NS
from wmm_control.wire.clock import set_stamp
from wmm_control.wire.trajectory import JointTrajectoryData, trajectory_tag

__all__ = ["reference_message", "read_reference"]


def reference_message(names: list[str], start_ns: int, t_ns: list[int], Y: np.ndarray, Yd: np.ndarray,
                      Ydd: np.ndarray, made_ns: int | None = None) -> JointTrajectory:
    """A preview window as a JointTrajectory (header.stamp = window start, time_from_start = offsets;
    header.frame_id = "trajectory <made_ns>" when given: when the trajectory was made, wire.trajectory)."""
    msg = JointTrajectory()
    set_stamp(msg.header.stamp, start_ns)
    if made_ns is not None:
        msg.header.frame_id = trajectory_tag(made_ns)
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
                               [p.accelerations for p in msg.points], frame_id=msg.header.frame_id)
    return window_of(data, names)
