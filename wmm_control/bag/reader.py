"""A recorded bag → the same per-step time series as `wmm run` (ROS-free: rosbags + numpy).

Rows are the controller's ticks k = 0 … N−1 (N = round(duration / dt) of the sim parameters in force, the
rows of `wmm run`), taken from /wmm_controller/internals (one JointState per tick; names "y/<out>",
"e/<out>", …, see the ROS interface contract) and joined on their stamp t_k with /joint_states and /odom:

- ``tau`` (applied) of row k = the /joint_states effort stamped t_{k+1} (the contract: the torque applied
  over the step that ended at the stamp); for the last row, which no later state reports, the internals'
  ``tau/<actuator>`` clipped to the plant's limit min(limits.torque, ctrlrange);
- ``q`` = [x, y, φ, γ, q_r] from /odom (φ from the quaternion, unwrapped) and the joint positions;
  ``v`` = [η, γ̇, q̇_r] with η = [Q; bᵀ]⁺ [u_x, u_y, φ̇] (8) and the joint rates.

The parameters in force come from the bag's ``custom_data['wmm.params']`` (written by the recorder), or
else from ``custom_data['wmm.scenario_file']``, or from a scenario the caller gives.
"""

from __future__ import annotations

import json
import math
import struct
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError

from wmm_control.bag import cdr
from wmm_control.bag.errors import BagError
from wmm_control.bag.topics import COMMANDS, DIAGNOSTICS, INTERNALS, JOINT_COMMANDS, JOINT_STATES, ODOM
from wmm_control.bag.writer import jazzy_typestore
from wmm_control.errors import WmmError
from wmm_control.params import SCHEMAS
from wmm_control.scenario import Scenario, flatten, load_scenario, nest

__all__ = ["BagRun", "read_bag", "read_metadata", "scenario_from_custom", "EXTRA_METRICS_STATUS"]

NS = 1_000_000_000
EXTRA_METRICS_STATUS = "wmm_sim: extra_metrics"  # DiagnosticStatus name carrying plant.extra_metrics()


@dataclass
class BagRun:
    """What a bag says about one run."""

    path: Path
    scenario: Scenario | None
    custom: dict[str, str]
    counts: dict[str, int]
    ts: dict[str, np.ndarray]
    outputs: list[str]
    actuators: list[str]
    wall_s: float | None = None
    extra_metrics: dict = field(default_factory=dict)
    lost: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        """The scenario's name (custom_data 'wmm.scenario', else the scenario's, else the bag folder's)."""
        return self.custom.get("wmm.scenario") or (self.scenario.name if self.scenario else self.path.name)


def read_metadata(path: str | Path) -> dict:
    """The bag's metadata.yaml (rosbag2_bagfile_information), or BagError."""
    meta = Path(path) / "metadata.yaml"
    try:
        doc = yaml.safe_load(meta.read_text())
        return doc["rosbag2_bagfile_information"]
    except OSError as err:
        raise BagError(f"{path}: not a rosbag2 bag (cannot read {meta.name}: {err.strerror})") from err
    except (yaml.YAMLError, KeyError, TypeError) as err:
        raise BagError(f"{meta}: malformed rosbag2 metadata ({err})") from err


def scenario_from_custom(custom: dict[str, str], path: Path, overrides: list[str] = ()) -> Scenario | None:
    """The scenario in force from the recorder's custom_data, with ``overrides`` applied; None when the bag
    carries no parameters. Per node, the parameters fetched from the running node (``wmm.params``) win over
    the params file it was started with (``wmm.scenario_file``)."""
    known = {}
    for key in ("wmm.scenario_file", "wmm.params"):
        try:
            doc = yaml.safe_load(custom.get(key) or "") or {}
        except yaml.YAMLError as err:
            raise BagError(f"{path}: custom_data[{key!r}] holds malformed parameters ({err})") from err
        for node, section in (doc.items() if isinstance(doc, dict) else ()):
            node = str(node).lstrip("/")
            if node not in SCHEMAS or not isinstance(section, dict):
                continue
            flat = flatten(section.get("ros__parameters") or {})
            known[node] = {"ros__parameters": {k: v for k, v in flat.items() if k in SCHEMAS[node]}}
    if not known:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        name = custom.get("wmm.scenario") or "bag"
        f = Path(tmp) / f"{name}.yaml"
        f.write_text(yaml.safe_dump({n: {"ros__parameters": nest(s["ros__parameters"])} for n, s in known.items()}))
        try:
            scn = load_scenario(f, list(overrides))
        except WmmError as err:
            raise BagError(f"{path}: the recorded parameters do not load ({err})") from err
    scn.path = None
    return scn


def _messages(reader: Reader, topic: str):
    conns = [c for c in reader.connections if c.topic == topic]
    return reader.messages(connections=conns) if conns else iter(())


