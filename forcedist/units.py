"""The units the solvers work in: loads and priorities over many decades.

s* does not depend on the unit of force (forces, force bounds and the dual scale with the load)
and scales with the priorities (s* -> p s* when every P_i -> p P_i; margins unchanged). The
solvers centre and scale each stance again internally; before that, a load or priorities far
from O(1) (beyond 1e-30 .. 1e30, where squares of components overflow or underflow) are brought
to O(1) by exact powers of two, so that scaling back is exact. Priorities spanning more than
:data:`PRIORITY_RATIO_MAX` are refused with a named error (such a contact opens a million times
slower than another one; one that should never open is a ``mu = 0`` contact).
"""

from __future__ import annotations

import math

import numpy as np

from forcedist.errors import PriorityError
from forcedist.problem import Contact, ContactProblem

__all__ = [
    "PRIORITY_RATIO_MAX",
    "dual_to_original",
    "normalised",
    "scale_stances",
    "unit_factors",
]

#: The largest ratio of the largest to the smallest priority solved (PriorityError beyond).
PRIORITY_RATIO_MAX = 1e6


def normalised(problem: ContactProblem) -> tuple[ContactProblem, float, float]:
    """``problem`` in units the solvers work in best, with the factors that undo them:
    (scaled problem, load factor lam, priority factor p): the load (and every force bound) is
    divided by lam and the priorities by p, both exact powers of two, so that the load scale and
    the largest priority are O(1); s* of the scaled problem times p is s* of ``problem``, its
    forces times lam are the forces (margins are unchanged). ``problem`` itself when no scaling
    is needed (load scale and priorities within 1e-30 .. 1e30).

    Raises:
        PriorityError: the priorities span more than :data:`PRIORITY_RATIO_MAX` (a contact whose
            cone should never open is a ``mu = 0`` contact).
    """
    # plain floats: this runs before every single-stance solve (numpy's per-call overhead was
    # ~20% of a three-contact solve_exact)
    contacts = problem.contacts
    P = [c.priority for c in contacts]
    p_top, p_low = max(P), min(P)
    ratio = p_top / p_low
    if not ratio <= PRIORITY_RATIO_MAX:
        raise PriorityError(
            f"priorities span a ratio of {ratio:.3g} (largest {p_top:.3g}, smallest "
            f"{p_low:.3g}); at most {PRIORITY_RATIO_MAX:.0e} is solved (a contact whose "
            "cone should never open is a contact with mu = 0)"
        )
    # the load's size without overflow: max-abs components (no squares)
    f_max = max(abs(x) for x in problem.force.tolist())
    m_max = max(abs(x) for x in problem.moment.tolist())
    size = max(f_max, m_max)
    positions = [c.position.tolist() for c in contacts]
    k = len(positions)
    centre = [sum(r[a] for r in positions) / k for a in range(3)]
    spread = max(abs(r[a] - centre[a]) for r in positions for a in range(3))
    if spread > 0 and math.isfinite(spread):
        size = max(f_max, m_max / spread)
    load_factor = 1.0 if size == 0 or 1e-30 <= size <= 1e30 else 2.0 ** round(math.log2(size))
    priority_factor = 1.0 if 1e-30 <= p_top <= 1e30 else 2.0 ** round(math.log2(p_top))
    if load_factor == 1.0 and priority_factor == 1.0:
        return problem, 1.0, 1.0
    scaled_contacts = tuple(
        Contact(
            c.position,
            c.normal,
            c.mu,
            c.priority / priority_factor,
            None if c.max_force is None else c.max_force / load_factor,
            c.name,
            c.limit_matrix,
            None if c.limit_bounds is None else c.limit_bounds / load_factor,
        )
        for c in problem.contacts
    )
    scaled = ContactProblem(
        scaled_contacts, problem.force / load_factor, problem.moment / load_factor
    )
    return scaled, load_factor, priority_factor


def unit_factors(positions, force, moment, P):
    """Per stance (load factor, priority factor): exact powers of two bringing the load scale
    and the largest priority to O(1) where they lie outside 1e-30 .. 1e30 (else 1), as
    :func:`normalised` does for one stance; PriorityError where the priorities
    span more than :data:`PRIORITY_RATIO_MAX`."""
    ratio = np.max(P, axis=-1) / np.min(P, axis=-1)
    if np.any(~(ratio <= PRIORITY_RATIO_MAX)):
        i = int(np.argmax(~(ratio <= PRIORITY_RATIO_MAX)))
        raise PriorityError(
            f"stance {i}: priorities span a ratio of {ratio[i]:.3g}; at most "
            f"{PRIORITY_RATIO_MAX:.0e} is solved (a contact whose cone should never open is a "
            "contact with mu = 0)"
        )
    spread = np.max(np.abs(positions - positions.mean(axis=1, keepdims=True)), axis=(1, 2))
    spread = np.where(spread > 0, spread, 1.0)
    size = np.maximum(np.max(np.abs(force), axis=-1), np.max(np.abs(moment), axis=-1) / spread)
    with np.errstate(divide="ignore"):
        load_f = np.where(
            (size == 0) | ((size >= 1e-30) & (size <= 1e30)),
            1.0,
            2.0 ** np.round(np.log2(np.where(size > 0, size, 1.0))),
        )
    top = np.max(P, axis=-1)
    prio_f = np.where((top >= 1e-30) & (top <= 1e30), 1.0, 2.0 ** np.round(np.log2(top)))
    return load_f, prio_f


def scale_stances(positions, force, moment):
    """The solvers' internal units of N stances: positions centred on their mean c and divided
    by the spread L = max_i |r_i - c|, the load (F_O, M_c = M_O - c x F_O) divided by
    lam = |F_O| + |M_c| / L (1 where the load is zero): (scaled positions, force, moment,
    wrench (N, 6), c, L, lam). A dual wrench of these units maps back by
    :func:`dual_to_original`."""
    centre = positions.mean(axis=1)
    rel = positions - centre[:, None, :]
    length = np.max(np.linalg.norm(rel, axis=-1), axis=-1)
    length = np.where(length > 0, length, 1.0)
    pos_s = rel / length[:, None, None]
    M_c = moment - np.cross(centre, force)
    load = np.linalg.norm(force, axis=-1) + np.linalg.norm(M_c, axis=-1) / length
    load = np.where(load <= 0, 1.0, load)
    F_s = force / load[:, None]
    M_s = M_c / (load * length)[:, None]
    return pos_s, F_s, M_s, np.concatenate([F_s, M_s], axis=-1), centre, length, load


def dual_to_original(ys, centre, length, load):
    """Dual wrenches (N, 6) of :func:`scale_stances`' units in the problem's: a wrench w maps to
    w' = T w / lam with T = [[I, 0], [-[c]x / L, I / L]], so y = T^T y' / lam =
    (y'_F + c x y'_M / L, y'_M / L) / lam."""
    yF, yM = ys[:, :3], ys[:, 3:]
    return (
        np.concatenate([yF + np.cross(centre, yM) / length[:, None], yM / length[:, None]], -1)
        / load[:, None]
    )
