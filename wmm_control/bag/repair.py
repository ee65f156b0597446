"""`wmm bag repair`: a complete bag again from one cut off by SIGKILL, a power loss or a crash (ROS-free).

What ``ros2 bag reindex`` is to rosbag2, for the MCAP files the recorder writes. The recorder closes a chunk at
least every 0.25 s of bag time (and every 0.5 s of wall time) and flushes it to disk
(:mod:`wmm_control.bag.writer`), so a cut-off MCAP is a header and a run of complete chunks, then at most
one partial record. :func:`~wmm_control.bag.mcap_scan.scan_mcap` reads the records in file order, leaves out
each chunk that fails its CRC, size or decompression (a damaged chunk: its messages are lost, every other chunk's
kept) and stops at the first record that is cut off; :func:`repair` writes every message it recovered into a new
MCAP with an index, and a metadata.yaml whose ``custom_data`` is what the recorder had stored on the way
(``wmm_custom_data.yaml``: the scenario, the parameters) plus ``wmm.repaired`` saying what was done, and, for
damaged chunks, their messages added to ``wmm.lost`` (so `wmm analyze` calls the bag incomplete). The new files
replace the old ones only once the new bag has been read back whole; a damaged original is kept aside.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from rosbags.rosbag2.metadata import parse_qos

from wmm_control.bag.errors import BagError
from wmm_control.bag.integrity import scan_problem
from wmm_control.bag.mcap_scan import MCAP_MAGIC, McapScan, scan_mcap
from wmm_control.config_loader import read_data_yaml
from wmm_control.errors import ConfigError

__all__ = ["McapScan", "RepairReport", "scan_mcap", "needs_repair", "repair", "MCAP_MAGIC"]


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
    lost: dict[str, int] = field(default_factory=dict)  # messages of damaged chunks left out, per topic
    damage: str = ""  # the damaged chunks (offset, topics, counts) or records, '' when none
    kept_as: Path | None = None  # where the original MCAP was kept
    incomplete: bool = False  # messages were lost with damaged data (not only a cut-off tail)

    def line(self) -> str:
        """One line for the CLI."""
        if not self.repaired:
            return f"{self.bag}: {self.reason}"
        n = sum(self.messages.values())
        out = (f"{self.bag}: repaired: {n} messages on {len(self.messages)} topics, bag time "
               f"{self.t_first_s:.3f}–{self.t_last_s:.3f} s; {self.discarded_bytes} bytes of a cut-off tail "
               f"discarded ({self.reason or 'none'})")
        if self.incomplete:
            lost = ", ".join(f"{t} {k}" for t, k in sorted(self.lost.items())) or "not counted"
            out += f"; INCOMPLETE: messages lost with the damaged data (lost: {lost}): {self.damage}"
        elif self.damage:
            out += f"; the index rebuilt from the data section ({self.damage}), every chunk intact"
        if self.kept_as is not None:
            out += f"; the original kept as {self.kept_as.name}"
        return out


def _mcap_file(bag: Path) -> Path:
    if not bag.is_dir():
        raise BagError(f"{bag}: not a bag folder")
    files = sorted(bag.glob("*.mcap"))
    if len(files) != 1:
        raise BagError(f"{bag}: expected one .mcap file, found {len(files)} (only MCAP bags can be repaired)")
    return files[0]


def needs_repair(bag: str | Path) -> bool:
    """True for a bag folder whose metadata.yaml is missing or whose MCAP is cut off or fails a CRC
    (:mod:`wmm_control.bag.mcap_scan`)."""
    bag = Path(bag)
    mcap = _mcap_file(bag)
    if not (bag / "metadata.yaml").is_file():
        return True
    scan = scan_mcap(mcap, messages=False)
    return not scan.complete or bool(scan_problem(scan))


def _custom_data(bag: Path) -> dict[str, str]:
    """custom_data of metadata.yaml, then of the writer's wmm_custom_data.yaml (each read bounded, as params files
    are: a malformed one is a BagError; a missing one is skipped)."""
    from wmm_control.bag.writer import CUSTOM_DATA_FILE

    custom: dict[str, str] = {}
    meta = bag / "metadata.yaml"
    for src in (meta, bag / CUSTOM_DATA_FILE):
        if not src.exists():
            continue
        try:
            doc = read_data_yaml(src) or {}
        except ConfigError as err:
            raise BagError(f"cannot repair: {err}") from err
        if src == meta and isinstance(doc, dict):
            info = doc.get("rosbag2_bagfile_information")
            doc = (info.get("custom_data") if isinstance(info, dict) else None) or {}
        if isinstance(doc, dict):
            custom.update({str(k): str(v) for k, v in doc.items()})
    return custom


def _lost_with(custom: dict[str, str], lost: dict[str, int]) -> dict[str, str]:
    """custom_data whose ``wmm.lost`` (the run's messages the bag lacks, :mod:`wmm_control.bag.recording`)
    also counts the messages of the damaged chunks: `wmm analyze` then calls the repaired bag incomplete."""
    if not lost:
        return custom
    try:
        before = json.loads(custom.get("wmm.lost") or "{}")
    except ValueError:
        before = {}
    before = before if isinstance(before, dict) else {}
    merged = {str(t): int(n) for t, n in before.items() if isinstance(n, int) and not isinstance(n, bool)}
    for topic, n in lost.items():
        merged[topic] = merged.get(topic, 0) + n
    return {**custom, "wmm.lost": json.dumps(merged, sort_keys=True)}


def _rewrite(scan: McapScan, out: Path) -> tuple[object, dict[str, int], int | None, int | None]:
    """Every message of ``scan`` into a new bag at ``out`` (a BagWriter, left open for the custom_data)."""
    from wmm_control.bag.writer import BagWriter

    writer = BagWriter(out, min_free_mb=0.0)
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
    return writer, counts, t0, t1


def repair(bag: str | Path, *, keep_original: bool = False) -> RepairReport:
    """Rebuild ``bag``'s MCAP index and metadata.yaml from its whole records (module docstring). The original MCAP
    is kept as ``<name>.mcap.truncated`` with ``keep_original``, and always as ``<name>.mcap.damaged`` when it
    failed a CRC (what was lost is then in the report, and in custom_data ``wmm.lost``)."""
    from rosbags.rosbag2 import Reader

    from wmm_control.bag.writer import CUSTOM_DATA_FILE, RESERVE_FILE

    bag = Path(bag)
    mcap = _mcap_file(bag)
    custom = _custom_data(bag)
    if not needs_repair(bag):
        return RepairReport(bag, False, {}, reason="complete (an indexed MCAP and metadata.yaml, every CRC "
                                                   "checked): nothing to repair")
    scan = scan_mcap(mcap)
    damage = scan_problem(scan) if scan.end_magic or scan.damaged else ""
    lost: dict[str, int] = {}
    for chunk in scan.damaged:
        for topic, n in scan.topics(chunk.counts).items():
            lost[topic] = lost.get(topic, 0) + n
    tmp_root = bag.parent / f".{bag.name}.repair"
    shutil.rmtree(tmp_root, ignore_errors=True)
    tmp_root.mkdir()
    try:
        writer, counts, t0, t1 = _rewrite(scan, tmp_root / bag.name)
        kept = mcap.with_name(mcap.name + (".damaged" if damage else ".truncated")) if damage or keep_original \
            else None
        report = RepairReport(bag, True, counts, (t0 or 0) * 1e-9, (t1 or 0) * 1e-9,
                              0 if scan.complete else scan.size - scan.good_bytes,
                              scan.stop_reason, lost, damage, kept,
                              incomplete=bool(scan.damaged) or (scan.end_magic and not scan.complete))
        for key, value in _lost_with(custom, lost).items():
            writer.set_custom_data(key, value)
        writer.set_custom_data("wmm.repaired", report.line())
        writer.close()
        with Reader(tmp_root / bag.name) as reader:  # read back whole before anything is replaced
            if reader.message_count != sum(counts.values()):
                raise BagError(f"{bag}: the repaired bag reads back {reader.message_count} of "
                               f"{sum(counts.values())} messages: the original is left as it was")
        new = tmp_root / bag.name
        if kept is not None:
            mcap.rename(kept)
        else:
            mcap.unlink()
        (new / f"{bag.name}.mcap").replace(bag / f"{bag.name}.mcap")  # the name metadata.yaml gives
        (new / "metadata.yaml").replace(bag / "metadata.yaml")
        for leftover in (CUSTOM_DATA_FILE, RESERVE_FILE):
            (bag / leftover).unlink(missing_ok=True)
        return report
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)
