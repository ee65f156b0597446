"""The wire package (wmm_control.wire) against independent readers and writers: every encoder's bytes deserialize
with rclpy into the expected message (and re-serialize to the same layout), every decoder reads what rclpy (little
endian) and rosbags (big endian) serialize, the /clock reader refuses what is no time, and the package imports
no rclpy."""

from __future__ import annotations

import array
import math
import struct
import subprocess
import sys

import numpy as np
import pytest
from builtin_interfaces.msg import Time as TimeMsg
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from wmm_control.model.description import load_description
from wmm_control.protocol import Reason
from wmm_control.wire import (ClockWriter, CommandDecoder, CommandEncoder, InternalsEncoder, JointCommandDecoder,
                              JointCommandEncoder, StateDecoder, StateEncoder, cdr, internal_names, joint_names,
                              read_clock_ns, read_header_stamp_ns)

pytestmark = pytest.mark.timeout(60)

TS = get_typestore(Stores.ROS2_JAZZY)
ACTUATORS = ["wheel_right", "wheel_left", "arm_joint1", "arm_joint2"]


def _same_bytes_through_rclpy(buf: bytes, msgtype):
    """The rclpy message of ``buf``, checking that rclpy serializes it back to the same layout: the same bytes
    wherever rclpy writes a field (rclpy leaves the alignment padding uninitialised, so two of its own
    serializations can differ there, ours is zero; after a message ending in a sequence that follows empty ones
    it appends 8 bytes of padding)."""
    msg = deserialize_message(buf, msgtype)
    again = [serialize_message(msg) for _ in range(3)]
    assert all(len(buf) <= len(r) <= len(buf) + 8 for r in again)
    for i, b in enumerate(buf):
        assert b == 0 or any(r[i] == b for r in again), f"byte {i}"
    assert all(deserialize_message(r, msgtype) == msg for r in again)
    return msg


def _rosbags(msgtype: str, *, little: bool, **fields) -> bytes:
    """A message serialized by rosbags (the independent writer of big-endian CDR)."""
    return bytes(TS.serialize_cdr(_rosbags_msg(msgtype, **fields), msgtype, little_endian=little))


def _rosbags_msg(msgtype: str, **fields):
    T = TS.types
    stamp = T["builtin_interfaces/msg/Time"](*divmod(fields.pop("t_ns", 0), 1_000_000_000))
    if msgtype == "sensor_msgs/msg/JointState":
        return T[msgtype](T["std_msgs/msg/Header"](stamp, fields.get("frame", "")), fields["name"],
                          *(np.asarray(fields.get(k, []), dtype=float) for k in ("position", "velocity", "effort")))
    if msgtype == "nav_msgs/msg/Odometry":
        x, y, yaw = fields["pose"]
        orientation = T["geometry_msgs/msg/Quaternion"](0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
        pose = T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](x, y, 0.3), orientation)
        ux, uy, wz = fields["twist"]
        twist = T["geometry_msgs/msg/Twist"](T["geometry_msgs/msg/Vector3"](ux, uy, 0.0),
                                             T["geometry_msgs/msg/Vector3"](0.0, 0.0, wz))
        return T[msgtype](T["std_msgs/msg/Header"](stamp, "odom"), "base_link",
                          T["geometry_msgs/msg/PoseWithCovariance"](pose, np.zeros(36)),
                          T["geometry_msgs/msg/TwistWithCovariance"](twist, np.zeros(36)))
    if msgtype == "std_msgs/msg/Float64MultiArray":
        dim = T["std_msgs/msg/MultiArrayDimension"]("actuators", len(fields["data"]), len(fields["data"]))
        return T[msgtype](T["std_msgs/msg/MultiArrayLayout"]([dim], 0), np.asarray(fields["data"], dtype=float))
    return T[msgtype](stamp)  # rosgraph_msgs/msg/Clock


# -- /clock ----------------------------------------------------------------------------------------------------

@given(st.integers(-2**31, 2**31 - 1), st.integers(0, 2**32 - 1))
@settings(max_examples=200, deadline=None)
def test_read_clock_ns_agrees_with_rclpy_and_refuses_non_times(sec, nanosec):
    """Any stamp rclpy can serialize is read back exactly, or refused as clock_bad_stamp when it is no time."""
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = sec, nanosec
    got = read_clock_ns(serialize_message(msg))
    if sec >= 0 and nanosec < 1_000_000_000:
        assert got == sec * 1_000_000_000 + nanosec
    else:
        assert got is Reason.CLOCK_BAD_STAMP


