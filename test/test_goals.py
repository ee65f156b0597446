"""Live goals (wmm_control.control.goals): a JointTrajectory on /wmm_controller/joint_trajectory replaces the
reference at its start, blended from the reference in force, its end held, the envelope re-armed at each
switch; refused goals change nothing. The lockstep stack with a goal schedule equals the headless run with
the same schedule."""

from __future__ import annotations

import numpy as np
import pytest

from wmm_control.control.goals import (MAX_MU0_SCALE, GoalReason, InForce, load_schedule, make_goal)
from wmm_control.control.ppf import PPF
from wmm_control.errors import ConfigError
from wmm_control.protocol import NS
from wmm_control.runner import build_experiment, run
from wmm_control.scenario import load_scenario
from wmm_control.wire.trajectory import JointTrajectoryData

OUT = ["x_R", "y_R", "arm_joint1", "arm_joint2"]
SCHEDULE = "config/goals/two_goals.yaml"


def circle(t_ns):
    """A stream: y_d = (cos t, sin t, 0.1 t, 0), with exact rates."""
    t = t_ns * 1e-9
    return (np.array([np.cos(t), np.sin(t), 0.1 * t, 0.0]), np.array([-np.sin(t), np.cos(t), 0.1, 0.0]),
            np.array([-np.cos(t), -np.sin(t), 0.0, 0.0]))


def data(stamp_s, points, names=OUT, vel=None, acc=None):
    times = [divmod(int(round(t * NS)), NS) for t, _ in points]
    pos = [np.array(p, dtype=float) for _, p in points]
    n = len(points)
    return JointTrajectoryData(divmod(int(round(stamp_s * NS)), NS), list(names), times, pos,
                               [np.array(v, dtype=float) for v in vel] if vel else [np.zeros(0)] * n,
                               [np.array(a, dtype=float) for a in acc] if acc else [np.zeros(0)] * n)


def ppf():
    return PPF([4.0] * 4, [4.0] * 4, [2.0] * 4, [1.0] * 4, [0.05] * 4, [0.2] * 4)


def test_a_blended_goal_starts_on_the_reference_in_force_and_holds_its_end():
    """Point 0 = the stream at t0: y_d and ẏ_d continuous there; the positions are reached at their times; ẏ_d
    and ÿ_d are the derivatives of y_d (central differences); past the end, the last point with zero velocity."""
    goal, why = make_goal(data(2.0, [(1.0, [1.0, 1.0, 0.5, 0.5]), (2.5, [0.0, 1.5, 0.6, 0.4])]), OUT, NS, circle)
    assert why == "" and goal.t0_ns == 2 * NS and goal.end_ns == int(4.5 * NS)
    y0, v0, _ = circle(2 * NS)
    s = goal.window.sample(2 * NS)
    assert np.allclose(s[0], y0, atol=1e-15) and np.allclose(s[1], v0, atol=1e-12)
    assert np.allclose(goal.window.sample(3 * NS)[0], [1.0, 1.0, 0.5, 0.5], atol=1e-15)
    h = 1e-5
    for t in (2.3, 2.999, 3.7, 4.4):
        tn = int(t * NS)
        f = lambda dt: goal.window.sample(tn + int(dt * NS))  # noqa: E731
        assert np.allclose((f(h)[0] - f(-h)[0]) / (2 * h), f(0)[1], atol=1e-5), t
        assert np.allclose((f(h)[1] - f(-h)[1]) / (2 * h), f(0)[2], atol=1e-4), t
    forces = InForce()
    forces.accept(goal)
    before, src = forces.sample(int(1.5 * NS), circle)
    assert src == "stream" and np.array_equal(before[0], circle(int(1.5 * NS))[0])
    after, src = forces.sample(6 * NS, circle)
    assert src is goal and np.array_equal(after[0], [0.0, 1.5, 0.6, 0.4]) and not np.any(after[1])


def test_precedence_a_later_goal_replaces_and_only_a_newer_stream_trajectory_takes_over():
    g1, _ = make_goal(data(1.0, [(1.0, [1.0, 0.0, 0.0, 0.0])]), OUT, 0, circle)
    g2, _ = make_goal(data(3.0, [(1.0, [2.0, 0.0, 0.0, 0.0])]), OUT, 0, circle)
    forces = InForce()
    forces.accept(g1)
    forces.accept(g2)
    assert forces.sample(int(2.5 * NS), circle)[1] is g1  # g1 held past its end (2 s) until g2's t0
    assert forces.sample(int(3.5 * NS), circle)[1] is g2
    assert forces.sample(10 * NS, circle, stream_made_ns=2 * NS)[1] is g2  # a trajectory older than g2: no
    assert forces.sample(10 * NS, circle, stream_made_ns=4 * NS)[1] == "stream"  # made after g2: the stream
    assert forces.goals == []


