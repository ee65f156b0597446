"""The sim's loop core, :class:`wmm_sim.stepper.SimStepper`, driven directly (no DDS, no node): a real ideal plant
that records the efforts it is given, a fake outbox, a fake wall clock, a fake logger, and commands serialized
with the project's encoders.

Lockstep: the plant steps once, exactly on the command answering the waiting state (its stamp, an echo of a
sequence number the state was offered with, the actuators' names, finite efforts); every other command is refused
with its Reason, counted, logged rate-limited and never consumed; one writer is the partner; the waiting state is
re-offered when overdue, and a second answer to a re-offer is a ``late_answer``; ~/pause, ~/step and ~/reset;
the end of the run and a plant error. Realtime: the run starts on the answer to t = 0, the plant steps ahead on
the answer to the state just published, a period without it steps at its deadline (missed), the watchdog, and a
realtime run answered in time publishes the lockstep run byte for byte. The one clip: finite, ±tau_limit,
lowered live. The report's level, message and values; :func:`run_realtime` on a short run.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from core_fakes import (FakeClock, FakeLog, RecordingPlant, SimOutboxRecorder, array_command, echo,
                        joint_command)
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from wmm_control.errors import PlantError
from wmm_control.loop_stats import Counters
from wmm_control.wire import CdrError, JointCommandEncoder, StampError, StateDecoder
from wmm_control.wire.cdr import read_float64_array, read_joint_command
from wmm_control.protocol import ECHO_WIDTH, Reason
from wmm_control.scenario import load_scenario
from wmm_sim.plants import make_plant
from wmm_sim.stepper import COMMAND_PARTNER_TIMEOUT_S, ERROR, OK, STALL_REPORT_S, WARN, SimStepper, run_realtime

pytestmark = pytest.mark.timeout(120)

CONFIG = "config/paper_fig5_9.yaml"
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
ANY_FLOAT = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                      st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0]),
                      st.floats(-10.0, 10.0))
NAME = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_0123456789", min_size=1, max_size=12)


@pytest.fixture(scope="module")
def sim_params():
    return load_scenario(CONFIG, ["sim.plant=ideal"]).sim


@pytest.fixture(scope="module")
def shared_plant(sim_params):
    """One ideal plant for the module, reset to q0 for each rig (building it parses the robot file)."""
    return make_plant(sim_params)


class SimRig:
    """A stepper on a recording plant with its fakes; ``answer`` makes the controller's command to a state."""

    def __init__(self, plant, mode: str, *, steps=None, command_timeout=3600.0, fail_at=None) -> None:
        plant.reset()
        self.plant = RecordingPlant(plant, fail_at=fail_at)
        self.desc = plant.robot.desc
        self.actuators = list(self.desc.actuators)
        self.out, self.clock, self.log = SimOutboxRecorder(self.desc), FakeClock(), FakeLog()
        self.starts, self.ends = [], []
        self.stepper = SimStepper(self.plant, mode=mode, steps=steps, outbox=self.out, actuators=self.actuators,
                                  order=np.arange(self.desc.p), command_timeout=command_timeout,
                                  on_start=lambda: self.starts.append(self.stepper.k), on_end=self.ends.append,
                                  log=self.log, clock=self.clock)
        self.dt = self.stepper.dt_ns
        self._encoder = JointCommandEncoder(np.arange(self.desc.p), self.actuators)

    def answer(self, tau, t_ns: int | None = None, seq: int | None = None) -> bytes:
        """The stamped command answering the state of t_ns (default: the current one), echoing ``seq`` (default:
        the sequence number of the last joint_states published)."""
        st_ = self.stepper
        t_ns = st_.k * self.dt if t_ns is None else t_ns
        return self._encoder.encode(t_ns, st_.js_seq if seq is None else seq, np.asarray(tau, dtype=float))

    def send(self, tau, t_ns: int | None = None, seq: int | None = None, pub_seq: int | None = None) -> None:
        self.stepper.on_joint_command(self.answer(tau, t_ns, seq), pub_seq)

    def snapshot(self):
        """What a refused command must leave as it was."""
        pend = self.stepper.pending
        return self.stepper.k, pend.stamp_ns, pend.first_seq, pend.last_seq, len(self.plant.applied)


@pytest.fixture
def rig(shared_plant):
    """rig(mode, **kw) → a SimRig, started (lockstep: the state of t = 0 waits for its answer; realtime: waits for
    the answer to t = 0)."""
    def make(mode: str = "lockstep", start: bool = True, **kw) -> SimRig:
        r = SimRig(shared_plant, mode, **kw)
        if start:
            r.stepper.start()
        return r
    return make


def _js_stamp(desc, js: bytes) -> int:
    dec = StateDecoder(desc)
    assert dec.read_joint_states(js) is None
    return dec.js_ns


# -- lockstep -------------------------------------------------------------------------------------------------

