"""`wmm_recorder`: every stream of the stack into a rosbag2 bag (MCAP), on sim time, missing nothing.

- Subscriptions are raw (``raw=True``): the CDR bytes are stored as received, never decoded on the hot
  path (only /clock's 8 payload bytes are read, for the timeline).
- Bag time of a message = its header stamp (read in place) when its type starts with a std_msgs/Header
  and the stamp is within ``stamp_tolerance_s`` of the sim time at its publication; else (commands,
  logs, a stamp on another clock) the sim time in force when it was published
  (:class:`~wmm_control.bag.writer.SimClockStamper`). So the state, the command and the internals of
  lockstep step k all have bag time t_k: the bag's timeline is the experiment's.
- Handshake (ROS interface contract): the recorder subscribes to the closed-loop streams first and to
  /clock only once it is matched to a publisher on each of them. A lockstep sim with
  ``wait_for_subscribers: [wmm_recorder]`` waits for that /clock subscription, so no message is missed;
  the subscriptions buffer ``queue_depth`` messages, so a slow recorder falls behind instead of dropping,
  and DDS sequence numbers are checked: a gap is reported (log and ``custom_data['wmm.lost']``).
- The parameters in force of wmm_sim, wmm_reference and wmm_controller are fetched through their parameter
  services and stored in ``custom_data['wmm.params']`` as a params file; /parameter_events records changes.
- Ends when the sim goes away (its /clock publisher disappears), on Ctrl-C or on SIGTERM: in every case it
  drains what DDS has already delivered, then writes the index and metadata.yaml.
"""

from __future__ import annotations

import datetime
import json
import re
import signal
import sys
import time
from pathlib import Path

import rclpy
import yaml
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from wmm_control.bag.errors import BagError
from wmm_control.bag.ros import message_class, qos_from_rclpy, subscription_qos
from wmm_control.bag.topics import (CLOCK, DEFAULT_TOPICS, READY_TOPICS, REFERENCE, STACK_TOPICS, valid_clock_ns,
                                    valid_header_stamp_ns)
from wmm_control.bag.writer import BagWriter, SimClockStamper
from wmm_control.errors import ConfigError
from wmm_control.nodes.spin import HotCallbackGroup, HotLoop, hot_loop_enabled
from wmm_control.params import FLOAT, FLOATS, INT, STR, STRS, BOOL, ParamSpec
from wmm_control.protocol import Partner
from wmm_control.scenario import nest

__all__ = ["RecorderNode", "RECORDER_PARAMS", "main", "bag_name"]

NODE_NAME = "wmm_recorder"

RECORDER_PARAMS = [
    ParamSpec("output", STR, "", "bag folder to create (must not exist); empty = output_dir/<scenario>_<time>"),
    ParamSpec("output_dir", STR, "bags", "where automatically named bags go"),
    ParamSpec("scenario", STR, "", "scenario name (bag name, metadata); empty = scenario_file's stem or 'wmm'"),
    ParamSpec("scenario_file", STR, "", "params file of the run, stored verbatim in the bag's custom_data"),
    ParamSpec("topics", STRS, [], "topics to record (empty = the stack's, /parameter_events and /rosout)"),
    ParamSpec("regex", STR, "", "also record every discovered topic whose whole name matches (e.g. '.*')"),
    ParamSpec("exclude", STR, "", "never record topics whose whole name matches"),
    ParamSpec("storage", STR, "mcap", "rosbag2 storage", choices=("mcap", "sqlite3")),
    ParamSpec("compression", STR, "zstd", "MCAP chunk compression", choices=("zstd", "none")),
    ParamSpec("min_free_mb", FLOAT, 50.0, "refuse to start with less free disk space [MB]", 0.0, float("inf")),
    ParamSpec("queue_depth", INT, 10000, "messages buffered per subscription (KEEP_LAST)", 1, 1000000),
    ParamSpec("ready_timeout", FLOAT, 30.0, "subscribe to /clock after this [s, wall] even if a stream has no "
              "publisher yet (0 = never)", 0.0, float("inf")),
    ParamSpec("stop_on_sim_exit", BOOL, True, "finish the bag when the /clock publisher goes away"),
    ParamSpec("param_nodes", STRS, ["wmm_sim", "wmm_reference", "wmm_controller"],
              "nodes whose parameters are stored in the bag"),
    ParamSpec("drain_s", FLOAT, 0.3, "at the end, keep receiving until idle for this long [s, wall]", 0.0, 10.0),
    ParamSpec("stamp_tolerance_s", FLOAT, 5.0, "a header stamp further than this from the sim time at publication "
              "is not used as bag time [s]", 0.0, float("inf")),
]

