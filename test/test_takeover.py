"""Takeover detection (wmm_sim.takeover, docs/safety.md "A second controller"), ROS-free.

:class:`TakeoverWatch` on hand-made sequence numbers: a writer at a fixed distance from the partner for
CONTEST_STEPS distinct steps is a contest (one partner change per episode), a flood sweeping through the
partner's numbers is not (only a sustained foreign rate), a lockstep answer numbered past every number seen is a
jump, and a takeover found by its jump is not counted again by its contest. Then the sim's loop core
(:class:`wmm_sim.stepper.SimStepper`) against an impersonating rogue — numbered ahead of the partner inside its
window, the echo copied — in lockstep and realtime: ERROR status with the counts, a pairing change, the count in
the end-of-run announcement; and the same stepper under a flood and under a controller restart: no change.
"""

from __future__ import annotations

import numpy as np
import pytest
from core_fakes import FakeClock, FakeLog, RecordingPlant, SimOutboxRecorder

from wmm_control.protocol import EndOfRun
from wmm_control.scenario import load_scenario
from wmm_control.wire import JointCommandEncoder
from wmm_sim.plants import make_plant
from wmm_sim.stepper import COMMAND_PARTNER_TIMEOUT_S, COMMAND_WINDOW, ERROR, OK, SimStepper
from wmm_sim.takeover import CONTEST_GAP, CONTEST_STEPS, FOREIGN_RATE_MIN, FOREIGN_REPORTS, TakeoverWatch

pytestmark = pytest.mark.timeout(120)


# -- the watch on its own ---------------------------------------------------------------------------------------

def test_a_writer_at_a_fixed_distance_for_contest_steps_steps_is_one_partner_change():
    w = TakeoverWatch("joint_commands", jumps=False)
    last = 1000
    for k in range(CONTEST_STEPS - 1):
        assert not w.foreign(last - 4 + (k % 3 == 0), last, step=k)  # distance 4 or 3: the jitter of ±1
        last += 1
    assert w.changes == 0 and w.line == ""
    assert w.foreign(last - 4, last, step=CONTEST_STEPS - 1)
    assert w.changes == 1 and "takeover" in w.line and "joint_commands" in w.line
    for k in range(CONTEST_STEPS, 5 * CONTEST_STEPS):  # the same episode goes on: counted once
        last += 1
        assert not w.foreign(last - 4, last, step=k)
    assert w.changes == 1


def test_a_contest_that_went_quiet_and_came_back_counts_again():
    w = TakeoverWatch("joint_commands", jumps=False)
    step = last = 0
    for episode in range(2):
        for _ in range(CONTEST_STEPS):
            step += 1
            last += 1
            w.foreign(last - 7, last, step)
        assert w.changes == episode + 1
        step += CONTEST_GAP + 1  # quiet
    assert w.changes == 2


def test_many_messages_in_one_step_are_one_sign_and_spread_out_signs_start_over():
    w = TakeoverWatch("joint_commands", jumps=False)
    for _ in range(10 * CONTEST_STEPS):  # a burst at one step (or a re-offer answered again and again)
        w.foreign(95, 100, step=7)
    assert w.changes == 0
    for k in range(CONTEST_STEPS):  # the same distance, but further apart than CONTEST_GAP steps
        w.foreign(95, 100, step=100 + k * (CONTEST_GAP + 1))
    assert w.changes == 0


def test_a_flood_sweeping_through_the_partners_numbers_is_no_contest_but_a_sustained_foreign_rate():
    """A rogue publishing twice as fast as the controller (10,000 commands over 5,000 steps): the distance to
    the partner changes with every message, whatever the speed."""
    w = TakeoverWatch("joint_commands", jumps=False)
    last, seq = 3000, 1
    for step in range(5000):
        last += 1
        for _ in range(2):
            w.foreign(seq, last, step)
            seq += 1
        if step % 1000 == 999:
            w.report()
    assert w.changes == 0 and w.foreign_total == 10_000
    assert "10000 commands refused as foreign_publisher" in w.sustained_foreign()


def test_the_foreign_rate_is_sustained_only_after_foreign_reports_reports():
    w = TakeoverWatch("commands", jumps=False)
    for i in range(FOREIGN_REPORTS):
        assert w.sustained_foreign() == ""
        for _ in range(FOREIGN_RATE_MIN):
            w.foreign(None, None, i)
        w.report()
    assert w.sustained_foreign()
    w.report()  # a report without any
    assert w.sustained_foreign() == ""


def test_a_lockstep_answer_numbered_past_every_number_seen_is_a_jump():
    w = TakeoverWatch("joint_commands", jumps=True)
    assert not w.accepted(1, None, 0, pairing=True)
    assert not w.accepted(2, 1, 1, pairing=False)
    w.seen()  # number 3: a late answer, seen and refused
    assert not w.accepted(4, 2, 2, pairing=False)  # 3 was seen: no number skipped
    assert not w.accepted(40, 4, 3, pairing=True)  # a new pairing (after a silence): not a jump
    assert w.accepted(45, 40, 4, pairing=False)  # 41..44 never came
    assert w.changes == 1 and "jumped from 40 to 45" in w.line
    realtime = TakeoverWatch("joint_commands", jumps=False)  # realtime readers may skip numbers
    assert not realtime.accepted(45, 40, 4, pairing=False) and realtime.changes == 0


def test_the_contest_after_a_jump_is_the_same_partner_change():
    w = TakeoverWatch("joint_commands", jumps=True)
    w.accepted(30, 29, 29, pairing=False)
    assert w.accepted(35, 30, 30, pairing=False)  # the rogue, numbered ahead
    last = 35
    for step in range(30, 30 + 3 * CONTEST_STEPS):  # the displaced controller, 4 behind
        w.foreign(last - 4, last, step)
        last += 1
    assert w.changes == 1


