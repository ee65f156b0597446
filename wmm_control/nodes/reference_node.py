"""`wmm_reference`: the desired outputs y_d, ẏ_d, ÿ_d as a preview window on /reference, on sim time.

The trajectory is :func:`wmm_control.reference.make_trajectory` of this node's parameters; output names and
counts come from the robot file ``model.description``. A window holds the samples at the grid times
t_i = (n_0 + i)·preview_dt, from the latest grid time at or before now − preview_s / 4 (a realtime controller
whose newest state lags /clock still finds its time in it) to at least 2·``preview_s`` ahead of now
(``preview_s`` plus as much head room for a late republish). A new window is published (RELIABLE,
TRANSIENT_LOCAL: a late controller gets it at once)

- at start-up,
- when sim time has run preview_s / 2 past the time the current window was made (checked every
  preview_s / 4 of sim time), so the controller always holds more than preview_s of future samples and never waits on this node,
- when sim time jumps backwards (the sim was reset),
- every second of wall time while sim time stands still (a restarted controller, a lockstep run waiting), and
- at once after an accepted parameter change (the new trajectory from now on).

Sim time is read from /clock every 10 ms of wall time (:mod:`wmm_control.nodes.slow_clock`), not on every
/clock message: the window needs it only to a fraction of preview_s. Only the one /clock publisher it paired
with counts, and only valid stamps (:mod:`wmm_control.protocol`); a second /clock publisher is an ERROR on
/diagnostics.
"""

from __future__ import annotations

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType, JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from wmm_control.errors import ConfigError
from wmm_control.model.kinematics import OutputMap
from wmm_control import topics
from wmm_control.model.loaded import load_robot
from wmm_control.nodes import qos
from wmm_control.loop_stats import Counters
from wmm_control.nodes.diagnostics import diagnostic_array
from wmm_control.nodes.graph import clock_error
from wmm_control.nodes.reference_msgs import reference_message
from wmm_control.protocol import NS
from wmm_control.nodes.ros_params import LiveParams, default_use_sim_time
from wmm_control.nodes.slow_clock import follow_clock_slowly
from wmm_control.nodes.spin import run_main
from wmm_control.params import SCHEMAS
from wmm_control.reference import make_trajectory

__all__ = ["ReferenceNode", "main"]

NODE_NAME = "wmm_reference"
DIAGNOSTICS_PERIOD_S = 1.0  # [s, wall]
CLOCK_POLL_PERIOD_S = 0.01  # [s, wall] how often sim time is read from /clock (wmm_control.nodes.slow_clock)
STILL_REPUBLISH_S = 1.0  # [s, wall] republish the window this often while sim time stands still
HEADROOM = 1.0  # the window reaches (1 + HEADROOM) preview_s ahead: preview_s, plus head room for a late republish
BACK = 0.25  # and starts BACK preview_s before now: a realtime controller whose newest state lags /clock still
             # finds its time in a new window