@pytest.mark.parametrize("raw", [b"", b"\x00\x01\x00\x00\x07\x00", b"\x00\x01\x00\x00" + bytes(9),
                                 b"\x01\x01\x00\x00" + bytes(8), bytes(100)])
def test_read_clock_ns_refuses_malformed_payloads(raw):
    assert read_clock_ns(raw) is Reason.CLOCK_MALFORMED


@pytest.mark.parametrize("little", [True, False])
def test_clock_and_header_stamp_readers_both_endiannesses(little):
    raw = _rosbags("rosgraph_msgs/msg/Clock", little=little, t_ns=3_000_000_005)
    assert read_clock_ns(raw) == 3_000_000_005
    js = _rosbags("sensor_msgs/msg/JointState", little=little, t_ns=7_000_000_001, name=["a"], position=[1.0])
    assert read_header_stamp_ns(js) == 7_000_000_001
    assert read_header_stamp_ns(js[:11]) is None
    assert read_header_stamp_ns(b"\x00\x01\x00\x00" + struct.pack("<iI", -1, 0) + bytes(8)) is None


def test_clock_writer_is_what_rclpy_writes():
    w = ClockWriter()
    for t_ns in (0, 1, 999_999_999, 123_456_789_012):
        msg = _same_bytes_through_rclpy(w.encode(t_ns), Clock)
        assert (msg.clock.sec, msg.clock.nanosec) == divmod(t_ns, 1_000_000_000)
        assert w.encode(t_ns) == serialize_message(Clock(clock=TimeMsg(sec=t_ns // 10**9, nanosec=t_ns % 10**9)))


# -- the state -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("robot_file", ["wmm_2_0.xml", "wmm_2_1.xml", "wmm_3_0.xml"])
def test_state_encoder_is_what_rclpy_reads_and_the_decoder_reads_rclpy(robot_file):
    """The sim's /joint_states, /odom and /clock deserialize with rclpy into the contract's fields; the controller's
    decoder reads the same state from messages rclpy serialized itself."""
    desc = load_description(robot_file)
    enc, dec = StateEncoder(desc), StateDecoder(desc)
    rng = np.random.default_rng(3)
    q, v = rng.normal(size=desc.nq), rng.normal(size=desc.p)
    q[2] = 2.9
    nw = len(desc.wheels)
    tau = rng.normal(size=len(desc.actuators))
    js_buf, odom_buf = enc.encode(5_000_000_123, q, v, np.arange(nw) + 0.5, np.arange(nw) - 0.5, tau)
    js = _same_bytes_through_rclpy(js_buf, JointState)
    assert (js.header.stamp.sec, js.header.stamp.nanosec) == (5, 123) and js.name == joint_names(desc)
    assert list(js.position) == list(np.arange(nw) + 0.5) + list(q[3:])
    assert list(js.velocity) == list(np.arange(nw) - 0.5) + list(v[desc.platform.m:])
    effort = dict(zip(js.name, js.effort))
    assert [effort[j] for j in desc.actuator_joints] == tau.tolist()
    od = _same_bytes_through_rclpy(odom_buf, Odometry)
    assert (od.header.frame_id, od.child_frame_id) == ("odom", "base_link")
    assert (od.pose.pose.position.x, od.pose.pose.position.y) == (q[0], q[1])
    assert od.pose.pose.orientation.z == math.sin(q[2] / 2) and od.pose.pose.orientation.w == math.cos(q[2] / 2)
    assert _same_bytes_through_rclpy(enc.clock(5_000_000_123), Clock).clock.nanosec == 123

    # the decoder on rclpy's own serialization of the same messages (names in another order, a frame id)
    perm = list(reversed(range(len(js.name))))
    js2 = JointState(name=[js.name[i] for i in perm], position=[js.position[i] for i in perm],
                     velocity=[js.velocity[i] for i in perm], effort=[js.effort[i] for i in perm])
    js2.header = js.header
    js2.header.frame_id = "base"
    assert dec.read_joint_states(serialize_message(js2)) is None and dec.read_odom(serialize_message(od)) is None
    assert dec.valid() and dec.js_ns == dec.odom_ns == 5_000_000_123
    q2, v2 = dec.state()
    assert np.max(np.abs(q2 - q)) < 1e-14 and np.max(np.abs(v2 - v)) < 1e-12


def test_state_decoder_endianness():
    """Big-endian odometry is read as little-endian (the same state); big-endian joint states are refused."""
    desc = load_description("wmm_2_0.xml")
    names = joint_names(desc)
    t_ns, pose, twist = 2_000_000_000, (1.5, -0.5, 3.0), (0.4, 0.0, -0.3)
    states = []
    for little in (True, False):
        dec = StateDecoder(desc)
        js = _rosbags("sensor_msgs/msg/JointState", little=True, t_ns=t_ns, name=names,
                      position=[0.0, 0.0, 0.2, 0.3], velocity=[0.0, 0.0, 0.1, -0.1])
        assert dec.read_joint_states(js) is None
        odom = _rosbags("nav_msgs/msg/Odometry", little=little, t_ns=t_ns, pose=pose, twist=twist)
        assert dec.read_odom(odom) is None
        states.append([a.copy() for a in dec.state()])
    assert all(np.array_equal(a, b) for a, b in zip(*states))
    be = _rosbags("sensor_msgs/msg/JointState", little=False, t_ns=t_ns, name=names, position=[0.0] * 4,
                  velocity=[0.0] * 4)
    assert StateDecoder(desc).read_joint_states(be) == Reason.JOINT_STATES_MALFORMED


@pytest.mark.parametrize("little", [True, False])
def test_bag_readers_and_node_readers_agree(little):
    """The bag's joint_state / odometry and the nodes' readers give the same numbers (one layout walk)."""
    js = _rosbags("sensor_msgs/msg/JointState", little=little, t_ns=9, name=["a", "bcd", "ef"], frame="xy",
                  position=[1.0, 2.0, 3.0], velocity=[4.0, 5.0, 6.0], effort=[7.0, 8.0, 9.0])
    t_ns, names, pos, vel, eff = cdr.joint_state(js, cdr.JointStateNames())
    assert (t_ns, names, pos.tolist(), vel.tolist(), eff.tolist()) == (9, ("a", "bcd", "ef"), [1, 2, 3], [4, 5, 6],
                                                                       [7, 8, 9])
    od = _rosbags("nav_msgs/msg/Odometry", little=little, t_ns=11, pose=(1.0, 2.0, 0.5), twist=(3.0, 4.0, 5.0))
    assert cdr.odometry(od) == cdr.read_odometry(od) == (11, (1.0, 2.0, 0.0, 0.0, math.sin(0.25), math.cos(0.25),
                                                             3.0, 4.0, 5.0))
    bad = _rosbags("nav_msgs/msg/Odometry", little=little, t_ns=11, pose=(1.0, 2.0, 0.5), twist=(3.0, 4.0, 5.0))
    bad = bad[:4] + struct.pack("<i" if little else ">i", -1) + bad[8:]  # a stamp that is no time
    assert cdr.odometry(bad)[0] == -1_000_000_000 + 11
    with pytest.raises(cdr.StampError):
        cdr.read_odometry(bad)
    if little:
        assert cdr.JointStateReader().read(js)[:3] == (9, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0))


def _bag_joint_state(t_ns, names, pos, vel, eff, frame):
    T = TS.types
    header = T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](*divmod(t_ns, 10**9)), frame)
    return T["sensor_msgs/msg/JointState"](header, list(names), pos, vel, eff)