# -- the sim's loop core against an impersonator ---------------------------------------------------------------

@pytest.fixture(scope="module")
def plant():
    return make_plant(load_scenario("config/paper_fig5_9.yaml", ["sim.plant=ideal"]).sim)


class Rig:
    """A SimStepper with fakes; ``command(seq)`` the stamped answer to the waiting state (the echo copied), sent
    with publication sequence number ``seq``."""

    def __init__(self, plant, mode: str) -> None:
        plant.reset()
        desc = plant.robot.desc
        self.actuators = list(desc.actuators)
        self.clock, self.log, self.out = FakeClock(), FakeLog(), SimOutboxRecorder(desc)
        self.plant = RecordingPlant(plant)
        self.st = SimStepper(self.plant, mode=mode, steps=None, outbox=self.out, actuators=self.actuators,
                             order=np.arange(desc.p), command_timeout=3600.0, log=self.log, clock=self.clock)
        self.enc = JointCommandEncoder(np.arange(desc.p), self.actuators)
        self.st.start()

    def command(self, tau: float, seq: int) -> None:
        st = self.st
        t_ns = st.k * st.dt_ns if st.mode == "lockstep" else st.clock_ns
        st.on_joint_command(self.enc.encode(t_ns, st.js_seq, np.full(len(self.actuators), tau)), seq)

    def report(self):
        level, message, values = self.st.report(self.clock())
        return level, message, dict(values)


@pytest.mark.parametrize("ahead", [1, 5, COMMAND_WINDOW])
def test_lockstep_a_rogue_numbered_ahead_with_the_echo_copied_is_a_partner_change(plant, ahead):
    """The controller answers states 0..29; then a rogue that read its numbers answers each state first,
    numbered ``ahead`` beyond the controller's last, and the controller's answers come after it (refused as
    foreign): the sim follows the rogue (that is the residual risk) but says so."""
    r = Rig(plant, "lockstep")
    for c in range(1, 31):
        r.command(0.1, c)
    assert r.report()[:2] == (OK, "running")
    rogue, ctl = 30 + ahead, 31
    for _ in range(2 * CONTEST_STEPS):
        r.command(9.0, rogue)  # taken: it answers the waiting state, inside the window
        r.command(0.1, ctl)  # the controller's answer to the same state, now behind the partner's numbers
        rogue, ctl = rogue + 1, ctl + 1
    assert r.st.k == 30 + 2 * CONTEST_STEPS and r.plant.applied[-1][0] == 9.0
    level, message, values = r.report()
    assert level == ERROR and message.startswith("controller takeover suspected"), message
    assert values["partner_changes"] == "1" and values["controller_pairings"] == "2", values
    assert int(values["rejected/foreign_publisher"]) == 2 * CONTEST_STEPS
    assert r.log.messages("error", "controller takeover suspected")
    assert r.st.partner_changes == 1
    for _ in range(5):  # the controller gave up: still ERROR, for the rest of the run
        r.command(9.0, rogue)
        rogue += 1
    assert r.report()[0] == ERROR


def test_realtime_a_rogue_answering_beside_the_controller_is_a_contest(plant):
    r = Rig(plant, "realtime")
    r.command(0.0, 1)  # the answer to t = 0 starts the run
    assert r.st.started
    ctl = 2
    for _ in range(10):
        r.st.on_deadline()
        r.command(0.1, ctl)
        ctl += 1
    rogue = ctl + 3
    for _ in range(2 * CONTEST_STEPS):
        r.st.on_deadline()
        r.command(9.0, rogue)
        r.command(0.1, ctl)
        rogue, ctl = rogue + 1, ctl + 1
    level, message, values = r.report()
    assert level == ERROR and "takeover" in message and values["partner_changes"] == "1", (message, values)


def test_lockstep_a_flood_and_a_restarted_controller_are_no_partner_change(plant):
    r = Rig(plant, "lockstep")
    flood = 1
    for c in range(1, 200):
        r.command(0.1, c)
        for _ in range(3):  # a flood from a writer numbering from 1, three times the controller's rate
            r.command(5.0, flood)
            flood += 1
    assert r.st.partner_changes == 0 and int(dict(r.report()[2])["rejected/foreign_publisher"]) > 0
    r.clock.advance(COMMAND_PARTNER_TIMEOUT_S + 0.5)  # the controller died; its successor numbers from 1
    for c in range(1, 100):
        r.command(0.1, c)
    level, _, values = r.report()
    assert r.st.partner_changes == 0 and values["controller_pairings"] == "2" and values["partner_changes"] == "0"


def test_the_end_of_run_announcement_carries_the_partner_changes():
    end = EndOfRun("lockstep", "finished", 5, {"/clock": 6}, None, None, 3)
    back = EndOfRun.from_values(dict(end.values()))
    assert back == end and back.partner_changes == 3
    old = dict(end.values())
    del old["partner_changes"]  # an announcement from before: none
    assert EndOfRun.from_values(old).partner_changes == 0


def test_a_contest_whose_distance_drifts_is_one_partner_change():
    """The displaced controller reads states with depth 1 and skips those it read too late: its distance to the
    partner grows by one every few steps. Still one takeover (measured: 6 before the episode followed it)."""
    w = TakeoverWatch("joint_commands", jumps=False)
    last = seq = 100
    for step in range(20 * CONTEST_STEPS):
        last += 1
        if step % 20:
            seq += 1  # one state in twenty not answered
        w.foreign(seq - 5, last, step)
    assert w.changes == 1
