"""Which samples of a run become frames, and what each frame shows besides the robot.

A :class:`Clip` is a run (:class:`~wmm_control.bag.analysis.Run`: a bag or a `wmm run` folder) cut to the frames
of a video: frame i shows sim time t_i = start + i · speed / fps [s], drawn from the last row with t ≤ t_i; the
last frame is the span's last row, so the frames cover every row of [start, end]. Per frame it carries the PPF
margin of that row and the least margin from the clip's start up to it, both the ``ppf_min_margin`` of
:func:`wmm_control.metrics.compute_metrics` over those rows (over the whole run the latter is metrics.json's
``ppf_min_margin``), and, for the whole clip, the reference path of P_R (the whole circle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wmm_control.bag.analysis import Run
from wmm_control.metrics import compute_metrics
from wmm_control.render.errors import RenderError

__all__ = ["Clip", "make_clip", "ppf_margin", "reference_path"]

REFERENCE_POINTS = 361  # points of the drawn reference path (at most)
_MARGIN_KEYS = ("t", "e", "mu", "tau", "tau_cmd")  # what compute_metrics reads for the margin


@dataclass(frozen=True)
class Clip:
    """The frames of a run (module docstring).

    Attributes
    ----------
    run:
        The run, as :func:`~wmm_control.bag.analysis.load_run` read it.
    rows:
        Row of the time series each frame shows (non-decreasing).
    times:
        Sim time of each frame's row [s].
    margin, margin_min:
        PPF margin of each frame's row, and the least one over the rows from the clip's first to it (0.5 =
        centred in the envelope, ≤ 0 = outside).
    reference:
        (K, 2) the reference P_R,d (one turn of the circle) [m], world (= odom) frame.
    fps, speed:
        Frames per second of the video, and sim seconds per video second.
    """

    run: Run
    rows: np.ndarray
    times: np.ndarray
    margin: np.ndarray
    margin_min: np.ndarray
    reference: np.ndarray
    fps: float
    speed: float

    def __len__(self) -> int:
        return len(self.rows)


def ppf_margin(run: Run, rows: slice | np.ndarray) -> float:
    """metrics.json's ``ppf_min_margin`` over the given rows of ``run``'s time series (computed by
    :func:`~wmm_control.metrics.compute_metrics` itself, with the scenario's a, b)."""
    ctl = run.scenario.controller
    ts = {k: run.ts[k][rows] for k in _MARGIN_KEYS if k in run.ts}
    m = compute_metrics(ts, a=ctl["ppf.a"], b=ctl["ppf.b"], tau_max=math.inf, scenario=run.name,
                        controller=str(ctl["controller"]), plant="", outputs=list(run.outputs),
                        actuators=list(run.actuators), wall_s=None)
    return float(m["ppf_min_margin"])


def reference_path(run: Run, t_end: float) -> np.ndarray:
    """(K, 2) the scenario's reference for P_R [m]: the whole circle (one turn from t = 0: 2π/|ω|, one period of
    the figure-eight too), whatever part of it the run covers; a polyline or waypoints up to their last point; a
    reference that does not turn (ω = 0) over [0, max(duration, t_end)]."""
    from wmm_control.model.loaded import load_robot
    from wmm_control.reference import make_trajectory

    scn = run.scenario
    desc = load_robot(scn.sim["model.description"], share=run.robot).description
    traj = make_trajectory(scn.reference, desc.p - 2 - desc.n, desc.n)
    omega = abs(float(scn.reference.get("omega", 0.0)))
    span = 2 * math.pi / omega if omega > 0 else max(float(scn.sim["duration"]), t_end)  # a circle: one turn
    span = getattr(getattr(traj, "base", traj), "end_s", span)  # polyline, waypoints (under an arm path too)
    return np.array([traj.sample(float(t))[0][:2] for t in np.linspace(0.0, span, REFERENCE_POINTS)])


def make_clip(run: Run, *, fps: float, speed: float = 1.0, start: float | None = None,
              end: float | None = None) -> Clip:
    """The frames of ``run`` from sim time ``start`` to ``end`` [s] (default: its first and last row) at ``fps``
    frames per video second, ``speed`` sim seconds per video second. RenderError when the span holds no row."""
    t = np.asarray(run.ts["t"], dtype=float)
    if len(t) == 0:
        raise RenderError(f"{run.path}: the run has no samples to render")
    if not (fps > 0 and speed > 0):
        raise RenderError(f"--fps and --speed: expected > 0, got {fps:g} and {speed:g}")
    t0 = float(t[0]) if start is None else float(start)
    t1 = float(t[-1]) if end is None else min(float(end), float(t[-1]))
    if t0 > t[-1] or t1 < t[0] or t1 < t0:
        raise RenderError(f"--start {t0:g} s / --end {t1:g} s: expected a span inside the run's "
                          f"{t[0]:g} … {t[-1]:g} s, with start ≤ end")
    first = int(np.searchsorted(t, t0, side="left"))
    last = int(np.searchsorted(t, t1, side="right")) - 1
    if last < first:
        raise RenderError(f"--start {t0:g} s / --end {t1:g} s: no sample of the run in that span")
    n = int(math.floor((t1 - t0) * fps / speed + 1e-9)) + 1
    rows = np.searchsorted(t, t0 + np.arange(n) * speed / fps, side="right") - 1
    rows = np.clip(rows, first, last)
    if rows[-1] != last:
        rows = np.append(rows, last)
    margin = np.array([ppf_margin(run, slice(k, k + 1)) for k in rows])
    # the least margin so far: per frame over the rows since the previous frame's (none when it shows the same)
    lows = np.concatenate(([first], rows[:-1] + 1))
    chunks = np.array([ppf_margin(run, slice(lo, hi + 1)) if hi >= lo else math.inf for lo, hi in zip(lows, rows)])
    return Clip(run, rows, t[rows], margin, np.fmin.accumulate(chunks), reference_path(run, float(t[-1])),
                float(fps), float(speed))
