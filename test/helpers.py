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


def stop(proc, timeout: float = 10.0):
    """SIGINT (Ctrl-C) to a process started with start_new_session, then SIGKILL if it does not exit;
    returns (exit code, output)."""
    import os
    import signal
    import subprocess

    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
    return proc.returncode, out


def mass_matrices(rd, model, data, rng, iq):
    """Pinocchio's M(q) and MuJoCo's full M at one random configuration (any chassis pose and orientation)."""
    import mujoco
    import pinocchio as pin

    from wmm_sim.mujoco_model import qpos_from_pinocchio

    qf = pin.neutral(rd.model)
    qf[0:3] = rng.uniform(-3, 3, 3)
    quat = rng.normal(size=4)
    qf[3:7] = quat / np.linalg.norm(quat)  # any orientation, not only yaw
    qf[7:] = rng.uniform(-3, 3, rd.model.nq - 7)
    data.qpos[:] = qpos_from_pinocchio(qf, iq, model.nq)
    mujoco.mj_forward(model, data)
    M_mj = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M_mj)
    return rd.mass_matrix_full(qf), M_mj
