"""Property tests (hypothesis) on every message handler of the nodes, called directly (no DDS traffic):
the controller's /joint_states + /odom and /reference handlers, the sim's command handlers (the stamped
/wmm_controller/joint_commands and the Float64MultiArray /wmm_controller/commands), protocol v2.

Whatever arrives — NaN/Inf, huge values, wrong lengths, wrong / missing / extra joint names, empty
arrays, stamps from the past or the far future, mismatched stamps, wrong echoes, garbage bytes — the handler
does not raise; the lockstep controller answers exactly the states the protocol says it answers (a complete
state, i.e. /joint_states and /odom of one stamp, that is not from the past: once, stamped with it, echoing
its /joint_states sequence number, with a finite, saturated command — zero effort when the state is
invalid; a re-offer of the state answered last: the same answer again; halves of different stamps and past
states: no answer), the lockstep sim steps only on the command that answers its pending state and applies
only finite efforts within its limit, the realtime sim applies the newest accepted command, and every
refusal is counted (reason in /diagnostics) and logged rate-limited (1st, 2nd, 4th, … occurrence).
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from wmm_control.wire.cdr import read_joint_command
from wmm_control.nodes.controller_node import ControllerNode
from wmm_control.loop_stats import Counters
from wmm_control.nodes.reference_msgs import read_reference, reference_message
from wmm_control.wire import StateDecoder, StateEncoder, joint_names
from wmm_control.nodes.ros_params import to_overrides
from wmm_control.protocol import ECHO_WIDTH
from wmm_control.reference import make_trajectory
from wmm_control.scenario import load_scenario

pytestmark = pytest.mark.timeout(180)

CONFIG = "config/paper_fig5_9.yaml"
MS = 1_000_000
WINDOW_S = 2.0  # the test's reference window [0, WINDOW_S]
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

# floats the wire can carry: NaN, ±Inf, huge, tiny, ordinary
ANY_FLOAT = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                      st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0]),
                      st.floats(-10.0, 10.0))
NAME = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_0123456789", min_size=1, max_size=12)


class Capture:
    """Stands in for a publisher or a logger: keeps what it is given."""

    def __init__(self):
        self.items = []

    def publish(self, msg):
        self.items.append(msg)

    def __getattr__(self, level):  # logger.warning / info / error(msg, **kw)
        return lambda msg, **kw: self.items.append((level, msg))


@pytest.fixture(scope="module")
def context():
    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(CONFIG, ["sim.plant=ideal"])


def _window(scn, names, n_arm):
    """A reference window over [0, WINDOW_S] sampled every ms from the scenario's trajectory."""
    traj = make_trajectory(scn.reference, n_extra=0, n_arm=n_arm)
    t_ns = [k * MS for k in range(int(WINDOW_S * 1000) + 1)]
    Y, Yd, Ydd = (np.array(a) for a in zip(*(traj.sample(t * 1e-9) for t in t_ns)))
    return reference_message(names, 0, t_ns, Y, Yd, Ydd)


@contextlib.contextmanager
def _node(make):
    node = make()
    try:
        yield node
    finally:
        node.destroy_node()


@pytest.fixture(scope="module")
def make_controller(context, scenario):
    """Makes a lockstep controller node with a valid window; its command publisher and logger captured (a
    fresh node per hypothesis example: the examples must not depend on each other)."""
    window = {}

    def make():
        node = ControllerNode(context=context, parameter_overrides=to_overrides(scenario.controller))
        if not window:
            window["raw"] = serialize_message(_window(scenario, node.outputs, len(node.nominal.desc.arm_joints)))
        node._on_reference(window["raw"], None)
        assert node.window is not None
        node._cmd_pub, node._int_pub, node._diag_pub = Capture(), Capture(), Capture()
        log = Capture()
        node.get_logger = lambda: log
        node.log = log
        return node

    return make


@pytest.fixture
def controller(make_controller):
    with _node(make_controller) as node:
        yield node


def _commands(node):
    """The commands published so far, decoded: (stamp [ns], echo (header.frame_id), names, effort)."""
    return [(t, frame, names, effort.copy()) for t, frame, names, effort in map(read_joint_command,
                                                                                 node._cmd_pub.items)]


def _efforts(node):
    return [c[3] for c in _commands(node)]


def _diag_values(node) -> dict:
    node.publish_diagnostics()
    return {kv.key: kv.value for kv in node._diag_pub.items[-1].status[0].values}


def _info(seq: int) -> dict:
    """The message info rclpy hands a raw subscription (the fields the nodes read)."""
    return {"publication_sequence_number": seq, "reception_sequence_number": seq}


def _echo(seq: int) -> str:
    return f"{seq:0{ECHO_WIDTH}d}"


# -- controller: state ---------------------------------------------------------------------------------