def read_bag(path: str | Path, *, scenario: Scenario | None = None, overrides: list[str] = ()) -> BagRun:
    """Read a bag recorded from the stack into a :class:`BagRun` (time series as `wmm run` writes them).

    Parameters
    ----------
    path:
        The bag folder (with metadata.yaml).
    scenario:
        The scenario in force, when the bag does not carry its parameters (else they win).
    overrides:
        ``node.param=value`` items applied on top of the recorded parameters.
    """
    path = Path(path)
    meta = read_metadata(path)
    custom = {str(k): str(v) for k, v in (meta.get("custom_data") or {}).items()}
    counts = {t["topic_metadata"]["name"]: int(t["message_count"]) for t in meta.get("topics_with_message_count", [])}
    scn = scenario_from_custom(custom, path, overrides) or scenario
    if counts.get(INTERNALS, 0) == 0:
        raise BagError(f"{path}: no {INTERNALS} messages: this bag cannot be analysed (was the controller running?)")
    try:
        with Reader(path) as reader:
            internals = _read_internals(reader)
            states = _read_states(reader)
            extra = _read_extra_metrics(reader)
    except (ReaderError, OSError, ValueError, struct.error) as err:
        raise BagError(f"{path}: cannot read the bag ({err})") from err
    run = BagRun(path=path, scenario=scn, custom=custom, counts=counts, ts={}, outputs=[], actuators=[],
                 extra_metrics=extra)
    if custom.get("wmm.wall_s"):
        run.wall_s = float(custom["wmm.wall_s"])
    if custom.get("wmm.lost"):
        run.lost = json.loads(custom["wmm.lost"])
    _build_timeseries(run, internals, states)
    return run


def _read_internals(reader: Reader):
    cache = cdr.JointStateNames()
    stamps, rows, names = [], [], None
    for _, _, raw in _messages(reader, INTERNALS):
        t_ns, nm, pos, _, _ = cdr.joint_state(raw, cache)
        if names is None:
            names = nm
        elif nm != names:
            raise BagError(f"{INTERNALS}: the signal names changed during the run ({len(names)} → {len(nm)})")
        stamps.append(t_ns)
        rows.append(pos)
    return np.array(stamps, dtype=np.int64), np.array(rows, dtype=float), list(names or ())


def _read_states(reader: Reader) -> dict:
    cache = cdr.JointStateNames()
    js = {}
    names = None
    for _, _, raw in _messages(reader, JOINT_STATES):
        t_ns, nm, pos, vel, eff = cdr.joint_state(raw, cache)
        names = nm
        js[t_ns] = (nm, pos.copy(), vel.copy(), eff.copy())
    odom = {}
    for _, _, raw in _messages(reader, ODOM):
        t_ns, pose, twist = cdr.odometry(raw)
        odom[t_ns] = (pose.copy(), twist.copy())
    # stamped commands (protocol v2): one per answered state (a re-answer of a re-offer repeats a stamp);
    # bags from before it have the Float64MultiArray commands only
    answered = {cdr.joint_state(raw, cache)[0] for _, _, raw in _messages(reader, JOINT_COMMANDS)}
    n_cmd = len(answered) if answered else sum(1 for _ in _messages(reader, COMMANDS))
    return {"js": js, "odom": odom, "js_names": list(names or ()), "n_commands": n_cmd,
            "command_topic": JOINT_COMMANDS if answered else COMMANDS}


def _read_extra_metrics(reader: Reader) -> dict:
    extra: dict = {}
    ts = jazzy_typestore()
    for conn, _, raw in _messages(reader, DIAGNOSTICS):
        msg = ts.deserialize_cdr(raw, conn.msgtype)
        for status in msg.status:
            if status.name == EXTRA_METRICS_STATUS:
                for kv in status.values:
                    try:
                        extra[kv.key] = json.loads(kv.value)
                    except ValueError:
                        extra[kv.key] = kv.value
    return extra


def _suffixes(names: list[str], prefix: str) -> list[str]:
    """["y/x_R", "y/y_R", "e/x_R"], "y/" → ["x_R", "y_R"] (message order)."""
    return [n[len(prefix):] for n in names if n.startswith(prefix)]


