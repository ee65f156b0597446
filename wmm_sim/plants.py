"""Plant factory: the sim node's `plant` parameter → a plant object, and the contract every plant keeps.

:class:`Plant` is that contract, written as a :class:`typing.Protocol` (checked in test/test_contracts.py for
every plant in :data:`PLANTS`, by name, signature and one real step). Optional members, read with ``hasattr``
by their callers: ``extra_metrics()`` (:class:`PlantMetrics`: MuJoCo's slip figures for metrics.json),
``disturbance`` (replaced live by the sim node on a ``disturbance.*`` parameter change) and ``wheel_rates``
[rad/s] (a plant that measures them; otherwise the sim derives them from ``robot`` and (q, v)).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

from wmm_control.errors import ConfigError

if TYPE_CHECKING:
    import numpy as np

    from wmm_control.model.loaded import LoadedRobot
    from wmm_control.model.robot import RobotModel

__all__ = ["Plant", "PlantMetrics", "make_plant", "PLANTS"]

PLANTS = ("ideal", "mujoco")


@runtime_checkable
class Plant(Protocol):
    """A simulated robot stepped at a fixed period under a zero-order-hold torque.

    The state attributes are the controller's coordinates (:mod:`wmm_control.model.kinematics`), read after
    every ``step``; callers may keep the arrays (a step replaces them, it does not write into them).
    """

    name: str  #: the value of the sim's ``plant`` parameter that builds it ("ideal", "mujoco")
    dt: float  #: [s] the period one ``step`` advances
    t: float  #: [s] plant time, 0 after ``reset()``
    q: np.ndarray  #: (nq,) = [x, y, φ, γ, q_r]: [m], [m], [rad] world frame; [rad] joint angles
    v: np.ndarray  #: (p,) = [η, γ̇, q̇_r]: the platform's pseudo-velocities (8), [rad/s] joint rates
    wheel_angles: np.ndarray  #: (n_wheels,) [rad] wheel spin angles, description order, 0 at reset
    tau_max: np.ndarray  #: (p,) [N·m] the actuators' saturation, min(limits.torque, the file's ctrlrange)
    robot: RobotModel  #: the true model (unscaled; MuJoCo: without the payload)

    def reset(self) -> None:
        """Back to q0 at rest, t = 0."""

    def step(self, tau: np.ndarray) -> np.ndarray:
        """Advance ``dt`` under τ_a (p,) [N·m], actuator order, saturated at ±tau_max (a non-finite or
        wrongly shaped τ_a applies zero effort); returns the (p,) torque actually applied. Raises
        :class:`~wmm_control.errors.PlantError` when the state becomes non-finite."""


@runtime_checkable
class PlantMetrics(Protocol):
    """The optional part of the contract: figures of the run that only this plant can give."""

    def extra_metrics(self) -> dict[str, float]:
        """Keys added to metrics.json at the end of a run (e.g. the wheels' slip)."""


def make_plant(sim_params: dict, *, robot: LoadedRobot | None = None) -> Plant:
    """Build the plant named by sim_params['plant'] on the true (unscaled) robot model.

    ``robot``: the robot file loaded already (:func:`wmm_control.model.loaded.load_robot`), used when it is the file
    ``model.description`` names; otherwise (or None) that file is loaded here."""
    kind = sim_params["plant"]
    if kind not in PLANTS:
        raise ConfigError(f"plant: expected one of {', '.join(PLANTS)}, got {kind!r}")
    from wmm_control.model.loaded import load_robot

    robot = load_robot(sim_params["model.description"], share=robot)
    if kind == "ideal":
        from wmm_control.model.robot import build_robot
        from wmm_sim.ideal_plant import IdealPlant

        # The plant needs H(q) only, which does not depend on θ_d: any θ_d builds the same kinematics.
        return IdealPlant(build_robot(robot, [0.0] * robot.description.n), sim_params)
    # Rule: a robot file is simulated by MuJoCo only if it says it is a faithful contact model,
    # <custom><text name="wmm_mujoco" data="yes"/></custom>; the others (e.g. omni wheels without
    # rollers) are kinematic/inertial descriptions for the exact-model plant only.
    desc = robot.description
    if not desc.mujoco:
        m, s = desc.platform.m, desc.platform.s
        raise ConfigError(f"no MuJoCo model for type ({m},{s}): {desc.path.name} is not marked as one "
                          f"(<custom><text name=\"wmm_mujoco\" data=\"yes\"/>); use plant: ideal")
    try:
        from wmm_sim.mujoco_plant import MujocoPlant
    except ImportError as err:
        raise ConfigError("plant: mujoco is not available yet (wmm_sim.mujoco_plant missing)") from err
    return MujocoPlant(sim_params, robot=robot)
