"""The recorder's bookkeeping, in process (no peers: messages handed to ``on_message`` as DDS would): losses per
writer, a late joiner's timeline, bad stamps, and the end-of-run announcement that makes a bag complete by
construction (protocol.EndOfRun). Every bag is also read with an independent reader (mcap + mcap-ros2-support).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from wmm_control.bag.reader import read_metadata
from wmm_control.protocol import CONTROLLER_END_STATUS, END_OF_RUN_STATUS, EndOfRun, SeqTracks

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
DT_NS = 1_000_000


def _time(t_ns):
    return T["builtin_interfaces/msg/Time"](t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def clock(t_ns):
    return bytes(TS.serialize_cdr(T["rosgraph_msgs/msg/Clock"](_time(t_ns)), "rosgraph_msgs/msg/Clock"))


def js(t_ns, sec=None, frame=""):
    stamp = _time(t_ns) if sec is None else T["builtin_interfaces/msg/Time"](sec, 0)
    return bytes(TS.serialize_cdr(T["sensor_msgs/msg/JointState"](T["std_msgs/msg/Header"](stamp, frame), ["a"],
                                                                   np.zeros(1), np.zeros(1), np.zeros(1)),
                                  "sensor_msgs/msg/JointState"))


def log(text):
    return bytes(TS.serialize_cdr(T["rcl_interfaces/msg/Log"](_time(0), 20, "x", text, "f", "fn", 1),
                                  "rcl_interfaces/msg/Log"))


def end_of_run(end: EndOfRun, t_ns: int, name: str = END_OF_RUN_STATUS):
    status = T["diagnostic_msgs/msg/DiagnosticStatus"](
        0, name, end.reason, name.split(":")[0], [T["diagnostic_msgs/msg/KeyValue"](k, v) for k, v in end.values()])
    return bytes(TS.serialize_cdr(T["diagnostic_msgs/msg/DiagnosticArray"](T["std_msgs/msg/Header"](_time(t_ns), ""),
                                                                          [status]),
                                  "diagnostic_msgs/msg/DiagnosticArray"))


def info(src, seq=None):
    return {"source_timestamp": src, "publication_sequence_number": seq}


@pytest.fixture
def recorder(tmp_path):
    """make(**params) → a RecorderNode in a private context (destroyed at the end) writing tmp_path/bag."""
    import rclpy
    from rclpy.parameter import Parameter

    from wmm_control.bag.recorder_node import RecorderNode

    made = []

    def make(**params):
        ctx = rclpy.Context()
        rclpy.init(context=ctx)
        overrides = [Parameter("output", value=str(tmp_path / "bag")), Parameter("param_nodes", value=["nobody"])]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        node = RecorderNode(context=ctx, parameter_overrides=overrides)
        node._subscribe("/clock", "rosgraph_msgs/msg/Clock")
        made.append((node, ctx))
        return node

    yield make
    for node, ctx in made:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def independent_read(bag):
    """{topic: [(log time, decoded message)]} with the mcap library (its own MCAP and CDR decoders)."""
    out = {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        for _schema, channel, message, decoded in make_reader(f, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def rosbags_read(bag):
    out = {}
    with AnyReader([bag]) as r:
        for c, t, raw in r.messages():
            out.setdefault(c.topic, []).append((t, r.deserialize(raw, c.msgtype)))
    return out


def test_seq_tracks_count_gaps_per_writer_only():
    """Two writers interleaved never make a gap; a real gap in either is counted once, exactly; a new writer
    (numbers far below) is a new track; the partner is the first writer until it falls silent."""
    t = SeqTracks(max_gap=100, timeout_s=1.0)
    got = [t.add(s, 0.0) for s in (500, 501, 1, 502, 2, 3, 505, 4, 7, 506)]
    assert [g for _, g in got] == [0, 0, 0, 0, 0, 0, 2, 0, 2, 0] and t.lost == 4
    assert [p for p, _ in got] == [True, True, False, True, False, False, True, False, False, True]
    assert t.partner_last == 506
    first = t.partner_id
    assert t.add(8, 5.0) == (True, 0)  # the partner silent > 1 s: the other writer is the partner now
    assert t.pairings == 2 and t.partner_id == t.track_id != first
    assert t.ending_at(506) == first and t.last_of(first) == 506 and t.ending_at(8) == t.partner_id
    assert t.ending_at(9) is None and t.last_of(first + 100) is None


def test_second_publisher_is_not_a_loss_and_real_gaps_are(recorder, tmp_path):
    """A second writer on the command topic (its own numbering 1, 2, 3 …) and on /joint_states: wmm.lost has the
    partner's one real gap only; the foreign /joint_states are not recorded (counted), the foreign commands are."""
    node = recorder()
    rogue = 0
    for k in range(20):
        src = 1_000_000 * (k + 1)
        seq = k + 1 if k < 10 else k + 3  # two of the sim's /joint_states samples never arrive
        node.on_message("/clock", clock(k * DT_NS), info(src, k + 1))
        node.on_message("/joint_states", js(k * DT_NS), info(src + 10, seq))
        node.on_message("/wmm_controller/joint_commands", js(k * DT_NS, frame=f"{seq:020d}"), info(src + 20, k + 1))
        if k % 2:
            rogue += 1
            node.on_message("/wmm_controller/joint_commands", js(k * DT_NS, frame="1"), info(src + 30, rogue))
            node.on_message("/joint_states", js(k * DT_NS), info(src + 40, rogue))
    assert node.lost == {"/joint_states": 2}
    node.finish()
    custom = read_metadata(tmp_path / "bag")["custom_data"]
    assert json.loads(custom["wmm.lost"]) == {"/joint_states": 2}
    assert json.loads(custom["wmm.foreign"]) == {"/joint_states": 10, "/wmm_controller/joint_commands": 10}
    msgs = independent_read(tmp_path / "bag")
    assert len(msgs["/joint_states"]) == 20 and len(msgs["/wmm_controller/joint_commands"]) == 30


