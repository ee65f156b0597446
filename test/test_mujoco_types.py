"""MuJoCo models of the steered and omnidirectional types (1,1), (1,2), (2,1), (3,0) (wmm_sim.mujoco_plant): the
contact robot files against the controller's model (joint-space mass matrix, v̇ of (3)), the read-out
q = [x, y, φ, γ, q_r], v = [η, γ̇, q̇_r] (η the no-slip projection of TwistProjection), the disturbance through
B_a(γ)⁻¹, the omni wheels' anisotropic contacts, the slip metrics, and a short closed loop per type.
The (2,0) robot has its own file, test_mujoco_plant.py."""

from __future__ import annotations

import math
import re

import mujoco
import numpy as np
import pytest

from helpers import mass_matrices

from wmm_control.errors import ConfigError
from wmm_control.model import load_description
from wmm_control.runner import build_experiment, run
from wmm_control.scenario import load_scenario
from wmm_sim.disturbance import Disturbance
from wmm_sim.mujoco_model import TwistProjection, pinocchio_maps, velocity_map
from wmm_sim.mujoco_plant import MujocoPlant
from wmm_sim.plants import make_plant

TYPES = ["1_1", "1_2", "2_1", "3_0"]


def sim_params(key: str, overrides: list[str] = ()) -> dict:
    """The sim section of config/type_M_S.yaml on the MuJoCo plant."""
    return load_scenario(f"type_{key}.yaml", ["sim.plant=mujoco", *overrides]).sim


@pytest.fixture(scope="module", params=TYPES)
def plant(request) -> MujocoPlant:
    """One plant per type without the disturbance (each test resets it)."""
    return MujocoPlant(sim_params(request.param, ["sim.disturbance.enabled=false"]))


def random_rolling_state(plant: MujocoPlant, rng: np.random.Generator):
    """A random pose (|γ| ≤ 0.5 rad: away from every type's singular steering) and rolling velocity."""
    d = plant.robot.desc
    m, s, n = d.platform.m, d.platform.s, d.n
    q = np.concatenate([rng.uniform(-2, 2, 2), [rng.uniform(-3, 3)], rng.uniform(-0.5, 0.5, s), rng.uniform(-2, 2, n)])
    v = np.concatenate([rng.uniform(-0.5, 0.5, m), rng.uniform(-0.5, 0.5, s), rng.uniform(-1, 1, n)])
    return q, v


def random_torque(plant: MujocoPlant, rng: np.random.Generator, *, wheel: float, steer: float, arm: float):
    """Actuator torques, uniform within ±wheel / ±steer / ±arm by the joint's role [N m]."""
    lim = {"wheel": wheel, "steer": steer, "arm": arm}
    return np.array([rng.uniform(-1, 1) * lim[j.split("_")[0]] for j in plant.robot.desc.actuator_joints])


def joint(plant: MujocoPlant, name: str):
    """The MuJoCo joint view of ``name`` in the plant's data."""
    return plant.data.joint(name)


# -- consistency with the controller's model -------------------------------------------------------
def test_mass_matrix_matches_pinocchio(plant):
    """Pinocchio's CRBA on the robot file (the controller's model) equals MuJoCo's mj_fullM on the compiled
    contact model at 20 random configurations (any orientation, steering, wheel and arm angles), after the
    free-joint velocity map M_pin = (TP)ᵀ M_mj (TP): the contact geoms, pairs and casters added for MuJoCo
    change no inertia. Measured: ≤ 6e-16 relative for every type."""

    rd = plant.robot.dynamics
    model = plant.model
    data = mujoco.MjData(model)
    iq, iv = pinocchio_maps(model, rd.model)
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(20):
        M_pin, M_mj = mass_matrices(rd, model, data, rng, iq)
        TP = velocity_map(data.xmat[plant.index.chassis_body].reshape(3, 3), iv, model.nv)
        worst = max(worst, np.max(np.abs(TP.T @ M_mj @ TP - M_pin)) / np.max(np.abs(M_pin)))
    assert worst < 1e-9