def test_lockstep_start_publishes_clock_and_state_of_t0_and_waits_for_its_answer(rig):
    r = rig("lockstep", start=False)
    st_ = r.stepper
    assert st_.report(r.clock())[:2] == (WARN, "waiting for start")
    st_.start()
    assert st_.started and st_.waiting_for == "" and r.log.messages("info", "starting the lockstep run")
    assert r.out.clocks == [0] and len(r.out.states) == 1 and _js_stamp(r.desc, r.out.states[0][0]) == 0
    pend = st_.pending
    assert (pend.stamp_ns, pend.first_seq, pend.last_seq) == (0, 1, 1) and r.plant.applied == []
    assert st_.report(r.clock())[:2] == (OK, "running")


def test_lockstep_steps_once_on_the_answer_and_offers_the_next_state(rig):
    r = rig("lockstep")
    st_ = r.stepper
    for k in range(3):
        tau = np.full(4, 0.5 * (k + 1))
        r.send(tau)
        assert st_.k == k + 1 and len(r.plant.applied) == k + 1 and np.array_equal(r.plant.applied[-1], tau)
        assert np.array_equal(st_.tau_applied, tau)
        assert r.out.clocks == [i * r.dt for i in range(k + 2)]
        assert _js_stamp(r.desc, r.out.states[-1][0]) == (k + 1) * r.dt
        pend = st_.pending
        assert (pend.stamp_ns, pend.first_seq, pend.last_seq) == ((k + 1) * r.dt, k + 2, k + 2)
    js = deserialize_message(r.out.states[-1][0], JointState)
    effort = dict(zip(js.name, js.effort))
    assert [effort[j] for j in r.desc.actuator_joints] == [1.5] * 4  # the state carries the effort applied
    assert not st_.rejected


def _garbage(r):
    return b"\x01\x02"


def _bad_stamp(r):
    return joint_command((-1, 0), echo(r.stepper.js_seq), r.actuators, [0.0] * 4)


def _wrong_length(r):
    return joint_command(0, echo(r.stepper.js_seq), r.actuators[:3], [0.0] * 3)


def _wrong_names(r):
    return joint_command(0, echo(r.stepper.js_seq), ["a", "b", "c", "d"], [0.0] * 4)


def _nonfinite(r):
    return joint_command(0, echo(r.stepper.js_seq), r.actuators, [math.nan, 0.0, 0.0, 0.0])


def _not_pending(r):
    return r.answer([0.0] * 4, t_ns=(r.stepper.k + 1) * r.dt)


def _bad_echo(r):
    return r.answer([0.0] * 4, seq=r.stepper.js_seq + 1)


def _future(r):
    return r.answer([0.0] * 4, t_ns=(r.stepper.k + 1) * r.dt)


REFUSED_JOINT = [("lockstep", Reason.COMMAND_MALFORMED, _garbage), ("lockstep", Reason.BAD_STAMP, _bad_stamp),
                 ("lockstep", Reason.COMMAND_WRONG_LENGTH, _wrong_length),
                 ("lockstep", Reason.COMMAND_WRONG_NAMES, _wrong_names),
                 ("lockstep", Reason.COMMAND_NONFINITE, _nonfinite),
                 ("lockstep", Reason.COMMAND_NOT_PENDING, _not_pending),
                 ("lockstep", Reason.COMMAND_BAD_ECHO, _bad_echo),
                 ("realtime", Reason.COMMAND_FUTURE, _future), ("realtime", Reason.COMMAND_NONFINITE, _nonfinite)]
REFUSED_ARRAY = [("lockstep", Reason.COMMAND_ARRAY_IN_LOCKSTEP, [1.0, 2.0, 3.0, 4.0]),
                 ("lockstep", Reason.COMMAND_WRONG_LENGTH, [1.0, 2.0]),
                 ("realtime", Reason.COMMAND_WRONG_LENGTH, [1.0, 2.0]),
                 ("realtime", Reason.COMMAND_NONFINITE, [math.inf, 0.0, 0.0, 0.0])]


def _running_realtime(rig):
    """A realtime rig whose run started on the answer to t = 0 (the newest command: zero effort)."""
    r = rig("realtime")
    r.send([0.0] * 4)
    assert r.stepper.started and r.starts == [0]
    return r


@pytest.mark.parametrize("mode,reason,make", REFUSED_JOINT, ids=[f"{m}-{r}" for m, r, _ in REFUSED_JOINT])
def test_a_refused_joint_command_is_counted_under_its_reason_and_never_consumed(rig, mode, reason, make):
    r = rig("lockstep") if mode == "lockstep" else _running_realtime(rig)
    before = r.snapshot()
    r.stepper.on_joint_command(make(r), None)
    assert r.stepper.rejected == {str(reason): 1} and r.snapshot() == before
    assert r.log.messages("warning", f"refused a command ({reason}, 1 so far)")
    if mode == "realtime":  # the newest command is still the one before: zero effort
        r.stepper.on_deadline()
        assert np.array_equal(r.plant.applied[-1], np.zeros(4))


@pytest.mark.parametrize("mode,reason,values", REFUSED_ARRAY, ids=[f"{m}-{r}" for m, r, _ in REFUSED_ARRAY])
def test_a_refused_array_command_is_counted_under_its_reason(rig, mode, reason, values):
    r = rig("lockstep") if mode == "lockstep" else _running_realtime(rig)
    before = r.snapshot()
    r.stepper.on_command(array_command(values), None)
    r.stepper.on_command(b"\x01\x02", None)
    assert r.stepper.rejected == {str(reason): 1, "command_malformed": 1} and r.snapshot() == before


