"""`wmm_controller`: the control law of :func:`wmm_control.control.make_controller` as a ROS 2 node.

State in (joint_states + odom of one stamp, :class:`~wmm_control.nodes.messages.StateDecoder`), the preview
window in (reference), the stamped command out (wmm_controller/joint_commands, protocol v2: the stamp and the
echo of the state answered; optionally also wmm_controller/commands as Float64MultiArray), plus
wmm_controller/internals (one per tick, after the command; realtime: every ``internals_every``-th tick) and
/diagnostics (about 1 Hz). The rules for what is accepted are
:mod:`wmm_control.protocol` (docs/protocol.md):

- Only the sim it paired with: states from another writer are ``foreign_publisher``; a second /clock
  publisher on the graph is an ERROR on /diagnostics.
- ``mode: lockstep``: one tick per state, stamped t_k, answering it (the sim steps on nothing else). A state
  that cannot be used from the partner (non-finite, …) is answered with zero effort; a re-offer of the state
  answered last gets the same answer again (a restarted sim, a lost answer); a state the preview window does
  not cover yet waits for a window that does (``reference_wait``).
- ``mode: realtime``: a timer at ``rate_hz`` on sim time (:class:`~wmm_control.nodes.slow_clock.SimTimeTimer`,
  ticked as soon as the state of its tick time arrives) runs the law on the newest state (depth-1 readers:
  never a backlog); zero effort when that state is older than ``state_timeout`` (``stale``), invalid, or not
  covered by the window. Nothing is published before the first law tick: the realtime sim waits for that
  answer to t = 0 before it steps. Ticks on a state more than two periods old and skipped ticks are
  counted and reported (WARN above 1 %, ERROR above 10 % of the ticks of a report).
- A window that does not cover the current time never replaces one that does (``reference_not_covering``).
- Sim time going backwards to 0 (the sim was reset) resets the adaptive state.
- A tick whose law output τ_cmd is non-finite (a law failure: the law answers zero effort and does not advance
  its state) is counted (``law_failures`` on /diagnostics, ERROR while they occur, and in every internals
  message) and logged rate-limited with the first non-finite signal of the law
  (:data:`~wmm_control.control.neural_ppf.LAW_SIGNALS`).
- ``ros2 param set``: the complete new parameter set is validated first (types and ranges, then the law's
  own ``configure`` on a copy of the controller: lengths, signs, SPR (48); then (17) for the current
  error with the new envelope) and refused with the reason, or accepted and applied at the next tick.
  Parameters that are not live (and ``use_sim_time``) are read-only.
"""

from __future__ import annotations

import copy
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from wmm_control.control import make_controller
from wmm_control.control.neural_ppf import LAW_SIGNALS
from wmm_control.errors import ConfigError, WmmError
from wmm_control.model.robot import build_robot
from wmm_control.nodes import qos
from wmm_control.nodes.diagnostics import Counters, LoopStats, diagnostic_array
from wmm_control.nodes.graph import clock_error
from wmm_control.nodes.reference_msgs import read_reference
from wmm_control.wire import CommandEncoder, InternalsEncoder, JointCommandEncoder, StateDecoder, actuator_order
from wmm_control.nodes.ros_params import LiveParams, default_use_sim_time
from wmm_control.nodes.slow_clock import SimTimeTimer, StateClock
from wmm_control.nodes.spin import HotCallbackGroup, run_main, set_realtime_priority
from wmm_control.params import SCHEMAS
from wmm_control.protocol import Partner, Reason, log_due

__all__ = ["ControllerNode", "main"]

