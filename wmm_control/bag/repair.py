"""`wmm bag repair`: a complete bag again from one cut off by SIGKILL, a power loss or a crash (ROS-free).

What ``ros2 bag reindex`` is to rosbag2, for the MCAP files the recorder writes. The recorder closes a chunk at
least every 0.25 s of bag time (and every 0.5 s of wall time) and flushes it to disk
(:mod:`wmm_control.bag.writer`), so a cut-off MCAP is a header and a run of complete chunks, then at most
one partial record. :func:`scan_mcap` reads the records in file order and stops at the first that is
truncated or corrupt; :func:`repair` writes every message it recovered into a new MCAP with an index, and a
metadata.yaml whose ``custom_data`` is what the recorder had stored on the way (``wmm_custom_data.yaml``:
the scenario, the parameters) plus ``wmm.repaired`` saying what was done. The new files replace the old
ones only once the new bag has been read back whole.
"""

from __future__ import annotations

import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path
from zlib import crc32

import yaml
from rosbags.rosbag2.metadata import parse_qos

from wmm_control.bag.errors import BagError

__all__ = ["McapScan", "RepairReport", "scan_mcap", "needs_repair", "repair", "MCAP_MAGIC"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06


@dataclass
class McapScan:
    """What the records of an MCAP file (possibly cut off) hold."""

    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)  # id → (name, encoding, data)
    # id → (schema id, topic, message encoding, metadata)
    channels: dict[int, tuple[int, str, str, dict[str, str]]] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)  # (channel id, log time, data)
    complete: bool = False  # a footer was reached
    good_bytes: int = 0  # where the last whole record ended
    size: int = 0
    stop_reason: str = ""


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
    """(op, body) of each record in buf[pos:end]; _Cut at a truncated one."""
    while pos < end:
        if pos + 9 > end:
            raise _Cut(f"truncated record header at byte {pos}")
        op = buf[pos]
        (n,) = struct.unpack_from("<Q", buf, pos + 1)
        if pos + 9 + n > end:
            raise _Cut(f"record of {n} bytes cut off at byte {pos}")
        yield op, buf[pos + 9:pos + 9 + n], pos + 9 + n
        pos += 9 + n


def _chunk_records(body: memoryview) -> memoryview:
    """The decompressed records of a chunk (CRC checked when present)."""
    _t0, _t1, size, crc = _u("<QQQI", body, 0)
    compression, pos = _string(body, 28)
    (n,) = _u("<Q", body, pos)
    data = bytes(body[pos + 8:pos + 8 + n])
    if len(data) != n:
        raise _Cut("truncated chunk")
    try:
        if compression == "zstd":
            from rosbags.rosbag2.storage_mcap import zstd

            data = zstd.decompress(data)
        elif compression == "lz4":
            from lz4.frame import decompress

            data = decompress(data)
        elif compression:
            raise _Cut(f"chunk compression {compression!r} unknown")
    except _Cut:
        raise
    except Exception as err:  # noqa: BLE001 - any decompressor error: a corrupt chunk
        raise _Cut(f"corrupt chunk ({err})") from err
    if len(data) != size or (crc and crc32(data) != crc):
        raise _Cut("chunk checksum or size mismatch")
    return memoryview(data)


def _take(scan: McapScan, op: int, body: memoryview) -> None:
    if op == _OP_SCHEMA:
        (sid,) = _u("<H", body, 0)
        name, pos = _string(body, 2)
        encoding, pos = _string(body, pos)
        (n,) = _u("<I", body, pos)
        scan.schemas[sid] = (name, encoding, bytes(body[pos + 4:pos + 4 + n]))
    elif op == _OP_CHANNEL:
        cid, sid = _u("<HH", body, 0)
        topic, pos = _string(body, 4)
        encoding, pos = _string(body, pos)
        (n,) = _u("<I", body, pos)
        meta, mpos, mend = {}, pos + 4, pos + 4 + n
        while mpos < mend:
            key, mpos = _string(body, mpos)
            meta[key], mpos = _string(body, mpos)
        scan.channels[cid] = (sid, topic, encoding, meta)
    elif op == _OP_MESSAGE:
        cid, _seq, log_time, _pub = _u("<HIQQ", body, 0)
        scan.messages.append((cid, log_time, bytes(body[22:])))


