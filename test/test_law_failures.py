"""Law failures are visible: a step whose τ_cmd comes out non-finite answers zero effort and is counted (the
controller's /diagnostics and internals, metrics.json ``law_failures``), logged rate-limited with the first
non-finite signal of the law; a run that diverged says so (metrics.json ``diverged``, `wmm run` and
`wmm analyze` exit 3 with one line); ``finite`` covers every array of the time series."""

import json
import math

import numpy as np
import pytest
import yaml
from bag_fake_stack import INTERNAL_NAMES, BagScript, internals_positions, values

from wmm_control.cli import main as wmm
from wmm_control.metrics import compute_metrics
from wmm_control.runner import build_experiment, run
from wmm_control.scenario import load_scenario

CONFIG = "config/paper_fig5_9.yaml"
HUGE_GAMMA_W = ["controller.nn.gamma_w=1e12"]  # Ŵ overflows within 0.05 s


@pytest.fixture(scope="module")
def paper():
    return load_scenario(CONFIG, [])


def _huge_angle_state(exp):
    """q(0) with arm joint 1 at 1e200 rad (finite, so the state is valid), v = 0, and the reference at 0."""
    q = exp.plant.q.copy()
    q[3] = 1e200
    return q, np.zeros_like(exp.plant.v), exp.trajectory.sample(0.0)


def test_a_huge_joint_angle_gives_zero_effort_names_h_and_leaves_the_state(paper):
    """Arm joint 1 at 1e200 rad: x_w holds 1e200, so h = ‖Ŵᵀσ'‖²‖x_w‖² + … of (52) is 0·∞ = NaN, the first
    non-finite signal; τ_a is zero, ok False, the adaptive state (Ŵ, V̂, α̂, ∫ε) not advanced. An ordinary
    step: ok, no failure named."""
    exp = build_experiment(paper, duration=0.01)
    ctrl = exp.controller
    q, v, ref = _huge_angle_state(exp)
    before = ctrl.state.copy()
    tau, diag = ctrl.step(0.0, q, v, *ref)
    assert not diag.ok and diag.failure == "h"
    assert np.array_equal(tau, np.zeros(4)) and not np.all(np.isfinite(diag.tau_cmd))
    for name in ("W", "V", "alpha", "int_eps"):
        assert np.array_equal(getattr(ctrl.state, name), getattr(before, name)), name
    tau, diag = ctrl.step(0.0, exp.plant.q, exp.plant.v, *ref)
    assert diag.ok and diag.failure == "" and np.all(np.isfinite(tau)) and np.any(tau != 0.0)


def test_huge_gamma_w_run_counts_its_law_failures_and_diverged():
    """Γ_W = 1e12 (0.2 s): Ŵ overflows, every later step's τ_cmd is non-finite and named W_hat; law_failures is
    the number of those rows, the plant got zero effort on each, finite is false (τ_cmd, ‖Ŵ‖), diverged is true
    with the reason, and first_law_failure says when and which signal."""
    exp = build_experiment(load_scenario(CONFIG, HUGE_GAMMA_W), duration=0.2)
    ts, m = run(exp, progress=False)
    failed = ~np.all(np.isfinite(ts["tau_cmd"]), axis=1)
    assert m["law_failures"] == int(failed.sum()) > 0.5 * m["steps"]
    assert np.all(ts["tau"][failed] == 0.0)
    assert m["first_law_failure"] == {"t_s": float(ts["t"][np.argmax(failed)]), "signal": "W_hat"}
    assert m["finite"] is False and m["diverged"] is True
    assert "‖Ŵ‖ non-finite" in m["diverged_reason"] and f"{m['law_failures']} of 200 steps" in m["diverged_reason"]


def test_a_normal_run_has_no_law_failure_and_did_not_diverge(paper):
    """The paper scenario (0.3 s): law_failures 0, diverged false, finite true, no first_law_failure or
    diverged_reason."""
    _, m = run(build_experiment(paper, duration=0.3), progress=False)
    assert (m["law_failures"], m["diverged"], m["finite"]) == (0, False, True)
    assert "first_law_failure" not in m and "diverged_reason" not in m


def _metrics(ts):
    return compute_metrics(ts, a=[1.0, 1.0], b=[1.0, 1.0], tau_max=10.0, scenario="s", controller="c", plant="p",
                           outputs=["o1", "o2"], actuators=["a1", "a2"], wall_s=1.0)


def _series(n=200):
    t = np.arange(n) * 1e-3
    return {"t": t, "e": np.full((n, 2), 0.1), "mu": np.ones((n, 2)), "tau": np.zeros((n, 2)),
            "tau_cmd": np.zeros((n, 2)), "z": np.zeros((n, 2)), "W_norm": np.ones(n), "V_norm": np.ones(n),
            "alpha": np.zeros((n, 2)), "q": np.zeros((n, 3)), "v": np.zeros((n, 2))}


