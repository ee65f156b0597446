"""Helpers for the multi-process protocol tests (not a test module): start node processes, watch a stack.

:func:`start_node` starts a node executable (its own session, log file) as ``ros2 run`` would, with a params
file; :class:`Observer` is an rclpy node in a private context of the test process that keeps the newest
/diagnostics status of every node, the newest sim time on /clock and the internals rows.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from wmm_control import topics
from wmm_control.nodes import qos
from wmm_control.wire.cdr import JointStateReader
from wmm_control.tools.stack import NodeProcess, child_environment, executable


def start_node(name: str, params_file: Path, log_dir: Path, *params: str, tag: str = "") -> NodeProcess:
    """Start ``name`` with ``--params-file params_file`` (and ``-p`` params); logs in log_dir/<name><tag>.log."""
    argv = [executable(name), "--ros-args", "--params-file", str(params_file)]
    for p in params:
        argv += ["-p", p]
    node = NodeProcess(name, argv, log_dir / f"{name}{tag}.log", child_environment(dict(os.environ)))
    node.start()
    return node


class Observer:
    """The newest /diagnostics values per node (``values[node]`` = {key: value}, ``levels[node]``), the newest
    /clock time (``sim_ns``) and every internals row (``rows``: (t_ns, values); names in ``signal_names``)."""

    def __init__(self, name: str = "test_observer", *, clock: bool = True) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.values: dict[str, dict[str, str]] = {}
        self.levels: dict[str, int] = {}
        self.messages: dict[str, str] = {}
        self.history: dict[str, list[tuple[int, str, dict[str, str]]]] = {}  # every report: (level, message, values)
        self.sim_ns = -1
        self.rows: list[tuple[int, tuple[float, ...]]] = []
        self._reader = JointStateReader()
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, 100)
        if clock:  # (a callback per step: leave it out where the observer must keep up with every internals row)
            self.node.create_subscription(Clock, topics.CLOCK, self._on_clock,
                                          QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        self.internals = self.node.create_subscription(JointState, topics.INTERNALS, self._on_internals,
                                                       qos.INTERNALS_QOS, raw=True)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.endswith(": loop"):
                self.values[st.hardware_id] = {kv.key: kv.value for kv in st.values}
                self.levels[st.hardware_id] = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                self.messages[st.hardware_id] = st.message
                self.history.setdefault(st.hardware_id, []).append(
                    (self.levels[st.hardware_id], st.message, self.values[st.hardware_id]))

    def _on_clock(self, msg: Clock) -> None:
        self.sim_ns = max(self.sim_ns, msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    def _on_internals(self, buf: bytes) -> None:
        t_ns, pos, _, _ = self._reader.read(buf)
        self.rows.append((t_ns, pos))
        self.sim_ns = max(self.sim_ns, t_ns)

    @property
    def signal_names(self) -> list[str]:
        return self._reader.names

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def spin_until(self, done, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while not done() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)
        return bool(done())

    def rejected(self, node: str) -> dict[str, int]:
        """``rejected/<reason>`` counts of the newest status of ``node``."""
        return {k.split("/", 1)[1]: int(v) for k, v in self.values.get(node, {}).items() if k.startswith("rejected/")}

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
