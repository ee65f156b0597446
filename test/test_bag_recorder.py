"""The recorder node as a process over DDS, against stand-in sim and controller processes (test/bag_fake_stack.py).

Checks the contract's promises: every stream recorded once per lockstep step, bag times on sim time, a valid
bag after SIGINT and SIGTERM, refusals at start-up.
"""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from wmm_control.bag.reader import read_metadata

pytestmark = pytest.mark.timeout(120)

HERE = Path(__file__).resolve().parent
FAKE = [sys.executable, str(HERE / "bag_fake_stack.py")]
RECORDER = str(Path(sys.executable).parent / "recorder_node")
DT_NS = 1_000_000
STREAMS = ["/clock", "/joint_states", "/odom", "/wmm_controller/joint_commands", "/wmm_controller/internals"]


@pytest.fixture
def procs():
    """Processes started by a test; whatever is still running at the end is stopped (by pid)."""
    started = []
    yield started
    for p in started:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def start(procs, argv, **kw):
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)
    procs.append(p)
    return p


def wait_for_line(proc, text, timeout_s):
    """Read the process' output until a line contains ``text`` (True) or ``timeout_s`` passes (False)."""
    import select

    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            line = proc.stdout.readline()
            if text in line:
                return True
            if not line:
                return False
    return False


def recorder(procs, bag, *extra):
    return start(procs, [RECORDER, "--ros-args", "-p", f"output:={bag}", "-p", "scenario:=unit",
                         "-p", "param_nodes:=['wmm_sim']", *extra])


def read(bag):
    """{topic: [(bag time, message)]} and the connections' types."""
    out, types = {}, {}
    with AnyReader([Path(bag)]) as r:
        for c in r.connections:
            types[c.topic] = c.msgtype
        for c, t, raw in r.messages():
            out.setdefault(c.topic, []).append((t, r.deserialize(raw, c.msgtype)))
    return out, types


