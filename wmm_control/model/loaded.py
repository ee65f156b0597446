"""A robot file loaded once per experiment: its text, its description, its MuJoCo model and its Pinocchio models.

dm_control's ``Physics.from_xml_string`` idea: the file is parsed once, and everything that needs the robot reads
the loaded object — the controller's model, the plant, the markers, the render scene, the bag analysis. Each is
handed it (``make_plant(sim_params, robot=...)``, ``build_robot(robot, θ_d, scale)``, ``RobotGeometry(robot)``);
a node composed with others (``stack_node``) is handed the one its neighbours loaded when it names the same file
(:func:`load_robot`'s ``share``).

What is held, and how often each is made per :class:`LoadedRobot`:

- ``text``: the file read once; MuJoCo parses this text (a file with ``<include>`` is parsed from its path,
  so that MuJoCo finds the included files beside it);
- ``spec`` (MjSpec) and ``mj_model`` (MjModel): parsed and compiled once. The description is read from
  ``mj_model``; a user that changes a model (the plant's timestep and actuator limits, the renderer's light)
  works on a copy (``copy.deepcopy``), and a model with more bodies (the plant's payload) is compiled from a
  copy of ``spec``: never a second parse;
- ``description``: the roles and geometry (:func:`wmm_control.model.description.read_description`);
- ``pinocchio(scale)``: Pinocchio's model, built from the file once (Pinocchio reads MJCF from a path only);
  each scale (1 for the true model, ``model.nominal_scale`` for the controller's D̂ of (26)) is a scaled copy
  of that one, made once. The models are constant: every user makes its own data (scratch).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from wmm_control.errors import ModelError
from wmm_control.model.description import RobotDescription, import_mujoco, read_description, resolve_model_path

__all__ = ["LoadedRobot", "load_robot"]


class LoadedRobot:
    """One robot file, parsed once (module docstring). Build it with :func:`load_robot`.

    Attributes
    ----------
    path:
        The resolved robot file.
    text:
        Its contents, read once; ``sha256`` their hash (hex).
    spec, mj_model:
        MuJoCo's spec of the file and the model compiled from it, as written (no sim settings); read-only for
        their users (copy before changing).
    description:
        The roles and geometry of the file.
    """

    def __init__(self, path: Path, text: str) -> None:
        mujoco = import_mujoco()
        self.path = path
        self.text = text
        self.sha256 = hashlib.sha256(text.encode()).hexdigest()
        try:
            if "<include" in text:
                self.spec = mujoco.MjSpec.from_file(str(path))
            else:
                self.spec = mujoco.MjSpec.from_string(text)
                self.spec.modelfiledir = str(path.parent)  # meshes and textures beside the file
            self.mj_model = self.spec.compile()
        except Exception as err:  # mujoco raises ValueError with the parser's message
            raise ModelError(f"robot file {path}: {err}") from err
        self.description: RobotDescription = read_description(self.mj_model, path)
        self._pinocchio: dict[float, object] = {}
        self._urdf: str | None = None

    def urdf(self) -> str:
        """The file as URDF (:mod:`wmm_control.model.urdf`: robot_description), generated once from the compiled
        model (no second read of the file)."""
        if self._urdf is None:
            from wmm_control.model.urdf import urdf_from_mujoco

            try:
                self._urdf = urdf_from_mujoco(self.mj_model, self.path.stem)
            except ValueError as err:
                raise ModelError(str(err)) from err
        return self._urdf

    def __repr__(self) -> str:
        return f"LoadedRobot({str(self.path)!r}, sha256={self.sha256[:12]})"

    def names(self, description: str | Path) -> bool:
        """Whether ``description`` (a ``model.description`` value) names this robot's file."""
        try:
            return resolve_model_path(description) == self.path
        except ModelError:
            return False

    def pinocchio(self, scale: float = 1.0):
        """Pinocchio's model of the file with every mass, inertia, armature and damping × ``scale`` (constant:
        share it, make a ``createData()`` per user). The file is read by Pinocchio once; each scale once."""
        from wmm_control.model.dynamics import build_pinocchio, scaled_pinocchio

        if not scale > 0:
            raise ModelError(f"dynamics scale must be > 0, got {scale}")
        key = float(scale)
        if key not in self._pinocchio:
            if 1.0 not in self._pinocchio:
                self._pinocchio[1.0] = build_pinocchio(self.path)
            if key != 1.0:
                self._pinocchio[key] = scaled_pinocchio(self._pinocchio[1.0], key)
        return self._pinocchio[key]


def load_robot(description: str | Path | RobotDescription | LoadedRobot, *,
               share: LoadedRobot | None = None) -> LoadedRobot:
    """The robot file ``description`` names, loaded: ``share`` when that is the same file (a neighbour loaded it
    already), ``description`` itself when it is loaded, else the file read and parsed now.

    A RobotDescription is taken as the file it was read from (a library caller that holds only the description;
    that parses the file again: hand the LoadedRobot down instead)."""
    if isinstance(description, LoadedRobot):
        return description
    if isinstance(description, RobotDescription):
        description = description.path
    path = resolve_model_path(description)
    if share is not None and share.path == path:
        return share
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ModelError(f"robot file {path}: cannot be read ({err})") from err
    return LoadedRobot(path, text)
