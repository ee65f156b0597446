"""Errors of the bag tools: one type, a :class:`~wmm_control.errors.WmmError` (the CLI prints it as one line)."""

from __future__ import annotations

from wmm_control.errors import WmmError

__all__ = ["BagError"]


class BagError(WmmError, RuntimeError):
    """A bag cannot be created, written, read or analysed: the message says which bag and why."""
