"""Every platform type (m,s): kinematics (1)-(2), (7)-(13) against the wheels' constraints, the reduced
dynamics (3)-(5) as physics, singularities of J, and a short closed loop on the exact-model plant per type.

The wheel layouts below are written out by hand (not read from the robot files), so that the constraint
tests check the platform module's Q(γ), b(γ) and the robot files against an independent statement of
Campion, Bastin and d'Andréa-Novel's conditions: a conventional wheel with centre c and heading f(γ) in the
chassis frame neither slips sideways, nᵀ(u + ω ẑ×c) = 0 with n = ẑ×f, nor at the contact point; a Swedish
(omni) wheel only rolls, fᵀ(v_contact) = 0.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from wmm_control.errors import ConfigError, ModelError, SingularityError
from wmm_control.model import build_robot, load_description
from wmm_control.model.kinematics import rot_T
from wmm_control.runner import build_experiment, run
from wmm_control.scenario import load_scenario
from wmm_sim.plants import make_plant

THETA_D = np.array([np.pi / 4, np.pi / 4])
TYPES = ["3_0", "2_0", "2_1", "1_1", "1_2"]
S60, C60 = math.sin(math.pi / 3), 0.5

#: (joint, centre (x, y) [m], heading f at γ = 0, index of its steering joint or -1, omni) per type.
WHEELS = {
    "3_0": [("wheel_omni_1", (0.125, 0.25 * S60), (S60, -C60), -1, True),
            ("wheel_omni_2", (-0.25, 0.0), (0.0, 1.0), -1, True),
            ("wheel_omni_3", (0.125, -0.25 * S60), (-S60, -C60), -1, True)],
    "2_0": [("wheel_left", (0.0, 0.25), (1.0, 0.0), -1, False),
            ("wheel_right", (0.0, -0.25), (1.0, 0.0), -1, False)],
    "2_1": [("wheel_front", (0.0, 0.0), (1.0, 0.0), 0, False),
            ("wheel_omni_left", (-0.5, 0.25), (1.0, 0.0), -1, True),
            ("wheel_omni_right", (-0.5, -0.25), (1.0, 0.0), -1, True)],
    "1_1": [("wheel_rear_left", (0.0, 0.25), (1.0, 0.0), -1, False),
            ("wheel_rear_right", (0.0, -0.25), (1.0, 0.0), -1, False),
            ("wheel_front", (0.6, 0.0), (1.0, 0.0), 0, False)],
    "1_2": [("wheel_rear", (-0.35, 0.0), (1.0, 0.0), 0, False),
            ("wheel_front", (0.35, 0.0), (1.0, 0.0), 1, False)],
}


@pytest.fixture(scope="module", params=TYPES)
def robot(request):
    """The exact model of one type, with the paper's θ_d."""
    return build_robot(f"wmm_{request.param}.xml", THETA_D)


def _key(robot) -> str:
    return robot.desc.platform.key


def random_state(robot, rng):
    """A random (q, v): any position and heading, steering within ±1.2 rad, arm within ±3 rad."""
    d = robot.desc
    q = np.concatenate((rng.normal(size=2), [rng.uniform(-4, 4)], rng.uniform(-1.2, 1.2, d.platform.s),
                        rng.uniform(-3, 3, d.n)))
    v = rng.normal(size=d.p) * 0.7
    return q, v


def _heading(f0, gamma, k):
    if k < 0:
        return np.asarray(f0)
    c, s = math.cos(gamma[k]), math.sin(gamma[k])
    return np.array([c * f0[0] - s * f0[1], s * f0[0] + c * f0[1]])


def _sliding_rows(key, gamma):
    """Rows [n_x, n_y, nᵀ(ẑ×c)] acting on the body twist [u_x, u_y, ω] (Campion's C₁(β))."""
    rows = []
    for _, c, f0, k, omni in WHEELS[key]:
        if omni:
            continue
        f = _heading(f0, gamma, k)
        n = np.array([-f[1], f[0]])
        rows.append([n[0], n[1], n @ np.array([-c[1], c[0]])])
    return np.array(rows).reshape(-1, 3)


def test_robot_files_have_the_hand_written_layout(robot):
    """The description read from MJCF has exactly the wheels (roles, centres, headings, steering) listed here."""
    got = {w.joint: w for w in robot.desc.wheels}
    want = WHEELS[_key(robot)]
    assert sorted(got) == sorted(w[0] for w in want)
    for joint, c, f0, k, omni in want:
        w = got[joint]
        assert w.center == pytest.approx(c, abs=1e-9) and w.forward == pytest.approx(f0, abs=1e-9)
        assert (w.steer, w.omni) == (k, omni)
    assert robot.desc.p == len(robot.desc.actuators) == robot.desc.platform.m + robot.desc.platform.s + 2


