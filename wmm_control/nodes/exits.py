"""SIGINT and SIGTERM end a node process with exit code 0 and no traceback, at any moment.

rclpy's own signal handler shuts the context down under the running callbacks, which then fail in
``publish`` ("publisher's context is invalid", exit 1); and an exception raised from a signal handler can
land anywhere: inside a native module's import it becomes "ImportError: initialization failed", inside a
library's ``except BaseException`` it is lost. So the handler installed here only *records* the request;
the entry point (after the imports), :func:`wmm_control.nodes.spin.run_main` (after rclpy's init, after
building the node, and between spin slices of at most 0.1 s) and the recorder's loop look at
:func:`requested` and end the process the normal way: node destroyed, rclpy shut down, exit code 0.
:mod:`wmm_control.nodes.entry` installs it before the node modules are even imported. ROS-free (no rclpy
import), so that it costs nothing at start-up.
"""

from __future__ import annotations

import signal

__all__ = ["install", "requested", "ignore"]

_state: dict = {"signal": None}


def _handler(signum, frame) -> None:
    if _state["signal"] is None:
        _state["signal"] = signum


def install() -> None:
    """From now on SIGINT / SIGTERM only record a stop request (main thread; idempotent)."""
    signal.signal(signal.SIGINT, _handler)
    signal.signal(signal.SIGTERM, _handler)


def requested() -> bool:
    """Whether a SIGINT or SIGTERM came since :func:`install`."""
    return _state["signal"] is not None


def ignore() -> None:
    """Ignore SIGINT / SIGTERM from now on (the process is ending anyway)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
