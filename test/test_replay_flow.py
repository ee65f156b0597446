"""`wmm replay` with the subscribers that hold it back: the recorder (each side waits for the other's match,
whichever starts first), a slow subscriber (flow control: every message delivered, the slowdown reported), one
that takes nothing (one line, exit 1); and the flow-control gate on a model writer. (Beside two CPU hogs:
test_bag_replay.py.)"""

import re
import subprocess
import sys
import threading
import time
from collections import Counter
from contextlib import contextmanager
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos, QosHistory
from sensor_msgs.msg import JointState

from wmm_control.bag.flow import AckGate
from wmm_control.bag.recorded_topics import STACK_TOPICS
from wmm_control.bag.writer import BagWriter

pytestmark = pytest.mark.timeout(240)

SAMPLE = Path(__file__).resolve().parents[1] / "bags" / "sample_paper_fig5_9_2s" / "bag"
BIN = Path(sys.executable).parent
WMM, RECORDER = str(BIN / "wmm"), str(BIN / "recorder_node")
KEEP_ALL_LIMIT = 5000  # samples a KEEP_ALL reader holds at most (Fast DDS's default resource limit)
LONG_N = 10_000  # /joint_states of the long bag: twice that limit (10 s of bag at 1 kHz)
RECORDER_END_S = 120.0  # [s, wall] bound on the recorder ending by itself once the replay is gone


def _payloads(bag: Path) -> tuple[dict[str, Counter], Counter]:
    """The serialized messages of each topic (a multiset of bytes), and the nodes that logged the /rosout lines."""
    out: dict[str, Counter] = {}
    loggers: Counter = Counter()
    with AnyReader([bag]) as reader:
        for conn, _, raw in reader.messages():
            out.setdefault(conn.topic, Counter())[bytes(raw)] += 1
            if conn.topic == "/rosout":
                loggers[reader.deserialize(raw, conn.msgtype).name] += 1
    return out, loggers


