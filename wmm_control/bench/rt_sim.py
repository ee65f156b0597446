"""The sim node with a recorder of its realtime steps, for :func:`wmm_control.bench.dds.realtime_miss_fraction`.

:class:`RealtimeRecording` observes the sim's :class:`~wmm_sim.stepper.SimStepper` (its ``on_publish`` and
``on_finish`` hooks; nothing of the node is overridden). Per realtime publication, in monotonic seconds: its time
(``wall``) and its deadline, the arrival of the command its step applied (``taken``) and the end of that step
(``stepped``), for :func:`wmm_control.bench.misses.cycle_profile`; and whether the step applied a command that
arrived after the previous step (``fresh``: ``SimStepper.step_fresh``; a step taken ahead on the answer to the
state before it is one; a missed period as :mod:`wmm_control.bench.misses` defines it is one that is not).
Written to ``$WMM_BENCH_RT_OUT`` (npz: wall, fresh, dt, deadline, taken, stepped) at the last step, before the
sim's end-of-run handshake. Run as ``python -m wmm_control.bench.rt_sim --ros-args --params-file FILE`` (what
sim_node takes).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from wmm_control.nodes.spin import run_main

__all__ = ["RealtimeRecording", "main"]


class RealtimeRecording:
    """A :class:`~wmm_sim.stepper.StepObserver` logging every realtime publication of a started run (at most
    ``capacity``), written to ``path`` when the run finishes."""

    def __init__(self, capacity: int, path: str | None) -> None:
        n = capacity + 16
        self.wall = np.zeros(n)  # monotonic time of the publication
        self.fresh = np.zeros(n, dtype=bool)
        self.taken = np.full(n, np.nan)  # monotonic time the step's command was taken (its arrival)
        self.stepped = np.zeros(n)  # monotonic time the step (plant and encoding) was done
        self.deadline = np.zeros(n)  # the publication's deadline (monotonic)
        self.n = 0
        self.path = path

    def on_publish(self, stepper, t_ns: int) -> None:
        if stepper.mode != "realtime" or not stepper.started or self.n >= self.wall.size:
            return  # (the state of t = 0 before the start is no realtime step)
        i = self.n
        self.fresh[i] = stepper.step_fresh  # (the step being published took a new command)
        self.wall[i] = time.monotonic()
        self.taken[i], self.stepped[i] = stepper.step_taken_s, stepper.step_done_s
        self.deadline[i] = stepper.deadline_ns * 1e-9
        self.n += 1

    def on_finish(self, stepper) -> None:
        if self.path:  # before the end-of-run handshake: the bench stops the stack as soon as this file is there
            n, out = self.n, Path(self.path)
            tmp = out.with_name(out.name + ".part")
            with tmp.open("wb") as f:
                np.savez(f, wall=self.wall[:n], fresh=self.fresh[:n], dt=stepper.plant.dt, taken=self.taken[:n],
                         stepped=self.stepped[:n], deadline=self.deadline[:n])
            os.replace(tmp, out)  # whole or absent


def attach(sim) -> None:
    """Attach a recording (to ``$WMM_BENCH_RT_OUT``) to the sim node ``sim``."""
    sim.stepper.observers.append(RealtimeRecording(sim.steps or 600_000, os.environ.get("WMM_BENCH_RT_OUT")))


def main(args: list[str] | None = None) -> int:
    """Entry point (same arguments as sim_node)."""
    from wmm_sim.nodes.sim_node import NODE_NAME, SimNode

    def build():
        sim = SimNode()
        attach(sim)
        return sim

    return run_main(NODE_NAME, build, args)


if __name__ == "__main__":
    raise SystemExit(main())