@st.composite
def bad_state(draw, names):
    """A (JointState, Odometry) pair with any mix of defects (or none), and the stamp offset kind."""
    stamp = draw(st.sampled_from(["now", "past", "zero", "future", "far_future", "mismatch"]))
    if draw(st.sampled_from([True, False, False, False])):  # a valid state (at any of the stamps)
        js = JointState(name=draw(st.permutations(names)))
        js.position = draw(st.lists(st.floats(-3.0, 3.0), min_size=len(names), max_size=len(names)))
        js.velocity = draw(st.lists(st.floats(-3.0, 3.0), min_size=len(names), max_size=len(names)))
        od = Odometry()
        yaw = draw(st.floats(-math.pi, math.pi))
        od.pose.pose.position.x, od.pose.pose.position.y = draw(st.floats(-5.0, 5.0)), draw(st.floats(-5.0, 5.0))
        od.pose.pose.orientation.z, od.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        od.twist.twist.linear.x, od.twist.twist.angular.z = draw(st.floats(-1.0, 1.0)), draw(st.floats(-1.0, 1.0))
        return js, od, stamp
    kind = draw(st.sampled_from(["names_ok", "shuffled", "missing", "extra", "empty", "wrong"]))
    jn = list(names)
    if kind == "shuffled":
        jn = draw(st.permutations(jn))
    elif kind == "missing":
        jn.pop(draw(st.integers(0, len(jn) - 1)))
    elif kind == "extra":
        jn.append(draw(st.text(min_size=1, max_size=8)))
    elif kind == "empty":
        jn = []
    elif kind == "wrong":
        jn = draw(st.lists(st.text(max_size=12), max_size=6))
    n = len(jn)
    n_pos = draw(st.sampled_from([n, n, 0, max(n - 1, 0), n + 1]))
    n_vel = draw(st.sampled_from([n, n, 0, max(n - 1, 0), n + 1]))
    js = JointState(name=jn, position=draw(st.lists(ANY_FLOAT, min_size=n_pos, max_size=n_pos)),
                    velocity=draw(st.lists(ANY_FLOAT, min_size=n_vel, max_size=n_vel)))
    od = Odometry()
    p, o, tw = od.pose.pose.position, od.pose.pose.orientation, od.twist.twist
    p.x, p.y = draw(ANY_FLOAT), draw(ANY_FLOAT)
    o.x, o.y, o.z, o.w = (draw(st.one_of(ANY_FLOAT, st.just(0.0))) for _ in range(4))
    tw.linear.x, tw.linear.y, tw.angular.z = draw(ANY_FLOAT), draw(ANY_FLOAT), draw(ANY_FLOAT)
    return js, od, stamp


def _stamp(msg, t_ns):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(t_ns), 10**9)


class LockstepModel:
    """What the lockstep controller must do with a stream of state halves (protocol v2): a state is
    answered once /joint_states and /odom of one stamp are both in (halves of different stamps:
    ``state_stamp_mismatch``, the newer half waits for its match; a half whose stamp cannot be read is
    dropped); a re-offer of the state answered last gets that answer again; a state from the past
    (0 < t < the last answered) is not answered (``state_stamp_past``); an invalid state is answered with
    zero effort, a valid one by the law when the window covers it, else it waits (and a newer state
    supersedes it). Stamps, validity and the per-message reasons are those of a decoder that reads the same
    messages (``shadow``)."""

    def __init__(self, desc, window_end_ns: int):
        self.shadow = StateDecoder(desc)
        self.window_end_ns = window_end_ns
        self.fresh_js = self.fresh_odom = False
        self.answer_ns = None
        self.pending = None
        self.echo = 0  # sequence number of the latest /joint_states message
        self.expected = []  # (stamp, echo, "zero" | "law" | "again") of each answer, in order
        self.rejected = Counters()

    def joint_states(self, buf: bytes, seq: int) -> None:
        reason = self.shadow.read_joint_states(buf)
        if reason:
            self.rejected.add(reason)
        self.echo, self.fresh_js = seq, True
        self._part()

    def odom(self, buf: bytes) -> None:
        reason = self.shadow.read_odom(buf)
        if reason:
            self.rejected.add(reason)
        self.fresh_odom = True
        self._part()

    def _part(self) -> None:
        if not (self.fresh_js and self.fresh_odom):
            return
        js_ns, odom_ns = self.shadow.js_ns, self.shadow.odom_ns
        if js_ns is None or js_ns != odom_ns:
            if js_ns is not None and odom_ns is not None:
                self.rejected.add("state_stamp_mismatch")
            self.fresh_js = js_ns is not None and (odom_ns is None or js_ns > odom_ns)
            self.fresh_odom = odom_ns is not None and (js_ns is None or odom_ns > js_ns)
            return
        self.fresh_js = self.fresh_odom = False
        t = js_ns
        if t == self.answer_ns:
            self.expected.append((t, self.echo, "again"))
            return
        if t == self.pending:
            return
        if self.answer_ns is not None and 0 < t < self.answer_ns:
            self.rejected.add("state_stamp_past")
            return
        if self.pending is not None:
            event("a waiting state superseded")
        self.pending = None
        if not self.shadow.valid():
            self.expected.append((t, self.echo, "zero"))
        elif 0 <= t <= self.window_end_ns:
            self.expected.append((t, self.echo, "law"))
        else:
            self.pending = t
            event("state waits for the window")
            return
        self.answer_ns = t

    def answers(self, t_ns: int, since: int) -> int:
        """Answers to the state of t among the expected ones from index ``since`` on."""
        return sum(1 for t, _, _ in self.expected[since:] if t == t_ns)

    def past(self, t_ns: int) -> bool:
        return self.answer_ns is not None and 0 < t_ns < self.answer_ns


