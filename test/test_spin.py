"""nodes.spin.HotLoop / drain and nodes.slow_clock.SimTimeTimer: what the node processes spin with.

- HotLoop: every hot message reaches its subscription's callback exactly once and in order, by the hot
  path (the executor leaves a claimed HotCallbackGroup alone), while the executor still serves the node's
  timers and services; it returns on the future, on its timeout, and raises on an external shutdown.
- drain: takes what is pending, in order, and never waits.
- SimTimeTimer: ticks at the multiples of its period of sim time, on the state of that time (a tick that
  /clock makes due waits for it, and fires at the next /clock if it never comes); once per period; a
  reset re-phases; the node clock follows.
"""

import time

import pytest
import rclpy
from builtin_interfaces.msg import Time as TimeMsg
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Int64
from std_srvs.srv import Trigger

from wmm_control import topics
from wmm_control.nodes import qos, rclpy_compat
from wmm_control.nodes.slow_clock import SimTimeTimer, StateClock, follow_clock_slowly
from wmm_control.nodes.spin import HotCallbackGroup, HotLoop, drain
from wmm_control.wire import read_clock_ns

pytestmark = pytest.mark.timeout(60)

TOPIC = "/wmm_test_spin/hot"


def _wait_matched(executor, pub, sub, timeout=10.0):
    end = time.monotonic() + timeout
    while not (pub.get_subscription_count() and sub.get_publisher_count()):
        assert time.monotonic() < end, "DDS did not match the test publisher and subscription"
        executor.spin_once(timeout_sec=0.02)
    time.sleep(0.1)


