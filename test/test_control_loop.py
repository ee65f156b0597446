"""The controller's loop core, :class:`wmm_control.control.loop.ControlLoop`, driven directly (no DDS, no node):
the real law of the paper scenario (or a fake law where a failure must be forced), a fake outbox, a fake wall
clock, a fake logger, states serialized with the sim's own encoder and preview windows with the reference's.

Lockstep: every complete state (joint_states and odom of one stamp) that is not from the past is answered once,
stamped with it, echoing its joint_states sequence number, finite and within ±limits.torque (zero effort for an
invalid state; the same answer again for a re-offer); halves of different stamps, past states and foreign
writers are refused and counted, logged rate-limited; a state the window does not cover waits for one that does.
Realtime: the timer ticks on the newest state, or zero effort when it is stale, invalid or not covered; nothing
before the first tick; torn states; ticks behind. Sim time going back resets the adaptive state; accepted
parameters are applied at the next tick; validate's (17) check; law failures counted, logged rate-limited with
the signal; the report's level, message and values.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from core_fakes import MS, ControlOutboxRecorder, FakeClock, FakeLog, reference_reader
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from wmm_control.control import make_controller
from wmm_control.control.loop import ERROR, OK, WARN, ControlLoop, warm_up
from wmm_control.errors import ConfigError, WmmError
from wmm_control.loop_stats import Counters
from wmm_control.model.loaded import load_robot
from wmm_control.model.robot import build_robot
from wmm_control.nodes.reference_msgs import reference_message
from wmm_control.wire import StateDecoder, StateEncoder, joint_names
from wmm_control.reference import make_trajectory
from wmm_control.scenario import load_scenario

pytestmark = pytest.mark.timeout(180)

CONFIG = "config/paper_fig5_9.yaml"
WINDOW_S = 2.0  # the test's reference window [0, WINDOW_S]
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
# floats the wire can carry: NaN, ±Inf, huge, tiny, ordinary
ANY_FLOAT = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                      st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0]),
                      st.floats(-10.0, 10.0))


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(CONFIG, ["sim.plant=ideal"])


@pytest.fixture(scope="module")
def nominal(scenario):
    ctl = scenario.controller
    return build_robot(load_robot(ctl["model.description"]), ctl["model.theta_d"], ctl["model.nominal_scale"])


@pytest.fixture(scope="module")
def window_raw(scenario, nominal):
    """window_raw(start_ms, n_ms): a serialized preview window sampled every ms from the scenario's trajectory."""
    traj = make_trajectory(scenario.reference, n_extra=0, n_arm=nominal.desc.n)
    names = nominal.outputs.output_names

    def make(start_ms: int = 0, n_ms: int = int(WINDOW_S * 1000)) -> bytes:
        t_ns = [k * MS for k in range(start_ms, start_ms + n_ms + 1)]
        Y, Yd, Ydd = (np.array(a) for a in zip(*(traj.sample(t * 1e-9) for t in t_ns)))
        return serialize_message(reference_message(names, t_ns[0], t_ns, Y, Yd, Ydd))
    return make


class LoopRig:
    """A loop on the scenario's law with its fakes; ``send`` publishes one state as the sim encodes it."""

    def __init__(self, scenario, nominal, mode: str, window: bytes | None, ctrl=None, **kw) -> None:
        self.params = scenario.controller
        self.ctrl = ctrl if ctrl is not None else make_controller(self.params, nominal)
        self.desc = nominal.desc
        self.outputs = nominal.outputs.output_names
        self.out, self.log, self.clock = ControlOutboxRecorder(), FakeLog(), FakeClock()
        self.loop = ControlLoop(self.ctrl, outputs=self.outputs, nq=self.desc.nq, mode=mode, period_ns=MS,
                                outbox=self.out, decoder=StateDecoder(self.desc),
                                read_reference=reference_reader(self.outputs), log=self.log, clock=self.clock, **kw)
        self.encoder = StateEncoder(self.desc)
        self.q0 = np.asarray(scenario.sim["q0"], dtype=float)
        self.limit = float(self.params["limits.torque"])
        if window is not None:
            self.loop.on_reference(window, None)
            assert self.loop.window is not None

    def halves(self, t_ns: int, q=None) -> tuple[bytes, bytes]:
        q = self.q0 if q is None else q
        return self.encoder.encode(t_ns, q, np.zeros(self.desc.p), [0.0, 0.0], [0.0, 0.0], None)

    def send(self, t_js: int, t_odom: int | None = None, q=None, seq: int | None = None) -> None:
        """joint_states of t_js, then odom of t_odom (default t_js), numbered ``seq`` (None: no numbers)."""
        self.loop.on_joint_states(self.halves(t_js, q)[0], seq)
        self.loop.on_odom(self.halves(t_js if t_odom is None else t_odom, q)[1], seq)

    def stamps(self) -> list[int]:
        return [t for t, _, _ in self.out.commands]


