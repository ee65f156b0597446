"""The realtime sim's stepping thread: :func:`wmm_sim.stepper.run_realtime` on a thread of its own, fed by the sim's
command subscriptions (it takes them itself, at each step and while it waits for the answer).

The steps run on this thread with absolute-deadline sleeps (an rclpy timer on the executor reached only ~830 Hz at
1 kHz on a loaded 2-core machine), at SCHED_FIFO priority where the OS permits it (the DDS threads that receive
the commands one below, above any CPU-bound neighbour), with the GIL hand-over interval below dt.
"""

from __future__ import annotations

import sys
import threading

from wmm_control.nodes.spin import SubscriptionWait, drain, set_realtime_priority
from wmm_sim.stepper import run_realtime

__all__ = ["SteppingThread", "REALTIME_PRIORITY", "REALTIME_SWITCH_INTERVAL_S"]

REALTIME_PRIORITY = 20  # SCHED_FIFO priority of the stepping thread, where the OS permits it
REALTIME_SWITCH_INTERVAL_S = 2e-4  # the GIL hand-over interval (CPython's default 5 ms > dt)


class SteppingThread:
    """The stepping thread of ``node``'s ``stepper``; ``subscriptions`` (their callback ``group``, a
    HotCallbackGroup) are taken by this thread from :meth:`start` on."""

    def __init__(self, node, stepper, subscriptions, group) -> None:
        self.node, self.stepper, self.subs, self.group = node, stepper, tuple(subscriptions), group
        self.stop = threading.Event()
        self.thread: threading.Thread | None = None

    def take_commands(self) -> None:
        """The commands that arrived since the last look (the stepper's lock held), once this thread owns them."""
        if self.group.claimed:
            for sub in self.subs:
                drain(sub)

    def start(self) -> None:
        sys.setswitchinterval(min(sys.getswitchinterval(), REALTIME_SWITCH_INTERVAL_S))
        set_realtime_priority(REALTIME_PRIORITY - 1, self.node.get_logger(), all_threads=True)
        self.group.claimed = True  # from now on this thread takes the commands
        self.thread = threading.Thread(target=self._run, name="wmm_sim_steps", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        node = self.node
        set_realtime_priority(REALTIME_PRIORITY, node.get_logger())
        waiter = SubscriptionWait(list(self.subs), node.context)
        handles = [sub.handle for sub in self.subs]

        def wait(timeout_ns: int) -> None:
            with handles[0], handles[1]:
                waiter.wait(timeout_ns)
        try:
            run_realtime(self.stepper, wait, self.stop, node.context.ok)
        except Exception as err:  # noqa: BLE001 - shutdown races (context gone while publishing)
            if node.context.ok() and not self.stop.is_set():
                node.get_logger().error(f"realtime stepping stopped: {err}")

    def join(self, timeout_s: float = 2.0) -> None:
        """Stop the thread and wait for it (not from the thread itself)."""
        self.stop.set()
        if self.thread is not None and self.thread is not threading.current_thread():
            self.thread.join(timeout=timeout_s)
