"""The exact optimum of the margin against slip with contact point priority: :func:`solve_exact`
(the single-stance dispatcher) and :func:`verify_certificate`.

The paper opens the cones incrementally on a grid (Section 4.1); here the smallest opening scale
s* at which a solution exists is computed exactly (:mod:`forcedist.general` has the
formulation):

    s* = min over equilibrium forces inside the real cones of  max_i sigma_i(F_i),
    sigma_i = P_i theta_i / phi_i  (angle opening, Eq. 15)  or  P_i tan(theta_i) / mu_i (friction)

and the margins follow from Eq. (24) at mu*_i = intermediate mu at s* (saturated cones: 0).

Dispatch (the units first: :mod:`forcedist.units`): three contacts go to the plain-float
kernel (:mod:`forcedist.exact_scalar`; it declines about 1 hard stance in 1,500); what it
declines, k >= 4 contacts, cables (mu = 0) and linear force limits to the conic interior point
kernel (:func:`solve_interior_one`: 4 .. 6 friction contacts without limits first by
:mod:`forcedist.dual_scalar` (three-contact sub-stances and the dual max-min), then
:mod:`forcedist.interior_scalar` in plain floats (3 .. 12 contacts), else
:mod:`forcedist.interior`; k >= 4 after the s* = 0 test of :mod:`forcedist.zero_opening`);
whatever these leave to the general conic path and its KKT polish (:func:`_general_answer`:
the polish only where the bracket is wider than :data:`POLISH_ABOVE`). Three contacts with
limits are solved without them first (:func:`_solve_limited`). Every result carries
``extras["certificate"]`` (JSON-able), checked by :func:`verify_certificate`, and
``extras["certified"]`` (the check's verdict; ``extras["uncertified_reason"]`` where it fails):

* ``{"kind": "kkt", "dual_wrench": y, "cone_multipliers": lambda, ...}``: the KKT multipliers;
  v_i = A_i^T y = -lambda_i grad theta_i(F_i) lies on the boundary of the dual of the
  intermediate cone at s*, y . w = 0, and L(y) = s* (non-strict Farkas bound);
* ``{"kind": "bracket", "upper", "lower", "dual_wrench", "cap_multipliers",
  "limit_multipliers"}``: forces with U(f) = upper and a dual wrench proving infeasibility below
  ``lower`` (strict Farkas bound);
* ``{"kind": "zero"}``: s* = 0, all forces along their normals (nothing to improve);
* ``{"kind": "separating_wrench", "dual_wrench": y, ...}`` (infeasible): A_i^T y + z_i n_i +
  G_i^T zeta_i in the dual of every real cone and y . w > sum z_i max_force_i + sum zeta_i . b_i.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from forcedist.bounds import dual_wrench_per_contact, lower_bound, upper_bound
from forcedist.exact_scalar import solve_exact_scalar
from forcedist.general import SolverFailureError, reselect_within_limits, solve_general
from forcedist.opening import check_opening, intermediate_mu, margins_from_mu_star
from forcedist.polish import polish_general_answer
from forcedist.problem import ContactProblem
from forcedist.result import ForceDistribution
from forcedist.units import normalised

__all__ = ["has_margin", "solve_exact", "verify_certificate"]

log = logging.getLogger(__name__)


def solve_exact(
    problem: ContactProblem, opening: str = "angle", fast: bool = True
) -> ForceDistribution:
    """The exact optimum s*, forces and margins of ``problem`` (``method="exact"``).

    Args:
        problem: k >= 2 contacts (mu = 0: cable or frictionless support; ``max_force``: normal
            force limit) and the external wrench.
        opening: ``"angle"`` (Eq. 15, default) or ``"friction"`` (how the paper's example opened).
        fast: try the fast path first (else straight to the general conic path).

    Returns:
        :class:`~forcedist.result.ForceDistribution` with ``opening_scale = s*`` (the largest
        opening demand of the returned forces, so every force lies inside its intermediate cone
        at s*), ``bounded`` (False: optimum at infinite squeeze, see :mod:`forcedist.general`)
        and ``extras["certificate"]``, ``extras["solver"]`` (``"zero"``, ``"newton"``,
        ``"interior"``, ``"general"`` or ``"general+kkt"``), ``extras["certified"]``. A feasible
        result always has a finite s* and finite forces.

    Raises:
        SolverFailureError: no solver produced forces inside the cones for a stance they call
            feasible (never observed; it replaces the silent ``s* = inf`` of a defect).
    """
    opening = check_opening(opening)
    scaled, load_factor, priority_factor = normalised(problem)
    if scaled is not problem:
        result = _solve(scaled, opening, fast)
        result = _rescaled(problem, result, load_factor, priority_factor)
    else:
        result = _solve(problem, opening, fast)
    if result.feasible and not _finite_scale(result):
        # a feasible answer always has finite forces inside the real cones, so a finite U(f):
        # an infinite s* is a solver defect, never an answer. The plain general path once more
        # (no polish, no fast path), else a named error.
        log.warning(
            "solve_exact: feasible result with s* = %s from %s; re-solving by the general path",
            result.opening_scale,
            result.extras.get("solver"),
        )
        result = solve_general(problem, opening)
        if result.feasible and not _finite_scale(result):
            raise SolverFailureError(
                "no solver found forces inside the cones although the stance is feasible "
                f"(s* = {result.opening_scale}); please report this stance"
            )
    return _with_verdict(problem, result)


def _finite_scale(result: ForceDistribution) -> bool:
    """s* is a finite number and the forces are finite (a feasible result must have both)."""
    s = result.opening_scale
    if s is None or not math.isfinite(float(s)):
        return False
    return result.forces is not None and bool(np.all(np.isfinite(result.forces)))


def _rescaled(
    problem: ContactProblem, result: ForceDistribution, load: float, priority: float
) -> ForceDistribution:
    """A result of :func:`normalised`'s problem in the units of ``problem``: s* x p, forces x
    lam, the dual wrench and every multiplier / lam (cone multipliers x p: they are normalised
    by sum lambda_i tau_i' = 1), bounds x p."""
    extras = dict(result.extras)
    cert = dict(extras.get("certificate", {}))
    if cert.get("dual_wrench") is not None:
        cert["dual_wrench"] = (np.asarray(cert["dual_wrench"]) / load).tolist()
    for key in ("cap_multipliers",):
        if cert.get(key) is not None:
            cert[key] = (np.asarray(cert[key]) / load).tolist()
    if cert.get("limit_multipliers") is not None:
        cert["limit_multipliers"] = [
            None if z is None else (np.asarray(z) / load).tolist()
            for z in cert["limit_multipliers"]
        ]
    if cert.get("cone_multipliers") is not None:
        cert["cone_multipliers"] = (np.asarray(cert["cone_multipliers"]) * priority).tolist()
    for key in ("upper", "lower"):
        if cert.get(key) is not None and np.isfinite(cert[key]):
            cert[key] = float(cert[key]) * priority
    extras["certificate"] = cert
    extras.pop("components", None)
    extras["units"] = {"load_factor": load, "priority_factor": priority}
    s = None if result.opening_scale is None else float(result.opening_scale) * priority
    forces = None if result.forces is None else np.asarray(result.forces) * load
    return ForceDistribution(
        result.feasible,
        result.method,
        result.opening,
        s,
        result.mu_star,
        forces,
        result.margins,
        result.bounded,
        extras,
    )


def _with_verdict(problem: ContactProblem, result: ForceDistribution) -> ForceDistribution:
    """``result`` with ``extras["certified"]`` (its certificate passes
    :func:`verify_certificate` against ``problem``) and, where it does not,
    ``extras["uncertified_reason"]``. An unbounded optimum (infinite squeeze) is an estimate of
    the infimum: it is never certified."""
    if "certified" in result.extras:
        return result
    extras = dict(result.extras)
    if not result.bounded:
        extras["certified"] = False
        extras["uncertified_reason"] = (
            "the optimum lies at infinite squeeze: opening_scale is the estimated infimum"
        )
    elif verify_certificate(problem, result):
        extras["certified"] = True
    else:
        extras["certified"] = False
        cert = extras.get("certificate") or {}
        extras["uncertified_reason"] = (
            f"the {cert.get('kind', 'missing')} certificate fails its check: bracket "
            f"[{cert.get('lower')}, {cert.get('upper')}] of s* = {result.opening_scale}"
            if result.feasible
            else "the separating wrench does not prove infeasibility"
        )
    return ForceDistribution(
        result.feasible,
        result.method,
        result.opening,
        result.opening_scale,
        result.mu_star,
        result.forces,
        result.margins,
        result.bounded,
        extras,
    )


def _solve(problem: ContactProblem, opening: str, fast: bool) -> ForceDistribution:
    """:func:`solve_exact` in the units it was given."""
    if fast and problem.has_limits:
        return _solve_limited(problem, opening)
    if problem.num_contacts == 3:
        if fast:
            # the common case (three active, unsaturated cones, no cable, no force limit) in
            # plain floats (forcedist.exact_scalar), certified like the dual path; it checks the
            # contact plane itself. Everything it does not certify takes the path below.
            result = solve_exact_scalar(problem, opening)
            if result is not None:
                return result
        # as in the paper's three-contact analysis (and forcedist.batch): no contact plane, no
        # problem (DegenerateContactsError); two contacts are solved by the general path
        problem.require_contact_plane()
    simple = bool(np.all(problem.mu > 0) and np.all(~np.isfinite(problem.max_forces)))
    if fast and (problem.num_contacts >= 4 or not simple):
        # k >= 4 contacts, cables: the conic interior point kernel (forcedist.interior)
        zero = _zero_opening(problem, opening) if simple else None
        if zero is not None:
            return zero
        result = solve_interior_one(problem, opening)
        if result is not None:
            return result
        return _general_answer(problem, opening)
    if fast and simple and problem.num_contacts != 3:
        # two contacts: the s* = 0 test. (The three-contact stances the scalar kernel declined
        # go straight to the interior kernel below, whose plain-float form,
        # forcedist.interior_scalar, certifies them in ~5 ms; the vectorised dual Newton on one
        # stance took 10-30 ms and certified about 1 in 6 of them.)
        result = _zero_opening(problem, opening)
        if result is not None:
            return result
    result = solve_interior_one(problem, opening) if fast else None
    if result is not None:
        return result
    return _general_answer(problem, opening) if fast else solve_general(problem, opening)


#: A certified ``"bracket"`` of the general path at most this wide (relative to max(1, s*)) is
#: the answer: the KKT polish (:func:`forcedist.polish.polish_kkt`) would move s* by less than
#: that. On the 23 tethered stances of tests/problem_files/tethered_undecided.jsonl the polish
#: took ~0.3 s a stance and certified 6 of 19 from brackets ~1e-7 wide.
POLISH_ABOVE = 1e-6


def _general_answer(problem: ContactProblem, opening: str) -> ForceDistribution:
    """The general conic path (:func:`forcedist.general.solve_general`), then its KKT polish
    unless its ``"bracket"`` certificate is at most :data:`POLISH_ABOVE` x max(1, s*) wide and
    passes :func:`verify_certificate` (``extras["certified"] = True`` then)."""
    result = solve_general(problem, opening)
    cert = result.extras.get("certificate", {})
    if (
        result.feasible
        and result.bounded
        and cert.get("kind") == "bracket"
        and cert.get("lower") is not None
        and float(cert["upper"]) - float(cert["lower"])
        <= POLISH_ABOVE * max(1.0, float(result.opening_scale))
        and verify_certificate(problem, result)
    ):
        return _certified(result)
    return polish_general_answer(problem, result, opening)


def solve_interior_one(problem: ContactProblem, opening: str = "angle") -> ForceDistribution | None:
    """One stance by the conic interior point kernel (:func:`forcedist.interior.solve_interior`,
    ``max_force`` and linear limits as rows), re-certified in the problem's units by
    :func:`verify_certificate`; None where the kernel leaves it undecided or the check fails.
    Before it, two plain-float kernels of single stances: :mod:`forcedist.dual_scalar` (4 .. 6
    friction contacts, no limits: three-contact sub-stances and the dual max-min, ~2-10x
    faster) and :mod:`forcedist.interior_scalar` (3 .. 12 contacts, some with friction: the
    same interior point method in plain floats). Where the latter applies, its None is the
    answer (the caller's general path follows): the vectorised kernel runs for the other
    contact counts and all-cable stances only.

    Certificates: ``"kkt"`` (the KKT polish: dual wrench, cone, cap and limit multipliers,
    non-strict Farkas bound within 1e-9 of s*), ``"bracket"`` (the kernel's strict bracket,
    within :data:`forcedist.interior.BRACKET`) or ``"separating_wrench"``.
    """
    from forcedist.dual_scalar import solve_dual_scalar
    from forcedist.interior import solve_interior
    from forcedist.interior_scalar import covers, solve_interior_scalar

    # 4 .. 6 friction contacts without limits: the optimum from three-contact sub-stances and
    # the dual max-min (forcedist.dual_scalar; None at once for what it does not cover)
    result = solve_dual_scalar(problem, opening)
    if result is not None:
        return result
    if covers(problem):
        # one stance of a few contacts: the same kernel in plain floats
        # (forcedist.interior_scalar, ~3x faster at N = 1, where numpy's per-call overhead
        # dominates). What it leaves undecided, the vectorised form of the same method rarely
        # decides, slowly: on the 23 tethered stances of tests/problem_files it certified 4 at
        # 250-350 ms each (twice per stance with limits: the problem and its relaxation), where
        # the general conic path certifies all 23 in 30-60 ms. So None: the caller's general path.
        return solve_interior_scalar(problem, opening)
    G, b = problem.limit_rows()
    rows = G.shape[1] > 0
    with np.errstate(all="ignore"):
        sol = solve_interior(
            *_one_stance(problem),
            opening,
            G[None] if rows else None,
            b[None] if rows else None,
        )
    return interior_result(problem, sol, 0, opening)


def interior_result(
    problem: ContactProblem, sol: Any, i: int, opening: str = "angle"
) -> ForceDistribution | None:
    """Stance ``i`` of a :func:`forcedist.interior.solve_interior` solution ``sol`` (the stance
    ``problem``, in its units, solved with its limit rows ``problem.limit_rows()`` where it has
    any) as :func:`solve_interior_one`'s result: re-certified by :func:`verify_certificate`, or
    None where the kernel left it undecided or the check fails. ``"kkt"`` / ``"bracket"``
    certificates carry U(f) = s* (``upper``) and the Farkas bound L(y) (``lower``; non-strict
    for ``"kkt"``); ``"separating_wrench"`` the wrench y with its cap and limit multipliers.
    (:mod:`forcedist.jsonl` calls it per row of one vectorised call for many stances.)"""
    from forcedist.interior import INFEASIBLE, OPTIMAL, ZERO

    rows = problem.limit_rows()[0].shape[1] > 0
    status = int(sol.status[i])
    mu = problem.mu
    k = problem.num_contacts
    if status == INFEASIBLE:
        y = sol.dual_wrench[i]
        zeta = sol.limit_multipliers[i] if rows else np.zeros((k, 0))
        caps, limits = problem.split_limit_multipliers(zeta)
        extras: dict[str, Any] = {
            "solver": "interior",
            "certificate": {
                "kind": "separating_wrench",
                "dual_wrench": y.tolist(),
                "cap_multipliers": caps,
                "limit_multipliers": limits,
                "verified": True,
            },
        }
        result = ForceDistribution(
            False, "exact", opening, None, mu.copy(), None, None, True, extras
        )
        return _certified(result) if verify_certificate(problem, result) else None
    if status == ZERO:
        forces = sol.forces[i]
        mu_star = intermediate_mu(mu, problem.priorities, 0.0, opening)
        extras = {"solver": "interior", "certificate": {"kind": "zero", "upper": 0.0, "lower": 0.0}}
        result = ForceDistribution(
            True,
            "exact",
            opening,
            0.0,
            mu_star,
            forces,
            margins_from_mu_star(mu, mu_star),
            True,
            extras,
        )
        return _certified(result) if verify_certificate(problem, result) else None
    if status != OPTIMAL:
        return None
    forces = sol.forces[i]
    s_star = upper_bound(problem, forces, opening)
    zeta = sol.limit_multipliers[i] if rows else np.zeros((k, 0))
    caps, limits = problem.split_limit_multipliers(zeta)
    exact = bool(sol.exact[i])
    y = sol.dual_wrench[i]
    lower = lower_bound(problem, y, caps, opening, strict=not exact, limit_multipliers=limits)
    certificate = {
        "kind": "kkt" if exact else "bracket",
        "dual_wrench": y.tolist(),
        "cone_multipliers": sol.cone_multipliers[i].tolist(),
        "cap_multipliers": caps,
        "limit_multipliers": limits,
        "upper": s_star,
        "lower": lower,
    }
    mu_star = intermediate_mu(mu, problem.priorities, s_star, opening)
    extras = {"solver": "interior", "certificate": certificate}
    result = ForceDistribution(
        True,
        "exact",
        opening,
        s_star,
        mu_star,
        forces,
        margins_from_mu_star(mu, mu_star),
        True,
        extras,
    )
    return _certified(result) if verify_certificate(problem, result) else None


def _one_stance(problem: ContactProblem) -> tuple[np.ndarray, ...]:
    """``problem`` as a batch of one for the vectorised kernels: positions, normals, mu,
    priorities, force, moment, each with a leading axis of length 1."""
    arrays = (problem.positions, problem.normals, problem.mu, problem.priorities)
    return tuple(a[None] for a in (*arrays, problem.force, problem.moment))


def _certified(result: ForceDistribution) -> ForceDistribution:
    """``result`` marked as checked by :func:`verify_certificate` (``extras["certified"]``)."""
    result.extras["certified"] = True
    return result


#: Force limits count as satisfied up to this fraction of the load scale (round-off).
LIMIT_TOL = 1e-9


def _solve_limited(problem: ContactProblem, opening: str) -> ForceDistribution:
    """A problem with force limits (``max_force``, linear limits G_i F_i <= b_i).

    Its relaxation without limits has s*_free <= s* (a smaller feasible set cannot open less).
    The cheap cases first, then the kernel that takes the limits natively:

    1. three contacts: the relaxation by the plain-float kernel (:mod:`forcedist.exact_scalar`,
       ~100 us). Infeasible: so is the problem, with the same separating wrench (zero limit
       multipliers satisfy the Farkas conditions of :func:`forcedist.bounds.lower_bound`);
       its optimal forces satisfy the limits: they are the optimum here too (U(f) = s*_free,
       the relaxation's dual bound below); four contacts and more: the relaxation's s* = 0
       answer when there is one (forces along the normals carry the load,
       :func:`_zero_opening`, ~0.1 ms) and its forces satisfy the limits: s* = 0 is the
       smallest opening there is, so they are the optimum (a level stance of a quadruped on
       stairs: without this, ~0.6 s in the interior kernel, whose polish struggles with the
       non-unique s* = 0 optimum);
    2. the conic interior point kernel with the limit rows (:mod:`forcedist.interior`, any k):
       the planner's stances, whose torque rows often bind (a chimney's squeeze is bounded
       only by them);
    3. what the kernel leaves undecided, four contacts and more: the relaxation by the
       kernel (the cases of 1) and, where its optimum is not unique, one conic solve at
       s*_free (:func:`forcedist.general.forces_at`, the least-squeeze forces inside the
       limits);
    4. else the general conic path with the limit rows and its KKT polish
       (:func:`forcedist.polish.solve_general_polished`). (A relaxation the fast kernels do
       not decide, e.g. an unbounded squeeze, is not solved: it would cost the general path
       twice.)

    ``extras["limits"]`` says which case answered: ``"relaxation infeasible"``, ``"inactive"``,
    ``"interior"``, ``"reselected"`` or ``"binding"``.
    """
    tol = LIMIT_TOL * max(problem.load_scale, 1e-300)
    free = problem.without_limits()
    if problem.num_contacts == 3:
        relaxed = solve_exact_scalar(free, opening)
        if relaxed is not None:
            answer = _relaxation_answers(problem, relaxed, tol)
            if answer is not None:
                return answer
    elif bool(np.all(free.mu > 0)):
        zero = _zero_opening(free, opening)
        if zero is not None:
            answer = _relaxation_answers(problem, zero, tol)
            if answer is not None:
                return answer
    result = solve_interior_one(problem, opening)
    if result is not None:
        return _tagged(result, "interior")
    relaxed = solve_interior_one(free, opening) if problem.num_contacts >= 4 else None
    if relaxed is not None:
        answer = _relaxation_answers(problem, relaxed, tol)
        if answer is not None:
            return answer
        cert = relaxed.extras.get("certificate", {})
        if relaxed.feasible and relaxed.bounded and cert.get("kind") in ("zero", "kkt", "bracket"):
            found = reselect_within_limits(problem, float(relaxed.opening_scale), opening)
            if found is not None:
                return _reselected(problem, relaxed, found[0], found[1], opening)
    return _tagged(_general_answer(problem, opening), "binding")


def _relaxation_answers(
    problem: ContactProblem, relaxed: ForceDistribution, tol: float
) -> ForceDistribution | None:
    """Case 1 of :func:`_solve_limited`: the relaxation's answer when it is the problem's
    (infeasible with a checked separating wrench, or optimal forces inside the limits)."""
    cert = relaxed.extras.get("certificate", {})
    if not relaxed.feasible:
        if cert.get("verified", False) or verify_certificate(problem, relaxed):
            return _tagged(relaxed, "relaxation infeasible")
        return None
    inside = relaxed.bounded and cert.get("kind") in ("zero", "kkt", "bracket")
    if inside and problem.limit_violation(relaxed.forces) <= tol:
        return _tagged(relaxed, "inactive")
    return None


def _tagged(result: ForceDistribution, how: str) -> ForceDistribution:
    extras = {**result.extras, "limits": how}
    return ForceDistribution(
        result.feasible,
        result.method,
        result.opening,
        result.opening_scale,
        result.mu_star,
        result.forces,
        result.margins,
        result.bounded,
        extras,
    )


def _reselected(problem, relaxed, forces, upper, opening) -> ForceDistribution:
    """Case 3 of :func:`_solve_limited`: ``forces`` inside the limits at the relaxation's s*,
    with the relaxation's dual certificate (the multipliers of a ``"kkt"`` certificate
    recomputed for these forces, lambda_i = |v_i| |F_i| on the active cones)."""
    cert = dict(relaxed.extras["certificate"])
    cert["upper"] = upper
    if cert["kind"] == "kkt":
        v = dual_wrench_per_contact(problem.positions, np.asarray(cert["dual_wrench"]))
        lam = np.linalg.norm(v, axis=-1) * np.linalg.norm(forces, axis=-1)
        cert["cone_multipliers"] = lam.tolist()
    mu = problem.mu
    mu_star = intermediate_mu(mu, problem.priorities, upper, opening)
    extras = {**relaxed.extras, "certificate": cert, "limits": "reselected"}
    extras.pop("components", None)
    margins = margins_from_mu_star(mu, mu_star)
    return ForceDistribution(True, "exact", opening, upper, mu_star, forces, margins, True, extras)


def has_margin(problem: ContactProblem, threshold: float, opening: str = "angle") -> bool:
    """Whether the exact optimal min margin of ``problem`` is >= ``threshold``.

    The min is over the contacts with mu_i > 0 of the margins (Eq. 24) of :func:`solve_exact`'s
    optimum (mu = 0 contacts have margin 0 by definition and are excluded); an infeasible stance
    has no margin. Three contacts: from :func:`solve_exact` itself (its plain-float kernel is
    the fastest decision); otherwise one phase-one feasibility test at the opening scale s_T
    where the margins reach the threshold (see :func:`forcedist.batch.margin_at_least`, which
    this wraps, and :func:`forcedist.batch.threshold_scale`).
    """
    from forcedist.batch import check_threshold, margin_at_least

    if problem.num_contacts == 3 or problem.has_limits:
        T = check_threshold(threshold)
        if problem.num_contacts == 3:
            problem.require_contact_plane()
        result = solve_exact(problem, opening)
        if not result.feasible:
            return False
        friction = problem.mu > 0
        if not np.any(friction):
            return True
        return bool(np.min(np.asarray(result.margins)[friction]) >= T - 1e-12)
    caps = problem.max_forces
    verdict = margin_at_least(
        problem.positions[None],
        problem.normals[None],
        problem.mu[None],
        problem.force[None],
        problem.moment[None],
        threshold,
        problem.priorities[None],
        None if not np.any(np.isfinite(caps)) else caps[None],
        opening,
        validate=False,
    )
    return bool(verdict[0])


def _zero_opening(problem: ContactProblem, opening: str) -> ForceDistribution | None:
    """The s* = 0 result (forces along the normals carry the load,
    :func:`forcedist.zero_opening.normal_only_solution` in scaled units), or None."""
    from forcedist.units import scale_stances
    from forcedist.zero_opening import normal_only_excluded, normal_only_solution

    if normal_only_excluded(
        problem.positions.tolist(),
        problem.normals.tolist(),
        problem.force.tolist(),
        problem.moment.tolist(),
    ):
        return None  # the load is not in the span of the normal wrenches (~30 us; the test ~0.3 ms)
    pos_s, _F, _M, w_s, _c, _l, load = scale_stances(
        problem.positions[None], problem.force[None], problem.moment[None]
    )
    with np.errstate(all="ignore"):
        ok, lam = normal_only_solution(pos_s, problem.normals[None], w_s)
    if not ok[0]:
        return None
    forces = lam[0][:, None] * problem.normals * load[0]
    mu = problem.mu
    mu_star = intermediate_mu(mu, problem.priorities, 0.0, opening)
    margins = margins_from_mu_star(mu, mu_star)
    extras = {"solver": "zero", "certificate": {"kind": "zero", "upper": 0.0, "lower": 0.0}}
    return ForceDistribution(True, "exact", opening, 0.0, mu_star, forces, margins, True, extras)


def verify_certificate(
    problem: ContactProblem, result: ForceDistribution, tol: float = 1e-7
) -> bool:
    """Check ``result.extras["certificate"]`` against ``problem`` by the closed-form tests.

    Feasible: the forces balance the load (residual <= 1e-9 relative), satisfy every force
    limit (``max_force``, linear limits; to 1e-9 of the load scale), U(f) = opening_scale, and
    the dual wrench gives L(y) >= opening_scale - tol (``kkt``: also y . w ~ 0 and
    lambda_i >= 0; ``bracket``: the strict bound with the cap and limit multipliers).
    Infeasible: L(y, z, zeta) = +inf (a separating wrench, with its cap and limit multipliers).
    """
    scaled, load, priority = normalised(problem)
    if scaled is not problem:
        # loads or priorities far from O(1): check in the units the solvers use (squares of
        # components would overflow or underflow here)
        return verify_certificate(scaled, _rescaled(scaled, result, 1 / load, 1 / priority), tol)
    cert = result.extras.get("certificate")
    if cert is None:
        return False
    if not result.feasible:
        if cert.get("dual_wrench") is None:
            return False
        z = cert.get("cap_multipliers")
        zeta = cert.get("limit_multipliers")
        y = np.asarray(cert["dual_wrench"], dtype=float)
        return lower_bound(problem, y, z, result.opening, limit_multipliers=zeta) == math.inf
    forces = np.asarray(result.forces)
    load = max(problem.load_scale, 1e-300)
    if np.max(np.abs(problem.residual(forces))) > 1e-9 * load and load > 1e-250:
        return False
    if problem.has_limits and problem.limit_violation(forces) > LIMIT_TOL * load:
        return False
    s = float(result.opening_scale)
    tol = tol * max(1.0, s)  # s* scales with the priorities: the tolerance is relative
    if result.bounded and abs(upper_bound(problem, forces, result.opening) - s) > tol:
        return False
    if cert["kind"] == "zero":
        return s == 0.0
    y = cert.get("dual_wrench")
    if y is None:
        return s == 0.0
    y = np.asarray(y, dtype=float)
    if cert["kind"] == "kkt":
        lam = np.asarray(cert["cone_multipliers"], dtype=float)
        if np.any(lam < -1e-9):
            return False
        lb = lower_bound(
            problem,
            y,
            cert.get("cap_multipliers"),
            result.opening,
            strict=False,
            limit_multipliers=cert.get("limit_multipliers"),
        )
        return lb >= s - tol
    lb = lower_bound(
        problem,
        y,
        cert.get("cap_multipliers"),
        result.opening,
        limit_multipliers=cert.get("limit_multipliers"),
    )
    if not result.bounded:
        return lb <= s + tol
    return lb >= s - max(tol, 1e-6 * max(1.0, s))
