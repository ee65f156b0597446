"""Messages of the nodes without DDS: CDR in place vs rclpy's serializer, state round trips, φ unwrapping,
rejection of malformed / non-finite messages, commands, internals, reference windows and their sampling."""

import array
import math

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from wmm_control.model.description import load_description
from wmm_control.model.robot import build_robot
from wmm_control.wire import cdr
from wmm_control.nodes.reference_msgs import read_reference, reference_message
from wmm_control.wire import (CommandDecoder, CommandEncoder, InternalsEncoder, JointCommandDecoder,
                              JointCommandEncoder, StateDecoder, StateEncoder, actuator_order, internal_names,
                              joint_names)
from wmm_control.reference.preview import PreviewWindow, hermite5
from wmm_control.errors import ConfigError

pytestmark = pytest.mark.timeout(60)


@pytest.fixture(scope="module")
def robot():
    return build_robot("wmm_2_0.xml", [0.0, 0.0])


def odom_bytes(t_ns, x, y, yaw, vx=0.0, vy=0.0, wz=0.0, frame="odom", child="base_link"):
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 10**9)
    msg.header.frame_id, msg.child_frame_id = frame, child
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.angular.z = vx, vy, wz
    msg.pose.covariance[0] = 7.0  # non-zero covariances must not shift anything
    return serialize_message(msg)


def js_bytes(t_ns, names, pos, vel, frame=""):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 10**9)
    msg.header.frame_id = frame
    msg.name = list(names)
    msg.position, msg.velocity = array.array("d", pos), array.array("d", vel)
    msg.effort = array.array("d", [1.0] * len(names))
    return serialize_message(msg)


@pytest.mark.parametrize("frame,child", [("", ""), ("odom", "base_link"), ("ab", "abcdefg"), ("abcde", "x")])
def test_cdr_readers_agree_with_rclpy_serializer(frame, child):
    """Every frame-id length (string padding, 8-byte alignment of the pose) is read at the right offsets."""
    t, vals = cdr.read_odometry(odom_bytes(3_000_000_007, 1.5, -2.5, 0.4, 0.7, 0.1, -0.2, frame, child))
    assert t == 3_000_000_007
    assert vals == pytest.approx((1.5, -2.5, 0.0, 0.0, math.sin(0.2), math.cos(0.2), 0.7, 0.1, -0.2), abs=0)
    names = ["a", "bcd", child or "z", "wheel_left"]
    buf = js_bytes(12, names, [1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0], frame)
    reader = cdr.JointStateReader()
    for renamed in (True, False):  # slow path, then the fast path on the cached layout
        t, pos, vel, changed = reader.read(buf)
        assert (t, pos, vel, changed) == (12, (1.0, 2.0, 3.0, 4.0), (5.0, 6.0, 7.0, 8.0), renamed)
    assert reader.names == names
    msg = Float64MultiArray(data=array.array("d", [1.0, -2.0, 3.5]))
    msg.layout.dim = [MultiArrayDimension(label="actuators" + frame, size=3, stride=3)]
    assert cdr.read_float64_array(serialize_message(msg)).tolist() == [1.0, -2.0, 3.5]


def test_cdr_writers_deserialize_with_rclpy():
    """What the sim and the controller write in place is what rclpy (the recorder, ros2 topic echo) reads."""
    w = cdr.StateWriter(["wheel_right", "wheel_left", "arm_joint1"], frame_id="odom", child_frame_id="base_link")
    w.set_stamp(5_000_000_123)
    w.pos[:], w.vel[:], w.eff[:] = [1, 2, 3], [4, 5, 6], [7, 8, 9]
    w.pose[:] = [1, 2, 3, 0, 0, 0.6, 0.8]
    w.twist[:] = [1, 2, 3, 4, 5, 6]
    js = deserialize_message(bytes(w.js), JointState)
    assert (js.header.stamp.sec, js.header.stamp.nanosec) == (5, 123)
    assert js.name == ["wheel_right", "wheel_left", "arm_joint1"]
    assert list(js.position) == [1, 2, 3] and list(js.velocity) == [4, 5, 6] and list(js.effort) == [7, 8, 9]
    od = deserialize_message(bytes(w.odom), Odometry)
    assert (od.header.frame_id, od.child_frame_id) == ("odom", "base_link")
    p, o = od.pose.pose.position, od.pose.pose.orientation
    assert (p.x, p.y, p.z, o.x, o.y, o.z, o.w) == (1, 2, 3, 0, 0, 0.6, 0.8)
    assert (od.twist.twist.linear.x, od.twist.twist.angular.z) == (1, 6)
    assert not od.pose.covariance.any() and not od.twist.covariance.any()
    arr = cdr.Float64ArrayWriter("actuators", 4)
    arr.values[:] = [1, 2, 3, 4]
    cmd = deserialize_message(bytes(arr.data), Float64MultiArray)
    assert list(cmd.data) == [1, 2, 3, 4]
    assert (cmd.layout.dim[0].label, cmd.layout.dim[0].size, cmd.layout.dim[0].stride) == ("actuators", 4, 4)


