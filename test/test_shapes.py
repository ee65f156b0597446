"""The reference shapes (wmm_control/reference/shapes.py, docs/trajectories.md): exact derivatives, the special
cases their formulas promise, C² where they say so, the hold after the end, one-line refusals of bad parameters.

Tolerances of the finite differences (central, h = 1e-5): truncation h²/6·|y'''| plus round-off ~2ε|y|/h ≈ 1e-10
for |y| ≤ 10 m; where y''' jumps (polyline and spline knots, the speed step's blend ends) a central difference
of ẏ is off by up to h·J/2, J a bound of |y'''| (estimated from ÿ itself). A wrong factor in a formula is off
by ≥ 1e-3, orders above these."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmm_control.errors import ConfigError, WmmError
from wmm_control.params import SCHEMAS
from wmm_control.reference import CircleTrajectory, Trajectory, make_trajectory
from wmm_control.reference.shapes import Polyline, Waypoints, quintic
from wmm_control.scenario import load_scenario

H = 1e-5
N_EXTRA, N_ARM = 1, 2  # one γ¹/φ output: the rows between P_R and the arm are held too
EXTRA = ["reference.extra_targets=[0.3]"]

#: every shape with parameters that exercise it (non-zero centres, phases, several segments)
CASES = {
    "circle": ["reference.center=[0.3, -0.1]", "reference.phase0=0.1"],
    "figure_eight": ["reference.center=[0.5, 0.2]", "reference.size=[2.0, 1.5]", "reference.omega=0.3",
                     "reference.phase0=0.4"],
    "lissajous": ["reference.size=[2.0, 1.0]", "reference.frequencies=[3.0, 2.0]", "reference.omega=0.25",
                  "reference.phase0=0.7"],
    "polyline": ["reference.points=[2.0, 0.0, 0.0, 2.0, -1.0, 1.0, -1.0, -2.0]", "reference.speed=0.5"],
    "waypoints": ["reference.points=[2.0, 0.0, 0.0, 2.0, -1.0, 1.0, -1.0, -2.0]",
                  "reference.times=[1.0, 6.0, 9.0, 17.0]"],
    "speed_step": ["reference.omega=0.2", "reference.omega1=-0.5", "reference.t_step=3.0", "reference.blend_s=2.0",
                   "reference.phase0=0.3"],
    "arm_path": ["reference.shape=figure_eight", "reference.arm_points=[0.5, 0.5, 1.0, 0.2, 0.3, -0.4]",
                 "reference.arm_times=[0.5, 4.0, 7.5]"],
}


def traj(case: str, *more: str) -> Trajectory:
    shape = [] if case == "arm_path" else [f"reference.shape={case}"]
    scn = load_scenario(None, [*EXTRA, *shape, *CASES[case], *more])
    return make_trajectory(scn.reference, N_EXTRA, N_ARM)


def pieces(tr) -> tuple[list[float], list[float]]:
    """Where a shape's pieces meet (y''' may jump there), and the ends of its splines (ÿ_d jumps there)."""
    knots, ends = [], []
    if hasattr(tr, "base"):  # ArmPath: the arm spline over its base shape
        knots, ends = tr.spline.times.tolist(), [tr.spline.times[0], tr.spline.times[-1]]
        tr = tr.base
    if isinstance(tr, Polyline):
        knots += tr.starts.tolist()
    if isinstance(tr, Waypoints):
        knots += tr.spline.times.tolist()
        ends += [tr.spline.times[0], tr.spline.times[-1]]
    if hasattr(tr, "t_step"):
        knots += [tr.t_step, tr.t_step + tr.blend_s]
    return knots, ends


def jerk_bound(tr, t0: float, t1: float, ends=()) -> float:
    """max |Δÿ/Δt| on a 1 ms grid over [t0, t1], the steps across a spline end left out: a bound of |y'''|
    (with 10 % head room)."""
    grid = np.arange(t0, t1, 1e-3)
    jerk = np.max(np.abs(np.diff(tr.sample_many(grid)[2], axis=0)), axis=1) / 1e-3
    keep = np.ones(jerk.size, bool)
    for e in ends:
        keep &= ~((grid[:-1] <= e + 1e-3) & (grid[1:] >= e - 1e-3))
    return 1.1 * float(np.max(jerk[keep]))


def check_fd(tr, times, tol_d=1e-7, tol_dd=1e-7) -> None:
    """ẏ_d against central differences of y_d, ÿ_d against those of ẏ_d, at each time."""
    for t in times:
        y, yd, ydd = tr.sample(t)
        (ym, ydm, _), (yp, ydp, _) = tr.sample(t - H), tr.sample(t + H)
        np.testing.assert_allclose((yp - ym) / (2 * H), yd, rtol=0, atol=tol_d, err_msg=f"ẏ_d at t = {t}")
        np.testing.assert_allclose((ydp - ydm) / (2 * H), ydd, rtol=0, atol=tol_dd, err_msg=f"ÿ_d at t = {t}")


@pytest.mark.parametrize("case", list(CASES))
def test_derivatives_are_the_finite_differences_everywhere(case):
    """Every shape at 400 times over 0-40 s, and at and around its knots (where the tolerance allows y''' to
    jump); the waypoint spline's ends (t_0, t_N: C¹, ÿ_d jumps to the hold's 0, as documented) excepted."""
    tr = traj(case)
    times = np.linspace(0.0, 40.0, 401)[1:] + 0.0123
    ks, ends = pieces(tr)
    near = [k + d for k in ks for d in (-1e-3, -H / 2, 0.0, H / 2, 1e-3)]
    times = [t for t in [*times, *near] if all(abs(t - e) > 2 * H for e in ends)]
    check_fd(tr, times, tol_dd=1e-7 + H * jerk_bound(tr, 0.0, 41.0, ends) / 2)


def test_the_waypoint_spline_is_c1_at_its_ends_and_c2_inside():
    """Through each point at its time, exactly; y, ẏ, ÿ continuous at the inner knots; at t_0 and t_N the
    velocity is 0 (clamped), the acceleration jumps to the hold's 0 (bounded)."""
    tr = traj("waypoints")
    pts, times = np.reshape(CASES_POINTS, (-1, 2)), [1.0, 6.0, 9.0, 17.0]
    eps = 1e-9
    for k, tk in enumerate(times):
        np.testing.assert_allclose(tr.sample(tk)[0][:2], pts[k], rtol=0, atol=1e-12)
        left, right = tr.sample(tk - eps), tr.sample(tk + eps)
        if 0 < k < len(times) - 1:
            for a, b in zip(left, right):
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-6)
        else:
            np.testing.assert_allclose(left[1][:2], 0.0, atol=1e-7)
            np.testing.assert_allclose(right[1][:2], 0.0, atol=1e-7)
    assert np.any(np.abs(tr.sample(times[-1] - eps)[2][:2]) > 1e-3)  # the documented jump is real