def _build_timeseries(run: BagRun, internals, states) -> None:
    stamps, vals, names = internals
    scn = run.scenario
    sim = scn.sim if scn else {}
    order = np.argsort(stamps, kind="stable")
    stamps, vals = stamps[order], vals[order]
    if len(np.unique(stamps)) != len(stamps):
        run.notes.append("internals: repeated stamps (the sim was reset): rows kept in time order")
    dt = float(sim["dt"]) if sim else (float(stamps[1] - stamps[0]) / NS if len(stamps) > 1 else 0.0)
    dt_ns = int(round(dt * NS)) if dt > 0 else 1
    k = np.rint(stamps / dt_ns).astype(np.int64)
    if sim and sim.get("duration", 0) > 0:
        n_steps = int(round(sim["duration"] / dt))
        keep = k < n_steps
        stamps, vals, k = stamps[keep], vals[keep], k[keep]
    N = len(stamps)
    col = {n: i for i, n in enumerate(names)}
    outputs, actuators = _suffixes(names, "y/"), _suffixes(names, "tau/")
    run.outputs, run.actuators = outputs, actuators
    ts = run.ts
    ts["t"] = k * dt if sim else stamps / NS  # t_k = k dt exactly as `wmm run` computes it
    for sig in ("y", "y_d", "e", "mu", "eps", "z"):
        ts[sig] = vals[:, [col[f"{sig}/{o}"] for o in outputs]]
    ts["tau_cmd"] = vals[:, [col[f"tau_cmd/{a}"] for a in actuators]]
    tau_ctl = vals[:, [col[f"tau/{a}"] for a in actuators]]
    ts["W_norm"], ts["V_norm"] = vals[:, col["W_norm"]], vals[:, col["V_norm"]]
    a_idx = sorted((int(n.split("/")[1]), i) for n, i in col.items() if n.startswith("alpha/"))
    ts["alpha"] = vals[:, [i for _, i in a_idx]]
    desc = _description(sim)
    ts["tau"] = _applied_torque(run, stamps, dt_ns, tau_ctl, actuators, states, desc, sim)
    ts["q"], ts["v"] = _state(run, stamps, states, desc)
    if states["n_commands"] < N:
        run.notes.append(f"{states['command_topic']}: {states['n_commands']} commands for {N} ticks")


def _description(sim: dict):
    if not sim:
        return None
    from wmm_control.model.description import load_description

    try:
        return load_description(sim["model.description"])
    except WmmError:
        return None


def _applied_torque(run, stamps, dt_ns, tau_ctl, actuators, states, desc, sim) -> np.ndarray:
    js, js_names = states["js"], states["js_names"]
    if desc is not None:
        file_order = list(desc.actuators)
        joint_of = {a: desc.actuator_joints[file_order.index(a)] for a in actuators if a in file_order}
        limit = np.minimum(float(sim["limits.torque"]), np.asarray(desc.ctrl_limit, dtype=float))
        limit = np.array([limit[file_order.index(a)] if a in file_order else np.inf for a in actuators])
    else:
        joint_of, limit = {a: a for a in actuators}, np.full(len(actuators), np.inf)
    tau = np.clip(tau_ctl, -limit, limit)
    if js_names and all(j in js_names for j in joint_of.values()) and len(joint_of) == len(actuators):
        idx = [js_names.index(joint_of[a]) for a in actuators]
        missing = 0
        for r, t_ns in enumerate(stamps[:-1]):
            nxt = js.get(int(t_ns) + dt_ns)
            if nxt is None:
                missing += 1
                continue
            tau[r] = nxt[3][idx]
        if missing:
            run.notes.append(f"{JOINT_STATES}: {missing} states missing: their applied torque is the command's")
    else:
        run.notes.append(f"{JOINT_STATES}: no effort for every actuator: applied torque = the command's")
    return tau


def _state(run, stamps, states, desc) -> tuple[np.ndarray, np.ndarray]:
    js, odom, js_names = states["js"], states["odom"], states["js_names"]
    N = len(stamps)
    if desc is not None:
        joints = list(desc.steer_joints) + list(desc.arm_joints)
        m, s = desc.platform.m, desc.platform.s
    else:
        joints = [j for j in js_names if not j.startswith("wheel")]
        m, s = 3, 0
    q = np.full((N, 3 + len(joints)), np.nan)
    v = np.full((N, m + len(joints)), np.nan)
    if not all(j in js_names for j in joints):
        run.notes.append(f"{JOINT_STATES}: joints {joints} not all present: q, v left NaN")
        return q, v
    idx = [js_names.index(j) for j in joints]
    twist = np.full((N, 3), np.nan)
    for r, t_ns in enumerate(stamps):
        t_ns = int(t_ns)
        if t_ns in js:
            q[r, 3:], v[r, m:] = js[t_ns][1][idx], js[t_ns][2][idx]
        if t_ns in odom:
            pose, tw = odom[t_ns]
            x, y, _, ox, oy, oz, ow = pose
            q[r, 0], q[r, 1] = x, y
            q[r, 2] = math.atan2(2.0 * (ow * oz + ox * oy), 1.0 - 2.0 * (oy * oy + oz * oz))
            twist[r] = tw[0], tw[1], tw[5]
    ok = np.isfinite(q[:, 2])
    q[ok, 2] = np.unwrap(q[ok, 2])
    if desc is None:
        v[:, :3] = twist
        return q, v
    plat, prm = desc.platform, desc.params
    A_pinv = np.linalg.pinv(np.vstack([plat.Q(np.zeros(0), prm), plat.b(np.zeros(0), prm)])) if s == 0 else None
    for r in range(N):
        A = A_pinv if A_pinv is not None else np.linalg.pinv(
            np.vstack([plat.Q(q[r, 3:3 + s], prm), plat.b(q[r, 3:3 + s], prm)]))
        v[r, :m] = A @ twist[r]
    return q, v