@pytest.mark.parametrize("bad,reason", [
    (data(2.0, [(1.0, [1.0, 1.0, 0.5, 0.5])], names=["x_R", "y_R", "arm_joint1", "elbow"]), GoalReason.WRONG_NAMES),
    (data(2.0, []), GoalReason.EMPTY),
    (data(2.0, [(2.0, [1, 1, 0, 0]), (1.0, [1, 1, 0, 0])]), GoalReason.MALFORMED),  # times not increasing
    (data(2.0, [(1.0, [1, 1, 0])]), GoalReason.MALFORMED),  # one value short
    (data(2.0, [(1.0, [1, 1, 0, 0])], vel=[[0, 0, 0, 0]]), GoalReason.MALFORMED),  # velocities without acc.
    (data(2.0, [(1.0, [1, np.nan, 0, 0])]), GoalReason.NONFINITE),
    (data(0.5, [(1.0, [1, 1, 0, 0])]), GoalReason.IN_THE_PAST),  # now = 1 s: 0.5 s in the past
    (data(2.0, [(0.0, [30.0, 1, 0, 0])]), GoalReason.OUTSIDE_ENVELOPE),  # a jump of 29 m: μ0' > 10 μ0
])
def test_a_goal_that_cannot_be_honoured_is_refused_with_its_reason(bad, reason):
    forces = InForce()
    got, why = make_goal(bad, OUT, NS, lambda t: forces.sample(t, circle, forget=False)[0],
                         y_now=circle(NS)[0], ppf=ppf())
    assert got is None and why == reason


def test_rearm_makes_17_hold_at_the_switch_and_keeps_the_configured_envelope_where_it_fits():
    """μ0' = μ0 where the error is within half the bounds; wider where not (ê at most ±half way); μ(t) of the
    epoch is (18) shifted to t0, and reset_epoch restores the configured envelope bit for bit."""
    f = ppf()
    before = f.envelope(3.0)[0].copy()
    e = np.array([0.1, -3.0, 2.5, 0.0])
    mu0 = f.epoch_mu0(e)
    assert np.array_equal(mu0, [1.0, 1.5, 1.25, 1.0])
    assert MAX_MU0_SCALE * 1.0 > mu0.max()
    f.rearm(2.0, mu0)
    assert np.all(f.inside(2.0, e)) and np.allclose(e / f.envelope(2.0)[0], [0.1, -2.0, 2.0, 0.0])
    mu, mu_dot, _ = f.envelope(2.0 + 1.5)
    assert np.allclose(mu, (mu0 - 0.05) * np.exp(-0.2 * 1.5) + 0.05) and np.allclose(mu_dot, -0.2 * (mu - 0.05))
    assert f.evaluate(2.0, e, np.zeros(4)).mu == pytest.approx(mu0)  # the kernel runs on the epoch's time too
    f.reset_epoch()
    assert np.array_equal(f.envelope(3.0)[0], before) and f.t0 == 0.0


def test_a_schedule_file_that_is_not_one_is_a_config_error(tmp_path):
    bad = tmp_path / "g.yaml"
    bad.write_text("goals:\n  - send_at: -1\n    joint_names: [x_R]\n    points: [{time_from_start: 1, positions: [0]}]\n")
    with pytest.raises(ConfigError, match="send_at"):
        load_schedule(bad)
    bad.write_text("goals: 3\n")
    with pytest.raises(ConfigError, match="list 'goals'"):
        load_schedule(bad)


def _headless(goals, duration=7.0):
    scn = load_scenario("config/default.yaml", ["sim.plant=ideal", f"sim.duration={duration}"])
    exp = build_experiment(scn, goals=goals)
    ts, m = run(exp, progress=False)
    return ts, m, exp


def test_headless_with_the_two_goals_follows_them_inside_rearmed_envelopes():
    ts, m, exp = _headless(load_schedule(SCHEDULE), 9.0)
    assert exp.goal_log == ["t = 1.000 s: goal accepted, 2.000–5.000 s", "t = 4.000 s: goal accepted, 5.500–8.000 s"]
    assert exp.controller.ppf.epochs == 2 and exp.controller.ppf.t0 == 5.5
    assert m["ppf_violations"] == 0 and not m["diverged"]
    k = {t: int(round(t / 0.001)) for t in (1.999, 2.0, 3.5, 5.0, 8.5)}
    assert np.allclose(ts["y_d"][k[3.5]], [1.6, 1.2, 0.9, 0.6]) and np.allclose(ts["y_d"][k[5.0]], [1.2, 1.6, 0.7, 0.9])
    assert np.allclose(ts["y_d"][k[8.5]], [0.7, 2.0, 0.78, 0.78])
    assert np.all(ts["mu"][k[2.0]] > ts["mu"][k[1.999]])  # re-armed at the switch
    assert [(ep["t0_s"], ep["ppf_violations"]) for ep in m["epochs"]] == [(0.0, 0), (2.0, 0), (5.5, 0)]
    assert all(0 < ep["ppf_min_margin"] < 0.5 for ep in m["epochs"])
    assert np.max(np.abs(ts["y_d"][k[2.0]] - ts["y_d"][k[1.999]])) < 1e-3  # blended: no jump