def stamp(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def test_lockstep_round_trip_every_stream_on_sim_time(tmp_path, procs):
    """300 lockstep steps → exactly 300 messages per stream, the contract's types, and each message's bag time
    is the sim time t_k of its step (stamped messages, the stamped commands of protocol v2 included: their
    stamp, which for a command is the state it answers); the recorder ends by itself when the sim exits,
    with custom_data and no lost messages; nobody publishes the Float64MultiArray commands, so the bag has
    none."""
    bag, n = tmp_path / "bag", 300
    rec = recorder(procs, bag)
    ctl = start(procs, FAKE + ["controller"])
    sim = start(procs, FAKE + ["sim", "--lockstep", "--steps", str(n), "--wait-for", "wmm_recorder"])
    assert sim.wait(60) == 0, sim.stdout.read()
    assert rec.wait(30) == 0, rec.stdout.read()  # stop_on_sim_exit
    ctl.send_signal(signal.SIGINT)
    msgs, types = read(bag)
    assert types["/joint_states"] == "sensor_msgs/msg/JointState" and types["/odom"] == "nav_msgs/msg/Odometry"
    assert types["/wmm_controller/joint_commands"] == "sensor_msgs/msg/JointState"
    assert "/wmm_controller/commands" not in msgs
    assert types["/reference"] == "trajectory_msgs/msg/JointTrajectory" and len(msgs["/reference"]) == 1
    expected = [k * DT_NS for k in range(n)]
    for topic in STREAMS:
        assert len(msgs[topic]) == n, topic
        assert sorted(t for t, _ in msgs[topic]) == expected, topic
    for topic in ("/joint_states", "/odom", "/wmm_controller/joint_commands", "/wmm_controller/internals"):
        assert all(t == stamp(m) for t, m in msgs[topic]), topic
    assert all(t == m.clock.sec * 10**9 + m.clock.nanosec for t, m in msgs["/clock"])
    # the k-th command carries τ(t_k) of the stand-in controller, for its actuators: its bag time is t_k
    for t, m in msgs["/wmm_controller/joint_commands"]:
        assert list(m.name) == ["wheel_right", "wheel_left", "arm_joint1", "arm_joint2"]
        assert np.allclose(m.effort, np.sin(t * 1e-9 + np.arange(4)), atol=1e-12)
    custom = read_metadata(bag)["custom_data"]
    assert custom["wmm.scenario"] == "unit" and custom["wmm.lost"] == "{}"
    assert "wmm_sim" in custom["wmm.params"]  # parameters fetched from the (stand-in) sim's services


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_bag_is_valid_after_signal(tmp_path, procs, sig):
    """A recorder stopped by SIGINT or SIGTERM in the middle of a never-ending run exits 0 and leaves a bag
    that rosbags opens, with metadata.yaml counts equal to what is in the file and no gap in the steps."""
    bag = tmp_path / "bag"
    rec = recorder(procs, bag)
    start(procs, FAKE + ["controller"])
    start(procs, FAKE + ["sim", "--lockstep", "--steps", "0", "--wait-for", "wmm_recorder"])
    assert wait_for_line(rec, "subscribed to /clock", 30.0)  # the run starts now
    time.sleep(1.5)
    assert rec.poll() is None
    rec.send_signal(sig)
    assert rec.wait(20) == 0, rec.stdout.read()
    meta = read_metadata(bag)
    msgs, _ = read(bag)
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert counts["/joint_states"] > 10, counts
    for topic, n in counts.items():
        assert len(msgs.get(topic, [])) == n, topic
    # from the first step on, nothing missing on any stamped stream (each stops wherever the signal found it:
    # on a loaded machine the streams still in flight differ by tens of messages)
    for topic in ("/joint_states", "/wmm_controller/internals"):
        ks = [stamp(m) // DT_NS for _, m in msgs[topic]]
        assert len(ks) > 10 and ks == list(range(len(ks))), topic


def test_refuses_to_overwrite_and_unwritable_path(tmp_path, procs):
    """An existing bag folder is refused (and left untouched); so is a path that cannot be created; both fail
    at start-up with exit code 2 and a one-line reason."""
    old = tmp_path / "old"
    old.mkdir()
    (old / "keep.txt").write_text("x")
    rec = recorder(procs, old)
    assert rec.wait(30) == 2
    out = rec.stdout.read()
    assert "exists already" in out and "Traceback" not in out
    assert [p.name for p in old.iterdir()] == ["keep.txt"]
    (tmp_path / "file").write_text("")
    rec = recorder(procs, tmp_path / "file" / "bag")
    assert rec.wait(30) == 2
    assert "cannot create the folder" in rec.stdout.read()


def test_stalled_recorder_loses_nothing(tmp_path, procs):
    """A recorder frozen (SIGSTOP, as a busy machine does) while the lockstep loop runs on, which does not wait
    for it: a run of 900 steps fits in the publishers' depth of the contract (1000 samples; with the former 10,
    stalls lost up to half the steps), so however long the stall, every step is in the bag, none reported lost."""
    bag = tmp_path / "bag"
    rec = recorder(procs, bag)
    start(procs, FAKE + ["controller"])
    sim = start(procs, FAKE + ["sim", "--lockstep", "--steps", "900", "--wait-for", "wmm_recorder"])
    assert wait_for_line(rec, "subscribed to /clock", 30.0)  # the run starts now
    rec.send_signal(signal.SIGSTOP)
    time.sleep(1.0)  # longer than the whole run takes at full speed
    rec.send_signal(signal.SIGCONT)
    sim.wait(60)
    assert rec.wait(30) == 0  # the recorder ends by itself when the sim is gone
    msgs, _ = read(bag)
    ks = sorted(stamp(m) // DT_NS for _, m in msgs["/joint_states"])
    assert ks == list(range(900))
    assert json.loads(read_metadata(bag)["custom_data"]["wmm.lost"]) == {}


def test_sequence_gaps_are_counted_and_stored(tmp_path):
    """In process (no peers): a gap in a publisher's DDS sequence numbers is counted per topic and lands in
    custom_data['wmm.lost']; the stamped messages (the state, the stamped command of protocol v2) get their
    header stamp as bag time, the unstamped Float64MultiArray command the sim time of the /clock published
    before it."""
    import rclpy
    from rclpy.parameter import Parameter
    from rosbags.typesys import Stores, get_typestore

    from wmm_control.bag.recorder_node import RecorderNode

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    bag = tmp_path / "bag"
    node = RecorderNode(context=ctx, parameter_overrides=[Parameter("output", value=str(bag)),
                                                           Parameter("param_nodes", value=["nobody"])])
    try:
        clock = lambda t: bytes(ts.serialize_cdr(T["rosgraph_msgs/msg/Clock"](T["builtin_interfaces/msg/Time"](0, t)),
                                                 "rosgraph_msgs/msg/Clock"))
        js = lambda t: bytes(ts.serialize_cdr(T["sensor_msgs/msg/JointState"](
            T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](0, t), ""), ["a"], np.zeros(1), np.zeros(1),
            np.zeros(1)), "sensor_msgs/msg/JointState"))
        jcmd = lambda t: bytes(ts.serialize_cdr(T["sensor_msgs/msg/JointState"](
            T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](0, t), f"{t // DT_NS + 1:020d}"), ["a"],
            np.zeros(0), np.zeros(0), np.zeros(1)), "sensor_msgs/msg/JointState"))
        lay = T["std_msgs/msg/MultiArrayLayout"]([], 0)
        cmd = bytes(ts.serialize_cdr(T["std_msgs/msg/Float64MultiArray"](lay, np.zeros(2)),
                                     "std_msgs/msg/Float64MultiArray"))
        node._subscribe("/clock", "rosgraph_msgs/msg/Clock")
        for k, seq in enumerate([1, 2, 5, 6]):  # 3 and 4 never arrived
            src = 1_000_000 * (k + 1)
            node.on_message("/clock", clock(k * DT_NS), {"source_timestamp": src, "publication_sequence_number": seq})
            node.on_message("/joint_states", js(k * DT_NS), {"source_timestamp": src + 10,
                                                             "publication_sequence_number": seq})
            node.on_message("/wmm_controller/commands", cmd, {"source_timestamp": src + 20,
                                                              "publication_sequence_number": k + 1})
            node.on_message("/wmm_controller/joint_commands", jcmd(k * DT_NS),
                            {"source_timestamp": src + 30, "publication_sequence_number": k + 1})
        assert node.lost == {"/clock": 2, "/joint_states": 2}
        node.finish()
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    assert json.loads(read_metadata(bag)["custom_data"]["wmm.lost"]) == {"/clock": 2, "/joint_states": 2}
    msgs, _ = read(bag)
    assert [t for t, _ in msgs["/wmm_controller/commands"]] == [k * DT_NS for k in range(4)]
    assert [t for t, _ in msgs["/wmm_controller/joint_commands"]] == [k * DT_NS for k in range(4)]
    assert [t for t, _ in msgs["/joint_states"]] == [k * DT_NS for k in range(4)]
