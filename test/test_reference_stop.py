"""The reference node stopped (SIGSTOP) for 3 s of a realtime run costs nothing (issue 26): the controller holds
a 10 s horizon, so it never holds a point nor waits, no state is at zero effort for want of a reference, and
the analysis scores every state. `wmm demo` runs the stack as processes (realtime, default.yaml); the test
stops the demo's reference node by its params file (this test's own folder) and checks the bag that the stop
was real (a gap of ≥ 3 s between two /reference publications). Nothing here depends on the machine's speed:
law coverage (timing) is not asserted (`--min-law-coverage 0`), only what a reference gap would have caused."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

pytestmark = pytest.mark.timeout(240)

WMM = str(Path(sys.executable).parent / "wmm")
STOP_S = 3.0


def _pid_of(params: Path, node: str, timeout_s: float = 60.0) -> int:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        out = subprocess.run(["pgrep", "-f", f"{node} --ros-args --params-file {params}"], capture_output=True,
                             text=True).stdout.split()
        if out:
            return int(out[0])
        time.sleep(0.2)
    raise AssertionError(f"no {node} process for {params}")


def _demo_with_a_stop(tmp_path, node: str, *extra: str) -> tuple[int, Path, str]:
    """`wmm demo` realtime 7 s with ``node`` SIGSTOPped for STOP_S once the run is under way: (exit code, the
    run folder, the demo's output)."""
    out, log = tmp_path / "run", tmp_path / "demo.log"
    with log.open("w") as f:
        proc = subprocess.Popen([WMM, "demo", "--config", "config/default.yaml", "--duration", "7",
                                 "--set", "sim.mode=realtime", "--set", "controller.mode=realtime", "--out", str(out),
                                 "--no-figures", "--no-progress", *extra],
                                stdout=f, stderr=subprocess.STDOUT, env=dict(os.environ), start_new_session=True)
    try:
        pid = _pid_of(out / "params.yaml", node)
        time.sleep(4.0)  # the stack starts; the realtime run is under way (it lasts 7 s)
        os.kill(pid, signal.SIGSTOP)
        time.sleep(STOP_S)
        os.kill(pid, signal.SIGCONT)
        code = proc.wait(180)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(30)
    return code, out, log.read_text()


def test_a_controller_stopped_for_3_s_is_scored_honestly_and_exit_1(tmp_path, private_domain):
    """The law cannot answer while its process is stopped: those states are counted against the run (law
    coverage at most 4/7 of a 7 s run with a 3 s stop, whatever the machine), scored from their state (not the
    last tick's error), and `wmm demo` exits 1 with the coverage line."""
    code, out, text = _demo_with_a_stop(tmp_path, "controller_node")
    m = json.loads((out / "metrics.json").read_text())
    assert code == 1 and "law coverage" in text and "below 0.9" in text, text
    assert m["law_coverage"] < 4.5 / 7 and m["unscored_states"] == 0
    held = m["state_count"] - m["law_ticks"]
    assert held > 2000 and f"the law did not run on" in text and "are scored from their state" in text, text
    assert m["zero_effort_ticks"] > 2000 and m["zero_effort_by_reason"].get("watchdog", 0) > 1000


def test_a_reference_node_stopped_for_3_s_costs_the_realtime_run_nothing(tmp_path, private_domain):
    code, out, text = _demo_with_a_stop(tmp_path, "reference_node", "--min-law-coverage", "0")
    assert code == 0, text
    m = json.loads((out / "metrics.json").read_text())
    assert m["complete"] and m["unscored_states"] == 0 and m["scored_states"] == m["state_count"] > 6000
    events, pubs = {}, []
    with AnyReader([out / "bag"]) as r:
        for c, t, raw in r.messages():
            if c.topic == "/reference":
                pubs.append(t)
            elif c.topic == "/diagnostics":
                for s in r.deserialize(raw, c.msgtype).status:
                    if s.name == "wmm_controller: loop":
                        events = {kv.key: kv.value for kv in s.values}
    gaps = [b - a for a, b in zip(pubs, pubs[1:])]
    assert gaps and max(gaps) >= STOP_S * 1e9, f"the reference node was not stopped: /reference at {pubs}"
    assert "events/reference_hold" not in events and "events/reference_wait" not in events, events
    assert "controller" not in m["zero_effort_by_reason"] or "events/stale_state" in events  # (not the reference)
    assert m["ppf_violations"] == 0
