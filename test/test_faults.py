"""Fault injection on the node processes (the console scripts in .venv/bin, `--ros-args --params-file
config/paper_fig5_9.yaml`), killed or frozen by the test:

- realtime: the controller frozen (SIGSTOP) → the sim's watchdog applies zero effort after command_timeout and
  says so; commands back (SIGCONT) → applied again; the sim killed → the controller reports stale state and
  outputs zero effort;
- a plant that goes unstable → the run stops with a clear error, recorded in a valid bag;
- the controller killed (SIGKILL) mid-run → the lockstep sim steps no more (it only re-offers the pending
  state), and the recorder, stopped afterwards, still closes a valid bag;
- two lockstep runs of one config → identical message payloads on /joint_states and the stamped commands
  (/wmm_controller/joint_commands, protocol v2).

(Bags after a normal end, SIGINT, SIGTERM, and an unwritable / existing output are in test_bag_recorder.py
and test_demo.py.)
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader
from sensor_msgs.msg import JointState

from wmm_control.bag.reader import read_metadata
from wmm_control import topics
from wmm_control.nodes import qos
from wmm_control.wire.cdr import read_joint_command
from wmm_control.tools.stack import NodeProcess, child_environment, executable

pytestmark = pytest.mark.timeout(120)

CONFIG = Path("config/paper_fig5_9.yaml").resolve()
WMM = str(Path(sys.executable).parent / "wmm")


@pytest.fixture
def procs(tmp_path):
    """Start node processes (their own sessions, logs under tmp_path); all of them are stopped at the end."""
    started: list[NodeProcess] = []
    env = child_environment(dict(os.environ))

    def start(name: str, *params: str, params_file: Path = CONFIG) -> NodeProcess:
        argv = [executable(name), "--ros-args", "--params-file", str(params_file)]
        for p in params:
            argv += ["-p", p]
        node = NodeProcess(name, argv, tmp_path / "logs" / f"{name}.log", env)
        node.start()
        started.append(node)
        return node

    yield start
    for node in started:
        if node.alive():
            os.kill(node.proc.pid, signal.SIGCONT)  # a frozen process cannot handle SIGINT
        node.stop(grace_s=3.0)


class Observer:
    """A node in the test process: the latest /diagnostics status per node, /joint_states efforts and stamps
    (``efforts``, ``stamps``), the stamped commands (``commands``: efforts, ``command_stamps``)."""

    def __init__(self):
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("fault_observer", context=self.context)
        self.diag: dict[str, dict] = {}  # node name → {'level', 'message', values...}
        self.efforts: list[np.ndarray] = []
        self.stamps: list[int] = []
        self.commands: list[np.ndarray] = []
        self.command_stamps: list[int] = []
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, qos.DIAGNOSTICS_QOS)
        self.node.create_subscription(JointState, topics.JOINT_STATES, self._on_js, qos.STATE_QOS)
        self.node.create_subscription(JointState, topics.JOINT_COMMANDS, self._on_command, qos.COMMAND_QOS, raw=True)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _on_js(self, msg: JointState) -> None:
        self.efforts.append(np.array(msg.effort))
        self.stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    def _on_command(self, buf: bytes) -> None:
        t_ns, _, _, effort = read_joint_command(buf)
        self.command_stamps.append(t_ns)
        self.commands.append(effort.copy())

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.endswith(": loop"):
                self.diag[st.hardware_id] = {"level": st.level, "message": st.message,
                                             **{kv.key: kv.value for kv in st.values}}

    def spin_until(self, done, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while not done() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)
        return bool(done())

    def value(self, node: str, key: str, default: str = "") -> str:
        return self.diag.get(node, {}).get(key, default)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def observer():
    obs = Observer()
    yield obs
    obs.close()


def _logs(*nodes: NodeProcess) -> str:
    return "\n".join(f"--- {n.name} (rc {n.returncode})\n{n.tail(20)}" for n in nodes)


def test_realtime_stalled_controller_and_dead_sim_fail_safe(procs, observer):
    """Realtime stack (the sim starts stepping once the controller answered the state of t = 0). Controller
    frozen (SIGSTOP): the sim's watchdog trips (/diagnostics: watchdog_active, WARN, events/watchdog_trips) and
    the effort it applies (/joint_states effort) is zero; thawed (SIGCONT): commands are applied again. Then
    the sim is killed (SIGKILL): with it sim time stops, yet the controller reports stale state (WARN) within
    a few seconds and its output is zero effort, stamped with the last state it has (no later time)."""
    rt = ("mode:=realtime",)
    sim = procs("sim_node", *rt, "duration:=0.0", "publish_rate_hz:=200.0", "command_timeout:=0.2")
    ref = procs("reference_node")
    ctl = procs("controller_node", *rt, "state_timeout:=0.2")
    obs = observer
    running = lambda: (obs.value("wmm_sim", "watchdog_active") == "False" and obs.value("wmm_sim", "steps", "0") != "0"
                       and any(np.any(e != 0.0) for e in obs.efforts[-5:]))
    assert obs.spin_until(running, 60.0), _logs(sim, ref, ctl)

    os.kill(ctl.proc.pid, signal.SIGSTOP)
    assert obs.spin_until(lambda: obs.value("wmm_sim", "watchdog_active") == "True", 15.0), _logs(sim, ctl)
    status = obs.diag["wmm_sim"]
    assert "watchdog" in status["message"] and int(status["events/watchdog_trips"]) >= 1
    n = len(obs.efforts)
    assert obs.spin_until(lambda: len(obs.efforts) > n + 20, 10.0)
    assert all(np.all(e == 0.0) for e in obs.efforts[-10:]), obs.efforts[-10:]  # zero effort applied

    os.kill(ctl.proc.pid, signal.SIGCONT)
    assert obs.spin_until(lambda: obs.value("wmm_sim", "watchdog_active") == "False"
                          and any(np.any(e != 0.0) for e in obs.efforts[-5:]), 20.0), _logs(sim, ctl)

    sim.proc.kill()
    sim.wait(5.0)
    obs.diag.pop("wmm_controller", None)
    stale = lambda: obs.value("wmm_controller", "stale") == "True"
    assert obs.spin_until(stale, 15.0), _logs(ctl)
    assert "stale" in obs.diag["wmm_controller"]["message"]
    n = len(obs.commands)
    assert obs.spin_until(lambda: len(obs.commands) > n, 5.0)  # it keeps saying: zero effort
    assert np.all(obs.commands[-1] == 0.0)
    assert obs.command_stamps[-1] <= max(obs.stamps)  # answers the last state, not a time the sim never reached
    assert ctl.alive() and ref.alive()


def _bag_counts(bag: Path) -> tuple[dict, dict]:
    """(metadata.yaml counts, messages actually read by rosbags) per topic."""
    meta = read_metadata(bag)
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    read: dict[str, int] = {}
    with AnyReader([bag]) as r:
        for c, _, _ in r.messages():
            read[c.topic] = read.get(c.topic, 0) + 1
    return counts, read


def test_unstable_plant_stops_the_run_with_a_clear_error_and_a_valid_bag(tmp_path):
    """A plant driven unstable (dt = 0.1 s, 10 Hz control, |τ| ≤ 1e6): headless `wmm run` stops with one line
    (exit 2, no traceback); `wmm demo` stops the sim (exit 1, the reason in its log) and the bag is complete,
    with the reason as an ERROR status on /diagnostics."""
    sets = ["--set", "sim.dt=0.1", "--set", "controller.rate_hz=10.0", "--set", "sim.limits.torque=1e6",
            "--set", "controller.limits.torque=1e6"]
    env = child_environment(dict(os.environ))
    run = subprocess.run([WMM, "run", "--config", str(CONFIG), "--duration", "20", *sets, "--out",
                          str(tmp_path / "run")], capture_output=True, text=True, env=env, timeout=90)
    assert run.returncode == 2, run.stderr
    errors = [line for line in run.stderr.splitlines() if "warning" not in line]  # (1e6 N m > the ratings: warned)
    assert "Traceback" not in run.stderr and "non-finite" in run.stderr and len(errors) == 1, run.stderr

    out = tmp_path / "demo"
    demo = subprocess.run([WMM, "demo", "--config", str(CONFIG), "--duration", "20", "--no-figures", *sets,
                           "--out", str(out)], capture_output=True, text=True, env=env, timeout=110)
    assert demo.returncode == 1, demo.stdout + demo.stderr
    assert "sim_node exited with code 1" in demo.stderr and "non-finite" in demo.stderr
    bag = out / "bag"
    counts, read = _bag_counts(bag)
    assert counts == read and 10 < counts["/joint_states"] < 200
    errors = []
    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic == "/diagnostics"]
        for c, _, raw in r.messages(connections=conns):
            errors += [s.message for s in r.deserialize(raw, c.msgtype).status if s.level == 2]
    assert any("plant error" in m and "non-finite" in m for m in errors), errors


def _params_file(tmp_path: Path, bag: Path) -> Path:
    """The scenario with a recorder section; the sim runs forever and waits for the recorder."""
    doc = yaml.safe_load(CONFIG.read_text())
    doc["/**/wmm_sim"]["ros__parameters"].update(duration=0.0, wait_for_subscribers=["wmm_recorder"])
    doc["wmm_recorder"] = {"ros__parameters": {"output": str(bag), "scenario": "faults"}}
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_recorder_closes_a_valid_bag_after_the_controller_is_killed(tmp_path, procs, observer):
    """Lockstep stack with the recorder; the controller is killed (SIGKILL) mid-run: the sim stops stepping
    (no command, no step: it only re-offers the pending state, every reoffer_period), the controller's death
    loses nothing recorded; the recorder, stopped by SIGINT, exits 0 and the bag is complete: metadata
    counts = what rosbags reads, every state up to the last (unanswered, re-offered) one answered by a stamped
    command (but for the killed writer's last unacknowledged ones), no step missing."""
    bag = tmp_path / "bag"
    pf = _params_file(tmp_path, bag)
    rec = procs("recorder_node", params_file=pf)
    ctl = procs("controller_node", params_file=pf)
    ref = procs("reference_node", params_file=pf)
    sim = procs("sim_node", params_file=pf)
    obs = observer
    assert obs.spin_until(lambda: len(obs.efforts) > 300, 60.0), _logs(rec, ctl, ref, sim)
    ctl.proc.kill()
    ctl.wait(5.0)
    obs.spin_until(lambda: False, 1.5)  # what was in flight arrives
    n, last = len(obs.stamps), obs.stamps[-1]
    obs.spin_until(lambda: False, 1.2)
    assert len(obs.stamps) > n and set(obs.stamps[n:]) == {last}  # lockstep: no command, no step; re-offers
    assert obs.stamps == sorted(obs.stamps)
    assert sim.alive() and rec.alive()
    rec.proc.send_signal(signal.SIGINT)
    assert rec.wait(20.0) and rec.returncode == 0, _logs(rec)
    counts, read = _bag_counts(bag)
    assert counts == read, (counts, read)
    assert "/wmm_controller/commands" not in counts
    ks, cmd_ks = ([_stamp_ms(m) for m in msgs] for msgs in _messages(bag, "/joint_states",
                                                                   "/wmm_controller/joint_commands"))
    # every step in order, none missing; a state offered again repeats its stamp (the first one, when the
    # controller's first tick is slow; the last one, unanswered, after the kill — the observer saw those)
    n_js = len(set(ks))
    assert ks[0] == 0 and all(k1 - k0 in (0, 1) for k0, k1 in zip(ks, ks[1:])) and ks[-1] == n_js - 1, ks[-5:]
    # the sim stepped on every command it got; the recorder may miss the very last one or two: a writer killed
    # by SIGKILL cannot resend what that reader had not acknowledged yet
    n_cmd = len(set(cmd_ks))
    assert cmd_ks == sorted(cmd_ks) and set(cmd_ks) == set(range(n_cmd)), cmd_ks[-5:]
    assert n_js >= 300 and n_js - 3 <= n_cmd <= n_js, (n_js, n_cmd)


def _messages(bag: Path, *topics: str) -> list[list]:
    """The deserialized messages of each topic, in bag order."""
    out = {t: [] for t in topics}
    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic in topics]
        assert {c.topic for c in conns} == set(topics), [c.topic for c in r.connections]
        for c, _, raw in r.messages(connections=conns):
            out[c.topic].append(r.deserialize(raw, c.msgtype))
    return [out[t] for t in topics]


