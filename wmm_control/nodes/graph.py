"""What the ROS graph says about the stack's topics (fully qualified names): who publishes /clock.

A second /clock publisher is a second sim on the domain (or a replay with --clock): every node reports it as
an ERROR on /diagnostics, and a lockstep sim that finds one before its first step refuses to start. When one of
them is in a namespace, the text says how that stack gets a clock of its own: /clock is global, so a namespaced
stack remaps it on every node (README, "Namespaces, several robots"), as `wmm demo --namespace` does.
"""

from __future__ import annotations

from rclpy.node import Node

from wmm_control import topics

__all__ = ["clock_publishers", "clock_error", "clock_remap_hint"]


def _publishers(node: Node) -> list[tuple[str, str]]:
    """(namespace, name) of the nodes publishing /clock (one entry per publisher), sorted."""
    infos = node.get_publishers_info_by_topic(node.resolve_topic_name(topics.CLOCK))
    return sorted((i.node_namespace or "/", i.node_name) for i in infos)


def clock_publishers(node: Node) -> list[str]:
    """Fully qualified names of the nodes publishing /clock (one entry per publisher)."""
    return sorted(f"{ns.rstrip('/')}/{name}" for ns, name in _publishers(node))


def clock_remap_hint(namespaces: list[str]) -> str:
    """'' when every /clock publisher is in the root namespace, else how each namespaced stack takes a clock of
    its own (the remap the README's namespaces section teaches)."""
    named = sorted({ns.rstrip("/") for ns in namespaces if ns.rstrip("/")})
    if not named:
        return ""
    how = "; ".join(f"`--ros-args -r __ns:={ns} -r /clock:={ns}/clock` on every node of {ns}" for ns in named)
    demo = " ".join(f"`wmm demo --namespace {ns.lstrip('/')}`" for ns in named)
    return (f"; /clock is global: a namespaced stack remaps it to its own, {how} (what {demo} does)")


def clock_error(node: Node) -> str:
    """'' when at most one node publishes /clock, else the ERROR text naming them (two sims share a name), with
    the remap for a publisher in a namespace (:func:`clock_remap_hint`). Cheap in the normal case (a count from
    the graph cache; the names only when there are two or more)."""
    if node.count_publishers(node.resolve_topic_name(topics.CLOCK)) <= 1:
        return ""
    pubs = _publishers(node)
    if len(pubs) <= 1:
        return ""
    names = sorted(f"{ns.rstrip('/')}/{name}" for ns, name in pubs)
    return (f"{len(pubs)} publishers of /clock ({', '.join(names)}): more than one sim on this domain"
            + clock_remap_hint([ns for ns, _ in pubs]))
