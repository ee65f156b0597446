r"""Actuator saturation and the decoupling τ_a = D̂⁻¹ τ_ℓ (26).

``clip`` (the paper: each |τ_aj| ≤ τ_max on its own) changes the direction of τ_a when any actuator
saturates, so D τ_a no longer points where D̂⁻¹ aimed it: during a saturated transient one output can be
driven the wrong way (an arm joint pushed away from its target while the base turns hard).

``scale`` shrinks the whole vector by one factor κ = min(1, τ_max / max_j |τ_aj|): with an exact D̂,
ÿ − J̇v + J M⁻¹(C + D_a)v = D τ_a = κ τ_ℓ, so every output keeps the direction of its commanded acceleration
and only the pace drops. κ < 1 is reported, and the ∫ε integrator can be held meanwhile (anti-windup).
"""

from __future__ import annotations

import numpy as np

from wmm_control.errors import ConfigError

__all__ = ["saturate", "MODES"]

MODES = ("clip", "scale")


def saturate(tau_cmd: np.ndarray, tau_max: float | np.ndarray, mode: str) -> tuple[np.ndarray, float]:
    """The torque to apply and the scale κ (1.0 when nothing saturates; for ``clip``, min_j τ_j/τ_cmd,j)."""
    limit = np.broadcast_to(np.asarray(tau_max, dtype=float), tau_cmd.shape)
    ratio = np.max(np.abs(tau_cmd) / limit)
    if not ratio > 1.0:
        return tau_cmd.copy(), 1.0
    if mode == "scale":
        return tau_cmd / ratio, 1.0 / float(ratio)
    if mode == "clip":
        return np.clip(tau_cmd, -limit, limit), 1.0 / float(ratio)
    raise ConfigError(f"limits.saturation: expected one of {', '.join(MODES)}, got {mode!r}")
