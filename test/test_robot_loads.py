"""The robot file is loaded once per experiment: one read of its text, one MuJoCo parse and compile, one
description, one Pinocchio build (the true and the nominal model are that build and a scaled copy of it).

Every entry point that parses a robot file is wrapped and counted, by kind, while an experiment is set up and run:
the headless runner on either plant, the analysis and the render of a bag, the composed stack (three nodes, one
file) and a fresh sim or controller node.
"""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

import wmm_control.model.loaded as loaded_module
from wmm_control.model.description import MODELS_DIR
from wmm_control.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config" / "default.yaml"
SAMPLE = ROOT / "bags" / "sample_paper_fig5_9_2s"
ONCE = {"read": 1, "mujoco_parse": 1, "mujoco_compile": 1, "description": 1, "pinocchio": 1}
#: the entry points that read a robot file, by kind
PARSERS = {
    "mujoco_parse": [(mujoco.MjModel, "from_xml_path"), (mujoco.MjModel, "from_xml_string"),
                     (mujoco.MjModel, "from_binary_path"), (mujoco.MjSpec, "from_file"), (mujoco.MjSpec, "from_string")],
    "pinocchio": [(pin, "buildModelFromMJCF"), (pin, "buildModelsFromMJCF"), (pin, "buildModelFromMJCFAndRootJoint"),
                  (pin, "buildModelAndConstraintsFromMJCF"), (pin, "buildModelsAndConstraintsFromMJCF")],
    "description": [(loaded_module, "read_description")],
}


@pytest.fixture
def loads(monkeypatch) -> Counter:
    """Counts of robot-file reads, parses, compiles and builds (by kind) from here to the end of the test."""
    n: Counter = Counter()

    def counted(kind, fn, static):
        def wrapper(*args, **kwargs):
            n[kind] += 1
            return fn(*args, **kwargs)
        return staticmethod(wrapper) if static else wrapper

    for kind, entries in PARSERS.items():
        for owner, name in entries:
            if hasattr(owner, name):
                monkeypatch.setattr(owner, name, counted(kind, getattr(owner, name), isinstance(owner, type)))
    monkeypatch.setattr(mujoco.MjSpec, "compile", counted("mujoco_compile", mujoco.MjSpec.compile, False))
    read_text = Path.read_text

    def read(self, *args, **kwargs):
        if self.suffix == ".xml" and self.resolve().parent == MODELS_DIR:
            n["read"] += 1
        return read_text(self, *args, **kwargs)

    monkeypatch.setattr(Path, "read_text", read)
    return n


def _kinds(n: Counter) -> dict:
    return {k: n[k] for k in ONCE}


@pytest.mark.parametrize("plant", ["ideal", "mujoco"])
def test_a_headless_experiment_loads_the_robot_once(loads, plant):
    from wmm_control.runner import build_experiment, run

    scn = load_scenario(CONFIG, [f"sim.plant={plant}"])
    assert scn.controller["model.nominal_scale"] != 1.0  # two kinds of Pinocchio model: the true and the nominal
    exp = build_experiment(scn, duration=0.01)
    ts, metrics = run(exp, progress=False)
    assert _kinds(loads) == ONCE
    assert metrics["steps"] == 10 and metrics["finite"]
    true_model, nominal_model = exp.plant.robot.dynamics.model, exp.nominal.dynamics.model
    assert nominal_model is exp.robot.pinocchio(0.8) and true_model is exp.robot.pinocchio(1.0)
    assert np.isclose(nominal_model.inertias[1].mass, 0.8 * true_model.inertias[1].mass)
    assert exp.plant.robot.dynamics.data is not exp.nominal.dynamics.data  # the models shared, the scratch not


def test_the_payload_is_compiled_from_the_loaded_spec_not_a_second_parse(loads):
    from wmm_control.runner import build_experiment

    exp = build_experiment(load_scenario(CONFIG, ["sim.plant=mujoco", "sim.payload.mass=1.5"]), duration=0.01)
    assert _kinds(loads) == {**ONCE, "mujoco_compile": 2}  # the file's model, and the plant's with the payload
    assert exp.plant.model.nbody == exp.robot.mj_model.nbody + 1