def test_late_joiner_is_on_sim_time_never_at_zero(recorder, tmp_path):
    """A recorder joining at sim time 186 s: a stamped message published before its first /clock takes its stamp,
    a log (no header) is dropped and counted; no message at bag time 0, and the bag spans the data (not 186 s)."""
    node = recorder()
    t0 = 186 * 1_000_000_000
    node.on_message("/joint_states", js(t0 - 5 * DT_NS), info(10, 7001))
    node.on_message("/rosout", log("before the first clock"), info(20, 3))
    for k in range(10):
        src = 1_000 + 1_000 * k
        node.on_message("/clock", clock(t0 + k * DT_NS), info(src, 9000 + k))
        node.on_message("/joint_states", js(t0 + k * DT_NS), info(src + 10, 7002 + k))
        node.on_message("/rosout", log(f"step {k}"), info(src + 20, 4 + k))
    node.finish()
    meta = read_metadata(tmp_path / "bag")
    assert json.loads(meta["custom_data"]["wmm.dropped"]) == {"/rosout": 1}
    msgs = rosbags_read(tmp_path / "bag")
    assert [t for t, _ in msgs["/joint_states"]] == [t0 + k * DT_NS for k in range(-5, -4)] + \
        [t0 + k * DT_NS for k in range(10)]
    assert [t for t, _ in msgs["/rosout"]] == [t0 + k * DT_NS for k in range(10)]
    assert meta["starting_time"]["nanoseconds_since_epoch"] == t0 - 5 * DT_NS
    assert meta["duration"]["nanoseconds"] <= 15 * DT_NS


def test_bad_stamps_are_refused_counted_and_recording_goes_on(recorder, tmp_path):
    """A JointState stamped sec = -1 and a /clock of 3 bytes: refused and counted, the messages around them kept."""
    node = recorder()
    for k in range(5):
        src = 1_000 * (k + 1)
        node.on_message("/clock", clock(k * DT_NS) if k != 2 else b"\x00\x01\x00", info(src, k + 1))
        node.on_message("/joint_states", js(k * DT_NS, sec=-1 if k == 3 else None), info(src + 10, k + 1))
    node.finish()
    custom = read_metadata(tmp_path / "bag")["custom_data"]
    assert json.loads(custom["wmm.refused"]) == {"/clock: clock_malformed": 1, "/joint_states: bad_stamp": 1}
    msgs = independent_read(tmp_path / "bag")
    assert len(msgs["/clock"]) == 4 and len(msgs["/joint_states"]) == 4


