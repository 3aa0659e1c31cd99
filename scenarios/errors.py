"""Errors raised by :mod:`scenarios`.

Every error derives from :class:`ScenarioError` (itself a
:class:`forcedist.errors.StanceplanError`). Errors about a scenario file carry the file and the
key they are about (``ScenarioFileError.path``, ``ScenarioFileError.key``) and their message
reads ``"<file>: <key>: <what is wrong and what is allowed>"``, the key written as a dotted path
with list indices (``surfaces[2].mu``).
"""

from __future__ import annotations

from pathlib import Path

from forcedist.errors import StanceplanError

__all__ = [
    "EmptyTerrainError",
    "EmptyTerrainFileError",
    "FootNotOnSurfaceError",
    "FootholdError",
    "FootholdNotAllowedError",
    "InvalidValueError",
    "MeshFileNotFoundError",
    "MeshLoadError",
    "MissingKeyError",
    "NegativeFrictionError",
    "PathNotAllowedError",
    "PrimitiveError",
    "ScenarioError",
    "ScenarioFileError",
    "StartStanceError",
    "TerrainError",
    "TetherError",
    "TomlSyntaxError",
    "UnknownKeyError",
    "UnknownScenarioError",
    "WrongTypeError",
]


class ScenarioError(StanceplanError):
    """Base class of the errors raised by :mod:`scenarios`."""


class TerrainError(ScenarioError, ValueError):
    """A terrain or surface is malformed (no surfaces, duplicate names, empty mesh, bad mu)."""


class EmptyTerrainError(TerrainError):
    """A terrain has no surface, or no surface with any triangle."""


class PrimitiveError(TerrainError):
    """A terrain primitive got a bad parameter (negative size, wrong shape, ...)."""


class MeshLoadError(TerrainError):
    """A mesh or image file could not be read."""


class TetherError(ScenarioError, ValueError):
    """A tether is malformed: unknown frame, a frame off the base body, bad anchor or tension,
    or its attachment at its anchor."""


class FootholdError(ScenarioError, ValueError):
    """A foothold has a malformed position or normal (wrong size, not finite, zero normal)."""


class UnknownScenarioError(ScenarioError, LookupError):
    """A scenario name is neither shipped nor a path to an existing TOML file."""


class ScenarioFileError(ScenarioError, ValueError):
    """A scenario file is invalid; the message names the file and the key.

    Attributes:
        path: the scenario file (``None`` for a scenario given as a mapping).
        key: dotted key path inside the file (``"surfaces[1].mu"``), ``""`` for the whole file.
        detail: the message without the file and key prefix.
    """

    def __init__(self, path: str | Path | None, key: str, detail: str) -> None:
        self.path = None if path is None else Path(path)
        self.key = key
        self.detail = detail
        where = "<scenario>" if path is None else str(path)
        prefix = f"{where}: {key}: " if key else f"{where}: "
        super().__init__(prefix + detail)


class TomlSyntaxError(ScenarioFileError):
    """The file is not valid TOML."""


class UnknownKeyError(ScenarioFileError):
    """A table has a key the format does not define (the message lists the allowed keys)."""


class MissingKeyError(ScenarioFileError):
    """A required key is missing."""


class WrongTypeError(ScenarioFileError):
    """A value has the wrong type (e.g. a string where a number is expected)."""


class InvalidValueError(ScenarioFileError):
    """A value has the right type but is out of its allowed range or set."""


class NegativeFrictionError(InvalidValueError):
    """A surface has a friction coefficient mu < 0."""


class MeshFileNotFoundError(ScenarioFileError, FileNotFoundError):
    """A mesh or image path (relative to the scenario file) does not exist."""


class PathNotAllowedError(ScenarioFileError, PermissionError):
    """A path in a scenario file resolves outside the file's folder tree (and outside every
    folder the user allowed with ``--allow-paths`` / ``STANCEPLAN_ALLOW_PATHS``)."""


class StartStanceError(ScenarioFileError):
    """The start stance cannot be built (a leg cannot reach its foothold, no terrain below)."""


class EmptyTerrainFileError(ScenarioFileError, EmptyTerrainError):
    """A scenario file gives no surface (``surfaces = []`` or none with a triangle)."""


class FootNotOnSurfaceError(StartStanceError):
    """A start foothold is not on any terrain surface (farther than the tolerance)."""


class FootholdNotAllowedError(StartStanceError):
    """A start foothold lies on a surface with ``foothold = false`` (an obstacle only)."""
