"""Live goals: a trajectory_msgs/JointTrajectory on the controller's ``~/joint_trajectory`` replaces the
reference at its start time (ROS-free; docs/trajectories.md, "Live goals").

The anchor is ros2_controllers' joint_trajectory_controller: a goal names its joints (here the controller's
outputs: x_R, y_R, …, any order), its points carry ``time_from_start`` relative to ``header.stamp`` (a zero
stamp = now), and a new goal replaces the one held. The rules here, where JTC has none to copy:

- **The switch** happens at t0 = the stamp (or now, for a zero stamp or one at most ``PAST_TOLERANCE_NS`` in
  the past); every point must lie after t0. Unless the first point is at t0 itself (a deliberate jump), the
  goal begins at the reference in force at t0 (its y_d, ẏ_d, ÿ_d: the stream's window, or the goal held
  before), so y_d and ẏ_d are continuous at the switch.
- **Between the points** the window is the quintic Hermite of :class:`~wmm_control.reference.preview.
  PreviewWindow`. Points with velocities and accelerations use them; points with neither get those of a C²
  cubic spline through the positions, clamped to the start's velocity and to rest at the end (the Hermite
  reproduces that spline exactly). Velocities without accelerations (or the reverse) are refused.
- **Precedence**: from t0 the goal is the reference until its last point, then that point is held with zero
  velocity; the reference node's stream takes over again only with a window of a *trajectory* made later
  than the goal's t0 (the reference node says when it made the trajectory its windows sample:
  ``header.frame_id = "trajectory <ns>"``, at start-up and at each accepted parameter change). A later goal
  replaces an earlier one at its own t0.
- **The envelope is re-armed** at every switch (a goal starting, the stream taking over): a new epoch of μ(t)
  (:meth:`~wmm_control.control.ppf.PPF.rearm`) from the first tick at or after t0, whose μ0 is the configured
  one widened so that the error at the switch lies at most half way to the bounds of (17). The paper's
  guarantee holds within each epoch and restarts at each.
- **Refusals** (a reason, the running trajectory untouched): names that are not the outputs, no point,
  non-increasing or malformed times, a point without one value per output, non-finite values, a start in
  the past beyond the tolerance, and a goal whose error at the switch — estimated as the newest state's error
  now plus the jump the goal makes at t0 (none when blended) — would need an envelope wider than
  ``MAX_MU0_SCALE`` × the configured μ0 (no admissible envelope).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmm_control.errors import ConfigError
from wmm_control.protocol import NS, stamp_ok
from wmm_control.reference.preview import PreviewWindow
from wmm_control.wire.trajectory import JointTrajectoryData

__all__ = ["Goal", "GoalReason", "InForce", "ScheduledGoal", "load_schedule", "make_goal", "PAST_TOLERANCE_NS",
           "MAX_MU0_SCALE"]

PAST_TOLERANCE_NS = 100_000_000  # a stamp up to 0.1 s in the past starts the goal now (transport, clock offsets)
MAX_MU0_SCALE = 10.0  # an epoch's μ0 at most this many times the configured μ0, or the goal is refused


class GoalReason:
    """Why a goal was refused (counted as rejected/<reason> on /diagnostics)."""

    WRONG_NAMES = "goal_wrong_names"
    EMPTY = "goal_empty"
    MALFORMED = "goal_malformed"
    NONFINITE = "goal_nonfinite"
    IN_THE_PAST = "goal_in_the_past"
    OUTSIDE_ENVELOPE = "goal_error_outside_envelope"


@dataclass
class Goal:
    """An accepted goal: the reference from t0 (the switch) to its last point, as a window."""

    t0_ns: int
    window: PreviewWindow

    @property
    def end_ns(self) -> int:
        return self.window.end_ns


def _spline_rates(t_s: np.ndarray, Y: np.ndarray, v0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """ẏ, ÿ at the knots of the C² cubic spline through (t_s, Y), ẏ(t_0) = v0 and ẏ(t_end) = 0."""
    from scipy.interpolate import CubicSpline

    cs = CubicSpline(t_s, Y, axis=0, bc_type=((1, v0), (1, np.zeros_like(v0))))
    return cs(t_s, 1), cs(t_s, 2)


def make_goal(data: JointTrajectoryData, outputs: list[str], now_ns: int, in_force, *, y_now=None, ppf=None
              ) -> tuple[Goal | None, str]:
    """The goal a decoded JointTrajectory asks for, or (None, a :class:`GoalReason`).

    ``in_force(t_ns)`` → (y_d, ẏ_d, ÿ_d) of the reference in force at t (the start of a blended goal);
    ``y_now`` (the outputs of the newest state) and ``ppf`` (the law's :class:`~wmm_control.control.ppf.PPF`),
    when given, refuse a goal no admissible envelope holds at its switch."""
    names = list(data.names)
    if sorted(names) != sorted(outputs) or len(names) != len(outputs):
        return None, GoalReason.WRONG_NAMES
    if not data.times:
        return None, GoalReason.EMPTY
    if not stamp_ok(*data.stamp) or not all(stamp_ok(*t) for t in data.times):
        return None, GoalReason.MALFORMED
    p = len(outputs)
    perm = [names.index(o) for o in outputs]
    offsets = [sec * NS + nsec for sec, nsec in data.times]
    if any(b <= a for a, b in zip(offsets, offsets[1:])):
        return None, GoalReason.MALFORMED
    if any(len(y) != p for y in data.positions):
        return None, GoalReason.MALFORMED
    has_v = [len(v) for v in data.velocities]
    has_a = [len(a) for a in data.accelerations]
    both = all(n == p for n in has_v) and all(n == p for n in has_a)
    neither = not any(has_v) and not any(has_a)
    if not (both or neither):
        return None, GoalReason.MALFORMED
    Y = np.array(data.positions, dtype=float).reshape(len(offsets), p)[:, perm]
    if both:
        Yd = np.array(data.velocities, dtype=float).reshape(len(offsets), p)[:, perm]
        Ydd = np.array(data.accelerations, dtype=float).reshape(len(offsets), p)[:, perm]
    if not np.all(np.isfinite(Y)) or (both and not (np.all(np.isfinite(Yd)) and np.all(np.isfinite(Ydd)))):
        return None, GoalReason.NONFINITE
    stamp = data.stamp[0] * NS + data.stamp[1]
    if stamp == 0:
        stamp = now_ns
    if stamp < now_ns - PAST_TOLERANCE_NS:
        return None, GoalReason.IN_THE_PAST
    t0 = max(stamp, now_ns)
    t_pts = [stamp + o for o in offsets]
    if t_pts[0] < t0 or (t_pts[0] == t0 and stamp != t0):
        return None, GoalReason.IN_THE_PAST  # (a point before the switch: it cannot be honoured)
    jump = t_pts[0] == t0
    y0, v0, a0 = (np.asarray(x, dtype=float) for x in in_force(t0))
    if not jump:  # the goal begins at the reference in force at t0
        t_pts = [t0] + t_pts
        Y = np.vstack([y0, Y])
        if both:
            Yd, Ydd = np.vstack([v0, Yd]), np.vstack([a0, Ydd])
    if neither:
        ts = (np.array(t_pts, dtype=np.int64) - t0) * 1e-9
        if len(ts) == 1:
            Yd, Ydd = np.zeros((1, p)), np.zeros((1, p))
        else:
            Yd, Ydd = _spline_rates(ts, Y, v0 if not jump else np.zeros(p))
    if y_now is not None and ppf is not None:
        # the error at the switch, estimated: the error now plus the jump the goal makes at t0 (0 when blended)
        e_switch = np.asarray(y_now, dtype=float) - np.asarray(in_force(now_ns)[0], dtype=float) + (y0 - Y[0])
        mu0 = ppf.epoch_mu0(e_switch)
        if np.any(mu0 > MAX_MU0_SCALE * ppf.packed_mu0_base):
            return None, GoalReason.OUTSIDE_ENVELOPE
    return Goal(t0, PreviewWindow(t_pts, Y, Yd, Ydd)), ""


class InForce:
    """Which reference is in force at t: the newest accepted goal whose t0 has come (until a stream window of a
    trajectory made after that t0 arrives), else the stream (module docstring). Also re-arms the envelope at
    each switch (:meth:`switch`). Used by the controller's loop (stream = the /reference window) and by the
    headless runner (stream = the analytic trajectory), so that both take the same decisions."""

    def __init__(self) -> None:
        self.goals: list[Goal] = []  # accepted, oldest first (a later one replaces an earlier at its t0)
        self.source: object = None  # what was in force at the last tick: None (no tick yet), "stream", a Goal
        self.switches = 0
        self.finished_logged: Goal | None = None

    def accept(self, goal: Goal) -> None:
        self.goals.append(goal)

    def active(self, t_ns: int, stream_made_ns: int | None, *, forget: bool = True) -> Goal | None:
        """The goal in force at t (None: the stream); with ``forget`` (t is now), drops the goals that can no
        longer be (superseded, or yielded to a newer stream trajectory)."""
        live = [g for g in self.goals if g.t0_ns <= t_ns]
        if not live:
            return None
        goal = live[-1]
        if stream_made_ns is not None and stream_made_ns > goal.t0_ns:  # a newer trajectory from the stream
            if forget:
                self.goals = [g for g in self.goals if g.t0_ns > t_ns]
            return None
        if forget:
            self.goals = [g for g in self.goals if g is goal or g.t0_ns > t_ns]
        return goal

    def sample(self, t_ns: int, stream, stream_made_ns: int | None = None, *, forget: bool = True):
        """((y_d, ẏ_d, ÿ_d) or None, source) at t: the goal's (its last point held with zero velocity past its
        end), else ``stream(t_ns)`` (None when the stream does not cover t)."""
        goal = self.active(t_ns, stream_made_ns, forget=forget)
        if goal is None:
            return stream(t_ns), "stream"
        ref = goal.window.sample(t_ns)
        return (ref if ref is not None else goal.window.hold(t_ns)), goal

    def switch(self, source) -> bool:
        """At a tick on ``source``: True when it is not the source of the last tick (not the first tick): the
        caller starts a new epoch of the envelope there (PPF.rearm with PPF.epoch_mu0 of the error)."""
        last, self.source = self.source, source
        if last is None or source is last or (isinstance(last, str) and last == source):
            return False
        self.switches += 1
        return True


@dataclass
class ScheduledGoal:
    """One entry of a goal schedule: sent at ``send_ns`` (sim time), the message's content."""

    send_ns: int
    data: JointTrajectoryData


