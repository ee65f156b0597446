"""The QoS profiles of the stack (the ROS interface contract), chosen on purpose:

- state (/joint_states, /odom) and internals: RELIABLE, KEEP_LAST 10,000, VOLATILE (commands: 1,000, below). Lockstep has
  one state and one command in flight at a time for the controller; the depth is for the recorder, which
  the loop does not wait for: a reliable writer keeps only ``depth`` unacknowledged samples, so with 10 a
  recorder stalled for ~30 ms on a busy machine lost messages for good (measured: a 0.5 s stall lost ~160
  per topic at depth 10, none at 1000; a 5 s stop at 1 kHz lost ~3,600 per topic at 1,000, none at 10,000:
  a starved recorder's DDS threads do not run either, so only the writer holds what it has not taken). In real time a late sample is still superseded by the next one
  (each callback only keeps the newest).
- /reference: RELIABLE, KEEP_LAST 1, TRANSIENT_LOCAL: a controller that starts (or restarts) late still
  gets the current preview window at once.
- /clock: RELIABLE, KEEP_LAST 10,000, TRANSIENT_LOCAL (as the state, for the recorder; rclpy's own /clock
  subscription is BEST_EFFORT VOLATILE depth 1 and matches). Transient local so that a node started while
  lockstep sim time stands still (a restarted reference node) learns the current time at once:
  ``CLOCK_READER_QOS`` (depth 100, transient local) is how the polling nodes read it.
- realtime: the controller's state readers are ``STATE_READER_REALTIME_QOS`` (KEEP_LAST 1): it works on the
  newest state and never through a backlog.
- /wmm_controller/joint_commands: as the commands. The sim reads both command topics KEEP_ALL
  (``COMMAND_READER_QOS``): a burst from another writer is back-pressured (reliable flow control) instead of
  pushing samples out of a KEEP_LAST history unseen, so every message is taken, checked and counted, and
  the partner's answer is delayed at worst, never dropped.
- /diagnostics: RELIABLE, KEEP_LAST 10 (about 1 Hz per node).
- services (the sim's ~/pause, ~/step, ~/reset): RELIABLE, KEEP_LAST 1,000 (``SERVICE_QOS``), as rclpy's
  parameter services (``qos_profile_parameters``): DDS drops a request beyond the depth before the node sees it
  (rclpy's default depth 10 left 337 of 370 concurrent calls unanswered). A client must be as deep on its side
  (KEEP_ALL, or depth ≥ its burst): its request writer and response reader drop beyond their depth too.

The recorder (wmm_control.bag.recorded_topics) offers and requests the same profiles; keep the two consistent.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from wmm_control.topics import COMMAND_DEPTH, RECORDED_DEPTH  # (the topic names are wmm_control.topics')

__all__ = ["STATE_QOS", "STATE_READER_REALTIME_QOS", "COMMAND_QOS", "COMMAND_READER_QOS", "INTERNALS_QOS",
           "REFERENCE_QOS", "GOAL_QOS", "DESCRIPTION_QOS", "CLOCK_QOS", "CLOCK_READER_QOS", "DIAGNOSTICS_QOS",
           "SERVICE_DEPTH", "SERVICE_QOS"]


def _reliable(depth: int, transient_local: bool = False) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE)


STATE_QOS = _reliable(RECORDED_DEPTH)
STATE_READER_REALTIME_QOS = _reliable(1)
# The command writers stay at 1,000: at 10,000 a rogue's KEEP_ALL burst on joint_commands (test_rogue) was taken
# ~4× slower by the recorder (2,048 of 10,000 in 4 s, against 8,192 by the sim), which held the burst back past the
# test's 1 s; the cause inside Fast DDS was not found. The controller outlives the run, so a recorder behind loses
# its commands only when it falls 1,000 behind during the run (not seen in the two-stack runs of performance.md).
COMMAND_QOS = _reliable(COMMAND_DEPTH)
COMMAND_READER_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.VOLATILE)
INTERNALS_QOS = _reliable(RECORDED_DEPTH)
REFERENCE_QOS = _reliable(1, transient_local=True)
DESCRIPTION_QOS = _reliable(1, transient_local=True)  # robot_description (as robot_state_publisher)
GOAL_QOS = _reliable(10)  # live goals: reliable, volatile (a goal is for now, not for a late joiner)
CLOCK_QOS = _reliable(RECORDED_DEPTH, transient_local=True)
CLOCK_READER_QOS = _reliable(100, transient_local=True)  # polled: every sample checked, the newest kept
DIAGNOSTICS_QOS = _reliable(10)
SERVICE_DEPTH = 1000
SERVICE_QOS = _reliable(SERVICE_DEPTH)
