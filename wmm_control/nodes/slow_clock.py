"""Sim time from /clock without rclpy's TimeSource callback: polled slowly, or driving a sim-time timer.

rclpy's TimeSource (``use_sim_time``) wakes the executor for every /clock message, i.e. at 1 kHz, in a
node that needs sim time only to the tens of milliseconds (the reference node rolls its 0.5 s preview
window; the lockstep controller only stamps /diagnostics). :func:`follow_clock_slowly` replaces the
TimeSource's subscription by one that no executor waits on (a callback group that is never ready) and
polls it every ``period_s`` of wall time, taking only the newest sample (KEEP_LAST 1); an executor that
ignores callback groups still delivers to a callback that only keeps the bytes. The node clock
is set as TimeSource sets it (``set_ros_time_override``), so sim-time timers and jump callbacks (a
backward jump = the sim's reset) work as before, only with up to ``period_s`` of wall-time lag.

:class:`SimTimeTimer` is the other way round, for the realtime controller: a fixed-rate timer on sim time
whose callback runs as soon as sim time reaches its next tick, told by /clock or by the state's own stamp
(an rclpy timer on sim time needs TimeSource's /clock callback and then a second executor wake-up for the
timer itself, and runs the law on whatever state came before that /clock; the subscription here can be a
hot subscription of :class:`wmm_control.nodes.spin.HotLoop`).
"""

from __future__ import annotations

import time

from rclpy.callback_groups import CallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from wmm_control import topics
from wmm_control.loop_stats import Counters
from wmm_control.nodes import qos, rclpy_compat
from wmm_control.protocol import Partner, Reason
from wmm_control.wire.clock import read_clock_ns

__all__ = ["follow_clock_slowly", "SlowClock", "SimTimeTimer", "StateClock", "ClockReader",
           "CLOCK_PARTNER_TIMEOUT_S"]

CLOCK_PARTNER_TIMEOUT_S = 1.0  # [s, wall] a /clock publisher silent this long is given up (the sim restarted)


class _NeverReady(CallbackGroup):
    """A callback group no executor ever serves (its entities are not even put in the wait set)."""

    def can_execute(self, entity) -> bool:  # noqa: D102
        return False

    def beginning_execution(self, entity) -> bool:  # noqa: D102
        return False

    def ending_execution(self, entity) -> None:  # noqa: D102
        pass


class ClockReader:
    """/clock as a node accepts it: valid stamps only (:func:`~wmm_control.wire.clock.read_clock_ns`), from the one
    publisher it paired with (:class:`~wmm_control.protocol.Partner`, any gap: the readers keep the newest
    sample only); refusals counted by reason in ``rejected`` (shared with the node's own counters)."""

    def __init__(self, rejected: Counters | None = None) -> None:
        self.partner = Partner(max_gap=2**62, timeout_s=CLOCK_PARTNER_TIMEOUT_S)
        self.rejected = rejected if rejected is not None else Counters()

    def read(self, msg: bytes, info: dict | None) -> int | None:
        """Sim time [ns] of one received /clock message, or None when refused."""
        t = read_clock_ns(msg)
        if isinstance(t, Reason):
            self.rejected.add(t)
            return None
        seq = info.get("publication_sequence_number") if info else None
        if not self.partner.admit(seq, time.monotonic()):
            self.rejected.add(Reason.FOREIGN_PUBLISHER)
            return None
        return t


def _take_over_clock(node: Node):
    """Stop rclpy's per-message /clock callback of ``node``; returns ``set_time(t_ns)``, which sets the node clock
    (every clock attached to its TimeSource) to sim time ``t_ns`` as that callback does."""
    rclpy_compat.drop_clock_subscription(node)
    return rclpy_compat.sim_time_setter(node)


