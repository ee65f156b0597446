"""Executors, the hot loop, and the common ``main()`` of the nodes.

- :func:`make_executor`: rclpy's SingleThreadedExecutor; ``WMM_EXECUTOR=events`` opts into the
  experimental EventsExecutor (in rclpy 7.1.6 it stalled between processes and lost early messages in
  some runs; its ``spin()`` and untimed ``spin_until_future_complete`` busy-loop and ignore shutdown, so it
  is always spun in slices with a timeout here).
- :class:`HotLoop`: how a node process spins when the node names ``hot_subscriptions`` (the messages of
  the control loop). SingleThreadedExecutor rebuilds a wait set of every entity of the node (its
  subscriptions, timers, the six parameter services, guard conditions) and dispatches through a task on
  every wake-up: ~60 µs of Python per message on this machine, more than the transport's own cost. The hot
  loop waits on a wait set of the hot subscriptions alone, takes their messages as they arrive
  (``take_message``) and hands them to the subscription's own callback; everything else (timers,
  services, parameters, other subscriptions) is served by the executor, without waiting, at least every
  ``slice_s`` of wall time. One thread: callbacks never run concurrently. Hot subscriptions belong to a
  :class:`HotCallbackGroup`, which the loop claims while it runs: the executor then leaves them out of its
  wait set (with no hot loop, e.g. nodes in one executor in the tests, they are ordinary subscriptions).
- ``WMM_HOT_LOOP=0`` turns the hot loop off (plain executor spinning), for comparison.
"""

from __future__ import annotations

import contextlib
import gc
import os
import sys
import time
from typing import Callable, Sequence

import rclpy
from rclpy.callback_groups import CallbackGroup
from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.executors import (ConditionReachedException, ExternalShutdownException, ShutdownException,
                             SingleThreadedExecutor, TimeoutException)
from rclpy.node import Node
from rclpy.subscription import Subscription
from rclpy.task import Future

from wmm_control.config_loader import preflight
from wmm_control.errors import WmmError
from wmm_control.nodes import exits, rclpy_compat

__all__ = ["make_executor", "HotCallbackGroup", "HotLoop", "SubscriptionWait", "drain", "hot_loop_enabled", "own_process", "run_main", "set_realtime_priority", "SPIN_SLICE_S", "HOT_SLICE_S"]

SPIN_SLICE_S = 0.1  # [s] spin in slices, checking for shutdown and stop requests (SIGINT, SIGTERM) in between
HOT_SLICE_S = 0.02  # [s, wall] hot loop: the executor serves the node's other entities at least this often
HOT_MAX_CALLBACKS = 16  # hot loop: at most this many executor callbacks per slice (then the hot path again)
_NODE_PROCESS = {"own": False}  # set by run_main: the node owns its process (process-wide scheduling allowed)


def make_executor(context: Context | None = None):
    """An executor for ``context``: SingleThreadedExecutor, or EventsExecutor with WMM_EXECUTOR=events."""
    if os.environ.get("WMM_EXECUTOR", "single") == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            pass
        else:
            return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


class HotCallbackGroup(CallbackGroup):
    """A reentrant callback group whose entities an executor does not serve while a HotLoop claims it."""

    def __init__(self) -> None:
        super().__init__()
        self.claimed = False

    def can_execute(self, entity) -> bool:  # noqa: D102
        return not self.claimed

    def beginning_execution(self, entity) -> bool:  # noqa: D102
        return not self.claimed

    def ending_execution(self, entity) -> None:  # noqa: D102
        pass


def _dispatcher(sub: Subscription):
    """(take, msg_type, raw, deliver) of a subscription: ``deliver(taken)`` calls its callback as an executor
    would (with the message info when the callback takes two arguments)."""
    callback = sub.callback
    if rclpy_compat.delivers_message_info(sub):
        def deliver(taken):
            callback(*taken)
    else:
        def deliver(taken):
            callback(taken[0])
    return rclpy_compat.message_taker(sub), sub.msg_type, sub.raw, deliver


def drain(subscription: Subscription, limit: int = 10_000) -> int:
    """Deliver the messages waiting on ``subscription`` (at most ``limit``) to its callback, in order,
    without waiting; returns how many. For a thread that serves a subscription itself (the realtime sim's
    stepping thread), with the subscription in a claimed :class:`HotCallbackGroup`."""
    take, msg_type, raw, deliver = _dispatcher(subscription)
    n = 0
    with subscription.handle:
        while n < limit:
            taken = take(msg_type, raw)
            if taken is None:
                break
            deliver(taken)
            n += 1
    return n