def test_G_columns_satisfy_every_sliding_constraint_and_span_the_mobility(robot):
    """For random φ, γ: every column of G (8) (through H (7), world frame) keeps each conventional wheel
    from slipping sideways; the constraints have rank 3 − m (δ_m = m) and [Q; bᵀ] has rank m."""
    rng = np.random.default_rng(10)
    pf = robot.desc.platform
    m, s = pf.m, pf.s
    for _ in range(20):
        q, _ = random_state(robot, rng)
        gamma = q[3:3 + s]
        G = robot.outputs.H(q)[:3 + s, :m + s]  # X = I: μ = v
        rows = _sliding_rows(pf.key, gamma)
        for col in G.T:
            u = rot_T(q[2]).T @ col[0:2]  # world → body
            twist = np.array([u[0], u[1], col[2]])
            assert np.allclose(rows @ twist, 0.0, atol=1e-12)
        rank = np.linalg.matrix_rank(rows, tol=1e-9) if len(rows) else 0  # (3,0): no sliding constraint
        assert rank == 3 - m
        Qb = np.vstack((pf.Q(gamma, robot.desc.params), pf.b(gamma, robot.desc.params)))
        assert np.linalg.matrix_rank(Qb, tol=1e-9) == m
        assert np.allclose(G[3:, m:], np.eye(s))  # γ̇ = ω_s (8)


def test_S_wheel_rows_roll_without_slip_in_pinocchio(robot):
    """With q̇_full = S v, Pinocchio's velocity of each wheel's contact point (r below its centre) is zero
    for conventional wheels and has no component along the heading for omni wheels (rollers take the rest)."""
    import pinocchio as pin

    rng = np.random.default_rng(11)
    dyn, desc = robot.dynamics, robot.desc
    model, data = dyn.model, dyn.model.createData()
    s = desc.platform.s
    for _ in range(10):
        q, v = random_state(robot, rng)
        gamma = q[3:3 + s]
        pin.forwardKinematics(model, data, dyn.q_full(q), dyn.S(gamma) @ v)
        for w in desc.wheels:
            jid = model.getJointId(w.joint)
            oMi, vel = data.oMi[jid], data.v[jid]
            lin, ang = oMi.rotation @ vel.linear, oMi.rotation @ vel.angular
            v_contact = lin + np.cross(ang, [0.0, 0.0, -w.radius])
            assert abs(v_contact[2]) < 1e-12
            f_world = rot_T(q[2]) @ w.heading(gamma)
            if w.omni:
                assert abs(f_world @ v_contact[:2]) < 1e-12
                assert np.linalg.norm(v_contact[:2]) > 1e-6 or np.linalg.norm(v) < 1e-6  # rollers do move
            else:
                assert np.allclose(v_contact[:2], 0.0, atol=1e-12)


def test_J_Jdot_v_and_Sdot_v_against_finite_differences(robot):
    """J = ∂h/∂q H (11), J̇v = d/dt(J) v along q̇ = H v (12), Ṡv = d/dt(S) v, at random states."""
    rng = np.random.default_rng(12)
    om, dyn = robot.outputs, robot.dynamics
    s, h = robot.desc.platform.s, 1e-6
    for _ in range(5):
        q, v = random_state(robot, rng)
        qd = om.H(q) @ v
        assert np.allclose(om.J(q) @ v, (om.h(q + h * qd) - om.h(q - h * qd)) / (2 * h), atol=1e-8)
        Jdv_fd = (om.J(q + h * qd) - om.J(q - h * qd)) @ v / (2 * h)
        assert np.allclose(om.Jdot_v(q, v), Jdv_fd, atol=1e-7)
        g, gd = q[3:3 + s], qd[3:3 + s]
        Sdv_fd = (dyn.S(g + h * gd) - dyn.S(g - h * gd)) @ v / (2 * h)
        assert np.allclose(dyn.Sdot_v(g, gd, v), Sdv_fd, atol=1e-7)


def test_M_a_symmetric_positive_definite_and_B_a_invertible(robot):
    """M_a = Sᵀ M S (5) is SPD at random states; B_a = Sᵀ E_act is square and well conditioned."""
    rng = np.random.default_rng(13)
    for _ in range(5):
        q, v = random_state(robot, rng)
        T = robot.dynamics.terms(q, v)
        assert np.allclose(T.M_a, T.M_a.T, atol=1e-12)
        assert np.linalg.eigvalsh(T.M_a).min() > 1e-3
        assert np.linalg.cond(T.B_a) < 100.0