@pytest.mark.parametrize("little", [True, False])
def test_cdr_readers_match_rosbags(little):
    """The analysis' fast JointState/Odometry readers return what rosbags' deserializer returns (odd name
    lengths exercise the alignment, the name cache a repeated and a changed name block)."""
    cache = cdr.JointStateNames()
    for names in (["a", "bb", "ccc"], ["a", "bb", "ccc"], ["y/x_R", "e/arm_joint1"]):
        n = len(names)
        msg = _bag_joint_state(1_500_000_001, names, np.arange(n) * 0.5, np.arange(n) - 1.0, np.arange(n) * 2.0, "odd_")
        raw = bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/JointState", little_endian=little))
        t, nm, p, v, e = cdr.joint_state(raw, cache)
        assert (t, list(nm)) == (1_500_000_001, names)
        assert np.array_equal(p, msg.position) and np.array_equal(v, msg.velocity) and np.array_equal(e, msg.effort)
    Odometry = TS.types["nav_msgs/msg/Odometry"]
    m = TS.types["geometry_msgs/msg/PoseWithCovariance"]
    pose = TS.types["geometry_msgs/msg/Pose"](TS.types["geometry_msgs/msg/Point"](1.0, 2.0, 0.3),
                                              TS.types["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.6, 0.8))
    tw = TS.types["geometry_msgs/msg/Twist"](TS.types["geometry_msgs/msg/Vector3"](0.5, -0.1, 0.0),
                                            TS.types["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.25))
    header = TS.types["std_msgs/msg/Header"](TS.types["builtin_interfaces/msg/Time"](3, 4), "odom")
    od = Odometry(header, "base_link_", m(pose, np.arange(36.0)),
                  TS.types["geometry_msgs/msg/TwistWithCovariance"](tw, np.zeros(36)))
    t, vals = cdr.odometry(bytes(TS.serialize_cdr(od, "nav_msgs/msg/Odometry", little_endian=little)))
    assert (t, vals) == (3_000_000_004, (1.0, 2.0, 0.0, 0.0, 0.6, 0.8, 0.5, -0.1, 0.25))


# -- commands and internals -----------------------------------------------------------------------------------

def test_command_encoders_are_what_rclpy_reads_and_the_decoders_read_rclpy():
    order = np.array([1, 0, 3, 2])
    tau = np.array([1.0, -2.0, 3.5, -4.25])
    arr = _same_bytes_through_rclpy(CommandEncoder(order).encode(tau), Float64MultiArray)
    assert list(arr.data) == tau[order].tolist()
    assert (arr.layout.dim[0].label, arr.layout.dim[0].size, arr.layout.dim[0].stride) == ("actuators", 4, 4)
    acts = [ACTUATORS[i] for i in order]
    cmd = _same_bytes_through_rclpy(JointCommandEncoder(order, acts).encode(7_000_000_009, 42, tau), JointState)
    assert (cmd.header.stamp.sec, cmd.header.stamp.nanosec, cmd.header.frame_id) == (7, 9, "0" * 18 + "42")
    assert cmd.name == acts and list(cmd.effort) == tau[order].tolist() and not cmd.position and not cmd.velocity

    dec = CommandDecoder(order)
    msg = Float64MultiArray(data=array.array("d", tau[order]))
    msg.layout.dim = [MultiArrayDimension(label="actuators", size=4, stride=4)]
    assert dec.decode(serialize_message(msg)) is None and dec.tau.tolist() == tau.tolist()
    be = _rosbags("std_msgs/msg/Float64MultiArray", little=False, data=tau[order])
    dec2 = CommandDecoder(order)
    assert dec2.decode(be) is None and dec2.tau.tolist() == tau.tolist()  # the reader handles both endiannesses

    jdec = JointCommandDecoder(ACTUATORS)
    js = JointState(name=acts, effort=array.array("d", tau[order]))
    js.header.stamp.sec, js.header.stamp.nanosec, js.header.frame_id = 3, 4, "17"
    assert jdec.decode(serialize_message(js)) is None
    assert (jdec.stamp_ns, jdec.echo, jdec.tau.tolist()) == (3_000_000_004, 17, tau.tolist())
    be = _rosbags("sensor_msgs/msg/JointState", little=False, t_ns=5, name=acts, effort=tau[order])
    assert JointCommandDecoder(ACTUATORS).decode(be) == Reason.COMMAND_MALFORMED  # big endian: refused, as before


def test_internals_encoder_is_what_rclpy_reads():
    from wmm_control.control.neural_ppf import Diagnostics

    outs, p = ["x_R", "y_R", "arm_joint1", "arm_joint2"], 4
    diag = Diagnostics(y=np.arange(p) + 0.5, e=np.arange(p) + 10.0, mu=np.full(p, 0.5), eps=np.full(p, 0.1),
                       z=np.full(p, 0.2), W_norm=3.0, V_norm=4.0, alpha=np.array([0.7, 0.8]),
                       tau_cmd=np.array([30.0, -1.0, 2.0, 3.0]), violated=np.array([True, False, True, False]))
    buf = InternalsEncoder(outs, ACTUATORS, 2, np.arange(4)).encode(7_000_000, np.full(p, 9.0), diag,
                                                                    np.array([20.0, -1.0, 2.0, 3.0]), law_failures=3)
    msg = _same_bytes_through_rclpy(buf, JointState)
    assert msg.name == internal_names(outs, ACTUATORS, 2) + ["law_failures"]
    val = dict(zip(msg.name, msg.position))
    assert val["y/x_R"] == 0.5 and val["y_d/arm_joint2"] == 9.0 and val["law_failures"] == 3.0
    # the bag's reader of the same bytes
    _, names, pos, _, _ = cdr.joint_state(buf)
    assert list(names) == msg.name and pos.tolist() == list(msg.position)


def test_the_wire_imports_no_rclpy():
    code = ("import sys, wmm_control.wire, wmm_control.wire.cdr, wmm_control.wire.clock, wmm_control.wire.state, "
            "wmm_control.wire.commands, wmm_control.wire.internals; "
            "assert not [m for m in sys.modules if m.startswith('rclpy')], 'rclpy imported'")
    subprocess.run([sys.executable, "-c", code], check=True)
