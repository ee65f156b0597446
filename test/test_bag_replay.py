"""`wmm replay` onto DDS: a subscriber that is there gets every message of the sample bag, in order, on
schedule (replay waits for it by default); SIGINT / SIGTERM end a looping replay cleanly; ``--no-wait`` and
the wait's timeout start without a subscriber."""

import re
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Reader

from wmm_control.bag.player import Player
from wmm_control.bag.ros import message_class

pytestmark = pytest.mark.timeout(120)

SAMPLE = Path(__file__).resolve().parents[1] / "bags" / "sample_paper_fig5_9_2s" / "bag"
WMM = str(Path(sys.executable).parent / "wmm")
OWN_NODES = ("replay_probe", "wmm_replay")  # their own /rosout and /parameter_events are not the bag's
DELIVERY_WAIT_S = 30.0  # [s, wall] bound on waiting for what DDS already acknowledged to reach the callbacks


def _bag_counts(topics=None) -> dict[str, int]:
    with Reader(SAMPLE) as reader:
        return {c.topic: c.msgcount for c in reader.connections if topics is None or c.topic in topics}


def _own(topic: str, msg) -> bool:
    """A message the probe or the replay node published itself (not one of the bag's)."""
    if topic == "/rosout":
        return msg.name in OWN_NODES
    if topic == "/parameter_events":
        return msg.node.lstrip("/") in OWN_NODES
    return False


@contextmanager
def _subscriber(topics: list[str]):
    """A node subscribed to ``topics`` (RELIABLE, depth 10000), spun on a thread, created before the replay
    starts; yields {topic: [(the writer's source timestamp [ns], message)]}."""
    with Reader(SAMPLE) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("replay_probe", context=ctx, enable_rosout=False)
    got: dict[str, list] = {t: [] for t in topics}
    qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
    for topic in topics:
        node.create_subscription(message_class(types.get(topic, "rosgraph_msgs/msg/Clock")), topic,
                                 lambda m, info, t=topic: None if _own(t, m) else got[t].append(
                                     (info["source_timestamp"], m)), qos)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    spinner = threading.Thread(target=ex.spin, daemon=True)
    spinner.start()
    try:
        yield got
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def _wait_until(condition, timeout_s: float = DELIVERY_WAIT_S) -> None:
    """Poll ``condition`` until it holds or ``timeout_s`` passes (the assertion after it says what failed)."""
    t_end = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < t_end:
        time.sleep(0.05)


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def test_replay_publishers_keep_a_whole_pass(context):
    """The bag does not know the publishers' depth (rosbag2 records 0): each replay publisher keeps as many
    samples as its topic has in the bag, RELIABLE, so a subscriber that falls behind is not overtaken."""
    node = rclpy.create_node("wmm_replay_depth", context=context)
    player = Player(node, SAMPLE)
    try:
        depths = {topic: pub.qos_profile.depth for topic, pub in player.publishers.values()}
        reliable = {topic: pub.qos_profile.reliability for topic, pub in player.publishers.values()}
    finally:
        player.close()
        node.destroy_node()
    assert depths == _bag_counts()
    assert set(reliable.values()) == {ReliabilityPolicy.RELIABLE}