_SEQ_CHECKED = {"/clock", "/joint_states", "/odom", "/wmm_controller/commands", "/wmm_controller/joint_commands",
                "/wmm_controller/internals"}
# The experiment's own streams: a message from another writer than the one paired with (protocol.Partner) is
# not recorded (a second sim, a rogue); on the command topics it is recorded (the analysis does not use it).
_PARTNERED = {"/clock", "/joint_states", "/odom", "/wmm_controller/internals"}
PARTNER_WINDOW = 10_000  # sequence numbers: a gap up to this is a loss of the partner's, beyond it another writer
PARTNER_TIMEOUT_S = 2.0  # [s, wall] a writer silent this long is given up (a restarted node pairs anew)


def bag_name(scenario: str, when: datetime.datetime | None = None) -> str:
    """``<scenario>_<YYYYmmdd-HHMMSS>``, the name of an automatically named bag."""
    when = when or datetime.datetime.now()
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", scenario) or "wmm"
    return f"{safe}_{when:%Y%m%d-%H%M%S}"


class _Sink:
    """Raw-subscription callback of one topic (two arguments: rclpy then passes the message info)."""

    def __init__(self, node: "RecorderNode", topic: str) -> None:
        self.node, self.topic = node, topic

    def __call__(self, data: bytes, info: dict) -> None:
        self.node.on_message(self.topic, data, info)


