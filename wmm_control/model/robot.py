"""A robot as the controller sees it: description, output map (9)-(13) and reduced dynamics (3)-(5)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmm_control.model.description import RobotDescription, load_description
from wmm_control.model.dynamics import ReducedDynamics
from wmm_control.model.kinematics import OutputMap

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


def build_robot(description: str, theta_d, scale: float = 1.0) -> RobotModel:
    """Load a robot file and build its model; ``scale`` is model.nominal_scale for the controller's D̂."""
    desc = load_description(description)
    return RobotModel(desc, OutputMap(desc, np.asarray(theta_d, dtype=float)), ReducedDynamics(desc, scale))