class SubscriptionWait:
    """Block until one of ``subscriptions`` has a message waiting, or a timeout: one rclpy wait set of those
    subscriptions alone, built once (the hot loop's wait, and the realtime sim's stepping thread waiting for the
    command that answers its state). The caller keeps the subscriptions' handles alive while it waits.

    ``wait(timeout_ns)`` returns when a message is waiting on one of the subscriptions, or after ``timeout_ns``
    (clipped at 0): :func:`~wmm_control.nodes.rclpy_compat.subscription_waiter`, bound once per instance."""

    def __init__(self, subscriptions: Sequence[Subscription], context: Context) -> None:
        self.wait: Callable[[int], None] = rclpy_compat.subscription_waiter(subscriptions, context)


class HotLoop:
    """Spin ``executor`` (holding the node) with ``subscriptions`` served from a wait set of their own.

    Messages of one hot subscription are delivered in arrival order; when several are pending, the
    subscriptions are drained in the order given, up to ``batch`` messages each per round (1: the control loop's
    strict interleaving; the recorder takes 64: every take on an empty subscription costs ~10 µs, which was
    most of its time per message when it took one message per subscription per round).
    """

    def __init__(self, executor: SingleThreadedExecutor, subscriptions: Sequence[Subscription], *,
                 slice_s: float = HOT_SLICE_S, batch: int = 1) -> None:
        if not subscriptions:
            raise ValueError("HotLoop: no hot subscriptions")
        self.executor = executor
        self.subscriptions = list(subscriptions)
        self.slice_ns = int(slice_s * 1e9)
        self.batch = max(int(batch), 1)
        self.hot_messages = 0  # delivered by the hot path (not by the executor)
        self.slices = 0
        self.waits = 0

    def _serve_executor(self) -> None:
        """Run the executor's ready callbacks (at most HOT_MAX_CALLBACKS), without waiting."""
        for _ in range(HOT_MAX_CALLBACKS):
            try:
                handler, _, _ = self.executor.wait_for_ready_callbacks(0.0)
            except (TimeoutException, ConditionReachedException):
                return
            handler()
            if handler.exception() is not None:
                raise handler.exception()

    def spin_until(self, future: Future, *, timeout_s: float | None = None) -> bool:
        """Serve until ``future`` is done, the context shuts down or ``timeout_s`` [wall] passes; True when
        the future is done. Raises ExternalShutdownException when the context was shut down."""
        ctx = self.executor.context  # the context the executor (and the node) belong to
        subs = self.subscriptions
        end = None if timeout_s is None else time.monotonic_ns() + int(timeout_s * 1e9)
        clock = time.monotonic_ns
        groups = {id(s.callback_group): s.callback_group for s in subs
                  if isinstance(s.callback_group, HotCallbackGroup)}.values()
        if not ctx.ok():
            raise ExternalShutdownException()
        with contextlib.ExitStack() as held:
            for group in groups:
                held.callback(setattr, group, "claimed", group.claimed)  # restored on the way out
                group.claimed = True
            try:
                held.enter_context(ctx.handle)
                takes = []
                for sub in subs:
                    held.enter_context(sub.handle)
                    takes.append(_dispatcher(sub))
            except InvalidHandle:  # destroyed meanwhile (shutdown)
                raise ExternalShutdownException() from None
            waiter = SubscriptionWait(subs, ctx)
            next_slice = clock()
            batch = self.batch
            while not future.done():
                took = False
                for take, msg_type, raw, deliver in takes:
                    for _ in range(batch):
                        taken = take(msg_type, raw)
                        if taken is None:
                            break
                        took = True
                        self.hot_messages += 1
                        deliver(taken)
                now = clock()
                if now >= next_slice:
                    if not ctx.ok():
                        raise ExternalShutdownException()
                    try:
                        self._serve_executor()
                    except ShutdownException:
                        raise ExternalShutdownException() from None
                    self.slices += 1
                    next_slice = clock() + self.slice_ns
                    continue
                if end is not None and now >= end:
                    break
                if took or future.done():
                    continue
                until = next_slice if end is None else min(next_slice, end)
                self.waits += 1
                try:
                    waiter.wait(until - now)
                except Exception:  # noqa: BLE001 - the context went away during the wait
                    if ctx.ok():
                        raise
                    raise ExternalShutdownException() from None
        return future.done()


