"""metrics.json (one schema for `wmm run` and `wmm analyze`) from the per-step time series.

- ppf_violations: samples with e_j outside the open envelope (−a_j μ_j, b_j μ_j) for any j;
- ppf_min_margin: min over t, j of min(b_j μ_j − e_j, e_j + a_j μ_j) / ((a_j + b_j) μ_j) (0.5 = centred);
- rms_error_transient: t < 10 s; rms_error_steady / max_abs_error_steady: the last 25 % of the run;
- saturation_fraction: fraction of steps in which at least one commanded torque exceeded its limit.

A statistic over an empty selection (a run shorter than four steps has no steady part) is NaN, never an error.
The keys a bag adds (what the loop did: ``law_ticks``, ``zero_effort_ticks``, …) are
:mod:`wmm_control.bag.reader`'s.
"""

from __future__ import annotations

import numpy as np

__all__ = ["compute_metrics", "TRANSIENT_S"]

TRANSIENT_S = 10.0


def _rms(x: np.ndarray) -> list[float]:
    return np.sqrt(np.mean(x**2, axis=0)).tolist() if len(x) else [float("nan")] * x.shape[1]


def _max_abs(x: np.ndarray) -> list[float]:
    return np.max(np.abs(x), axis=0).tolist() if len(x) else [float("nan")] * x.shape[1]


def compute_metrics(ts: dict, *, a, b, tau_max: float, scenario: str, controller: str, plant: str,
                    outputs: list[str], actuators: list[str], wall_s: float, extra: dict | None = None,
                    dt: float | None = None, duration: float | None = None) -> dict:
    """The metrics dict for time series ``ts`` (keys t, e, mu, tau, tau_cmd).

    ``dt`` (the row period [s]) and ``duration`` (the span the rows cover [s]) default to t[1] − t[0] and
    steps × dt (rows one control step apart, as `wmm run` writes them); a bag gives its own (states at the
    sim's publishing rate, some of them missing).
    """
    t, e, mu, tau = ts["t"], ts["e"], ts["mu"], ts["tau"]
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n = len(t)
    if dt is None:
        dt = float(t[1] - t[0]) if n > 1 else 0.0
    duration = float(n * dt) if duration is None else float(duration)
    finite = bool(all(np.all(np.isfinite(ts[k])) for k in ("e", "tau", "q", "v")))
    upper, lower = b * mu - e, e + a * mu
    inside = (upper > 0) & (lower > 0)
    margin = np.minimum(upper, lower) / ((a + b) * mu)
    steady = t >= t[0] + 0.75 * duration if n else t
    transient = t < t[0] + TRANSIENT_S
    tau_cmd = ts.get("tau_cmd", tau)
    m = {
        "scenario": scenario,
        "controller": controller,
        "plant": plant,
        "duration_s": duration,
        "dt_s": float(dt),
        "steps": int(n),
        "outputs": list(outputs),
        "actuators": list(actuators),
        "ppf_violations": int(np.sum(~np.all(inside, axis=1))),
        "ppf_min_margin": float(np.min(margin)) if n else float("nan"),
        "rms_error": _rms(e),
        "rms_error_transient": _rms(e[transient]),
        "rms_error_steady": _rms(e[steady]),
        "max_abs_error_steady": _max_abs(e[steady]) if n else [],
        "max_abs_torque": np.max(np.abs(tau), axis=0).tolist() if n else [],
        "saturation_fraction": float(np.mean(np.any(np.abs(tau_cmd) > tau_max * (1 + 1e-12), axis=1))) if n else 0.0,
        "finite": finite,
        "wall_s": float(wall_s),
        "realtime_factor": float(duration / wall_s) if wall_s > 0 else float("inf"),
    }
    if extra:
        m.update(extra)
    return m