@pytest.fixture
def rig(scenario, nominal, window_raw):
    """rig(mode, window=True, **kw) → a LoopRig (window: the one over [0, WINDOW_S] taken first)."""
    def make(mode: str = "lockstep", window: bool = True, **kw) -> LoopRig:
        return LoopRig(scenario, nominal, mode, window_raw() if window else None, **kw)
    return make


# -- lockstep: any state stream (property) ---------------------------------------------------------------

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
def test_lockstep_answers_every_state_as_the_protocol_says(rig, data):
    """Good states interleaved with arbitrary bad ones (defects above, any stamp), each half numbered by its
    publisher as DDS does: nothing raises; the commands are exactly the answers the protocol prescribes
    (:class:`LockstepModel`), in order, each stamped with the state it answers, echoing the sequence number of
    that state's joint_states message, finite and within ±limits.torque (zero effort for an invalid state, the
    same command again for a re-offer); every good state is answered exactly once — re-offered once (as the sim
    does) when a left-over half of a bad pair kept it from completing, and after a sim reset to t = 0 when an
    answered bad state from the far future made it a past one; every refusal is counted by reason; no state waits
    for the window at the end."""
    r = rig("lockstep")
    loop, desc = r.loop, r.desc
    names = joint_names(desc)
    model, seq = LockstepModel(desc, loop.window.end_ns), [0, 0]  # seq: the halves' publication numbers
    k = 1

    def send(js_buf, od_buf):
        seq[0] += 1
        loop.on_joint_states(js_buf, seq[0])
        model.joint_states(js_buf, seq[0])
        seq[1] += 1
        loop.on_odom(od_buf, seq[1])
        model.odom(od_buf)

    def good(t_ns):
        """A good state, re-offered once if it did not complete (and sometimes once more, as the sim does when an
        answer is lost); True when answered, exactly once per offer that completed it."""
        since = len(model.expected)
        js_b, od_b = r.halves(t_ns)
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
    cmds = r.out.commands
    assert [(t, e) for t, e, _ in cmds] == [(t, e) for t, e, _ in model.expected]
    laws = 0
    for i, (_, _, kind) in enumerate(model.expected):
        tau = cmds[i][2]
        if tau is not None:
            assert tau.shape == (desc.p,) and np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= r.limit)
        if kind == "zero":
            assert tau is None
        elif kind == "again":  # the state answered last, i.e. the previous command, once more
            prev = cmds[i - 1][2]
            assert (tau is None and prev is None) or np.array_equal(tau, prev)
        else:
            laws += 1
    for _, _, kind in model.expected:
        event(f"answer: {kind}")
    rejected = dict(loop.rejected)
    law_refusals = sum(rejected.pop(reason, 0) for reason in LAW_REASONS)
    assert law_refusals <= laws
    assert rejected == model.rejected
    assert loop.pending_ns is None and model.pending is None


# -- lockstep: states ------------------------------------------------------------------------------------

