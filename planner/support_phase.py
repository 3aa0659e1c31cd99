"""OMPL planning of the continuous body motion within one support phase.

During a support phase the feet in contact stay on their footholds and only the base moves. The
base is a point ``x`` of one of two configuration spaces (world frame, metres and radians):

- ``space="pose"``: the base's full pose, ``x = (px, py, pz, qx, qy, qz, qw)`` (position and unit
  quaternion, exactly ``q[:7]`` of Pinocchio's free flyer), planned in R^3 x SO(3) through
  *exponential coordinates* about the phase's reference orientation R_ref (the slerp midpoint of
  the start and goal orientations): ``R = R_ref exp([r]x)``, r in R^3 the rotation vector, and
  OMPL's ``RealVectorStateSpace(6)`` over ``u = (p, w_a r)`` (``w_a = angle_weight`` metres per
  radian) with the box ``|r_i| <= |r_start|_inf + angle_margin``. The metric
  ``|u1 - u2| = sqrt(|dp|^2 + w_a^2 |r1 - r2|^2)`` is sound for rotations: on the straight
  start -> goal motion (``r_goal = -r_start``) linear interpolation of r *is* the geodesic
  (slerp) and ``|r1 - r2|`` its angle; elsewhere the rotation angle between two states is at most
  ``|r1 - r2|`` (SO(3) has non-negative curvature, so its exponential map does not stretch
  distances, Rauch's comparison theorem). Why not ``SE3StateSpace``: BIT*'s informed sampling of
  a custom objective is rejection sampling from the whole space, and a uniform rotation lies
  within a few degrees of the start-goal rotation with probability ~1e-5, so its optimising pass
  spends minutes drawing samples; the bounded box keeps every sample near the motion.
- ``space="vector"``: a small real vector space such as ``(x, y, z, yaw)``, planned in OMPL's
  ``RealVectorStateSpace`` over scaled coordinates (below); kept for callers with few angles.

A base pose is *valid* when the caller's ``is_valid(x)`` says so (for the planner: every contact
leg reaches its foothold within its joint limits, no collision, the exact optimal margin of the
contact forces at least the threshold, joint torques within limits; see :mod:`planner.search`).

Every phase is planned by OMPL (deterministic for a given seed; no hand-written straight-line
shortcut):

1. The validity checking resolution: in the scaled coordinates u (weights ``w``: 1 for
   positions, ``angle_weight`` metres per radian for angles; Euclidean
   ``|u1 - u2| = sqrt(|dp|^2 + angle_weight^2 |dtheta|^2)``) the resolution is
   ``h = min(check_step, max_step, angle_weight * max_angle_step)`` (set before ``setup()``) and
   OMPL's motion validator checks ``u1 + (j / n) (u2 - u1)``, ``n = ceil(|u2 - u1| / h)``: at most
   ``max_step`` apart in position and ``max_angle_step`` in each angle (``"vector"``) or in rotation
   angle (``"pose"``, by the bound above).
2. The *margin-aware objective* :class:`MarginObjective` (an ``OptimizationObjective`` subclass;
   in these Python bindings a ``StateCostIntegralObjective`` subclass's ``stateCost`` is never
   called, so the integral lives in ``motionCost``):

       c(u1 -> u2) = integral_0^L (1 + lambda (1 - N(s))) ds
                   ~ sum_{j<n} (L / n) (1 + lambda (1 - (N_j + N_{j+1}) / 2))      (trapezoid)

   L = d(x1, x2) (the space's metric, metres), N_j = clip(margin(x_j), 0, 1) the min margin
   (Eq. 24 at the optimal opening) of the stance at the *validator's own states* x_j (so every
   cost sample is a stance the validity check evaluates anyway: one evaluation serves both).
   Because N <= 1 the integrand is >= 1 and the path length is an admissible heuristic
   (``motionCostHeuristic``).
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
   states OMPL checked: consecutive states differ by at most ``max_step`` in position and
   ``max_angle_step`` in rotation angle (each angle, for ``"vector"``), and every dense state is
   checked again with ``is_valid`` (from the memo: no new stance evaluation).

Termination is by counts only (termination-condition polls, new stance evaluations) and OMPL's
random number generator is seeded (``ompl.util.RNG.setSeed``) before every phase, so a seed gives
the same path on a fast or a busy machine. The wall clock (``time_limit``) is a backstop: when it
is reached the phase stops and fails with ``backstop = True`` (the search then stops as a whole
rather than continue with a different path; it never changes a successful result). All OMPL
objects live inside :func:`plan_support_phase` and are released before it returns (then
``gc.collect(1)``: the young generations, where the phase's objects are; a full collection
traverses every live object of the process and, once per phase, made a long search quadratic:
30% of a stairs plan), so nanobind has nothing to report as leaked at interpreter exit; a search
of many phases collects fully once at its end (:func:`planner.search.plan_scenario`).
"""