LAW_REASONS = {"law_error", "law_nonfinite"}  # the law on a valid but extreme state: answered with zero effort


@SETTINGS
@given(data=st.data())
def test_controller_answers_every_lockstep_state_with_a_finite_saturated_command(make_controller, data):
    """Good states interleaved with arbitrary bad ones (defects above, any stamp), each half numbered by
    its publisher as DDS does: the handlers never raise; the commands are exactly the answers the protocol
    prescribes (:class:`LockstepModel`), in order, each stamped with the state it answers, echoing the
    sequence number of that state's /joint_states message, naming the actuators, finite and within
    ±limits.torque (zero effort for an invalid state, the same command again for a re-offer); every good
    state is answered exactly once — re-offered once (as the sim does) when a left-over half of a bad pair
    kept it from completing, and after a sim reset to t = 0 when an answered bad state from the far future
    made it a past one; every refusal is counted by reason; no state waits for the window at the end."""
    with _node(make_controller) as node:
        _check_lockstep_answers(node, data)


def _check_lockstep_answers(node, data):
    desc = node.nominal.desc
    enc = StateEncoder(desc)
    q0 = np.array([2.0, 0.0, 0.0, -math.pi / 4, -math.pi / 4])
    limit = node.params.values["limits.torque"]
    names = joint_names(desc)
    model, seq = LockstepModel(desc, node.window.end_ns), [0, 0]  # seq: the halves' publication numbers
    k = 1

    def send(js_buf, od_buf):
        seq[0] += 1
        node._on_joint_states(js_buf, _info(seq[0]))
        model.joint_states(js_buf, seq[0])
        seq[1] += 1
        node._on_odom(od_buf, _info(seq[1]))
        model.odom(od_buf)

    def good(t_ns):
        """A good state, re-offered once if it did not complete (and sometimes once more, as the sim does when
        an answer is lost); True when answered, exactly once per offer that completed it."""
        since = len(model.expected)
        js_b, od_b = enc.encode(t_ns, q0, np.zeros(desc.p), [0.0, 0.0], [0.0, 0.0], None)
        send(js_b, od_b)
        if not model.answers(t_ns, since) and not model.past(t_ns):
            send(js_b, od_b)  # waited for its other half: the sim re-offers the state
        assert model.answers(t_ns, since) <= 1
        if model.answers(t_ns, since) and data.draw(st.integers(0, 3)) == 0:
            send(js_b, od_b)  # a re-offer of the state answered last: the same answer again
            assert model.answers(t_ns, since) == 2 and model.expected[-1][2] == "again"
        return model.answers(t_ns, since) >= 1

    for _ in range(data.draw(st.integers(1, 6))):
        js, od, stamp = data.draw(bad_state(names))
        t_now = k * MS
        t_js = {"now": t_now, "past": max(t_now - 2 * MS, MS), "zero": 0, "future": t_now + MS,
                "far_future": t_now + 10**12, "mismatch": t_now}[stamp]
        _stamp(js, t_js)
        _stamp(od, t_js + (MS if stamp == "mismatch" else 0))
        send(serialize_message(js), serialize_message(od))
        k += 3
        if not good(k * MS):
            assert model.past(k * MS)  # answered a state from the far future: the sim is reset to t = 0
            k = 0
            assert good(0)
        k += 1
    cmds = _commands(node)
    assert [(t, frame) for t, frame, _, _ in cmds] == [(t, _echo(e)) for t, e, _ in model.expected]
    laws = 0
    for i, (_, _, kind) in enumerate(model.expected):
        _, _, jnames, tau = cmds[i]
        assert jnames == node.actuators
        assert tau.shape == (desc.p,) and np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= limit)
        if kind == "zero":
            assert np.all(tau == 0.0)
        elif kind == "again":  # the state answered last, i.e. the previous command, once more
            assert np.array_equal(tau, cmds[i - 1][3])
        else:
            laws += 1
    for _, _, kind in model.expected:
        event(f"answer: {kind}")
    for reason in model.rejected:
        event(f"refused: {reason}")
    rejected = dict(node.rejected)
    law_refusals = sum(rejected.pop(r, 0) for r in LAW_REASONS)
    assert law_refusals <= laws
    assert rejected == model.rejected
    assert node._pending_ns is None and model.pending is None


