"""Progress of the long commands (`wmm run`, `wmm sweep`, `wmm tune`): a tqdm bar on stderr when it is a terminal,
else a line on stdout each time another 10 % is done (so that a log or a pipe shows it too)."""

from __future__ import annotations

import sys
from typing import Callable

__all__ = ["ProgressLines", "progress"]


class ProgressLines:
    """Progress without a terminal: ``line(done, total)`` printed on stdout as the count passes each 10 %."""

    def __init__(self, total: int, line: Callable[[int, int], str]):
        self.total, self.line, self.done, self._next_tenth = total, line, 0, 1

    def update(self, n: int = 1) -> None:
        """Count n more."""
        self.done += n
        tenth = 10 * self.done // self.total if self.total else 10
        if tenth >= self._next_tenth:
            print(self.line(self.done, self.total), flush=True)
            self._next_tenth = tenth + 1

    def set_postfix_str(self, text: str) -> None:
        """(tqdm's interface; the lines carry no postfix)"""

    def close(self) -> None:
        """(tqdm's interface)"""


def progress(total: int, enabled: bool | None, *, line: Callable[[int, int], str], **bar):
    """A tqdm bar (``bar``: its options) or :class:`ProgressLines` over ``total``, or None (``enabled`` False).
    ``enabled`` None: the bar when stderr is a terminal, else the lines."""
    if enabled is False:
        return None
    if enabled or sys.stderr.isatty():
        try:
            from tqdm import tqdm
        except ImportError:
            pass
        else:
            return tqdm(total=total, leave=False, **bar)
    return ProgressLines(total, line)
