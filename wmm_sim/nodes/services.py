"""The sim's services (``~/pause``, ``~/step``, ``~/reset``) answer every request, in bounded time.

- **Queue depth** (``wmm_control.nodes.qos.SERVICE_QOS``, KEEP_LAST 1,000): a request is queued by DDS until the
  executor takes it, and a request beyond the depth is dropped by DDS before the node ever sees it (with rclpy's
  default depth 10, 370 concurrent calls left 337 unanswered). 1,000 is rclpy's own depth for the parameter
  services (``qos_profile_parameters``).
- **Busy refusal** (:class:`LockedServices`): each callback runs under the lock shared with the realtime stepping
  thread (:class:`wmm_sim.fair_lock.FairLock`), taken with a bound: when it is not free within ``wait_s`` the
  request is answered ``success=False`` with "busy: …" (how many requests were refused so far and how many wait),
  and while the lock stays taken the next ones are refused at once, so that a burst is answered in about
  ``wait_s`` in all, not ``wait_s`` per request. A request is never left without an answer.
"""

from __future__ import annotations

from typing import Callable

from wmm_sim.fair_lock import FairLock

__all__ = ["LockedServices", "LOCK_WAIT_S"]

LOCK_WAIT_S = 1.0  # [s, wall] the longest a service request waits for the sim's lock (a step takes < 1 ms)


class LockedServices:
    """Wraps service callbacks ``(request, response) -> response`` to run under ``lock``, or to be refused busy."""

    def __init__(self, lock: FairLock, wait_s: float = LOCK_WAIT_S, what: str = "the sim") -> None:
        self.lock = lock
        self.wait_s = float(wait_s)
        self.what = what
        self.refused = 0  # requests refused busy since start
        self._stuck = False  # the last wait timed out: refuse at once until the lock is free again

    def wrap(self, callback: Callable) -> Callable:
        """The callback as a service callback: served under the lock, or answered busy (``success=False``)."""
        def serve(request, response):
            if not self.lock.acquire(0.0 if self._stuck else self.wait_s):
                self._stuck = True
                self.refused += 1
                response.success = False
                response.message = (f"busy: {self.what} did not get its lock within {self.wait_s:g} s (a step in "
                                    f"progress); {self.refused} requests refused so far, {self.lock.waiting} "
                                    "waiting; try again")
                return response
            self._stuck = False
            try:
                return callback(request, response)
            finally:
                self.lock.release()
        return serve
