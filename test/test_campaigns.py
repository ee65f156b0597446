"""`wmm sweep` and `wmm tune` end to end (issue 18), on local processes and on a local Ray with 2 workers.

- a sweep gives the same results.csv on both backends (bytes), its rows are the metrics `wmm run --set` gives for
  the same point, an infeasible point is a row (the reason, (17)) and not a failure, and bad input is one line
  and exit 2 with nothing written;
- a study of 16 trials on 2 workers improves the objective of config/default.yaml on its scenario set, best.yaml
  is a params file `wmm run` takes and passes the held-out set with 0 violations; points that fail the SPR
  conditions (48) are pruned and never simulated; the study resumes from its storage.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from wmm_control.campaign.tuning import TuneSpec, run_tune
from wmm_control.cli import main as wmm

pytestmark = pytest.mark.timeout(600)

ROOT = Path(__file__).resolve().parents[1]
CONFIG = "config/default.yaml"
SWEEP = ["sweep", "--config", CONFIG, "--vary", "sim.payload.mass=0.0:2.0", "--vary", "reference.omega=-0.2,0.2",
         "--grid", "2", "--duration", "1.0", "--workers", "2", "--no-progress"]


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory):
    """The same 4-run sweep on both backends."""
    out = {}
    for backend in ("local", "ray"):
        d = tmp_path_factory.mktemp(f"sweep_{backend}")
        assert wmm(SWEEP + ["--backend", backend, "--out", str(d)]) == 0
        out[backend] = d
    return out


def test_sweep_rows_are_identical_on_local_and_ray(sweeps):
    local, ray = ((sweeps[b] / "results.csv").read_bytes() for b in ("local", "ray"))
    assert local == ray
    rows = _rows(sweeps["local"] / "results.csv")
    assert [r["run"] for r in rows] == ["0", "1", "2", "3"]
    assert [(r["sim.payload.mass"], r["reference.omega"]) for r in rows] == [
        ("0.0", "-0.2"), ("0.0", "0.2"), ("2.0", "-0.2"), ("2.0", "0.2")]
    assert all(r["status"] == "ok" for r in rows)
    s = json.loads((sweeps["ray"] / "summary.json").read_text())
    assert s["backend"] == "ray" and s["runs"] == 4 and s["violation_free"] == sum(
        r["ppf_violations"] == "0" and r["diverged"] == "False" for r in rows)
    margins = [float(r["ppf_min_margin"]) for r in rows]
    assert s["worst_margin"]["ppf_min_margin"] == min(margins)
    assert (sweeps["local"] / "region.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_sweep_row_is_what_wmm_run_gives_for_its_point(sweeps, tmp_path):
    row = _rows(sweeps["local"] / "results.csv")[2]  # payload 2 kg, clockwise
    assert wmm(["run", "--config", CONFIG, "--duration", "1.0", "--set", "sim.payload.mass=2.0",
                "--set", "reference.omega=-0.2", "--no-progress", "--json", "--out", str(tmp_path)]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert float(row["ppf_min_margin"]) == m["ppf_min_margin"] and int(row["ppf_violations"]) == m["ppf_violations"]
    for key in ("rms_error", "rms_error_steady", "max_abs_error_steady"):
        assert [float(row[f"{key}[{n}]"]) for n in m["outputs"]] == m[key], key
    assert [float(row[f"max_abs_torque[{a}]"]) for a in m["actuators"]] == m["max_abs_torque"]
    assert "wall_s" not in row and "realtime_factor" not in row  # the machine's, not the run's


def test_an_infeasible_point_is_a_row_with_its_reason(tmp_path, capsys):
    """q0 of the second arm joint at −2.0 rad puts e(0) = π/4 + 2 outside the envelope (−2.5, 2.5): (17)."""
    assert wmm(["sweep", "--config", CONFIG, "--vary", "sim.q0[4]=-2.0,-0.7853981633974483", "--duration", "0.2",
                "--workers", "1", "--no-progress", "--out", str(tmp_path)]) == 0
    rows = _rows(tmp_path / "results.csv")
    assert [r["status"] for r in rows] == ["infeasible", "ok"]
    assert "(17)" in rows[0]["error"] and rows[0]["ppf_min_margin"] == ""
    assert "1 infeasible" in capsys.readouterr().out


@pytest.mark.parametrize("extra, words", [
    (["--vary", "sim.payload.mas=0.0:1.0"], "unknown parameter"),
    (["--vary", "sim.payload.mass=0.0:1.0", "--grid", "2", "--samples", "3"], "not allowed with"),
    ([], "at least one --vary"),
    (["--vary", "sim.payload.mass=0.0:1.0", "--workers", "0"], "--workers 0"),
])
def test_bad_sweep_input_is_one_line_and_exit_2_nothing_written(tmp_path, extra, words):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "wmm_control.cli", "sweep", "--config", CONFIG, "--duration", "0.2",
                        "--out", str(out), *extra], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and words in r.stderr, r.stderr
    last = r.stderr.strip().splitlines()[-1]  # argparse prints its usage first
    assert last.startswith("wmm sweep: error:") and words in last and "Traceback" not in r.stderr
    assert not out.exists()


def test_tune_improves_on_default_and_best_passes_the_held_out_set(tmp_path):
    spec = TuneSpec(CONFIG, trials=16, duration=8.0, seed=0)
    report, lines, code = run_tune(spec, tmp_path, backend="local", workers=2, show_progress=False)
    assert code == 0, lines
    assert report["objective_best"] < report["objective_input"], lines
    assert report["summary"]["best_held_out"]["violations"] == 0, lines
    assert report["summary"]["input_held_out"]["violations"] == 0, lines  # the held-out set is passable
    assert report["trials_complete"] == 16
    # best.yaml is a params file the CLI runs, and it holds the best trial's values
    run = tmp_path / "best_run"
    assert wmm(["run", "--config", str(tmp_path / "best.yaml"), "--duration", "0.5", "--no-progress", "--json",
                "--out", str(run)]) == 0
    from wmm_control.scenario import load_scenario
    best = load_scenario(tmp_path / "best.yaml")
    assert best.controller["gains.kp"] == [report["best_params"]["controller.gains.kp[*]"]] * 4
    assert best.controller["nn.kn"] == report["best_params"]["controller.nn.kn"]
    assert (tmp_path / "report.md").read_text().count("held_out") == 4  # one row per held-out scenario


def test_infeasible_points_are_pruned_unsimulated_and_the_study_resumes(tmp_path):
    """K_D over [0.5, 2.0] with β1 = 1 (default.yaml): k_d − β1 ≤ 0 below 1, Lemma 1 (iii) of (48) fails."""
    import optuna

    spec = TuneSpec(CONFIG, trials=3, duration=0.3, seed=1, vary=("controller.gains.kd[*]=0.5:2.0",),
                    min_margin=0.0)
    report, lines, code = run_tune(spec, tmp_path, backend="local", workers=1, show_progress=False)
    study = optuna.load_study(study_name="wmm_tune", storage=f"sqlite:///{tmp_path / 'study.db'}")
    pruned = [t for t in study.trials if t.state == optuna.trial.TrialState.PRUNED]
    simulated = [t for t in study.trials if "scenarios" in t.user_attrs]
    assert len(simulated) == 3 and all(t.params["controller.gains.kd[*]"] >= 1.0 for t in simulated)
    assert pruned and all("(48)" in t.user_attrs["infeasible"] and "scenarios" not in t.user_attrs for t in pruned)
    assert all(t.params["controller.gains.kd[*]"] < 1.0 for t in pruned)
    assert report["runs_this_call"] == 3 * 5  # 5 scenarios per simulated trial, none for a pruned one
    # resume: 2 more simulated trials; another duration is refused (another study)
    report2, _, _ = run_tune(TuneSpec(**{**spec.__dict__, "trials": 5}), tmp_path, workers=1, show_progress=False)
    assert report2["trials_complete"] == 5 and report2["runs_this_call"] == 2 * 5
    from wmm_control.errors import ConfigError
    with pytest.raises(ConfigError, match="another duration"):
        run_tune(TuneSpec(**{**spec.__dict__, "duration": 0.4}), tmp_path, workers=1, show_progress=False)


def test_a_local_ray_listens_on_loopback_only():
    """The local cluster `--backend ray` starts binds every socket of its processes to 127.0.0.1."""
    import shutil

    from wmm_control.campaign.execute import RayBackend
    if shutil.which("ss") is None:
        pytest.skip("no `ss` (iproute2) to list the sockets")
    backend = RayBackend(2)
    try:
        listing = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True, timeout=30).stdout
    finally:
        backend.close()
    ray_lines = [line for line in listing.splitlines() if any(p in line for p in ("raylet", "gcs_server", "ray::"))]
    assert ray_lines, listing
    for line in ray_lines:
        local = line.split()[3]  # State Recv-Q Send-Q Local:Port Peer:Port Process
        assert local.startswith(("127.0.0.1:", "[::ffff:127.0.0.1]:")), line


def test_a_ray_address_that_does_not_answer_is_one_line(tmp_path):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "wmm_control.cli", *SWEEP[:-3], "--backend", "ray", "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT, timeout=120,
                       env={**__import__("os").environ, "RAY_ADDRESS": "127.0.0.1:1"})
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "RAY_ADDRESS=127.0.0.1:1" in r.stderr, r.stderr
    assert not out.exists()


@pytest.mark.parametrize("extra, words", [
    (["--seed", "-1"], "--seed -1"),
    (["--min-margin", "0.7"], "--min-margin 0.7"),
    (["--torque-weight", "nan"], "--torque-weight nan"),
    (["--vary", "sim.payload.mass=0.0:1.0"], "controller parameters"),
    (["--scenarios", "config/default.yaml"], "expected a mapping 'scenarios:'"),
])
def test_bad_tune_input_is_one_line_and_exit_2_nothing_written(tmp_path, extra, words):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "wmm_control.cli", "tune", "--config", CONFIG, "--trials", "2",
                        "--out", str(out), *extra], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and words in r.stderr, r.stderr
    assert not out.exists()
