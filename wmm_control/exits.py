"""The exit codes of every `wmm` command, in one table (docs/design.md "Exit codes" mirrors it).

When more than one applies, the highest wins (:func:`worst`): an integrity failure outranks a divergence, which
outranks bad input, which outranks an incomplete run.

===  ==========  =====================================================================================
0    OK          done; every output written
1    INCOMPLETE  written, but the run or its recording is incomplete (the sim stopped early, messages lost)
2    BAD_INPUT   bad input or an unreadable file: one line on stderr, nothing written
3    DIVERGED    written, but the run diverged (metrics.json ``diverged``)
4    INTEGRITY   the run or the file cannot be trusted: a controller takeover, a failed checksum, two runs in a bag
===  ==========  =====================================================================================
"""

from __future__ import annotations

__all__ = ["OK", "INCOMPLETE", "BAD_INPUT", "DIVERGED", "INTEGRITY", "worst"]

OK = 0
INCOMPLETE = 1
BAD_INPUT = 2
DIVERGED = 3
INTEGRITY = 4


def worst(*codes: int) -> int:
    """The code that wins when several apply: the highest (see the table above)."""
    return max((int(c) for c in codes), default=OK)
