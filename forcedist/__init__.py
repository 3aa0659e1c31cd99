"""forcedist: optimal contact force distribution (Hong & Cipra, ASME J. Mech. Des., 2006).

numpy only. Three-contact solution space and force space graph, existence check, margin against
slip with contact point priority, exact and fast, for 3 or more contacts.
"""

from forcedist.errors import ForcedistError, StanceplanError
from forcedist.problem import Contact, ContactProblem

__all__ = [
    "Contact",
    "ContactProblem",
    "ForcedistError",
    "StanceplanError",
]
