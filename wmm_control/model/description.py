"""Robot description: read roles and geometry from the MJCF robot file (the single source of truth).

Conventions in the robot file (documented in the README):

- the chassis is the body carrying the free joint; its origin is the reference point P_o;
- ``<custom><text name="wmm_platform" data="M_S"/></custom>`` names the platform type (m, s);
- joints named ``steer_*`` are the steering coordinates γ (in file order; vertical axes, +z), ``wheel_*`` the
  wheel spin joints, ``arm_joint*`` the manipulator joints q_r (in file order);
- a steered wheel is centred: its spin joint's body (or that body's parent) carries the ``steer_*`` joint and its
  centre lies on the steering axis;
- ``wheel_omni_*`` joints are Swedish 90° (omni) wheels: they roll along their heading (spin = fᵀv_c / r) but
  their free, massless rollers impose no sliding constraint; every other wheel is a conventional wheel with
  both the rolling and the sliding (no-slip) constraint. The sliding constraints are checked against the
  platform type's Q(γ), b(γ) at load time (a robot file whose layout does not fit its type is refused);
- ``<custom><text name="wmm_mujoco" data="yes"/></custom>`` marks a file that is also a faithful MuJoCo
  contact model; without it the file is a kinematic/inertial description only (exact-model plant) and
  ``plant: mujoco`` is refused;
- every actuator is a ``<motor>`` on one joint; the actuator order of the file is the order of τ_a;
- the virtual point of (10) takes its link lengths ℓ_dj from the arm bodies' offsets and the arm base
  (x_b, y_b) from the first arm body's position.

Everything here is read once, from the MuJoCo model :mod:`wmm_control.model.loaded` compiled from the file;
geometry is evaluated by MuJoCo at the model's reference pose with the chassis at the world origin.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wmm_control.errors import ModelError, one_line
from wmm_control.model.platform import PlatformType, platform_type

__all__ = ["Wheel", "RobotDescription", "load_description", "read_description", "import_mujoco", "MODELS_DIR",
           "resolve_model_path", "sliding_residual"]

MODELS_DIR = Path(__file__).resolve().parents[2] / "wmm_sim" / "models"


@dataclass(frozen=True)
class Wheel:
    """A driven or passive conventional wheel, in the chassis frame at γ = 0.

    ``center`` [m] is the wheel centre (x, y); ``forward`` the unit rolling direction (x, y) for a positive
    spin; ``radius`` [m]; ``steer`` the index into γ of the steering joint carrying it, or -1 if fixed;
    ``omni`` True for a Swedish 90° wheel (rolling constraint only, no sliding constraint).
    """

    joint: str
    center: tuple[float, float]
    forward: tuple[float, float]
    radius: float
    steer: int
    omni: bool = False

    def heading(self, gamma: np.ndarray) -> np.ndarray:
        """Rolling direction f(γ) (x, y) in the chassis frame (accepts complex γ)."""
        f = np.asarray(self.forward, dtype=np.result_type(gamma, float))
        if self.steer < 0:
            return f
        c, s = np.cos(gamma[self.steer]), np.sin(gamma[self.steer])
        return np.array([c * f[0] - s * f[1], s * f[0] + c * f[1]])


@dataclass(frozen=True)
class RobotDescription:
    """Roles and geometry of one robot file."""

    path: Path
    platform: PlatformType
    steer_joints: tuple[str, ...]
    wheels: tuple[Wheel, ...]
    arm_joints: tuple[str, ...]
    actuators: tuple[str, ...]
    actuator_joints: tuple[str, ...]
    ctrl_limit: tuple[float, ...]
    arm_base: tuple[float, float]
    link_lengths: tuple[float, ...]
    chassis_height: float
    params: dict[str, float] = field(default_factory=dict)
    mujoco: bool = False  # <text name="wmm_mujoco" data="yes"/>: also a faithful MuJoCo contact model

    @property
    def n(self) -> int:
        """Number of manipulator joints."""
        return len(self.arm_joints)

    @property
    def p(self) -> int:
        """Number of pseudo-velocities (and outputs) p = m + s + n."""
        return self.platform.m + self.platform.s + self.n

    @property
    def nq(self) -> int:
        """Size of the controller's q = [x, y, φ, γ, q_r]: n + s + 3."""
        return 3 + self.platform.s + self.n

    def torque_cap(self, limit: float) -> float:
        """The saturation the controller applies for ``limits.torque`` = ``limit``: at most the lowest actuator
        rating (ctrlrange) in the robot file, so that no command exceeds what an actuator is rated for (at
        start-up and after a live set alike; the laws saturate with one τ_max for all actuators)."""
        return min(float(limit), *self.ctrl_limit)

    def torque_rating_note(self, limit: float) -> str:
        """'' when ``limits.torque`` = ``limit`` is within every actuator's rating (its ctrlrange), else one line
        saying which actuators are capped at their rating instead (the controller saturates at
        :meth:`torque_cap`, the plant at each actuator's rating)."""
        over = [(a, r) for a, r in zip(self.actuators, self.ctrl_limit) if limit > r + 1e-12]
        if not over:
            return ""
        names = ", ".join(f"{a} ({r:g} N m)" for a, r in over)
        return (f"limits.torque = {limit:g} N m exceeds the rating in {self.path.name} of {names}: "
                f"{'they are' if len(over) > 1 else 'it is'} capped at {'their' if len(over) > 1 else 'its'} rating")

    def q_names(self) -> list[str]:
        """Names of the entries of q."""
        return ["x", "y", "phi", *self.steer_joints, *self.arm_joints]

    def v_names(self) -> list[str]:
        """Names of the entries of v = [η, γ̇, q̇_r]."""
        return [*self.platform.eta_names, *(f"{j}_rate" for j in self.steer_joints),
                *(f"{j}_rate" for j in self.arm_joints)]


