"""rclpy adapters of the bag tools: message classes by type name, QoS between rclpy and rosbags.

Imports rclpy: used by the recorder node and the replay only (the reader, analysis and figures are ROS-free).
"""

from __future__ import annotations

import importlib

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from wmm_control.bag.errors import BagError

__all__ = ["message_class", "qos_from_rclpy", "qos_to_rclpy", "subscription_qos"]

_NS = 1_000_000_000
_INFINITE_NS = 2**63 - 1


def message_class(msgtype: str) -> type:
    """The rclpy message class of ``pkg/msg/Name`` (e.g. sensor_msgs/msg/JointState)."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError) as err:
        raise BagError(f"message type {msgtype}: no Python message class installed ({err})") from err


def _time(d: Duration) -> QosTime:
    ns = d.nanoseconds
    return QosTime(ns // _NS, ns % _NS)


def qos_from_rclpy(profile: QoSProfile) -> Qos:
    """A publisher's offered QoS (rclpy, e.g. from ``get_publishers_info_by_topic``) for the bag metadata."""
    return Qos(QosHistory(int(profile.history)), int(profile.depth), QosReliability(int(profile.reliability)),
               QosDurability(int(profile.durability)), _time(profile.deadline), _time(profile.lifespan),
               QosLiveliness(int(profile.liveliness)), _time(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


def _duration(t: QosTime) -> Duration | None:
    ns = t.sec * _NS + t.nsec
    return None if ns <= 0 or ns >= _INFINITE_NS else Duration(nanoseconds=ns)


def qos_to_rclpy(qos: Qos, *, default_depth: int = 10) -> QoSProfile:
    """A publisher QoS for replay from a recorded offered QoS: same reliability, durability, liveliness and
    finite deadline/lifespan; KEEP_LAST with the recorded depth (DDS discovery does not carry the history,
    so an unknown depth becomes ``default_depth``)."""
    rel = {QosReliability.RELIABLE: ReliabilityPolicy.RELIABLE, QosReliability.BEST_EFFORT: ReliabilityPolicy.BEST_EFFORT}
    dur = {QosDurability.TRANSIENT_LOCAL: DurabilityPolicy.TRANSIENT_LOCAL, QosDurability.VOLATILE: DurabilityPolicy.VOLATILE}
    live = {QosLiveliness.MANUAL_BY_TOPIC: LivelinessPolicy.MANUAL_BY_TOPIC}
    depth = qos.depth if qos.history == QosHistory.KEEP_LAST and qos.depth > 0 else default_depth
    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                         reliability=rel.get(qos.reliability, ReliabilityPolicy.RELIABLE),
                         durability=dur.get(qos.durability, DurabilityPolicy.VOLATILE),
                         liveliness=live.get(qos.liveliness, LivelinessPolicy.AUTOMATIC))
    for name in ("deadline", "lifespan", "liveliness_lease_duration"):
        d = _duration(getattr(qos, name))
        if d is not None:
            setattr(profile, name, d)
    return profile


def subscription_qos(offered: list[Qos], *, depth: int, transient_local: bool | None = None) -> QoSProfile:
    """A subscription that matches every offered profile and buffers ``depth`` messages (never drops on a
    slow recorder): RELIABLE unless some publisher is best effort; TRANSIENT_LOCAL only when every
    publisher is (rosbag2's rule), or as ``transient_local`` says when no publisher is known yet."""
    reliable = all(q.reliability != QosReliability.BEST_EFFORT for q in offered)
    if offered:
        transient_local = all(q.durability == QosDurability.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE)
