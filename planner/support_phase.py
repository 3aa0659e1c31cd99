"""OMPL planning of the continuous body motion within one support phase.

During a support phase the feet in contact stay on their footholds and only the base moves. The
base is a point ``x`` of a small real vector space, ``(x, y, z, yaw)`` or
``(x, y, z, roll, pitch, yaw)`` (world frame, metres and radians), and a base pose is *valid* when
the caller's ``is_valid(x)`` says so (for the planner: every contact leg reaches its foothold
within its joint limits, no collision, the exact optimal margin of the contact forces at least
the threshold, joint torques within limits; see :mod:`planner.search`).

Every phase is planned by OMPL (deterministic for a given seed; no hand-written straight-line
shortcut):

1. OMPL's ``RealVectorStateSpace`` over the *scaled* coordinates ``u = w * x`` (weights ``w``: 1
   for positions, ``angle_weight`` metres per radian for angles), so that OMPL's Euclidean distance
   is ``|u1 - u2| = sqrt(|dp|^2 + angle_weight^2 |dtheta|^2)``. Validity checking resolution
   ``h = min(check_step, max_step, angle_weight * max_angle_step)`` (scaled metres), set before
   ``setup()``: OMPL's motion validator checks the states ``u1 + (j / n) (u2 - u1)``,
   ``n = validSegmentCount(u1, u2) = ceil(|u2 - u1| / h)``.
2. The *margin-aware objective* :class:`MarginObjective` (an ``OptimizationObjective`` subclass;
   in these Python bindings a ``StateCostIntegralObjective`` subclass's ``stateCost`` is never
   called, so the integral lives in ``motionCost``):

       c(u1 -> u2) = integral_0^L (1 + lambda (1 - N(s))) ds
                   ~ sum_{j<n} (L / n) (1 + lambda (1 - (N_j + N_{j+1}) / 2))      (trapezoid)

   L = |u2 - u1| (scaled metres), N_j = clip(margin(x_j), 0, 1) the min margin (Eq. 24 at the
   optimal opening) of the stance at the *validator's own states* x_j (so every cost sample is a
   stance the validity check evaluates anyway: one evaluation serves both). Because N <= 1 the
   integrand is >= 1 and the path length is an admissible heuristic (``motionCostHeuristic``).
3. **BIT*** (``ompl.geometric.BITstar``) with this objective solves the phase. Its first edge is
   the straight motion start -> goal (the best possible heuristic value); OMPL's validator checks
   it and the first solution is usually that straight motion (``setStopOnSolnImprovement(True)``
   for this first solve; budget ``first_polls`` termination polls / ``first_evaluations`` new
   stance evaluations).
4. **Optimising pass** (the same BIT*, continuing from its graph with
   ``setStopOnSolnImprovement(False)``; its best path is kept). The rule, from the margins
   ``N_j`` of the first path's dense states (``N_ends = min(N(start), N(goal))``):

   * ``"satisfied"``: mean(1 - N) <= ``satisfied_gap`` (the objective's cost threshold is
     ``L0 (1 + lambda * satisfied_gap)``, L0 = |goal - start|): skipped. Flat ground, stones,
     stairs: vertical forces, N = 1 everywhere.
   * ``"constant"``: max N - min N <= ``flat_tolerance``: the integrand is constant, the cost is
     proportional to length and the straight path is already optimal: skipped (the incline: the
     4-contact margin is set by the slope and friction alone, the same at every base pose).
   * ``"dip"``: min N < N_ends - ``dip_tolerance``: the margin dips inside the phase, a detour
     can raise the phase's min margin (bounded above by N_ends, the fixed endpoints): the full
     budget, ``optimize_polls`` polls / ``optimize_evaluations`` new stance evaluations.
   * ``"polish"``: otherwise (the min is at an endpoint, only the integral can improve): a
     short pass of ``polish_evaluations`` new stance evaluations.

   The first and the final cost and min margin are reported (:class:`SupportPath`).
5. If BIT* finds no path within its first budget (the straight motion is not valid and its few
   samples do not get around the obstacle), **RRTConnect** (a fresh ``ProblemDefinition``,
   ``max_polls`` polls) finds one and OMPL's ``PathSimplifier`` built with the margin objective
   shortens it (``reduceVertices``, ``partialShortcutPath``, ``collapseCloseVertices``).
6. The final path is interpolated at the validator's own states (step 1), which are exactly the
   states OMPL checked: consecutive states differ by at most ``h`` in the scaled metric, so by at
   most ``max_step`` in position and ``max_angle_step`` in each angle, and every dense state is
   checked again with ``is_valid`` (from the memo: no new stance evaluation).

Termination is by counts (polls, new evaluations) so a seed gives the same path on any machine;
the wall clock (``time_limit``) is only a backstop. All OMPL objects live inside
:func:`plan_support_phase` and are released before it returns (then ``gc.collect()``), so nanobind
has nothing to report as leaked at interpreter exit.
"""

