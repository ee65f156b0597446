r"""State, command, internals and reference messages ↔ the core's arrays (the ROS interface contract).

Layouts (standard messages only):

- /joint_states (sensor_msgs/JointState): name = wheel joints (description order), steer_*, arm joints;
  position / velocity = angles [rad] / rates [rad/s]; effort = the torque applied over the step that ended
  at the stamp [N m] (0 for unactuated joints and at t = 0).
- /odom (nav_msgs/Odometry): frame "odom" → "base_link"; pose = P_o in the world (z = chassis height,
  orientation = the yaw φ quaternion); twist in the body frame: linear = Q(γ) η (the velocity of P_o:
  linear.x = v for (2,0), linear.y = the lateral speed for (3,0)), angular.z = φ̇ = b(γ)ᵀη (8).
  The controller recovers η = [Q; bᵀ]⁺ [u_x, u_y, φ̇] (exact where [Q; bᵀ] has full column rank) and
  unwraps φ continuously (no jump at ±π).
- joint commands (sensor_msgs/JointState, the controller's command, protocol v2): header.stamp = the stamp of
  the state answered, header.frame_id = the echo (the publication sequence number of that state's
  /joint_states message, 20 decimal digits), name = the actuators (parameter ``actuators``), effort = τ_a,
  position and velocity empty.
- commands (std_msgs/Float64MultiArray): layout.dim[0] = ("actuators", p, p), data = τ_a in the order of
  the parameter ``actuators`` (realtime input of the sim; optional output of the controller).
- internals (sensor_msgs/JointState): name[i] = signal, position[i] = value (see :func:`internal_names`), then
  the controller's counters (:data:`INTERNAL_COUNTERS`; bags recorded before them lack them).
- /reference (trajectory_msgs/JointTrajectory): joint_names = output names; header.stamp = window start;
  points carry positions / velocities / accelerations = y_d, ẏ_d, ÿ_d and time_from_start.

Hot-path objects are allocated once: the state messages are serialized once and then overwritten in place
(:mod:`wmm_control.nodes.cdr`; the controller reads them raw); so are the command and internals messages.
"""

from __future__ import annotations

import array
import math
import struct

import numpy as np
from builtin_interfaces.msg import Duration
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from wmm_control.errors import ConfigError
from wmm_control.model.description import RobotDescription
from wmm_control.nodes.cdr import (CdrError, Float64ArrayWriter, JointCommandReader, JointStateReader, JointStateWriter,
                                   StampError, StateWriter, read_float64_array, read_odometry)
from wmm_control.nodes.preview import PreviewWindow
from wmm_control.protocol import ECHO_WIDTH, Reason, echo_of, stamp_ok

__all__ = ["NS", "stamp_ns", "set_stamp", "joint_names", "actuator_order", "StateEncoder", "StateDecoder",
           "AppliedEncoder",
           "CommandEncoder", "CommandDecoder", "JointCommandEncoder", "JointCommandDecoder", "InternalsEncoder",
           "internal_names", "INTERNAL_COUNTERS", "reference_message", "read_reference"]

NS = 1_000_000_000
_TWO_PI = 2.0 * math.pi


def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time → integer nanoseconds."""
    return stamp.sec * NS + stamp.nanosec


def set_stamp(stamp, t_ns: int) -> None:
    """Write integer nanoseconds into a builtin_interfaces/Time."""
    stamp.sec, stamp.nanosec = divmod(int(t_ns), NS)


def joint_names(desc: RobotDescription) -> list[str]:
    """/joint_states names: wheels (description order), steering joints, arm joints."""
    return [w.joint for w in desc.wheels] + list(desc.steer_joints) + list(desc.arm_joints)


def actuator_order(desc: RobotDescription, names: list[str]) -> np.ndarray:
    """Index into the robot file's actuators of each entry of ``names`` (empty = the file's order)."""
    file_order = list(desc.actuators)
    if not names:
        return np.arange(len(file_order))
    if sorted(names) != sorted(file_order):
        raise ConfigError(f"actuators: expected an ordering of {file_order}, got {list(names)}")
    return np.array([file_order.index(a) for a in names])


def _yaw(x: float, y: float, z: float, w: float) -> float:
    """Z-Y-X Euler yaw of a quaternion [rad], in (−π, π]."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _twist_matrix(desc: RobotDescription, gamma: np.ndarray) -> np.ndarray:
    """A(γ) = [Q(γ); b(γ)ᵀ] (3×m): body twist [u_x, u_y, φ̇] = A η (8)."""
    plat = desc.platform
    return np.vstack([plat.Q(gamma, desc.params), plat.b(gamma, desc.params)])


