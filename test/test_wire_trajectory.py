"""The raw JointTrajectory reader (wmm_control.wire.trajectory) against rclpy's serializer: every field of
messages rclpy wrote, both endiannesses, and the controller's window from the raw bytes equal to the one from
the message object; damaged bytes give CdrError (a reason in the controller), never an exception."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from wmm_control.nodes.reference_msgs import read_reference, reference_message
from wmm_control.reference.preview import read_reference_raw
from wmm_control.wire.errors import CdrError
from wmm_control.wire.trajectory import read_joint_trajectory

floats = st.floats(allow_nan=False, allow_infinity=False, width=64)


def _big_endian(raw: bytes) -> bytes:
    """The same JointTrajectory in big-endian XCDR1 (re-encoded field by field from the little-endian walk)."""
    import struct

    d = read_joint_trajectory(raw)
    out = bytearray(b"\x00\x00\x00\x00")

    def pad(n):
        while (len(out) - 4) % n:
            out.append(0)

    def u32(v):
        pad(4)
        out.extend(struct.pack(">I", v))

    def string(s):
        b = s.encode() + b"\x00"
        u32(len(b))
        out.extend(b)

    pad(4)
    out.extend(struct.pack(">iI", *d.stamp))
    string("frame")
    u32(len(d.names))
    for n in d.names:
        string(n)
    u32(len(d.times))
    for t, y, v, a in zip(d.times, d.positions, d.velocities, d.accelerations):
        for seq in (y, v, a, np.zeros(0)):
            u32(len(seq))
            if len(seq):
                pad(8)
                out.extend(np.asarray(seq, ">f8").tobytes())
        pad(4)
        out.extend(struct.pack(">iI", *t))
    return bytes(out)


@settings(max_examples=60, deadline=None)
@given(names=st.lists(st.sampled_from(["x_R", "y_R", "arm_joint1", "arm_joint2", "ü"]), min_size=0, max_size=4,
                      unique=True),
       points=st.lists(st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999),
                                 st.lists(floats, max_size=4), st.lists(floats, max_size=4),
                                 st.lists(floats, max_size=4), st.lists(floats, max_size=2)), max_size=6),
       stamp=st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(0, 2**32 - 1)))
def test_every_field_as_rclpy_wrote_it(names, points, stamp):
    msg = JointTrajectory()
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    msg.header.frame_id = "frame"
    msg.joint_names = names
    for sec, nsec, y, v, a, f in points:
        p = JointTrajectoryPoint(positions=y, velocities=v, accelerations=a, effort=f)
        p.time_from_start.sec, p.time_from_start.nanosec = sec, nsec
        msg.points.append(p)
    raw = serialize_message(msg)
    for buf in (raw, _big_endian(raw)):
        d = read_joint_trajectory(buf)
        assert d.stamp == stamp and d.names == names
        assert d.times == [(p[0], p[1]) for p in points]
        for got, k in ((d.positions, 2), (d.velocities, 3), (d.accelerations, 4)):
            assert [list(g) for g in got] == [list(p[k]) for p in points]


def test_the_raw_window_is_the_message_objects_window():
    t = [1_000_000_000 + 10_000_000 * i for i in range(1_101)]
    rng = np.random.default_rng(7)
    Y, Yd, Ydd = (rng.standard_normal((len(t), 4)) for _ in range(3))
    names = ["x_R", "y_R", "arm_joint1", "arm_joint2"]
    msg = reference_message(names, t[0], t, Y, Yd, Ydd)
    raw = serialize_message(msg)
    order = ["arm_joint2", "x_R", "arm_joint1", "y_R"]  # the controller's order may differ
    a, ra = read_reference(msg, order)
    b, rb = read_reference_raw(raw, order)
    assert ra is rb is None and a.t_ns == b.t_ns == t
    for A, B in ((a.Y, b.Y), (a.Yd, b.Yd), (a.Ydd, b.Ydd)):
        assert np.array_equal(A, B)
    assert np.array_equal(b.Y[:, 0], Y[:, 3]) and np.array_equal(b.Yd[:, 1], Yd[:, 0])
    for tt in (t[0], t[3] + 3_000_000, t[-1]):
        assert all(np.array_equal(x, y) for x, y in zip(a.sample(tt), b.sample(tt)))


@pytest.mark.parametrize("cut", [0, 3, 10, 40, 200, 1000, 1630])  # (the message's own bytes end at 1,644:
# rclpy's serializer appends unused buffer bytes, so a cut near its end removes nothing)
def test_damaged_bytes_are_a_reason_not_an_exception(cut):
    t = [10_000_000 * i for i in range(20)]
    Y = np.ones((20, 2))
    raw = bytes(serialize_message(reference_message(["a", "b"], 0, t, Y, Y, Y)))
    bad = raw[:cut]
    with pytest.raises(CdrError):
        read_joint_trajectory(bad)
    assert read_reference_raw(bad, ["a", "b"]) == (None, "reference_malformed")
    assert read_reference_raw(b"\x00\x01\x00\x00" + b"\xff" * 64, ["a", "b"])[1] == "reference_malformed"
