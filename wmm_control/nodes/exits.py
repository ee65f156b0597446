"""SIGINT and SIGTERM end a node process with exit code 0 and no traceback, at any moment.

rclpy's own signal handler shuts the context down under the running callbacks, which then fail in
``publish`` ("publisher's context is invalid", exit 1). Instead, :func:`install` makes the first SIGINT or
SIGTERM raise :class:`Stop` in the main thread (a BaseException: no ``except Exception`` swallows it), from
wherever it is — importing, building the node, spinning — and :func:`hold` ignores any later one while the
process tears down. :mod:`wmm_control.nodes.entry` installs it before the node modules are even imported.
ROS-free (no rclpy import), so that it costs nothing at start-up.
"""

from __future__ import annotations

import signal

__all__ = ["Stop", "install", "hold"]

_state = {"holding": False}


class Stop(BaseException):
    """A SIGINT or SIGTERM asked the process to stop."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _handler(signum, frame) -> None:
    if _state["holding"]:
        return
    _state["holding"] = True
    raise Stop(signum)


def install() -> None:
    """From now on the first SIGINT / SIGTERM raises :class:`Stop` (main thread only)."""
    _state["holding"] = False
    signal.signal(signal.SIGINT, _handler)
    signal.signal(signal.SIGTERM, _handler)


def hold() -> None:
    """Ignore SIGINT / SIGTERM from now on (the process is stopping anyway)."""
    _state["holding"] = True
