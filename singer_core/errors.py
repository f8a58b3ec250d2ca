"""One exception family for the whole product.

Every message says what was wrong, where (file, key, value) and what to do, so the CLI can print
it as one line and exit with status 2.
"""

from __future__ import annotations


class SingerError(Exception):
    """Base class: a user-facing error with a one-line, actionable message."""


class ConfigError(SingerError):
    """A config value is missing, mistyped or out of range."""


class SceneError(SingerError):
    """A scene cannot be built or loaded."""


class PlyError(SceneError):
    """A 3DGS PLY file is malformed."""


class QueryError(SingerError):
    """A language query matches no object in the scene."""


class RenderError(SingerError):
    """A renderer cannot run with the requested backend or device."""


class StorageError(SingerError):
    """Outputs cannot be written: full disk, read-only or unwritable folder, a path outside the artifacts root."""


def require(cond: bool, exc: type[SingerError], msg: str) -> None:
    """Raise ``exc(msg)`` unless ``cond``; keeps validation code one line per check."""
    if not cond:
        raise exc(msg)
