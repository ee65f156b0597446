"""Realtime mode: the sim steps on the wall clock (once the state of t = 0 was answered), its watchdog zeroes
the effort when commands stop, and the whole stack runs with the controller on its sim-time timer."""

import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.clock import Clock as RclpyClock, ClockType
from rclpy.context import Context
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from wmm_control import topics
from wmm_control.nodes import qos
from wmm_control.nodes.inprocess import InProcessStack
from wmm_control.nodes.ros_params import to_overrides
from wmm_control.nodes.spin import make_executor
from wmm_control.protocol import ECHO_WIDTH
from wmm_control.scenario import load_scenario
from wmm_sim.nodes.sim_node import SimNode

pytestmark = pytest.mark.timeout(60)

CONFIG = "config/paper_fig5_9.yaml"
COMMAND = [5.0, -5.0, 1.0, -1.0]  # wheel_right, wheel_left, arm_joint1, arm_joint2 [N m]


def spin_for(executor, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)


def spin_until(executor, done, timeout_s):
    end = time.monotonic() + timeout_s
    while not done() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)
    return done()


def _joint_command(t_ns: int, echo: int, names, effort) -> JointState:
    """A protocol-v2 command: stamped with the state answered, its /joint_states sequence number echoed."""
    msg = JointState(name=list(names), effort=list(effort))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 10**9)
    msg.header.frame_id = f"{echo:0{ECHO_WIDTH}d}"
    return msg


@pytest.mark.parametrize("kind", ["joint_commands", "array"])
def test_watchdog_zeroes_effort_when_commands_stop(kind):
    """While commands arrive the sim applies them; once the newest is older than command_timeout it
    applies zero effort, says so in /diagnostics, and applies commands again when they come back.

    ``joint_commands``: the stamped commands of protocol v2; the sim (``wait_for_controller``, the default)
    publishes the state of t = 0 and steps only once a command answering it (its stamp, the echo of its
    sequence number) arrived; later commands are stamped with the newest state received. ``array``: the
    Float64MultiArray realtime input, with ``wait_for_controller: false`` (the sim starts at once)."""
    overrides = ["sim.mode=realtime", "sim.duration=0.0", "sim.command_timeout=0.05"]
    if kind == "array":
        overrides.append("sim.wait_for_controller=false")
    scn = load_scenario(CONFIG, overrides)
    ctx = Context()
    rclpy.init(context=ctx)
    nodes, executor = [], None
    try:
        sim = SimNode(context=ctx, parameter_overrides=to_overrides(scn.sim))
        test = rclpy.create_node("commander", context=ctx)
        nodes += [sim, test]
        desc = sim.plant.robot.desc
        joints = list(desc.actuator_joints)
        states = []  # (stamp [ns], /joint_states sequence number) of each state received
        if kind == "array":
            pub = test.create_publisher(Float64MultiArray, topics.COMMANDS, qos.COMMAND_QOS)
            msg = Float64MultiArray(data=COMMAND)
            msg.layout.dim = [MultiArrayDimension(label="actuators", size=4, stride=4)]
            send = lambda: pub.publish(msg)  # noqa: E731
        else:
            pub = test.create_publisher(JointState, topics.JOINT_COMMANDS, qos.COMMAND_QOS)

            def send():
                if states:  # answers the newest state (the first one: t = 0, which starts the run)
                    t_ns, seq = states[-1]
                    pub.publish(_joint_command(t_ns, seq, desc.actuators, COMMAND))
        sending = [True]
        test.create_timer(0.01, lambda: sending[0] and send(), clock=RclpyClock(clock_type=ClockType.STEADY_TIME))
        efforts, diags = [], []

        def on_js(m, info):
            index = [m.name.index(j) for j in joints]
            efforts.append([m.effort[i] for i in index])
            states.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, info["publication_sequence_number"]))

        test.create_subscription(JointState, topics.JOINT_STATES, on_js, 1000)
        test.create_subscription(Odometry, topics.ODOM, lambda m: None, 1000)  # a controller reads both halves
        test.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append, 100)
        executor = make_executor(ctx)
        for n in nodes:
            executor.add_node(n)
        if kind == "joint_commands":  # the state of t = 0, and no step before its answer
            sending[0] = False
            end = time.monotonic() + 10.0
            while not states and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.01)
            assert states and states[0][0] == 0
            spin_for(executor, 0.2)
            assert sim.k == 0 and not sim.started and all(t == 0 for t, _ in states)
            sending[0] = True
        else:  # starts once discovery has settled (its start condition held for a while)
            end = time.monotonic() + 10.0
            while not sim.started and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.01)
        # (the sender is a 10 ms timer on this executor: on a loaded machine a late one may trip the watchdog
        # for a moment, so "applied" is waited for, not sampled once)
        # what the sim applied last (the test's own /joint_states subscriber, spun once per message beside a 1 kHz
        # stepping thread, can lag the stream by many steps)
        applied = lambda: not sim.watchdog_active and list(sim.stepper.tau_applied) == COMMAND  # noqa: E731
        spin_for(executor, 0.5)
        assert spin_until(executor, applied, 5.0), (sim.k, sim.watchdog_active, sim.stepper.tau_applied)
        assert COMMAND in efforts  # and the state messages carry it
        assert sim.k > 0 and sim.started
        assert sim.rejected == {}
        sending[0] = False
        spin_for(executor, 0.4)
        assert sim.watchdog_active
        assert list(sim.stepper.tau_applied) == [0.0] * 4
        end = time.monotonic() + 3.0
        while time.monotonic() < end and not any(
                kv.key == "watchdog_active" and kv.value == "True" for d in diags for kv in d.status[0].values):
            executor.spin_once(timeout_sec=0.05)
        status = [d.status[0] for d in diags if any(kv.key == "watchdog_active" and kv.value == "True"
                                                    for kv in d.status[0].values)]
        assert status and "watchdog" in status[-1].message
        sending[0] = True
        spin_for(executor, 0.3)
        assert spin_until(executor, applied, 5.0), (sim.watchdog_active, sim.stepper.tau_applied)
        # the stop above tripped it (a trip at start, before the first command, depends on start-up order)
        assert sim.events["watchdog_trips"] >= 1
        assert sim.rejected == {}
    finally:
        if executor is not None:
            executor.shutdown()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_realtime_stack_runs_the_law_on_its_timer():
    """sim, reference and controller in realtime mode: the controller ticks on sim time with the latest
    state, its outputs are finite and saturated, and sim time advances with the wall clock."""
    scn = load_scenario(CONFIG, ["sim.mode=realtime", "controller.mode=realtime", "sim.duration=0.0"])
    with InProcessStack(scn) as stack:
        t0 = time.monotonic()
        assert stack.spin_until(lambda: stack.controller.ticks >= 100, 20.0)
        wall = time.monotonic() - t0
        t, values = stack.internals()
        tau = stack.signal("tau")
        assert np.all(np.isfinite(values)) and np.all(np.abs(tau) <= 20.0)
        assert np.all(stack.signal("ok") == 1.0)
        assert np.all(np.diff(t) >= 0)  # ticks use the latest state: sim time never goes back
        assert 0 < stack.sim.k * 0.001 <= wall + 0.1  # never ahead of the wall clock
