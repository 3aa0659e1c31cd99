"""The stance-sequence search: from a scenario's start stance to its goal, one foot at a time.

Design (see the README section "planner: stanceplan plan")::

    stance graph (best-first)                     one edge = one step of leg L to foothold h
    ------------------------------                ------------------------------------------------
    node  = 4 footholds + base pose B + q         support  4 contacts, base A -> B   (OMPL, dense)
    edge  = one foot moved (gait order)           lift     3 contacts at B            (4 -> 3)
    f     = g + w_h * h                           swing    3 contacts at B, foot up-over-down (IK)
    g     = sum (1 + w_m (1 - min margin))        place    4 contacts at B            (3 -> 4)
    h     = 4 |B - goal| / step + sum_legs (|foot - nominal at goal| - arrival step)+ / step

Children are generated lazily, best first: a popped node yields its next child and goes back on
the heap with its priority raised by ``sibling_penalty`` (so a failing branch falls back to the
siblings of its nodes without generating every child up front).

Expansion of a node (feet F, base A), leg L next in the gait (LH, LF, RH, RF for quadrupeds, else
the robot's leg order; the other legs are tried when L gives no child):

1. *Target*: the base reference ``r = A + clip(goal - A, step_length)``; L's target foothold is
   its nominal foothold at r (its start foothold in the start base frame, carried by r).
2. *Candidates*: sampled footholds (``scenarios.sample_footholds``, grid ``foothold_spacing``)
   within reach of the target, at most ``step_length`` from L's current foothold, sorted by
   distance to the target.
3. *Lift pose* B per candidate h: ``B = m' + o_0 + beta (I - n n^T)(c_3 - m')`` with m' the mean of
   the feet after the step, o_0 the start offset base - mean feet, c_3 the centroid of the three
   support feet and n their mean normal: the body leans toward the support triangle by beta.
4. *Pre-score* (stance evaluator, exact optimal margin of the three-contact lift stance at B,
   the cheap test): candidates are taken nearest-first until ``prescore_pool`` have a valid lift
   (per candidate the smallest lean beta reaching ``good_margin``, else the best), then ranked by
   lift margin; the best ``children`` that also stand with the 4 old and the 4 new contacts at B
   become children.
5. *OMPL support phase* A -> B with the 4 old contacts (:mod:`planner.support_phase`): BIT* with
   the margin-aware objective (motionCost = integral of 1 + lambda (1 - margin) ds at the 2 cm
   validity checks), its optimising pass where the rule says it can help, RRTConnect +
   PathSimplifier as fallback; the dense states are OMPL's checked states (<= 2 cm apart). The
   optimiser's gain over the plan's phases is reported in ``summary["optimizer"]``.
6. *Swing*: the foot goes up along its normal, over, and down onto h (IK of the swing leg; each
   intermediate state a 3-contact stance evaluated with collisions); a higher clearance is tried
   when the first collides.

A node whose base is within ``step_length`` of the goal also tries a final support phase onto the
goal position; the search stops when the base is within the goal tolerance. Every state is in
static equilibrium with exact optimal margin >= the scenario's threshold, legs reachable within
joint and torque limits, collision-free (the stance evaluator's verdict). Deterministic for a
seed: candidates are ordered deterministically, ties broken by insertion order and every OMPL call
seeded from (seed, call index). On time-out the best node's partial plan is returned with how far
it got.
"""

from __future__ import annotations

import collections
import heapq
import itertools
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from forcedist.errors import StanceplanError
from planner.errors import PlannerError
from planner.plan import Plan, PlanState
from planner.support_phase import PhaseSettings, plan_support_phase

__all__ = [
    "SearchProgress",
    "SearchResult",
    "SearchSettings",
    "plan_scenario",
]

logger = logging.getLogger(__name__)

QUADRUPED_GAIT = ("LH", "LF", "RH", "RF")


