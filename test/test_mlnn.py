"""MLNN (15)-(16), (39)-(43) and the adaptation laws (34)-(35), against the paper's matrix formulas."""

import numpy as np

from wmm_control.control.mlnn import MLNN, clip_norm, project, sigmoid


def sigma_prime_matrix(s_hat):
    """σ' of (39)/(42): [0_{N_h×1}, diag(σ̄(1−σ̄))]ᵀ ∈ R^{(N_h+1)×N_h}."""
    sb = sigmoid(s_hat)
    return np.vstack([np.zeros((1, s_hat.size)), np.diag(sb * (1 - sb))])


def test_forward_pass_and_h_match_the_matrix_form():
    """Ŵᵀσ(V̂ᵀx) (16) and h = ‖Ŵᵀσ'‖_F²‖x‖² + ‖σ'V̂ᵀx‖² (52) equal their literal matrix expressions."""
    rng = np.random.default_rng(0)
    nn = MLNN(5, 3, 4, rng, 0.7)
    nn.W = rng.normal(size=(4, 4))
    x = np.concatenate(([1.0], rng.normal(size=5)))
    ev = nn.evaluate(x)
    s_hat = nn.V.T @ x
    sig = np.concatenate(([1.0], 1 / (1 + np.exp(-s_hat))))
    Sp = sigma_prime_matrix(s_hat)
    assert np.allclose(ev.out, nn.W.T @ sig)
    h = np.linalg.norm(nn.W.T @ Sp, "fro") ** 2 * (x @ x) + np.linalg.norm(Sp @ s_hat) ** 2
    assert np.isclose(ev.h, h)


def test_weight_rates_match_34_35():
    """Ŵ̇ = Γ_W((σ − σ'V̂ᵀx)Zᵀ − δ_W Ŵ) (34), V̂̇ = Γ_V(x Zᵀ Ŵᵀ σ' − δ_V V̂) (35)."""
    rng = np.random.default_rng(1)
    nn = MLNN(4, 6, 3, rng, 0.5)
    nn.W = rng.normal(size=(7, 3))
    x = np.concatenate(([1.0], rng.normal(size=4)))
    Z = rng.normal(size=3)
    ev = nn.evaluate(x)
    W_dot, V_dot = nn.weight_rates(ev, Z, 2.0, 3.0, 0.01, 0.02)
    s_hat = nn.V.T @ x
    sig = np.concatenate(([1.0], sigmoid(s_hat)))
    Sp = sigma_prime_matrix(s_hat)
    assert np.allclose(W_dot, 2.0 * (np.outer(sig - Sp @ s_hat, Z) - 0.01 * nn.W))
    assert np.allclose(V_dot, 3.0 * (np.outer(x, Z) @ nn.W.T @ Sp - 0.02 * nn.V))


def test_taylor_linearisation_38_holds_to_second_order():
    """Ŵᵀσ(V̂ᵀx) changes by W̃ᵀ(σ − σ'V̂ᵀx) + Ŵᵀσ'Ṽᵀx + O(Ṽ²) (38): the residual shrinks quadratically."""
    rng = np.random.default_rng(2)
    nn = MLNN(3, 4, 2, rng, 1.0)
    nn.W = rng.normal(size=(5, 2))
    x = np.concatenate(([1.0], rng.normal(size=3)))
    dV = rng.normal(size=nn.V.shape)
    ev = nn.evaluate(x)
    Sp = sigma_prime_matrix(ev.s_hat)
    res = []
    for eps in (1e-2, 5e-3):
        out = sigmoid((nn.V + eps * dV).T @ x)
        exact = nn.W.T @ np.concatenate(([1.0], out))
        lin = nn.W.T @ ev.sig + nn.W.T @ Sp @ (eps * dV).T @ x
        res.append(np.linalg.norm(exact - lin))
    assert res[1] < 0.3 * res[0]  # ~ quarter: second order


def test_projection_keeps_the_ball_and_is_inactive_inside():
    """Proj removes the outward radial part on the boundary, and does nothing strictly inside."""
    th = np.array([[3.0, 4.0]])
    out = project(th, np.array([[1.0, 1.0]]), 5.0)
    assert abs(np.vdot(th, out)) < 1e-12
    assert np.allclose(project(th, np.array([[-1.0, 0.0]]), 5.0), [[-1.0, 0.0]])  # inward: untouched
    assert np.allclose(project(0.5 * th, np.array([[1.0, 1.0]]), 5.0), [[1.0, 1.0]])
    assert np.isclose(np.linalg.norm(clip_norm(2 * th, 5.0)), 5.0)


def test_initial_weights_follow_section_3_3():
    """Ŵ(0) = 0 and V̂(0) is drawn from the seeded generator: the same seed, the same V̂(0)."""
    a = MLNN(15, 6, 4, np.random.default_rng(7), 0.5)
    b = MLNN(15, 6, 4, np.random.default_rng(7), 0.5)
    assert not a.W.any() and a.W.shape == (7, 4) and a.V.shape == (16, 6)
    assert np.array_equal(a.V, b.V) and np.abs(a.V).max() <= 0.5
