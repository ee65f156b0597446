"""Errors of `wmm render`: one type, a :class:`~wmm_control.errors.WmmError` (the CLI prints it as one line)."""

from __future__ import annotations

from wmm_control.errors import WmmError

__all__ = ["RenderError"]


class RenderError(WmmError, RuntimeError):
    """A clip cannot be rendered or encoded (no OpenGL backend, bad options, ffmpeg failed): the message says
    what was expected and what to do."""
