r"""The reference shapes beyond the circle (docs/trajectories.md): P_R,d(t) with exact ẏ_d, ÿ_d.

Every class keeps the :class:`~wmm_control.reference.trajectory.Trajectory` contract: y = [P_R (x, y), the γ¹ / φ
targets, the arm targets] (9); the shape fills the first two rows, the other rows hold constant targets
(:class:`ArmPath` moves the arm rows along a spline instead). The formulas, with θ = ω t + φ_0:

- :class:`FigureEight`, the lemniscate of Gerono: x = c_x + a sin θ, y = c_y + b sin θ cos θ = c_y + (b/2) sin 2θ;
  it crosses itself at the centre (θ = 0, π).
- :class:`Lissajous`: x = c_x + A_x sin(a ω t + δ), y = c_y + A_y sin(b ω t) (δ = φ_0).
- :class:`Polyline`: through P_0 … P_N, segment i from t_i for T_i = |P_{i+1} − P_i| / v (v = mean speed),
  P = P_i + (P_{i+1} − P_i) s(τ), τ = (t − t_i)/T_i, with the quintic s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ (rest to rest:
  s' = s'' = 0 at τ = 0, 1, hence C² across the points; peak speed 15/8 v).
- :class:`Waypoints`: through P_k at t_k, a cubic spline (C²) clamped to zero velocity at both ends
  (scipy's CubicSpline, evaluated from its polynomial coefficients); ÿ_d jumps at t_0 and t_N (bounded).
- :class:`SpeedStep`: the circle with ω(t) = ω + (ω_1 − ω) s((t − t_s)/T_b) during the blend [t_s, t_s + T_b],
  θ(t) = φ_0 + ω t + (ω_1 − ω) F(t), F = 0 before, T_b (2.5τ⁴ − 3τ⁵ + τ⁶) in the blend (∫ s), t − t_s − T_b/2
  after; θ̈ = (ω_1 − ω) s'(τ)/T_b stays bounded.

Polyline, Waypoints and ArmPath hold their first point before their start and their last point after their end
(zero velocity and acceleration). Bad parameters raise a one-line ConfigError naming the parameter.
"""

from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np

from wmm_control.errors import ConfigError

__all__ = ["FigureEight", "Lissajous", "Polyline", "Waypoints", "SpeedStep", "ArmPath", "ClampedSpline", "quintic"]


def quintic(tau: float) -> tuple[float, float, float]:
    """s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and its derivatives s'(τ) = 30τ²(1 − τ)², s''(τ) = 60τ(1 − τ)(1 − 2τ)."""
    u = 1.0 - tau
    return tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau), 30.0 * tau * tau * u * u, 60.0 * tau * u * (u - tau)


def finite(name: str, values, n: int | None = None) -> np.ndarray:
    """values as a float array; ConfigError unless all finite (and n of them, when n is given)."""
    arr = np.asarray(values, dtype=float).ravel()
    if n is not None and arr.size != n:
        raise ConfigError(f"{name}: expected {n} values, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name}: expected finite numbers, got {arr[~np.isfinite(arr)][0]}")
    return arr


def nonnegative(name: str, values, n: int | None = None, strict: bool = False) -> np.ndarray:
    """finite(), and each ≥ 0 (> 0 when strict)."""
    arr = finite(name, values, n)
    bad = arr[arr <= 0] if strict else arr[arr < 0]
    if bad.size:
        raise ConfigError(f"{name}: expected {'> 0' if strict else '≥ 0'}, got {bad[0]}")
    return arr


def number(name: str, value, minimum: float | None = None, strict: bool = False) -> float:
    """One finite number, ≥ minimum (> minimum when strict) when given."""
    x = float(finite(name, [value])[0])
    if minimum is not None and (x < minimum or (strict and x == minimum)):
        raise ConfigError(f"{name}: expected {'>' if strict else '≥'} {minimum}, got {x}")
    return x


def points(name: str, flat, dim: int, n_min: int = 2, layout: str = "flat: x0, y0, x1, y1, …") -> np.ndarray:
    """A flat list x0, y0, x1, y1, … (dim values per point) as (N, dim); at least n_min points."""
    arr = finite(name, flat)
    if dim < 1 or arr.size % dim or arr.size < n_min * dim:
        raise ConfigError(f"{name}: expected at least {n_min} points of {dim} values each ({layout}), got {arr.size} "
                          "values")
    return arr.reshape(-1, dim)


def increasing(name: str, times, n: int) -> np.ndarray:
    """n strictly increasing finite times [s]."""
    arr = finite(name, times)
    if arr.size != n:
        raise ConfigError(f"{name}: expected {n} times (one per point), got {arr.size}")
    for k in np.flatnonzero(np.diff(arr) <= 0):
        raise ConfigError(f"{name}: expected strictly increasing times, got {arr[k + 1]} after {arr[k]}")
    return arr


