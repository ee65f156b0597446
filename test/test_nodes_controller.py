"""The controller node against a scripted sim: malformed and non-finite inputs give a safe output and are
counted, every complete lockstep state is answered once with a command stamped with that state and echoing
its /joint_states sequence number (protocol v2), a late reference is waited for, stale state is detected."""

import math

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from wmm_control import topics
from wmm_control.nodes import qos
from wmm_control.wire.cdr import JointStateReader, read_joint_command
from wmm_control.nodes.controller_node import ControllerNode
from wmm_control.nodes.reference_msgs import reference_message
from wmm_control.wire import StateEncoder
from wmm_control.nodes.reference_node import ReferenceNode
from wmm_control.nodes.ros_params import to_overrides
from wmm_control.nodes.spin import make_executor
from wmm_control.protocol import ECHO_WIDTH
from wmm_control.scenario import load_scenario

pytestmark = pytest.mark.timeout(60)

CONFIG = "config/paper_fig5_9.yaml"
MS = 1_000_000


class ScriptedSim:
    """A test node in place of the sim: publishes given states and clocks, records the commands
    (/wmm_controller/joint_commands): ``commands`` the efforts, ``stamps`` their header stamps [ns],
    ``echoes`` their header.frame_id; ``seqs[t_ns]`` the sequence numbers of the /joint_states messages of t
    (the publisher numbers its samples 1, 2, 3, …)."""

    def __init__(self, ctx, controller_overrides=()):
        scn = load_scenario(CONFIG, list(controller_overrides))
        self.context = ctx
        self.node = rclpy.create_node("scripted_sim", context=ctx)
        self.controller = ControllerNode(context=ctx, parameter_overrides=to_overrides(scn.controller))
        self.reference = ReferenceNode(context=ctx, parameter_overrides=to_overrides(scn.reference))
        self.desc = self.controller.nominal.desc
        self.encoder = StateEncoder(self.desc)
        self.q0, self.v0 = np.asarray(scn.sim["q0"]), np.zeros(self.desc.p)
        self.js = self.node.create_publisher(JointState, topics.JOINT_STATES, qos.STATE_QOS)
        self.odom = self.node.create_publisher(Odometry, topics.ODOM, qos.STATE_QOS)
        self.clock = self.node.create_publisher(Clock, topics.CLOCK, qos.CLOCK_QOS)
        self.ref = self.node.create_publisher(JointTrajectory, topics.REFERENCE, qos.REFERENCE_QOS)
        self.commands, self.stamps, self.echoes, self.names = [], [], [], []
        self.seqs: dict[int, list[int]] = {}
        self._js_count = 0
        self.node.create_subscription(JointState, topics.JOINT_COMMANDS, self._on_command, qos.COMMAND_QOS, raw=True)
        self.executor = make_executor(ctx)
        for n in (self.node, self.controller, self.reference):
            self.executor.add_node(n)
        assert self.spin_until(lambda: self.js.get_subscription_count() and self.odom.get_subscription_count()
                               and self.controller.window is not None)

    def _on_command(self, buf):
        t_ns, frame_id, names, effort = read_joint_command(buf)
        self.stamps.append(t_ns)
        self.echoes.append(frame_id)
        self.names.append(names)
        self.commands.append(effort.copy())

    def echo(self, t_ns, i=-1):
        """The header.frame_id answering the ``i``-th /joint_states message of t (20 digits)."""
        return f"{self.seqs[t_ns][i]:0{ECHO_WIDTH}d}"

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
        self._js_count += 1
        self.seqs.setdefault(t_ns, []).append(self._js_count)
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
    counted, the law not advanced; the good states around them are controlled normally. Every state gets
    exactly one command, stamped with that state, echoing the sequence number of its /joint_states message
    and naming the controller's actuators."""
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
        assert sim.stamps == [step["t_ns"] for step in script]
        assert sim.echoes == [sim.echo(step["t_ns"]) for step in script] == [f"{k:020d}" for k in range(1, 6)]
        assert all(names == sim.controller.actuators for names in sim.names)
        cmds = np.array(sim.commands)
        assert np.all(np.isfinite(cmds))
        assert np.all(cmds[1:4] == 0.0) and np.all(np.abs(cmds[[0, 4]]) > 0)
        assert sim.controller.rejected == {"odom_nonfinite": 2, "joint_states_missing_joint": 1}
        assert sim.controller.ticks == 2
    finally:
        sim.close()