from __future__ import annotations

import gc
import itertools
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from planner.errors import SupportPhaseError

__all__ = [
    "SPACES",
    "MarginObjective",
    "PhaseSettings",
    "SupportPath",
    "SupportPhaseError",
    "densify",
    "plan_support_phase",
    "quiet_ompl",
    "rotation_angle",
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
        angle_margin: ``"pose"``: how far (rad) the rotation vector may leave the start-goal
            rotation in each component (the box OMPL samples in).
        check_step: distance between validity checks along an OMPL motion (scaled m); the
            resolution used is ``min(check_step, max_step, angle_weight * max_angle_step)``.
        time_limit: wall-clock backstop of the whole phase (s); reaching it fails the phase with
            ``backstop = True``. Never the way a phase normally ends: that is by counts.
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
    angle_margin: float = 0.3
    check_step: float = 0.02
    time_limit: float = 300.0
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
        backstop: the phase failed because its wall-clock backstop ``time_limit`` was reached
            (not because of its count budget).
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
    backstop: bool = False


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


def _raise(cache: _Cache) -> None:
    """Re-raise the error a callback stored, taking it off the memo first: the traceback holds
    the callback frames and they hold the memo, a reference cycle that would keep this phase's
    OMPL objects alive until a later garbage collection (nanobind reports them at exit)."""
    error, cache.error = cache.error, None
    raise error


class _Geometry:
    """The configuration space of a phase: the OMPL state space, the conversion between OMPL
    states and the caller's coordinates x, the metric and the validator's discretisation, shared
    by the objective, the path costs and the dense interpolation (so they all see the same
    states). Subclasses: :class:`_VectorGeometry`, :class:`_PoseGeometry`."""

    space: Any
    d: int

    def to_x(self, state) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def set_state(self, state, x: np.ndarray) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def distance(self, s1, s2) -> float:
        return float(self.space.distance(s1, s2))

    def motion_points(self, s1, s2) -> np.ndarray:
        """The states OMPL's DiscreteMotionValidator checks on s1 -> s2 (caller coordinates,
        endpoints included): ``interpolate(s1, s2, j / n)``, j = 0..n,
        n = validSegmentCount(s1, s2)."""
        n = max(1, int(self.space.validSegmentCount(s1, s2)))
        points = [self.to_x(s1)]
        tmp = self.space.allocState()
        for j in range(1, n):
            self.space.interpolate(s1, s2, float(j) / float(n), tmp)
            points.append(self.to_x(tmp))
        points.append(self.to_x(s2))
        return np.array(points)


class _VectorGeometry(_Geometry):
    """``RealVectorStateSpace(d)`` over the scaled coordinates ``u = w * x``."""

    def __init__(self, lower, upper, weights: np.ndarray, s: PhaseSettings) -> None:
        self.d = d = weights.size
        self.weights = weights
        self.space = ob.RealVectorStateSpace(d)
        bounds = ob.RealVectorBounds(d)
        for i in range(d):
            bounds.setLow(i, float(lower[i] * weights[i]))
            bounds.setHigh(i, float(upper[i] * weights[i]))
        self.space.setBounds(bounds)
        self.resolution = min(s.check_step, s.max_step, s.angle_weight * s.max_angle_step)

    def configure(self, si) -> None:
        """Set the validity checking resolution (before ``si.setup()``)."""
        extent = float(self.space.getMaximumExtent())
        si.setStateValidityCheckingResolution(
            min(1.0 - 1e-9, max(1e-6, self.resolution / max(extent, 1e-9)))
        )

    def to_x(self, state) -> np.ndarray:
        return np.array([state[i] for i in range(self.weights.size)]) / self.weights

    def set_state(self, state, x: np.ndarray) -> None:
        for i in range(self.weights.size):
            state[i] = float(x[i] * self.weights[i])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def _quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector r (rad, |r| <= pi) of a unit quaternion (x, y, z, w): q = exp(r / 2)."""
    q = q if q[3] >= 0.0 else -q
    v = q[:3]
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return 2.0 * v  # first order
    return (2.0 * math.atan2(s, float(q[3])) / s) * v


def _quat_exp(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of the rotation vector r."""
    angle = float(np.linalg.norm(r))
    if angle < 1e-12:
        q = np.array([0.5 * r[0], 0.5 * r[1], 0.5 * r[2], 1.0])
        return q / np.linalg.norm(q)
    return np.array([*(math.sin(0.5 * angle) / angle * np.asarray(r)), math.cos(0.5 * angle)])


class _PoseGeometry(_VectorGeometry):
    """The base pose in exponential coordinates about the phase's mid orientation (module
    docstring): ``u = (p, w_a r)``, ``R = R_ref exp([r]x)``; x = (position, quaternion)."""

    d = 7

    def __init__(self, start, goal, lower, upper, s: PhaseSettings) -> None:
        qs, qg = np.asarray(start[3:7], dtype=float), np.asarray(goal[3:7], dtype=float)
        if float(qs @ qg) < 0.0:
            qg = -qg
        mid = qs + qg
        self.reference = mid / np.linalg.norm(mid)  # the slerp midpoint of start and goal
        self.conjugate = self.reference * np.array([-1.0, -1.0, -1.0, 1.0])
        half = float(np.max(np.abs(self.log(start))))
        rho = min(math.pi, half + float(s.angle_margin))
        low = np.concatenate([np.asarray(lower, dtype=float), np.full(3, -rho)])
        high = np.concatenate([np.asarray(upper, dtype=float), np.full(3, rho)])
        weights = np.array([1.0, 1.0, 1.0, s.angle_weight, s.angle_weight, s.angle_weight])
        super().__init__(low, high, weights, s)
        self.d = 7

    def log(self, x: np.ndarray) -> np.ndarray:
        """Rotation vector of x's orientation relative to the reference."""
        return _quat_log(_quat_mul(self.conjugate, np.asarray(x[3:7], dtype=float)))

    def to_x(self, state) -> np.ndarray:
        u = np.array([state[i] for i in range(6)]) / self.weights
        q = _quat_mul(self.reference, _quat_exp(u[3:]))
        q = q / np.linalg.norm(q)
        return np.concatenate([u[:3], q])

    def set_state(self, state, x: np.ndarray) -> None:
        u = np.concatenate([np.asarray(x[:3], dtype=float), self.log(x)]) * self.weights
        for i in range(6):
            state[i] = float(u[i])


def rotation_angle(q1: Sequence[float], q2: Sequence[float]) -> float:
    """Rotation angle (rad) between two unit quaternions (x, y, z, w): ``2 acos |<q1, q2>|``."""
    dot = abs(float(np.dot(np.asarray(q1, dtype=float), np.asarray(q2, dtype=float))))
    return 2.0 * math.acos(min(1.0, dot))


def _motion_cost(points: np.ndarray, length: float, cache: _Cache, lam: float) -> float:
    """Trapezoid of ``1 + lambda (1 - N)`` over the validator's states of one motion of
    length ``length`` (the space's metric; the states are evenly spaced in it)."""
    n = len(points) - 1
    if n <= 0 or length == 0.0:
        return 0.0
    deficits = [1.0 - cache.margin_of(x) for x in points]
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
        length = self._geometry.distance(s1, s2)
        return ob.Cost(_motion_cost(points, length, self._cache, self._lam))

    def motionCostHeuristic(self, s1, s2):
        return ob.Cost(float(self._si.distance(s1, s2)))


SPACES: tuple[str, ...] = ("vector", "pose")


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
    space: str = "vector",
) -> SupportPath:
    """Plan a valid base motion from ``start`` to ``goal`` with OMPL (module docstring).

    Args:
        start, goal: base coordinates. ``space="pose"``: (7,) position and unit quaternion
            (x, y, z, w); ``space="vector"``: (d,), e.g. (x, y, z, yaw), the first
            ``n_positions`` positions (m), the rest angles (rad).
        is_valid: ``is_valid(x) -> bool`` for base coordinates x.
        lower, upper: bounds of the search box containing start and goal: (3,) positions for
            ``"pose"`` (the rotation is unbounded), (d,) for ``"vector"``.
        margin: ``margin(x) -> N`` (min margin at x, clipped to [0, 1]) for the margin-aware
            cost; ``None``: BIT* minimises path length and no optimising pass is run.
        seed: OMPL RNG seed (set before the phase).
        settings: :class:`PhaseSettings`.
        space: ``"pose"`` (SE(3)) or ``"vector"``.

    Returns:
        :class:`SupportPath`. A failure is a result (``success = False`` with a reason); errors
        raised by ``is_valid`` / ``margin`` propagate after OMPL has returned.
    """
    s = settings or PhaseSettings()
    if space not in SPACES:
        raise SupportPhaseError(f"space must be one of {', '.join(SPACES)}; got {space!r}")
    start = np.asarray(start, dtype=float).ravel()
    goal = np.asarray(goal, dtype=float).ravel()
    lower = np.asarray(lower, dtype=float).ravel()
    upper = np.asarray(upper, dtype=float).ravel()
    d = start.size
    box = 3 if space == "pose" else d
    if space == "pose":
        if not (start.shape == goal.shape == (7,)) or lower.shape != (3,) or upper.shape != (3,):
            raise SupportPhaseError(
                "pose space: start and goal must be (7,) position + quaternion and lower, "
                f"upper (3,) positions, got {start.shape}, {goal.shape}, {lower.shape}, "
                f"{upper.shape}"
            )
        for name, x in (("start", start), ("goal", goal)):
            norm = float(np.linalg.norm(x[3:]))
            if not math.isfinite(norm) or abs(norm - 1.0) > 1e-6:
                raise SupportPhaseError(
                    f"{name} quaternion {x[3:].tolist()} must have unit length, got {norm:.6g}"
                )
    elif not (goal.shape == lower.shape == upper.shape == (d,)) or d < 1:
        raise SupportPhaseError(
            f"start, goal, lower and upper must have the same size d >= 1, got {start.shape}, "
            f"{goal.shape}, {lower.shape}, {upper.shape}"
        )
    if np.any(upper <= lower):
        raise SupportPhaseError(f"bounds must have lower < upper, got {lower} and {upper}")
    for name, x in (("start", start), ("goal", goal)):
        if np.any(x[:box] < lower - 1e-12) or np.any(x[:box] > upper + 1e-12):
            raise SupportPhaseError(f"{name} {x.tolist()} is outside the bounds")
    cache = _Cache(is_valid, margin)
    t0 = time.perf_counter()

    def fail(reason: str, planner: str = "none", backstop: bool = False) -> SupportPath:
        if cache.error is not None:
            _raise(cache)
        return SupportPath(False, start.reshape(1, d), np.zeros((0, d)), None, planner,
                           time.perf_counter() - t0, cache.evaluations, reason,
                           backstop=backstop)  # fmt: skip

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
    if space == "pose":
        geometry: _Geometry = _PoseGeometry(start, goal, lower, upper, s)
    else:
        weights = np.array([1.0 if i < n_positions else s.angle_weight for i in range(d)])
        geometry = _VectorGeometry(lower, upper, weights, s)
    out = _ompl_solve(start, goal, geometry, cache, margin, seed, s)
    gc.collect(1)  # release the OMPL objects of this phase now (see the module docstring)
    if cache.error is not None:
        _raise(cache)
    if out["waypoints"] is None:
        return fail(out["reason"], out["planner"], out.get("backstop", False))
    states = out["states"]
    bad = [i for i, x in enumerate(states) if not cache.check(x)]
    if cache.error is not None:
        _raise(cache)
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