def test_bad_states_are_answered_with_zero_effort_counted_and_logged_rate_limited(rig):
    """100 identical NaN states: 100 zero-effort answers, each stamped with its state, rejected/
    joint_states_nonfinite = 100 in the report, and only 7 warnings (occurrences 1, 2, 4, …, 64)."""
    r = rig("lockstep")
    q = r.q0.copy()
    q[3] = math.nan
    for k in range(100):
        r.send(k * MS, q=q)
    assert r.stamps() == [k * MS for k in range(100)] and all(tau is None for _, _, tau in r.out.commands)
    assert dict(r.loop.report()[2])["rejected/joint_states_nonfinite"] == "100" and r.loop.ticks == 0
    assert len(r.log.messages("warning", "joint_states_nonfinite")) == 7


def test_mismatched_and_past_stamps_are_not_answered_and_a_reoffer_gets_the_same_answer(rig):
    """joint_states and odom of different stamps: not answered (state_stamp_mismatch), the newer half waits and the
    state is answered once its matching half arrives; a state from the past (not a reset to t = 0): not answered
    (state_stamp_past); a re-offer of the state answered last: the same command again; the next good state is
    controlled normally."""
    r = rig("lockstep")
    loop = r.loop
    r.send(10 * MS)
    r.send(11 * MS, 12 * MS)  # mismatch: no answer
    assert r.stamps() == [10 * MS] and loop.rejected == {"state_stamp_mismatch": 1}
    loop.on_joint_states(r.halves(12 * MS)[0], None)  # the half that matches the odom of 12 ms
    assert r.stamps() == [10 * MS, 12 * MS]
    r.send(5 * MS)  # from the past
    assert len(r.stamps()) == 2 and loop.rejected["state_stamp_past"] == 1
    r.send(12 * MS)  # the sim re-offers the state of 12 ms
    r.send(13 * MS)
    cmds = r.out.commands
    assert r.stamps() == [10 * MS, 12 * MS, 12 * MS, 13 * MS]
    assert all(np.any(tau != 0.0) for _, _, tau in cmds) and np.array_equal(cmds[1][2], cmds[2][2])
    values = dict(loop.report()[2])
    assert values["rejected/state_stamp_mismatch"] == "1" and values["rejected/state_stamp_past"] == "1"
    assert values["events/reoffer_answered"] == "1" and loop.ticks == 3


def test_each_answer_echoes_the_sequence_number_of_its_joint_states(rig):
    r = rig("lockstep")
    for k, seq in enumerate((1, 2, 3)):
        r.send(k * MS, seq=seq)
    assert [(t, e) for t, e, _ in r.out.commands] == [(0, 1), (MS, 2), (2 * MS, 3)]


def test_states_and_windows_from_another_writer_are_foreign(rig, window_raw):
    r = rig("lockstep", window=False)
    loop = r.loop
    loop.on_reference(window_raw(), 1)
    loop.on_reference(window_raw(), 50)  # the reference node's numbering may skip: any later number is its own
    loop.on_reference(window_raw(), 3)  # a number before the partner's last: another writer
    r.send(0, seq=1)
    r.send(MS, seq=7)  # lockstep readers see every sample: a gap is another writer
    assert loop.rejected == {"foreign_publisher": 3} and r.stamps() == [0]
    assert dict(loop.report()[2])["sim_pairings"] == "1"


def test_a_state_near_the_ppf_envelope_gives_a_finite_command_and_reports_the_violation(rig):
    """Errors on, just inside and far outside the envelope (17), where the transformation (25) diverges: the
    command stays finite and saturated, and the internals report the violation (never hidden)."""
    r = rig("lockstep")
    y_d = r.loop.window.sample(0)[0]
    mu0, a = r.ctrl.ppf.envelope(0.0)[0], r.ctrl.ppf.a
    for k, frac in enumerate([0.999999, 1.0, 1.0 + 1e-12, 3.0, 1e6]):
        q = r.q0.copy()
        q[3] = y_d[2] - frac * a[2] * mu0[2]  # arm joint 1: e = y - y_d at frac × the lower bound −a μ
        r.send(k * MS, q=q)
    efforts = r.out.efforts()
    assert len(efforts) == 5 and all(np.all(np.isfinite(t)) and np.all(np.abs(t) <= r.limit) for t in efforts)
    violated = [int(np.count_nonzero(diag.violated)) for _, _, diag, _, _ in r.out.ticks]
    assert len(violated) == 5 and violated[0] == 0 and all(v >= 1 for v in violated[-2:]), violated
    assert all(np.all(np.isfinite(diag.e)) for _, _, diag, _, _ in r.out.ticks)
    assert r.log.messages("error", "the initial error violates (17)") == []  # the first tick was inside


