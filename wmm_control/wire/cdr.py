"""The one CDR layer of the stack: the messages it reads and writes by hand, in place, without rclpy (ROS-free).

Every control step carries /clock, /joint_states, /odom, a command and an internals message. Turning them
into rclpy message objects costs more than the rest of a tick's message handling (an Odometry, with its two
36-double covariances, takes about 70 µs to deserialize in Python; unpacking its fields here about 3 µs), and
a 60 s bag at 1 kHz holds 60 000 of each. So the controller reads the state raw, the sim reads commands raw,
the bag reader reads the recorded streams raw, and the writers serialize a message once and then only
overwrite its numbers (numpy views into the bytes). Layout: XCDR1 as ROS 2 uses it — a 4-byte encapsulation
header (0x00 0x01 = little endian, 0x00 0x00 = big endian), then the fields in order, each primitive aligned
to its size relative to the end of that header; strings are a uint32 length (including the NUL) and the
bytes; sequences a uint32 count and the elements (aligned only when there is at least one).

Two kinds of reader share one walk of each layout: the nodes' (``read_*``, :class:`JointStateReader`,
:class:`JointCommandReader`) check the stamp (:class:`~wmm_control.wire.errors.StampError`) and that every
sequence has one entry per name or none; the bag's (:func:`joint_state`, :func:`odometry`) take what was
recorded as it is (the analysis decides what to do with it). Both raise
:class:`~wmm_control.wire.errors.CdrError` on bytes that are not the layout. Tests check both directions
against rclpy's own serializer (and the bag readers against rosbags'), both endiannesses.
"""

from __future__ import annotations

import struct

import numpy as np

from wmm_control.wire.errors import CdrError, StampError

__all__ = ["joint_state_frame_id", "string_seq", "CdrError", "StampError", "read_odometry", "read_joint_command", "read_float64_array",
           "JointStateReader", "JointCommandReader", "JointStateNames", "joint_state", "odometry", "CdrWriter",
           "write_stamp", "JointStateWriter", "Float64ArrayWriter", "StateWriter"]

_HEAD = 4  # encapsulation header


def _stamp_ns(sec: int, nsec: int) -> int:
    if sec < 0 or nsec >= 1_000_000_000:
        raise StampError(f"bad stamp (sec {sec}, nanosec {nsec})")
    return sec * 1_000_000_000 + nsec


def _align(off: int, n: int) -> int:
    return _HEAD + ((off - _HEAD + n - 1) & ~(n - 1))


def _endian(buf) -> str:
    if len(buf) < _HEAD or buf[0] != 0 or buf[1] not in (0, 1):
        raise CdrError("not a plain CDR encapsulation")
    return "<" if buf[1] == 1 else ">"


def _skip_string(buf, off: int, e: str) -> int:
    off = _align(off, 4)
    (n,) = struct.unpack_from(e + "I", buf, off)
    end = off + 4 + n
    if end > len(buf):
        raise CdrError("string runs past the end")
    return end


def string_seq(buf, off: int, e: str) -> tuple[list[str], int]:
    """(the strings, the offset after them) of the string[] whose count is at (or aligned after) ``off``."""
    off = _align(off, 4)
    (count,) = struct.unpack_from(e + "I", buf, off)
    off += 4
    out = []
    for _ in range(count):
        start = _align(off, 4) + 4
        off = _skip_string(buf, off, e)
        out.append(bytes(buf[start:off - 1]).decode())
    return out, off


def _double_seq(buf, off: int, e: str) -> tuple[int, int]:
    """(offset of the data, count) of the float64 sequence whose count is at (or aligned after) ``off``."""
    off = _align(off, 4)
    (n,) = struct.unpack_from(e + "I", buf, off)
    off += 4
    if n:
        off = _align(off, 8)
    if off + 8 * n > len(buf):
        raise CdrError("sequence runs past the end")
    return off, n