def test_diverged_and_finite_follow_their_definitions():
    """diverged: |e_j| > 10 (a_j + b_j) μ_j (not at 10 widths exactly), a non-finite e, ‖Ŵ‖, ‖V̂‖ or α̂, or law
    failures in more than 1 % of the steps (2 of 200: no; 3 of 200: yes); finite: false when any array of the
    series (here z, which the old check skipped) holds a NaN, and a non-finite τ_cmd is also a law failure."""
    assert _metrics(_series())["diverged"] is False
    ts = _series()
    ts["e"][50, 1] = 20.0  # exactly 10 widths (a + b) μ = 2
    assert _metrics(ts)["diverged"] is False
    ts["e"][51, 1] = -20.5
    m = _metrics(ts)
    assert m["diverged"] and "|e| of o2 beyond 10 envelope widths (a+b)μ from t = 0.051 s" in m["diverged_reason"]
    assert m["finite"]  # diverged, yet finite
    for key, row in (("e", (3, 0)), ("W_norm", 7), ("V_norm", 7), ("alpha", (7, 1))):
        ts = _series()
        ts[key][row] = math.inf
        m = _metrics(ts)
        assert m["diverged"] and not m["finite"], key
    for n_fail, diverged in ((2, False), (3, True)):
        ts = _series()
        ts["tau_cmd"][100:100 + n_fail, 0] = math.nan
        m = _metrics(ts)
        assert (m["law_failures"], m["diverged"], m["finite"]) == (n_fail, diverged, False)
        assert m["first_law_failure"] == {"t_s": 0.1, "signal": ""}
    ts = _series()
    ts["z"][10, 0] = math.nan
    m = _metrics(ts)
    assert not m["finite"] and not m["diverged"] and m["law_failures"] == 0


def _one_line(err: str, command: str) -> None:
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"wmm {command}: the run diverged: "), err


def test_wmm_run_and_analyze_exit_3_on_a_diverged_run(tmp_path, capsys):
    """The done-when: `wmm run --set controller.nn.gamma_w=1e12` (0.2 s) writes metrics.json with
    law_failures > 0 and exits 3 with one line on stderr saying it diverged (and why); `wmm analyze` of that
    run exits 3 with one line too, metrics.json written."""
    out = tmp_path / "run"
    code = wmm(["run", "--config", CONFIG, "--duration", "0.2", "--set", HUGE_GAMMA_W[0], "--out", str(out)])
    _, err = capsys.readouterr()
    assert code == 3
    _one_line(err, "run")
    assert "law failures" in err and str(out / "metrics.json") in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["law_failures"] > 0 and m["diverged"] and not m["finite"]
    code = wmm(["analyze", str(out), "--out", str(tmp_path / "an"), "--no-figures"])
    _, err = capsys.readouterr()
    assert code == 3
    _one_line(err, "analyze")
    assert json.loads((tmp_path / "an" / "metrics.json").read_text())["law_failures"] == m["law_failures"]


def test_bag_with_failed_ticks_counts_them_and_exits_3(tmp_path, capsys):
    """A lockstep bag (0.2 s) whose ticks 100-109 failed (τ_cmd NaN, ok 0, zero effort answered) and whose
    internals carry the controller's counter: law_failures = 10 (5 % of the states: diverged), a note with the
    controller's own count, `wmm analyze` exit 3 with one line. The same bag without the counter (the layout
    before it): the same metrics, no note."""
    n_int = len(INTERNAL_NAMES)
    tau_cmd = slice(24, 28)  # "tau_cmd/<actuator>" in INTERNAL_NAMES
    custom = {"wmm.scenario": "paper_fig5_9",
              "wmm.params": yaml.safe_dump(load_scenario(CONFIG, ["sim.duration=0.2"]).to_params_file())}
    for counter in (True, False):
        path = tmp_path / f"bag_{counter}"
        bag, failures = BagScript(path, 0.001), 0
        for k in range(201):
            bag.clock(k)
            bag.state(k, values(k - 1, 0.001)["tau"] if k else [0.0] * 4)
            pos = internals_positions(k, 0.001)
            failed = 100 <= k < 110
            if failed:
                failures += 1
                pos[tau_cmd] = [math.nan] * 4
                pos[n_int - 2] = 0.0  # ok
            bag.command(k, [0.0] * 4 if failed else values(k, 0.001)["tau"])
            if counter:
                bag.internals(k, pos + [float(failures)], names=INTERNAL_NAMES + ["law_failures"])
            else:
                bag.internals(k, pos)
        bag.close(custom)
        out = tmp_path / f"an_{counter}"
        code = wmm(["analyze", str(path), "--out", str(out), "--no-figures"])
        stdout, err = capsys.readouterr()
        assert code == 3
        _one_line(err, "analyze")
        m = json.loads((out / "metrics.json").read_text())
        assert (m["law_failures"], m["diverged"], m["finite"]) == (10, True, False)
        assert m["first_law_failure"] == {"t_s": 0.1, "signal": ""}
        assert ("the controller counted 10 law failures" in stdout) == counter
