"""The four node processes of `wmm demo` (as `ros2 run wmm_control <exe> --ros-args --params-file F` would
start them): environment, start order, log files, and a stop that always leaves the bag complete.

Each child runs in its own session, so a Ctrl-C in the terminal reaches `wmm demo` only, which then stops
the nodes in order: the sim first (no more states), then the controller and the reference, and last the
recorder (SIGINT: it drains what DDS delivered and writes metadata.yaml). A node that ignores SIGINT gets
SIGTERM, then SIGKILL; the recorder is given the longest grace.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from wmm_control.errors import ConfigError

__all__ = ["NodeProcess", "child_environment", "executable", "stop_all", "START_ORDER"]

# Recorder first (it must be subscribed before the sim starts), sim last.
START_ORDER = ("recorder_node", "controller_node", "reference_node", "sim_node")


def child_environment(base: dict | None = None) -> dict:
    """The children's environment: DDS on this machine only (unless the user chose otherwise), a domain id
    of this demo's own (unless ROS_DOMAIN_ID is set), unbuffered logs."""
    env = dict(os.environ if base is None else base)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    # The nodes' EventsExecutor stalled in multi-process runs here (ROS interface notes): single-threaded
    # executor unless the user asks otherwise.
    env.setdefault("WMM_EXECUTOR", "single")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def executable(name: str) -> str:
    """A node's console script: next to this interpreter (the venv's bin), else on PATH."""
    here = Path(sys.executable).parent / name
    if here.is_file() and os.access(here, os.X_OK):
        return str(here)
    found = shutil.which(name)
    if not found:
        raise ConfigError(f"{name}: console script not found next to {sys.executable} nor on PATH "
                          "(is the package installed? `make venv`)")
    return found


@dataclass
class NodeProcess:
    """One node's process, its log file and how it ended."""

    name: str
    argv: list[str]
    log: Path
    env: dict
    proc: subprocess.Popen | None = None
    signals: list[str] = field(default_factory=list)

    def start(self) -> None:
        """Start in a new session, stdout and stderr into the log file."""
        self.log.parent.mkdir(parents=True, exist_ok=True)
        with self.log.open("wb") as f:
            self.proc = subprocess.Popen(self.argv, stdout=f, stderr=subprocess.STDOUT, env=self.env,
                                         start_new_session=True)

    def alive(self) -> bool:
        """Still running."""
        return self.proc is not None and self.proc.poll() is None

    @property
    def returncode(self) -> int | None:
        """Exit code (negative: killed by that signal), None while running."""
        return None if self.proc is None else self.proc.poll()

    def wait(self, timeout_s: float) -> bool:
        """Wait for the exit; True if it exited."""
        if self.proc is None:
            return True
        try:
            self.proc.wait(timeout=timeout_s)
            return True
        except subprocess.TimeoutExpired:
            return False

    def stop(self, *, grace_s: float = 5.0) -> int | None:
        """SIGINT, then SIGTERM after ``grace_s``, then SIGKILL after 3 s more; returns the exit code."""
        for sig, wait_s in ((signal.SIGINT, grace_s), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            if not self.alive():
                break
            self.signals.append(sig.name)
            self.proc.send_signal(sig)
            self.wait(wait_s)
        return self.returncode

    def tail(self, lines: int = 15) -> str:
        """The last lines of the log."""
        try:
            return "\n".join(self.log.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


def stop_all(nodes: dict[str, NodeProcess], *, recorder_grace_s: float = 20.0) -> None:
    """Stop the stack in order (sim, controller, reference, recorder) — see the module docstring."""
    for name in ("sim_node", "controller_node", "reference_node"):
        if name in nodes:
            nodes[name].stop(grace_s=5.0)
    if "recorder_node" in nodes:
        nodes["recorder_node"].stop(grace_s=recorder_grace_s)