def stacked(traj, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """traj.sample at each of times (N,), stacked: (N, p) each."""
    out = [traj.sample(float(t)) for t in times]
    return tuple(np.array([o[i] for o in out]) for i in range(3))  # type: ignore[return-value]


class PlanarTrajectory:
    """Base of the shapes: ``_plane(t)`` → x, y, ẋ, ẏ, ẍ, ÿ of P_R; the other outputs hold ``targets``."""

    def __init__(self, targets):
        self.targets = finite("targets", targets)
        self.p = 2 + self.targets.size
        self._y0 = np.concatenate((np.zeros(2), self.targets))
        self._zeros = np.zeros(self.p)

    def _plane(self, t: float) -> tuple[float, float, float, float, float, float]:
        raise NotImplementedError

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """y_d(t), ẏ_d(t), ÿ_d(t) (fresh arrays: callers may keep them)."""
        y, yd, ydd = self._y0.copy(), self._zeros.copy(), self._zeros.copy()
        y[0], y[1], yd[0], yd[1], ydd[0], ydd[1] = self._plane(float(t))
        return y, yd, ydd

    def sample_many(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Stacked samples (N×p each) for a preview window."""
        return stacked(self, times)


class FigureEight(PlanarTrajectory):
    """Lemniscate of Gerono: x = c_x + a sin θ, y = c_y + b sin θ cos θ, θ = ω t + φ_0 (size = [a, b])."""

    def __init__(self, center, size, omega: float, phase0: float, targets):
        super().__init__(targets)
        (self.cx, self.cy), (self.a, self.b) = finite("center", center, 2), nonnegative("size", size, 2)
        self.omega, self.phase0 = number("omega", omega), number("phase0", phase0)

    def _plane(self, t):
        w, a, b = self.omega, self.a, self.b
        th = w * t + self.phase0
        s, c, s2, c2 = math.sin(th), math.cos(th), math.sin(2.0 * th), math.cos(2.0 * th)
        # y = c_y + (b/2) sin 2θ: ẏ = b ω cos 2θ, ÿ = −2 b ω² sin 2θ
        return (self.cx + a * s, self.cy + 0.5 * b * s2, a * w * c, b * w * c2, -a * w * w * s, -2.0 * b * w * w * s2)


class Lissajous(PlanarTrajectory):
    """x = c_x + A_x sin(a ω t + δ), y = c_y + A_y sin(b ω t) (size = [A_x, A_y], frequencies = [a, b])."""

    def __init__(self, center, size, frequencies, omega: float, delta: float, targets):
        super().__init__(targets)
        (self.cx, self.cy), (self.ax, self.ay) = finite("center", center, 2), nonnegative("size", size, 2)
        (fa, fb), w = nonnegative("frequencies", frequencies, 2, strict=True).tolist(), number("omega", omega)
        self.wx, self.wy, self.delta = fa * w, fb * w, number("phase0", delta)

    def _plane(self, t):
        wx, wy, ax, ay = self.wx, self.wy, self.ax, self.ay
        sx, cx = math.sin(wx * t + self.delta), math.cos(wx * t + self.delta)
        sy, cy = math.sin(wy * t), math.cos(wy * t)
        return (self.cx + ax * sx, self.cy + ay * sy, ax * wx * cx, ay * wy * cy, -ax * wx * wx * sx,
                -ay * wy * wy * sy)


class Polyline(PlanarTrajectory):
    """P_0 → P_N, rest to rest per segment: P_i + Δ_i s(τ), quintic s, T_i = |Δ_i| / speed; from t = 0."""

    def __init__(self, flat_points, speed: float, targets):
        super().__init__(targets)
        self.points = points("points", flat_points, 2)
        self.speed = number("speed", speed, 0.0, strict=True)
        self.deltas = np.diff(self.points, axis=0)
        lengths = np.hypot(self.deltas[:, 0], self.deltas[:, 1])
        for k in np.flatnonzero(lengths == 0):
            raise ConfigError(f"points: expected consecutive points to differ, points {k} and {k + 1} coincide")
        self.durations = lengths / self.speed
        self.starts = np.concatenate(([0.0], np.cumsum(self.durations)))  # t_i; the end is starts[-1]
        self._starts = self.starts.tolist()

    @property
    def end_s(self) -> float:
        """When the last point is reached [s]."""
        return self._starts[-1]

    def _plane(self, t):
        if t <= 0.0 or t >= self.end_s:  # hold the first / last point
            x, y = self.points[0 if t <= 0.0 else -1].tolist()
            return x, y, 0.0, 0.0, 0.0, 0.0
        i = min(bisect_right(self._starts, t) - 1, len(self.durations) - 1)
        T = float(self.durations[i])
        s, ds, dds = quintic((t - self._starts[i]) / T)
        (x0, y0), (dx, dy) = self.points[i].tolist(), self.deltas[i].tolist()
        return x0 + dx * s, y0 + dy * s, dx * ds / T, dy * ds / T, dx * dds / (T * T), dy * dds / (T * T)


class ClampedSpline:
    """A C² cubic spline through values (N, d) at times (N,), zero velocity at both ends (clamped), held outside.

    Evaluated from CubicSpline's coefficients c (4, N−1, d): on [t_k, t_k+1), with u = t − t_k,
    y = c0 u³ + c1 u² + c2 u + c3, ẏ = 3 c0 u² + 2 c1 u + c2, ÿ = 6 c0 u + 2 c1.
    """

    def __init__(self, times: np.ndarray, values: np.ndarray):
        from scipy.interpolate import CubicSpline  # here: scipy.interpolate takes ~0.5 s to import

        self.times, self.values = times, values
        self.c = CubicSpline(times, values, bc_type="clamped").c
        self._t = times.tolist()

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if t <= self._t[0] or t >= self._t[-1]:
            zero = np.zeros(self.values.shape[1])
            return self.values[0 if t <= self._t[0] else -1].copy(), zero, zero.copy()
        k = min(bisect_right(self._t, t) - 1, len(self._t) - 2)
        u = t - self._t[k]
        c0, c1, c2, c3 = self.c[:, k]
        return ((c0 * u + c1) * u + c2) * u + c3, (3.0 * c0 * u + 2.0 * c1) * u + c2, 6.0 * c0 * u + 2.0 * c1


class Waypoints(PlanarTrajectory):
    """Through P_k at t_k (points, times): a clamped C² cubic spline; holds P_0 before t_0 and P_N after t_N."""

    def __init__(self, flat_points, times, targets):
        super().__init__(targets)
        pts = points("points", flat_points, 2)
        self.spline = ClampedSpline(increasing("times", times, len(pts)), pts)

    @property
    def end_s(self) -> float:
        """When the last point is reached [s]."""
        return float(self.spline.times[-1])

    def _plane(self, t):
        y, yd, ydd = self.spline(t)
        return float(y[0]), float(y[1]), float(yd[0]), float(yd[1]), float(ydd[0]), float(ydd[1])


class SpeedStep(PlanarTrajectory):
    """The circle c + r [cos θ, sin θ] whose rate steps from ω to ω_1 at t_step, blended over blend_s by s(τ)."""

    def __init__(self, center, radius: float, omega: float, omega1: float, t_step: float, blend_s: float,
                 phase0: float, targets):
        super().__init__(targets)
        self.cx, self.cy = finite("center", center, 2).tolist()
        self.radius, self.t_step = number("radius", radius, 0.0), number("t_step", t_step, 0.0)
        self.blend_s = number("blend_s", blend_s, 0.0, strict=True)
        self.omega, self.omega1 = number("omega", omega), number("omega1", omega1)
        self.phase0 = number("phase0", phase0)

    def _angle(self, t: float) -> tuple[float, float, float]:
        """θ, θ̇, θ̈ at t."""
        w, dw, Tb, ts = self.omega, self.omega1 - self.omega, self.blend_s, self.t_step
        if t <= ts:
            F, s, ds = 0.0, 0.0, 0.0
        elif t >= ts + Tb:
            F, s, ds = t - ts - 0.5 * Tb, 1.0, 0.0
        else:
            tau = (t - ts) / Tb
            s, ds, _ = quintic(tau)
            F = Tb * tau ** 4 * (2.5 - 3.0 * tau + tau * tau)  # ∫ s dt
        return w * t + self.phase0 + dw * F, w + dw * s, dw * ds / Tb

    def _plane(self, t):
        th, wd, wdd = self._angle(t)
        c, s, r = math.cos(th), math.sin(th), self.radius
        rw, rww, rwd = r * wd, -r * wd * wd, r * wdd  # as CircleTrajectory's r ω, −r ω² (bit-equal when ω_1 = ω)
        return self.cx + r * c, self.cy + r * s, rw * -s, rw * c, rww * c + rwd * -s, rww * s + rwd * c


class ArmPath:
    """``base`` with its last n_arm outputs (the arm joints q_r) following a clamped spline through arm points."""

    def __init__(self, base, times, flat_points, n_arm: int):
        self.base, self.p = base, base.p
        pts = points("arm_points", flat_points, n_arm, layout="flat: one value per arm joint, row after row")
        self.spline = ClampedSpline(increasing("arm_times", times, len(pts)), pts)
        self._lo = base.p - n_arm

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The base's sample with the arm rows from the spline (fresh arrays)."""
        out = self.base.sample(t)
        for row, val in zip(out, self.spline(float(t))):
            row[self._lo:] = val
        return out

    def sample_many(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Stacked samples (N×p each) for a preview window."""
        return stacked(self, times)