def test_reduced_model_predicts_mujoco_acceleration(plant):
    """ReducedDynamics.forward (3), with S(γ) and Ṡv, predicts MuJoCo's v̇ of the rolling robot.

    Residual ‖v̇_mj − v̇_(3)‖ / ‖v̇_(3)‖ at 30 random rolling states (|γ| ≤ 0.5), wheel torques ≤ 1.5 N m,
    steering ≤ 2 N m, arm ≤ 5 N m. Measured (median / max): (1,1) 0.39 % / 3.9 %, (1,2) 0.94 % / 4.2 %,
    (2,1) 0.44 % / 5.9 %, (3,0) 0.05 % / 0.41 % ((2,0): 0.65 % / 2.9 %). It is the contact model's share of the
    model uncertainty (soft contacts, solimp d ≈ 0.99, and the chassis rocking on its contact springs; (3,0)
    has no caster and no sliding constraint, so least of both).
    Bound asserted: median < 2.5 %, max < 10 %. v̇ is read in the controller's coordinates, η̇ the time
    derivative of the read-out η = P(γ) ξ; a wrong P(γ), Ṡv or index map is an O(1) error.
    """
    rd = plant.robot.dynamics
    p = plant.robot.p
    rng = np.random.default_rng(1)
    res = []
    for _ in range(30):
        q, v = random_rolling_state(plant, rng)
        tau = random_torque(plant, rng, wheel=1.5, steer=2.0, arm=5.0)
        plant.reset(q=q, v=v)
        np.testing.assert_allclose(plant.q, q, atol=1e-12)
        np.testing.assert_allclose(plant.v, v, atol=1e-9)  # the rolling state reads back as set
        a_mj = plant.acceleration(tau)
        a_rd = rd.forward(plant.q, plant.v, tau, np.zeros(p))
        res.append(np.linalg.norm(a_mj - a_rd) / np.linalg.norm(a_rd))
    assert np.max(res) < 0.10, res
    assert np.median(res) < 0.025, res


def test_acceleration_is_the_time_derivative_of_the_readout(plant):
    """plant.acceleration (MuJoCo's qacc in the controller's coordinates, with the Ṗ(γ) ξ term of η = P(γ) ξ)
    equals the central difference of the read-out v along MuJoCo's state at t ± h (qpos integrated with qvel,
    qvel with qacc), here with fast steering (γ̇ = 1.5 rad/s), to 1e-6 relative (dropping Ṗ ξ fails it)."""
    rng = np.random.default_rng(5)
    d = plant.robot.desc
    m, s = d.platform.m, d.platform.s
    q, v = random_rolling_state(plant, rng)
    v[:m], v[m:m + s] = 0.5, 1.5
    plant.reset(q=q, v=v)
    tau = random_torque(plant, rng, wheel=1.0, steer=1.0, arm=2.0)
    a = plant.acceleration(tau)
    model, data = plant.model, plant.data
    qpos0, qvel0, qacc = data.qpos.copy(), data.qvel.copy(), data.qacc.copy()
    h, reads = 1e-5, []
    for sign in (1.0, -1.0):
        qpos = qpos0.copy()
        mujoco.mj_integratePos(model, qpos, qvel0, sign * h)
        data.qpos[:], data.qvel[:] = qpos, qvel0 + sign * h * qacc
        plant._readout()
        reads.append(plant.v.copy())
    plant.reset()
    np.testing.assert_allclose(a, (reads[0] - reads[1]) / (2 * h), rtol=0, atol=1e-6 * np.max(np.abs(a)))


