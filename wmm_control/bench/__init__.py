"""`wmm bench`'s measurements: the controller step, the headless loop, DDS lockstep and realtime, ping-pong."""

from wmm_control.bench.loops import controller_step_us, headless_realtime_factor
from wmm_control.bench.machine import load_average, machine_info, versions

__all__ = ["controller_step_us", "headless_realtime_factor", "machine_info", "versions", "load_average"]
