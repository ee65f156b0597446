"""The robot, the reference path and the end effector's trail, rendered offscreen by MuJoCo.

The robot is the one loaded (:class:`wmm_sim.viz.RobotGeometry`: a copy of the MuJoCo model of the file as written, put
at a plant state q = [x, y, φ, γ, q_r] by forward kinematics, wheel spin angles 0); each frame sets q, builds
MuJoCo's scene of it, adds the paths as line segments (user geoms of the scene, depth-tested: the robot hides
what is behind it; lines, since Mesa's llvmpipe renders a few hundred capsules 5-10 times slower than the robot)
and renders into an offscreen buffer. Segments given to :meth:`SceneRenderer.keep` stay in the scene's buffer
behind the model's geoms from one picture to the next (MuJoCo's scene update rewrites only those), so a growing
trail costs one segment a frame. The renderer's copy of the model has a brighter headlight than the file's, and no
shadows (they take 3/4 of a picture's time in llvmpipe, and a camera high above shows little of them).

The camera is fixed: MuJoCo's free camera (look-at point, distance, azimuth, elevation; vertical field of view
``vis.global.fovy`` of the robot file), with the distance the least at which every point it must frame (the
reference path and the robot's geoms over the clip) projects inside the picture
(:func:`frame_view`). :class:`View` projects world points to pixels the way MuJoCo does.

OpenGL: ``MUJOCO_GL`` names the backend (egl, osmesa, glfw); :func:`gl_backend` sets it to egl when the user did
not. The context is created from it when a :class:`SceneRenderer` is, whatever it was when mujoco was imported.
"""

from __future__ import annotations

import gc
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from wmm_control.model.description import RobotDescription
from wmm_control.model.loaded import LoadedRobot
from wmm_control.render.errors import RenderError

__all__ = ["Polyline", "View", "SceneRenderer", "frame_view", "gl_backend", "import_mujoco", "DEFAULT_BACKEND", "INSTALL_HINTS"]

DEFAULT_BACKEND = "egl"
AZIMUTH_DEG = 90.0  # the camera looks along world +y (the picture's x axis is world x)
ELEVATION_DEG = -55.0  # and down at 55°
FILL = 0.92  # the framed points span at most this fraction of the picture's half-width / half-height
INSTALL_HINTS = {
    "egl": "install libegl1 and libgl1-mesa-dri (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri), "
           "or libosmesa6 and set MUJOCO_GL=osmesa",
    "osmesa": "install libosmesa6 (Debian/Ubuntu: apt-get install libosmesa6), or libegl1 and libgl1-mesa-dri "
              "and set MUJOCO_GL=egl",
    "glfw": "glfw needs a display; without one set MUJOCO_GL=egl (libegl1 libgl1-mesa-dri) or MUJOCO_GL=osmesa "
            "(libosmesa6)",
}


def gl_backend() -> str:
    """The OpenGL backend ``MUJOCO_GL`` names, set to :data:`DEFAULT_BACKEND` when the user did not set it."""
    return os.environ.setdefault("MUJOCO_GL", DEFAULT_BACKEND).strip().lower() or DEFAULT_BACKEND


def _no_gl(backend: str, err: Exception) -> RenderError:
    why = (str(err).strip().splitlines() or [""])[0][:160]
    return RenderError(f"no OpenGL for offscreen rendering (MUJOCO_GL={backend}: {type(err).__name__}"
                       f"{': ' + why if why else ''}): {INSTALL_HINTS.get(backend, INSTALL_HINTS['egl'])}")


def import_mujoco():
    """``mujoco``, imported with ``MUJOCO_GL`` set (:func:`gl_backend`); RenderError saying what to install when
    the import fails for the backend's sake (MUJOCO_GL=osmesa without libOSMesa fails in ``import mujoco``)."""
    backend = gl_backend()
    try:
        import mujoco
    except Exception as err:
        raise _no_gl(backend, err) from err
    return mujoco


@dataclass(frozen=True)
class Polyline:
    """A path drawn as line segments between consecutive ``points`` ((K, 3) [m], world frame), ``width`` pixels
    wide."""

    points: np.ndarray
    rgba: tuple[float, float, float, float]
    width: float


