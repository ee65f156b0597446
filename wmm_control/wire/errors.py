"""The errors of the wire layer: bytes that are not a well-formed message of the expected type."""

from __future__ import annotations

__all__ = ["CdrError", "StampError"]


class CdrError(ValueError):
    """The bytes are not a well-formed message of the expected type."""


class StampError(CdrError):
    """A well-formed message whose header stamp is no time: sec < 0 or nanosec >= 1e9."""
