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
- **Complete by construction**: before its writers go away the sim announces the end of the run
  (:class:`~wmm_control.protocol.EndOfRun` on /diagnostics: per stream, how many samples it published, and
  the last state's stamp). The recorder ends when its partner on each of those streams reached that number
  and, in lockstep, it holds the command and the internals answering the last state; what is still missing
  after ``end_timeout_s`` without progress is counted in ``wmm.lost``. Without an announcement (a sim that
  crashed or was killed) it ends when the sim's /clock publisher is gone, after draining what DDS delivered.
  On Ctrl-C or SIGTERM it drains what DDS has already delivered. Then it writes the index and metadata.yaml.
- **One run per bag**: a ``~/reset`` (the partner's /clock goes back) or a restarted sim (a second /clock
  writer pairs) ends the bag's run at that /clock; then ``stop_on_sim_exit`` ends the recording after a restart,
  and otherwise (and after a reset) the next run goes into ``<bag>_run<N>`` (``wmm.run_start``,
  ``wmm.run_end``; docs/ros_interface.md, "One run per bag").
- **Losses per writer** (:class:`~wmm_control.protocol.SeqTracks`): a gap in one writer's numbering is a
  loss; a second writer on a topic is never a gap. ``wmm.foreign`` counts messages of another writer on the
  experiment's own streams (not recorded).
- **Sim time for a late joiner**: a message published before the first /clock the recorder saw has bag time
  0 only when that first /clock is t = 0 (the recorder was there first); otherwise its header stamp, or it is
  not recorded (``wmm.dropped``). Never bag time 0 for a message of a running stack.
- **A full disk or a write error** (:class:`~wmm_control.bag.writer.BagWriter`): the bag is closed at once
  with a valid index and metadata.yaml for what it holds, one ERROR line names it and what was not written,
  and the recorder exits 1. Chunks reach the disk every 0.25 s of bag time: after a SIGKILL, ``wmm bag
  repair`` recovers all but the last chunk.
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
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from wmm_control.bag.errors import BagError
from wmm_control.bag.ros import message_class, qos_from_rclpy, subscription_qos
from wmm_control.bag.recorded_topics import DEFAULT_TOPICS, READY_TOPICS, REPLAY_NODE, STACK_TOPICS, node_topic
from wmm_control.bag.writer import BagWriter, SimClockStamper
from wmm_control.config_loader import preflight, read_text
from wmm_control.errors import ConfigError
from wmm_control.nodes import rclpy_compat
from wmm_control.nodes.spin import HotCallbackGroup, HotLoop, hot_loop_enabled, own_process, set_realtime_priority
from wmm_control.params import FLOAT, FLOATS, INT, STR, STRS, BOOL, ParamSpec
from wmm_control.protocol import (CONTROLLER_END_STATUS, END_OF_RUN_STATUS, EndOfRun, Reason, SeqTracks,
                                  log_due, lost_exactly)
from wmm_control.topics import (APPLIED_ABS, CLOCK_ABS, COMMANDS_ABS, DIAGNOSTICS_ABS, INTERNALS_ABS,
                                JOINT_COMMANDS_ABS, JOINT_STATES_ABS, ODOM_ABS, REFERENCE_ABS, canonical)
from wmm_control.wire.clock import read_clock_ns, read_header_stamp_ns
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
    ParamSpec("end_timeout_s", FLOAT, 10.0, "after the sim's end-of-run announcement, give up waiting for missing "
              "messages after this long without progress [s, wall]", 0.0, 600.0),
    ParamSpec("priority", INT, 5, "SCHED_FIFO priority of the recorder's threads where the OS permits (0 = normal "
              "scheduling): below the realtime sim's 20 and controller's 15, above every normal process", 0, 99),
    ParamSpec("chunk_s", FLOAT, 0.25, "MCAP chunks span at most this much bag time (each is flushed to disk as it "
              "closes: a kill loses at most the open one) [s]", 0.01, 60.0),
]

