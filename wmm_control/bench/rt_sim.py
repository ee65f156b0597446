"""The sim node with a recorder of its realtime steps, for :func:`wmm_control.bench.dds.realtime_1khz`.

Per realtime step: the wall time (perf_counter) and whether a new command arrived since the previous step
(the stepping thread takes the commands at the start of each step: "new" = taken by this step). Written to ``$WMM_BENCH_RT_OUT`` (npz: wall, fresh, dt) when the run ends. Run as
``python -m wmm_control.bench.rt_sim --ros-args --params-file FILE`` (what sim_node takes).
"""

from __future__ import annotations

import os
import time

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
        super()._finish()
        path = os.environ.get("WMM_BENCH_RT_OUT")
        if path:
            n = self._rt_n
            np.savez(path, wall=self._rt_wall[:n], fresh=self._rt_fresh[:n], dt=self.plant.dt)


def main(args: list[str] | None = None) -> int:
    """Entry point (same arguments as sim_node)."""
    return run_main(NODE_NAME, lambda: RecordingSimNode(), args)


if __name__ == "__main__":
    raise SystemExit(main())