def test_disturbance_enters_through_B_a_of_gamma(plant):
    """τ_da is applied as joint forces with B_a(γ) f_act = −τ_da at the current steering angle (B_a from the
    reduced model at that γ: for (2,1) and (1,2) it changes with γ), also after the maps were evaluated at
    another γ (the cache follows γ); MuJoCo's v̇ then changes by −M_a⁻¹ τ_da as in (3)."""
    rd, s, p = plant.robot.dynamics, plant.robot.desc.platform.s, plant.robot.p
    saved = plant.disturbance
    plant.disturbance = Disturbance(True, 0.0, 0.05, 2.0)
    try:
        rng = np.random.default_rng(4)
        for gamma in ([0.4] * s, [-0.3] * s):
            q, v = random_rolling_state(plant, rng)
            q[3:3 + s] = gamma
            plant.reset(q=q, v=v)
            tau_da = plant.disturbance(0.0, plant.v)
            T = rd.terms(plant.q, plant.v)
            np.testing.assert_allclose(T.B_a @ plant.disturbance_forces(0.0, plant.v), -tau_da, atol=1e-12)
            tau = random_torque(plant, rng, wheel=0.5, steer=0.5, arm=1.0)
            dv_mj = plant.acceleration(tau) - plant.acceleration(tau, disturbance=False)
            dv_3 = np.linalg.solve(T.M_a, -tau_da)
            assert np.linalg.norm(dv_mj - dv_3) < 0.05 * np.linalg.norm(dv_3)
        if s:  # B_a(γ) moves with γ where a driven wheel's spin rate depends on it ((2,1), (1,2)), not for (1,1)
            change = np.max(np.abs(plant.B_a(np.full(s, 0.4)) - plant.B_a(np.zeros(s))))
            assert change > 1e-3 if plant.robot.desc.platform.key in ("2_1", "1_2") else change < 1e-12
    finally:
        plant.disturbance = saved


def test_twist_projection_is_the_least_squares_no_slip_fit():
    """P(γ) is a left inverse of A(γ) = [Q; bᵀ] (a no-slip twist reads back exactly) and, for any twist ξ,
    η = P ξ satisfies the normal equations Aᵀ G (ξ − A η) = 0 of the wheel-centre least-squares fit; the
    fast list path gives the same numbers. For (1,1) at γ = 0 a lateral velocity u_y (slip) does not enter η."""
    rng = np.random.default_rng(0)
    for key in TYPES + ["2_0"]:
        proj = TwistProjection(load_description(f"wmm_{key}.xml"))
        for _ in range(5):
            gamma = rng.uniform(-1.0, 1.0, proj.s)
            A, P = proj.A(gamma), proj.P(gamma)
            np.testing.assert_allclose(P @ A, np.eye(proj.m), atol=1e-12)
            xi = rng.normal(size=3)
            np.testing.assert_allclose(A.T @ proj.G @ (xi - A @ (P @ xi)), 0.0, atol=1e-12)
            np.testing.assert_allclose(proj.rows(A.tolist()), P, atol=1e-14)
    proj = TwistProjection(load_description("wmm_1_1.xml"))
    assert abs(proj.P(np.zeros(1))[0, 1]) < 1e-15


# -- read-out frames ---------------------------------------------------------------------------------
#: The meaning of η, written out per type (not through Q, b): (ξ from mj_objectVelocity, the front wheel's
#: spin rate ψ̇_f [rad/s], its radius r, the steering angles γ) → the expected η.
ETA_MEANING = {
    "1_1": lambda xi, psi_f, r, g: [r * psi_f],                    # η = v_f, the front wheel's rolling speed
    "1_2": lambda xi, psi_f, r, g: [r * psi_f / math.cos(g[0])],  # the front wheel rolls at cos γ_r η
    "2_1": lambda xi, psi_f, r, g: [r * psi_f, xi[2]],            # η = [v, ω], v the steered wheel's speed at P_o
    "3_0": lambda xi, psi_f, r, g: list(xi),                      # η = [u_x, u_y, ω], the chassis twist
}


