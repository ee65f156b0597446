"""A lockstep run of config/default.yaml survives a rogue publisher on its own domain (protocol v2).

The rogue lives in the test process and publishes, mid-run, everything issue "a stack that survives its own
network" lists: a wrong-length and a NaN command on both command topics, a valid-looking stamped command (it
copies the stamp of the newest state and the header.frame_id, i.e. the echo, of the controller's newest
command: a rogue that copies stamps), a 10,000-command burst of such commands, a NaN /odom and a JointState on /joint_states (both with the
newest state's stamp), a /clock with sec = -5 and one with a 6-byte payload. `wmm demo --check-headless`
runs the stack as separate processes, records it, analyses the bag and compares the metrics with the
headless `wmm run` of the same config to 1e-6: every step must have been driven by the command that
answers its own state. Each rogue message must appear, once, in the rejection counts of the node it
reached (/diagnostics; an exact copy of the controller's last answer counts as a late answer); the rogue's /clock publisher makes every node report a second /clock publisher (ERROR);
every node ends cleanly.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from stack_observer import Observer
from wmm_control import topics
from wmm_control.nodes import qos
from wmm_control.nodes.rclpy_compat import RCLError

pytestmark = pytest.mark.timeout(300)

WMM = str(Path(sys.executable).parent / "wmm")
ACTUATORS = ["wheel_right", "wheel_left", "arm_joint1", "arm_joint2"]
BURST = 10_000


class Rogue(Observer):
    """An observer that also publishes on the stack's topics, copying the newest state's stamp and echo."""

    def __init__(self) -> None:
        super().__init__("rogue")
        n = self.node
        self.state = None  # stamp of the newest /joint_states
        self.frame_id = "0" * 20  # header.frame_id of the controller's newest command
        n.create_subscription(JointState, topics.JOINT_STATES, self._on_state, qos.STATE_QOS)
        n.create_subscription(JointState, topics.JOINT_COMMANDS, self._on_command, qos.COMMAND_QOS)
        self.sent = {"sim": 0, "controller": 0, "reference": 0}

    def _on_state(self, msg: JointState) -> None:
        self.state = msg.header.stamp

    def _on_command(self, msg: JointState) -> None:
        self.frame_id = msg.header.frame_id

    def command(self, *, names=ACTUATORS, effort=(1.0, -1.0, 2.0, -2.0)) -> JointState:
        msg = JointState(name=list(names), effort=[float(x) for x in effort])
        msg.header.stamp, msg.header.frame_id = self.state, self.frame_id
        return msg

    def arm(self) -> None:
        """The rogue's publishers, created mid-run (a publisher of /clock before the start is a second sim: the sim
        would rightly refuse to start), and matched to their readers before anything is sent."""
        n = self.node
        # KEEP_ALL: a KEEP_LAST writer drops its own unacknowledged samples in a burst; these must all arrive
        self.jcmd = n.create_publisher(JointState, topics.JOINT_COMMANDS, qos.COMMAND_READER_QOS)
        self.array = n.create_publisher(Float64MultiArray, topics.COMMANDS, qos.COMMAND_QOS)
        self.js = n.create_publisher(JointState, topics.JOINT_STATES, qos.STATE_QOS)
        self.odom = n.create_publisher(Odometry, topics.ODOM, qos.STATE_QOS)
        self.clock = n.create_publisher(type_of_clock(), topics.CLOCK, qos.CLOCK_QOS)
        readers = {self.jcmd: 1, self.array: 1, self.js: 2, self.odom: 2, self.clock: 2}  # sim; controller, recorder;
        assert self.spin_until(lambda: all(p.get_subscription_count() >= k for p, k in readers.items()), 30.0)
        self.spin_for(0.3)  # (the reference node and the recorder read /clock)

    def attack(self) -> None:
        """Every kind of bad message once, then the burst."""
        self.jcmd.publish(self.command(names=ACTUATORS[:3], effort=(1.0, 2.0, 3.0)))  # wrong length
        self.jcmd.publish(self.command(effort=(math.nan, 0.0, 0.0, 0.0)))
        self.jcmd.publish(self.command())  # valid-looking: right stamp, names and echo
        self.array.publish(Float64MultiArray(data=[1.0, 2.0, 3.0]))
        self.array.publish(Float64MultiArray(data=[math.nan, 0.0, 0.0, 0.0]))
        self.sent["sim"] += 5
        odom = Odometry()
        odom.header.stamp = self.state
        odom.pose.pose.position.x = math.nan
        odom.pose.pose.orientation.w = 1.0
        self.odom.publish(odom)
        js = JointState(name=["wheel_right", "wheel_left", "arm_joint1", "arm_joint2"], position=[9.0] * 4,
                        velocity=[9.0] * 4, effort=[99.0] * 4)
        js.header.stamp = self.state
        self.js.publish(js)
        self.sent["controller"] += 2
        bad_clock = type_of_clock()()
        bad_clock.clock.sec = -5
        self.clock.publish(serialize_message(bad_clock))
        self.clock.publish(b"\x00\x01\x00\x00\x07\x00")  # 6 bytes
        self.sent["reference"] += 2
        for i in range(BURST):
            if i % 200 == 0:
                self.executor.spin_once(timeout_sec=0.0)  # keep copying the newest stamp and echo
            for _ in range(100):  # a full KEEP_ALL history makes publish fail after its blocking time: retry
                try:
                    self.jcmd.publish(self.command())
                    break
                except RCLError:
                    self.spin_for(0.01)
            else:
                raise AssertionError(f"the sim took none of the rogue's commands for 1 s (message {i})")
        self.sent["sim"] += BURST


def type_of_clock():
    from rosgraph_msgs.msg import Clock

    return Clock


def test_lockstep_run_survives_a_rogue_publisher(tmp_path, private_domain):
    out = tmp_path / "run"
    demo = subprocess.Popen([WMM, "demo", "--config", "config/default.yaml", "--duration", "6", "--check-headless",
                             "--no-figures", "--no-progress", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rogue = Rogue()
    try:
        assert rogue.spin_until(lambda: rogue.state is not None and rogue.sim_ns >= 500_000_000
                                or demo.poll() is not None, 120.0), "the run did not start"
        assert demo.poll() is None, demo.communicate()[0]
        rogue.arm()
        rogue.attack()
        t_attack_end = rogue.sim_ns
        rogue.spin_until(lambda: demo.poll() is not None, 200.0)
        rogue.spin_for(0.5)
        text = demo.communicate(timeout=60)[0]
    finally:
        rogue.close()
        if demo.poll() is None:  # Ctrl-C: the demo stops its nodes (a SIGKILL would orphan them)
            demo.send_signal(signal.SIGINT)
            try:
                demo.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                demo.kill()
    assert demo.returncode == 0, text
    assert t_attack_end < 5.5e9, "the attack must end before the run does"
    assert "headless check: max relative difference" in text and "differ:" not in text, text
    assert "one command per state" in text, text
    sim, ctl, ref = (rogue.rejected(n) for n in ("wmm_sim", "wmm_controller", "wmm_reference"))
    print(f"\nrejected: sim {sim}\ncontroller {ctl}\nreference {ref}")
    events = rogue.values["wmm_sim"]
    reoffers = int(events.get("events/reoffers", 0))  # each may bring one duplicate answer of the partner's
    late = int(events.get("events/late_answer", 0))  # an exact copy of the partner's last answer is one too
    assert rogue.sent["sim"] <= sum(sim.values()) + late <= rogue.sent["sim"] + reoffers, (sim, late, reoffers)
    assert sim.get("foreign_publisher", 0) >= 0.9 * (3 + BURST), sim  # the rest fell into the partner's window
    assert sum(ctl.values()) == rogue.sent["controller"] and ctl.get("foreign_publisher") == 2, ctl
    assert ref == {"clock_bad_stamp": 1, "clock_malformed": 1}, ref
    for node in ("wmm_sim", "wmm_controller", "wmm_reference"):  # the rogue is a second /clock publisher: ERROR
        assert any(level == 2 and "/rogue" in values.get("clock_error", "")
                   for level, _, values in rogue.history.get(node, [])), (node, rogue.messages)
    logs = out / "logs"
    for log in logs.glob("*.log"):
        assert "Traceback" not in log.read_text(errors="replace"), log
