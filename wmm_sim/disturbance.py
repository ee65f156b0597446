"""The paper's disturbance τ_d(t) = A sin(f t)·1 + c sgn(v) (Section 4), in the pseudo-velocity space of (3)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["Disturbance"]


class Disturbance:
    """τ_da(t, v) of (4) with D_a excluded (the plant's own viscous friction is the model's D_a)."""

    def __init__(self, enabled: bool, amplitude: float, frequency: float, coulomb: float):
        self.enabled, self.A, self.f, self.c = bool(enabled), float(amplitude), float(frequency), float(coulomb)

    @classmethod
    def from_params(cls, params: dict) -> "Disturbance":
        """From the sim node's disturbance.* parameters."""
        return cls(params["disturbance.enabled"], params["disturbance.amplitude"], params["disturbance.frequency"],
                   params["disturbance.coulomb"])

    def __call__(self, t: float, v: np.ndarray) -> np.ndarray:
        """τ_d [N m or N, per pseudo-velocity] at time t and velocity v."""
        if not self.enabled:
            return np.zeros_like(v)
        return self.A * np.sin(self.f * t) + self.c * np.sign(v)

    def fill(self, t: float, v: np.ndarray, out: np.ndarray) -> None:
        """out ← τ_d(t, v) in place: the same numbers as ``__call__``, without temporary arrays (the MuJoCo
        plant evaluates it at every physics step)."""
        if not self.enabled:
            out[:] = 0.0
            return
        _tau_d_into(float(t), v, self.A, self.f, self.c, out)


@njit(cache=True)
def _tau_d_into(t, v, A, f, c, out):
    """out ← A sin(f t)·1 + c sgn(v), sgn as np.sign (±1, 0 at ±0, NaN at NaN); math.sin is np.sin's libm sin."""
    a = A * math.sin(f * t)
    for i in range(v.size):
        x = v[i]
        out[i] = a + c * (1.0 if x > 0.0 else -1.0 if x < 0.0 else 0.0 if x == 0.0 else x)
