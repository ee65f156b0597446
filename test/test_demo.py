"""`wmm demo`: the four node processes over DDS, recorded and analysed; and Ctrl-C leaves a valid bag."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from wmm_control.runner import build_experiment, run
from wmm_control.scenario import load_scenario

pytestmark = pytest.mark.timeout(180)

WMM = str(Path(sys.executable).parent / "wmm")
CONFIG = "config/paper_fig5_9.yaml"
STREAMS = ("/clock", "/joint_states", "/odom", "/reference", "/wmm_controller/commands",
           "/wmm_controller/internals")


def _processes_mentioning(text: str) -> list[int]:
    """pids whose command line contains ``text`` (the demo's params file path is unique to the run)."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if text in (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"):
                    pids.append(int(d.name))
            except OSError:
                pass
    return pids


def test_demo_end_to_end_equals_the_headless_run(tmp_path):
    """0.5 s of the paper scenario through sim, reference, controller and recorder processes: the bag holds
    the six streams (one command per state) and opens in rosbags; metrics.json from the bag equals `wmm run`
    of the same scenario to 1e-6 (except wall time); the figures are written; no process is left over."""
    out = tmp_path / "demo"
    res = subprocess.run([WMM, "demo", "--config", CONFIG, "--duration", "0.5", "--out", str(out)],
                         capture_output=True, text=True, timeout=170)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "one command per state" in res.stdout
    with AnyReader([out / "bag"]) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
    assert set(STREAMS) <= set(counts)
    for topic in ("/clock", "/joint_states", "/odom", "/wmm_controller/commands", "/wmm_controller/internals"):
        assert counts[topic] == 500, (topic, counts)
    got = json.loads((out / "metrics.json").read_text())
    _, ref = run(build_experiment(load_scenario(CONFIG, ["sim.duration=0.5"])), progress=False)
    for key, val in ref.items():
        if key in ("wall_s", "realtime_factor"):
            continue
        if isinstance(val, (str, bool)) or (isinstance(val, list) and val and isinstance(val[0], str)):
            assert got[key] == val, key
        else:
            assert np.allclose(got[key], val, rtol=1e-6, atol=1e-12), key
    assert sorted(p.name for p in (out / "figures").iterdir()) == sorted(
        ["fig5_xy.png", "fig6_errors.png", "fig7_transformed_errors.png", "fig8_torques.png", "fig9_adaptation.png"])
    assert _processes_mentioning(str(out / "params.yaml")) == []


def test_demo_ctrl_c_stops_everything_and_leaves_a_valid_bag(tmp_path):
    """SIGINT to `wmm demo` in the middle of a long run: exit 130, every node process gone, and the bag is
    complete (metadata.yaml written, rosbags opens it, states recorded)."""
    out = tmp_path / "demo"
    demo = subprocess.Popen([WMM, "demo", "--config", CONFIG, "--duration", "600", "--out", str(out),
                             "--no-figures"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        t_end = time.monotonic() + 60
        log = out / "logs" / "sim_node.log"
        while time.monotonic() < t_end and "starting the" not in (log.read_text() if log.exists() else ""):
            time.sleep(0.2)
        time.sleep(1.5)
        assert demo.poll() is None
        demo.send_signal(signal.SIGINT)
        assert demo.wait(60) == 130, demo.stdout.read()
    finally:
        if demo.poll() is None:
            demo.kill()
    assert _processes_mentioning(str(out / "params.yaml")) == []
    assert (out / "bag" / "metadata.yaml").is_file()
    with AnyReader([out / "bag"]) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        n = sum(1 for _ in r.messages(connections=[c for c in r.connections if c.topic == "/joint_states"]))
    assert counts["/joint_states"] == n > 0
    assert abs(counts["/wmm_controller/commands"] - n) <= 2
    assert not os.path.exists(out / "metrics.json")  # interrupted: not analysed