_SEQ_CHECKED = {CLOCK_ABS, JOINT_STATES_ABS, ODOM_ABS, APPLIED_ABS, COMMANDS_ABS, JOINT_COMMANDS_ABS, INTERNALS_ABS}
# The experiment's own streams: a message from another writer than the one paired with (protocol.SeqTracks) is
# not recorded (a second sim, a rogue); on the command topics it is recorded (the analysis does not use it).
_PARTNERED = {CLOCK_ABS, JOINT_STATES_ABS, ODOM_ABS, APPLIED_ABS, INTERNALS_ABS}
# sequence numbers: a jump up to this is the partner's loss, beyond it another writer. DDS overwrites what a reader
# far behind has not acknowledged and tells it so (a GAP): the numbering then jumps by as many, 15,000 and more
# in a stalled recorder. Taking such a jump for another writer threw the partner's messages away as foreign and
# under-reported the loss (43,791 missing, 4,286 counted); a writer numbered that far above the partner is a second
# sim that was running first, which the graph check reports anyway.
PARTNER_WINDOW = 100_000_000
PARTNER_TIMEOUT_S = 2.0  # [s, wall] a writer silent this long is given up (a restarted node pairs anew)
END_MAX_S = 120.0  # [s, wall] after an announcement, the longest wait for the missing messages (even with progress)
PENDING_MAX = 200_000  # messages waiting for their /clock at most (more: dropped, counted)
HOT_BATCH = 64  # messages taken from one subscription in a row (nodes.spin.HotLoop)
_SIM_STREAMS = (CLOCK_ABS, JOINT_STATES_ABS, ODOM_ABS, APPLIED_ABS)  # the sim's numbered streams
_ANSWERS = (JOINT_COMMANDS_ABS, INTERNALS_ABS)  # lockstep: the last state's answer and law tick must be in the bag


