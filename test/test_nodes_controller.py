"""The controller node against a scripted sim: malformed and non-finite inputs give a safe output and are
counted, every lockstep state is answered once, a late reference is waited for, stale state is detected."""

import math

import numpy as np
import pytest
import rclpy
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from wmm_control.nodes import qos
from wmm_control.nodes.cdr import read_float64_array
from wmm_control.nodes.controller_node import ControllerNode
from wmm_control.nodes.messages import StateEncoder, reference_message
from wmm_control.nodes.reference_node import ReferenceNode
from wmm_control.nodes.ros_params import to_overrides
from wmm_control.nodes.spin import make_executor
from wmm_control.scenario import load_scenario

pytestmark = pytest.mark.timeout(60)

CONFIG = "config/paper_fig5_9.yaml"
MS = 1_000_000


class ScriptedSim:
    """A test node in place of the sim: publishes given states and clocks, records the commands."""

    def __init__(self, ctx, controller_overrides=()):
        scn = load_scenario(CONFIG, list(controller_overrides))
        self.context = ctx
        self.node = rclpy.create_node("scripted_sim", context=ctx)
        self.controller = ControllerNode(context=ctx, parameter_overrides=to_overrides(scn.controller))
        self.reference = ReferenceNode(context=ctx, parameter_overrides=to_overrides(scn.reference))
        self.desc = self.controller.nominal.desc
        self.encoder = StateEncoder(self.desc)
        self.q0, self.v0 = np.asarray(scn.sim["q0"]), np.zeros(self.desc.p)
        self.js = self.node.create_publisher(JointState, qos.JOINT_STATES, qos.STATE_QOS)
        self.odom = self.node.create_publisher(Odometry, qos.ODOM, qos.STATE_QOS)
        self.clock = self.node.create_publisher(Clock, qos.CLOCK, qos.CLOCK_QOS)
        self.ref = self.node.create_publisher(JointTrajectory, qos.REFERENCE, qos.REFERENCE_QOS)
        self.commands = []
        self.node.create_subscription(Float64MultiArray, qos.COMMANDS,
                                      lambda b: self.commands.append(read_float64_array(b).copy()),
                                      qos.COMMAND_QOS, raw=True)
        self.executor = make_executor(ctx)
        for n in (self.node, self.controller, self.reference):
            self.executor.add_node(n)
        assert self.spin_until(lambda: self.js.get_subscription_count() and self.odom.get_subscription_count()
                               and self.controller.window is not None)

    def spin_until(self, done, timeout=10.0):
        import time

        end = time.monotonic() + timeout
        while not done() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)
        return bool(done())

    def send(self, t_ns, q=None, v=None, js=None, odom=None):
        """Publish one state (serialized as the sim does), or the given messages in its place."""
        q = self.q0 if q is None else q
        v = self.v0 if v is None else v
        js_b, odom_b = self.encoder.encode(t_ns, q, v, [0.0, 0.0], [0.0, 0.0], None)
        self.js.publish(js if js is not None else js_b)
        self.odom.publish(odom if odom is not None else odom_b)

    def tick_clock(self, t_ns):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 10**9)
        self.clock.publish(msg)

    def close(self):
        self.executor.shutdown()
        for n in (self.node, self.controller, self.reference):
            n.destroy_node()


def bad_odom(t_ns, **fields):
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 10**9)
    msg.pose.pose.position.x, msg.pose.pose.orientation.w = 2.0, 1.0
    for k, v in fields.items():
        setattr(msg.twist.twist.linear if k == "vx" else msg.pose.pose.position, "x" if k == "vx" else k, v)
    return msg


