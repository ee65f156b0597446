"""Tests go through public APIs (issue 23, item 9): no file under test/ calls an ``_on_*`` method of another object
(a node's callbacks: drive the core, or publish over DDS), assigns to a private attribute of another object (a
swapped ``_cmd_pub``, a forged ``_state_wall``), or calls another object's private method — except where the
allow-list below says why. An ``ast`` scan, shown to catch what it is for on a snippet."""

from __future__ import annotations

import ast
from pathlib import Path

TEST_DIR = Path(__file__).resolve().parent
OWN = {"self", "cls"}  # a class's own private names are its business

# (file, private name) → why it is still used. The recorder (wmm_control/bag's recorder node) is rewritten in a
# later issue; its subscription set-up and end-of-run check have no public seam yet.
ALLOWED = {
    ("test_bag_complete.py", "_subscribe"): "recorder: rewritten later; subscribes a topic late, as on discovery",
    ("test_bag_complete.py", "_check_end"): "recorder: rewritten later; runs its end-of-run check without a timer",
    ("test_bag_recorder.py", "_subscribe"): "recorder: rewritten later; subscribes a topic late, as on discovery",
    ("test_protocol_nodes.py", "_subscribe"): "recorder: rewritten later; subscribes a topic late, as on discovery",
    ("test_mujoco_types.py", "_readout"): "a plant, not a node: its readout checked against finite differences",
}


def _foreign(node: ast.AST) -> bool:
    """An attribute of something other than ``self``/``cls``, with a private (not dunder) name."""
    return (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
            and not (isinstance(node.value, ast.Name) and node.value.id in OWN))


def violations(source: str) -> list[tuple[int, str, str]]:
    """(line, private name, what) of every use of another object's private names in ``source``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if _foreign(node) and node.attr.startswith("_on_"):
            found.append((node.lineno, node.attr, f"uses a callback: {ast.unparse(node)}"))
        elif isinstance(node, ast.Call) and _foreign(node.func) and not node.func.attr.startswith("_on_"):
            found.append((node.lineno, node.func.attr, f"calls a private method: {ast.unparse(node.func)}"))
        if isinstance(node, (ast.Assign, ast.AugAssign, ast.AnnAssign)):
            for target in node.targets if isinstance(node, ast.Assign) else [node.target]:
                for t in ast.walk(target):
                    if _foreign(t) and isinstance(t.ctx, ast.Store):
                        found.append((node.lineno, t.attr, f"assigns a private attribute: {ast.unparse(t)}"))
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "setattr"
                and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant)
                and str(node.args[1].value).startswith("_")):
            found.append((node.lineno, str(node.args[1].value), f"assigns a private attribute: {ast.unparse(node)}"))
    return sorted(set(found))


def test_the_scanner_catches_private_access():
    bad = ("node._on_joint_command(b'', None)\n"
           "node._cmd_pub = Capture()\n"
           "node._pub, sim._lock = 1, 2\n"
           "cb = sim._on_step_timer\n"
           "setattr(node, '_state_wall', 0.0)\n"
           "node.stepper._advance(tau)\n")
    got = [(line, name) for line, name, _ in violations(bad)]
    assert got == [(1, "_on_joint_command"), (2, "_cmd_pub"), (3, "_lock"), (3, "_pub"), (4, "_on_step_timer"),
                   (5, "_state_wall"), (6, "_advance")]
    good = ("class A:\n"
            "    def __init__(self):\n"
            "        self._pub = None\n"
            "        self._on_msg(1)\n"
            "    def _on_msg(self, m):\n"
            "        self.node.create_subscription(T, 't', self._on_msg, 10)\n"
            "node.stepper.on_joint_command(b'', None)\n"
            "node.loop.pending_ns = None\n"
            "x.__class__.__name__\n")
    assert violations(good) == []


def test_no_test_drives_a_node_through_its_private_names():
    found, used = [], set()
    for path in sorted(TEST_DIR.rglob("*.py")):
        for line, name, what in violations(path.read_text()):
            key = (path.name, name)
            if key in ALLOWED:
                used.add(key)
            else:
                found.append(f"{path.relative_to(TEST_DIR)}:{line}: {what}")
    assert not found, "tests must go through public APIs:\n" + "\n".join(found)
    assert used == set(ALLOWED), f"allow-list entries no longer needed: {sorted(set(ALLOWED) - used)}"
