"""`wmm bench --quick`: every part of the benchmark runs and the JSON has the issues' keys (no timing asserted);
the miss definition and the sustainable-rate rule of :mod:`wmm_control.bench.misses` on hand-made recordings."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from wmm_control.bench.misses import period_stats, sustainable_rate_hz
from wmm_control.tools.bench import KEYS

NULLABLE: set[str] = set()  # every key is a number


@pytest.fixture(scope="module")
def quick_bench(tmp_path_factory):
    """One `wmm bench --quick` run for the whole module, from a caller on domain 88: (JSON, completed process)."""
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    env = {**os.environ, "ROS_DOMAIN_ID": "88", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    proc = subprocess.run([sys.executable, "-m", "wmm_control.cli", "bench", "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=230, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(out.read_text()), proc


@pytest.mark.timeout(240)
def test_quick_bench_writes_every_key(quick_bench):
    """The quick bench exits 0 and writes a JSON with the issues' keys (finite, positive rates, ratios that are
    what they say, fractions in [0, 1], none null) plus the machine and the versions."""
    doc, _ = quick_bench
    assert list(doc)[:len(KEYS)] == list(KEYS)
    for key in KEYS:
        if key in NULLABLE and doc[key] is None:
            continue
        assert isinstance(doc[key], float) and math.isfinite(doc[key]), (key, doc[key])
    for key in ("controller_step_us", "headless_realtime_factor", "dds_lockstep_steps_per_s",
                "dds_inprocess_steps_per_s", "dds_pingpong_per_s"):
        assert doc[key] > 0, key
    assert doc["dds_ratio"] == pytest.approx(doc["dds_lockstep_steps_per_s"] / doc["dds_pingpong_per_s"])
    assert doc["dds_ratio_hot"] == pytest.approx(doc["dds_lockstep_steps_per_s"] / doc["dds_pingpong_hot_per_s"])
    det = doc["details"]
    assert [p["executor"] for p in det["pingpong"]] == ["single"]  # the bare rclpy ping-pong (one round: quick) ...
    assert [p["executor"] for p in det["pingpong_hot"]] == ["hot"]  # ... and the one spun as the nodes are
    assert all(r["hot_loop"] for r in det["lockstep_multiprocess"]) and det["lockstep_inprocess"]["hot_loop"]
    assert det["lockstep_multiprocess_plain_executors"]["hot_loop"] is False
    for key in ("realtime_1khz_miss_fraction", "realtime_floor_1khz_miss_fraction",
                "realtime_1khz_loaded_miss_fraction"):
        assert 0.0 <= doc[key] <= 1.0, key
    assert doc["realtime_1khz_jitter_p99_us"] >= 0.0
    assert doc["quick"] is True and doc["machine"]["cores"] >= 1 and doc["machine"]["cpu_model"]
    assert doc["versions"]["numpy"] and doc["versions"]["python"]
    assert det["controller"]["p"] == 4 and det["controller"]["N_h"] == 6


@pytest.mark.timeout(240)
def test_quick_bench_realtime_details(quick_bench):
    """The floor ran with both answering sides, its key is the HotLoop one and the ratio divides by it (one miss
    when it missed none); the sustainable rate is one of the rates tried, the first within 1 %; the loaded run
    had its neighbour; the composed run is the one-process stack at 1 kHz."""
    doc, _ = quick_bench
    det = doc["details"]
    fl = det["realtime_floor_1khz"]
    assert fl["hotloop"]["answering_side"] == "HotLoop" and fl["single"]["answering_side"] == "SingleThreadedExecutor"
    assert doc["realtime_floor_1khz_miss_fraction"] == fl["hotloop"]["miss_fraction"]
    floor = max(fl["hotloop"]["missed"], 1) / fl["hotloop"]["periods"]
    assert doc["realtime_ratio"] == pytest.approx(doc["realtime_1khz_miss_fraction"] / floor)
    tried = det["realtime_sustainable"]
    assert [r["rate_hz"] for r in tried] == [1000.0, 500.0][:len(tried)]
    assert tried[0]["miss_fraction"] == doc["realtime_1khz_miss_fraction"]  # the 1 kHz run is the first rung
    ok = [r["rate_hz"] for r in tried if r["miss_fraction"] <= 0.01]
    assert doc["realtime_sustainable_rate_hz"] == (ok[0] if ok else 0.0)
    assert det["realtime_1khz_loaded"]["busy_neighbour"] is True
    composed = det["realtime_composed_1khz"]
    assert composed["composed"] is True and composed["rate_hz"] == 1000.0 and not composed["busy_neighbour"]
    assert doc["realtime_composed_1khz_miss_fraction"] == composed["miss_fraction"]


@pytest.mark.timeout(240)
def test_quick_bench_output_and_domain(quick_bench):
    """No node [INFO] line on the bench's stdout or stderr; it ran on a domain of its own (not the caller's 88,
    within 1..100) and said which on stderr."""
    doc, proc = quick_bench
    assert "[INFO]" not in proc.stdout and "[INFO]" not in proc.stderr, proc.stderr[-2000:]
    dom = doc["ros_domain_id"]
    assert dom != 88 and 1 <= dom <= 100
    assert f"ROS_DOMAIN_ID={dom} " in proc.stderr and "LOCALHOST" in proc.stderr


def test_period_stats_counts_periods_without_a_new_answer():
    """A recording of 1 kHz steps: after the warm-up, the steps flagged without a new answer are the misses
    (one late answer = one miss), and a step 0.5 ms late shows in the jitter."""
    dt = 1e-3
    wall = np.arange(3000) * dt
    wall[2500:] += 0.5e-3  # one period 1.5 ms, the rest 1 ms
    fresh = np.ones(3000, dtype=bool)
    fresh[[10, 1200, 1201, 2999]] = False  # 10: inside the warm-up, not counted
    st = period_stats(wall, fresh, dt, warmup_s=1.0)
    assert st["periods"] == 2000 and st["missed"] == 3
    assert st["miss_fraction"] == pytest.approx(3 / 2000)
    assert st["jitter_p99_us"] < 1.0  # one outlier of 1999 periods is above the 99th percentile
    assert max(st["miss_fraction_by_second"]) == pytest.approx(2 / 1000)
    with pytest.raises(ValueError, match="warm-up"):
        period_stats(wall[:900], fresh[:900], dt, warmup_s=1.0)


def test_sustainable_rate_is_the_first_rate_within_the_limit():
    """The ladder stops at the first rate whose miss fraction is ≤ 1 %; 0.0 when none is."""
    fractions = {1000.0: 0.05, 500.0: 0.01, 250.0: 0.0, 100.0: 0.0}
    calls = []

    def measure(rate):
        calls.append(rate)
        return {"miss_fraction": fractions[rate]}

    rate, tried = sustainable_rate_hz(measure, (1000.0, 500.0, 250.0, 100.0))
    assert rate == 500.0 and calls == [1000.0, 500.0] and [t["rate_hz"] for t in tried] == calls
    assert sustainable_rate_hz(lambda r: {"miss_fraction": 0.2}, (1000.0, 500.0))[0] == 0.0