def _first_run_name(path: Path) -> str:
    """The name of a recording's first bag, from any of its bags (``x_run3`` → ``x``)."""
    return re.sub(r"_run\d+$", "", path.name)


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
        rclpy_compat.mark_use_sim_time_read_only(self)
        self.p = {s.name: self._value(s) for s in RECORDER_PARAMS}
        self.scenario = self.p["scenario"] or (Path(self.p["scenario_file"]).stem if self.p["scenario_file"] else "wmm")
        scenario_text = None
        if self.p["scenario_file"]:
            try:
                scenario_text = read_text(self.p["scenario_file"])  # bounded: a regular file of at most 1 MB
            except ConfigError as err:
                raise ConfigError(f"scenario_file: {err}") from err
        try:
            self._include = re.compile(self.p["regex"]) if self.p["regex"] else None
            self._exclude = re.compile(self.p["exclude"]) if self.p["exclude"] else None
        except re.error as err:
            raise ConfigError(f"{NODE_NAME}: regex / exclude: not a regular expression ({err})") from err
        self.bag = BagWriter(self._bag_path(), storage=self.p["storage"], compression=self.p["compression"],
                             min_free_mb=self.p["min_free_mb"], chunk_s=self.p["chunk_s"])
        self.bag.before_close = self._store_summary
        try:
            self._setup(scenario_text)
        except BaseException:
            self.bag.close()  # never leave a bag without metadata.yaml behind
            raise

    def _setup(self, scenario_text: str | None) -> None:
        self._scenario_text = scenario_text
        self._bag_custom()
        self.run_index = 1  # which of this recorder's bags, one run each, is being written
        self.received = 0
        self._new_run_state()
        wanted = self.p["topics"] or list(DEFAULT_TOPICS)
        self._record = {t for t in wanted if not self._excluded(t)}
        self._subs: dict = {}
        self._hot_group = HotCallbackGroup()  # main(): the subscriptions are served by a HotLoop
        self._types: dict[str, str] = {}
        self._fqn: dict[str, str] = {}  # topic (the bag tools' name) -> the name it resolved to (recorded)
        self._canon: dict[str, str] = {}  # ... and back
        self._stamped: set[str] = set()
        self._tol_ns = int(self.p["stamp_tolerance_s"] * 1e9)
        self.cutoff_src_ns: int | None = None  # set on a stop request: later messages are not recorded
        self.after_cutoff = 0
        self.finished = False
        self._t_start = time.monotonic()
        self._clock_seen_publisher = False
        for topic in sorted(self._record - {CLOCK_ABS}):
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

    def _bag_custom(self) -> None:
        """The recorder's custom_data of every bag it writes (the summary comes at the close: _store_summary)."""
        self.bag.set_custom_data("wmm.scenario", self.scenario)
        self.bag.set_custom_data("wmm.recorded_at", datetime.datetime.now().astimezone().isoformat(timespec="seconds"))
        self.bag.set_custom_data("wmm.namespace", self.get_namespace())  # the reader maps /ns/x back to /x
        self.bag.set_custom_data("wmm.recorder", yaml.safe_dump(self.p, sort_keys=True))
        if self._scenario_text is not None:
            self.bag.set_custom_data("wmm.scenario_file", self._scenario_text)

    def _new_run_state(self) -> None:
        """What one bag's run accounts for, from scratch (the start, and each new run: :meth:`_end_run`)."""
        self.stamper = SimClockStamper()
        self._tracks: dict[str, SeqTracks] = {}
        self.lost: dict[str, int] = {}
        self._gaps: dict[str, int] = {}  # gaps seen per topic (their log is rate-limited)
        self.foreign: dict[str, int] = {}
        self.refused: dict[str, int] = {}
        self.dropped: dict[str, int] = {}  # no sim time known to place them (a late joiner's first messages)
        self.end: EndOfRun | None = None  # the sim's end-of-run announcement
        self.ctrl_end: EndOfRun | None = None  # the controller's (its totals)
        # per checked stream and writer (its SeqTracks track id), the messages in the bag: :attr:`kept`
        self._tallies: dict[str, dict[int, int]] = {}
        self.published: dict[str, int] = {}  # the announced totals (sim and controller), at the end
        self._end_s = 0.0  # when it came [s, monotonic]
        self._progress = (self.received, 0.0)  # (received, when): the end wait
        self._answered_ns: dict[str, int] = {}  # lockstep: newest stamp seen on the answer streams
        self._gave_up: dict[str, int] = {}  # what the end wait gave up on
        self.incomplete = ""  # what the bag lacks, one line ('' = nothing): account()
        self.finish_reason = ""
        self._clock_rx = 0.0  # [s, monotonic] when the last /clock was taken
        self._clock_pairings = 0  # /clock writers paired with in this run (a second one: the sim restarted)
        self.boundary_src_ns: int | None = None  # the first /clock of this run, when an earlier run came before
        self.previous_run: dict[str, int] = {}  # messages of the earlier run that came after it ended: not recorded
        self.run_start: dict | None = None  # how this run began (after an earlier one), for custom_data
        self.run_end: dict | None = None  # how it ended when a next run took over
        # per stream, the partner's messages published before this run (an earlier run's: in an earlier bag);
        # the announced totals count from each writer's start, so this run's share is total − base
        self._base: dict[str, int] = {}

    # -- set-up ---------------------------------------------------------------------------------------
    def _streams_matched(self) -> bool:
        """Matched to a publisher on each ready stream; when a replay is on the graph (a publisher of node
        REPLAY_NODE on /clock or a ready stream), to every publisher the graph shows of each: a replay creates all
        its publishers at once and plays its bag's topics only (a bag without joint_commands has none), and it
        waits for this recorder's subscriptions, /clock's too, before its first message (docs/ros_interface.md)."""
        subs = [self._subs[t] for t in self._ready_topics]
        names = [self.resolve_topic_name(CLOCK_ABS)] + [self._fqn[t] for t in self._ready_topics]
        graph = {name: self.get_publishers_info_by_topic(name) for name in names}
        if not any(i.node_name == REPLAY_NODE for infos in graph.values() for i in infos):
            return all(sub.get_publisher_count() > 0 for sub in subs)
        return all(sub.get_publisher_count() >= len(graph[sub.topic_name]) for sub in subs)

    def _record_matched(self) -> bool:
        """wmm_sim/applied, the sim's record of its steps, is matched to every publisher the graph shows of it (none:
        an older sim, a replay of an older bag: nothing to wait for)."""
        sub = self._subs.get(APPLIED_ABS)
        return sub is None or sub.get_publisher_count() >= len(self.get_publishers_info_by_topic(self._fqn[APPLIED_ABS]))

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
        name = node_topic(topic)  # relative for the stack's own topics: they resolve in this node's namespace
        offered = [qos_from_rclpy(i.qos_profile) for i in self.get_publishers_info_by_topic(name)]
        spec = DEFAULT_TOPICS.get(topic)
        qos = subscription_qos(offered if spec is None else [], depth=self.p["queue_depth"],
                               transient_local=topic == REFERENCE_ABS)  # no /clock history: the bag starts now
        self._types[topic] = msgtype
        if self.bag.has_header(msgtype):
            self._stamped.add(topic)
        self._subs[topic] = sub = self.create_subscription(message_class(msgtype), name, _Sink(self, topic), qos,
                                                           raw=True, callback_group=self._hot_group)
        self._fqn[topic] = sub.topic_name  # what the bag records: /robot1/joint_states under /robot1
        self._canon[sub.topic_name] = topic

    # -- hot path -------------------------------------------------------------------------------------
    def _connection(self, topic: str):
        fqn = self._fqn[topic]
        conn = self.bag.connections.get(fqn)
        if conn is None:
            offered = [qos_from_rclpy(i.qos_profile) for i in self.get_publishers_info_by_topic(fqn)]
            if not offered and topic in DEFAULT_TOPICS:
                offered = [DEFAULT_TOPICS[topic].qos]
            conn = self.bag.add_topic(fqn, self._types[topic], offered_qos=offered)
        return conn

    def _track(self, topic: str, info: dict) -> int | None | bool:
        """Count each writer's sequence gaps (losses, protocol.SeqTracks). An int: the writer's track, under
        which the message is counted once written (:attr:`kept`: the partner's, or the writer that reached the
        announced total); None: recorded, not counted (a topic without numbering); False: another writer than
        the experiment's on one of its own streams (not recorded, counted in custom_data['wmm.foreign'])."""
        seq = info.get("publication_sequence_number")
        if seq is None or topic not in _SEQ_CHECKED:
            return None
        tracks = self._tracks.get(topic)
        if tracks is None:
            tracks = self._tracks[topic] = SeqTracks(max_gap=PARTNER_WINDOW, timeout_s=PARTNER_TIMEOUT_S)
        pairings = tracks.pairings
        partner, gap = tracks.add(seq, time.monotonic())
        if tracks.pairings != pairings:  # a new partner (a restarted node): its own count (its track's)
            if topic == CLOCK_ABS:
                self._clock_pairings += 1
            if seq <= self._base.get(topic, 0):
                self._base[topic] = 0  # a new writer, numbering from 1: nothing of it came before this run
        if gap:
            self.lost[topic] = self.lost.get(topic, 0) + gap
            n = self._gaps[topic] = self._gaps.get(topic, 0) + 1
            if log_due(n):  # rate-limited: a recorder far behind sees thousands of gaps (each line is a /rosout
                # message it records too: 5,900 of them in one overloaded run)
                self.get_logger().error(f"{topic}: {gap} message(s) lost before #{seq} ({n} gaps, "
                                        f"{self.lost[topic]} messages so far)")
                self.bag.set_custom_data("wmm.lost", json.dumps(self.lost, sort_keys=True))  # on disk now
        if not partner:
            n = self.foreign[topic] = self.foreign.get(topic, 0) + 1
            if n & (n - 1) == 0:
                self.get_logger().warning(f"{topic}: a message of another publisher ({n} so far)")
            if topic in _PARTNERED:
                return False
        return tracks.track_id

    def on_message(self, topic: str, data: bytes, info: dict) -> None:
        """One received message: stamp it on sim time, store it (a /clock message also advances the timeline)."""
        src = info["source_timestamp"]
        if self.cutoff_src_ns is not None and src > self.cutoff_src_ns:
            self.after_cutoff += 1  # published after the stop request: not recorded
            return
        self.received += 1
        if self.boundary_src_ns is not None and src < self.boundary_src_ns:
            # published before this run's first /clock: the earlier run's, late (not mixed into this one)
            self.previous_run[topic] = self.previous_run.get(topic, 0) + 1
            seq = info.get("publication_sequence_number")
            if seq is not None and topic in self._base:
                self._base[topic] = max(self._base[topic], seq)
            return
        counted = self._track(topic, info)
        if counted is False:
            return
        if topic == CLOCK_ABS:
            t = read_clock_ns(data)
            if isinstance(t, Reason):
                self._refuse(topic, "clock_malformed")  # (either refusal: the recorder counts one key)
                return
            boundary = self._boundary(t)
            if boundary:
                self._end_run(boundary, src, t, data, info)
                return
            self._take_clock(src, t, data, counted)
            return
        stamp = None
        if topic in self._stamped:
            stamp = read_header_stamp_ns(data)
            if stamp is None:
                self._refuse(topic, "bad_stamp")
                return
        if stamp is not None and topic in _ANSWERS and stamp > self._answered_ns.get(topic, -1):
            self._answered_ns[topic] = stamp
        if topic == DIAGNOSTICS_ABS and b": end_of_run" in data:
            self._on_end_of_run(data)
        if self.stamper.pending >= PENDING_MAX:
            self._drop(topic)
            return
        seq = info.get("publication_sequence_number")
        self._write(self.stamper.stamp(src, (self._connection(topic), data, stamp, counted, src, seq)))

    def _take_clock(self, src: int, t: int, data: bytes, counted: int | None) -> None:
        """A /clock of this run: the timeline moves on, the messages it resolves are written."""
        resolved = self.stamper.clock(src, t)
        self._clock_rx = time.monotonic()
        if CLOCK_ABS in self._record:
            self.bag.write(self._connection(CLOCK_ABS), t, data)
            self._tally(CLOCK_ABS, counted)
        self._write(resolved)

    def _tally(self, topic: str, track: int | None) -> None:
        """One message of the writer ``track`` (None: not counted) is in the bag."""
        if track is not None and not self.bag.failure:
            per = self._tallies.setdefault(topic, {})
            per[track] = per.get(track, 0) + 1

    def _writer(self, topic: str) -> int | None:
        """The writer whose messages the announced total of ``topic`` counts: the one whose numbering reached
        it (a lockstep controller silent for over PARTNER_TIMEOUT_S while the sim worked through a rogue's
        burst left the partner with the rogue), else the partner."""
        tracks = self._tracks.get(topic)
        if tracks is None:
            return None
        n = self.announced().get(topic)
        found = tracks.ending_at(n) if n is not None else None
        return tracks.partner_id if found is None else found

    @property
    def kept(self) -> dict[str, int]:
        """Per checked stream, the messages in the bag of the writer the run counts (:meth:`_writer`)."""
        out = {}
        for topic, per in self._tallies.items():
            track = self._writer(topic)
            if track is not None and track in per:
                out[topic] = per[track]
        return out

    # -- one run per bag ---------------------------------------------------------------------------------
    def _boundary(self, t_ns: int) -> str:
        """Whether this /clock starts a new run: 'reset' (the partner's sim time went back: ``~/reset``),
        'restart' (a second /clock writer paired: the sim was restarted), '' (the run goes on)."""
        if self._clock_pairings > 1:
            return "restart"
        last = self.stamper.last_clock
        return "reset" if last is not None and t_ns < last[1] else ""

    def _end_run(self, why: str, src: int, t_ns: int, data: bytes, info: dict) -> None:
        """The run this bag holds ended at the /clock (``src``, ``t_ns``) of the next one: a restart ends the
        recording when ``stop_on_sim_exit`` (the sim the bag followed is gone); otherwise this bag is closed
        and the next run goes into a bag of its own, ``<bag>_run<N>`` (docs/ros_interface.md, "One run per
        bag"). Messages published before that /clock belong to this bag; those after, to the next."""
        last = self.stamper.last_clock
        at = last[1] * 1e-9 if last is not None else 0.0
        what = "~/reset" if why == "reset" else "a restarted sim (a new /clock writer)"
        if why == "restart" and self.p["stop_on_sim_exit"]:
            self.cutoff_src_ns = src  # nothing of the next sim's run goes in
            self.finished = True
            self.finish_reason = f"the sim it followed is gone: {what} at t = {at:.3f} s; this bag ends there"
            self.run_end = {"reason": why, "at_sim_time_s": at, "next": None}
            self.get_logger().warn(self.finish_reason + " (stop_on_sim_exit)")
            return
        carried = []
        for t_pub, item in self.stamper.flush():
            if item[4] < src:
                self._write([(t_pub, item)])
            else:
                carried.append(item)  # the next run's, taken before its first /clock
        nxt = self.bag.path.with_name(f"{_first_run_name(self.bag.path)}_run{self.run_index + 1}")
        self.run_end = {"reason": why, "at_sim_time_s": at, "next": nxt.name}
        self.finish_reason = f"the run ended: {what} at t = {at:.3f} s; the next run goes to {nxt}"
        self.finish()
        base = {t: tr.partner_last or 0 for t, tr in self._tracks.items()}  # (the same writers go on after a reset)
        if why == "restart":  # the new sim's writers number from 1
            base.update({t: 0 for t in _SIM_STREAMS})
        seq = info.get("publication_sequence_number")
        base[CLOCK_ABS] = seq - 1 if seq is not None else 0  # (this /clock, the run's first, was counted already)
        for conn, *_, c_seq in carried:  # the next run's messages taken before its /clock: the old tracks counted
            topic = self._canon[conn.topic]  # them, but they are this run's (its t = 0 state, say)
            if c_seq is not None and topic in base:
                base[topic] = min(base[topic], c_seq - 1)
        previous = self.bag.path
        self.bag = BagWriter(nxt, storage=self.p["storage"], compression=self.p["compression"],
                             min_free_mb=self.p["min_free_mb"], chunk_s=self.p["chunk_s"])
        self.bag.before_close = self._store_summary
        self.run_index += 1
        self._bag_custom()
        self._new_run_state()
        self._base = base
        self.boundary_src_ns = src
        self.run_start = {"reason": why, "run": self.run_index, "previous": previous.name}
        if why == "restart":  # a new sim: its parameters are fetched again
            self._params.pop("wmm_sim", None)
            self._param_futures.pop("wmm_sim", None)
        if self._params:
            self._store_params()
        self.get_logger().info(f"a new run ({what}): recording to {nxt}")
        counted = self._track(CLOCK_ABS, info)
        self._take_clock(src, t_ns, data, counted if counted is not False else None)
        for conn, payload, stamp, _, s_ns, seq in carried:
            topic = self._canon[conn.topic]
            counted = self._track(topic, {"publication_sequence_number": seq})
            if counted is not False:
                self._write(self.stamper.stamp(s_ns, (self._connection(topic), payload, stamp, counted, s_ns, seq)))

    def _on_end_of_run(self, data: bytes) -> None:
        """The end-of-run announcements (protocol.EndOfRun): the sim's (what the bag must hold to be complete) and
        the controller's answer (its totals)."""
        from diagnostic_msgs.msg import DiagnosticArray

        try:
            msg = deserialize_message(data, DiagnosticArray)
        except Exception:  # noqa: BLE001 - malformed: recorded as it is, not used
            return
        for status in msg.status:
            if status.name not in (END_OF_RUN_STATUS, CONTROLLER_END_STATUS):
                continue
            end = EndOfRun.from_values({kv.key: kv.value for kv in status.values})
            if end is None:
                continue
            totals = ", ".join(f"{t} {n}" for t, n in sorted(end.published.items()))
            if status.name == CONTROLLER_END_STATUS:
                self.ctrl_end = end  # (the newest: a restarted controller's totals are its own)
                self.get_logger().info(f"the controller announced its totals: {totals}")
            elif self.end is None:
                self.end, self._end_s = end, time.monotonic()
                self._progress = (self.received, self._end_s)
                self.get_logger().info(f"the sim announced the end of the run ({end.reason}): {totals}")

    def announced(self) -> dict[str, int]:
        """The announced totals of the recorded streams (the sim's, and the controller's once it answered)."""
        out = {}
        for end in (self.end, self.ctrl_end):
            if end is not None:
                out.update({canonical(t): n for t, n in end.published.items()  # (an older sim: relative names)
                            if canonical(t) in self._record})
        return out

    def _waiting_for_controller(self) -> bool:
        """After the sim's announcement: the controller's totals are still to come (a controller was seen)."""
        return self.ctrl_end is None and any(t in self._tracks for t in (JOINT_COMMANDS_ABS, INTERNALS_ABS))

    def missing(self) -> dict[str, int]:
        """After the sim's announcement: per announced stream, the messages still to come: its partner's numbering
        has not reached the announced total yet ({} = nothing more to wait for)."""
        if self.end is None:
            return {}
        out = {}
        for topic, n in self.announced().items():
            tracks = self._tracks.get(topic)
            have = ((n if tracks.ending_at(n) is not None else tracks.partner_last) if tracks is not None
                    else None) or 0
            if have < n:
                out[topic] = n - have
        end = self.end
        counted = self.ctrl_end.published if self.ctrl_end is not None else {}
        if end.mode == "lockstep" and end.last_stamp_ns is not None:
            for topic in _ANSWERS:  # (without the controller's totals: its answer to the last state at least)
                if (topic in self._record and topic not in counted
                        and self._answered_ns.get(topic, -1) < end.last_stamp_ns):
                    out[topic] = 1  # the answer to the last state (at least one message)
        return out

    def _drop(self, topic: str) -> None:
        n = self.dropped[topic] = self.dropped.get(topic, 0) + 1
        if n & (n - 1) == 0:
            self.get_logger().warning(f"not recorded: {topic}: no sim time known for it ({n} so far)")

    def _refuse(self, topic: str, reason: str) -> None:
        """A message that cannot be placed on the timeline: not recorded, counted (custom_data['wmm.refused'])."""
        key = f"{topic}: {reason}"
        n = self.refused[key] = self.refused.get(key, 0) + 1
        if n & (n - 1) == 0:
            self.get_logger().warning(f"not recorded: {key} ({n} so far)")

    def _write(self, resolved) -> None:
        """Store resolved messages: bag time = the header stamp when it agrees with the sim time at publication
        (or that time is unknown), else that time; a message with neither is dropped (counted)."""
        tol = self._tol_ns
        for t_pub, (conn, payload, stamp, counted, _, _) in resolved:
            if t_pub is None:
                if stamp is None:
                    self._drop(conn.topic)
                    continue
                t = stamp
            else:
                t = stamp if stamp is not None and abs(stamp - t_pub) <= tol else t_pub
            self.bag.write(conn, t, payload)
            if counted is not None:
                self._tally(self._canon[conn.topic], counted)

    # -- housekeeping (10 Hz wall timer) --------------------------------------------------------------
    def _tick(self) -> None:
        now = time.monotonic()
        if CLOCK_ABS not in self._subs:
            matched = self._streams_matched() and self._record_matched()
            timeout = self.p["ready_timeout"] > 0 and now - self._t_start > self.p["ready_timeout"]
            if matched or timeout:
                if not matched:
                    missing = [t for t in self._ready_topics if self._subs[t].get_publisher_count() == 0]
                    self.get_logger().warn(f"no publisher on {', '.join(missing)} after {self.p['ready_timeout']} s: "
                                           "subscribing to /clock anyway")
                self._subscribe(CLOCK_ABS, STACK_TOPICS[CLOCK_ABS].msgtype)
                if matched:
                    self.get_logger().info("ready: matched on every stream, subscribed to /clock")
        else:
            pubs = self._subs[CLOCK_ABS].get_publisher_count()
            self._clock_seen_publisher |= pubs > 0
            if self.p["stop_on_sim_exit"]:
                if self.end is not None:
                    self._check_end(now)
                elif self._clock_seen_publisher and pubs == 0 and self.stamper.last_clock is not None:
                    self.finished = True  # (the drain may still deliver its announcement: account())
        self.bag.tick(now)
        # Messages waiting for a /clock that does not come (sim paused or gone): resolve after 0.5 s. (Not while
        # /clock is still arriving: a recorder behind a running sim would place its backlog on an old /clock.)
        if self.stamper.pending and now - self._clock_rx > 0.5:
            self._write(self.stamper.flush(before_src_ns=time.time_ns() - 500_000_000))
        self._fetch_params()
        waiting = self._record - set(self._subs) - {CLOCK_ABS}  # requested topics of types not known up front
        if (self._include is not None or waiting) and now - self._last_discovery > 1.0:
            self._last_discovery = now
            known = set(self._fqn.values())
            for topic, types in self.get_topic_names_and_types():
                wanted = topic in waiting or (self._include is not None and self._include.fullmatch(topic))
                if (wanted and topic not in self._subs and topic not in known and topic != CLOCK_ABS
                        and not self._excluded(topic) and types):
                    try:
                        self._subscribe(topic, types[0])
                        self._record.add(topic)
                        self.get_logger().info(f"recording {topic} ({types[0]})")
                    except BagError as err:
                        self.get_logger().warn(str(err))

    def _check_end(self, now: float) -> None:
        """After the sim's announcement: finished once every announced stream's partner reached its total (and the
        controller's totals came, when a controller was seen), or once the missing messages stopped coming
        (``end_timeout_s`` without any message, at most END_MAX_S). The losses are counted by :meth:`account`."""
        missing = self.missing()
        if self.received != self._progress[0]:
            self._progress = (self.received, now)
        if not missing and not self._waiting_for_controller():
            self.finished = True
            self.cutoff_src_ns = time.time_ns()  # the drain takes what is still queued, nothing newer
            return
        if now - self._progress[1] < self.p["end_timeout_s"] and now - self._end_s < END_MAX_S:
            return
        if missing:
            self._gave_up = missing
            self.get_logger().error("the run ended but these messages never came: "
                                    + ", ".join(f"{t} {n}" for t, n in sorted(missing.items())))
        if self._waiting_for_controller():
            self.get_logger().warn("the controller did not announce its totals: its streams' losses are the gaps "
                                   "in their numbering")
        self.finished = True
        self.cutoff_src_ns = time.time_ns()

    def account(self) -> None:
        """The losses, once the recording is over: per announced stream exactly ``published − recorded``
        (protocol.lost_exactly: every message of the run the bag does not hold, whether DDS never delivered it,
        it came before the recorder joined, or it was refused or dropped here); on other streams the gaps in
        their writers' numbering (SeqTracks). Sets :attr:`incomplete` (one line, '' = nothing lost) and the
        finish reason (unless a signal stopped the recording)."""
        self._write(self.stamper.flush())
        # this run's share of the announced totals (they count from each writer's start: an earlier run's
        # messages are in an earlier bag)
        self.published = {t: max(n - self._base.get(t, 0), 0) for t, n in self.announced().items()}
        for topic, n in self._gave_up.items():  # a stream without a total: what the end wait gave up on
            if topic not in self.published:
                self.lost[topic] = self.lost.get(topic, 0) + n
        self.lost.update(lost_exactly(self.published, self.kept))
        self.lost = lost = {t: n for t, n in self.lost.items() if n}  # (wmm.published names the streams covered)
        self.incomplete = ", ".join(f"{t} {n} of {self.published[t]}" if t in self.published else f"{t} {n}"
                                    for t, n in sorted(lost.items()))
        if self.finish_reason == "signal" or self.run_end is not None:
            return  # (a signal, or the next run: the reason says so already)
        if self.end is None:
            self.finish_reason = "the sim exited without announcing the end of the run" if self.finished else ""
        elif lost:
            self.finish_reason = f"the run ended ({self.end.reason}); INCOMPLETE, lost: {self.incomplete}"
        else:
            self.finish_reason = f"the run ended ({self.end.reason}), every message recorded"
        if self.end is not None and self.end.partner_changes:
            self.finish_reason += (f"; the sim found {self.end.partner_changes} controller takeover(s) "
                                   "(wmm.partner_changes): the run is not one controller's")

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
                self._store_params()
                self.get_logger().info(f"stored the {len(values)} parameters of {name}")

    def _store_params(self) -> None:
        self.bag.set_custom_data("wmm.params", yaml.safe_dump(
            {n: {"ros__parameters": nest(p)} for n, p in self._params.items()}, sort_keys=True))

    # -- end ------------------------------------------------------------------------------------------
    def finish(self) -> None:
        """Resolve what is pending, then write the index and metadata.yaml (the summary: :meth:`_store_summary`)."""
        if not self.bag.is_open:
            return
        self.account()
        missing = sorted(set(self._param_clients) - set(self._params))
        if missing:
            self.get_logger().warn(f"parameters of {', '.join(missing)} not fetched (node not running?)")
        self.bag.close()
        counts = ", ".join(f"{t} {n}" for t, n in sorted(self.bag.counts.items()))
        takeover = self.end is not None and self.end.partner_changes
        line = (f"wrote {self.bag.path} ({self.finish_reason or 'stopped'}): {counts}"
                + (f"; INCOMPLETE, lost: {self.incomplete}" if self.incomplete
                   and "INCOMPLETE" not in self.finish_reason else ""))
        if self.incomplete or takeover:  # (one severity per call site: rclpy refuses a change between calls)
            self.get_logger().error(line)
        else:
            self.get_logger().info(line)

    def _store_summary(self) -> None:
        """The run's summary in custom_data, just before the bag closes (also when writing failed)."""
        first, last = self.stamper.first_clock, self.stamper.last_clock
        if first and last:
            self.bag.set_custom_data("wmm.wall_s", repr((last[0] - first[0]) * 1e-9))
            self.bag.set_custom_data("wmm.sim_time_s", repr([first[1] * 1e-9, last[1] * 1e-9]))
        for key, value in (("wmm.lost", self.lost), ("wmm.refused", self.refused), ("wmm.foreign", self.foreign),
                           ("wmm.dropped", self.dropped), ("wmm.unwritten", self.bag.unwritten),
                           ("wmm.published", self.published), ("wmm.kept", self.kept)):
            self.bag.set_custom_data(key, json.dumps(value, sort_keys=True))
        if self.previous_run:
            self.bag.set_custom_data("wmm.previous_run_messages", json.dumps(self.previous_run, sort_keys=True))
        for key, value in (("wmm.run_start", self.run_start), ("wmm.run_end", self.run_end)):
            if value is not None:  # (one run per bag: how this one began after, or ended before, another)
                self.bag.set_custom_data(key, json.dumps(value, sort_keys=True))
        end = self.end
        if end is not None:  # the sim's count of controller takeovers (docs/safety.md): exit 4 from analyze
            self.bag.set_custom_data("wmm.partner_changes", str(end.partner_changes))
        self.bag.set_custom_data("wmm.end_of_run", json.dumps(
            None if end is None else {"mode": end.mode, "reason": end.reason, "last_stamp_ns": end.last_stamp_ns,
                                      "published": end.published, "missing": self.incomplete,
                                      "steps_per_s": end.steps_per_s, "nominal_steps_per_s": end.nominal_steps_per_s,
                                      "partner_changes": end.partner_changes,
                                      "commands_accepted": end.commands_accepted,
                                      "commands_refused": end.commands_refused,
                                      "controller_published": None if self.ctrl_end is None
                                      else self.ctrl_end.published}, sort_keys=True))


