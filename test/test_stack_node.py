"""`stack_node`: sim, reference and controller composed in one process, still on DDS topics (what the recorder,
replay and the analysis see). Lockstep: the same run as the three processes and as `wmm run` (1e-6); realtime:
the run completes with the law answering, the recorder's bag is complete and analyses; mismatched modes are one
line, exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from wmm_control.bag.reader import read_metadata

pytestmark = pytest.mark.timeout(300)

BIN = Path(sys.executable).parent
CONFIG = Path("config/paper_fig5_9.yaml").resolve()


def test_composed_lockstep_demo_equals_the_headless_run(tmp_path, private_domain):
    out = tmp_path / "run"
    r = subprocess.run([str(BIN / "wmm"), "demo", "--composed", "--duration", "1", "--no-figures", "--check-headless",
                        "--out", str(out)], capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout[-1500:] + r.stderr[-1500:]
    assert "one command per state" in r.stdout and "headless check: max relative difference" in r.stdout
    assert (out / "logs" / "stack_node.log").is_file() and not (out / "logs" / "controller_node.log").exists()
    info = read_metadata(out / "bag")["custom_data"]
    assert json.loads(info["wmm.lost"]) == {} and json.loads(info["wmm.end_of_run"])["published"]["/clock"] == 1000


def test_composed_realtime_runs_and_records(tmp_path, private_domain):
    out = tmp_path / "rt"
    r = subprocess.run([str(BIN / "wmm"), "demo", "--composed", "--duration", "2", "--no-figures", "--out", str(out),
                        "--set", "sim.mode=realtime", "--set", "controller.mode=realtime"],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout[-1500:] + r.stderr[-1500:]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] and metrics["law_ticks"] > 0 and metrics["finite"]
    assert metrics["state_count"] == 2000


@pytest.mark.parametrize("override,word", [("wmm_sim:mode:=realtime", "mode"), ("wmm_sim:dt:=0.002", "rate_hz")])
def test_stack_node_refuses_mismatched_modes_and_periods(tmp_path, private_domain, override, word):
    """The sim and the controller must agree on the mode and on the control period (dt = 1/rate_hz): one line, exit 2."""
    r = subprocess.run([str(BIN / "stack_node"), "--ros-args", "--params-file", str(CONFIG), "-p", override],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = [line for line in r.stderr.splitlines() if "error" in line]
    assert len(lines) == 1 and word in lines[0] and "Traceback" not in r.stderr
