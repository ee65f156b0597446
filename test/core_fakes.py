"""Fakes for testing the two ROS-free loop cores directly, as ros2_controllers' tests do with a controller: the
core is built with fake interfaces and driven by the test (no DDS, no node, no private name).

- :class:`FakeClock`: the ``clock=`` argument of both cores (wall time [s]); the test advances it.
- :class:`FakeLog`: a logger recording ``info/warning/error/debug(msg, **kw)``.
- :class:`SimOutboxRecorder`: a :class:`wmm_sim.stepper.SimOutbox` keeping every /clock stamp and state, the states
  encoded as the sim node encodes them (real joint_states and odom bytes).
- :class:`RecordingPlant`: a real plant that records the efforts it is given (and can fail on a given step).
- :class:`ControlOutboxRecorder`: a :class:`wmm_control.control.loop.ControlOutbox` keeping every command and the
  internals of every tick.
- :func:`joint_command`, :func:`array_command`: serialized commands of any content (rclpy's serializer).
"""

from __future__ import annotations

import copy

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from wmm_control.errors import PlantError
from wmm_control.nodes.reference_msgs import read_reference
from wmm_control.wire import StateEncoder
from wmm_control.protocol import ECHO_WIDTH, Reason

MS = 1_000_000


class FakeClock:
    """Wall time [s] that moves only when told: ``advance(s)``, plus ``tick`` at every reading (the cores order
    arrivals by this clock, which a real one never reads twice alike)."""

    def __init__(self, t: float = 1000.0, tick: float = 1e-6) -> None:
        self.t, self.tick = float(t), float(tick)

    def __call__(self) -> float:
        self.t += self.tick
        return self.t

    def advance(self, seconds: float) -> None:
        self.t += seconds


class FakeLog:
    """A logger: ``records`` holds (level, message, keyword arguments) of every call."""

    def __init__(self) -> None:
        self.records: list[tuple[str, str, dict]] = []

    def _log(self, level: str, msg: str, **kw) -> None:
        self.records.append((level, msg, kw))

    def debug(self, msg: str, **kw) -> None:
        self._log("debug", msg, **kw)

    def info(self, msg: str, **kw) -> None:
        self._log("info", msg, **kw)

    def warning(self, msg: str, **kw) -> None:
        self._log("warning", msg, **kw)

    def error(self, msg: str, **kw) -> None:
        self._log("error", msg, **kw)

    def messages(self, level: str, containing: str = "") -> list[str]:
        return [m for lvl, m, _ in self.records if lvl == level and containing in m]


class SimOutboxRecorder:
    """The sim's outbox in a test: ``clocks`` the /clock stamps [ns], ``states`` the (joint_states, odom) bytes."""

    def __init__(self, desc) -> None:
        self.encoder = StateEncoder(desc)
        self.clocks: list[int] = []
        self.states: list[tuple[bytes, bytes]] = []

    def encode(self, t_ns: int, plant, tau_applied):
        """(joint_states, odom) bytes of the plant now (the ideal plant: wheel rates from its kinematics)."""
        q, v = plant.q, plant.v
        return self.encoder.encode(t_ns, q, v, plant.wheel_angles, plant.robot.dynamics.wheel_rates(q, v), tau_applied)

    def clock(self, t_ns: int) -> None:
        self.clocks.append(t_ns)

    def state(self, payload) -> None:
        self.states.append(payload)


class RecordingPlant:
    """A real plant whose ``step`` records the effort it is given (``applied``); ``fail_at``: the step number
    (1, 2, …) that raises PlantError instead."""

    def __init__(self, plant, fail_at: int | None = None) -> None:
        self.plant = plant
        self.applied: list[np.ndarray] = []
        self.fail_at = fail_at

    def __getattr__(self, name):
        return getattr(self.plant, name)

    def step(self, tau):
        self.applied.append(np.array(tau, dtype=float))
        if self.fail_at is not None and len(self.applied) >= self.fail_at:
            raise PlantError("the plant diverged (test)")
        return self.plant.step(tau)


class ControlOutboxRecorder:
    """The controller's outbox in a test: ``commands`` (t_ns, echo, τ or None = zero effort), ``ticks``
    (t_ns, y_d, diag, τ, law_failures) of the internals, copied."""

    def __init__(self) -> None:
        self.commands: list[tuple[int, int, np.ndarray | None]] = []
        self.ticks: list[tuple] = []

    def command(self, t_ns: int, echo: int, tau) -> None:
        self.commands.append((t_ns, echo, None if tau is None else np.array(tau, dtype=float)))

    def internals(self, t_ns: int, y_d, diag, tau, law_failures: int) -> None:
        self.ticks.append((t_ns, np.array(y_d), copy.deepcopy(diag), np.array(tau), law_failures))

    def efforts(self) -> list[np.ndarray]:
        """The commands' efforts, zero effort as zeros."""
        p = next((len(c[2]) for c in self.commands if c[2] is not None), 0)
        return [np.zeros(p) if tau is None else tau for _, _, tau in self.commands]


def echo(seq: int) -> str:
    """header.frame_id echoing the sequence number ``seq``."""
    return f"{seq:0{ECHO_WIDTH}d}"


def joint_command(stamp, frame_id: str, names, effort, position=()) -> bytes:
    """A serialized sensor_msgs/JointState command; ``stamp`` = (sec, nanosec), or a stamp in ns."""
    msg = JointState(name=list(names), effort=[float(x) for x in effort], position=list(position))
    if isinstance(stamp, int):
        stamp = divmod(stamp, 10**9)
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp
    msg.header.frame_id = frame_id
    return serialize_message(msg)


def array_command(values) -> bytes:
    """A serialized Float64MultiArray command."""
    return serialize_message(Float64MultiArray(data=[float(x) for x in values]))


def reference_reader(outputs: list[str]):
    """raw /reference bytes → (window, reason), as the controller node hands them to the loop."""

    def read(raw: bytes):
        try:
            msg = deserialize_message(raw, JointTrajectory)
        except Exception:  # noqa: BLE001 - rclpy raises RMWError / RuntimeError on bad bytes
            return None, Reason.REFERENCE_MALFORMED
        return read_reference(msg, outputs)

    return read
