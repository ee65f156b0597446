"""`wmm_sim`: the plant as a ROS 2 node, clock master of the stack.

Publishes /clock, joint_states and odom (layouts in :mod:`wmm_control.nodes.messages`), applies the
controller's stamped commands (wmm_controller/joint_commands) and, in realtime, Float64MultiArray commands
(wmm_controller/commands), saturated; offers ``~/pause`` (std_srvs/SetBool), ``~/step`` and ``~/reset``
(std_srvs/Trigger). The plant is whatever ``plant`` names (:func:`wmm_sim.plants.make_plant`). What it accepts
follows :mod:`wmm_control.protocol` (docs/protocol.md): commands from one writer only, each checked.

Modes (parameter ``mode``):

- ``lockstep``: once a controller is matched on the state and command topics (and every node in
  ``wait_for_subscribers`` subscribes to every stream), and no other sim publishes /clock, publish /clock t_k,
  joint_states, odom; step the plant on the command that answers that state (its stamp, the actuators'
  names, the echo of the state's sequence number), and on nothing else: a wrong, late or foreign command is
  refused, counted and never consumed. While it waits, the state is offered again every ``reoffer_period``
  (a restarted controller picks the run up). No timer or sleep is on the stepping path: the run is
  deterministic and as fast as the loop allows.
- ``realtime``: once a controller answered the state of t = 0 (``wait_for_controller``), sim time follows
  wall time: the state of t_k is published at the deadline t_0 + k dt of the monotonic clock, and the step
  from t_k to t_{k+1} applies the newest command, or zero effort when that command is older than
  ``command_timeout`` (the watchdog, reported in /diagnostics). The steps run on a thread of their own with
  absolute-deadline sleeps (an rclpy timer on the executor reached only ~830 Hz at 1 kHz on a loaded 2-core
  machine). That thread also takes the commands itself (so a command's age is counted from the step that
  first saw it), and **steps ahead**: as soon as the stamped command that answers the state just published
  arrives, it steps the plant and encodes the next state, which then waits for its deadline; without that
  answer by the deadline (a missed period, counted as ``events/missed_periods``; or an unstamped
  Float64MultiArray command) it steps at the deadline with the newest command. Either way the step applies
  the command over [t_k, t_{k+1}], as lockstep does; stepping ahead only takes the plant's step and the
  encoding off the path between a state and its answer, which must fit in one period. The executor serves
  services, parameters and diagnostics, and one lock guards the state the two threads share (a
  wmm_sim.fair_lock.FairLock: between two steps the stepping thread lets a waiting callback in first,
  so a loop that runs behind never starves them). A step more than ``REALTIME_MAX_LAG_PERIODS`` late drops
  the missed periods (counted as ``events/overruns``) instead of stepping back to back.

Either mode stops after ``duration`` sim seconds (0 = never): no state is published after the last step,
and the process exits. Time stamps are sim time, t_k = k dt (integer nanoseconds).
"""

from __future__ import annotations

import sys
import threading
import time

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from wmm_control.errors import ConfigError, PlantError
from wmm_control.nodes import qos
from wmm_control.nodes.diagnostics import Counters, LoopStats, diagnostic_array
from wmm_sim.fair_lock import FairLock
from wmm_control.nodes.graph import clock_error
from wmm_control.wire import CommandDecoder, JointCommandDecoder, StateEncoder, actuator_order, set_stamp
from wmm_control.nodes.ros_params import LiveParams
from wmm_control.nodes.spin import HotCallbackGroup, SubscriptionWait, drain, run_main, set_realtime_priority
from wmm_control.params import SCHEMAS
from wmm_control.protocol import (END_ACK_TIMEOUT_S, END_OF_RUN_STATUS, START_SETTLE_S, EndOfRun, Partner,
                                  PendingState, Reason, log_due)
from wmm_control.topics import canonical, publish_every
from wmm_sim.disturbance import Disturbance
from wmm_sim.plants import make_plant

__all__ = ["SimNode", "main"]

NODE_NAME = "wmm_sim"
HANDSHAKE_PERIOD_S = 0.01  # [s, wall] how often the lockstep start condition is checked
DIAGNOSTICS_PERIOD_S = 1.0  # [s, wall]
REALTIME_MAX_LAG_PERIODS = 5  # realtime: a step later than this many periods resynchronises the deadline
REALTIME_PRIORITY = 20  # realtime: SCHED_FIFO priority of the stepping thread, where the OS permits it
REALTIME_SWITCH_INTERVAL_S = 2e-4  # realtime: the GIL hand-over interval (CPython's default 5 ms > dt)
GIVE_WAY_CHECK_S = 0.25  # [s, wall] until its first step, a sim looks this often for another /clock publisher
COMMAND_PARTNER_TIMEOUT_S = 1.0  # [s, wall] a controller silent this long is given up (a restarted one pairs)
COMMAND_WINDOW = 64  # the partner's next sequence numbers a stamped command may carry (protocol.Partner)
STALL_REPORT_S = 1.0  # [s, wall] a state unanswered this long is a WARN on /diagnostics
END_ACK_STOPPED_S = 2.0  # [s, wall] the same wait when a signal stopped the run (the stack is being stopped)
REFUSE_LINGER_S = 2.0  # [s, wall] a sim refusing to start stays (idle, ERROR) this long before it exits


