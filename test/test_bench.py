"""`wmm bench --quick`: every part of the benchmark runs and the JSON has the issues' keys (no timing asserted);
the miss definition and the sustainable-rate rule of :mod:`wmm_control.bench.misses` on hand-made recordings."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from wmm_control.bench.misses import cycle_profile, period_stats, sustainable_rate_hz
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
    had its neighbour; the composed run is the one-process stack at 1 kHz; the 1 kHz run carries its cycle profile."""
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
    cycle = det["realtime_1khz"]["cycle"]  # where the period goes, from the sim's own recording
    lat, step = cycle["answer_latency_us"], cycle["step_us"]
    assert lat["n"] > 0 and 0.0 < lat["p50"] <= lat["p90"] <= lat["p99"] and 0.0 < step["p50"] <= step["p99"]
    assert 0.0 <= cycle["misses_after_late"] <= 1.0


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


def test_cycle_profile_splits_the_period_into_answer_latency_step_and_lateness():
    """A 1 kHz recording built from known parts: each state published 20 µs after its deadline, answered 600 µs
    after its publication, stepped 200 µs after the answer; one answer lost (its step at the deadline, late),
    after which the next publication is 400 µs late. The profile gives those parts back, and the miss follows a
    late publication only when it does."""
    dt, n = 1e-3, 3000
    deadline = 5.0 + np.arange(n) * dt
    published = deadline + 20e-6
    published[2001] = deadline[2001] + 400e-6  # the late step after the lost answer
    taken = np.r_[np.nan, published[:-1] + 600e-6]
    stepped = taken + 200e-6
    fresh = np.ones(n, dtype=bool)
    fresh[2001] = False  # no answer to the state of 2000: stepped at the deadline with the older command
    taken[2001], stepped[2001] = taken[2000], deadline[2001] + 380e-6
    prof = cycle_profile(published, deadline, taken, stepped, fresh, warmup_s=1.0)
    assert prof["answer_latency_us"]["p50"] == pytest.approx(600.0) and prof["answer_latency_us"]["n"] == 1999
    assert prof["step_us"]["p50"] == pytest.approx(200.0)
    assert prof["lateness_us"]["p50"] == pytest.approx(20.0) and prof["lateness_us"]["p99"] < 400.0
    assert prof["misses_after_late"] == 0.0  # the miss followed an on-time publication (its answer was lost)
    fresh[2002] = False  # a second miss right after the late publication
    assert cycle_profile(published, deadline, taken, stepped, fresh, warmup_s=1.0)["misses_after_late"] == 0.5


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