# -- nav_msgs/Odometry ----------------------------------------------------------------------------------------

def _recorded_ns(sec: int, nsec: int) -> int:
    return sec * 1_000_000_000 + nsec


def read_odometry(buf, stamp_ns=_stamp_ns) -> tuple[int, tuple[float, ...]]:
    """(stamp [ns], (x, y, q_x, q_y, q_z, q_w, v_x, v_y, ω_z)) of a serialized nav_msgs/Odometry: the pose's
    position x, y and orientation, the body twist's linear x, y and angular z. The stamp is checked
    (StampError), unless ``stamp_ns`` says otherwise."""
    try:
        e = _endian(buf)
        sec, nsec = struct.unpack_from(e + "iI", buf, _HEAD)
        off = _skip_string(buf, _HEAD + 8, e)  # header.frame_id
        off = _align(_skip_string(buf, off, e), 8)  # child_frame_id
        x, y, _, qx, qy, qz, qw = struct.unpack_from(e + "7d", buf, off)
        vx, vy, _, _, _, wz = struct.unpack_from(e + "6d", buf, off + 8 * (7 + 36))  # after the pose covariance
    except struct.error as err:
        raise CdrError(f"truncated Odometry ({err})") from err
    return stamp_ns(sec, nsec), (x, y, qx, qy, qz, qw, vx, vy, wz)


def odometry(buf) -> tuple[int, tuple[float, ...]]:
    """The bag's read of a nav_msgs/Odometry: :func:`read_odometry` with the stamp as recorded (not checked)."""
    return read_odometry(buf, _recorded_ns)


# -- sensor_msgs/JointState -----------------------------------------------------------------------------------

class JointStateNames:
    """Cache of the last decoded name list of a topic (its serialized block and the names; they rarely change)."""

    def __init__(self) -> None:
        self.block: bytes = b""
        self.names: tuple[str, ...] = ()


def _joint_state_layout(buf, cache: JointStateNames | None = None):
    """The walk of a serialized sensor_msgs/JointState: (endianness, stamp sec, nanosec, (start, end) of the
    header's frame_id bytes, name list start, end, names, [(offset, length)] of position, velocity, effort).
    CdrError when the bytes are not the layout; nothing else is checked. With ``cache``, a name list whose
    bytes are the cached block is not decoded again (and a decoded one is cached)."""
    try:
        e = _endian(buf)
        sec, nsec = struct.unpack_from(e + "iI", buf, _HEAD)
        frame0 = _HEAD + 8 + 4
        off = _skip_string(buf, _HEAD + 8, e)  # header.frame_id
        frame = (frame0, max(off - 1, frame0))  # without the NUL
        names_start = off = _align(off, 4)
        block = cache.block if cache is not None else b""
        if block and buf[names_start:names_start + len(block)] == block:
            names, off = cache.names, names_start + len(block)
        else:
            out, off = string_seq(buf, off, e)
            names = tuple(out)
            if cache is not None:
                cache.block, cache.names = bytes(buf[names_start:off]), names
        names_end = off
        seqs = []
        for _ in range(3):  # position, velocity, effort
            off, n = _double_seq(buf, off, e)
            seqs.append((off, n))
            off += 8 * n
    except struct.error as err:
        raise CdrError(f"truncated JointState ({err})") from err
    except UnicodeDecodeError as err:
        raise CdrError(f"bad name list ({err})") from err
    return e, sec, nsec, frame, names_start, names_end, names, seqs


def joint_state(buf, cache: JointStateNames | None = None):
    """The bag's read of a sensor_msgs/JointState: (stamp [ns], names, position, velocity, effort), the arrays
    read-only views into ``buf`` of the lengths recorded; the stamp as recorded (not checked)."""
    e, sec, nsec, _, _, _, names, seqs = _joint_state_layout(buf, cache)
    dt = e + "f8"
    position, velocity, effort = (np.frombuffer(buf, dtype=dt, count=n, offset=off) for off, n in seqs)
    return _recorded_ns(sec, nsec), names, position, velocity, effort


