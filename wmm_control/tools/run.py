"""`wmm run`: the headless closed loop of one scenario → DIR/metrics.json and DIR/timeseries.npz.

Exit codes: 0 = run and written; 2 = the scenario or --out is unusable (one line on stderr, checked before the
run: nothing runs, nothing is written); 3 = run and written, but the run diverged (metrics.json ``diverged``;
one line on stderr says why).
"""

from __future__ import annotations

import argparse
import json
import sys

from wmm_control.outputs import check_out_dir
from wmm_control.runner import build_experiment, run, save
from wmm_control.scenario import load_scenario
from wmm_control.tools import scenario_overrides

__all__ = ["add_arguments", "main", "DIVERGED_EXIT"]

DIVERGED_EXIT = 3  # the exit code of `wmm run` and `wmm analyze` for a diverged run


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of `wmm run`."""
    p.add_argument("--config", required=True, help="scenario (ROS 2 params file), e.g. config/paper_fig5_9.yaml")
    p.add_argument("--plant", choices=("ideal", "mujoco"), help="override wmm_sim.plant")
    p.add_argument("--controller", choices=("neural_ppf", "passivity_arc"), help="override wmm_controller.controller")
    p.add_argument("--duration", type=float, help="simulated seconds (default: wmm_sim.duration)")
    p.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                   help="override one parameter, e.g. controller.gains.kp=[60.0,60.0,50.0,50.0] (repeatable)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: when stderr is a terminal)")


def diverged_line(command: str, metrics: dict, metrics_path) -> str:
    """The one stderr line of a diverged run."""
    why = metrics.get("diverged_reason", "?")
    return f"wmm {command}: the run diverged: {why}; metrics.json written ({metrics_path})"


def main(args: argparse.Namespace) -> int:
    """Run and write the results; prints the metrics summary; 3 (with the reason) for a diverged run."""
    out = check_out_dir(args.out, files=("metrics.json", "timeseries.npz"))
    overrides = scenario_overrides(args)
    scn = load_scenario(args.config, overrides)
    exp = build_experiment(scn, duration=args.duration)
    for node in ("controller", "sim"):  # a limit above the robot file's ratings: the plant caps it (one line each)
        note = exp.nominal.desc.torque_rating_note(float(getattr(scn, node)["limits.torque"]))
        if note:
            print(f"wmm run: warning: {node}.{note}", file=sys.stderr)
    ts, metrics = run(exp, progress=args.progress)
    save(out, ts, metrics)
    print(json.dumps({k: metrics[k] for k in ("ppf_violations", "ppf_min_margin", "rms_error_steady",
                                              "max_abs_error_steady", "max_abs_torque", "finite", "law_failures",
                                              "diverged", "realtime_factor")}, indent=None))
    print(f"wrote {out / 'metrics.json'} and {out / 'timeseries.npz'}")
    if metrics["diverged"]:
        print(diverged_line("run", metrics, out / "metrics.json"), file=sys.stderr)
        return DIVERGED_EXIT
    return 0
