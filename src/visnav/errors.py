"""The one error hierarchy of visnav.

Every error a user can cause derives from :class:`VisnavError`. The CLI turns
any of them into a single line on stderr and exit code 2; any other exception
reaching the CLI is a bug and keeps its traceback.
"""

from __future__ import annotations

__all__ = [
    "VisnavError",
    "InvalidInputError",
    "DegenerateGeometryError",
    "LocalizationError",
    "NoPathError",
    "StoreError",
    "SimulatorUnavailableError",
    "UnknownLayoutError",
]


class VisnavError(Exception):
    """Base class of every error visnav raises on purpose."""


class InvalidInputError(VisnavError, ValueError):
    """An argument has the wrong shape, dtype, range or value."""


class UnknownLayoutError(InvalidInputError):
    """A world layout name that the simulator does not know."""


class DegenerateGeometryError(VisnavError):
    """A geometric estimate is undefined for the given data (too few points,
    collinear points, a singular matrix)."""


class LocalizationError(VisnavError):
    """The robot could not be localized against its memory."""


class NoPathError(VisnavError):
    """No path exists between two places of the memory graph."""


class StoreError(VisnavError):
    """A memory store cannot be opened, read or written (not a store, corrupt,
    or another schema version). Stored data is never overwritten then."""


class SimulatorUnavailableError(VisnavError):
    """MuJoCo cannot render here (no working EGL or OSMesa)."""