from __future__ import annotations

import gc
import itertools
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from planner.errors import SupportPhaseError

__all__ = [
    "MarginObjective",
    "PhaseSettings",
    "SupportPath",
    "SupportPhaseError",
    "densify",
    "plan_support_phase",
    "quiet_ompl",
]

logger = logging.getLogger(__name__)


_QUIET = False


def quiet_ompl() -> None:
    """Silence OMPL's console output (log level NONE, no output handler); idempotent."""
    global _QUIET
    if _QUIET:
        return
    ou.setLogLevel(ou.LOG_NONE)
    ou.noOutputHandler()
    _QUIET = True


@dataclass(frozen=True)
class PhaseSettings:
    """Settings of :func:`plan_support_phase` (module docstring for the method).

    Attributes:
        max_step: largest base translation between consecutive dense states (m).
        max_angle_step: largest change of each base angle between dense states (rad).
        angle_weight: metres per radian in OMPL's distance.
        check_step: distance between validity checks along an OMPL motion (scaled m); the
            resolution used is ``min(check_step, max_step, angle_weight * max_angle_step)``.
        time_limit: wall-clock backstop of the whole phase (s).
        samples_per_batch: BIT* samples per batch.
        first_polls, first_evaluations: budget of BIT*'s first solution (termination polls, new
            stance evaluations); past it RRTConnect takes over.
        max_polls: termination-condition polls before RRTConnect gives up.
        simplify: shorten an RRTConnect path with OMPL's PathSimplifier.
        optimize: run the optimising pass when the first path is not good enough (step 4).
        optimize_polls, optimize_evaluations: budget of the optimising pass on a ``"dip"``.
        polish_evaluations: budget (new stance evaluations) of a ``"polish"`` pass.
        margin_weight: lambda of the objective (cost per scaled metre per unit margin deficit).
        satisfied_gap: the objective is satisfied when the mean margin deficit along the path
            is at most this (cost threshold ``L0 (1 + lambda * satisfied_gap)``).
        flat_tolerance: margins varying less than this along the first path: ``"constant"``.
        dip_tolerance: min margin this far below the endpoints' margins: ``"dip"``.
    """

    max_step: float = 0.02
    max_angle_step: float = 0.05
    angle_weight: float = 0.4
    check_step: float = 0.02
    time_limit: float = 5.0
    samples_per_batch: int = 2
    first_polls: int = 200
    first_evaluations: int = 40
    max_polls: int = 4000
    simplify: bool = True
    optimize: bool = True
    optimize_polls: int = 1000
    optimize_evaluations: int = 60
    polish_evaluations: int = 8
    margin_weight: float = 3.0
    satisfied_gap: float = 0.02
    flat_tolerance: float = 0.01
    dip_tolerance: float = 0.02


@dataclass(frozen=True)
class SupportPath:
    """The result of :func:`plan_support_phase`.

    Attributes:
        success: a valid path was found and every dense state is valid.
        waypoints: the OMPL path (W, d), unscaled coordinates; start first, goal last.
        states: the dense path (N, d), start and goal included (empty on failure).
        cost: margin-aware cost of the final path (``None`` without a margin function).
        planner: ``"BITstar"``, ``"RRTConnect"``, ``"trivial"`` (start == goal) or ``"none"``.
        seconds: wall-clock time.
        checks: number of distinct states evaluated (``is_valid`` or ``margin``).
        reason: why it failed (``None`` on success).
        first_cost, first_min_margin: cost and min margin (over its dense states) of the first
            path OMPL found (``None`` without a margin function / on failure).
        min_margin: min margin over the final dense states (``None`` without a margin function).
        optimized: the optimising pass ran (rule ``"dip"`` or ``"polish"``).
        optimizer_evaluations: new states evaluated by the optimising pass.
        rule: which case of the rule applied (module docstring, step 4): ``"satisfied"``,
            ``"constant"``, ``"dip"``, ``"polish"``, ``"off"`` (no margin function or
            ``optimize=False``) or ``"fallback"`` (RRTConnect path, not optimised).
    """

    success: bool
    waypoints: np.ndarray
    states: np.ndarray
    cost: float | None
    planner: str
    seconds: float
    checks: int
    reason: str | None = None
    first_cost: float | None = None
    first_min_margin: float | None = None
    min_margin: float | None = None
    optimized: bool = False
    optimizer_evaluations: int = 0
    rule: str = "off"