@dataclass(frozen=True)
class SearchSettings:
    """Settings of :func:`plan_scenario` (``None``: the scenario's value).

    Attributes:
        time_limit: wall-clock limit (s).
        seed: seed of every OMPL call.
        step_length: largest foot displacement of one step (m).
        gait: leg order of the steps.
        candidates: candidate footholds considered per step (nearest the target first).
        step_fractions: the target foothold is approached by these fractions of the full step,
            ``candidates / len(step_fractions)`` candidates nearest each.
        probe_height, edge_clearance, edge_radius: which footholds are candidates (flat and
            free around the foot, see ``_Search._edge_clearance``).
        prescore_pool: candidates whose lift stance is valid kept for ranking.
        good_margin: a lift margin this high stops leaning the body further.
        betas: body lean fractions toward the support triangle tried per candidate.
        children: children generated per node at most (lazily, best first).
        sibling_penalty: added to a node's priority each time one of its children is made.
        clearances: swing clearances tried (m).
        swing_states: intermediate swing states.
        margin_weight: w_m in the edge cost.
        heuristic_weight: w_h (> 1: greedier).
        max_expansions: node expansions before giving up.
        arrival: the final support phase onto the goal is tried once every foot is within
            ``arrival * step_length`` of its nominal foothold at the goal (the robot arrives
            standing, not stretched).
        phase: OMPL support-phase settings.
    """

    time_limit: float | None = None
    seed: int | None = None
    step_length: float | None = None
    gait: tuple[str, ...] | None = None
    candidates: int = 12
    step_fractions: tuple[float, ...] = (1.0, 0.65, 0.35)
    probe_height: float = 0.05
    edge_clearance: float = 0.05
    edge_radius: float = 0.025
    prescore_pool: int = 4
    good_margin: float = 0.5
    betas: tuple[float, ...] = (0.45, 0.7, 0.95)
    children: int = 3
    sibling_penalty: float = 1.0
    clearances: tuple[float, ...] = (0.04, 0.07)
    swing_states: int = 7
    margin_weight: float = 0.5
    heuristic_weight: float = 3.0
    max_expansions: int = 400
    arrival: float = 0.5
    phase: PhaseSettings = field(default_factory=PhaseSettings)


@dataclass(frozen=True)
class SearchProgress:
    """Progress report: expansions, stances found, best distance to the goal (m), elapsed (s)."""

    expansions: int
    stances: int
    best_distance: float
    start_distance: float
    elapsed: float
    time_limit: float


@dataclass(frozen=True)
class SearchResult:
    """The outcome of :func:`plan_scenario`.

    Attributes:
        plan: the plan (the partial plan of the best node when ``success`` is False).
        success: the last base is within the goal tolerance.
        message: one line: what was found, or how far it got and why it stopped.
        stances: stances (nodes) created.
        expansions: nodes expanded.
        seconds: planning time.
        distance_to_goal: last base of ``plan`` to the goal (m).
    """

    plan: Plan
    success: bool
    message: str
    stances: int
    expansions: int
    seconds: float
    distance_to_goal: float


@dataclass
class _Node:
    feet: dict[str, Any]  # leg -> Foothold
    x: np.ndarray  # base coordinates (x, y, z, yaw)
    q: np.ndarray
    states: list[PlanState]  # the states of the edge into this node
    parent: _Node | None
    g: float
    last_leg: int  # index in the gait of the last moved leg (-1 at the start)
    depth: int
    min_margin: float
    successors: Any = None  # generator of children (set when first expanded)
    phase: Any = None  # the SupportPath of the edge's support phase (None at the root)

    def plan_states(self) -> list[PlanState]:
        chain = []
        node: _Node | None = self
        while node is not None:
            chain.append(node.states)
            node = node.parent
        return [s for states in reversed(chain) for s in states]


def _foothold_key(f: Any) -> tuple:
    return tuple(np.round(np.asarray(f.position, dtype=float), 6).tolist())


