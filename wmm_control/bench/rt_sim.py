"""The sim node with a recorder of its realtime steps, for :func:`wmm_control.bench.dds.realtime_miss_fraction`.

Per realtime step, in monotonic seconds: its publication (``wall``) and its deadline, the arrival of the command
it applied (``taken``) and the end of the step (``stepped``), for :func:`wmm_control.bench.misses.cycle_profile`;
and whether the step applied a command that arrived after the previous step (``fresh``: ``SimNode.step_fresh``;
a step taken ahead on the answer to the state before it is one; a missed period as
:mod:`wmm_control.bench.misses` defines it is one that is not). Written to ``$WMM_BENCH_RT_OUT`` (npz: wall,
fresh, dt, deadline, taken, stepped) at the last step, before the sim's end-of-run handshake. Run as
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
    """SimNode that logs (wall time of its publication, new command since the step before) for every realtime
    step."""

    def __init__(self, **kw):
        super().__init__(**kw)
        n = (self.steps or 600_000) + 16
        self._rt_wall = np.zeros(n)  # monotonic time of the publication
        self._rt_fresh = np.zeros(n, dtype=bool)
        self._rt_taken = np.full(n, np.nan)  # monotonic time the step's command was taken (its arrival)
        self._rt_stepped = np.zeros(n)  # monotonic time the step (plant and encoding) was done
        self._rt_deadline = np.zeros(n)  # the publication's deadline (monotonic)
        self._rt_n = 0
        self._rt_step_taken = self._rt_step_done = np.nan

    def _step_realtime(self) -> None:
        self._rt_step_taken = np.nan if self._cmd_wall is None else self._cmd_wall
        super()._step_realtime()
        self._rt_step_done = time.monotonic()

    def _publish_ahead(self) -> None:
        if self._ahead is not None and self._rt_n < self._rt_wall.size:
            self._rt_fresh[self._rt_n] = self.step_fresh  # (the step being published took a new command)
            self._rt_wall[self._rt_n] = time.monotonic()
            self._rt_taken[self._rt_n] = self._rt_step_taken
            self._rt_stepped[self._rt_n] = self._rt_step_done
            self._rt_deadline[self._rt_n] = self.deadline_ns * 1e-9
            self._rt_n += 1
        super()._publish_ahead()

    def _finish(self) -> None:
        path = os.environ.get("WMM_BENCH_RT_OUT")
        if path:  # before the end-of-run handshake: the bench stops the stack as soon as this file is there
            n, out = self._rt_n, Path(path)
            tmp = out.with_name(out.name + ".part")
            with tmp.open("wb") as f:
                np.savez(f, wall=self._rt_wall[:n], fresh=self._rt_fresh[:n], dt=self.plant.dt,
                         taken=self._rt_taken[:n], stepped=self._rt_stepped[:n],
                         deadline=self._rt_deadline[:n])
            os.replace(tmp, out)  # whole or absent
        super()._finish()


def main(args: list[str] | None = None) -> int:
    """Entry point (same arguments as sim_node)."""
    return run_main(NODE_NAME, lambda: RecordingSimNode(), args)


if __name__ == "__main__":
    raise SystemExit(main())