CASES_POINTS = [2.0, 0.0, 0.0, 2.0, -1.0, 1.0, -1.0, -2.0]


def test_the_polyline_rests_at_each_point_and_is_c2_across():
    """At each point velocity and acceleration vanish from both sides (the quintic's s' = s'' = 0 at τ = 0, 1):
    C² across the points; the durations are the lengths over the speed."""
    tr = traj("polyline")
    pts = np.reshape(CASES_POINTS, (-1, 2))
    lengths = np.hypot(*np.diff(pts, axis=0).T)
    np.testing.assert_allclose(np.diff(tr.starts), lengths / 0.5, rtol=1e-15)
    for k, tk in enumerate(tr.starts):
        for t in (tk - 1e-9, tk, tk + 1e-9):
            y, yd, ydd = tr.sample(t)
            np.testing.assert_allclose(y[:2], pts[k], atol=1e-9)
            np.testing.assert_allclose(yd[:2], 0.0, atol=1e-9)
            np.testing.assert_allclose(ydd[:2], 0.0, atol=1e-7)


@pytest.mark.parametrize("case,last", [("polyline", (-1.0, -2.0)), ("waypoints", (-1.0, -2.0)),
                                       ("arm_path", None)])
def test_the_last_point_is_held_after_the_end_and_the_first_before_the_start(case, last):
    """After the end: the last point, zero velocity and acceleration (and the first point before the start)."""
    tr = traj(case)
    inner = getattr(tr, "base", tr)
    if case == "arm_path":
        end, first, last_ = 7.5, [0.5, 0.5], [0.3, -0.4]
        rows = slice(2 + N_EXTRA, None)
        early = [0.0, 0.25]
    else:
        end, first, last_ = inner.end_s, CASES_POINTS[:2], list(last)
        rows = slice(0, 2)
        early = [-1.0, 0.0] + ([0.5] if case == "waypoints" else [])
    for t in (end, end + 1e-6, end + 1.0, end + 1e4):
        y, yd, ydd = tr.sample(t)
        assert y[rows].tolist() == last_ and not yd[rows].any() and not ydd[rows].any(), t
    for t in early:
        y, yd, ydd = tr.sample(t)
        assert y[rows].tolist() == first and not yd[rows].any() and not ydd[rows].any(), t


