"""The three nodes in one process, one rclpy context and one executor: for tests and benchmarks.

Everything still goes over DDS (the nodes cannot tell); only process boundaries are missing. A probe node
records every /wmm_controller/internals message (raw, decoded with :mod:`wmm_control.wire.cdr`).

Example::

    with InProcessStack(load_scenario("config/paper_fig5_9.yaml", ["sim.duration=0.5"])) as stack:
        wall = stack.run()
        rows = stack.internals()  # (t [s], values[N × signals]), signal names in stack.signal_names
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from wmm_control import topics
from wmm_control.nodes.controller_node import ControllerNode
from wmm_control.nodes.reference_node import ReferenceNode
from wmm_control.nodes.ros_params import to_overrides
from wmm_control.nodes.spin import HotCallbackGroup, HotLoop, make_executor
from wmm_control.scenario import Scenario
from wmm_control.wire.cdr import JointStateReader

__all__ = ["InProcessStack"]


class InProcessStack:
    """sim + reference + controller (+ a recording probe) in one executor; use as a context manager.

    Parameters
    ----------
    scenario:
        The scenario whose three sections become the nodes' parameters.
    executor:
        ``None`` = :func:`~wmm_control.nodes.spin.make_executor`; or a callable ``context -> executor``.
    hot_loop:
        :meth:`run` spins a :class:`~wmm_control.nodes.spin.HotLoop` over the nodes' hot subscriptions (the
        sim's commands, the controller's state, the probe's internals), as the node processes do (only
        with a SingleThreadedExecutor; :meth:`spin_until` always spins the executor itself).
    """

    def __init__(self, scenario: Scenario, *, executor: Callable | None = None, hot_loop: bool = True):
        from wmm_sim.nodes.sim_node import SimNode  # wmm_sim imports wmm_control, not the reverse at import

        self.context = Context()
        rclpy.init(context=self.context)
        self.nodes = []
        try:
            ctx = self.context
            self.probe = rclpy.create_node("wmm_probe", context=ctx)
            self._rows: list[tuple[int, tuple[float, ...]]] = []
            self._reader = JointStateReader()
            self._probe_sub = self.probe.create_subscription(JointState, topics.INTERNALS, self._on_internals, 100000,
                                                             raw=True, callback_group=HotCallbackGroup())
            self.nodes.append(self.probe)
            self.reference = ReferenceNode(context=ctx, parameter_overrides=to_overrides(scenario.reference))
            self.nodes.append(self.reference)
            self.controller = ControllerNode(context=ctx, parameter_overrides=to_overrides(scenario.controller))
            self.nodes.append(self.controller)
            self.sim = SimNode(context=ctx, parameter_overrides=to_overrides(scenario.sim))
            self.nodes.append(self.sim)
            self.executor = (executor or make_executor)(ctx)
            for node in self.nodes:
                self.executor.add_node(node)
            hot = [*self.sim.hot_subscriptions, *self.controller.hot_subscriptions, self._probe_sub]
            self.hot_loop = HotLoop(self.executor, hot) \
                if hot_loop and isinstance(self.executor, SingleThreadedExecutor) else None
        except BaseException:
            self.close()
            raise

    def _on_internals(self, buf: bytes) -> None:
        t_ns, pos, _, _ = self._reader.read(buf)
        self._rows.append((t_ns, pos))

    @property
    def signal_names(self) -> list[str]:
        """Names of the internals' values (message order)."""
        return self._reader.names

    def internals(self) -> tuple[np.ndarray, np.ndarray]:
        """(t [s] (N), values (N × signals)) of the internals received so far, in arrival order."""
        if not self._rows:
            return np.zeros(0), np.zeros((0, 0))
        return np.array([r[0] for r in self._rows]) * 1e-9, np.array([r[1] for r in self._rows])

    def signal(self, prefix: str) -> np.ndarray:
        """The internals columns whose names start with ``prefix + '/'`` (or equal ``prefix``), N × k."""
        cols = [i for i, n in enumerate(self.signal_names) if n == prefix or n.startswith(prefix + "/")]
        return self.internals()[1][:, cols]

    def spin_until(self, done: Callable[[], bool], timeout_s: float = 30.0) -> bool:
        """Spin until ``done()`` or the wall-clock timeout; returns done()."""
        deadline = time.monotonic() + timeout_s
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        return done()

    def run(self, timeout_s: float = 60.0) -> float:
        """Spin until the sim finishes (``duration``) and the probe has every tick's internals; returns the
        wall time of the run [s] (start of spinning to the sim's last step)."""
        t0 = time.perf_counter()
        if self.hot_loop is not None:
            self.hot_loop.spin_until(self.sim.finished, timeout_s=timeout_s)
        else:
            self.executor.spin_until_future_complete(self.sim.finished, timeout_sec=timeout_s)
        wall = time.perf_counter() - t0
        if not self.sim.finished.done():
            raise TimeoutError(f"the lockstep run did not finish within {timeout_s} s (sim at step {self.sim.k})")
        self.spin_until(lambda: len(self._rows) >= self.controller.ticks, timeout_s=5.0)
        return wall

    def close(self) -> None:
        """Destroy the nodes and shut the context down (idempotent)."""
        executor = getattr(self, "executor", None)
        if executor is not None:
            executor.shutdown()
            self.executor = None
        for node in self.nodes:
            node.destroy_node()
        self.nodes = []
        if self.context.ok():
            rclpy.shutdown(context=self.context)

    def __enter__(self) -> "InProcessStack":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
