"""The stack over DDS: lockstep steps per second (separate processes, and one executor in one process),
and the realtime mode's missed periods and jitter at 1 kHz.

- Multi-process lockstep: ``controller_node``, ``reference_node`` and ``sim_node`` started as `ros2 run`
  starts them (the console scripts, ``--ros-args --params-file``); the figure is the sim's own count: steps
  from the end of its start-up handshake to its last step, over that wall time (its "finished: … steps/s"
  log line).
- In-process lockstep: :class:`wmm_control.nodes.inprocess.InProcessStack` (the same nodes in one executor).
- Realtime: the sim in ``realtime`` mode (:mod:`wmm_control.bench.rt_sim` records, at the sim, the wall time
  of every step and whether a new command arrived since the previous step), the controller on its 1 kHz
  sim-time timer. A period is *missed* when no command arrived during it (the step then applies the older
  command, or zero effort after ``command_timeout``); the jitter is the 99th percentile of
  |actual period − dt|. The first ``RT_WARMUP_S`` of wall time are left out (start-up).

Children run with ``WMM_EXECUTOR=single`` like `wmm demo` (the EventsExecutor of these rclpy wheels stalls
between processes) and inherit this process's ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

from wmm_control.scenario import load_scenario

__all__ = ["lockstep_multiprocess", "lockstep_inprocess", "realtime_1khz", "RT_WARMUP_S"]

RT_WARMUP_S = 1.0
_FINISHED = re.compile(r"finished: (\d+) steps \(.*?\) in ([0-9.]+) s wall")


def _write_params(config: str, overrides: list[str], folder: Path) -> Path:
    scn = load_scenario(config, overrides)
    path = folder / "params.yaml"
    path.write_text(yaml.safe_dump(scn.to_params_file(), sort_keys=False, default_flow_style=None))
    return path


def _env() -> dict:
    env = dict(os.environ)
    env.setdefault("WMM_EXECUTOR", "single")
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return env


def _start(argv: list[str], log: Path, env: dict) -> subprocess.Popen:
    with log.open("wb") as f:
        return subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, env=env, start_new_session=True)


def _stop(proc: subprocess.Popen, grace_s: float = 5.0) -> None:
    """SIGINT to the child's session, then SIGKILL (only our own children, by their process group)."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(timeout=grace_s)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()


def _exe(name: str) -> str:
    here = Path(sys.executable).parent / name
    return str(here) if here.is_file() else name


def _run_stack(config: str, overrides: list[str], sim_argv: list[str], timeout_s: float, folder: Path,
               env: dict) -> tuple[str, int]:
    """Start controller, reference, then the sim; wait for the sim to exit; returns (sim log, exit code)."""
    params = _write_params(config, overrides, folder)
    ros = ["--ros-args", "--params-file", str(params)]
    procs = []
    try:
        for exe in ("controller_node", "reference_node"):
            procs.append(_start([_exe(exe), *ros], folder / f"{exe}.log", env))
        sim = _start([*sim_argv, *ros], folder / "sim_node.log", env)
        procs.append(sim)
        try:
            code = sim.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            code = -1
        return (folder / "sim_node.log").read_text(errors="replace"), code
    finally:
        for proc in reversed(procs):
            _stop(proc)


def lockstep_multiprocess(config: str, *, duration_s: float, plant: str = "ideal", timeout_s: float = 120.0,
                          keep_logs: Path | None = None, hot_loop: bool = True) -> dict:
    """Lockstep steps per second with sim, reference and controller in three processes (``hot_loop=False``:
    the nodes spun by plain rclpy executors, WMM_HOT_LOOP=0, for comparison)."""
    env = _env()
    if not hot_loop:
        env["WMM_HOT_LOOP"] = "0"
    with tempfile.TemporaryDirectory(prefix="wmm_bench_") as tmp:
        folder = keep_logs or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        log, code = _run_stack(config, [f"sim.duration={duration_s}", "sim.mode=lockstep", f"sim.plant={plant}",
                                        "controller.mode=lockstep"], [_exe("sim_node")], timeout_s, folder, env)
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
    with InProcessStack(scn) as stack:
        wall = stack.run(timeout_s=max(60.0, 20 * duration_s))
        steps = stack.sim.k
        kind = type(stack.executor).__name__
        hot = stack.hot_loop is not None
    return {"steps_per_s": steps / wall, "steps": steps, "wall_s": wall, "plant": plant, "executor": kind,
            "hot_loop": hot}


def realtime_1khz(config: str, *, duration_s: float = 21.0, plant: str = "ideal", timeout_s: float = 90.0) -> dict:
    """Realtime mode at 1 kHz: missed-period fraction and period jitter, measured at the sim."""
    with tempfile.TemporaryDirectory(prefix="wmm_bench_rt_") as tmp:
        folder = Path(tmp)
        env = _env()
        out = folder / "rt.npz"
        env["WMM_BENCH_RT_OUT"] = str(out)
        log, code = _run_stack(config, [f"sim.duration={duration_s}", "sim.mode=realtime", f"sim.plant={plant}",
                                        "controller.mode=realtime", "sim.dt=0.001", "controller.rate_hz=1000.0"],
                               [sys.executable, "-m", "wmm_control.bench.rt_sim"], timeout_s, folder, env)
        if code != 0 or not out.is_file():
            raise RuntimeError(f"realtime run failed (sim exit {code}): {log[-800:]}")
        data = np.load(out)
        wall, fresh, dt = data["wall"], data["fresh"], float(data["dt"])
    keep = wall - wall[0] >= RT_WARMUP_S
    period_err = np.abs(np.diff(wall) - dt)[keep[1:]]
    missed = ~fresh[keep]
    seconds = np.floor(wall[keep] - wall[keep][0]).astype(int)
    by_second = [round(float(np.mean(missed[seconds == s])), 4) for s in range(int(seconds.max()) + 1)]
    return {"miss_fraction": float(np.mean(missed)), "jitter_p99_us": float(np.percentile(period_err, 99) * 1e6),
            "miss_fraction_by_second": by_second,
            "periods": int(keep.sum()), "missed": int(missed.sum()),
            "period_mean_us": float(np.mean(np.diff(wall)[keep[1:]]) * 1e6),
            "achieved_rate_hz": float((keep.sum() - 1) / (wall[keep][-1] - wall[keep][0])),
            "measured_s": float(wall[keep][-1] - wall[keep][0]), "plant": plant, "executor": env["WMM_EXECUTOR"]}
