"""/clock on the wire (rosgraph_msgs/Clock), header stamps and builtin_interfaces/Time (ROS-free).

A serialized ``rosgraph_msgs/Clock`` is a 4-byte CDR encapsulation header (0x00 0x00 big / 0x00 0x01 little
endian), int32 sec, uint32 nanosec: 12 bytes (serializers may pad the payload to a multiple of 4; it is 12
bytes either way). The same 8 bytes after the encapsulation are the header stamp of every message whose first
field is a std_msgs/Header. A stamp is a sim time when :func:`wmm_control.protocol.stamp_ok` says so; the
readers here return the refusal (a :class:`~wmm_control.protocol.Reason`, or None), they never raise.
"""

from __future__ import annotations

import struct

from wmm_control.protocol import NS, Reason, stamp_ok
from wmm_control.wire.cdr import CdrWriter, write_stamp

__all__ = ["read_clock_ns", "read_header_stamp_ns", "ClockWriter", "stamp_ns", "set_stamp"]

_TIME = {1: struct.Struct("<iI"), 0: struct.Struct(">iI")}  # by the encapsulation's second byte


def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time (any object with ``sec`` and ``nanosec``) → integer nanoseconds."""
    return stamp.sec * NS + stamp.nanosec


def set_stamp(stamp, t_ns: int) -> None:
    """Write integer nanoseconds into a builtin_interfaces/Time."""
    stamp.sec, stamp.nanosec = divmod(int(t_ns), NS)


def read_clock_ns(buf) -> int | Reason:
    """Sim time [ns] of a serialized rosgraph_msgs/Clock, or the Reason it is refused (never raises)."""
    if len(buf) != 12 or buf[0] != 0 or buf[1] not in (0, 1):
        return Reason.CLOCK_MALFORMED
    sec, nsec = _TIME[buf[1]].unpack_from(buf, 4)
    if not stamp_ok(sec, nsec):
        return Reason.CLOCK_BAD_STAMP
    return sec * NS + nsec


def read_header_stamp_ns(buf) -> int | None:
    """The header stamp [ns] of a serialized message starting with a std_msgs/Header, None when it is no time
    or the bytes are too short (never raises)."""
    if len(buf) < 12 or buf[0] != 0 or buf[1] not in (0, 1):
        return None
    sec, nsec = _TIME[buf[1]].unpack_from(buf, 4)
    return sec * NS + nsec if stamp_ok(sec, nsec) else None


class ClockWriter:
    """One serialized rosgraph_msgs/Clock (little endian), overwritten in place by :meth:`encode`."""

    def __init__(self) -> None:
        w = CdrWriter()
        self._stamp = w.stamp()
        self._buf = w.buf

    def encode(self, t_ns: int) -> bytes:
        """The serialized /clock message of sim time t [ns]."""
        write_stamp(self._buf, self._stamp, t_ns)
        return bytes(self._buf)