def densify(
    waypoints: np.ndarray, max_step: float, max_angle_step: float, n_positions: int = 3
) -> np.ndarray:
    """Linear interpolation of ``waypoints`` (W, d) with at most ``max_step`` between states
    in the first ``n_positions`` coordinates and ``max_angle_step`` in each of the others."""
    waypoints = np.asarray(waypoints, dtype=float)
    out = [waypoints[0]]
    for a, b in itertools.pairwise(waypoints):
        delta = b - a
        n = 1
        n = max(n, math.ceil(float(np.linalg.norm(delta[:n_positions])) / max_step - 1e-12))
        if delta.size > n_positions:
            n = max(
                n, math.ceil(float(np.max(np.abs(delta[n_positions:]))) / max_angle_step - 1e-12)
            )
        for k in range(1, n + 1):
            out.append(a + delta * (k / n))
    return np.array(out)


class _Cache:
    """Memo of ``is_valid`` and ``margin`` on rounded coordinates (the same state is asked for
    many times by OMPL's motion checks, the objective, the simplifier and the dense check).
    ``evaluations`` counts the distinct states evaluated (the optimiser's budget unit)."""

    def __init__(self, is_valid: Callable, margin: Callable | None) -> None:
        self.is_valid = is_valid
        self.margin = margin
        self.valid: dict[tuple, bool] = {}
        self.margins: dict[tuple, float] = {}
        self.seen: set[tuple] = set()
        self.error: BaseException | None = None

    @property
    def evaluations(self) -> int:
        return len(self.seen)

    @staticmethod
    def key(x: np.ndarray) -> tuple:
        return tuple(np.round(np.asarray(x, dtype=float), 10).tolist())

    def check(self, x: np.ndarray) -> bool:
        key = self.key(x)
        hit = self.valid.get(key)
        if hit is None:
            if self.error is not None:
                return False
            self.seen.add(key)
            try:
                hit = bool(self.is_valid(np.asarray(x, dtype=float)))
            except BaseException as e:  # re-raised after OMPL returns: never raise into C++
                self.error = e
                return False
            self.valid[key] = hit
        return hit

    def margin_of(self, x: np.ndarray) -> float:
        """clip(margin(x), 0, 1); 0 when no margin function (or after an error)."""
        key = self.key(x)
        hit = self.margins.get(key)
        if hit is None:
            if self.error is not None or self.margin is None:
                return 0.0
            self.seen.add(key)
            try:
                hit = float(self.margin(np.asarray(x, dtype=float)))
            except BaseException as e:
                self.error = e
                return 0.0
            hit = min(max(hit, 0.0), 1.0) if math.isfinite(hit) else 0.0
            self.margins[key] = hit
        return hit


class _Geometry:
    """Scaled coordinates and the validator's discretisation, shared by the objective, the
    path costs and the dense interpolation (so they all see the same states)."""

    def __init__(self, space, weights: np.ndarray) -> None:
        self.space = space
        self.weights = weights
        self.d = weights.size

    def to_u(self, state) -> np.ndarray:
        return np.array([state[i] for i in range(self.d)])

    def to_x(self, u: np.ndarray) -> np.ndarray:
        return u / self.weights

    def set_state(self, state, x: np.ndarray) -> None:
        for i in range(self.d):
            state[i] = float(x[i] * self.weights[i])

    def motion_points(self, s1, s2) -> np.ndarray:
        """The states OMPL's DiscreteMotionValidator checks on s1 -> s2 (scaled, endpoints
        included): ``u1 + (j / n)(u2 - u1)``, j = 0..n, n = validSegmentCount(s1, s2)."""
        u1, u2 = self.to_u(s1), self.to_u(s2)
        n = max(1, int(self.space.validSegmentCount(s1, s2)))
        points = [u1]
        for j in range(1, n):
            points.append(u1 + (u2 - u1) * (float(j) / float(n)))
        points.append(u2)
        return np.array(points)