def _seq(info) -> int | None:
    return info.get("publication_sequence_number") if info else None


class SimNode(Node):
    """The sim node; ``finished`` completes after ``duration`` sim seconds (``exit_code`` 1 on a PlantError)."""

    def __init__(self, *, context=None, parameter_overrides=None):
        super().__init__(NODE_NAME, context=context, parameter_overrides=parameter_overrides)
        self._lock = FairLock()  # realtime: stepping thread vs executor callbacks (fair to the callbacks)
        self.params = LiveParams(self, SCHEMAS[NODE_NAME], validate=self._validate,
                                 on_accepted=self._locked(self._apply))
        P = self.params.values
        self.mode = P["mode"]
        self.plant = make_plant(P)
        plant = self.plant
        desc = plant.robot.desc
        self.dt_ns = int(round(plant.dt * 1e9))
        if abs(self.dt_ns * 1e-9 - plant.dt) > 1e-12:
            raise ConfigError(f"dt = {plant.dt} s is not a whole number of nanoseconds")
        self.steps = int(round(P["duration"] / plant.dt)) if P["duration"] > 0 else None
        if self.mode == "lockstep" and P["publish_rate_hz"] > 0:
            raise ConfigError(f"publish_rate_hz: lockstep publishes every step (one command per "
                              f"state); expected 0, got {P['publish_rate_hz']}")
        rate = P["publish_rate_hz"]
        self._publish_every = publish_every(plant.dt, rate)
        self._tau_max0 = np.array(plant.tau_max, dtype=float)
        self._tau_limit = np.minimum(P["limits.torque"], self._tau_max0)
        note = desc.torque_rating_note(P["limits.torque"])
        if note:
            self.get_logger().warn(note)
        self._encoder = StateEncoder(desc)
        self._decoder = CommandDecoder(actuator_order(desc, P["actuators"]))
        self._jdecoder = JointCommandDecoder(list(desc.actuators))
        self._zero = np.zeros(desc.p)
        self._pending = PendingState()  # lockstep (and the realtime start): the state waiting for its answer
        self._js_seq = 0  # joint_states messages published = the sequence number of the last one
        self._clock_seq = 0  # /clock messages published (the same for /clock)
        self._last_state_ns: int | None = None  # stamp of the last state published
        self._end_announced = False
        self._state_bytes: tuple[bytes, bytes] | None = None  # the last state published (for re-offers)
        self._jcmd_partner = Partner(max_gap=COMMAND_WINDOW, timeout_s=COMMAND_PARTNER_TIMEOUT_S)
        self._array_partner = Partner(max_gap=1, timeout_s=COMMAND_PARTNER_TIMEOUT_S)
        self._ready_since: float | None = None
        self._give_way_check_s = 0.0
        self.clock_error = ""

        self._clock_pub = self.create_publisher(ClockMsg, qos.CLOCK, qos.CLOCK_QOS)
        self._js_pub = self.create_publisher(JointState, qos.JOINT_STATES, qos.STATE_QOS)
        self._odom_pub = self.create_publisher(Odometry, qos.ODOM, qos.STATE_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, qos.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        self._markers = None  # visualization_msgs/MarkerArray of the robot (wmm_sim.nodes.markers), viz_rate_hz > 0
        if P["viz_rate_hz"] > 0:
            from wmm_sim.nodes.markers import SimMarkers

            self._markers = SimMarkers(self, desc, rate_hz=P["viz_rate_hz"], dt=plant.dt,
                                       state=self._viz_state if self.mode == "realtime" else None)
        self._cmd_group = HotCallbackGroup()
        self._jcmd_sub = self.create_subscription(JointState, qos.JOINT_COMMANDS, self._on_joint_command,
                                                  qos.COMMAND_READER_QOS, raw=True, callback_group=self._cmd_group)
        self._cmd_sub = self.create_subscription(Float64MultiArray, qos.COMMANDS, self._on_command,
                                                 qos.COMMAND_READER_QOS, raw=True, callback_group=self._cmd_group)
        # lockstep: the commands are served by nodes.spin.HotLoop under `ros2 run`; realtime: by the
        # stepping thread itself, at each step (nodes.spin.drain)
        self.hot_subscriptions = [self._jcmd_sub, self._cmd_sub] if self.mode == "lockstep" else []
        self.create_service(SetBool, "~/pause", self._locked(self._on_pause))
        self.create_service(Trigger, "~/step", self._locked(self._on_step))
        self.create_service(Trigger, "~/reset", self._locked(self._on_reset))

        self.finished = Future()
        self.exit_code = 0
        self.k = 0  # index of the current state, t_k = k dt
        self.started = False
        self.paused = False
        self._held: np.ndarray | None = None  # lockstep: the command for state k, held while paused
        self._step_budget = 0  # lockstep: steps granted by ~/step while paused
        self._tau_applied: np.ndarray | None = None
        self._cmd = np.zeros(desc.p)  # realtime: newest command, its arrival [s, monotonic] and its stamp
        self._cmd_wall: float | None = None
        self._cmd_stamp_ns: int | None = None  # (None: an unstamped Float64MultiArray command)
        self._step_wall: float | None = None  # realtime: when the last step took its command [s, monotonic]
        self.step_fresh = False  # realtime: the last step applied a command that arrived after the step before it
        self._ahead: tuple | None = None  # realtime: (t_ns, js, odom) of a step taken ahead, published at its
        #                                   deadline (js, odom None: a step whose state is not published)
        self._clock_ns = 0  # the sim time in force: the stamp of the last /clock published
        self.deadline_ns = 0  # realtime: the deadline [ns, monotonic] of the period being published
        self.watchdog_active = False
        self.watchdog_steps = 0  # realtime: steps applied with zero effort by the watchdog (since the start)
        self.rejected = Counters()
        self.events = Counters()
        self._stats = LoopStats("step")
        self._waiting_for = "start"
        self._wall0 = 0.0
        self._diag_sim0, self._diag_wall0 = 0.0, time.monotonic()

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._steady = steady
        self._handshake_timer = self.create_timer(HANDSHAKE_PERIOD_S, self._check_start, clock=steady)
        self.create_timer(min(0.1, P["reoffer_period"] / 2), self._locked(self._reoffer), clock=steady)
        self._step_timer = None  # (kept for subclasses; the realtime steps run on _step_thread)
        self._step_thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.realtime_started = Future()  # done when the realtime stepping thread starts
        self.composed_subscriptions: list = []  # stack_node (realtime): served by the stepping thread after each state
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._on_diagnostics_timer, clock=steady)
        self.get_logger().info(f"{self.mode} sim, plant {plant.name}, dt {plant.dt} s, "
                               f"duration {P['duration']} s: waiting for the controller")

    def _locked(self, callback):
        """``callback`` run under the lock shared with the realtime stepping thread."""
        def run(*args):
            with self._lock:
                return callback(*args)
        return run

    # -- parameters ---------------------------------------------------------------------------------------
    def _validate(self, cand: dict, changed: set[str]) -> None:
        if "limits.torque" in changed and cand["limits.torque"] > float(np.max(self._tau_max0)) + 1e-12:
            raise ConfigError(f"limits.torque: can only be lowered while running (the plant saturates at "
                              f"{np.max(self._tau_max0):g} N m from start-up), got {cand['limits.torque']}")
        if any(k.startswith("disturbance.") for k in changed) and not hasattr(self.plant, "disturbance"):
            raise ConfigError(f"disturbance: the {self.plant.name} plant cannot change its disturbance live")

    def _apply(self, values: dict, changed: set[str]) -> None:
        self._tau_limit = np.minimum(values["limits.torque"], self._tau_max0)
        if any(k.startswith("disturbance.") for k in changed):
            self.plant.disturbance = Disturbance.from_params(values)

    # -- start ----------------------------------------------------------------------------------------------
    def _check_start(self) -> None:
        missing = self._missing()
        now = time.monotonic()
        if not missing:
            self._ready_since = self._ready_since or now
            if now - self._ready_since < START_SETTLE_S:
                missing = "discovery to settle"
        else:
            self._ready_since = None
        if not missing:
            self.clock_error = clock_error(self)
            if self.clock_error:
                self._refuse_start(self.clock_error)
                return
        if missing:
            if missing != self._waiting_for:
                self.get_logger().info(f"waiting for {missing}")
                self._waiting_for = missing
            return
        self._handshake_timer.cancel()
        self._waiting_for = ""
        self._wall0 = time.perf_counter()
        if self.mode == "lockstep":
            self.started = True
            self.get_logger().info("starting the lockstep run")
            self._publish_state()
        elif self.params.values["wait_for_controller"]:
            self._waiting_for = "the controller's answer to t = 0"
            self.get_logger().info("realtime: waiting for the controller's answer to the state of t = 0")
            self._publish_state()
        else:
            self._start_realtime()

    def _refuse_start(self, why: str) -> None:
        """Another sim runs on this domain: never step (ERROR, exit 1)."""
        self._handshake_timer.cancel()
        self._pending.clear()
        self.get_logger().error(f"{why}: refusing to start (exiting in {REFUSE_LINGER_S:g} s)")
        self.exit_code = 1
        stamp = TimeMsg()
        self._diag_pub.publish(diagnostic_array(stamp, NODE_NAME, DiagnosticStatus.ERROR, f"not started: {why}",
                                                [("sim_time_s", "0.000000"), ("steps", "0")]))
        # stay on the graph a little, never stepping: every node's once-a-second report shows the second sim
        self._refuse_timer = self.create_timer(REFUSE_LINGER_S, self._end_refused, clock=self._steady)

    def _end_refused(self) -> None:
        self._refuse_timer.cancel()
        if not self.finished.done():
            self.finished.set_result(False)

    def _start_realtime(self) -> None:
        """Realtime: the stepping thread from now on (the lock held or before spinning)."""
        self.started = True
        self._waiting_for = ""
        self._pending.clear()
        self.get_logger().info("starting the realtime run")
        sys.setswitchinterval(min(sys.getswitchinterval(), REALTIME_SWITCH_INTERVAL_S))
        # the DDS threads (receiving the commands) above any CPU-bound neighbour; the stepping thread above them
        set_realtime_priority(REALTIME_PRIORITY - 1, self.get_logger(), all_threads=True)
        self._cmd_group.claimed = True  # from now on the stepping thread takes the commands
        self._step_thread = threading.Thread(target=self._step_loop, name="wmm_sim_steps", daemon=True)
        self._step_thread.start()
        self.realtime_started.set_result(True)

    def _missing(self) -> str:
        """What the start still waits for ('' = nothing)."""
        own = {qos.CLOCK: self._clock_pub, qos.JOINT_STATES: self._js_pub, qos.ODOM: self._odom_pub}
        for topic, pub in own.items():
            if pub.get_subscription_count() < len(self.get_subscriptions_info_by_topic(topic)):
                return f"DDS to match the subscribers of {topic}"
        if self.mode == "lockstep" or self.params.values["wait_for_controller"]:
            pubs = self.get_publishers_info_by_topic(qos.JOINT_COMMANDS)
            if not pubs:
                return f"a controller publishing {qos.JOINT_COMMANDS}"
            if self._jcmd_sub.get_publisher_count() < len(pubs):
                return f"DDS to match the publishers of {qos.JOINT_COMMANDS}"
            # a controller: a publisher of joint_commands that also reads both state topics (others, e.g. a
            # stray `ros2 topic pub`, are not waited for: their commands are refused as foreign)
            readers = [{i.node_name for i in self.get_subscriptions_info_by_topic(topic)}
                       for topic in (qos.JOINT_STATES, qos.ODOM)]
            if not {i.node_name for i in pubs} & readers[0] & readers[1]:
                return f"a node publishing {qos.JOINT_COMMANDS} to subscribe to {qos.JOINT_STATES} and {qos.ODOM}"
        for name in self.params.values["wait_for_subscribers"]:
            for topic in qos.STACK_STREAMS:
                if name not in {i.node_name for i in self.get_subscriptions_info_by_topic(topic)}:
                    return f"{name} to subscribe to {topic}"
        return ""

    # -- stepping -------------------------------------------------------------------------------------------
    def _publish_state(self) -> None:
        """/clock t_k, then /joint_states and /odom of t_k (in this order: the recorder stamps commands with
        the sim time in force when they were published, so /clock t_k must precede the state they answer)."""
        self._publish_encoded(self.k * self.dt_ns, *self._encode_state())
        if self._markers is not None and self.mode == "lockstep":  # while the controller computes its answer
            plant = self.plant
            self._markers.on_state(self.k, self.k * self.dt_ns, plant.q, plant.wheel_angles)

    def _encode_state(self) -> tuple[bytes, bytes]:
        """(joint_states, odom) of the plant now (t_k)."""
        plant = self.plant
        rates = getattr(plant, "wheel_rates", None)
        if rates is None:
            rates = plant.robot.dynamics.wheel_rates(plant.q, plant.v)
        return self._encoder.encode(self.k * self.dt_ns, plant.q, plant.v, plant.wheel_angles, rates,
                                    self._tau_applied)

    def _publish_clock(self, t_ns: int) -> None:
        self._clock_pub.publish(self._encoder.clock(t_ns))
        self._clock_seq += 1
        self._clock_ns = t_ns

    def _publish_encoded(self, t_ns: int, js: bytes | None, odom: bytes | None) -> None:
        """/clock t_ns, then the state of t_ns (unless None: a step whose state is not published)."""
        self._publish_clock(t_ns)
        if js is not None:
            self._offer(t_ns, js, odom)

    def _viz_state(self):
        """Realtime markers: (t_ns, q, wheel angles) of the plant now, copied under the stepping lock."""
        with self._lock:
            plant = self.plant
            return self.k * self.dt_ns, np.array(plant.q), np.array(plant.wheel_angles)

    def _offer(self, t_ns: int, js: bytes, odom: bytes) -> None:
        """Publish the state of t_ns and wait for its answer (lockstep; realtime: the state of t = 0)."""
        self._state_bytes = (js, odom)
        self._js_seq += 1  # each writer numbers its samples 1, 2, 3, …: this is the sequence number of js
        self._last_state_ns = t_ns
        if self.mode == "lockstep" or not self.started:
            self._pending.offer(t_ns, self._js_seq, time.monotonic())
        self._js_pub.publish(js)
        self._odom_pub.publish(odom)

    def _reoffer(self) -> None:
        """Steady timer: publish the pending state again when its answer is overdue (a restarted controller,
        a lost answer); the controller answers a re-offer of a state it answered with the same command.
        Until its first step, the sim also gives way to another sim it discovers late (never steps)."""
        pend = self._pending
        if not pend.waiting or self._state_bytes is None or self.finished.done():
            return
        now = time.monotonic()
        if self.k == 0 and now - self._give_way_check_s >= GIVE_WAY_CHECK_S:
            self._give_way_check_s = now
            self.clock_error = clock_error(self)
            if self.clock_error:
                self._refuse_start(self.clock_error)
                return
        if time.monotonic() - pend.offered_s >= self.params.values["reoffer_period"]:
            self.events.add("reoffers")
            self._offer(pend.stamp_ns, *self._state_bytes)

    def _advance(self, tau: np.ndarray) -> None:
        """Lockstep: one plant step under tau, then the next state (unless the run ended)."""
        if self._plant_step(tau):
            self._publish_state()

    def _plant_step(self, tau: np.ndarray) -> bool:
        """One plant step under tau (clipped to the live limit); False when the run ended with it (the last
        step, or a plant error)."""
        self._stats.start()
        try:
            self._tau_applied = self.plant.step(np.clip(tau, -self._tau_limit, self._tau_limit))
        except PlantError as err:
            self.get_logger().error(f"{err}: stopping")
            self.exit_code = 1
            self._publish_plant_error(str(err))
            self._finish()
            return False
        finally:
            self._stats.stop()
        self.k += 1
        if self.steps is not None and self.k >= self.steps:
            self._finish()
            return False
        return True

    def _finish(self) -> None:
        self._pending.clear()
        self._ahead = None
        if self._step_timer is not None:
            self._step_timer.cancel()
        wall = time.perf_counter() - self._wall0
        self.get_logger().info(f"finished: {self.k} steps ({self.k * self.plant.dt:.3f} s sim) in {wall:.2f} s "
                               f"wall, {self.k / max(wall, 1e-9):.0f} steps/s")
        self._publish_extra_metrics()
        self._announce_end("finished" if self.exit_code == 0 else "plant_error")
        self._await_readers()
        if not self.finished.done():
            self.finished.set_result(self.exit_code == 0)
        self._publish_last_diagnostics()

    def _announce_end(self, reason: str) -> None:
        """The end-of-run announcement on /diagnostics (protocol.EndOfRun: what a complete record holds), once."""
        if self._end_announced:
            return
        self._end_announced = True
        end = EndOfRun(self.mode, reason, self._last_state_ns,
                       {canonical(qos.CLOCK): self._clock_seq, canonical(qos.JOINT_STATES): self._js_seq,
                        canonical(qos.ODOM): self._js_seq})  # the root-namespace names, whatever the namespace
        stamp = TimeMsg()
        set_stamp(stamp, self.k * self.dt_ns)
        self._diag_pub.publish(diagnostic_array(stamp, NODE_NAME, DiagnosticStatus.OK, reason, end.values(),
                                                name=END_OF_RUN_STATUS))

    def _await_readers(self, timeout_s: float = END_ACK_TIMEOUT_S) -> None:
        """At the end: wait (bounded) until every reliable reader acknowledged the last states and clocks, so that a
        recorder gets the run's tail before the sim's writers go away."""
        from rclpy.duration import Duration

        deadline = time.monotonic() + timeout_s  # one deadline for all (a dead reader never acknowledges)
        for pub in (self._diag_pub, self._clock_pub, self._js_pub, self._odom_pub):
            try:
                left = max(deadline - time.monotonic(), 0.0)
                if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                    self.events.add("end_not_acknowledged")
            except Exception as err:  # noqa: BLE001 - the context going away at shutdown
                self.get_logger().debug(f"end acknowledgement not awaited: {err}")
                return

    def _publish_last_diagnostics(self) -> None:
        """The final counts on /diagnostics (the 1 Hz report may be up to a second old at the end)."""
        from rclpy.duration import Duration

        try:
            self.publish_diagnostics()
            self._diag_pub.wait_for_all_acked(Duration(seconds=1))
        except Exception as err:  # noqa: BLE001 - the context going away at shutdown
            self.get_logger().debug(f"last /diagnostics not published: {err}")

    def _publish_plant_error(self, what: str) -> None:
        """The reason the run stopped, as an ERROR status on /diagnostics (so that the bag says why)."""
        from rclpy.duration import Duration

        stamp = TimeMsg()
        set_stamp(stamp, self.k * self.dt_ns)
        self.events.add("plant_errors")
        self._diag_pub.publish(diagnostic_array(stamp, NODE_NAME, DiagnosticStatus.ERROR, f"plant error: {what}",
                                                [("sim_time_s", f"{self.k * self.plant.dt:.6f}"),
                                                 ("steps", str(self.k))]))
        self._diag_pub.wait_for_all_acked(Duration(seconds=2))

    def _publish_extra_metrics(self) -> None:
        """plant.extra_metrics() once, at the end of the run, for the bag: status "wmm_sim: extra_metrics" on
        /diagnostics, values JSON-encoded (read by wmm_control.bag.reader; added by the bags engineer)."""
        import json

        from rclpy.duration import Duration

        extra = self.plant.extra_metrics() if hasattr(self.plant, "extra_metrics") else {}
        if not extra:
            return
        stamp = TimeMsg()
        set_stamp(stamp, self.k * self.dt_ns)
        self._diag_pub.publish(diagnostic_array(stamp, NODE_NAME, DiagnosticStatus.OK, "end of run",
                                                [(k, json.dumps(v)) for k, v in extra.items()],
                                                name=f"{NODE_NAME}: extra_metrics"))
        self._diag_pub.wait_for_all_acked(Duration(seconds=2))

    def _on_joint_command(self, msg: bytes, info: dict | None) -> None:
        """wmm_controller/joint_commands: lockstep steps on the answer to the pending state, and nothing else;
        realtime keeps the newest (the first answer to t = 0 starts the run). The partner moves on only with a
        command whose content is accepted (a foreign burst through its numbering never takes its place)."""
        seq, now = _seq(info), time.monotonic()
        partner = self._jcmd_partner
        if not partner.check(seq, now):
            self._log_rejected(Reason.FOREIGN_PUBLISHER)
            return
        dec = self._jdecoder
        reason = dec.decode(msg)
        if reason:
            self._log_rejected(reason)
            return
        if self.finished.done():
            self.events.add("command_after_end")
            return
        if self.mode == "realtime" and self.started:
            if dec.stamp_ns > self._clock_ns:  # (the sim time in force: a step taken ahead is not yet in force)
                self._log_rejected(Reason.COMMAND_FUTURE)
                return
            partner.accept(seq, now)
            with self._lock:
                self._cmd[:] = dec.tau
                self._cmd_wall = time.monotonic()
                self._cmd_stamp_ns = dec.stamp_ns
            return
        reason = self._pending.answer(dec.stamp_ns, dec.echo)
        if reason:
            if self._pending.answered_before(dec.stamp_ns, dec.echo):
                self.events.add("late_answer")  # a second answer to a re-offered state: harmless, not consumed
            else:
                self._log_rejected(reason)
            return  # never consumed; the partner moves on only with an answer it took
        partner.accept(seq, now)
        self._pending.clear(answered=True)
        if self.mode == "realtime":  # the answer to t = 0: the run starts with it
            self._cmd[:] = dec.tau
            self._cmd_wall = time.monotonic()
            self._cmd_stamp_ns = dec.stamp_ns
            self._start_realtime()
            return
        tau = dec.tau
        if self.paused and not self._step_budget:
            self._held = tau.copy()
            return
        if self._step_budget:
            self._step_budget -= 1
        self._advance(tau)

    def _on_command(self, msg: bytes, info: dict | None) -> None:
        """wmm_controller/commands (Float64MultiArray): a realtime input; refused (counted) in lockstep."""
        reason = self._decoder.decode(msg)
        if reason:
            self._log_rejected(reason)
            return
        if self.mode == "lockstep":
            self._log_rejected(Reason.COMMAND_ARRAY_IN_LOCKSTEP)
            return
        if not self._array_partner.admit(_seq(info), time.monotonic()):
            self._log_rejected(Reason.FOREIGN_PUBLISHER)
            return
        with self._lock:
            self._cmd[:] = self._decoder.tau
            self._cmd_wall = time.monotonic()
            self._cmd_stamp_ns = None

    def _realtime_command(self) -> np.ndarray:
        """The newest command, or zero effort when it is older than command_timeout (watchdog)."""
        fresh = self._cmd_wall is not None and \
            time.monotonic() - self._cmd_wall <= self.params.values["command_timeout"]
        if fresh == self.watchdog_active:  # state change
            self.watchdog_active = not fresh
            if self.watchdog_active:
                self.events.add("watchdog_trips")
                self.get_logger().warning("no fresh command: applying zero effort (watchdog)")
            else:
                self.get_logger().info("commands are back")
        if not fresh:
            self.watchdog_steps += 1
        return self._cmd if fresh else self._zero

    def _take_commands(self) -> None:
        """Realtime: the commands that arrived since the last look, the newest kept (the lock held)."""
        if self._cmd_group.claimed:
            drain(self._jcmd_sub)
            drain(self._cmd_sub)

    def _new_command(self) -> bool:
        """Realtime: a command arrived after the last step took its own."""
        return self._cmd_wall is not None and (self._step_wall is None or self._cmd_wall > self._step_wall)

    def _answered(self) -> bool:
        """Realtime: the newest command is the answer to the state published last (the plant still at it), and
        arrived after the step before (the step ahead is due)."""
        t_ns = self.k * self.dt_ns
        return self._cmd_stamp_ns == t_ns and self._last_state_ns == t_ns and self._new_command()

    def _try_step_ahead(self) -> bool:
        """Realtime, before the deadline: take the commands; step ahead on the answer to the state published
        last. True once the step of this period is taken (now or earlier)."""
        with self._lock:
            self._take_commands()
            if self._ahead is None and not self.paused and not self.finished.done() and self._answered():
                self._step_realtime()
            return self._ahead is not None

    def _on_step_timer(self) -> None:
        """Realtime, at the deadline of t_{k+1}: the step of this period if it was not taken ahead (the newest
        command, whatever its stamp: a missed period when no new one arrived), then /clock and the state of
        t_{k+1} (called by the stepping thread every dt)."""
        with self._lock:
            self._take_commands()
            if self.paused or self.finished.done():
                return
            if self._ahead is None:
                self._step_realtime()
            self._publish_ahead()
            for sub in self.composed_subscriptions:  # stack_node: the controller's state, its tick, its command
                drain(sub)

    def _step_realtime(self) -> None:
        """Realtime: one step with the newest command (the lock held); its state (every publish_rate_hz) is
        encoded now and published at its deadline by _publish_ahead."""
        self.step_fresh = self._new_command()
        if not self.step_fresh and not self.paused:  # (~/step while paused: no period to miss)
            self.events.add("missed_periods")
        self._step_wall = time.monotonic()
        if self._plant_step(self._realtime_command()):
            js = odom = None
            if self.k % self._publish_every == 0:
                js, odom = self._encode_state()
            self._ahead = (self.k * self.dt_ns, js, odom)

    def _publish_ahead(self) -> None:
        """Realtime: publish the step taken (its /clock, and its state unless decimated)."""
        if self._ahead is not None:
            ahead, self._ahead = self._ahead, None
            self._publish_encoded(*ahead)

    def _step_loop(self) -> None:
        """Realtime: until each deadline t_0 + i dt of the monotonic clock, wait for the commands (the step
        taken ahead on the answer); at the deadline, _on_step_timer."""
        period = self.dt_ns
        deadline = time.monotonic_ns() + period
        max_lag = REALTIME_MAX_LAG_PERIODS * period
        set_realtime_priority(REALTIME_PRIORITY, self.get_logger())
        subs = [self._jcmd_sub, self._cmd_sub]
        waiter = SubscriptionWait(subs, self.context)
        try:
            while not self._stop.is_set() and not self.finished.done() and self.context.ok():
                while not self._try_step_ahead():
                    wait = deadline - time.monotonic_ns()
                    if wait <= 0:
                        break
                    with self._jcmd_sub.handle, self._cmd_sub.handle:
                        waiter.wait(wait)
                wait = deadline - time.monotonic_ns()
                if wait > 0:
                    time.sleep(wait * 1e-9)
                elif -wait > max_lag:
                    with self._lock:
                        self.events.add("overruns")
                    deadline = time.monotonic_ns()
                self.deadline_ns = deadline
                self._on_step_timer()
                self._lock.yield_to_waiters()  # services, parameters, /diagnostics first (never starved)
                deadline += period
        except Exception as err:  # noqa: BLE001 - shutdown races (context gone while publishing)
            if self.context.ok() and not self._stop.is_set():
                self.get_logger().error(f"realtime stepping stopped: {err}")

    def destroy_node(self) -> None:
        """Stop the realtime stepping thread (if any), announce the end of a run stopped early (a signal), then
        destroy the node."""
        self._stop.set()
        thread = self._step_thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0)
        if self.started and not self._end_announced and self.context.ok():
            try:
                with self._lock:
                    self._announce_end("stopped")
                    self._await_readers(END_ACK_STOPPED_S)
            except Exception as err:  # noqa: BLE001 - the context going away at shutdown
                self.get_logger().debug(f"end of run not announced: {err}")
        super().destroy_node()

    # -- services -------------------------------------------------------------------------------------------
    def _on_pause(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        self.paused = bool(request.data)
        response.success = True
        if self.paused:
            response.message = f"paused at t = {self.k * self.plant.dt:.6f} s"
        else:
            response.message = "running"
            self._stats.restart()
            self._step_budget = 0
            if self._held is not None:
                tau, self._held = self._held, None
                self._advance(tau)
        self.get_logger().info(response.message)
        return response

    def _on_step(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self.paused:
            response.success, response.message = False, "not paused: ~/step advances one control period while paused"
        elif self.finished.done():
            response.success, response.message = False, "the run has finished"
        elif self.mode == "realtime":
            if self._ahead is None:  # (else: the step taken ahead before the pause is published now)
                self._step_realtime()
            self._publish_ahead()
            response.success, response.message = True, f"stepped to t = {self.k * self.plant.dt:.6f} s"
        elif self._held is not None:
            tau, self._held = self._held, None
            self._advance(tau)
            response.success, response.message = True, f"stepped to t = {self.k * self.plant.dt:.6f} s"
        else:
            self._step_budget += 1
            response.success = True
            response.message = f"will step when the command for t = {self.k * self.plant.dt:.6f} s arrives"
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.finished.done():
            response.success, response.message = False, "the run has finished"
            return response
        self.plant.reset()
        self._ahead = None  # (a step taken ahead of the reset is gone with it)
        self._pending.clear()  # an answer to a state before the reset no longer answers anything
        self._held = None
        self._step_budget = 0
        self._tau_applied = None
        self.k = 0
        self._stats.restart()
        self.events.add("resets")
        if self.started:
            self._publish_state()
        response.success, response.message = True, "reset to q0, t = 0"
        self.get_logger().info(response.message)
        return response

    # -- diagnostics ----------------------------------------------------------------------------------------
    def _log_rejected(self, reason: Reason) -> None:
        n = self.rejected.add(reason)
        if log_due(n):  # 1st, 2nd, 4th, 8th, ... occurrence: rate-limited by doubling
            self.get_logger().warning(f"refused a command ({reason}, {n} so far)")

    def _on_diagnostics_timer(self) -> None:
        """About once a second: the graph check outside the lock (the realtime stepping thread needs it), then
        the report under it."""
        self.clock_error = clock_error(self)
        with self._lock:
            self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        """One /diagnostics report (the timer calls it about once a second)."""
        now = time.monotonic()
        t = self.k * self.plant.dt
        rtf = (t - self._diag_sim0) / max(now - self._diag_wall0, 1e-9)
        self._diag_sim0, self._diag_wall0 = t, now
        pend = self._pending
        waited = now - pend.since_s if pend.waiting else 0.0
        values = [("mode", self.mode), ("plant", self.plant.name), ("sim_time_s", f"{t:.6f}"),
                  ("steps", str(self.k)), ("realtime_factor", f"{rtf:.3f}"), ("paused", str(self.paused)),
                  ("waiting_for", self._waiting_for), ("watchdog_active", str(self.watchdog_active)),
                  ("watchdog_steps", str(self.watchdog_steps)),
                  ("answer_wait_s", f"{waited:.3f}"), ("controller_pairings", str(self._jcmd_partner.pairings)),
                  ("clock_error", self.clock_error),
                  *self._stats.report(), *self.rejected.items_as("rejected"), *self.events.items_as("events")]
        level, message = DiagnosticStatus.OK, "running"
        if self.clock_error:
            level, message = DiagnosticStatus.ERROR, self.clock_error
        elif self._waiting_for:
            level, message = DiagnosticStatus.WARN, f"waiting for {self._waiting_for}"
        elif waited > STALL_REPORT_S and not self.paused:
            level, message = DiagnosticStatus.WARN, (f"waiting {waited:.1f} s for the answer to the state of "
                                                     f"t = {pend.stamp_ns * 1e-9:.6f} s (offered {pend.offers} times)")
        elif self.finished.done():
            message = "finished"
        elif self.watchdog_active:
            level, message = DiagnosticStatus.WARN, "watchdog: no fresh command, zero effort"
        elif self.paused:
            message = "paused"
        stamp = TimeMsg()
        set_stamp(stamp, self.k * self.dt_ns)
        self._diag_pub.publish(diagnostic_array(stamp, NODE_NAME, level, message, values))


def main(args: list[str] | None = None) -> int:
    """`ros2 run wmm_control sim_node [--ros-args --params-file FILE ...]`."""
    return run_main(NODE_NAME, lambda: SimNode(), args)


if __name__ == "__main__":
    raise SystemExit(main())