def test_readout_frames_while_rolling(plant):
    """After 0.4 s of driving (0.5 N m on every driven wheel) from a rolling start (platform moving, steering
    and arm at rest), the read-out agrees with MuJoCo's own derived quantities: (x, y) = the chassis body
    origin, φ = its yaw, γ and q_r = the named joints; the chassis twist from mj_objectVelocity is A(γ) η
    (no slip: measured ≤ 1.8e-3 relative, the contacts' creep); each wheel spins at the no-slip rate of S(γ)
    (measured ≤ 1.7e-3); asserted 5e-3. And η has the physical meaning of ETA_MEANING to 1 %."""
    key = plant.robot.desc.platform.key
    desc, rd = plant.robot.desc, plant.robot.dynamics
    m, s = desc.platform.m, desc.platform.s
    rng = np.random.default_rng(11)
    q, v = random_rolling_state(plant, rng)
    v[:m] = np.abs(v[:m]) + 0.2  # moving forward
    v[m:] = 0.0
    plant.reset(q=q, v=v)
    tau = np.array([0.5 if j.startswith("wheel") else 0.0 for j in desc.actuator_joints])
    for _ in range(400):
        plant.step(tau)
    mujoco.mj_forward(plant.model, plant.data)
    data, cb = plant.data, plant.index.chassis_body
    np.testing.assert_allclose(plant.q[0:2], data.xpos[cb][0:2], atol=1e-12)
    R = data.xmat[cb].reshape(3, 3)
    assert abs(math.remainder(plant.q[2] - math.atan2(R[1, 0], R[0, 0]), 2 * math.pi)) < 1e-12
    for k, name in enumerate(desc.steer_joints + desc.arm_joints):
        assert plant.q[3 + k] == joint(plant, name).qpos[0]
        assert plant.v[m + k] == joint(plant, name).qvel[0]
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(plant.model, data, mujoco.mjtObj.mjOBJ_XBODY, cb, vel, 1)  # [ω, v] of P_o, chassis frame
    xi = np.array([vel[3], vel[4], vel[2]])
    gamma, eta = plant.q[3:3 + s], plant.v[:m]
    assert np.linalg.norm(xi - plant.projection.A(gamma) @ eta) < 5e-3 * np.linalg.norm(xi)
    rates = np.array([joint(plant, w.joint).qvel[0] for w in desc.wheels])
    expected = rd.wheel_rates(plant.q, plant.v)
    assert np.max(np.abs(rates - expected)) < 5e-3 * np.max(np.abs(expected))
    front = next(w for w in desc.wheels if w.joint in ("wheel_front", "wheel_omni_1"))
    meaning = ETA_MEANING[key](xi, joint(plant, front.joint).qvel[0], front.radius, gamma)
    np.testing.assert_allclose(eta, meaning, rtol=1e-2, atol=1e-3)
    assert np.max(np.abs(eta)) > 0.05  # it did move


def test_omni_wheels_touch_through_anisotropic_contacts(plant):
    """Every omni wheel touches the floor through contacts whose first tangent is the wheel's axle, with
    friction ≤ 1e-5 along it (free rollers) and 1 along the rolling direction; conventional wheels touch
    through one isotropic contact (μ = 1) in their mid-plane; nothing else carries weight but frictionless
    casters (condim 1)."""
    plant.reset()
    model, data = plant.model, plant.data
    mujoco.mj_forward(model, data)
    name = lambda g: mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g))  # noqa: E731
    touching: dict[str, list] = {}
    for c in data.contact[:data.ncon]:
        touching.setdefault(name(c.geom[1]) if name(c.geom[0]) == "floor" else name(c.geom[0]), []).append(c)
    for w in plant.robot.desc.wheels:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, w.joint)
        axle = data.xaxis[jid]
        contacts = touching.get(f"{w.joint}_roll" if w.omni else f"{w.joint}_geom", [])
        assert contacts, f"{w.joint} does not touch the floor"
        for c in contacts:
            if w.omni:
                assert abs(abs(np.dot(c.frame[3:6], axle)) - 1.0) < 1e-9
                assert c.friction[0] <= 1e-5 and c.friction[1] == 1.0
            else:
                assert c.friction[0] == c.friction[1] == 1.0
    others = set(touching) - {f"{w.joint}_roll" if w.omni else f"{w.joint}_geom" for w in plant.robot.desc.wheels}
    assert all(n.startswith("caster") for n in others), others
    assert all(c.dim == 1 for n in others for c in touching[n])  # frictionless: priority beats the floor's condim


