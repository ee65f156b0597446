"""The realtime sim's step ahead, called directly (no DDS traffic, no stepping thread): the plant steps as soon
as the stamped command answering the state just published arrives, the next state waits for its deadline, and a
period without that answer steps at the deadline with the newest command (counted as missed). Sim time in force
(/clock) never runs ahead of what has been published, so a command stamped with the state held back is refused."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from wmm_control.wire import JointCommandEncoder, StateDecoder
from wmm_control.nodes.ros_params import to_overrides
from wmm_control.wire.clock import read_clock_ns
from wmm_control.scenario import load_scenario

pytestmark = pytest.mark.timeout(120)

CONFIG = "config/paper_fig5_9.yaml"


class Capture:
    """Stands in for a publisher: keeps what it is given."""

    def __init__(self):
        self.items = []

    def publish(self, msg):
        self.items.append(msg)


def _started_sim(context, mode: str):
    """A sim (ideal plant) as right after its start, its state of t = 0 published (lockstep: pending), without
    the realtime stepping thread; its publishers captured and plant.step recording the efforts it is given."""
    from wmm_sim.nodes.sim_node import SimNode

    scn = load_scenario(CONFIG, ["sim.plant=ideal"])
    node = SimNode(context=context, parameter_overrides=to_overrides(
        {**scn.sim, "mode": mode, "duration": 0.0, "command_timeout": 3600.0}))
    node._handshake_timer.cancel()
    node._clock_pub, node._js_pub, node._odom_pub = Capture(), Capture(), Capture()
    applied, step = [], node.plant.step
    node.plant.step = lambda tau: (applied.append(np.array(tau, dtype=float)), step(tau))[1]
    node.applied = applied
    node._waiting_for = ""
    node.started = True
    node._publish_state()  # the state of t = 0
    return node


@pytest.fixture
def sim(context):
    node = _started_sim(context, "realtime")
    try:
        yield node
    finally:
        node.destroy_node()


def _answer(node, t_ns: int, tau) -> bytes:
    """The controller's command answering the state of t_ns (the echo of the last /joint_states number)."""
    desc = node.plant.robot.desc
    enc = JointCommandEncoder(np.arange(desc.p), list(desc.actuators))
    return enc.encode(t_ns, node._js_seq, np.asarray(tau, dtype=float))


def _published(node) -> list[int]:
    """The /clock stamps published so far [ns]."""
    return [read_clock_ns(b) for b in node._clock_pub.items]


def test_the_answer_steps_the_plant_at_once_and_its_state_waits_for_the_deadline(sim):
    dt = sim.dt_ns
    tau = np.array([1.0, -1.0, 0.5, -0.5])
    sim._on_joint_command(_answer(sim, 0, tau), None)
    assert sim._try_step_ahead()
    assert sim.k == 1 and np.array_equal(sim.applied[-1], tau)  # stepped with the answer to t = 0 ...
    assert _published(sim) == [0] and len(sim._js_pub.items) == 1  # ... its state of t = dt not yet out
    assert sim._try_step_ahead() and sim.k == 1  # one step per period
    sim._on_joint_command(_answer(sim, dt, tau), None)  # stamped with the state held back: not in force yet
    assert sim.rejected.get("command_future") == 1
    sim._on_step_timer()  # the deadline of t = dt: the state goes out, nothing is stepped again
    assert sim.k == 1 and len(sim.applied) == 1 and sim.step_fresh
    assert _published(sim) == [0, dt] and len(sim._js_pub.items) == 2 and len(sim._odom_pub.items) == 2
    dec = StateDecoder(sim.plant.robot.desc)
    assert dec.read_joint_states(sim._js_pub.items[-1]) is None and dec.js_ns == dt
    assert "missed_periods" not in sim.events