def test_pinocchio_and_mujoco_read_the_same_inertia(robot):
    """Both engines build the same joint-space mass matrix (armature included) from the robot file."""
    import mujoco
    import pinocchio as pin

    rng = np.random.default_rng(14)
    mj = mujoco.MjModel.from_xml_path(str(robot.desc.path))
    md = mujoco.MjData(mj)
    dyn = robot.dynamics
    pm = pin.buildModelFromMJCF(str(robot.desc.path))  # unscaled: the plant's model
    qf = pin.neutral(pm)
    perm = []
    for j in range(mj.njnt):
        if int(mj.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE):
            perm += list(range(6))  # at identity orientation both engines use the same free-joint axes
            continue
        name = mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_JOINT, j)
        angle = rng.uniform(-1, 1)
        md.qpos[mj.jnt_qposadr[j]] = angle
        qf[pm.idx_qs[pm.getJointId(name)]] = angle
        perm.append(pm.idx_vs[pm.getJointId(name)])
    mujoco.mj_forward(mj, md)
    M_mj = np.zeros((mj.nv, mj.nv))
    mujoco.mj_fullM(mj, md, M_mj)
    M_pin = np.array(pin.crba(pm, pm.createData(), qf))
    M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
    assert np.allclose(M_mj, M_pin[np.ix_(perm, perm)], atol=1e-12)
    assert dyn.model.nv == mj.nv


def test_free_motion_conserves_kinetic_energy(robot):
    """τ = 0, no damping, no disturbance: ½ vᵀ M_a v is constant along (3) (C_a and Ṡv are consistent)."""
    rng = np.random.default_rng(15)
    om, dyn = robot.outputs, robot.dynamics
    q, _ = random_state(robot, rng)
    v = rng.normal(size=robot.p) * 0.5

    def f(q, v):
        T = dyn.terms(q, v)
        return om.H(q) @ v, np.linalg.solve(T.M_a, -T.n_a)

    def energy(q, v):
        return 0.5 * v @ dyn.terms(q, v).M_a @ v

    E0, h = energy(q, v), 2e-3
    for _ in range(250):
        k1 = f(q, v)
        k2 = f(q + h / 2 * k1[0], v + h / 2 * k1[1])
        k3 = f(q + h / 2 * k2[0], v + h / 2 * k2[1])
        k4 = f(q + h * k3[0], v + h * k3[1])
        q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v = v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    assert abs(energy(q, v) - E0) < 1e-8 * E0
    assert np.linalg.norm(v) > 0.05  # it did move (the test is not vacuous)


def test_singularities_of_J_are_detected_where_the_geometry_says():
    """(2,1): P_R cannot cross the wheel heading when f(γ) ⟂ d; (1,2): det J_P = cos γ_r · a_x;
    (1,1) with the arm base on the steering axis: det J_P = a_x for every γ, singular when a_x = 0."""
    a_x = 0.514 * math.cos(math.pi / 4) + 0.362 * math.cos(math.pi / 2)
    r21 = build_robot("wmm_2_1.xml", THETA_D)
    d = r21.outputs.d(np.zeros(1))
    g_sing = math.atan2(d[1], d[0]) - math.pi / 2
    with pytest.raises(SingularityError):
        r21.outputs.check_regular(np.array([0.3, -0.2, 1.0, g_sing, 0.1, 0.2]))
    r21.outputs.check_regular(np.array([0.3, -0.2, 1.0, g_sing + 0.6, 0.1, 0.2]))

    r12 = build_robot("wmm_1_2.xml", THETA_D)
    rng = np.random.default_rng(16)
    for _ in range(5):
        g = rng.uniform(-1.2, 1.2, 2)
        q = np.array([0.0, 0.0, rng.uniform(-3, 3), g[0], g[1], 0.4, -0.3])
        assert np.linalg.det(r12.outputs.J(q)[0:2][:, [0, 2]]) == pytest.approx(math.cos(g[0]) * a_x, abs=1e-12)
    with pytest.raises(SingularityError):
        r12.outputs.check_regular(np.array([0.0, 0.0, 0.5, math.pi / 2, 0.3, 0.4, -0.3]))

    r11 = build_robot("wmm_1_1.xml", THETA_D)
    for g in (-1.3, 0.0, 0.7, 1.5):
        J = r11.outputs.J(np.array([1.0, 2.0, 0.4, g, 0.0, 0.0]))
        assert np.linalg.det(J[0:2, 0:2]) == pytest.approx(a_x, abs=1e-12)
    sideways = build_robot("wmm_1_1.xml", [math.pi / 2, 0.0])  # a_x = 0: the arm points across the car
    with pytest.raises(SingularityError):
        sideways.outputs.check_regular(np.array([1.0, 2.0, 0.4, 0.2, 0.0, 0.0]))