def test_slip_metrics_match_an_independent_computation(plant):
    """lateral_slip_rms (conventional wheels, across the wheel) and rolling_slip_rms (every wheel, contact
    point along its heading) equal the RMS computed from MuJoCo's wheel-body velocities and world-frame axles,
    here under saturated torques that break traction; (3,0) has no conventional wheel: lateral = 0."""
    plant.reset()
    model, data = plant.model, plant.data
    wheels = [(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, w.joint), w) for w in plant.robot.desc.wheels]
    lat_sq, lat_n, roll_sq, roll_n = 0.0, 0, 0.0, 0
    vel = np.zeros(6)

    def sample():
        nonlocal lat_sq, lat_n, roll_sq, roll_n
        mujoco.mj_forward(model, data)
        for j, w in wheels:
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, model.jnt_bodyid[j], vel, 0)
            f = np.cross(data.xaxis[j], [0.0, 0.0, 1.0])
            f /= np.linalg.norm(f)
            roll = float(vel[3:] @ f) - w.radius * data.qvel[model.jnt_dofadr[j]]
            roll_sq, roll_n = roll_sq + roll * roll, roll_n + 1
            if not w.omni:
                lat = float(vel[3:] @ np.cross([0.0, 0.0, 1.0], f))
                lat_sq, lat_n = lat_sq + lat * lat, lat_n + 1

    sample()
    tau = np.array([20.0 * (-1) ** a for a in range(plant.robot.p)])
    for _ in range(200):
        plant.step(tau)
        sample()
    got = plant.extra_metrics()
    assert got["rolling_slip_rms"] == pytest.approx(math.sqrt(roll_sq / roll_n), rel=1e-3)
    assert got["rolling_slip_rms"] > 1e-2  # saturated torques do break traction
    expected_lat = math.sqrt(lat_sq / lat_n) if lat_n else 0.0
    assert got["lateral_slip_rms"] == pytest.approx(expected_lat, rel=1e-3, abs=1e-12)


# -- scenarios --------------------------------------------------------------------------------------
@pytest.mark.parametrize("key", TYPES)
def test_short_closed_loop_on_mujoco_stays_in_the_envelope(key):
    """config/type_M_S.yaml, 1 s on the MuJoCo plant: finite, never outside the PPF envelope (17), the arm
    (initial error −π/2) has closed at least a quarter of its gap, and the slip metrics are reported."""
    scn = load_scenario(f"type_{key}.yaml", ["sim.plant=mujoco"])
    exp = build_experiment(scn, duration=1.0)
    ts, metrics = run(exp, progress=False)
    assert metrics["finite"] and metrics["ppf_violations"] == 0 and metrics["plant"] == "mujoco"
    e = ts["e"]
    assert np.all(np.abs(e[-1, -2:]) < 0.75 * np.abs(e[0, -2:]))
    assert metrics["lateral_slip_rms"] >= 0.0 and metrics["rolling_slip_rms"] > 0.0


def test_a_robot_file_without_the_mujoco_mark_is_refused(tmp_path):
    """make_plant refuses `plant: mujoco` for a robot file not marked wmm_mujoco = yes (here wmm_1_1.xml with
    the mark removed), naming the type."""
    src = load_description("wmm_1_1.xml").path.read_text()
    unmarked = re.sub(r'\s*<text name="wmm_mujoco" data="yes"/>[^\n]*', "", src)
    assert unmarked != src
    path = tmp_path / "wmm_1_1_unmarked.xml"
    path.write_text(unmarked)
    params = sim_params("1_1")
    params["model.description"] = str(path)
    with pytest.raises(ConfigError, match=re.escape("no MuJoCo model for type (1,1)")):
        make_plant(params)
    assert all(load_description(f"wmm_{k}.xml").mujoco for k in TYPES + ["2_0"])
