#!/usr/bin/env python3
"""Robustness sweep behind the README's default.yaml table: one scenario under conditions it was not tuned for.

    .venv/bin/python tools/robustness_sweep.py --config config/default.yaml --duration 40 [--jobs 2]

Each case is a list of `--set` overrides; every case runs headless (wmm_control.runner) and prints one row.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor

CASES = {
    "nominal": [],
    "payload 2 kg": ["sim.payload.mass=2.0"],
    "payload 5 kg": ["sim.payload.mass=5.0"],
    "centre (1, 1)": ["reference.center=[1.0, 1.0]"],
    "radius 1 m": ["reference.radius=1.0"],
    "radius 3 m": ["reference.radius=3.0"],
    "clockwise": ["reference.omega=-0.2"],
    "pace 0.4 rad/s": ["reference.omega=0.4"],
    "start facing +y": ["sim.q0=[2.0, 0.0, 1.5707963267948966, -0.7853981633974483, -0.7853981633974483]"],
    "start off the circle": ["sim.q0=[1.2, 0.6, -0.5, 0.0, 0.0]"],
    "disturbance x2": ["sim.disturbance.amplitude=0.5", "sim.disturbance.coulomb=1.6"],
    "disturbance x4": ["sim.disturbance.amplitude=1.0", "sim.disturbance.coulomb=3.2"],
    "payload 2 kg + pace 0.4 + dist x2": ["sim.payload.mass=2.0", "reference.omega=0.4",
                                          "sim.disturbance.amplitude=0.5", "sim.disturbance.coulomb=1.6"],
}


def one(args: tuple[str, str, list[str], float]) -> dict:
    """Run one case; a refused configuration is a row too."""
    from wmm_control.errors import WmmError
    from wmm_control.runner import build_experiment, run
    from wmm_control.scenario import load_scenario

    config, name, sets, duration = args
    try:
        _, m = run(build_experiment(load_scenario(config, sets), duration=duration), progress=False)
    except WmmError as err:
        return {"case": name, "error": str(err)}
    keep = ("ppf_violations", "ppf_min_margin", "max_abs_error_steady", "max_abs_torque", "saturation_fraction",
            "finite", "lateral_slip_rms")
    return {"case": name, **{k: m[k] for k in keep if k in m}}


def main() -> None:
    """Run every case and print a JSON line each."""
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--config", default="config/default.yaml")
    p.add_argument("--duration", type=float, default=40.0)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--set", action="append", default=[], help="extra override applied to every case")
    p.add_argument("--only", action="append", default=[], help="run only these cases")
    a = p.parse_args()
    cases = [(a.config, n, a.set + s, a.duration) for n, s in CASES.items() if not a.only or n in a.only]
    with ProcessPoolExecutor(a.jobs) as pool:
        for row in pool.map(one, cases):
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
