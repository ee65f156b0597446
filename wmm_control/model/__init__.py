"""Robot models: platform types (m,s), output map (9)-(13), reduced dynamics (3)-(5) from Pinocchio."""

from wmm_control.model.description import RobotDescription, load_description
from wmm_control.model.dynamics import DynamicsTerms, ReducedDynamics
from wmm_control.model.kinematics import OutputMap
from wmm_control.model.loaded import LoadedRobot, load_robot
from wmm_control.model.platform import PLATFORM_TYPES, PlatformType, platform_type
from wmm_control.model.robot import RobotModel, build_robot

__all__ = ["RobotDescription", "load_description", "DynamicsTerms", "ReducedDynamics", "OutputMap",
           "LoadedRobot", "load_robot", "PLATFORM_TYPES", "PlatformType", "platform_type", "RobotModel", "build_robot"]