def _drain(executor, node: RecorderNode, stops: list[int]) -> None:
    """Take what DDS has already delivered: until nothing came for drain_s, or (after a signal, the stack
    still running) until messages published after the request arrive on the subscriptions; at most 10 s."""
    idle_s = node.p["drain_s"]  # (a recorder far behind a sim that exited drains its backlog: while it progresses)
    t_end = time.monotonic() + (10.0 if stops[0] else END_MAX_S)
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

    try:  # the params files, as every node checks them (nodes.spin.run_main), and this node's own section
        preflight(sys.argv if args is None else args, {NODE_NAME: {s.name: s for s in RECORDER_PARAMS}})
    except ConfigError as err:
        print(f"{NODE_NAME}: error: {err}", file=sys.stderr)
        return 2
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
    if node.p["priority"]:  # every thread, DDS's receive threads too: a starved receive thread overflows its
        own_process()       # shared-memory port and the writer repairs only at heartbeat pace (module docstring)
        set_realtime_priority(node.p["priority"], node.get_logger(), all_threads=True)
    code = 0
    never = Future()
    loop, looped = None, []
    try:
        while not stops[0] and not node.finished:
            subs = list(node._subs.values())  # noqa: SLF001 - /clock joins once the streams are matched
            if subs and hot_loop_enabled():  # the recorded streams off their own wait set (nodes.spin)
                if subs != looped:  # (rebuilt when a subscription joins: /clock, a discovered topic)
                    loop, looped = HotLoop(executor, subs, batch=HOT_BATCH), subs
                loop.spin_until(never, timeout_s=0.5)
            else:
                executor.spin_once(timeout_sec=0.1)
        if stops[0]:
            node.finish_reason = "signal"
        _drain(executor, node, stops)
    except BagError as err:
        unwritten = ", ".join(f"{t} {n}" for t, n in sorted(node.bag.unwritten.items()))
        span = node.bag.span_s
        holds = f"t = {span[0]:.3f}–{span[1]:.3f} s" if span else "no message"
        node.get_logger().error(f"{err}: it holds {holds}; not written: {unwritten or 'nothing'}, and nothing "
                                "after (recording stopped)")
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
