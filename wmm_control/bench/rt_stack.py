"""The composed stack (``stack_node``) with the bench's recording sim, for the composed realtime figure.

Per realtime step the same recording as :mod:`wmm_control.bench.rt_sim` (wall time, new command since the
previous step), written to ``$WMM_BENCH_RT_OUT``. Run as ``python -m wmm_control.bench.rt_stack --ros-args
--params-file FILE`` (what stack_node takes).
"""

from __future__ import annotations

from wmm_control.bench.rt_sim import attach
from wmm_control.nodes.stack_node import main as stack_main

__all__ = ["main"]


def main(args: list[str] | None = None) -> int:
    """Entry point (same arguments as stack_node)."""
    return stack_main(args, on_sim=attach)


if __name__ == "__main__":
    raise SystemExit(main())
