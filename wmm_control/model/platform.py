r"""Wheeled platform types (m, s): the kinematic matrices Q(γ), b(γ) of (8).

The classification follows Campion, Bastin and d'Andréa-Novel (the paper's refs [32]-[34]): mobility m
(1 ≤ m ≤ 3) and steerability s (0 ≤ s ≤ 2). For every type the chassis velocity in its own frame is

.. math::  \dot\zeta_B = Q(\gamma)\,\eta, \qquad \dot\varphi = b(\gamma)^T \eta,

with η ∈ R^m the mobility pseudo-velocities, so that (1), (2), (8) give
:math:`\dot\zeta = R^T(\varphi) Q(\gamma) \eta` in the world frame and :math:`\dot\gamma = \omega_s`.
The pseudo-velocity vector of (2) is v = [η, γ̇] ∈ R^{m+s}; we take X(q_v) = I, i.e. η is chosen to be
the physically meaningful speed listed per type below (the paper leaves X free).

Frames: body x forward, y left, z up; P_o is the chassis reference point (origin of the chassis body).
Each type's closed form below assumes a wheel layout; :func:`wmm_control.model.description.load_description`
checks every conventional wheel's sliding constraint against it, so a robot file that does not match fails:

=====  ===========  =================================================  ===========================
type   η            wheels (P_o = chassis origin)                      Q(γ), b(γ)
=====  ===========  =================================================  ===========================
(3,0)  u_x, u_y, ω  Swedish (omni) wheels only: no sliding constraint  Q = [I₂ 0], b = [0 0 1]
(2,0)  v, ω         fixed wheels on one axle, P_o at its midpoint      Q = [1 0; 0 0], b = [0 1]
(2,1)  v, ω         one steered wheel centred at P_o, omni wheels      Q = [cγ 0; sγ 0], b = [0 1]
(1,1)  v_f (front)  fixed rear axle, P_o at its midpoint, steered      Q = [cγ; 0], b = sγ / L
                    wheel at (L, 0)
(1,2)  η            steered wheels at (∓L, 0), γ = [γ_r, γ_f]          see ``_q12``
=====  ===========  =================================================  ===========================

Which steering angles are outputs (γ¹ ∈ R^{m+s-2}) and which enter the look-ahead vector d (γ² ∈ R^{2-m})
follows (9)-(10). For (3,0) there is no steering angle for γ¹: the heading φ is the extra output.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from wmm_control.errors import ConfigError

__all__ = ["PlatformType", "platform_type", "PLATFORM_TYPES"]

Array = np.ndarray


@dataclass(frozen=True)
class PlatformType:
    """One platform type (m, s) with its kinematic structure.

    Attributes
    ----------
    m, s:
        Mobility and steerability.
    name:
        A human-readable name ("differential drive", …).
    eta_names:
        Names of the m mobility pseudo-velocities η (units in the name).
    Q, b:
        Callables of (γ, params) returning Q(γ) ∈ R^{2×m} and b(γ) ∈ R^m of (8). They accept complex γ
        (used for exact complex-step derivatives).
    gamma1, gamma2:
        Indices into γ of the output steering angles γ¹ and of the steering angle γ² that enters d (10).
    heading_output:
        True for (3,0): φ is an output instead of a γ¹.
    """

    m: int
    s: int
    name: str
    eta_names: tuple[str, ...]
    Q: Callable[[Array, dict[str, float]], Array]
    b: Callable[[Array, dict[str, float]], Array]
    gamma1: tuple[int, ...]
    gamma2: tuple[int, ...]
    heading_output: bool = False

    @property
    def key(self) -> str:
        """`"M_S"`, as in the scenario file names `config/type_M_S.yaml`."""
        return f"{self.m}_{self.s}"

    @property
    def p_platform(self) -> int:
        """Number of platform pseudo-velocities m + s."""
        return self.m + self.s

    def dQ(self, gamma: Array, params: dict[str, float]) -> Array:
        """∂Q/∂γ_k stacked as (s, 2, m), by complex step (exact to rounding)."""
        return _complex_step(lambda g: self.Q(g, params), gamma)

    def db(self, gamma: Array, params: dict[str, float]) -> Array:
        """∂b/∂γ_k stacked as (s, m), by complex step (exact to rounding)."""
        return _complex_step(lambda g: self.b(g, params), gamma)


_H_CS = 1e-30


def _complex_step(f: Callable[[Array], Array], gamma: Array) -> Array:
    gamma = np.asarray(gamma, dtype=float)
    out = []
    for k in range(gamma.size):
        g = gamma.astype(complex)
        g[k] += 1j * _H_CS
        out.append(np.imag(f(g)) / _H_CS)
    if not out:
        return np.zeros((0,) + np.shape(f(gamma.astype(complex))))
    return np.stack(out)


def _c(g):  # noqa: D103 - tiny helpers that keep complex dtype
    return np.cos(g)


def _s(g):  # noqa: D103
    return np.sin(g)


def _q30(g, prm):
    return np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], dtype=np.result_type(g, float))


def _b30(g, prm):
    return np.array([0.0, 0.0, 1.0], dtype=np.result_type(g, float))


def _q20(g, prm):
    return np.array([[1.0, 0.0], [0.0, 0.0]], dtype=np.result_type(g, float))


def _b20(g, prm):
    return np.array([0.0, 1.0], dtype=np.result_type(g, float))


def _q21(g, prm):
    # P_o at the centre of the steered wheel: it moves along the wheel's heading γ, the chassis turns freely.
    return np.array([[_c(g[0]), 0.0], [_s(g[0]), 0.0]], dtype=np.result_type(g, float))


def _b21(g, prm):
    return np.array([0.0, 1.0], dtype=np.result_type(g, float))


def _q11(g, prm):
    # Car-like (tricycle): P_o at the rear axle centre, steered wheel at distance L ahead; η = steered
    # wheel's rolling speed: rear axle speed η cos γ, yaw rate η sin γ / L. Smooth for all γ.
    return np.array([[_c(g[0])], [0.0 * g[0]]], dtype=np.result_type(g, float))


def _b11(g, prm):
    return np.array([_s(g[0]) / prm["wheelbase"]], dtype=np.result_type(g, float))


def _q12(g, prm):
    # Two steered wheels on the chassis x axis, γ = [γ_r, γ_f]: rear at -L, front at +L, P_o midway. The two
    # sliding constraints -sin γ_i u_x + cos γ_i (u_y ± L ω) = 0 leave the direction (their cross product,
    # Campion's Σ(β) scaled by -1/2L) [u_x, u_y, ω] = [cos γ_r cos γ_f, sin(γ_r+γ_f)/2, sin(γ_f-γ_r)/(2L)] η.
    # The front wheel rolls at cos γ_r η, the rear at cos γ_f η: with γ_r = 0, η is the front wheel's speed.
    # Degenerate at γ_r = γ_f = ±π/2 (the two constraints coincide).
    return np.array([[_c(g[0]) * _c(g[1])], [_s(g[0] + g[1]) / 2.0]], dtype=np.result_type(g, float))


def _b12(g, prm):
    # wheelbase = 2L, the distance between the two steering axes
    return np.array([_s(g[1] - g[0]) / prm["wheelbase"]], dtype=np.result_type(g, float))


PLATFORM_TYPES: dict[tuple[int, int], PlatformType] = {
    (3, 0): PlatformType(3, 0, "omnidirectional", ("u_x [m/s]", "u_y [m/s]", "omega [rad/s]"),
                         _q30, _b30, gamma1=(), gamma2=(), heading_output=True),
    (2, 0): PlatformType(2, 0, "differential drive", ("v [m/s]", "omega [rad/s]"),
                         _q20, _b20, gamma1=(), gamma2=()),
    (2, 1): PlatformType(2, 1, "one steered wheel", ("v [m/s]", "omega [rad/s]"),
                         _q21, _b21, gamma1=(0,), gamma2=()),
    (1, 1): PlatformType(1, 1, "car-like", ("v_f [m/s]",), _q11, _b11, gamma1=(), gamma2=(0,)),
    (1, 2): PlatformType(1, 2, "two steered wheels", ("eta [m/s]",), _q12, _b12, gamma1=(0,), gamma2=(1,)),
}


def platform_type(m: int, s: int) -> PlatformType:
    """The platform type (m, s), or a ConfigError naming the ones that exist."""
    try:
        return PLATFORM_TYPES[(int(m), int(s))]
    except KeyError as err:
        known = ", ".join(f"({a},{b})" for a, b in PLATFORM_TYPES)
        raise ConfigError(f"platform type ({m},{s}) does not exist; expected one of {known}") from err