def test_refusals_are_logged_rate_limited(rig):
    """20 NaN commands (10 Float64MultiArray, 10 stamped): counted 20, warned 5 times (1st, 2nd, 4th, 8th, 16th)."""
    r = rig("lockstep")
    for _ in range(10):
        r.stepper.on_command(array_command([math.nan, 0.0, 0.0, 0.0]), None)
        r.stepper.on_joint_command(_nonfinite(r), None)
    assert r.stepper.rejected == {"command_nonfinite": 20} and r.stepper.k == 0
    warnings = r.log.messages("warning", "command_nonfinite")
    assert [w.split(", ")[1] for w in warnings] == [f"{n} so far)" for n in (1, 2, 4, 8, 16)]
    values = dict(r.stepper.report(r.clock())[2])
    assert values["rejected/command_nonfinite"] == "20"


def test_the_partner_is_the_first_accepted_writer_until_it_falls_silent(rig):
    """Lockstep: the first accepted answer pairs; a command numbered outside the partner's window is
    foreign_publisher (never consumed); a foreign command inside the window refused for its content does not move
    the partner on; after COMMAND_PARTNER_TIMEOUT_S of silence the next writer pairs anew."""
    r = rig("lockstep")
    st_ = r.stepper
    r.send([1.0] * 4, pub_seq=1)
    assert st_.k == 1 and st_.jcmd_partner.pairings == 1
    before = r.snapshot()
    r.send([1.0] * 4, pub_seq=500)  # another writer's numbering
    assert st_.rejected == {"foreign_publisher": 1} and r.snapshot() == before
    st_.on_joint_command(_not_pending(r), 2)  # in the window, refused for its content: the partner stays at 1
    r.send([1.0] * 4, pub_seq=2)
    assert st_.k == 2 and st_.rejected == {"foreign_publisher": 1, "command_not_pending": 1}
    r.clock.advance(COMMAND_PARTNER_TIMEOUT_S + 0.5)  # the partner falls silent (a restarted controller)
    r.send([1.0] * 4, pub_seq=900)
    assert st_.k == 3 and st_.jcmd_partner.pairings == 2 and st_.rejected["foreign_publisher"] == 1
    report = dict(st_.report(r.clock())[2])
    assert report["controller_pairings"] == "2" and report["rejected/foreign_publisher"] == "1"


def test_realtime_array_commands_come_from_one_writer(rig):
    r = _running_realtime(rig)
    r.stepper.on_command(array_command([1.0] * 4), 1)
    r.stepper.on_command(array_command([2.0] * 4), 7)  # a second writer
    assert r.stepper.rejected == {"foreign_publisher": 1}
    r.stepper.on_deadline()
    assert np.array_equal(r.plant.applied[-1], [1.0] * 4)


def test_an_overdue_state_is_reoffered_and_a_second_answer_is_a_late_answer(rig):
    r = rig("lockstep")
    st_ = r.stepper
    assert not st_.reoffer(0.5)  # not overdue yet
    r.clock.advance(0.6)
    assert st_.reoffer(0.5) and st_.events == {"reoffers": 1}
    assert r.out.states == [r.out.states[0]] * 2 and r.out.clocks == [0]  # the same state again, no new /clock
    pend = st_.pending
    assert (pend.stamp_ns, pend.first_seq, pend.last_seq, pend.offers) == (0, 1, 2, 2)
    r.send([1.0] * 4, seq=1)  # the answer to the first offer steps
    assert st_.k == 1
    r.send([1.0] * 4, t_ns=0, seq=2)  # the answer to the re-offer: harmless, not consumed, not refused
    assert st_.k == 1 and st_.events["late_answer"] == 1 and not st_.rejected
    r.send([1.0] * 4, t_ns=0, seq=9)  # not an echo of the state answered: refused
    assert st_.rejected == {"command_not_pending": 1} and st_.k == 1


def test_a_state_waiting_too_long_is_a_warn_in_the_report(rig):
    r = rig("lockstep")
    level, message, values = r.stepper.report(r.clock() + STALL_REPORT_S + 1.0)
    assert level == WARN and message.startswith("waiting 2.0 s for the answer to the state of t = 0.000000 s")
    assert "(offered 1 times)" in message and float(dict(values)["answer_wait_s"]) == pytest.approx(2.0, abs=1e-3)
    r.stepper.pause(True)
    assert r.stepper.report(r.clock() + 5.0)[:2] == (OK, "paused")  # paused: waiting is expected
    assert r.stepper.report(r.clock(), clock_error="two sims")[:2] == (ERROR, "two sims")


