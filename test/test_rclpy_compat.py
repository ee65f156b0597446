"""The rclpy compatibility module: each of its functions on a real rclpy node (the canary: a new rclpy that
changes a private name fails here first), its version check for the running and for a faked rclpy, a scan that
fails on a private rclpy name anywhere else in the project, and ``use_sim_time`` read-only on every node of ours
as a parameter client sees it."""

from __future__ import annotations

import ast
import importlib
import importlib.metadata
import logging
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import rclpy
from rclpy.callback_groups import CallbackGroup
from rclpy.clock import Clock, ROSClock
from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.guard_condition import GuardCondition
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.publisher import Publisher
from rclpy.service import Service
from rclpy.client import Client
from rclpy.subscription import Subscription
from rclpy.time_source import TimeSource
from rclpy.timer import Timer
from std_msgs.msg import Int64
from std_srvs.srv import Trigger

from wmm_control.errors import RclpyCompatError
from wmm_control.nodes import rclpy_compat
from wmm_control.nodes.ros_params import to_overrides
from wmm_control.scenario import load_scenario

pytestmark = pytest.mark.timeout(120)

ROOT = Path(__file__).resolve().parents[1]
COMPAT = ROOT / "wmm_control" / "nodes" / "rclpy_compat.py"
CONFIG = "config/paper_fig5_9.yaml"


# -- the canary: every function on a real node ----------------------------------------------------------------
def _node(context, name, **overrides):
    return rclpy.create_node(name, context=context,
                             parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])


def test_sim_time_functions_on_a_real_node(context):
    sim, wall = _node(context, "compat_sim_time", use_sim_time=True), _node(context, "compat_wall_time")
    try:
        assert rclpy_compat.sim_time_active(sim) and not rclpy_compat.sim_time_active(wall)
        sub = rclpy_compat.clock_subscription(sim)
        assert isinstance(sub, Subscription) and sub.topic_name == "/clock" and sub in sim.subscriptions
        assert rclpy_compat.clock_subscription(wall) is None
        rclpy_compat.drop_clock_subscription(sim)
        assert rclpy_compat.clock_subscription(sim) is None and sub not in sim.subscriptions
        rclpy_compat.drop_clock_subscription(sim)  # twice: nothing left to drop
        assert rclpy_compat.sim_time_active(sim)  # still on sim time, now set by the caller
        set_time = rclpy_compat.sim_time_setter(sim)
        set_time(5_000_001)
        assert sim.get_clock().now().nanoseconds == 5_000_001
        set_time(0)  # back (a reset)
        assert sim.get_clock().now().nanoseconds == 0
    finally:
        sim.destroy_node()
        wall.destroy_node()


def test_parameter_functions_on_a_real_node(context):
    node = _node(context, "compat_params", use_sim_time=True, not_declared=3)
    try:
        given = rclpy_compat.parameter_overrides(node)
        assert set(given) == {"use_sim_time", "not_declared"} and given["not_declared"].value == 3
        with pytest.raises(TypeError):
            given["x"] = Parameter("x", value=1)  # a view: the node's overrides cannot be changed through it
        assert not node.describe_parameter("use_sim_time").read_only  # as rclpy declares it
        rclpy_compat.mark_use_sim_time_read_only(node)
        rclpy_compat.mark_use_sim_time_read_only(node)  # idempotent
        assert node.describe_parameter("use_sim_time").read_only and node.get_parameter("use_sim_time").value
        (res,) = node.set_parameters([Parameter("use_sim_time", value=False)])
        assert not res.successful and "read-only" in res.reason and rclpy_compat.sim_time_active(node)
    finally:
        node.destroy_node()