@pytest.fixture
def cpu_hogs(request):
    """``request.param`` busy processes (two: both cores of this machine loaded), killed after the test."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(request.param)]
    yield hogs
    for hog in hogs:
        hog.kill()
        hog.wait()


@pytest.mark.parametrize("cpu_hogs", [0, 2], indirect=True, ids=["idle", "two_cpu_hogs"])
def test_default_wait_delivers_every_message_of_every_topic(private_domain, cpu_hogs):
    """A subscriber started before `wmm replay` (no --delay, no option: the default wait) receives every
    message of all nine topics of the sample bag — exactly the bag's counts — and /joint_states in order; also
    with two busy processes beside it (on a loaded machine /clock got 1,547 of 2,000 when the end waited 5 s at
    most for the acknowledgements). The replay says every message was acknowledged."""
    want = _bag_counts()
    with _subscriber(sorted(want)) as got:
        out = subprocess.run([WMM, "replay", str(SAMPLE), "--rate", "4"], capture_output=True, text=True,
                             timeout=90)
        assert out.returncode == 0, out.stdout + out.stderr
        _wait_until(lambda: all(len(got[t]) >= n for t, n in want.items()))
        counts = {t: len(m) for t, m in got.items()}
        stamps = [_stamp_ns(m) for _, m in got["/joint_states"]]
    print(f"\n{out.stdout.strip()}")
    assert counts == want, out.stderr
    assert stamps == [k * 1_000_000 for k in range(2000)]
    assert "Traceback" not in out.stderr
    assert out.stdout.rstrip().endswith("every message acknowledged"), out.stdout
    assert all(hog.poll() is None for hog in cpu_hogs)  # they were busy the whole time


def test_replay_at_rate_2_delivers_every_joint_state_with_clock(private_domain):
    """Rate 2: all 2000 /joint_states of the 2 s sample arrive, in order, with their stamps, never faster than
    the schedule (their publication times span ≥ 0.9 × half the bag's span; printed); --clock publishes the bag
    time before each message time, so /clock carries the same 2000 times."""
    with _subscriber(["/joint_states", "/clock"]) as got:
        out = subprocess.run([WMM, "replay", str(SAMPLE), "--rate", "2", "--topics", "/joint_states", "--clock"],
                             capture_output=True, text=True, timeout=90)
        assert out.returncode == 0, out.stdout + out.stderr
        _wait_until(lambda: len(got["/joint_states"]) >= 2000 and len(got["/clock"]) >= 2000)
        stamps = [_stamp_ns(m) for _, m in got["/joint_states"]]
        clocks = [m.clock.sec * 10**9 + m.clock.nanosec for _, m in got["/clock"]]
        span = (got["/joint_states"][-1][0] - got["/joint_states"][0][0]) * 1e-9
    assert stamps == [k * 1_000_000 for k in range(2000)]
    assert clocks == stamps
    print(f"\nreplay rate 2: 2000 /joint_states over {span:.3f} s wall (schedule {1.999 / 2:.3f} s); "
          f"{out.stdout.strip()}")
    assert span >= 0.9 * 1.999 / 2


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_loop_ends_cleanly_on_a_signal(private_domain, sig):
    """`--loop` (rate 2) stopped by SIGTERM or SIGINT in its second pass: exit 0, no traceback, the summary line says
    which signal stopped it, and the subscriber got every message published (the end waits for the
    acknowledgements) — from the first, in order, pass after pass."""
    with _subscriber(["/joint_states"]) as got:
        proc = subprocess.Popen([WMM, "replay", str(SAMPLE), "--loop", "--rate", "2", "--topics", "/joint_states"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            _wait_until(lambda: len(got["/joint_states"]) > 2000 or proc.poll() is not None, timeout_s=60.0)
            assert proc.poll() is None, "replay ended by itself"
            proc.send_signal(sig)
            stdout, stderr = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        m = re.search(rf"stopped by {sig.name}: published (\d+) messages", stdout)
        assert m, stdout + stderr
        published = int(m.group(1))
        _wait_until(lambda: len(got["/joint_states"]) >= published)
        stamps = [_stamp_ns(msg) for _, msg in got["/joint_states"]]
    assert proc.returncode == 0, stdout + stderr
    assert "Traceback" not in stderr, stderr
    assert published > 2000
    assert stamps == [(k % 2000) * 1_000_000 for k in range(published)]


def test_no_wait_plays_without_a_subscriber(private_domain):
    """--no-wait with nobody subscribed: no wait (no "waiting" line), the whole topic published, exit 0."""
    out = subprocess.run([WMM, "replay", str(SAMPLE), "--no-wait", "--topics", "/reference"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "waiting" not in out.stderr and "no subscriber" not in out.stderr, out.stderr
    assert "published 8 messages on 1 topics" in out.stdout, out.stdout


def test_wait_timeout_names_the_topics_and_plays_anyway(private_domain):
    """No subscriber within --wait-timeout: one line naming the topics without one, then the bag is played
    (exit 0). (Nobody subscribes: a subscriber's discovery within the 1 s would depend on the machine's load.)"""
    out = subprocess.run([WMM, "replay", str(SAMPLE), "--wait-timeout", "1", "--topics", "/reference", "/odom"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "wmm replay: no subscriber after 1 s on /odom, /reference: playing anyway" in out.stderr.splitlines(), \
        out.stderr
    assert "published 2008 messages on 2 topics" in out.stdout, out.stdout


def test_wait_for_a_topic_the_replay_does_not_publish_is_refused(private_domain):
    """--wait-for names a topic the replay does not publish: one line, exit 2, nothing published."""
    out = subprocess.run([WMM, "replay", str(SAMPLE), "--topics", "/reference", "--wait-for", "/odom"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stdout + out.stderr
    assert out.stderr.strip() == ("wmm replay: error: --wait-for: /odom is not a topic of this replay "
                                  "(it publishes /reference)"), out.stderr
    assert "published" not in out.stdout
