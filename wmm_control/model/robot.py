"""A robot as the controller sees it: description, output map (9)-(13) and reduced dynamics (3)-(5)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wmm_control.model.description import RobotDescription
from wmm_control.model.dynamics import ReducedDynamics
from wmm_control.model.kinematics import OutputMap
from wmm_control.model.loaded import LoadedRobot, load_robot

__all__ = ["RobotModel", "build_robot"]


@dataclass
class RobotModel:
    """Description + output map + dynamics (possibly the designer's scaled guess)."""

    desc: RobotDescription
    outputs: OutputMap
    dynamics: ReducedDynamics

    @property
    def p(self) -> int:
        """Number of outputs = pseudo-velocities = actuators."""
        return self.desc.p

    def decoupling(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """D(x) = J M_a⁻¹ B_a of (13)."""
        T = self.dynamics.terms(q, v)
        return self.outputs.J(q) @ np.linalg.solve(T.M_a, T.B_a)


def build_robot(robot: LoadedRobot | str | Path, theta_d, scale: float = 1.0) -> RobotModel:
    """The model of a loaded robot (or of the robot file a path names, loaded now); ``scale`` is
    model.nominal_scale for the controller's D̂ (its Pinocchio model made once per scale by the LoadedRobot)."""
    loaded = load_robot(robot)
    desc = loaded.description
    return RobotModel(desc, OutputMap(desc, np.asarray(theta_d, dtype=float)),
                      ReducedDynamics(desc, scale, model=loaded.pinocchio(scale)))