NODE_NAME = "wmm_controller"
DIAGNOSTICS_PERIOD_S = 1.0  # [s, wall]
CLOCK_POLL_PERIOD_S = 0.01  # [s, wall] lockstep: how often the node clock is set from the state stamps
STATE_PARTNER_TIMEOUT_S = 1.0  # [s, wall] a sim silent this long is given up (the next states pair anew)
REFERENCE_PARTNER_TIMEOUT_S = 3.0  # [s, wall] the same for the reference node (it republishes every second)
REALTIME_MAX_GAP = 100_000  # realtime: the depth-1 readers skip samples; a larger jump is another writer
BEHIND_PERIODS = 2  # realtime: a tick on a state older than this many periods is "behind"
REALTIME_PRIORITY = 15  # realtime: SCHED_FIFO priority of the node's thread where permitted (below the sim's 20)
_PPF_KEYS = ("ppf.a", "ppf.b", "ppf.p", "ppf.mu0", "ppf.mu_inf", "ppf.lambda")


def _seq(info) -> int | None:
    return info.get("publication_sequence_number") if info else None


class ControllerNode(Node):
    """The controller node (parameters: ``SCHEMAS['wmm_controller']``)."""

    def __init__(self, *, context=None, parameter_overrides=None):
        super().__init__(NODE_NAME, context=context, parameter_overrides=parameter_overrides)
        default_use_sim_time(self)
        self.params = LiveParams(self, SCHEMAS[NODE_NAME], validate=self._validate, on_accepted=self._accept)
        P = self.params.values
        self.nominal = build_robot(P["model.description"], P["model.theta_d"], P["model.nominal_scale"])
        desc = self.nominal.desc
        self.outputs = self.nominal.outputs.output_names
        if P["outputs"] and list(P["outputs"]) != self.outputs:
            raise ConfigError(f"outputs: expected {self.outputs} (the order of (9) for "
                              f"{desc.path.name}), got {P['outputs']}")
        order = actuator_order(desc, P["actuators"])
        self.actuators = [desc.actuators[i] for i in order]
        self.ctrl = make_controller(P, self.nominal)
        note = desc.torque_rating_note(P["limits.torque"])
        if note:
            self.get_logger().warn(note)
        self._warm_up(P)
        self.mode = P["mode"]
        self._decoder = StateDecoder(desc)
        self._command = JointCommandEncoder(order, self.actuators)
        self._array = CommandEncoder(order) if P["command_array"] else None
        self._internals = InternalsEncoder(self.outputs, self.actuators, self.ctrl.state.alpha.size, order)
        self.window = None
        self._sim_timer: SimTimeTimer | None = None
        self._state_clock: StateClock | None = None
        self._q, self._v = np.zeros(desc.nq), np.zeros(desc.p)
        self._state_ns: int | None = None  # stamp of the latest complete state
        self._state_ok = False
        self._state_wall: float | None = None  # [s, monotonic] arrival of the latest complete state
        self._fresh_js = self._fresh_odom = False
        self._pending_ns: int | None = None  # a state waiting for the preview window (realtime: before the 1st tick)
        self._echo = 0  # the publication sequence number of the latest state's joint_states message
        self._answer_ns: int | None = None  # stamp of the state answered last, and its answer (None = zero)
        self._answer_tau: np.ndarray | None = None  # None, or _answer_buf (preallocated: no per-tick array)
        self._answer_buf = np.zeros(desc.p)
        self._internals_every = P["internals_every"] if P["mode"] == "realtime" else 1
        self._pending_params: dict | None = None
        self._last_tick_ns: int | None = None
        self._e_last: np.ndarray | None = None  # None, or _e_buf (the error of the last tick)
        self._e_buf = np.zeros(len(self.outputs))
        self._t_last = 0.0
        self.ticks = 0
        self.law_failures = 0  # ticks whose τ_cmd came out non-finite (since start)
        self._law_failures0 = 0  # ... at the last report
        self._law_failure_signal = ""  # the first non-finite signal of the latest one
        self.stale = False
        self.behind = 0  # realtime: ticks on a state more than BEHIND_PERIODS old (since start)
        self.lag_max_ns = 0  # realtime: the largest such lag in the current report window
        self._behind0 = self._skipped0 = self._ticks0 = 0  # counts at the last report
        self.clock_error = ""
        self._behind_fraction = 0.0
        self.rejected = Counters()
        self.events = Counters()
        self._stats = LoopStats("tick")
        self._period_ns = int(round(1e9 / P["rate_hz"]))
        realtime = self.mode == "realtime"
        gap = REALTIME_MAX_GAP if realtime else 1  # lockstep readers are deep and reliable: they see every sample
        self._js_partner = Partner(max_gap=gap, timeout_s=STATE_PARTNER_TIMEOUT_S)
        self._odom_partner = Partner(max_gap=gap, timeout_s=STATE_PARTNER_TIMEOUT_S)
        self._ref_partner = Partner(max_gap=2**62, timeout_s=REFERENCE_PARTNER_TIMEOUT_S)

        self._cmd_pub = self.create_publisher(JointState, qos.JOINT_COMMANDS, qos.COMMAND_QOS)
        self._array_pub = self.create_publisher(Float64MultiArray, qos.COMMANDS, qos.COMMAND_QOS) \
            if self._array is not None else None
        self._int_pub = self.create_publisher(JointState, qos.INTERNALS, qos.INTERNALS_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, qos.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        # raw: the state is read from the serialized bytes (wmm_control.nodes.cdr), no message objects
        group = HotCallbackGroup()
        state_qos = qos.STATE_READER_REALTIME_QOS if realtime else qos.STATE_QOS
        hot = [self.create_subscription(JointState, qos.JOINT_STATES, self._on_joint_states, state_qos, raw=True,
                                        callback_group=group),
               self.create_subscription(Odometry, qos.ODOM, self._on_odom, state_qos, raw=True,
                                        callback_group=group)]
        self.create_subscription(JointTrajectory, qos.REFERENCE, self._on_reference, qos.REFERENCE_QOS, raw=True)
        if realtime:  # as ros2_control's controller manager: a CPU-bound neighbour cannot stall the loop for long
            set_realtime_priority(REALTIME_PRIORITY, self.get_logger(), all_threads=True)
        if realtime and self._time_source.ros_time_is_active:
            # the rate_hz timer on sim time, ticked as the state of its tick time arrives (nodes.slow_clock)
            self._sim_timer = SimTimeTimer(self, self._period_ns, self._on_timer, callback_group=group,
                                           rejected=self.rejected)
            hot.append(self._sim_timer.subscription)
        elif self.mode == "realtime":  # use_sim_time:=false: a wall-clock timer
            self.create_timer(1.0 / P["rate_hz"], self._on_timer)
        elif self._time_source.ros_time_is_active:  # lockstep ticks on the state stamps, which also set the
            # node clock (it only stamps /diagnostics): no /clock subscription, no wake-up per step for it
            self._state_clock = StateClock(self, period_s=CLOCK_POLL_PERIOD_S)
        self.hot_subscriptions = hot  # served by nodes.spin.HotLoop under `ros2 run`
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"{self.ctrl.name} at {P['rate_hz']:g} Hz ({self.mode}), outputs {self.outputs}, "
                               f"actuators {self.actuators}")

    def _warm_up(self, P: dict) -> None:
        """One law step at the desired arm pose, then reset(): the kernels' first call (numba loads them from its
        disk cache: 0.2–0.8 s here) happens at start-up, not on the first state (which the sim would then
        re-offer, and a realtime run would start late)."""
        desc = self.nominal.desc
        q, v = np.zeros(desc.nq), np.zeros(desc.p)
        q[3 + desc.platform.s:] = P["model.theta_d"][:desc.n]
        y, J, Jdv = np.zeros(desc.p), np.zeros((desc.p, desc.p)), np.zeros(desc.p)
        try:
            self.nominal.outputs.evaluate_into(q, v, y, J, Jdv, with_Jdot_v=True)
            self.ctrl.step(0.0, q, v, y, np.zeros(desc.p), np.zeros(desc.p))
        except (WmmError, np.linalg.LinAlgError, FloatingPointError) as err:  # only a warm-up
            self.get_logger().debug(f"warm-up step failed ({err})")
        self.ctrl.reset()

    # -- parameters ---------------------------------------------------------------------------------------
    def _validate(self, cand: dict, changed: set[str]) -> None:
        """Refuse (ConfigError) a parameter set the law would not accept, or that violates (17) now."""
        shadow = copy.copy(self.ctrl)  # configure() replaces attributes: the running controller is untouched
        type(self.ctrl).configure(shadow, cand)
        if self._e_last is not None and changed.intersection(_PPF_KEYS):
            ppf, e, t = shadow.ppf, self._e_last, self._t_last
            inside = ppf.inside(t, e)
            if not np.all(inside):
                mu = ppf.envelope(t)[0]
                bad = [f"{self.outputs[j]}: e = {e[j]:.4g} not in ({-ppf.a[j] * mu[j]:.4g}, {ppf.b[j] * mu[j]:.4g})"
                       for j in np.flatnonzero(~inside)]
                raise ConfigError(f"ppf: the current error violates (17) with the new envelope at t = {t:.3f} s: "
                                  f"{'; '.join(bad)}")

    def _accept(self, values: dict, changed: set[str]) -> None:
        self._pending_params = dict(values)  # applied atomically at the next tick

    # -- state and reference in ---------------------------------------------------------------------------
    def _on_joint_states(self, msg: bytes, info: dict | None) -> None:
        seq = _seq(info)
        if not self._js_partner.admit(seq, time.monotonic()):
            self._reject(Reason.FOREIGN_PUBLISHER)
            return
        reason = self._decoder.read_joint_states(msg)
        if reason:
            self._reject(reason)
        self._echo = seq if seq is not None else self._echo + 1
        self._fresh_js = True
        self._on_state_part()

    def _on_odom(self, msg: bytes, info: dict | None) -> None:
        if not self._odom_partner.admit(_seq(info), time.monotonic()):
            self._reject(Reason.FOREIGN_PUBLISHER)
            return
        reason = self._decoder.read_odom(msg)
        if reason:
            self._reject(reason)
        self._fresh_odom = True
        self._on_state_part()

    def _on_state_part(self) -> None:
        """Both halves of one state are in: hand it to the mode's path (a half of another stamp waits)."""
        dec = self._decoder
        if not (self._fresh_js and self._fresh_odom):
            return
        if not dec.complete():
            js_ns, odom_ns = dec.js_ns, dec.odom_ns
            if js_ns is not None and odom_ns is not None:
                if self.mode == "lockstep":
                    self._reject(Reason.STATE_STAMP_MISMATCH)
                else:  # realtime: the depth-1 readers skipped to a newer sample on one stream only
                    self.events.add("torn_state")
            # keep the newer half: its other half may still come (unparseable halves are dropped)
            self._fresh_js = js_ns is not None and (odom_ns is None or js_ns > odom_ns)
            self._fresh_odom = odom_ns is not None and (js_ns is None or odom_ns > js_ns)
            return
        self._fresh_js = self._fresh_odom = False
        t_ns, ok = dec.js_ns, dec.valid()
        if self.mode == "lockstep":
            self._lockstep_state(t_ns, ok)
        else:
            self._realtime_state(t_ns, ok)

    def _store_state(self, t_ns: int, ok: bool) -> None:
        if ok:
            q, v = self._decoder.state()
            self._q[:], self._v[:] = q, v
        self._state_ns, self._state_ok = t_ns, ok
        self._state_wall = time.monotonic()

    def _lockstep_state(self, t_ns: int, ok: bool) -> None:
        """Lockstep: answer the state of t (now, or once the window covers it)."""
        if t_ns == self._answer_ns:  # the sim re-offers the state answered last: the same answer again
            self.events.add("reoffer_answered")
            self._answer(t_ns, self._answer_tau)
            return
        if t_ns == self._pending_ns:  # re-offered while it waits for the window
            self.events.add("reoffer_pending")
            return
        last = self._answer_ns
        if last is not None and 0 < t_ns < last:  # only a reset (t = 0) goes back
            self._reject(Reason.STATE_STAMP_PAST)
            return
        self._store_state(t_ns, ok)
        if self._state_clock is not None:
            self._state_clock.on_state(t_ns)
        if self._pending_ns is not None:  # the sim moved on (a reset) while a state waited for the window
            self.events.add("superseded_state")
            self._pending_ns = None
        if not ok:
            self._answer(t_ns, None)
            return
        self._try_tick(t_ns)

    def _realtime_state(self, t_ns: int, ok: bool) -> None:
        """Realtime: keep the newest state; the sim-time timer ticks on it when its time is due."""
        if self._state_ns is not None and 0 < t_ns < self._state_ns:
            self._reject(Reason.STATE_STAMP_PAST)
            return
        self._store_state(t_ns, ok)
        if self._sim_timer is not None:  # the state of t_k says sim time reached t_k: tick now if due
            self._sim_timer.on_state(t_ns)

    def _due_ns(self) -> int:
        """The time a window must cover: the state waiting for it, else the next tick (0 before any state)."""
        if self._pending_ns is not None:
            return self._pending_ns
        return self._state_ns + self._period_ns if self._state_ns is not None else 0

    def _on_reference(self, raw: bytes, info: dict | None) -> None:
        if not self._ref_partner.admit(_seq(info), time.monotonic()):
            self._reject(Reason.FOREIGN_PUBLISHER)
            return
        try:
            msg = deserialize_message(raw, JointTrajectory)
        except Exception:  # noqa: BLE001 - rclpy raises a bare RuntimeError / TypeError on bad bytes
            self._reject(Reason.REFERENCE_MALFORMED)
            return
        window, reason = read_reference(msg, self.outputs)
        if reason:
            self._reject(reason)
            return
        t = self._due_ns()
        if not window.covers(t) and self.window is not None and self.window.covers(t):
            self._reject(Reason.REFERENCE_NOT_COVERING)  # never replaces a window that covers now
            return
        self.window = window
        if self._pending_ns is not None:
            if self.mode == "lockstep":
                self._try_tick(self._pending_ns)
            else:
                self._on_timer()

    # -- ticks --------------------------------------------------------------------------------------------
    def _try_tick(self, t_ns: int) -> None:
        """Lockstep: tick now if the window covers t, else wait for the next window."""
        ref = self.window.sample(t_ns) if self.window is not None else None
        if ref is None:
            if self._pending_ns != t_ns and self.window is None:
                self.events.add("reference_first_wait")  # start-up: the first window is not in yet
                self.get_logger().info(f"waiting for the first /reference window (t = {t_ns * 1e-9:.6f} s)")
            elif self._pending_ns != t_ns:
                n = self.events.add("reference_wait")
                if n & (n - 1) == 0:
                    self.get_logger().warning(f"waiting for a /reference window that covers t = {t_ns * 1e-9:.6f} s "
                                              f"({n} waits so far)")
            self._pending_ns = t_ns
            return
        self._pending_ns = None
        self._tick(t_ns, ref)

    def _on_timer(self) -> None:
        """Realtime: the law at rate_hz on the newest state, or zero effort (stale / invalid / no window)."""
        if self._state_ns is None:
            return  # nothing received yet: the sim's watchdog holds zero effort
        t_ns = self._state_ns
        timer = self._sim_timer
        now = timer.now_ns if timer is not None else self.get_clock().now().nanoseconds
        age = now - t_ns
        self.stale = age > self.params.values["state_timeout"] * 1e9
        if self.ticks == 0 and (self.stale or not self._state_ok):
            return  # start-up: nothing until the law can run (the realtime sim waits for that answer)
        if self.stale or not self._state_ok:
            self.events.add("stale_state" if self.stale else "invalid_state")
            self._answer(t_ns, None)
            return
        ref = self.window.sample(t_ns) if self.window is not None else None
        if ref is None:
            if self.ticks == 0:  # start-up: wait for a window covering the first state, publish nothing
                if self._pending_ns is None:
                    self.events.add("reference_first_wait")
                self._pending_ns = t_ns
                return
            n = self.events.add("reference_not_covering")
            if log_due(n):
                self.get_logger().error(f"/reference does not cover t = {t_ns * 1e-9:.6f} s: zero effort "
                                        f"({n} times so far)")
            self._answer(t_ns, None)
            return
        self._pending_ns = None
        if timer is not None and now - t_ns > BEHIND_PERIODS * self._period_ns:
            self.behind += 1
            self.lag_max_ns = max(self.lag_max_ns, now - t_ns)
        self._tick(t_ns, ref)

    def _tick(self, t_ns: int, ref) -> None:
        """One control period of the law on the stored state; publishes the command and the internals."""
        self._stats.start()
        if self._last_tick_ns is not None and t_ns < self._last_tick_ns:
            self.ctrl.reset()  # sim time went backwards: the sim was reset
            self.events.add("controller_resets")
            self.get_logger().info(f"sim time went back to {t_ns * 1e-9:.6f} s: adaptive state reset")
        if self._pending_params is not None:
            params, self._pending_params = self._pending_params, None
            try:
                self.ctrl.configure(params)
            except ConfigError as err:  # validated on set; kept for safety
                self.get_logger().error(f"parameter change not applied: {err}")
        try:
            tau, diag = self.ctrl.step(t_ns * 1e-9, self._q, self._v, ref[0], ref[1], ref[2])
        except (WmmError, np.linalg.LinAlgError, FloatingPointError) as err:
            self._reject(Reason.LAW_ERROR)
            self.get_logger().error(f"control law failed at t = {t_ns * 1e-9:.6f} s: {err}", throttle_duration_sec=1.0)
            self._answer(t_ns, None)
            self._stats.stop()
            return
        if not diag.ok:
            self._law_failure(t_ns, diag)
        if not np.isfinite(tau).all():
            self._reject(Reason.LAW_NONFINITE)
            tau = None
        self._answer(t_ns, tau)  # the command first: everything below is off the sim's critical path
        if tau is not None and self.ticks % self._internals_every == 0:
            self._int_pub.publish(self._internals.encode(t_ns, ref[0], diag, tau, law_failures=self.law_failures))
        if self.ticks == 0 and np.any(diag.violated):
            self.get_logger().error("the initial error violates (17): the prescribed performance cannot hold")
        self.ticks += 1
        self._e_buf[:] = diag.e
        self._e_last, self._t_last, self._last_tick_ns = self._e_buf, t_ns * 1e-9, t_ns
        self._stats.stop()

    def _law_failure(self, t_ns: int, diag) -> None:
        """The law's τ_cmd came out non-finite (it answered zero effort): counted, logged rate-limited."""
        self.law_failures += 1
        n, signal = self.law_failures, diag.failure
        self._law_failure_signal = signal
        if log_due(n):  # 1st, 2nd, 4th, ... occurrence
            first = f"{LAW_SIGNALS[signal]} [{signal}]" if signal in LAW_SIGNALS else "not traced by this law"
            self.get_logger().error(f"law failure at t = {t_ns * 1e-9:.6f} s: non-finite τ_cmd (first non-finite "
                                    f"signal: {first}); zero effort ({n} so far)")

    def _answer(self, t_ns: int, tau: np.ndarray | None) -> None:
        """Publish the command answering the state of t_ns (None = zero effort), echoing its sequence number."""
        self._answer_ns = t_ns
        if tau is not None:
            self._answer_buf[:] = tau  # (a re-offer passes _answer_buf itself: a no-op copy)
        self._answer_tau = None if tau is None else self._answer_buf
        self._cmd_pub.publish(self._command.encode(t_ns, self._echo, tau))
        if self._array_pub is not None:
            self._array_pub.publish(self._array.encode(tau))

    # -- diagnostics ----------------------------------------------------------------------------------------
    def _reject(self, reason: Reason) -> None:
        n = self.rejected.add(reason)
        if log_due(n):  # 1st, 2nd, 4th, ... occurrence: rate-limited by doubling
            self.get_logger().warning(f"rejected: {reason} ({n} so far)")

    def publish_diagnostics(self) -> None:
        """One /diagnostics report (the timer calls it about once a second)."""
        # No state for a while on the wall clock (the sim died or stalled: with it sim time stops, and the
        # realtime timer with it): stale. Realtime: zero effort now; lockstep: flag only (FIFO matching).
        silent = self._state_wall is not None and \
            time.monotonic() - self._state_wall > max(self.params.values["state_timeout"], DIAGNOSTICS_PERIOD_S)
        if silent and self.mode == "realtime" and self.ticks:  # the sim stopped (or died): zero effort
            self.stale = True
            self.events.add("silent_sim")
            self._answer(self._state_ns, None)
        stale = self.stale or silent
        self.clock_error = clock_error(self)
        values = [("controller", self.ctrl.name), ("mode", self.mode), ("ticks", str(self.ticks)),
                  ("stale", str(stale)), ("waiting_for_reference", str(self._pending_ns is not None)),
                  ("window_end_s", f"{self.window.end_ns * 1e-9:.6f}" if self.window else "none"),
                  ("sim_pairings", str(self._js_partner.pairings)), ("clock_error", self.clock_error),
                  ("law_failures", str(self.law_failures)), ("law_failure_signal", self._law_failure_signal),
                  *self._lag_report(), *self._stats.report(), *self.rejected.items_as("rejected"),
                  *self.events.items_as("events")]
        behind = self._behind_fraction
        failures, self._law_failures0 = self.law_failures - self._law_failures0, self.law_failures
        level, message = DiagnosticStatus.OK, "running"
        if self.clock_error:
            level, message = DiagnosticStatus.ERROR, self.clock_error
        elif failures:
            level, message = DiagnosticStatus.ERROR, (f"law failures: {failures} ticks with a non-finite τ_cmd since "
                                                      f"the last report (zero effort; first non-finite signal "
                                                      f"{self._law_failure_signal or '?'})")
        elif self._pending_ns is not None:
            level, message = DiagnosticStatus.WARN, "waiting for /reference"
        elif stale:
            level, message = DiagnosticStatus.WARN, "stale state: zero effort"
        elif behind > 0.10:
            level, message = DiagnosticStatus.ERROR, f"behind: {behind:.0%} of the ticks on an old state"
        elif behind > 0.01:
            level, message = DiagnosticStatus.WARN, f"behind: {behind:.0%} of the ticks on an old state"
        elif self._state_ns is None:
            message = "no state yet"
        self._diag_pub.publish(diagnostic_array(self.get_clock().now().to_msg(), NODE_NAME, level, message, values))

    def _lag_report(self) -> list[tuple[str, str]]:
        """Realtime: ticks behind and skipped, since start and in this report window (then reset)."""
        if self.mode != "realtime":
            self._behind_fraction = 0.0
            return []
        skipped = self._sim_timer.skipped if self._sim_timer is not None else 0
        ticks = self.ticks - self._ticks0
        late = (self.behind - self._behind0) + (skipped - self._skipped0)
        self._behind_fraction = late / max(ticks + skipped - self._skipped0, 1)
        out = [("ticks_behind", str(self.behind)), ("ticks_skipped", str(skipped)),
               ("behind_fraction", f"{self._behind_fraction:.4f}"), ("lag_max_ms", f"{self.lag_max_ns * 1e-6:.3f}")]
        self._behind0, self._skipped0, self._ticks0, self.lag_max_ns = self.behind, skipped, self.ticks, 0
        return out


def main(args: list[str] | None = None) -> int:
    """`ros2 run wmm_control controller_node [--ros-args --params-file FILE ...]`."""
    return run_main(NODE_NAME, lambda: ControllerNode(), args)


if __name__ == "__main__":
    raise SystemExit(main())
