"""Sim time followed at a low rate: /clock polled by a wall-clock timer instead of a callback per message.

rclpy's TimeSource (``use_sim_time``) wakes the executor for every /clock message, i.e. at 1 kHz, in a
node that needs sim time only to the tens of milliseconds (the reference node rolls its 0.5 s preview
window; the lockstep controller only stamps /diagnostics). :func:`follow_clock_slowly` replaces the
TimeSource's subscription by one that no executor waits on (a callback group that is never ready) and
polls it every ``period_s`` of wall time, taking only the newest sample (KEEP_LAST 1); an executor that
ignores callback groups still delivers to a callback that only keeps the bytes. The node clock
is set as TimeSource sets it (``set_ros_time_override``), so sim-time timers and jump callbacks (a
backward jump = the sim's reset) work as before, only with up to ``period_s`` of wall-time lag.
"""

from __future__ import annotations

import struct

from rclpy.callback_groups import CallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg

from wmm_control.nodes import qos

__all__ = ["follow_clock_slowly", "SlowClock"]


class _NeverReady(CallbackGroup):
    """A callback group no executor ever serves (its entities are not even put in the wait set)."""

    def can_execute(self, entity) -> bool:  # noqa: D102
        return False

    def beginning_execution(self, entity) -> bool:  # noqa: D102
        return False

    def ending_execution(self, entity) -> None:  # noqa: D102
        pass


class SlowClock:
    """The node's sim time from /clock, polled every ``period_s`` [s, wall] (see the module docstring)."""

    def __init__(self, node: Node, *, period_s: float) -> None:
        self._node = node
        self._source = node._time_source  # noqa: SLF001 - the TimeSource the node clock is attached to
        sub = self._source._clock_sub  # noqa: SLF001
        if sub is not None:  # stop rclpy's per-message callback
            node.destroy_subscription(sub)
            self._source._clock_sub = None  # noqa: SLF001
        self._newest: bytes | None = None  # set by the callback if an executor serves it anyway
        self._sub = node.create_subscription(ClockMsg, qos.CLOCK, self._on_clock,
                                             QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
                                             callback_group=_NeverReady(), raw=True)
        self._last_ns: int | None = None
        self.timer = node.create_timer(period_s, self.poll, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _on_clock(self, msg: bytes) -> None:
        # Executors that ignore callback groups (rclpy's experimental EventsExecutor) deliver here.
        self._newest = msg

    def poll(self) -> None:
        """Take the newest /clock sample (if any) and set the node clock to it."""
        newest, self._newest = self._newest, None
        with self._sub.handle:
            while True:
                taken = self._sub.handle.take_message(self._sub.msg_type, True)
                if taken is None:
                    break
                newest = taken[0]
        if newest is None or not self._source.ros_time_is_active:
            return
        big = len(newest) > 1 and newest[1] == 0  # CDR encapsulation 0x0000 = big endian, 0x0001 = little
        sec, nsec = struct.unpack_from(">iI" if big else "<iI", newest, 4)
        t_ns = sec * 1_000_000_000 + nsec
        if t_ns == self._last_ns:
            return
        self._last_ns = t_ns
        now = Time(nanoseconds=t_ns, clock_type=ClockType.ROS_TIME)
        self._source._last_time_set = now  # noqa: SLF001 - as TimeSource.clock_callback does
        for clock in self._source._associated_clocks:  # noqa: SLF001
            clock.set_ros_time_override(now)


def follow_clock_slowly(node: Node, *, period_s: float = 0.01) -> SlowClock | None:
    """Replace the node's per-message /clock callback by a poll every ``period_s``; None without sim time."""
    if not node._time_source.ros_time_is_active:  # noqa: SLF001
        return None
    return SlowClock(node, period_s=period_s)
