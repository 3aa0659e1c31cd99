"""The stance-sequence search: from a scenario's start stance to its goal, one foot at a time.

Design (see the README section "planner: stanceplan plan")::

    stance graph (weighted A*, bounded backtracking)  one edge = one step of leg L to foothold h
    ------------------------------------------------  --------------------------------------------
    node = footholds + base pose B (SE(3)) + q        support  all contacts, base A -> B  (OMPL)
    edge = one foot moved (leg: a choice, ranked)     lift     the others at B          (k -> k-1)
    f    = g + w_h h                                  swing    the others at B, foot up-over-down
    g    = sum_edges (1 + w_m (1 - N) + w_c (1 - C))  place    all contacts at B        (k-1 -> k)
    h    = steps still needed: per leg 1 (smoothly) once outside the arrival slack, + 1 per step

**The free body** (:mod:`planner.body_pose`). Every base pose the search creates follows the feet:
its z axis is the normal of the least-squares plane of the feet after the step (``body_alignment``
of the way from the vertical), its heading the previous body's x axis projected onto that plane,
and its position the start's placement relative to the feet carried onto that plane (the height
above it, the in-plane offset; on floors and ramps directly above the point it stands over on flat
ground, so the centre of mass stays over the support; a start settled with a pitched body keeps the
robot's level standing offset instead, ``planner.body_pose.standing_offset``). On the 22 degree
ramp the body pitches 22
degrees with it, on stairs it pitches with the treads under its feet, in the chimney it stays
level. Support phases are planned by OMPL in the base's full pose (``SE3StateSpace``, R^3 x
SO(3)): the body rotates as it moves.

**Determinism and budget.** The search is a deterministic function of the scenario and the seed:
every loop is bounded by counts, never by the clock. The budget is ``max_expansions`` node
expansions and ``max_evaluations`` distinct stance evaluations (OMPL's validity checks included;
every OMPL phase is seeded with ``ompl.util.RNG.setSeed(seed, call index)`` and stopped by its own
counts). The wall-clock ``time_limit`` is a generous backstop only: when it is reached the search
stops (``failure.stage == "backstop"``), it never returns a different plan. The same seed gives
the same plan.json states on a fast or a busy machine.

N is the edge's smallest margin against slip, C its smallest CoM-margin score
``min(1, com_margin / (2 min_com_margin))`` (1 while the evaluator gives no CoM margin); the lift
poses are ranked by min(N, C) of the lift stance.

**Why it scales.** One expansion of a node generates its next child, lazily and best first (the
node goes back on the open list with its priority raised by ``sibling_penalty``). The heuristic h
counts the steps still needed (each foot outside its arrival slack around its nominal foothold at
the goal needs one, and one more per step length of distance), so along a good path
f = g + w_h h falls by about w_h - 1.5 per step and the search commits to it. *Bounded
backtracking*: a node whose h is more than ``backtrack`` steps worse than the best node's is never
expanded (it is dropped from the open list), so a dead end costs at most
the nodes within ``backtrack`` steps of the frontier, not the whole tree behind it. A stance whose
footholds were already reached by another path is not created again (no re-expansions). Each
expansion costs a bounded number of stance evaluations (candidates within one step of the foot,
found with a k-d tree, pre-scored by the cheap lift test; one short support phase per child), so
the planning time grows linearly with the distance to the goal.

**Leg choice** (``leg_order``). The search is non-gaited by default (``"free"``): which foot moves
next is a choice of the search, any support set that balances is allowed. The legs of a node are
ranked by how far each foot can gain toward its target this step, ``min(|t_L - p_L|, step)`` (the
foot left farthest behind first; the legs already within their arrival slack of the goal last;
gains within ``GAIN_TIE`` = 1/4 step of each other are ties, kept in the crawl cycle's order from
the last moved leg: LH, LF, RH, RF for quadrupeds, else the robot's leg order), and the node's
children are spread over the legs: the best step of each leg in rank order, then each leg's second
best, ... (lazily: a leg is pre-scored only when its turn comes; a child of the leg ranked r costs
0.5 r more). On a steady walk the ranking reproduces the crawl (every foot a full step behind:
all tied); where the crawl's next leg cannot step, or steps badly, another leg does. ``"gait"``
is the fixed crawl cycle (the other legs only when the cycle's leg gives no child), ``"cycle"``
the crawl strictly (only the cycle's next leg: the classical fixed gait).

Expansion of a node (feet F, base A) for a leg L (in the order above):

1. *Target*: the support frame of F (centroid, plane normal, heading) translated by
   ``clip(goal - A, step_length)``; L's target foothold is its nominal foothold on that frame,
   at most ``step_length`` from L's current foothold.
2. *Candidates*: sampled footholds (``scenarios.sample_footholds``, grid ``foothold_spacing``)
   within ``step_length`` of L's current foothold, flat and free around the foot, its lower leg
   clear of risers and walls, sorted by distance to the target at full, 2/3 and 1/3 step.
3. *Lift pose* B per candidate h: the free-body pose on the feet after the step, leaning by beta
   toward the centroid of the support feet (in the support plane), or by a longer lean along the
   heading only (``heading_betas``: the walls of a chimney hold the body sideways), or not
   leaning at all (a chimney at the real torque limits); when none is valid, the same on the
   feet before the step (the body stays back while the foot is lifted).
4. *Pre-score* (stance evaluator, exact optimal margin of the lift stance at B, the cheap test):
   candidates are taken nearest-first until ``prescore_pool`` have a valid lift (per candidate the
   smallest lean beta whose min(N, C) reaches ``good_margin``, else the best), then ranked; the
   best ``children`` that also stand with the old and the new contacts at B become children.
5. *OMPL support phase* A -> B with the old contacts (:mod:`planner.support_phase`, pose space):
   BIT* with the margin-aware objective, RRTConnect + PathSimplifier as fallback; the dense states
   are OMPL's checked states (<= 2 cm and <= 0.05 rad apart).
6. *Swing*: the foot goes up along its normal, over, and down onto h (IK of the swing leg; each
   intermediate state a stance evaluated with collisions); a higher clearance is tried when the
   first collides.

A node whose feet are all within ``arrival * step_length`` of their nominal footholds at the goal
tries a final support phase onto the goal position (the robot arrives standing, not stretched);
the search stops when the base is within the goal tolerance. Every state is in static equilibrium
with exact optimal margin >= the scenario's threshold, legs reachable within joint and torque
limits, collision-free (the stance evaluator's verdict).

**Why it failed.** A failed search returns the best node's partial plan and a
:class:`PlanFailure`: the start stance's first failing check (``stage="start"``), or, when the
stance graph within the backtracking window is exhausted or the budget runs out, what stopped the
best node's children (its rejections counted by kind: "12x lift: no force solution (tips over the
edge LF-RH)").
"""

from __future__ import annotations

import collections
import gc
import heapq
import itertools
import logging
import math
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from forcedist.errors import StanceplanError
from planner.body_pose import (
    BodyModel,
    SupportFrame,
    rotation_to_quaternion,
    standing_offset,
)
from planner.errors import PlannerError, SearchSettingsError
from planner.plan import Plan, PlanState
from planner.support_phase import PhaseSettings, plan_support_phase
from scenarios.scenario import CANDIDATE_FILTER_KEYS

__all__ = [
    "CONTACT_MODES",
    "FAILURE_STAGES",
    "LEG_ORDERS",
    "PlanFailure",
    "SearchProgress",
    "SearchResult",
    "SearchSettings",
    "plan_scenario",
]

logger = logging.getLogger(__name__)

QUADRUPED_GAIT = ("LH", "LF", "RH", "RF")

#: How the next foot to move is chosen (:class:`SearchSettings` ``leg_order``).
LEG_ORDERS: tuple[str, ...] = ("free", "gait", "cycle")

#: Contact modes (:class:`SearchSettings` ``contact_mode``).
CONTACT_MODES: tuple[str, ...] = ("all", "three")

#: Free leg order: gains (m) toward the target closer than this fraction of a step are ties
#: (broken by the crawl cycle from the last moved leg).
GAIN_TIE = 0.25

#: Where a failed search stopped (:class:`PlanFailure`).
FAILURE_STAGES: tuple[str, ...] = ("start", "frontier", "budget", "backstop")