@pytest.mark.parametrize("first", ["recorder", "replay"])
def test_replay_and_recorder_started_together_record_everything(tmp_path, private_domain, first):
    """The real wmm_recorder and `wmm replay` (default wait, rate 4), the second started 1 s after the first: neither
    waits out its timeout (the sample bag has no joint_commands stream, so a recorder waiting for a publisher on each
    ready stream deadlocked with a replay waiting for its /clock subscription: both 30 s), the replay reports every
    message acknowledged, the recorder ends by itself, and the bag holds every message of the sample, byte for byte
    (and of /rosout also the recorder's own log lines)."""
    bag = tmp_path / "bag"
    rec_cmd = [RECORDER, "--ros-args", "-p", f"output:={bag}", "-p", "param_nodes:=['nobody']"]
    rep_cmd = [WMM, "replay", str(SAMPLE), "--rate", "4"]
    cmds = [rec_cmd, rep_cmd] if first == "recorder" else [rep_cmd, rec_cmd]
    procs = []
    try:
        procs.append(subprocess.Popen(cmds[0], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
        time.sleep(1.0)
        procs.append(subprocess.Popen(cmds[1], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
        rec, rep = procs if first == "recorder" else procs[::-1]
        rep_out, _ = rep.communicate(timeout=RECORDER_END_S)
        rec_out, _ = rec.communicate(timeout=RECORDER_END_S)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate()
    print(f"\n{rep_out.strip()}")
    assert rep.returncode == 0, rep_out
    assert "every message acknowledged" in rep_out and "no subscriber after" not in rep_out, rep_out
    assert rec.returncode == 0, rec_out
    assert "ready: matched on every stream" in rec_out and "no publisher on" not in rec_out, rec_out
    want, want_loggers = _payloads(SAMPLE)
    got, got_loggers = _payloads(bag)
    assert got_loggers - want_loggers == Counter({"wmm_recorder": got_loggers["wmm_recorder"]
                                                  - want_loggers["wmm_recorder"]})  # its own log lines only
    got["/rosout"] &= want["/rosout"]  # (the lines of this recorder left out: they are no message of the sample)
    assert {t: sum(c.values()) for t, c in got.items()} == {t: sum(c.values()) for t, c in want.items()}
    assert got == want  # byte for byte


def _long_bag(path: Path, n: int = LONG_N) -> Path:
    """A bag of ``n`` /joint_states at 1 kHz (stamps k ms), its QoS as rosbag2 records it: depth 0, unknown."""
    spec = STACK_TOPICS["/joint_states"]
    unknown = Qos(QosHistory.UNKNOWN, 0, *list(spec.qos)[2:])
    w = BagWriter(path)
    conn = w.add_topic(spec.name, spec.msgtype, offered_qos=[unknown])
    for k in range(n):
        msg = JointState(name=["a"], position=[float(k)])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 10**9)
        w.write(conn, k * 1_000_000, serialize_message(msg))
    w.close()
    return path


@contextmanager
def _keep_all_subscriber(*, sleep_s: float, spin: bool = True):
    """A RELIABLE KEEP_ALL subscriber of /joint_states in a context of its own whose callback sleeps ``sleep_s``
    per message, spun on a thread (``spin`` False: never spun, it takes nothing); yields the stamps received [ns]."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("slow_probe", context=ctx, enable_rosout=False)
    got: list[int] = []

    def take(msg):
        got.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
        time.sleep(sleep_s)

    node.create_subscription(JointState, "/joint_states", take,
                             QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    spinner = threading.Thread(target=ex.spin, daemon=True)
    if spin:
        spinner.start()
    try:
        yield got
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_slow_subscriber_gets_every_message_and_the_slowdown_is_reported(tmp_path, private_domain):
    """Rate 4 (10 s of bag → 2.5 s) into a KEEP_ALL subscriber that sleeps 1 ms per message (at most 1,000 a
    second): it holds at most KEEP_ALL_LIMIT samples and acknowledges no more until it has taken some, so the
    replay cannot finish before it took LONG_N − KEEP_ALL_LIMIT (≥ 5 s) and must have waited for it. Every one of
    the 10,000 messages arrives, in order; exit 0; the summary says the rate it replayed at (below half the
    requested one), that subscribers held it back (flow control), and every message acknowledged."""
    bag = _long_bag(tmp_path / "long")
    with _keep_all_subscriber(sleep_s=0.001) as got:
        out = subprocess.run([WMM, "replay", str(bag), "--rate", "4"], capture_output=True, text=True, timeout=200)
        t_end = time.monotonic() + 60.0
        while len(got) < LONG_N and time.monotonic() < t_end:  # acknowledged = in its history: taken soon
            time.sleep(0.05)
        stamps = list(got)
    print(f"\n{out.stdout.strip()}")
    assert out.returncode == 0, out.stdout + out.stderr
    assert stamps == [k * 1_000_000 for k in range(LONG_N)]
    m = re.search(r"replayed at ([0-9.]+)× of the requested rate 4: subscribers held it back ([0-9.]+) s "
                  r"\(flow control\)", out.stdout)
    assert m, out.stdout
    assert float(m.group(1)) < 0.5 and float(m.group(2)) > 0, out.stdout
    assert out.stdout.rstrip().endswith("every message acknowledged"), out.stdout
    assert f"published {LONG_N} messages on 1 topics" in out.stdout


def test_a_subscriber_that_takes_nothing_is_one_line_and_exit_1(tmp_path, private_domain):
    """A KEEP_ALL subscriber that is never spun fills up at KEEP_ALL_LIMIT samples and then acknowledges nothing:
    with --ack-timeout 2 the replay gives up on it instead of waiting for ever, publishes the rest, and says so in
    one line on stderr (not every message acknowledged on /joint_states), exit 1; no traceback."""
    bag = _long_bag(tmp_path / "long")
    with _keep_all_subscriber(sleep_s=0.0, spin=False):
        out = subprocess.run([WMM, "replay", str(bag), "--rate", "4", "--ack-timeout", "2"], capture_output=True,
                             text=True, timeout=120)
    assert out.returncode == 1, out.stdout + out.stderr
    lines = [line for line in out.stderr.splitlines() if "not every message acknowledged" in line]
    assert lines == ["wmm replay: not every message acknowledged on /joint_states: a subscriber acknowledged nothing "
                     "for 2 s (stuck or gone), it may have lost messages"], out.stderr
    assert f"published {LONG_N} messages on 1 topics" in out.stdout and "every message acknowledged" not in out.stdout
    assert "Traceback" not in out.stderr


class _ModelWriter:
    """A reliable KEEP_LAST writer of ``depth`` with one reader that acknowledges only when the test says so
    (``ack_after``: a blocking wait is answered after that many calls, None: never); counts overwrites of
    samples the reader had not acknowledged (losses)."""

    def __init__(self, depth: int, ack_after: int | None) -> None:
        self.depth, self.ack_after = depth, ack_after
        self.unacked = self.lost = self.blocking_waits = 0

    def publish(self) -> None:
        if self.unacked == self.depth:
            self.lost += 1  # the oldest unacknowledged sample is pushed out of the history
        else:
            self.unacked += 1

    def wait_for_all_acked(self, timeout) -> bool:
        if timeout.nanoseconds > 0:
            self.blocking_waits += 1
            if self.ack_after is not None and self.blocking_waits % self.ack_after == 0:
                self.unacked = 0
        return self.unacked == 0


@pytest.mark.parametrize("depth", [1, 2, 7, 100])
def test_gate_never_overwrites_an_unacknowledged_sample(depth):
    """Through AckGate, 1,000 publications into a model writer whose reader acknowledges only on the 3rd wait: no
    sample is lost, and it waited (once the window was full). With a reader that never acknowledges, the gate
    gives up after its timeout (stalled) and the caller is told the time waited."""
    w = _ModelWriter(depth, ack_after=3)
    gate = AckGate(w, depth)
    waited = 0.0
    for _ in range(1000):
        ok, held = gate.admit(timeout_s=30.0)
        assert ok
        waited += held
        w.publish()
        gate.sent()
    assert w.lost == 0 and gate.waits > 0 and waited > 0
    dead = _ModelWriter(depth, ack_after=None)
    gate = AckGate(dead, depth)
    for _ in range(depth):
        assert gate.admit(timeout_s=0.2) == (True, 0.0)
        dead.publish()
        gate.sent()
    ok, held = gate.admit(timeout_s=0.2)
    assert ok and gate.stalled and held >= 0.2
    assert gate.admit(timeout_s=0.2) == (True, 0.0)  # stalled: it holds nothing back any more


def test_gate_stops_waiting_on_a_stop_request():
    """A stop request (SIGINT / SIGTERM) ends an acknowledgement wait: the sample is not published."""
    dead = _ModelWriter(1, ack_after=None)
    gate = AckGate(dead, 1)
    gate.admit()
    dead.publish()
    gate.sent()
    calls = []
    ok, _ = gate.admit(timeout_s=30.0, stop=lambda: calls.append(1) or len(calls) > 2)
    assert not ok and not gate.stalled