# -- reference -------------------------------------------------------------------------------------------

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




@SETTINGS
@given(data=st.data())
def test_the_reference_handler_keeps_a_valid_window_or_refuses(rig, data):
    """Arbitrary windows (wrong / shuffled / no names, no points, ragged or non-finite samples, negative or repeated
    times, far-future stamps, garbage bytes), to a loop with or without a window: nothing raises; a window with a
    defect is refused and counted under its reason; a valid window that does not cover the current time is
    refused (reference_not_covering) while the window held covers it, and taken otherwise (then it is finite and
    samples at its own times); a refused window leaves the previous one."""
    r = rig("lockstep", window=data.draw(st.booleans()))
    loop = r.loop
    for _ in range(data.draw(st.integers(1, 3))):
        before, rejected0 = loop.window, Counters(loop.rejected)
        raw = data.draw(trajectories(r.outputs))
        loop.on_reference(raw, None)
        window, reason = reference_reader(r.outputs)(raw)
        delta = {k: c - rejected0.get(k, 0) for k, c in loop.rejected.items() if c != rejected0.get(k, 0)}
        if reason is None and not window.covers(0) and before is not None and before.covers(0):
            reason = "reference_not_covering"  # never replaces a window that covers now (no state yet: t = 0)
        event(f"window: {reason or 'taken'}")
        if reason is not None:
            assert loop.window is before and delta == {str(reason): 1}
        else:
            w = loop.window
            assert w is not before and delta == {}
            assert (w.start_ns, w.end_ns, w.t_ns) == (window.start_ns, window.end_ns, window.t_ns)
            for i, t in enumerate(w.t_ns):
                ref = w.sample(t)
                assert ref is not None and all(np.all(np.isfinite(x)) for x in ref)
                assert np.array_equal(ref[0], window.Y[i])


