"""`wmm bench --out FILE`: the performance figures of the stack as JSON (keys: :data:`KEYS`).

What each figure measures is in :mod:`wmm_control.bench` and docs/performance.md. The DDS parts start node
processes on a ROS domain of this run's own (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), never the user's.
Figures are medians over repeats; the machine's load average is recorded before and after, because on a
shared machine it moves every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

__all__ = ["add_arguments", "main", "KEYS", "run_bench"]

#: The keys of the issue, in order (the JSON has more: details, machine, versions).
KEYS = ("controller_step_us", "headless_realtime_factor", "dds_lockstep_steps_per_s", "dds_inprocess_steps_per_s",
        "dds_pingpong_per_s", "dds_ratio", "realtime_1khz_miss_fraction", "realtime_1khz_jitter_p99_us")

#: (full, --quick) sizes.
SIZES = {
    "controller_steps": (12000, 300), "controller_repeats": (3, 1), "controller_warmup": (2000, 100),
    "headless_s": (10.0, 0.2), "headless_repeats": (3, 1),
    "pingpong_s": (4.0, 0.3), "lockstep_s": (5.0, 0.2), "lockstep_repeats": (2, 1),
    "inprocess_s": (5.0, 0.2), "realtime_s": (21.0, 1.5),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of `wmm bench`."""
    p.add_argument("--out", required=True, help="JSON file to write")
    p.add_argument("--config", default="config/paper_fig5_9.yaml", help="scenario (default: the paper's)")
    p.add_argument("--quick", action="store_true", help="tiny sizes: checks that every part runs (figures meaningless)")
    p.add_argument("--headless-plant", choices=("mujoco", "ideal"), default="mujoco",
                   help="plant of headless_realtime_factor (the ideal plant is measured too)")
    p.add_argument("--dds-plant", choices=("ideal", "mujoco"), default="ideal",
                   help="plant of the DDS runs (default ideal: the figure is about the transport)")


def _private_domain() -> int:
    """A ROS domain for this run: 1..100 from the pid, never the caller's own ROS_DOMAIN_ID."""
    user = os.environ.get("ROS_DOMAIN_ID")
    dom = 1 + os.getpid() % 100
    if user is not None and str(dom) == user.strip():
        dom = 1 + (dom % 100)
    return dom


def run_bench(config: str, *, quick: bool, headless_plant: str = "mujoco", dds_plant: str = "ideal",
              log=print) -> dict:
    """All measurements; returns the JSON document."""
    from wmm_control.bench import dds, loops, machine, pingpong

    size = {k: v[1 if quick else 0] for k, v in SIZES.items()}
    wall0 = time.perf_counter()
    doc: dict = {"machine": machine.machine_info(), "versions": machine.versions(), "config": config,
                 "quick": quick, "ros_domain_id": int(os.environ["ROS_DOMAIN_ID"]), "details": {}}
    det, timing = doc["details"], {}

    def part(name, fn):
        t0 = time.perf_counter()
        log(f"wmm bench: {name} …")
        out = fn()
        timing[name] = round(time.perf_counter() - t0, 2)
        return out

    c = part("controller step", lambda: loops.controller_step_us(
        config, steps=size["controller_steps"], warmup=size["controller_warmup"], repeats=size["controller_repeats"]))
    det["controller"] = c
    doc["controller_step_us"] = c["median_us"]
    for plant in dict.fromkeys((headless_plant, "ideal")):
        h = part(f"headless loop ({plant})", lambda: loops.headless_realtime_factor(
            config, plant=plant, duration_s=size["headless_s"], repeats=size["headless_repeats"]))
        det[f"headless_{plant}"] = h
    doc["headless_realtime_factor"] = det[f"headless_{headless_plant}"]["realtime_factor"]
    doc["headless_realtime_factor_ideal"] = det["headless_ideal"]["realtime_factor"]
    # ping-pongs before and after the lockstep runs (same run, same machine state as far as possible):
    # the bare rclpy one (executor) and the one spun like the node processes (HotLoop)
    def pingpongs():
        return (part("ping-pong (rclpy executor)", lambda: pingpong.pingpong_per_s(size["pingpong_s"])),
                part("ping-pong (hot loop)", lambda: pingpong.pingpong_per_s(size["pingpong_s"], executor="hot")))

    pp = [pingpongs()]
    ls = [part("lockstep, 3 processes", lambda: dds.lockstep_multiprocess(config, duration_s=size["lockstep_s"],
                                                                          plant=dds_plant))
          for _ in range(size["lockstep_repeats"])]
    ls_exec = part("lockstep, 3 processes, plain executors (WMM_HOT_LOOP=0)", lambda: dds.lockstep_multiprocess(
        config, duration_s=size["lockstep_s"], plant=dds_plant, hot_loop=False))
    pp.append(pingpongs())
    ip = part("lockstep, one process", lambda: dds.lockstep_inprocess(config, duration_s=size["inprocess_s"],
                                                                      plant=dds_plant))
    det["pingpong"], det["pingpong_hot"] = [p[0] for p in pp], [p[1] for p in pp]
    det["lockstep_multiprocess"], det["lockstep_inprocess"] = ls, ip
    det["lockstep_multiprocess_plain_executors"] = ls_exec
    import numpy as np

    doc["dds_lockstep_steps_per_s"] = float(np.median([r["steps_per_s"] for r in ls]))
    doc["dds_inprocess_steps_per_s"] = ip["steps_per_s"]
    doc["dds_pingpong_per_s"] = float(np.median([r["per_s"] for r in det["pingpong"]]))
    doc["dds_ratio"] = doc["dds_lockstep_steps_per_s"] / doc["dds_pingpong_per_s"]
    doc["dds_pingpong_hot_per_s"] = float(np.median([r["per_s"] for r in det["pingpong_hot"]]))
    doc["dds_ratio_hot"] = doc["dds_lockstep_steps_per_s"] / doc["dds_pingpong_hot_per_s"]
    rt = part("realtime 1 kHz", lambda: dds.realtime_1khz(config, duration_s=size["realtime_s"], plant=dds_plant))
    det["realtime_1khz"] = rt
    doc["realtime_1khz_miss_fraction"] = rt["miss_fraction"]
    doc["realtime_1khz_jitter_p99_us"] = rt["jitter_p99_us"]
    doc["machine"]["load_average_after"] = machine.load_average()
    det["part_wall_s"] = timing
    doc["bench_wall_s"] = round(time.perf_counter() - wall0, 2)
    # the keys first
    return {**{k: doc[k] for k in KEYS}, **{k: v for k, v in doc.items() if k not in KEYS}}


def main(args: argparse.Namespace) -> int:
    """Measure and write the JSON; prints the issue's keys."""
    os.environ["ROS_DOMAIN_ID"] = str(_private_domain())
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    doc = run_bench(args.config, quick=args.quick, headless_plant=args.headless_plant, dds_plant=args.dds_plant,
                    log=lambda s: print(s, file=sys.stderr, flush=True))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps({k: doc[k] for k in KEYS}, indent=2))
    print(f"wrote {out} ({doc['bench_wall_s']:.0f} s)")
    return 0
