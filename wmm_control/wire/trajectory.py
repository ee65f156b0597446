"""trajectory_msgs/JointTrajectory read raw (ROS-free): the controller's /reference and ``~/joint_trajectory``.

A rolling horizon of 10 s at preview_dt = 0.01 s is a message of ~1,100 points (~150 kB). rclpy's
deserializer builds a Python object per point (~12 ms for that message, on the controller's executor, so a
1 kHz loop would miss a dozen periods at each republish); this walk reads the same bytes in ~2 ms. Layout
(XCDR1, :mod:`wmm_control.wire.cdr`): header (stamp int32 sec, uint32 nanosec, string frame_id), string[]
joint_names, then per point float64[] positions, velocities, accelerations, effort and time_from_start
(int32 sec, uint32 nanosec). Checked against rclpy's serializer in test_wire_trajectory (both endiannesses).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from wmm_control.wire.cdr import _align, _double_seq, _endian, _skip_string, string_seq
from wmm_control.wire.errors import CdrError

__all__ = ["JointTrajectoryData", "read_joint_trajectory", "trajectory_stamp", "trajectory_tag", "TRAJECTORY_TAG"]

#: /reference header.frame_id = "trajectory <ns>": the sim time the reference node made the trajectory its
#: windows sample (start-up, an accepted parameter change): a live goal yields to a trajectory made after it.
TRAJECTORY_TAG = "trajectory "


def trajectory_tag(made_ns: int) -> str:
    return f"{TRAJECTORY_TAG}{int(made_ns)}"


def trajectory_stamp(frame_id: str) -> int | None:
    """The sim time [ns] a /reference window's trajectory was made (its header.frame_id), None when untagged."""
    if not frame_id.startswith(TRAJECTORY_TAG):
        return None
    try:
        return int(frame_id[len(TRAJECTORY_TAG):])
    except ValueError:
        return None


@dataclass
class JointTrajectoryData:
    """What a JointTrajectory says, as recorded: header stamp (sec, nanosec), joint names, and per point the
    time_from_start (sec, nanosec) and its positions / velocities / accelerations (each a float64 array, maybe
    empty or of another length than the names: the reader checks)."""

    stamp: tuple[int, int]
    names: list[str]
    times: list[tuple[int, int]]
    positions: list[np.ndarray]
    velocities: list[np.ndarray]
    accelerations: list[np.ndarray]
    frame_id: str = ""


def read_joint_trajectory(buf) -> JointTrajectoryData:
    """Decode a serialized trajectory_msgs/JointTrajectory (CdrError: the bytes are not that layout)."""
    try:
        e = _endian(buf)
        sec, nsec = struct.unpack_from(e + "iI", buf, 4)
        start = 4 + 8 + 4
        end = _skip_string(buf, 4 + 8, e)  # header.frame_id
        frame_id = bytes(buf[start:max(end - 1, start)]).decode()
        names, off = string_seq(buf, end, e)
        off = _align(off, 4)
        (npts,) = struct.unpack_from(e + "I", buf, off)
        off += 4
        if npts > len(buf):  # (each point takes at least 24 bytes: a count that large is damage)
            raise CdrError(f"{npts} points in {len(buf)} bytes")
        dtype = np.dtype(e + "f8")
        times, seqs = [], ([], [], [])
        for _ in range(npts):
            for k in range(4):  # positions, velocities, accelerations, effort
                data, n = _double_seq(buf, off, e)
                if k < 3:
                    seqs[k].append(np.frombuffer(buf, dtype, n, data) if n else np.zeros(0))
                off = data + 8 * n
            off = _align(off, 4)
            times.append(struct.unpack_from(e + "iI", buf, off))
            off += 8
    except (struct.error, UnicodeDecodeError, ValueError) as err:
        raise CdrError(f"truncated or damaged JointTrajectory ({err})") from err
    return JointTrajectoryData((sec, nsec), names, times, *seqs, frame_id=frame_id)
