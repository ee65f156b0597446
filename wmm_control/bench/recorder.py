"""`recorder_lossless_msgs_per_s`: the highest rate of stack-sized messages the recorder records without loss.

A load process (:func:`load_main`, ``python -m wmm_control.bench.recorder``) stands in for the sim and the
controller: per step it publishes the six recorded streams of the 1 kHz stack — /clock, /joint_states, /odom,
wmm_sim/applied, wmm_controller/joint_commands and wmm_controller/internals — as serialized messages of the sizes a
default.yaml run has (12, 204, 724, 140, 156 and 1,004 bytes), with the stack's QoS, stamps t_k = k · 1 ms and
``steps_per_s`` steps per wall second (absolute deadlines: it catches up when it falls behind). It starts once the
recorder subscribed to /clock (the recorder's own readiness: matched on every stream) and ends with the two
end-of-run announcements (protocol.EndOfRun: the sim's and the controller's totals), so the recorder's accounting
is exact: a trial is lossless when ``wmm.lost`` is empty and every announced stream's kept count equals its total.

:func:`lossless_rate` searches the rate (doubling, then bisection) with one recorder process per trial; with
``beside`` a second realtime stack (sim, reference, controller and recorder of default.yaml, on a domain of its own)
runs meanwhile, as a second robot on the same computer would.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import yaml

from wmm_control.bench.procs import exe, node_env, start, stop, wait_until

__all__ = ["lossless_rate", "trial", "load_main", "SIZES_BYTES"]

SIZES_BYTES = {"clock": 12, "joint_states": 204, "odom": 724, "applied": 140, "joint_commands": 156,
               "internals": 1004}
MSGS_PER_STEP = len(SIZES_BYTES)
START_TIMEOUT_S = 60.0  # [s, wall] for the recorder to be ready
END_TIMEOUT_S = 120.0  # [s, wall] for the recorder to finish after the load ended


def _messages():
    """(topic, type, qos, serialized template) per stream, sized as the stack's (JointState names padded)."""
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from wmm_control import topics
    from wmm_control.nodes import qos

    def joint_state(n: int, size: int) -> bytes:
        msg = JointState(name=[f"j{i}" for i in range(n)], position=[0.0] * n, velocity=[0.0] * n,
                         effort=[0.0] * n)
        raw = serialize_message(msg)
        msg.header.frame_id = "x" * max(size - len(raw) - 1, 0)
        return serialize_message(msg)

    return [(topics.CLOCK, Clock, qos.CLOCK_QOS, serialize_message(Clock())),
            (topics.JOINT_STATES, JointState, qos.STATE_QOS, joint_state(4, SIZES_BYTES["joint_states"])),
            (topics.ODOM, Odometry, qos.STATE_QOS, serialize_message(Odometry())),
            (topics.APPLIED, JointState, qos.STATE_QOS, joint_state(3, SIZES_BYTES["applied"])),
            (topics.JOINT_COMMANDS, JointState, qos.COMMAND_QOS, joint_state(3, SIZES_BYTES["joint_commands"])),
            (topics.INTERNALS, JointState, qos.INTERNALS_QOS, joint_state(14, SIZES_BYTES["internals"]))]


