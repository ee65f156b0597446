"""Bag writing without DDS: BagWriter round trips, its start-up refusals, the sim-time stamper (the CDR readers
the analysis uses: test_wire.py)."""

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from wmm_control.bag.errors import BagError
from wmm_control.bag.reader import read_metadata
from wmm_control.bag.recorded_topics import STACK_TOPICS
from wmm_control.bag.writer import BagWriter, SimClockStamper

TS = get_typestore(Stores.ROS2_JAZZY)
Time = TS.types["builtin_interfaces/msg/Time"]
Header = TS.types["std_msgs/msg/Header"]
JointState = TS.types["sensor_msgs/msg/JointState"]
Clock = TS.types["rosgraph_msgs/msg/Clock"]


def joint_state(t_ns, names, pos, vel=None, eff=None, frame=""):
    sec, nsec = divmod(t_ns, 1_000_000_000)
    n = len(names)
    return JointState(Header(Time(sec, nsec), frame), list(names), np.asarray(pos, float),
                      np.zeros(n) if vel is None else np.asarray(vel, float),
                      np.zeros(0) if eff is None else np.asarray(eff, float))


def test_round_trip_types_counts_times_and_custom_data(tmp_path):
    """Written messages come back with their types (and Jazzy definitions), counts, bag times and custom_data;
    the storage is MCAP with zstd chunks, readable by rosbags' AnyReader."""
    bag = tmp_path / "b"
    w = BagWriter(bag)
    js = w.add_topic("/joint_states", "sensor_msgs/msg/JointState", offered_qos=[STACK_TOPICS["/joint_states"].qos])
    ck = w.add_topic("/clock", "rosgraph_msgs/msg/Clock", offered_qos=[STACK_TOPICS["/clock"].qos])
    for k in range(50):
        t = k * 1_000_000
        w.write(ck, t, bytes(TS.serialize_cdr(Clock(Time(0, t)), "rosgraph_msgs/msg/Clock")))
        w.write(js, t, bytes(TS.serialize_cdr(joint_state(t, ["a", "b"], [k, -k]), "sensor_msgs/msg/JointState")))
    w.set_custom_data("wmm.scenario", "unit")
    w.close()
    w.close()  # idempotent
    meta = read_metadata(bag)
    assert meta["storage_identifier"] == "mcap" and meta["custom_data"]["wmm.scenario"] == "unit"
    assert (bag / "b.mcap").read_bytes()[:8] == b"\x89MCAP0\r\n"
    with AnyReader([bag]) as r:
        assert {c.topic: c.msgtype for c in r.connections} == {"/joint_states": "sensor_msgs/msg/JointState",
                                                               "/clock": "rosgraph_msgs/msg/Clock"}
        assert all("Header header" in c.msgdef.data for c in r.connections if c.topic == "/joint_states")
        rows = [(c.topic, t, r.deserialize(raw, c.msgtype)) for c, t, raw in r.messages()]
    assert len(rows) == 100
    got = [(t, m.position.tolist()) for topic, t, m in rows if topic == "/joint_states"]
    assert got == [(k * 1_000_000, [k, -k]) for k in range(50)]
    assert [t for topic, t, _ in rows if topic == "/clock"] == [k * 1_000_000 for k in range(50)]


def test_refuses_existing_unwritable_and_full(tmp_path):
    """An existing bag is never overwritten; a folder that cannot be created and a disk without room fail at
    creation, with the path in the message."""
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "keep.txt").write_text("x")
    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path / "old")
    assert (tmp_path / "old" / "keep.txt").read_text() == "x"
    (tmp_path / "file").write_text("")
    with pytest.raises(BagError, match="cannot create the folder"):
        BagWriter(tmp_path / "file" / "bag")
    with pytest.raises(BagError, match="MB free"):
        BagWriter(tmp_path / "new", min_free_mb=1e15)
    assert not (tmp_path / "new").exists()


def test_stamper_gives_the_sim_time_in_force_at_publication():
    """Bag time = the latest /clock published before the message (source timestamps), whatever order the
    messages are processed in; pending ones resolve on the next /clock or on flush."""
    s = SimClockStamper()
    assert s.stamp(5, "before any clock") == []  # waits for a clock
    assert s.clock(10, 0) == [(0, "before any clock")]  # before a first /clock of t = 0: sim time 0 (exact)
    s2 = SimClockStamper()
    s2.clock(100, 0)
    assert s2.stamp(150, "state 0") == []  # published after the newest clock: pending
    assert s2.clock(200, 1000) == [(0, "state 0")]
    assert s2.stamp(120, "late command 0") == [(0, "late command 0")]  # processed late: still t_0
    assert s2.stamp(250, "command 1") == []
    assert s2.flush() == [(1000, "command 1")]
    assert s2.pending == 0


def test_stamper_never_gives_time_zero_to_a_late_joiner():
    """A recorder joining a running stack (first /clock t = 186 s) cannot know the sim time of what was published
    before that /clock: None (the recorder then takes the header stamp or drops it), never 0; without any
    /clock the time is unknown too, and a periodic flush keeps such messages waiting."""
    s = SimClockStamper()
    assert s.stamp(5, "old") == []
    assert s.clock(10, 186_000_000_000) == [(None, "old")]
    assert s.stamp(7, "processed late, published before the first clock") == [
        (None, "processed late, published before the first clock")]
    assert s.stamp(12, "after") == [] and s.flush() == [(186_000_000_000, "after")]
    s3 = SimClockStamper()
    assert s3.stamp(1, "x") == [] and s3.flush(before_src_ns=100) == [] and s3.pending == 1
    assert s3.flush() == [(None, "x")]