def _ompl_solve(start, goal, geometry: _Geometry, cache, margin, seed, s) -> dict:
    """BIT* (first solution, then the optimising pass), RRTConnect as fallback (docstring)."""
    quiet_ompl()
    ou.RNG.setSeed(int(seed) % (2**31 - 1) + 1)
    space = geometry.space
    lam = float(s.margin_weight) if margin is not None else 0.0

    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(lambda state: cache.check(geometry.to_x(state)))
    geometry.configure(si)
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
    clock = {"backstop": False}

    def budget(polls: int, evaluations: int) -> ob.PlannerTerminationCondition:
        count = {"polls": 0, "start": cache.evaluations}

        def stop() -> bool:
            count["polls"] += 1
            if time.perf_counter() > deadline:
                clock["backstop"] = True
            return (
                cache.error is not None
                or clock["backstop"]
                or count["polls"] > polls
                or cache.evaluations - count["start"] >= evaluations
            )

        return ob.PlannerTerminationCondition(stop)

    def states_of(path) -> list:
        return [geometry.to_x(path.getState(i)) for i in range(path.getStateCount())]

    def pairs_of(waypoints: list):
        sa, sb = space.allocState(), space.allocState()
        for xa, xb in itertools.pairwise(waypoints):
            geometry.set_state(sa, xa)
            geometry.set_state(sb, xb)
            yield sa, sb

    def dense_of(waypoints: list) -> np.ndarray:
        pts = [np.asarray(waypoints[0], dtype=float)]
        for sa, sb in pairs_of(waypoints):
            pts.extend(geometry.motion_points(sa, sb)[1:])
        return np.array(pts)

    def cost_of(waypoints: list) -> float:
        return sum(
            _motion_cost(geometry.motion_points(sa, sb), geometry.distance(sa, sb), cache, lam)
            for sa, sb in pairs_of(waypoints)
        )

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
    if pdef.hasExactSolution() and not clock["backstop"]:
        first = states_of(pdef.getSolutionPath())
        first_cost = cost_of(first)
        out["first_cost"] = first_cost if margin is not None else None
        out["first_min_margin"] = min_margin_of(dense_of(first))
        final = first
        evaluations = 0
        if margin is not None and s.optimize:
            # 4. the rule
            n_path = [cache.margin_of(x) for x in dense_of(first)]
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
            if clock["backstop"]:
                planner.clear()
                return {"waypoints": None, "planner": "BITstar", "backstop": True,
                        "reason": f"wall-clock backstop {s.time_limit:g} s reached"}  # fmt: skip
            out["optimized"] = True
            out["optimizer_evaluations"] = cache.evaluations - n0
            best = states_of(pdef.getSolutionPath())
            if cost_of(best) < first_cost - 1e-12:
                final = best
        out["planner"] = "BITstar"
    elif clock["backstop"]:
        planner.clear()
        return {"waypoints": None, "planner": "BITstar", "backstop": True,
                "reason": f"wall-clock backstop {s.time_limit:g} s reached"}  # fmt: skip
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
        if clock["backstop"]:
            planner.clear()
            return {"waypoints": None, "planner": "RRTConnect", "backstop": True,
                    "reason": f"wall-clock backstop {s.time_limit:g} s reached"}  # fmt: skip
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
        final = states_of(path)
        out["rule"] = "fallback"
        out["first_cost"] = None
        out["first_min_margin"] = None
    planner.clear()
    pdef.clearSolutionPaths()
    final[0], final[-1] = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    dense = dense_of(final)
    dense[0], dense[-1] = start, goal
    out["waypoints"] = np.array(final)
    out["states"] = dense
    out["cost"] = cost_of(final) if margin is not None else None
    if out["first_cost"] is None and margin is not None:
        out["first_cost"] = out["cost"]
        out["first_min_margin"] = min_margin_of(dense)
    return out