@pytest.mark.parametrize("key", ["2_1", "1_2"])
def test_the_gamma1_envelope_of_the_scenario_keeps_J_regular(key):
    """In type_2_1 / type_1_2.yaml the PPF bounds on γ¹ (17) confine it to γ¹_d + (−a μ0, b μ0), where J is
    regular whatever the other coordinates: staying inside the envelope keeps away from the singularity."""
    scn = load_scenario(f"type_{key}.yaml")
    ctl, ref = scn.controller, scn.reference
    robot = build_robot(ctl["model.description"], ctl["model.theta_d"])
    j = robot.outputs.output_names.index(robot.desc.steer_joints[robot.desc.platform.gamma1[0]])
    lo = ref["extra_targets"][0] - ctl["ppf.a"][j] * ctl["ppf.mu0"][j]
    hi = ref["extra_targets"][0] + ctl["ppf.b"][j] * ctl["ppf.mu0"][j]
    rng = np.random.default_rng(17)
    for g1 in np.linspace(lo, hi, 25):
        q, _ = random_state(robot, rng)
        q[3 + robot.desc.platform.gamma1[0]] = g1
        robot.outputs.check_regular(q, tol=0.05)
    if key == "2_1":  # the singular heading f(γ) ⟂ d lies below the envelope
        d = robot.outputs.d(np.zeros(1))
        assert math.atan2(d[1], d[0]) - math.pi / 2 < lo
    else:  # det J = cos γ_r · a_x vanishes at ±π/2
        assert -math.pi / 2 < lo and hi < math.pi / 2


def test_a_layout_that_does_not_fit_the_type_is_refused(tmp_path):
    """Swapping the (1,2) wheels (front axis first in the file) breaks its Q(γ): load_description says so."""
    src = load_description("wmm_1_2.xml").path.read_text()
    swapped = re.sub(r'(name="steer_rear_link" pos=")-0\.35', r"\g<1>0.35", src)
    swapped = re.sub(r'(name="steer_front_link" pos=")0\.35', r"\g<1>-0.35", swapped)
    assert swapped != src
    path = tmp_path / "wmm_1_2_swapped.xml"
    path.write_text(swapped)
    with pytest.raises(ModelError, match="slip"):
        load_description(path)


@pytest.mark.parametrize("key", ["3_0", "2_1", "1_1", "1_2"])
def test_mujoco_plant_refused_for_types_without_a_mujoco_model(key, tmp_path):
    """`plant: mujoco` on a robot file not marked wmm_mujoco = yes → ConfigError naming the type. Every shipped
    file is marked now (test_mujoco_types.py), so the check runs on a copy with the mark removed."""
    src = load_description(f"wmm_{key}.xml").path.read_text()
    path = tmp_path / f"wmm_{key}_unmarked.xml"
    path.write_text(re.sub(r'\s*<text name="wmm_mujoco" data="yes"/>[^\n]*', "", src))
    scn = load_scenario(f"type_{key}.yaml", ["sim.plant=mujoco"])
    scn.sim["model.description"] = str(path)
    m, s = key.split("_")
    with pytest.raises(ConfigError, match=re.escape(f"no MuJoCo model for type ({m},{s})")):
        make_plant(scn.sim)
    assert load_description(f"wmm_{key}.xml").mujoco and not load_description(path).mujoco


@pytest.mark.parametrize("key", TYPES)
def test_short_closed_loop_on_the_exact_model_stays_in_the_envelope(key):
    """config/type_M_S.yaml, 2 s on the ideal plant: finite, never outside the PPF envelope (17), J regular
    at q0, and the arm (the largest initial error, −π/2) has closed at least a third of its gap."""
    scn = load_scenario(f"type_{key}.yaml")
    exp = build_experiment(scn, duration=2.0)
    exp.nominal.outputs.check_regular(exp.plant.q)
    ts, metrics = run(exp, progress=False)
    assert metrics["finite"] and metrics["ppf_violations"] == 0 and metrics["ppf_min_margin"] > 0
    arm = slice(exp.nominal.p - 2, exp.nominal.p)
    assert np.all(np.abs(ts["e"][-1, arm]) < np.abs(ts["e"][0, arm]) * 2 / 3)