def test_lockstep_pause_holds_the_answer_and_step_advances_one_period(rig):
    r = rig("lockstep")
    st_ = r.stepper
    assert st_.step_once() == (False, "not paused: ~/step advances one control period while paused")
    assert st_.pause(True) == "paused at t = 0.000000 s" and st_.paused
    r.send([1.0] * 4)
    assert st_.k == 0 and r.plant.applied == []  # held
    assert st_.step_once() == (True, "stepped to t = 0.001000 s") and st_.k == 1
    assert np.array_equal(r.plant.applied[-1], [1.0] * 4)
    ok, message = st_.step_once()  # no answer held: one step granted for the next one
    assert ok and message == "will step when the command for t = 0.001000 s arrives" and st_.k == 1
    r.send([2.0] * 4)
    assert st_.k == 2 and np.array_equal(r.plant.applied[-1], [2.0] * 4)
    r.send([3.0] * 4)  # the budget is spent: held again
    assert st_.k == 2
    assert st_.pause(False) == "running" and st_.k == 3 and np.array_equal(r.plant.applied[-1], [3.0] * 4)
    r.send([4.0] * 4)
    assert st_.k == 4


def test_reset_returns_to_q0_at_t0_and_drops_the_waiting_state(rig):
    r = rig("lockstep")
    st_ = r.stepper
    q0 = np.array(r.plant.q)
    for _ in range(3):
        r.send([5.0] * 4)
    assert st_.k == 3 and not np.array_equal(r.plant.q, q0)
    stale = r.answer([1.0] * 4)  # the answer to the state of 3 dt, arriving after the reset
    assert st_.reset() == (True, "reset to q0, t = 0")
    assert st_.k == 0 and np.array_equal(r.plant.q, q0) and st_.tau_applied is None
    assert r.out.clocks[-1] == 0 and st_.pending.stamp_ns == 0 and st_.events["resets"] == 1
    st_.on_joint_command(stale, None)
    assert st_.rejected == {"command_not_pending": 1} and st_.k == 0
    r.send([1.0] * 4)
    assert st_.k == 1


def test_reset_before_the_start_publishes_nothing(rig):
    r = rig("lockstep", start=False)
    assert r.stepper.reset() == (True, "reset to q0, t = 0") and r.out.clocks == []


def test_the_run_ends_after_its_steps_and_refuses_nothing_after(rig):
    r = rig("lockstep", steps=3)
    st_ = r.stepper
    for _ in range(3):
        r.send([1.0] * 4)
    assert st_.finished and r.ends == ["finished"] and st_.exit_code == 0
    assert r.out.clocks == [0, r.dt, 2 * r.dt] and st_.last_state_ns == 2 * r.dt  # nothing after the last step
    assert not st_.pending.waiting and not st_.reoffer(0.0)
    r.send([1.0] * 4)
    assert st_.events["command_after_end"] == 1 and not st_.rejected and st_.k == 3
    assert st_.reset() == (False, "the run has finished")
    st_.pause(True)
    assert st_.step_once() == (False, "the run has finished")
    assert st_.report(r.clock())[:2] == (OK, "finished") and r.ends == ["finished"]


def test_a_plant_error_ends_the_run_with_exit_code_1(rig):
    r = rig("lockstep", fail_at=2)
    st_ = r.stepper
    r.send([1.0] * 4)
    r.send([1.0] * 4)
    assert st_.finished and r.ends == ["plant_error"] and st_.exit_code == 1
    assert st_.plant_error == "the plant diverged (test)" and st_.events["plant_errors"] == 1
    assert r.log.messages("error", "the plant diverged (test): stopping")
    assert r.out.clocks == [0, r.dt]


def test_step_propagates_a_plant_error(rig):
    """The headless runner's path: step() raises (the node's policies end the run instead)."""
    r = rig("lockstep", start=False, fail_at=1)
    with pytest.raises(PlantError):
        r.stepper.step([0.0] * 4)


def test_observers_see_every_publication_and_the_end(rig):
    r = rig("lockstep", start=False, steps=2)
    seen = []

    class Observer:
        def on_publish(self, stepper, t_ns):
            seen.append(("publish", t_ns, len(r.out.clocks)))  # before the /clock of t_ns goes out

        def on_finish(self, stepper):
            seen.append(("finish", stepper.k, list(r.ends)))  # before the host's end of run

    r.stepper.observers.append(Observer())
    r.stepper.start()
    r.send([0.0] * 4)
    r.send([0.0] * 4)
    assert seen == [("publish", 0, 0), ("publish", r.dt, 1), ("finish", 2, [])] and r.ends == ["finished"]


# -- the one clip --------------------------------------------------------------------------------------------

def test_the_clip_zeroes_non_finite_and_wrong_length_efforts_and_bounds_the_rest(rig):
    r = rig("lockstep", start=False)
    st_ = r.stepper
    limit = st_.tau_limit.copy()
    assert np.all(limit > 0) and np.array_equal(limit, st_.tau_max)
    assert np.array_equal(st_.apply([math.nan, 1.0, 1.0, 1.0]), np.zeros(4))
    assert np.array_equal(st_.apply([math.inf, 0.0, 0.0, 0.0]), np.zeros(4))
    assert np.array_equal(st_.apply([1.0, 1.0]), np.zeros(4))
    assert np.array_equal(st_.apply([1e6, -1e6, 0.5, -0.5]), [limit[0], -limit[1], 0.5, -0.5])
    st_.set_torque_limit(1.0)  # lowered live
    assert np.array_equal(st_.apply([5.0, -5.0, 0.5, -0.5]), [1.0, -1.0, 0.5, -0.5])
    st_.set_torque_limit(1e9)  # never above the plant's bound
    assert np.array_equal(st_.tau_limit, st_.tau_max)


