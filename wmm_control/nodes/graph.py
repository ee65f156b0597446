"""What the ROS graph says about the stack's topics (fully qualified names): who publishes /clock.

A second /clock publisher is a second sim on the domain (or a replay with --clock): every node reports it as
an ERROR on /diagnostics, and a lockstep sim that finds one before its first step refuses to start.
"""

from __future__ import annotations

from rclpy.node import Node

from wmm_control import topics

__all__ = ["clock_publishers", "clock_error"]


def clock_publishers(node: Node) -> list[str]:
    """Fully qualified names of the nodes publishing /clock (one entry per publisher)."""
    infos = node.get_publishers_info_by_topic(node.resolve_topic_name(topics.CLOCK))
    return sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos)


def clock_error(node: Node) -> str:
    """'' when at most one node publishes /clock, else the ERROR text naming them (two sims share a name).
    Cheap in the normal case (a count from the graph cache; the names only when there are two or more)."""
    if node.count_publishers(node.resolve_topic_name(topics.CLOCK)) <= 1:
        return ""
    pubs = clock_publishers(node)
    if len(pubs) <= 1:
        return ""
    return f"{len(pubs)} publishers of /clock ({', '.join(pubs)}): more than one sim on this domain"