class StateEncoder:
    """The sim's /clock, /joint_states and /odom, serialized in place (:class:`~wmm_control.nodes.cdr.StateWriter`)."""

    def __init__(self, desc: RobotDescription):
        self.desc = desc
        self.m, self.s, self.n = desc.platform.m, desc.platform.s, desc.n
        names = joint_names(desc)
        self.writer = StateWriter(names, frame_id="odom", child_frame_id="base_link")
        self._clock = bytearray(b"\x00\x01\x00\x00" + bytes(8))
        self._effort_index = np.array([names.index(j) for j in desc.actuator_joints])
        self.nw = len(desc.wheels)
        self.writer.pose[2] = float(desc.chassis_height)
        self._A = _twist_matrix(desc, np.zeros(0)) if self.s == 0 else None

    def clock(self, t_ns: int) -> bytes:
        """Serialized rosgraph_msgs/Clock at t [ns]."""
        struct.pack_into("<iI", self._clock, 4, *divmod(int(t_ns), NS))
        return bytes(self._clock)

    def encode(self, t_ns: int, q: np.ndarray, v: np.ndarray, wheel_angles, wheel_rates,
               tau_applied: np.ndarray | None) -> tuple[bytes, bytes]:
        """Serialized (JointState, Odometry) at t; tau_applied in the robot file's actuator order."""
        m, s, nw, w = self.m, self.s, self.nw, self.writer
        w.set_stamp(t_ns)
        pos, vel = w.pos, w.vel
        pos[:nw] = wheel_angles
        vel[:nw] = wheel_rates
        pos[nw:] = q[3:]  # γ, q_r
        vel[nw:] = v[m:]  # γ̇, q̇_r
        if tau_applied is None:
            w.eff[:] = 0.0
        else:
            w.eff[self._effort_index] = tau_applied
        half = 0.5 * float(q[2])
        pose = w.pose
        pose[0], pose[1] = q[0], q[1]
        pose[5], pose[6] = math.sin(half), math.cos(half)
        A = self._A if self._A is not None else _twist_matrix(self.desc, q[3:3 + s])
        u = A @ v[:m]
        tw = w.twist
        tw[0], tw[1], tw[5] = u[0], u[1], u[2]
        return bytes(w.js), bytes(w.odom)


