"""Walking the records of an MCAP file in file order, its CRCs checked (ROS-free; for repair and the integrity check).

:func:`scan_mcap` reads the top-level records one by one and stops at the first that is cut off (a file whose
writer was killed). On the way it checks what MCAP lets a writer check (a CRC of 0 means "not computed" and is
accepted, as in bags written before the writer computed them):

- each Chunk: decompressed to its ``uncompressed_size`` at most, that size and its ``uncompressed_crc``; its
  records whole. A chunk that fails is *damaged*: left out, with the message counts per channel its Message
  Index records give (:class:`DamagedChunk`), and the walk goes on with the next record;
- DataEnd's ``data_section_crc`` (every byte before it) and the Footer's ``summary_crc`` (the summary section
  through the Footer's ``summary_offset_start``).

Schemas and channels come from the chunks first (a later record of the same id, e.g. in a damaged summary, does
not replace them); messages are kept only when asked (`wmm bag repair`), not for a check.
"""

from __future__ import annotations

import mmap
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from zlib import crc32

from wmm_control.bag.errors import BagError

__all__ = ["MCAP_MAGIC", "DamagedChunk", "McapScan", "scan_mcap"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06
_OP_MESSAGE_INDEX, _OP_DATA_END = 0x07, 0x0F


@dataclass
class DamagedChunk:
    """A chunk left out: where its record starts, why, and the messages per channel id its index counts."""

    offset: int
    reason: str
    counts: dict[int, int] = field(default_factory=dict)


@dataclass
class McapScan:
    """What the records of an MCAP file (possibly cut off or damaged) hold."""

    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)  # id → (name, encoding, data)
    # id → (schema id, topic, message encoding, metadata)
    channels: dict[int, tuple[int, str, str, dict[str, str]]] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)  # (channel id, log time, data)
    complete: bool = False  # a footer was reached
    end_magic: bool = False  # the file ends with the MCAP magic (its writer finished it)
    good_bytes: int = 0  # where the last whole record ended
    size: int = 0
    stop_reason: str = ""
    damaged: list[DamagedChunk] = field(default_factory=list)
    data_crc_ok: bool | None = None  # None: not computed (0), or no DataEnd reached
    summary_crc_ok: bool | None = None
    summary_span: tuple[int, int] = (0, 0)  # the bytes the summary CRC covers

    def topics(self, counts: dict[int, int]) -> dict[str, int]:
        """Per-channel counts per topic (a channel no record names: 'channel N')."""
        out: dict[str, int] = {}
        for cid, n in counts.items():
            topic = self.channels[cid][1] if cid in self.channels else f"channel {cid}"
            out[topic] = out.get(topic, 0) + n
        return out

    def damage_line(self) -> str:
        """The damaged chunks in one phrase: 'chunk at byte B (/topic N, …), …' ('' when none)."""
        parts = []
        for d in self.damaged:
            topics = ", ".join(f"{t} {n}" for t, n in self.topics(d.counts).items()) or "no message index"
            parts.append(f"chunk at byte {d.offset} ({topics}: {d.reason})")
        return "; ".join(parts)


class _Cut(Exception):
    """The data ends inside a record, or a record is corrupt."""


def _u(fmt: str, buf: memoryview, pos: int) -> tuple:
    try:
        return struct.unpack_from(fmt, buf, pos)
    except struct.error as err:
        raise _Cut("truncated record") from err


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = _u("<I", buf, pos)
    if pos + 4 + n > len(buf):
        raise _Cut("truncated string")
    return bytes(buf[pos + 4:pos + 4 + n]).decode("utf-8", "replace"), pos + 4 + n


def _records(buf: memoryview, pos: int, end: int):
    """(op, body, start, end) of each record in buf[pos:end]; _Cut at a truncated one."""
    while pos < end:
        if pos + 9 > end:
            raise _Cut(f"truncated record header at byte {pos}")
        op = buf[pos]
        (n,) = struct.unpack_from("<Q", buf, pos + 1)
        if pos + 9 + n > end:
            raise _Cut(f"record of {n} bytes cut off at byte {pos}")
        yield op, buf[pos + 9:pos + 9 + n], pos, pos + 9 + n
        pos += 9 + n


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    """At most ``size`` + 1 bytes of the chunk's records (a damaged size field allocates no more than that)."""
    if compression == "zstd":
        try:
            from compression import zstd
        except ImportError:  # Python < 3.14 (rosbags' dependency)
            from backports import zstd
        return zstd.ZstdDecompressor().decompress(data, max_length=size + 1)
    if compression == "lz4":
        from lz4.frame import decompress

        return decompress(data)
    if compression:
        raise _Cut(f"chunk compression {compression!r} unknown")
    return data


def _chunk_records(body: memoryview) -> memoryview:
    """The decompressed records of a chunk (size and CRC checked; a CRC of 0 is not computed)."""
    _t0, _t1, size, crc = _u("<QQQI", body, 0)
    compression, pos = _string(body, 28)
    (n,) = _u("<Q", body, pos)
    data = bytes(body[pos + 8:pos + 8 + n])
    if len(data) != n:
        raise _Cut("truncated chunk")
    try:
        data = _decompress(compression, data, size)
    except _Cut:
        raise
    except Exception as err:  # noqa: BLE001 - any decompressor error: a corrupt chunk
        raise _Cut(f"does not decompress ({err})") from err
    if len(data) != size:
        raise _Cut(f"{len(data)} bytes decompressed, its header says {size}")
    if crc and crc32(data) != crc:
        raise _Cut("CRC mismatch")
    return memoryview(data)


