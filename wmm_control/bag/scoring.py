"""Every state scored: a bag's tracking error from each state and the reference in force, not from the
controller's last tick (ROS-free).

Where the law ran on a state, its internals are what it saw, and they stay (in lockstep they are `wmm run`'s to
1e-15). Where it did not — a *held* row (:mod:`wmm_control.bag.alignment`: the controller stopped or late, a
stale state answered with zero effort) — the time series used to repeat the last tick's y, y_d, e, μ: a
controller SIGSTOPped for 3 s scored "0 violations" while the robot coasted. Now, for those rows,

- y = h(q) of (10), the controller's output map (its robot file, ``model.theta_d``) at the recorded state;
- y_d = the reference in force at the state's time t: of the recorded /reference windows published at or before
  t (bag time = the sim time of publication), the newest that covers t, else the newest one's nearest end with
  zero velocity (the controller's rule when its window lapses, control/loop.py); before the first window, the
  first; a bag without /reference: the scenario's trajectory (a note says so);
- e = y − y_d, and μ(t) = (μ_k − μ∞) e^{−λ (t − t_k)} + μ∞ from the last tick's μ_k at t_k: (18) continued
  from that tick, exact within an envelope epoch whatever epoch it is (a live goal re-arms the envelope at a
  tick: control.goals), where the configured μ(t) would be wrong after a re-arm;

ε and z are the law's own states and stay held. A row whose state lacks odometry or a joint (q not finite) is
not scored: :func:`rescore` counts it, and the headline says how many states were scored. The recomputation is
checked on rows where the law did run (up to :data:`CHECK_ROWS` of them): it must give the controller's own e
(a note reports any difference above :data:`CHECK_TOL`).
"""

from __future__ import annotations

from bisect import bisect_right

import numpy as np

from wmm_control.control.goals import InForce, make_goal
from wmm_control.model.kinematics import OutputMap
from wmm_control.reference.preview import PreviewWindow

__all__ = ["Reference", "rescore", "law_coverage", "coverage_problem", "CHECK_ROWS", "CHECK_TOL",
           "MIN_LAW_COVERAGE"]

#: `wmm analyze` / `wmm demo` exit 1 below this law coverage (``--min-law-coverage``): a 1 kHz realtime stack of
#: three processes misses ~3 % of its periods on this 2-core machine; a controller stopped for 3 s of a 20 s run
#: leaves 0.85.
MIN_LAW_COVERAGE = 0.9

CHECK_ROWS = 2_000  # rows the law ran on whose e is recomputed as a check (evenly spread)
CHECK_TOL = 1e-9  # [output units] the largest difference between the recomputed and the controller's e


class Reference:
    """The reference in force over a run: recorded windows (publication time [ns], window), or a trajectory;
    and the recorded live goals (arrival time [ns], JointTrajectoryData), taken by the controller's rules
    (control.goals: accepted in arrival order, blended from the reference in force; the envelope check needs
    the controller's state and is not repeated here: a goal it refused for that is taken)."""

    def __init__(self, windows: list[tuple[int, PreviewWindow]], trajectory=None, goals=(), outputs=()):
        self.windows = sorted(windows, key=lambda w: w[0])  # (stable: one publication time keeps the bag's order)
        self._t_pub = [t for t, _ in self.windows]
        self.trajectory = trajectory
        self.in_force = InForce()
        self.goals_taken = 0
        for t_rx, data in sorted(goals, key=lambda g: g[0]):
            goal, _ = make_goal(data, list(outputs), t_rx, lambda t: self._in_force(t))
            if goal is not None:
                self.in_force.accept(goal)
                self.goals_taken += 1

    def _newest(self, t_ns: int) -> int:
        return max(bisect_right(self._t_pub, t_ns) - 1, 0)

    def _stream(self, t_ns: int):
        """(y_d, ẏ_d, ÿ_d) of the stream at t (see the module's rule)."""
        if not self.windows:
            return self.trajectory.sample(t_ns * 1e-9)
        newest = self._newest(t_ns)
        for i in range(newest, -1, -1):
            ref = self.windows[i][1].sample(t_ns)
            if ref is not None:
                return ref
        return self.windows[newest][1].hold(t_ns)

    def _in_force(self, t_ns: int):
        made = self.windows[self._newest(t_ns)][1].made_ns if self.windows else None
        return self.in_force.sample(t_ns, self._stream, made, forget=False)[0]

    def y_d(self, t_ns: int) -> np.ndarray:
        """y_d in force at t."""
        return self._in_force(t_ns)[0]