def test_bad_states_are_counted_in_diagnostics_and_logged_rate_limited(controller):
    """100 identical NaN states: 100 zero-effort answers, each stamped with its state, rejected/
    joint_states_nonfinite = 100 in /diagnostics, and only 7 warnings (occurrences 1, 2, 4, …, 64)."""
    node = controller
    desc = node.nominal.desc
    enc = StateEncoder(desc)
    q = np.array([2.0, 0.0, 0.0, math.nan, -math.pi / 4])
    for k in range(100):
        js, od = enc.encode(k * MS, q, np.zeros(desc.p), [0.0, 0.0], [0.0, 0.0], None)
        node._on_joint_states(js, None)
        node._on_odom(od, None)
    cmds = _commands(node)
    assert len(cmds) == 100 and all(np.all(c[3] == 0.0) for c in cmds)
    assert [c[0] for c in cmds] == [k * MS for k in range(100)]
    assert _diag_values(node)["rejected/joint_states_nonfinite"] == "100"
    warnings = [m for lvl, m in node.log.items if lvl == "warning" and "joint_states_nonfinite" in m]
    assert len(warnings) == 7


def test_mismatched_and_past_stamps_are_not_answered_and_counted(controller):
    """A /joint_states and /odom of different stamps: not answered (state_stamp_mismatch), the newer half
    waits and the state is answered once its matching half arrives; a state from the past (not a reset to
    t = 0): not answered (state_stamp_past); a re-offer of the state answered last: the same command again;
    the next good state is controlled normally."""
    node = controller
    desc = node.nominal.desc
    enc = StateEncoder(desc)
    q0, v0 = np.array([2.0, 0.0, 0.0, -math.pi / 4, -math.pi / 4]), np.zeros(desc.p)

    def halves(t):
        return enc.encode(t, q0, v0, [0.0, 0.0], [0.0, 0.0], None)

    def send(t_js, t_od=None):
        node._on_joint_states(halves(t_js)[0], None)
        node._on_odom(halves(t_js if t_od is None else t_od)[1], None)

    send(10 * MS)
    assert len(_commands(node)) == 1
    send(11 * MS, 12 * MS)  # mismatch: no answer
    assert len(_commands(node)) == 1 and node.rejected["state_stamp_mismatch"] == 1
    node._on_joint_states(halves(12 * MS)[0], None)  # the half that matches the odom of 12 ms
    assert [c[0] for c in _commands(node)] == [10 * MS, 12 * MS]
    send(5 * MS)  # from the past
    assert len(_commands(node)) == 2 and node.rejected["state_stamp_past"] == 1
    send(12 * MS)  # the sim re-offers the state of 12 ms
    send(13 * MS)
    cmds = _commands(node)
    assert [c[0] for c in cmds] == [10 * MS, 12 * MS, 12 * MS, 13 * MS]
    assert all(np.any(c[3] != 0.0) for c in cmds) and np.array_equal(cmds[1][3], cmds[2][3])
    values = _diag_values(node)
    assert values["rejected/state_stamp_mismatch"] == "1" and values["rejected/state_stamp_past"] == "1"
    assert values["events/reoffer_answered"] == "1"
    assert node.ticks == 3


def test_state_near_the_ppf_envelope_gives_finite_command_and_reported_violation(controller):
    """Errors on, just inside and far outside the envelope (17), where the transformation (25) diverges:
    the command stays finite and saturated, and the internals report the violation (never hidden)."""
    node = controller
    desc = node.nominal.desc
    enc = StateEncoder(desc)
    limit = node.params.values["limits.torque"]
    y_d = node.window.sample(0)[0]
    mu0, a = node.ctrl.ppf.envelope(0.0)[0], node.ctrl.ppf.a
    violated = []
    for k, frac in enumerate([0.999999, 1.0, 1.0 + 1e-12, 3.0, 1e6]):
        q = np.array([2.0, 0.0, 0.0, -math.pi / 4, -math.pi / 4])
        # arm joint 1: e = y - y_d at frac × the lower bound −a μ (y_R untouched)
        q[3] = y_d[2] - frac * a[2] * mu0[2]
        js, od = enc.encode(k * MS, q, np.zeros(desc.p), [0.0, 0.0], [0.0, 0.0], None)
        node._on_joint_states(js, None)
        node._on_odom(od, None)
    cmds = _efforts(node)
    assert len(cmds) == 5
    for tau in cmds:
        assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= limit)
    from wmm_control.wire.cdr import JointStateReader

    reader = JointStateReader()
    for buf in node._int_pub.items:
        _, pos, _, _ = reader.read(buf)
        assert all(math.isfinite(x) for x in pos)
        violated.append(pos[reader.names.index("violated")])
    assert violated[0] == 0.0 and all(v >= 1.0 for v in violated[-2:]), violated


# -- controller: reference -------------------------------------------------------------------------------