def test_bad_states_get_zero_effort_and_every_state_one_command(context):
    """NaN pose, a missing joint, an infinite twist: zero effort for that state (never NaN), the reason
    counted, the law not advanced; the good states around them are controlled normally."""
    sim = ScriptedSim(context)
    try:
        js_missing = JointState(name=["wheel_left", "wheel_right", "arm_joint1"])
        js_missing.header.stamp.nanosec = 2 * MS
        js_missing.position = js_missing.velocity = [0.0, 0.0, 0.0]
        script = [
            dict(t_ns=0),
            dict(t_ns=1 * MS, odom=bad_odom(1 * MS, x=math.nan)),
            dict(t_ns=2 * MS, js=js_missing),
            dict(t_ns=3 * MS, odom=bad_odom(3 * MS, vx=math.inf)),
            dict(t_ns=4 * MS),
        ]
        for k, step in enumerate(script):
            sim.send(**step)
            assert sim.spin_until(lambda: len(sim.commands) == k + 1), f"state {k} not answered"
        sim.spin_until(lambda: False, 0.2)
        assert len(sim.commands) == len(script)  # exactly one command per state
        cmds = np.array(sim.commands)
        assert np.all(np.isfinite(cmds))
        assert np.all(cmds[1:4] == 0.0) and np.all(np.abs(cmds[[0, 4]]) > 0)
        assert sim.controller.rejected == {"odom_nonfinite": 2, "joint_states_missing_joint": 1}
        assert sim.controller.ticks == 2
    finally:
        sim.close()


def test_bad_reference_is_refused_and_a_late_one_is_waited_for(context):
    """A non-finite window is refused (the old one stays); a state beyond the window waits for the next
    window, then is answered; a newer state supersedes a waiting one with zero effort, in order."""
    sim = ScriptedSim(context)
    try:
        window = sim.controller.window
        names = sim.controller.outputs
        nan = np.full((3, 4), np.nan)
        sim.ref.publish(reference_message(names, 0, [0, MS, 2 * MS], nan, nan, nan))
        assert sim.spin_until(lambda: sim.controller.rejected.get("reference_nonfinite") == 1)
        assert sim.controller.window is window
        far = 20_000 * MS  # 20 s: beyond the reference's current window [0, 0.5 s]
        sim.send(far)
        sim.spin_until(lambda: False, 0.2)
        assert sim.commands == [] and sim.controller.events.get("reference_wait") == 1
        sim.tick_clock(far)  # the reference node's clock moves: it publishes a window from 20 s
        assert sim.spin_until(lambda: len(sim.commands) == 1)
        assert np.all(np.abs(sim.commands[0]) > 0)
        sim.send(40_000 * MS)  # waits again ...
        sim.spin_until(lambda: False, 0.2)
        sim.send(40_001 * MS)  # ... and is superseded: answered with zero, then this one waits
        assert sim.spin_until(lambda: len(sim.commands) == 2)
        assert np.all(sim.commands[1] == 0.0) and sim.controller.events.get("superseded_state") == 1
    finally:
        sim.close()


def test_realtime_controller_zeroes_effort_on_stale_state(context):
    """Realtime mode: the law runs on the sim-time timer with the latest state while it is fresh, and the
    output is zero (flagged stale) once that state is older than state_timeout."""
    sim = ScriptedSim(context, ["controller.mode=realtime", "controller.state_timeout=0.05"])
    try:
        sim.send(0)
        sim.tick_clock(0)
        sim.spin_until(lambda: sim.controller._state_ns is not None)
        for k in range(1, 30):  # 29 ms of sim time with the state of t = 0
            sim.tick_clock(k * MS)
            sim.spin_until(lambda: False, 0.005)
        assert sim.spin_until(lambda: sim.controller.ticks > 0)
        fresh = len(sim.commands)
        assert fresh > 0 and np.all(np.abs(np.array(sim.commands)) > 0) and not sim.controller.stale
        for k in range(30, 120):  # now the state is 30 … 120 ms old
            sim.tick_clock(k * MS)
            sim.spin_until(lambda: False, 0.005)
        assert sim.spin_until(lambda: sim.controller.stale)
        sim.spin_until(lambda: False, 0.1)
        assert np.all(np.array(sim.commands[-5:]) == 0.0)
        assert sim.controller.events.get("stale_state", 0) > 0
    finally:
        sim.close()