def resolve_model_path(description: str | Path) -> Path:
    """A robot file path: as given if it exists, else looked up in wmm_sim/models/."""
    path = Path(description)
    if path.is_file():
        return path.resolve()
    candidate = MODELS_DIR / path.name
    if candidate.is_file():
        return candidate
    raise ModelError(f"robot file {description!s} not found (looked in . and {MODELS_DIR})")


def import_mujoco():
    """The mujoco module. ``import mujoco`` loads the OpenGL backend that MUJOCO_GL names (osmesa without
    libOSMesa raises AttributeError inside it): that failure is a one-line ModelError, since simulating needs
    no OpenGL at all."""
    try:
        import mujoco
    except Exception as err:  # noqa: BLE001 - whatever the backend's loader raises
        gl = os.environ.get("MUJOCO_GL")
        if not gl:
            raise
        raise ModelError(f"MUJOCO_GL={gl}: mujoco cannot load that OpenGL backend ({type(err).__name__}: "
                         f"{one_line(err)}); unset MUJOCO_GL (simulating needs no OpenGL), or install "
                         "its library (osmesa: libosmesa6; egl: libegl1 libgl1-mesa-dri)") from None
    return mujoco


def load_description(description: str | Path) -> RobotDescription:
    """Read a robot file into a RobotDescription, or raise ModelError saying what is missing (the file parsed
    now: where the robot is loaded already, take its ``description``, :mod:`wmm_control.model.loaded`)."""
    from wmm_control.model.loaded import load_robot

    return load_robot(description).description


