"""Play a bag back onto DDS: original types, offered QoS and relative timing (scaled by ``rate``).

Messages are published as the serialized bytes stored in the bag (no decode). Each message is sent at
wall time ``t0 + (t_msg − t_first) / rate`` (absolute targets: errors do not accumulate); with
``clock=True`` a rosgraph_msgs/Clock carrying the bag time is published before the first message of every
new bag time (and the bag's own /clock is not replayed, so there is one clock).

Nothing is lost to a subscriber that is there and keeps what it has not taken (RELIABLE, KEEP_ALL or deep
enough): :meth:`Player.wait_for_subscribers` holds the start until the publishers are DDS-matched (as the
lockstep sim waits for the recorder), the publishers are RELIABLE and keep a whole pass of their topic
(:func:`replay_depth`), a publication never overwrites a sample not yet acknowledged (flow control,
:mod:`wmm_control.bag.flow`: a slow subscriber slows the replay down, and the time it held it back shifts the
schedule and is reported), and :meth:`Player.flush` waits for the acknowledgements before the process ends.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
from rclpy.duration import Duration
from rclpy.node import Node
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError

from wmm_control.bag.errors import BagError
from wmm_control.bag.flow import ACK_TIMEOUT_S, AckGate
from wmm_control.bag.integrity import repair_hint
from wmm_control.bag.reader import open_bag
from wmm_control.bag.ros import message_class, qos_to_rclpy
from wmm_control.bag.recorded_topics import DEFAULT_TOPICS
from wmm_control.errors import one_line
from wmm_control.protocol import START_SETTLE_S
from wmm_control.topics import CLOCK_ABS
from wmm_control.wire.clock import ClockWriter

__all__ = ["Player", "ReplayStats", "replay_depth", "REPLAY_MAX_DEPTH", "LATENESS_WINDOW"]

# KEEP_LAST depth (and flow-control window) of a replay publisher at most: half of what a KEEP_ALL reader holds
# (Fast DDS: 5,000), so one with a backlog is not sent more than it can keep (docs/ros_interface.md, "Replay")
REPLAY_MAX_DEPTH = 2_500
LATENESS_WINDOW = 1_000_000  # lateness samples kept for the summary (the newest: bounded memory with --loop)
SLOW_FRACTION = 0.9  # the summary names the rate replayed at when below this fraction of the requested one
SLEEP_SLICE_S = 0.1  # [s, wall] longest sleep between two stop checks (a bag may have long gaps)
WAIT_POLL_S = 0.02  # [s, wall] how often the subscriber wait looks at the matches


def replay_depth(msgcount: int) -> int:
    """KEEP_LAST depth of a replay publisher whose depth the bag does not know: the topic's message count in
    the bag (at most :data:`REPLAY_MAX_DEPTH`), so that a whole pass of a short bag fits in the writer's history
    (flow control never waits in it); a longer topic waits for the acknowledgements every depth messages.
    (Discovery does not carry the history: rosbag2 records depth 0, "unknown"; docs/ros_interface.md has what
    the former depth 10 lost.)"""
    return max(1, min(msgcount, REPLAY_MAX_DEPTH))


@dataclass
class ReplayStats:
    """What a replay did, and how close to the bag's timing."""

    published: dict[str, int] = field(default_factory=dict)
    bag_span_s: float = 0.0
    wall_s: float = 0.0
    rate: float = 1.0
    passes: int = 0  # complete passes through the bag
    played_s: float = 0.0  # bag time played, all passes together [s]
    held_s: float = 0.0  # [s, wall] waited for acknowledgements before publishing (flow control): shifts the schedule
    stalled: list[str] = field(default_factory=list)  # topics whose acknowledgements never came (ACK_TIMEOUT_S)
    late_us: deque = field(default_factory=lambda: deque(maxlen=LATENESS_WINDOW))  # publish − target [µs]

    @property
    def achieved(self) -> float:
        """The rate replayed at: bag seconds played per wall second (the requested ``rate`` when on schedule)."""
        return self.played_s / self.wall_s if self.wall_s > 0 and self.played_s > 0 else self.rate

    def summary(self) -> str:
        """One line for the terminal (lateness is against the schedule as flow control shifted it)."""
        n = sum(self.published.values())
        lat = np.asarray(self.late_us) if self.late_us else np.zeros(1)
        expect = self.bag_span_s / self.rate
        passes = f" ({self.passes} passes)" if self.passes > 1 else ""
        held = ""
        if self.held_s > 0:
            held = (f"; replayed at {self.achieved / self.rate:.2f}× of the requested rate {self.rate:g}: subscribers "
                    f"held it back {self.held_s:.3f} s (flow control)")
        elif self.achieved < SLOW_FRACTION * self.rate:
            held = (f"; replayed at {self.achieved / self.rate:.2f}× of the requested rate {self.rate:g}: the "
                    "publishing fell behind (a busy machine)")
        return (f"published {n} messages on {len(self.published)} topics in {self.wall_s:.3f} s wall{passes} "
                f"(bag span {self.bag_span_s:.3f} s at rate {self.rate:g} → {expect:.3f} s){held}; "
                f"lateness vs schedule: median {np.median(lat):.0f} µs, p99 {np.percentile(lat, 99):.0f} µs, "
                f"max {np.max(lat):.0f} µs")