def test_a_period_without_its_answer_steps_at_the_deadline_with_the_newest_command(sim):
    dt = sim.dt_ns
    first, late = np.array([1.0, 1.0, 1.0, 1.0]), np.array([2.0, 2.0, 2.0, 2.0])
    sim._on_joint_command(_answer(sim, 0, first), None)
    assert sim._try_step_ahead()
    sim._on_step_timer()  # t = dt published; its answer does not come in time
    assert not sim._try_step_ahead() and sim.k == 1
    sim._on_step_timer()  # deadline of 2 dt: stepped now, with the command in force (missed)
    assert sim.k == 2 and np.array_equal(sim.applied[-1], first) and not sim.step_fresh
    assert sim.events.get("missed_periods") == 1 and _published(sim) == [0, dt, 2 * dt]
    sim._on_joint_command(_answer(sim, dt, late), None)  # the late answer (to t = dt) does not step ahead ...
    assert not sim._try_step_ahead() and sim.k == 2
    sim._on_step_timer()  # ... it is applied at the next deadline, one period late: not a second miss
    assert sim.k == 3 and np.array_equal(sim.applied[-1], late) and sim.step_fresh
    assert sim.events.get("missed_periods") == 1


def test_an_unstamped_command_never_steps_ahead(sim):
    tau = [0.5, 0.5, -0.5, -0.5]
    sim._on_command(serialize_message(Float64MultiArray(data=tau)), None)
    assert not sim._try_step_ahead() and sim.k == 0  # it answers no state: the step waits for the deadline
    sim._on_step_timer()
    assert sim.k == 1 and np.array_equal(sim.applied[-1], tau) and sim.step_fresh


def test_pause_holds_the_step_taken_ahead_step_publishes_it_reset_drops_it(sim):
    dt = sim.dt_ns
    sim._on_joint_command(_answer(sim, 0, [1.0, 1.0, 1.0, 1.0]), None)
    assert sim._try_step_ahead() and sim.k == 1
    sim._on_pause(SetBool.Request(data=True), SetBool.Response())
    sim._on_step_timer()  # paused: sim time stands still at 0
    assert _published(sim) == [0] and sim.k == 1
    resp = sim._on_step(Trigger.Request(), Trigger.Response())  # one period: the state held back, no new step
    assert resp.success and sim.k == 1 and len(sim.applied) == 1 and _published(sim) == [0, dt]
    resp = sim._on_step(Trigger.Request(), Trigger.Response())  # the next one steps (paused: not a miss)
    assert resp.success and sim.k == 2 and _published(sim) == [0, dt, 2 * dt]
    assert "missed_periods" not in sim.events
    sim._on_joint_command(_answer(sim, 2 * dt, [0.0, 0.0, 0.0, 0.0]), None)
    sim._on_pause(SetBool.Request(data=False), SetBool.Response())
    assert sim._try_step_ahead() and sim.k == 3
    sim._on_reset(Trigger.Request(), Trigger.Response())  # the step ahead goes with the reset
    assert sim.k == 0 and sim._ahead is None and _published(sim)[-1] == 0
    sim._on_step_timer()
    assert sim.k == 1 and _published(sim)[-1] == dt


def test_a_realtime_run_answered_in_time_publishes_the_lockstep_run(context):
    """The step ahead keeps the discrete semantics: every period answered in time, a realtime sim publishes
    byte for byte the states, in the same order with the same stamps, that a lockstep sim publishes when given
    the same answers (the step from t_k applies the answer to the state of t_k in both)."""
    rt, ls = _started_sim(context, "realtime"), _started_sim(context, "lockstep")
    try:
        rng = np.random.default_rng(7)
        for k in range(200):
            tau = rng.uniform(-5.0, 5.0, size=4)
            t_ns = k * rt.dt_ns
            ls._on_joint_command(_answer(ls, t_ns, tau), None)  # lockstep steps on its answer and publishes
            rt._on_joint_command(_answer(rt, t_ns, tau), None)
            assert rt._try_step_ahead()
            rt._on_step_timer()
        assert rt.k == ls.k == 200 and "missed_periods" not in rt.events
        assert rt._js_pub.items == ls._js_pub.items and rt._odom_pub.items == ls._odom_pub.items
        assert rt._clock_pub.items == ls._clock_pub.items
        assert all(np.array_equal(a, b) for a, b in zip(rt.applied, ls.applied))
    finally:
        rt.destroy_node()
        ls.destroy_node()