def _ns(x, what: str) -> int:
    try:
        value = float(x)
    except (TypeError, ValueError):
        raise ConfigError(f"goals: {what}: expected a number of seconds, got {x!r}") from None
    if not np.isfinite(value) or value < 0:
        raise ConfigError(f"goals: {what}: expected a finite time ≥ 0 s, got {x!r}")
    return int(round(value * NS))


def load_schedule(path) -> list[ScheduledGoal]:
    """A goal schedule (YAML: ``goals: [{send_at, stamp, joint_names, points: [{time_from_start, positions,
    velocities?, accelerations?}]}]``, times in s; config/goals/two_goals.yaml) → entries in sending order. The content
    is not judged here (the controller does that, as it does a goal from the wire); a file that is not a
    schedule is a ConfigError."""
    from wmm_control.config_loader import read_data_yaml

    doc = read_data_yaml(path)
    goals = doc.get("goals") if isinstance(doc, dict) else None
    if not isinstance(goals, list):
        raise ConfigError(f"{path}: expected a mapping with a list 'goals'")
    out = []
    for i, g in enumerate(goals):
        if not isinstance(g, dict) or not isinstance(g.get("points"), list) or \
                not isinstance(g.get("joint_names"), list):
            raise ConfigError(f"{path}: goals[{i}]: expected send_at, stamp, joint_names and a list of points")
        pts = g["points"]
        if not all(isinstance(p, dict) for p in pts):
            raise ConfigError(f"{path}: goals[{i}].points: expected mappings")

        def floats(p, key, j):
            vals = p.get(key, [])
            if not isinstance(vals, list) or not all(isinstance(v, (int, float)) for v in vals):
                raise ConfigError(f"{path}: goals[{i}].points[{j}].{key}: expected a list of numbers")
            return np.array(vals, dtype=float)

        stamp = _ns(g.get("stamp", 0.0), f"goals[{i}].stamp")
        times = [divmod(_ns(p.get("time_from_start"), f"goals[{i}].points[{j}].time_from_start"), NS)
                 for j, p in enumerate(pts)]
        data = JointTrajectoryData(divmod(stamp, NS), [str(n) for n in g["joint_names"]], times,
                                   [floats(p, "positions", j) for j, p in enumerate(pts)],
                                   [floats(p, "velocities", j) for j, p in enumerate(pts)],
                                   [floats(p, "accelerations", j) for j, p in enumerate(pts)])
        out.append(ScheduledGoal(_ns(g.get("send_at"), f"goals[{i}].send_at"), data))
    return sorted(out, key=lambda g: g.send_ns)