def test_state_round_trip_sim_to_controller(robot):
    """q, v and the applied effort survive sim → bytes → controller (φ to rounding, the rest exactly)."""
    desc = robot.desc
    enc, dec = StateEncoder(desc), StateDecoder(desc)
    q = np.array([1.25, -0.5, 0.3, 0.4, -0.7])
    v = np.array([0.8, -0.2, 0.05, 0.3])
    tau = np.array([1.0, -2.0, 3.0, -4.0])
    js, odom = enc.encode(42_000_000, q, v, [0.1, 0.2], [1.1, 1.2], tau)
    assert dec.read_joint_states(js) is None and dec.read_odom(odom) is None
    assert dec.valid() and dec.js_ns == 42_000_000
    q2, v2 = dec.state()
    assert np.max(np.abs(q2 - q)) < 1e-15 and np.max(np.abs(v2 - v)) < 1e-15
    msg = deserialize_message(js, JointState)
    assert msg.name == joint_names(desc) == ["wheel_left", "wheel_right", "arm_joint1", "arm_joint2"]
    effort = dict(zip(msg.name, msg.effort))
    assert [effort[j] for j in desc.actuator_joints] == tau.tolist()
    od = deserialize_message(odom, Odometry)
    assert od.twist.twist.linear.x == v[0] and od.twist.twist.angular.z == v[1]  # (2,0): η = [v, φ̇]
    assert od.pose.pose.position.z == desc.chassis_height


def test_heading_is_unwrapped_across_pi_and_restarts_after_reset(robot):
    """φ from the quaternion is continuous through ±π (no 2π jump), and restarts when time goes back."""
    dec = StateDecoder(robot.desc)
    phis = np.linspace(3.0, 9.6, 40)  # more than one full turn
    got = []
    for k, phi in enumerate(phis):
        assert dec.read_odom(odom_bytes(k * 10**6, 0.0, 0.0, phi)) is None
        got.append(dec.state()[0][2])  # q = [x, y, φ, …]
    assert np.max(np.abs(np.array(got) - phis)) < 1e-12
    dec.read_odom(odom_bytes(0, 0.0, 0.0, 0.1))  # t back to 0: the history is forgotten
    assert dec.state()[0][2] == pytest.approx(0.1)


def test_malformed_and_nonfinite_state_messages_are_rejected_with_reasons(robot):
    """Each kind of bad message gets its own reason and never yields a valid state."""
    dec = StateDecoder(robot.desc)
    names = joint_names(robot.desc)
    good = js_bytes(0, names, [0.0] * 4, [0.0] * 4)
    cases = [
        (dec.read_odom, odom_bytes(0, float("nan"), 0.0, 0.0), "odom_nonfinite"),
        (dec.read_odom, odom_bytes(0, 0.0, 0.0, 0.0, wz=float("inf")), "odom_nonfinite"),
        (dec.read_odom, odom_bytes(0, 0.0, 0.0, 0.0)[:60], "odom_malformed"),
        (dec.read_odom, b"\x07\x07" + odom_bytes(0, 0.0, 0.0, 0.0)[2:], "odom_malformed"),
        (dec.read_joint_states, js_bytes(0, names[:3], [0.0] * 3, [0.0] * 3), "joint_states_missing_joint"),
        (dec.read_joint_states, js_bytes(0, names, [0.0] * 4, [0.0] * 3), "joint_states_malformed"),
        (dec.read_joint_states, js_bytes(0, names, [0.0, 0.0, float("nan"), 0.0], [0.0] * 4),
         "joint_states_nonfinite"),
        (dec.read_joint_states, good[:30], "joint_states_malformed"),
    ]
    for read, buf, reason in cases:
        assert read(buf) == reason
        assert not dec.valid()
    msg = Odometry()
    msg.pose.pose.orientation.w = 0.0  # zero quaternion
    assert dec.read_odom(serialize_message(msg)) == "odom_bad_quaternion"
    # a wheel velocity may be NaN (the controller does not use it); a steering/arm one may not
    assert dec.read_joint_states(js_bytes(0, names, [float("nan"), 0.0, 0.0, 0.0], [0.0] * 4)) is None


