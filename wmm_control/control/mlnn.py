r"""Multilayer neural network (15)-(16), its linearisation (38)-(43) and the adaptation laws (34)-(35).

y = Ŵᵀ σ(V̂ᵀ x_w), x_w = [1, x_1 … x_{N_i}] ∈ R^{N_i+1}, σ(·) = [1, σ̄(·)] ∈ R^{N_h+1}, σ̄ the logistic sigmoid;
Ŵ ∈ R^{(N_h+1)×N_o}, V̂ ∈ R^{(N_i+1)×N_h} (first rows: thresholds). σ' ∈ R^{(N_h+1)×N_h} is (39)/(42).

Γ_W and Γ_V are scalar multiples of the identity of sizes N_h+1 and N_i+1 (the paper writes Γ_W = 2 I_4,
which cannot multiply an (N_h+1)-row matrix: we read it as 2 I_{N_h+1}; README).

The forward pass and the rates run the compiled kernels of :mod:`wmm_control.control.kernels` (the ones the
controller's step uses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmm_control.control import kernels

__all__ = ["MLNN", "NNEval", "project", "sigmoid"]


def sigmoid(x: np.ndarray) -> np.ndarray:
    """σ̄(x) = 1 / (1 + e^{-x}), overflow-safe."""
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def project(theta: np.ndarray, theta_dot: np.ndarray, radius: float) -> np.ndarray:
    r"""Proj of (34)-(36) onto the ball ‖θ‖_F ≤ radius: on or outside the boundary with an outward update,
    remove the radial component (tr(θᵀθ̇) > 0 ⇒ θ̇ − θ tr(θᵀθ̇)/‖θ‖²). Inside, θ̇ unchanged."""
    nrm2 = float(np.vdot(theta, theta))
    if nrm2 >= radius * radius and nrm2 > 0.0:
        radial = float(np.vdot(theta, theta_dot))
        if radial > 0.0:
            return theta_dot - theta * (radial / nrm2)
    return theta_dot


def clip_norm(theta: np.ndarray, radius: float) -> np.ndarray:
    """Bring θ back onto the ball after a discrete step (the Euler step can overshoot the boundary)."""
    nrm = float(np.linalg.norm(theta))
    return theta * (radius / nrm) if nrm > radius else theta


@dataclass
class NNEval:
    """One forward pass: σ, σ', V̂ᵀx_w, Ŵᵀσ and the scalar h of (52)."""

    x_w: np.ndarray
    sig: np.ndarray
    dsig: np.ndarray  # diagonal of the lower N_h×N_h block of σ' (39)
    s_hat: np.ndarray  # V̂ᵀ x_w
    out: np.ndarray  # Ŵᵀ σ(V̂ᵀ x_w)
    h: float  # ‖Ŵᵀσ'‖_F² ‖x_w‖² + ‖σ' V̂ᵀ x_w‖²


class MLNN:
    """Weights Ŵ, V̂ and the operations of (16), (34), (35), (52) on them."""

    def __init__(self, n_inputs: int, n_hidden: int, n_outputs: int, rng: np.random.Generator, v0_scale: float):
        self.N_i, self.N_h, self.N_o = n_inputs, n_hidden, n_outputs
        self.W = np.zeros((n_hidden + 1, n_outputs))  # Ŵ(0) = 0 (Section 3.3 viii)
        self.V = rng.uniform(-v0_scale, v0_scale, size=(n_inputs + 1, n_hidden))  # V̂(0) random

    def evaluate(self, x_w: np.ndarray) -> NNEval:
        """Forward pass with x_w including its leading 1."""
        x_w = np.ascontiguousarray(x_w, dtype=float)
        s_hat, sig, dsig, out = np.empty(self.N_h), np.empty(self.N_h + 1), np.empty(self.N_h), np.empty(self.N_o)
        h = kernels.mlnn_forward(x_w, np.ascontiguousarray(self.W, dtype=float),
                                 np.ascontiguousarray(self.V, dtype=float), s_hat, sig, dsig, out)
        return NNEval(x_w, sig, dsig, s_hat, out, float(h))

    def weight_rates(self, ev: NNEval, Z: np.ndarray, gamma_w: float, gamma_v: float, delta_w: float,
                     delta_v: float) -> tuple[np.ndarray, np.ndarray]:
        """Ŵ̇ (34) and V̂̇ (35) before projection."""
        W, V = np.ascontiguousarray(self.W, dtype=float), np.ascontiguousarray(self.V, dtype=float)
        W_dot, V_dot = np.empty_like(W), np.empty_like(V)
        kernels.mlnn_rates(ev.x_w, W, V, ev.s_hat, ev.sig, ev.dsig, np.ascontiguousarray(Z, dtype=float),
                           float(gamma_w), float(gamma_v), float(delta_w), float(delta_v), W_dot, V_dot)
        return W_dot, V_dot
