"""`wmm bench`'s measurements: the controller step, the headless loop, DDS lockstep and realtime, ping-pong,
the realtime floor (a paced ping-pong, :mod:`wmm_control.bench.floor`) and what a missed period is
(:mod:`wmm_control.bench.misses`)."""

from wmm_control.bench.loops import controller_step_us, headless_realtime_factor
from wmm_control.bench.machine import load_average, machine_info, versions

__all__ = ["controller_step_us", "headless_realtime_factor", "machine_info", "versions", "load_average"]