def _stamp_ms(msg) -> int:
    return msg.header.stamp.sec * 1000 + msg.header.stamp.nanosec // 1_000_000


def _payloads(bag: Path, topic: str) -> list[tuple[int, bytes]]:
    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic == topic]
        assert conns, f"{topic}: not in the bag"  # (no connections given = every message)
        return [(t, bytes(raw)) for _, t, raw in r.messages(connections=conns)]


def test_two_lockstep_runs_give_identical_bags(tmp_path):
    """`wmm demo` twice with the same config and duration: the serialized /joint_states and stamped command
    (/wmm_controller/joint_commands) messages and their bag times are byte for byte the same (lockstep is
    deterministic; the commands' echo is the state's sequence number, the same in both runs).

    A re-offer (a state published again because its answer is overdue, after reoffer_period of wall time)
    adds a /joint_states message and shifts the sequence numbers, hence the echoes, of every later state:
    it is a wall-clock event, so the runs use a reoffer_period far above the controller's first tick (which
    warms the law up: ~0.25 s here, 0.75 s on a loaded machine, above the default 0.5 s) and check that no
    state was re-offered."""
    env = child_environment(dict(os.environ))
    bags = []
    for name in ("a", "b"):
        out = tmp_path / name
        r = subprocess.run([WMM, "demo", "--config", str(CONFIG), "--duration", "0.3", "--no-figures", "--out",
                            str(out), "--set", "sim.reoffer_period=30.0"], capture_output=True, text=True, env=env,
                           timeout=110)
        assert r.returncode == 0, r.stdout + r.stderr
        bags.append(out / "bag")
        (diags,) = _messages(out / "bag", "/diagnostics")
        sim = [{kv.key: kv.value for kv in s.values} for m in diags for s in m.status if s.name == "wmm_sim: loop"]
        assert sim and not any("events/reoffers" in v or any(k.startswith("rejected/") for k in v) for v in sim), sim
    for topic in ("/joint_states", "/wmm_controller/joint_commands"):
        a, b = (_payloads(bag, topic) for bag in bags)
        assert len(a) == 300 and a == b, topic


@pytest.mark.parametrize("exe", ["sim_node", "controller_node", "reference_node"])
def test_a_typo_in_a_node_parameter_is_refused_at_start(tmp_path, exe):
    """`-p duratoin:=3.0` (a parameter the node does not have) stops the node at start-up: one line naming it
    and the closest known name, exit 2 — rclpy alone would ignore it silently."""
    env = child_environment(dict(os.environ))
    r = subprocess.run([executable(exe), "--ros-args", "--params-file", str(CONFIG), "-p", "duratoin:=3.0",
                        "-p", "gains.kpp:=[1.0]"], capture_output=True, text=True, env=env, timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "unknown parameter(s): duratoin" in lines[-1] and "gains.kpp" in lines[-1]
    if exe == "sim_node":
        assert "did you mean duration?" in lines[-1]