def _never() -> bool:
    return False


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
        open_bag(self.path)  # metadata.yaml read bounded, the MCAP CRCs checked: nothing published from a bad bag
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except (ReaderError, FileNotFoundError, OSError) as err:
            raise BagError(f"{bag}: cannot open the bag ({one_line(err)}): try {repair_hint(self.path)}") from err
        conns = self._reader.connections
        known = {c.topic for c in conns}
        if topics:
            unknown = sorted(set(topics) - known)
            if unknown:
                raise BagError(f"{bag}: no topic {', '.join(unknown)} in the bag (it has {', '.join(sorted(known))})")
            conns = [c for c in conns if c.topic in topics]
        if clock:
            conns = [c for c in conns if c.topic != CLOCK_ABS]
        self.connections = conns
        self.publishers = {}
        for c in conns:
            offered = c.ext.offered_qos_profiles
            spec = DEFAULT_TOPICS.get(c.topic)
            recorded = offered[0] if offered else (spec.qos if spec else None)
            depth = replay_depth(c.msgcount)
            qos = qos_to_rclpy(recorded, default_depth=depth) if recorded is not None else depth
            self.publishers[c.id] = (c.topic, node.create_publisher(message_class(c.msgtype), c.topic, qos))
        self._clock_pub = None
        if clock:
            from rosgraph_msgs.msg import Clock

            self._clock_pub = node.create_publisher(Clock, CLOCK_ABS, replay_depth(self._reader.message_count))
        self._gates = {pub: AckGate(pub, min(pub.qos_profile.depth, REPLAY_MAX_DEPTH))
                       for pubs in self._by_topic().values() for pub in pubs}

    def _by_topic(self) -> dict[str, list]:
        """Every publisher of this replay by topic (/clock with ``clock``)."""
        pubs: dict[str, list] = {}
        for topic, pub in self.publishers.values():
            pubs.setdefault(topic, []).append(pub)
        if self._clock_pub is not None:
            pubs.setdefault(CLOCK_ABS, []).append(self._clock_pub)
        return pubs

    @property
    def topics(self) -> list[str]:
        """The topics this replay publishes, sorted."""
        return sorted(self._by_topic())

    def unmatched(self, topics: Iterable[str] | None = None) -> list[str]:
        """Of ``topics`` (None = all), those not ready yet: no subscription on the graph, or a publisher not
        yet DDS-matched to every subscription the graph lists (as the sim's start condition)."""
        pubs = self._by_topic()
        want = self.topics if topics is None else list(topics)
        unknown = sorted(set(want) - set(pubs))
        if unknown:
            raise BagError(f"--wait-for: {', '.join(unknown)} is not a topic of this replay "
                           f"(it publishes {', '.join(sorted(pubs))})")
        missing = []
        for topic in want:
            listed = self.node.count_subscribers(topic)
            if listed == 0 or any(p.get_subscription_count() < listed for p in pubs[topic]):
                missing.append(topic)
        return missing

    def wait_for_subscribers(self, *, topics: Iterable[str] | None = None, timeout_s: float,
                             settle_s: float | None = None, stop: Callable[[], bool] = _never) -> list[str]:
        """Wait until every topic of ``topics`` (None = all) has its subscribers DDS-matched and this has held
        for ``settle_s`` (default: protocol's ``START_SETTLE_S``, as the sim's start: matching is asymmetric, the
        subscription's side may not have matched the writer yet), at most ``timeout_s`` wall seconds or until ``stop()``.

        Returns the topics still without a matched subscriber ([] = ready).
        """
        if settle_s is None:
            settle_s = START_SETTLE_S
        want = self.topics if topics is None else sorted(set(topics))
        t_end = time.monotonic() + timeout_s
        ready_since = None
        missing = self.unmatched(want)
        while not stop():
            now = time.monotonic()
            if missing:
                ready_since = None
            else:
                ready_since = ready_since or now
                if now - ready_since >= settle_s:
                    return []
            if now >= t_end:
                return missing
            time.sleep(WAIT_POLL_S)
            missing = self.unmatched(want)
        return missing

    def play(self, *, loop: bool = False, stop: Callable[[], bool] = _never,
             ack_timeout_s: float = ACK_TIMEOUT_S) -> ReplayStats:
        """Publish the bag (again and again with ``loop``) until done or ``stop()`` is true (checked before
        every message and at least every :data:`SLEEP_SLICE_S` while waiting for the next one).

        Flow control: before a publication that could overwrite an unacknowledged sample it waits for the
        acknowledgements (at most ``ack_timeout_s`` per wait; then that topic is ``stalled`` and no longer held
        back); the time waited shifts the rest of the schedule (``stats.held_s``)."""
        stats = ReplayStats(rate=self.rate, published={t: 0 for t, _ in self.publishers.values()})
        clock = ClockWriter()
        wall0 = time.perf_counter()
        last_clock = None
        base = wall0  # wall time of the pass's first message, moved on by the waits for acknowledgements
        while True:
            first = t_last = None
            for conn, t_ns, data in self._reader.messages(connections=self.connections):
                if first is None:
                    first = t_ns
                target = base + (t_ns - first) * 1e-9 / self.rate
                while not stop():
                    left = target - time.perf_counter()  # (read once: a second read could be past the target)
                    if left <= 2e-4:
                        break
                    time.sleep(min(left, SLEEP_SLICE_S))
                if stop():
                    break
                if self._clock_pub is not None and t_ns != last_clock:
                    sent, held = self._send(self._clock_pub, clock.encode(t_ns), ack_timeout_s, stop)
                    base, target, stats.held_s = base + held, target + held, stats.held_s + held
                    if not sent:
                        break
                    last_clock = t_ns
                topic, pub = self.publishers[conn.id]
                sent, held = self._send(pub, bytes(data), ack_timeout_s, stop)
                base, target, stats.held_s = base + held, target + held, stats.held_s + held
                if not sent:
                    break
                stats.late_us.append((time.perf_counter() - target) * 1e6)
                stats.published[topic] += 1
                t_last = t_ns
            else:  # the pass ran to its end
                if t_last is not None:
                    stats.passes += 1
            if t_last is not None:
                stats.bag_span_s = max(stats.bag_span_s, (t_last - first) * 1e-9)
                stats.played_s += (t_last - first) * 1e-9
            if not loop or t_last is None or stop():
                break
            base = time.perf_counter() + 1e-3  # the next pass starts now
        stats.wall_s = time.perf_counter() - wall0
        stats.stalled = sorted({topic for topic, pubs in self._by_topic().items()
                                for pub in pubs if self._gates[pub].stalled})
        return stats

    def _send(self, pub, data: bytes, ack_timeout_s: float, stop: Callable[[], bool]) -> tuple[bool, float]:
        """Publish ``data`` once flow control admits it; returns (published: not when ``stop()`` came while it
        waited, the wall seconds waited for acknowledgements)."""
        gate = self._gates[pub]
        admitted, held = gate.admit(ack_timeout_s, stop)
        if not admitted:
            return False, held
        pub.publish(data)
        gate.sent()
        return True, held

    def flush(self, timeout_s: float = ACK_TIMEOUT_S) -> list[str]:
        """Wait until the reliable subscribers acknowledged what was sent (before the process exits): at most
        ``timeout_s`` wall seconds without any publisher becoming fully acknowledged (a slow subscriber may
        take long, a stuck one is given up).
        Returns the topics with samples still unacknowledged."""
        t_end = time.monotonic() + timeout_s
        pending = []
        for topic, pubs in sorted(self._by_topic().items()):
            for pub in pubs:
                left = max(0.0, t_end - time.monotonic())
                if pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                    t_end = time.monotonic() + timeout_s  # progress: the next publisher gets the whole time
                else:
                    pending.append(topic)
                    break
        return pending

    def close(self) -> None:
        """Close the bag."""
        self._reader.close()
