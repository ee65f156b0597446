"""The sim node with a recorder of its realtime steps, for :func:`wmm_control.bench.dds.realtime_miss_fraction`.

Per realtime step: the wall time (perf_counter) and whether a new command arrived since the previous step
(the stepping thread takes the commands at the start of each step: "new" = taken by this step; a missed period
as :mod:`wmm_control.bench.misses` defines it). Written to ``$WMM_BENCH_RT_OUT`` (npz: wall, fresh, dt) at the
last step, before the sim's end-of-run handshake. Run as
``python -m wmm_control.bench.rt_sim --ros-args --params-file FILE`` (what sim_node takes).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from wmm_control.nodes.spin import run_main
from wmm_sim.nodes.sim_node import NODE_NAME, SimNode

__all__ = ["RecordingSimNode", "main"]


class RecordingSimNode(SimNode):
    """SimNode that logs (wall time, new command since the last step) for every realtime step."""

    def __init__(self, **kw):
        super().__init__(**kw)
        n = (self.steps or 600_000) + 16
        self._rt_wall = np.zeros(n)
        self._rt_fresh = np.zeros(n, dtype=bool)
        self._rt_n = 0
        self._rt_prev = None  # monotonic time of the previous step

    def _step_realtime(self) -> None:
        if self._rt_n < self._rt_wall.size:
            now = time.monotonic()
            cmd = self._cmd_wall  # when the newest command was taken (this step's drain, or earlier)
            prev = self._rt_prev
            self._rt_fresh[self._rt_n] = cmd is not None and (prev is None or cmd > prev)
            self._rt_wall[self._rt_n] = time.perf_counter()
            self._rt_n += 1
            self._rt_prev = now
        super()._step_realtime()

    def _finish(self) -> None:
        path = os.environ.get("WMM_BENCH_RT_OUT")
        if path:  # before the end-of-run handshake: the bench stops the stack as soon as this file is there
            n, out = self._rt_n, Path(path)
            tmp = out.with_name(out.name + ".part")
            with tmp.open("wb") as f:
                np.savez(f, wall=self._rt_wall[:n], fresh=self._rt_fresh[:n], dt=self.plant.dt)
            os.replace(tmp, out)  # whole or absent
        super()._finish()


def main(args: list[str] | None = None) -> int:
    """Entry point (same arguments as sim_node)."""
    return run_main(NODE_NAME, lambda: RecordingSimNode(), args)


if __name__ == "__main__":
    raise SystemExit(main())
