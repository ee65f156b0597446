r"""The state on the wire: the sim's /clock, /joint_states and /odom ↔ the core's q and v (ROS-free).

- /joint_states (sensor_msgs/JointState): name = wheel joints (description order), steer_*, arm joints
  (:func:`joint_names`); position / velocity = angles [rad] / rates [rad/s]; effort = the torque applied over
  the step that ended at the stamp [N m] (0 for unactuated joints and at t = 0).
- /odom (nav_msgs/Odometry): frame "odom" → "base_link"; pose = P_o in the world (z = chassis height,
  orientation = the yaw φ quaternion); twist in the body frame: linear = Q(γ) η (the velocity of P_o:
  linear.x = v for (2,0), linear.y = the lateral speed for (3,0)), angular.z = φ̇ = b(γ)ᵀη (8).

The one decode (:class:`StateMap`, used by the controller's :class:`StateDecoder` and by the bag's time series):
q = [x, y, φ, γ, q_r] with φ the quaternion's yaw unwrapped continuously (no jump at ±π,
:func:`continuous_heading`), v = [η, γ̇, q̇_r] with η = [Q; bᵀ]⁺ [u_x, u_y, φ̇] (exact where [Q; bᵀ] has full
column rank). The messages are serialized once and overwritten in place (:class:`~wmm_control.wire.cdr.StateWriter`).
"""

from __future__ import annotations

import math

import numpy as np

from wmm_control.model.description import RobotDescription
from wmm_control.protocol import Reason
from wmm_control.wire.cdr import CdrError, JointStateReader, StampError, StateWriter, read_odometry
from wmm_control.wire.clock import ClockWriter

__all__ = ["joint_names", "yaw", "continuous_heading", "StateMap", "StateEncoder", "StateDecoder"]

_TWO_PI = 2.0 * math.pi


def joint_names(desc: RobotDescription) -> list[str]:
    """/joint_states names: wheels (description order), steering joints, arm joints."""
    return [w.joint for w in desc.wheels] + list(desc.steer_joints) + list(desc.arm_joints)


def yaw(x: float, y: float, z: float, w: float) -> float:
    """Z-Y-X Euler yaw of a quaternion (x, y, z, w) [rad], in (−π, π]."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def continuous_heading(yaw_now: float, phi_before: float | None) -> float:
    """φ [rad]: the yaw ``yaw_now`` shifted by the whole turns that put it nearest the heading before (none: as is)."""
    if phi_before is None:
        return yaw_now
    return yaw_now + _TWO_PI * round((phi_before - yaw_now) / _TWO_PI)


def _twist_matrix(desc: RobotDescription, gamma: np.ndarray) -> np.ndarray:
    """A(γ) = [Q(γ); b(γ)ᵀ] (3×m): body twist [u_x, u_y, φ̇] = A η (8)."""
    plat = desc.platform
    return np.vstack([plat.Q(gamma, desc.params), plat.b(gamma, desc.params)])


class StateMap:
    """The robot's map between the messages' quantities and the core's (q, v) (see the module docstring).

    ``joints`` are the steering and arm joints (the /joint_states entries q and v carry), ``m``/``s`` the
    platform's η and γ sizes; [Q; bᵀ] and its pseudo-inverse are computed once when they do not depend on γ.
    """

    def __init__(self, desc: RobotDescription):
        self.desc = desc
        self.m, self.s = desc.platform.m, desc.platform.s
        self.joints = list(desc.steer_joints) + list(desc.arm_joints)
        self.A_fixed = _twist_matrix(desc, np.zeros(0)) if self.s == 0 else None  # A when it has no γ
        self._A_pinv = np.linalg.pinv(self.A_fixed) if self.A_fixed is not None else None

    def twist_matrix(self, gamma: np.ndarray) -> np.ndarray:
        """A(γ) = [Q(γ); b(γ)ᵀ] (3×m): the body twist [u_x, u_y, φ̇] = A η (8) that /odom carries."""
        return self.A_fixed if self.A_fixed is not None else _twist_matrix(self.desc, gamma)

    def fill(self, q: np.ndarray, v: np.ndarray, pose_xy_phi, twist, joint_pos, joint_vel) -> None:
        """Write q = [x, y, φ, γ, q_r] and v = [η, γ̇, q̇_r] from (x, y, φ), the body twist [u_x, u_y, φ̇] and the
        positions and rates of :attr:`joints` (φ already continuous: :func:`continuous_heading`)."""
        m, s = self.m, self.s
        q[0], q[1], q[2] = pose_xy_phi
        q[3:] = joint_pos
        A_pinv = self._A_pinv if self._A_pinv is not None else np.linalg.pinv(_twist_matrix(self.desc, q[3:3 + s]))
        v[:m] = A_pinv @ np.asarray(twist, dtype=float)
        v[m:] = joint_vel


class StateEncoder:
    """The sim's /clock, /joint_states and /odom, serialized in place (:class:`~wmm_control.wire.cdr.StateWriter`)."""

    def __init__(self, desc: RobotDescription):
        self.desc = desc
        self.m, self.s, self.n = desc.platform.m, desc.platform.s, desc.n
        names = joint_names(desc)
        self.writer = StateWriter(names, frame_id="odom", child_frame_id="base_link")
        self._clock = ClockWriter()
        self._map = StateMap(desc)
        self._A = self._map.A_fixed
        self._effort_index = np.array([names.index(j) for j in desc.actuator_joints])
        self.nw = len(desc.wheels)
        self.writer.pose[2] = float(desc.chassis_height)

    def clock(self, t_ns: int) -> bytes:
        """Serialized rosgraph_msgs/Clock at t [ns]."""
        return self._clock.encode(t_ns)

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
        A = self._A if self._A is not None else self._map.twist_matrix(q[3:3 + s])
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
        self._map = StateMap(desc)
        self._needed = self._map.joints
        self._js_reader = JointStateReader()
        self._index: list[int] | None = None
        self._js_pos = np.zeros(self.s + self.n)
        self._js_vel = np.zeros(self.s + self.n)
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
        self._phi = phi = continuous_heading(yaw(ox, oy, oz, ow), self._phi)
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
        x, y, phi, ux, uy, wz = self._odom_vals
        self._map.fill(self.q, self.v, (x, y, phi), (ux, uy, wz), self._js_pos, self._js_vel)
        return self.q, self.v
