"""Fast CDR decoding of the two high-rate message types the analysis reads (ROS-free, numpy).

A 60 s run at 1 kHz has 60 000 /joint_states, /odom and internals messages each; decoding them with
rosbags' generic deserializer takes ~80 µs per internals message (40 names). These two functions read the
fields in place: names are decoded once and reused while the name block's bytes repeat, numbers are
``numpy.frombuffer`` views. Layout: XCDR1 little/big endian, alignment relative to the byte after the
4-byte encapsulation header (the ROS 2 default). :func:`joint_state` and :func:`odometry` are checked
against rosbags' deserializer in the tests.
"""

from __future__ import annotations

import struct

import numpy as np

__all__ = ["joint_state", "odometry", "JointStateNames"]

_OFF = 4  # encapsulation header


def _align(pos: int, n: int) -> int:
    return pos + (-(pos - _OFF) % n)


class JointStateNames:
    """Cache of the last decoded ``name`` block (the names of a topic rarely change)."""

    def __init__(self) -> None:
        self.block: bytes = b""
        self.names: tuple[str, ...] = ()


_HEADER = {False: struct.Struct("<iII"), True: struct.Struct(">iII")}  # stamp sec, nanosec, len(frame_id)
_U32 = {False: struct.Struct("<I"), True: struct.Struct(">I")}


def _header(raw: bytes, big: bool) -> tuple[int, int]:
    """std_msgs/Header at the start: (stamp [ns], position after frame_id)."""
    sec, nsec, flen = _HEADER[big].unpack_from(raw, _OFF)
    return sec * 1_000_000_000 + nsec, _OFF + 12 + flen


def _f64(raw: bytes, pos: int, u32: struct.Struct, big: bool) -> tuple[np.ndarray, int]:
    pos = _align(pos, 4)
    (n,) = u32.unpack_from(raw, pos)
    pos += 4
    if n:
        pos = _align(pos, 8)
    arr = np.frombuffer(raw, dtype=">f8" if big else "<f8", count=n, offset=pos)
    return arr, pos + 8 * n


def joint_state(raw: bytes, cache: JointStateNames | None = None):
    """sensor_msgs/JointState → (stamp [ns], names, position, velocity, effort) (arrays are read-only views)."""
    big = not raw[1] & 1
    u32 = _U32[big]
    t_ns, pos = _header(raw, big)
    pos = _align(pos, 4)
    (n,) = u32.unpack_from(raw, pos)
    start = pos
    pos += 4
    if cache is not None and cache.block and raw.startswith(cache.block, start):
        names, pos = cache.names, start + len(cache.block)
    else:
        out = []
        for _ in range(n):
            pos = _align(pos, 4)
            (ln,) = u32.unpack_from(raw, pos)
            out.append(raw[pos + 4:pos + 3 + ln].decode())
            pos += 4 + ln
        names = tuple(out)
        if cache is not None:
            cache.block, cache.names = bytes(raw[start:pos]), names
    position, pos = _f64(raw, pos, u32, big)
    velocity, pos = _f64(raw, pos, u32, big)
    effort, pos = _f64(raw, pos, u32, big)
    return t_ns, names, position, velocity, effort


def odometry(raw: bytes) -> tuple[int, np.ndarray, np.ndarray]:
    """nav_msgs/Odometry → (stamp [ns], pose [x, y, z, qx, qy, qz, qw], twist [vx, vy, vz, wx, wy, wz])."""
    big = not raw[1] & 1
    u32 = _U32[big]
    t_ns, pos = _header(raw, big)
    pos = _align(pos, 4)
    (ln,) = u32.unpack_from(raw, pos)  # child_frame_id
    pos = _align(pos + 4 + ln, 8)
    dt = ">f8" if big else "<f8"
    pose = np.frombuffer(raw, dtype=dt, count=7, offset=pos)
    pos += 8 * (7 + 36)  # pose, pose covariance
    twist = np.frombuffer(raw, dtype=dt, count=6, offset=pos)
    return t_ns, pose, twist
