"""`wmm replay BAG`: play a bag onto DDS with its types, offered QoS and timing (optionally /clock)."""

from __future__ import annotations

import argparse
import os

__all__ = ["add_arguments", "main"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of `wmm replay`."""
    p.add_argument("bag", help="bag folder (with metadata.yaml)")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1 = the bag's timing)")
    p.add_argument("--loop", action="store_true", help="play again and again until Ctrl-C")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics (default: all)")
    p.add_argument("--clock", action="store_true",
                   help="publish /clock from bag time (instead of the bag's own /clock)")
    p.add_argument("--delay", type=float, default=0.5, help="wall seconds to let DDS discovery settle first")
    p.add_argument("--wait-subscribers", type=float, default=0.0, metavar="S",
                   help="wait up to S wall seconds until every topic has a subscriber")


def main(args: argparse.Namespace) -> int:
    """Play the bag; prints what was published and how close to schedule."""
    import time

    import rclpy
    from rclpy.executors import ExternalShutdownException

    from wmm_control.bag.replay import Player

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init()
    node = rclpy.create_node("wmm_replay")
    player = None
    try:
        player = Player(node, args.bag, topics=args.topics, rate=args.rate, clock=args.clock)
        if args.wait_subscribers > 0 and not player.wait_for_subscribers(args.wait_subscribers):
            print(f"wmm replay: not every topic has a subscriber after {args.wait_subscribers} s: playing anyway")
        time.sleep(max(0.0, args.delay))
        try:
            stats = player.play(loop=args.loop)
        except (KeyboardInterrupt, ExternalShutdownException):
            print("wmm replay: interrupted")
            return 130
        player.flush()
        print(stats.summary())
        return 0
    finally:
        if player is not None:
            player.close()
        node.destroy_node()
        rclpy.try_shutdown()