def scan_mcap(path: str | Path) -> McapScan:
    """Every schema, channel and message in the whole records of an MCAP file, in file order."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise BagError(f"{path}: cannot read ({err.strerror})") from err
    scan = McapScan(size=len(raw))
    if raw[:8] != MCAP_MAGIC:
        raise BagError(f"{path}: not an MCAP file")
    buf = memoryview(raw)
    pos = 8
    scan.good_bytes = pos
    try:
        for op, body, end in _records(buf, pos, len(buf)):
            if op == _OP_CHUNK:
                inner = _chunk_records(body)
                kept = len(scan.messages)
                try:
                    for iop, ibody, _ in _records(inner, 0, len(inner)):
                        _take(scan, iop, ibody)
                except _Cut:
                    del scan.messages[kept:]
                    raise
            elif op == _OP_FOOTER:
                scan.complete = True
                scan.good_bytes = end
                break
            else:
                _take(scan, op, body)
            scan.good_bytes = end
    except _Cut as cut:
        scan.stop_reason = str(cut)
    return scan


@dataclass
class RepairReport:
    """What :func:`repair` found and did."""

    bag: Path
    repaired: bool
    messages: dict[str, int]
    t_first_s: float = 0.0
    t_last_s: float = 0.0
    discarded_bytes: int = 0
    reason: str = ""

    def line(self) -> str:
        """One line for the CLI."""
        if not self.repaired:
            return f"{self.bag}: {self.reason}"
        n = sum(self.messages.values())
        return (f"{self.bag}: repaired: {n} messages on {len(self.messages)} topics, bag time "
                f"{self.t_first_s:.3f}–{self.t_last_s:.3f} s; {self.discarded_bytes} bytes of a cut-off tail "
                f"discarded ({self.reason or 'none'})")


def _mcap_file(bag: Path) -> Path:
    if not bag.is_dir():
        raise BagError(f"{bag}: not a bag folder")
    files = sorted(bag.glob("*.mcap"))
    if len(files) != 1:
        raise BagError(f"{bag}: expected one .mcap file, found {len(files)} (only MCAP bags can be repaired)")
    return files[0]


def needs_repair(bag: str | Path) -> bool:
    """True for a bag folder whose metadata.yaml is missing or whose MCAP has no footer."""
    bag = Path(bag)
    mcap = _mcap_file(bag)
    if not (bag / "metadata.yaml").is_file():
        return True
    with open(mcap, "rb") as f:
        f.seek(0, 2)
        if f.tell() < 16:
            return True
        f.seek(-8, 2)
        return f.read(8) != MCAP_MAGIC


def _custom_data(bag: Path) -> dict[str, str]:
    from wmm_control.bag.writer import CUSTOM_DATA_FILE

    custom: dict[str, str] = {}
    meta = bag / "metadata.yaml"
    for src in (meta, bag / CUSTOM_DATA_FILE):
        try:
            doc = yaml.safe_load(src.read_text()) or {}
        except (OSError, yaml.YAMLError):
            continue
        if src == meta:
            doc = (doc.get("rosbag2_bagfile_information") or {}).get("custom_data") or {}
        if isinstance(doc, dict):
            custom.update({str(k): str(v) for k, v in doc.items()})
    return custom


def repair(bag: str | Path, *, keep_original: bool = False) -> RepairReport:
    """Rebuild ``bag``'s MCAP index and metadata.yaml from its whole records (module docstring)."""
    from rosbags.rosbag2 import Reader

    from wmm_control.bag.writer import CUSTOM_DATA_FILE, RESERVE_FILE, BagWriter

    bag = Path(bag)
    mcap = _mcap_file(bag)
    if not needs_repair(bag):
        return RepairReport(bag, False, {}, reason="complete (an indexed MCAP and metadata.yaml): nothing to repair")
    scan = scan_mcap(mcap)
    tmp_root = bag.parent / f".{bag.name}.repair"
    shutil.rmtree(tmp_root, ignore_errors=True)
    tmp_root.mkdir()
    try:
        writer = BagWriter(tmp_root / bag.name, min_free_mb=0.0)
        conns, counts = {}, {}
        for cid, (sid, topic, _enc, meta) in sorted(scan.channels.items()):
            msgtype = scan.schemas.get(sid, ("?",))[0]
            try:
                qos = parse_qos(meta.get("offered_qos_profiles", ""))
            except Exception:  # noqa: BLE001 - unreadable QoS: the bag still plays with the defaults
                qos = []
            conns[cid] = writer.add_topic(topic, msgtype, offered_qos=qos)
        t0, t1 = None, None
        for cid, t, data in scan.messages:
            conn = conns.get(cid)
            if conn is None:
                continue  # a message whose channel record was lost with the tail
            writer.write(conn, t, data)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            t0 = t if t0 is None else min(t0, t)
            t1 = t if t1 is None else max(t1, t)
        report = RepairReport(bag, True, counts, (t0 or 0) * 1e-9, (t1 or 0) * 1e-9,
                              scan.size - scan.good_bytes, scan.stop_reason)
        for key, value in _custom_data(bag).items():
            writer.set_custom_data(key, value)
        writer.set_custom_data("wmm.repaired", report.line())
        writer.close()
        with Reader(tmp_root / bag.name) as reader:  # read back whole before anything is replaced
            if reader.message_count != sum(counts.values()):
                raise BagError(f"{bag}: the repaired bag reads back {reader.message_count} of "
                               f"{sum(counts.values())} messages: the original is left as it was")
        new = tmp_root / bag.name
        if keep_original:
            mcap.rename(mcap.with_name(mcap.name + ".truncated"))
        else:
            mcap.unlink()
        (new / f"{bag.name}.mcap").replace(bag / f"{bag.name}.mcap")  # the name metadata.yaml gives
        (new / "metadata.yaml").replace(bag / "metadata.yaml")
        for leftover in (CUSTOM_DATA_FILE, RESERVE_FILE):
            (bag / leftover).unlink(missing_ok=True)
        return report
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)
