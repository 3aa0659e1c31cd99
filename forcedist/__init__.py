"""forcedist: optimal contact force distribution (Hong & Cipra, ASME J. Mech. Des., 2006).

numpy only. Three-contact solution space and force space graph, existence check, margin against
slip with contact point priority, exact and fast, for 3 or more contacts.
"""

from forcedist.component_frame import ComponentFrame, component_frame
from forcedist.criteria import solve_box, solve_sphere
from forcedist.errors import ForcedistError, StanceplanError
from forcedist.incremental import solve_incremental
from forcedist.problem import Contact, ContactProblem
from forcedist.result import ForceDistribution
from forcedist.solution_space import SolutionSpace

__all__ = [
    "ComponentFrame",
    "Contact",
    "ContactProblem",
    "ForceDistribution",
    "ForcedistError",
    "SolutionSpace",
    "StanceplanError",
    "component_frame",
    "solve_box",
    "solve_incremental",
    "solve_sphere",
]
