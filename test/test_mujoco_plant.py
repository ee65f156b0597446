"""MuJoCo plant (wmm_sim.mujoco_plant): consistency with the controller's model, read-out frames, the disturbance
of (3), the payload, errors, determinism and the control-period check."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from helpers import mass_matrices

from wmm_control.errors import ConfigError, PlantError
from wmm_control.params import defaults
from wmm_sim.mujoco_model import PAYLOAD_BODY, pinocchio_maps, velocity_map
from wmm_sim.mujoco_plant import MujocoPlant

Q0 = [2.0, 0.0, 0.0, -math.pi / 4, -math.pi / 4]


def sim_params(**overrides) -> dict:
    """The sim node's defaults (robot wmm_2_0.xml, dt = 1 ms, physics_dt = 0.5 ms) with overrides."""
    p = defaults("wmm_sim")
    p.update({"plant": "mujoco", "q0": list(Q0)})
    p.update({k.replace("__", "."): v for k, v in overrides.items()})
    return p


@pytest.fixture(scope="module")
def plant() -> MujocoPlant:
    """One plant without the disturbance (each test resets it)."""
    return MujocoPlant(sim_params(disturbance__enabled=False))


def random_rolling_state(rng: np.random.Generator):
    """A random planar pose and rolling velocity v = [v, ω, θ̇1, θ̇2]."""
    q = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-3, 3), rng.uniform(-2, 2), rng.uniform(-2, 2)])
    v = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-1, 1), rng.uniform(-1, 1)])
    return q, v


# -- consistency with the controller's model -------------------------------------------------------
def test_mass_matrix_matches_pinocchio(plant):
    """Pinocchio's CRBA (the controller's model) equals MuJoCo's mj_fullM on the same file at random
    configurations, once MuJoCo's free-joint velocity (world linear, body angular) is mapped to Pinocchio's
    (body linear, body angular): M_pin = (TP)ᵀ M_mj (TP). Without T the two disagree (the map is needed)."""

    rd = plant.robot.dynamics
    model = mujoco.MjModel.from_xml_path(str(plant.robot.desc.path))
    data = mujoco.MjData(model)
    iq, iv = pinocchio_maps(model, rd.model)
    rng = np.random.default_rng(7)
    worst, naive = 0.0, 0.0
    for _ in range(20):
        M_pin, M_mj = mass_matrices(rd, model, data, rng, iq)
        TP = velocity_map(data.xmat[1].reshape(3, 3), iv, model.nv)
        worst = max(worst, np.max(np.abs(TP.T @ M_mj @ TP - M_pin)) / np.max(np.abs(M_pin)))
        P = velocity_map(np.eye(3), iv, model.nv)
        naive = max(naive, np.max(np.abs(P.T @ M_mj @ P - M_pin)) / np.max(np.abs(M_pin)))
    assert worst < 1e-9
    assert naive > 1e-3


def test_reduced_model_predicts_mujoco_acceleration(plant):
    """ReducedDynamics.forward (3) predicts MuJoCo's v̇ of the rolling robot for given torques.

    Residual = ‖v̇_mj − v̇_(3)‖ / ‖v̇_(3)‖ at 30 random rolling states, wheel torques ≤ 1.5 N m (the rear
    caster stays loaded), arm torques ≤ 5 N m. Measured here: median 0.65 %, max 2.9 % (60 states: 0.67 %,
    6.0 %). It is the contact model's share of the model uncertainty: soft wheel constraints (solimp d ≈ 0.99)
    and the chassis rocking on its contact springs when the arm's reaction acts above the floor. With wheel
    torques up to 5 N m the max reaches ≈ 23 %: braking torque lifts the rear caster (COM near the axle) and
    the unmodelled pitch dynamics couple in. Bound asserted: median < 2 %, max < 8 %.
    """
    rd = plant.robot.dynamics
    rng = np.random.default_rng(1)
    res = []
    for _ in range(30):
        q, v = random_rolling_state(rng)
        tau = np.concatenate([rng.uniform(-1.5, 1.5, 2), rng.uniform(-5, 5, 2)])
        plant.reset(q=q, v=v)
        np.testing.assert_allclose(plant.v, v, atol=1e-9)  # the rolling state reads back as set
        a_mj = plant.acceleration(tau)
        a_rd = rd.forward(plant.q, plant.v, tau, np.zeros(4))
        res.append(np.linalg.norm(a_mj - a_rd) / np.linalg.norm(a_rd))
    assert np.max(res) < 0.08, res
    assert np.median(res) < 0.02, res


