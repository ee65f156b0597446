"""20 lockstep demos of 2 s back to back, with one background process busy-looping on a core: every bag holds every
stream of every step, ``wmm.lost`` is ``{}``, and an independent count agrees — the stamps of every message,
decoded by the ``mcap`` library (mcap-ros2-support's own CDR decoder), cover every step k·dt once or more.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from wmm_control.bag.reader import read_metadata

pytestmark = [pytest.mark.timeout(900), pytest.mark.slow]

WMM = str(Path(sys.executable).parent / "wmm")
RUNS = 20
STEPS = 2000  # 2 s at dt = 1 ms
DT_NS = 1_000_000
STAMPED = ("/joint_states", "/odom", "/wmm_sim/applied", "/wmm_controller/joint_commands", "/wmm_controller/internals")


def independent_steps(bag: Path) -> dict[str, set[int]]:
    """{topic: set of steps k} of every /clock and stamped message, as the mcap library decodes them."""
    steps: dict[str, set[int]] = {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        for _s, channel, _m, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if channel.topic == "/clock":
                t = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
            elif channel.topic in STAMPED:
                t = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            else:
                continue
            assert t % DT_NS == 0, f"{channel.topic}: stamp {t} is not on a step"
            steps.setdefault(channel.topic, set()).add(t // DT_NS)
    return steps


def test_twenty_demos_under_load_lose_nothing(tmp_path, private_domain):
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    failures, walls = [], []
    try:
        for i in range(RUNS):
            out = tmp_path / f"run{i:02d}"
            r = subprocess.run([WMM, "demo", "--duration", "2", "--no-figures", "--out", str(out)],
                               capture_output=True, text=True, timeout=240)
            if r.returncode != 0:
                failures.append(f"run {i}: exit {r.returncode}: {r.stderr.strip()[-400:]}")
                continue
            bag = out / "bag"
            custom = read_metadata(bag)["custom_data"]
            lost = json.loads(custom["wmm.lost"])
            steps = independent_steps(bag)
            missing = {t: STEPS - len(steps.get(t, set()) & set(range(STEPS))) for t in ("/clock", *STAMPED)}
            missing = {t: n for t, n in missing.items() if n}
            if lost or missing:
                failures.append(f"run {i}: wmm.lost {lost}, missing by the independent count {missing}")
            end = json.loads(custom["wmm.end_of_run"])
            pub = end["published"]  # (a re-offered state is published again: at least one per step)
            assert set(pub) == {"/clock", "/joint_states", "/odom", "/wmm_sim/applied"} and pub["/clock"] == STEPS
            assert end["missing"] == "" and pub["/wmm_sim/applied"] == STEPS  # (exactly one record per step)
            assert pub["/joint_states"] == pub["/odom"] >= STEPS
            walls.append(float(custom["wmm.wall_s"]))
    finally:
        busy.kill()
        busy.wait()
    print(f"\n{RUNS} demos under load: wall per 2 s run {min(walls):.2f}–{max(walls):.2f} s; failures {len(failures)}")
    assert not failures, "\n".join(failures)
