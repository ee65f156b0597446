"""Partial bags derived from one real recording (test helper, ROS-free).

:func:`record_realtime_run` records a short realtime `wmm demo` (the whole stack over DDS); :func:`read_recording`
loads its messages as stored; :func:`write_variant` writes a damaged copy of it with the repo's BagWriter, as a
realtime run on a loaded machine or a cut-off recorder leaves it: messages lost per topic (gaps) or in one
burst (a stall), whole topics missing, the sim's end-of-run announcement missing (the /diagnostics status and
the recorder's custom_data keys), only the first k messages, or the MCAP cut off at a byte and then repaired by
`wmm bag repair` (the recorder killed: no metadata.yaml, its custom_data as stored on the way).
:func:`expected` says from the variant's stamps alone what `wmm analyze` must answer.
"""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from wmm_control.bag.writer import CUSTOM_DATA_FILE, BagWriter
from wmm_control.protocol import END_OF_RUN_STATUS

WMM = str(Path(sys.executable).parent / "wmm")
NS = 1_000_000_000
# the streams of the loop and the sim's record, the preview and the diagnostics: what a partial bag may lack
LOOP_TOPICS = ("/clock", "/joint_states", "/odom", "/wmm_sim/applied", "/wmm_controller/internals",
               "/wmm_controller/joint_commands", "/reference", "/diagnostics")
# custom_data a bag may lack: the recorder sets the end-of-run keys only as it closes the bag
END_OF_RUN_KEYS = ("wmm.end_of_run", "wmm.lost", "wmm.published", "wmm.kept", "wmm.wall_s", "wmm.sim_time_s",
                   "wmm.dropped", "wmm.refused", "wmm.unwritten", "wmm.foreign")
OTHER_KEYS = ("wmm.namespace", "wmm.scenario", "wmm.recorder", "wmm.recorded_at")
PARAMS_KEYS = ("wmm.params", "wmm.scenario_file")  # either one carries the parameters in force
REALTIME = ["sim.mode=realtime", "controller.mode=realtime"]
CHUNK_S = 0.05  # the variants' MCAP chunks (the recorder's chunk_s; 0.25 by default): a cut keeps whole ones


@dataclass
class Recording:
    """A bag's messages as stored: (topic, msgtype, offered QoS, bag time [ns], CDR bytes), in bag-time order."""

    messages: list[tuple[str, str, list, int, bytes]]
    custom: dict[str, str]
    duration_ns: int
    dt_ns: int

    def __repr__(self) -> str:
        return f"Recording({len(self.messages)} messages, {self.duration_ns / NS:g} s)"


@dataclass
class Damage:
    """What a variant loses (module docstring); ``seed`` draws the messages lost in the gaps."""

    seed: int = 0
    drop_topics: frozenset = frozenset()
    gaps: dict = field(default_factory=dict)  # topic → fraction of its messages lost
    burst: tuple[float, float] | None = None  # (start, length) as fractions of the run: every loop topic lost
    windows: dict = field(default_factory=dict)  # topic → (start, length): lost over that part of the run only
    counted: bool = False  # the recorder saw those losses (DDS sequence gaps): custom_data wmm.lost counts them
    drop_end_status: bool = False  # the /diagnostics message carrying END_OF_RUN_STATUS
    drop_keys: frozenset = frozenset()  # custom_data keys
    keep_first: float | None = None  # only this fraction of the messages, the first ones in bag time
    truncate_at: float | None = None  # the MCAP cut at this fraction of its size, then `wmm bag repair`
    killed: bool = False  # (with truncate_at) the recorder killed: no metadata.yaml, wmm_custom_data.yaml left


@dataclass
class Variant:
    bag: Path
    damage: Damage
    repair: tuple[int, str, str] | None = None  # `wmm bag repair`: (exit code, stdout, stderr)


def record_realtime_run(out: Path, duration: float) -> Path:
    """A realtime `wmm demo` of the paper scenario (``duration`` s of sim time) → its bag folder."""
    cmd = [WMM, "demo", "--duration", str(duration), "--out", str(out), "--no-figures", "--no-progress"]
    for item in REALTIME:
        cmd += ["--set", item]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert (out / "bag" / "metadata.yaml").is_file(), res.stdout + res.stderr
    return out / "bag"


