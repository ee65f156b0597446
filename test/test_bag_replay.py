"""`wmm replay` onto DDS: a live subscriber gets every message of the sample bag, in order, on schedule."""

import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

pytestmark = pytest.mark.timeout(120)

SAMPLE = Path(__file__).resolve().parents[1] / "bags" / "sample_paper_fig5_9_2s" / "bag"
WMM = str(Path(sys.executable).parent / "wmm")


def test_replay_at_rate_2_delivers_every_joint_state_with_clock():
    """Rate 2: all 2000 /joint_states of the 2 s sample arrive, in order, with their stamps, never faster than
    the schedule (≥ 0.9 × half the bag's span; the measured span is printed); --clock publishes the bag
    time before each message time, so /clock carries the same 2000 times."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("replay_probe", context=ctx)
    got, clocks = [], []
    qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(JointState, "/joint_states",
                             lambda m: got.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                                                   time.perf_counter())), qos)
    node.create_subscription(Clock, "/clock", lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec), qos)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    spinner = threading.Thread(target=ex.spin, daemon=True)
    spinner.start()
    try:
        out = subprocess.run([WMM, "replay", str(SAMPLE), "--rate", "2", "--topics", "/joint_states", "--clock",
                              "--wait-subscribers", "20", "--delay", "0.3"], capture_output=True, text=True, timeout=90)
        assert out.returncode == 0, out.stdout + out.stderr
        t_end = time.monotonic() + 10
        while len(got) < 2000 and time.monotonic() < t_end:
            time.sleep(0.05)
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    stamps = [s for s, _ in got]
    assert stamps == [k * 1_000_000 for k in range(2000)]
    assert clocks == stamps
    span = got[-1][1] - got[0][1]
    print(f"\nreplay rate 2: 2000 /joint_states over {span:.3f} s wall (schedule {1.999 / 2:.3f} s); {out.stdout.strip()}")
    assert span >= 0.9 * 1.999 / 2