def test_lockstep_states_wait_for_a_window_that_covers_them(rig, window_raw):
    """No window yet: the state of t = 0 waits (reference_first_wait, logged once, WARN in the report) and is
    answered when the first window arrives; a state beyond the window waits (reference_wait, logged rate-limited),
    a newer state supersedes it (never answered) and is answered once a window covers it; a window that does not
    cover the waiting state never replaces one that does."""
    r = rig("lockstep", window=False)
    loop = r.loop
    r.send(0)
    assert r.out.commands == [] and loop.pending_ns == 0 and loop.events == {"reference_first_wait": 1}
    assert r.log.messages("info", "waiting for the first /reference window")
    assert loop.report()[:2] == (WARN, "waiting for /reference")
    r.send(0)  # a re-offer while it waits: still one wait
    assert loop.events == {"reference_first_wait": 1, "reoffer_pending": 1}
    loop.on_reference(window_raw(), None)
    assert r.stamps() == [0] and loop.pending_ns is None and loop.report()[:2] == (OK, "running")
    far = 3000 * MS  # beyond [0, 2 s]
    r.send(far)
    assert r.stamps() == [0] and loop.pending_ns == far and loop.events["reference_wait"] == 1
    assert r.log.messages("warning", "waiting for a /reference window that covers t = 3.000000 s (1 waits so far)")
    r.send(far + MS)
    assert loop.events["superseded_state"] == 1 and loop.pending_ns == far + MS
    loop.on_reference(window_raw(5000, 100), None)  # covers neither: taken (the one held does not cover either)
    assert loop.pending_ns == far + MS and r.stamps() == [0]
    loop.on_reference(window_raw(far // MS, 500), None)
    assert r.stamps() == [0, far + MS] and loop.pending_ns is None and r.out.commands[-1][2] is not None
    loop.on_reference(window_raw(0, 100), None)  # does not cover the next tick, the one held does
    assert loop.rejected == {"reference_not_covering": 1} and loop.window.start_ns == far


# -- realtime --------------------------------------------------------------------------------------------

def test_realtime_ticks_on_the_newest_state_or_answers_zero_effort(rig, window_raw):
    """Nothing before a state, nor before the first tick can run (a stale first state); then the law on the newest
    state; zero effort (stamped with that state) when it is stale or invalid; beyond the window, the law on the
    window's last point held with zero velocity (said once)."""
    r = rig("realtime", state_timeout=0.05)
    loop = r.loop
    loop.on_timer(0)
    r.send(0)
    loop.on_timer(100 * MS)  # the first state is already stale: nothing yet
    assert r.out.commands == [] and loop.ticks == 0
    r.send(100 * MS)
    loop.on_timer(100 * MS)
    loop.on_timer(101 * MS)
    assert r.stamps() == [100 * MS] * 2 and all(t is not None for _, _, t in r.out.commands) and loop.ticks == 2
    loop.on_timer(200 * MS)  # 100 ms old
    assert loop.stale and r.out.commands[-1][::2] == (100 * MS, None) and loop.events["stale_state"] == 1
    assert loop.report()[:2] == (WARN, "stale state: zero effort")
    q = r.q0.copy()
    q[0] = math.nan
    r.send(201 * MS, q=q)
    loop.on_timer(201 * MS)
    assert not loop.stale and r.out.commands[-1][::2] == (201 * MS, None) and loop.events["invalid_state"] == 1
    assert loop.ticks == 2
    r.send(2500 * MS)  # beyond the window [0, 2 s]: its last point held, the law runs (never zero effort)
    loop.on_timer(2500 * MS)
    loop.on_timer(2501 * MS)
    assert r.stamps()[-2:] == [2500 * MS] * 2 and all(c[2] is not None for c in r.out.commands[-2:])
    assert loop.events["reference_hold"] == 2 and loop.ticks == 4 and loop.holding_reference
    assert len(r.log.messages("warning", "/reference does not cover t = 2.500000 s")) == 1  # said once
    assert loop.report()[:2] == (WARN, "/reference lapsed: holding its last point")


def test_realtime_waits_for_the_first_window_then_ticks_on_its_arrival(rig, window_raw):
    r = rig("realtime", window=False)
    loop = r.loop
    r.send(0)
    loop.on_timer(0)
    loop.on_timer(0)
    assert r.out.commands == [] and loop.pending_ns == 0 and loop.events == {"reference_first_wait": 1}
    loop.on_reference(window_raw(), None, now_ns=lambda: 0)
    assert r.stamps() == [0] and loop.ticks == 1 and loop.pending_ns is None


def test_realtime_torn_and_past_states(rig):
    """Realtime (depth-1 readers): halves of different stamps are a torn state (an event, not a refusal), the newer
    half waits for its match; a state older than the newest is state_stamp_past."""
    r = rig("realtime")
    loop = r.loop
    r.send(5 * MS, 6 * MS)
    assert loop.events == {"torn_state": 1} and loop.state_ns is None and not loop.rejected
    loop.on_joint_states(r.halves(6 * MS)[0], None)
    assert loop.state_ns == 6 * MS
    r.send(2 * MS)
    assert loop.rejected == {"state_stamp_past": 1} and loop.state_ns == 6 * MS
    calls = []
    loop.on_state = calls.append
    r.send(7 * MS)
    assert calls == [7 * MS]


def test_realtime_internals_every_nth_tick(rig):
    r = rig("realtime", internals_every=3)
    for k in range(7):
        r.send(k * MS)
        r.loop.on_timer(k * MS)
    assert r.stamps() == [k * MS for k in range(7)] and [t for t, *_ in r.out.ticks] == [0, 3 * MS, 6 * MS]


def test_realtime_ticks_behind_are_reported_per_window(rig):
    """count_behind: a tick on a state more than two periods old is behind; 1 of 10 ticks (10 %) is a WARN, more
    than 10 % an ERROR; the fraction is per report window."""
    r = rig("realtime", count_behind=True)
    loop = r.loop
    for k in range(10):
        r.send(k * MS)
        loop.on_timer(k * MS + (3 * MS if k == 4 else 0))
    level, message, values = loop.report()
    v = dict(values)
    assert (level, message) == (WARN, "behind: 10% of the ticks on an old state")
    assert (v["ticks_behind"], v["behind_fraction"], v["lag_max_ms"]) == ("1", "0.1000", "3.000")
    for k in range(10, 12):
        r.send(k * MS)
        loop.on_timer(k * MS + 5 * MS)
    assert loop.report()[:2] == (ERROR, "behind: 100% of the ticks on an old state")
    r.send(12 * MS)
    loop.on_timer(12 * MS)
    assert loop.report()[0] == OK and dict(loop.report()[2])["ticks_behind"] == "3"


def test_a_silent_sim_is_stale_lockstep_sends_nothing_realtime_zero_effort(rig):
    """No state for longer than max(state_timeout, the report period) on the wall clock: stale in the report (WARN);
    lockstep sends no unrequested command; realtime answers zero effort (silent_sim)."""
    for mode in ("lockstep", "realtime"):
        r = rig(mode)
        r.send(0)
        if mode == "realtime":
            r.loop.on_timer(0)
        n = len(r.out.commands)
        assert n == 1 and not r.loop.check_silent(r.clock(), 1.0)
        silent = r.loop.check_silent(r.clock() + 5.0, 1.0)
        assert silent and r.loop.report(silent=silent)[:2] == (WARN, "stale state: zero effort")
        assert dict(r.loop.report(silent=silent)[2])["stale"] == "True"
        if mode == "lockstep":
            assert len(r.out.commands) == 1 and "silent_sim" not in r.loop.events
        else:
            assert r.out.commands[-1][::2] == (0, None) and r.loop.events["silent_sim"] == 1


def test_after_the_end_of_run_nothing_is_published_until_a_new_sim_pairs(rig):
    """end_run (the sim announced the end): no command, no internals, no silent-sim zero effort for that run,
    whatever still arrives from its sim; a new sim (a new pairing after the partner timeout) is answered again."""
    for mode in ("lockstep", "realtime"):
        r = rig(mode)
        for k in range(3):
            r.send(k * MS, seq=k + 1)
            if mode == "realtime":
                r.loop.on_timer(k * MS)
        n_cmd, n_int = len(r.out.commands), len(r.out.ticks)
        assert n_cmd == 3 and r.loop.answered_ns == 2 * MS
        r.loop.end_run()
        r.send(3 * MS, seq=4)  # the same sim: the run is over
        if mode == "realtime":
            r.loop.on_timer(3 * MS)
        r.loop.check_silent(r.clock() + 5.0, 1.0)
        assert (len(r.out.commands), len(r.out.ticks)) == (n_cmd, n_int), mode
        assert r.loop.events["state_after_end"] == 1
        r.clock.advance(5.0)  # (the old partner silent beyond its timeout) a new sim from t = 0, numbered from 1
        r.send(0, seq=1)
        if mode == "realtime":
            r.loop.on_timer(0)
        assert not r.loop.ended and len(r.out.commands) == n_cmd + 1, mode


# -- the law tick: reset, parameters, failures ---------------------------------------------------------------

def test_sim_time_going_back_resets_the_adaptive_state(rig):
    """After 5 ticks, the state of t = 0 again (the sim was reset): controller_resets, logged, and the answer is
    the very first answer (the adaptive state restarted)."""
    r = rig("lockstep")
    for k in range(5):
        r.send(k * MS)
    r.send(0)
    cmds = r.out.commands
    assert r.loop.events["controller_resets"] == 1 and r.log.messages("info", "sim time went back to 0.000000 s")
    assert np.array_equal(cmds[-1][2], cmds[0][2]) and not np.array_equal(cmds[4][2], cmds[0][2])


def test_accepted_parameters_are_applied_at_the_next_tick(rig):
    r = rig("lockstep")
    r.send(0)
    values = {**r.params, "gains.kp": [7.0] * 4}
    r.loop.accept(values)
    assert r.ctrl.params["gains.kp"] == r.params["gains.kp"]  # not yet
    r.send(MS)
    assert r.ctrl.params["gains.kp"] == [7.0] * 4
    r.loop.accept({**values, "nn.hidden": values["nn.hidden"] + 1})  # (validated on set; refused here too)
    r.send(2 * MS)
    assert r.log.messages("error", "parameter change not applied: nn.hidden") and r.ctrl.params["nn.hidden"] == \
        r.params["nn.hidden"] and len(r.out.commands) == 3


def test_validate_refuses_what_the_law_refuses_and_a_violation_of_17(rig):
    """validate runs the law's configure on a copy (the running law untouched); after a tick, a change of the
    envelope that puts the current error outside it violates (17) and is refused with the outputs named; changes
    that do not touch ppf.* are not checked against (17)."""
    r = rig("lockstep")
    narrow = {**r.params, "ppf.a": [1e-9] * 4, "ppf.b": [1e-9] * 4}
    r.loop.validate(narrow, {"ppf.a", "ppf.b"})  # no tick yet: no current error to check
    r.send(0)
    assert np.any(r.loop.e_last != 0.0)
    with pytest.raises(ConfigError, match=r"violates \(17\) with the new envelope at t = 0.000 s: x_R: e = ") as err:
        r.loop.validate(narrow, {"ppf.a", "ppf.b"})
    assert all(f"{name}: e = " in str(err.value) for name in r.outputs)
    r.loop.validate(narrow, {"gains.kp"})
    with pytest.raises(ConfigError, match="rate_hz"):
        r.loop.validate({**r.params, "rate_hz": 0.0}, {"rate_hz"})
    assert np.array_equal(r.ctrl.ppf.a, r.params["ppf.a"]) and r.ctrl.params["rate_hz"] == r.params["rate_hz"]


def test_law_failures_are_counted_and_logged_rate_limited_with_the_signal(rig):
    """Eight states with arm joint 1 at 1e200 rad: eight zero-effort answers (the law's own), law_failures = 8 in the
    report (ERROR, naming h) and in the internals (counting 1 … 8, ok false), four error logs (1st, 2nd, 4th, 8th)
    naming h; no refusal counted. A good state then gets a non-zero command, the counter stays 8 and the next
    report is OK again."""
    r = rig("lockstep")
    loop = r.loop
    bad = r.q0.copy()
    bad[3] = 1e200
    for k in range(8):
        r.send(k * MS, q=bad)
    assert len(r.out.commands) == 8 and all(np.all(tau == 0.0) for _, _, tau in r.out.commands)
    ticks = r.out.ticks
    assert [n for *_, n in ticks] == list(range(1, 9))
    assert all(not diag.ok and diag.failure == "h" and math.isnan(diag.tau_cmd[2]) for _, _, diag, _, _ in ticks)
    level, message, values = loop.report()
    v = dict(values)
    assert level == ERROR and "law failures: 8 ticks" in message and "signal h)" in message
    assert v["law_failures"] == "8" and v["law_failure_signal"] == "h" and loop.first_law_failure == "h"
    logs = r.log.messages("error", "law failure")
    assert len(logs) == 4 and all("first non-finite signal: h (52) [h]" in m for m in logs)
    assert "(8 so far)" in logs[-1] and not loop.rejected
    r.send(8 * MS)
    assert np.any(r.out.commands[-1][2] != 0.0)
    level, _, values = loop.report()
    assert level == OK and dict(values)["law_failures"] == "8"


class FakeLaw:
    """A law whose step raises ``error`` or returns ``tau`` (the loop needs step, reset, configure, name)."""

    name = "fake"

    def __init__(self, p: int, *, tau=None, error: Exception | None = None) -> None:
        self.p, self.tau, self.error, self.resets = p, tau, error, 0

    def step(self, t, q, v, y_d, yd_dot, yd_ddot):
        if self.error is not None:
            raise self.error
        diag = SimpleNamespace(ok=True, failure="", e=np.zeros(self.p), violated=np.zeros(self.p, dtype=bool))
        return np.array(self.tau, dtype=float), diag

    def reset(self) -> None:
        self.resets += 1

    def configure(self, params) -> None: ...


@pytest.mark.parametrize("law,reason", [(dict(error=WmmError("singular")), "law_error"),
                                        (dict(tau=[math.nan, 0.0, 0.0, 0.0]), "law_nonfinite")])
def test_a_law_that_raises_or_answers_non_finite_is_refused_with_zero_effort(rig, nominal, law, reason):
    r = rig("lockstep", ctrl=FakeLaw(nominal.desc.p, **law))
    r.send(0)
    assert [c[::2] for c in r.out.commands] == [(0, None)] and r.out.ticks == [] and r.loop.rejected == {reason: 1}
    if reason == "law_error":
        assert r.log.records[-1] == ("error", "control law failed at t = 0.000000 s: singular",
                                     {"throttle_duration_sec": 1.0})


def test_the_report_says_what_the_loop_is_doing(rig):
    r = rig("lockstep")
    assert r.loop.report()[:2] == (OK, "no state yet")
    r.send(0)
    level, message, values = r.loop.report(clock_error="a second /clock publisher")
    v = dict(values)
    assert (level, message) == (ERROR, "a second /clock publisher")
    assert (v["controller"], v["mode"], v["ticks"], v["window_end_s"], v["waiting_for_reference"]) == \
        ("neural_ppf", "lockstep", "1", f"{WINDOW_S:.6f}", "False")
    assert v["tick_count"] == "1" and "ticks_behind" not in v  # (lockstep: no lag report)


def test_warm_up_leaves_the_law_as_fresh(scenario, nominal):
    """warm_up steps the law once (the kernels' first call) and resets it: the first answer afterwards is the one
    a fresh law gives."""
    ctl = scenario.controller
    warmed, fresh = make_controller(ctl, nominal), make_controller(ctl, nominal)
    log = FakeLog()
    warm_up(warmed, nominal, ctl["model.theta_d"], log)
    q = np.asarray(scenario.sim["q0"], dtype=float)
    y, yd, ydd = np.zeros(nominal.desc.p), np.zeros(nominal.desc.p), np.zeros(nominal.desc.p)
    y[:] = make_trajectory(scenario.reference, n_extra=0, n_arm=nominal.desc.n).sample(0.0)[0]
    tau_w, _ = warmed.step(0.0, q, np.zeros(nominal.desc.p), y, yd, ydd)
    tau_f, _ = fresh.step(0.0, q, np.zeros(nominal.desc.p), y, yd, ydd)
    assert np.array_equal(tau_w, tau_f) and log.records == []


def test_a_sim_dt_that_is_not_the_control_period_holds_the_loop_until_it_is(rig):
    """check_period (the sim's dt from its report): 2 ms against rate_hz 1000 is an ERROR in the report and the loop
    publishes nothing (either mode); the right dt resumes it."""
    for mode in ("lockstep", "realtime"):
        r = rig(mode)
        err = r.loop.check_period(2_000_000)
        assert "0.002 s is not the control period 1/rate_hz = 0.001 s" in err
        r.send(0, seq=1)
        if mode == "realtime":
            r.loop.on_timer(0)
        assert r.out.commands == [] and r.loop.report()[:2] == (ERROR, err)
        assert r.loop.check_period(1_000_000) == ""
        r.send(MS, seq=2)
        if mode == "realtime":
            r.loop.on_timer(MS)
        assert len(r.out.commands) == 1, mode