def read_recording(bag: Path) -> Recording:
    doc = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    custom = {str(k): str(v) for k, v in (doc.get("custom_data") or {}).items()}
    params = yaml.safe_load(custom["wmm.params"])["wmm_sim"]["ros__parameters"]
    msgs = []
    with Reader(bag) as reader:
        for conn, t_ns, raw in reader.messages():
            msgs.append((conn.topic, conn.msgtype, list(conn.ext.offered_qos_profiles), int(t_ns), bytes(raw)))
    dt_ns = int(round(float(params["dt"]) * NS))
    return Recording(msgs, custom, int(round(float(params["duration"]) * NS / dt_ns)) * dt_ns, dt_ns)


def _kept(rec: Recording, d: Damage) -> tuple[list[tuple[str, str, list, int, bytes]], dict[str, int]]:
    """The messages the variant keeps, and how many of each topic its gaps, windows and burst lost."""
    rng = np.random.default_rng(d.seed)
    msgs = [m for m in rec.messages if m[0] not in d.drop_topics]
    if d.drop_end_status:
        msgs = [m for m in msgs if not (m[0] == "/diagnostics" and END_OF_RUN_STATUS.encode() in m[4])]
    draw = rng.random(len(msgs))
    drop = {i for i, m in enumerate(msgs) if draw[i] < d.gaps.get(m[0], 0.0)}
    spans = list(d.windows.items()) + [(topic, d.burst) for topic in LOOP_TOPICS if d.burst is not None]
    for topic, (start, length) in spans:
        t0, t1 = start * rec.duration_ns, (start + length) * rec.duration_ns
        drop |= {i for i, m in enumerate(msgs) if m[0] == topic and t0 <= m[3] < t1}
    lost: dict[str, int] = {}
    for i in drop:
        lost[msgs[i][0]] = lost.get(msgs[i][0], 0) + 1
    msgs = [m for i, m in enumerate(msgs) if i not in drop]
    if d.keep_first is not None:
        msgs = msgs[:int(d.keep_first * len(msgs))]
    return msgs, lost


def write_variant(rec: Recording, d: Damage, bag: Path) -> Variant:
    """The damaged copy of ``rec`` at ``bag`` (repaired when cut off: :attr:`Variant.repair`)."""
    from wmm_control.cli import main as wmm

    w = BagWriter(bag, min_free_mb=0.0, chunk_s=CHUNK_S)
    conns = {}
    for topic, msgtype, qos, _, _ in rec.messages:  # every topic stays registered, as the recorder does
        if topic not in d.drop_topics and topic not in conns:
            conns[topic] = w.add_topic(topic, msgtype, offered_qos=qos)
    kept, lost = _kept(rec, d)
    custom = {k: v for k, v in rec.custom.items() if k not in d.drop_keys}
    if d.counted and lost:
        custom["wmm.lost"] = json.dumps(lost, sort_keys=True)
    for key, value in custom.items():
        w.set_custom_data(key, value)
    for topic, _, _, t_ns, raw in kept:
        w.write(conns[topic], t_ns, raw)
    w.close()
    v = Variant(bag, d)
    if d.truncate_at is None:
        return v
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:int(d.truncate_at * len(data))])
    if d.killed:  # what the recorder leaves when killed: the MCAP so far and its custom_data file (without the
        # keys it sets as it closes the bag, but wmm.lost, stored as it counts); else a bag cut after it was closed
        (bag / "metadata.yaml").unlink()
        (bag / CUSTOM_DATA_FILE).write_text(yaml.safe_dump(
            {k: v for k, v in custom.items() if k not in END_OF_RUN_KEYS or (k == "wmm.lost" and d.counted)}))
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = wmm(["bag", "repair", str(bag)])
    v.repair = (code, out.getvalue(), err.getvalue())
    return v