def load_main(argv: list[str] | None = None) -> int:
    """The load process: ``--steps-per-s R --duration S``; prints one JSON line (published, wall_s, behind_s)."""
    import struct

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.duration import Duration
    from trajectory_msgs.msg import JointTrajectory

    from wmm_control import topics
    from wmm_control.nodes import qos
    from wmm_control.nodes.diagnostics import diagnostic_array
    from wmm_control.protocol import CONTROLLER_END_STATUS, END_OF_RUN_STATUS, EndOfRun
    from wmm_control.topics import canonical

    p = argparse.ArgumentParser(prog="wmm_control.bench.recorder")
    p.add_argument("--steps-per-s", type=float, required=True)
    p.add_argument("--duration", type=float, default=4.0)
    a = p.parse_args(argv)
    rclpy.init()
    node = rclpy.create_node("wmm_bench_load")
    streams = [(node.create_publisher(t, name, q), bytearray(raw), name) for name, t, q, raw in _messages()]
    ref = node.create_publisher(JointTrajectory, topics.REFERENCE, qos.REFERENCE_QOS)
    ref.publish(JointTrajectory())
    diag = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
    clock_pub = streams[0][0]
    deadline = time.monotonic() + START_TIMEOUT_S
    while clock_pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(0.5)  # (matching settles: protocol.START_SETTLE_S)
    n = int(round(a.steps_per_s * a.duration))
    period = 1.0 / a.steps_per_s
    pack = struct.Struct("<iI").pack_into
    t0 = time.monotonic()
    behind = 0.0
    for k in range(n):
        due = t0 + k * period
        now = time.monotonic()
        if due > now:
            time.sleep(due - now)
        else:
            behind = max(behind, now - due)
        t_ns = k * 1_000_000
        for pub, raw, _ in streams:
            pack(raw, 4, t_ns // 1_000_000_000, t_ns % 1_000_000_000)  # the stamp after the CDR header
            pub.publish(bytes(raw))
    wall = time.monotonic() - t0
    sim = {canonical(name): n for _, _, name in streams[:4]}
    ctrl = {canonical(name): n for _, _, name in streams[4:]}
    stamp = rclpy.time.Time(nanoseconds=(n - 1) * 1_000_000).to_msg()
    for status, totals in ((END_OF_RUN_STATUS, sim), (CONTROLLER_END_STATUS, ctrl)):
        end = EndOfRun("realtime", "finished", (n - 1) * 1_000_000, totals)
        diag.publish(diagnostic_array(stamp, status.split(":")[0], b"\x00", "end", end.values(), name=status))
    for pub, _, _ in streams:
        pub.wait_for_all_acked(Duration(seconds=30))
    diag.wait_for_all_acked(Duration(seconds=5))
    print(json.dumps({"published": n * MSGS_PER_STEP, "steps": n, "wall_s": wall, "behind_max_s": behind}))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def trial(steps_per_s: float, duration_s: float, work: Path) -> dict:
    """One recorder process recording one load run: counts, losses, the rate the load held."""
    env = node_env()
    bag = work / f"bag_{steps_per_s:.0f}_{time.monotonic_ns()}"
    rec = start([exe("recorder_node"), "--ros-args", "-p", f"output:={bag}", "-p", "param_nodes:=[none]"],
                work / "recorder.log", env)
    try:
        load_log = work / "load.log"
        load = start([sys.executable, "-m", "wmm_control.bench.recorder", "--steps-per-s", str(steps_per_s),
                      "--duration", str(duration_s)], load_log, env)
        wait_until(lambda: load.poll() is not None, load, START_TIMEOUT_S + duration_s * 20 + 60)
        stop(load)
        wait_until(lambda: rec.poll() is not None, rec, END_TIMEOUT_S)
    finally:
        stop(rec)
    lines = [ln for ln in load_log.read_text().splitlines() if ln.startswith("{")]
    ran = json.loads(lines[-1]) if lines else {"published": 0, "steps": 0, "wall_s": None,
                                               "load_failed": load_log.read_text()[-300:]}
    try:
        custom = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
        lost = json.loads(custom.get("wmm.lost") or "{}")
        kept = json.loads(custom.get("wmm.kept") or "{}")
        published = json.loads(custom.get("wmm.published") or "{}")
    except (OSError, KeyError, TypeError, ValueError):
        lost, kept, published = {"bag": "unreadable"}, {}, {}
    lossless = bool(ran["steps"]) and not lost and len(published) == MSGS_PER_STEP and kept == published
    wall = ran.get("wall_s")
    msgs_per_s = ran["published"] / wall if isinstance(wall, float) and wall > 0 else 0.0  # (no line: it failed)
    return {"steps_per_s": steps_per_s, "msgs_per_s_held": round(msgs_per_s), "lossless": lossless,
            "lost": lost, "kept_of_published": [sum(kept.values()), sum(published.values())],
            "load_behind_max_s": round(ran.get("behind_max_s", float("nan")), 3),
            **({"load_failed": ran["load_failed"]} if "load_failed" in ran else {})}


def lossless_rate(*, duration_s: float = 4.0, beside: bool = False, start_steps: float = 500.0,
                  max_steps: float = 8000.0, bisections: int = 3, log=print) -> dict:
    """The highest load rate recorded without loss [msgs/s] (see the module docstring), with every trial."""
    trials = []
    load_limited = False
    with tempfile.TemporaryDirectory(prefix="wmm_bench_rec_") as tmp, _second_stack(beside, Path(tmp)):
        work = Path(tmp)
        good, bad = 0.0, None
        rate = start_steps
        while rate <= max_steps:
            t = trial(rate, duration_s, work)
            trials.append(t)
            log(f"  recorder at {rate:.0f} steps/s ({t['msgs_per_s_held']} msgs/s held by the load): "
                f"{'lossless' if t['lossless'] else 'lost ' + json.dumps(t['lost'])}")
            if not t["lossless"]:
                bad = rate
                break
            good = rate
            if t["msgs_per_s_held"] < 0.9 * rate * MSGS_PER_STEP:  # the load process cannot go faster
                load_limited = True
                break
            rate *= 2
        for _ in range(bisections if bad is not None else 0):
            rate = (good + bad) / 2
            t = trial(rate, duration_s, work)
            trials.append(t)
            log(f"  recorder at {rate:.0f} steps/s: {'lossless' if t['lossless'] else 'lost'}")
            good, bad = (rate, bad) if t["lossless"] else (good, rate)
    held = max((t["msgs_per_s_held"] for t in trials if t["lossless"]), default=0)
    # the rate the load actually held in the fastest lossless trial (a lower bound when the load was the limit)
    return {"recorder_lossless_msgs_per_s": float(held), "beside_second_stack": beside,
            "lower_bound": load_limited or bad is None, "duration_s": duration_s, "trials": trials}


class _second_stack:
    """A realtime default.yaml stack (`wmm demo`, its own recorder) on another domain while the block runs."""

    def __init__(self, enabled: bool, work: Path) -> None:
        self.enabled, self.work, self.proc = enabled, work, None

    def __enter__(self):
        if self.enabled:
            env = node_env()
            env["ROS_DOMAIN_ID"] = str((int(env.get("ROS_DOMAIN_ID", "0")) + 50) % 100 + 1)  # (1..100: see Makefile)
            self.proc = start([exe("wmm"), "demo", "--config", "config/default.yaml", "--set", "sim.mode=realtime",
                               "--set", "controller.mode=realtime", "--duration", "600", "--no-figures",
                               "--out", str(self.work / "second_stack")], self.work / "second_stack.log", env)
            time.sleep(8.0)  # its nodes up and stepping
        return self

    def __exit__(self, *exc) -> None:
        if self.proc is not None:
            stop(self.proc, grace_s=20.0)


if __name__ == "__main__":
    sys.exit(load_main())
