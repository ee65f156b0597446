"""The checks every bag-reading tool makes before it reads a bag (`wmm analyze`, `wmm replay`, `wmm render`).

:func:`verify_bag` walks each MCAP file of the bag (:func:`~wmm_control.bag.mcap_scan.scan_mcap`, no message
kept) and raises, in one line that suggests ``wmm bag repair``:

- :class:`~wmm_control.errors.IntegrityError` (exit 4) for a chunk whose CRC, size or compression fails (by its
  byte offset and the topics its index counts), a data-section or summary CRC that fails, or a record that does
  not parse in a file that has its footer: the bag cannot be trusted, and nothing is read from it (a damaged
  summary is not worked around: the repair rebuilds it from the data section);
- :class:`~wmm_control.bag.errors.BagError` (exit 2) for a file cut off (no footer: a recorder killed).

CRCs of 0 ("not computed", bags written before the writer computed them) are accepted. SQLite bags have no CRC.
"""

from __future__ import annotations

from pathlib import Path

from wmm_control.bag.errors import BagError
from wmm_control.bag.mcap_scan import McapScan, scan_mcap
from wmm_control.errors import IntegrityError

__all__ = ["verify_bag", "scan_problem", "repair_hint"]


def repair_hint(bag: Path) -> str:
    """What to run on a damaged or cut-off bag."""
    return f"`wmm bag repair {bag}`"


def scan_problem(scan: McapScan) -> str:
    """Why a scanned MCAP file with its footer cannot be trusted, in one phrase ('' when it can)."""
    if scan.damaged:
        return f"{len(scan.damaged)} damaged chunk(s): {scan.damage_line()}"
    if not scan.complete:
        return f"a damaged record at byte {scan.good_bytes} ({scan.stop_reason or 'no footer record'})"
    if scan.data_crc_ok is False:
        return "the data section fails its CRC (DataEnd data_section_crc)"
    if scan.summary_crc_ok is False:
        a, b = scan.summary_span
        return f"the summary (the index, bytes {a}–{b}) fails its CRC"
    return ""


def _mcap_files(bag: Path, meta: dict) -> list[Path]:
    """The bag's MCAP files, as metadata.yaml names them (a name outside the bag folder is rosbags' to refuse)."""
    out = []
    for name in meta.get("relative_file_paths") or ():
        f = bag / str(name)
        if f.suffix == ".mcap" and f.parent.resolve() == bag.resolve() and f.is_file():
            out.append(f)
    return out


def verify_bag(bag: str | Path, meta: dict) -> None:
    """IntegrityError or BagError (module docstring) unless every MCAP file of ``bag`` checks out."""
    bag = Path(bag)
    for f in _mcap_files(bag, meta):
        scan = scan_mcap(f, messages=False)
        if not scan.complete and not scan.end_magic and not scan.damaged:
            raise BagError(f"{f}: cut off at byte {scan.good_bytes} of {scan.size} (no footer: the recorder was "
                           f"killed?): repair it with {repair_hint(bag)}")
        problem = scan_problem(scan)
        if problem:
            raise IntegrityError(f"{f}: {problem}: the bag cannot be trusted; {repair_hint(bag)} keeps every "
                                 "intact chunk (the original is kept aside)")
