"""Play a bag back onto DDS: original types, offered QoS and relative timing (scaled by ``rate``).

Messages are published as the serialized bytes stored in the bag (no decode). Each message is sent at
wall time ``t0 + (t_msg − t_first) / rate`` (absolute targets: errors do not accumulate); with
``clock=True`` a rosgraph_msgs/Clock carrying the bag time is published before the first message of every
new bag time (and the bag's own /clock is not replayed, so there is one clock).
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rclpy.duration import Duration
from rclpy.node import Node
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError

from wmm_control.bag.errors import BagError
from wmm_control.bag.ros import message_class, qos_to_rclpy
from wmm_control.bag.topics import CLOCK, DEFAULT_TOPICS

__all__ = ["Player", "ReplayStats"]


@dataclass
class ReplayStats:
    """What a replay did, and how close to the bag's timing."""

    published: dict[str, int] = field(default_factory=dict)
    bag_span_s: float = 0.0
    wall_s: float = 0.0
    rate: float = 1.0
    late_us: list[float] = field(default_factory=list)  # publish time − target, per message [µs]

    def summary(self) -> str:
        """One paragraph for the terminal."""
        n = sum(self.published.values())
        lat = np.asarray(self.late_us) if self.late_us else np.zeros(1)
        expect = self.bag_span_s / self.rate
        return (f"published {n} messages on {len(self.published)} topics in {self.wall_s:.3f} s wall "
                f"(bag span {self.bag_span_s:.3f} s at rate {self.rate:g} → {expect:.3f} s); "
                f"lateness vs schedule: median {np.median(lat):.0f} µs, p99 {np.percentile(lat, 99):.0f} µs, "
                f"max {np.max(lat):.0f} µs")


class Player:
    """Publishers for a bag's topics on ``node``; :meth:`play` sends the messages on schedule.

    Parameters
    ----------
    node:
        The rclpy node that owns the publishers.
    bag:
        The bag folder.
    topics:
        Topics to play (None or empty = all).
    rate:
        Speed factor (2 = twice as fast).
    clock:
        Publish /clock from bag time.
    """

    def __init__(self, node: Node, bag: str | Path, *, topics: list[str] | None = None, rate: float = 1.0,
                 clock: bool = False) -> None:
        if not rate > 0:
            raise BagError(f"--rate: expected > 0, got {rate}")
        self.node, self.path, self.rate, self.clock = node, Path(bag), float(rate), clock
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except (ReaderError, FileNotFoundError, OSError) as err:
            raise BagError(f"{bag}: cannot open the bag ({err})") from err
        conns = self._reader.connections
        known = {c.topic for c in conns}
        if topics:
            unknown = sorted(set(topics) - known)
            if unknown:
                raise BagError(f"{bag}: no topic {', '.join(unknown)} in the bag (it has {', '.join(sorted(known))})")
            conns = [c for c in conns if c.topic in topics]
        if clock:
            conns = [c for c in conns if c.topic != CLOCK]
        self.connections = conns
        self.publishers = {}
        for c in conns:
            offered = c.ext.offered_qos_profiles
            spec = DEFAULT_TOPICS.get(c.topic)
            qos = qos_to_rclpy(offered[0] if offered else spec.qos) if (offered or spec) else 10
            self.publishers[c.id] = (c.topic, node.create_publisher(message_class(c.msgtype), c.topic, qos))
        self._clock_pub = None
        if clock:
            from rosgraph_msgs.msg import Clock

            self._clock_pub = node.create_publisher(Clock, CLOCK, 10)

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Wait until every publisher has a matched subscription (at most ``timeout_s`` wall seconds)."""
        pubs = [p for _, p in self.publishers.values()] + ([self._clock_pub] if self._clock_pub else [])
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if all(p.get_subscription_count() > 0 for p in pubs):
                return True
            time.sleep(0.02)
        return False

    def play(self, *, loop: bool = False, stop=lambda: False) -> ReplayStats:
        """Publish the bag (again and again with ``loop``) until done or ``stop()`` is true."""
        stats = ReplayStats(rate=self.rate, published={t: 0 for t, _ in self.publishers.values()})
        clock_buf = bytearray(b"\x00\x01\x00\x00" + bytes(8))
        wall0 = time.perf_counter()
        first = None
        last_clock = None
        offset = 0.0  # wall seconds of the passes already played (loop)
        while True:
            t_last = None
            for conn, t_ns, data in self._reader.messages(connections=self.connections):
                if stop():
                    stats.wall_s = time.perf_counter() - wall0
                    return stats
                if first is None:
                    first = t_ns
                target = wall0 + offset + (t_ns - first) * 1e-9 / self.rate
                now = time.perf_counter()
                if target - now > 2e-4:
                    time.sleep(target - now)
                if self._clock_pub is not None and t_ns != last_clock:
                    struct.pack_into("<iI", clock_buf, 4, *divmod(t_ns, 1_000_000_000))
                    self._clock_pub.publish(bytes(clock_buf))
                    last_clock = t_ns
                topic, pub = self.publishers[conn.id]
                pub.publish(bytes(data))
                stats.late_us.append((time.perf_counter() - target) * 1e6)
                stats.published[topic] += 1
                t_last = t_ns
            if t_last is not None:
                stats.bag_span_s = max(stats.bag_span_s, (t_last - first) * 1e-9)
            if not loop or t_last is None:
                break
            offset = time.perf_counter() - wall0 + 1e-3  # the next pass starts now
            first = None
        stats.wall_s = time.perf_counter() - wall0
        return stats

    def flush(self, timeout_s: float = 2.0) -> None:
        """Wait until reliable subscribers acknowledged what was sent (before the process exits)."""
        for _, pub in self.publishers.values():
            pub.wait_for_all_acked(Duration(seconds=timeout_s))

    def close(self) -> None:
        """Close the bag."""
        self._reader.close()
