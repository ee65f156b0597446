"""What a benchmark figure was measured on: cores, CPU model, load, and the versions that matter."""

from __future__ import annotations

import os
import platform
import sys
from importlib import metadata

__all__ = ["machine_info", "versions", "load_average"]

_PACKAGES = ("numpy", "numba", "pin", "mujoco", "ros-jazzy-rclpy", "wmm_control")


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def load_average() -> list[float]:
    """1, 5 and 15 minute load averages (empty where the OS has none)."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return []


def machine_info() -> dict:
    """cores (usable by this process), logical CPUs, CPU model, OS, load average now."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 0
    return {"cores": usable, "logical_cpus": os.cpu_count() or 0, "cpu_model": _cpu_model(),
            "os": f"{platform.system()} {platform.release()}", "load_average": load_average()}


def versions() -> dict:
    """Python and the packages on the measured path."""
    out = {"python": sys.version.split()[0]}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out
