"""`wmm_controller`: the control law of :func:`wmm_control.control.make_controller` as a ROS 2 node.

State in (/joint_states + /odom of one stamp, :class:`~wmm_control.nodes.messages.StateDecoder`), the
preview window in (/reference), τ_a out (/wmm_controller/commands), plus /wmm_controller/internals (one per
tick) and /diagnostics (about 1 Hz: loop period and compute time, rejected messages by reason, flags).

- ``mode: lockstep``: one tick per state, stamped t_k. Every state is answered exactly once and in order
  (the sim matches commands to states first in, first out): with τ_a, or with zero effort when the state
  was malformed / non-finite. A state the preview window does not cover yet waits for the next window
  (counted as ``reference_wait``; the reference publishes far enough ahead that this should not happen
  once the first window is in: waiting for that one is ``reference_first_wait``).
- ``mode: realtime``: a timer at ``rate_hz`` on the node clock (sim time:
  :class:`~wmm_control.nodes.slow_clock.SimTimeTimer`, ticked as soon as the state of its tick time arrives,
  or by the next /clock when none does) runs the law with the latest state; zero effort when that state is
  older than ``state_timeout`` (``stale``), invalid, or not covered by the window.
- Sim time going backwards (the sim was reset) resets the adaptive state.
- ``ros2 param set``: the complete new parameter set is validated first (types and ranges, then the law's
  own ``configure`` on a copy of the controller: lengths, signs, SPR (48); then (17) for the current
  error with the new envelope) and refused with the reason, or accepted and applied at the next tick.
  Parameters that are not live are read-only.
"""

from __future__ import annotations

import copy
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from wmm_control.control import make_controller
from wmm_control.errors import ConfigError, WmmError
from wmm_control.model.robot import build_robot
from wmm_control.nodes import qos
from wmm_control.nodes.diagnostics import Counters, LoopStats, diagnostic_array
from wmm_control.nodes.messages import (CommandEncoder, InternalsEncoder, StateDecoder, actuator_order,
                                        read_reference)
from wmm_control.nodes.ros_params import LiveParams, default_use_sim_time
from wmm_control.nodes.slow_clock import SimTimeTimer, StateClock
from wmm_control.nodes.spin import HotCallbackGroup, run_main
from wmm_control.params import SCHEMAS

__all__ = ["ControllerNode", "main"]

