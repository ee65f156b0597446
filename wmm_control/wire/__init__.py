"""The wire: every message the stack encodes or decodes by hand, ROS-free (no rclpy; numpy only).

- :mod:`~wmm_control.wire.cdr`: the one CDR layer (in-place readers and writers of the per-step messages);
- :mod:`~wmm_control.wire.clock`: /clock and header stamps (read → int ns or a Reason, never raising; write);
- :mod:`~wmm_control.wire.state`: /joint_states + /odom ↔ q, v (the sim's encoder, the one decode);
- :mod:`~wmm_control.wire.commands`: the controller's commands ↔ τ_a;
- :mod:`~wmm_control.wire.internals`: the one layout of /wmm_controller/internals.

Topic names are :mod:`wmm_control.topics`; the refusal reasons :class:`wmm_control.protocol.Reason`.
"""

from wmm_control.protocol import NS
from wmm_control.wire.clock import ClockWriter, read_clock_ns, read_header_stamp_ns, set_stamp, stamp_ns
from wmm_control.wire.commands import (APPLIED_SOURCES, AppliedEncoder, CommandDecoder, CommandEncoder,
                                       JointCommandDecoder, JointCommandEncoder, actuator_order)
from wmm_control.wire.errors import CdrError, StampError
from wmm_control.wire.internals import INTERNAL_COUNTERS, InternalsEncoder, internal_names
from wmm_control.wire.state import StateDecoder, StateEncoder, StateMap, joint_names

__all__ = ["NS", "CdrError", "StampError", "ClockWriter", "read_clock_ns", "read_header_stamp_ns", "stamp_ns",
           "set_stamp", "joint_names", "actuator_order", "StateMap", "StateEncoder", "StateDecoder",
           "CommandEncoder", "CommandDecoder", "JointCommandEncoder", "JointCommandDecoder", "AppliedEncoder",
           "APPLIED_SOURCES", "InternalsEncoder",
           "internal_names", "INTERNAL_COUNTERS"]
