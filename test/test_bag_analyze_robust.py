"""`wmm analyze` never crashes on a bag it can read (issue 13, item 5), and says in one line, exit 2, what it
cannot read. The bags are scripted message by message (test/bag_fake_stack.py BagScript: the repo's BagWriter,
rclpy's serializer): a realtime bag (states at the sim's publishing rate, some lost, late, missing, repeated
and zero-effort answers, ticks without internals), a locked-out lockstep run, a bag cut off before its
metadata.yaml, a bag of a hand-started stack (no recorded parameters) and damaged bags. The counts in
metrics.json are checked against what each bag was given, exactly."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from bag_fake_stack import ACTUATORS, INTERNAL_NAMES, BagScript, internals_positions, values
from partial_bags import json_values

from wmm_control.bag.alignment import align
from wmm_control.bag.analysis import load_run
from wmm_control.cli import main as wmm
from wmm_control.model.kinematics import OutputMap
from wmm_control.model.loaded import load_robot
from wmm_control.reference import make_trajectory
from wmm_control.scenario import load_scenario

WMM = str(Path(sys.executable).parent / "wmm")
CONFIG = "config/paper_fig5_9.yaml"
# realtime: sim step 5 ms, a state every 2nd step (publish_rate_hz 100: every 10 ms), 40 steps
REALTIME = ["sim.mode=realtime", "controller.mode=realtime", "sim.dt=0.005", "sim.publish_rate_hz=100.0",
            "sim.duration=0.2", "controller.rate_hz=200.0", "sim.wait_for_controller=false"]
LOCKED = ["sim.duration=2.0"]  # lockstep, dt 1 ms: 2000 steps planned


def params(overrides: list[str]) -> dict[str, str]:
    """The custom_data the recorder writes for the paper scenario with these overrides."""
    return {"wmm.scenario": "paper_fig5_9",
            "wmm.params": yaml.safe_dump(load_scenario(CONFIG, overrides).to_params_file())}


def analyze_cli(capsys, *args) -> tuple[int, str, str]:
    """`wmm analyze …` in this process: (exit code, stdout, stderr)."""
    code = wmm(["analyze", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_exit_2(code: int, err: str, *, says: str, out: Path) -> None:
    assert code == 2
    assert err.endswith("\n") and err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith("wmm analyze: error: ") and says in err, err
    assert not out.exists()  # nothing written, not even an empty folder


# step k of each realtime state (every 2nd step; the recorder lost the states of k = 10 and 24)
RT_STATES = [k for k in range(0, 40, 2) if k not in (10, 24)]
LAW, TWICE, ZERO, ROGUE = "law", "twice", "zero", "rogue"
# what the controller did on the state of step k (nothing: k = 0, 2 before it ran; k = 8, 16, 24 skipped)
RT_TICKS = {4: LAW, 6: TWICE, 10: LAW, 12: LAW, 14: ZERO, 18: LAW, 20: ROGUE, 22: LAW, 26: LAW, 28: ZERO,
            30: LAW, 32: LAW, 34: LAW, 36: LAW, 38: LAW}


def second_tick(k: int) -> list[float]:
    """The internals of a second tick on the state of k (the controller behind): those of step k + 1."""
    return internals_positions(k + 1, 0.005)


def write_realtime_bag(path: Path) -> None:
    """The realtime bag of RT_STATES / RT_TICKS; /clock every step k = 0 … 39 (the run is complete)."""
    bag = BagScript(path, 0.005)
    for k in range(40):
        bag.clock(k)
        if k in RT_STATES:
            bag.state(k, values(k - 1, 0.005)["tau"] if k else [0.0] * 4)
        what = RT_TICKS.get(k)
        if what in (LAW, TWICE):
            bag.command(k, values(k, 0.005)["tau"])
            bag.internals(k)
        if what == TWICE:
            bag.command(k, values(k + 1, 0.005)["tau"])
            bag.internals(k, second_tick(k))
        if what == ZERO:  # the controller's safe answer (stale state): zero effort, no internals
            bag.command(k, [0.0] * 4)
        if what == ROGUE:  # not the actuators' names: the sim refuses it
            bag.command(k, [5.0] * 4, names=["a", "b", "c", "d"])
    bag.close(params(REALTIME))


def test_realtime_bag_exit_0_with_the_loop_counts(tmp_path):
    """The done-when of item 5: `wmm analyze` (the installed command) of a realtime bag with late commands and
    zero-effort ticks exits 0, and metrics.json holds the counts of what the bag was given: 18 states, 13 law
    ticks (one on a state the bag lost, two on one state), 15 commands the sim takes (13 law answers, 2 zero
    answers; the rogue one is not counted), 6 states at zero effort (the command in force at a realtime state
    is the newest received before it: none at k = 0, 2, 4; the zero answer to 14 at 16 and 18, to 28 at 30),
    5 of 18 states late (0, 2, 8, 16, 20: no answer stamped with them). The
    rows are the 16 states from the first law tick on, 10 ms apart (dt × the sim's decimation), spanning
    18 slots; the run reached its 0.2 s. The law answered 11 of the 18 states (law_coverage 0.611): below the
    default 0.9 that is exit 1 with one line saying so (issue 26), exit 0 with --min-law-coverage 0.6."""
    write_realtime_bag(tmp_path / "bag")
    out = tmp_path / "an"
    proc = subprocess.run([WMM, "analyze", str(tmp_path / "bag"), "--out", str(out), "--no-figures"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.count("\n") == 1, proc.stderr
    assert "law coverage 0.611 below 0.9: the bag shows a law answer for 11 of 18 states" in proc.stderr
    assert "law coverage 0.611" in proc.stdout and "in 16 states, every one scored" in proc.stdout
    proc = subprocess.run([WMM, "analyze", str(tmp_path / "bag"), "--out", str(out), "--no-figures",
                           "--min-law-coverage", "0.6"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    m = json.loads((out / "metrics.json").read_text())
    assert {k: m[k] for k in ("state_count", "law_ticks", "command_count", "zero_effort_ticks")} == \
        {"state_count": 18, "law_ticks": 13, "command_count": 15, "zero_effort_ticks": 6}
    assert m["late_command_fraction"] == 5 / 18
    assert m["zero_effort_by_reason"] == {"no_command": 3, "controller": 3}  # (k = 0, 2, 4; the answers to 14, 28)
    assert (m["sim_time_s"], m["scenario_duration_s"], m["complete"]) == (0.2, 0.2, True)
    assert (m["steps"], m["dt_s"]) == (16, 0.01)
    assert m["duration_s"] == pytest.approx(0.18, rel=1e-12)
    assert m["finite"]


def test_realtime_bag_time_series_on_the_state_timeline(tmp_path):
    """Row by row: t = k·dt of the states; a state the law did not run on holds the law's own signals (ε, z) of
    the latest earlier tick (the first tick of a state, not the repeated one) and is scored from its state: e =
    h(q) − y_d(t) with the scenario's trajectory (the bag has no /reference), μ = (18) continued from the held
    tick's μ, computed here independently (bag.scoring); on the states the law ran on, e is the controller's (these scripted internals
    are not h(q) − y_d: the check says so in a note); the applied torque (no state one
    step later records it here) is the command in force, the newest stamped before the state: zero at k = 4,
    the answer to 4 at 6, the second answer to 6 at 8, the answer to the lost state 10 at 12, zero after the
    zero answer to 14, the answer to 18 at 20 and at 22 (past the refused rogue one); the notes name each
    irregularity."""
    write_realtime_bag(tmp_path / "bag")
    r = load_run(tmp_path / "bag")
    rows = [k for k in RT_STATES if k >= 4]
    assert np.array_equal(r.ts["t"], np.array(rows) * 0.005)
    row = {k: i for i, k in enumerate(rows)}
    e_idx = [INTERNAL_NAMES.index(f"e/{o}") for o in r.outputs]
    eps_idx = [INTERNAL_NAMES.index(f"eps/{o}") for o in r.outputs]
    first6 = np.array(internals_positions(6, 0.005))
    assert np.array_equal(r.ts["e"][row[6]], first6[e_idx])  # the law's tick: its own e
    assert np.array_equal(r.ts["eps"][row[8]], first6[eps_idx])  # held: ε of the first tick on 6
    assert np.array_equal(r.ts["eps"][row[16]], np.array(internals_positions(12, 0.005))[eps_idx])  # 14: none
    scn, robot = r.scenario, load_robot(r.scenario.controller["model.description"])
    om = OutputMap(robot.description, np.asarray(scn.controller["model.theta_d"], dtype=float))
    traj = make_trajectory(scn.reference, 0, 2)
    ctl = scn.controller
    mu_idx = [INTERNAL_NAMES.index(f"mu/{o}") for o in r.outputs]
    mu_inf, lam = np.array(ctl["ppf.mu_inf"]), np.array(ctl["ppf.lambda"])
    # the held rows and the tick each holds (14, 28: a zero answer, no internals; 8, 16: skipped; 20: rogue)
    for k, tick in ((8, 6), (14, 12), (16, 12), (20, 18), (28, 26)):
        t = k * 0.005
        e = om.h(r.ts["q"][row[k]]) - traj.sample(t)[0]
        mu_k = np.array(internals_positions(tick, 0.005))[mu_idx]  # μ of (18) continued from that tick's μ
        mu = (mu_k - mu_inf) * np.exp(-lam * (k - tick) * 0.005) + mu_inf
        assert np.allclose(r.ts["e"][row[k]], e, rtol=0, atol=1e-12) and np.allclose(r.ts["mu"][row[k]], mu), k
        assert not np.array_equal(r.ts["e"][row[k]], r.ts["e"][row[k] - 1]), k  # not held
    tau = {k: r.ts["tau"][row[k]] for k in rows}
    for k, answered in ((6, 4), (8, 7), (12, 10), (14, 12), (20, 18), (22, 18), (28, 26), (32, 30)):
        assert np.array_equal(tau[k], values(answered, 0.005)["tau"]), k
    for k in (4, 16, 18, 30):
        assert not np.any(tau[k]), k
    assert r.metrics["ppf_violations"] == 0 and r.problem.startswith("law coverage 0.611 below 0.9")
    assert r.notes == [
        "/joint_states: 2 of 18 states before the first law tick: not in the time series",
        "/wmm_controller/internals: the law did not run on 5 of 18 states: ε, z, τ_cmd, the weights are held "
        "from the tick before (y, y_d, e, μ are scored from the state)",
        "/wmm_controller/internals: 1 law ticks on states the bag does not hold: not in the time series",
        "/wmm_controller/joint_commands: 13 commands for 18 states",
        "/wmm_controller/joint_commands: 1 commands the sim refuses (names, length or non-finite effort): ignored",
        "/joint_states: no state one step after 15 states: their applied torque is the command's",
        "/reference: not in the bag: the states the law did not run on are scored against the scenario's "
        "trajectory",
        "scoring: 5 of 16 states the law did not run on are scored from their state and the reference in force "
        "(y = h(q), e = y − y_d, μ(t)); ε and z stay held",
        "scoring: on 11 states the law ran on, the recomputed e differs from the controller's by up to 0.961 "
        "(the reference or model in force is not the recorded one?)"]
    assert (r.metrics["scored_states"], r.metrics["unscored_states"]) == (16, 0)
    assert r.metrics["law_coverage"] == 11 / 18  # law answers to 4, 6, 12, 18, 22, 26, 30 … 38 (not 14, 28: zero)
    assert ACTUATORS == r.actuators


def test_command_in_force_lockstep_and_realtime():
    """The rule of alignment.align on three states: in lockstep a state's first answer is in force from it on;
    in realtime the newest command stamped before it (of one stamp the last recorded, here the zero answer of
    a controller gone stale), except t = 0 when the sim waits for its first answer; answered = a command
    carries the state's stamp; zero effort = none in force or all efforts 0."""
    states = np.array([0, 10, 20])
    cmd_ns = np.array([0, 0, 10])  # two answers to 0 (the law, then zero effort), one to 10, none to 20
    cmd_tau = np.array([[1.0, 2.0], [0.0, 0.0], [3.0, 4.0]])
    ticks = np.array([0, 0, 10])
    lock = align(states, ticks, cmd_ns, cmd_tau, own_answer=np.ones(3, dtype=bool))
    real = align(states, ticks, cmd_ns, cmd_tau, own_answer=np.array([True, False, False]))
    cold = align(states, ticks, cmd_ns, cmd_tau, own_answer=np.zeros(3, dtype=bool))
    assert lock.command.tolist() == [0, 2, 2] and lock.zero.tolist() == [False, False, False]
    assert real.command.tolist() == [0, 1, 2] and real.zero.tolist() == [False, True, False]
    assert cold.command.tolist() == [-1, 1, 2] and cold.zero.tolist() == [True, True, False]
    assert lock.answered.tolist() == [True, True, False]
    assert lock.tick.tolist() == [0, 2, 2] and lock.held.tolist() == [False, False, True]


def write_locked_out_bag(path: Path, custom: dict[str, str], *, steps: int = 61) -> None:
    """Lockstep: states k = 0 … steps−1, each answered (command + internals) except the last, which the sim
    waits on forever; the effort of state k is the answer to k − 1."""
    bag = BagScript(path, 0.001)
    for k in range(steps):
        bag.clock(k)
        bag.state(k, values(k - 1, 0.001)["tau"] if k else [0.0] * 4)
        if k < steps - 1:
            bag.command(k, values(k, 0.001)["tau"])
            bag.internals(k)
    bag.close(custom)


def test_locked_out_lockstep_run_exit_1_metrics_written(tmp_path, capsys):
    """A lockstep run of a 2 s scenario locked out at t = 0.060 s (its state never answered): metrics.json is
    written with complete false and how far the sim got (0.061 s), the counts (61 states, 60 ticks and
    commands, one state late), and `wmm analyze` exits 1 with one line on stderr saying so."""
    write_locked_out_bag(tmp_path / "bag", params(LOCKED))
    out = tmp_path / "an"
    code, stdout, err = analyze_cli(capsys, tmp_path / "bag", "--out", out, "--no-figures")
    assert code == 1
    assert err == (f"wmm analyze: incomplete run: the sim reached 0.061 s of the scenario's 2 s (locked out, or "
                   f"stopped early); metrics.json written ({out / 'metrics.json'})\n")
    m = json.loads((out / "metrics.json").read_text())
    assert (m["complete"], m["sim_time_s"], m["scenario_duration_s"]) == (False, 0.061, 2.0)
    assert {k: m[k] for k in ("state_count", "law_ticks", "command_count", "zero_effort_ticks")} == \
        {"state_count": 61, "law_ticks": 60, "command_count": 60, "zero_effort_ticks": 0}
    assert m["late_command_fraction"] == 1 / 61
    assert (m["steps"], m["dt_s"]) == (61, 0.001) and m["duration_s"] == pytest.approx(0.061, rel=1e-12)
    assert "INCOMPLETE" in stdout


def test_locked_out_at_the_start_is_one_line_exit_2(tmp_path, capsys):
    """A run locked out before any law tick (one state, never answered) has nothing to analyse: one line naming
    the empty internals and how far the sim got, exit 2, no output folder."""
    write_locked_out_bag(tmp_path / "bag", params(LOCKED), steps=1)
    out = tmp_path / "an"
    code, _, err = analyze_cli(capsys, tmp_path / "bag", "--out", out)
    assert_one_line_exit_2(code, err, says="no law tick", out=out)
    assert "the sim reached 0.001 s of 2 s" in err


def test_bag_without_metadata_says_to_repair_it(tmp_path, capsys):
    """A bag folder holding its .mcap but no metadata.yaml (the recorder was SIGKILLed): one line naming the
    remedy, exit 2, no output folder."""
    write_locked_out_bag(tmp_path / "bag", params(LOCKED), steps=5)
    (tmp_path / "bag" / "metadata.yaml").unlink()
    assert list((tmp_path / "bag").glob("*.mcap"))
    out = tmp_path / "an"
    code, _, err = analyze_cli(capsys, tmp_path / "bag", "--out", out)
    bag = tmp_path / "bag"
    assert_one_line_exit_2(code, err, says=f"{bag} has no metadata.yaml (the recorder was cut off?): repair it with "
                                           f"`wmm bag repair {bag}`", out=out)


def test_bag_of_a_hand_started_stack_needs_and_takes_a_config(tmp_path, capsys):
    """A bag without recorded parameters (nodes started by hand, `ros2 bag record`): one line asking for
    --config, exit 2, no output folder; with --config (and the run's duration) it is analysed, exit 0."""
    write_locked_out_bag(tmp_path / "bag", {}, steps=51)  # 50 answered states: a complete 0.05 s run
    out = tmp_path / "an"
    code, _, err = analyze_cli(capsys, tmp_path / "bag", "--out", out)
    assert_one_line_exit_2(code, err, says="give the scenario with --config FILE", out=out)
    code, _, err = analyze_cli(capsys, tmp_path / "bag", "--out", out, "--no-figures", "--config", CONFIG,
                               "--set", "sim.duration=0.05")
    assert code == 0, err
    m = json.loads((out / "metrics.json").read_text())
    assert (m["scenario"], m["state_count"], m["law_ticks"], m["steps"], m["complete"]) == \
        ("paper_fig5_9", 50, 50, 50, True)  # the 51st state (t = 0.05 s) is after the run


def _truncate_mcap(bag: Path) -> None:
    f = next(bag.glob("*.mcap"))
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])


