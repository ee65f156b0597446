"""The paper's disturbance τ_d(t) = A sin(f t)·1 + c sgn(v) (Section 4), in the pseudo-velocity space of (3)."""

from __future__ import annotations

import numpy as np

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