def _run_to_end(node, steps, deliver_tail=True):
    """A lockstep run of ``steps`` states; the end-of-run announcement comes before the last 3 states (as DDS
    may deliver it on its own reader ahead of the state streams) unless ``deliver_tail`` is False."""
    def step(k):
        src = 1_000 * (k + 1)
        node.on_message("/clock", clock(k * DT_NS), info(src, k + 1))
        node.on_message("/joint_states", js(k * DT_NS), info(src + 10, k + 1))
        node.on_message("/odom", bytes(TS.serialize_cdr(T["nav_msgs/msg/Odometry"](
            T["std_msgs/msg/Header"](_time(k * DT_NS), "odom"), "base_link",
            T["geometry_msgs/msg/PoseWithCovariance"](T["geometry_msgs/msg/Pose"](
                T["geometry_msgs/msg/Point"](0.0, 0.0, 0.0), T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0)),
                np.zeros(36)),
            T["geometry_msgs/msg/TwistWithCovariance"](T["geometry_msgs/msg/Twist"](
                T["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0), T["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0)),
                np.zeros(36))), "nav_msgs/msg/Odometry")), info(src + 20, k + 1))
        node.on_message("/wmm_controller/joint_commands", js(k * DT_NS, frame=f"{k + 1:020d}"), info(src + 30, k + 1))
        node.on_message("/wmm_controller/internals", js(k * DT_NS), info(src + 40, k + 1))

    for k in range(steps - 3):
        step(k)
    end = EndOfRun("lockstep", "finished", (steps - 1) * DT_NS,
                   {"/clock": steps, "/joint_states": steps, "/odom": steps})
    node.on_message("/diagnostics", end_of_run(end, steps * DT_NS), info(10_000_000))
    assert node.end == end
    assert node.missing() == {"/clock": 3, "/joint_states": 3, "/odom": 3, "/wmm_controller/joint_commands": 1,
                              "/wmm_controller/internals": 1}
    if deliver_tail:
        for k in range(steps - 3, steps):
            step(k)
        ctrl = EndOfRun("lockstep", "finished", (steps - 1) * DT_NS,
                        {"/wmm_controller/joint_commands": steps, "/wmm_controller/internals": steps})
        node.on_message("/diagnostics", end_of_run(ctrl, steps * DT_NS, CONTROLLER_END_STATUS), info(20_000_000))


def test_end_of_run_announcement_makes_the_bag_complete(recorder, tmp_path):
    """The recorder finishes only once it holds what the sim announced (each stream's count, the answer to the
    last state): not before the tail arrives, and then at once, every message in the bag."""
    node = recorder()
    _run_to_end(node, 50)
    assert node.missing() == {}
    node._check_end(0.0)
    assert node.finished
    node.finish()
    assert "every message recorded" in node.finish_reason and node.incomplete == ""
    custom = read_metadata(tmp_path / "bag")["custom_data"]
    assert json.loads(custom["wmm.lost"]) == {}
    assert set(json.loads(custom["wmm.published"])) == {"/clock", "/joint_states", "/odom",
                                                         "/wmm_controller/joint_commands", "/wmm_controller/internals"}
    assert json.loads(custom["wmm.published"]) == json.loads(custom["wmm.kept"])
    assert json.loads(custom["wmm.end_of_run"])["published"] == {"/clock": 50, "/joint_states": 50, "/odom": 50}
    msgs = independent_read(tmp_path / "bag")
    for topic in ("/clock", "/joint_states", "/odom", "/wmm_controller/joint_commands", "/wmm_controller/internals"):
        assert [t for t, _ in msgs[topic]] == [k * DT_NS for k in range(50)], topic


def test_end_of_run_shortfall_is_counted_lost(recorder, tmp_path):
    """When the announced tail never comes (end_timeout_s without progress), the shortfall is what wmm.lost says."""
    node = recorder(end_timeout_s=0.0)
    _run_to_end(node, 50, deliver_tail=False)
    node._check_end(1e9)
    assert node.finished
    node.finish()
    assert "INCOMPLETE" in node.finish_reason and "/joint_states 3 of 50" in node.incomplete
    custom = read_metadata(tmp_path / "bag")["custom_data"]
    assert json.loads(custom["wmm.lost"]) == {"/clock": 3, "/joint_states": 3, "/odom": 3,
                                              "/wmm_controller/joint_commands": 1, "/wmm_controller/internals": 1}
    assert len(independent_read(tmp_path / "bag")["/joint_states"]) == 47


