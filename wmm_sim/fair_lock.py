"""The sim's lock between its realtime stepping thread and the executor's callbacks, fair to the callbacks.

A plain ``threading.RLock`` starves them: a stepping thread that steps back to back (it runs behind its
deadlines on a loaded machine) takes the lock again before the woken waiter is scheduled, since CPython hands a
released lock to whichever thread asks first. Measured here with a 0.1 ms step: a waiter let in after up to 1,700
steps (0.15 s) on a quiet machine; on a loaded CI machine the 1 Hz /diagnostics report of the sim waited more
than 15 s. With :class:`FairLock` every caller announces itself before it blocks, and the stepping thread, between
two steps, lets every announced caller in first (:meth:`FairLock.yield_to_waiters`).
"""

from __future__ import annotations

import threading
import time

__all__ = ["FairLock"]

YIELD_POLL_S = 20e-6  # [s] the stepping thread's sleep while an announced caller has not taken the lock yet
YIELD_LIMIT_S = 0.01  # [s] at most this long per yield (a waiter is only ever a few microseconds from the lock)


class FairLock:
    """A re-entrant lock (``with lock:``) whose stepping thread gives way to the callers waiting for it."""

    def __init__(self):
        self._lock = threading.RLock()
        self._count_lock = threading.Lock()
        self._waiting = 0  # callers between their announcement and holding the lock

    def __enter__(self) -> "FairLock":
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self._lock.release()

    def acquire(self, timeout_s: float | None = None) -> bool:
        """Take the lock (announced, as ``with lock:``), waiting at most ``timeout_s`` (None: as long as it takes);
        True when held (then :meth:`release` it)."""
        with self._count_lock:
            self._waiting += 1
        try:
            return self._lock.acquire(timeout=-1 if timeout_s is None else max(float(timeout_s), 0.0))
        finally:
            with self._count_lock:
                self._waiting -= 1

    def release(self) -> None:
        """Give back a lock taken with :meth:`acquire`."""
        self._lock.release()

    @property
    def waiting(self) -> int:
        """How many callers wait for the lock now."""
        return self._waiting

    def yield_to_waiters(self) -> None:
        """Called by the stepping thread between two steps, the lock not held: return once every caller that
        waited has taken the lock (it then holds it, and the next step waits for it to be done), or after
        YIELD_LIMIT_S. Costs one attribute read when nobody waits."""
        if not self._waiting:
            return
        end = time.monotonic() + YIELD_LIMIT_S
        while self._waiting and time.monotonic() < end:
            time.sleep(YIELD_POLL_S)
