"""Small shared helpers for the tests (no fixtures with side effects)."""

from __future__ import annotations

import numpy as np


def fd_jacobian(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central finite-difference Jacobian of f at x (columns = ∂f/∂x_i)."""
    cols = []
    for i in range(x.size):
        dx = np.zeros_like(x)
        dx[i] = h
        cols.append((f(x + dx) - f(x - dx)) / (2 * h))
    return np.column_stack(cols)


def fd_time(f, t: float, h: float = 1e-6):
    """Central finite difference of f at t."""
    return (f(t + h) - f(t - h)) / (2 * h)
