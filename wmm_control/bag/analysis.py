"""A run (a bag, or the DIR of `wmm run`) → metrics.json of the `wmm run` schema + the paper's figures.

A bag carries its parameters (``custom_data``), so ``analyze(bag)`` needs nothing else; for a
`wmm run` directory (metrics.json + timeseries.npz) the scenario is the one metrics.json names in config/,
or the one given.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wmm_control.bag.errors import BagError
from wmm_control.bag.figures import comparison_figure, make_figures
from wmm_control.bag.reader import read_bag
from wmm_control.errors import WmmError
from wmm_control.metrics import compute_metrics
from wmm_control.runner import TIMESERIES_KEYS
from wmm_control.scenario import Scenario, load_scenario, resolve_config

__all__ = ["Run", "load_run", "bag_metrics", "analyze", "tau_limit"]


@dataclass
class Run:
    """One run, from wherever it was stored."""

    path: Path
    kind: str  # "bag" | "timeseries"
    name: str
    scenario: Scenario
    ts: dict
    outputs: list[str]
    actuators: list[str]
    metrics: dict
    notes: list[str] = field(default_factory=list)
    counts: dict = field(default_factory=dict)

    @property
    def label(self) -> str:
        """Legend label: controller (scenario)."""
        return f"{self.metrics.get('controller', '?')} ({self.name})"


def tau_limit(scn: Scenario) -> float:
    """min over actuators of min(limits.torque, ctrlrange) — the `tau_max` `wmm run` passes to the metrics."""
    from wmm_control.model.description import load_description

    desc = load_description(scn.sim["model.description"])
    return float(np.min(np.minimum(float(scn.sim["limits.torque"]), np.asarray(desc.ctrl_limit, dtype=float))))


def bag_metrics(run, scn: Scenario) -> dict:
    """metrics.json of a :class:`~wmm_control.bag.reader.BagRun` (the schema and arithmetic of `wmm run`)."""
    ctl, sim = scn.controller, scn.sim
    return compute_metrics(run.ts, a=ctl["ppf.a"], b=ctl["ppf.b"], tau_max=tau_limit(scn), scenario=run.name,
                           controller=ctl["controller"], plant=sim["plant"], outputs=run.outputs,
                           actuators=run.actuators, wall_s=run.wall_s or 0.0, extra=run.extra_metrics or None)


def _scenario(config: str | None, name: str | None, overrides: list[str]) -> Scenario:
    if config:
        return load_scenario(config, overrides)
    if name:
        try:
            return load_scenario(resolve_config(f"{name}.yaml"), overrides)
        except WmmError:
            pass
    raise BagError(f"the scenario {name!r} is not in config/: give it with --config FILE")


def load_run(path: str | Path, *, config: str | None = None, overrides: list[str] = ()) -> Run:
    """A bag folder (metadata.yaml), a `wmm run` folder (timeseries.npz) or a timeseries.npz file."""
    path = Path(path)
    if (path / "metadata.yaml").is_file():
        given = load_scenario(config, list(overrides)) if config else None
        br = read_bag(path, scenario=given, overrides=list(overrides))
        if br.scenario is None:
            raise BagError(f"{path}: the bag carries no parameters (not recorded by wmm_recorder?): "
                           "give the scenario with --config FILE")
        scn = br.scenario  # the recorded parameters, else the given scenario; --set on top
        notes = list(br.notes)
        if any(br.lost.values()):
            notes.append(f"the recorder reported lost messages: {br.lost}")
        return Run(path, "bag", br.name, scn, br.ts, br.outputs, br.actuators, bag_metrics(br, scn), notes,
                   br.counts)
    npz = path / "timeseries.npz" if path.is_dir() else path
    if npz.suffix != ".npz" or not npz.is_file():
        raise BagError(f"{path}: neither a bag (metadata.yaml) nor a `wmm run` result (timeseries.npz)")
    with np.load(npz) as data:
        ts = {k: data[k] for k in data.files}
    missing = [k for k in TIMESERIES_KEYS if k not in ts]
    if missing:
        raise BagError(f"{npz}: not a `wmm run` time series (missing {', '.join(missing)})")
    mfile = npz.with_name("metrics.json")
    metrics = json.loads(mfile.read_text()) if mfile.is_file() else {}
    scn = _scenario(config, metrics.get("scenario"), list(overrides))
    from wmm_control.model.description import load_description

    desc = load_description(scn.controller["model.description"])
    outputs = metrics.get("outputs") or [f"y{j + 1}" for j in range(ts["e"].shape[1])]
    actuators = metrics.get("actuators") or list(desc.actuators)
    if not metrics:
        ctl = scn.controller
        metrics = compute_metrics(ts, a=ctl["ppf.a"], b=ctl["ppf.b"], tau_max=tau_limit(scn), scenario=scn.name,
                                  controller=ctl["controller"], plant=scn.sim["plant"], outputs=outputs,
                                  actuators=actuators, wall_s=0.0)
    return Run(npz.parent, "timeseries", metrics.get("scenario", scn.name), scn, ts, outputs, actuators, metrics)


def analyze(path: str | Path, out: str | Path, *, compare: str | Path | None = None, config: str | None = None,
            overrides: list[str] = (), figures: bool = True) -> tuple[Run, list[Path]]:
    """Write ``out``/metrics.json and ``out``/figures/*.png; returns the run and the figure paths.

    With ``compare`` (a second bag or run), also ``out``/metrics_compare.json and Fig. 10.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    run = load_run(path, config=config, overrides=overrides)
    (out / "metrics.json").write_text(json.dumps(run.metrics, indent=2) + "\n")
    paths: list[Path] = []
    other = load_run(compare, config=None) if compare else None
    if other is not None:
        (out / "metrics_compare.json").write_text(json.dumps(other.metrics, indent=2) + "\n")
    if figures:
        from wmm_control.model.description import load_description

        scn = run.scenario
        desc = load_description(scn.sim["model.description"])
        ctl = scn.controller
        title = f"{run.name}, {run.metrics.get('controller')}, {run.metrics.get('plant')} plant"
        paths = make_figures(run.ts, out / "figures", outputs=run.outputs, actuators=run.actuators, a=ctl["ppf.a"],
                             b=ctl["ppf.b"], desc=desc, tau_max=tau_limit(scn), title=title)
        if other is not None:
            if other.outputs != run.outputs:
                raise BagError(f"--compare: the runs have different outputs ({run.outputs} vs {other.outputs})")
            paths.append(comparison_figure([(run.label, run.ts), (other.label, other.ts)], out / "figures",
                                           outputs=run.outputs, a=ctl["ppf.a"], b=ctl["ppf.b"], title=run.name))
    return run, paths