def test_a_lockstep_answer_is_applied_clipped(rig):
    r = rig("lockstep")
    r.stepper.set_torque_limit(2.0)
    r.send([100.0, -100.0, 1.0, -3.0])
    assert np.array_equal(r.plant.applied[-1], [2.0, -2.0, 1.0, -2.0])


@settings(max_examples=200, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(tau=st.lists(ANY_FLOAT, min_size=0, max_size=6), limit=st.floats(0.0, 100.0))
def test_every_effort_the_clip_gives_is_finite_and_within_the_limit(rig, tau, limit):
    st_ = rig("lockstep", start=False).stepper
    st_.set_torque_limit(limit)
    out = st_.apply(tau)
    bound = np.minimum(limit, st_.tau_max)
    assert out.shape == (4,) and np.all(np.isfinite(out)) and np.all(np.abs(out) <= bound)
    arr = np.array(tau, dtype=float)
    if arr.shape != (4,) or not np.all(np.isfinite(arr)):
        assert np.array_equal(out, np.zeros(4))
    else:
        clipped = np.clip(arr, -bound, bound)
        with np.errstate(over="ignore"):
            overflow = not np.isfinite(np.sum(arr))
        assert np.array_equal(out, clipped) or (overflow and np.array_equal(out, np.zeros(4)))


# -- any command stream (property) --------------------------------------------------------------------------

@st.composite
def array_commands(draw):
    """A serialized Float64MultiArray of any length and content (or, sometimes, garbage bytes)."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.binary(max_size=64))
    n = draw(st.sampled_from([4, 4, 4, 0, 3, 5, 40]))
    msg = Float64MultiArray(data=draw(st.lists(ANY_FLOAT, min_size=n, max_size=n)))
    msg.layout.dim = [MultiArrayDimension(label="actuators", size=draw(st.integers(0, 9)), stride=4)]
    return serialize_message(msg)


@st.composite
def joint_commands(draw, r: SimRig):
    """A serialized stamped command for the stepper as it stands: the right answer (lockstep: to the waiting
    state; realtime: stamped now), the right answer with one defect, or any mix of defects — stamp (the one
    before, after, 0, no time), echo (just outside the offers, not a number), names (missing, extra, duplicated,
    wrong), efforts (huge, non-finite; wrong length), a position of the wrong length — or garbage bytes."""
    st_ = r.stepper
    dt, now = r.dt, st_.k * r.dt
    pend = st_.pending
    first, last = (pend.first_seq, pend.last_seq) if pend.waiting else (1, max(st_.js_seq, 1))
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
    frame_id = echo(draw(st.integers(first, last)))
    if many or which == "echo":
        how = draw(st.sampled_from((["in"] * 3 if many else []) + ["below", "above", "text", "empty", "long"]))
        frame_id = {"in": frame_id, "below": echo(first - 1), "above": echo(last + 1), "text": "echo", "empty": "",
                    "long": "1" + echo(last)}[how]
    names = draw(st.permutations(r.actuators))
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
    return joint_command(stamp, frame_id, names, draw(st.lists(values, min_size=n_eff, max_size=n_eff)),
                         [0.0] * n_pos)


def _joint_command_verdict(r: SimRig, buf):
    """(refusal reasons allowed, τ in the robot file's order) of a joint command, read by the reference parser."""
    try:
        t_ns, frame_id, names, effort = read_joint_command(buf)
    except StampError:
        return {"bad_stamp"}, None
    except CdrError:
        return {"command_malformed"}, None
    if len(names) != len(r.actuators):
        return {"command_wrong_length"}, None
    if sorted(names) != sorted(r.actuators):
        return {"command_wrong_names"}, None
    if not np.all(np.isfinite(effort)):
        return {"command_nonfinite"}, None
    tau = np.array([effort[names.index(a)] for a in r.actuators])
    st_ = r.stepper
    if st_.mode == "realtime":
        return ({"command_future"} if t_ns > st_.k * r.dt else set()), tau
    pend = st_.pending
    echo_ = int(frame_id) if frame_id.isdigit() and len(frame_id) <= ECHO_WIDTH else None
    if t_ns != pend.stamp_ns:
        return {"command_not_pending"}, tau
    if echo_ is None or not pend.first_seq <= echo_ <= pend.last_seq:
        return {"command_bad_echo"}, tau
    return set(), tau


def _array_verdict(r: SimRig, buf):
    """(refusal reasons allowed, τ) of a Float64MultiArray command."""
    try:
        vals = np.array(read_float64_array(buf))
    except CdrError:
        return {"command_malformed"}, None
    if len(vals) != len(r.actuators):
        return {"command_wrong_length"}, None
    with np.errstate(over="ignore"):
        if not np.isfinite(np.sum(vals)):
            return {"command_nonfinite"}, None
    if r.stepper.mode == "lockstep":
        return {"command_array_in_lockstep"}, None
    return set(), vals


def _safe(applied, tau, limit) -> bool:
    """``applied`` is τ clipped, or zero effort for finite efforts whose sum overflows (both safe)."""
    clipped = np.clip(tau, -limit, limit)
    with np.errstate(over="ignore"):
        overflow = not np.isfinite(np.sum(tau))
    return np.array_equal(applied, clipped) or (overflow and not np.any(applied))


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@SETTINGS
@given(data=st.data())
def test_any_command_stream_steps_only_on_accepted_commands_with_clipped_efforts(rig, mode, data):
    """Any command stream — stamped commands with any stamp, echo, names and efforts, Float64MultiArray commands of
    any length and content, garbage bytes, re-offers of the waiting state in between: nothing raises; every
    effort reaching the plant is finite and within ±tau_limit; a refused command is counted once under one of the
    reasons it deserves and never consumed. Lockstep: the plant steps once exactly on the command answering the
    waiting state, with its clipped efforts, and the next state then waits. Realtime: each deadline's step applies
    the newest accepted command, clipped (zero effort before the first one)."""
    r = rig(mode, start=False)
    st_ = r.stepper
    st_.start(wait_for_controller=False)  # realtime: as after the answer to t = 0
    limit, newest = st_.tau_limit, None
    for _ in range(data.draw(st.integers(1, 12))):
        what = data.draw(st.sampled_from(["joint", "joint", "array", "reoffer"] if mode == "lockstep"
                                         else ["joint", "array"]))
        before, rejected0 = r.snapshot(), Counters(st_.rejected)
        if what == "reoffer":  # what the sim's re-offer timer does while the state waits
            r.clock.advance(1.0)
            assert st_.reoffer(0.5)
            assert r.snapshot() == (*before[:3], st_.js_seq, before[4]) and st_.pending.first_seq == before[2]
            continue
        if what == "array":
            buf = data.draw(array_commands())
            reasons, tau = _array_verdict(r, buf)
            st_.on_command(buf, None)
        else:
            buf = data.draw(joint_commands(r))
            reasons, tau = _joint_command_verdict(r, buf)
            st_.on_joint_command(buf, None)
        delta = {k: c - rejected0.get(k, 0) for k, c in st_.rejected.items() if c != rejected0.get(k, 0)}
        event(f"{what}: {', '.join(sorted(delta)) or 'accepted'}")
        if reasons:
            assert len(delta) == 1 and list(delta.values()) == [1] and set(delta) <= reasons, (delta, reasons)
        else:
            assert delta == {}, delta
        if mode == "lockstep":
            if reasons:  # never consumed: the same state still waits, nothing stepped
                assert r.snapshot() == before
            else:
                assert st_.k == before[0] + 1 and len(r.plant.applied) == before[4] + 1
                assert _safe(r.plant.applied[-1], tau, limit)
                pend = st_.pending
                assert pend.stamp_ns == st_.k * r.dt and pend.first_seq == pend.last_seq == st_.js_seq
        else:
            if not reasons:
                newest = tau.copy()
            st_.on_deadline()
            assert len(r.plant.applied) == before[4] + 1 and st_.k == before[0] + 1
            assert _safe(r.plant.applied[-1], np.zeros(4) if newest is None else newest, limit)
        assert all(np.all(np.isfinite(a)) and np.all(np.abs(a) <= limit) for a in r.plant.applied)
    assert np.all(np.isfinite(r.plant.q)) and np.all(np.isfinite(r.plant.v))


# -- realtime ----------------------------------------------------------------------------------------------

def test_a_realtime_run_starts_on_the_answer_to_t0(rig):
    r = rig("realtime")
    st_ = r.stepper
    assert not st_.started and st_.waiting_for == "the controller's answer to t = 0"
    assert st_.report(r.clock())[:2] == (WARN, "waiting for the controller's answer to t = 0")
    assert r.out.clocks == [0] and st_.pending.stamp_ns == 0
    r.send([1.0] * 4, seq=2)  # not an echo of the state of t = 0
    assert st_.rejected == {"command_bad_echo": 1} and not st_.started
    r.send([1.0] * 4)
    assert st_.started and r.starts == [0] and st_.waiting_for == "" and not st_.pending.waiting
    assert r.log.messages("info", "starting the realtime run") and r.plant.applied == []


def test_realtime_without_waiting_starts_at_once(rig):
    r = rig("realtime", start=False)
    r.stepper.start(wait_for_controller=False)
    assert r.stepper.started and r.starts == [0]


def test_the_answer_steps_the_plant_at_once_and_its_state_waits_for_the_deadline(rig):
    r = _running_realtime(rig)
    st_, dt = r.stepper, r.dt
    tau = np.array([1.0, -1.0, 0.5, -0.5])
    r.send(tau, t_ns=0)  # the newest answer to t = 0
    assert st_.try_step_ahead()
    assert st_.k == 1 and np.array_equal(r.plant.applied[-1], tau) and st_.stepped_ahead  # stepped ...
    assert r.out.clocks == [0] and len(r.out.states) == 1  # ... its state of t = dt not yet out
    assert st_.try_step_ahead() and st_.k == 1  # one step per period
    r.send(tau, t_ns=dt)  # stamped with the state held back: not in force yet
    assert st_.rejected == {"command_future": 1}
    st_.on_deadline()  # the deadline of t = dt: the state goes out, nothing is stepped again
    assert st_.k == 1 and len(r.plant.applied) == 1 and st_.step_fresh and not st_.stepped_ahead
    assert r.out.clocks == [0, dt] and len(r.out.states) == 2 and _js_stamp(r.desc, r.out.states[-1][0]) == dt
    assert "missed_periods" not in st_.events


def test_a_period_without_its_answer_steps_at_the_deadline_with_the_newest_command(rig):
    r = _running_realtime(rig)
    st_, dt = r.stepper, r.dt
    first, late = np.full(4, 1.0), np.full(4, 2.0)
    r.send(first, t_ns=0)
    assert st_.try_step_ahead()
    st_.on_deadline()  # t = dt published; its answer does not come in time
    assert not st_.try_step_ahead() and st_.k == 1
    st_.on_deadline()  # deadline of 2 dt: stepped now, with the command in force (missed)
    assert st_.k == 2 and np.array_equal(r.plant.applied[-1], first) and not st_.step_fresh
    assert st_.events.get("missed_periods") == 1 and r.out.clocks == [0, dt, 2 * dt]
    r.send(late, t_ns=dt)  # the late answer (to t = dt) does not step ahead ...
    assert not st_.try_step_ahead() and st_.k == 2
    st_.on_deadline()  # ... it is applied at the next deadline, one period late: not a second miss
    assert st_.k == 3 and np.array_equal(r.plant.applied[-1], late) and st_.step_fresh
    assert st_.events.get("missed_periods") == 1


def test_an_unstamped_command_never_steps_ahead(rig):
    r = _running_realtime(rig)
    st_ = r.stepper
    tau = [0.5, 0.5, -0.5, -0.5]
    st_.on_command(array_command(tau), None)
    assert not st_.try_step_ahead() and st_.k == 0  # it answers no state: the step waits for the deadline
    st_.on_deadline()
    assert st_.k == 1 and np.array_equal(r.plant.applied[-1], tau) and st_.step_fresh


def test_realtime_pause_holds_the_step_taken_ahead_step_publishes_it_reset_drops_it(rig):
    r = _running_realtime(rig)
    st_, dt = r.stepper, r.dt
    r.send([1.0] * 4, t_ns=0)
    assert st_.try_step_ahead() and st_.k == 1
    st_.pause(True)
    st_.on_deadline()  # paused: sim time stands still at 0
    assert r.out.clocks == [0] and st_.k == 1
    assert st_.step_once() == (True, "stepped to t = 0.001000 s")  # the state held back, no new step
    assert st_.k == 1 and len(r.plant.applied) == 1 and r.out.clocks == [0, dt]
    assert st_.step_once()[0] and st_.k == 2 and r.out.clocks == [0, dt, 2 * dt]  # the next one steps
    assert "missed_periods" not in st_.events  # (paused: no period to miss)
    r.send([0.0] * 4)
    st_.pause(False)
    assert st_.try_step_ahead() and st_.k == 3
    st_.reset()  # the step ahead goes with the reset
    assert st_.k == 0 and not st_.stepped_ahead and r.out.clocks[-1] == 0
    st_.on_deadline()
    assert st_.k == 1 and r.out.clocks[-1] == dt


def test_the_watchdog_applies_zero_effort_once_the_newest_command_is_too_old(rig):
    r = rig("realtime", command_timeout=0.1)
    st_ = r.stepper
    tau = np.full(4, 1.5)
    r.send(tau)  # the answer to t = 0 starts the run
    st_.on_deadline()
    assert np.array_equal(r.plant.applied[-1], tau) and not st_.watchdog_active
    r.clock.advance(0.2)
    st_.on_deadline()
    st_.on_deadline()
    assert [a.tolist() for a in r.plant.applied[1:]] == [[0.0] * 4] * 2
    assert st_.watchdog_active and st_.watchdog_steps == 2 and st_.events["watchdog_trips"] == 1
    assert r.log.messages("warning", "no fresh command: applying zero effort (watchdog)")
    assert st_.report(r.clock())[:2] == (WARN, "watchdog: no fresh command, zero effort")
    st_.on_command(array_command([0.5] * 4), None)
    st_.on_deadline()
    assert np.array_equal(r.plant.applied[-1], [0.5] * 4) and not st_.watchdog_active
    assert r.log.messages("info", "commands are back") and st_.events["watchdog_trips"] == 1
    values = dict(st_.report(r.clock())[2])
    assert values["watchdog_steps"] == "2" and values["events/watchdog_trips"] == "1"


def test_a_realtime_run_answered_in_time_publishes_the_lockstep_run(shared_plant, sim_params):
    """The step ahead keeps the discrete semantics: every period answered in time, a realtime run publishes byte
    for byte the states, in the same order with the same stamps, that a lockstep run publishes when given the same
    answers (the step from t_k applies the answer to the state of t_k in both)."""
    rt, ls = SimRig(shared_plant, "realtime"), SimRig(make_plant(sim_params), "lockstep")
    rt.stepper.start()
    ls.stepper.start()
    rng = np.random.default_rng(7)
    for k in range(200):
        tau = rng.uniform(-5.0, 5.0, size=4)
        ls.send(tau)  # lockstep steps on its answer and publishes
        rt.send(tau)  # (k = 0: the answer that starts the run)
        assert rt.stepper.try_step_ahead()
        rt.stepper.on_deadline()
    assert rt.stepper.k == ls.stepper.k == 200 and "missed_periods" not in rt.stepper.events
    assert rt.out.states == ls.out.states and rt.out.clocks == ls.out.clocks
    assert all(np.array_equal(a, b) for a, b in zip(rt.plant.applied, ls.plant.applied, strict=True))


def test_run_realtime_steps_until_the_run_ends(rig):
    """A short run (10 steps of 1 ms) with a fake wait that answers each state as a controller would: the loop
    calls wait only with time left, and ends with the run (counts only: the timing may vary)."""
    r = rig("realtime", steps=10)
    st_ = r.stepper
    r.send([0.0] * 4)
    waits = []

    def wait(timeout_ns: int) -> None:
        waits.append(timeout_ns)
        if st_.last_state_ns == st_.k * r.dt:
            r.send([1.0] * 4)

    run_realtime(st_, wait, threading.Event())
    assert st_.finished and st_.k == 10 and r.ends == ["finished"] and len(r.plant.applied) == 10
    assert r.out.clocks == [k * r.dt for k in range(10)] and all(t > 0 for t in waits)
    assert all(np.array_equal(a, np.zeros(4)) or np.array_equal(a, np.ones(4)) for a in r.plant.applied)


def test_run_realtime_returns_when_stopped_or_not_alive(rig):
    r = _running_realtime(rig)
    stop = threading.Event()
    stop.set()
    run_realtime(r.stepper, lambda ns: None, stop)
    assert r.stepper.k == 0
    run_realtime(r.stepper, lambda ns: None, threading.Event(), alive=lambda: False)
    assert r.stepper.k == 0 and not r.stepper.finished
    calls = []

    def alive() -> bool:
        calls.append(1)
        return len(calls) <= 3

    run_realtime(r.stepper, lambda ns: None, threading.Event(), alive=alive)
    assert r.stepper.k == 3 and len(r.plant.applied) == 3


def test_the_report_carries_the_loop_state_and_the_counters(rig):
    r = rig("lockstep")
    r.send([1.0] * 4)
    r.stepper.on_joint_command(b"\x00", None)
    level, message, values = r.stepper.report(r.clock())
    v = dict(values)
    assert (level, message) == (OK, "running")
    assert (v["sim_time_s"], v["steps"], v["paused"], v["waiting_for"]) == ("0.001000", "1", "False", "")
    assert v["rejected/command_malformed"] == "1" and v["step_count"] == "1" and v["clock_error"] == ""
    assert [k for k, _ in values][:2] == ["sim_time_s", "steps"]  # (the node puts mode, plant in between)


def test_realtime_not_held_is_a_warn_or_error_with_the_measured_rate_and_the_run_rate(rig):
    """The report measures steps per wall second between two reports against 1/dt: 1000 of 1000 is OK, 950 a WARN
    and 812 an ERROR ("realtime not held: 812 of 1000 steps/s"); the run's own rate (start to end) is what the
    end-of-run announcement carries. Lockstep has no such rate."""
    r = _running_realtime(rig)
    r.clock.tick = 0.0  # wall time moves only when told: exactly 1 s per window
    st_ = r.stepper
    nominal = 1e9 / r.dt
    assert r.stepper.report(r.clock())[0] == OK  # the first report marks the window
    for steps, level in ((nominal, OK), (0.95 * nominal, WARN), (0.812 * nominal, ERROR)):
        for _ in range(int(steps)):
            st_.on_deadline()
        r.clock.advance(1.0)
        lv, message, values = st_.report(r.clock())
        v = dict(values)
        rate = float(v["steps_per_s"])
        assert abs(rate - steps) < 0.5 and float(v["nominal_steps_per_s"]) == nominal
        assert lv == level, (steps, message)
        if level != OK:
            assert message == f"realtime not held: {steps:.0f} of {nominal:g} steps/s"
    held = st_.run_steps_per_s()
    assert held is not None and abs(held - st_.k / (r.clock() - st_.t_run0)) < 1.0 and held < nominal
    assert rig("lockstep").stepper.run_steps_per_s() is None


def test_a_watchdog_applying_zero_effort_outranks_a_rate_warn_but_not_a_rate_error(rig):
    """The actuators getting zero effort is what the report must say first; a rate below RATE_ERROR still wins
    (a loaded machine: "realtime not held: 981 of 1000" hid the watchdog from test_nodes_realtime)."""
    r = _running_realtime(rig)
    r.clock.tick = 0.0
    st_ = r.stepper
    nominal = 1e9 / r.dt
    r.clock.advance(1.0)  # the newest command is now 1 s old
    st_.command_timeout = 0.05
    st_.report(r.clock())  # (marks the first window)
    for steps, level, says in ((0.95 * nominal, WARN, "watchdog"), (0.812 * nominal, ERROR, "realtime not held")):
        for _ in range(int(steps)):
            st_.on_deadline()
        assert st_.watchdog_active
        r.clock.advance(1.0)
        lv, message, _ = st_.report(r.clock())
        assert lv == level and message.startswith(says) and "watchdog" in message, (steps, message)
