"""Opening the friction cones with contact point priority (Section 4.1, Eqs. 15 and 24).

The cones are opened from their axes (mu*_i = 0) by one scalar, the *opening scale* s >= 0, at
rates proportional to 1/P_i (Eq. 15), each cone stopping at its real angle (saturation):

- ``"angle"`` opening (Eq. 15 as written):  phi*_i = phi_i min(1, s / P_i),  mu*_i = tan(phi*_i)
- ``"friction"`` opening (how the paper's example was computed, see NOTES.md):
  mu*_i = mu_i min(1, s / P_i)

with phi_i = atan(mu_i) (Eq. 12). Every cone is fully open once s >= max_i P_i.

The margin against slip of contact i is Eq. (24): N_i = 1 - phi*_i / phi_i
= 1 - atan(mu*_i) / atan(mu_i). A contact with mu_i = 0 has no cone to open: its margin is 0
(any tangential disturbance slips it).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from forcedist.errors import ParameterError

__all__ = ["OPENINGS", "Opening", "check_opening", "intermediate_mu", "margins_from_mu_star"]

Opening = Literal["angle", "friction"]
OPENINGS: tuple[str, ...] = ("angle", "friction")


def check_opening(opening: str) -> Opening:
    """Return ``opening`` if it names an opening, else raise :class:`ParameterError`."""
    if opening not in OPENINGS:
        raise ParameterError(f"opening must be one of {list(OPENINGS)}, got {opening!r}")
    return opening  # type: ignore[return-value]


def intermediate_mu(mu, priorities, s, opening: Opening = "angle") -> np.ndarray:
    """Intermediate friction coefficients mu*_i at opening scale s (Eq. 15 with saturation).

    Broadcasts: ``mu`` and ``priorities`` of shape (..., k), ``s`` of shape (...) or scalar.
    """
    mu = np.asarray(mu, dtype=float)
    priorities = np.asarray(priorities, dtype=float)
    s = np.asarray(s, dtype=float)[..., None] if np.ndim(s) else float(s)
    fraction = np.clip(s / priorities, 0.0, 1.0)
    if opening == "angle":
        return np.tan(np.arctan(mu) * fraction)
    if opening == "friction":
        return mu * fraction
    raise ParameterError(f"opening must be one of {list(OPENINGS)}, got {opening!r}")


def margins_from_mu_star(mu, mu_star) -> np.ndarray:
    """Margins against slip N_i = 1 - atan(mu*_i) / atan(mu_i) (Eq. 24); 0 where mu_i = 0."""
    mu = np.asarray(mu, dtype=float)
    mu_star = np.asarray(mu_star, dtype=float)
    phi = np.arctan(mu)
    with np.errstate(divide="ignore", invalid="ignore"):
        margins = 1.0 - np.arctan(mu_star) / phi
    margins = np.where(phi > 0.0, margins, 0.0)
    return np.clip(margins, 0.0, 1.0)
