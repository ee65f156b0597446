"""Loop statistics and /diagnostics messages of the nodes (diagnostic_msgs/DiagnosticArray, about 1 Hz).

Each node reports one DiagnosticStatus named ``<node>: loop`` with key/values:
``<loop>_period_{mean,max,p99}_us`` (wall time between two ticks), ``<loop>_compute_{mean,max,p99}_us``
(wall time spent in one tick), ``<loop>_count`` (ticks in the report window), ``rejected/<reason>``
(messages refused since start, by reason) and node-specific flags (e.g. ``stale``, ``watchdog``).
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

__all__ = ["diagnostic_array"]


def diagnostic_array(stamp, node: str, level: bytes, message: str, values: list[tuple[str, str]], *,
                     name: str | None = None) -> DiagnosticArray:
    """One DiagnosticArray with the status ``<node>: loop`` (or ``name``; level: DiagnosticStatus.OK / WARN /
    ERROR)."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    status = DiagnosticStatus(level=level, name=name or f"{node}: loop", message=message, hardware_id=node)
    status.values = [KeyValue(key=k, value=v) for k, v in values]
    msg.status = [status]
    return msg
