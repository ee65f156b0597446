"""What a bag says about its own recording (ROS-free): the recorder's loss accounting and the rate the run held.

The recorder (:mod:`wmm_control.bag.recorder_node`) writes in ``custom_data``: ``wmm.lost`` (per topic, the run's
messages the bag does not hold: for an announced stream exactly published − recorded), ``wmm.published`` (the
announced totals: the streams whose accounting is exact) and ``wmm.end_of_run`` (the sim's announcement, with the
steps per wall second a realtime run held) and ``wmm.partner_changes`` (the controller takeovers the sim found,
:mod:`wmm_sim.takeover`). Where the announcement has the sim's own command counts, ``command_count`` is the
commands it accepted and ``commands_refused`` those it refused, by reason. :func:`recording_report` turns them
into the one line `wmm analyze` and `wmm demo` print, the metrics they add, and whether the bag is complete — the same numbers as the recorder's own
last log line and metadata.yaml.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

__all__ = ["RecordingReport", "recording_report", "custom_json", "custom_dict", "RATE_HELD"]

RATE_HELD = 0.99  # a realtime run held its rate when it stepped at least this fraction of 1/dt (as the sim's WARN)


@dataclass
class RecordingReport:
    """``problem``: one line when the bag lacks messages of the run ('' = complete as far as the recorder knows);
    ``line``: the rate a realtime run held ('' in lockstep; the summary table prints it from the metrics);
    ``metrics``: JSON-native values for metrics.json."""

    problem: str = ""
    line: str = ""
    metrics: dict = field(default_factory=dict)
    integrity: str = ""  # one line when the run cannot be trusted (a controller takeover): exit 4


def custom_json(custom: dict, key: str, default):
    """The JSON value of ``custom[key]`` (a bag's custom_data entry), ``default`` when absent or not JSON."""
    try:
        value = json.loads(custom.get(key) or "null")
    except (TypeError, ValueError):
        return default
    return default if value is None else value


def custom_dict(custom: dict, key: str) -> dict:
    """:func:`custom_json` of an entry that must be a mapping ({} otherwise)."""
    value = custom_json(custom, key, {})
    return value if isinstance(value, dict) else {}


def _counts(value) -> dict[str, int]:
    """A {topic: count} mapping with non-negative integer counts only (anything else left out)."""
    if not isinstance(value, dict):
        return {}
    return {str(k): int(v) for k, v in value.items() if isinstance(v, int) and not isinstance(v, bool) and v >= 0}


def _rate(value) -> float | None:
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= 0:
        return float(value)
    return None


def recording_report(custom: dict) -> RecordingReport:
    """The report of a bag's ``custom_data`` (tolerant: malformed entries count as absent)."""
    rep = RecordingReport()
    lost = {t: n for t, n in _counts(custom_json(custom, "wmm.lost", {})).items() if n}
    published = _counts(custom_json(custom, "wmm.published", {}))
    end = custom_json(custom, "wmm.end_of_run", {})
    end = end if isinstance(end, dict) else {}
    total = sum(lost.values())
    rep.metrics["recording_lost"] = total
    rep.metrics["recording_complete"] = total == 0
    if lost:
        parts = [f"{t} {n} of {published[t]}" if t in published else f"{t} {n}" for t, n in sorted(lost.items())]
        rep.problem = f"bag INCOMPLETE: {total} messages of the run not recorded: {', '.join(parts)}"
    if "wmm.partner_changes" in custom:  # (bags recorded before it have no such entry: no metric either)
        try:
            changes = int(str(custom["wmm.partner_changes"]).strip())
        except ValueError:
            changes = -1
        rep.metrics["partner_changes"] = changes
        if changes:
            rep.integrity = ("controller takeover: the sim found " + (f"{changes} partner change(s)" if changes > 0
                             else "a malformed count") + " on its command streams (wmm.partner_changes): "
                             "the run is not one controller's")
    accepted = end.get("commands_accepted")
    if isinstance(accepted, int) and not isinstance(accepted, bool) and accepted >= 0:
        # the sim's own count of the commands it took (a foreign writer's, recorded too, are not): it replaces
        # the bag's count of takeable commands; the refused ones by reason beside it
        rep.metrics["command_count"] = accepted
        rep.metrics["commands_refused"] = _counts(end.get("commands_refused"))
    rate, nominal = _rate(end.get("steps_per_s")), _rate(end.get("nominal_steps_per_s"))
    if rate is not None and nominal:
        rep.metrics["realtime_steps_per_s"] = rate
        rep.metrics["nominal_steps_per_s"] = nominal
        held = rate >= RATE_HELD * nominal
        rep.metrics["realtime_held"] = held
        rep.line = f"realtime {'held' if held else 'not held'}: {rate:.0f} of {nominal:g} steps/s"
    return rep