@dataclass(frozen=True)
class SearchSettings:
    """Settings of :func:`plan_scenario` (``None``: the scenario's value).

    Attributes:
        time_limit: wall-clock backstop (s); never changes a plan that is found.
        max_expansions: budget: node expansions.
        max_evaluations: budget: distinct stance evaluations.
        seed: seed of every OMPL call.
        step_length: largest foot displacement of one step (m).
        gait: the crawl cycle (default LH, LF, RH, RF for quadrupeds, else the robot's leg
            order): the step order of ``leg_order="gait"``/``"cycle"`` and the tie-break of
            ``"free"``.
        leg_order: how the search picks the next foot to move (module docstring, "Leg
            choice"): ``"free"`` (non-gaited: every leg is a choice of the search, ranked by the
            distance its foot can gain toward the goal, children spread over the legs),
            ``"gait"`` (the crawl cycle from the last moved leg; the other legs only when it gives
            no child) or ``"cycle"`` (the crawl cycle strictly: only the next leg).
        contact_mode: ``"all"`` (the body moves with every foot down; a step lifts one foot,
            swings and places it) or ``"three"`` (Hong & Cipra's three-contact mode, module
            docstring: the body moves only while exactly three feet are in contact; a step
            places a free limb and lifts another). Default ``"all"`` for every robot.
        candidates: candidate footholds considered per step (nearest the target first).
        step_fractions: the target foothold is approached by these fractions of the full step,
            ``candidates / len(step_fractions)`` candidates nearest each.
        probe_height, edge_clearance, edge_radius: which footholds are candidates (flat and
            free around the foot, see ``_Search._edge_clearance``); a scenario's ``[planner]``
            keys of the same names (and ``shin_clearance``, ``max_foothold_tilt_deg``,
            ``swing_retreat``) replace the defaults here unless
            the settings passed set another value.
        shin_clearance: a candidate foothold of a leg is kept only when its lower leg, held as in
            the start stance, stays clear of the terrain (``_Search._shin_clear``; 0: off).
        max_foothold_tilt_deg: a candidate foothold's normal is at most this angle (degrees)
            from the world's up (``_Search._upright_enough``; 180: every normal, 90: no
            overhanging face such as a hold's underside).
        prescore_pool: candidates whose lift stance is valid kept for ranking.
        good_margin: a lift margin this high stops leaning the body further.
        betas: body lean fractions toward the support feet's centroid tried per candidate.
        heading_betas: then lean fractions of that lean's component along the heading (with a
            20 N normal-force cap a chimney's front-foot lift needed the body ~12 cm back); last
            no lean at all (``_Search._lean_order``).
        over_support: how far the lift pose's base is shifted over its support on a slope
            (``planner.body_pose.BodyModel.position``), tried in order until the legs reach.
        lift_frames: 1: the lift pose is the free-body pose on the feet after the step; 2: when
            none of those is valid, also on the feet before the step (the body stays back while
            the foot is lifted, e.g. a hind shin just behind a riser).
        children: children generated per node at most (lazily, best first).
        sibling_penalty: added to a node's priority each time one of its children is made.
        clearances: swing clearances tried (m).
        swing_retreat: r (m): 0 (default) is the floor swing (the foot goes up along its
            normal by the clearance c, plus the height it gains or loses, over, and down); r > 0
            is the wall swing: the foot goes off along its normal by c and backs off to at least
            r along the base's z axis u (away from the wall the body faces), over at that
            distance, in and down onto the new hold (``_Search.swing``). A scenario's
            ``[planner] swing_retreat`` replaces the default.
        swing_states: intermediate swing states.
        margin_weight: w_m in the edge cost.
        com_weight: w_c in the edge cost (the CoM margin score, when the evaluator gives one).
        heuristic_weight: w_h (> 1: greedier).
        backtrack: a node whose heuristic exceeds the best node's by more than this many steps
            is not expanded (bounded backtracking).
        arrival: the final support phase onto the goal is tried once every foot is within
            ``arrival * step_length`` of its nominal foothold at the goal (the robot arrives
            standing, not stretched).
        body_alignment: how much of the support plane's tilt the body follows, in [0, 1]
            (:mod:`planner.body_pose`).
        phase: OMPL support-phase settings.
    """

    time_limit: float | None = None
    max_expansions: int | None = None
    max_evaluations: int | None = None
    seed: int | None = None
    step_length: float | None = None
    gait: tuple[str, ...] | None = None
    leg_order: str = "free"
    contact_mode: str = "all"
    candidates: int = 12
    step_fractions: tuple[float, ...] = (1.0, 0.65, 0.35)
    probe_height: float = 0.05
    edge_clearance: float = 0.05
    edge_radius: float = 0.025
    shin_clearance: float = 0.5
    max_foothold_tilt_deg: float = 180.0
    prescore_pool: int = 4
    good_margin: float = 0.5
    betas: tuple[float, ...] = (0.45, 0.7, 0.95)
    heading_betas: tuple[float, ...] = (1.0, 1.5, 2.0)
    over_support: tuple[float, ...] = (1.0, 0.5, 0.0)
    lift_frames: int = 2
    children: int = 3
    sibling_penalty: float = 2.0
    clearances: tuple[float, ...] = (0.04, 0.07)
    swing_retreat: float = 0.0
    swing_states: int = 7
    margin_weight: float = 0.5
    com_weight: float = 0.5
    heuristic_weight: float = 3.0
    backtrack: float = 4.0
    arrival: float = 0.5
    body_alignment: float = 1.0
    phase: PhaseSettings = field(default_factory=PhaseSettings)


@dataclass(frozen=True)
class SearchProgress:
    """Progress report: expansions, stance evaluations, stances found, best distance to the goal
    (m), elapsed (s), and the budget (expansions, evaluations, backstop s)."""

    expansions: int
    stances: int
    best_distance: float
    start_distance: float
    elapsed: float
    time_limit: float
    evaluations: int = 0
    max_expansions: int = 0
    max_evaluations: int = 0