def joint_state_frame_id(buf) -> str:
    """The header.frame_id of a serialized sensor_msgs/JointState as recorded ('' when it is not UTF-8)."""
    frame = _joint_state_layout(buf)[3]
    try:
        return bytes(buf[frame[0]:frame[1]]).decode()
    except UnicodeDecodeError:
        return ""


def _parse_joint_state(buf):
    """The nodes' checks on :func:`_joint_state_layout`: a stamp that is a time, every sequence one entry per
    name or none. (stamp [ns], name list start, end, names, (offset, length) of position, velocity, effort,
    endianness, (start, end) of frame_id)."""
    e, sec, nsec, frame, n0, n1, names, seqs = _joint_state_layout(buf)
    count = len(names)
    if any(n not in (count, 0) for _, n in seqs):
        raise CdrError("position / velocity / effort must have one entry per name (or none)")
    return _stamp_ns(sec, nsec), n0, n1, names, seqs[0], seqs[1], seqs[2], e, frame


def _parse_joint_command(buf) -> tuple[int, str, tuple[str, ...], int, int, tuple[int, int], int]:
    """(stamp [ns], header.frame_id, names, effort offset, effort length, (start, end) of frame_id, name list
    start) of a serialized JointState used as a command; the checks of :func:`read_joint_command`."""
    t_ns, n0, _, names, _, _, (f_off, f_n), e, frame = _parse_joint_state(buf)
    if f_n != len(names):
        raise CdrError(f"effort must have one entry per name ({len(names)}), got {f_n}")
    if e != "<":
        raise CdrError("big-endian JointState is not supported")
    try:
        frame_id = bytes(buf[frame[0]:frame[1]]).decode()
    except UnicodeDecodeError as err:
        raise CdrError(f"bad string ({err})") from err
    return t_ns, frame_id, names, f_off, f_n, frame, n0


def read_joint_command(buf) -> tuple[int, str, list[str], np.ndarray]:
    """(stamp [ns], header.frame_id, names, effort) of a serialized sensor_msgs/JointState used as a command
    (effort one entry per name; CdrError otherwise, StampError for a stamp that is no time)."""
    t_ns, frame_id, names, f_off, f_n, _, _ = _parse_joint_command(buf)
    return t_ns, frame_id, list(names), np.frombuffer(buf, dtype="<f8", count=f_n, offset=f_off)


class JointStateReader:
    """The nodes' read of a sensor_msgs/JointState (stamp checked; position and velocity one entry per name, or
    none) with a fast path: while a message has the same size and the same header frame and name list as the
    last one, its position and velocity are unpacked at the known offsets."""

    def __init__(self):
        self._key: bytes | None = None
        self._size = -1
        self._names_end = 0
        self._pos_fmt = self._vel_fmt = struct.Struct("<0d")
        self._pos_off = self._vel_off = 0
        self.names: list[str] = []

    def read(self, buf) -> tuple[int, tuple[float, ...], tuple[float, ...], bool]:
        """(stamp [ns], position, velocity, whether the name list changed); ``names`` is the name list."""
        if len(buf) == self._size and buf[12:self._names_end] == self._key:
            sec, nsec = struct.unpack_from("<iI", buf, _HEAD)
            return (_stamp_ns(sec, nsec), self._pos_fmt.unpack_from(buf, self._pos_off),
                    self._vel_fmt.unpack_from(buf, self._vel_off), False)
        t_ns, _, n1, names, (p_off, p_n), (v_off, v_n), _, e, _ = _parse_joint_state(buf)
        if e != "<":
            raise CdrError("big-endian JointState is not supported")
        self.names = list(names)
        self._size, self._names_end, self._key = len(buf), n1, bytes(buf[12:n1])
        self._pos_fmt, self._vel_fmt = struct.Struct(f"<{p_n}d"), struct.Struct(f"<{v_n}d")
        self._pos_off, self._vel_off = p_off, v_off
        return t_ns, self._pos_fmt.unpack_from(buf, p_off), self._vel_fmt.unpack_from(buf, v_off), True


