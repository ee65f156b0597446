"""Realtime mode: the sim steps on the wall clock, its watchdog zeroes the effort when commands stop, and
the whole stack runs with the controller on its sim-time timer."""

import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock as RclpyClock, ClockType
from rclpy.context import Context
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from wmm_control.nodes import qos
from wmm_control.nodes.inprocess import InProcessStack
from wmm_control.nodes.ros_params import to_overrides
from wmm_control.nodes.spin import make_executor
from wmm_control.scenario import load_scenario
from wmm_sim.nodes.sim_node import SimNode

pytestmark = pytest.mark.timeout(60)

CONFIG = "config/paper_fig5_9.yaml"
COMMAND = [5.0, -5.0, 1.0, -1.0]  # wheel_right, wheel_left, arm_joint1, arm_joint2 [N m]


def spin_for(executor, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)


def test_watchdog_zeroes_effort_when_commands_stop():
    """While commands arrive the sim applies them; once the newest is older than command_timeout it
    applies zero effort, says so in /diagnostics, and applies commands again when they come back."""
    scn = load_scenario(CONFIG, ["sim.mode=realtime", "sim.duration=0.0", "sim.command_timeout=0.05"])
    ctx = Context()
    rclpy.init(context=ctx)
    nodes, executor = [], None
    try:
        sim = SimNode(context=ctx, parameter_overrides=to_overrides(scn.sim))
        test = rclpy.create_node("commander", context=ctx)
        nodes += [sim, test]
        pub = test.create_publisher(Float64MultiArray, qos.COMMANDS, qos.COMMAND_QOS)
        msg = Float64MultiArray(data=COMMAND)
        msg.layout.dim = [MultiArrayDimension(label="actuators", size=4, stride=4)]
        sending = [True]
        test.create_timer(0.01, lambda: sending[0] and pub.publish(msg),
                          clock=RclpyClock(clock_type=ClockType.STEADY_TIME))
        efforts, diags = [], []
        joints = list(sim.plant.robot.desc.actuator_joints)

        def on_js(m):
            index = [m.name.index(j) for j in joints]
            efforts.append([m.effort[i] for i in index])

        test.create_subscription(JointState, qos.JOINT_STATES, on_js, 1000)
        test.create_subscription(DiagnosticArray, qos.DIAGNOSTICS, diags.append, 100)
        executor = make_executor(ctx)
        for n in nodes:
            executor.add_node(n)
        spin_for(executor, 0.5)
        assert sim.k > 0 and not sim.watchdog_active
        assert efforts[-1] == COMMAND
        sending[0] = False
        spin_for(executor, 0.4)
        assert sim.watchdog_active
        assert efforts[-1] == [0.0] * 4
        end = time.monotonic() + 3.0
        while time.monotonic() < end and not any(
                kv.key == "watchdog_active" and kv.value == "True" for d in diags for kv in d.status[0].values):
            executor.spin_once(timeout_sec=0.05)
        status = [d.status[0] for d in diags if any(kv.key == "watchdog_active" and kv.value == "True"
                                                    for kv in d.status[0].values)]
        assert status and "watchdog" in status[-1].message
        sending[0] = True
        spin_for(executor, 0.3)
        assert not sim.watchdog_active and efforts[-1] == COMMAND
        # the stop above tripped it (a trip at start, before the first command, depends on start-up order)
        assert sim.events["watchdog_trips"] >= 1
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
