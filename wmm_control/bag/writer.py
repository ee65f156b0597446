"""Writing a rosbag2 bag whose timeline is sim time, and that survives a full disk or a kill (ROS-free).

:class:`BagWriter` wraps :class:`rosbags.rosbag2.Writer`: MCAP storage (zstd-compressed chunks, which
``ros2 bag``, Foxglove and PlotJuggler read; with the MCAP CRCs of every chunk, the data section and the
summary, :mod:`wmm_control.bag.mcap_crc`), Jazzy type definitions in the bag (MCAP schemas + RIHS01 hashes
in metadata.yaml), ``custom_data`` for how the bag was made. Every check that can fail is done when the bag is
created (existing path, unwritable folder, too little free space), not at the first message. Beyond rosbags:

- **Chunks of at most ``chunk_s`` of bag time** (default 0.25 s; also closed after ``chunk_wall_s`` of wall
  time, :meth:`BagWriter.tick`), each flushed to the disk (``fdatasync``) as it closes. A recorder killed by
  SIGKILL or a power loss leaves every closed chunk readable: ``wmm bag repair`` (:mod:`wmm_control.bag.repair`)
  rebuilds the index and metadata.yaml, and loses at most the open chunk — the last 0.25 s of sim time, plus
  what the recorder had not yet taken from DDS.
- **custom_data on disk as it is set** (``wmm_custom_data.yaml`` in the bag folder, removed when metadata.yaml
  is written), so a repaired bag still carries its parameters.
- **A full disk or a write error** stops the writing but not the bag: a space reserve (``.wmm_reserve``,
  sized for the index) is released, the file is cut back to the end of the last complete chunk, and the
  index and metadata.yaml are written for what the bag holds. :attr:`BagWriter.failure` says what happened
  and :attr:`BagWriter.unwritten` counts, per topic, the messages not in the bag.
"""

from __future__ import annotations

import os
import shutil
import time
from collections import defaultdict
from io import BytesIO
from pathlib import Path
from typing import Callable

import yaml
from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2.storage_mcap import McapWriter, PendingChunk
from rosbags.typesys import Stores, get_typestore

from wmm_control.bag.errors import BagError
from wmm_control.bag.mcap_crc import CrcWriter
from wmm_control.bag.timeline import SimClockStamper