class JointCommandReader:
    """:func:`read_joint_command` with a fast path (as :class:`JointStateReader`): while a message has the same
    size, encapsulation, frame_id length, name list and sequence lengths as the last one, only its stamp,
    frame_id and effort are read, at the known offsets. ``names`` is the name list of the last message."""

    def __init__(self):
        self._size = -1
        self._head = self._frame_len = self._key = b""
        self._key0 = self._key1 = 0
        self._frame = (0, 0)
        self._effort = struct.Struct("<0d")
        self._effort_off = 0
        self.names: list[str] = []

    def read(self, buf) -> tuple[int, str, tuple[float, ...], bool]:
        """(stamp [ns], header.frame_id, effort, whether the layout changed: ``names`` then re-read); CdrError /
        StampError as :func:`read_joint_command`."""
        if len(buf) == self._size and buf[self._key0:self._key1] == self._key \
                and buf[:_HEAD] == self._head and buf[_HEAD + 8:_HEAD + 12] == self._frame_len:
            sec, nsec = struct.unpack_from("<iI", buf, _HEAD)
            t_ns = _stamp_ns(sec, nsec)
            try:
                frame_id = bytes(buf[self._frame[0]:self._frame[1]]).decode()
            except UnicodeDecodeError as err:
                raise CdrError(f"bad string ({err})") from err
            return t_ns, frame_id, self._effort.unpack_from(buf, self._effort_off), False
        t_ns, frame_id, names, f_off, f_n, frame, n0 = _parse_joint_command(buf)
        self.names = list(names)
        self._size, self._head, self._frame_len = len(buf), bytes(buf[:_HEAD]), bytes(buf[_HEAD + 8:_HEAD + 12])
        self._key0, self._key1, self._key = n0, f_off, bytes(buf[n0:f_off])  # names and the sequence lengths
        self._frame, self._effort, self._effort_off = frame, struct.Struct(f"<{f_n}d"), f_off
        return t_ns, frame_id, self._effort.unpack_from(buf, f_off), True


# -- std_msgs/Float64MultiArray -------------------------------------------------------------------------------

def read_float64_array(buf) -> np.ndarray:
    """The data of a serialized std_msgs/Float64MultiArray (the layout is skipped), a read-only view."""
    try:
        e = _endian(buf)
        (ndim,) = struct.unpack_from(e + "I", buf, _HEAD)
        off = _HEAD + 4
        for _ in range(ndim):
            off = _skip_string(buf, off, e)  # label
            off = _align(off, 4) + 8  # size, stride
        off, n = _double_seq(buf, _align(off, 4) + 4, e)  # after data_offset
    except struct.error as err:
        raise CdrError(f"truncated Float64MultiArray ({err})") from err
    return np.frombuffer(buf, dtype=e + "f8", count=n, offset=off)


# -- writers (little endian) ----------------------------------------------------------------------------------

def write_stamp(buf: bytearray, off: int, t_ns: int) -> None:
    """Overwrite the builtin_interfaces/Time at ``off`` of a little-endian message with t [ns]."""
    struct.pack_into("<iI", buf, off, *divmod(int(t_ns), 1_000_000_000))


