"""Typed exceptions. Every error names what was wrong; nothing silently becomes NaN."""

from __future__ import annotations


class OpspaceError(Exception):
    """Base class of every error raised by opspace."""


class ModelLoadError(OpspaceError):
    """A robot description (MJCF/URDF) is missing, unreadable or malformed."""


class FrameNotFoundError(OpspaceError, KeyError):
    """A frame, site, body or joint name does not exist in the model."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class StateError(OpspaceError, ValueError):
    """An array has the wrong shape, or holds NaN/inf, where a finite state was required."""


class ConfigError(OpspaceError, ValueError):
    """A parameter (gain, rate, limit, option) is out of its valid range."""


class PathBlockedError(OpspaceError):
    """An elastic strip cannot keep a connected collision-free tunnel."""


class BackendError(OpspaceError):
    """The chosen backend cannot be used: the compiled kernel is not built, or cannot represent
    this model (see :mod:`opspace.backend`)."""
