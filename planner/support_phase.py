"""OMPL planning of the continuous body motion within one support phase.

During a support phase the feet in contact stay on their footholds and only the base moves. The
base is a point ``x`` of a small real vector space, ``(x, y, z, yaw)`` or
``(x, y, z, roll, pitch, yaw)`` (world frame, metres and radians), and a base pose is *valid* when
the caller's ``is_valid(x)`` says so (for the planner: every contact leg reaches its foothold
within its joint limits, no collision, the exact optimal margin of the contact forces at least
the threshold, joint torques within limits; see :mod:`planner.search`).

Method (deterministic for a given seed):

1. OMPL's ``RealVectorStateSpace`` over the *scaled* coordinates ``u = w * x`` (weights ``w``: 1
   for positions, ``angle_weight`` metres per radian for angles), so that OMPL's Euclidean distance
   is ``|u1 - u2| = sqrt(|dp|^2 + angle_weight^2 |dtheta|^2)``. Validity checking resolution: one
   check every ``check_step`` (scaled metres) along each motion, set before ``setup()``.
2. If the straight motion start -> goal is valid (``SpaceInformation.checkMotion``) it is the
   path; otherwise RRTConnect (``ompl.util.RNG.setSeed(seed)``; terminated after a number of
   termination-condition polls and a wall-clock limit, whichever comes first) finds one, and
   OMPL's ``PathSimplifier`` shortens it.
3. Optionally (``optimize_iterations > 0``) BIT* refines the path with the *margin-aware
   objective* :class:`MarginObjective`: the cost of a motion is

       c(x1 -> x2) = integral_0^L (1 + lambda / (N(x(s)) + eps)) ds

   (L = motion length in the scaled metric, N(x) = the min margin of the stance at x, sampled at
   ``cost_samples`` midpoints), i.e. length plus a penalty growing as the margin shrinks. It is
   implemented in ``motionCost`` of an ``OptimizationObjective`` subclass: in these Python
   bindings a ``StateCostIntegralObjective`` subclass's ``stateCost`` is never called.
4. The path is interpolated densely so that consecutive states differ by at most ``max_step``
   in position and ``max_angle_step`` in each angle, and every dense state is checked with
   ``is_valid`` (the plan's "base moves at most 2 cm between consecutive states").

All OMPL objects live inside :func:`plan_support_phase` and are released before it returns
(nothing outlives the call, so nanobind has nothing to report as leaked at interpreter exit).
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

from planner.errors import PlannerError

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


class SupportPhaseError(PlannerError, ValueError):
    """Bad input to :func:`plan_support_phase` (dimensions, bounds, start/goal outside)."""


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
    """Settings of :func:`plan_support_phase`.

    Attributes:
        max_step: largest base translation between consecutive dense states (m).
        max_angle_step: largest change of each base angle between dense states (rad).
        angle_weight: metres per radian in OMPL's distance.
        check_step: distance between validity checks along an OMPL motion (scaled m).
        time_limit: wall-clock limit of RRTConnect (s).
        max_polls: termination-condition polls before RRTConnect gives up (determinism: the
            planner stops on this count before the wall clock on an ordinary machine).
        simplify: shorten the RRTConnect path with OMPL's PathSimplifier.
        optimize_iterations: BIT* termination polls with :class:`MarginObjective` (0: off).
        cost_samples: margin samples per motion in the objective.
        margin_weight: lambda of the objective (scaled m per unit of 1/(N + eps)).
        margin_eps: eps of the objective.
    """

    max_step: float = 0.02
    max_angle_step: float = 0.05
    angle_weight: float = 0.3
    check_step: float = 0.02
    time_limit: float = 5.0
    max_polls: int = 4000
    simplify: bool = True
    optimize_iterations: int = 0
    cost_samples: int = 3
    margin_weight: float = 0.05
    margin_eps: float = 0.05


@dataclass(frozen=True)
class SupportPath:
    """The result of :func:`plan_support_phase`.

    Attributes:
        success: a valid path was found and every dense state is valid.
        waypoints: the OMPL path (W, d), unscaled coordinates; start first, goal last.
        states: the dense path (N, d), start and goal included (empty on failure).
        cost: margin-aware cost of the path (``None`` without a margin function).
        planner: ``"direct"`` (straight motion valid), ``"RRTConnect"`` or
            ``"RRTConnect+BITstar"``.
        seconds: wall-clock time.
        checks: number of distinct ``is_valid`` evaluations.
        reason: why it failed (``None`` on success).
    """

    success: bool
    waypoints: np.ndarray
    states: np.ndarray
    cost: float | None
    planner: str
    seconds: float
    checks: int
    reason: str | None = None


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
    many times by OMPL's motion checks, the simplifier, the objective and the dense check)."""

    def __init__(self, is_valid: Callable, margin: Callable | None) -> None:
        self.is_valid = is_valid
        self.margin = margin
        self.valid: dict[tuple, bool] = {}
        self.margins: dict[tuple, float] = {}
        self.error: BaseException | None = None

    @staticmethod
    def key(x: np.ndarray) -> tuple:
        return tuple(np.round(np.asarray(x, dtype=float), 10).tolist())

    def check(self, x: np.ndarray) -> bool:
        key = self.key(x)
        hit = self.valid.get(key)
        if hit is None:
            if self.error is not None:
                return False
            try:
                hit = bool(self.is_valid(np.asarray(x, dtype=float)))
            except BaseException as e:  # re-raised after OMPL returns: never raise into C++
                self.error = e
                return False
            self.valid[key] = hit
        return hit

    def margin_of(self, x: np.ndarray) -> float:
        key = self.key(x)
        hit = self.margins.get(key)
        if hit is None:
            if self.error is not None or self.margin is None:
                return 0.0
            try:
                hit = float(self.margin(np.asarray(x, dtype=float)))
            except BaseException as e:
                self.error = e
                return 0.0
            if not math.isfinite(hit):
                hit = 0.0
            self.margins[key] = hit
        return hit