@st.composite
def trajectories(draw, names):
    """A serialized JointTrajectory with any mix of defects (or, sometimes, garbage bytes)."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.binary(max_size=64))
    kind = draw(st.sampled_from(["ok", "shuffled", "wrong", "empty_names", "valid", "valid"]))
    jn = list(names)
    if kind == "shuffled":
        jn = draw(st.permutations(jn))
    elif kind == "wrong":
        jn = draw(st.lists(st.sampled_from(names + ["x", ""]), max_size=6))
    elif kind == "empty_names":
        jn = []
    msg = JointTrajectory(joint_names=jn)
    _stamp(msg, draw(st.sampled_from([0, 10**9, 10**18])))
    pts = []
    if kind == "valid":  # well-formed and finite: taken or not by whether it covers now
        msg.joint_names = draw(st.permutations(jn))
        offsets = sorted(set(draw(st.lists(st.integers(0, 3 * 10**9), min_size=1, max_size=5))))
        for off in offsets:
            pt = JointTrajectoryPoint(**{f: draw(st.lists(st.floats(-10.0, 10.0), min_size=len(jn), max_size=len(jn)))
                                         for f in ("positions", "velocities", "accelerations")})
            pt.time_from_start.sec, pt.time_from_start.nanosec = divmod(off, 10**9)
            pts.append(pt)
        msg.points = pts
        return serialize_message(msg)
    for _ in range(draw(st.integers(0, 5))):
        lens = [draw(st.sampled_from([len(jn), len(jn), 0, len(jn) + 1])) for _ in range(3)]
        pt = JointTrajectoryPoint(**{f: draw(st.lists(ANY_FLOAT, min_size=n, max_size=n))
                                     for f, n in zip(("positions", "velocities", "accelerations"), lens)})
        pt.time_from_start.sec = draw(st.integers(-5, 5))
        pt.time_from_start.nanosec = draw(st.sampled_from([0, 1, 999_999_999]))
        pts.append(pt)
    msg.points = pts
    return serialize_message(msg)


def _parse_reference(raw: bytes, names):
    """(window, reason) as the controller must see the bytes: REFERENCE_MALFORMED when they do not deserialize."""
    try:
        msg = deserialize_message(raw, JointTrajectory)
    except Exception:  # noqa: BLE001 - rclpy raises RMWError / RuntimeError on bad bytes
        return None, "reference_malformed"
    return read_reference(msg, names)


@SETTINGS
@given(data=st.data())
def test_reference_handler_keeps_a_valid_window_or_refuses(make_controller, data):
    """Arbitrary windows (wrong / shuffled / no names, no points, ragged or non-finite samples, negative or
    repeated times, far-future stamps, garbage bytes), to a controller with or without a window: never
    raises; a window with a defect is refused and counted under its reason; a valid window that does not
    cover the current time is refused (reference_not_covering) while the window held covers it, and taken
    otherwise (then it is finite and samples at its own times); a refused window leaves the previous one."""
    with _node(make_controller) as node:
        for _ in range(data.draw(st.integers(1, 3))):
            _check_reference(node, data)


def _check_reference(node, data):
    if data.draw(st.booleans()):
        node.window = None  # as at start-up: no window yet
    before = node.window
    assert node._state_ns is None and node._pending_ns is None
    now = 0  # the time a window must cover: no state yet, so t = 0
    rejected0 = Counters(node.rejected)
    raw = data.draw(trajectories(node.outputs))
    node._on_reference(raw, None)
    window, reason = _parse_reference(raw, node.outputs)
    delta = {r: c - rejected0.get(r, 0) for r, c in node.rejected.items() if c != rejected0.get(r, 0)}
    if reason is None and not window.covers(now) and before is not None and before.covers(now):
        reason = "reference_not_covering"  # never replaces a window that covers now
    event(f"window: {reason or 'taken'}")
    if reason is not None:
        assert node.window is before and delta == {str(reason): 1}
    else:
        assert node.window is not before and delta == {}
        w = node.window
        assert (w.start_ns, w.end_ns, w.t_ns) == (window.start_ns, window.end_ns, window.t_ns)
        for i, t in enumerate(w.t_ns):
            ref = w.sample(t)
            assert ref is not None and all(np.all(np.isfinite(r)) for r in ref)
            assert np.array_equal(ref[0], window.Y[i])


# -- sim: commands ---------------------------------------------------------------------------------------

@pytest.fixture(params=["lockstep", "realtime"])
def make_sim(context, scenario, request):
    """Makes a started sim node (ideal plant) whose plant.step records the efforts it is given. Lockstep: the
    state of t = 0 is offered (pending). Realtime: as after the answer to t = 0, without the stepping thread
    (the test steps with _on_step_timer) and with a long command_timeout (the newest command is always
    fresh). A fresh node per hypothesis example (the examples must not depend on each other)."""
    overrides = {**scenario.sim, "mode": request.param, "duration": 0.0}
    if request.param == "realtime":
        overrides["command_timeout"] = 3600.0
    return lambda: _started_sim(context, overrides)


@pytest.fixture
def sim(make_sim):
    with _node(make_sim) as node:
        yield node


def _started_sim(context, overrides):
    from wmm_sim.nodes.sim_node import SimNode

    node = SimNode(context=context, parameter_overrides=to_overrides(overrides))
    applied = []
    step = node.plant.step

    def recording_step(tau):
        applied.append(np.array(tau, dtype=float))
        return step(tau)

    node.plant.step = recording_step
    node.applied = applied
    node._diag_pub = Capture()
    log = Capture()
    node.get_logger = lambda: log
    node._handshake_timer.cancel()  # started by hand, as _check_start does once a controller is matched
    node._waiting_for = ""
    node.started = True
    if node.mode == "lockstep":
        node._publish_state()
        assert node._pending.stamp_ns == 0 and node._pending.first_seq == node._pending.last_seq == 1
    return node


@st.composite
def commands(draw):
    """A serialized Float64MultiArray of any length and content (or, sometimes, garbage bytes)."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.binary(max_size=64))
    n = draw(st.sampled_from([4, 4, 4, 0, 3, 5, 40]))
    msg = Float64MultiArray(data=draw(st.lists(ANY_FLOAT, min_size=n, max_size=n)))
    msg.layout.dim = [MultiArrayDimension(label="actuators", size=draw(st.integers(0, 9)), stride=4)]
    return serialize_message(msg)