class RecorderNode(Node):
    """The recorder; :meth:`finish` (called by :func:`main`) completes the bag."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        for spec in RECORDER_PARAMS:
            desc = ParameterDescriptor(description=spec.description, read_only=True)
            default = spec.default if spec.default != [] else Parameter.Type.STRING_ARRAY
            self.declare_parameter(spec.name, default, desc)
        if self.get_parameter("use_sim_time").value:
            # rclpy's time source would subscribe to /clock at once and break the readiness handshake.
            self.get_logger().warn("use_sim_time ignored: the recorder reads /clock itself")
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, False)])
        self.p = {s.name: self._value(s) for s in RECORDER_PARAMS}
        self.scenario = self.p["scenario"] or (Path(self.p["scenario_file"]).stem if self.p["scenario_file"] else "wmm")
        scenario_text = None
        if self.p["scenario_file"]:
            try:
                scenario_text = Path(self.p["scenario_file"]).read_text()
            except OSError as err:
                raise ConfigError(f"scenario_file: cannot read {self.p['scenario_file']} ({err.strerror})") from err
        try:
            self._include = re.compile(self.p["regex"]) if self.p["regex"] else None
            self._exclude = re.compile(self.p["exclude"]) if self.p["exclude"] else None
        except re.error as err:
            raise ConfigError(f"{NODE_NAME}: regex / exclude: not a regular expression ({err})") from err
        self.bag = BagWriter(self._bag_path(), storage=self.p["storage"], compression=self.p["compression"],
                             min_free_mb=self.p["min_free_mb"])
        try:
            self._setup(scenario_text)
        except BaseException:
            self.bag.close()  # never leave a bag without metadata.yaml behind
            raise

    def _setup(self, scenario_text: str | None) -> None:
        self.bag.set_custom_data("wmm.scenario", self.scenario)
        self.bag.set_custom_data("wmm.recorded_at", datetime.datetime.now().astimezone().isoformat(timespec="seconds"))
        self.bag.set_custom_data("wmm.recorder", yaml.safe_dump(self.p, sort_keys=True))
        if scenario_text is not None:
            self.bag.set_custom_data("wmm.scenario_file", scenario_text)
        self.stamper = SimClockStamper()
        wanted = self.p["topics"] or list(DEFAULT_TOPICS)
        self._record = {t for t in wanted if not self._excluded(t)}
        self._subs: dict = {}
        self._hot_group = HotCallbackGroup()  # main(): the subscriptions are served by a HotLoop
        self._types: dict[str, str] = {}
        self._stamped: set[str] = set()
        self._tol_ns = int(self.p["stamp_tolerance_s"] * 1e9)
        self._partners: dict[str, Partner] = {}
        self.lost: dict[str, int] = {}
        self.foreign: dict[str, int] = {}
        self.refused: dict[str, int] = {}
        self.received = 0
        self.cutoff_src_ns: int | None = None  # set on a stop request: later messages are not recorded
        self.after_cutoff = 0
        self.finished = False
        self.finish_reason = ""
        self._t_start = time.monotonic()
        self._clock_seen_publisher = False
        for topic in sorted(self._record - {CLOCK}):
            if topic in DEFAULT_TOPICS:
                self._subscribe(topic, DEFAULT_TOPICS[topic].msgtype)
        self._ready_topics = [t for t in READY_TOPICS if t in self._subs]
        self._params: dict[str, dict] = {}
        self._param_clients = {n: AsyncParameterClient(self, n) for n in self.p["param_nodes"]}
        self._param_futures: dict = {}
        self._param_names: dict[str, list[str]] = {}
        self._timer = self.create_timer(0.1, self._tick)
        self._last_discovery = 0.0
        self.get_logger().info(f"recording to {self.bag.path} ({len(self._subs)} topics so far; /clock once "
                               f"matched on {', '.join(self._ready_topics) or 'nothing'})")

    # -- set-up ---------------------------------------------------------------------------------------
    def _value(self, spec: ParamSpec):
        if spec.default == []:  # declared typed but without a value: ROS 2 cannot type an empty list
            v = list(self.get_parameter_or(spec.name, Parameter(spec.name, Parameter.Type.STRING_ARRAY, [])).value)
        else:
            v = self.get_parameter(spec.name).value
            v = list(v) if spec.type in (STRS, FLOATS) else v
        if spec.choices and v not in spec.choices:
            raise ConfigError(f"{NODE_NAME}: {spec.name}: expected one of {', '.join(spec.choices)}, got {v!r}")
        if spec.type in (INT, FLOAT) and not (spec.lo <= v <= spec.hi):
            raise ConfigError(f"{NODE_NAME}: {spec.name}: expected a value in [{spec.lo}, {spec.hi}], got {v}")
        return v

    def _bag_path(self) -> Path:
        if self.p["output"]:
            return Path(self.p["output"])
        base = Path(self.p["output_dir"]) / bag_name(self.scenario)
        path, i = base, 1
        while path.exists():
            i += 1
            path = base.with_name(f"{base.name}_{i}")
        return path

    def _excluded(self, topic: str) -> bool:
        return bool(self._exclude and self._exclude.fullmatch(topic))

    def _subscribe(self, topic: str, msgtype: str) -> None:
        if msgtype not in self.bag.typestore.types:
            raise BagError(f"{topic}: type {msgtype} is not a ROS 2 Jazzy type known to rosbags: not recorded")
        offered = [qos_from_rclpy(i.qos_profile) for i in self.get_publishers_info_by_topic(topic)]
        spec = DEFAULT_TOPICS.get(topic)
        qos = subscription_qos(offered if spec is None else [], depth=self.p["queue_depth"],
                               transient_local=topic == REFERENCE)  # no /clock history: the bag starts now
        self._types[topic] = msgtype
        if self.bag.has_header(msgtype):
            self._stamped.add(topic)
        self._subs[topic] = self.create_subscription(message_class(msgtype), topic, _Sink(self, topic), qos, raw=True,
                                                     callback_group=self._hot_group)

    # -- hot path -------------------------------------------------------------------------------------
    def _connection(self, topic: str):
        conn = self.bag.connections.get(topic)
        if conn is None:
            offered = [qos_from_rclpy(i.qos_profile) for i in self.get_publishers_info_by_topic(topic)]
            if not offered and topic in DEFAULT_TOPICS:
                offered = [DEFAULT_TOPICS[topic].qos]
            conn = self.bag.add_topic(topic, self._types[topic], offered_qos=offered)
        return conn

    def _check_seq(self, topic: str, info: dict) -> bool:
        """Count the paired writer's sequence gaps (losses); False for a message of another writer on one of the
        experiment's streams (not recorded, counted in custom_data['wmm.foreign'])."""
        seq = info.get("publication_sequence_number")
        if seq is None or topic not in _SEQ_CHECKED:
            return True
        partner = self._partners.get(topic)
        if partner is None:
            partner = self._partners[topic] = Partner(max_gap=PARTNER_WINDOW, timeout_s=PARTNER_TIMEOUT_S)
        now = time.monotonic()
        if not partner.check(seq, now):
            self.foreign[topic] = self.foreign.get(topic, 0) + 1
            if self.foreign[topic] & (self.foreign[topic] - 1) == 0:
                self.get_logger().warning(f"{topic}: a message of another publisher "
                                          f"({self.foreign[topic]} so far)")
            return topic not in _PARTNERED
        last = partner.last
        if last is not None and last + 1 < seq <= last + PARTNER_WINDOW:
            self.lost[topic] = self.lost.get(topic, 0) + seq - last - 1
            self.get_logger().error(f"{topic}: {seq - last - 1} message(s) lost before #{seq}")
        partner.accept(seq, now)
        return True

    def on_message(self, topic: str, data: bytes, info: dict) -> None:
        """One received message: stamp it on sim time, store it (a /clock message also advances the timeline)."""
        src = info["source_timestamp"]
        if self.cutoff_src_ns is not None and src > self.cutoff_src_ns:
            self.after_cutoff += 1  # published after the stop request: not recorded
            return
        self.received += 1
        if not self._check_seq(topic, info):
            return
        if topic == CLOCK:
            t = valid_clock_ns(data)
            if t is None:
                self._refuse(topic, "clock_malformed")
                return
            resolved = self.stamper.clock(src, t)
            if CLOCK in self._record:
                self.bag.write(self._connection(CLOCK), t, data)
        else:
            stamp = None
            if topic in self._stamped:
                stamp = valid_header_stamp_ns(data)
                if stamp is None:
                    self._refuse(topic, "bad_stamp")
                    return
            resolved = self.stamper.stamp(src, (self._connection(topic), data, stamp))
        self._write(resolved)

    def _refuse(self, topic: str, reason: str) -> None:
        """A message that cannot be placed on the timeline: not recorded, counted (custom_data['wmm.refused'])."""
        key = f"{topic}: {reason}"
        n = self.refused[key] = self.refused.get(key, 0) + 1
        if n & (n - 1) == 0:
            self.get_logger().warning(f"not recorded: {key} ({n} so far)")

    def _write(self, resolved) -> None:
        tol = self._tol_ns
        for t_pub, (conn, payload, stamp) in resolved:
            self.bag.write(conn, stamp if stamp is not None and abs(stamp - t_pub) <= tol else t_pub, payload)

    # -- housekeeping (10 Hz wall timer) --------------------------------------------------------------
    def _tick(self) -> None:
        now = time.monotonic()
        if CLOCK not in self._subs:
            matched = all(self._subs[t].get_publisher_count() > 0 for t in self._ready_topics)
            timeout = self.p["ready_timeout"] > 0 and now - self._t_start > self.p["ready_timeout"]
            if matched or timeout:
                if not matched:
                    missing = [t for t in self._ready_topics if self._subs[t].get_publisher_count() == 0]
                    self.get_logger().warn(f"no publisher on {', '.join(missing)} after {self.p['ready_timeout']} s: "
                                           "subscribing to /clock anyway")
                self._subscribe(CLOCK, STACK_TOPICS[CLOCK].msgtype)
                if matched:
                    self.get_logger().info("ready: matched on every stream, subscribed to /clock")
        else:
            pubs = self._subs[CLOCK].get_publisher_count()
            self._clock_seen_publisher |= pubs > 0
            if (self.p["stop_on_sim_exit"] and self._clock_seen_publisher and pubs == 0
                    and self.stamper.last_clock is not None):
                self.finished, self.finish_reason = True, "the sim exited"
        # Messages waiting for a /clock that does not come (sim paused or gone): resolve after 0.5 s.
        if self.stamper.pending:
            self._write(self.stamper.flush(before_src_ns=time.time_ns() - 500_000_000))
        self._fetch_params()
        waiting = self._record - set(self._subs) - {CLOCK}  # requested topics of types not known up front
        if (self._include is not None or waiting) and now - self._last_discovery > 1.0:
            self._last_discovery = now
            for topic, types in self.get_topic_names_and_types():
                wanted = topic in waiting or (self._include is not None and self._include.fullmatch(topic))
                if wanted and topic not in self._subs and topic != CLOCK and not self._excluded(topic) and types:
                    try:
                        self._subscribe(topic, types[0])
                        self._record.add(topic)
                        self.get_logger().info(f"recording {topic} ({types[0]})")
                    except BagError as err:
                        self.get_logger().warn(str(err))

    def _fetch_params(self) -> None:
        for name, client in self._param_clients.items():
            if name in self._params:
                continue
            fut = self._param_futures.get(name)
            if fut is None:
                if client.services_are_ready():
                    self._param_futures[name] = ("list", client.list_parameters())
                continue
            stage, future = fut
            if not future.done():
                continue
            if future.exception() is not None:
                self.get_logger().warn(f"parameters of {name}: {future.exception()}")
                self._params[name] = {}
            elif stage == "list":
                names = sorted(future.result().result.names)
                self._param_futures[name] = ("get", client.get_parameters(names))
                self._param_names[name] = names
            else:
                values = [parameter_value_to_python(v) for v in future.result().values]
                self._params[name] = {k: v for k, v in zip(self._param_names[name], values) if v is not None}
                self.bag.set_custom_data("wmm.params", yaml.safe_dump(
                    {n: {"ros__parameters": nest(p)} for n, p in self._params.items()}, sort_keys=True))
                self.get_logger().info(f"stored the {len(values)} parameters of {name}")

    # -- end ------------------------------------------------------------------------------------------
    def finish(self) -> None:
        """Resolve what is pending, store the run's summary in custom_data, write the index and metadata.yaml."""
        if not self.bag.is_open:
            return
        self._write(self.stamper.flush())
        first, last = self.stamper.first_clock, self.stamper.last_clock
        if first and last:
            self.bag.set_custom_data("wmm.wall_s", repr((last[0] - first[0]) * 1e-9))
            self.bag.set_custom_data("wmm.sim_time_s", repr([first[1] * 1e-9, last[1] * 1e-9]))
        self.bag.set_custom_data("wmm.lost", json.dumps(self.lost))
        self.bag.set_custom_data("wmm.refused", json.dumps(self.refused))
        self.bag.set_custom_data("wmm.foreign", json.dumps(self.foreign))
        missing = sorted(set(self._param_clients) - set(self._params))
        if missing:
            self.get_logger().warn(f"parameters of {', '.join(missing)} not fetched (node not running?)")
        self.bag.close()
        counts = ", ".join(f"{t} {n}" for t, n in sorted(self.bag.counts.items()))
        self.get_logger().info(f"wrote {self.bag.path} ({self.finish_reason or 'stopped'}): {counts}")


