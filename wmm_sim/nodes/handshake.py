"""The sim node's start condition, read from the ROS graph (docs/protocol.md, "Start").

A sim starts once its own streams are matched by every subscriber the graph shows, a controller (a node that
publishes joint_commands and reads both state topics) is matched (lockstep, or realtime with
``wait_for_controller``), every node named in ``wait_for_subscribers`` reads every stream of the closed loop,
all that has held for ``START_SETTLE_S`` (DDS matching settles), and no other sim publishes /clock on the
domain (:func:`wmm_control.nodes.graph.clock_error`: then the sim refuses to start).
"""

from __future__ import annotations

import time

from wmm_control import topics
from wmm_control.nodes.graph import clock_error
from wmm_control.protocol import START_SETTLE_S

__all__ = ["StartGate", "GIVE_WAY_CHECK_S"]

GIVE_WAY_CHECK_S = 0.25  # [s, wall] until its first step, a sim looks this often for another /clock publisher


class StartGate:
    """The start condition of the sim ``node`` with its publishers ``own`` (topic → publisher) and its stamped
    command subscription ``commands``."""

    def __init__(self, node, own: dict, commands, *, wait_controller: bool, wait_for_subscribers) -> None:
        self.node, self.own, self.commands = node, own, commands
        self.wait_controller = wait_controller
        self.wait_for_subscribers = list(wait_for_subscribers)
        self._ready_since: float | None = None
        self._give_way_s = 0.0
        self.waiting_for = "start"
        self.clock_error = ""

    def missing(self) -> str:
        """What the start still waits for ('' = nothing)."""
        node = self.node
        for topic, pub in self.own.items():
            if pub.get_subscription_count() < len(node.get_subscriptions_info_by_topic(topic)):
                return f"DDS to match the subscribers of {topic}"
        if self.wait_controller:
            pubs = node.get_publishers_info_by_topic(topics.JOINT_COMMANDS)
            if not pubs:
                return f"a controller publishing {topics.JOINT_COMMANDS}"
            if self.commands.get_publisher_count() < len(pubs):
                return f"DDS to match the publishers of {topics.JOINT_COMMANDS}"
            # a controller: a publisher of joint_commands that also reads both state topics (others, e.g. a
            # stray `ros2 topic pub`, are not waited for: their commands are refused as foreign)
            readers = [{i.node_name for i in node.get_subscriptions_info_by_topic(topic)}
                       for topic in (topics.JOINT_STATES, topics.ODOM)]
            if not {i.node_name for i in pubs} & readers[0] & readers[1]:
                return f"a node publishing {topics.JOINT_COMMANDS} to subscribe to {topics.JOINT_STATES} and {topics.ODOM}"
        for name in self.wait_for_subscribers:
            for topic in topics.STACK_STREAMS:
                if name not in {i.node_name for i in node.get_subscriptions_info_by_topic(topic)}:
                    return f"{name} to subscribe to {topic}"
        return ""

    def check(self) -> str | None:
        """None when the sim may start now; else what it waits for ('refused' after a clock_error: another sim).
        Logs each new thing it waits for."""
        missing = self.missing()
        now = time.monotonic()
        if not missing:
            self._ready_since = self._ready_since or now
            if now - self._ready_since < START_SETTLE_S:
                missing = "discovery to settle"
        else:
            self._ready_since = None
        if not missing:
            self.clock_error = clock_error(self.node)
            if self.clock_error:
                return "refused"
        if missing:
            if missing != self.waiting_for:
                self.node.get_logger().info(f"waiting for {missing}")
                self.waiting_for = missing
            return missing
        self.waiting_for = ""
        return None

    def give_way(self) -> bool:
        """Until its first step (while the state of t = 0 waits for its answer): whether another sim has appeared on
        the domain since the start (looked at every GIVE_WAY_CHECK_S); the sim then refuses to go on."""
        now = time.monotonic()
        if now - self._give_way_s < GIVE_WAY_CHECK_S:
            return False
        self._give_way_s = now
        self.clock_error = clock_error(self.node)
        return bool(self.clock_error)


class RefusalLinger:
    """A sim that refuses to start (another sim on the domain) stays idle, reporting the ERROR, until every other
    node reporting on /diagnostics (the reference, the controller, a monitor; not the sims: both are ``wmm_sim``)
    has reported a clock error in turn — so that whoever watches the nodes' reports sees the second sim — for at
    least ``min_s`` and at most ``max_s`` of wall time. (A fixed 2 s was too short on a loaded machine: a node's
    once-a-second report, or its discovery of the second /clock publisher, came later.)"""

    def __init__(self, node, *, min_s: float, max_s: float) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        from wmm_control.nodes import qos

        self.node, self.min_s, self.max_s = node, min_s, max_s
        self.t0 = time.monotonic()
        self.seen: set[str] = set()
        self._sub = node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics,
                                             qos.DIAGNOSTICS_QOS)

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            if any(kv.key == "clock_error" and kv.value for kv in status.values):
                self.seen.add(status.hardware_id)

    def done(self) -> bool:
        """Whether the sim may exit now."""
        waited = time.monotonic() - self.t0
        if waited < self.min_s:
            return False
        name = self.node.get_name()
        reporters = {i.node_name for i in self.node.get_publishers_info_by_topic(topics.DIAGNOSTICS)} - {name}
        return reporters <= self.seen or waited >= self.max_s
