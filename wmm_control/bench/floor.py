"""The machine's floor for a realtime rclpy loop: a bare *paced* ping-pong between two processes.

- The pacing process (``python -m wmm_control.bench.floor pace``) is paced as the realtime sim is: a thread of
  its own sleeps to absolute deadlines t_0 + k dt of the monotonic clock; at each deadline it takes the
  answers that arrived since the previous one (:func:`wmm_control.nodes.spin.drain` of a claimed
  :class:`~wmm_control.nodes.spin.HotCallbackGroup`), records the step (wall time, new answer or not) and
  publishes a sensor_msgs/JointState of the stack's /joint_states size (the four joints of the paper's robot:
  position, velocity, effort each), serialized in place as the sim does. It starts once the answering side
  answered a first state (the sim's ``wait_for_controller``) and writes its recording (npz: wall, fresh, dt,
  sched_fifo) when done.
- The answering process (``python -m wmm_control.bench.floor answer``) publishes a Float64MultiArray of 4
  (the size of a command) at once for every JointState it takes, and nothing else; spun by
  :func:`wmm_control.nodes.spin.run_main` as the controller is: a HotLoop over its one subscription, or a
  SingleThreadedExecutor with ``WMM_HOT_LOOP=0``.

Same QoS as the stack's realtime streams, same SCHED_FIFO treatment as the realtime sim and controller
(:func:`~wmm_control.nodes.spin.set_realtime_priority`; none with WMM_REALTIME_PRIORITY=0). A period is
missed as :mod:`wmm_control.bench.misses` defines it. :func:`floor_miss_fraction` runs both and returns the
figures.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from wmm_control.bench import procs
from wmm_control.bench.misses import RT_WARMUP_S, period_stats
from wmm_control.nodes import qos
from wmm_control.nodes.spin import HotCallbackGroup, drain, hot_loop_enabled, run_main, set_realtime_priority
from wmm_control.nodes.controller_node import REALTIME_PRIORITY as ANSWER_PRIORITY
from wmm_control.protocol import START_SETTLE_S
from wmm_control.wire.cdr import Float64ArrayWriter, JointStateWriter
from wmm_sim.stepper import MAX_LAG_PERIODS
from wmm_sim.nodes.realtime_thread import REALTIME_PRIORITY as PACER_PRIORITY
from wmm_sim.nodes.realtime_thread import REALTIME_SWITCH_INTERVAL_S as SWITCH_INTERVAL_S

__all__ = ["floor_miss_fraction", "PacerNode", "AnswerNode", "STATE_TOPIC", "ANSWER_TOPIC", "JOINTS", "main"]

STATE_TOPIC = "/wmm_bench/floor/joint_states"
ANSWER_TOPIC = "/wmm_bench/floor/commands"
JOINTS = ("wheel_right", "wheel_left", "arm_joint1", "arm_joint2")  # the paper robot's /joint_states
ACTUATORS = 4  # the size of a command (p = 4)
START_POLL_S = 0.05  # [s, wall] before the run: how often the pacer checks the match and re-offers the state
# scheduling as the stack's realtime nodes (imported above): the pacer's thread at the sim's stepping thread's
# SCHED_FIFO priority, its other threads one below, its GIL switch interval and deadline resynchronisation the
# sim's; every thread of the answering process at the realtime controller's priority
_ANSWER_LOG = re.compile(r"answering: (\S+), SCHED_FIFO (\w+)")


class PacerNode(Node):
    """Publishes a JointState at every deadline of its pacing thread and records whether an answer came."""

    def __init__(self, *, rate_hz: float, seconds: float, out: Path):
        super().__init__("wmm_bench_floor_pacer")
        self.period_ns = int(round(1e9 / rate_hz))
        self.steps = int(round(seconds * rate_hz))
        self.out = out
        self.finished = Future()
        self.exit_code = 0
        self.answers = 0  # answers taken so far (by the executor before the run, by the pacing thread in it)
        self.overruns = 0
        self.sched_fifo = False
        self._writer = JointStateWriter(list(JOINTS), (len(JOINTS),) * 3)
        self._pub = self.create_publisher(JointState, STATE_TOPIC, qos.STATE_QOS)
        self._group = HotCallbackGroup()
        self._sub = self.create_subscription(Float64MultiArray, ANSWER_TOPIC, self._on_answer,
                                             qos.COMMAND_READER_QOS, raw=True, callback_group=self._group)
        self._ready_since: float | None = None
        self._thread: threading.Thread | None = None
        self._start_timer = self.create_timer(START_POLL_S, self._on_start_timer,
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _on_answer(self, _buf: bytes) -> None:
        self.answers += 1

    def _publish_state(self, k: int) -> None:
        self._writer.set_stamp(k * self.period_ns)
        self._pub.publish(bytes(self._writer.data))

    def _on_start_timer(self) -> None:
        """Before the run: once both directions are matched for START_SETTLE_S, offer the state of t = 0 until it
        is answered; then start the pacing thread."""
        if self._thread is not None:
            return
        now = time.monotonic()
        if not (self._pub.get_subscription_count() and self._sub.get_publisher_count()):
            self._ready_since = None
            return
        if self._ready_since is None:
            self._ready_since = now
        if now - self._ready_since < START_SETTLE_S:
            return
        if not self.answers:
            self._publish_state(0)
            return
        self._start_timer.cancel()
        sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL_S))
        self.sched_fifo = set_realtime_priority(PACER_PRIORITY - 1, self.get_logger(), all_threads=True)
        self._group.claimed = True  # from now on the pacing thread takes the answers
        self._thread = threading.Thread(target=self._pace, name="wmm_bench_floor_pacer", daemon=True)
        self._thread.start()

    def _pace(self) -> None:
        """At deadlines t_0 + k dt: take the answers, record the step, publish the next state."""
        period, max_lag = self.period_ns, MAX_LAG_PERIODS * self.period_ns
        wall, fresh = np.zeros(self.steps), np.zeros(self.steps, dtype=bool)
        set_realtime_priority(PACER_PRIORITY, self.get_logger())
        seen = self.answers
        deadline = time.monotonic_ns() + period
        try:
            for k in range(self.steps):
                wait = deadline - time.monotonic_ns()
                if wait > 0:
                    time.sleep(wait * 1e-9)
                elif -wait > max_lag:
                    self.overruns += 1
                    deadline = time.monotonic_ns()
                drain(self._sub)
                wall[k], fresh[k] = time.perf_counter(), self.answers != seen
                seen = self.answers
                self._publish_state(k + 1)
                deadline += period
            tmp = self.out.with_name(self.out.name + ".part")
            with tmp.open("wb") as f:
                np.savez(f, wall=wall, fresh=fresh, dt=period * 1e-9, sched_fifo=self.sched_fifo,
                         overruns=self.overruns)
            os.replace(tmp, self.out)  # whole or absent: the bench waits for this file
        except Exception as err:  # noqa: BLE001 - shutdown races (context gone while publishing)
            self.get_logger().error(f"pacing stopped: {err}")
            self.exit_code = 1
        self.finished.set_result(self.exit_code == 0)


class AnswerNode(Node):
    """Publishes a Float64MultiArray of 4 for every JointState it takes, at once."""

    def __init__(self):
        super().__init__("wmm_bench_floor_answer")
        self._answer = bytes(Float64ArrayWriter("actuators", ACTUATORS).data)
        self._pub = self.create_publisher(Float64MultiArray, ANSWER_TOPIC, qos.COMMAND_QOS)
        sub = self.create_subscription(JointState, STATE_TOPIC, self._on_state, qos.STATE_READER_REALTIME_QOS,
                                       raw=True, callback_group=HotCallbackGroup())
        self.hot_subscriptions = [sub]
        fifo = set_realtime_priority(ANSWER_PRIORITY, self.get_logger(), all_threads=True)
        spun = "HotLoop" if hot_loop_enabled() else "SingleThreadedExecutor"
        self.get_logger().info(f"answering: {spun}, SCHED_FIFO {'yes' if fifo else 'no'}")

    def _on_state(self, _buf: bytes) -> None:
        self._pub.publish(self._answer)


def floor_miss_fraction(*, rate_hz: float = 1000.0, duration_s: float, executor: str = "hot",
                        warmup_s: float = RT_WARMUP_S, timeout_s: float = 60.0) -> dict:
    """Run the paced ping-pong for ``duration_s`` of wall time (the first ``warmup_s`` left out) with the
    answering side spun by a HotLoop (``executor="hot"``) or a SingleThreadedExecutor (``"single"``)."""
    if executor not in ("hot", "single"):
        raise ValueError(f"floor: executor: expected 'hot' or 'single', got {executor!r}")
    env = procs.node_env()
    if executor == "single":
        env["WMM_HOT_LOOP"] = "0"
    with tempfile.TemporaryDirectory(prefix="wmm_bench_floor_") as tmp:
        folder = Path(tmp)
        out = folder / "floor.npz"
        module = [sys.executable, "-m", "wmm_control.bench.floor"]
        answer = procs.start([*module, "answer"], folder / "answer.log", env)
        pacer = None
        try:
            pacer = procs.start([*module, "pace", "--rate-hz", str(rate_hz), "--seconds", str(duration_s),
                                 "--out", str(out)], folder / "pace.log", env)
            procs.wait_until(out.is_file, pacer, timeout_s + duration_s)
        finally:
            procs.stop(answer)
            if pacer is not None:
                procs.stop(pacer)
        if not out.is_file():
            logs = " | ".join(f"{p.name}: {p.read_text(errors='replace')[-400:]}" for p in folder.glob("*.log"))
            raise RuntimeError(f"floor ping-pong failed (pacer exit {pacer.returncode}): {logs}")
        m = _ANSWER_LOG.search((folder / "answer.log").read_text(errors="replace"))
        data = np.load(out)
        stats = period_stats(data["wall"], data["fresh"], float(data["dt"]), warmup_s=warmup_s)
    return {**stats, "rate_hz": rate_hz, "executor": executor, "answering_side": m.group(1) if m else None,
            "sched_fifo_pacer": bool(data["sched_fifo"]), "sched_fifo_answer": m is not None and m.group(2) == "yes",
            "overruns": int(data["overruns"])}


def main(argv: list[str] | None = None) -> int:
    """``pace`` or ``answer``: one side of the floor ping-pong, as a node process; ``run``: both, measured."""
    ap = argparse.ArgumentParser(prog="python -m wmm_control.bench.floor", description=__doc__.splitlines()[0])
    sides = ap.add_subparsers(dest="side", required=True)
    pace = sides.add_parser("pace", help="the pacing side (records the periods)")
    pace.add_argument("--rate-hz", type=float, default=1000.0)
    pace.add_argument("--seconds", type=float, default=11.0)
    pace.add_argument("--out", type=Path, required=True, help="npz file of the recording")
    sides.add_parser("answer", help="the answering side (runs until SIGINT / SIGTERM)")
    run = sides.add_parser("run", help="both sides; prints the figures (JSON)")
    run.add_argument("--seconds", type=float, default=11.0)
    run.add_argument("--executor", choices=("hot", "single"), default="hot", help="the answering side's spinning")
    a = ap.parse_args(sys.argv[1:] if argv is None else argv)
    if a.side == "run":
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        print(json.dumps(floor_miss_fraction(duration_s=a.seconds, executor=a.executor)))
        return 0
    if a.side == "pace":
        return run_main("wmm_bench_floor_pacer", lambda: PacerNode(rate_hz=a.rate_hz, seconds=a.seconds, out=a.out),
                        [])
    return run_main("wmm_bench_floor_answer", AnswerNode, [])


if __name__ == "__main__":
    raise SystemExit(main())