def _motion_cost(points_u: np.ndarray, geometry: _Geometry, cache: _Cache, lam: float) -> float:
    """Trapezoid of ``1 + lambda (1 - N)`` over the validator's states of one motion."""
    length = float(np.linalg.norm(points_u[-1] - points_u[0]))
    n = len(points_u) - 1
    if n <= 0 or length == 0.0:
        return 0.0
    deficits = [1.0 - cache.margin_of(geometry.to_x(u)) for u in points_u]
    return sum(length / n * (1.0 + lam * 0.5 * (a + b)) for a, b in itertools.pairwise(deficits))


class MarginObjective(ob.OptimizationObjective):
    """Path length plus the integral of lambda times the margin deficit (module docstring, 2).

    ``motionCost(s1, s2) = sum_j (L / n)(1 + lambda (1 - (N_j + N_{j+1}) / 2))`` over the states
    x_j that OMPL's motion validator checks on s1 -> s2; ``motionCostHeuristic`` = L (admissible:
    N <= 1). ``stateCost`` is not used.
    """

    def __init__(self, si, geometry: _Geometry, cache: _Cache, margin_weight: float) -> None:
        super().__init__(si)
        self._si = si
        self._geometry = geometry
        self._cache = cache
        self._lam = float(margin_weight)

    def stateCost(self, state):
        return ob.Cost(0.0)

    def motionCost(self, s1, s2):
        points = self._geometry.motion_points(s1, s2)
        return ob.Cost(_motion_cost(points, self._geometry, self._cache, self._lam))

    def motionCostHeuristic(self, s1, s2):
        return ob.Cost(float(self._si.distance(s1, s2)))


def plan_support_phase(
    start: Sequence[float],
    goal: Sequence[float],
    is_valid: Callable[[np.ndarray], bool],
    lower: Sequence[float],
    upper: Sequence[float],
    margin: Callable[[np.ndarray], float] | None = None,
    seed: int = 0,
    settings: PhaseSettings | None = None,
    n_positions: int = 3,
) -> SupportPath:
    """Plan a valid base motion from ``start`` to ``goal`` with OMPL (module docstring).

    Args:
        start, goal: base coordinates (d,), e.g. (x, y, z, yaw); the first ``n_positions`` are
            positions (m), the rest angles (rad).
        is_valid: ``is_valid(x) -> bool`` for a base coordinate vector x.
        lower, upper: bounds of the search box (d,), containing start and goal.
        margin: ``margin(x) -> N`` (min margin at x, clipped to [0, 1]) for the margin-aware
            cost; ``None``: BIT* minimises path length and no optimising pass is run.
        seed: OMPL RNG seed.
        settings: :class:`PhaseSettings`.

    Returns:
        :class:`SupportPath`. A failure is a result (``success = False`` with a reason); errors
        raised by ``is_valid`` / ``margin`` propagate after OMPL has returned.
    """
    s = settings or PhaseSettings()
    start = np.asarray(start, dtype=float)
    goal = np.asarray(goal, dtype=float)
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    d = start.size
    if not (goal.shape == lower.shape == upper.shape == (d,)) or d < 1:
        raise SupportPhaseError(
            f"start, goal, lower and upper must have the same size d >= 1, got {start.shape}, "
            f"{goal.shape}, {lower.shape}, {upper.shape}"
        )
    if np.any(upper <= lower):
        raise SupportPhaseError(f"bounds must have lower < upper, got {lower} and {upper}")
    for name, x in (("start", start), ("goal", goal)):
        if np.any(x < lower - 1e-12) or np.any(x > upper + 1e-12):
            raise SupportPhaseError(f"{name} {x.tolist()} is outside the bounds")
    weights = np.array([1.0 if i < n_positions else s.angle_weight for i in range(d)])
    cache = _Cache(is_valid, margin)
    t0 = time.perf_counter()

    def fail(reason: str, planner: str = "none") -> SupportPath:
        if cache.error is not None:
            raise cache.error
        return SupportPath(False, start.reshape(1, d), np.zeros((0, d)), None, planner,
                           time.perf_counter() - t0, cache.evaluations, reason)  # fmt: skip

    if not cache.check(start):
        return fail("start pose is not valid")
    if not cache.check(goal):
        return fail("goal pose is not valid")
    if np.allclose(start, goal, atol=1e-12):
        states = np.array([start, goal])
        m = min(cache.margin_of(start), cache.margin_of(goal)) if margin is not None else None
        cost = 0.0 if margin is not None else None
        return SupportPath(True, states, states, cost, "trivial", time.perf_counter() - t0,
                           cache.evaluations, None, cost, m, m, rule="constant")  # fmt: skip
    out = _ompl_solve(start, goal, lower, upper, weights, cache, margin, seed, s)
    gc.collect()  # release the OMPL objects of this phase now (see the module docstring)
    if cache.error is not None:
        raise cache.error
    if out["waypoints"] is None:
        return fail(out["reason"], out["planner"])
    states = out["states"]
    bad = [i for i, x in enumerate(states) if not cache.check(x)]
    if cache.error is not None:
        raise cache.error
    if bad:
        return fail(f"dense state {bad[0]} of {len(states)} is not valid", out["planner"])
    min_margin = None
    if margin is not None:
        min_margin = min(cache.margin_of(x) for x in states)
    return SupportPath(
        success=True,
        waypoints=out["waypoints"],
        states=states,
        cost=out["cost"],
        planner=out["planner"],
        seconds=time.perf_counter() - t0,
        checks=cache.evaluations,
        reason=None,
        first_cost=out["first_cost"],
        first_min_margin=out["first_min_margin"],
        min_margin=min_margin,
        optimized=out["optimized"],
        optimizer_evaluations=out["optimizer_evaluations"],
        rule=out["rule"],
    )


