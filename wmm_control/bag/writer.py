"""Writing a rosbag2 bag whose timeline is sim time (ROS-free; the recorder node feeds it).

- :class:`BagWriter` wraps :class:`rosbags.rosbag2.Writer`: MCAP storage (zstd-compressed chunks, which
  ``ros2 bag``, Foxglove and PlotJuggler read), Jazzy type definitions in the bag (MCAP schemas + RIHS01
  hashes in metadata.yaml), ``custom_data`` for how the bag was made. Every check that can fail is done
  when the bag is created (existing path, unwritable folder, full disk), not at the first message.
- :class:`SimClockStamper` gives each message the sim time in force when it was *published*: the value
  of the latest /clock whose DDS source timestamp is not later than the message's (what
  ``ros2 bag record --use-sim-time`` records), however late the recorder processes it. The recorder uses
  it for messages without a header (the commands: exact in lockstep, the sim waits for them) and as the
  plausibility check of header stamps (a stamped message's bag time is its stamp).
"""

from __future__ import annotations

import bisect
import os
import shutil
from pathlib import Path

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.typesys import Stores, get_typestore

from wmm_control.bag.errors import BagError

__all__ = ["BagWriter", "SimClockStamper", "STORAGES", "jazzy_typestore"]

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
_TYPESTORE = None


def jazzy_typestore():
    """The rosbags type store of ROS 2 Jazzy (built once)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


class BagWriter:
    """A new rosbag2 bag at ``path`` (a folder that must not exist yet; it is never overwritten).

    Parameters
    ----------
    path:
        The bag folder to create.
    storage:
        ``"mcap"`` (default) or ``"sqlite3"``.
    compression:
        ``"zstd"`` (MCAP chunk compression, transparent to every reader) or ``"none"``.
    min_free_mb:
        Refuse to start when the file system has less free space [MB].
    """

    def __init__(self, path: str | Path, *, storage: str = "mcap", compression: str = "zstd",
                 min_free_mb: float = 50.0) -> None:
        self.path = Path(path)
        if storage not in STORAGES:
            raise BagError(f"storage: expected one of {', '.join(STORAGES)}, got {storage!r}")
        if compression not in ("zstd", "none"):
            raise BagError(f"compression: expected zstd or none, got {compression!r}")
        if self.path.exists() or self.path.is_symlink():
            raise BagError(f"{self.path} exists already: a bag is never overwritten (choose another path)")
        parent = self.path.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise BagError(f"{self.path}: cannot create the folder {parent} ({err.strerror})") from err
        if not os.access(parent, os.W_OK | os.X_OK):
            raise BagError(f"{self.path}: the folder {parent} is not writable")
        free_mb = shutil.disk_usage(parent).free / 1e6
        if free_mb < min_free_mb:
            raise BagError(f"{self.path}: only {free_mb:.0f} MB free on {parent}, need at least {min_free_mb:.0f} MB")
        self.typestore = jazzy_typestore()
        self._writer = Writer(self.path, version=Writer.VERSION_LATEST, storage_plugin=STORAGES[storage])
        if compression == "zstd" and storage == "mcap":
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        try:
            self._writer.open()
        except (WriterError, OSError) as err:
            raise BagError(f"{self.path}: cannot create the bag ({err})") from err
        self._open = True
        self.counts: dict[str, int] = {}
        self.connections: dict[str, Connection] = {}

    def has_header(self, msgtype: str) -> bool:
        """True when the type's first field is a std_msgs/Header (its stamp can be read in place)."""
        fields = self.typestore.fielddefs.get(msgtype)
        return bool(fields and fields[1] and fields[1][0][1][1:] == ("std_msgs/msg/Header",))

    @property
    def is_open(self) -> bool:
        """False once :meth:`close` has run."""
        return self._open

    def add_topic(self, topic: str, msgtype: str, *, offered_qos: list[Qos]) -> Connection:
        """Register a topic (once) with its type definition from the Jazzy store and its publishers' QoS."""
        if topic in self.connections:
            return self.connections[topic]
        if msgtype not in self.typestore.types:
            raise BagError(f"{topic}: type {msgtype} is not a ROS 2 Jazzy type known to rosbags")
        try:
            conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore,
                                               offered_qos_profiles=list(offered_qos))
        except WriterError as err:
            raise BagError(f"{self.path}: cannot add {topic} ({err})") from err
        self.connections[topic] = conn
        self.counts[topic] = 0
        return conn

    def write(self, conn: Connection, t_ns: int, data: bytes | memoryview) -> None:
        """Store one serialized message (CDR bytes exactly as received) at bag time ``t_ns`` [ns]."""
        try:
            self._writer.write(conn, int(t_ns), data)
        except OSError as err:
            raise BagError(f"{self.path}: write failed ({err.strerror or err})") from err
        self.counts[conn.topic] += 1

    def set_custom_data(self, key: str, value: str) -> None:
        """A string in metadata.yaml's ``custom_data`` (how the bag was made); last value wins."""
        self._writer.set_custom_data(key, str(value))

    def close(self) -> None:
        """Write the index and metadata.yaml; idempotent. On a write error the storage is aborted."""
        if not self._open:
            return
        self._open = False
        try:
            self._writer.close()
        except OSError as err:
            self._writer.abort()
            raise BagError(f"{self.path}: closing the bag failed ({err.strerror or err})") from err


