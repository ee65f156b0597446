"""Bags survive what ends a recording badly, with the nodes as processes: a full disk (a 2 MB tmpfs this test
mounts and removes), and a recorder killed by SIGKILL mid-run, then ``wmm bag repair``. Every bag is opened
with metadata in rosbags and, independently, in the ``mcap`` library, which decodes every message
(mcap-ros2-support: its own CDR decoder, from the schemas in the bag).
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from stack_observer import Observer, start_node
from test_bag_recorder import procs  # noqa: F401 - the fixture (processes stopped at the end)
from wmm_control.bag.reader import read_metadata

pytestmark = pytest.mark.timeout(240)

HERE = Path(__file__).resolve().parent
FAKE = [sys.executable, str(HERE / "bag_fake_stack.py")]
BIN = Path(sys.executable).parent
CONFIG = Path("config/paper_fig5_9.yaml").resolve()
DT_NS = 1_000_000


def open_both(bag: Path) -> tuple[dict, dict]:
    """{topic: count} from rosbags (with metadata.yaml) and {topic: [log times]} from mcap, every message decoded."""
    meta = read_metadata(bag)
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    with AnyReader([bag]) as r:
        got = {}
        for c, _t, raw in r.messages():
            r.deserialize(raw, c.msgtype)
            got[c.topic] = got.get(c.topic, 0) + 1
    assert got == {t: n for t, n in counts.items() if n}
    times: dict[str, list[int]] = {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_summary() is not None  # indexed: a footer, a summary
        for _s, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert decoded is not None
            times.setdefault(channel.topic, []).append(message.log_time)
    assert {t: len(v) for t, v in times.items()} == got
    return got, times


@pytest.fixture
def tmpfs(tmp_path):
    """A 2 MB tmpfs mounted for this test (skipped where mounting is not permitted), unmounted after it."""
    mnt = tmp_path / "tmpfs"
    mnt.mkdir()
    if shutil.which("mount") is None:
        pytest.skip("no mount(8) on this machine: cannot make a full disk")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"mounting a tmpfs is not permitted here ({r.stderr.strip() or r.returncode})")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_full_disk_closes_a_valid_bag_and_exits_non_zero(tmpfs, procs, private_domain):
    """The recorder fills a 2 MB disk: one ERROR line naming the bag and what was not written, exit 1, and a bag
    whose metadata.yaml covers exactly what it holds (rosbags and mcap agree on every count)."""
    bag = tmpfs / "bag"
    rec = subprocess.Popen([str(BIN / "recorder_node"), "--ros-args", "-p", f"output:={bag}", "-p", "scenario:=full",
                            "-p", "param_nodes:=['nobody']", "-p", "min_free_mb:=0.5", "-p", "compression:=none"],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    procs.append(rec)
    for role in (["controller"], ["sim", "--lockstep", "--steps", "20000", "--wait-for", "wmm_recorder"]):
        procs.append(subprocess.Popen(FAKE + role, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    out, _ = rec.communicate(timeout=180)
    assert rec.returncode == 1, out
    errors = [line for line in out.splitlines() if "ERROR" in line]
    assert len(errors) == 1, out
    assert str(bag) in errors[0] and "No space left on device" in errors[0] and "not written:" in errors[0]
    assert "Traceback" not in out
    got, times = open_both(bag)
    assert got["/joint_states"] > 100  # it recorded, up to the full disk
    custom = read_metadata(bag)["custom_data"]
    assert "No space left on device" in custom["wmm.write_error"]
    assert sum(json.loads(custom["wmm.unwritten"]).values()) > 0
    steps = sorted(times["/joint_states"])
    assert steps == [k * DT_NS for k in range(len(steps))]  # what it holds, it holds whole: no gap
    assert not (bag / ".wmm_reserve").exists() and not (bag / "wmm_custom_data.yaml").exists()


def test_recorder_killed_mid_run_then_repaired(tmp_path, private_domain):
    """SIGKILL the recorder of a lockstep stack 2.5 s into the run: no metadata.yaml; `wmm analyze` says to repair
    it; `wmm bag repair` rebuilds a bag that opens in rosbags and mcap, carries the run's parameters, and holds
    every step up to at most 0.5 s of sim time before the moment of the kill."""
    bag = tmp_path / "bag"
    logs = tmp_path / "logs"
    obs = Observer()
    nodes = []
    try:
        nodes.append(start_node("recorder_node", CONFIG, logs, f"output:={bag}", "scenario:=killed",
                                f"scenario_file:={CONFIG}"))
        nodes.append(start_node("controller_node", CONFIG, logs))
        nodes.append(start_node("reference_node", CONFIG, logs))
        nodes.append(start_node("sim_node", CONFIG, logs, "duration:=6.0", "wait_for_subscribers:=['wmm_recorder']"))
        assert obs.spin_until(lambda: obs.sim_ns >= 2_500_000_000, 120.0), "the run did not start"
        nodes[0].proc.send_signal(signal.SIGKILL)
        nodes[0].wait(5.0)
        obs.spin_for(0.05)
        t_kill = obs.sim_ns
    finally:
        for node in reversed(nodes):
            node.stop(grace_s=5.0)
        obs.close()
    assert not (bag / "metadata.yaml").exists()
    wmm = str(BIN / "wmm")
    r = subprocess.run([wmm, "analyze", str(bag), "--out", str(tmp_path / "an")], capture_output=True, text=True)
    assert r.returncode == 2 and "wmm bag repair" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = subprocess.run([wmm, "bag", "repair", str(bag)], capture_output=True, text=True)
    assert r.returncode == 0 and "repaired" in r.stdout, r.stdout + r.stderr
    got, times = open_both(bag)
    custom = read_metadata(bag)["custom_data"]
    # a sample DDS itself lost on the way (a transport drop whose repair came after the writer's history had moved
    # on) is a loss the recorder counted and stored as it happened, never a gap the repair made
    lost = json.loads(custom.get("wmm.lost", "{}"))
    for topic in ("/clock", "/joint_states", "/odom", "/wmm_controller/internals"):
        ks = sorted({t // DT_NS for t in times[topic]})
        assert all(t % DT_NS == 0 for t in times[topic]) and ks[0] == 0
        assert len(set(range(ks[-1] + 1)) - set(ks)) == lost.get(topic, 0), f"{topic}: a gap the recorder did not count"
        assert ks[-1] * DT_NS >= t_kill - 500_000_000, f"{topic}: ends at {ks[-1] * 1e-3:.3f} s, killed at {t_kill * 1e-9:.3f} s"
    assert "repaired" in custom["wmm.repaired"] and custom["wmm.scenario"] == "killed"
    assert "wmm_controller" in custom.get("wmm.params", "")  # stored on the way, before the kill
    r = subprocess.run([wmm, "bag", "repair", str(bag)], capture_output=True, text=True)
    assert r.returncode == 0 and "nothing to repair" in r.stdout
    print(f"\nkilled at sim t = {t_kill * 1e-9:.3f} s; the repaired bag ends at "
          f"{max(times['/joint_states']) * 1e-9:.3f} s ({got['/joint_states']} states)")


def test_repair_refuses_what_is_not_a_bag(tmp_path):
    """`wmm bag repair` on a folder without an MCAP, or a file that is not one: one line, exit 2."""
    wmm = str(BIN / "wmm")
    empty = tmp_path / "empty"
    empty.mkdir()
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "junk.mcap").write_bytes(uuid.uuid4().bytes * 10)
    for path in (empty, tmp_path / "junk", tmp_path / "missing"):
        r = subprocess.run([wmm, "bag", "repair", str(path)], capture_output=True, text=True)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
