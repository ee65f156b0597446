"""SIGINT and SIGTERM end a node process with exit code 0 and no traceback, at any moment.

rclpy's own signal handler shuts the context down under the running callbacks, which then fail in
``publish`` ("publisher's context is invalid", exit 1); and an exception raised from a signal handler can
land anywhere: inside a native module's import it becomes "ImportError: initialization failed", inside a
library's ``except BaseException`` it is lost. So the handler installed here only *records* the request;
the entry point (after the imports), :func:`wmm_control.nodes.spin.run_main` (after rclpy's init, after
building the node, and between spin slices of at most 0.1 s), the recorder's loop and `wmm replay` (between
messages) look at :func:`requested` and end the process the normal way: node destroyed, rclpy shut down, exit
code 0.
:mod:`wmm_control.nodes.entry` installs it before the node modules are even imported. ROS-free (no rclpy
import), so that it costs nothing at start-up.
"""

from __future__ import annotations

import signal

__all__ = ["install", "requested", "received", "ignore"]

_state: dict = {"signal": None, "second_ends": False}


def _handler(signum, frame) -> None:
    if _state["signal"] is None:
        _state["signal"] = signum
        if _state["second_ends"]:
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)


def install(*, second_ends: bool = False) -> None:
    """From now on SIGINT / SIGTERM only record a stop request (main thread; idempotent).

    With ``second_ends`` the first signal also restores the default action, so that a second one ends the
    process at once, wherever it is (killed by that signal: exit status 130 / 143 in a shell). For a tool
    whose ending can take a while (``wmm replay`` waits for its last messages to be acknowledged); not for
    the nodes, which `wmm demo` escalates from SIGINT to SIGTERM while the recorder is still writing the bag.
    """
    _state["second_ends"] = second_ends
    signal.signal(signal.SIGINT, _handler)
    signal.signal(signal.SIGTERM, _handler)


def requested() -> bool:
    """Whether a SIGINT or SIGTERM came since :func:`install`."""
    return _state["signal"] is not None


def received() -> signal.Signals | None:
    """The first signal that came since :func:`install` (SIGINT or SIGTERM), or None."""
    return None if _state["signal"] is None else signal.Signals(_state["signal"])


def ignore() -> None:
    """Ignore SIGINT / SIGTERM from now on (the process is ending anyway)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