class _Search:
    def __init__(self, scenario: Any, settings: SearchSettings) -> None:
        from planner.stance import StanceEvaluator
        from scenarios import sample_footholds

        self.scenario = scenario
        self.robot = scenario.robot
        sc = scenario.settings
        self.time_limit = float(
            settings.time_limit if settings.time_limit is not None else sc.time_limit
        )
        self.seed = int(settings.seed if settings.seed is not None else sc.seed)
        self.step = float(
            settings.step_length if settings.step_length is not None else sc.step_length
        )
        self.threshold = float(sc.margin_threshold)
        self.s = settings
        legs = tuple(self.robot.leg_names)
        if settings.gait is not None:
            gait = tuple(settings.gait)
        elif set(QUADRUPED_GAIT) == set(legs):
            gait = QUADRUPED_GAIT
        else:
            gait = legs
        if sorted(gait) != sorted(legs):
            raise PlannerError(f"gait {list(gait)} must order the legs {list(legs)}")
        self.gait = gait
        self.phase = replace(
            settings.phase, max_step=min(settings.phase.max_step, float(sc.base_step))
        )
        # the CoM margin threshold by its cheap test; the plan states' exact CoM margins are
        # computed once, in one batch, when the plan is assembled (_result)
        self.evaluator = StanceEvaluator.from_scenario(scenario, com_margin="threshold")
        self.evaluator_nc = StanceEvaluator.from_scenario(
            scenario, check_collisions=False, com_margin="threshold"
        )
        start = scenario.start
        self.q0 = np.asarray(start.q, dtype=float)
        pose0 = start.base_pose
        R0 = pose0.rotation
        rpy0 = pin.rpy.matrixToRpy(R0)
        self.roll, self.pitch = float(rpy0[0]), float(rpy0[1])
        self.x0 = np.array([*np.asarray(pose0.position, dtype=float), float(rpy0[2])])
        feet0 = np.array([start.footholds[leg].position for leg in legs])
        self.offset0 = np.asarray(pose0.position) - feet0.mean(axis=0)
        self.nominal_in_base = {
            leg: R0.T @ (np.asarray(start.footholds[leg].position) - np.asarray(pose0.position))
            for leg in legs
        }
        self.goal = np.asarray(scenario.goal.position, dtype=float)
        self.tolerance = float(scenario.goal.tolerance)
        lo = np.minimum(self.x0[:3], self.goal) - 0.5
        hi = np.maximum(self.x0[:3], self.goal) + 0.5
        self.footholds = sample_footholds(
            scenario.terrain, float(sc.foothold_spacing), region=np.array([lo, hi])
        )
        self.clear = self._edge_clearance(scenario.terrain)
        self.ompl_calls = 0
        self.phase_planners: dict[str, int] = {}
        self.optimizer_runs = {"optimized": 0, "improved": 0, "evaluations": 0}
        self.optimizer_rules: dict[str, int] = {}
        self.t0 = time.perf_counter()
        self._cache: dict[tuple, Any] = {}

    # -- geometry -------------------------------------------------------------------------------

    def _edge_clearance(self, terrain) -> np.ndarray:
        """Mask of the sampled footholds with a flat, free neighbourhood.

        1. No riser or wall next to the foot: the probe q = p + h n (h = ``probe_height`` along
           the normal) is at distance h from the surface under it; a riser or wall within
           c = ``edge_clearance`` of q makes its distance to the terrain smaller than min(h, c)
           (a shank next to a riser hits it once the body moves on).
        2. No edge under the foot: rays cast along -n from ``p + r t_k + h n`` (t_k = +-t1, +-t2,
           tangent directions; r = ``edge_radius``) hit the terrain at distance h +- 1 cm (the
           same plane around the foothold: not next to a drop-off, where the lower leg would hit
           the edge).
        """
        h, c, r = (float(self.s.probe_height), float(self.s.edge_clearance),
                   float(self.s.edge_radius))  # fmt: skip
        n_f = len(self.footholds)
        keep = np.ones(n_f, dtype=bool)
        if h <= 0.0 or n_f == 0:
            return keep
        P, N = self.footholds.position, self.footholds.normal
        if c > 0.0:
            distance = np.asarray(terrain.closest_points(P + h * N).distance, dtype=float)
            keep &= distance >= min(h, c) - 1e-3
        if r > 0.0:
            helper = np.where(np.abs(N[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
            t1 = np.cross(N, helper)
            t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
            t2 = np.cross(N, t1)
            for t in (t1, -t1, t2, -t2):
                hits = terrain.ray_cast(P + r * t + h * N, -N)
                dist = np.where(hits.hit, np.asarray(hits.distance, dtype=float), np.inf)
                keep &= np.abs(dist - h) <= 0.01
        return keep

    def pose(self, x: np.ndarray):
        from robots import BasePose

        return BasePose.from_xyz_rpy(x[:3], (self.roll, self.pitch, float(x[3])))

    def nominal(self, leg: str, x: np.ndarray) -> np.ndarray:
        return self.pose(x).rotation @ self.nominal_in_base[leg] + x[:3]

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def out_of_time(self) -> bool:
        return self.elapsed() > self.time_limit

    # -- evaluation -----------------------------------------------------------------------------

    def evaluate(self, x: np.ndarray, feet: Mapping[str, Any], q_free=None, touching=()):
        """Evaluate the stance; ``touching``: non-contact legs whose foot rests on the terrain
        (lift/place): evaluated without the collision step, then checked for collisions with
        those feet excluded from the terrain pairs."""
        from planner.stance import Stance

        key = (
            tuple(np.round(x, 9).tolist()),
            tuple(sorted((leg, _foothold_key(f)) for leg, f in feet.items())),
            tuple(touching),
            tuple(
                (leg, tuple(np.round(np.asarray(v, dtype=float), 9).tolist()))
                for leg, v in sorted((q_free or {}).items())
            ),
        )
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        stance = Stance(self.pose(x), dict(feet), dict(q_free or {}))
        if touching:
            ev = self.evaluator_nc.evaluate(stance)
            if ev.ok:
                report = self.evaluator.collision_checker.check(
                    ev.q, contact_legs=tuple(feet) + tuple(touching)
                )
                if report.in_collision:
                    a, b = report.pairs[0]
                    ev = replace(ev, ok=False, reason=f"collision between {a} and {b}")
        else:
            ev = self.evaluator.evaluate(stance)
        if len(self._cache) > 20000:
            self._cache.clear()
        self._cache[key] = ev
        return ev

    def state(self, ev, phase: str, stance: int, swing: str | None) -> PlanState:
        contacts, forces, margins = self.evaluator.plan_contacts(ev)  # feet, then tethers
        q = np.asarray(ev.q, dtype=float)
        return PlanState(
            base_position=q[:3],
            base_quaternion=q[3:7],
            q=q,
            contacts=contacts,
            wrench_force=ev.wrench_force_in_world,
            wrench_moment=ev.wrench_moment_about_base_in_world,
            forces=forces,
            margins=margins,
            opening_scale=ev.opening_scale,
            swing_leg=swing,
            phase=phase,
            stance=stance,
            **self.evaluator.plan_fields(ev),
        )

    # -- support phase --------------------------------------------------------------------------

    def support_phase(self, a: np.ndarray, b: np.ndarray, feet: Mapping[str, Any]):
        """OMPL's plan of the base motion a -> b with the 4 contacts ``feet``
        (:class:`planner.support_phase.SupportPath`; its ``states`` are dense), or None."""
        lo = np.minimum(a, b) - np.array([0.08, 0.08, 0.05, 0.3])
        hi = np.maximum(a, b) + np.array([0.08, 0.08, 0.05, 0.3])
        self.ompl_calls += 1
        remaining = max(0.2, self.time_limit - self.elapsed())
        phase = replace(self.phase, time_limit=min(self.phase.time_limit, remaining))
        path = plan_support_phase(
            a,
            b,
            lambda x: self.evaluate(x, feet).ok,
            lo,
            hi,
            margin=lambda x: self.evaluate(x, feet).min_margin,
            seed=self.seed * 100003 + self.ompl_calls,
            settings=phase,
        )
        key = path.planner if path.success else "failed"
        self.phase_planners[key] = self.phase_planners.get(key, 0) + 1
        if path.success:
            self.optimizer_rules[path.rule] = self.optimizer_rules.get(path.rule, 0) + 1
        if path.optimized:
            self.optimizer_runs["optimized"] += 1
            self.optimizer_runs["evaluations"] += int(path.optimizer_evaluations)
            if path.cost is not None and path.cost < path.first_cost - 1e-12:
                self.optimizer_runs["improved"] += 1
        if not path.success:
            logger.debug("support phase failed: %s", path.reason)
            return None
        return path

    # -- swing ----------------------------------------------------------------------------------

    def swing(self, x: np.ndarray, support: Mapping[str, Any], leg: str, old: Any, new: Any,
              q_leg_start: np.ndarray, stance: int):  # fmt: skip
        """Swing states of ``leg`` from ``old`` to ``new`` at base x, or None."""
        from robots import solve_leg_ik

        pose = self.pose(x)
        p0, n0 = np.asarray(old.position, float), np.asarray(old.normal, float)
        p1, n1 = np.asarray(new.position, float), np.asarray(new.normal, float)
        up = np.array([0.0, 0.0, 1.0])
        k = max(3, int(self.s.swing_states))
        n_up, n_down = 2, 2
        n_mid = k - n_up - n_down
        for clearance in self.s.clearances:
            a = p0 + clearance * n0 + max(0.0, float((p1 - p0) @ up)) * up
            b = p1 + clearance * n1 + max(0.0, float((p0 - p1) @ up)) * up
            points, normals = [], []
            for i in range(1, n_up + 1):
                t = i / (n_up + 0.0)
                points.append(p0 + (a - p0) * t)
                normals.append(n0)
            for i in range(1, n_mid + 1):
                t = i / (n_mid + 1.0)
                points.append(a + (b - a) * t)
                nn = n0 * (1 - t) + n1 * t
                normals.append(nn / np.linalg.norm(nn))
            for i in range(n_down):
                t = i / (n_down + 0.0)
                points.append(b + (p1 - b) * t)
                normals.append(n1)
            q_leg = np.asarray(q_leg_start, dtype=float)
            states = []
            ok = True
            for p, n in zip(points, normals, strict=True):
                ik = solve_leg_ik(self.robot, leg, pose, p, n, q_leg_init=q_leg)
                if not ik.success:
                    ok = False
                    self._why = f"clearance {clearance}: {ik.reason}"
                    break
                q_leg = ik.q_leg
                ev = self.evaluate(x, support, q_free={leg: q_leg})
                if not ev.ok:
                    ok = False
                    self._why = f"clearance {clearance}: {ev.reason}"
                    break
                states.append(self.state(ev, "swing", stance, leg))
            if ok:
                return states
        return None

    # -- expansion ------------------------------------------------------------------------------

    def candidates(self, node: _Node, leg: str) -> list[int]:
        """Candidate foothold indices for ``leg`` from ``node``, best first."""
        base = node.x[:3]
        to_goal = self.goal - base
        dist = float(np.linalg.norm(to_goal))
        ref = base + (to_goal if dist <= self.step else to_goal * (self.step / dist))
        current = np.asarray(node.feet[leg].position, dtype=float)
        target = self.nominal(leg, np.array([*ref, node.x[3]]))
        move = target - current
        length = float(np.linalg.norm(move))
        if length > self.step:  # the foot goes toward its nominal foothold, one step at most
            target = current + move * (self.step / length)
        P = self.footholds.position
        d_move = np.linalg.norm(P - current, axis=1)
        mask = (d_move <= self.step + 1e-9) & (d_move >= 0.02) & self.clear
        for other, f in node.feet.items():
            if other != leg:
                mask &= np.linalg.norm(P - np.asarray(f.position), axis=1) > 0.06
        idx = np.flatnonzero(mask)
        # the full step first, then shorter ones (a shorter step can keep a larger margin)
        fractions = self.s.step_fractions
        per = max(1, math.ceil(self.s.candidates / len(fractions)))
        out: list[int] = []
        for fraction in fractions:
            aim = current + fraction * (target - current)
            d = np.linalg.norm(P[idx] - aim, axis=1)
            near = d <= 0.25 * self.step + 0.02
            ranked = idx[near][np.lexsort((idx[near], np.round(d[near], 9)))]
            out.extend(int(i) for i in ranked if int(i) not in out)
            out = out[: per * (fractions.index(fraction) + 1)]
        return out

    def leg_on(self, x: np.ndarray, leg: str, foothold: Any) -> np.ndarray | None:
        """Joints of ``leg`` holding its foot on ``foothold`` from base x (IK), or None."""
        from robots import solve_leg_ik

        ik = solve_leg_ik(self.robot, leg, self.pose(x), foothold.position, foothold.normal)
        return np.asarray(ik.q_leg, dtype=float) if ik.success else None

    def lift_pose(self, node: _Node, leg: str, new_feet: Mapping[str, Any], beta: float):
        feet_after = np.array([np.asarray(f.position, float) for f in new_feet.values()])
        mean_after = feet_after.mean(axis=0)
        support = [np.asarray(f.position, float) for other, f in node.feet.items() if other != leg]
        normals = [np.asarray(f.normal, float) for other, f in node.feet.items() if other != leg]
        c3 = np.mean(support, axis=0)
        n = np.mean(normals, axis=0)
        n = n / np.linalg.norm(n) if np.linalg.norm(n) > 1e-9 else np.array([0.0, 0.0, 1.0])
        shift = c3 - mean_after
        shift = shift - n * float(n @ shift)
        position = mean_after + self.offset0 + beta * shift
        return np.array([*position, node.x[3]])

    def successors(self, node: _Node, stance_index: Callable[[], int]):
        """Children of ``node``, generated lazily one at a time (best first): the next gait leg's
        candidates, then the other legs' (with a cost penalty)."""
        legs_order = [
            self.gait[(node.last_leg + 1 + i) % len(self.gait)] for i in range(len(self.gait))
        ]
        made = 0
        for attempt, leg in enumerate(legs_order):
            if attempt and made:
                return
            for item in self._prescore(node, leg):
                if self.out_of_time() or made >= self.s.children:
                    return
                _margin, _beta, xb, h, new_feet = item
                child = self._transition(node, leg, xb, h, new_feet, stance_index, 0.5 * attempt)
                if child is not None:
                    made += 1
                    yield child

    def _prescore(self, node: _Node, leg: str) -> list:
        """Candidate steps of ``leg``: (lift margin, beta, lift pose, foothold, new feet), best
        lift margin first (module docstring, steps 1-4)."""
        support = {other: f for other, f in node.feet.items() if other != leg}
        scored = []
        self._why = ""
        for i in self.candidates(node, leg):
            if self.out_of_time() or len(scored) >= self.s.prescore_pool:
                break
            h = self.footholds.foothold(i)
            new_feet = dict(node.feet)
            new_feet[leg] = h
            best = None
            for beta in self.s.betas:
                xb = self.lift_pose(node, leg, new_feet, beta)
                q_leg = self.leg_on(xb, leg, node.feet[leg])
                if q_leg is None:
                    self._why = f"lift: leg {leg} cannot keep its foothold"
                    continue
                lift = self.evaluate(xb, support, q_free={leg: q_leg}, touching=(leg,))
                if not lift.ok:
                    self._why = f"lift: {lift.reason}"
                    continue
                if best is None or lift.min_margin > best[0] + 1e-9:
                    best = (lift.min_margin, beta, xb, h, new_feet)
                if lift.min_margin >= self.s.good_margin:
                    break  # good enough: no need to lean further
            if best is not None:
                scored.append(best)
        logger.debug(
            "expand depth %d leg %s: %d candidates, %d pre-scored ok (%s)",
            node.depth,
            leg,
            len(self.candidates(node, leg)),
            len(scored),
            self._why,
        )
        # best lift margin first; ties by candidate order (stable sort)
        scored.sort(key=lambda item: -round(item[0], 9))
        return scored

    def _transition(self, node, leg, xb, h, new_feet, stance_index, penalty):
        # the 4-contact stances at the lift pose: before lifting and after placing
        for feet in (node.feet, new_feet):
            ev = self.evaluate(xb, feet)
            if not ev.ok:
                logger.debug("transition %s: 4 contacts at the lift pose: %s", leg, ev.reason)
                return None
        phase = self.support_phase(node.x, xb, node.feet)
        if phase is None:
            return None
        k = stance_index()
        states = []
        for x in phase.states[1:]:
            ev = self.evaluate(x, node.feet)
            states.append(self.state(ev, "support", k, None))
        support = {other: f for other, f in node.feet.items() if other != leg}
        old4 = self.evaluate(xb, node.feet)
        q_leg_old = np.asarray(old4.q)[self.robot.leg(leg).q_indices]
        lift = self.evaluate(xb, support, q_free={leg: q_leg_old}, touching=(leg,))
        if not lift.ok:
            logger.debug("transition %s: lift: %s", leg, lift.reason)
            return None
        states.append(self.state(lift, "lift", k, leg))
        swing = self.swing(xb, support, leg, node.feet[leg], h, q_leg_old, k)
        if swing is None:
            logger.debug("transition %s: swing: %s", leg, self._why)
            return None
        states.extend(swing)
        place = self.evaluate(xb, new_feet)
        if not place.ok:
            logger.debug("transition %s: place: %s", leg, place.reason)
            return None
        states.append(self.state(place, "place", k, leg))
        margins = [s.min_margin for s in states]
        edge_margin = min(margins) if margins else 1.0
        g = node.g + 1.0 + penalty + self.s.margin_weight * (1.0 - edge_margin)
        return _Node(
            feet=dict(new_feet),
            x=np.asarray(xb, dtype=float),
            q=np.asarray(place.q, dtype=float),
            states=states,
            parent=node,
            g=g,
            last_leg=self.gait.index(leg),
            depth=node.depth + 1,
            min_margin=min(edge_margin, node.min_margin),
            phase=phase,
        )

    def final_approach(self, node: _Node, stance_index) -> _Node | None:
        """A support phase from the node's base onto the goal position (same contacts)."""
        xg = np.array([*self.goal, node.x[3]])
        if np.linalg.norm(xg[:3] - node.x[:3]) > self.step:
            return None
        # arrive standing: every foot near its nominal foothold at the goal
        if self.feet_to_goal(node) > self.s.arrival * self.step:
            return None
        if not self.evaluate(xg, node.feet).ok:
            return None
        phase = self.support_phase(node.x, xg, node.feet)
        if phase is None:
            return None
        k = stance_index()
        states = [
            self.state(self.evaluate(x, node.feet), "support", k, None) for x in phase.states[1:]
        ]
        return _Node(
            feet=dict(node.feet), x=xg, q=np.asarray(states[-1].q) if states else node.q,
            states=states, parent=node, g=node.g + 0.5, last_leg=node.last_leg,
            depth=node.depth,
            min_margin=min([node.min_margin, *[s.min_margin for s in states]]),
            phase=phase,
        )  # fmt: skip

    # -- best-first -----------------------------------------------------------------------------

    def feet_to_goal(self, node: _Node) -> float:
        """Largest distance of a foot to its nominal foothold at the goal (m)."""
        xg = np.array([*self.goal, node.x[3]])
        return max(
            float(np.linalg.norm(np.asarray(f.position) - self.nominal(leg, xg)))
            for leg, f in node.feet.items()
        )

    def distance(self, node: _Node) -> float:
        return float(np.linalg.norm(node.x[:3] - self.goal))

    def heuristic(self, node: _Node) -> float:
        """Steps still needed, roughly: the base advances about step/4 per step, and each foot
        farther than ``arrival * step`` from its nominal foothold at the goal needs a step."""
        xg = np.array([*self.goal, node.x[3]])
        feet = sum(
            max(0.0, float(np.linalg.norm(np.asarray(f.position) - self.nominal(leg, xg)))
                - self.s.arrival * self.step) / self.step
            for leg, f in node.feet.items()
        )  # fmt: skip
        return max(0.0, self.distance(node) - self.tolerance) * 4.0 / self.step + feet

    def run(self, progress: Callable[[SearchProgress], None] | None) -> SearchResult:
        start_ev = self.evaluate(self.x0, self.scenario.start.footholds)
        start_distance = float(np.linalg.norm(self.x0[:3] - self.goal))
        counter = itertools.count()
        stances = itertools.count(1)
        if not start_ev.ok:
            return self._result(None, False, f"the start stance is not valid: {start_ev.reason}",
                                0, 0, start_distance)  # fmt: skip
        root = _Node(
            feet=dict(self.scenario.start.footholds),
            x=self.x0.copy(),
            q=np.asarray(start_ev.q, dtype=float),
            states=[self.state(start_ev, "start", 0, None)],
            parent=None,
            g=0.0,
            last_leg=-1,
            depth=0,
            min_margin=start_ev.min_margin,
        )
        heap: list[tuple[float, int, _Node]] = [(self.heuristic(root), next(counter), root)]
        best = root
        created = 1
        expansions = 0
        reason = "the stance graph has no more stances to expand"

        def next_stance() -> int:
            return next(stances)

        while heap:
            if self.out_of_time():
                reason = f"time limit {self.time_limit:g} s reached"
                break
            if expansions >= self.s.max_expansions:
                reason = f"{expansions} expansions done (limit)"
                break
            f_node, _, node = heapq.heappop(heap)
            if node.successors is None:  # first visit: goal test, final approach
                if self.distance(node) <= self.tolerance:
                    return self._result(node, True, "", created, expansions, start_distance)
                final = self.final_approach(node, next_stance)
                if final is not None and self.distance(final) <= self.tolerance:
                    return self._result(final, True, "", created + 1, expansions, start_distance)
                node.successors = self.successors(node, next_stance)
            expansions += 1
            child = next(node.successors, None)
            if child is None:
                continue  # no (more) children: the node is closed
            # the node goes back with a sibling penalty: its next child is tried later
            heapq.heappush(heap, (f_node + self.s.sibling_penalty, next(counter), node))
            created += 1
            if (self.distance(child), child.g) < (self.distance(best), best.g):
                best = child
            if self.distance(child) <= self.tolerance:
                return self._result(child, True, "", created, expansions, start_distance)
            f = child.g + self.s.heuristic_weight * self.heuristic(child)
            heapq.heappush(heap, (f, next(counter), child))
            if progress is not None:
                progress(SearchProgress(expansions, created, self.distance(best), start_distance,
                                        self.elapsed(), self.time_limit))  # fmt: skip
        message = (
            f"no plan: {reason}; got {self.distance(best):.3f} m from the goal "
            f"(start {start_distance:.3f} m, tolerance {self.tolerance:.3f} m) "
            f"after {best.depth} steps, {created} stances, {expansions} expansions"
        )
        return self._result(best, False, message, created, expansions, start_distance)

    def _optimizer_summary(self, node: _Node | None) -> dict:
        """What the margin-aware optimising pass gained on the support phases of the plan
        (first OMPL path vs final path: objective cost, min margin over the phase's dense
        states), plus counts over every support phase planned during the search."""
        phases = []
        while node is not None:
            if node.phase is not None and node.phase.cost is not None:
                phases.append(node.phase)
            node = node.parent
        phases.reverse()
        optimized = [p for p in phases if p.optimized]

        def total(values) -> float | None:
            values = [float(v) for v in values if v is not None]
            return float(sum(values)) if values else None

        def lowest(values) -> float | None:
            values = [float(v) for v in values if v is not None]
            return float(min(values)) if values else None

        s = self.phase
        return {
            "planner": "BITstar",
            "objective": "integral of 1 + lambda (1 - margin) ds, sampled at the 2 cm checks",
            "margin_weight": float(s.margin_weight),
            "rule": (
                f"skip if mean(1 - margin) <= {s.satisfied_gap:g} ('satisfied') or the margin "
                f"varies <= {s.flat_tolerance:g} along the first path ('constant'); "
                f"{s.optimize_evaluations} stance evaluations if it dips > {s.dip_tolerance:g} "
                f"below the endpoints' ('dip'); else {s.polish_evaluations} ('polish')"
            ),
            "plan_phase_rules": dict(sorted(collections.Counter(p.rule for p in phases).items())),
            "plan_phases": len(phases),
            "plan_phases_optimized": len(optimized),
            "plan_phases_improved": sum(
                1 for p in optimized if p.cost is not None and p.cost < p.first_cost - 1e-12
            ),
            "cost_before": total(p.first_cost for p in phases),
            "cost_after": total(p.cost for p in phases),
            "min_margin_before": lowest(p.first_min_margin for p in phases),
            "min_margin_after": lowest(p.min_margin for p in phases),
            "optimized_min_margin_before": lowest(p.first_min_margin for p in optimized),
            "optimized_min_margin_after": lowest(p.min_margin for p in optimized),
            "search_phase_rules": dict(sorted(self.optimizer_rules.items())),
            "search_phases_optimized": int(self.optimizer_runs["optimized"]),
            "search_phases_improved": int(self.optimizer_runs["improved"]),
            "search_optimizer_evaluations": int(self.optimizer_runs["evaluations"]),
        }

    def _result(self, node, success, message, created, expansions, start_distance) -> SearchResult:
        states = node.plan_states() if node is not None else []
        states = self.evaluator.complete_plan_states(states)  # exact CoM margins, one batch
        seconds = self.elapsed()
        plan_distance = self.distance(node) if node is not None else start_distance
        if success:
            message = (
                f"plan found: {node.depth} steps, {len(states)} states, min margin "
                f"{min(s.min_margin for s in states):.3f}, {seconds:.1f} s"
            )
        summary = {
            "success": bool(success),
            "message": message,
            "stances": int(created),
            "steps": 0 if node is None else int(node.depth),
            "states": len(states),
            "expansions": int(expansions),
            "min_margin": min((s.min_margin for s in states), default=None),
            "seconds": seconds,
            "time_limit": self.time_limit,
            "distance_to_goal": plan_distance,
            "start_distance": start_distance,
            "gait": list(self.gait),
            "step_length": self.step,
            "candidate_footholds": len(self.footholds),
            "ompl_calls": self.ompl_calls,
            "support_phases": dict(sorted(self.phase_planners.items())),
            "optimizer": self._optimizer_summary(node),
            "min_com_margin": min(
                (s.com_margin for s in states if s.com_margin is not None), default=None
            ),
            "max_torque_ratio": max(
                (s.torque_ratio for s in states if s.torque_ratio is not None), default=None
            ),
        }
        sc = self.scenario
        payload = None
        if sc.payload is not None:
            payload = (
                np.asarray(sc.payload.force_in_world, dtype=float),
                np.asarray(sc.payload.moment_about_base_in_world, dtype=float),
            )
        plan = Plan(
            scenario=_scenario_reference(sc),
            robot=sc.robot_name,
            seed=self.seed,
            margin_threshold=self.threshold,
            foot_radius={leg.name: float(leg.foot_radius) for leg in self.robot.legs},
            goal_position=self.goal,
            goal_tolerance=self.tolerance,
            payload=payload,
            states=tuple(states),
            summary=summary,
            opening=str(self.evaluator.opening),
            com_margin_threshold=self.evaluator.min_com_margin,
            max_normal_force=self.evaluator.max_normal_force,
            effort_limits={
                name: float(limit)
                for leg in self.robot.legs
                for name, limit in zip(leg.joint_names, leg.effort_limits, strict=True)
            },
        )
        return SearchResult(
            plan=plan,
            success=bool(success),
            message=message,
            stances=int(created),
            expansions=int(expansions),
            seconds=seconds,
            distance_to_goal=plan_distance,
        )


def _scenario_reference(scenario: Any) -> str:
    """How ``plan.json`` names the scenario: the shipped name, else the TOML path (so that
    ``scenarios.load_scenario`` finds the same terrain again, e.g. for ``stanceplan view``)."""
    from scenarios import list_scenarios
    from scenarios.scenario import scenario_path

    if scenario.path is None:
        return str(scenario.name)
    if scenario.name in list_scenarios():
        try:
            if scenario_path(scenario.name).resolve() == Path(scenario.path).resolve():
                return str(scenario.name)
        except StanceplanError:
            pass
    return str(scenario.path)


def plan_scenario(
    scenario: Any,
    settings: SearchSettings | None = None,
    progress: Callable[[SearchProgress], None] | None = None,
    **overrides: Any,
) -> SearchResult:
    """Plan a quasistatic walk/climb for ``scenario`` (a ``scenarios.Scenario`` or its name).

    Args:
        scenario: the scenario, or a shipped name / TOML path for ``scenarios.load_scenario``.
        settings: :class:`SearchSettings` (default: the scenario's settings).
        progress: called after each expansion with a :class:`SearchProgress`.
        overrides: fields of :class:`SearchSettings` (``time_limit=20``, ``seed=3``, ...).

    Returns:
        :class:`SearchResult`; a search that does not reach the goal is a result with
        ``success = False``, the best partial plan and a message of how far it got.
    """
    if isinstance(scenario, str):
        from scenarios import load_scenario

        scenario = load_scenario(scenario)
    settings = replace(settings or SearchSettings(), **overrides)
    return _Search(scenario, settings).run(progress)