def _drain(executor, node: RecorderNode, stops: list[int]) -> None:
    """Take what DDS has already delivered: until nothing came for drain_s, or (after a signal, the stack
    still running) until messages published after the request arrive on the subscriptions; at most 10 s."""
    idle_s, t_end = node.p["drain_s"], time.monotonic() + 10.0
    if stops[0]:
        node.cutoff_src_ns = time.time_ns()
    caught_up = 5 * len(node._subs)
    last, t_last = node.received, time.monotonic()
    while time.monotonic() < t_end and stops[0] < 2 and node.after_cutoff < caught_up:
        executor.spin_once(timeout_sec=0.05)
        if node.received != last:
            last, t_last = node.received, time.monotonic()
        elif time.monotonic() - t_last >= idle_s:
            return


def main(args: list[str] | None = None) -> int:
    """``ros2 run wmm_control recorder_node [--ros-args -p output:=DIR ...]``; exit 0 with a complete bag."""
    from wmm_control.nodes import exits

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stops = [0]

    def on_signal(signum, frame):  # first signal: drain and close; second: close now
        stops[0] += 1

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    if exits.requested():  # a signal during the imports (wmm_control.nodes.entry)
        stops[0] += 1
    try:
        node = RecorderNode()
    except (BagError, ConfigError) as err:
        print(f"{NODE_NAME}: error: {err}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    code = 0
    never = Future()
    try:
        while not stops[0] and not node.finished:
            subs = list(node._subs.values())  # noqa: SLF001 - /clock joins once the streams are matched
            if subs and hot_loop_enabled():  # the recorded streams off their own wait set (nodes.spin)
                HotLoop(executor, subs).spin_until(never, timeout_s=0.1)
            else:
                executor.spin_once(timeout_sec=0.1)
        if stops[0]:
            node.finish_reason = "signal"
        _drain(executor, node, stops)
    except BagError as err:
        node.get_logger().error(str(err))
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try:
            node.finish()
        except BagError as err:
            print(f"{NODE_NAME}: error: {err}", file=sys.stderr)
            code = 1
        executor.shutdown(timeout_sec=0.1)
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