def _joint_command(stamp, frame_id, names, effort, position=()) -> bytes:
    """A serialized sensor_msgs/JointState command; ``stamp`` = (sec, nanosec)."""
    msg = JointState(name=list(names), effort=list(effort), position=list(position))
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    msg.header.frame_id = frame_id
    return serialize_message(msg)


@st.composite
def joint_commands(draw, node):
    """A serialized stamped command for the sim as it stands: the right answer (lockstep: to the pending
    state; realtime: stamped now), the right answer with one defect, or any mix of defects — stamp (the one
    before, after, 0, no time), echo (just outside the offers of the pending state, not a number), names
    (missing, extra, duplicated, wrong), efforts (huge, non-finite; wrong length), a position of the wrong
    length — or garbage bytes."""
    dt, now = node.dt_ns, node.k * node.dt_ns
    pend = node._pending
    first, last = (pend.first_seq, pend.last_seq) if pend.waiting else (1, max(node._js_seq, 1))
    actuators = list(node.plant.robot.desc.actuators)
    which = draw(st.sampled_from(["none", "none", "stamp", "echo", "names", "effort", "lengths", "many", "many",
                                  "garbage"]))
    if which == "garbage":
        return draw(st.binary(max_size=96))
    many = which == "many"
    stamp = divmod(now, 10**9)
    if many or which == "stamp":
        kind = draw(st.sampled_from((["now"] * 3 if many else []) + ["before", "after", "zero", "bad_sec",
                                                                     "bad_nsec"]))
        if kind == "bad_sec":
            stamp = (-draw(st.integers(1, 5)), 0)
        elif kind == "bad_nsec":
            stamp = (0, 10**9 + draw(st.integers(0, 1000)))
        else:
            stamp = divmod({"now": now, "before": now - dt, "after": now + dt, "zero": 0}[kind], 10**9)
    frame_id = _echo(draw(st.integers(first, last)))
    if many or which == "echo":
        echo = draw(st.sampled_from((["in"] * 3 if many else []) + ["below", "above", "text", "empty", "long"]))
        frame_id = {"in": lambda: frame_id, "below": lambda: _echo(first - 1), "above": lambda: _echo(last + 1),
                    "text": lambda: "echo", "empty": lambda: "", "long": lambda: "1" + _echo(last)}[echo]()
    names = draw(st.permutations(actuators))
    if many or which == "names":
        how = draw(st.sampled_from((["ok"] * 2 if many else []) + ["missing", "extra", "duplicated", "wrong"]))
        if how == "missing":
            names.pop(draw(st.integers(0, len(names) - 1)))
        elif how == "extra":
            names.append(draw(NAME))
        elif how == "duplicated":
            names[draw(st.integers(1, len(names) - 1))] = names[0]
        elif how == "wrong":
            names = draw(st.lists(NAME, max_size=6))
    n = len(names)
    values = ANY_FLOAT if many or which == "effort" else st.floats(-50.0, 50.0)
    n_eff, n_pos = n, 0
    if many or which == "lengths":
        n_eff = draw(st.sampled_from(([n] * 6 if many else [n]) + [0, n + 1]))
        n_pos = draw(st.sampled_from(([0] * 6 if many else [0]) + [n, n + 1]))
    return _joint_command(stamp, frame_id, names, draw(st.lists(values, min_size=n_eff, max_size=n_eff)),
                          [0.0] * n_pos)


def _content_reasons(names, effort, actuators) -> tuple[set, bool]:
    """The reasons a decoded command's content is refused for ({} = none), and whether the efforts are finite
    with a sum that overflows (refused as command_nonfinite or applied, clipped: both are safe)."""
    if len(names) != len(actuators):
        return {"command_wrong_length"}, False
    if sorted(names) != sorted(actuators):
        return {"command_wrong_names"}, False
    if not np.all(np.isfinite(effort)):
        return {"command_nonfinite"}, False
    with np.errstate(over="ignore"):
        return set(), not np.isfinite(np.sum(effort))


