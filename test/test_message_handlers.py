"""Property tests (hypothesis) on every message handler of the nodes, called directly (no DDS traffic):
the controller's /joint_states + /odom and /reference handlers, the sim's command handler.

Whatever arrives — NaN/Inf, huge values, wrong lengths, wrong / missing / extra joint names, empty
arrays, stamps from the past or the far future, mismatched stamps, garbage bytes — the handler does not
raise, the controller answers every lockstep state exactly once with a finite, saturated command, the sim
applies only finite efforts within its limit, and every refusal is counted (reason in /diagnostics) and
logged rate-limited (1st, 2nd, 4th, … occurrence).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from wmm_control.nodes.cdr import read_float64_array
from wmm_control.nodes.controller_node import ControllerNode
from wmm_control.nodes.messages import StateEncoder, joint_names, reference_message
from wmm_control.nodes.ros_params import to_overrides
from wmm_control.reference import make_trajectory
from wmm_control.scenario import load_scenario

pytestmark = pytest.mark.timeout(120)

CONFIG = "config/paper_fig5_9.yaml"
MS = 1_000_000
WINDOW_S = 2.0  # the test's reference window [0, WINDOW_S]
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

# floats the wire can carry: NaN, ±Inf, huge, tiny, ordinary
ANY_FLOAT = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                      st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0]),
                      st.floats(-10.0, 10.0))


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


@pytest.fixture
def controller(context, scenario):
    """A lockstep controller node with a valid window; its command publisher and logger captured."""
    node = ControllerNode(context=context, parameter_overrides=to_overrides(scenario.controller))
    node._on_reference(_window(scenario, node.outputs, len(node.nominal.desc.arm_joints)))
    assert node.window is not None
    node._cmd_pub, node._int_pub, node._diag_pub = Capture(), Capture(), Capture()
    log = Capture()
    node.get_logger = lambda: log
    node.log = log
    yield node
    node.destroy_node()


def _commands(node):
    return [read_float64_array(b).copy() for b in node._cmd_pub.items]


def _diag_values(node) -> dict:
    node.publish_diagnostics()
    return {kv.key: kv.value for kv in node._diag_pub.items[-1].status[0].values}


# -- controller: state ---------------------------------------------------------------------------------

@st.composite
def bad_state(draw, names):
    """A (JointState, Odometry) pair with any mix of defects, and the stamp offset kind."""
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
    stamp = draw(st.sampled_from(["now", "past", "zero", "future", "far_future", "mismatch"]))
    return js, od, stamp


def _stamp(msg, t_ns):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(t_ns), 10**9)


@SETTINGS
@given(data=st.data())
def test_controller_answers_every_lockstep_state_with_a_finite_saturated_command(controller, data):
    """Good states interleaved with arbitrary bad ones (defects above, any stamp): the handlers never raise,
    every state pair gets exactly one command, each finite and within ±limits.torque, and bad pairs are
    counted as rejected (or answered with zero effort while they wait)."""
    node = controller
    desc = node.nominal.desc
    enc = StateEncoder(desc)
    q0 = np.array([2.0, 0.0, 0.0, -math.pi / 4, -math.pi / 4])
    limit = node.params.values["limits.torque"]
    names = joint_names(desc)
    pairs, n0 = 0, len(node._cmd_pub.items)
    k = getattr(node, "test_k", 1)  # sim time keeps going forward across examples (one node for all)
    for _ in range(data.draw(st.integers(1, 4))):
        js, od, stamp = data.draw(bad_state(names))
        t_now = k * MS
        t_js = {"now": t_now, "past": max(t_now - 2 * MS, MS), "zero": 0, "future": t_now + MS,
                "far_future": t_now + 10**12, "mismatch": t_now}[stamp]
        _stamp(js, t_js)
        _stamp(od, t_js + (MS if stamp == "mismatch" else 0))
        node._on_joint_states(serialize_message(js))
        node._on_odom(serialize_message(od))
        pairs += 1
        k += 3
        good_js, good_od = enc.encode(k * MS, q0, np.zeros(desc.p), [0.0, 0.0], [0.0, 0.0], None)
        node._on_joint_states(good_js)
        node._on_odom(good_od)
        pairs += 1
        k += 1
    node.test_k = k
    cmds = _commands(node)[n0:]
    assert len(cmds) == pairs, f"{len(cmds)} commands for {pairs} states: a lockstep sim would stall"
    for tau in cmds:
        assert tau.shape == (desc.p,) and np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= limit)
    assert node._pending_ns is None


def test_bad_states_are_counted_in_diagnostics_and_logged_rate_limited(controller):
    """100 identical NaN states: 100 zero-effort answers, rejected/joint_states_nonfinite = 100 in
    /diagnostics, and only 7 warnings (occurrences 1, 2, 4, …, 64)."""
    node = controller
    desc = node.nominal.desc
    enc = StateEncoder(desc)
    q = np.array([2.0, 0.0, 0.0, math.nan, -math.pi / 4])
    for k in range(100):
        js, od = enc.encode(k * MS, q, np.zeros(desc.p), [0.0, 0.0], [0.0, 0.0], None)
        node._on_joint_states(js)
        node._on_odom(od)
    cmds = _commands(node)
    assert len(cmds) == 100 and all(np.all(c == 0.0) for c in cmds)
    assert _diag_values(node)["rejected/joint_states_nonfinite"] == "100"
    warnings = [m for lvl, m in node.log.items if lvl == "warning" and "joint_states_nonfinite" in m]
    assert len(warnings) == 7


def test_mismatched_and_past_stamps_are_answered_and_counted(controller):
    """A /joint_states and /odom of different stamps, then a state from the past (not a reset to t = 0): each is
    answered with zero effort (the lockstep sim never waits forever) and counted by reason; the next good
    state is controlled normally."""
    node = controller
    desc = node.nominal.desc
    enc = StateEncoder(desc)
    q0, v0 = np.array([2.0, 0.0, 0.0, -math.pi / 4, -math.pi / 4]), np.zeros(desc.p)

    def send(t_js, t_od=None):
        js, _ = enc.encode(t_js, q0, v0, [0.0, 0.0], [0.0, 0.0], None)
        _, od = enc.encode(t_js if t_od is None else t_od, q0, v0, [0.0, 0.0], [0.0, 0.0], None)
        node._on_joint_states(js)
        node._on_odom(od)

    send(10 * MS)
    send(11 * MS, 12 * MS)  # mismatch
    send(5 * MS)  # from the past
    send(13 * MS)
    cmds = _commands(node)
    assert len(cmds) == 4
    assert np.any(cmds[0] != 0.0) and np.all(cmds[1] == 0.0) and np.all(cmds[2] == 0.0) and np.any(cmds[3] != 0.0)
    values = _diag_values(node)
    assert values["rejected/state_stamp_mismatch"] == "1" and values["rejected/state_stamp_past"] == "1"
    assert node.ticks == 2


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
        node._on_joint_states(js)
        node._on_odom(od)
    cmds = _commands(node)
    assert len(cmds) == 5
    for tau in cmds:
        assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= limit)
    from wmm_control.nodes.cdr import JointStateReader

    reader = JointStateReader()
    for buf in node._int_pub.items:
        _, pos, _, _ = reader.read(buf)
        assert all(math.isfinite(x) for x in pos)
        violated.append(pos[reader.names.index("violated")])
    assert violated[0] == 0.0 and all(v >= 1.0 for v in violated[-2:]), violated


# -- controller: reference -------------------------------------------------------------------------------

@st.composite
def trajectories(draw, names):
    kind = draw(st.sampled_from(["ok", "shuffled", "wrong", "empty_names"]))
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
    for _ in range(draw(st.integers(0, 5))):
        lens = [draw(st.sampled_from([len(jn), len(jn), 0, len(jn) + 1])) for _ in range(3)]
        pt = JointTrajectoryPoint(**{f: draw(st.lists(ANY_FLOAT, min_size=n, max_size=n))
                                     for f, n in zip(("positions", "velocities", "accelerations"), lens)})
        pt.time_from_start.sec = draw(st.integers(-5, 5))
        pt.time_from_start.nanosec = draw(st.sampled_from([0, 1, 999_999_999]))
        pts.append(pt)
    msg.points = pts
    return msg


@SETTINGS
@given(data=st.data())
def test_reference_handler_keeps_a_valid_window_or_refuses(controller, data):
    """Arbitrary windows (wrong / shuffled / no names, no points, ragged or non-finite samples, negative or
    repeated times, far-future stamps): never raises; either the new window is taken (then it is finite
    and samples at its own times) or it is refused, counted, and the previous window stays."""
    node = controller
    before = node.window
    n_rej = sum(node.rejected.values())
    msg = data.draw(trajectories(node.outputs))
    node._on_reference(msg)
    if node.window is before:
        assert sum(node.rejected.values()) == n_rej + 1
    else:
        w = node.window
        ref = w.sample(w.end_ns)
        assert ref is not None and all(np.all(np.isfinite(r)) for r in ref)


# -- sim: commands ---------------------------------------------------------------------------------------

@pytest.fixture(params=["lockstep", "realtime"])
def sim(context, scenario, request):
    """A sim node (ideal plant) whose plant.step records the efforts it is given."""
    from wmm_sim.nodes.sim_node import SimNode

    node = SimNode(context=context, parameter_overrides=to_overrides({**scenario.sim, "mode": request.param,
                                                                      "duration": 0.0}))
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
    yield node
    node.destroy_node()


@st.composite
def commands(draw):
    """A serialized Float64MultiArray of any length and content (or, sometimes, garbage bytes)."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.binary(max_size=64))
    n = draw(st.sampled_from([4, 4, 4, 0, 3, 5, 40]))
    msg = Float64MultiArray(data=draw(st.lists(ANY_FLOAT, min_size=n, max_size=n)))
    msg.layout.dim = [MultiArrayDimension(label="actuators", size=draw(st.integers(0, 9)), stride=4)]
    return serialize_message(msg)