@dataclass(frozen=True)
class PlanFailure:
    """Why a search found no plan.

    Attributes:
        stage: ``"start"`` (the start stance is not valid), ``"frontier"`` (no stance within the
            backtracking window has a valid child left), ``"budget"`` (``max_expansions`` or
            ``max_evaluations`` used up) or ``"backstop"`` (the wall-clock ``time_limit``).
        check: the first failing check: of the start stance, or what stopped the best node's
            children (the most frequent rejection), e.g. ``"no force solution (tips over the
            edge LF-RH)"``; ``None`` when nothing was rejected.
        message: one line for a person (the CLI prints it on stderr).
    """

    stage: str
    check: str | None
    message: str

    def to_dict(self) -> dict[str, Any]:
        return {"stage": self.stage, "check": self.check, "message": self.message}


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
        evaluations: distinct stance evaluations.
        failure: why no plan was found (``None`` on success).
    """

    plan: Plan
    success: bool
    message: str
    stances: int
    expansions: int
    seconds: float
    distance_to_goal: float
    evaluations: int = 0
    failure: PlanFailure | None = None


class _OutOfBudgetError(Exception):
    """Internal: a count budget is used up (raised from inside an evaluation)."""


class _BackstopError(Exception):
    """Internal: the wall-clock backstop is reached."""


@dataclass
class _Node:
    feet: dict[str, Any]  # leg -> Foothold
    x: np.ndarray  # base pose (7,): position, quaternion (x, y, z, w)
    q: np.ndarray
    states: list[PlanState]  # the states of the edge into this node
    parent: _Node | None
    g: float
    last_leg: int  # index in the gait of the last moved leg (-1 at the start)
    depth: int
    min_margin: float
    h: float = 0.0
    successors: Any = None  # generator of children (set when first expanded)
    phase: Any = None  # the SupportPath of the edge's support phase (None at the root)
    rejections: collections.Counter = field(default_factory=collections.Counter)
    examples: dict = field(default_factory=dict)  # rejection kind -> first full reason
    # contact_mode "three": legs held in the air -> their joints (the leg's joint order); their
    # entry in ``feet`` is the foothold they left (where the heuristic counts them from)
    air: dict = field(default_factory=dict)

    @property
    def contacts(self) -> dict[str, Any]:
        """The legs in contact -> footholds (``feet`` without the legs in the air)."""
        return {leg: f for leg, f in self.feet.items() if leg not in self.air}

    def plan_states(self) -> list[PlanState]:
        chain = []
        node: _Node | None = self
        while node is not None:
            chain.append(node.states)
            node = node.parent
        return [s for states in reversed(chain) for s in states]

    def reject(self, reason: str) -> None:
        """Count a rejected candidate/child by kind (numbers replaced by #)."""
        kind = re.sub(r"-?\d+(\.\d+)?(e-?\d+)?", "#", reason)
        self.rejections[kind] += 1
        self.examples.setdefault(kind, reason)


def _foothold_key(f: Any) -> tuple:
    return tuple(np.round(np.asarray(f.position, dtype=float), 6).tolist())


def _rotation(x: np.ndarray) -> np.ndarray:
    """Rotation matrix of the quaternion x[3:7] (x, y, z, w)."""
    qx, qy, qz, qw = (float(v) for v in x[3:7])
    return np.array(
        [
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
            [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
            [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
        ]
    )


def _held_leg(air: Mapping[str, Any]) -> str | None:
    """The ``swing_leg`` of a support state with the legs ``air`` held up (three-contact mode):
    the first of them (verify_plan names the leg off the ground), ``None`` when all are down."""
    return min(air) if air else None


def _positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise SearchSettingsError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def _round_robin(streams: list, limit: int):
    """At most ``limit`` items of the iterators ``streams``, one of each in turn (each leg's
    best child, then each leg's second best, ...); an exhausted stream drops out."""
    streams = list(streams)
    made = 0
    while streams:
        for stream in list(streams):
            item = next(stream, None)
            if item is None:
                streams.remove(stream)
                continue
            made += 1
            yield item
            if made >= limit:
                return


class _Search:
    def __init__(self, scenario: Any, settings: SearchSettings) -> None:
        from scipy.spatial import cKDTree

        from planner.stance import StanceEvaluator
        from scenarios import sample_footholds

        self.scenario = scenario
        self.robot = scenario.robot
        sc = scenario.settings
        time_limit = settings.time_limit if settings.time_limit is not None else sc.time_limit
        if isinstance(time_limit, bool) or not (
            isinstance(time_limit, (int, float)) and time_limit > 0 and not math.isnan(time_limit)
        ):
            raise SearchSettingsError(f"time_limit must be a number > 0 s, got {time_limit!r}")
        self.time_limit = float(time_limit)
        self.max_expansions = _positive_int(
            settings.max_expansions if settings.max_expansions is not None else sc.max_expansions,
            "max_expansions",
        )
        self.max_evaluations = _positive_int(
            settings.max_evaluations
            if settings.max_evaluations is not None
            else sc.max_evaluations,
            "max_evaluations",
        )
        self.seed = int(settings.seed if settings.seed is not None else sc.seed)
        self.step = float(
            settings.step_length if settings.step_length is not None else sc.step_length
        )
        self.threshold = float(sc.margin_threshold)
        # the scenario's candidate filters ([planner] keys) unless set here
        defaults = SearchSettings()
        settings = replace(
            settings,
            **{
                key: float(getattr(sc, key))
                for key in CANDIDATE_FILTER_KEYS
                if getattr(sc, key, None) is not None
                and getattr(settings, key) == getattr(defaults, key)
            },
        )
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
        if settings.leg_order not in LEG_ORDERS:
            raise SearchSettingsError(
                f"leg_order must be one of {', '.join(LEG_ORDERS)}, got {settings.leg_order!r}"
            )
        self.leg_order = settings.leg_order
        if settings.contact_mode not in CONTACT_MODES:
            raise SearchSettingsError(
                f"contact_mode must be one of {', '.join(CONTACT_MODES)}, got "
                f"{settings.contact_mode!r}"
            )
        if settings.contact_mode == "three" and len(legs) < 4:
            raise SearchSettingsError(
                f"contact_mode 'three' needs a robot with at least 4 legs (a free limb), "
                f"{self.robot.name} has {len(legs)}"
            )
        self.contact_mode = settings.contact_mode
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
        self.x0 = np.asarray(pose0.q7, dtype=float).copy()
        self.body = BodyModel.from_start(
            pose0.position,
            pose0.rotation,
            {leg: start.footholds[leg].position for leg in legs},
            settings.body_alignment,
            {leg: start.footholds[leg].normal for leg in legs},
            self._standing_offset() if self._settled_tilted(start) else None,
        )
        self.goal = np.asarray(scenario.goal.position, dtype=float)
        self.tolerance = float(scenario.goal.tolerance)
        reach = 0.5 + float(np.max(np.abs(self.x0[:3] - np.array(
            [start.footholds[leg].position for leg in legs]))))  # fmt: skip
        lo = np.minimum(self.x0[:3], self.goal) - reach
        hi = np.maximum(self.x0[:3], self.goal) + reach
        self.footholds = sample_footholds(
            scenario.terrain, float(sc.foothold_spacing), region=np.array([lo, hi])
        )
        self.clear = self._edge_clearance(scenario.terrain) & self._upright_enough()
        self._clear_index = np.flatnonzero(self.clear)
        positions = np.asarray(self.footholds.position, dtype=float)
        self._tree = cKDTree(positions[self._clear_index]) if self._clear_index.size else None
        self.shin_in_base = self._shins(pose0, legs)
        self.ompl_calls = 0
        self.phase_planners: dict[str, int] = {}
        self.optimizer_runs = {"optimized": 0, "improved": 0, "evaluations": 0}
        self.optimizer_rules: dict[str, int] = {}
        self.t0 = time.perf_counter()
        self._cache: dict[tuple, Any] = {}
        self.evaluations = 0
        self._budget_reason: str | None = None
        self._seen_feet: set[tuple] = set()
        self._edge_com = 1.0
        self._lean_used: dict[str, str] = {}

    # -- geometry -------------------------------------------------------------------------------

    @staticmethod
    def _settled_tilted(start: Any) -> bool:
        """Whether the start was settled (``footholds = "auto"``) with a tilted body: its own
        in-plane offset is the settling's artefact (:func:`planner.body_pose.standing_offset`)."""
        z_axis = np.asarray(start.base_pose.rotation, dtype=float)[:, 2]
        return start.mode == "auto" and float(z_axis[2]) < 1.0 - 1e-9

    def _standing_offset(self) -> np.ndarray:
        """The robot's in-plane base offset standing level on flat ground (``q_standing``;
        contact points ``foot centre - r e_z``), :func:`planner.body_pose.standing_offset`."""
        import robots

        q = np.asarray(self.robot.q_standing, dtype=float)
        contacts = robots.contact_points_in_world(self.robot, q)
        rotation = np.asarray(self.robot.standing_base_pose.rotation, dtype=float)
        return standing_offset(q[:3], rotation, contacts)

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

    def _upright_enough(self) -> np.ndarray:
        """Mask of the sampled footholds whose normal n is at most ``max_foothold_tilt_deg``
        from the world's up z: n . z >= cos(tilt) (180, the default: every foothold; 90 on a
        wall with holds: hold tops, fronts and sides, never a hold's underside)."""
        tilt = float(self.s.max_foothold_tilt_deg)
        N = np.asarray(self.footholds.normal, dtype=float).reshape(-1, 3)
        if tilt >= 180.0:
            return np.ones(len(N), dtype=bool)
        return N[:, 2] >= math.cos(math.radians(tilt)) - 1e-9

    def _shins(self, pose0: Any, legs: tuple[str, ...]) -> dict[str, np.ndarray]:
        """leg -> the lower leg in the start stance, base frame: the vector from the foot's
        contact point to the last leg joint (the knee), ``R_0^T (k - p)``."""
        import pinocchio as pin

        model, data = self.robot.model, self.robot.model.createData()
        pin.forwardKinematics(model, data, self.q0)
        R0 = np.asarray(pose0.rotation, dtype=float)
        shins = {}
        for leg in legs:
            spec = self.robot.leg(leg)
            knee = np.asarray(data.oMi[spec.joint_ids[-1]].translation, dtype=float)
            foot = np.asarray(self.scenario.start.footholds[leg].position, dtype=float)
            shins[leg] = R0.T @ (knee - foot)
        return shins

    def _shin_clear(self, node: _Node, leg: str, idx: np.ndarray) -> np.ndarray:
        """Mask of candidate footholds ``idx`` of ``leg`` whose lower leg is clear of the terrain.

        The lower leg is held as in the start stance with the node's body orientation: from the
        contact point p along ``s = R shin`` to the knee. At the probes ``p + t s`` (t = 0.5, 1)
        the terrain must be at least ``shin_clearance`` times as far as the foothold's own plane
        is, ``dist(p + t s) >= c t (s . n)``: a riser or wall ahead of the foot within the reach
        of the shin (the hind shin of a knees-in robot slants forward, over the next riser)
        rejects it; flat ground and bumps lower than the shin's slope keep it.
        """
        c = float(self.s.shin_clearance)
        if c <= 0.0 or idx.size == 0:
            return np.ones(idx.size, dtype=bool)
        shin = _rotation(node.x) @ self.shin_in_base[leg]
        P = np.asarray(self.footholds.position, dtype=float)[idx]
        N = np.asarray(self.footholds.normal, dtype=float)[idx]
        keep = np.ones(idx.size, dtype=bool)
        height = N @ shin
        for t in (0.5, 1.0):
            probes = P + t * shin
            distance = np.asarray(self.scenario.terrain.closest_points(probes).distance, float)
            keep &= distance >= c * t * np.maximum(height, 0.0) - 1e-9
        return keep

    def pose(self, x: np.ndarray):
        from robots import BasePose

        return BasePose(x[:3], x[3:7])

    def frame(self, node: _Node, feet: Mapping[str, Any] | None = None) -> SupportFrame:
        """Support frame of ``feet`` (default: the node's), headed like the node's body."""
        R = _rotation(node.x)
        feet = feet if feet is not None else node.feet
        points = np.array([np.asarray(f.position, dtype=float) for f in feet.values()])
        normals = np.array([np.asarray(f.normal, dtype=float) for f in feet.values()])
        return self.body.frame(points, R[:, 0], R[:, 2], normals)

    def body_pose(
        self,
        node: _Node,
        feet: Mapping[str, Any],
        lean_to=None,
        beta: float = 0.0,
        along_heading: bool = False,
        over_support: float = 1.0,
    ):
        """The free-body pose (7,) on ``feet`` (module docstring), leaning by ``beta`` toward the
        point ``lean_to`` within the support plane (``along_heading``: only the lean's component
        along the body's heading, the frame's x axis); ``over_support`` scales the base's shift
        over its support on a slope (:meth:`planner.body_pose.BodyModel.position`)."""
        frame = self.frame(node, feet)
        R = self.body.orientation(frame, _rotation(node.x)[:, 0])
        p = self.body.position(frame, over_support)
        if lean_to is not None and beta:
            shift = np.asarray(lean_to, dtype=float) - frame.centroid
            shift = shift - frame.normal * float(frame.normal @ shift)
            if along_heading:
                x_axis = frame.rotation[:, 0]
                shift = x_axis * float(x_axis @ shift)
            p = p + beta * shift
        return np.concatenate([p, rotation_to_quaternion(R)])

    def goal_nominal(self, node: _Node) -> dict[str, np.ndarray]:
        """Nominal footholds when the base is at the goal, on the node's support frame."""
        frame = self.frame(node)
        offset = self.body.base_to_centroid(frame)
        moved = SupportFrame(self.goal - offset, frame.normal, frame.rotation)
        return self.body.nominal_feet(moved)

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    # -- evaluation -----------------------------------------------------------------------------

    def evaluate(self, x: np.ndarray, feet: Mapping[str, Any], q_free=None, touching=()):
        """Evaluate the stance; ``touching``: non-contact legs whose foot rests on the terrain
        (lift/place): evaluated without the collision step, then checked for collisions with
        those feet excluded from the terrain pairs. Counts distinct evaluations against the
        budget and checks the backstop."""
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
        if self.evaluations >= self.max_evaluations:
            raise _OutOfBudgetError(f"{self.max_evaluations} stance evaluations done (budget)")
        if self.elapsed() > self.time_limit:
            raise _BackstopError(f"wall-clock backstop {self.time_limit:g} s reached")
        self.evaluations += 1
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

    def com_term(self, ev) -> float:
        """The CoM margin of an evaluation as a score in [0, 1]: ``min(1, m_c / (2 m_min))``
        (m_c the evaluation's ``com_margin``, m_min its threshold ``min_com_margin``); 1 when the
        evaluator does not compute CoM margins."""
        margin = getattr(ev, "com_margin", None)
        threshold = getattr(ev, "min_com_margin", None)
        if margin is None or not threshold or not math.isfinite(float(margin)):
            return 1.0
        return float(min(1.0, max(0.0, float(margin) / (2.0 * float(threshold)))))

    def state(self, ev, phase: str, stance: int, swing: str | None) -> PlanState:
        self._edge_com = min(self._edge_com, self.com_term(ev))
        return self.evaluator.plan_state(ev, phase, stance, swing)

    # -- support phase --------------------------------------------------------------------------

    def support_phase(self, a: np.ndarray, b: np.ndarray, feet: Mapping[str, Any], q_free=None):
        """OMPL's plan of the base motion a -> b (poses) with the contacts ``feet`` (and the
        legs ``q_free`` held in the air at these joints; :class:`planner.support_phase.
        SupportPath`; its ``states`` are dense), or None."""
        margin = np.array([0.08, 0.08, 0.05])
        lo = np.minimum(a[:3], b[:3]) - margin
        hi = np.maximum(a[:3], b[:3]) + margin
        self.ompl_calls += 1
        remaining = self.time_limit - self.elapsed()
        if remaining <= 0.0:
            raise _BackstopError(f"wall-clock backstop {self.time_limit:g} s reached")
        phase = replace(self.phase, time_limit=min(self.phase.time_limit, remaining))
        path = plan_support_phase(
            a,
            b,
            lambda x: self.evaluate(x, feet, q_free).ok,
            lo,
            hi,
            margin=lambda x: self.evaluate(x, feet, q_free).min_margin,
            seed=self.seed * 100003 + self.ompl_calls,
            settings=phase,
            space="pose",
        )
        if path.backstop:
            raise _BackstopError(f"wall-clock backstop {self.time_limit:g} s reached")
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
            self._why = f"support phase: {path.reason}"
            return None
        return path

    # -- swing ----------------------------------------------------------------------------------

    def swing(self, x: np.ndarray, support: Mapping[str, Any], leg: str, old: Any, new: Any,
              q_leg_start: np.ndarray, stance: int):  # fmt: skip
        """Swing states of ``leg`` from ``old`` (p0, normal n0) to ``new`` (p1, n1) at base x, or
        None. The foot moves on straight segments p0 -> a -> b -> p1 through ``swing_states``
        points, tried per clearance c of ``clearances`` (the first whose every state stands,
        reaches and is collision-free):

        - floor swing (``swing_retreat`` r = 0): a = p0 + c n0 + max(0, (p1 - p0) . z) z,
          b = p1 + c n1 + max(0, (p0 - p1) . z) z (z the world's up: over the higher foothold);
        - wall swing (r > 0): a = p0 + c n0 + max(0, r - c n0 . u) u, b likewise from p1, n1
          (u the base's z axis in the world; on a wall, facing it: away from the wall), so the
          foot is at least r farther from the wall at a and b than on its hold and passes the
          holds between at that distance before it comes in onto the new one.
        """
        from robots import solve_leg_ik

        pose = self.pose(x)
        p0, n0 = np.asarray(old.position, float), np.asarray(old.normal, float)
        p1, n1 = np.asarray(new.position, float), np.asarray(new.normal, float)
        up = np.array([0.0, 0.0, 1.0])
        retreat = float(self.s.swing_retreat)
        away = _rotation(x)[:, 2]
        k = max(3, int(self.s.swing_states))
        n_up, n_down = 2, 2
        n_mid = k - n_up - n_down
        for clearance in self.s.clearances:
            if retreat > 0.0:
                a = p0 + clearance * n0 + max(0.0, retreat - clearance * float(n0 @ away)) * away
                b = p1 + clearance * n1 + max(0.0, retreat - clearance * float(n1 @ away)) * away
            else:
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
                length = float(np.linalg.norm(nn))
                # opposite normals (a hold's top to another's underside): the base's z axis
                normals.append(nn / length if length > 1e-6 else away)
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
                    self._why = f"swing at clearance {clearance}: {ik.reason}"
                    break
                q_leg = ik.q_leg
                ev = self.evaluate(x, support, q_free={leg: q_leg})
                if not ev.ok:
                    ok = False
                    self._why = f"swing at clearance {clearance}: {ev.reason}"
                    break
                states.append(self.state(ev, "swing", stance, leg))
            if ok:
                return states
        return None

    # -- expansion ------------------------------------------------------------------------------

    def step_targets(self, node: _Node) -> dict[str, np.ndarray]:
        """leg -> where its next step aims (module docstring, step 1): its nominal foothold on
        the node's support frame translated by ``clip(goal - base, step_length)``, at most one
        step from its current foothold."""
        to_goal = self.goal - node.x[:3]
        dist = float(np.linalg.norm(to_goal))
        advance = to_goal if dist <= self.step else to_goal * (self.step / dist)
        frame = self.frame(node)
        moved = SupportFrame(frame.centroid + advance, frame.normal, frame.rotation)
        nominal = self.body.nominal_feet(moved)
        targets = {}
        for leg, f in node.feet.items():
            current = np.asarray(f.position, dtype=float)
            move = nominal[leg] - current
            length = float(np.linalg.norm(move))
            # the foot goes toward its nominal foothold, one step at most
            targets[leg] = current + move * (self.step / length) if length > self.step else (
                nominal[leg])  # fmt: skip
        return targets

    def candidates(self, node: _Node, leg: str) -> list[int]:
        """Candidate foothold indices for ``leg`` from ``node``, best first."""
        target = self.step_targets(node)[leg]
        current = np.asarray(node.feet[leg].position, dtype=float)
        if self._tree is None:
            return []
        near = np.asarray(self._tree.query_ball_point(current, self.step + 1e-9), dtype=int)
        idx = np.sort(self._clear_index[near]) if near.size else near
        P = self.footholds.position
        if idx.size:
            mask = np.linalg.norm(P[idx] - current, axis=1) >= 0.02
            for other, f in node.feet.items():
                if other != leg:
                    mask &= np.linalg.norm(P[idx] - np.asarray(f.position), axis=1) > 0.06
            idx = idx[mask]
            idx = idx[self._shin_clear(node, leg, idx)]
        # the full step first, then shorter ones (a shorter step can keep a larger margin)
        fractions = self.s.step_fractions
        per = max(1, math.ceil(self.s.candidates / len(fractions)))
        out: list[int] = []
        for fraction in fractions:
            aim = current + fraction * (target - current)
            d = np.linalg.norm(P[idx] - aim, axis=1)
            close = d <= 0.25 * self.step + 0.02
            ranked = idx[close][np.lexsort((idx[close], np.round(d[close], 9)))]
            out.extend(int(i) for i in ranked if int(i) not in out)
            out = out[: per * (fractions.index(fraction) + 1)]
        return out

    def leg_on(self, x: np.ndarray, leg: str, foothold: Any) -> np.ndarray | None:
        """Joints of ``leg`` holding its foot on ``foothold`` from base x (IK), or None. Only
        success matters here: an unreachable target is not refined to its closest approach
        (``refine=False``; that refinement was 70% of the search's time for a1 on the incline,
        where many lean poses are out of reach)."""
        from robots import solve_leg_ik

        ik = solve_leg_ik(
            self.robot, leg, self.pose(x), foothold.position, foothold.normal, refine=False
        )
        return np.asarray(ik.q_leg, dtype=float) if ik.success else None

    def leg_ranking(self, node: _Node) -> list[str]:
        """The legs whose step the search tries from ``node``, in order (module docstring, "Leg
        choice"). The crawl cycle from the last moved leg, with the legs already within their
        arrival slack of the goal last (a step of theirs brings the robot no closer);
        ``"cycle"``: its first leg only; ``"free"``: ranked by the gain
        ``min(|t_L - p_L|, step)`` of each foot's step toward its target t_L (the foot left
        farthest behind first), gains within ``GAIN_TIE`` steps of each other tied and kept in
        the crawl cycle's order."""
        n = len(self.gait)
        cycle = [self.gait[(node.last_leg + 1 + i) % n] for i in range(n)]
        nominal = self.goal_nominal(node)
        slack = self.s.arrival * self.step
        done = {
            leg
            for leg in cycle
            if np.linalg.norm(np.asarray(node.feet[leg].position) - nominal[leg]) <= slack
        }
        if self.leg_order == "cycle":
            return cycle[:1]
        if self.leg_order == "gait":
            return [leg for leg in cycle if leg not in done] + [leg for leg in cycle if leg in done]
        return self._free_ranking(node, cycle, done)

    def _free_ranking(self, node: _Node, cycle=None, done=None) -> list[str]:
        """Every leg, ranked as ``leg_order="free"`` ranks them (:meth:`leg_ranking`)."""
        if cycle is None:
            n = len(self.gait)
            cycle = [self.gait[(node.last_leg + 1 + i) % n] for i in range(n)]
        if done is None:
            nominal = self.goal_nominal(node)
            slack = self.s.arrival * self.step
            done = {
                leg
                for leg in cycle
                if np.linalg.norm(np.asarray(node.feet[leg].position) - nominal[leg]) <= slack
            }
        targets = self.step_targets(node)
        gain = {
            leg: min(self.step, float(np.linalg.norm(targets[leg] - node.feet[leg].position)))
            for leg in cycle
        }
        return sorted(
            cycle,
            key=lambda leg: (
                leg in done,
                -round(gain[leg] / (GAIN_TIE * self.step)),
                cycle.index(leg),
            ),
        )

    def successors(self, node: _Node, stance_index: Callable[[], int]):
        """Children of ``node``, generated lazily one at a time (best first), at most
        ``children``. ``"gait"``/``"cycle"``: the first ranked leg that gives a child gives them
        all; ``"free"``: the children are spread over the ranked legs, round by round (the best
        step of each leg in rank order, then each one's second best, ...). A child of the leg
        ranked r (among those tried) costs ``0.5 r`` more."""
        if self.contact_mode == "three":
            yield from self._three_successors(node, stance_index)
            return
        legs = self.leg_ranking(node)
        made = 0
        if self.leg_order != "free":
            for attempt, leg in enumerate(legs):
                if attempt and made:
                    return
                for child in self._leg_children(node, leg, stance_index, 0.5 * attempt):
                    made += 1
                    yield child
                    if made >= self.s.children:
                        return
            return
        streams = [
            self._leg_children(node, leg, stance_index, 0.5 * rank) for rank, leg in enumerate(legs)
        ]
        yield from _round_robin(streams, self.s.children)

    def _leg_children(self, node: _Node, leg: str, stance_index, penalty: float):
        """The children of ``node`` that step ``leg`` (best lift first), lazily."""
        for item in self._prescore(node, leg):
            _margin, _beta, xb, h, new_feet = item
            key = tuple(sorted((lg, _foothold_key(f)) for lg, f in new_feet.items()))
            if key in self._seen_feet:
                node.reject("these footholds were already reached by another path")
                continue
            self._why = ""
            child = self._transition(node, leg, xb, h, new_feet, stance_index, penalty)
            if child is None:
                node.reject(self._why or "transition failed")
                continue
            self._seen_feet.add(key)
            yield child

    def _lean_order(self, leg: str) -> list[tuple[str, float]]:
        """The lift leans to try: ``("support", beta)`` toward the support feet's centroid, then
        ``("heading", beta)`` along the heading only (the walls hold the body sideways, the
        pitching moment needs a long lean fore or aft), then ``("upright", 0)``: no lean (in a
        chimney at the real torque limits every lean loads the knees of the support feet beyond
        2.7 N m: the lift stands best, margin 0.28, with the body where it was); the family that
        last worked for this leg first."""
        families = {
            "support": [("support", float(b)) for b in self.s.betas],
            "heading": [("heading", float(b)) for b in self.s.heading_betas],
            "upright": [("upright", 0.0)],
        }
        order = ["support", "heading", "upright"]
        used = self._lean_used.get(leg)
        if used in order:
            order.remove(used)
            order.insert(0, used)
        return [lean for name in order for lean in families[name]]

    def _prescore(self, node: _Node, leg: str) -> list:
        """Candidate steps of ``leg``: (lift margin, beta, lift pose, foothold, new feet), best
        lift margin first (module docstring, steps 1-4)."""
        support = {other: f for other, f in node.feet.items() if other != leg}
        centroid = np.mean([np.asarray(f.position, float) for f in support.values()], axis=0)
        scored = []
        candidates = self.candidates(node, leg)
        if not candidates:
            node.reject(f"leg {leg}: no candidate foothold within one step")
        for i in candidates:
            if len(scored) >= self.s.prescore_pool:
                break
            h = self.footholds.foothold(i)
            new_feet = dict(node.feet)
            new_feet[leg] = h
            best = None
            why = None
            leans = self._lean_order(leg)
            for frame_feet in (new_feet, node.feet)[: max(1, int(self.s.lift_frames))]:
                if best is not None:
                    break  # a lift on the feet after the step was found: keep it
                for mode, beta in leans:
                    if best is not None and mode != best[5]:
                        break  # keep to the lean family that worked
                    for over in self.s.over_support:  # the legs' reach (IK only, no evaluation)
                        xb = self.body_pose(node, frame_feet, centroid, beta, mode == "heading",
                                            over)  # fmt: skip
                        q_leg = self.leg_on(xb, leg, node.feet[leg])
                        if q_leg is not None and all(
                            self.leg_on(xb, other, f) is not None for other, f in support.items()
                        ):
                            break
                    if q_leg is None:
                        why = why or f"lift: leg {leg} cannot keep its foothold"
                        continue
                    lift = self.evaluate(xb, support, q_free={leg: q_leg}, touching=(leg,))
                    if not lift.ok:
                        why = why or f"lift: {lift.reason}"
                        continue
                    score = min(lift.min_margin, self.com_term(lift))
                    if best is None or score > best[0] + 1e-9:
                        best = (score, beta, xb, h, new_feet, mode)
                    if score >= self.s.good_margin:
                        break  # good enough: no need to lean further
            if best is not None:
                self._lean_used[leg] = best[5]
                scored.append(best[:5])
            elif why is not None:
                node.reject(why)
        logger.debug(
            "expand depth %d leg %s: %d candidates, %d pre-scored ok",
            node.depth,
            leg,
            len(candidates),
            len(scored),
        )
        # best lift margin first; ties by candidate order (stable sort)
        scored.sort(key=lambda item: -round(item[0], 9))
        return scored

    def _transition(self, node, leg, xb, h, new_feet, stance_index, penalty):
        # the stances with every contact at the lift pose: before lifting and after placing
        for feet, what in ((node.feet, "before lifting"), (new_feet, "after placing")):
            ev = self.evaluate(xb, feet)
            if not ev.ok:
                self._why = f"all feet at the lift pose ({what}): {ev.reason}"
                return None
        phase = self.support_phase(node.x, xb, node.feet)
        if phase is None:
            return None
        k = stance_index()
        self._edge_com = 1.0  # lowered by self.state() for each state of the edge
        states = []
        for x in phase.states[1:]:
            ev = self.evaluate(x, node.feet)
            states.append(self.state(ev, "support", k, None))
        support = {other: f for other, f in node.feet.items() if other != leg}
        old4 = self.evaluate(xb, node.feet)
        q_leg_old = np.asarray(old4.q)[self.robot.leg(leg).q_indices]
        lift = self.evaluate(xb, support, q_free={leg: q_leg_old}, touching=(leg,))
        if not lift.ok:
            self._why = f"lift: {lift.reason}"
            return None
        states.append(self.state(lift, "lift", k, leg))
        swing = self.swing(xb, support, leg, node.feet[leg], h, q_leg_old, k)
        if swing is None:
            return None
        states.extend(swing)
        place = self.evaluate(xb, new_feet)
        states.append(self.state(place, "place", k, leg))
        margins = [s.min_margin for s in states]
        edge_margin = min(margins) if margins else 1.0
        g = (
            node.g
            + 1.0
            + penalty
            + self.s.margin_weight * (1.0 - edge_margin)
            + self.s.com_weight * (1.0 - self._edge_com)
        )
        child = _Node(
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
        child.h = self.heuristic(child)
        return child

    # -- three-contact mode ---------------------------------------------------------------------

    def _gain_order(self, node: _Node, legs: list[str]) -> list[str]:
        """``legs`` ranked as in ``leg_order="free"`` (:meth:`leg_ranking`)."""
        ranking = self._free_ranking(node)
        return [leg for leg in ranking if leg in legs]

    def _lift_order(self, node: _Node, free: str, new_feet, legs: list[str]) -> list[str]:
        """Three-contact mode: the contact legs to lift after placing ``free``, in order:
        ``"free"``: ranked on the feet after the step (:meth:`leg_ranking`); ``"gait"``: the
        crawl cycle after ``free`` (LH placed -> LF lifted, LF -> RH, ...); ``"cycle"``: its
        first only."""
        if self.leg_order == "free":
            return self._gain_order(replace(node, feet=new_feet), legs)
        n = len(self.gait)
        start = self.gait.index(free)
        cycle = [self.gait[(start + 1 + i) % n] for i in range(n)]
        order = [leg for leg in cycle if leg in legs]
        return order[:1] if self.leg_order == "cycle" else order

    def _air_key(self, feet: Mapping[str, Any], air: Mapping[str, Any]) -> tuple:
        return (
            tuple(sorted((lg, _foothold_key(f)) for lg, f in feet.items())),
            tuple(sorted(air)),
        )

    def _three_successors(self, node: _Node, stance_index):
        """Children in the three-contact mode (module docstring, "Three-contact mode"): while
        more than three feet are down, a child lifts one of them into the air (the body moves
        on all of them first); with three down, a child moves the body on those three, places a
        free limb and lifts another contact. Spread over the ranked legs as in ``"free"``."""
        contacts = node.contacts
        if len(contacts) > 3:
            legs = self._gain_order(node, list(contacts))
            streams = [
                self._raise_children(node, leg, stance_index, 0.5 * rank)
                for rank, leg in enumerate(legs)
            ]
        else:
            legs = self._gain_order(node, list(node.air))
            streams = [
                self._place_children(node, leg, stance_index, 0.5 * rank)
                for rank, leg in enumerate(legs)
            ]
        yield from _round_robin(streams, self.s.children)

    def _lift_pose(self, node, feet, support, leg, q_hold, lean_to=None, also=None):
        """The best lift pose for lifting ``leg`` (on its foothold in ``feet``) with ``support``
        down and the legs ``q_hold`` held: (score, pose (7,), q_leg) or None (``_prescore``'s
        leans, toward ``lean_to`` (default the support's centroid), and shifts over the support;
        the frame of the body is that of ``feet``). ``also``: (contacts, held legs) of a stance
        that must be valid at the pose too."""
        centroid = (
            np.mean([np.asarray(f.position, float) for f in support.values()], axis=0)
            if lean_to is None
            else np.asarray(lean_to, dtype=float)
        )
        best, why = None, None
        for mode, beta in self._lean_order(leg):
            if best is not None and mode != best[3]:
                break
            q_leg = None
            for over in self.s.over_support:
                xb = self.body_pose(node, feet, centroid, beta, mode == "heading", over)
                q_leg = self.leg_on(xb, leg, feet[leg])
                if q_leg is not None and all(
                    self.leg_on(xb, other, f) is not None for other, f in support.items()
                ):
                    break
                q_leg = None
            if q_leg is None:
                why = why or f"lift: leg {leg} cannot keep its foothold"
                continue
            lift = self.evaluate(xb, support, q_free={**q_hold, leg: q_leg}, touching=(leg,))
            if not lift.ok:
                why = why or f"lift: {lift.reason}"
                continue
            score = min(lift.min_margin, self.com_term(lift))
            if also is not None:
                other = self.evaluate(xb, *also)
                if not other.ok:
                    why = why or f"before the step at the lift pose: {other.reason}"
                    continue
                score = min(score, other.min_margin, self.com_term(other))
            if best is None or score > best[0] + 1e-9:
                best = (score, xb, q_leg, mode)
            if score >= self.s.good_margin:
                break
        if best is None:
            node.reject(why or f"lift of {leg}: no pose")
            return None
        self._lean_used[leg] = best[3]
        return best[:3]

    def _leg_path(self, x, contacts, held, leg, points, normals, q_leg, stance):
        """Swing states of ``leg`` through the contact points ``points`` (IK from ``q_leg``) at
        base x with ``contacts`` down and the legs ``held`` in the air: (states, q_leg) or None."""
        from robots import solve_leg_ik

        pose = self.pose(x)
        states = []
        for p, n in zip(points, normals, strict=True):
            ik = solve_leg_ik(self.robot, leg, pose, p, n, q_leg_init=q_leg)
            if not ik.success:
                self._why = f"swing of {leg}: {ik.reason}"
                return None
            q_leg = np.asarray(ik.q_leg, dtype=float)
            ev = self.evaluate(x, contacts, q_free={**held, leg: q_leg})
            if not ev.ok:
                self._why = f"swing of {leg}: {ev.reason}"
                return None
            states.append(self.state(ev, "swing", stance, leg))
        return states, q_leg

    def _raise(self, x, contacts, held, leg, foothold, q_leg, stance):
        """Lift ``leg`` off ``foothold`` into the air along its normal (the first clearance that
        is free): (states, q_leg held) or None."""
        p, n = np.asarray(foothold.position, float), np.asarray(foothold.normal, float)
        for clearance in self.s.clearances:
            points = [p + clearance * n * t for t in (0.5, 1.0)]
            path = self._leg_path(x, contacts, held, leg, points, [n, n], q_leg, stance)
            if path is not None:
                return path
        return None

    def _edge_cost(self, node, states, penalty) -> tuple[float, float]:
        margins = [st.min_margin for st in states]
        edge_margin = min(margins) if margins else 1.0
        g = (
            node.g
            + 1.0
            + penalty
            + self.s.margin_weight * (1.0 - edge_margin)
            + self.s.com_weight * (1.0 - self._edge_com)
        )
        return g, edge_margin

    def _raise_children(self, node: _Node, leg: str, stance_index, penalty: float):
        """Three-contact mode, more than three feet down: move the body on them to a pose where
        ``leg`` lifts, lift it and hold it in the air (at most one child)."""
        contacts = node.contacts
        key = self._air_key(node.feet, {**node.air, leg: None})
        if key in self._seen_feet:
            return
        support = {lg: f for lg, f in contacts.items() if lg != leg}
        found = self._lift_pose(node, node.feet, support, leg, node.air)
        if found is None:
            return
        _score, xb, q_leg = found
        self._why = ""
        if not self.evaluate(xb, contacts, node.air).ok:
            node.reject("lift pose with every foot down: not valid")
            return
        phase = self.support_phase(node.x, xb, contacts, node.air)
        if phase is None:
            node.reject(self._why or "support phase failed")
            return
        k = stance_index()
        self._edge_com = 1.0
        states = [
            self.state(self.evaluate(x, contacts, node.air), "support", k, _held_leg(node.air))
            for x in phase.states[1:]
        ]
        lift = self.evaluate(xb, support, q_free={**node.air, leg: q_leg}, touching=(leg,))
        states.append(self.state(lift, "lift", k, leg))
        raised = self._raise(xb, support, node.air, leg, node.feet[leg], q_leg, k)
        if raised is None:
            node.reject(self._why or "raise failed")
            return
        states.extend(raised[0])
        g, edge_margin = self._edge_cost(node, states, penalty)
        child = _Node(
            feet=dict(node.feet), x=np.asarray(xb, dtype=float),
            q=np.asarray(states[-1].q, dtype=float), states=states, parent=node, g=g,
            last_leg=self.gait.index(leg), depth=node.depth + 1,
            min_margin=min(edge_margin, node.min_margin), phase=phase,
            air={**node.air, leg: raised[1]},
        )  # fmt: skip
        child.h = self.heuristic(child)
        self._seen_feet.add(key)
        yield child

    def _place_children(self, node: _Node, free: str, stance_index, penalty: float):
        """Three-contact mode, three feet down: the body moves on them to B, the free limb
        ``free`` is placed on a candidate foothold h, and the contact leg left farthest behind
        that can lift at B is lifted and held in the air. Children lifting a leg that still
        needs a step (outside its arrival slack, :meth:`excess` > 0) come first, then the best
        lift: the next step places the lifted leg, so lifting an arrived one wastes it (on flat
        solo12 ranked by score alone the search shuffled the left legs and never moved RH)."""
        contacts = node.contacts
        held = {lg: q for lg, q in node.air.items() if lg != free}
        scored = []
        candidates = self.candidates(node, free)
        if not candidates:
            node.reject(f"leg {free}: no candidate foothold within one step")
        for i in candidates:
            if len(scored) >= self.s.prescore_pool:
                break
            h = self.footholds.foothold(i)
            new_feet = dict(node.feet)
            new_feet[free] = h
            four = {**contacts, free: h}
            for lifted in self._lift_order(node, free, new_feet, [lg for lg in four if lg != free]):
                if self._air_key(new_feet, {**held, lifted: None}) in self._seen_feet:
                    continue
                rest = {lg: f for lg, f in four.items() if lg != lifted}
                # the body must stand on the three feet before the step and on the three after
                # it: lean toward the middle of the two triangles (they share two feet)
                shared = [np.asarray(f.position, float) for lg, f in contacts.items()
                          if lg != lifted]  # fmt: skip
                middle = 0.5 * (np.asarray(h.position, float) + contacts[lifted].position)
                lean_to = np.mean([*shared, middle], axis=0)
                found = self._lift_pose(node, new_feet, rest, lifted, held, lean_to,
                                        (contacts, node.air))  # fmt: skip
                if found is not None and self.leg_on(found[1], free, h) is not None:
                    arrived = self.excess(replace(node, feet=new_feet))[lifted] <= 0.0
                    scored.append((arrived, found[0], found[1], h, new_feet, lifted, found[2]))
                    break
        # lifting a leg that still needs a step first (the next step places it), then by score
        scored.sort(key=lambda item: (item[0], -round(item[1], 9)))
        for _arrived, _score, xb, h, new_feet, lifted, q_lifted in scored:
            key = self._air_key(new_feet, {**held, lifted: None})
            if key in self._seen_feet:
                node.reject("these footholds were already reached by another path")
                continue
            self._why = ""
            child = self._place_transition(node, free, held, xb, h, new_feet, lifted, q_lifted,
                                           stance_index, penalty)  # fmt: skip
            if child is None:
                node.reject(self._why or "transition failed")
                continue
            self._seen_feet.add(key)
            yield child

    def _place_transition(self, node, free, held, xb, h, new_feet, lifted, q_lifted,
                          stance_index, penalty):  # fmt: skip
        import robots

        contacts = node.contacts
        four = {**contacts, free: h}
        rest = {lg: f for lg, f in four.items() if lg != lifted}
        at_b = self.evaluate(xb, contacts, node.air)
        if not at_b.ok:
            self._why = f"three feet at the new pose: {at_b.reason}"
            return None
        for feet, q_free, what in ((four, held, "after placing"),):
            ev = self.evaluate(xb, feet, q_free)
            if not ev.ok:
                self._why = f"four feet at the new pose ({what}): {ev.reason}"
                return None
        phase = self.support_phase(node.x, xb, contacts, node.air)
        if phase is None:
            return None
        k = stance_index()
        self._edge_com = 1.0
        states = [
            self.state(self.evaluate(x, contacts, node.air), "support", k, free)
            for x in phase.states[1:]
        ]
        # the free limb: from where it is held, over the foothold, down onto it
        i = self.robot.leg_names.index(free)
        n1, p1 = np.asarray(h.normal, float), np.asarray(h.position, float)
        foot = robots.foot_positions_in_world(self.robot, at_b.q)[i]
        p0 = foot - float(self.robot.legs[i].foot_radius) * n1
        up = np.array([0.0, 0.0, 1.0])
        path = None
        for clearance in self.s.clearances:
            above = p1 + clearance * n1 + max(0.0, float((p0 - p1) @ up)) * up
            n_mid = max(1, int(self.s.swing_states) - 2)
            points = [p0 + (above - p0) * (j / n_mid) for j in range(1, n_mid + 1)]
            points.append(above + (p1 - above) * 0.5)  # then down onto h: the place state
            q_free_leg = np.asarray(node.air[free], dtype=float)
            path = self._leg_path(xb, contacts, held, free, points, [n1] * len(points),
                                  q_free_leg, k)  # fmt: skip
            if path is not None:
                break
        if path is None:
            return None
        states.extend(path[0])
        place = self.evaluate(xb, four, held)
        if not place.ok:
            self._why = f"place: {place.reason}"
            return None
        states.append(self.state(place, "place", k, free))
        q_lift = np.asarray(place.q)[self.robot.leg(lifted).q_indices]
        lift = self.evaluate(xb, rest, q_free={**held, lifted: q_lift}, touching=(lifted,))
        if not lift.ok:
            self._why = f"lift of {lifted}: {lift.reason}"
            return None
        states.append(self.state(lift, "lift", k, lifted))
        raised = self._raise(xb, rest, held, lifted, four[lifted], q_lift, k)
        if raised is None:
            return None
        states.extend(raised[0])
        g, edge_margin = self._edge_cost(node, states, penalty)
        child = _Node(
            feet=dict(new_feet), x=np.asarray(xb, dtype=float),
            q=np.asarray(states[-1].q, dtype=float), states=states, parent=node, g=g,
            last_leg=self.gait.index(free), depth=node.depth + 1,
            min_margin=min(edge_margin, node.min_margin), phase=phase,
            air={**held, lifted: raised[1]},
        )  # fmt: skip
        child.h = self.heuristic(child)
        return child

    def final_approach(self, node: _Node, stance_index) -> _Node | None:
        """A support phase from the node's base onto the goal position (same contacts), the body
        oriented on the node's feet."""
        if np.linalg.norm(self.goal - node.x[:3]) > self.step:
            return None
        # arrive standing: every foot near its nominal foothold at the goal
        if self.feet_to_goal(node) > self.s.arrival * self.step:
            return None
        xg = np.concatenate([self.goal, self.body_pose(node, node.feet)[3:]])
        contacts, air = node.contacts, node.air
        goal_ev = self.evaluate(xg, contacts, air)
        if not goal_ev.ok:
            node.reject(f"final approach: the goal pose: {goal_ev.reason}")
            return None
        self._why = ""
        phase = self.support_phase(node.x, xg, contacts, air)
        if phase is None:
            node.reject(f"final approach: {self._why}")
            return None
        k = stance_index()
        states = [
            self.state(self.evaluate(x, contacts, air), "support", k, _held_leg(air))
            for x in phase.states[1:]
        ]
        final = _Node(
            air=dict(air),
            feet=dict(node.feet), x=xg, q=np.asarray(states[-1].q) if states else node.q,
            states=states, parent=node, g=node.g + 0.5, last_leg=node.last_leg,
            depth=node.depth,
            min_margin=min([node.min_margin, *[s.min_margin for s in states]]),
            phase=phase,
        )  # fmt: skip
        final.h = 0.0
        return final

    # -- best-first -----------------------------------------------------------------------------

    def feet_to_goal(self, node: _Node) -> float:
        """Largest distance of a foot to its nominal foothold at the goal (m)."""
        nominal = self.goal_nominal(node)
        return max(
            float(np.linalg.norm(np.asarray(f.position) - nominal[leg]))
            for leg, f in node.feet.items()
        )

    def distance(self, node: _Node) -> float:
        return float(np.linalg.norm(node.x[:3] - self.goal))

    def excess(self, node: _Node) -> dict[str, float]:
        """leg -> e = d - a: distance d of its foot (of a leg held in the air: the foothold it
        left) to its nominal foothold at the goal, less the arrival slack a = ``arrival * step``
        (m; e <= 0: the foot has arrived)."""
        nominal = self.goal_nominal(node)
        slack = self.s.arrival * self.step
        return {
            leg: float(np.linalg.norm(np.asarray(f.position) - nominal[leg])) - slack
            for leg, f in node.feet.items()
        }

    def heuristic(self, node: _Node) -> float:
        """Steps still needed. A foot at distance d from its nominal foothold at the goal needs
        no step within the arrival slack a = ``arrival * step`` and at least
        ``ceil((d - a) / step)`` steps beyond it, counted smoothly with e = d - a > 0 as
        ``0.5 min(1, e / 2 cm) + 0.5 min(e, step) / step + max(0, e - step) / step`` (one step
        once the foot is a step length outside the slack, half of one just outside it, so that a
        short step toward the goal lowers h too); plus the final approach (1/2) while the base is
        not at the goal. A full step of one foot lowers h by about one."""
        excess = self.excess(node)
        steps = 0.0
        for e in excess.values():
            if e > 0.0:
                steps += (
                    0.5 * min(1.0, e / 0.02)
                    + 0.5 * min(e, self.step) / self.step
                    + max(0.0, e - self.step) / self.step
                )
        approach = 0.5 if self.distance(node) > self.tolerance else 0.0
        return steps + approach

    def run(self, progress: Callable[[SearchProgress], None] | None) -> SearchResult:
        start_distance = float(np.linalg.norm(self.x0[:3] - self.goal))
        counter = itertools.count()
        stances = itertools.count(1)
        created = 1
        expansions = 0
        pruned = 0
        try:
            start_ev = self.evaluate(self.x0, self.scenario.start.footholds)
        except (_OutOfBudgetError, _BackstopError) as e:  # a 0 s backstop
            stage = "budget" if isinstance(e, _OutOfBudgetError) else "backstop"
            failure = PlanFailure(stage, None, f"no plan: {e} before the start was evaluated")
            return self._result(None, failure, 0, 0, start_distance, pruned)
        if not start_ev.ok:
            failure = PlanFailure(
                "start", start_ev.reason, f"no plan: start stance infeasible: {start_ev.reason}"
            )
            return self._result(None, failure, 0, 0, start_distance, pruned)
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
        root.h = self.heuristic(root)
        self._seen_feet.add(tuple(sorted((lg, _foothold_key(f)) for lg, f in root.feet.items())))
        w = float(self.s.heuristic_weight)
        heap: list[tuple[float, int, _Node]] = [(w * root.h, next(counter), root)]
        best = root
        best_h = root.h

        def next_stance() -> int:
            return next(stances)

        def report() -> None:
            if progress is not None:
                progress(SearchProgress(expansions, created, self.distance(best), start_distance,
                                        self.elapsed(), self.time_limit, self.evaluations,
                                        self.max_expansions, self.max_evaluations))  # fmt: skip

        stop: tuple[str, str] | None = None
        try:
            while heap:
                if expansions >= self.max_expansions:
                    raise _OutOfBudgetError(f"{expansions} expansions done (budget)")
                if self.elapsed() > self.time_limit:
                    raise _BackstopError(f"wall-clock backstop {self.time_limit:g} s reached")
                f_node, _, node = heapq.heappop(heap)
                if node.h > best_h + self.s.backtrack:
                    pruned += 1  # bounded backtracking: too far behind the best node
                    continue
                if node.successors is None:  # first visit: goal test, final approach
                    if self.distance(node) <= self.tolerance:
                        return self._result(node, None, created, expansions, start_distance,
                                            pruned)  # fmt: skip
                    final = self.final_approach(node, next_stance)
                    if final is not None and self.distance(final) <= self.tolerance:
                        return self._result(final, None, created + 1, expansions,
                                            start_distance, pruned)  # fmt: skip
                    node.successors = self.successors(node, next_stance)
                expansions += 1
                child = next(node.successors, None)
                logger.debug(
                    "expansion %d: node step %d, h %.2f, f %.2f, %.3f m to go -> %s",
                    expansions, node.depth, node.h, f_node, self.distance(node),
                    "closed" if child is None else f"child h {child.h:.2f}, g {child.g:.2f}",
                )  # fmt: skip
                if child is None:
                    logger.debug("  rejections: %s", dict(node.rejections.most_common(4)))
                    report()
                    continue  # no (more) children: the node is closed
                # the node goes back with a sibling penalty: its next child is tried later
                heapq.heappush(heap, (f_node + self.s.sibling_penalty, next(counter), node))
                created += 1
                best_h = min(best_h, child.h)
                if (self.distance(child), child.g) < (self.distance(best), best.g):
                    best = child
                if self.distance(child) <= self.tolerance:
                    return self._result(child, None, created, expansions, start_distance, pruned)
                heapq.heappush(heap, (child.g + w * child.h, next(counter), child))
                report()
        except _OutOfBudgetError as e:
            stop = ("budget", str(e))
        except _BackstopError as e:
            stop = ("backstop", str(e))
        if stop is None:
            stop = ("frontier", "no stance within the backtracking window has a valid child left")
        stage, why = stop
        check, children = self._frontier(best)
        message = (
            f"no plan: {why}; got {self.distance(best):.3f} m from the goal "
            f"(start {start_distance:.3f} m, tolerance {self.tolerance:.3f} m) "
            f"after {best.depth} steps, {created} stances, {expansions} expansions, "
            f"{self.evaluations} evaluations; {children}"
        )
        return self._result(best, PlanFailure(stage, check, message), created, expansions,
                            start_distance, pruned)  # fmt: skip

    def _frontier(self, best: _Node) -> tuple[str | None, str]:
        """The first failing check of the best node's children and a summary of them."""
        if not best.rejections:
            return None, (
                f"the best stance (step {best.depth}) had no rejected children"
                + (" (not expanded yet)" if best.successors is None else "")
            )
        top = best.rejections.most_common(3)
        text = "; ".join(f"{n}x {best.examples[kind]}" for kind, n in top)
        return best.examples[top[0][0]], f"the best stance (step {best.depth}) failed: {text}"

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
            "space": "SE3 (R^3 x SO(3))",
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

    def _result(self, node, failure, created, expansions, start_distance, pruned) -> SearchResult:
        states = node.plan_states() if node is not None else []
        states = self.evaluator.complete_plan_states(states)  # exact CoM margins, one batch
        seconds = self.elapsed()
        plan_distance = self.distance(node) if node is not None else start_distance
        success = failure is None
        if success:
            message = (
                f"plan found: {node.depth} steps, {len(states)} states, min margin "
                f"{min(s.min_margin for s in states):.3f}, {plan_distance:.3f} m from the goal, "
                f"{expansions} expansions, {self.evaluations} evaluations, {seconds:.1f} s"
            )
        else:
            message = failure.message
        summary = {
            "success": bool(success),
            "message": message,
            "failure": None if failure is None else failure.to_dict(),
            "stances": int(created),
            "steps": 0 if node is None else int(node.depth),
            "states": len(states),
            "expansions": int(expansions),
            "evaluations": int(self.evaluations),
            "pruned": int(pruned),
            "max_expansions": int(self.max_expansions),
            "max_evaluations": int(self.max_evaluations),
            "min_margin": min((s.min_margin for s in states), default=None),
            "seconds": seconds,
            "time_limit": self.time_limit,
            "distance_to_goal": plan_distance,
            "start_distance": start_distance,
            "gait": list(self.gait),
            "leg_order": self.leg_order,
            "contact_mode": self.contact_mode,
            "step_length": self.step,
            "body_alignment": float(self.s.body_alignment),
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
            evaluations=int(self.evaluations),
            failure=failure,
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
        overrides: fields of :class:`SearchSettings` (``max_expansions=200``, ``seed=3``, ...).

    Returns:
        :class:`SearchResult`; a search that does not reach the goal is a result with
        ``success = False``, the best partial plan, a message of how far it got and a
        :class:`PlanFailure` saying why.
    """
    if isinstance(scenario, str):
        from scenarios import load_scenario

        scenario = load_scenario(scenario)
    settings = replace(settings or SearchSettings(), **overrides)
    try:
        return _Search(scenario, settings).run(progress)
    finally:
        # one full collection for the whole search: the OMPL objects of its support phases
        # that outlived their phase's young-generation collection (planner.support_phase)
        gc.collect()