class ReferenceNode(Node):
    """The reference node (parameters: ``SCHEMAS['wmm_reference']``)."""

    def __init__(self, *, context=None, parameter_overrides=None, robot=None):
        super().__init__(NODE_NAME, context=context, parameter_overrides=parameter_overrides)
        default_use_sim_time(self)
        self.params = LiveParams(self, SCHEMAS[NODE_NAME], validate=self._validate, on_accepted=self._accept)
        P = self.params.values
        self.robot = load_robot(P["model.description"], share=robot)  # loaded once (stack_node: shared)
        desc = self.robot.description
        self.outputs = OutputMap(desc, np.zeros(desc.n)).output_names
        self._n_arm = desc.n
        self._n_extra = desc.p - 2 - desc.n
        self._validate(P, set(P))
        self.trajectory = make_trajectory(P, self._n_extra, self._n_arm)
        self.made_ns = max(self.get_clock().now().nanoseconds, 0)  # when the trajectory was made (goals yield to
        # a trajectory made after them: wmm_control.control.goals)
        self._pub = self.create_publisher(JointTrajectory, topics.REFERENCE, qos.REFERENCE_QOS)
        self.window_start_ns: int | None = None
        self._window_now_ns = 0  # sim time when the current window was made
        self.window_end_ns = 0
        self.windows = 0
        self._timer = None
        self.rejected = Counters()
        self.clock_error = ""
        # sim time at 100 Hz of wall time, not a callback per /clock message (1 kHz): enough to roll windows
        self._slow_clock = follow_clock_slowly(self, period_s=CLOCK_POLL_PERIOD_S, rejected=self.rejected)
        self._published_s = time.monotonic()
        self._restart_timer(P)
        # A backward jump of sim time (the sim's reset) republishes at once.
        self._jump = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1), on_clock_change=True),
            post_callback=self._on_jump)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics, clock=steady)
        self.create_timer(STILL_REPUBLISH_S / 4, self._on_still_timer, clock=steady)
        self.publish_window()
        self.get_logger().info(f"{P['shape']} reference for {self.outputs}, preview {P['preview_s']} s "
                               f"every {P['preview_dt']} s")

    # -- parameters ---------------------------------------------------------------------------------------
    def _validate(self, cand: dict, changed: set[str]) -> None:
        make_trajectory(cand, self._n_extra, self._n_arm)  # shape, lengths (ConfigError)
        if cand["preview_s"] < 2 * cand["preview_dt"]:
            raise ConfigError(f"preview_s: expected at least 2 preview_dt = {2 * cand['preview_dt']} s (a window "
                              f"needs two samples to interpolate between), got {cand['preview_s']}")
        if abs(round(cand["preview_dt"] * 1e9) - cand["preview_dt"] * 1e9) > 1e-3:
            raise ConfigError(f"preview_dt: expected a whole number of nanoseconds, got {cand['preview_dt']}")

    def _accept(self, values: dict, changed: set[str]) -> None:
        self.trajectory = make_trajectory(values, self._n_extra, self._n_arm)
        self.made_ns = max(self.get_clock().now().nanoseconds, 0)
        if changed & {"preview_s", "preview_dt"}:
            self._restart_timer(values)
        self.publish_window()

    def _restart_timer(self, P: dict) -> None:
        if self._timer is not None:
            self.destroy_timer(self._timer)
        # node clock = sim time: checks four times per window whether a new one is due
        self._timer = self.create_timer(max(P["preview_s"] / 4.0, P["preview_dt"]), self._on_timer)

    # -- windows ------------------------------------------------------------------------------------------
    def _on_timer(self) -> None:
        now = self.get_clock().now().nanoseconds
        P = self.params.values
        due = int((BACK + 0.5) * P["preview_s"] * NS)  # now has run preview_s / 2 into the window
        if self.window_start_ns is None or now < self._window_now_ns or now >= self.window_start_ns + due:
            self.publish_window()

    def _on_jump(self, jump) -> None:
        self.publish_window()

    def _on_still_timer(self) -> None:
        """Steady timer: while sim time stands still, the current window again every STILL_REPUBLISH_S."""
        clock = self._slow_clock
        now = time.monotonic()
        still = clock is None or now - clock.last_change_s >= STILL_REPUBLISH_S
        if still and now - self._published_s >= STILL_REPUBLISH_S:
            self.publish_window()

    def publish_window(self) -> None:
        """Publish the window that starts at the latest preview grid time at or before now."""
        P = self.params.values
        dt_ns = int(round(P["preview_dt"] * NS))
        now = max(self.get_clock().now().nanoseconds, 0)
        self._window_now_ns = now
        start = (max(now - int(BACK * P["preview_s"] * NS), 0) // dt_ns) * dt_ns
        count = int(math.ceil((BACK + 1.0 + HEADROOM) * P["preview_s"] * NS / dt_ns - 1e-9)) + 1
        t_ns = [start + i * dt_ns for i in range(count)]
        Y, Yd, Ydd = self.trajectory.sample_many(np.array(t_ns) * 1e-9)
        self._pub.publish(reference_message(self.outputs, start, t_ns, Y, Yd, Ydd, self.made_ns))
        self.window_start_ns = start
        self.window_end_ns = t_ns[-1]
        self.windows += 1
        self._published_s = time.monotonic()

    def publish_diagnostics(self) -> None:
        """Windows published so far and how far the current one reaches beyond now (the controller's lead)."""
        now = self.get_clock().now()
        lead = (self.window_end_ns - now.nanoseconds) * 1e-9
        self.clock_error = clock_error(self)
        values = [("shape", self.params.values["shape"]), ("windows", str(self.windows)),
                  ("window_start_s", f"{self.window_start_ns * 1e-9:.6f}"),
                  ("window_end_s", f"{self.window_end_ns * 1e-9:.6f}"), ("lead_s", f"{lead:.6f}"),
                  ("clock_error", self.clock_error), *self.rejected.items_as("rejected")]
        level, message = (DiagnosticStatus.OK, "publishing") if lead > 0 else (DiagnosticStatus.WARN, "window behind")
        if self.clock_error:
            level, message = DiagnosticStatus.ERROR, self.clock_error
        self._diag_pub.publish(diagnostic_array(now.to_msg(), NODE_NAME, level, message, values))


def main(args: list[str] | None = None) -> int:
    """`ros2 run wmm_control reference_node [--ros-args --params-file FILE ...]`."""
    return run_main(NODE_NAME, lambda: ReferenceNode(), args)


if __name__ == "__main__":
    raise SystemExit(main())