def test_disturbance_enters_as_in_reduced_model():
    """τ_da is applied as joint forces with B_a f_act = −τ_da, so MuJoCo's v̇ changes by −M_a⁻¹ τ_da as in (3)."""
    plant = MujocoPlant(sim_params(disturbance__amplitude=0.0, disturbance__coulomb=2.0))
    rd = plant.robot.dynamics
    q = np.array(Q0)
    v = np.array([0.3, -0.2, 0.5, -0.4])
    plant.reset(q=q, v=v)
    tau_da = plant.disturbance(0.0, v)
    np.testing.assert_allclose(tau_da, 2.0 * np.sign(v))
    T = rd.terms(q, v)
    np.testing.assert_allclose(T.B_a @ plant.disturbance_forces(0.0, v), -tau_da, atol=1e-12)
    tau = np.array([0.5, 0.5, 1.0, -1.0])
    dv_mj = plant.acceleration(tau) - plant.acceleration(tau, disturbance=False)
    dv_3 = np.linalg.solve(T.M_a, -tau_da)
    assert np.linalg.norm(dv_mj - dv_3) < 0.03 * np.linalg.norm(dv_3)


# -- read-out frames ---------------------------------------------------------------------------------
def test_q0_rests_on_the_wheels(plant):
    """At t = 0 the state is exactly q0 at rest, the wheels and the rear caster carry the weight, and with zero
    torque nothing moves."""
    plant.reset()
    assert plant.t == 0.0
    np.testing.assert_allclose(plant.q, Q0, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(plant.v, np.zeros(4))
    mujoco.mj_forward(plant.model, plant.data)
    touching = {mujoco.mj_id2name(plant.model, mujoco.mjtObj.mjOBJ_GEOM, int(plant.data.contact[i].geom[1]))
                for i in range(plant.data.ncon)}
    assert {"wheel_left_geom", "wheel_right_geom", "caster"} <= touching
    assert abs(plant.data.qpos[2] - plant.robot.desc.wheels[0].radius) < 1e-4
    for _ in range(200):
        plant.step(np.zeros(4))
    assert np.max(np.abs(plant.q - Q0)) < 1e-4


def test_drive_straight_reads_forward_speed(plant):
    """Equal wheel torques from rest at heading φ = 0.7 (arm straight ahead: left-right symmetric): v > 0,
    ω ≈ 0, P_o moves along (cos φ, sin φ), and v = r (θ̇_wR + θ̇_wL) / 2 from the wheel angles (no slip)."""
    q = np.array([0.0, 0.0, 0.7, 0.0, 0.0])
    plant.reset(q=q)
    r = plant.robot.desc.wheels[0].radius
    for _ in range(500):
        w_before = plant.wheel_angles.copy()
        plant.step(np.array([1.0, 1.0, 0.0, 0.0]))
    v, omega = plant.v[0], plant.v[1]
    assert v > 0.1
    assert abs(omega) < 1e-2 * v
    d = plant.q[0:2] - q[0:2]
    assert np.dot(d, [math.cos(0.7), math.sin(0.7)]) > 0.99 * np.linalg.norm(d)
    rates = (plant.wheel_angles - w_before) / plant.dt
    assert v == pytest.approx(r * rates.mean(), rel=1e-2)
    assert plant.lateral_slip_rms() < 1e-3


def test_turn_in_place_reads_yaw_rate(plant):
    """Right wheel forward, left backward: ω > 0 (counter-clockwise), |v| ≪ ω b, and from the wheel angles
    ω = r (θ̇_wR − θ̇_wL) / (2b), v = r (θ̇_wR + θ̇_wL) / 2 (v ≠ 0 only through the COM offset: (3) couples
    them, M_a is not diagonal)."""
    plant.reset()
    desc = plant.robot.desc
    r = desc.wheels[0].radius
    left, right = (desc.wheels.index(w) for w in sorted(desc.wheels, key=lambda w: -w.center[1]))
    two_b = desc.wheels[left].center[1] - desc.wheels[right].center[1]
    tau = np.zeros(4)
    tau[list(desc.actuator_joints).index(desc.wheels[right].joint)] = 1.0
    tau[list(desc.actuator_joints).index(desc.wheels[left].joint)] = -1.0
    for _ in range(500):
        w_before = plant.wheel_angles.copy()
        plant.step(tau)
    v, omega = plant.v[0], plant.v[1]
    assert omega > 0.1
    assert abs(v) < 0.1 * omega * two_b / 2
    rates = (plant.wheel_angles - w_before) / plant.dt
    assert omega == pytest.approx(r * (rates[right] - rates[left]) / two_b, rel=1e-2)
    assert v == pytest.approx(r * (rates[right] + rates[left]) / 2, abs=1e-2 * omega * two_b / 2)
    assert plant.q[2] > 0.0


def test_slip_metric_is_the_wheel_centre_lateral_velocity(plant):
    """lateral_slip_rms equals the RMS of the wheel centres' velocity along the axle computed independently
    with mj_objectVelocity, here under saturated opposite torques that break traction."""
    plant.reset()
    model, data = plant.model, plant.data
    bodies = [model.jnt_bodyid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, w.joint)]
              for w in plant.robot.desc.wheels]
    sq, n = 0.0, 0
    vel = np.zeros(6)

    def sample():
        nonlocal sq, n
        mujoco.mj_forward(model, data)  # derived quantities of the current state
        axle = data.xmat[plant.index.chassis_body].reshape(3, 3)[:, 1]
        for b in bodies:
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, b, vel, 0)
            sq += float(vel[3:] @ axle) ** 2
            n += 1

    sample()
    for _ in range(300):
        plant.step(np.array([20.0, -20.0, 20.0, -20.0]))
        sample()
    metric = plant.extra_metrics()["lateral_slip_rms"]
    assert metric == pytest.approx(math.sqrt(sq / n), rel=1e-6)
    assert metric > 1e-3  # the saturated spin does slip


