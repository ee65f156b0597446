"""Plant factory: the sim node's `plant` parameter → a plant object (same contract for all).

Plant contract: ``reset()``; ``step(tau) -> tau_applied`` advances ``dt`` under the saturated torque;
attributes ``t`` [s], ``q`` = [x, y, φ, γ, q_r], ``v`` = [η, γ̇, q̇_r], ``wheel_angles`` [rad], ``dt``,
``robot`` (the true model), ``name``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from wmm_control.errors import ConfigError

if TYPE_CHECKING:
    from wmm_control.model.loaded import LoadedRobot

__all__ = ["make_plant", "PLANTS"]

PLANTS = ("ideal", "mujoco")


def make_plant(sim_params: dict, *, robot: LoadedRobot | None = None):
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