def test_refused_goals_leave_the_run_bit_identical(tmp_path):
    """Goals refused for each reason a schedule can carry: the time series equal the run without goals, bit for
    bit (arrays equal, not close)."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("""goals:
  - {send_at: 1.0, stamp: 2.0, joint_names: [x_R, y_R, arm_joint1, elbow], points: [{time_from_start: 1, positions: [1, 1, 0, 0]}]}
  - {send_at: 1.5, stamp: 0.5, joint_names: [x_R, y_R, arm_joint1, arm_joint2], points: [{time_from_start: 1, positions: [1, 1, 0, 0]}]}
  - {send_at: 2.0, stamp: 3.0, joint_names: [x_R, y_R, arm_joint1, arm_joint2], points: [{time_from_start: 0, positions: [40, 1, 0, 0]}]}
  - {send_at: 2.5, stamp: 3.0, joint_names: [x_R, y_R, arm_joint1, arm_joint2], points: [{time_from_start: 2, positions: [1, 1, 0, 0]}, {time_from_start: 1, positions: [1, 1, 0, 0]}]}
""")
    plain, m0, _ = _headless([], 3.0)
    ts, m, exp = _headless(load_schedule(bad), 3.0)
    assert [line.split("(")[1].rstrip(")") for line in exp.goal_log] == [
        GoalReason.WRONG_NAMES, GoalReason.IN_THE_PAST, GoalReason.OUTSIDE_ENVELOPE, GoalReason.MALFORMED]
    for key in plain:
        assert np.array_equal(ts[key], plain[key]), key
    assert exp.controller.ppf.epochs == 0 and "epochs" not in m and m == {**m0, "wall_s": m["wall_s"],
                                                                         "realtime_factor": m["realtime_factor"]}


@pytest.mark.timeout(300)
def test_lockstep_with_a_goal_schedule_equals_the_headless_run():
    """The three nodes in one executor (lockstep over DDS); the probe sends config/goals/two_goals.yaml's goals on
    /wmm_controller/joint_trajectory when the sim reaches their send times: every tick equals the headless run
    with the same schedule (1e-11 of the signal's scale), both goals accepted, two epochs."""
    from rclpy.serialization import serialize_message  # noqa: F401 - (rclpy present: the node test)
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from wmm_control import topics
    from wmm_control.nodes import qos
    from wmm_control.nodes.inprocess import InProcessStack

    duration = 9.0
    schedule = load_schedule(SCHEDULE)
    ts, _, exp = _headless(schedule, duration)
    scn = load_scenario("config/default.yaml", ["sim.plant=ideal", f"sim.duration={duration}"])
    with InProcessStack(scn) as stack:
        pub = stack.probe.create_publisher(JointTrajectory, topics.GOALS, qos.GOAL_QOS)
        for g in schedule:
            assert stack.spin_until(lambda: stack.sim.k * 0.001 >= g.send_ns * 1e-9 - 1e-9, 120.0)
            msg = JointTrajectory()
            msg.header.stamp.sec, msg.header.stamp.nanosec = g.data.stamp
            msg.joint_names = g.data.names
            for (sec, nsec), y, v, a in zip(g.data.times, g.data.positions, g.data.velocities, g.data.accelerations):
                pt = JointTrajectoryPoint(positions=y.tolist(), velocities=v.tolist(), accelerations=a.tolist())
                pt.time_from_start.sec, pt.time_from_start.nanosec = sec, nsec
                msg.points.append(pt)
            pub.publish(msg)
            n = stack.controller.events.get("goals", 0)
            assert stack.spin_until(lambda: stack.controller.events.get("goals", 0) > n, 30.0)
        stack.run(timeout_s=240.0)
        assert stack.controller.events.get("envelope_rearmed", 0) == 2
        assert not stack.controller.rejected
        for sig in ("y", "y_d", "e", "mu", "eps", "z", "tau", "tau_cmd"):
            got = stack.signal(sig)
            scale = max(1.0, float(np.max(np.abs(ts[sig]))))
            assert got.shape == ts[sig].shape, sig
            # (measured: y, y_d, e, μ, ε within 3e-15 of the scale, z 3e-14, τ_cmd 8e-13, τ 3e-12)
            assert np.max(np.abs(got - ts[sig])) < 1e-11 * scale, (sig, float(np.max(np.abs(got - ts[sig]))))


def test_a_blended_goal_far_from_the_robot_is_admissible_a_jump_there_is_not():
    """The envelope check takes the error at the switch: the current error plus the jump at t0. A blended goal
    starts on the reference in force, so however far its points lie it adds no error at the switch; the same
    points as a jump at t0 need μ0' = 2·|jump|/b beyond 10 μ0."""
    far = [50.0, -40.0, 0.0, 0.0]
    blended, why = make_goal(data(5.0, [(4.0, far)]), OUT, NS, circle, y_now=circle(NS)[0], ppf=ppf())
    assert why == "" and blended is not None
    jump, why = make_goal(data(5.0, [(0.0, far)]), OUT, NS, circle, y_now=circle(NS)[0], ppf=ppf())
    assert jump is None and why == GoalReason.OUTSIDE_ENVELOPE
