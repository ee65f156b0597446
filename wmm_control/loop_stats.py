"""Loop statistics and counters of the stack's loops (ROS-free): what each node's /diagnostics report carries.

:class:`LoopStats`: the wall-time period and compute time of a loop over one report window
(``<loop>_period_{mean,max,p99}_us``, ``<loop>_compute_{mean,max,p99}_us``, ``<loop>_count``);
:class:`Counters`: counts by reason (``rejected/<reason>``, ``events/<event>``).
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["LoopStats", "Counters", "NullLog"]


class LoopStats:
    """Period and compute time of a loop over one report window (preallocated ring of the last samples)."""

    def __init__(self, name: str, capacity: int = 8192):
        self.name = name
        self._period = np.zeros(capacity)
        self._compute = np.zeros(capacity)
        self._n = 0
        self._last: float | None = None
        self._t0 = 0.0

    def start(self) -> float:
        """Mark the start of a tick; returns the wall time (perf_counter) of the start."""
        now = time.perf_counter()
        if self._last is not None:
            self._period[self._n % self._period.size] = now - self._last
        self._last = now
        self._t0 = now
        return now

    def stop(self) -> None:
        """Mark the end of the tick started last."""
        self._compute[self._n % self._compute.size] = time.perf_counter() - self._t0
        self._n += 1

    def restart(self) -> None:
        """Forget the previous tick (after a pause), so its gap is not counted as a period."""
        self._last = None

    def report(self) -> list[tuple[str, str]]:
        """Key/values of the window since the last report (then reset)."""
        n = min(self._n, self._compute.size)
        out = [(f"{self.name}_count", str(self._n))]
        for key, buf in (("period", self._period), ("compute", self._compute)):
            x = buf[:n] * 1e6
            if key == "period" and n:
                x = x[x > 0]
            if x.size:
                out += [(f"{self.name}_{key}_mean_us", f"{float(np.mean(x)):.1f}"),
                        (f"{self.name}_{key}_max_us", f"{float(np.max(x)):.1f}"),
                        (f"{self.name}_{key}_p99_us", f"{float(np.percentile(x, 99)):.1f}")]
        self._n = 0
        self._period[:] = 0.0
        return out


class Counters(dict):
    """Counts by reason (rejected messages, events); ``counters.add('odom_nonfinite')``."""

    def add(self, reason: str) -> int:
        """Count one more; returns the new count (a :class:`~wmm_control.protocol.Reason` counts under its value)."""
        key = str(reason)
        self[key] = self.get(key, 0) + 1
        return self[key]

    def items_as(self, prefix: str) -> list[tuple[str, str]]:
        """(prefix/reason, count) pairs, sorted."""
        return [(f"{prefix}/{k}", str(v)) for k, v in sorted(self.items())]


class NullLog:
    """A logger that drops everything (``debug``/``info``/``warning``/``error``, rclpy's keywords accepted): the
    loop cores' default, for hosts without a log (the headless runner)."""

    def debug(self, *args, **kwargs) -> None:
        """Dropped."""

    info = warning = error = debug