def _path_cost(cache: _Cache, states: np.ndarray, weights: np.ndarray, s: PhaseSettings) -> float:
    """Margin-aware cost of a polyline (the objective's integral, midpoint rule per segment)."""
    total = 0.0
    for a, b in itertools.pairwise(states):
        length = float(np.linalg.norm((b - a) * weights))
        for j in range(s.cost_samples):
            t = (j + 0.5) / s.cost_samples
            m = max(cache.margin_of(a + t * (b - a)), 0.0)
            total += length / s.cost_samples * (1.0 + s.margin_weight / (m + s.margin_eps))
    return total


class MarginObjective(ob.OptimizationObjective):
    """Path length plus a penalty on low margins (module docstring, step 3).

    ``motionCost(s1, s2) = sum_j L / n (1 + lambda / (N(x_j) + eps))``, L the scaled length of the
    straight motion and x_j its n midpoints; ``stateCost`` is not used (in these bindings a
    ``StateCostIntegralObjective`` subclass's ``stateCost`` is never called).
    """

    def __init__(self, si, to_x: Callable, cache: _Cache, settings: PhaseSettings) -> None:
        super().__init__(si)
        self._si = si
        self._to_x = to_x
        self._cache = cache
        self._settings = settings

    def stateCost(self, state):
        return ob.Cost(0.0)

    def motionCost(self, s1, s2):
        a, b = self._to_x(s1), self._to_x(s2)
        length = float(self._si.distance(s1, s2))
        n = self._settings.cost_samples
        total = 0.0
        for j in range(n):
            t = (j + 0.5) / n
            m = max(self._cache.margin_of(a + t * (b - a)), 0.0)
            total += (
                length / n * (1.0 + self._settings.margin_weight / (m + self._settings.margin_eps))
            )
        return ob.Cost(total)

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
        margin: ``margin(x) -> N`` (min margin at x) for the margin-aware cost; ``None``: the
            cost is not computed and no optimisation is run.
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

    def result(ok: bool, waypoints, planner: str, reason: str | None) -> SupportPath:
        if cache.error is not None:
            raise cache.error
        waypoints = np.asarray(waypoints, dtype=float).reshape(-1, d)
        states = np.zeros((0, d))
        cost = None
        if ok:
            states = densify(waypoints, s.max_step, s.max_angle_step, n_positions)
            bad = [i for i, x in enumerate(states) if not cache.check(x)]
            if cache.error is not None:
                raise cache.error
            if bad:
                ok, reason = False, f"dense state {bad[0]} of {len(states)} is not valid"
                states = np.zeros((0, d))
            elif margin is not None:
                cost = _path_cost(cache, states, weights, s)
        return SupportPath(
            success=ok,
            waypoints=waypoints,
            states=states,
            cost=cost,
            planner=planner,
            seconds=time.perf_counter() - t0,
            checks=len(cache.valid),
            reason=reason,
        )

    if not cache.check(start):
        return result(False, [start], "none", "start pose is not valid")
    if not cache.check(goal):
        return result(False, [start], "none", "goal pose is not valid")
    if np.allclose(start, goal, atol=1e-12):
        return result(True, [start, goal], "direct", None)
    waypoints, planner_name, reason = _ompl_solve(
        start, goal, lower, upper, weights, cache, margin, seed, s
    )
    gc.collect()  # release the OMPL objects of this phase now (see the module docstring)
    return result(
        waypoints is not None, start if waypoints is None else waypoints, planner_name, reason
    )