class SlowClock:
    """The node's sim time from /clock, polled every ``period_s`` [s, wall] (see the module docstring).

    The reader is transient local (depth 1): a node started while sim time stands still (a lockstep sim
    waiting for a restarted node) gets the current time at once. Every sample is checked
    (:class:`ClockReader`); ``rejected`` counts the refusals."""

    def __init__(self, node: Node, *, period_s: float, rejected: Counters | None = None) -> None:
        self._node = node
        self._set_time = _take_over_clock(node)
        self.reader = ClockReader(rejected)
        self._newest: list[tuple[bytes, dict | None]] = []  # set by the callback if an executor serves it anyway
        self._sub = node.create_subscription(ClockMsg, topics.CLOCK, self._on_clock, qos.CLOCK_READER_QOS,
                                             callback_group=_NeverReady(), raw=True)
        self._take = rclpy_compat.message_taker(self._sub)
        self._last_ns: int | None = None
        self.last_change_s = time.monotonic()  # [s, wall] when sim time last moved
        self.timer = node.create_timer(period_s, self.poll, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _on_clock(self, msg: bytes, info: dict) -> None:
        # Executors that ignore callback groups (rclpy's experimental EventsExecutor) deliver here.
        self._newest.append((msg, info))

    def poll(self) -> None:
        """Take the /clock samples that came (the newest valid one wins) and set the node clock to it."""
        taken_all, self._newest = self._newest, []
        with self._sub.handle:
            while True:
                taken = self._take(self._sub.msg_type, True)
                if taken is None:
                    break
                taken_all.append(taken)
        newest = None
        for msg, info in taken_all:
            t = self.reader.read(msg, info)
            if t is not None:
                newest = t
        if newest is None or not rclpy_compat.sim_time_active(self._node):
            return
        if newest == self._last_ns:
            return
        self._last_ns = newest
        self.last_change_s = time.monotonic()
        self._set_time(newest)

    @property
    def now_ns(self) -> int | None:
        """The newest accepted sim time [ns], None before the first."""
        return self._last_ns


class SimTimeTimer:
    """Call ``callback()`` once per ``period_ns`` of sim time, as soon as sim time reaches each tick.

    Ticks fall on t = 0, period, 2 period, …; a late timer fires once, not once per missed period (like an
    rclpy timer), and the next tick is the first multiple of the period after the time that fired it.
    Sim time comes from /clock and, through :meth:`on_state`, from the stamps of the states: the state of
    t_k says sim time has reached t_k. The sim publishes /clock t_k just before the state of t_k, so a
    tick that /clock makes due waits for that state (the law then runs on it, not on the state of
    t_(k-1)); it fires at the next /clock instead if the state never comes (the sim publishes states at a
    lower rate, or has stopped publishing them: the callback's stale check then applies). Sim time going
    back by more than a period, or to 0 (a reset), re-phases: the next time ticks at once. Use with
    ``use_sim_time`` (the node clock must be ROS time); the node clock follows the newest time seen (set only
    when that time changed: the /clock and the state of one step set it once).
    """

    def __init__(self, node: Node, period_ns: int, callback, *, callback_group=None,
                 rejected: Counters | None = None) -> None:
        if period_ns <= 0:
            raise ValueError(f"SimTimeTimer: period must be positive, got {period_ns} ns")
        self._set_time = _take_over_clock(node)
        self.period_ns = int(period_ns)
        self._callback = callback
        self._next_ns = 0
        self._last_ns: int | None = None
        self._clock_ns: int | None = None  # the sim time the node clock was set to last
        self._deferred = False  # /clock made a tick due; waiting for its state
        self.ticks = 0
        self.skipped = 0  # ticks that fell between two firings (the timer fired late)
        self.reader = ClockReader(rejected)
        self.subscription = node.create_subscription(
            ClockMsg, topics.CLOCK, self._on_clock, QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT),
            raw=True, callback_group=callback_group)

    @property
    def now_ns(self) -> int | None:
        """The newest sim time seen [ns] (/clock or a state), None before the first."""
        return self._last_ns

    def _on_clock(self, msg: bytes, info: dict | None) -> None:
        t = self.reader.read(msg, info)
        if t is not None:
            self.on_clock(t)

    def _now(self, t_ns: int) -> bool:
        """Take t as the current sim time; False for a time already passed (a late message)."""
        if self._last_ns is not None and t_ns < self._last_ns:
            if t_ns != 0 and self._last_ns - t_ns <= self.period_ns:
                return False
            self._next_ns, self._deferred = t_ns, False  # a reset: tick now, then every period from here
        self._last_ns = t_ns
        if t_ns != self._clock_ns:
            self._clock_ns = t_ns
            self._set_time(t_ns)
        return True

    def _fire(self, t_ns: int) -> None:
        if self.ticks and t_ns >= self._next_ns + self.period_ns:
            self.skipped += (t_ns - self._next_ns) // self.period_ns
        self._next_ns = (t_ns // self.period_ns + 1) * self.period_ns
        self._deferred = False
        self.ticks += 1
        self._callback()

    def on_clock(self, t_ns: int) -> None:
        """/clock says sim time is t."""
        if not self._now(t_ns):
            return
        if self._deferred:  # the state of the previous due tick never came: tick on what there is
            self._fire(self._next_ns)
        if t_ns >= self._next_ns:
            self._deferred = True

    def on_state(self, t_ns: int) -> None:
        """A state stamped t arrived (its sim time has been reached)."""
        if self._now(t_ns) and t_ns >= self._next_ns:
            self._fire(t_ns)


class StateClock:
    """The node's sim time from the stamps of the states it receives, set at most every ``period_s`` of wall
    time: for the lockstep controller, whose ticks are the states themselves and whose clock only stamps
    /diagnostics (a /clock subscription would add a DDS reader to the sim's /clock and a wake-up per step)."""

    def __init__(self, node: Node, *, period_s: float) -> None:
        self._set_time = _take_over_clock(node)
        self._period_ns = int(period_s * 1e9)
        self._next_wall_ns = 0

    def on_state(self, t_ns: int) -> None:
        """A state stamped t arrived."""
        now = time.monotonic_ns()
        if now >= self._next_wall_ns:
            self._next_wall_ns = now + self._period_ns
            self._set_time(t_ns)


def follow_clock_slowly(node: Node, *, period_s: float = 0.01, rejected: Counters | None = None) -> SlowClock | None:
    """Replace the node's per-message /clock callback by a poll every ``period_s``; None without sim time."""
    if not rclpy_compat.sim_time_active(node):
        return None
    return SlowClock(node, period_s=period_s, rejected=rejected)