def set_realtime_priority(priority: int, logger=None, *, all_threads: bool = False) -> bool:
    """SCHED_FIFO at ``priority`` for the calling thread (Linux), or for every thread of the process so far
    (``all_threads``: the DDS receive and event threads too, which a CPU-bound neighbour would otherwise starve);
    False (and an info line) where the OS does not permit it. Only in a node's own process (:func:`run_main`): a
    node built inside a test's or an application's process leaves that process's scheduling alone (its other
    threads, and the children it starts later, which inherit the policy); never with WMM_REALTIME_PRIORITY=0. For
    the realtime mode's loops only: they sleep most of each period."""
    if not _NODE_PROCESS["own"] or os.environ.get("WMM_REALTIME_PRIORITY", "1") == "0":
        return False
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")] if all_threads else [0]
        for tid in tids:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            except ProcessLookupError:  # the thread ended meanwhile
                pass
    except (AttributeError, OSError) as err:
        if logger is not None:
            logger.info(f"realtime thread priority not available ({err}): normal scheduling")
        return False
    return True


def own_process() -> None:
    """The caller's node owns its process (a node executable's main): :func:`set_realtime_priority` may act."""
    _NODE_PROCESS["own"] = True


def hot_loop_enabled() -> bool:
    """False when WMM_HOT_LOOP=0 (plain executor spinning, for comparison)."""
    return os.environ.get("WMM_HOT_LOOP", "1") != "0"


def run_main(name: str, factory: Callable[[], Node], args: list[str] | None, *,
             spin: Callable[[SingleThreadedExecutor, list[Node]], int] | None = None) -> int:
    """Init rclpy with ``args``, build the node, spin until Ctrl-C, external shutdown or the node's
    ``finished`` future (if it has one) completes; always destroy the node and shut down.

    A node with a non-empty ``hot_subscriptions`` list is spun by a :class:`HotLoop` (with a
    SingleThreadedExecutor for the rest), unless WMM_HOT_LOOP=0. ``factory`` may also return several nodes
    (a composed stack), which ``spin(executor, nodes)`` then serves, returning the exit code.

    Before rclpy parses them, every ``--params-file`` of the ROS arguments passes the loader `wmm run` uses
    (:func:`wmm_control.config_loader.preflight`): a file it refuses ends the process with one line.

    Returns the process exit code: the node's ``exit_code`` (0 unless it failed while running), 0 after
    SIGINT / SIGTERM (at any moment: :mod:`wmm_control.nodes.exits`) or an external shutdown, or 2 after a
    WmmError at start-up, a refused params file included (one line on stderr).
    """
    exits.install()
    _NODE_PROCESS["own"] = True
    nodes, executor = [], None
    try:
        from rclpy.signals import SignalHandlerOptions

        preflight(sys.argv if args is None else args)
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        if exits.requested():
            return 0
        built = factory()
        nodes = list(built) if isinstance(built, (tuple, list)) else [built]
        gc.collect()
        gc.freeze()  # the start-up objects (modules, model, numba) leave the collector: no long gen-2 pauses
        if spin is not None:
            executor = SingleThreadedExecutor()
            for node in nodes:
                executor.add_node(node)
            code = spin(executor, nodes)
            return 0 if exits.requested() else code
        node = nodes[0]
        hot = list(getattr(node, "hot_subscriptions", None) or ()) if hot_loop_enabled() else []
        executor = SingleThreadedExecutor() if hot else make_executor()
        executor.add_node(node)
        finished = getattr(node, "finished", None) or Future()
        loop = HotLoop(executor, hot) if hot else None
        # Always with a timeout: this rclpy's EventsExecutor busy-loops and ignores shutdown (Ctrl-C,
        # SIGTERM) in spin() and in spin_until_future_complete() without one.
        while node.context.ok() and not finished.done() and not exits.requested():
            if loop is not None:
                loop.spin_until(finished, timeout_s=SPIN_SLICE_S)
            else:
                executor.spin_until_future_complete(finished, timeout_sec=SPIN_SLICE_S)
        return 0 if exits.requested() else int(getattr(node, "exit_code", 0))
    except WmmError as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if executor is not None:
            executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