__all__ = ["BagWriter", "SimClockStamper", "STORAGES", "CUSTOM_DATA_FILE", "RESERVE_FILE", "jazzy_typestore"]

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
CUSTOM_DATA_FILE = "wmm_custom_data.yaml"  # custom_data while the bag is open (for `wmm bag repair`)
RESERVE_FILE = ".wmm_reserve"  # disk space held back for the index and metadata.yaml
RESERVE_MIN_BYTES = 256 * 1024
RESERVE_PER_CHUNK_BYTES = 512  # the summary's chunk index (~70 B + 10 B per channel), with a margin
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
        ``"mcap"`` (default) or ``"sqlite3"`` (no chunking, no space reserve: rosbags writes it whole).
    compression:
        ``"zstd"`` (MCAP chunk compression, transparent to every reader) or ``"none"``.
    min_free_mb:
        Refuse to start when the file system has less free space [MB].
    chunk_s, chunk_wall_s:
        Close (and flush to disk) the open MCAP chunk once it spans ``chunk_s`` of bag time, or at the first
        :meth:`tick` ``chunk_wall_s`` wall seconds after it opened; 0 = only at 1 MiB (rosbags' size).
    """

    def __init__(self, path: str | Path, *, storage: str = "mcap", compression: str = "zstd",
                 min_free_mb: float = 50.0, chunk_s: float = 0.25, chunk_wall_s: float = 0.5) -> None:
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
            raise BagError(f"{self.path}: only {free_mb:.1f} MB free on {parent}, need at least {min_free_mb:g} MB")
        self.typestore = jazzy_typestore()
        self._writer = CrcWriter(self.path, version=CrcWriter.VERSION_LATEST, storage_plugin=STORAGES[storage])
        if compression == "zstd" and storage == "mcap":
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        try:
            self._writer.open()
        except (WriterError, OSError) as err:
            raise BagError(f"{self.path}: cannot create the bag ({err})") from err
        self._open = True
        self.counts: dict[str, int] = {}
        self.connections: dict[str, Connection] = {}
        self.failure = ""  # why writing stopped early ('' = it did not)
        self.unwritten: dict[str, int] = {}  # messages not in the bag because writing stopped [per topic]
        self._custom: dict[str, str] = {}
        self.before_close: Callable[[], None] | None = None  # last custom_data, also when writing fails
        self._mcap = self._writer.storage if isinstance(self._writer.storage, McapWriter) else None
        self._chunk_ns = int(chunk_s * 1e9)
        self._chunk_wall_s = chunk_wall_s
        self._chunk_t0: int | None = None  # bag time of the open chunk's first message
        self._chunk_wall0 = 0.0
        self._reserve = self.path / RESERVE_FILE
        self._reserved = 0
        self._good: tuple | None = None  # the storage's state after the last chunk that reached the disk
        if self._mcap is not None:
            try:
                self._mcap.bio.flush()  # the MCAP header
                self._keep_reserve()
            except OSError as err:
                self._writer.abort()
                shutil.rmtree(self.path, ignore_errors=True)
                raise BagError(f"{self.path}: cannot reserve disk space for the index ({err.strerror})") from err
            self._mark_good()

    # -- set-up ---------------------------------------------------------------------------------------------
    def has_header(self, msgtype: str) -> bool:
        """True when the type's first field is a std_msgs/Header (its stamp can be read in place)."""
        fields = self.typestore.fielddefs.get(msgtype)
        return bool(fields and fields[1] and fields[1][0][1][1:] == ("std_msgs/msg/Header",))

    @property
    def is_open(self) -> bool:
        """False once :meth:`close` has run or writing failed."""
        return self._open and not self.failure

    @property
    def span_s(self) -> tuple[float, float] | None:
        """(first, last) bag time [s] of the messages the bag holds (None while it holds none)."""
        w = self._writer
        return None if w.max_timestamp < w.min_timestamp else (w.min_timestamp * 1e-9, w.max_timestamp * 1e-9)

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

    def set_custom_data(self, key: str, value: str) -> None:
        """A string in metadata.yaml's ``custom_data`` (how the bag was made); last value wins. Also written to
        ``wmm_custom_data.yaml`` at once (best effort), for a bag that is never closed."""
        self._writer.set_custom_data(key, str(value))
        self._custom[key] = str(value)
        if self._open and not self.failure:
            tmp = self.path / (CUSTOM_DATA_FILE + ".tmp")
            try:
                tmp.write_text(yaml.safe_dump(self._custom, sort_keys=True, allow_unicode=True))
                tmp.replace(self.path / CUSTOM_DATA_FILE)
            except OSError:
                tmp.unlink(missing_ok=True)

    # -- writing --------------------------------------------------------------------------------------------
    def write(self, conn: Connection, t_ns: int, data: bytes | memoryview) -> None:
        """Store one serialized message (CDR bytes exactly as received) at bag time ``t_ns`` [ns].

        Raises BagError when the disk is full or the write fails; the bag is then already closed with what
        it holds (:attr:`failure`, :attr:`unwritten`), and later calls only count the message as unwritten.
        """
        if self.failure or not self._open:
            self.unwritten[conn.topic] = self.unwritten.get(conn.topic, 0) + 1
            if self.failure:
                return
            raise BagError(f"{self.path}: the bag is closed")
        t_ns = int(t_ns)
        mcap = self._mcap
        if (mcap is not None and self._chunk_t0 is not None and self._chunk_ns
                and t_ns - self._chunk_t0 >= self._chunk_ns):
            self._close_chunk()
        try:
            self._writer.write(conn, t_ns, data)  # (rosbags closes a chunk itself at 1 MiB)
        except OSError as err:
            self.counts[conn.topic] += 1  # counted as written, then taken back with the chunk it was in
            self._fail(err)
        self.counts[conn.topic] += 1
        if mcap is not None:
            if self._chunk_t0 is None:
                self._chunk_t0, self._chunk_wall0 = t_ns, time.monotonic()
            if not mcap.chunk.msgs:  # rosbags closed the chunk (1 MiB): it is on disk once flushed
                self._chunk_t0 = None
                self._sync()

    def tick(self, now: float | None = None) -> None:
        """Housekeeping (call it every ~0.1 s): closes a chunk that has been open ``chunk_wall_s`` (a paused sim
        or a slow stream must not leave minutes of data in memory only)."""
        if (self._mcap is None or self.failure or not self._open or self._chunk_t0 is None
                or not self._chunk_wall_s):
            return
        if (time.monotonic() if now is None else now) - self._chunk_wall0 >= self._chunk_wall_s:
            self._close_chunk()

    def _close_chunk(self) -> None:
        try:
            if self._mcap.chunk.msgs:
                self._mcap.close_chunk()
            self._chunk_t0 = None
            self._sync()
        except OSError as err:
            self._fail(err)

    def _sync(self) -> None:
        """The closed chunks to the disk (flush + fdatasync), the reserve grown with the index, the state kept."""
        try:
            bio = self._mcap.bio
            bio.flush()
            os.fdatasync(bio.fileno())
            self._keep_reserve()
        except OSError as err:
            self._fail(err)
        self._mark_good()

    def _keep_reserve(self) -> None:
        """Hold back enough disk space for the summary (chunk index) and metadata.yaml."""
        need = RESERVE_MIN_BYTES + RESERVE_PER_CHUNK_BYTES * len(self._mcap.chunks) + 8 * sum(
            len(v) for v in self._custom.values())
        if need > self._reserved:
            need = 2 * need  # grow in steps
            with open(self._reserve, "ab") as f:
                os.posix_fallocate(f.fileno(), 0, need)
            self._reserved = need

    def _mark_good(self) -> None:
        m, w = self._mcap, self._writer
        self._good = (m.bio.tell(), len(m.chunks), m.message_start_time, m.message_end_time, dict(m.channel_stats),
                      dict(w.counts), w.min_timestamp, w.max_timestamp, dict(self.counts), m.data_crc)

    # -- failure and end ------------------------------------------------------------------------------------
    def _fail(self, err: OSError) -> None:
        """Writing failed: back to the last chunk on disk, index and metadata for it, BagError (module doc)."""
        what = err.strerror or str(err)
        self.failure = f"write failed ({what})"
        if self._mcap is None or self._good is None:
            self._open = False
            self._writer.abort()
            raise BagError(f"{self.path}: {self.failure}; the bag has no index") from err
        m, w = self._mcap, self._writer
        end, n_chunks, m_t0, m_t1, m_stats, w_counts, w_t0, w_t1, counts, data_crc = self._good
        for topic, n in self.counts.items():
            lost = n - counts.get(topic, 0)
            if lost:
                self.unwritten[topic] = self.unwritten.get(topic, 0) + lost
        self.counts = counts
        try:  # drop what Python still buffers (never written after the cut), cut the file back
            m.bio.raw.close()
        except OSError:
            pass
        self._reserve.unlink(missing_ok=True)
        self._reserved = 0
        try:
            m.bio = open(m.path, "r+b")
            m.bio.truncate(end)
            m.bio.seek(end)
        except OSError as err2:
            self._open = False
            raise BagError(f"{self.path}: {self.failure}; cannot cut the bag back ({err2.strerror})") from err
        del m.chunks[n_chunks:]
        m.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))  # (as rosbags makes one)
        m.message_start_time, m.message_end_time, m.channel_stats, m.data_crc = m_t0, m_t1, m_stats, data_crc
        w.counts, w.min_timestamp, w.max_timestamp = w_counts, w_t0, w_t1
        self._chunk_t0 = None
        unwritten = ", ".join(f"{t} {n}" for t, n in sorted(self.unwritten.items()))
        self._writer.set_custom_data("wmm.write_error", f"{self.failure}; not written: {unwritten or 'nothing'}")
        try:
            self._finalize()
        except OSError as err2:
            raise BagError(f"{self.path}: {self.failure}; writing the index failed too ({err2.strerror})") from err
        raise BagError(f"{self.path}: {self.failure}: the bag was closed with what it holds") from err

    def _finalize(self) -> None:
        if self.before_close is not None:
            hook, self.before_close = self.before_close, None
            hook()
        self._open = False
        self._reserve.unlink(missing_ok=True)  # room for the index and metadata.yaml
        try:
            self._writer.close()
        except OSError:
            self._writer.abort()
            raise
        (self.path / CUSTOM_DATA_FILE).unlink(missing_ok=True)

    def close(self) -> None:
        """Write the index and metadata.yaml; idempotent. On a write error the storage is aborted."""
        if not self._open:
            return
        try:
            self._finalize()
        except OSError as err:
            raise BagError(f"{self.path}: closing the bag failed ({err.strerror or err})") from err
