"""Exact loss accounting of a hand-started realtime stack: sim, reference, controller and recorder each started on
its own (as `ros2 run` would), the recorder not waited for by the sim. At the end of the run the recorder finishes by
itself; per announced stream, ``wmm.lost`` is exactly the announced total minus the messages the bag holds (counted
by the mcap library, not by the recorder), both announcements are in the bag, and the recorder's last log line says
the same. The machine may be loaded: only the accounting is asserted, never how much was recorded."""

from __future__ import annotations

import json
import re

import pytest
from mcap.reader import make_reader
from stack_observer import start_node

from wmm_control.bag.reader import read_metadata

pytestmark = pytest.mark.timeout(300)

CONFIG = "config/default.yaml"
STREAMS = {"/clock", "/joint_states", "/odom", "/wmm_sim/applied", "/wmm_controller/joint_commands",
           "/wmm_controller/internals"}


def _count(bag) -> dict[str, int]:
    with open(next(bag.glob("*.mcap")), "rb") as f:
        counts: dict[str, int] = {}
        for _, channel, _ in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def test_a_hand_started_realtime_stack_is_accounted_exactly(tmp_path, private_domain):
    logs, bag = tmp_path / "logs", tmp_path / "bag"
    logs.mkdir()
    recorder = start_node("recorder_node", CONFIG, logs, f"output:={bag}")
    nodes = [start_node("reference_node", CONFIG, logs),
             start_node("controller_node", CONFIG, logs, "mode:=realtime")]
    sim = start_node("sim_node", CONFIG, logs, "mode:=realtime", "duration:=2.0")
    try:
        assert sim.wait(180.0) and sim.returncode == 0, sim.tail()
        assert recorder.wait(120.0) and recorder.returncode == 0, recorder.tail()
    finally:
        for node in (sim, *nodes, recorder):
            node.stop(grace_s=5.0)
    custom = read_metadata(bag)["custom_data"]
    published, lost = json.loads(custom["wmm.published"]), json.loads(custom["wmm.lost"])
    assert set(published) == STREAMS, published  # the sim's and the controller's totals both came
    assert published["/clock"] == 2000
    counts = _count(bag)
    for topic in STREAMS:
        assert lost.get(topic, 0) == published[topic] - counts.get(topic, 0), (topic, lost, published, counts)
    end = json.loads(custom["wmm.end_of_run"])
    assert end["controller_published"] and end["steps_per_s"] > 0 and end["nominal_steps_per_s"] == 1000.0
    last = [ln for ln in recorder.log.read_text().splitlines() if "wrote" in ln][-1]
    if lost:
        for topic, n in lost.items():
            assert re.search(rf"{re.escape(topic)} {n}\b", last), (topic, n, last)
        assert "INCOMPLETE" in last
    else:
        assert "every message recorded" in last, last
