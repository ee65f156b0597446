"""A bag that holds two runs (a recorder from before "one run per bag" kept recording through a ~/reset): `wmm
analyze` does not mix them silently — one integrity line and exit 4 (docs/design.md, "Exit codes").

The bag is the committed sample's messages, and again its first 300 states with other positions at the same
stamps (a reset: the same sim times, another state), written with the repo's BagWriter.
"""

from __future__ import annotations

from pathlib import Path

from partial_bags import read_recording
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from wmm_control.bag.writer import BagWriter
from wmm_control.cli import main as wmm
from wmm_control.exits import INTEGRITY

SAMPLE = Path("bags/sample_paper_fig5_9_2s/bag")


def _mixed_bag(path: Path, again: int) -> None:
    rec = read_recording(SAMPLE)
    w = BagWriter(path, min_free_mb=0.0)
    conns = {}
    for topic, msgtype, qos, _, _ in rec.messages:
        if topic not in conns:
            conns[topic] = w.add_topic(topic, msgtype, offered_qos=qos)
    for key, value in rec.custom.items():
        w.set_custom_data(key, value)
    for topic, _, _, t_ns, raw in rec.messages:
        w.write(conns[topic], t_ns, raw)
    n = 0
    for topic, _, _, t_ns, raw in rec.messages:
        if topic == "/joint_states" and n < again:
            msg = deserialize_message(raw, JointState)
            msg.position = [p + 0.5 for p in msg.position]  # the second run's state at the same sim time
            w.write(conns[topic], t_ns, serialize_message(msg))
            n += 1
    w.close()


def test_a_bag_holding_two_runs_is_an_integrity_failure(tmp_path, capsys):
    bag = tmp_path / "mixed"
    _mixed_bag(bag, again=300)
    code = wmm(["analyze", str(bag), "--out", str(tmp_path / "out"), "--no-figures"])
    err = capsys.readouterr().err
    assert code == INTEGRITY, err
    assert "more than one run: 300 state stamps carry two different states" in err
    assert (tmp_path / "out" / "metrics.json").is_file()  # written all the same, as for a takeover


def test_the_sample_itself_holds_one_run(tmp_path, capsys):
    code = wmm(["analyze", str(SAMPLE.parent), "--out", str(tmp_path / "out"), "--no-figures"])
    assert code == 0, capsys.readouterr().err
