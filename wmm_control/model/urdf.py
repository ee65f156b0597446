"""The robot file as URDF, for `robot_description` (RViz's RobotModel, Foxglove): generated from the one MJCF file
through its compiled MuJoCo model (the loaded robot's, :class:`~wmm_control.model.loaded.LoadedRobot`), ROS-free.

- Links: every body but the world; the free-floating chassis is the root, named ``base_link`` (REP 105: the
  sim's TF gives odom → base_link); the other links keep their MJCF body names. Inertial: the body's mass, its
  centre of mass and principal inertia in their principal frame (``body_ipos``, ``body_iquat``,
  ``body_inertia``), as Pinocchio and MuJoCo read them.
- Joints: a hinge → ``revolute`` with its range when limited, else ``continuous``; a slide → ``prismatic``; the
  origin is the child body's placement in its parent (a joint must sit at its body's origin, as in every robot
  file here), the axis the joint's. ``effort`` = the actuator's ctrlrange; ``velocity`` = VELOCITY_LIMIT (the
  robot files state none).
- Visuals: the geoms with a shape URDF knows (box, sphere, cylinder; a capsule as its cylinder), at their
  placement, with their colour; the floor and the collision-only helper spheres (MJCF group 3) are left out.
Checked against the MJCF model by Pinocchio (test_urdf.py: masses, inertias, forward kinematics at random q).
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np

__all__ = ["urdf_from_mujoco", "rpy", "BASE_LINK", "VELOCITY_LIMIT"]

BASE_LINK = "base_link"
VELOCITY_LIMIT = 100.0  # [rad/s or m/s] URDF requires a velocity limit; the robot files give none


def rpy(quat_wxyz) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed-axis x, y, z) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in quat_wxyz)
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    pitch = float(np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0])))  # (arcsin loses 1e-8 near ±π/2)
    if abs(R[2, 0]) < 1.0 - 1e-12:
        return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])
    return np.array([0.0, pitch, np.arctan2(-R[0, 1], R[1, 1])])  # gimbal lock: roll folded into yaw


def _v(x) -> str:
    return " ".join(repr(float(v)) for v in x)


def _origin(pos, quat) -> str:
    return f'<origin xyz="{_v(pos)}" rpy="{_v(rpy(quat))}"/>'


def urdf_from_mujoco(model, name: str) -> str:
    """The URDF text of a compiled MuJoCo model (module docstring); ValueError for what URDF cannot say (a
    ball joint, more than one free body, a joint away from its body's origin)."""
    import mujoco

    def body_name(b: int) -> str:
        if model.body_jntnum[b] and model.jnt_type[model.body_jntadr[b]] == mujoco.mjtJoint.mjJNT_FREE:
            return BASE_LINK
        return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"

    free = [b for b in range(1, model.nbody)
            if model.body_jntnum[b] and model.jnt_type[model.body_jntadr[b]] == mujoco.mjtJoint.mjJNT_FREE]
    if len(free) != 1:
        raise ValueError(f"{name}: expected one free-floating body (the chassis), found {len(free)}")
    effort = {}
    for a in range(model.nu):
        j = int(model.actuator_trnid[a, 0])
        effort[j] = float(np.max(np.abs(model.actuator_ctrlrange[a]))) if model.actuator_ctrllimited[a] else 1e3
    out = ['<?xml version="1.0"?>', f"<robot name={quoteattr(name)}>"]
    for b in range(1, model.nbody):
        out.append(f"  <link name={quoteattr(body_name(b))}>")
        I = model.body_inertia[b]
        out.append(f"    <inertial>{_origin(model.body_ipos[b], model.body_iquat[b])}<mass value=\"{float(model.body_mass[b])!r}\"/>"
                   f"<inertia ixx=\"{float(I[0])!r}\" ixy=\"0.0\" ixz=\"0.0\" iyy=\"{float(I[1])!r}\" iyz=\"0.0\" izz=\"{float(I[2])!r}\"/>"
                   "</inertial>")
        for g in range(model.ngeom):
            if model.geom_bodyid[g] != b or model.geom_group[g] == 3:
                continue
            t, size = model.geom_type[g], model.geom_size[g]
            if t == mujoco.mjtGeom.mjGEOM_BOX:
                shape = f'<box size="{_v(2 * size)}"/>'
            elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
                shape = f'<sphere radius="{float(size[0])!r}"/>'
            elif t in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE):
                shape = f'<cylinder radius="{float(size[0])!r}" length="{float(2 * size[1])!r}"/>'
            else:
                continue
            rgba = model.geom_rgba[g]
            gname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
            out.append(f"    <visual name={quoteattr(gname)}>{_origin(model.geom_pos[g], model.geom_quat[g])}"
                       f"<geometry>{shape}</geometry><material name={quoteattr(gname + '_colour')}>"
                       f"<color rgba=\"{_v(rgba)}\"/></material></visual>")
        out.append("  </link>")
    for b in range(1, model.nbody):
        if b in free:
            continue
        parent = int(model.body_parentid[b])
        if parent == 0:
            raise ValueError(f"{name}: body {body_name(b)} is fixed to the world: not part of the robot")
        n = int(model.body_jntnum[b])
        if n > 1:
            raise ValueError(f"{name}: body {body_name(b)} has {n} joints (URDF: one per link)")
        origin = _origin(model.body_pos[b], model.body_quat[b])
        if n == 0:
            out.append(f"  <joint name={quoteattr(body_name(b) + '_fixed')} type=\"fixed\"><parent link="
                       f"{quoteattr(body_name(parent))}/><child link={quoteattr(body_name(b))}/>{origin}</joint>")
            continue
        j = int(model.body_jntadr[b])
        if np.any(np.abs(model.jnt_pos[j]) > 1e-12):
            raise ValueError(f"{name}: joint {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)} is not at its "
                             "body's origin")
        kind = model.jnt_type[j]
        if kind == mujoco.mjtJoint.mjJNT_HINGE:
            jtype = "revolute" if model.jnt_limited[j] else "continuous"
        elif kind == mujoco.mjtJoint.mjJNT_SLIDE:
            jtype = "prismatic"
        else:
            raise ValueError(f"{name}: joint {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)}: URDF has no "
                             "ball joint")
        lo, hi = model.jnt_range[j] if model.jnt_limited[j] else (-1e3, 1e3)
        limit = (f'<limit effort="{effort.get(j, 1e3)!r}" velocity="{VELOCITY_LIMIT!r}"'
                 + (f' lower="{float(lo)!r}" upper="{float(hi)!r}"/>' if jtype != "continuous" else "/>"))
        jname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        out.append(f"  <joint name={quoteattr(jname)} type=\"{jtype}\"><parent link={quoteattr(body_name(parent))}/>"
                   f"<child link={quoteattr(body_name(b))}/>{origin}<axis xyz=\"{_v(model.jnt_axis[j])}\"/>{limit}"
                   f"<dynamics damping=\"{float(model.dof_damping[model.jnt_dofadr[j]])!r}\"/></joint>")
    out.append("</robot>")
    return "\n".join(out) + "\n"
