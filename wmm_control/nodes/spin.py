"""Executors and the common ``main()`` of the nodes.

The executor is rclpy's EventsExecutor where this rclpy has it (several times less overhead per callback
than SingleThreadedExecutor, which matters for lockstep steps per second), else SingleThreadedExecutor.
``WMM_EXECUTOR=single`` forces the latter. Spin it in slices with a timeout (``spin_once`` or
``spin_until_future_complete(..., timeout_sec=...)``): its ``spin()`` and its untimed
``spin_until_future_complete`` busy-loop and never return after a shutdown (rclpy 7.1.6).
"""

from __future__ import annotations

import os
import sys
from typing import Callable

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future

from wmm_control.errors import WmmError

__all__ = ["make_executor", "run_main", "set_realtime_priority", "SPIN_SLICE_S"]

SPIN_SLICE_S = 0.5  # [s] spin in slices, checking for shutdown in between


def make_executor(context: Context | None = None):
    """An executor for ``context``: EventsExecutor when available (and not WMM_EXECUTOR=single)."""
    if os.environ.get("WMM_EXECUTOR", "events") != "single":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            pass
        else:
            return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def set_realtime_priority(priority: int, logger=None) -> bool:
    """SCHED_FIFO at ``priority`` for the calling thread (Linux); False (and an info line) where the OS does
    not permit it. For the realtime mode's loops only: they sleep most of each period."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as err:
        if logger is not None:
            logger.info(f"realtime thread priority not available ({err}): normal scheduling")
        return False
    return True


def run_main(name: str, factory: Callable[[], Node], args: list[str] | None) -> int:
    """Init rclpy with ``args``, build the node, spin until Ctrl-C, external shutdown or the node's
    ``finished`` future (if it has one) completes; always destroy the node and shut down.

    Returns the process exit code: the node's ``exit_code`` (0 unless it failed while running), 0 after
    Ctrl-C / external shutdown, or 2 after a WmmError at start-up (one line on stderr).
    """
    rclpy.init(args=args)
    node = executor = None
    try:
        node = factory()
        executor = make_executor()
        executor.add_node(node)
        finished = getattr(node, "finished", None) or Future()
        # Always with a timeout: this rclpy's EventsExecutor busy-loops and ignores shutdown (Ctrl-C,
        # SIGTERM) in spin() and in spin_until_future_complete() without one.
        while node.context.ok() and not finished.done():
            executor.spin_until_future_complete(finished, timeout_sec=SPIN_SLICE_S)
        return int(getattr(node, "exit_code", 0))
    except WmmError as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