class StateDecoder:
    """The controller's q = [x, y, φ, γ, q_r] and v = [η, γ̇, q̇_r] from serialized /joint_states and /odom.

    Each ``read_*`` checks one message and returns None, or the reason it was rejected (malformed or
    non-finite); ``state()`` gives the state once both messages of one stamp were read and valid.
    """

    def __init__(self, desc: RobotDescription):
        self.desc = desc
        self.m, self.s, self.n = desc.platform.m, desc.platform.s, desc.n
        self.nq, self.p = desc.nq, desc.p
        self._needed = list(desc.steer_joints) + list(desc.arm_joints)
        self._js_reader = JointStateReader()
        self._index: list[int] | None = None
        self._js_pos = np.zeros(self.s + self.n)
        self._js_vel = np.zeros(self.s + self.n)
        self._A_pinv = np.linalg.pinv(_twist_matrix(desc, np.zeros(0))) if self.s == 0 else None
        self.q = np.zeros(self.nq)
        self.v = np.zeros(self.p)
        self.reset()

    def reset(self) -> None:
        """Forget the messages read so far and the heading history."""
        self.js_ns: int | None = None
        self.odom_ns: int | None = None
        self.js_ok = self.odom_ok = False
        self._phi: float | None = None
        self._odom_vals = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def read_joint_states(self, buf: bytes) -> str | None:
        """Take the steering and arm joints of one serialized /joint_states message."""
        self.js_ok = False
        try:
            t_ns, pos, vel, renamed = self._js_reader.read(buf)
        except StampError:
            self.js_ns = None
            return Reason.BAD_STAMP
        except CdrError:
            self.js_ns = None
            return Reason.JOINT_STATES_MALFORMED
        self.js_ns = t_ns
        if renamed:
            names = self._js_reader.names
            if any(j not in names for j in self._needed):
                self._index = None
                return Reason.JOINT_STATES_MISSING_JOINT
            self._index = [names.index(j) for j in self._needed]
        elif self._index is None:
            return Reason.JOINT_STATES_MISSING_JOINT
        if len(pos) != len(self._js_reader.names) or len(vel) != len(pos):
            return Reason.JOINT_STATES_MALFORMED
        idx = self._index
        p_vals = [pos[i] for i in idx]
        v_vals = [vel[i] for i in idx]
        if not math.isfinite(sum(p_vals) + sum(v_vals)):
            return Reason.JOINT_STATES_NONFINITE
        self._js_pos[:] = p_vals
        self._js_vel[:] = v_vals
        self.js_ok = True
        return None

    def read_odom(self, buf: bytes) -> str | None:
        """Take the pose and twist of one serialized /odom message; φ is unwrapped against the last one."""
        self.odom_ok = False
        try:
            t_ns, vals = read_odometry(buf)
        except StampError:
            self.odom_ns = None
            return Reason.BAD_STAMP
        except CdrError:
            self.odom_ns = None
            return Reason.ODOM_MALFORMED
        if self.odom_ns is not None and t_ns < self.odom_ns:
            self._phi = None  # time went backwards (reset): restart the unwrapping
        self.odom_ns = t_ns
        if not math.isfinite(sum(vals)):
            return Reason.ODOM_NONFINITE
        x, y, ox, oy, oz, ow, vx, vy, wz = vals
        norm2 = ox * ox + oy * oy + oz * oz + ow * ow
        if not 0.81 < norm2 < 1.21:
            return Reason.ODOM_BAD_QUATERNION
        yaw = _yaw(ox, oy, oz, ow)
        if self._phi is None:
            phi = yaw
        else:
            phi = yaw + _TWO_PI * round((self._phi - yaw) / _TWO_PI)  # continuous heading
        self._phi = phi
        self._odom_vals = (x, y, phi, vx, vy, wz)
        self.odom_ok = True
        return None

    def complete(self) -> bool:
        """Both messages of one stamp have been read (valid or not)."""
        return self.js_ns is not None and self.js_ns == self.odom_ns

    def valid(self) -> bool:
        """Both messages of the current stamp were valid."""
        return self.complete() and self.js_ok and self.odom_ok

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, v) of the current stamp (the decoder's own arrays, overwritten by the next state)."""
        s, m = self.s, self.m
        x, y, phi, ux, uy, wz = self._odom_vals
        q, v = self.q, self.v
        q[0], q[1], q[2] = x, y, phi
        q[3:] = self._js_pos
        gamma = self._js_pos[:s]
        A_pinv = self._A_pinv if self._A_pinv is not None else np.linalg.pinv(_twist_matrix(self.desc, gamma))
        v[:m] = A_pinv @ np.array((ux, uy, wz))
        v[m:] = self._js_vel
        return q, v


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


class AppliedEncoder:
    """The sim's record of a step (serialized sensor_msgs/JointState on wmm_sim/applied): header.stamp = the state
    the step started from, header.frame_id = where the effort came from (wmm_sim.stepper.APPLIED_SOURCES), name =
    the actuators (robot file order), effort = the effort applied over the step."""

    def __init__(self, actuators: list[str], sources: tuple[str, ...]):
        self._writers = {src: JointStateWriter(list(actuators), (0, 0, len(actuators)), frame_id=src)
                         for src in sources}

    def encode(self, t_ns: int, tau: np.ndarray, source: str) -> bytes:
        """The step from t_ns under ``tau`` (robot file order), of ``source``."""
        w = self._writers[source]
        w.set_stamp(t_ns)
        w.effort[:] = tau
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


#: The controller's counters at the end of every internals message, after the signals of one tick
#: (:func:`internal_names`): law_failures = its ticks since start whose τ_cmd came out non-finite.
INTERNAL_COUNTERS = ("law_failures",)


def internal_names(outputs: list[str], actuators: list[str], n_alpha: int) -> list[str]:
    """Signal names of one law tick in /wmm_controller/internals, in message order (the message then carries
    :data:`INTERNAL_COUNTERS`)."""
    names = []
    for sig in ("y", "y_d", "e", "mu", "eps", "z"):
        names += [f"{sig}/{o}" for o in outputs]
    for sig in ("tau_cmd", "tau"):
        names += [f"{sig}/{a}" for a in actuators]
    return names + ["W_norm", "V_norm"] + [f"alpha/{i}" for i in range(n_alpha)] + ["ok", "violated"]


class InternalsEncoder:
    """/wmm_controller/internals: one serialized JointState per tick, names fixed, values in ``position``."""

    def __init__(self, outputs: list[str], actuators: list[str], n_alpha: int, order: np.ndarray):
        self.p, self.n_alpha, self.order = len(outputs), n_alpha, order
        self.names = internal_names(outputs, actuators, n_alpha) + list(INTERNAL_COUNTERS)
        self._ok = 8 * self.p + 2 + n_alpha  # index of "ok"; then "violated", then the counters
        self._writer = JointStateWriter(self.names, (len(self.names), 0, 0))
        self.values = self._writer.position

    def encode(self, t_ns: int, y_d: np.ndarray, diag, tau: np.ndarray, *, law_failures: int = 0) -> bytes:
        """Fill from the controller's Diagnostics and counters; tau_cmd and tau in the command's actuator order."""
        p, val, o = self.p, self.values, self.order
        self._writer.set_stamp(t_ns)
        val[0:p], val[p:2 * p], val[2 * p:3 * p] = diag.y, y_d, diag.e
        val[3 * p:4 * p], val[4 * p:5 * p], val[5 * p:6 * p] = diag.mu, diag.eps, diag.z
        val[6 * p:7 * p], val[7 * p:8 * p] = diag.tau_cmd[o], tau[o]
        i = 8 * p
        val[i], val[i + 1] = diag.W_norm, diag.V_norm
        val[i + 2:i + 2 + self.n_alpha] = diag.alpha
        k = self._ok
        val[k] = 1.0 if diag.ok else 0.0
        val[k + 1] = float(np.count_nonzero(diag.violated))
        val[k + 2] = float(law_failures)
        return bytes(self._writer.data)


def reference_message(names: list[str], start_ns: int, t_ns: list[int], Y: np.ndarray, Yd: np.ndarray,
                      Ydd: np.ndarray) -> JointTrajectory:
    """A preview window as a JointTrajectory (header.stamp = window start, time_from_start = offsets)."""
    msg = JointTrajectory()
    set_stamp(msg.header.stamp, start_ns)
    msg.joint_names = list(names)
    points = []
    for k, t in enumerate(t_ns):
        pt = JointTrajectoryPoint()
        pt.positions = array.array("d", Y[k].tobytes())
        pt.velocities = array.array("d", Yd[k].tobytes())
        pt.accelerations = array.array("d", Ydd[k].tobytes())
        sec, nsec = divmod(int(t - start_ns), NS)
        pt.time_from_start = Duration(sec=sec, nanosec=nsec)
        points.append(pt)
    msg.points = points
    return msg


def read_reference(msg: JointTrajectory, names: list[str]) -> tuple[PreviewWindow | None, str | None]:
    """(window, None) from a JointTrajectory whose joint_names are the controller's outputs (any order),
    or (None, reason) when it is malformed or non-finite."""
    jn = list(msg.joint_names)
    if sorted(jn) != sorted(names) or len(jn) != len(names):
        return None, Reason.REFERENCE_WRONG_NAMES
    perm = [jn.index(nm) for nm in names]
    pts = msg.points
    if not pts:
        return None, Reason.REFERENCE_EMPTY
    k = len(jn)
    if not stamp_ok(msg.header.stamp.sec, msg.header.stamp.nanosec):
        return None, Reason.BAD_STAMP
    start = stamp_ns(msg.header.stamp)
    t_ns, rows = [], ([], [], [])
    for pt in pts:
        if len(pt.positions) != k or len(pt.velocities) != k or len(pt.accelerations) != k or \
                not stamp_ok(pt.time_from_start.sec, pt.time_from_start.nanosec):
            return None, Reason.REFERENCE_MALFORMED
        t_ns.append(start + pt.time_from_start.sec * NS + pt.time_from_start.nanosec)
        rows[0].append(pt.positions)
        rows[1].append(pt.velocities)
        rows[2].append(pt.accelerations)
    Y, Yd, Ydd = (np.array(r, dtype=float)[:, perm] for r in rows)
    if not (np.all(np.isfinite(Y)) and np.all(np.isfinite(Yd)) and np.all(np.isfinite(Ydd))):
        return None, Reason.REFERENCE_NONFINITE
    try:
        return PreviewWindow(t_ns, Y, Yd, Ydd), None
    except ValueError:
        return None, Reason.REFERENCE_MALFORMED
