"""`wmm replay BAG`: play a bag onto DDS with its types, offered QoS and timing (optionally /clock).

Before the first message it waits until every topic it publishes (or those of ``--wait-for``) has its
subscribers DDS-matched, then lets discovery settle as the sim does; after ``--wait-timeout`` it names the
topics without a subscriber in one line and plays anyway. ``--no-wait`` starts at once. A subscriber that falls
behind holds it back (flow control: a message never overwrites one not yet acknowledged), and the summary says
so. At the end it waits until the subscribers acknowledged every message; acknowledgements that do not come
within ``--ack-timeout`` are one line and exit 1. SIGINT / SIGTERM stop it cleanly: no more messages, the
acknowledgement wait, the one-line summary, exit 0; a second signal ends it at once.
"""

from __future__ import annotations

import argparse
import os
import sys

from wmm_control.bag.flow import ACK_TIMEOUT_S
from wmm_control.nodes import exits

__all__ = ["add_arguments", "main", "WAIT_TIMEOUT_S"]

WAIT_TIMEOUT_S = 30.0  # [s, wall] default of --wait-timeout


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of `wmm replay`."""
    p.add_argument("bag", help="bag folder (with metadata.yaml)")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1 = the bag's timing)")
    p.add_argument("--loop", action="store_true", help="play again and again until Ctrl-C / SIGTERM")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics (default: all)")
    p.add_argument("--clock", action="store_true",
                   help="publish /clock from bag time (instead of the bag's own /clock)")
    wait = p.add_mutually_exclusive_group()
    wait.add_argument("--wait-for", action="append", metavar="TOPIC",
                      help="before playing, wait for a subscriber on this topic (repeatable; default: on every "
                           "topic played)")
    wait.add_argument("--no-wait", action="store_true", help="start at once, subscribers or not")
    p.add_argument("--wait-timeout", type=float, default=WAIT_TIMEOUT_S, metavar="S",
                   help=f"wait at most S wall seconds for the subscribers, then play anyway (default "
                        f"{WAIT_TIMEOUT_S:g}; inf = no limit)")
    p.add_argument("--wait-subscribers", type=float, dest="wait_timeout", metavar="S", help=argparse.SUPPRESS)
    p.add_argument("--delay", type=float, default=0.0, metavar="S",
                   help="wall seconds to wait after that, before the first message (default 0)")
    p.add_argument("--ack-timeout", type=float, default=ACK_TIMEOUT_S, metavar="S",
                   help=f"give up on a subscriber that acknowledges nothing for S wall seconds (default "
                        f"{ACK_TIMEOUT_S:g}; then one line, exit 1)")


def main(args: argparse.Namespace) -> int:
    """Play the bag; prints what was published and how close to schedule. Exit 0, also when stopped by
    SIGINT / SIGTERM; 1 when a subscriber did not acknowledge every message (one line); 2: a bad bag or option,
    one line."""
    exits.install(second_ends=True)  # before the imports: a signal during them ends cleanly too
    try:
        return _replay(args)
    finally:
        exits.ignore()  # the process is ending: no signal can turn the exit into a kill now


def _replay(args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from wmm_control.bag.errors import BagError
    from wmm_control.bag.player import Player
    from wmm_control.bag.recorded_topics import REPLAY_NODE

    if not args.delay >= 0:
        raise BagError(f"--delay: expected >= 0 s, got {args.delay}")
    if not args.wait_timeout > 0:
        raise BagError(f"--wait-timeout: expected > 0 s (or --no-wait), got {args.wait_timeout}")
    if not args.ack_timeout > 0:
        raise BagError(f"--ack-timeout: expected > 0 s, got {args.ack_timeout}")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    # rclpy's own handlers would shut the context down under publish() (RCLError): exits decides instead
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(REPLAY_NODE, enable_rosout=False)  # no log lines of its own among the bag's
    player = None
    try:
        player = Player(node, args.bag, topics=args.topics, rate=args.rate, clock=args.clock)
        if not args.no_wait:
            _wait(player, args)
        if args.delay > 0:
            _sleep(args.delay)
        if exits.requested():
            print(f"wmm replay: stopped by {exits.received().name} before playing: published 0 messages")
            return 0
        stats = player.play(loop=args.loop, stop=exits.requested, ack_timeout_s=args.ack_timeout)
        unacked = sorted(set(player.flush(args.ack_timeout)) | set(stats.stalled))
        stopped = f"stopped by {exits.received().name}: " if exits.requested() else ""
        acked = "" if unacked else ", every message acknowledged"
        print(f"wmm replay: {stopped}{stats.summary()}{acked}")
        if unacked:
            print(f"wmm replay: not every message acknowledged on {', '.join(unacked)}: a subscriber acknowledged "
                  f"nothing for {args.ack_timeout:g} s (stuck or gone), it may have lost messages", file=sys.stderr)
            return 1
        return 0
    finally:
        if player is not None:
            player.close()
        node.destroy_node()
        rclpy.try_shutdown()


def _wait(player, args: argparse.Namespace) -> None:
    """Hold the start until the subscribers are matched (one line while waiting, one on the timeout)."""
    topics = args.wait_for or None
    missing = player.unmatched(topics)
    if missing:
        limit = "" if args.wait_timeout == float("inf") else f" (at most {args.wait_timeout:g} s; --no-wait: start at once)"
        print(f"wmm replay: waiting for subscribers on {', '.join(missing)}{limit}", file=sys.stderr)
    missing = player.wait_for_subscribers(topics=topics, timeout_s=args.wait_timeout, stop=exits.requested)
    if missing and not exits.requested():
        print(f"wmm replay: no subscriber after {args.wait_timeout:g} s on {', '.join(missing)}: playing anyway",
              file=sys.stderr)


def _sleep(seconds: float) -> None:
    """Sleep, ended early by a stop request (SIGINT / SIGTERM)."""
    import time

    end = time.monotonic() + seconds
    while not exits.requested() and time.monotonic() < end:
        time.sleep(min(0.05, max(end - time.monotonic(), 0.0)))