def test_take_and_wait_functions_on_a_real_node(context):
    node = _node(context, "compat_take")
    try:
        plain = node.create_subscription(Int64, "compat_topic", lambda msg: None, 10, raw=True)
        with_info = node.create_subscription(Int64, "compat_topic", lambda msg, info: None, 10, raw=True)
        assert not rclpy_compat.delivers_message_info(plain) and rclpy_compat.delivers_message_info(with_info)
        wait = rclpy_compat.subscription_waiter([plain], context)
        take = rclpy_compat.message_taker(plain)
        start = time.monotonic()
        with plain.handle:
            wait(-1)  # clipped at 0: returns at once
            wait(50_000_000)  # nothing published: returns after the timeout
            assert take(Int64, True) is None
            assert time.monotonic() - start >= 0.04
            pub = node.create_publisher(Int64, "compat_topic", 10)
            deadline = time.monotonic() + 5.0
            while pub.get_subscription_count() < 2 and time.monotonic() < deadline:
                time.sleep(0.01)
            pub.publish(Int64(data=7))
            start = time.monotonic()
            wait(5_000_000_000)
            assert time.monotonic() - start < 4.0  # woken by the message, not the timeout
            msg, info = take(Int64, True)
            assert isinstance(msg, bytes) and "publication_sequence_number" in info
            assert take(Int64, True) is None
    finally:
        node.destroy_node()


def test_rcl_error_is_the_one_rclpy_raises():
    from rclpy.action.server import RCLError as actions_rcl_error  # rclpy's own alias of the C layer's error

    assert rclpy_compat.RCLError is actions_rcl_error and issubclass(rclpy_compat.RCLError, Exception)


# -- the version check ---------------------------------------------------------------------------------------
def test_version_check_for_the_running_rclpy():
    result = rclpy_compat.check(probe_always=True)
    assert result.ok, result.message  # every private name the module uses is in this rclpy
    version = rclpy_compat.installed_version()
    assert version is None or version == rclpy_compat.check().version
    if version == rclpy_compat.RCLPY_WRITTEN_FOR:
        assert result.message == f"rclpy {version}: the version {rclpy_compat.__name__} was written against"
    assert rclpy_compat.require().ok


def test_version_check_for_a_faked_other_rclpy(monkeypatch, caplog):
    other = rclpy_compat.check("7.2.0")
    assert other.ok and other.message.endswith("found rclpy 7.2.0: every private name it uses is still there")
    with caplog.at_level(logging.WARNING, logger=rclpy_compat.__name__):
        rclpy_compat.require("7.2.0")
    assert [r.getMessage() for r in caplog.records] == [other.message]

    class RenamedTimeSource:  # a TimeSource whose /clock subscription got another name
        def __init__(self):
            self._clock_subscription = None
            self._associated_clocks = set()
            self._last_time_set = None

    monkeypatch.setattr(rclpy_compat, "TimeSource", RenamedTimeSource)
    monkeypatch.setattr(rclpy_compat, "_rclpy", SimpleNamespace(Subscription=SimpleNamespace(take_message=None),
                                                                RCLError=RuntimeError))  # no WaitSet
    gone = rclpy_compat.check("7.2.0")
    assert gone.missing == ("TimeSource._clock_sub", "rclpy_implementation.WaitSet.clear_entities",
                            "rclpy_implementation.WaitSet.add_subscription", "rclpy_implementation.WaitSet.wait")
    with pytest.raises(RclpyCompatError) as err:
        rclpy_compat.require("7.2.0")
    assert "\n" not in str(err.value) and "found rclpy 7.2.0" in str(err.value) and \
        "TimeSource._clock_sub" in str(err.value)
    assert rclpy_compat.check(rclpy_compat.RCLPY_WRITTEN_FOR).ok  # the version it was written against: no probe


class _FakeDist:
    def __init__(self, version, files):
        self.version, self.files = version, files

    def locate_file(self, entry):
        return Path(rclpy.__file__).parent.parent / entry.as_posix()