def read_description(model, path: Path) -> RobotDescription:
    """The RobotDescription of the MuJoCo model compiled from the robot file ``path`` (as written), or
    ModelError saying what is missing."""
    mujoco = import_mujoco()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)

    def name(obj: int, idx: int) -> str:
        return mujoco.mj_id2name(model, obj, idx) or ""

    try:
        key = model.text_data[model.text_adr[_text_id(model, "wmm_platform")]:].split(b"\0", 1)[0].decode()
        m_str, s_str = key.split("_")
        platform = platform_type(int(m_str), int(s_str))
    except (ValueError, KeyError) as err:
        raise ModelError(f"robot file {path}: needs <custom><text name=\"wmm_platform\" data=\"M_S\"/>") from err

    free = [j for j in range(model.njnt) if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE)]
    if len(free) != 1:
        raise ModelError(f"robot file {path}: expected exactly one free joint (the chassis), found {len(free)}")
    chassis = model.jnt_bodyid[free[0]]
    origin = data.xpos[chassis].copy()
    joints = [name(mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    steer = tuple(j for j in joints if j.startswith("steer_"))
    arm = tuple(j for j in joints if j.startswith("arm_joint"))
    if len(steer) != platform.s:
        raise ModelError(f"robot file {path}: type ({platform.m},{platform.s}) needs {platform.s} steer_* joints, "
                         f"found {len(steer)}")
    if not arm:
        raise ModelError(f"robot file {path}: no arm_joint* joints")

    wheels = []
    for j, jname in enumerate(joints):
        if not jname.startswith("wheel_"):
            continue
        body = model.jnt_bodyid[j]
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body
                 and int(model.geom_type[g]) in (int(mujoco.mjtGeom.mjGEOM_CYLINDER), int(mujoco.mjtGeom.mjGEOM_SPHERE))]
        if not geoms:
            raise ModelError(f"robot file {path}: wheel joint {jname} has no cylinder geom for its radius")
        axis = data.xaxis[j]
        forward = np.cross(axis, [0.0, 0.0, 1.0])[:2]
        if np.linalg.norm(forward) < 1e-9:
            raise ModelError(f"robot file {path}: wheel joint {jname} axis is vertical")
        forward = forward / np.linalg.norm(forward)
        steer_idx = -1
        parent = model.body_parentid[body]
        for k, sname in enumerate(steer):
            if model.jnt_bodyid[joints.index(sname)] in (body, parent):
                steer_idx = k
        if steer_idx >= 0:
            js = joints.index(steer[steer_idx])
            off = (data.xpos[body] - data.xanchor[js])[:2]
            if np.linalg.norm(off) > 1e-9:
                raise ModelError(f"robot file {path}: wheel {jname} is {np.linalg.norm(off):.3f} m off its steering "
                                 f"axis {steer[steer_idx]}; only centred steerable wheels are modelled")
        center = (data.xpos[body] - origin)[:2]
        wheels.append(Wheel(jname, (float(center[0]), float(center[1])), (float(forward[0]), float(forward[1])),
                            float(model.geom_size[geoms[0]][0]), steer_idx, omni=jname.startswith("wheel_omni")))
    for sname in steer:
        axis = data.xaxis[joints.index(sname)]
        if not np.allclose(axis, [0.0, 0.0, 1.0], atol=1e-9):
            raise ModelError(f"robot file {path}: steering joint {sname} must turn about +z, its axis is "
                             f"{np.array2string(axis, precision=3)}")

    actuators, act_joints, limits = [], [], []
    for a in range(model.nu):
        if int(model.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT):
            raise ModelError(f"robot file {path}: actuator {a} is not a joint motor")
        actuators.append(name(mujoco.mjtObj.mjOBJ_ACTUATOR, a))
        act_joints.append(joints[model.actuator_trnid[a][0]])
        limits.append(float(model.actuator_ctrlrange[a][1]) if model.actuator_ctrllimited[a] else float("inf"))
    if len(actuators) != platform.m + platform.s + len(arm):
        raise ModelError(f"robot file {path}: p = m + s + n = {platform.m + platform.s + len(arm)} actuators "
                         f"expected (square B_a), found {len(actuators)}")

    arm_bodies = [model.jnt_bodyid[joints.index(a)] for a in arm]
    base = (data.xpos[arm_bodies[0]] - origin)[:2]
    lengths = [float(np.linalg.norm((data.xpos[b2] - data.xpos[b1])[:2])) for b1, b2 in zip(arm_bodies, arm_bodies[1:])]
    ee = [s for s in range(model.nsite) if model.site_bodyid[s] == arm_bodies[-1]]
    if not ee:
        raise ModelError(f"robot file {path}: the last arm body needs an end-effector site")
    lengths.append(float(np.linalg.norm((data.site_xpos[ee[0]] - data.xpos[arm_bodies[-1]])[:2])))

    params: dict[str, float] = {}
    if platform.s:
        steer_pos = [(data.xpos[model.jnt_bodyid[joints.index(sname)]] - origin)[:2] for sname in steer]
        if platform.s == 1:
            params["wheelbase"] = float(np.linalg.norm(steer_pos[0]))
        else:
            params["wheelbase"] = float(np.linalg.norm(steer_pos[0] - steer_pos[1]))
    _check_sliding(path, platform, tuple(wheels), params)
    return RobotDescription(path=path, platform=platform, steer_joints=steer, wheels=tuple(wheels), arm_joints=arm,
                            actuators=tuple(actuators), actuator_joints=tuple(act_joints), ctrl_limit=tuple(limits),
                            arm_base=(float(base[0]), float(base[1])), link_lengths=tuple(lengths),
                            chassis_height=float(origin[2]), params=params,
                            mujoco=_text(model, "wmm_mujoco") == "yes")


def sliding_residual(platform: PlatformType, wheel: Wheel, gamma: np.ndarray,
                     params: dict[str, float]) -> np.ndarray:
    r"""The sliding (no-slip) constraint of a conventional wheel applied to the columns of Q, b (8).

    .. math::  n(\gamma)^T \left(Q(\gamma) + E c\, b(\gamma)^T\right) \in \mathbb{R}^{1 \times m},
               \qquad n = E f(\gamma),

    the lateral velocity of the wheel centre c per unit η (E = ẑ ×): zero for every η iff the type's kinematics
    respect this wheel. Swedish (omni) wheels have no sliding constraint.
    """
    Q, b = platform.Q(gamma, params), platform.b(gamma, params)
    f = wheel.heading(gamma)
    n = np.array([-f[1], f[0]])
    cx, cy = wheel.center
    return n @ (Q + np.outer(np.array([-cy, cx]), b))


def _check_sliding(path: Path, platform: PlatformType, wheels: tuple[Wheel, ...], params: dict[str, float]) -> None:
    """ModelError unless every conventional wheel's sliding constraint holds under Q(γ), b(γ) (8)."""
    for gamma in (np.zeros(platform.s), np.linspace(-1.1, 0.7, platform.s), np.linspace(0.9, -0.4, platform.s)):
        for w in wheels:
            if w.omni:
                continue
            res = sliding_residual(platform, w, gamma, params)
            if np.max(np.abs(res)) > 1e-9:
                raise ModelError(f"robot file {path}: wheel {w.joint} at ({w.center[0]:.3f}, {w.center[1]:.3f}) m "
                                 f"would slip sideways under the type ({platform.m},{platform.s}) kinematics "
                                 f"({platform.name}: see wmm_control/model/platform.py for the layout it assumes)")


def _text(model, text_name: str) -> str:
    """The data of <custom><text name=...>, or "" if absent."""
    try:
        idx = _text_id(model, text_name)
    except KeyError:
        return ""
    return model.text_data[model.text_adr[idx]:].split(b"\0", 1)[0].decode()


def _text_id(model, text_name: str) -> int:
    import mujoco

    idx = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, text_name)
    if idx < 0:
        raise KeyError(text_name)
    return idx