# -- start-up checks, errors, determinism ----------------------------------------------------------
def test_control_period_must_be_a_whole_multiple_of_physics_dt():
    """dt / physics_dt not an integer is refused; otherwise MuJoCo's timestep is physics_dt and one step
    advances dt."""
    with pytest.raises(ConfigError, match="whole multiple"):
        MujocoPlant(sim_params(dt=0.00075, physics_dt=0.0005))
    plant = MujocoPlant(sim_params(dt=0.002, physics_dt=0.0004))
    assert plant.n_sub == 5 and plant.model.opt.timestep == 0.0004
    plant.step(np.zeros(4))
    assert plant.t == pytest.approx(0.002) and plant.data.time == pytest.approx(0.002)


def test_payload_is_a_point_mass_at_the_end_effector():
    """payload.mass adds exactly that mass at the end-effector site, welded to the last link; the controller's
    robot model does not see it."""
    plain = MujocoPlant(sim_params())
    loaded = MujocoPlant(sim_params(payload__mass=2.5))
    m_plain, m_loaded = plain.model, loaded.model
    assert m_loaded.body_mass.sum() == pytest.approx(m_plain.body_mass.sum() + 2.5)
    b = mujoco.mj_name2id(m_loaded, mujoco.mjtObj.mjOBJ_BODY, PAYLOAD_BODY)
    mujoco.mj_forward(m_loaded, loaded.data)
    site = mujoco.mj_name2id(m_loaded, mujoco.mjtObj.mjOBJ_SITE, "end_effector")
    np.testing.assert_allclose(loaded.data.xipos[b], loaded.data.site_xpos[site], atol=1e-12)
    assert loaded.robot.dynamics.mass_matrix_full(loaded.robot.dynamics.q_full(np.array(Q0)))[0, 0] == \
        pytest.approx(m_plain.body_mass.sum())


def test_mujoco_warning_and_nonfinite_effort(plant, tmp_path, monkeypatch):
    """A non-finite effort is replaced by zero; a MuJoCo warning (here: bad qvel, which MuJoCo would answer by
    silently resetting the state) raises PlantError."""
    monkeypatch.chdir(tmp_path)  # MuJoCo logs warnings to ./MUJOCO_LOG.TXT
    plant.reset()
    assert np.all(plant.step(np.array([np.nan, 1.0, 0.0, 0.0])) == 0.0)
    plant.data.qvel[0] = np.inf
    with pytest.raises(PlantError, match="mjWARN_BADQVEL"):
        plant.step(np.zeros(4))
    plant.reset()  # restores a clean state
    plant.step(np.zeros(4))
    np.testing.assert_allclose(plant.q, Q0, atol=1e-6)


def test_same_config_same_trajectory():
    """Two plants from one config, and one plant after reset(), give bitwise identical trajectories (with the
    disturbance on)."""
    a, b = MujocoPlant(sim_params()), MujocoPlant(sim_params())
    rng = np.random.default_rng(3)
    taus = rng.uniform(-20, 20, (300, 4))
    runs = []
    for plant in (a, b, a):
        plant.reset()
        runs.append(np.array([np.concatenate([plant.step(tau), plant.q, plant.v]) for tau in taus]))
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])
