"""The child processes of `wmm bench`: node processes with their logs in files, and a CPU-bound neighbour.

Every child inherits this process's ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE (set by `wmm bench` to a
domain of its own and LOCALHOST) and runs with ``WMM_EXECUTOR=single`` like `wmm demo` (the EventsExecutor of
these rclpy wheels stalls between processes). Node output (their ``[INFO]`` lines included) goes to a log file
per process, never to the bench's own stdout / stderr. Children are stopped by their process group only.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Iterator

__all__ = ["node_env", "start", "stop", "exe", "wait_until", "busy_neighbour"]

POLL_S = 0.05  # [s] how often wait_until looks


def node_env() -> dict:
    """The environment of a node process: this one's, single-threaded executor, unbuffered, no colours."""
    env = dict(os.environ)
    env.setdefault("WMM_EXECUTOR", "single")
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return env


def start(argv: list[str], log: Path, env: dict) -> subprocess.Popen:
    """Start ``argv`` in a session of its own, stdout and stderr into ``log``."""
    with log.open("wb") as f:
        return subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, env=env, start_new_session=True)


def stop(proc: subprocess.Popen, grace_s: float = 5.0) -> None:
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


def exe(name: str) -> str:
    """The console script ``name`` of this interpreter's environment (else ``name`` on PATH)."""
    here = Path(sys.executable).parent / name
    return str(here) if here.is_file() else name


def wait_until(done: Callable[[], bool], proc: subprocess.Popen, timeout_s: float) -> bool:
    """Wait until ``done()``, ``proc`` exits or ``timeout_s`` passes; returns done()."""
    deadline = time.monotonic() + timeout_s
    while not done() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(POLL_S)
    return done()


@contextlib.contextmanager
def busy_neighbour(enabled: bool = True) -> Iterator[subprocess.Popen | None]:
    """A background process busy-looping at normal priority while the block runs (``enabled``), then stopped."""
    if not enabled:
        yield None
        return
    proc = subprocess.Popen([sys.executable, "-c", "while True: pass"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        yield proc
    finally:
        stop(proc, grace_s=2.0)