class CdrWriter:
    """Little-endian XCDR1 writer that records where the numbers it will overwrite later are."""

    def __init__(self):
        self.buf = bytearray(b"\x00\x01\x00\x00")

    def pad(self, n: int) -> None:
        self.buf += bytes(_align(len(self.buf), n) - len(self.buf))

    def u32(self, x: int) -> int:
        self.pad(4)
        off = len(self.buf)
        self.buf += struct.pack("<I", x)
        return off

    def stamp(self) -> int:
        off = len(self.buf)
        self.buf += bytes(8)
        return off

    def string(self, s: str) -> int:
        raw = s.encode() + b"\x00"
        self.u32(len(raw))
        off = len(self.buf)
        self.buf += raw
        return off

    def doubles(self, n: int) -> int:
        self.pad(8)
        off = len(self.buf)
        self.buf += bytes(8 * n)
        return off

    def double_seq(self, n: int) -> int:
        self.u32(n)
        return self.doubles(n) if n else len(self.buf)


class JointStateWriter:
    """A sensor_msgs/JointState with fixed names, serialized once; ``position``, ``velocity``, ``effort``
    are numpy views (sizes given) that write the message in place; ``data`` is the serialized message."""

    def __init__(self, names: list[str], sizes: tuple[int, int, int], frame_id: str = ""):
        w = CdrWriter()
        self._stamp = w.stamp()
        self._frame = (w.string(frame_id), len(frame_id.encode()))
        w.u32(len(names))
        for nm in names:
            w.string(nm)
        offs = [w.double_seq(n) for n in sizes]
        self.data = w.buf
        self.position, self.velocity, self.effort = (np.frombuffer(self.data, dtype="<f8", count=n, offset=o)
                                                     for n, o in zip(sizes, offs))

    def set_stamp(self, t_ns: int) -> None:
        """Stamp the message with t [ns]."""
        write_stamp(self.data, self._stamp, t_ns)

    def set_frame_id(self, text: bytes) -> None:
        """Overwrite header.frame_id in place with ``text`` of the length it was built with."""
        off, n = self._frame
        if len(text) != n:
            raise ValueError(f"frame_id: expected {n} bytes, got {len(text)}")
        self.data[off:off + n] = text


class Float64ArrayWriter:
    """A std_msgs/Float64MultiArray with one dimension (label, n, n); ``values`` writes its data in place."""

    def __init__(self, label: str, n: int):
        w = CdrWriter()
        w.u32(1)  # layout.dim: one MultiArrayDimension
        w.string(label)
        w.u32(n)  # size
        w.u32(n)  # stride
        w.u32(0)  # layout.data_offset
        off = w.double_seq(n)
        self.data = w.buf
        self.values = np.frombuffer(self.data, dtype="<f8", count=n, offset=off)


class StateWriter:
    """The sim's /joint_states and /odom, serialized once; ``set_stamp`` and the numpy views overwrite them.

    ``js`` and ``odom`` are the serialized messages (bytearrays, published as ``bytes``); the views
    ``pos``, ``vel``, ``eff`` (per joint) and ``pose`` = [x, y, z, q_x, q_y, q_z, q_w], ``twist`` =
    [v_x, v_y, v_z, ω_x, ω_y, ω_z] write into them.
    """

    def __init__(self, names: list[str], *, frame_id: str = "odom", child_frame_id: str = "base_link"):
        n = len(names)
        self._js = JointStateWriter(names, (n, n, n))
        self.js = self._js.data
        self.pos, self.vel, self.eff = self._js.position, self._js.velocity, self._js.effort
        w = CdrWriter()
        self._odom_stamp = w.stamp()
        w.string(frame_id)
        w.string(child_frame_id)
        pose = w.doubles(7)
        w.doubles(36)
        twist = w.doubles(6)
        w.doubles(36)
        self.odom = w.buf
        self.pose = np.frombuffer(self.odom, dtype="<f8", count=7, offset=pose)
        self.twist = np.frombuffer(self.odom, dtype="<f8", count=6, offset=twist)
        self.pose[6] = 1.0

    def set_stamp(self, t_ns: int) -> None:
        """Stamp both messages with t [ns]."""
        self._js.set_stamp(t_ns)
        write_stamp(self.odom, self._odom_stamp, t_ns)