class SimClockStamper:
    """Bag time = the sim time in force at a message's publication (see the module docstring).

    Messages published after the newest /clock seen so far wait (``pending``) until a later /clock
    arrives or :meth:`flush` is called; :meth:`clock` and :meth:`stamp` return the ``(t_ns, item)`` pairs
    that became resolved, in publication order.

    Parameters
    ----------
    keep:
        How many recent /clock samples to keep for the look-up (older ones are dropped).
    """

    def __init__(self, keep: int = 20000) -> None:
        self._src: list[int] = []  # DDS source timestamps [ns, wall] of /clock messages (non-decreasing)
        self._sim: list[int] = []  # their sim times [ns]
        self._pending: list[tuple[int, object]] = []
        self._keep = keep
        self.first_clock: tuple[int, int] | None = None  # (source ns, sim ns) of the first /clock
        self.last_clock: tuple[int, int] | None = None

    @property
    def pending(self) -> int:
        """Number of messages waiting for a later /clock."""
        return len(self._pending)

    def _lookup(self, src_ns: int) -> int:
        i = bisect.bisect_right(self._src, src_ns) - 1
        return self._sim[max(i, 0)]

    def clock(self, src_ns: int, sim_ns: int) -> list[tuple[int, object]]:
        """Record a /clock published at ``src_ns`` carrying ``sim_ns``; return the messages it resolves."""
        if self._src and src_ns < self._src[-1]:
            src_ns = self._src[-1]  # one publisher, in order: a wall-clock step back must not reorder
        self._src.append(src_ns)
        self._sim.append(sim_ns)
        if self.first_clock is None:
            self.first_clock = (src_ns, sim_ns)
        self.last_clock = (src_ns, sim_ns)
        if len(self._src) > 2 * self._keep:
            del self._src[:self._keep], self._sim[:self._keep]
        if not self._pending:
            return []
        ready = [p for p in self._pending if p[0] < src_ns]
        if not ready:
            return []
        self._pending = [p for p in self._pending if p[0] >= src_ns]
        return [(self._lookup(s), item) for s, item in ready]

    def stamp(self, src_ns: int, item: object) -> list[tuple[int, object]]:
        """A message published at ``src_ns``: resolved now if a later /clock is known, else pending."""
        if self._src and src_ns < self._src[-1]:
            return [(self._lookup(src_ns), item)]
        self._pending.append((src_ns, item))
        return []

    def flush(self, before_src_ns: int | None = None) -> list[tuple[int, object]]:
        """Resolve pending messages (published before ``before_src_ns``, or all) with the newest /clock.

        Used at the end of a run and when no /clock comes for a while (sim paused). Before any /clock,
        messages get sim time 0.
        """
        if before_src_ns is None:
            ready, self._pending = self._pending, []
        else:
            ready = [p for p in self._pending if p[0] < before_src_ns]
            self._pending = [p for p in self._pending if p[0] >= before_src_ns]
        return [(self._lookup(s) if self._src else 0, item) for s, item in ready]
