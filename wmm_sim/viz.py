"""The robot as its robot file draws it, for RViz2 and Foxglove (ROS-free: the sim node turns it into markers).

:class:`RobotGeometry` takes a copy of the MuJoCo model of the one robot file, as it was loaded
(:mod:`wmm_control.model.loaded`: the file the plant simulates and the controller's model is built from), puts it at the plant's state — q = [x, y, φ, γ, q_r] and the wheel spin
angles, with either plant (the ideal plant has no MuJoCo data of its own) — and reads every visible geom's
pose in the world frame, which is the ``odom`` frame of /odom (the plant's P_o starts at q0 in it). Collision
-only geoms (MuJoCo group 3, e.g. the wheels' contact spheres) and the floor are left out. The end-effector
position (the site on the last arm body) feeds the trail.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wmm_control.model.description import RobotDescription
from wmm_control.model.loaded import LoadedRobot, load_robot

__all__ = ["GeomPose", "RobotGeometry", "HIDDEN_GROUPS"]

HIDDEN_GROUPS = (3, 4, 5)  # MuJoCo's viewer shows groups 0-2 by default; the robot files put collision-only geoms in 3


@dataclass(frozen=True)
class GeomPose:
    """One geom: ``kind`` sphere | box | cylinder | capsule | ellipsoid; ``scale`` its full extents along its own
    axes [m] (what a visualization_msgs/Marker's scale means); ``quat`` w, x, y, z; ``rgba`` 0..1."""

    name: str
    kind: str
    scale: tuple[float, float, float]
    pos: np.ndarray
    quat: np.ndarray
    rgba: tuple[float, float, float, float]


class RobotGeometry:
    """The visible geoms of a robot file at a given plant state (module docstring)."""

    def __init__(self, robot: LoadedRobot | RobotDescription) -> None:
        """``robot``: the loaded robot (a RobotDescription: its file is loaded now). ``model`` is this geometry's
        own copy of the loaded model (a renderer may change its visual settings)."""
        import copy

        import mujoco

        from wmm_sim.mujoco_model import MujocoIndex

        loaded = load_robot(robot)
        desc = loaded.description
        self._mj = mujoco
        self.nq = desc.nq
        self.model = copy.deepcopy(loaded.mj_model)
        self.data = mujoco.MjData(self.model)
        self.index = MujocoIndex.build(self.model, desc)
        self._z = float(self.model.body_pos[self.index.chassis_body][2])  # P_o's height in the robot file
        kinds = {int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere", int(mujoco.mjtGeom.mjGEOM_BOX): "box",
                 int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder", int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
                 int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid"}
        m = self.model
        self._geoms = [(g, kinds[int(m.geom_type[g])]) for g in range(m.ngeom)
                       if int(m.geom_bodyid[g]) != 0 and int(m.geom_group[g]) not in HIDDEN_GROUPS
                       and int(m.geom_type[g]) in kinds]
        arm_body = int(m.jnt_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, desc.arm_joints[-1])]) \
            if desc.arm_joints else self.index.chassis_body
        sites = [s for s in range(m.nsite) if int(m.site_bodyid[s]) == arm_body]
        self._ee = ("site", sites[0]) if sites else ("body", arm_body)
        self._tilt = np.array([1.0, 0.0, 0.0, 0.0])

    @property
    def names(self) -> list[str]:
        """The drawn geoms' names (``geom<i>`` where the file gives none), in marker-id order."""
        return [self._name(g) for g, _ in self._geoms]

    def _name(self, g: int) -> str:
        return self._mj.mj_id2name(self.model, self._mj.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"

    def set_state(self, q: np.ndarray, wheel_angles: np.ndarray | None = None) -> None:
        """Put the model at the plant's state (forward kinematics only)."""
        self.index.write_pose(self.data, np.asarray(q, dtype=float), z=self._z, tilt=self._tilt,
                              wheel_angles=None if wheel_angles is None else np.asarray(wheel_angles, dtype=float))
        self._mj.mj_kinematics(self.model, self.data)

    def geoms(self) -> list[GeomPose]:
        """Every visible geom's pose at the last :meth:`set_state`."""
        m, d, mj = self.model, self.data, self._mj
        out = []
        for g, kind in self._geoms:
            size = m.geom_size[g]
            if kind == "sphere":
                scale = (2 * size[0],) * 3
            elif kind in ("box", "ellipsoid"):
                scale = tuple(2 * size[:3])
            elif kind == "cylinder":
                scale = (2 * size[0], 2 * size[0], 2 * size[1])
            else:  # capsule: drawn as its bounding cylinder (markers have no capsule)
                scale = (2 * size[0], 2 * size[0], 2 * (size[1] + size[0]))
            quat = np.empty(4)
            mj.mju_mat2Quat(quat, d.geom_xmat[g])
            out.append(GeomPose(self._name(g), kind, tuple(float(x) for x in scale), d.geom_xpos[g].copy(), quat,
                                tuple(float(x) for x in m.geom_rgba[g])))
        return out

    def end_effector(self) -> np.ndarray:
        """The end effector's position [m] (the last arm body's site) at the last :meth:`set_state`."""
        kind, i = self._ee
        return (self.data.site_xpos[i] if kind == "site" else self.data.xpos[i]).copy()

    def chassis_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(position, quaternion w, x, y, z) of the chassis body (P_o) at the last :meth:`set_state`."""
        b = self.index.chassis_body
        return self.data.xpos[b].copy(), self.data.xquat[b].copy()
