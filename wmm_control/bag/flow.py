"""Flow control of a replay: a publisher never pushes out of its history a sample a subscriber has not acknowledged.

A reliable KEEP_LAST writer of depth D keeps its D newest samples: the one published while D are unacknowledged
overwrites the oldest, lost to the reliable reader that has not got it (DDS repairs only what the writer still
holds). rclpy tells only whether *every* sample of a publisher is acknowledged
(``Publisher.wait_for_all_acked``), so a gate counts the samples published since that was last seen true (at
least as many as are unacknowledged) and, before the one that would make that count exceed the depth, waits
for the acknowledgements: the replay slows down instead of overwriting. The time waited is handed back to the
caller, which shifts its schedule by it (and says so in the summary).

Fast DDS acknowledges a sample once it is in the reader's history, not once the callback took it: a reader that
wants everything must itself keep what it has not taken (RELIABLE with KEEP_ALL, or a depth of at least the
burst). A KEEP_LAST reader of small depth drops in its own cache, which no writer can prevent. A KEEP_ALL reader
holds at most 5,000 samples (Fast DDS's default resource limit); past that it acknowledges nothing more until its
callback takes some, and so holds the replay back at its own pace.

A gate whose acknowledgements do not come within ``timeout_s`` (a subscriber that is stuck, or gone without its
participant's lease having run out yet) is *stalled*: it holds nothing back any more, and the caller reports it.
"""

from __future__ import annotations

import time
from typing import Callable

__all__ = ["AckGate", "ACK_TIMEOUT_S", "WAIT_SLICE_S"]

ACK_TIMEOUT_S = 60.0  # [s, wall] longest wait for one publisher's acknowledgements (3 × Fast DDS's 20 s lease)
WAIT_SLICE_S = 0.1  # [s, wall] an acknowledgement wait looks at the stop request this often
POLLS_PER_WINDOW = 16  # looks at the acknowledgements per window of publications, at most (from its half on)


def _never() -> bool:
    return False


class AckGate:
    """The flow control of one publisher ``pub``: at most ``window`` samples (at most its KEEP_LAST depth)
    unacknowledged.

    Call :meth:`admit` before each publication and :meth:`sent` after it."""

    def __init__(self, pub, window: int) -> None:
        from rclpy.duration import Duration  # (here: `wmm replay -h` reads ACK_TIMEOUT_S without importing rclpy)

        self._duration, self._now = Duration, Duration(nanoseconds=0)
        self.pub = pub
        self.window = max(1, int(window))
        # a look at the acknowledgements costs ~3 µs alone but ~100 µs beside a busy reader (measured: 0.53 s of a
        # 1.6 s replay when done before every publication): only every 1/16 of the window, from its half on
        self._poll_every = max(1, self.window // POLLS_PER_WINDOW)
        self.since = 0  # samples published since every sample was last seen acknowledged (>= the unacknowledged)
        self.waits = 0  # how often a publication had to wait
        self.stalled = False  # a wait ran out: the gate no longer holds anything back

    def admit(self, timeout_s: float = ACK_TIMEOUT_S, stop: Callable[[], bool] = _never) -> tuple[bool, float]:
        """Before one publication: wait until it cannot push an unacknowledged sample out of the history, at most
        ``timeout_s`` (then :attr:`stalled`, and it goes ahead) or until ``stop()``.

        Returns (whether to publish: False only when ``stop()`` ended the wait, the wall seconds waited)."""
        if self.stalled or self.since < self.window // 2:
            return True, 0.0
        if self.since < self.window and self.since % self._poll_every:
            return True, 0.0
        if self.pub.wait_for_all_acked(self._now):  # the window is free again
            self.since = 0
            return True, 0.0
        if self.since < self.window:
            return True, 0.0
        self.waits += 1
        t0 = time.perf_counter()
        t_end = t0 + timeout_s
        while True:
            if stop():
                return False, time.perf_counter() - t0
            left = t_end - time.perf_counter()
            if left <= 0:
                self.stalled = True
                break
            if self.pub.wait_for_all_acked(self._duration(nanoseconds=int(min(left, WAIT_SLICE_S) * 1e9))):
                self.since = 0
                break
        return True, time.perf_counter() - t0

    def sent(self) -> None:
        """One sample published."""
        self.since += 1