def test_commands_follow_the_actuators_parameter(robot):
    """The command is in the order of `actuators`; the sim maps it back to the robot file's order."""
    desc = robot.desc
    order = actuator_order(desc, ["arm_joint2", "wheel_left", "arm_joint1", "wheel_right"])
    tau = np.array([1.0, 2.0, 3.0, 4.0])  # file order: wheel_right, wheel_left, arm_joint1, arm_joint2
    buf = CommandEncoder(order).encode(tau)
    assert list(deserialize_message(buf, Float64MultiArray).data) == [4.0, 2.0, 3.0, 1.0]
    dec = CommandDecoder(order)
    assert dec.decode(buf) is None and dec.tau.tolist() == tau.tolist()
    assert CommandDecoder(np.arange(4)).decode(CommandEncoder(np.arange(3)).encode(tau[:3])) == "command_wrong_length"
    assert dec.decode(CommandEncoder(order).encode(np.array([1.0, np.nan, 0, 0]))) == "command_nonfinite"
    assert dec.decode(b"\x00\x01\x00\x00\x05") == "command_malformed"
    with pytest.raises(ConfigError, match="actuators"):
        actuator_order(desc, ["wheel_right", "wheel_left", "arm_joint1"])


def _joint_command(t_ns, frame_id, names, effort, position=()):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 10**9)
    msg.header.frame_id, msg.name, msg.effort, msg.position = frame_id, list(names), list(effort), list(position)
    return serialize_message(msg)


def test_joint_command_fast_path_decodes_as_the_full_parse(robot):
    """The sim's JointCommandDecoder parses a layout once, then reads stamp, echo and effort at the known
    offsets: every message of a stream (same layout, new values; then another layout: other names, order,
    echo width, a position sequence; malformed and non-finite ones between them) decodes exactly as
    read_joint_command and a fresh decoder (one that has seen nothing before) decode it."""
    actuators = list(robot.desc.actuators)
    order = actuator_order(robot.desc, list(reversed(actuators)))
    enc = JointCommandEncoder(order, [actuators[i] for i in order])
    stream = [enc.encode(k * 1_000_000, k + 1, np.arange(4.0) + k) for k in range(3)]
    stream += [_joint_command(5, "7", actuators, [1.0, 2.0, 3.0, 4.0]),  # echo of another width
               _joint_command(6, "8", actuators[::-1], [1.0, 2.0, 3.0, 4.0]),  # other order: mapped by name
               _joint_command(7, "9", actuators[::-1], [5.0, 6.0, 7.0, 8.0]),  # fast path, other order
               _joint_command(8, "9", actuators[::-1], [5.0, math.inf, 7.0, 8.0]),  # non-finite, fast path
               _joint_command(9, "9", actuators, [1.0, 2.0, 3.0, 4.0], position=[0.0] * 4),
               _joint_command(9, "9", ["a", "b", "c", "d"], [1.0, 2.0, 3.0, 4.0]),  # wrong names ...
               _joint_command(10, "9", ["a", "b", "c", "d"], [1.0, 2.0, 3.0, 4.0]),  # ... on the fast path
               _joint_command(11, "9", actuators[:3], [1.0, 2.0, 3.0]),  # wrong length
               stream[0][:-3],  # truncated
               stream[1], stream[2]]
    bad = bytearray(stream[1])
    bad[4:8] = (-1).to_bytes(4, "little", signed=True)  # sec < 0, same layout: the fast path's stamp check
    stream.insert(3, bytes(bad))
    reader = cdr.JointCommandReader()
    assert [reader.read(buf)[3] for buf in (stream[0], stream[1], stream[4])] == [True, False, True]  # parsed once
    dec = JointCommandDecoder(actuators)
    for buf in stream:
        fresh = JointCommandDecoder(actuators)
        want = fresh.decode(buf)
        assert dec.decode(buf) == want
        if want is None:
            t_ns, frame_id, names, effort = cdr.read_joint_command(buf)
            assert dec.stamp_ns == fresh.stamp_ns == t_ns and dec.echo == fresh.echo == int(frame_id)
            assert dec.tau.tolist() == fresh.tau.tolist() == [effort[names.index(a)] for a in actuators]
    assert [JointCommandDecoder(actuators).decode(b) for b in stream[3:]] == \
        ["bad_stamp", None, None, None, "command_nonfinite", None, "command_wrong_names", "command_wrong_names",
         "command_wrong_length", "command_malformed", None, None]


