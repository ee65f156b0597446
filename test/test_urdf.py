"""robot_description: the URDF generated from each robot file, checked by a reader we did not write —
Pinocchio builds one model from the URDF and one from the MJCF file, and they must agree: the same joints,
each body's mass, centre of mass and inertia, and the placement of every body relative to the chassis at
random joint angles (1e-9)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from wmm_control.model.loaded import load_robot
from wmm_control.model.urdf import BASE_LINK

ROBOTS = ["wmm_1_1.xml", "wmm_1_2.xml", "wmm_2_0.xml", "wmm_2_1.xml", "wmm_3_0.xml"]


def _models(robot_file: str):
    loaded = load_robot(robot_file)
    text = loaded.urdf()
    urdf = pin.buildModelFromXML(text)
    mjcf = pin.buildModelFromMJCF(str(loaded.path))
    return loaded, text, urdf, mjcf


@pytest.mark.parametrize("robot_file", ROBOTS)
def test_the_urdf_is_the_mjcf_model(robot_file):
    loaded, text, urdf, mjcf = _models(robot_file)
    assert loaded.urdf() is text  # generated once
    names_u = [urdf.names[i] for i in range(1, urdf.njoints)]
    names_m = [mjcf.names[i] for i in range(2, mjcf.njoints)]  # (joint 1: the chassis' free joint)
    assert sorted(names_u) == sorted(names_m) and mjcf.joints[1].shortname() == "JointModelFreeFlyer"
    # the chassis is the URDF's root: its inertia is the root body's (Pinocchio keeps it on the universe)
    mass_u = sum(urdf.inertias[i].mass for i in range(urdf.njoints))
    mass_m = sum(mjcf.inertias[i].mass for i in range(mjcf.njoints))
    assert mass_u == pytest.approx(mass_m, rel=1e-12) and mass_u > 20.0
    for i, name in enumerate(names_u, start=1):
        Iu, Im = urdf.inertias[i], mjcf.inertias[mjcf.getJointId(name)]
        assert Iu.mass == pytest.approx(Im.mass, rel=1e-12), name
        assert np.allclose(Iu.lever, Im.lever, atol=1e-12), name
        assert np.allclose(Iu.inertia, Im.inertia, atol=1e-12), name
    du, dm = urdf.createData(), mjcf.createData()
    rng = np.random.default_rng(3)
    for _ in range(5):
        angles = {name: rng.uniform(-np.pi, np.pi) for name in names_u}

        def put(model, q, name):  # (a continuous joint is (cos, sin) in Pinocchio's q, a revolute one the angle)
            jm = model.joints[model.getJointId(name)]
            a = angles[name]
            q[jm.idx_q:jm.idx_q + jm.nq] = [np.cos(a), np.sin(a)] if jm.nq == 2 else [a]

        qu, qm = pin.neutral(urdf), pin.neutral(mjcf)
        qm[:7] = [0.3, -0.2, 0.1, 0, 0, np.sin(0.35), np.cos(0.35)]  # the chassis anywhere: relative placements
        for name in names_u:
            put(urdf, qu, name)
            put(mjcf, qm, name)
        pin.forwardKinematics(urdf, du, qu)
        pin.forwardKinematics(mjcf, dm, qm)
        base = dm.oMi[1]
        for name in names_u:
            rel = base.inverse() * dm.oMi[mjcf.getJointId(name)]
            got = du.oMi[urdf.getJointId(name)]
            assert np.allclose(got.translation, rel.translation, atol=1e-9), name
            assert np.allclose(got.rotation, rel.rotation, atol=1e-9), name


def test_the_urdf_names_follow_rep_105_and_carry_the_actuator_limits():
    loaded, text, urdf, _ = _models("wmm_2_0.xml")
    assert f'<link name="{BASE_LINK}">' in text and 'name="chassis"' not in text
    assert text.count("<joint ") == 4 and 'type="continuous"' in text
    assert 'effort="20.0"' in text
    assert urdf.names[1] in loaded.description.actuator_joints or urdf.names[1].startswith("wheel")


def test_rpy_is_the_rotation_of_the_quaternion_as_urdf_reads_it():
    """URDF's rpy (fixed axes x, y, z: R = Rz(y) Ry(p) Rx(r)) of random unit quaternions and of the gimbal-lock
    ones, checked with Pinocchio's rpyToMatrix against its own quaternion → matrix."""
    from wmm_control.model.urdf import rpy

    rng = np.random.default_rng(5)
    quats = [q / np.linalg.norm(q) for q in rng.standard_normal((200, 4))]
    quats += [np.array([np.cos(0.3), 0, np.sin(0.3) * s, 0]) for s in (1.0, -1.0)]  # (pitch ±0.6)
    quats += [np.array([1, 0, 1, 0]) / np.sqrt(2), np.array([1, 0, -1, 0]) / np.sqrt(2)]  # pitch ±π/2
    for w, x, y, z in quats:
        R = pin.Quaternion(w, x, y, z).toRotationMatrix()
        assert np.allclose(pin.rpy.rpyToMatrix(*rpy([w, x, y, z])), R, atol=1e-9), (w, x, y, z)


def test_the_sim_publishes_the_urdf_on_robot_description_for_a_late_subscriber(context):
    """A subscriber that joins after the sim started still gets it (transient local, as robot_state_publisher),
    and it is the robot file's URDF; the MuJoCo plant's file, type (1,1)."""
    import time

    from rclpy.node import Node
    from std_msgs.msg import String

    from wmm_control import topics
    from wmm_control.nodes import qos
    from wmm_control.nodes.ros_params import to_overrides
    from wmm_control.nodes.spin import make_executor
    from wmm_control.scenario import load_scenario
    from wmm_sim.nodes.sim_node import SimNode

    scn = load_scenario("config/type_1_1.yaml", ["sim.duration=0.0"])
    sim = SimNode(context=context, parameter_overrides=to_overrides(scn.sim))
    late = Node("late_viewer", context=context)
    got = []
    late.create_subscription(String, topics.ROBOT_DESCRIPTION, lambda m: got.append(m.data), qos.DESCRIPTION_QOS)
    ex = make_executor(context)
    for n in (sim, late):
        ex.add_node(n)
    end = time.monotonic() + 10.0
    while not got and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    try:
        assert got == [load_robot("wmm_1_1.xml").urdf()]
        assert pin.buildModelFromXML(got[0]).njoints > 4
    finally:
        ex.shutdown()
        late.destroy_node()
        sim.destroy_node()
