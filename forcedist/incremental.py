"""The paper's incremental margin-against-slip strategy with contact point priority (Section 4.1).

Starting with the cones closed, the intermediate cones are opened step by step at the rates of
Eq. (15) (or proportionally in friction coefficient, how the paper's example was computed; see
:mod:`forcedist.opening`)::

    s = step, 2 step, 3 step, ...        mu*_i = intermediate_mu(mu, P, s, opening)

each cone stopping at its real angle (saturation: its margin is then 0), until the existence
check of Section 4.2 (:meth:`forcedist.solution_space.SolutionSpace.check_existence`) finds a
solution or every cone is fully open (s >= max_i P_i) without one (the stance has no solution:
a result with ``feasible = False``, not an error). The first solution found is returned with the
margins of Eq. (24), N_i = 1 - atan(mu*_i) / atan(mu_i).

The forces are F_Ci = a_i + B_i p of the component frame (:mod:`forcedist.component_frame`), so
they balance the load to round-off whatever p is, and p is a point of the existence check's
intersection, inside every intermediate cone. The result is approximate in s (to one ``step``)
and in the sweep (``sweep_step``): an exact solver finds the smallest s.

Paper example (Eqs. 16, 21-25): ``solve_incremental(paper_problem(), opening="friction",
step=0.1)`` gives mu* = (0.120, 0.192, 0.090) at s = 0.6.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from forcedist.component_frame import component_frame
from forcedist.errors import ParameterError
from forcedist.opening import check_opening, intermediate_mu, margins_from_mu_star
from forcedist.problem import ContactProblem
from forcedist.result import ForceDistribution
from forcedist.solution_space import SolutionSpace

__all__ = ["solve_incremental"]

_log = logging.getLogger(__name__)

_MAX_OPENING_STEPS = 1_000_000


def solve_incremental(
    problem: ContactProblem,
    opening: str = "angle",
    step: float = 0.01,
    sweep_step: float | None = None,
    force_bound: float | None = None,
) -> ForceDistribution:
    """Margin against slip with contact point priority by incremental opening (Section 4.1).

    Args:
        problem: three contacts (non-collinear), each with mu > 0.
        opening: ``"angle"`` (Eq. 15: phi*_i = phi_i min(1, s / P_i)) or ``"friction"``
            (mu*_i = mu_i min(1, s / P_i), the paper's example).
        step: increment of the opening scale s (the example used 0.1); s = k step, k = 1, 2, ...
            with a last value s = max P_i.
        sweep_step: step of the F_C1a sweep of the existence check; default the interval of
            Eq. (20) divided by ``DEFAULT_SWEEP_DIVISIONS`` (40, the paper's sweep).
        force_bound: bound on |F_C1a|, |F_C2b|, |F_C3g| where the conics are unbounded; default
            ``DEFAULT_FORCE_BOUND_FACTOR`` (1e3) times the rigid-motion invariant force scale
            of the load (:func:`forcedist.solution_space.force_scale`).

    Returns:
        A :class:`ForceDistribution` with ``method = "incremental"``. ``extras`` holds
        ``parameters`` (p = (F_C1a, F_C2b, F_C3g)), ``components`` (the nine components,
        Eqs. 5-8, 21-22), ``sweep_interval`` (Eq. 20), ``first_intersection`` (exact first
        intersection point, Eq. 21), ``sweep_value``, ``sweep_step``, ``steps`` (how many
        openings were checked) and ``saturated`` (which cones reached their real angle).

    Raises:
        ParameterError: bad ``opening``, ``step`` or ``sweep_step``, or a contact with mu = 0
            (its cone is a ray, a degenerate conic the sweep cannot meet; use the exact solver).
        ShapeError, DegenerateContactsError: not three contacts spanning a plane.
    """
    opening = check_opening(opening)
    step = _positive(step, "step")
    if sweep_step is not None:
        sweep_step = _positive(sweep_step, "sweep_step")
    frame = component_frame(problem)
    mu = problem.mu
    zero = np.flatnonzero(mu <= 0.0)
    if zero.size:
        i = int(zero[0])
        raise ParameterError(
            f"the incremental method needs mu > 0 at every contact; contact C{i + 1} has mu = 0 "
            "(its cone is a ray, a degenerate conic); use an exact method"
        )
    priorities = problem.priorities
    s_max = float(priorities.max())
    count = math.ceil(s_max / step - 1e-9)
    if count > _MAX_OPENING_STEPS:
        raise ParameterError(
            f"step {step:g} needs {count} openings to reach s = max priority = {s_max:g} "
            f"(at most {_MAX_OPENING_STEPS}); use a larger step"
        )
    for k in range(1, count + 1):
        s = min(k * step, s_max)
        mu_star = intermediate_mu(mu, priorities, s, opening)
        space = SolutionSpace(problem, mu_star, force_bound, frame)
        check = space.check_existence(sweep_step)
        if not check.exists:
            continue
        _log.info("solution at s = %.6g (opening %d), mu* = %s", s, k, mu_star.tolist())
        p = check.parameters
        forces = space.forces(p)
        components = space.components(p)
        saturated = (s / priorities) >= 1.0
        near_bound = bool(np.max(np.abs(p)) >= 0.999 * space.force_bound)
        extras = {
            "parameters": [float(v) for v in p],
            "components": components.to_dict(),
            "sweep_interval": [float(check.interval.lower), float(check.interval.upper)],
            "sweep_interval_clipped": bool(check.interval.clipped),
            "first_intersection": [float(v) for v in check.first],
            "sweep_value": float(check.sweep_value),
            "sweep_step": float(check.sweep_step),
            "force_bound": float(space.force_bound),
            "steps": k,
            "saturated": [bool(v) for v in saturated],
        }
        return ForceDistribution(
            feasible=True,
            method="incremental",
            opening=opening,
            opening_scale=float(s),
            mu_star=mu_star,
            forces=forces,
            margins=margins_from_mu_star(mu, mu_star),
            bounded=not near_bound,
            extras=extras,
        )
    _log.info("no solution with every cone fully open (%d openings)", count)
    return ForceDistribution(
        feasible=False,
        method="incremental",
        opening=opening,
        opening_scale=None,
        mu_star=mu.copy(),
        forces=None,
        margins=None,
        extras={"steps": count},
    )


def _positive(value, name: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError) as e:
        raise ParameterError(f"{name} must be a number > 0, got {value!r}") from e
    if not (number > 0.0 and math.isfinite(number)):
        raise ParameterError(f"{name} must be finite and > 0, got {value!r}")
    return number
