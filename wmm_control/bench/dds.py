"""The stack over DDS: lockstep steps per second (separate processes, and one executor in one process),
and the realtime mode's missed periods and jitter.

- Multi-process lockstep: ``controller_node``, ``reference_node`` and ``sim_node`` started as `ros2 run`
  starts them (the console scripts, ``--ros-args --params-file``); the figure is the sim's own count: steps
  from the end of its start-up handshake to its last step, over that wall time (its "finished: … steps/s"
  log line).
- In-process lockstep: :class:`wmm_control.nodes.inprocess.InProcessStack` (the same nodes in one executor),
  its nodes' log lines below WARN left out (they would land on the bench's stderr).
- Realtime: the sim in ``realtime`` mode (:mod:`wmm_control.bench.rt_sim` records, at the sim, the wall time
  of every step and whether a new command arrived since the previous step), the controller on its sim-time
  timer at the same rate; missed periods and jitter as :mod:`wmm_control.bench.misses` defines them.
  Optionally with a busy-looping neighbour process (:func:`wmm_control.bench.procs.busy_neighbour`).

Once the sim's figure is in (its "finished" line, or the realtime recording), the controller and the reference
node are stopped first, then the sim: the sim's end-of-run wait for its readers' acknowledgements (up to
``END_ACK_TIMEOUT_S``) is not part of any figure. Node processes as :mod:`wmm_control.bench.procs` starts them.
"""

from __future__ import annotations

import contextlib
import re
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import yaml

from wmm_control.bench import procs
from wmm_control.bench.misses import RT_WARMUP_S, cycle_profile, period_stats
from wmm_control.scenario import load_scenario

__all__ = ["lockstep_multiprocess", "lockstep_inprocess", "realtime_miss_fraction", "realtime_composed_1khz",
           "RT_WARMUP_S"]

_FINISHED = re.compile(r"finished: (\d+) steps \(.*?\) in ([0-9.]+) s wall")
_STARTED = "starting the realtime run"  # the sim's log line at the start of a realtime run
SIM_EXIT_S = 5.0  # [s, wall] how long the sim may take to exit once its partners are gone


def _write_params(config: str, overrides: list[str], folder: Path) -> Path:
    scn = load_scenario(config, overrides)
    path = folder / "params.yaml"
    path.write_text(yaml.safe_dump(scn.to_params_file(), sort_keys=False, default_flow_style=None))
    return path


def _run_stack(config: str, overrides: list[str], sim_argv: list[str], timeout_s: float, folder: Path,
               env: dict, done: Callable[[], bool], busy_neighbour: bool = False,
               partner_names: tuple[str, ...] = ("controller_node", "reference_node")) -> tuple[str, int | None]:
    """Start controller, reference, then the sim; wait until ``done()`` (the figure is in), the sim exits or
    ``timeout_s`` passes; stop the controller and the reference, then the sim (given SIM_EXIT_S to exit by
    itself); returns (the sim's log, its exit code: 0 also after a SIGINT). ``busy_neighbour``: a busy-looping
    process from the moment the sim logs the start of its run until ``done()``."""
    params = _write_params(config, overrides, folder)
    ros = ["--ros-args", "--params-file", str(params)]
    sim_log = folder / "sim_node.log"
    partners, sim, finished = [], None, False
    try:
        for name in partner_names:  # (none for the composed stack: sim_argv runs all three)
            partners.append(procs.start([procs.exe(name), *ros], folder / f"{name}.log", env))
        sim = procs.start([*sim_argv, *ros], sim_log, env)
        if busy_neighbour:
            procs.wait_until(lambda: _STARTED in sim_log.read_text(errors="replace"), sim, timeout_s)
        with procs.busy_neighbour(busy_neighbour):
            finished = procs.wait_until(done, sim, timeout_s)
    finally:
        for proc in reversed(partners):
            procs.stop(proc)
        if sim is not None:
            if finished:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    sim.wait(timeout=SIM_EXIT_S)
            procs.stop(sim)
    return sim_log.read_text(errors="replace"), sim.returncode


