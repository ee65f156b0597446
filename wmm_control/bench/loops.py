"""Headless figures: the controller step alone, and the whole `wmm run` loop (plant, controller, logging).

- :func:`controller_step_us`: the proposed law (52) of a scenario (paper sizes: p = 4, N_h = 6, its x_w),
  fed the states of a short closed-loop run on the exact-model plant (so that the NN, ARC and PPF see
  realistic signals), cycled; the wall time of every ``step`` call after a warm-up.
- :func:`headless_realtime_factor`: :func:`wmm_control.runner.run` of the scenario for some simulated
  seconds; simulated seconds per wall second of the loop (what ``metrics.json``'s realtime_factor says).
"""

from __future__ import annotations

import time

import numpy as np

from wmm_control.runner import build_experiment, run
from wmm_control.scenario import load_scenario

__all__ = ["controller_step_us", "headless_realtime_factor"]


def controller_step_us(config: str, *, steps: int = 12000, warmup: int = 2000, repeats: int = 3,
                       states_s: float = 2.0) -> dict:
    """Median [µs] (and p10/p90/p99) of one ``controller.step`` over ``repeats × steps`` timed calls."""
    scn = load_scenario(config, ["sim.plant=ideal"])
    exp = build_experiment(scn, duration=states_s)
    ts, _ = run(exp, progress=False)
    ctrl, traj = exp.controller, exp.trajectory
    t, q, v = ts["t"], ts["q"], ts["v"]
    refs = [traj.sample(float(tk)) for tk in t]
    n_states = t.size
    clock = time.perf_counter_ns
    samples = []
    for _ in range(repeats):
        ctrl.reset()
        for i in range(warmup):
            k = i % n_states
            ctrl.step(t[k], q[k], v[k], *refs[k])
        lat = np.empty(steps)
        for i in range(steps):
            k = i % n_states
            y_d, yd_dot, yd_ddot = refs[k]
            t0 = clock()
            ctrl.step(t[k], q[k], v[k], y_d, yd_dot, yd_ddot)
            lat[i] = clock() - t0
        samples.append(lat * 1e-3)
    allv = np.concatenate(samples)
    return {"median_us": float(np.median(allv)), "p10_us": float(np.percentile(allv, 10)),
            "p90_us": float(np.percentile(allv, 90)), "p99_us": float(np.percentile(allv, 99)),
            "repeat_medians_us": [float(np.median(s)) for s in samples], "steps": int(allv.size),
            "p": int(ctrl.p), "N_h": int(ctrl.params["nn.hidden"]), "N_i": int(ctrl.inputs.N_i)}


def headless_realtime_factor(config: str, *, plant: str, duration_s: float = 10.0, repeats: int = 3) -> dict:
    """Simulated seconds per wall second of the headless loop (median over repeats)."""
    factors, walls = [], []
    for _ in range(repeats):
        exp = build_experiment(load_scenario(config, [f"sim.plant={plant}"]), duration=duration_s)
        _, metrics = run(exp, progress=False)
        factors.append(float(metrics["realtime_factor"]))
        walls.append(float(metrics["wall_s"]))
    return {"realtime_factor": float(np.median(factors)), "repeats": factors, "wall_s": walls,
            "duration_s": duration_s, "plant": plant, "step_us": float(np.median(walls) / (duration_s * 1e3) * 1e6)}
