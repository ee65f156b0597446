"""Topic names and QoS of the stack (the ROS interface contract), chosen on purpose:

- state (/joint_states, /odom), commands and internals: RELIABLE, KEEP_LAST 1000, VOLATILE. Lockstep has
  one state and one command in flight at a time for the controller; the depth is for the recorder, which
  the loop does not wait for: a reliable writer keeps only ``depth`` unacknowledged samples, so with 10 a
  recorder stalled for ~30 ms on a busy machine lost messages for good (measured: a 0.5 s stall lost ~160
  per topic at depth 10, none at 1000). In real time a late sample is still superseded by the next one
  (each callback only keeps the newest).
- /reference: RELIABLE, KEEP_LAST 1, TRANSIENT_LOCAL: a controller that starts (or restarts) late still
  gets the current preview window at once.
- /clock: RELIABLE, KEEP_LAST 1000 (as the state; rclpy's own /clock subscription is BEST_EFFORT depth 1;
  both match).
- /diagnostics: RELIABLE, KEEP_LAST 10 (about 1 Hz per node).

The recorder (wmm_control.bag.topics) offers and requests the same profiles; keep the two consistent.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from wmm_control.topics import (CLOCK, COMMANDS, DIAGNOSTICS, INTERNALS, JOINT_STATES, ODOM, RECORDED_DEPTH,
                                REFERENCE)

__all__ = ["CLOCK", "JOINT_STATES", "ODOM", "REFERENCE", "COMMANDS", "INTERNALS", "DIAGNOSTICS",
           "STATE_QOS", "COMMAND_QOS", "INTERNALS_QOS", "REFERENCE_QOS", "CLOCK_QOS", "DIAGNOSTICS_QOS",
           "SIM_STREAMS", "STACK_STREAMS"]


#: The streams the sim publishes, and every stream of the closed loop (what a recorder must see).
SIM_STREAMS = (CLOCK, JOINT_STATES, ODOM)
STACK_STREAMS = (CLOCK, JOINT_STATES, ODOM, REFERENCE, COMMANDS, INTERNALS)


def _reliable(depth: int, transient_local: bool = False) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE)


STATE_QOS = _reliable(RECORDED_DEPTH)
COMMAND_QOS = _reliable(RECORDED_DEPTH)
INTERNALS_QOS = _reliable(RECORDED_DEPTH)
REFERENCE_QOS = _reliable(1, transient_local=True)
CLOCK_QOS = _reliable(RECORDED_DEPTH)
DIAGNOSTICS_QOS = _reliable(10)
