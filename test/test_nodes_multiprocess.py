"""The nodes as separate processes, started the way `ros2 run` starts them (the console scripts with
`--ros-args --params-file …`): a lockstep run over DDS completes and equals the headless run."""

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from helpers import stop
import rclpy
from rclpy.context import Context
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from wmm_control import topics
from wmm_control.nodes import qos
from wmm_control.wire.cdr import JointStateReader, read_joint_command
from wmm_control.nodes.spin import make_executor
from wmm_control.runner import build_experiment, run
from wmm_control.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
CONFIG = REPO / "config" / "paper_fig5_9.yaml"
STEPS = 500


def start(exe, *ros_args, env=None):
    """One node process, in its own session (so that it can be signalled as a group)."""
    return subprocess.Popen([str(BIN / exe), "--ros-args", "--params-file", str(CONFIG), *ros_args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
                            env={**os.environ, "RCUTILS_COLORIZED_OUTPUT": "0", **(env or {})})


class Probe:
    """A recorder-like node in the test process: subscribes to every stream, keeps the internals and the
    stamped commands (``commands``: (stamp [ns], echo, names, effort)).

    Like the recorder it subscribes to /clock last, once DDS has matched it to a publisher on every other
    stream: the sim (``wait_for_subscribers``) then starts only when nothing can be missed.
    """

    def __init__(self):
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("wmm_probe", context=self.context)
        self.rows = []
        reader = JointStateReader()

        def on_internals(buf):
            t_ns, pos, _, _ = reader.read(buf)
            self.rows.append((t_ns, pos))

        self.reader = reader
        self.commands = []

        def on_command(buf):
            t_ns, frame_id, names, effort = read_joint_command(buf)
            self.commands.append((t_ns, frame_id, names, effort.copy()))

        self.subs = [self.node.create_subscription(JointState, topics.INTERNALS, on_internals, 100000, raw=True),
                     self.node.create_subscription(JointState, topics.JOINT_COMMANDS, on_command, 100000, raw=True)]
        for topic, typ, q in ((topics.JOINT_STATES, JointState, 100000), (topics.ODOM, Odometry, 100000),
                              (topics.REFERENCE, JointTrajectory, qos.REFERENCE_QOS)):
            self.subs.append(self.node.create_subscription(typ, topic, lambda b: None, q, raw=True))
        self.clock_sub = None
        self.executor = make_executor(self.context)
        self.executor.add_node(self.node)

    def spin_until(self, done, timeout):
        end = time.monotonic() + timeout
        while not done() and time.monotonic() < end:
            if self.clock_sub is None and all(s.get_publisher_count() for s in self.subs):
                self.clock_sub = self.node.create_subscription(Clock, topics.CLOCK, lambda b: None, qos.CLOCK_QOS,
                                                               raw=True)
            self.executor.spin_once(timeout_sec=0.05)
        return done()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.mark.timeout(120)
def test_separate_processes_complete_a_lockstep_run():
    """sim_node, controller_node and reference_node as processes: the sim waits for them (and for the
    probe, via wait_for_subscribers), runs `duration`, exits 0; the others exit 0 on Ctrl-C; the
    internals seen by the probe are the headless run's to 1e-9, and so are the stamped commands
    (/wmm_controller/joint_commands): every state answered, stamped with it, by the actuators, with a
    20-digit echo (a re-offered state's answer repeated identically)."""
    scn = load_scenario(CONFIG, [f"sim.duration={STEPS * 0.001}"])
    ts = run(build_experiment(scn), progress=False)[0]
    probe = Probe()
    procs = {}
    try:
        procs["controller"] = start("controller_node")
        procs["reference"] = start("reference_node")
        procs["sim"] = start("sim_node", "-p", f"duration:={STEPS * 0.001}", "-p", "wait_for_subscribers:=[wmm_probe]")
        assert probe.spin_until(lambda: procs["sim"].poll() is not None, 90.0), "the sim did not finish"
        probe.spin_until(lambda: len(probe.rows) >= STEPS and len({c[0] for c in probe.commands}) >= STEPS, 5.0)
        code, out = stop(procs.pop("sim"))
        assert code == 0, out
        match = re.search(r"finished: (\d+) steps .* in ([\d.]+) s wall, (\d+) steps/s", out)
        assert match and int(match.group(1)) == STEPS, out
        print(f"multi-process lockstep: {match.group(3)} steps/s")
        for name in ("controller", "reference"):
            code, out = stop(procs.pop(name))
            assert code == 0, f"{name} did not exit cleanly on Ctrl-C:\n{out}"
        t_ns = np.array([r[0] for r in probe.rows])
        missing = sorted(set(range(STEPS)) - set((t_ns // 1_000_000).tolist()))
        assert np.array_equal(t_ns, np.arange(STEPS) * 1_000_000), f"{len(t_ns)} rows, missing {missing[:10]}"
        values = np.array([r[1] for r in probe.rows])
        names = probe.reader.names
        for sig in ("y", "e", "tau"):
            cols = [i for i, n in enumerate(names) if n.startswith(sig + "/")]
            assert np.max(np.abs(values[:, cols] - ts[sig])) < 1e-9 * max(1.0, np.max(np.abs(ts[sig]))), sig
        answers = {}
        for t, echo, cmd_names, effort in probe.commands:
            assert cmd_names == ["wheel_right", "wheel_left", "arm_joint1", "arm_joint2"]
            assert len(echo) == 20 and echo.isdigit()
            answers.setdefault(t, []).append(effort)
        assert sorted(answers) == [k * 1_000_000 for k in range(STEPS)]
        tau = np.array([answers[k * 1_000_000][0] for k in range(STEPS)])
        assert np.max(np.abs(tau - ts["tau"])) < 1e-9 * max(1.0, np.max(np.abs(ts["tau"])))
        assert all(np.array_equal(a, efforts[0]) for efforts in answers.values() for a in efforts)
    finally:
        for proc in procs.values():
            stop(proc, timeout=5.0)
        probe.close()