def test_the_plant_model_is_the_loaded_one_byte_for_byte_set_up_for_the_sim():
    """The plant copies the compiled model and sets its timestep: the same bytes as compiling the file with it."""
    from wmm_control.model.loaded import load_robot
    from wmm_sim.mujoco_model import compile_model

    robot = load_robot("wmm_2_1.xml")
    tau = np.full(robot.mj_model.nu, 7.0)
    mine = compile_model(robot, physics_dt=0.0004, payload_mass=0.0, tau_max=tau)
    spec = mujoco.MjSpec.from_file(str(robot.path))
    spec.option.timestep = 0.0004
    theirs = spec.compile()
    theirs.actuator_ctrllimited[:] = 1
    theirs.actuator_ctrlrange[:] = np.column_stack([-tau, tau])

    def blob(m) -> bytes:
        buf = np.zeros(mujoco.mj_sizeModel(m), dtype=np.uint8)
        mujoco.mj_saveModel(m, None, buf)
        return buf.tobytes()

    assert blob(mine) == blob(theirs) and robot.mj_model.opt.timestep != 0.0004  # the loaded model untouched


def test_the_analysis_and_the_render_of_a_bag_load_the_robot_once(loads, tmp_path, monkeypatch):
    """`wmm analyze` and `wmm render` read the robot file once (the render needs no Pinocchio model)."""
    from wmm_control.bag.analysis import analyze
    from wmm_control.render.frames import make_clip, reference_path

    run, _ = analyze(SAMPLE, tmp_path / "out", figures=True)
    assert _kinds(loads) == {**ONCE, "pinocchio": 0}
    loads.clear()
    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL", "egl"))
    from wmm_control.cli import main as wmm
    from wmm_control.render import RenderError
    from wmm_control.render.scene import SceneRenderer

    try:
        SceneRenderer(run.robot, width=32, height=32).close()
    except RenderError:  # no offscreen OpenGL: what the render reads before it draws
        clip = make_clip(run, fps=5)
        assert len(reference_path(run, 1.0)) and len(clip)
        assert _kinds(loads) == {**ONCE, "pinocchio": 0}
        return
    loads.clear()
    assert wmm(["render", str(SAMPLE), "--out", str(tmp_path / "run.gif"), "--width", "64", "--height", "48",
                "--fps", "2", "--no-progress"]) == 0
    assert _kinds(loads) == {**ONCE, "pinocchio": 0}


@pytest.fixture
def stack_context(private_domain):
    """A context whose arguments carry the params file (as `ros2 run wmm_control stack_node` gets them)."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, args=["--ros-args", "--params-file", str(CONFIG), "-p", "wmm_sim:viz_rate_hz:=10.0"])
    yield ctx
    rclpy.try_shutdown(context=ctx)


def test_the_composed_stack_loads_the_robot_once_for_its_three_nodes(loads, stack_context):
    from wmm_control.nodes.stack_node import build_stack

    sim, reference, controller = build_stack(stack_context)
    try:
        assert _kinds(loads) == ONCE  # the markers (viz_rate_hz > 0) read the same loaded model
        assert sim.robot is reference.robot is controller.robot
    finally:
        for node in (controller, reference, sim):
            node.destroy_node()


@pytest.mark.parametrize("node", ["sim", "controller"])
def test_a_fresh_node_loads_the_robot_once(loads, context, node):
    from wmm_control.nodes.ros_params import to_overrides

    scn = load_scenario(CONFIG)
    if node == "sim":
        from wmm_sim.nodes.sim_node import SimNode

        made = SimNode(context=context, parameter_overrides=to_overrides({**scn.sim, "viz_rate_hz": 10.0}))
    else:
        from wmm_control.nodes.controller_node import ControllerNode

        made = ControllerNode(context=context, parameter_overrides=to_overrides(scn.controller))
    try:
        assert _kinds(loads) == ONCE
    finally:
        made.destroy_node()