def test_hot_loop_delivers_in_order_and_serves_the_rest(context):
    node = rclpy.create_node("hot_loop_test", context=context)
    peer = rclpy.create_node("hot_loop_peer", context=context)
    got, info_seen, ticks, calls = [], [], [], []
    group = HotCallbackGroup()
    sub = node.create_subscription(Int64, TOPIC, lambda m: got.append(m.data), qos.COMMAND_QOS,
                                   callback_group=group)
    info_sub = node.create_subscription(Int64, TOPIC, lambda m, info: info_seen.append(info), qos.COMMAND_QOS,
                                        callback_group=group)
    node.create_timer(0.01, lambda: ticks.append(1), clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_ping(request, response):
        calls.append(1)
        response.success = True
        return response

    node.create_service(Trigger, "~/ping", on_ping)
    pub = peer.create_publisher(Int64, TOPIC, qos.COMMAND_QOS)
    client = peer.create_client(Trigger, "/hot_loop_test/ping")
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        _wait_matched(executor, pub, sub)
        while info_sub.get_publisher_count() == 0:
            executor.spin_once(timeout_sec=0.02)
        assert client.wait_for_service(timeout_sec=10.0)
        executor.spin_once(timeout_sec=0.05)
        got.clear(), info_seen.clear()
        n = 200
        for i in range(n):
            pub.publish(Int64(data=i))
        client.call_async(Trigger.Request())  # served by the executor inside the hot loop
        loop = HotLoop(executor, [sub, info_sub], slice_s=0.005)
        done = Future()
        end = time.monotonic() + 10.0
        while (len(got) < n or not calls) and time.monotonic() < end:
            loop.spin_until(done, timeout_s=0.05)
        assert got == list(range(n))  # once each, in order
        assert len(info_seen) == n and all("source_timestamp" in i for i in info_seen)  # (msg, info) callback
        assert loop.hot_messages == 2 * n  # all by the hot path: the claimed group kept the executor off
        assert calls == [1] and ticks, "the executor did not serve the service / the timer"
        assert not group.claimed  # released when spin_until returns
        # the future ends the loop at once
        done.set_result(True)
        t0 = time.monotonic()
        assert loop.spin_until(done, timeout_s=5.0) is True
        assert time.monotonic() - t0 < 1.0
    finally:
        executor.shutdown()
        node.destroy_node()
        peer.destroy_node()


def _idle_loop(context, name: str, slice_s: float):
    """A node with one hot subscription nobody publishes to, its executor and a HotLoop over it."""
    node = rclpy.create_node(name, context=context)
    sub = node.create_subscription(Int64, f"{TOPIC}_{name}", lambda m: None, 10, callback_group=HotCallbackGroup())
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    return node, executor, HotLoop(executor, [sub], slice_s=slice_s)


def test_hot_loop_timeout_and_shutdown(context):
    node, executor, loop = _idle_loop(context, "hot_loop_stop", 0.01)
    t0 = time.monotonic()
    assert loop.spin_until(Future(), timeout_s=0.2) is False
    assert 0.15 < time.monotonic() - t0 < 2.0
    assert loop.waits > 0 and loop.hot_messages == 0
    rclpy.shutdown(context=context)
    with pytest.raises(ExternalShutdownException):
        loop.spin_until(Future(), timeout_s=2.0)
    with pytest.raises(ValueError):
        HotLoop(executor, [])


def test_drain_takes_what_is_pending_without_waiting(context):
    node = rclpy.create_node("drain_test", context=context)
    got = []
    group = HotCallbackGroup()
    sub = node.create_subscription(Int64, TOPIC + "_drain", lambda m: got.append(m.data), qos.COMMAND_QOS,
                                   callback_group=group)
    pub = node.create_publisher(Int64, TOPIC + "_drain", qos.COMMAND_QOS)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        _wait_matched(executor, pub, sub)
        group.claimed = True
        t0 = time.monotonic()
        assert drain(sub) == 0 and time.monotonic() - t0 < 0.05  # nothing pending: returns at once
        for i in range(5):
            pub.publish(Int64(data=i))
        end = time.monotonic() + 5.0
        while len(got) < 5 and time.monotonic() < end:
            drain(sub)
            time.sleep(0.001)
        assert got == [0, 1, 2, 3, 4]
        executor.spin_once(timeout_sec=0.05)  # claimed: the executor does not take them
        assert got == [0, 1, 2, 3, 4]
    finally:
        executor.shutdown()
        node.destroy_node()


def _clock_bytes(t_ns: int) -> bytes:
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return serialize_message(ClockMsg(clock=TimeMsg(sec=sec, nanosec=nsec)))


def test_sim_time_timer_ticks_once_per_period(context):
    node = rclpy.create_node("sim_timer_test", context=context,
                             parameter_overrides=[Parameter("use_sim_time", value=True)])
    try:
        ticks = []
        timer = SimTimeTimer(node, 1_000_000, lambda: ticks.append(node.get_clock().now().nanoseconds))
        assert rclpy_compat.clock_subscription(node) is None  # rclpy's own /clock callback is gone
        ms = 1_000_000
        timer.on_clock(read_clock_ns(_clock_bytes(0)))  # /clock 0, as the subscription delivers it ...
        assert ticks == []  # ... makes the tick due, but it waits for the state of t = 0
        timer.on_state(0)
        assert ticks == [0]
        timer.on_state(ms // 2)  # not yet the next tick
        assert ticks == [0] and node.get_clock().now().nanoseconds == ms // 2
        timer.on_state(1 * ms)  # the state ticks even when its /clock comes after it ...
        timer.on_clock(1 * ms)  # ... which then does not tick again
        timer.on_state(1 * ms)
        assert ticks == [0, 1 * ms]
        timer.on_clock(0 * ms + 1)  # a late /clock of a passed time: ignored
        assert ticks == [0, 1 * ms] and node.get_clock().now().nanoseconds == 1 * ms
        # no states any more: each due tick fires at the next /clock, once per period
        timer.on_clock(2 * ms)
        assert len(ticks) == 2
        timer.on_clock(3 * ms)
        assert ticks[2:] == [3 * ms]  # fired for the 2 ms tick, with the clock at 3 ms
        timer.on_clock(7 * ms + 300)  # late by several periods: the pending tick fires once
        assert len(ticks) == 4
        timer.on_state(7 * ms + 300)  # its state arrives: the 7 ms tick (made due by the clock) runs on it
        assert ticks[4:] == [7 * ms + 300] and timer.ticks == 5
        timer.on_state(7 * ms + 900)
        assert len(ticks) == 5  # same period
        timer.on_clock(0)  # the sim was reset: re-phase; the tick at 0 waits for the state of 0
        assert len(ticks) == 5
        timer.on_state(0)
        assert ticks[-1] == 0 and len(ticks) == 6
        with pytest.raises(ValueError):
            SimTimeTimer(node, 0, lambda: None)
    finally:
        node.destroy_node()


def test_state_clock_sets_the_node_clock_from_state_stamps_at_a_bounded_rate(context):
    node = rclpy.create_node("state_clock_test", context=context,
                             parameter_overrides=[Parameter("use_sim_time", value=True)])
    try:
        clock = StateClock(node, period_s=3600.0)
        assert rclpy_compat.clock_subscription(node) is None  # no /clock subscription at all
        clock.on_state(5_000_000)
        assert node.get_clock().now().nanoseconds == 5_000_000
        clock.on_state(6_000_000)  # within the wall-clock period: not set again
        assert node.get_clock().now().nanoseconds == 5_000_000
        fast = StateClock(node, period_s=0.0)
        fast.on_state(7_000_000)
        fast.on_state(0)  # a reset goes back
        assert node.get_clock().now().nanoseconds == 0
    finally:
        node.destroy_node()


def test_slow_clock_sets_the_node_clock_from_polled_clock_messages(context):
    node = rclpy.create_node("slow_clock_test", context=context,
                             parameter_overrides=[Parameter("use_sim_time", value=True)])
    wall = rclpy.create_node("slow_clock_wall", context=context)
    try:
        assert follow_clock_slowly(wall) is None  # no sim time: nothing to follow
        slow = follow_clock_slowly(node, period_s=3600.0)  # polled by hand here
        assert rclpy_compat.clock_subscription(node) is None  # rclpy's own /clock callback is gone
        pub = node.create_publisher(ClockMsg, topics.CLOCK, qos.CLOCK_QOS)
        for t in (3_000_000, 4_000_000):
            pub.publish(ClockMsg(clock=TimeMsg(sec=0, nanosec=t)))
        end = time.monotonic() + 5.0
        while slow.now_ns != 4_000_000 and time.monotonic() < end:
            time.sleep(0.01)
            slow.poll()
        assert slow.now_ns == 4_000_000 and node.get_clock().now().nanoseconds == 4_000_000  # the newest wins
    finally:
        node.destroy_node()
        wall.destroy_node()


def test_hot_loop_timeout_shorter_than_a_slice_does_not_spin(context):
    """A timeout that ends before the next executor slice returns on time, after a few waits only."""
    node, executor, loop = _idle_loop(context, "hot_loop_short", 10.0)
    try:
        t0 = time.monotonic()
        assert loop.spin_until(Future(), timeout_s=0.05) is False
        assert time.monotonic() - t0 < 1.0 and loop.waits <= 3 and loop.slices == 1
    finally:
        executor.shutdown()
        node.destroy_node()