def continued_envelope(ctl: dict, mu_k: np.ndarray, dt_s: np.ndarray) -> np.ndarray:
    """μ at dt_s after a tick whose μ was mu_k (rows × outputs): (μ_k − μ∞) e^{−λ dt} + μ∞, (18) continued."""
    mu_inf, lam = (np.asarray(ctl[k], dtype=float) for k in ("ppf.mu_inf", "ppf.lambda"))
    return (mu_k - mu_inf) * np.exp(-np.outer(dt_s, lam)) + mu_inf


def rescore(ts: dict, row_ns: np.ndarray, held: np.ndarray, om: OutputMap, ref: Reference, ctl: dict,
            tick_row_ns: np.ndarray) -> dict:
    """Recompute y, y_d, e, μ of the held rows of ``ts`` in place (its ``q`` per row, ``row_ns`` their stamps,
    ``tick_row_ns`` the stamps of the ticks they hold: their ``mu`` is that tick's on entry);
    returns {'scored': rows with a score, 'unscored': held rows without one (q not finite), 'check_rows',
    'check_max_dev': the largest |e_recomputed − e_controller| on the checked ticked rows}."""
    q = ts["q"]
    finite = np.all(np.isfinite(q), axis=1)
    rows = np.flatnonzero(held & finite)
    for r in rows:
        y, y_d = om.h(q[r]), ref.y_d(int(row_ns[r]))
        ts["y"][r], ts["y_d"][r], ts["e"][r] = y, y_d, y - y_d
    if len(rows):
        ts["mu"][rows] = continued_envelope(ctl, ts["mu"][rows], (row_ns[rows] - tick_row_ns[rows]) * 1e-9)
    ticked = np.flatnonzero(~held & finite)
    check = ticked[np.linspace(0, len(ticked) - 1, min(len(ticked), CHECK_ROWS)).astype(int)] if len(ticked) else ticked
    dev = 0.0
    for r in check:
        dev = max(dev, float(np.max(np.abs(om.h(q[r]) - ref.y_d(int(row_ns[r])) - ts["e"][r]))))
    return {"scored": int(np.sum(finite | ~held)), "unscored": int(np.sum(held & ~finite)),
            "check_rows": int(len(check)), "check_max_dev": dev}


def law_coverage(state_ns: np.ndarray, cmd_ns: np.ndarray, cmd_tau: np.ndarray, applied: dict | None = None
                 ) -> tuple[float, int]:
    """(fraction, count) of the states answered by a law tick: a command stamped with the state whose efforts
    are not all zero (an all-zero answer is the controller's stale-state or law-failure answer, not the law's),
    or the sim's record of its step (``applied``: stamp → (source, τ)) saying it applied that state's own
    answer, not all zero (the evidence of a bag that lost the command itself). Commands and steps, not
    internals messages, are counted: ``internals_every > 1`` does not skew it."""
    if not len(state_ns):
        return 0.0, 0
    first = np.searchsorted(cmd_ns, state_ns, side="left")
    last = np.searchsorted(cmd_ns, state_ns, side="right")
    law = np.zeros(len(state_ns), dtype=bool)
    for i in np.flatnonzero(last > first):  # any answer of that stamp not all zero (a re-offer: two answers)
        law[i] = bool(np.any(cmd_tau[first[i]:last[i]] != 0.0))
    for i in np.flatnonzero(~law) if applied else ():
        rec = applied.get(int(state_ns[i]))
        law[i] = rec is not None and rec[0] == "answer" and bool(np.any(rec[1] != 0.0))
    n = int(np.sum(law))
    return n / len(state_ns), n


def coverage_problem(metrics: dict, minimum: float = MIN_LAW_COVERAGE) -> str:
    """One line when the law answered fewer than ``minimum`` of the states ('' otherwise, or for a run that is
    not a bag's)."""
    cov = metrics.get("law_coverage")
    if cov is None or cov >= minimum:
        return ""
    n = metrics.get("state_count", 0)
    return (f"law coverage {cov:.3f} below {minimum:g}: the bag shows a law answer for {round(cov * n)} of {n} states "
            "(the rest: zero effort, a late answer or none; --min-law-coverage sets the threshold)")
