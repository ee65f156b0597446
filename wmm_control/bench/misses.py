"""What a *missed period* is, for every realtime figure of `wmm bench` (the stack's and the floor's).

The pacing side (the realtime sim, or the floor's pacing process) runs a deadline loop of period ``dt`` and
publishes a state at each deadline; the answer to it must arrive before the next deadline. The floor's pacer
takes the answers at each deadline; the sim takes each answer as it arrives and steps ahead on it (the step
from t_k applies the answer to the state of t_k, and the next state waits for its deadline). Either records,
per period, the wall time of its publication and whether its step took at least one new answer (one that
arrived since the step before). Period k is *missed* when no new answer arrived between deadline k − 1 and
deadline k: the step then applies an older command. An answer that arrives one period late counts
as one miss (and the next period takes two); a skipped answer counts as one miss too. The first
``RT_WARMUP_S`` of wall time are left out (start-up). ROS-free.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

__all__ = ["RT_WARMUP_S", "MISS_LIMIT", "period_stats", "cycle_profile", "sustainable_rate_hz"]

RT_WARMUP_S = 1.0  # [s, wall] left out at the start of every realtime recording
MISS_LIMIT = 0.01  # a rate is sustainable when at most this fraction of its periods is missed


def period_stats(wall: np.ndarray, fresh: np.ndarray, dt: float, *, warmup_s: float = RT_WARMUP_S) -> dict:
    """Missed-period fraction and period jitter of one recording.

    Parameters
    ----------
    wall:
        Wall time [s] of every step of the pacing loop (a monotonic clock: perf_counter, monotonic), N.
    fresh:
        Whether step k took a new answer (one that arrived since step k − 1), N booleans.
    dt:
        The loop's period [s].
    warmup_s:
        Wall time [s] left out at the start.

    Returns the miss fraction, the 99th percentile of abs(actual period − dt) [µs], the miss fraction per
    second of wall time, the counts, the mean period and the achieved rate.
    """
    wall, fresh = np.asarray(wall, dtype=float), np.asarray(fresh, dtype=bool)
    if wall.shape != fresh.shape or wall.size < 3:
        raise ValueError(f"period_stats: expected ≥ 3 steps with one flag each, got {wall.size} steps and "
                         f"{fresh.size} flags")
    keep = wall - wall[0] >= warmup_s
    if keep.sum() < 2:
        raise ValueError(f"period_stats: the recording ({wall[-1] - wall[0]:.2f} s) is not longer than the "
                         f"warm-up ({warmup_s} s)")
    periods = np.diff(wall)[keep[1:]]
    missed = ~fresh[keep]
    kept = wall[keep]
    seconds = np.floor(kept - kept[0]).astype(int)
    by_second = [round(float(np.mean(missed[seconds == s])), 4) for s in range(int(seconds.max()) + 1)]
    return {"miss_fraction": float(np.mean(missed)),
            "jitter_p99_us": float(np.percentile(np.abs(periods - dt), 99) * 1e6),
            "miss_fraction_by_second": by_second, "periods": int(keep.sum()), "missed": int(missed.sum()),
            "period_mean_us": float(np.mean(periods) * 1e6),
            "achieved_rate_hz": float((keep.sum() - 1) / (kept[-1] - kept[0])),
            "measured_s": float(kept[-1] - kept[0])}


def _percentiles_us(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)] * 1e6
    if x.size == 0:
        return {"p50": None, "p90": None, "p99": None, "n": 0}
    p50, p90, p99 = np.percentile(x, [50, 90, 99])
    return {"p50": float(p50), "p90": float(p90), "p99": float(p99), "n": int(x.size)}


def cycle_profile(published: np.ndarray, deadline: np.ndarray, taken: np.ndarray, stepped: np.ndarray,
                  fresh: np.ndarray, *, warmup_s: float = RT_WARMUP_S, late_us: float = 150.0) -> dict:
    """Where a realtime sim's period goes, from its own recording (monotonic seconds per step k):
    ``published[k]`` when the state of step k went out, ``deadline[k]`` its deadline, ``taken[k]`` when the
    command step k applied arrived (NaN before any), ``stepped[k]`` when step k (plant and encoding) was done;
    ``fresh`` as for :func:`period_stats`. The first ``warmup_s`` left out. Percentiles (50, 90, 99) [µs] of:

    - ``answer_latency_us``: publication of a state → arrival of the command the next step applied (steps that
      applied a new one): the round trip through the controller;
    - ``step_us``: arrival of that command → the step done (the sim's own part of the cycle);
    - ``lateness_us``: how late each publication was against its deadline.

    A state is published at its deadline only if the cycle (answer latency + step) of the period before
    it fit in dt, so lateness carries over: ``misses_after_late`` is the fraction of missed periods whose
    state went out more than ``late_us`` late.
    """
    published, taken = np.asarray(published, dtype=float), np.asarray(taken, dtype=float)
    stepped, fresh = np.asarray(stepped, dtype=float), np.asarray(fresh, dtype=bool)
    keep = published - published[0] >= warmup_s
    new = keep[1:] & fresh[1:]
    lateness = published - np.asarray(deadline, dtype=float)
    missed = np.flatnonzero(keep & ~fresh)
    missed = missed[missed > 0]
    after_late = float(np.mean(lateness[missed - 1] * 1e6 > late_us)) if missed.size else 0.0
    return {"answer_latency_us": _percentiles_us((taken[1:] - published[:-1])[new]),
            "step_us": _percentiles_us((stepped - taken)[1:][new]),
            "lateness_us": _percentiles_us(lateness[keep]),
            "misses_after_late": after_late}


def sustainable_rate_hz(measure: Callable[[float], dict], rates_hz: Sequence[float], *,
                        limit: float = MISS_LIMIT) -> tuple[float, list[dict]]:
    """The first of ``rates_hz`` (highest first) at which ``measure(rate)["miss_fraction"] <= limit``.

    Returns (that rate, or 0.0 when none of them is; the results of the rates tried, in order, each with
    its ``rate_hz``). Stops at the first sustainable rate.
    """
    tried = []
    for rate in rates_hz:
        result = {"rate_hz": float(rate), **measure(rate)}
        tried.append(result)
        if result["miss_fraction"] <= limit:
            return float(rate), tried
    return 0.0, tried