def test_bad_reference_is_refused_and_a_late_one_is_waited_for(context):
    """A non-finite window from the reference node is refused (the old one stays), and so is a valid window
    from another publisher (foreign_publisher: the controller pairs with one); a state beyond the window waits
    for the next window, then is answered (stamped with it); a newer state supersedes a waiting one, which is
    never answered (the sim has moved on); the newer one waits in turn and is answered once a window covers it."""
    sim = ScriptedSim(context)
    try:
        window = sim.controller.window
        names = sim.controller.outputs
        nan = np.full((3, 4), np.nan)
        sim.reference._pub.publish(reference_message(names, 0, [0, MS, 2 * MS], nan, nan, nan))
        assert sim.spin_until(lambda: sim.controller.rejected.get("reference_nonfinite") == 1)
        assert sim.controller.window is window
        ok = sim.reference.trajectory.sample_many(np.array([0.0, 1e-3, 2e-3]))
        sim.ref.publish(reference_message(names, 0, [0, MS, 2 * MS], *ok))  # a valid window, another writer
        assert sim.spin_until(lambda: sim.controller.rejected.get("foreign_publisher") == 1)
        assert sim.controller.window is window
        far = 20_000 * MS  # 20 s: beyond the reference's current window [0, 0.5 s]
        sim.send(far)
        sim.spin_until(lambda: False, 0.2)
        assert sim.commands == [] and sim.controller.events.get("reference_wait") == 1
        sim.tick_clock(far)  # the reference node's clock moves: it publishes a window from 20 s
        assert sim.spin_until(lambda: len(sim.commands) == 1)
        assert np.all(np.abs(sim.commands[0]) > 0)
        assert sim.stamps == [far] and sim.echoes == [sim.echo(far)]
        sim.send(40_000 * MS)  # waits again ...
        sim.spin_until(lambda: False, 0.2)
        assert sim.controller.loop.pending_ns == 40_000 * MS and sim.controller.events.get("reference_wait") == 2
        sim.send(40_001 * MS)  # ... and is superseded (never answered): this one waits
        assert sim.spin_until(lambda: sim.controller.events.get("superseded_state") == 1)
        sim.spin_until(lambda: False, 0.2)
        assert len(sim.commands) == 1 and sim.controller.loop.pending_ns == 40_001 * MS
        sim.tick_clock(40_001 * MS)  # a window from 40.001 s covers it
        assert sim.spin_until(lambda: len(sim.commands) == 2)
        assert sim.stamps == [far, 40_001 * MS] and sim.echoes[1] == sim.echo(40_001 * MS)
        assert np.all(np.abs(sim.commands[1]) > 0) and sim.controller.loop.pending_ns is None
        sim.spin_until(lambda: False, 0.2)
        assert len(sim.commands) == 2  # the superseded state of 40 s: no answer, ever
    finally:
        sim.close()


def test_realtime_controller_zeroes_effort_on_stale_state(context):
    """Realtime mode: nothing is published before the first law tick; the law runs on the sim-time timer
    with the latest state while it is fresh, and the output is zero (flagged stale, still stamped with
    that state) once that state is older than state_timeout."""
    sim = ScriptedSim(context, ["controller.mode=realtime", "controller.state_timeout=0.05"])
    try:
        sim.spin_until(lambda: False, 0.2)
        assert sim.commands == []  # nothing before the first law tick (there is no state yet)
        sim.send(0)
        sim.tick_clock(0)
        sim.spin_until(lambda: sim.controller.loop.state_ns is not None)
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
        assert set(sim.stamps) == {0} and set(sim.echoes) == {sim.echo(0)}  # all answer the state of t = 0
    finally:
        sim.close()


def test_realtime_internals_every_nth_tick(context):
    """Realtime with ``internals_every: 3``: every tick answers its state with a command, and only ticks 0, 3,
    6, … publish their internals (each stamped with the state that tick used)."""
    sim = ScriptedSim(context, ["controller.mode=realtime", "controller.internals_every=3"])
    reader, internals = JointStateReader(), []
    sim.node.create_subscription(JointState, topics.INTERNALS, lambda buf: internals.append(reader.read(buf)[0]),
                                 qos.INTERNALS_QOS, raw=True)
    try:
        for k in range(10):  # one state per millisecond of sim time, as the sim publishes them
            sim.tick_clock(k * MS)
            sim.send(k * MS)
            assert sim.spin_until(lambda: len(sim.stamps) > k)
        assert sim.spin_until(lambda: len(internals) >= 4)
        sim.spin_until(lambda: False, 0.1)
        assert sim.stamps == [k * MS for k in range(10)] and sim.controller.ticks == 10
        assert internals == [0, 3 * MS, 6 * MS, 9 * MS]
    finally:
        sim.close()


def test_diagnostics_carry_the_loops_report_and_refusals(context):
    """Over DDS: three states with arm joint 1 at 1e200 rad (law failures, naming h) and one with a NaN twist
    (refused): the controller's /diagnostics status is the loop's report — ERROR, law_failures 3, the signal, and
    rejected/odom_nonfinite 1."""
    sim = ScriptedSim(context)
    reports = []
    sim.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, lambda m: reports.extend(
        s for s in m.status if s.hardware_id == "wmm_controller"), qos.DIAGNOSTICS_QOS)
    try:
        bad = sim.q0.copy()
        bad[3] = 1e200
        for k in range(3):
            sim.send(k * MS, q=bad)
        sim.send(3 * MS, odom=bad_odom(3 * MS, vx=math.nan))
        assert sim.spin_until(lambda: len(sim.commands) == 4)
        sim.controller.publish_diagnostics()
        assert sim.spin_until(lambda: reports)
        status = reports[-1]
        values = {kv.key: kv.value for kv in status.values}
        assert status.level == DiagnosticStatus.ERROR and status.message.startswith("law failures: 3 ticks")
        assert values["law_failures"] == "3" and values["law_failure_signal"] == "h"
        assert values["rejected/odom_nonfinite"] == "1" and values["ticks"] == "3" and values["mode"] == "lockstep"
    finally:
        sim.close()
