"""Each shape of docs/trajectories.md tracked by config/default.yaml's controller, headless, on both plants:
the numbers for the docs' table and one figure per shape (docs/figures/shape_<name>.png: the platform point
x_R, y_R against the desired path on MuJoCo, and the arm joints' errors in their envelopes).

    .venv/bin/python tools/shape_figures.py [--duration S] [--out docs/figures]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from wmm_control.runner import build_experiment, run  # noqa: E402
from wmm_control.scenario import load_scenario  # noqa: E402

SHAPES = {"circle": "config/default.yaml", **{p.stem.removeprefix("shape_"): str(p)
                                               for p in sorted(Path("config").glob("shape_*.yaml"))}}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=None, help="sim seconds (default: each file's, 60 s)")
    ap.add_argument("--out", default="docs/figures")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = {}
    for name, cfg in SHAPES.items():
        rows[name] = {}
        for plant in ("ideal", "mujoco"):
            scn = load_scenario(cfg, [f"sim.plant={plant}"])
            ts, m = run(build_experiment(scn, duration=args.duration), progress=False)
            rows[name][plant] = {"ppf_violations": m["ppf_violations"], "ppf_min_margin": round(m["ppf_min_margin"], 3),
                                 "rms_error_steady": [round(x, 4) for x in m["rms_error_steady"]],
                                 "duration_s": m["duration_s"]}
            print(name, plant, json.dumps(rows[name][plant]), flush=True)
        fig, (ax, bx) = plt.subplots(1, 2, figsize=(9.0, 3.6))
        ax.plot(ts["y_d"][:, 0], ts["y_d"][:, 1], "k--", lw=1.0, label="y_d")
        ax.plot(ts["y"][:, 0], ts["y"][:, 1], color="tab:red", lw=1.0, label="y (MuJoCo)")
        ax.set_aspect("equal")
        ax.set_xlabel("x_R [m]")
        ax.set_ylabel("y_R [m]")
        ax.legend(fontsize=7)
        ax.grid(True, alpha=0.3)
        t, e, mu = ts["t"], ts["e"], ts["mu"]
        for j, c in ((2, "tab:blue"), (3, "tab:orange")):
            bx.plot(t, e[:, j] / mu[:, j], color=c, lw=0.9, label=f"e/μ arm_joint{j - 1}")
        for j, c in ((0, "tab:red"), (1, "tab:green")):
            bx.plot(t, e[:, j] / mu[:, j], color=c, lw=0.9, label=f"e/μ {'x_R' if j == 0 else 'y_R'}")
        a, b = scn.controller["ppf.a"], scn.controller["ppf.b"]
        bx.axhline(max(b), color="k", lw=0.6)
        bx.axhline(-max(a), color="k", lw=0.6)
        bx.set_xlabel("t [s]")
        bx.set_ylabel("ê = e/μ (bounds ±a, b of (17))")
        bx.legend(fontsize=6, ncol=2)
        bx.grid(True, alpha=0.3)
        mj = rows[name]["mujoco"]
        fig.suptitle(f"{name} ({cfg}): MuJoCo {mj['ppf_violations']} violations, min margin {mj['ppf_min_margin']}",
                     fontsize=9)
        fig.tight_layout()
        fig.savefig(out / f"shape_{name}.png", dpi=70)
        plt.close(fig)
    (out / "shapes.json").write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
