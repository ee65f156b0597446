"""A bare rclpy ping-pong between two processes: the ceiling for any Python lockstep loop over DDS.

The parent process publishes a small Float64MultiArray on ``/wmm_bench/ping``; a child process (this
module run with ``--echo``) answers each one on ``/wmm_bench/pong``; the parent sends the next ping from
the pong's callback. Same QoS as the stack's per-step streams (RELIABLE, KEEP_LAST 1000) and raw
(serialised) messages. ``executor``:

- ``"single"`` (the bare rclpy ping-pong of `wmm bench`'s ``dds_pingpong_per_s``): both sides spin an
  rclpy SingleThreadedExecutor, as a plain rclpy program does;
- ``"hot"``: both sides spin :class:`wmm_control.nodes.spin.HotLoop`, as the node processes do (a wait
  set of the one subscription, messages taken straight off it): the transport's own ceiling in Python,
  reported as ``dds_pingpong_hot_per_s``;
- ``"events"``: rclpy's experimental EventsExecutor (stalls between processes in some runs here).

Run it alone: ``python -m wmm_control.bench.pingpong [--seconds S]`` prints round trips per second.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

__all__ = ["pingpong_per_s", "PING", "PONG"]

PING = "/wmm_bench/ping"
PONG = "/wmm_bench/pong"
_PAYLOAD = [0.0] * 4  # the size of a command (p = 4)


def _echo(kind: str) -> int:
    """Child: answer every ping with a pong (the same bytes) until SIGINT / SIGTERM."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.task import Future
    from std_msgs.msg import Float64MultiArray

    from wmm_control.nodes import qos
    from wmm_control.nodes.spin import HotCallbackGroup, HotLoop

    rclpy.init()
    node = rclpy.create_node("wmm_bench_pong")
    pub = node.create_publisher(Float64MultiArray, PONG, qos.COMMAND_QOS)
    sub = node.create_subscription(Float64MultiArray, PING, pub.publish, qos.COMMAND_QOS, raw=True,
                                   callback_group=HotCallbackGroup())
    executor = _executor(kind)
    executor.add_node(node)
    try:
        if kind == "hot":
            loop, never = HotLoop(executor, [sub]), Future()
            while node.context.ok():
                loop.spin_until(never, timeout_s=0.5)
        else:
            while node.context.ok():
                executor.spin_once(timeout_sec=0.5)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _executor(kind: str, context=None):
    from rclpy.executors import SingleThreadedExecutor

    if kind in ("single", "hot"):
        return SingleThreadedExecutor(context=context)
    from rclpy.experimental import EventsExecutor

    return EventsExecutor(context=context)


def pingpong_per_s(seconds: float = 5.0, *, executor: str = "single", warmup_s: float = 1.0,
                   timeout_s: float = 30.0) -> dict:
    """Round trips per second between this process and a child echo process.

    Returns ``{"per_s": …, "round_trips": …, "rtt_median_us": …, "rtt_p99_us": …}``; raises RuntimeError
    when the child does not answer within ``timeout_s``.
    """
    import numpy as np
    import rclpy
    from rclpy.context import Context
    from rclpy.task import Future
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from wmm_control.nodes import qos
    from wmm_control.nodes.spin import HotCallbackGroup, HotLoop

    child = subprocess.Popen([sys.executable, "-m", "wmm_control.bench.pingpong", "--echo", "--executor", executor],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("wmm_bench_ping", context=ctx)
    kind, executor = executor, _executor(executor, ctx)
    try:
        pub = node.create_publisher(Float64MultiArray, PING, qos.COMMAND_QOS)
        msg = Float64MultiArray(data=_PAYLOAD)
        msg.layout.dim = [MultiArrayDimension(label="actuators", size=4, stride=4)]
        from rclpy.serialization import serialize_message

        raw = serialize_message(msg)
        state = {"n": 0, "t_sent": 0.0, "phase": "warmup", "t0": 0.0}
        rtts: list[float] = []
        done = Future()
        clock = time.perf_counter

        def on_pong(_buf: bytes) -> None:
            now = clock()
            if state["phase"] == "measure":
                rtts.append(now - state["t_sent"])
                if now - state["t0"] >= seconds:
                    state["t_end"] = now
                    done.set_result(True)
                    return
            elif now - state["t0"] >= warmup_s:
                state["phase"], state["t0"] = "measure", now
            state["t_sent"] = clock()
            pub.publish(raw)

        sub = node.create_subscription(Float64MultiArray, PONG, on_pong, qos.COMMAND_QOS, raw=True,
                                       callback_group=HotCallbackGroup())
        executor.add_node(node)
        # discovery: wait until both directions are matched, then serve the first ping
        deadline = time.monotonic() + timeout_s
        while not (pub.get_subscription_count() and sub.get_publisher_count()):
            if time.monotonic() > deadline or child.poll() is not None:
                raise RuntimeError(f"ping-pong: the echo process did not come up: {child.stderr.read()[-500:]}")
            executor.spin_once(timeout_sec=0.05)
        time.sleep(0.2)  # both readers matched on both sides
        state["t0"] = clock()
        state["t_sent"] = clock()
        pub.publish(raw)
        if kind == "hot":
            HotLoop(executor, [sub]).spin_until(done, timeout_s=seconds + warmup_s + timeout_s)
        else:
            executor.spin_until_future_complete(done, timeout_sec=seconds + warmup_s + timeout_s)
        if not done.done():
            raise RuntimeError("ping-pong: no answer from the echo process")
        rtt = np.array(rtts)
        return {"per_s": len(rtts) / (state["t_end"] - state["t0"]), "round_trips": len(rtts), "executor": kind,
                "rtt_median_us": float(np.median(rtt) * 1e6), "rtt_p99_us": float(np.percentile(rtt, 99) * 1e6)}
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        child.terminate()
        try:
            child.wait(timeout=10)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


def main(argv: list[str] | None = None) -> int:
    """``--echo``: the child; otherwise measure and print."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--echo", action="store_true", help="run the echo side (child process)")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--executor", choices=("single", "hot", "events"), default="single")
    a = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if a.echo:
        return _echo(a.executor)
    print(pingpong_per_s(a.seconds, executor=a.executor))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