def test_internals_layout(robot):
    """Signal names as in the contract, values at their names, stamped."""
    from wmm_control.control.neural_ppf import Diagnostics

    outs = robot.outputs.output_names
    acts = ["wheel_right", "wheel_left", "arm_joint1", "arm_joint2"]
    names = internal_names(outs, acts, 2)
    assert names[:4] == ["y/x_R", "y/y_R", "y/arm_joint1", "y/arm_joint2"]
    assert names[-6:] == ["W_norm", "V_norm", "alpha/0", "alpha/1", "ok", "violated"]
    assert len(names) == 8 * 4 + 6
    p = 4
    diag = Diagnostics(y=np.arange(p) + 0.0, e=np.arange(p) + 10.0, mu=np.full(p, 0.5), eps=np.full(p, 0.1),
                       z=np.full(p, 0.2), W_norm=3.0, V_norm=4.0, alpha=np.array([0.7, 0.8]),
                       tau_cmd=np.array([30.0, -1.0, 2.0, 3.0]), violated=np.array([True, False, True, False]))
    buf = InternalsEncoder(outs, acts, 2, np.arange(4)).encode(7_000_000, np.full(p, 9.0), diag,
                                                               np.array([20.0, -1.0, 2.0, 3.0]))
    msg = deserialize_message(buf, JointState)
    val = dict(zip(msg.name, msg.position))
    assert msg.name == names + ["law_failures"] and msg.header.stamp.nanosec == 7_000_000
    assert val["y_d/x_R"] == 9.0 and val["e/arm_joint2"] == 13.0 and val["tau_cmd/wheel_right"] == 30.0
    assert val["tau/wheel_right"] == 20.0 and val["alpha/1"] == 0.8 and val["ok"] == 1.0 and val["violated"] == 2.0
    assert val["law_failures"] == 0.0


def test_reference_window_round_trip_and_sampling():
    """Samples read back exactly (any name order); between them the quintic Hermite interpolant is exact
    for a degree-5 polynomial; outside the window there is no sample; bad windows are refused."""
    c = np.array([[0.3, -1.0, 0.5, 2.0, -0.25, 0.125], [1.0, 0.0, 0.0, 0.0, 0.0, 1.0]])  # coefficients, 2 outputs

    def poly(t, d=0):
        pw = np.arange(6)
        coef = c * np.array([math.perm(k, d) if k >= d else 0 for k in pw])
        return coef @ np.where(pw >= d, t ** np.clip(pw - d, 0, None), 0.0)

    start = 2_000_000_000
    t_ns = [start + i * 10_000_000 for i in range(11)]
    T = np.array(t_ns) * 1e-9
    Y, Yd, Ydd = (np.array([poly(t, d) for t in T]) for d in range(3))
    msg = reference_message(["b", "a"], start, t_ns, Y[:, ::-1], Yd[:, ::-1], Ydd[:, ::-1])
    win, reason = read_reference(msg, ["a", "b"])
    assert reason is None and win.start_ns == start and win.end_ns == t_ns[-1]
    y, yd, ydd = win.sample(t_ns[3])
    assert y.tolist() == Y[3].tolist() and yd.tolist() == Yd[3].tolist()
    t = start + 34_567_891
    y, yd, ydd = win.sample(t)
    for d, got in enumerate((y, yd, ydd)):
        assert np.max(np.abs(got - poly(t * 1e-9, d))) < 1e-9
    assert win.sample(start - 1) is None and win.sample(t_ns[-1] + 1) is None
    assert read_reference(msg, ["a", "c"])[1] == "reference_wrong_names"
    bad = reference_message(["a", "b"], start, t_ns, Y + np.nan, Yd, Ydd)
    assert read_reference(bad, ["a", "b"])[1] == "reference_nonfinite"
    bad.points[2].velocities = array.array("d", [0.0])
    assert read_reference(bad, ["a", "b"])[1] == "reference_malformed"
    with pytest.raises(ValueError):
        PreviewWindow([0, 0], Y[:2], Yd[:2], Ydd[:2])


def test_hermite_basis_interpolates_end_conditions():
    """At s = 0 and s = 1 the interpolant takes the end values, rates and accelerations."""
    y0, v0, a0, y1, v1, a1 = (np.array([x]) for x in (1.0, 2.0, 3.0, -1.0, 0.5, -4.0))
    for s, want in ((0.0, (y0, v0, a0)), (1.0, (y1, v1, a1))):
        got = hermite5(s, 0.2, y0, v0, a0, y1, v1, a1)
        for g, w in zip(got, want):
            assert g == pytest.approx(w, abs=1e-12)


def test_joint_names_for_a_steered_platform():
    """Steering joints come after the wheels and before the arm, as the contract says."""
    desc = load_description("wmm_2_1.xml")
    names = joint_names(desc)
    assert names[:len(desc.wheels)] == [w.joint for w in desc.wheels]
    assert names[len(desc.wheels):len(desc.wheels) + desc.platform.s] == list(desc.steer_joints)
    assert names[-desc.n:] == list(desc.arm_joints)