def _take(scan: McapScan, op: int, body: memoryview, messages: bool) -> None:
    if op == _OP_SCHEMA:
        (sid,) = _u("<H", body, 0)
        name, pos = _string(body, 2)
        encoding, pos = _string(body, pos)
        (n,) = _u("<I", body, pos)
        scan.schemas.setdefault(sid, (name, encoding, bytes(body[pos + 4:pos + 4 + n])))
    elif op == _OP_CHANNEL:
        cid, sid = _u("<HH", body, 0)
        topic, pos = _string(body, 4)
        encoding, pos = _string(body, pos)
        (n,) = _u("<I", body, pos)
        meta, mpos, mend = {}, pos + 4, pos + 4 + n
        while mpos < mend:
            key, mpos = _string(body, mpos)
            meta[key], mpos = _string(body, mpos)
        scan.channels.setdefault(cid, (sid, topic, encoding, meta))
    elif op == _OP_MESSAGE and messages:
        cid, _seq, log_time, _pub = _u("<HIQQ", body, 0)
        scan.messages.append((cid, log_time, bytes(body[22:])))


def _chunk(scan: McapScan, body: memoryview, start: int, messages: bool) -> DamagedChunk | None:
    """The chunk's records taken, or the chunk left out whole (its DamagedChunk)."""
    kept = len(scan.messages)
    staged = McapScan()
    try:
        inner = _chunk_records(body)
        for iop, ibody, _, _ in _records(inner, 0, len(inner)):
            _take(staged, iop, ibody, messages)
    except _Cut as cut:
        del scan.messages[kept:]
        return DamagedChunk(start, str(cut))
    for sid, schema in staged.schemas.items():
        scan.schemas.setdefault(sid, schema)
    for cid, channel in staged.channels.items():
        scan.channels.setdefault(cid, channel)
    scan.messages.extend(staged.messages)
    return None


def _summary(scan: McapScan, buf: memoryview, data_end: int) -> None:
    """The Footer (at the end of the file) and the summary: its CRC checked, its schemas and channels taken when
    it passes (or has none); a summary that fails is left out (the data section has what the scan needs)."""
    at = len(buf) - 8 - 29
    if not scan.end_magic or at < data_end or buf[at] != _OP_FOOTER or _u("<Q", buf, at + 1)[0] != 20:
        scan.stop_reason = "cut off after the data section (no footer)"
        return
    summary_start, _offsets, crc = _u("<QQI", buf, at + 9)
    scan.summary_span = (summary_start, at + 25)
    scan.complete = True
    scan.good_bytes = len(buf)
    if summary_start and not data_end <= summary_start <= at:
        scan.summary_crc_ok = False if crc else None
        return
    if crc:
        scan.summary_crc_ok = crc32(buf[summary_start:at + 25]) == crc
    if summary_start and scan.summary_crc_ok is not False:
        try:
            for op, body, _, _ in _records(buf, summary_start, at):
                _take(scan, op, body, False)
        except _Cut:
            pass  # a summary without a CRC that does not parse: the chunks' schemas and channels stand


def scan_mcap(path: str | Path, *, messages: bool = True) -> McapScan:
    """Every schema, channel (and, with ``messages``, message) of an MCAP file's whole records, in file order."""
    path = Path(path)
    try:
        with open(path, "rb") as f:  # mapped, not read: a check of a large bag holds one chunk at a time
            raw = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) if os.fstat(f.fileno()).st_size else b""
    except OSError as err:
        raise BagError(f"{path}: cannot read ({err.strerror})") from err
    scan = McapScan(size=len(raw))
    if raw[:8] != MCAP_MAGIC:
        raise BagError(f"{path}: not an MCAP file")
    scan.end_magic = len(raw) >= 16 and raw[-8:] == MCAP_MAGIC
    buf = memoryview(raw)  # (the mapping is unmapped once the scan's views are gone)
    scan.good_bytes = 8
    last: DamagedChunk | None = None  # the damaged chunk whose message indexes follow
    try:
        for op, body, start, end in _records(buf, 8, len(buf)):
            if op == _OP_CHUNK:
                last = _chunk(scan, body, start, messages)
                if last is not None:
                    scan.damaged.append(last)
            elif op == _OP_MESSAGE_INDEX and last is not None:
                cid, n = _u("<HI", body, 0)
                last.counts[cid] = last.counts.get(cid, 0) + n // 16
            elif op == _OP_DATA_END:
                (crc,) = _u("<I", body, 0)
                scan.data_crc_ok = None if not crc else crc32(buf[:start]) == crc
                scan.good_bytes = end
                _summary(scan, buf, end)
                break
            else:
                _take(scan, op, body, messages)
            if op != _OP_CHUNK and op != _OP_MESSAGE_INDEX:
                last = None
            scan.good_bytes = end
    except _Cut as cut:
        scan.stop_reason = str(cut)
    return scan