def _joint_command_verdict(node, buf):
    """(refusal reasons allowed, overflow, stamp [ns], tau in the robot file's order) of a joint command."""
    from wmm_control.wire.cdr import CdrError, StampError

    actuators = list(node.plant.robot.desc.actuators)
    try:
        t_ns, frame_id, names, effort = read_joint_command(buf)
    except StampError:
        return {"bad_stamp"}, False, None, None
    except CdrError:
        return {"command_malformed"}, False, None, None
    reasons, overflow = _content_reasons(names, effort, actuators)
    if reasons:
        return reasons, overflow, None, None
    tau = np.array([effort[names.index(a)] for a in actuators])
    if node.mode == "realtime":
        return ({"command_future"} if t_ns > node.k * node.dt_ns else set()), overflow, t_ns, tau
    pend = node._pending
    echo = int(frame_id) if frame_id.isdigit() and len(frame_id) <= ECHO_WIDTH else None
    if t_ns != pend.stamp_ns:
        return {"command_not_pending"}, overflow, t_ns, tau
    if echo is None or not pend.first_seq <= echo <= pend.last_seq:
        return {"command_bad_echo"}, overflow, t_ns, tau
    return set(), overflow, t_ns, tau


def _array_verdict(node, buf):
    """(refusal reasons allowed, overflow, tau in the robot file's order) of a Float64MultiArray command."""
    from wmm_control.wire.cdr import CdrError, read_float64_array

    try:
        vals = np.array(read_float64_array(buf))
    except CdrError:
        return {"command_malformed"}, False, None
    p = node.plant.robot.desc.p
    if len(vals) != p:
        return {"command_wrong_length"}, False, None
    if not np.all(np.isfinite(vals)):
        return {"command_nonfinite"}, False, None
    with np.errstate(over="ignore"):
        overflow = not np.isfinite(np.sum(vals))
    if node.mode == "lockstep":
        return {"command_array_in_lockstep"}, overflow, None
    return set(), overflow, vals  # (actuators: [] = the robot file's order)


@SETTINGS
@given(data=st.data())
def test_sim_applies_only_finite_clamped_efforts(make_sim, data):
    """Any command stream — stamped joint commands with any stamp, echo, names and efforts, Float64MultiArray
    commands of any length and content, garbage bytes, re-offers of the pending state in between: the
    handlers never raise; every effort reaching the plant is finite and within ±limits.torque; a refused
    command is counted under one of the reasons it deserves (one count) and never consumed. Lockstep: the
    plant steps once exactly on the joint command that answers the pending state (its stamp, an echo between
    the sequence numbers the state was offered with, the actuators' names, finite efforts), with its clipped
    efforts, and the next state is then pending; a Float64MultiArray never steps it (command_array_in_lockstep).
    Realtime: each step applies the newest accepted command (a joint command stamped after the current time
    is command_future), clipped; zero effort before the first one."""
    with _node(make_sim) as node:
        _check_sim_commands(node, data)


def _check_sim_commands(node, data):
    limit = node._tau_limit
    newest = None
    for _ in range(data.draw(st.integers(1, 12))):
        what = data.draw(st.sampled_from(["joint_command", "joint_command", "array", "reoffer"]
                                         if node.mode == "lockstep" else ["joint_command", "array"]))
        pend = node._pending
        before = (node.k, pend.stamp_ns, pend.first_seq, pend.last_seq, len(node.applied))
        rejected0 = Counters(node.rejected)
        if what == "reoffer":  # what the sim's re-offer timer does while it waits
            node._offer(pend.stamp_ns, *node._state_bytes)
            assert (node._pending.stamp_ns, node._pending.first_seq, node._pending.last_seq) == \
                (before[1], before[2], node._js_seq) and node.k == before[0]
            continue
        if what == "array":
            buf = data.draw(commands())
            reasons, overflow, tau = _array_verdict(node, buf)
            node._on_command(buf, None)
        else:
            buf = data.draw(joint_commands(node))
            reasons, overflow, _, tau = _joint_command_verdict(node, buf)
            node._on_joint_command(buf, None)
        delta = {r: c - rejected0.get(r, 0) for r, c in node.rejected.items() if c != rejected0.get(r, 0)}
        if overflow and delta == {"command_nonfinite": 1}:
            reasons = {"command_nonfinite"}  # finite efforts whose sum overflows: refused as non-finite (safe)
        event(f"{what}: {', '.join(sorted(delta)) or 'accepted'}")
        if reasons:
            assert len(delta) == 1 and list(delta.values()) == [1] and set(delta) <= reasons, (delta, reasons)
        else:
            assert delta == {}, delta
        if node.mode == "lockstep":
            pend = node._pending
            if reasons:  # never consumed: the same state still waits, nothing stepped
                assert (node.k, pend.stamp_ns, pend.first_seq, pend.last_seq, len(node.applied)) == before
            else:
                assert node.k == before[0] + 1 and len(node.applied) == before[4] + 1
                assert np.array_equal(node.applied[-1], np.clip(tau, -limit, limit))
                assert pend.stamp_ns == node.k * node.dt_ns and pend.first_seq == pend.last_seq == node._js_seq
        else:
            if not reasons:
                newest = tau.copy()
            node._on_step_timer()
            assert len(node.applied) == before[4] + 1 and node.k == before[0] + 1
            expected = np.zeros_like(limit) if newest is None else np.clip(newest, -limit, limit)
            assert np.array_equal(node.applied[-1], expected)
        assert all(np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= limit) for tau in node.applied)
    assert np.all(np.isfinite(node.plant.q)) and np.all(np.isfinite(node.plant.v))


