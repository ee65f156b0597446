"""`wmm run` and the scenario loader: bad input gives one line and exit code 2; good input writes the schema."""

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from wmm_control.errors import ConfigError
from wmm_control.params import SCHEMAS
from wmm_control.scenario import CONFIG_DIR, load_scenario

METRIC_KEYS = {"scenario", "controller", "plant", "duration_s", "dt_s", "steps", "outputs", "actuators",
               "ppf_violations", "ppf_min_margin", "rms_error", "rms_error_transient", "rms_error_steady",
               "max_abs_error_steady", "max_abs_torque", "saturation_fraction", "finite", "wall_s", "realtime_factor"}


def wmm(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "wmm_control.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120)


def test_run_writes_metrics_and_timeseries(tmp_path):
    """`wmm run` writes metrics.json with every DESIGN.md key and timeseries.npz with one row per step."""
    r = wmm("run", "--config", "config/paper_fig5_9.yaml", "--duration", "0.2", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert METRIC_KEYS <= set(m)
    assert m["steps"] == 200 and m["outputs"] == ["x_R", "y_R", "arm_joint1", "arm_joint2"]
    ts = np.load(tmp_path / "timeseries.npz")
    for key, cols in (("t", None), ("y", 4), ("y_d", 4), ("e", 4), ("mu", 4), ("eps", 4), ("z", 4), ("tau", 4),
                      ("q", 5), ("v", 4)):
        assert ts[key].shape[0] == 200 and (cols is None or ts[key].shape[1] == cols), key


def write(tmp_path, text, name="s.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize("content,expect", [
    ("wmm_sim: [1, 2", "malformed YAML"),
    ("wmm_controller:\n  ros__parameters:\n    gainz:\n      kp: [1.0]\n", "unknown parameter 'gainz.kp'"),
    ("wmm_controller:\n  ros__parameters:\n    rate_hz: 1000\n", "expected a double"),
    ("wmm_controller:\n  ros__parameters:\n    gains:\n      kp: [50.0, 50.0]\n", "gains.kp: expected 4 values"),
    ("wmm_controller:\n  ros__parameters:\n    gains:\n      kd: [5.0, 5.0, 5.0, 5.0]\n", "not SPR"),
    ("wmm_sim:\n  ros__parameters:\n    dt: -1.0\n", "expected a value in"),
    ("wmm_sim:\n  ros__parameters:\n    model:\n      description: nowhere.xml\n", "not found"),
    ("wmm_sim:\n  ros__parameters:\n    q0: [9.0, 0.0, 0.0, 0.0, 0.0]\n", "violates (17)"),
    ("wmm_planner:\n  ros__parameters: {}\n", "unknown node"),
    ("wmm_sim:\n  plant: ideal\n", "ros__parameters"),
])
def test_bad_scenarios_fail_in_one_line_with_exit_2(tmp_path, content, expect):
    """Malformed files, typos, wrong types/lengths/ranges, missing robot file, (17) violated → one line, exit 2."""
    r = wmm("run", "--config", write(tmp_path, content), "--duration", "0.01", "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert expect in lines[0]
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_bad_set_override_fails_cleanly(tmp_path):
    """--set with an unknown name or a bad value is refused before anything runs."""
    r = wmm("run", "--config", "config/paper_fig5_9.yaml", "--set", "controller.ppf.mu0=[1.0]",
            "--out", str(tmp_path))
    assert r.returncode == 2 and "ppf.mu0" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_every_shipped_config_loads_strictly_as_ros_params_files():
    """config/*.yaml: known names, ROS-typed values (doubles written with a decimal point), sections per node."""
    files = sorted(CONFIG_DIR.glob("*.yaml"))
    assert {"paper_fig5_9.yaml", "paper_fig10.yaml", "paper_fig10_baseline.yaml"} <= {f.name for f in files}
    for f in files:
        scn = load_scenario(f)
        doc = yaml.safe_load(f.read_text())
        # keyed /**/<node> (rcl: the node in any namespace)
        assert {k.removeprefix("/**/") for k in doc} <= set(SCHEMAS) and all(k.startswith("/**/") for k in doc)
        assert all("ros__parameters" in s for s in doc.values())
        assert scn.sim["plant"] in ("ideal", "mujoco")


def test_loader_refuses_an_integer_where_ros_wants_a_double(tmp_path):
    """ROS 2 would reject `kp: [50, 50, 50, 50]` for a double array; so does the loader, naming the fix."""
    p = write(tmp_path, "wmm_controller:\n  ros__parameters:\n    gains:\n      kp: [50, 50, 50, 50]\n")
    with pytest.raises(ConfigError, match=r"write 50\.0"):
        load_scenario(p)


def test_a_singular_start_is_refused(tmp_path):
    """(2,1) with the steering at the angle where P_R cannot move sideways: J(q0) singular → one line, exit 2."""
    r = wmm("run", "--config", "config/type_2_1.yaml", "--set", "sim.q0=[2.0, 0.0, 0.0, -0.46444838, -0.785, -0.785]",
            "--duration", "0.01", "--out", str(tmp_path))
    assert r.returncode == 2 and "singular" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


@pytest.mark.parametrize("value,fix", [("[50,50,50,50]", "write 50.0"), ("[50.0, 50, 50.0, 50.0]", "write 50.0")])
def test_set_and_the_same_line_in_a_file_are_refused_alike(tmp_path, value, fix):
    """`--set controller.gains.kp=VALUE` and the line `kp: VALUE` in a file: both refused in one line, exit 2,
    with the fix to write (the nodes refuse integers for a double array too)."""
    as_set = wmm("run", "--config", "config/paper_fig5_9.yaml", "--set", f"controller.gains.kp={value}",
                 "--duration", "0.01", "--out", str(tmp_path / "a"))
    in_file = wmm("run", "--config", write(tmp_path, f"wmm_controller:\n  ros__parameters:\n    gains:\n"
                                                     f"      kp: {value}\n"), "--duration", "0.01",
                  "--out", str(tmp_path / "b"))
    for r in (as_set, in_file):
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
        assert "gains.kp" in lines[0] and fix in lines[0], lines[0]
    assert "s.yaml:4 [wmm_controller]" in in_file.stderr and "--set [wmm_controller]" in as_set.stderr


def test_set_reads_numbers_as_ros_does():
    """On the command line as in a file: 1e-3 is a double (ROS 2's typing, not YAML 1.1's string), 10 an integer."""
    scn = load_scenario(None, ["sim.dt=1e-3", "controller.nn.hidden=10", "sim.plant='mujoco'"])
    assert scn.sim["dt"] == 0.001 and scn.controller["nn.hidden"] == 10 and scn.sim["plant"] == "mujoco"
    with pytest.raises(ConfigError, match=r"duration: expected a double \(write 10\.0"):
        load_scenario(None, ["sim.duration=10"])



def test_a_mujoco_gl_backend_that_cannot_load_is_one_line(monkeypatch):
    """`import mujoco` loads the OpenGL backend MUJOCO_GL names (with PyOpenGL 3, MUJOCO_GL=osmesa without
    libOSMesa raised AttributeError inside it): with MUJOCO_GL set, that failure is a one-line ModelError (a
    WmmError: the CLI's exit 2) saying to unset it; without MUJOCO_GL the original error is not hidden."""
    import builtins
    import sys as _sys

    from wmm_control.errors import ModelError
    from wmm_control.model.description import import_mujoco

    real_import = builtins.__import__

    def failing(name, *args, **kw):
        if name == "mujoco":
            raise AttributeError("'NoneType' object has no attribute 'glGetError'")
        return real_import(name, *args, **kw)

    monkeypatch.delitem(_sys.modules, "mujoco", raising=False)
    monkeypatch.setattr(builtins, "__import__", failing)
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    with pytest.raises(ModelError) as err:
        import_mujoco()
    text = str(err.value)
    assert "\n" not in text and "MUJOCO_GL=osmesa" in text and "unset MUJOCO_GL" in text and "glGetError" in text
    monkeypatch.delenv("MUJOCO_GL")
    with pytest.raises(AttributeError):
        import_mujoco()
