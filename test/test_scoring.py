"""bag.scoring through its public API: the reference in force over recorded windows, μ continued from a
tick, law coverage, the coverage threshold's line."""

import numpy as np

from wmm_control.bag.scoring import Reference, continued_envelope, coverage_problem, law_coverage
from wmm_control.reference.preview import PreviewWindow

NS = 1_000_000_000


def window(t0_s, t1_s, value):
    t = [int(t0_s * NS), int(t1_s * NS)]
    Y = np.array([[value, 0.0], [value + 1.0, 0.0]])
    return PreviewWindow(t, Y, np.array([[1.0 / (t1_s - t0_s), 0.0]] * 2), np.zeros((2, 2)))


def test_the_reference_in_force_is_the_newest_window_that_covers_else_the_newest_held():
    ref = Reference([(2 * NS, window(2.0, 4.0, 10.0)), (0, window(0.0, 3.0, 0.0))])  # (any order)
    assert ref.y_d(0)[0] == 0.0  # the first window
    assert ref.y_d(int(1.5 * NS))[0] == 0.5  # (linear data: the Hermite is exact)
    assert ref.y_d(int(2.5 * NS))[0] == 10.25  # published at 2 s and covering: the newest wins
    assert ref.y_d(5 * NS)[0] == 11.0  # beyond every window: the newest one's end held
    early = Reference([(NS, window(1.0, 2.0, 5.0))])
    assert early.y_d(0)[0] == 5.0  # before any publication: the first window (its nearest end)


def test_mu_continued_from_a_tick_is_18_in_any_epoch():
    ctl = {"ppf.mu_inf": [0.05, 0.1], "ppf.lambda": [0.2, 1.0]}
    mu0, t0 = np.array([2.0, 0.7]), 3.0  # an epoch re-armed at 3 s

    def mu(t):
        return (mu0 - ctl["ppf.mu_inf"]) * np.exp(-np.array(ctl["ppf.lambda"]) * (t - t0)) + ctl["ppf.mu_inf"]

    got = continued_envelope(ctl, np.array([mu(3.5), mu(4.0)]), np.array([0.25, 2.0]))
    assert np.allclose(got, [mu(3.75), mu(6.0)], rtol=1e-14)


def test_law_coverage_counts_non_zero_answers_and_own_step_records():
    states = np.array([0, 10, 20, 30, 40])
    cmd_ns = np.array([0, 10, 10, 30])
    cmd_tau = np.array([[1.0, 0.0], [0.0, 0.0], [2.0, 1.0], [0.0, 0.0]])  # 10: a zero then a law answer
    assert law_coverage(states, cmd_ns, cmd_tau) == (0.4, 2)  # 0 and 10; 30 answered zero; 20, 40 none
    applied = {20: ("answer", np.array([1.0, 1.0])), 40: ("watchdog", np.array([0.0, 0.0])),
               30: ("late", np.array([1.0, 2.0]))}
    assert law_coverage(states, cmd_ns, cmd_tau, applied) == (0.6, 3)  # + 20 (its own answer, recorded)
    assert coverage_problem({"law_coverage": 0.6, "state_count": 5}).startswith(
        "law coverage 0.600 below 0.9: the bag shows a law answer for 3 of 5 states")
    assert coverage_problem({"law_coverage": 0.95, "state_count": 5}) == ""
    assert coverage_problem({}) == ""  # not a bag's run


def test_recorded_goals_are_taken_by_the_controllers_rules():
    """A goal recorded at 1 s for 1.5 s → 2.5 s: before it the stream, from 1.5 s the blend from the stream's
    value, at 2.5 s its point, after it that point held; a goal with wrong names is not taken."""
    from wmm_control.wire.trajectory import JointTrajectoryData

    stream = (0, window(0.0, 10.0, 0.0))
    goal = JointTrajectoryData((1, 500_000_000), ["a", "b"], [(1, 0)], [np.array([7.0, 3.0])], [np.zeros(0)],
                               [np.zeros(0)])
    wrong = JointTrajectoryData((1, 0), ["a", "c"], [(1, 0)], [np.array([9.0, 9.0])], [np.zeros(0)], [np.zeros(0)])
    ref = Reference([stream], goals=[(NS, goal), (int(0.5 * NS), wrong)], outputs=["a", "b"])
    assert ref.goals_taken == 1
    assert np.isclose(ref.y_d(NS)[0], 0.1)
    assert np.isclose(ref.y_d(int(1.5 * NS))[0], 0.15) and np.allclose(ref.y_d(int(2.5 * NS)), [7.0, 3.0])
    assert np.allclose(ref.y_d(9 * NS), [7.0, 3.0])  # (the stream's trajectory is not newer: the goal's end holds)