@SETTINGS
@given(data=st.data())
def test_sim_applies_only_finite_clamped_efforts(sim, data):
    """Any command stream (NaN/Inf, ±1e308, wrong length, empty, garbage bytes): the handler never raises;
    every effort reaching the plant is finite and within ±limits.torque; a refused command is counted and,
    in lockstep, still advances the plant with zero effort (one step per state)."""
    node = sim
    limit = node._tau_limit
    for _ in range(data.draw(st.integers(1, 5))):
        buf = data.draw(commands())
        n_rej = sum(node.rejected.values())
        n_app = len(node.applied)
        node._awaiting = True  # a state is outstanding
        node._on_command(buf)
        if node.mode == "realtime":
            node._on_step_timer()
        refused = sum(node.rejected.values()) > n_rej
        assert len(node.applied) == n_app + 1
        tau = node.applied[-1]
        assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= limit)
        if refused and node.mode == "lockstep":
            assert np.all(tau == 0.0)
    assert np.all(np.isfinite(node.plant.q)) and np.all(np.isfinite(node.plant.v))


def test_sim_counts_refused_commands_in_diagnostics(sim):
    """NaN, wrong-length and garbage commands are counted by reason in the sim's /diagnostics, and logged
    rate-limited: 20 NaN commands give 5 warnings (1st, 2nd, 4th, 8th, 16th)."""
    node = sim
    nan = serialize_message(Float64MultiArray(data=[math.nan, 0.0, 0.0, 0.0]))
    for _ in range(20):
        node._awaiting = True
        node._on_command(nan)
    node._on_command(serialize_message(Float64MultiArray(data=[1.0, 2.0])))
    node._on_command(b"\x01\x02")
    node.publish_diagnostics()
    values = {kv.key: kv.value for kv in node._diag_pub.items[-1].status[0].values}
    assert values["rejected/command_nonfinite"] == "20"
    assert values["rejected/command_wrong_length"] == "1" and values["rejected/command_malformed"] == "1"
    warnings = [m for lvl, m in node.get_logger().items if lvl == "warning" and "command_nonfinite" in m]
    assert len(warnings) == 5


def test_lockstep_controller_reports_a_silent_sim_as_stale_without_extra_commands(controller):
    """No state for longer than max(state_timeout, 1 s) on the wall clock (the sim died: sim time stops too):
    /diagnostics says stale (WARN); in lockstep no unrequested command is sent (the sim matches commands to
    states first in, first out, so an extra one would shift every later step)."""
    node = controller
    desc = node.nominal.desc
    enc = StateEncoder(desc)
    for k in range(2):  # (the first tick may compile the law's kernels: slow)
        js, od = enc.encode(k * MS, np.array([2.0, 0.0, 0.0, -math.pi / 4, -math.pi / 4]), np.zeros(desc.p),
                            [0.0, 0.0], [0.0, 0.0], None)
        node._on_joint_states(js)
        node._on_odom(od)
    assert len(node._cmd_pub.items) == 2 and _diag_values(node)["stale"] == "False"
    node._state_wall -= 5.0  # five seconds without a state
    node.publish_diagnostics()
    status = node._diag_pub.items[-1].status[0]
    assert status.message.startswith("stale") and status.level == DiagnosticStatus.WARN
    assert {kv.key: kv.value for kv in status.values}["stale"] == "True"
    assert len(node._cmd_pub.items) == 2