NODE_NAME = "wmm_controller"
DIAGNOSTICS_PERIOD_S = 1.0  # [s, wall]
CLOCK_POLL_PERIOD_S = 0.01  # [s, wall] lockstep: how often the node clock is set from the state stamps
_PPF_KEYS = ("ppf.a", "ppf.b", "ppf.p", "ppf.mu0", "ppf.mu_inf", "ppf.lambda")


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
        self.mode = P["mode"]
        self._decoder = StateDecoder(desc)
        self._command = CommandEncoder(order)
        self._internals = InternalsEncoder(self.outputs, self.actuators, self.ctrl.state.alpha.size, order)
        self.window = None
        self._sim_timer: SimTimeTimer | None = None
        self._state_clock: StateClock | None = None
        self._q, self._v = np.zeros(desc.nq), np.zeros(desc.p)
        self._state_ns: int | None = None  # stamp of the latest complete state
        self._state_ok = False
        self._state_wall: float | None = None  # [s, monotonic] arrival of the latest complete state
        self._fresh_js = self._fresh_odom = False
        self._pending_ns: int | None = None  # lockstep: a state waiting for the preview window
        self._pending_params: dict | None = None
        self._last_tick_ns: int | None = None
        self._e_last: np.ndarray | None = None
        self._t_last = 0.0
        self.ticks = 0
        self.stale = False
        self.rejected = Counters()
        self.events = Counters()
        self._stats = LoopStats("tick")

        self._cmd_pub = self.create_publisher(Float64MultiArray, qos.COMMANDS, qos.COMMAND_QOS)
        self._int_pub = self.create_publisher(JointState, qos.INTERNALS, qos.INTERNALS_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, qos.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        # raw: the state is read from the serialized bytes (wmm_control.nodes.cdr), no message objects
        group = HotCallbackGroup()
        hot = [self.create_subscription(JointState, qos.JOINT_STATES, self._on_joint_states, qos.STATE_QOS, raw=True,
                                        callback_group=group),
               self.create_subscription(Odometry, qos.ODOM, self._on_odom, qos.STATE_QOS, raw=True,
                                        callback_group=group)]
        self.create_subscription(JointTrajectory, qos.REFERENCE, self._on_reference, qos.REFERENCE_QOS)
        if self.mode == "realtime" and self._time_source.ros_time_is_active:
            # the rate_hz timer on sim time, ticked as the state of its tick time arrives (nodes.slow_clock)
            self._sim_timer = SimTimeTimer(self, int(round(1e9 / P["rate_hz"])), self._on_timer, callback_group=group)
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
    def _on_joint_states(self, msg: bytes) -> None:
        reason = self._decoder.read_joint_states(msg)
        if reason:
            self._reject(reason)
        self._fresh_js = True
        self._on_state_part()

    def _on_odom(self, msg: bytes) -> None:
        reason = self._decoder.read_odom(msg)
        if reason:
            self._reject(reason)
        self._fresh_odom = True
        self._on_state_part()

    def _on_state_part(self) -> None:
        dec = self._decoder
        if not (self._fresh_js and self._fresh_odom):
            return
        if not dec.complete():
            if self.mode == "lockstep":  # one state outstanding: answer it (zero effort), never stall the sim
                self._fresh_js = self._fresh_odom = False
                self._reject("state_stamp_mismatch")
                self._answer_bad_state()
            return
        self._fresh_js = self._fresh_odom = False
        t_ns = dec.js_ns
        if self._last_tick_ns is not None and 0 < t_ns < self._last_tick_ns:  # only a reset (t = 0) goes back
            self._reject("state_stamp_past")
            if self.mode == "lockstep":
                self._answer_bad_state()
            return
        ok = dec.valid()
        if ok:
            q, v = dec.state()
            self._q[:], self._v[:] = q, v
        self._state_ns, self._state_ok = t_ns, ok
        self._state_wall = time.monotonic()
        if self.mode != "lockstep":
            if self._sim_timer is not None:  # the state of t_k says sim time reached t_k: tick now if due
                self._sim_timer.on_state(t_ns)
            return
        if self._state_clock is not None:
            self._state_clock.on_state(t_ns)
        if self._pending_ns is not None:  # every state is answered, in order
            self.events.add("superseded_state")
            self._pending_ns = None
            self._publish_zero()
        if not ok:
            self._publish_zero()
            return
        self._try_tick(t_ns)

    def _answer_bad_state(self) -> None:
        """Lockstep: zero effort for a state that cannot be used (and for a state still waiting)."""
        if self._pending_ns is not None:
            self.events.add("superseded_state")
            self._pending_ns = None
            self._publish_zero()
        self._publish_zero()

    def _on_reference(self, msg: JointTrajectory) -> None:
        window, reason = read_reference(msg, self.outputs)
        if reason:
            self._reject(reason)
            return
        self.window = window
        if self._pending_ns is not None:
            self._try_tick(self._pending_ns)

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
        """Realtime: the law at rate_hz with the latest state, or zero effort (stale / invalid / no window)."""
        if self._state_ns is None:
            return  # nothing received yet: the sim's watchdog holds zero effort
        age = self.get_clock().now().nanoseconds - self._state_ns
        self.stale = age > self.params.values["state_timeout"] * 1e9
        if self.stale or not self._state_ok:
            self.events.add("stale_state" if self.stale else "invalid_state")
            self._publish_zero()
            return
        ref = self.window.sample(self._state_ns) if self.window is not None else None
        if ref is None:
            n = self.events.add("reference_not_covering")
            if n & (n - 1) == 0:
                self.get_logger().error(f"/reference does not cover t = {self._state_ns * 1e-9:.6f} s: zero effort "
                                        f"({n} times so far)")
            self._publish_zero()
            return
        self._tick(self._state_ns, ref)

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
            self._reject("law_error")
            self.get_logger().error(f"control law failed at t = {t_ns * 1e-9:.6f} s: {err}", throttle_duration_sec=1.0)
            self._publish_zero()
            self._stats.stop()
            return
        if not np.all(np.isfinite(tau)):
            self._reject("law_nonfinite")
            tau = None
        self._cmd_pub.publish(self._command.encode(tau))
        if tau is not None:
            self._int_pub.publish(self._internals.encode(t_ns, ref[0], diag, tau))
        if self.ticks == 0 and np.any(diag.violated):
            self.get_logger().error("the initial error violates (17): the prescribed performance cannot hold")
        self.ticks += 1
        self._e_last, self._t_last, self._last_tick_ns = diag.e.copy(), t_ns * 1e-9, t_ns
        self._stats.stop()

    def _publish_zero(self) -> None:
        self._cmd_pub.publish(self._command.encode(None))

    # -- diagnostics ----------------------------------------------------------------------------------------
    def _reject(self, reason: str) -> None:
        n = self.rejected.add(reason)
        if n & (n - 1) == 0:  # 1st, 2nd, 4th, ... occurrence: rate-limited by doubling
            self.get_logger().warning(f"rejected: {reason} ({n} so far); safe output (zero effort)")

    def publish_diagnostics(self) -> None:
        """One /diagnostics report (the timer calls it about once a second)."""
        # No state for a while on the wall clock (the sim died or stalled: with it sim time stops, and the
        # realtime timer with it): stale. Realtime: zero effort now; lockstep: flag only (FIFO matching).
        silent = self._state_wall is not None and \
            time.monotonic() - self._state_wall > max(self.params.values["state_timeout"], DIAGNOSTICS_PERIOD_S)
        if silent and self.mode == "realtime":
            self.stale = True
            self.events.add("stale_state")
            self._publish_zero()
        stale = self.stale or silent
        values = [("controller", self.ctrl.name), ("mode", self.mode), ("ticks", str(self.ticks)),
                  ("stale", str(stale)), ("waiting_for_reference", str(self._pending_ns is not None)),
                  ("window_end_s", f"{self.window.end_ns * 1e-9:.6f}" if self.window else "none"),
                  *self._stats.report(), *self.rejected.items_as("rejected"), *self.events.items_as("events")]
        level, message = DiagnosticStatus.OK, "running"
        if self._pending_ns is not None:
            level, message = DiagnosticStatus.WARN, "waiting for /reference"
        elif stale:
            level, message = DiagnosticStatus.WARN, "stale state: zero effort"
        elif self._state_ns is None:
            message = "no state yet"
        self._diag_pub.publish(diagnostic_array(self.get_clock().now().to_msg(), NODE_NAME, level, message, values))


def main(args: list[str] | None = None) -> int:
    """`ros2 run wmm_control controller_node [--ros-args --params-file FILE ...]`."""
    return run_main(NODE_NAME, lambda: ControllerNode(), args)


if __name__ == "__main__":
    raise SystemExit(main())