def test_figure_eight_crosses_itself_at_the_centre():
    """Gerono: at θ = 0 and θ = π P_R is the centre, with the two tangents a ω (1, ±…): (a ω, b ω), (−a ω, b ω)."""
    tr = traj("figure_eight")  # centre (0.5, 0.2), a = 2, b = 1.5, ω = 0.3, φ0 = 0.4
    a, b, w = 2.0, 1.5, 0.3
    t0, t1 = (0.0 - 0.4) / w + 2 * math.pi / w, (math.pi - 0.4) / w
    (y0, v0, _), (y1, v1, _) = tr.sample(t0), tr.sample(t1)
    np.testing.assert_allclose([y0[:2], y1[:2]], [[0.5, 0.2], [0.5, 0.2]], atol=1e-12)
    np.testing.assert_allclose([v0[:2], v1[:2]], [[a * w, b * w], [-a * w, b * w]], atol=1e-12)
    y = tr.sample_many(np.linspace(0.0, 2 * math.pi / w, 500))[0]
    assert np.max(y[:, 0]) == pytest.approx(0.5 + a, abs=1e-4) and np.max(y[:, 1]) == pytest.approx(0.2 + b / 2,
                                                                                                     abs=1e-4)


def test_lissajous_with_equal_frequencies_and_a_quarter_phase_is_an_ellipse_and_the_circle():
    """a = b = 1, δ = π/2: x = c_x + A_x cos ω t, y = c_y + A_y sin ω t, an ellipse; with A_x = A_y = r the
    circle of phase 0, derivatives included."""
    ell = traj("lissajous", "reference.frequencies=[1.0, 1.0]", f"reference.phase0={math.pi / 2}",
               "reference.center=[0.3, -0.1]", "reference.size=[2.0, 0.8]")
    times = np.linspace(0.0, 40.0, 97)
    y = ell.sample_many(times)[0]
    np.testing.assert_allclose(((y[:, 0] - 0.3) / 2.0) ** 2 + ((y[:, 1] + 0.1) / 0.8) ** 2, 1.0, atol=1e-12)
    disc = traj("lissajous", "reference.frequencies=[1.0, 1.0]", f"reference.phase0={math.pi / 2}",
                "reference.center=[0.3, -0.1]", "reference.size=[2.0, 2.0]", "reference.omega=0.2")
    circle = CircleTrajectory([0.3, -0.1], 2.0, 0.2, 0.0, [0.3, math.pi / 4, math.pi / 4])
    for a, b in zip(disc.sample_many(times), circle.sample_many(times)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_a_polyline_of_two_points_is_the_straight_line_with_the_quintic_profile():
    """P_0 → P_1: on the segment, progress s(t / T) with T = |P_1 − P_0| / speed, peak speed 15/8 speed at T/2."""
    tr = traj("polyline", "reference.points=[1.0, 2.0, 4.0, -2.0]", "reference.speed=0.25")
    p0, d = np.array([1.0, 2.0]), np.array([3.0, -4.0])  # length 5 m: T = 20 s
    assert tr.end_s == pytest.approx(20.0, rel=1e-15)
    for t in np.linspace(0.0, 20.0, 81):
        y, yd, ydd = tr.sample(t)
        s, ds, dds = quintic(t / 20.0)
        np.testing.assert_allclose(y[:2], p0 + d * s, rtol=0, atol=1e-12)
        np.testing.assert_allclose(yd[:2], d * ds / 20.0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ydd[:2], d * dds / 400.0, rtol=0, atol=1e-12)
        assert abs(d[0] * (y[1] - p0[1]) - d[1] * (y[0] - p0[0])) < 1e-12  # on the line
    assert np.hypot(*tr.sample(10.0)[1][:2]) == pytest.approx(15 / 8 * 0.25, rel=1e-12)
    assert tr.sample(20.0)[0][:2].tolist() == [4.0, -2.0]


def test_the_quintic_is_rest_to_rest():
    """s(0) = 0, s(1) = 1, s' and s'' vanish at both ends; s'(1/2) = 15/8."""
    assert quintic(0.0) == (0.0, 0.0, 0.0)
    assert quintic(1.0) == (1.0, 0.0, 0.0)
    assert quintic(0.5)[1] == 15 / 8
    for tau in np.linspace(0.0, 1.0, 11):  # the factored forms against the expanded polynomials
        expanded = (10 * tau**3 - 15 * tau**4 + 6 * tau**5, 30 * tau**2 - 60 * tau**3 + 30 * tau**4,
                    60 * tau - 180 * tau**2 + 120 * tau**3)
        np.testing.assert_allclose(quintic(tau), expanded, rtol=0, atol=1e-13)


def test_the_speed_step_blends_the_rate_and_without_a_step_is_the_circle_bit_for_bit():
    """ω before t_step, ω_1 after the blend (|ẏ| = r |ω|), θ continuous; ω_1 = ω: the circle, every bit."""
    tr = traj("speed_step")
    for t, w in ((2.9, 0.2), (5.1, -0.5), (30.0, -0.5)):
        y, yd, ydd = tr.sample(t)
        assert np.hypot(*yd[:2]) == pytest.approx(2.0 * abs(w), rel=1e-12)
        np.testing.assert_allclose(np.hypot(*ydd[:2]), 2.0 * w * w, rtol=1e-12)  # centripetal only
    check_fd(tr, np.linspace(2.9, 5.1, 221), tol_dd=1e-7 + H * jerk_bound(tr, 2.5, 5.5) / 2)
    same = traj("speed_step", "reference.omega1=0.2")
    circle = traj("circle", "reference.center=[0.0, 0.0]", "reference.phase0=0.3")
    for t in [*np.linspace(0.0, 40.0, 401), 3.0, 4.0, 4.5]:
        for a, b in zip(same.sample(float(t)), circle.sample(float(t))):
            np.testing.assert_array_equal(a, b)


def test_the_circle_is_bit_identical_to_before():
    """The circle's samples as the code before the shapes computed them (goldens in test/data depend on it)."""
    tr = traj("circle")  # centre (0.3, −0.1), r = 2, ω = 0.2, φ0 = 0.1
    assert type(tr) is CircleTrajectory
    before = {
        0.0: [[2.2900083305560517, 0.0996668332936563], [-0.03993336665873126, 0.39800166611121035],
              [-0.07960033322224208, -0.007986673331746253]],
        1.3: [[2.1717936473558694, 0.6045484665501799], [-0.14090969331003597, 0.37435872947117393],
              [-0.0748717458942348, -0.0281819386620072]],
        17.25: [[-1.5355090119325516, -0.8942963345719204], [0.1588592669143841, -0.36710180238651036],
                [0.07342036047730208, 0.03177185338287682]],
        1000.0: [[1.443876037666794, -1.7405936762195922], [0.32811873524391844, 0.2287752075333588],
                 [-0.04575504150667177, 0.0656237470487837]],
    }
    for t, rows in before.items():
        assert [a[:2].tolist() for a in tr.sample(t)] == rows, t


@pytest.mark.parametrize("case", list(CASES))
def test_make_trajectory_gives_the_protocol_for_every_shape(case):
    """isinstance(…, Trajectory), p outputs, fresh arrays; the held rows hold their targets."""
    tr = traj(case)
    assert isinstance(tr, Trajectory) and tr.p == 2 + N_EXTRA + N_ARM
    y, yd, ydd = tr.sample(2.0)
    assert y[2] == 0.3 and yd[2] == 0.0 and ydd[2] == 0.0
    y[:] = np.nan
    assert np.all(np.isfinite(tr.sample(2.0)[0]))
    stacked = tr.sample_many(np.array([0.0, 2.0]))
    assert all(a.shape == (2, tr.p) for a in stacked)


def test_the_shape_choices_are_the_factory_table():
    """Every choice of ``shape`` has a builder, and the other way round."""
    from wmm_control.reference.trajectory import SHAPES

    assert tuple(SCHEMAS["wmm_reference"]["shape"].choices) == tuple(SHAPES)


BAD = [
    ("polyline", ["reference.points=[0.0, 0.0, 1.0]"], "points: expected at least 2 points of 2 values"),
    ("polyline", ["reference.points=[0.0, 0.0]"], "points: expected at least 2 points"),
    ("polyline", ["reference.points=[0.0, 0.0, 1.0, 1.0, 1.0, 1.0]"], "points: expected consecutive points to "
                                                                       "differ, points 1 and 2 coincide"),
    ("polyline", ["reference.speed=-0.4"], "speed: expected a value in (0.0, 100.0]"),
    ("polyline", ["reference.speed=0.0"], "speed: expected a value in (0.0, 100.0]"),
    ("waypoints", ["reference.times=[0.0, 1.0, 2.0]"], "times: expected 4 times (one per point), got 3"),
    ("waypoints", ["reference.times=[0.0, 2.0, 2.0, 3.0]"], "times: expected strictly increasing times, got 2.0 "
                                                             "after 2.0"),
    ("waypoints", ["reference.times=[0.0, 3.0, 2.0, 4.0]"], "times: expected strictly increasing"),
    ("figure_eight", ["reference.size=[2.0, -1.0]"], "size: expected a value in [0.0, 1000000.0]"),
    ("figure_eight", ["reference.size=[2.0]"], "size: expected 2 values, got 1"),
    ("lissajous", ["reference.frequencies=[1.0, 0.0]"], "frequencies: expected a value in (0.0, 100.0]"),
    ("lissajous", ["reference.frequencies=[1.0, 2.0, 3.0]"], "frequencies: expected 2 values, got 3"),
    ("speed_step", ["reference.blend_s=0.0"], "blend_s: expected a value in (0.0, 1000.0]"),
    ("speed_step", ["reference.blend_s=2000.0"], "blend_s: expected a value in (0.0, 1000.0]"),
    ("speed_step", ["reference.t_step=-1.0"], "t_step: expected a value in [0.0, 1000000.0]"),
    ("speed_step", ["reference.omega1=.nan"], "omega1: expected a finite number"),
    ("arm_path", ["reference.arm_points=[0.5, 0.5, 1.0]"], "arm_points: expected at least 2 points of 2 values"),
    ("arm_path", ["reference.arm_times=[0.5, 4.0]"], "arm_times: expected 3 times (one per point), got 2"),
    ("arm_path", ["reference.arm_points=[0.5, 0.5]"], "arm_points: expected at least 2 points"),
]


@pytest.mark.parametrize("case,more,message", BAD, ids=[m.split(":")[0] + str(i) for i, (_, _, m) in enumerate(BAD)])
def test_bad_shape_parameters_are_refused_in_one_line(case, more, message):
    """Through the loader's range checks or the shape's own: one line, naming the parameter and what it wants."""
    with pytest.raises(WmmError) as err:
        traj(case, *more)
    assert "\n" not in str(err.value) and message in str(err.value), str(err.value)


@pytest.mark.parametrize("key,value,message", [
    ("points", [0.0, math.nan, 1.0, 1.0], "points: expected finite numbers, got nan"),
    ("speed", math.inf, "speed: expected finite numbers, got inf"),
    ("center", [0.0, -math.inf], "center: expected finite numbers, got -inf"),
    ("speed", -1.0, "speed: expected > 0.0, got -1.0"),
])
def test_make_trajectory_itself_refuses_what_the_loader_would(key, value, message):
    """Called with a dict that no loader checked (a live candidate is checked, but to be sure): one line."""
    params = load_scenario(None, ["reference.shape=polyline"]).reference
    params["shape"] = "figure_eight" if key == "center" else "polyline"
    params[key] = value
    with pytest.raises(ConfigError, match=f"^{message}$".replace("(", r"\(").replace(")", r"\)")):
        make_trajectory(params, 0, 2)


def test_only_the_chosen_shapes_parameters_are_checked():
    """A circle does not care about points, nor the arm about arm_times without arm_points (so that they can be
    set first, one at a time, live)."""
    tr = traj("circle", "reference.points=[1.0]", "reference.times=[]", "reference.arm_times=[1.0]")
    assert isinstance(tr, CircleTrajectory)  # and arm_times alone is not an arm path


def test_the_render_draws_a_polyline_up_to_its_last_point():
    """`wmm render`'s reference path: the whole diamond of config/shape_polyline.yaml at 0.2 m/s (57 s), not the
    31 s of one turn at ω."""
    from types import SimpleNamespace

    from wmm_control.render.frames import reference_path

    scn = load_scenario("config/shape_polyline.yaml", ["reference.speed=0.2"])
    path = reference_path(SimpleNamespace(scenario=scn, robot=None), 5.0)
    np.testing.assert_allclose([path.min(axis=0), path.max(axis=0), path[-1]], [[-2, -2], [2, 2], [2, 0]], atol=1e-9)