def lockstep_multiprocess(config: str, *, duration_s: float, plant: str = "ideal", timeout_s: float = 120.0,
                          keep_logs: Path | None = None, hot_loop: bool = True) -> dict:
    """Lockstep steps per second with sim, reference and controller in three processes (``hot_loop=False``:
    the nodes spun by plain rclpy executors, WMM_HOT_LOOP=0, for comparison)."""
    env = procs.node_env()
    if not hot_loop:
        env["WMM_HOT_LOOP"] = "0"
    with tempfile.TemporaryDirectory(prefix="wmm_bench_") as tmp:
        folder = keep_logs or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        sim_log = folder / "sim_node.log"
        log, code = _run_stack(config, [f"sim.duration={duration_s}", "sim.mode=lockstep", f"sim.plant={plant}",
                                        "controller.mode=lockstep"], [procs.exe("sim_node")], timeout_s, folder, env,
                               done=lambda: sim_log.is_file() and _FINISHED.search(sim_log.read_text(errors="replace"))
                               is not None)
        m = _FINISHED.search(log)
        if code != 0 or m is None:
            raise RuntimeError(f"multi-process lockstep run failed (sim exit {code}): {log[-800:]}")
        steps, wall = int(m.group(1)), float(m.group(2))
        return {"steps_per_s": steps / wall, "steps": steps, "wall_s": wall, "plant": plant,
                "executor": env["WMM_EXECUTOR"], "hot_loop": hot_loop}


def lockstep_inprocess(config: str, *, duration_s: float, plant: str = "ideal") -> dict:
    """Lockstep steps per second with the three nodes in one process and one executor."""
    from wmm_control.nodes.inprocess import InProcessStack

    scn = load_scenario(config, [f"sim.duration={duration_s}", "sim.mode=lockstep", f"sim.plant={plant}",
                                 "controller.mode=lockstep"])
    with _nodes_below_warn_silent(), InProcessStack(scn) as stack:
        wall = stack.run(timeout_s=max(60.0, 20 * duration_s))
        steps = stack.sim.k
        kind = type(stack.executor).__name__
        hot = stack.hot_loop is not None
    return {"steps_per_s": steps / wall, "steps": steps, "wall_s": wall, "plant": plant, "executor": kind,
            "hot_loop": hot}


@contextlib.contextmanager
def _nodes_below_warn_silent() -> Iterator[None]:
    """The default rcutils logger level at WARN while the block runs (then back): nodes built in this process
    print no [INFO] lines on the bench's stderr."""
    from rclpy.logging import LoggingSeverity, get_logger_effective_level, set_logger_level

    before = get_logger_effective_level("")
    set_logger_level("", LoggingSeverity.WARN)
    try:
        yield
    finally:
        set_logger_level("", before)


def realtime_miss_fraction(config: str, *, rate_hz: float = 1000.0, duration_s: float = 11.0, plant: str = "ideal",
                           busy_neighbour: bool = False, warmup_s: float = RT_WARMUP_S,
                           timeout_s: float = 90.0, composed: bool = False) -> dict:
    """Realtime mode at ``rate_hz`` (sim dt = 1 / rate, controller at the same rate) for ``duration_s`` of
    sim time: missed-period fraction and period jitter, measured at the sim, the first ``warmup_s`` of wall time
    left out (``busy_neighbour``: with one busy-looping process beside the stack from the start of the run to
    its end; ``composed``: the one-process stack_node instead of three processes)."""
    sim_argv = [sys.executable, "-m", "wmm_control.bench.rt_stack" if composed else "wmm_control.bench.rt_sim"]
    with tempfile.TemporaryDirectory(prefix="wmm_bench_rt_") as tmp:
        folder = Path(tmp)
        env = procs.node_env()
        out = folder / "rt.npz"
        env["WMM_BENCH_RT_OUT"] = str(out)
        log, code = _run_stack(config, [f"sim.duration={duration_s}", "sim.mode=realtime", f"sim.plant={plant}",
                                        "controller.mode=realtime", f"sim.dt={1.0 / rate_hz!r}",
                                        f"controller.rate_hz={float(rate_hz)!r}"],
                               sim_argv, timeout_s, folder, env, done=out.is_file, busy_neighbour=busy_neighbour,
                               partner_names=() if composed else ("controller_node", "reference_node"))
        if code != 0 or not out.is_file():
            raise RuntimeError(f"realtime run at {rate_hz:g} Hz failed (sim exit {code}): {log[-800:]}")
        data = np.load(out)
        stats = period_stats(data["wall"], data["fresh"], float(data["dt"]), warmup_s=warmup_s)
        stats["cycle"] = cycle_profile(data["wall"], data["deadline"], data["taken"], data["stepped"],
                                       data["fresh"], warmup_s=warmup_s)
    return {**stats, "rate_hz": float(rate_hz), "plant": plant, "executor": env["WMM_EXECUTOR"],
            "busy_neighbour": busy_neighbour, "composed": composed}


def realtime_composed_1khz(config: str, *, duration_s: float, plant: str = "ideal", **kw) -> dict:
    """The composed one-process realtime mode (``stack_node``: sim, reference and controller in one process, the
    controller ticked by the sim's stepping thread right after each step) at 1 kHz: what
    :func:`realtime_miss_fraction` returns for it (the same recording at the sim)."""
    return realtime_miss_fraction(config, rate_hz=1000.0, duration_s=duration_s, plant=plant, composed=True, **kw)