@dataclass(frozen=True)
class Expected:
    """What `wmm analyze` must answer for a variant, from its stamps alone (the README's rules)."""

    readable: bool  # metadata.yaml and an MCAP that rosbags reads whole
    analysable: bool  # a state of the run (t < duration) at or after the first law tick of the run
    complete: bool  # the last /clock, or the last state of the run + dt, reaches the duration
    sim_time_s: float
    recorder_lost: int = 0  # the messages of the run the recorder counted as not recorded (custom_data wmm.lost)
    law_coverage: float = 1.0  # the states with a non-zero answer of their own stamp (bag.scoring.law_coverage)


_TS = get_typestore(Stores.ROS2_JAZZY)
_ANSWERS = ("/wmm_controller/joint_commands", "/wmm_sim/applied")


def expected(bag: Path, rec: Recording) -> Expected:
    times: dict[str, list[int]] = {}
    law: set[int] = set()  # stamps of a non-zero command, or of a step the sim applied its own answer on (rosbags)
    try:
        with Reader(bag) as reader:
            for conn, t_ns, raw in reader.messages():
                times.setdefault(conn.topic, []).append(int(t_ns))
                if conn.topic in _ANSWERS:
                    msg = _TS.deserialize_cdr(raw, conn.msgtype)
                    own = conn.topic != "/wmm_sim/applied" or msg.header.frame_id == "answer"
                    if own and np.any(np.asarray(msg.effort) != 0.0):
                        law.add(msg.header.stamp.sec * NS + msg.header.stamp.nanosec)
    except Exception:  # noqa: BLE001 - whatever rosbags raises: the bag is not readable
        return Expected(False, False, False, 0.0)
    custom = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"].get("custom_data")
    lost = sum(json.loads((custom or {}).get("wmm.lost") or "{}").values())
    end = rec.duration_ns
    states = [t for t in times.get("/joint_states", ()) if t < end]
    ticks = [t for t in times.get("/wmm_controller/internals", ()) if t < end]
    analysable = bool(states and ticks and max(states) >= min(ticks))
    reached = max(times.get("/clock", []) + states, default=None)
    sim_ns = reached + rec.dt_ns if reached is not None else 0
    distinct = set(states)
    return Expected(True, analysable, sim_ns >= end, sim_ns / NS, lost, len(distinct & law) / max(len(distinct), 1))


def describe(d: Damage) -> str:
    """The damage in one line (for the failure message and the log)."""
    parts = [f"seed {d.seed}"]
    if d.drop_topics:
        parts.append("no " + ",".join(sorted(d.drop_topics)))
    if d.gaps:
        parts.append("gaps " + ",".join(f"{t}:{f:.2f}" for t, f in sorted(d.gaps.items())))
    if d.burst:
        parts.append(f"burst {d.burst[0]:.2f}+{d.burst[1]:.2f}")
    if d.windows:
        parts.append("windows " + ",".join(f"{t}:{a:.2f}+{b:.2f}" for t, (a, b) in sorted(d.windows.items())))
    if d.counted:
        parts.append("losses counted")
    if d.drop_end_status:
        parts.append("no end-of-run status")
    if d.drop_keys:
        parts.append("no " + ",".join(sorted(d.drop_keys)))
    if d.keep_first is not None:
        parts.append(f"first {d.keep_first:.2f}")
    if d.truncate_at is not None:
        parts.append(f"cut at {d.truncate_at:.3f}" + (" (killed)" if d.killed else "") + ", repaired")
    return "; ".join(parts)


def json_values(x, where: str = "metrics"):
    """(path, value) of every leaf of a metrics dict."""
    if isinstance(x, dict):
        for k, v in x.items():
            yield from json_values(v, f"{where}.{k}")
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from json_values(v, f"{where}[{i}]")
    else:
        yield where, x


__all__ = ["Recording", "Damage", "Variant", "Expected", "record_realtime_run", "read_recording", "write_variant",
           "expected", "describe", "json_values", "LOOP_TOPICS", "END_OF_RUN_KEYS", "OTHER_KEYS", "PARAMS_KEYS"]