def test_without_the_controllers_totals_the_recorder_waits_for_them(recorder, tmp_path):
    """The sim announced and every state stream is complete, but a controller was seen and has not announced its
    totals yet: the recorder waits for them (end_timeout_s), then finishes on what it has."""
    node = recorder(end_timeout_s=5.0)
    _run_to_end(node, 20)
    node.ctrl_end = None  # (as if its answer had not come yet)
    node._check_end(node._end_s + 1.0)
    assert not node.finished
    node._check_end(node._end_s + 6.0)
    assert node.finished
    node.finish()
    assert node.incomplete == ""  # nothing is missing by the numbering either


def test_loss_is_exactly_published_minus_recorded_at_any_gap(recorder, tmp_path):
    """A recorder far behind: DDS overwrote most samples, so the numbering jumps by thousands (beyond what a gap
    count can tell from another writer), the announcement is taken in the drain after the sim exited. Per stream,
    wmm.lost is exactly the announced total minus what the bag holds, and metadata, the finish line and
    end_of_run agree."""
    node = recorder()
    steps, kept = 45_000, [0, 1, 2, 3, 20_000, 20_001, 44_999]  # 15,000+ samples skipped at once
    for k in kept:
        src = 1_000 * (k + 1)
        node.on_message("/clock", clock(k * DT_NS), info(src, k + 1))
        node.on_message("/joint_states", js(k * DT_NS), info(src + 10, k + 1))
        node.on_message("/wmm_controller/joint_commands", js(k * DT_NS, frame=f"{k + 1:020d}"), info(src + 30, k + 1))
    end = EndOfRun("realtime", "finished", (steps - 1) * DT_NS, {"/clock": steps, "/joint_states": steps,
                                                                "/odom": steps})
    node.on_message("/diagnostics", end_of_run(end, steps * DT_NS), info(steps * 1_000 + 500))
    ctrl = EndOfRun("realtime", "finished", (steps - 1) * DT_NS, {"/wmm_controller/joint_commands": steps,
                                                                  "/wmm_controller/internals": steps})
    node.on_message("/diagnostics", end_of_run(ctrl, steps * DT_NS, CONTROLLER_END_STATUS), info(steps * 1_000 + 600))
    node.finish()
    custom = read_metadata(tmp_path / "bag")["custom_data"]
    msgs = independent_read(tmp_path / "bag")
    lost = json.loads(custom["wmm.lost"])
    published = json.loads(custom["wmm.published"])
    for topic in ("/clock", "/joint_states", "/odom", "/wmm_controller/joint_commands", "/wmm_controller/internals"):
        assert lost.get(topic, 0) == published[topic] - len(msgs.get(topic, [])) == steps - len(msgs.get(topic, [])), topic
    assert "INCOMPLETE" in node.finish_reason and f"/joint_states {steps - len(kept)} of {steps}" in node.incomplete
    assert json.loads(custom["wmm.end_of_run"])["missing"] == node.incomplete