def test_sim_counts_refused_commands_in_diagnostics(sim):
    """NaN, wrong-length, wrong-name and garbage commands are counted by reason in the sim's /diagnostics,
    and logged rate-limited: 20 NaN commands (10 Float64MultiArray, 10 stamped) give 5 warnings (1st, 2nd,
    4th, 8th, 16th). Lockstep: a valid Float64MultiArray is command_array_in_lockstep, a joint command of
    another stamp command_not_pending, one with a wrong echo command_bad_echo, and nothing steps; realtime:
    a joint command from the future is command_future, the valid Float64MultiArray is taken."""
    node = sim
    actuators = list(node.plant.robot.desc.actuators)
    now = divmod(node.k * node.dt_ns, 10**9)
    nan = serialize_message(Float64MultiArray(data=[math.nan, 0.0, 0.0, 0.0]))
    nan_joint = _joint_command(now, _echo(1), actuators, [math.nan, 0.0, 0.0, 0.0])
    for _ in range(10):
        node._on_command(nan, None)
        node._on_joint_command(nan_joint, None)
    node._on_command(serialize_message(Float64MultiArray(data=[1.0, 2.0])), None)
    node._on_command(b"\x01\x02", None)
    node._on_joint_command(_joint_command(now, _echo(1), ["a", "b", "c", "d"], [0.0] * 4), None)
    node._on_command(serialize_message(Float64MultiArray(data=[1.0, 2.0, 3.0, 4.0])), None)
    if node.mode == "lockstep":
        node._on_joint_command(_joint_command((0, node.dt_ns), _echo(1), actuators, [0.0] * 4), None)
        node._on_joint_command(_joint_command(now, _echo(2), actuators, [0.0] * 4), None)
    else:
        node._on_joint_command(_joint_command(divmod((node.k + 1) * node.dt_ns, 10**9), _echo(1), actuators,
                                              [0.0] * 4), None)
    node.publish_diagnostics()
    values = {kv.key: kv.value for kv in node._diag_pub.items[-1].status[0].values}
    assert values["rejected/command_nonfinite"] == "20"
    assert values["rejected/command_wrong_length"] == "1" and values["rejected/command_malformed"] == "1"
    assert values["rejected/command_wrong_names"] == "1"
    extra = {"command_array_in_lockstep", "command_not_pending", "command_bad_echo"} if node.mode == "lockstep" \
        else {"command_future"}
    assert all(values[f"rejected/{r}"] == "1" for r in extra)
    assert {k for k in values if k.startswith("rejected/")} == \
        {f"rejected/{r}" for r in {"command_nonfinite", "command_wrong_length", "command_malformed",
                                   "command_wrong_names", *extra}}
    if node.mode == "lockstep":
        assert node.k == 0 and node.applied == [] and node._pending.stamp_ns == 0
    warnings = [m for lvl, m in node.get_logger().items if lvl == "warning" and "command_nonfinite" in m]
    assert len(warnings) == 5


def test_lockstep_controller_reports_a_silent_sim_as_stale_without_extra_commands(controller):
    """No state for longer than max(state_timeout, 1 s) on the wall clock (the sim died: sim time stops too):
    /diagnostics says stale (WARN); in lockstep no unrequested command is sent (a command answers a state:
    the controller answers the states it receives, a re-offer included, and nothing else)."""
    node = controller
    desc = node.nominal.desc
    enc = StateEncoder(desc)
    for k in range(2):  # (the first tick may compile the law's kernels: slow)
        js, od = enc.encode(k * MS, np.array([2.0, 0.0, 0.0, -math.pi / 4, -math.pi / 4]), np.zeros(desc.p),
                            [0.0, 0.0], [0.0, 0.0], None)
        node._on_joint_states(js, None)
        node._on_odom(od, None)
    assert len(node._cmd_pub.items) == 2 and _diag_values(node)["stale"] == "False"
    node._state_wall -= 5.0  # five seconds without a state
    node.publish_diagnostics()
    status = node._diag_pub.items[-1].status[0]
    assert status.message.startswith("stale") and status.level == DiagnosticStatus.WARN
    assert {kv.key: kv.value for kv in status.values}["stale"] == "True"
    assert len(node._cmd_pub.items) == 2
