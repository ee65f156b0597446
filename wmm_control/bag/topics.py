"""The topics of the stack as a bag sees them: names, Jazzy type names, the QoS the contract offers.

ROS-free (no rclpy): the recorder and the replay convert these with :mod:`wmm_control.bag.ros`.
The table is the ROS interface contract (README / DESIGN.md "Data flow and timing"):
the recorded streams RELIABLE, KEEP_LAST 1000 (``RECORDED_DEPTH``), VOLATILE; /diagnostics depth 10;
/reference TRANSIENT_LOCAL depth 1, so that a late controller gets the current preview window.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from wmm_control.protocol import Reason, read_clock_ns, stamp_ok

from wmm_control import topics as _names
from wmm_control.topics import RECORDED_DEPTH, canonical

# The bag tools' names: the root-namespace form of the stack's topics (a bag of a namespaced stack records
# /robot1/joint_states …; the recorder stores the namespace and the reader maps the names back).
CLOCK, JOINT_STATES, ODOM, APPLIED, REFERENCE, COMMANDS, JOINT_COMMANDS, INTERNALS, DIAGNOSTICS, MARKERS = (
    canonical(n) for n in (_names.CLOCK, _names.JOINT_STATES, _names.ODOM, _names.APPLIED, _names.REFERENCE,
                           _names.COMMANDS, _names.JOINT_COMMANDS, _names.INTERNALS, _names.DIAGNOSTICS,
                           _names.MARKERS))

__all__ = ["TopicSpec", "STACK_TOPICS", "DEFAULT_TOPICS", "READY_TOPICS", "CLOCK", "JOINT_STATES", "ODOM",
           "APPLIED", "REFERENCE", "COMMANDS", "JOINT_COMMANDS", "INTERNALS", "DIAGNOSTICS", "contract_qos", "clock_ns",
           "header_stamp_ns", "valid_clock_ns", "valid_header_stamp_ns", "OWNED", "node_topic"]


_DEFAULT_TIME = QosTime(0, 0)  # rmw's "unspecified": the DDS default (infinite deadline, lifespan, lease)


@dataclass(frozen=True)
class TopicSpec:
    """One topic: its message type (``pkg/msg/Name``) and the QoS its publisher offers."""

    name: str
    msgtype: str
    depth: int = 10
    transient_local: bool = False

    @property
    def qos(self) -> Qos:
        """The offered QoS of the contract, as a rosbags :class:`~rosbags.interfaces.Qos`."""
        return contract_qos(depth=self.depth, transient_local=self.transient_local)


def contract_qos(*, depth: int = 10, transient_local: bool = False) -> Qos:
    """RELIABLE, KEEP_LAST ``depth``, VOLATILE (or TRANSIENT_LOCAL), DDS defaults for the rest."""
    return Qos(QosHistory.KEEP_LAST, depth, QosReliability.RELIABLE,
               QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
               _DEFAULT_TIME, _DEFAULT_TIME, QosLiveliness.AUTOMATIC, _DEFAULT_TIME, False)


STACK_TOPICS: dict[str, TopicSpec] = {s.name: s for s in (
    TopicSpec(CLOCK, "rosgraph_msgs/msg/Clock", depth=RECORDED_DEPTH, transient_local=True),
    TopicSpec(JOINT_STATES, "sensor_msgs/msg/JointState", depth=RECORDED_DEPTH),
    TopicSpec(ODOM, "nav_msgs/msg/Odometry", depth=RECORDED_DEPTH),
    TopicSpec(APPLIED, "sensor_msgs/msg/JointState", depth=RECORDED_DEPTH),
    TopicSpec(REFERENCE, "trajectory_msgs/msg/JointTrajectory", depth=1, transient_local=True),
    TopicSpec(JOINT_COMMANDS, "sensor_msgs/msg/JointState", depth=RECORDED_DEPTH),
    TopicSpec(COMMANDS, "std_msgs/msg/Float64MultiArray", depth=RECORDED_DEPTH),
    TopicSpec(INTERNALS, "sensor_msgs/msg/JointState", depth=RECORDED_DEPTH),
    TopicSpec(DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray"),
)}

# What the recorder records by default: the stack, plus live parameter changes and the nodes' logs.
DEFAULT_TOPICS: dict[str, TopicSpec] = {
    **STACK_TOPICS,
    "/parameter_events": TopicSpec("/parameter_events", "rcl_interfaces/msg/ParameterEvent", depth=1000),
    "/rosout": TopicSpec("/rosout", "rcl_interfaces/msg/Log", depth=1000),
    MARKERS: TopicSpec(MARKERS, "visualization_msgs/msg/MarkerArray", depth=100),  # the robot, for Foxglove
}

# The topics the stack owns: relative names in the nodes (they move with a namespace); the others (/clock,
# /parameter_events, /rosout) are global.
OWNED = (JOINT_STATES, ODOM, APPLIED, REFERENCE, COMMANDS, JOINT_COMMANDS, INTERNALS, DIAGNOSTICS, MARKERS)


def node_topic(name: str) -> str:
    """The name a node uses for the topic whose bag-tool name is ``name``: relative when the stack owns it."""
    return name[1:] if name in OWNED else name


# The streams of the closed loop: the recorder is "ready" when it is matched to a publisher on each.
READY_TOPICS = (JOINT_STATES, ODOM, REFERENCE, JOINT_COMMANDS, INTERNALS)

_CLOCK = struct.Struct("<iI")
_CLOCK_BE = struct.Struct(">iI")


def clock_ns(data: bytes | memoryview) -> int:
    """Sim time [ns] carried by a serialized rosgraph_msgs/Clock (CDR: 4-byte encapsulation, int32 sec, uint32 ns).

    Parsed in place (no message decode): the recorder needs it for every /clock message. The same bytes
    are the header stamp of any message whose first field is a std_msgs/Header (:func:`header_stamp_ns`).
    """
    little = data[1] & 1  # encapsulation id 0x0001 = CDR_LE, 0x0000 = CDR_BE
    sec, nsec = (_CLOCK if little else _CLOCK_BE).unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


header_stamp_ns = clock_ns


def valid_clock_ns(data: bytes | memoryview) -> int | None:
    """:func:`wmm_control.protocol.read_clock_ns`, with None for a refused /clock (never raises)."""
    t = read_clock_ns(data)
    return None if isinstance(t, Reason) else t


def valid_header_stamp_ns(data: bytes | memoryview) -> int | None:
    """The header stamp [ns] of a serialized message starting with a std_msgs/Header, None when it is no time
    (:func:`wmm_control.protocol.stamp_ok`) or the bytes are too short (never raises)."""
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        return None
    sec, nsec = (_CLOCK if data[1] & 1 else _CLOCK_BE).unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec if stamp_ok(sec, nsec) else None