def _ompl_solve(start, goal, lower, upper, weights, cache, margin, seed, s) -> dict:
    """BIT* (first solution, then the optimising pass), RRTConnect as fallback (docstring)."""
    quiet_ompl()
    ou.RNG.setSeed(int(seed) % (2**31 - 1) + 1)
    d = start.size
    space = ob.RealVectorStateSpace(d)
    bounds = ob.RealVectorBounds(d)
    for i in range(d):
        bounds.setLow(i, float(lower[i] * weights[i]))
        bounds.setHigh(i, float(upper[i] * weights[i]))
    space.setBounds(bounds)
    geometry = _Geometry(space, weights)
    lam = float(s.margin_weight) if margin is not None else 0.0

    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(lambda state: cache.check(geometry.to_x(geometry.to_u(state))))
    extent = float(space.getMaximumExtent())
    h = min(s.check_step, s.max_step, s.angle_weight * s.max_angle_step)
    si.setStateValidityCheckingResolution(min(1.0, max(1e-6, h / max(extent, 1e-9))))
    si.setup()
    a, b = space.allocState(), space.allocState()
    geometry.set_state(a, start)
    geometry.set_state(b, goal)
    if margin is not None:
        objective = MarginObjective(si, geometry, cache, lam)
    else:
        objective = ob.PathLengthOptimizationObjective(si)
    straight = float(si.distance(a, b))
    objective.setCostThreshold(ob.Cost(straight * (1.0 + lam * s.satisfied_gap) + 1e-12))
    deadline = time.perf_counter() + s.time_limit

    def budget(polls: int, evaluations: int) -> ob.PlannerTerminationCondition:
        count = {"polls": 0, "start": cache.evaluations}

        def stop() -> bool:
            count["polls"] += 1
            return (
                cache.error is not None
                or count["polls"] > polls
                or cache.evaluations - count["start"] >= evaluations
                or time.perf_counter() > deadline
            )

        return ob.PlannerTerminationCondition(stop)

    def waypoints_of(path) -> list:
        return [geometry.to_u(path.getState(i)) for i in range(path.getStateCount())]

    def dense_of(waypoints_u: list) -> np.ndarray:
        pts = [waypoints_u[0]]
        sa, sb = space.allocState(), space.allocState()
        for ua, ub in itertools.pairwise(waypoints_u):
            geometry.set_state(sa, geometry.to_x(ua))
            geometry.set_state(sb, geometry.to_x(ub))
            pts.extend(geometry.motion_points(sa, sb)[1:])
        return np.array([geometry.to_x(u) for u in pts])

    def cost_of(waypoints_u: list) -> float:
        total = 0.0
        sa, sb = space.allocState(), space.allocState()
        for ua, ub in itertools.pairwise(waypoints_u):
            geometry.set_state(sa, geometry.to_x(ua))
            geometry.set_state(sb, geometry.to_x(ub))
            total += _motion_cost(geometry.motion_points(sa, sb), geometry, cache, lam)
        return total

    def min_margin_of(dense: np.ndarray) -> float | None:
        return min(cache.margin_of(x) for x in dense) if margin is not None else None

    # 3. BIT*: the first solution
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(a, b)
    pdef.setOptimizationObjective(objective)
    planner = og.BITstar(si)
    planner.setSamplesPerBatch(int(s.samples_per_batch))
    planner.setStopOnSolnImprovement(True)
    planner.setProblemDefinition(pdef)
    planner.setup()
    planner.solve(budget(s.first_polls, s.first_evaluations))
    out = {"optimized": False, "optimizer_evaluations": 0, "reason": None, "rule": "off"}
    if pdef.hasExactSolution():
        first_u = waypoints_of(pdef.getSolutionPath())
        first_cost = cost_of(first_u)
        out["first_cost"] = first_cost if margin is not None else None
        out["first_min_margin"] = min_margin_of(dense_of(first_u))
        final_u = first_u
        evaluations = 0
        if margin is not None and s.optimize:
            # 4. the rule
            n_path = [cache.margin_of(x) for x in dense_of(first_u)]
            n_ends = min(cache.margin_of(start), cache.margin_of(goal))
            if objective.isSatisfied(ob.Cost(first_cost)):
                out["rule"] = "satisfied"
            elif max(n_path) - min(n_path) <= s.flat_tolerance:
                out["rule"] = "constant"
            elif min(n_path) < n_ends - s.dip_tolerance:
                out["rule"], evaluations = "dip", int(s.optimize_evaluations)
            else:
                out["rule"], evaluations = "polish", int(s.polish_evaluations)
        if evaluations > 0:
            # the optimising pass: the same BIT* continues from its graph
            n0 = cache.evaluations
            planner.setStopOnSolnImprovement(False)
            planner.solve(budget(s.optimize_polls, evaluations))
            out["optimized"] = True
            out["optimizer_evaluations"] = cache.evaluations - n0
            best_u = waypoints_of(pdef.getSolutionPath())
            if cost_of(best_u) < first_cost - 1e-12:
                final_u = best_u
        out["planner"] = "BITstar"
    else:
        # 5. fallback: RRTConnect + PathSimplifier with the margin objective
        planner.clear()
        pdef = ob.ProblemDefinition(si)
        pdef.setStartAndGoalStates(a, b)
        planner = og.RRTConnect(si)
        planner.setRange(max(4.0 * s.max_step, 0.05))
        planner.setProblemDefinition(pdef)
        planner.setup()
        status = planner.solve(budget(s.max_polls, 10**9))
        out["planner"] = "RRTConnect"
        if not pdef.hasExactSolution():
            planner.clear()
            out["waypoints"] = None
            out["reason"] = f"BIT* and RRTConnect found no path ({status})"
            return out
        path = pdef.getSolutionPath()
        if s.simplify:
            simplifier = og.PathSimplifier(si, pdef.getGoal(), objective)
            simplifier.reduceVertices(path)
            simplifier.partialShortcutPath(path)
            simplifier.collapseCloseVertices(path)
        final_u = waypoints_of(path)
        out["rule"] = "fallback"
        out["first_cost"] = None
        out["first_min_margin"] = None
    planner.clear()
    pdef.clearSolutionPaths()
    final_u[0], final_u[-1] = geometry.to_u(a), geometry.to_u(b)
    dense = dense_of(final_u)
    dense[0], dense[-1] = start, goal
    out["waypoints"] = np.array([geometry.to_x(u) for u in final_u])
    out["waypoints"][0], out["waypoints"][-1] = start, goal
    out["states"] = dense
    out["cost"] = cost_of(final_u) if margin is not None else None
    if out["first_cost"] is None and margin is not None:
        out["first_cost"] = out["cost"]
        out["first_min_margin"] = min_margin_of(dense)
    return out
