"""The bag's timeline: the sim time in force when a message was *published* (ROS-free).

:class:`SimClockStamper` gives each message the value of the latest /clock whose DDS source timestamp is not
later than the message's (what ``ros2 bag record --use-sim-time`` records), however late the recorder processes
it. The recorder uses it for messages without a header (logs, parameter events, unstamped commands) and as the
plausibility check of header stamps (a stamped message's bag time is its stamp).

Before the first /clock the recorder saw, the sim time in force is known only when that first /clock is t = 0
(the recorder was there before the sim's first step: nothing happened before sim time 0, so 0 is exact). A
recorder that joined a running stack cannot know it: such a message's time is None, and the recorder then
takes its header stamp or drops it (counted) — never bag time 0 for a message of t = 186 s.
"""

from __future__ import annotations

import bisect
import heapq
import itertools

__all__ = ["SimClockStamper"]


class SimClockStamper:
    """Bag time = the sim time in force at a message's publication (see the module docstring).

    Messages published after the newest /clock seen so far wait (``pending``) until a later /clock arrives or
    :meth:`flush` is called; :meth:`clock` and :meth:`stamp` return the ``(t_ns, item)`` pairs that became
    resolved, in publication order. ``t_ns`` is None where the sim time in force is unknown.

    The pending messages are a heap on their publication time: a /clock resolves the k messages published before
    it in O(k log n). (Two list scans per /clock made a recorder that fell behind — its /clock a few thousand
    messages behind the other streams — slower the further behind it was, and it never caught up.)

    Parameters
    ----------
    keep:
        How many recent /clock samples to keep for the look-up (older ones are dropped).
    """

    def __init__(self, keep: int = 20000) -> None:
        self._src: list[int] = []  # DDS source timestamps [ns, wall] of /clock messages (non-decreasing)
        self._sim: list[int] = []  # their sim times [ns]
        self._pending: list[tuple[int, int, object]] = []  # heap of (source ns, arrival number, item)
        self._n = itertools.count()
        self._keep = keep
        self._pruned = False
        self.first_clock: tuple[int, int] | None = None  # (source ns, sim ns) of the first /clock
        self.last_clock: tuple[int, int] | None = None

    @property
    def pending(self) -> int:
        """Number of messages waiting for a later /clock."""
        return len(self._pending)

    def _lookup(self, src_ns: int) -> int | None:
        i = bisect.bisect_right(self._src, src_ns) - 1
        if i >= 0:
            return self._sim[i]
        if self._pruned or self.first_clock is None:
            return None  # older than every /clock still known: unknown
        return 0 if self.first_clock[1] == 0 else None  # before the first /clock (module docstring)

    def clock(self, src_ns: int, sim_ns: int) -> list[tuple[int | None, object]]:
        """Record a /clock published at ``src_ns`` carrying ``sim_ns``; return the messages it resolves."""
        if self._src and src_ns < self._src[-1]:
            src_ns = self._src[-1]  # one publisher, in order: a wall-clock step back must not reorder
        self._src.append(src_ns)
        self._sim.append(sim_ns)
        if self.first_clock is None:
            self.first_clock = (src_ns, sim_ns)
        self.last_clock = (src_ns, sim_ns)
        if len(self._src) > 2 * self._keep:
            del self._src[:self._keep], self._sim[:self._keep]
            self._pruned = True
        return self._pop_before(src_ns)

    def _pop_before(self, src_ns: int | None) -> list[tuple[int | None, object]]:
        """The pending messages published before ``src_ns`` (None: all), in publication order, resolved."""
        heap, out = self._pending, []
        known = bool(self._src)
        while heap and (src_ns is None or heap[0][0] < src_ns):
            s, _, item = heapq.heappop(heap)
            out.append((self._lookup(s) if known else None, item))
        return out

    def stamp(self, src_ns: int, item: object) -> list[tuple[int | None, object]]:
        """A message published at ``src_ns``: resolved now if a later /clock is known, else pending."""
        if self._src and src_ns < self._src[-1]:
            return [(self._lookup(src_ns), item)]
        heapq.heappush(self._pending, (src_ns, next(self._n), item))
        return []

    def flush(self, before_src_ns: int | None = None) -> list[tuple[int | None, object]]:
        """Resolve pending messages (published before ``before_src_ns``, or all) with the newest /clock.

        Used at the end of a run and when no /clock comes for a while (sim paused). Before any /clock the
        time is unknown (None): such messages stay pending unless this is the final flush (``before_src_ns``
        None).
        """
        if not self._src and before_src_ns is not None:
            return []
        return self._pop_before(before_src_ns)
