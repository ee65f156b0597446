"""`wmm bench --quick`: every part of the benchmark runs and the JSON has the issue's keys (no timing asserted)."""

import json
import math
import subprocess
import sys

import pytest

from wmm_control.tools.bench import KEYS

pytestmark = pytest.mark.timeout(240)


def test_quick_bench_writes_every_key(tmp_path):
    """The quick bench exits 0 and writes a JSON with the issue's keys (finite, positive rates, a ratio that
    is lockstep / ping-pong, fractions in [0, 1]) plus the machine and the versions."""
    out = tmp_path / "bench.json"
    proc = subprocess.run([sys.executable, "-m", "wmm_control.cli", "bench", "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=230)
    assert proc.returncode == 0, proc.stderr[-2000:]
    doc = json.loads(out.read_text())
    assert list(doc)[:len(KEYS)] == list(KEYS)
    for key in KEYS:
        assert isinstance(doc[key], float) and math.isfinite(doc[key]), (key, doc[key])
    for key in ("controller_step_us", "headless_realtime_factor", "dds_lockstep_steps_per_s",
                "dds_inprocess_steps_per_s", "dds_pingpong_per_s"):
        assert doc[key] > 0, key
    assert doc["dds_ratio"] == pytest.approx(doc["dds_lockstep_steps_per_s"] / doc["dds_pingpong_per_s"])
    assert doc["dds_ratio_hot"] == pytest.approx(doc["dds_lockstep_steps_per_s"] / doc["dds_pingpong_hot_per_s"])
    det = doc["details"]
    assert [p["executor"] for p in det["pingpong"]] == ["single"] * 2  # the bare rclpy ping-pong ...
    assert [p["executor"] for p in det["pingpong_hot"]] == ["hot"] * 2  # ... and the one spun as the nodes are
    assert all(r["hot_loop"] for r in det["lockstep_multiprocess"]) and det["lockstep_inprocess"]["hot_loop"]
    assert det["lockstep_multiprocess_plain_executors"]["hot_loop"] is False
    assert 0.0 <= doc["realtime_1khz_miss_fraction"] <= 1.0 and doc["realtime_1khz_jitter_p99_us"] >= 0.0
    assert doc["machine"]["cores"] >= 1 and doc["machine"]["cpu_model"]
    assert doc["versions"]["numpy"] and doc["versions"]["python"]
    assert doc["details"]["controller"]["p"] == 4 and doc["details"]["controller"]["N_h"] == 6
    assert doc["quick"] is True and 1 <= doc["ros_domain_id"] <= 100
