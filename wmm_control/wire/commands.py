"""The commands on the wire (ROS-free): the controller's τ_a ↔ the serialized messages the sim reads.

- joint commands (sensor_msgs/JointState, the controller's command, protocol v2): header.stamp = the stamp of
  the state answered, header.frame_id = the echo (the publication sequence number of that state's
  /joint_states message, 20 decimal digits), name = the actuators (parameter ``actuators``), effort = τ_a,
  position and velocity empty.
- commands (std_msgs/Float64MultiArray): layout.dim[0] = ("actuators", p, p), data = τ_a in the order of
  the parameter ``actuators`` (realtime input of the sim; optional output of the controller).
- applied (sensor_msgs/JointState on wmm_sim/applied, the sim's record of every step): header.stamp = the state
  the step started from, header.frame_id = where its effort came from (:data:`APPLIED_SOURCES`), name = the
  actuators (robot file order), effort = the effort applied over the step, position and velocity empty.

The messages are serialized once and overwritten in place (:mod:`wmm_control.wire.cdr`).
"""

from __future__ import annotations

import math

import numpy as np

from wmm_control.errors import ConfigError
from wmm_control.model.description import RobotDescription
from wmm_control.protocol import ECHO_WIDTH, Reason, echo_of
from wmm_control.wire.cdr import (CdrError, Float64ArrayWriter, JointCommandReader, JointStateWriter, StampError,
                                  read_float64_array)

__all__ = ["actuator_order", "CommandEncoder", "CommandDecoder", "JointCommandEncoder", "JointCommandDecoder",
           "AppliedEncoder", "APPLIED_SOURCES"]

#: where the effort of a sim step came from: the answer to the state it starts from (lockstep: always); realtime,
#: the newest command answering an older state (a missed period), an unstamped Float64MultiArray command, zero
#: effort by the watchdog (the newest command older than command_timeout), or zero effort before any command
APPLIED_SOURCES = ("answer", "late", "array", "watchdog", "none")


def actuator_order(desc: RobotDescription, names: list[str]) -> np.ndarray:
    """Index into the robot file's actuators of each entry of ``names`` (empty = the file's order)."""
    file_order = list(desc.actuators)
    if not names:
        return np.arange(len(file_order))
    if sorted(names) != sorted(file_order):
        raise ConfigError(f"actuators: expected an ordering of {file_order}, got {list(names)}")
    return np.array([file_order.index(a) for a in names])


class CommandEncoder:
    """The controller's command (serialized Float64MultiArray) in the order of its ``actuators`` parameter."""

    def __init__(self, order: np.ndarray):
        self.order = order
        self._writer = Float64ArrayWriter("actuators", len(order))

    def encode(self, tau_a: np.ndarray | None) -> bytes:
        """τ_a (robot file order) as the serialized message; None = zero effort."""
        if tau_a is None:
            self._writer.values[:] = 0.0
        else:
            self._writer.values[:] = tau_a[self.order]
        return bytes(self._writer.data)


class CommandDecoder:
    """The sim's τ_a (robot file order) from a serialized command, or the reason it was rejected."""

    def __init__(self, order: np.ndarray):
        self.order = order
        self.tau = np.zeros(len(order))

    def decode(self, buf: bytes) -> str | None:
        """Fill ``self.tau``; None when valid."""
        try:
            vals = read_float64_array(buf)
        except CdrError:
            return Reason.COMMAND_MALFORMED
        if len(vals) != len(self.order):
            return Reason.COMMAND_WRONG_LENGTH
        if not math.isfinite(float(np.sum(vals))):
            return Reason.COMMAND_NONFINITE
        self.tau[self.order] = vals
        return None


class AppliedEncoder:
    """The sim's record of a step (wmm_sim/applied, module docstring), one message kept per source."""

    def __init__(self, actuators: list[str]):
        self._writers = {src: JointStateWriter(list(actuators), (0, 0, len(actuators)), frame_id=src)
                         for src in APPLIED_SOURCES}

    def encode(self, t_ns: int, tau: np.ndarray, source: str) -> bytes:
        """The step from t_ns under ``tau`` (robot file order), its effort from ``source``."""
        w = self._writers[source]
        w.set_stamp(t_ns)
        w.effort[:] = tau
        return bytes(w.data)


class JointCommandEncoder:
    """The controller's stamped command (serialized sensor_msgs/JointState, protocol v2): header.stamp = the
    answered state's stamp, header.frame_id = the echo, name = the actuators, effort = τ_a."""

    def __init__(self, order: np.ndarray, actuators: list[str]):
        self.order = order
        self._writer = JointStateWriter(list(actuators), (0, 0, len(order)), frame_id="0" * ECHO_WIDTH)
        self.effort = self._writer.effort

    def encode(self, t_ns: int, echo: int, tau_a: np.ndarray | None) -> bytes:
        """τ_a (robot file order; None = zero effort) answering the state of t_ns, whose /joint_states message
        had the sequence number ``echo``."""
        w = self._writer
        w.set_stamp(t_ns)
        w.set_frame_id(b"%0*d" % (ECHO_WIDTH, max(int(echo), 0) % 10 ** ECHO_WIDTH))
        if tau_a is None:
            self.effort[:] = 0.0
        else:
            self.effort[:] = tau_a[self.order]
        return bytes(w.data)


class JointCommandDecoder:
    """The sim's side of :class:`JointCommandEncoder`: ``decode`` fills ``tau`` (robot file order), ``stamp_ns``
    and ``echo``, or returns the Reason the command is refused. Joints are matched by name (any order)."""

    def __init__(self, actuators: list[str]):
        self.actuators = list(actuators)  # robot file order
        self._index = {name: i for i, name in enumerate(self.actuators)}
        self.tau = np.zeros(len(self.actuators))
        self.stamp_ns = 0
        self.echo: int | None = None
        self._reader = JointCommandReader()  # the layout of the last message is parsed once (cdr fast path)
        self._names_reason: Reason | None = Reason.COMMAND_MALFORMED  # the verdict on its name list ...
        self._slot = np.zeros(0, dtype=int)  # ... and where each of its efforts goes in tau

    def decode(self, buf: bytes) -> Reason | None:
        """None when ``buf`` is a well-formed, finite command for exactly the sim's actuators."""
        try:
            t_ns, frame_id, effort, renamed = self._reader.read(buf)
        except StampError:
            return Reason.BAD_STAMP
        except CdrError:
            return Reason.COMMAND_MALFORMED
        if renamed:
            names = self._reader.names
            if len(names) != len(self.actuators):
                self._names_reason = Reason.COMMAND_WRONG_LENGTH
            elif sorted(names) != sorted(self.actuators):
                self._names_reason = Reason.COMMAND_WRONG_NAMES
            else:
                self._names_reason = None
                self._slot = np.array([self._index[name] for name in names], dtype=int)
        if self._names_reason is not None:
            return self._names_reason
        if not all(math.isfinite(x) for x in effort):
            return Reason.COMMAND_NONFINITE
        self.tau[self._slot] = effort
        self.stamp_ns, self.echo = t_ns, echo_of(frame_id)
        return None