def test_installed_version_is_the_distribution_that_installed_rclpy(monkeypatch):
    """A stale egg-info (its SOURCES.txt lists the file, without a hash) does not count; the wheel's RECORD does;
    with neither (a colcon install) the version is unknown and the probe decides, without failing."""
    entry = SimpleNamespace(hash=object(), as_posix=lambda: "rclpy/__init__.py")
    unhashed = SimpleNamespace(hash=None, as_posix=lambda: "rclpy/__init__.py")
    dists = {"rclpy": _FakeDist("7.1.5", [unhashed]), "ros-rclpy": _FakeDist("7.1.9", [entry])}

    def distribution(name):
        if name not in dists:
            raise importlib.metadata.PackageNotFoundError(name)
        return dists[name]

    monkeypatch.setattr(importlib.metadata, "distribution", distribution)
    assert rclpy_compat.installed_version() == "7.1.9"
    del dists["ros-rclpy"]
    assert rclpy_compat.installed_version() is None
    unknown = rclpy_compat.check()
    assert unknown.version is None and unknown.ok and "no distribution metadata" in unknown.message


# -- use_sim_time read-only on every node, through a parameter client ----------------------------------------
def _our_nodes(context):
    from wmm_control.bag.recorder_node import RecorderNode
    from wmm_control.nodes.controller_node import ControllerNode
    from wmm_control.nodes.reference_node import ReferenceNode
    from wmm_sim.nodes.sim_node import SimNode

    scn = load_scenario(CONFIG, [])
    return [SimNode(context=context, parameter_overrides=to_overrides(scn.sim)),
            ControllerNode(context=context, parameter_overrides=to_overrides(scn.controller)),
            ReferenceNode(context=context, parameter_overrides=to_overrides(scn.reference)),
            RecorderNode(context=context, parameter_overrides=[Parameter("output", value="unused_bag")])]


def _spin_until(executor, done, timeout_s=10.0):
    end = time.monotonic() + timeout_s
    while not done() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)
    return done()