def test_a_reset_whose_first_state_comes_before_its_clock_is_complete_in_its_own_bag(recorder, tmp_path):
    """~/reset: the run's t = 0 state may arrive before the /clock that starts the run (DDS delivers each topic
    on its own reader). That state is the new run's: its bag (bag_run2) holds it and counts it, and the announced
    totals (numbered from the sim's start) minus the messages of the run before give exactly what it holds, with
    nothing lost (a base taken after that state was counted made the new bag 'INCOMPLETE: /joint_states 706 of
    2706' in CI)."""
    node = recorder()
    before, after = 7, 12

    def msgs(k, seq, t_ns, src, order=("/clock", "/joint_states", "/wmm_controller/joint_commands",
                                       "/wmm_controller/internals")):
        for topic in order:
            data = clock(t_ns) if topic == "/clock" else js(t_ns, frame=f"{seq:020d}")
            node.on_message(topic, data, info(src + {"/clock": 0, "/joint_states": 10, "/wmm_controller/internals": 40}.get(topic, 30), seq))

    for k in range(before):
        msgs(k, k + 1, k * DT_NS, 1_000 * (k + 1))
    # the reset: the state of t = 0 (numbered before + 1) is taken before the /clock of t = 0
    msgs(0, before + 1, 0, 1_000 * (before + 1), order=("/joint_states", "/clock", "/wmm_controller/joint_commands",
                                                          "/wmm_controller/internals"))
    assert node.bag.path == tmp_path / "bag_run2"
    for k in range(1, after):
        msgs(k, before + 1 + k, k * DT_NS, 1_000 * (before + 1 + k))
    total = before + after
    end = EndOfRun("lockstep", "finished", (after - 1) * DT_NS, {"/clock": total, "/joint_states": total})
    node.on_message("/diagnostics", end_of_run(end, after * DT_NS), info(10_000_000))
    ctrl = EndOfRun("lockstep", "finished", (after - 1) * DT_NS, {"/wmm_controller/joint_commands": total,
                                                                  "/wmm_controller/internals": total})
    node.on_message("/diagnostics", end_of_run(ctrl, after * DT_NS, CONTROLLER_END_STATUS), info(20_000_000))
    assert node.missing() == {}
    node.finish()
    assert node.incomplete == "", node.incomplete
    custom = read_metadata(tmp_path / "bag_run2")["custom_data"]
    assert json.loads(custom["wmm.lost"]) == {}
    assert json.loads(custom["wmm.published"])["/joint_states"] == after
    second = independent_read(tmp_path / "bag_run2")
    assert [t for t, _ in second["/joint_states"]] == [k * DT_NS for k in range(after)]
    assert [t for t, _ in independent_read(tmp_path / "bag")["/joint_states"]] == [k * DT_NS for k in range(before)]


def test_a_controller_silent_through_a_rogues_burst_is_still_the_one_counted(recorder, tmp_path, monkeypatch):
    """Lockstep, a rogue floods the command topic: while the sim works through its burst the controller is
    silent for over PARTNER_TIMEOUT_S, and the partner moves to the rogue's (busy) track. The announced total
    is the controller's: the recorder counts the writer whose numbering reached it, so nothing is lost (the
    partner's count made test_rogue's bag 'INCOMPLETE: /wmm_controller/joint_commands 3400 of 6000')."""
    import types

    from wmm_control.bag import recorder_node

    now = [0.0]
    monkeypatch.setattr(recorder_node, "time", types.SimpleNamespace(
        monotonic=lambda: now[0], time_ns=recorder_node.time.time_ns))
    node = recorder()
    steps, burst_at, rogue = 40, 15, 0
    for k in range(steps):
        src = 1_000_000 * (k + 1)
        node.on_message("/clock", clock(k * DT_NS), info(src, k + 1))
        node.on_message("/joint_states", js(k * DT_NS), info(src + 10, k + 1))
        if k == burst_at:  # the burst: the controller says nothing for 3 s (the sim is busy)
            for _ in range(200):
                rogue += 1
                node.on_message("/wmm_controller/joint_commands", js(k * DT_NS, frame="1"), info(src + 20, rogue))
            now[0] += 3.0
            rogue += 1
            node.on_message("/wmm_controller/joint_commands", js(k * DT_NS, frame="1"), info(src + 25, rogue))
        node.on_message("/wmm_controller/joint_commands", js(k * DT_NS, frame=f"{k + 1:020d}"), info(src + 30, k + 1))
        node.on_message("/wmm_controller/internals", js(k * DT_NS), info(src + 40, k + 1))
        now[0] += 0.001
    end = EndOfRun("lockstep", "finished", (steps - 1) * DT_NS, {"/clock": steps, "/joint_states": steps})
    node.on_message("/diagnostics", end_of_run(end, steps * DT_NS), info(100_000_000))
    ctrl = EndOfRun("lockstep", "finished", (steps - 1) * DT_NS, {"/wmm_controller/joint_commands": steps,
                                                                  "/wmm_controller/internals": steps})
    node.on_message("/diagnostics", end_of_run(ctrl, steps * DT_NS, CONTROLLER_END_STATUS), info(200_000_000))
    assert node._tracks["/wmm_controller/joint_commands"].pairings == 2  # (the partner did move to the rogue)
    assert node.missing() == {}
    node.finish()
    assert node.incomplete == "", node.incomplete
    custom = read_metadata(tmp_path / "bag")["custom_data"]
    assert json.loads(custom["wmm.lost"]) == {}
    assert json.loads(custom["wmm.kept"])["/wmm_controller/joint_commands"] == steps
    assert len(independent_read(tmp_path / "bag")["/wmm_controller/joint_commands"]) == steps + rogue