def _ompl_solve(start, goal, lower, upper, weights, cache, margin, seed, s):
    """RRTConnect, simplification, optional BIT* refinement: (waypoints or None, name, reason)."""
    quiet_ompl()
    ou.RNG.setSeed(int(seed) % (2**31 - 1) + 1)
    d = start.size
    space = ob.RealVectorStateSpace(d)
    bounds = ob.RealVectorBounds(d)
    for i in range(d):
        bounds.setLow(i, float(lower[i] * weights[i]))
        bounds.setHigh(i, float(upper[i] * weights[i]))
    space.setBounds(bounds)

    def to_x(state) -> np.ndarray:
        return np.array([state[i] for i in range(d)]) / weights

    def set_state(state, x) -> None:
        for i in range(d):
            state[i] = float(x[i] * weights[i])

    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(lambda state: cache.check(to_x(state)))
    extent = float(space.getMaximumExtent())
    si.setStateValidityCheckingResolution(min(1.0, max(1e-4, s.check_step / max(extent, 1e-9))))
    si.setup()
    a, b = space.allocState(), space.allocState()
    set_state(a, start)
    set_state(b, goal)
    if si.checkMotion(a, b):
        return np.array([start, goal]), "direct", None
    if cache.error is not None:
        return None, "direct", "validity error"
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(a, b)
    planner = og.RRTConnect(si)
    planner.setRange(max(4.0 * s.max_step, 0.05))
    planner.setProblemDefinition(pdef)
    planner.setup()
    deadline = time.perf_counter() + s.time_limit
    polls = {"n": 0}

    def stop() -> bool:
        polls["n"] += 1
        return cache.error is not None or polls["n"] > s.max_polls or time.perf_counter() > deadline

    status = planner.solve(ob.PlannerTerminationCondition(stop))
    name = "RRTConnect"
    if not pdef.hasExactSolution():
        planner.clear()
        return None, name, f"RRTConnect found no path ({status}, {polls['n']} polls)"
    path = pdef.getSolutionPath()
    if s.simplify:
        simplifier = og.PathSimplifier(si)
        simplifier.reduceVertices(path)
        simplifier.collapseCloseVertices(path)
    waypoints = np.array([to_x(path.getState(i)) for i in range(path.getStateCount())])
    planner.clear()
    if s.optimize_iterations > 0 and margin is not None:
        refined = _refine(si, a, b, to_x, cache, s)
        if refined is not None:
            weights_ = weights
            if _path_cost(cache, refined, weights_, s) < _path_cost(cache, waypoints, weights_, s):
                waypoints, name = refined, "RRTConnect+BITstar"
    waypoints[0], waypoints[-1] = start, goal
    return waypoints, name, None


def _refine(si, a, b, to_x, cache, s):
    """BIT* with the margin-aware objective for ``optimize_iterations`` polls; waypoints | None."""
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(a, b)
    objective = MarginObjective(si, to_x, cache, s)
    pdef.setOptimizationObjective(objective)
    planner = og.BITstar(si)
    planner.setProblemDefinition(pdef)
    planner.setup()
    polls = {"n": 0}

    def stop() -> bool:
        polls["n"] += 1
        return cache.error is not None or polls["n"] > s.optimize_iterations

    planner.solve(ob.PlannerTerminationCondition(stop))
    out = None
    if pdef.hasExactSolution():
        path = pdef.getSolutionPath()
        out = np.array([to_x(path.getState(i)) for i in range(path.getStateCount())])
    planner.clear()
    pdef.clearSolutionPaths()
    return out