def test_use_sim_time_is_read_only_on_every_node(context, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the recorder's bag directory, never created: it is not started
    nodes = _our_nodes(context)
    client_node = rclpy.create_node("compat_param_client", context=context)
    executor = SingleThreadedExecutor(context=context)
    for node in [*nodes, client_node]:
        executor.add_node(node)
    try:
        for node in nodes:
            client = AsyncParameterClient(client_node, node.get_name())
            assert _spin_until(executor, client.services_are_ready), node.get_name()
            fut = client.describe_parameters(["use_sim_time"])
            assert _spin_until(executor, fut.done)
            (desc,) = fut.result().descriptors
            assert desc.read_only and desc.name == "use_sim_time", node.get_name()
            before = client.get_parameters(["use_sim_time"])
            assert _spin_until(executor, before.done)
            value = before.result().values[0].bool_value
            for wanted in (not value, value):  # a change, and the value it has: both refused
                fut = client.set_parameters([Parameter("use_sim_time", value=wanted)])
                assert _spin_until(executor, fut.done)
                (res,) = fut.result().results
                assert not res.successful and "use_sim_time" in res.reason, (node.get_name(), res.reason)
            assert node.get_parameter("use_sim_time").value is value
    finally:
        executor.shutdown()
        for node in [*nodes, client_node]:
            node.destroy_node()


# -- no private rclpy name outside the compat module ---------------------------------------------------------
#: the rclpy classes whose private names (class attributes and those set on an instance) the scan knows
RCLPY_CLASSES = (Node, Subscription, Publisher, Timer, Clock, ROSClock, TimeSource, Context, Executor,
                 SingleThreadedExecutor, Service, Client, GuardCondition, CallbackGroup)


def _private(names) -> set[str]:
    return {n for n in names if n.startswith("_") and not (n.startswith("__") and n.endswith("__"))}


@pytest.fixture
def rclpy_private_names(context) -> dict[type, frozenset[str]]:
    """Per rclpy class: the private names of the class and of a live instance (set in ``__init__``), read from
    the rclpy in use; the private names of rclpy's implementation module are caught by the import rule."""
    node = rclpy.create_node("compat_private_names", context=context,
                             parameter_overrides=[Parameter("use_sim_time", value=True)])
    executor = SingleThreadedExecutor(context=context)
    try:
        executor.add_node(node)
        instances = [node, node.create_subscription(Int64, "names", lambda msg: None, 1),
                     node.create_publisher(Int64, "names", 1), node.create_timer(10.0, lambda: None),
                     node.get_clock(), Clock(), node._time_source, context, executor,  # noqa: SLF001
                     node.create_service(Trigger, "names_srv", lambda req, resp: resp),
                     node.create_client(Trigger, "names_srv"), node.create_guard_condition(lambda: None),
                     node.default_callback_group]
        names = {}
        for cls in RCLPY_CLASSES:
            found = _private(dir(cls))
            for inst in instances:
                if isinstance(inst, cls):
                    found |= _private(vars(inst))
            names[cls] = frozenset(found)
        return names
    finally:
        executor.shutdown()
        node.destroy_node()


def _rclpy_classes(node: ast.ImportFrom) -> dict[str, type]:
    """The rclpy classes an absolute ``from rclpy… import …`` binds, by the name it binds them to."""
    if node.level or (node.module or "").split(".")[0] != "rclpy":
        return {}
    try:
        module = importlib.import_module(node.module)
    except ImportError:
        return {}
    return {a.asname or a.name: obj for a in node.names if isinstance(obj := getattr(module, a.name, None), type)}


def _private_module(path: str) -> bool:
    """rclpy's implementation layer: ``rclpy.impl`` and every ``rclpy._…`` module."""
    parts = path.split(".")
    return parts[0] == "rclpy" and any(p == "impl" or p.startswith("_") for p in parts[1:])


class _Scanner(ast.NodeVisitor):
    """Findings of one module: imports of rclpy's implementation layer, private rclpy names used on an object
    (``x._time_source``, ``getattr(x, "_parameter_overrides")``; on ``self`` or ``super()`` only in a class
    derived from an rclpy class, so the project's own private attributes are not flagged), and methods of an
    entity's implementation handle (``sub.handle.take_message``; entering ``with sub.handle:`` is public)."""

    def __init__(self, private: dict[type, frozenset[str]], derived: dict[str, set[type]]) -> None:
        self.private = private
        self.every = frozenset().union(*private.values())
        self.derived = derived  # class name → the rclpy classes it derives from (project classes included)
        self.imported: dict[str, type] = {}
        self.classes: list[set[type]] = []
        self.found: list[tuple[int, str]] = []

    def _bases(self, node: ast.ClassDef) -> set[type]:
        out = set()
        for base in node.bases:
            name = base.attr if isinstance(base, ast.Attribute) else getattr(base, "id", None)
            out |= {self.imported[name]} if name in self.imported else self.derived.get(name, set())
        return out

    def _names_for(self, receiver: ast.AST) -> frozenset[str]:
        own = (isinstance(receiver, ast.Name) and receiver.id in ("self", "cls")) or \
            (isinstance(receiver, ast.Call) and getattr(receiver.func, "id", None) == "super")
        if not own:
            return self.every
        rclpy_bases = self.classes[-1] if self.classes else set()
        return frozenset().union(*(self.private[c] for c in self.private if any(issubclass(b, c) for b in rclpy_bases)))

    def visit_Import(self, node: ast.Import) -> None:
        self.found += [(node.lineno, f"import {a.name}") for a in node.names if _private_module(a.name)]

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        module = node.module or ""
        if _private_module(module) or any(_private_module(f"{module}.{a.name}") for a in node.names):
            self.found.append((node.lineno, f"from {module} import {', '.join(a.name for a in node.names)}"))
        self.imported.update(_rclpy_classes(node))

    def visit_ClassDef(self, node: ast.ClassDef) -> None:
        self.classes.append(self._bases(node))
        self.generic_visit(node)
        self.classes.pop()

    def visit_Attribute(self, node: ast.Attribute) -> None:
        if node.attr in self._names_for(node.value):
            self.found.append((node.lineno, f".{node.attr}"))
        elif isinstance(node.value, ast.Attribute) and node.value.attr == "handle":
            self.found.append((node.lineno, f".handle.{node.attr}"))
        elif isinstance(node.value, ast.Name) and node.value.id == "rclpy" and _private_module(f"rclpy.{node.attr}"):
            self.found.append((node.lineno, f"rclpy.{node.attr}"))
        self.generic_visit(node)

    def visit_Call(self, node: ast.Call) -> None:
        if getattr(node.func, "id", None) in ("getattr", "setattr", "hasattr", "delattr") and len(node.args) >= 2 \
                and isinstance(node.args[1], ast.Constant) and node.args[1].value in self._names_for(node.args[0]):
            self.found.append((node.lineno, f"{node.func.id}(…, {node.args[1].value!r})"))
        self.generic_visit(node)


def _derived_classes(trees: dict[str, ast.Module]) -> dict[str, set[type]]:
    """Project class name → the rclpy classes it derives from, through project classes too (SimNode → Node)."""
    bases, imported = {}, {}
    for tree in trees.values():
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                imported.update(_rclpy_classes(node))
            elif isinstance(node, ast.ClassDef):
                bases[node.name] = [b.attr if isinstance(b, ast.Attribute) else getattr(b, "id", None)
                                    for b in node.bases]
    derived: dict[str, set[type]] = {}

    def resolve(name: str) -> set[type]:
        if name not in derived:
            derived[name] = set()  # (a cycle of names resolves to nothing more)
            derived[name] = {imported[b] for b in bases[name] if b in imported} | \
                set().union(*(resolve(b) for b in bases[name] if b in bases))
        return derived[name]

    for name in bases:
        resolve(name)
    return derived


def scan(sources: dict[str, str], private: dict[type, frozenset[str]]) -> list[str]:
    """``path:line: what`` for every private rclpy name in ``sources`` (path → Python source)."""
    trees = {path: ast.parse(text, filename=path) for path, text in sources.items()}
    derived = _derived_classes(trees)
    out = []
    for path, tree in trees.items():
        scanner = _Scanner(private, derived)
        scanner.visit(tree)
        out += [f"{path}:{line}: {what}" for line, what in scanner.found]
    return out


def _project_sources() -> dict[str, str]:
    files = [*(ROOT / "wmm_control").rglob("*.py"), *(ROOT / "wmm_sim").rglob("*.py"), *(ROOT / "test").rglob("*.py")]
    skip = {COMPAT, Path(__file__).resolve()}
    return {str(p.relative_to(ROOT)): p.read_text() for p in sorted(files) if p.resolve() not in skip}


def test_no_private_rclpy_name_outside_the_compat_module(rclpy_private_names):
    assert scan(_project_sources(), rclpy_private_names) == []


SNIPPET = '''
from rclpy.node import Node
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy._rclpy_pybind11 import RCLError
import rclpy.impl.implementation_singleton


class SimNode(Node):
    def __init__(self):
        self._clock_pub = None  # the project's own
        if self._time_source.ros_time_is_active:
            pass

    def taken(self):
        return self._sub.handle.take_message(object, True)


class Realtime(SimNode):
    def overrides(self):
        return self._parameter_overrides, super()._time_source


class Plain:  # not an rclpy class: its private names are its own, even those rclpy uses too
    def __init__(self, node):
        self._clock, self._context, self._node = None, None, node

    def probe(self):
        with self._node.handle:
            return self._clock, self._context, self._node._time_source, self._node._subs


def reach(node, executor, sub):
    return (getattr(node, "_parameter_overrides", {}), executor._context, sub._callback_type, rclpy._rclpy_pybind11)
'''


def test_the_scan_catches_private_rclpy_names_and_leaves_the_projects_own(rclpy_private_names):
    found = [line.split(": ", 1)[1] for line in scan({"snippet.py": SNIPPET}, rclpy_private_names)]
    assert found == ["from rclpy.impl.implementation_singleton import rclpy_implementation",
                     "from rclpy._rclpy_pybind11 import RCLError", "import rclpy.impl.implementation_singleton",
                     "._time_source", ".handle.take_message", "._parameter_overrides", "._time_source",
                     "._time_source", "getattr(…, '_parameter_overrides')", "._context", "._callback_type",
                     "rclpy._rclpy_pybind11"]
    assert "_time_source" in rclpy_private_names[Node] and "_clock_sub" in rclpy_private_names[TimeSource]
    assert "_clock" in rclpy_private_names[Node]  # a name the scan flags on a Node, not on a class of ours
