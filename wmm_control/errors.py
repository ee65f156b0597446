"""Error types of wmm_control: each subclasses the built-in it refines, and says what was expected."""

from __future__ import annotations

__all__ = ["one_line", "WmmError", "ConfigError", "ModelError", "SingularityError", "PlantError", "ReferenceError_",
           "RclpyCompatError", "IntegrityError"]


class WmmError(Exception):
    """Base of every error this package raises on purpose."""


class ConfigError(WmmError, ValueError):
    """A parameter, a scenario file or a robot file is malformed or out of range."""


class ModelError(WmmError, ValueError):
    """The robot description cannot be turned into the controller's model."""


class SingularityError(WmmError, ArithmeticError):
    """The decoupling matrix D(x) = J M^-1 B_a (13) or J is (numerically) singular."""


class PlantError(WmmError, RuntimeError):
    """The simulated plant became non-finite or unstable (dm_control's PhysicsError pattern)."""


class ReferenceError_(WmmError, LookupError):
    """A reference (preview window) does not cover the requested time."""


class RclpyCompatError(WmmError, RuntimeError):
    """The installed rclpy lacks a private name :mod:`wmm_control.nodes.rclpy_compat` relies on."""


class IntegrityError(WmmError, RuntimeError):
    """A file or a run cannot be trusted: a failed checksum, a controller takeover (exit code 4,
    :data:`wmm_control.exits.INTEGRITY`)."""


def one_line(err: BaseException) -> str:
    """An error's text on one line (its whitespace runs, newlines included, made single spaces)."""
    return " ".join(str(err).split())
