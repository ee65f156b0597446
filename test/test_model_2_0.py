"""Model of the (2,0) robot: output map (9)-(13) and reduced dynamics (3)-(5) from Pinocchio."""

import numpy as np
import pytest

from helpers import fd_jacobian
from wmm_control.model import build_robot
from wmm_control.model.kinematics import rot_T

THETA_D = np.array([np.pi / 4, np.pi / 4])


@pytest.fixture(scope="module")
def robot():
    return build_robot("wmm_2_0.xml", THETA_D)


def random_state(rng):
    q = np.array([rng.normal(), rng.normal(), rng.uniform(-4, 4), rng.uniform(-3, 3), rng.uniform(-3, 3)])
    v = rng.normal(size=4)
    return q, v


def test_description_reads_the_robot_file(robot):
    """Roles and geometry come from the MJCF: wheels, track, radius, arm base and link lengths (Fig. 4)."""
    d = robot.desc
    assert (d.platform.m, d.platform.s, d.n, d.p) == (2, 0, 2, 4)
    assert d.actuators == ("wheel_right", "wheel_left", "arm_joint1", "arm_joint2")
    assert d.link_lengths == pytest.approx((0.514, 0.362))
    assert d.arm_base == pytest.approx((0.2, 0.0))
    assert sorted(w.center[1] for w in d.wheels) == pytest.approx([-0.25, 0.25])
    assert all(w.radius == pytest.approx(0.1) for w in d.wheels)


def test_output_special_case(robot):
    """At φ = 0, P_R = ζ + d with d = (x_b + ℓ1 cos θd1 + ℓ2 cos(θd1+θd2), y_b + …) (70)."""
    q = np.array([2.0, -1.0, 0.0, 0.3, 0.1])
    d = np.array([0.2 + 0.514 * np.cos(np.pi / 4) + 0.362 * np.cos(np.pi / 2),
                  0.514 * np.sin(np.pi / 4) + 0.362 * np.sin(np.pi / 2)])
    y = robot.outputs.h(q)
    assert np.allclose(y[:2], q[:2] + d) and np.allclose(y[2:], q[3:])
    q[2] = 0.7
    assert np.allclose(robot.outputs.h(q)[:2], q[:2] + rot_T(0.7) @ d)


def test_J_and_Jdot_v_against_finite_differences(robot):
    """J = ∂h/∂q H (11), and J̇v = d/dt(J) v along q̇ = H v (12), at random states."""
    rng = np.random.default_rng(1)
    om = robot.outputs
    for _ in range(5):
        q, v = random_state(rng)
        H = om.H(q)
        J_fd = fd_jacobian(om.h, q) @ H
        assert np.allclose(om.J(q), J_fd, atol=1e-8)
        h = 1e-6
        Jdv_fd = (om.J(q + h * H @ v) @ v - om.J(q - h * H @ v) @ v) / (2 * h)
        assert np.allclose(om.Jdot_v(q, v), Jdv_fd, atol=1e-7)


def test_H_is_the_differential_drive(robot):
    """ẋ = v cos φ, ẏ = v sin φ, φ̇ = ω, arm rates pass through (1), (2), (7), (8) for type (2,0)."""
    q = np.array([0.0, 0.0, 0.4, 0.0, 0.0])
    v = np.array([0.5, 0.2, 0.1, -0.3])
    assert np.allclose(robot.outputs.H(q) @ v, [0.5 * np.cos(0.4), 0.5 * np.sin(0.4), 0.2, 0.1, -0.3])


def test_J_regular_for_a_forward_lookahead_point(robot):
    """det J ≠ 0 because P_R lies ahead of the wheel axle (d_x > 0): no SingularityError."""
    robot.outputs.check_regular(np.array([0.0, 0.0, 1.0, 0.0, 0.0]))
    assert abs(np.linalg.det(robot.outputs.J(np.zeros(5)))) > 0.1


def test_M_a_symmetric_positive_definite_and_analytic_entries(robot):
    """M_a = Sᵀ M S is SPD; its (v, v) entry is the total mass plus 2 I_spin / r² (rolling wheels)."""
    rng = np.random.default_rng(2)
    for _ in range(5):
        q, v = random_state(rng)
        T = robot.dynamics.terms(q, v)
        assert np.allclose(T.M_a, T.M_a.T, atol=1e-12)
        assert np.linalg.eigvalsh(T.M_a).min() > 1e-3
        assert T.M_a[0, 0] == pytest.approx(20 + 2 * 1.0 + 2.0 + 1.2 + 2 * 0.005 / 0.01)


def test_B_a_and_D_a_are_the_drive_geometry(robot):
    """B_a = blockdiag(B_v, I) with B_v = [[1/r, 1/r], [b/r, −b/r]] (5); D_a from the joint damping."""
    T = robot.dynamics.terms(np.zeros(5), np.zeros(4))
    assert np.allclose(T.B_a, [[10, 10, 0, 0], [2.5, -2.5, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    assert np.allclose(np.diag(T.D_a), [2 * 0.05 / 0.01, 2 * 0.05 * 0.25**2 / 0.01, 0.1, 0.1])


def test_C_a_is_consistent_with_M_a_passivity(robot):
    """vᵀ(½ Ṁ_a v − C_a v) = 0 (the skew-symmetry of Ṁ_a − 2 C_a): catches a wrong Coriolis projection."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, v = random_state(rng)
        H = robot.outputs.H(q)
        h = 1e-6
        M_dot = (robot.dynamics.terms(q + h * H @ v, v).M_a - robot.dynamics.terms(q - h * H @ v, v).M_a) / (2 * h)
        n_a = robot.dynamics.terms(q, v).n_a
        assert v @ (0.5 * M_dot @ v - n_a) == pytest.approx(0.0, abs=1e-7 * (1 + abs(v @ n_a)))


def test_nominal_scale_scales_inertia_not_geometry():
    """model.nominal_scale multiplies M_a, C_a v and D_a, leaves B_a (the drive geometry) alone."""
    a, b = build_robot("wmm_2_0.xml", THETA_D), build_robot("wmm_2_0.xml", THETA_D, scale=0.8)
    q, v = np.array([0.1, 0.2, 0.3, 0.4, 0.5]), np.array([0.3, -0.2, 0.5, 0.1])
    Ta, Tb = a.dynamics.terms(q, v), b.dynamics.terms(q, v)
    assert np.allclose(Tb.M_a, 0.8 * Ta.M_a) and np.allclose(Tb.n_a, 0.8 * Ta.n_a)
    assert np.allclose(Tb.D_a, 0.8 * Ta.D_a) and np.allclose(Tb.B_a, Ta.B_a)