@dataclass(frozen=True)
class View:
    """MuJoCo's free camera: it looks at ``lookat`` [m] from ``distance`` [m] along the direction of azimuth and
    elevation [deg]; ``fovy`` [deg] is the vertical field of view, ``aspect`` width / height."""

    lookat: np.ndarray
    distance: float
    azimuth: float
    elevation: float
    fovy: float
    aspect: float

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(eye position, forward, up, right) [world frame], as mjv_updateScene sets them for a free camera."""
        a, e = math.radians(self.azimuth), math.radians(self.elevation)
        forward = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        up = np.array([-math.sin(e) * math.cos(a), -math.sin(e) * math.sin(a), math.cos(e)])
        return self.lookat - self.distance * forward, forward, up, np.cross(forward, up)

    def ndc(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """((N, 2) normalised picture coordinates, −1 … 1 from left / bottom to right / top; (N,) depth along the
        view [m]) of world points (N, 3)."""
        eye, forward, up, right = self.axes()
        d = np.atleast_2d(points) - eye
        depth = d @ forward
        tan = math.tan(math.radians(self.fovy) / 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = np.stack([(d @ right) / (depth * tan * self.aspect), (d @ up) / (depth * tan)], axis=1)
        return xy, depth

    def pixels(self, points: np.ndarray, width: int, height: int) -> np.ndarray:
        """(N, 2) pixel coordinates (column, row; row 0 at the top) of world points (N, 3)."""
        xy, _ = self.ndc(points)
        return np.stack([(xy[:, 0] + 1) * width / 2, (1 - xy[:, 1]) * height / 2], axis=1)


def frame_view(points: np.ndarray, *, fovy: float, aspect: float, azimuth: float = AZIMUTH_DEG,
               elevation: float = ELEVATION_DEG, fill: float = FILL) -> View:
    """The fixed view of ``points`` ((N, 3) [m]): looking at the centre of their bounding box, from the least
    distance (to 1 mm) at which all of them are in front of the camera and inside ``fill`` of the picture."""
    pts = np.asarray(points, dtype=float)
    lookat = (pts.min(axis=0) + pts.max(axis=0)) / 2

    def fits(distance: float) -> bool:
        xy, depth = View(lookat, distance, azimuth, elevation, fovy, aspect).ndc(pts)
        return bool(np.all(depth > 0) and np.all(np.abs(xy) <= fill))

    lo, hi = 0.0, 1.0
    while not fits(hi):
        lo, hi = hi, 2 * hi
    while hi - lo > 1e-3:
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    return View(lookat, hi, azimuth, elevation, fovy, aspect)


def _gl_context(backend: str, width: int, height: int):
    """An OpenGL context of ``backend`` made current, or a RenderError saying what to install."""
    # A GLContext that fails half-way (mujoco.osmesa without libOSMesa) raises again in its __del__, which
    # Python reports as "Exception ignored in ..." on stderr when the failed object goes: the report is silenced
    # while it is built and collected.
    hook = sys.unraisablehook
    sys.unraisablehook = lambda unraisable: None
    try:
        try:
            if backend == "egl":
                from mujoco.egl import GLContext
            elif backend == "osmesa":
                from mujoco.osmesa import GLContext
            else:
                from mujoco.glfw import GLContext
            ctx = GLContext(width, height)
            ctx.make_current()
            return ctx
        except Exception as err:  # ImportError, OSError, RuntimeError, FatalError: whatever the backend raises
            refusal = _no_gl(backend, err)
        gc.collect()
    finally:
        sys.unraisablehook = hook
    raise refusal


class SceneRenderer:
    """Offscreen pictures (``height`` × ``width`` RGB) of ``robot`` (a LoadedRobot; a RobotDescription: its file
    loaded now) at given states, with paths.

    Use as a context manager (or call :meth:`close`): it holds an OpenGL context."""

    def __init__(self, robot: LoadedRobot | RobotDescription, *, width: int, height: int,
                 max_geom: int = 20000) -> None:
        mujoco = import_mujoco()
        backend = gl_backend()
        from wmm_sim.viz import RobotGeometry

        self._mj = mujoco
        self.geometry = RobotGeometry(robot)
        m = self.model = self.geometry.model
        m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), width)
        m.vis.global_.offheight = max(int(m.vis.global_.offheight), height)
        m.vis.headlight.ambient[:] = 0.35  # the file's light is a spot 5 m up; seen from ~10 m the floor is dim
        m.vis.headlight.diffuse[:] = 0.5
        self.width, self.height = width, height
        self._ctx = _gl_context(backend, width, height)
        try:
            self._con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100.value)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)
        except Exception as err:
            self._ctx.free()
            raise RenderError(f"MuJoCo cannot render offscreen with MUJOCO_GL={backend} ({err}): "
                              f"{INSTALL_HINTS.get(backend, INSTALL_HINTS['egl'])}") from err
        self._scene = mujoco.MjvScene(m, maxgeom=max_geom)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        self._kept: list[tuple[np.ndarray, np.ndarray, np.ndarray, float]] = []  # (a, b, rgba, width) per segment
        self._written = 0  # kept segments in the scene's buffer, after the model's self._base geoms
        self._base = -1
        self._opt = mujoco.MjvOption()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), dtype=np.uint8)
        self._eye = np.eye(3).ravel()
        self.set_view(frame_view(np.zeros((1, 3)), fovy=self.fovy, aspect=width / height))  # until :meth:`frame`

    @property
    def fovy(self) -> float:
        """The vertical field of view [deg] (the robot file's ``visual/global/fovy``)."""
        return float(self.model.vis.global_.fovy)

    def set_view(self, view: View) -> None:
        """Use ``view`` for the pictures from now on."""
        self.view = view
        c = self._cam
        c.lookat[:] = view.lookat
        c.distance, c.azimuth, c.elevation = view.distance, view.azimuth, view.elevation

    def frame(self, points: np.ndarray) -> View:
        """Frame ``points`` ((N, 3) [m]) with the fixed view of :func:`frame_view`, and use it."""
        self.set_view(frame_view(points, fovy=self.fovy, aspect=self.width / self.height))
        return self.view

    def pose(self, q: np.ndarray) -> np.ndarray:
        """Put the robot at q = [x, y, φ, γ, q_r]; returns its end effector's position [m]."""
        self.geometry.set_state(q)
        return self.geometry.end_effector()

    def extent(self) -> np.ndarray:
        """(2, 3) the lower and upper corner [m] of a box holding the robot's geoms at the current pose (each geom
        as its bounding sphere)."""
        m, d = self.model, self.geometry.data
        robot = np.flatnonzero(m.geom_bodyid != 0)  # every geom but the world's (the floor)
        r = m.geom_rbound[robot][:, None]
        return np.stack([np.min(d.geom_xpos[robot] - r, axis=0), np.max(d.geom_xpos[robot] + r, axis=0)])

    def keep(self, path: Polyline) -> None:
        """Draw ``path`` in every later picture (segments beyond the scene's capacity are left out)."""
        rgba = np.asarray(path.rgba, dtype=np.float32)
        pts = np.asarray(path.points, dtype=float)
        self._kept.extend((a, b, rgba, float(path.width)) for a, b in zip(pts[:-1], pts[1:]))

    def _segment(self, a: np.ndarray, b: np.ndarray, rgba: np.ndarray, width: float) -> bool:
        """Append a line segment to the scene; False when it is full."""
        mj, scn = self._mj, self._scene
        if scn.ngeom >= scn.maxgeom:
            return False
        g = scn.geoms[scn.ngeom]
        line = mj.mjtGeom.mjGEOM_LINE.value
        mj.mjv_initGeom(g, line, np.zeros(3), np.zeros(3), self._eye, rgba)
        mj.mjv_connector(g, line, width, a, b)
        scn.ngeom += 1
        return True

    def render(self, paths: Sequence[Polyline] = ()) -> np.ndarray:
        """The picture ((height, width, 3) uint8, row 0 at the top) of the robot at the last :meth:`pose`, with
        the kept segments and ``paths`` drawn in."""
        mj, scn = self._mj, self._scene
        mj.mjv_updateScene(self.model, self.geometry.data, self._opt, None, self._cam, mj.mjtCatBit.mjCAT_ALL.value,
                           scn)
        if scn.ngeom != self._base:  # the model's geoms moved the kept ones: write them all again
            self._base, self._written = scn.ngeom, 0
        scn.ngeom = self._base + self._written
        for seg in self._kept[self._written:]:
            if not self._segment(*seg):
                break
            self._written += 1
        for path in paths:
            rgba = np.asarray(path.rgba, dtype=np.float32)
            pts = np.asarray(path.points, dtype=float)
            for a, b in zip(pts[:-1], pts[1:]):
                self._segment(a, b, rgba, path.width)
        mj.mjr_render(self._rect, scn, self._con)
        mj.mjr_readPixels(self._rgb, None, self._rect, self._con)
        return np.flipud(self._rgb).copy()

    def close(self) -> None:
        """Free the OpenGL resources (idempotent)."""
        if self._con is not None:
            self._con.free()
            self._con = None
            self._ctx.free()

    def __enter__(self) -> "SceneRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
