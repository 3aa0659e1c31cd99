"""Errors raised by :mod:`planner`.

Every planner error derives from :class:`PlannerError`, itself a
:class:`forcedist.errors.StanceplanError`, so the command line turns it into one line on stderr and
exit status 2. A stance that cannot be stood on (unreachable, colliding, no force solution, torque
limit) is a *result* (:class:`planner.stance.StanceEvaluation` with ``ok = False``), never an error.
"""

from __future__ import annotations

from forcedist.errors import StanceplanError

__all__ = [
    "FootholdMapError",
    "OutputError",
    "PlanFormatError",
    "PlanVerificationError",
    "PlannerError",
    "RobotMeshError",
    "SceneError",
    "SearchSettingsError",
    "StanceFormatError",
    "SupportPhaseError",
    "SweepError",
    "SweepSpecError",
    "UnknownLegError",
]


class PlannerError(StanceplanError):
    """Base class of the errors raised by :mod:`planner`."""


class UnknownLegError(PlannerError, ValueError):
    """A leg name is not one of the robot's legs (the message lists them)."""


class StanceFormatError(PlannerError, ValueError):
    """A stance given as JSON / a mapping / a command-line value is malformed."""


class FootholdMapError(PlannerError, ValueError):
    """A foothold map cannot be built from the given inputs (no candidates, bad base, ...)."""


class PlanFormatError(PlannerError, ValueError):
    """A ``plan.json`` (or the mapping given to :meth:`Plan.from_dict`) is malformed."""


class SupportPhaseError(PlannerError, ValueError):
    """Bad input to :func:`plan_support_phase` (dimensions, bounds, start/goal outside)."""


class SearchSettingsError(PlannerError, ValueError):
    """A search setting is out of range (a budget < 1, an alignment outside [0, 1], ...)."""


class OutputError(PlannerError, OSError):
    """An output folder cannot be created or written, or an output file cannot be written (the
    message names the path and the operating system's reason)."""


class PlanVerificationError(PlannerError):
    """A plan failed re-verification (the message lists the first failures)."""


class SceneError(PlannerError):
    """The scene of a plan cannot be built, written or served (meshcat viewer files missing, an
    unwritable page, a server failure)."""


class RobotMeshError(SceneError):
    """The robot's visual geometry cannot be drawn (missing mesh file, unsupported format/shape)."""


class SweepError(PlannerError):
    """A sweep cannot run or resume (output folder in use, results of another grid, no
    scheduler at the address, unreadable baseline)."""


class SweepSpecError(SweepError, ValueError):
    """A sweep file is invalid; the message names the file and the key."""