def _bad_metadata(bag: Path) -> None:
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [not, a, mapping\n")


@pytest.mark.parametrize("damage, says", [(_truncate_mcap, "wmm bag repair"),
                                          (_bad_metadata, "malformed rosbag2 metadata")])
def test_a_damaged_bag_is_one_line_exit_2(tmp_path, capsys, damage, says):
    """A bag whose file was cut in half, or whose metadata.yaml is not YAML: one line, exit 2, no output."""
    write_locked_out_bag(tmp_path / "bag", params(LOCKED), steps=300)
    damage(tmp_path / "bag")
    out = tmp_path / "an"
    code, _, err = analyze_cli(capsys, tmp_path / "bag", "--out", out)
    assert_one_line_exit_2(code, err, says=says, out=out)


def test_internals_without_the_contract_signals_is_one_line_exit_2(tmp_path, capsys):
    """Internals that do not carry the contract's signal names (here no W_norm): one line naming what is
    missing, exit 2, no output."""
    bag = BagScript(tmp_path / "bag", 0.001)
    names = [n for n in INTERNAL_NAMES if n != "W_norm"]
    for k in range(3):
        bag.clock(k)
        bag.state(k, [0.0] * 4)
        bag.command(k, values(k, 0.001)["tau"])
        pos = internals_positions(k, 0.001)
        bag.internals(k, [p for n, p in zip(INTERNAL_NAMES, pos) if n != "W_norm"], names=names)
    bag.close(params(["sim.duration=0.003"]))
    out = tmp_path / "an"
    code, _, err = analyze_cli(capsys, tmp_path / "bag", "--out", out)
    assert_one_line_exit_2(code, err, says="missing W_norm", out=out)


# Found by the partial-bag fuzz (test_bag_partial_fuzz.py), each fixed at its cause:


def test_states_all_older_than_the_first_law_tick_is_one_line_exit_2(tmp_path, capsys):
    """A realtime bag that kept the states up to t = 0.045 s only and the law ticks from t = 0.1 s on (the later
    states and the earlier ticks lost): no row of the time series; one line, exit 2 — once an IndexError."""
    bag = BagScript(tmp_path / "bag", 0.005)
    for k in range(40):
        bag.clock(k)
        if k < 10:
            bag.state(k, [0.0] * 4)
        if k >= 20:
            bag.command(k, values(k, 0.005)["tau"])
            bag.internals(k)
    bag.close(params(REALTIME))
    out = tmp_path / "an"
    code, _, err = analyze_cli(capsys, tmp_path / "bag", "--out", out)
    assert_one_line_exit_2(code, err, says="no /joint_states message at or after the first law tick (t = 0.100 s; "
                                           "the last state: t = 0.045 s; the sim reached 0.200 s of 0.2 s)", out=out)


def test_a_bag_without_its_wall_time_has_no_realtime_factor(tmp_path, capsys):
    """A bag whose custom_data lacks wmm.wall_s (a recorder killed before it set it, then `wmm bag repair`): wall_s
    and realtime_factor are null in metrics.json, which is strict JSON (it was 0 and Infinity); the summary says
    the wall time is not recorded."""
    write_realtime_bag(tmp_path / "bag")  # (BagScript sets no wmm.wall_s)
    out = tmp_path / "an"
    code, stdout, err = analyze_cli(capsys, tmp_path / "bag", "--out", out, "--no-figures", "--min-law-coverage", "0")
    assert code == 0, err
    text = (out / "metrics.json").read_text()
    m = json.loads(text, parse_constant=lambda c: pytest.fail(f"metrics.json holds {c}: not JSON"))
    assert m["wall_s"] is None and m["realtime_factor"] is None
    assert "real-time factor – (the wall time is not recorded)" in stdout


def test_metrics_are_json_native_at_the_source():
    """json_native (where metrics are assembled): numpy scalars and arrays become Python's, nested too; what json
    cannot write is a TypeError there. compute_metrics returns only Python values, also for numpy extras (a
    plant's slip metrics, a numpy.bool like the one that once made json refuse metrics.json)."""
    from wmm_control.metrics import compute_metrics, json_native

    got = json_native({"a": np.bool_(False), "b": np.int64(3), "c": [np.float32(0.5), (np.int8(1),)],
                       "d": np.arange(2.0), "e": {"f": None, "g": np.str_("x")}})
    assert got == {"a": False, "b": 3, "c": [0.5, [1]], "d": [0.0, 1.0], "e": {"f": None, "g": "x"}}
    assert [type(x) for x in (got["a"], got["b"], got["c"][0], got["c"][1][0], got["d"][0], got["e"]["g"])] == \
        [bool, int, float, int, float, str]
    for bad in ({"a": {1, 2}}, {"a": Path("x")}, {1: 2.0}):
        with pytest.raises(TypeError):
            json_native(bad)
    n = 8
    ts = {"t": np.arange(n) * 0.001, "e": np.full((n, 1), 0.1), "mu": np.ones((n, 1)), "tau": np.zeros((n, 1))}
    m = compute_metrics(ts, a=[1.0], b=[1.0], tau_max=1.0, scenario="s", controller="c", plant="p", outputs=["y"],
                        actuators=["u"], wall_s=None, extra={"slip": np.float64(0.25), "flag": np.bool_(True)})
    assert {type(x) for _, x in json_values(m)} <= {str, int, float, bool, type(None)}
    assert (m["slip"], m["flag"], m["wall_s"], m["realtime_factor"]) == (0.25, True, None, None)
