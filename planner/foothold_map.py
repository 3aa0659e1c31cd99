"""Foothold maps: every combination of candidate footholds scored by its optimal margin.

For a base pose and a swing leg, each *support* leg gets a set of candidate footholds; every
combination of one candidate per support leg is a stance, and all of them are solved in one call
of the forcedist batch solver. The map gives, per candidate foothold, the best margin of any
standable stance that uses it, and the best stances overall.

Candidates of a leg (documented limits, so that the number of combinations stays ~1e4-1e5):
the terrain is sampled on a grid of ``spacing`` (:func:`scenarios.sample_footholds`) inside the
ball of radius ``radius`` around the leg's *nominal foothold* (the closest terrain point to the
contact point of the reference joints at this base pose); the samples the leg reaches within its
joint limits are kept (:func:`scenarios.reachable_footholds`, IK once per candidate); if more than
``max_candidates`` remain, the ``max_candidates`` closest to the nominal foothold are kept. With
the defaults (radius 0.12 m, at most 30 candidates) a quadruped's 3-leg map has at most 27,000
stances.

Statics per combination without a Pinocchio call: per candidate, :func:`robots.leg_statics` gives
the leg subtree's mass m_l and centre of mass c_l, its foot Jacobian J_l (3 x n_l, world axes) and
its gravity torque g_l. With the trunk (everything not below a leg joint: mass m_0, CoM fixed in
the base frame, :func:`robots.torques.trunk_statics`) and the swinging legs (fixed joints):

    c = (m_0 c_0 + sum_l m_l c_l) / m,        F_O = m g + F_payload,
    M_O = (c - o) x m g + M_payload           (about the base origin o, world axes)
    tau_l = g_l - J_l^T F_l                  (ground force F_l on foot l, per leg joint; J_l of
                                               the contact point, J_lin + r [n]x J_ang)
    |tau_l| <= tau_max  <=>  [J_l^T; -J_l^T] F_l <= [tau_max + g_l; tau_max - g_l]

exactly what :func:`robots.body_wrench` and :func:`robots.joint_torques` compute for the assembled
configuration (leg subtrees are disjoint, so g and J^T F split by leg). Contact positions are
``r_i = p_i - o`` (the frame of :mod:`planner.stance`). Every candidate's torque limits are its
foot's linear force limits (the last line, :func:`planner.stance.torque_limit_rows`), inside the
batch solve: the margins are the optimal margins under the robot's actuator limits.

The best stances carry their CoM margin (:mod:`planner.com_margin`, exact, one batch for the
candidates of the final ranking): the stances are ranked by margin against slip, ties by the
mean margin, then those whose CoM margin meets the evaluator's ``min_com_margin`` before those
that do not, ties by CoM margin. Computing the CoM margin of every stance of a 27,000-stance map
would cost minutes; the per-candidate heat map shows the best margin against slip.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

import robots
import scenarios
from forcedist.opening import check_opening
from forcedist.progress import ProgressTask, progress_task
from planner.com_margin import com_margins
from planner.errors import FootholdMapError, UnknownLegError
from planner.stance import (
    TORQUE_SLACK,
    BatchForces,
    Stance,
    StanceEvaluation,
    StanceEvaluator,
    contacts_and_wrench_json,
    solve_stances_batch,
    torque_limit_rows,
)
from robots.robot import GRAVITY
from robots.torques import trunk_statics
from scenarios.scenario import Foothold

__all__ = [
    "BestStance",
    "FootholdCandidates",
    "FootholdMap",
    "SwingMap",
    "build_foothold_map",
    "leg_candidates",
    "load_share",
    "solve_stances_batch",
]

logger = logging.getLogger(__name__)

Progress = Callable[[str, int, int], None]

DEFAULT_RADIUS = 0.12
DEFAULT_MAX_CANDIDATES = 30

#: Chunks of the batch solve when progress is reported (:func:`_solve_in_chunks`).
MIN_CHUNK = 16
MAX_CHUNK = 16384
CHUNK_SECONDS = 0.5


# -- results --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FootholdCandidates:
    """The candidate footholds of one leg at one base pose, with their IK and leg statics.

    Attributes:
        leg: leg name.
        nominal_in_world: (3,) the leg's nominal foothold (closest terrain point to the
            reference contact point).
        positions: (R, 3) contact points (world); normals: (R, 3) outward unit normals;
        mu: (R,) friction coefficients; surfaces: (R,) surface names.
        q_leg: (R, n) joint angles reaching each candidate (leg joint order).
        jacobians_in_world: (R, 3, n) Jacobians of the contact point fixed on the foot sphere,
            ``J_lin + r [n]x J_ang`` (world axes, leg joint columns).
        gravity_torques: (R, n) gravity torques g_l of the leg joints.
        masses: (R,) leg subtree mass (the same for every candidate);
        coms_in_world: (R, 3) leg subtree centres of mass.
        footholds: the candidates as a :class:`scenarios.FootholdSet`.
        limit_matrices, limit_bounds: (R, m, 3) and (R, m) the leg's torque limits as force
            limits of each candidate (:func:`planner.stance.torque_limit_rows`), ``None``
            when the evaluator has no torque limits.
    """

    leg: str
    nominal_in_world: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    mu: np.ndarray
    surfaces: tuple[str, ...]
    q_leg: np.ndarray
    jacobians_in_world: np.ndarray
    gravity_torques: np.ndarray
    masses: np.ndarray
    coms_in_world: np.ndarray
    footholds: Any = None
    limit_matrices: np.ndarray | None = None
    limit_bounds: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.positions.shape[0])


@dataclass(frozen=True)
class SwingMap:
    """All stances of one swing leg: one row per combination of support candidates.

    Attributes:
        swing_leg: the lifted leg.
        support_legs: the contact legs (contact order, the robot's leg order).
        combos: (N, k) index of each support leg's candidate in
            ``FootholdMap.candidates[leg]``.
        force_in_world: (N, 3) F_O; moment_about_base_in_world: (N, 3) M_O (about the base
            origin, world axes).
        com_in_world: (N, 3) whole-body centre of mass.
        feasible: (N,) a force solution exists.
        opening_scale: (N,) s* (nan when infeasible).
        forces_in_world: (N, k, 3) contact forces (nan when infeasible).
        margins: (N, k) margins against slip, Eq. (24) (nan when infeasible).
        min_margin: (N,) min_i N_i (-inf when infeasible).
        torque_ok: (N,) every joint torque within its effort limit (False when infeasible).
        standable: (N,) feasible and torque_ok.
        q_swing: joints of the swinging leg (lifted, see ``swing_height``).
        tether_forces_in_world: (N, t, 3) the evaluator's tethers' cable forces (nan when
            infeasible), ``None`` without tethers; they are contacts of every stance, after the
            feet (:mod:`planner.stance`).
    """

    swing_leg: str
    support_legs: tuple[str, ...]
    combos: np.ndarray
    force_in_world: np.ndarray
    moment_about_base_in_world: np.ndarray
    com_in_world: np.ndarray
    feasible: np.ndarray
    opening_scale: np.ndarray
    forces_in_world: np.ndarray
    margins: np.ndarray
    min_margin: np.ndarray
    torque_ok: np.ndarray
    q_swing: np.ndarray | None = None
    tether_forces_in_world: np.ndarray | None = None

    @property
    def standable(self) -> np.ndarray:
        return self.feasible & self.torque_ok

    def __len__(self) -> int:
        return int(self.combos.shape[0])


@dataclass(frozen=True)
class BestStance:
    """One of the best stances of a map, with the numbers the batch computed for it.

    ``evaluation`` is the full :meth:`StanceEvaluator.evaluate` of the same stance (IK, collision,
    Pinocchio wrench, exact forces, torques) when the map verified it, else ``None``.
    ``com_margin``: its CoM margin (m, :mod:`planner.com_margin`), ``None`` when not computed.
    ``tether_forces_in_world``: (t, 3) the cable forces of the evaluator's tethers (``None``
    without tethers).
    """

    swing_leg: str
    legs: tuple[str, ...]
    candidate_indices: tuple[int, ...]
    positions: np.ndarray
    normals: np.ndarray
    mu: np.ndarray
    priorities: np.ndarray
    force_in_world: np.ndarray
    moment_about_base_in_world: np.ndarray
    forces_in_world: np.ndarray
    margins: np.ndarray
    min_margin: float
    opening_scale: float
    q: np.ndarray
    evaluation: StanceEvaluation | None = None
    com_margin: float | None = None
    tether_forces_in_world: np.ndarray | None = None

    def moment_about_world_origin(self) -> np.ndarray:
        """``M_W = M_O + o x F_O`` with o the base origin."""
        return self.moment_about_base_in_world + np.cross(self.q[:3], self.force_in_world)

    def to_dict(self) -> dict[str, Any]:
        """``{"contacts": [{"leg", "position", "normal", "mu", "priority"}], "wrench": {"force",
        "moment"}, "forces", "margins", "opening_scale", "com_margin"}`` (world frame, moment
        about the world origin): the keys of the ``stanceplan score --json`` contract
        (``com_margin`` added, m, ``null`` when not computed; ``tether_forces`` (t, 3) added
        when the robot is held by tethers)."""
        out = {
            **contacts_and_wrench_json(
                self.legs,
                self.positions,
                self.normals,
                self.mu,
                self.priorities,
                self.force_in_world,
                self.moment_about_world_origin(),
            ),
            "forces": self.forces_in_world.tolist(),
            "margins": self.margins.tolist(),
            "opening_scale": float(self.opening_scale),
            "com_margin": None
            if self.com_margin is None or not math.isfinite(self.com_margin)
            else float(self.com_margin),
        }
        if self.tether_forces_in_world is not None:  # (t, 3), with tethers only
            out["tether_forces"] = self.tether_forces_in_world.tolist()
        return out


@dataclass(frozen=True)
class FootholdMap:
    """Per-candidate best margins and the best stances for one base pose.

    Attributes:
        robot_name: the robot.
        base_pose: the base pose of every stance.
        swing_leg: the swing leg when one was asked for, ``None`` when each leg swung in turn.
        candidates: leg -> :class:`FootholdCandidates`.
        maps: one :class:`SwingMap` per swing leg.
        best_margin: leg -> (R,) best min margin of any standable stance using the candidate
            (-inf when none).
        best: the best stances overall, best first.
        evaluated: number of stances solved; seconds: wall time of the whole map.
        margin_threshold: the scenario's threshold (for display).
        stances_total: number of stances of the candidates (one candidate per support leg,
            summed over the swing legs); more than ``evaluated`` when a time budget kept a
            sample (``build_foothold_map(time_budget=...)``), 0 when not recorded.
    """

    robot_name: str
    base_pose: Any
    swing_leg: str | None
    candidates: Mapping[str, FootholdCandidates]
    maps: tuple[SwingMap, ...]
    best_margin: Mapping[str, np.ndarray]
    best: tuple[BestStance, ...]
    evaluated: int
    seconds: float
    margin_threshold: float = 0.0
    stances_total: int = 0

    def to_dict(self) -> dict[str, Any]:
        """The JSON of ``stanceplan score --json`` (world frame, moment about the world origin):

        ``{"base", "swing_leg", "evaluated", "stances_total", "seconds", "candidates": [{"leg",
        "position", "normal", "mu", "best_margin"}], "best": [...]}``; ``best_margin`` is
        ``null`` when no stance using the candidate stands.
        """
        candidates = []
        for leg, cand in self.candidates.items():
            margins = self.best_margin[leg]
            for i in range(len(cand)):
                value = float(margins[i])
                candidates.append(
                    {
                        "leg": leg,
                        "position": cand.positions[i].tolist(),
                        "normal": cand.normals[i].tolist(),
                        "mu": float(cand.mu[i]),
                        "best_margin": value if math.isfinite(value) else None,
                    }
                )
        pose = self.base_pose
        return {
            "base": {
                "position": np.asarray(pose.position, dtype=float).tolist(),
                "quaternion": np.asarray(pose.quaternion, dtype=float).tolist(),
            },
            "swing_leg": self.swing_leg,
            "evaluated": int(self.evaluated),
            "stances_total": int(self.stances_total),
            "seconds": float(self.seconds),
            "candidates": candidates,
            "best": [b.to_dict() for b in self.best],
        }


# -- candidates ---------------------------------------------------------------------------------


class _RobotStatics:
    """Per-robot constants: total mass, gravity vector, the trunk's mass and CoM (base frame)."""

    def __init__(self, robot: Any) -> None:
        identity = robots.BasePose(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
        trunk = trunk_statics(robot, identity)
        self.mass = float(robot.mass)
        self.gravity = np.asarray(GRAVITY, dtype=float)
        self.rest_mass = float(trunk.mass)
        self.rest_com_in_base = np.asarray(trunk.com_in_world, dtype=float)


def _nominal_foothold(evaluator: StanceEvaluator, leg: str, base_pose: Any) -> np.ndarray:
    robot = evaluator.robot
    q = evaluator.q_reference.copy()
    q[:7] = base_pose.q7
    feet = robots.foot_positions_in_world(robot, q)
    foot = feet[list(robot.leg_names).index(leg)]
    closest = evaluator.terrain.closest_points(foot[None, :])
    return np.asarray(closest.position[0], dtype=float)


def leg_candidates(
    evaluator: StanceEvaluator,
    leg: str,
    base_pose: Any,
    spacing: float,
    radius: float = DEFAULT_RADIUS,
    max_candidates: int = DEFAULT_MAX_CANDIDATES,
    footholds: Any = None,
) -> FootholdCandidates:
    """The reachable candidate footholds of ``leg`` (see the module docstring for the limits).

    ``footholds`` (a :class:`scenarios.FootholdSet`) replaces the sampling: exactly these
    candidates are tried (the reachable ones kept, no radius or count limit), e.g. to compare
    maps of different base poses on the same footholds.
    """
    robot = evaluator.robot
    terrain = evaluator.terrain
    if terrain is None:
        raise FootholdMapError("a foothold map needs a terrain to sample footholds on")
    if not (spacing > 0.0 and radius > 0.0 and max_candidates >= 1):
        raise FootholdMapError(
            f"spacing and radius must be > 0 and max_candidates >= 1, got spacing={spacing}, "
            f"radius={radius}, max_candidates={max_candidates}"
        )
    nominal = _nominal_foothold(evaluator, leg, base_pose)
    if footholds is None:
        region = np.array([nominal - radius, nominal + radius])
        sampled = scenarios.sample_footholds(terrain, spacing, region=region)
    else:
        sampled = footholds
        max_candidates = len(footholds) + 1
    positions = np.asarray(sampled.position, dtype=float).reshape(-1, 3)
    distance = np.linalg.norm(positions - nominal, axis=1)
    inside = np.flatnonzero(distance <= (radius if footholds is None else np.inf))
    n_joints = len(robot.leg(leg).q_indices)
    if inside.size:
        reach = scenarios.reachable_footholds(
            robot,
            leg,
            base_pose,
            sampled.subset(inside),
            q_leg_init=evaluator.q_reference[robot.leg(leg).q_indices],
        )
        keep = inside[np.asarray(reach.indices, dtype=int)]
        q_leg = np.asarray(reach.q_leg, dtype=float).reshape(-1, n_joints)
    else:
        keep = np.zeros(0, dtype=int)
        q_leg = np.zeros((0, n_joints))
    if keep.size > max_candidates:
        order = np.argsort(distance[keep], kind="stable")[:max_candidates]
        order.sort()
        keep, q_leg = keep[order], q_leg[order]
    names = tuple(sampled.surface_names)
    surfaces = tuple(names[int(i)] for i in np.asarray(sampled.surface_index)[keep])
    R = keep.size
    normals = np.asarray(sampled.normal, dtype=float).reshape(-1, 3)[keep]
    jac = np.zeros((R, 3, n_joints))
    grav = np.zeros((R, n_joints))
    mass = np.zeros(R)
    com = np.zeros((R, 3))
    for r in range(R):
        statics = robots.leg_statics(robot, leg, base_pose, q_leg[r])
        jac[r] = statics.contact_jacobian(normals[r])
        grav[r] = statics.gravity_torque
        mass[r] = statics.mass
        com[r] = statics.com_in_world
    limit_matrices = limit_bounds = None
    if evaluator.torque_limits:
        spec = robot.leg(leg)
        rows = [
            torque_limit_rows(grav[r], jac[r][None], [np.arange(n_joints)], [spec.effort_limits])
            for r in range(R)
        ]
        m_rows = max((a.shape[1] for a, _ in rows), default=2 * n_joints)
        limit_matrices = np.zeros((R, m_rows, 3))
        limit_bounds = np.zeros((R, m_rows))
        for r, (a, b) in enumerate(rows):
            limit_matrices[r, : a.shape[1]] = a[0]
            limit_bounds[r, : a.shape[1]] = b[0]
    return FootholdCandidates(
        leg=leg,
        nominal_in_world=nominal,
        positions=positions[keep],
        normals=normals,
        mu=np.asarray(sampled.mu, dtype=float).reshape(-1)[keep],
        surfaces=surfaces,
        q_leg=q_leg,
        jacobians_in_world=jac,
        gravity_torques=grav,
        masses=mass,
        coms_in_world=com,
        footholds=sampled.subset(keep),
        limit_matrices=limit_matrices,
        limit_bounds=limit_bounds,
    )


# -- the map --------------------------------------------------------------------------------------


def _solve_in_chunks(
    task: ProgressTask | None,
    deadline: float | None,
    positions: np.ndarray,
    normals: np.ndarray,
    mu: np.ndarray,
    priorities: np.ndarray,
    force: np.ndarray,
    moment: np.ndarray,
    opening: str,
    max_force: Any,
    limit_matrices: np.ndarray | None = None,
    limit_bounds: np.ndarray | None = None,
) -> tuple[np.ndarray, BatchForces]:
    """:func:`solve_stances_batch` of the N stances in chunks, ``task`` advanced after each.

    Returns ``(rows, forces)``: the rows solved (increasing) and their results. Without a
    ``deadline`` (a ``time.monotonic()`` value) every row is solved. With one, the rows are
    solved in a fixed pseudo-random order (seed 0) until the deadline, so the rows solved are a
    uniform sample of the map whatever the deadline cuts off (the same rows for the same count).

    The chunk size adapts to the measured rate (about :data:`CHUNK_SECONDS` per chunk, between
    :data:`MIN_CHUNK` and :data:`MAX_CHUNK` stances): the fast kernels solve ~1e4-1e5 stances/s,
    the general path (force caps, degenerate stances) a few to ~50/s, and the progress must move
    in both. Every stance is independent, so the chunking does not change the results.
    """
    n = positions.shape[0]

    def solve(rows: np.ndarray) -> BatchForces:
        caps = max_force
        if caps is not None and np.ndim(caps) == 2:  # per stance and contact (tethers)
            caps = np.asarray(caps)[rows]
        return solve_stances_batch(
            positions[rows], normals[rows], mu[rows], priorities, force[rows], moment[rows],
            opening, caps,
            None if limit_matrices is None else limit_matrices[rows],
            None if limit_bounds is None else limit_bounds[rows],
        )  # fmt: skip

    if task is None and deadline is None:
        return np.arange(n), solve(np.arange(n))
    order = np.arange(n) if deadline is None else np.random.default_rng(0).permutation(n)
    parts = []
    start, size, rate = 0, MIN_CHUNK, 0.0
    while start < n:
        now = time.monotonic()
        if deadline is not None and parts:  # the first chunk always runs: a non-empty sample
            if now >= deadline:
                break
            size = max(1, min(size, int(rate * (deadline - now)) + 1))  # what still fits
        stop = min(n, start + size)
        parts.append(solve(order[start:stop]))
        seconds = max(time.monotonic() - now, 1e-6)
        if task is not None:
            task.advance(stop - start)
        rate = (stop - start) / seconds
        size = int(min(MAX_CHUNK, max(MIN_CHUNK, rate * CHUNK_SECONDS)))
        start = stop
    rows = order[:start]
    solved = BatchForces(*(np.concatenate(field) for field in zip(*parts, strict=True)))
    back = np.argsort(rows, kind="stable")
    return rows[back], BatchForces(*(field[back] for field in solved))


def _swing_map(
    evaluator: StanceEvaluator,
    statics: _RobotStatics,
    base_pose: Any,
    swing_leg: str,
    candidates: Mapping[str, FootholdCandidates],
    q_swing: np.ndarray,
    task: ProgressTask | None = None,
    deadline: float | None = None,
) -> SwingMap:
    robot = evaluator.robot
    support = tuple(leg for leg in evaluator.leg_names if leg != swing_leg)
    k = len(support)
    sizes = [len(candidates[leg]) for leg in support]
    n = int(np.prod(sizes)) if sizes else 0
    if n == 0:
        combos = np.zeros((0, k), dtype=int)
    else:
        grids = np.meshgrid(*[np.arange(s) for s in sizes], indexing="ij")
        combos = np.stack([g.reshape(-1) for g in grids], axis=1)
    o = np.asarray(base_pose.position, dtype=float)
    R = np.asarray(base_pose.rotation, dtype=float)
    m = statics.mass
    g = statics.gravity

    # whole-body CoM: rest + swing leg (fixed) + support legs (per candidate)
    swing_statics = robots.leg_statics(robot, swing_leg, base_pose, q_swing)
    fixed_moment = statics.rest_mass * (o + R @ statics.rest_com_in_base) + float(
        swing_statics.mass
    ) * np.asarray(swing_statics.com_in_world, dtype=float)
    weighted = np.broadcast_to(fixed_moment, (n, 3)).copy()
    positions = np.zeros((n, k, 3))
    normals = np.zeros((n, k, 3))
    mu = np.zeros((n, k))
    limit_matrices = limit_bounds = None
    if support and all(candidates[leg].limit_matrices is not None for leg in support):
        m_rows = max(candidates[leg].limit_matrices.shape[1] for leg in support)
        limit_matrices = np.zeros((n, k, m_rows, 3))
        limit_bounds = np.zeros((n, k, m_rows))
    for j, leg in enumerate(support):
        cand = candidates[leg]
        idx = combos[:, j]
        weighted += cand.masses[idx, None] * cand.coms_in_world[idx]
        positions[:, j] = cand.positions[idx] - o
        normals[:, j] = cand.normals[idx]
        mu[:, j] = cand.mu[idx]
        if limit_matrices is not None:
            rows_j = cand.limit_matrices.shape[1]
            limit_matrices[:, j, :rows_j] = cand.limit_matrices[idx]
            limit_bounds[:, j, :rows_j] = cand.limit_bounds[idx]
    com = weighted / m
    force = np.broadcast_to(m * g, (n, 3)).copy()
    moment = np.cross(com - o, m * g)
    payload = evaluator.payload
    if payload is not None:
        force += np.asarray(payload.force_in_world, dtype=float)
        moment += np.asarray(payload.moment_about_base_in_world, dtype=float)
    priorities = np.array([evaluator.priorities[leg] for leg in support], dtype=float)
    caps: Any = evaluator.max_normal_force
    held = True
    if evaluator.tethers:  # the cables at this base pose: more contacts after the feet
        points, directions, why = evaluator.cables(base_pose)
        held = why is None
        positions, normals, mu, priorities, caps, limit_matrices, limit_bounds = _with_cables(
            evaluator, positions, normals, mu, priorities, limit_matrices, limit_bounds,
            points - o, directions,
        )  # fmt: skip

    tether_forces = None
    if n:
        rows, solved = _solve_in_chunks(
            task,
            deadline,
            positions,
            normals,
            mu,
            priorities,
            force,
            moment,
            evaluator.opening,
            caps,
            limit_matrices,
            limit_bounds,
        )
        if len(rows) < n:  # a time budget cut the map to a uniform sample of its stances
            n, combos, com = len(rows), combos[rows], com[rows]
            force, moment = force[rows], moment[rows]
        feasible, scale = solved.feasible & held, solved.opening_scale
        forces, margins = solved.forces[:, :k], solved.margins[:, :k]
        if evaluator.tethers:
            tether_forces = solved.forces[:, k:]
    else:
        feasible = np.zeros(0, dtype=bool)
        scale = np.zeros(0)
        forces = np.zeros((0, k, 3))
        margins = np.zeros((0, k))

    # torques: tau_l = g_l - J_l^T F_l for support legs (inside the limits by the solve, checked
    # to the solver's tolerance), g for the swing leg (no force helps it)
    torque_ok = feasible.copy()
    swing_limits = np.asarray(robot.leg(swing_leg).effort_limits, dtype=float)
    if np.any(np.abs(np.asarray(swing_statics.gravity_torque)) > swing_limits):
        torque_ok[:] = False
    safe_forces = np.where(np.isfinite(forces), forces, 0.0)
    for j, leg in enumerate(support):
        cand = candidates[leg]
        idx = combos[:, j]
        tau = cand.gravity_torques[idx] - np.einsum(
            "nij,ni->nj", cand.jacobians_in_world[idx], safe_forces[:, j]
        )
        limits = np.asarray(robot.leg(leg).effort_limits, dtype=float)
        torque_ok &= np.all(np.abs(tau) <= limits * (1.0 + TORQUE_SLACK), axis=1)
    min_margin = np.full(n, -np.inf)
    if n:
        min_margin[feasible] = np.min(margins[feasible], axis=1)
    return SwingMap(
        swing_leg=swing_leg,
        support_legs=support,
        combos=combos,
        force_in_world=force,
        moment_about_base_in_world=moment,
        com_in_world=com,
        feasible=feasible,
        opening_scale=scale,
        forces_in_world=forces,
        margins=margins,
        min_margin=min_margin,
        torque_ok=torque_ok,
        q_swing=np.asarray(q_swing, dtype=float),
        tether_forces_in_world=tether_forces,
    )


def _with_cables(
    evaluator: StanceEvaluator,
    positions: np.ndarray,
    normals: np.ndarray,
    mu: np.ndarray,
    priorities: np.ndarray,
    limit_matrices: np.ndarray | None,
    limit_bounds: np.ndarray | None,
    cable_positions: np.ndarray,
    cable_directions: np.ndarray,
) -> tuple:
    """The (N, k, ...) batch arrays of N stances with the evaluator's t tethers appended as
    contacts k..k+t-1: forcedist's cable at ``cable_positions`` (t, 3, relative to the problem
    origin) along ``cable_directions`` (t, 3), mu 0, priority 1, capped at its largest tension,
    no limit rows. Returns positions, normals, mu, priorities (k + t,), caps (N, k + t) (inf:
    none), limit matrices and bounds."""
    n, k = positions.shape[:2]
    t = len(evaluator.tethers)
    positions = np.concatenate([positions, np.broadcast_to(cable_positions, (n, t, 3))], axis=1)
    normals = np.concatenate([normals, np.broadcast_to(cable_directions, (n, t, 3))], axis=1)
    mu = np.concatenate([mu, np.zeros((n, t))], axis=1)
    priorities = np.concatenate([priorities, np.ones(t)])
    foot = math.inf if evaluator.max_normal_force is None else evaluator.max_normal_force
    caps = np.concatenate(
        [np.full((n, k), foot), np.broadcast_to(evaluator.tether_max_tensions, (n, t))], axis=1
    )
    if limit_matrices is not None:
        m_rows = limit_matrices.shape[2]
        limit_matrices = np.concatenate([limit_matrices, np.zeros((n, t, m_rows, 3))], axis=1)
        limit_bounds = np.concatenate([limit_bounds, np.zeros((n, t, m_rows))], axis=1)
    return positions, normals, mu, priorities, caps, limit_matrices, limit_bounds


def build_foothold_map(
    evaluator: StanceEvaluator,
    base_pose: Any,
    swing_legs: Sequence[str] | None = None,
    spacing: float = 0.03,
    radius: float = DEFAULT_RADIUS,
    max_candidates: int = DEFAULT_MAX_CANDIDATES,
    n_best: int = 5,
    verify_best: bool = True,
    progress: Progress | None = None,
    swing_height: float = 0.04,
    candidate_footholds: Mapping[str, Any] | None = None,
    time_budget: float | None = None,
) -> FootholdMap:
    """The foothold map of ``base_pose`` (see the module docstring).

    Args:
        evaluator: robot, terrain, priorities, payload, opening and reference joints (the
            swinging leg keeps its reference joints).
        base_pose: the base pose of every stance.
        swing_legs: the legs to lift in turn (default: every leg).
        spacing, radius, max_candidates: the candidate limits (module docstring).
        n_best: how many best stances to keep.
        verify_best: re-evaluate the best stances fully (:meth:`StanceEvaluator.evaluate`: IK,
            collision, Pinocchio wrench, exact forces, torques) and keep only those that pass
            (collision is not part of the batch).
        progress: ``progress(description, completed, total)`` called as the work advances.
        swing_height: the swinging leg's foot is lifted this far (m) above its reference
            position (:meth:`StanceEvaluator.lifted_joints`), so that it clears the terrain.
        candidate_footholds: optional leg -> :class:`scenarios.FootholdSet` to use instead of
            sampling (see :func:`leg_candidates`).
        time_budget: seconds for solving the stances (None: no limit). When the stances of a
            swing leg do not fit its share of what is left of the budget, the map keeps a
            uniform sample of them (a fixed pseudo-random order, see :func:`_solve_in_chunks`)
            and ``FootholdMap.stances_total`` says how many there were: the best margins are
            then the best over the sample.

    Progress: reported through :mod:`forcedist.progress` (candidate footholds per leg, stances
    solved of the total, the best stances checked).
    """
    check_opening(evaluator.opening)
    start = time.perf_counter()
    legs = tuple(evaluator.leg_names)
    if swing_legs is None:
        swing = legs
        single = None
    else:
        swing = tuple(swing_legs)
        for leg in swing:
            if leg not in legs:
                raise UnknownLegError(f"unknown swing leg {leg!r}; legs: {list(legs)}")
        single = swing[0] if len(swing) == 1 else None
    needed = tuple(leg for leg in legs if any(leg != s for s in swing))
    total = len(needed) + len(swing) + (1 if verify_best else 0)
    done = 0

    def report(what: str) -> None:
        if progress is not None:
            progress(what, done, total)

    report("candidates")
    candidates: dict[str, FootholdCandidates] = {}
    with progress_task("candidate footholds (IK)", total=len(needed), unit="legs") as task:
        for leg in needed:
            candidates[leg] = leg_candidates(
                evaluator,
                leg,
                base_pose,
                spacing,
                radius=radius,
                max_candidates=max_candidates,
                footholds=None if candidate_footholds is None else candidate_footholds.get(leg),
            )
            done += 1
            task.advance(detail=f"{leg}: {len(candidates[leg])} candidates")
            report(f"candidates of {leg}: {len(candidates[leg])}")
    statics = _RobotStatics(evaluator.robot)
    maps = []
    sizes = {
        leg: math.prod(len(candidates[s]) for s in legs if s != leg) for leg in swing
    }  # stances per swing leg: one candidate per support leg
    if time_budget is not None and not (math.isfinite(time_budget) and time_budget > 0):
        raise FootholdMapError(f"time_budget must be a number > 0 s or None, got {time_budget!r}")
    end = None if time_budget is None else time.monotonic() + float(time_budget)
    with progress_task("solving stances", total=sum(sizes.values()), unit="stances") as task:
        for i, leg in enumerate(swing):
            task.update(detail=f"swing {leg}")
            q_swing = evaluator.lifted_joints(leg, base_pose, swing_height)
            # each swing leg gets an equal share of what is left of the budget
            deadline = (
                None
                if end is None
                else time.monotonic() + max(end - time.monotonic(), 0.0) / (len(swing) - i)
            )
            maps.append(
                _swing_map(evaluator, statics, base_pose, leg, candidates, q_swing, task, deadline)
            )
            if len(maps[-1]) < sizes[leg]:  # the time budget kept a sample: the total shrinks
                task.update(
                    total=task.total - (sizes[leg] - len(maps[-1])),
                    detail=f"swing {leg}: a sample of {len(maps[-1]):,} of {sizes[leg]:,} "
                    "(time budget)",
                )
            done += 1
            report(f"swing {leg}: {len(maps[-1])} stances")

    best_margin = {leg: np.full(len(c), -np.inf) for leg, c in candidates.items()}
    for smap in maps:
        value = np.where(smap.standable, smap.min_margin, -np.inf)
        for j, leg in enumerate(smap.support_legs):
            np.maximum.at(best_margin[leg], smap.combos[:, j], value)

    best = _best_stances(evaluator, base_pose, candidates, maps, n_best, verify_best)
    done = total
    report("done")
    seconds = time.perf_counter() - start
    evaluated = int(sum(len(m) for m in maps))
    logger.info("foothold map: %d stances in %.2f s", evaluated, seconds)
    return FootholdMap(
        robot_name=evaluator.robot.name,
        base_pose=base_pose,
        swing_leg=single,
        candidates=candidates,
        maps=tuple(maps),
        best_margin=best_margin,
        best=tuple(best),
        evaluated=evaluated,
        seconds=seconds,
        margin_threshold=evaluator.margin_threshold,
        stances_total=int(sum(sizes.values())),
    )


def best_stance(
    evaluator: StanceEvaluator,
    base_pose: Any,
    candidates: Mapping[str, FootholdCandidates],
    smap: SwingMap,
    row: int,
) -> BestStance:
    """The :class:`BestStance` of row ``row`` of ``smap`` (its configuration assembled)."""
    robot = evaluator.robot
    q = evaluator.q_reference.copy()
    q[:7] = base_pose.q7
    idx = tuple(int(i) for i in smap.combos[row])
    if smap.q_swing is not None:
        q[robot.leg(smap.swing_leg).q_indices] = smap.q_swing
    for j, leg in enumerate(smap.support_legs):
        q[robot.leg(leg).q_indices] = candidates[leg].q_leg[idx[j]]
    return BestStance(
        swing_leg=smap.swing_leg,
        legs=smap.support_legs,
        candidate_indices=idx,
        positions=np.array(
            [candidates[leg].positions[idx[j]] for j, leg in enumerate(smap.support_legs)]
        ),
        normals=np.array(
            [candidates[leg].normals[idx[j]] for j, leg in enumerate(smap.support_legs)]
        ),
        mu=np.array([candidates[leg].mu[idx[j]] for j, leg in enumerate(smap.support_legs)]),
        priorities=np.array([evaluator.priorities[leg] for leg in smap.support_legs]),
        force_in_world=smap.force_in_world[row].copy(),
        moment_about_base_in_world=smap.moment_about_base_in_world[row].copy(),
        forces_in_world=smap.forces_in_world[row].copy(),
        margins=smap.margins[row].copy(),
        min_margin=float(smap.min_margin[row]),
        opening_scale=float(smap.opening_scale[row]),
        q=q,
        tether_forces_in_world=None
        if smap.tether_forces_in_world is None
        else smap.tether_forces_in_world[row].copy(),
    )


def stance_of(
    evaluator: StanceEvaluator,
    best: BestStance,
    base_pose: Any,
    candidates: Mapping[str, FootholdCandidates],
) -> Stance:
    """The :class:`Stance` of a best stance: its footholds, the map's joint angles as IK seeds
    and the swinging leg's (lifted) joints."""
    robot = evaluator.robot
    contacts = {}
    q_free = {}
    for j, leg in enumerate(best.legs):
        cand = candidates[leg]
        i = best.candidate_indices[j]
        contacts[leg] = Foothold(
            cand.positions[i], cand.normals[i], float(cand.mu[i]), cand.surfaces[i]
        )
        q_free[leg] = cand.q_leg[i]
    for leg in robot.leg_names:
        if leg not in contacts:
            q_free[leg] = best.q[robot.leg(leg).q_indices]
    return Stance(base_pose, contacts, q_free)


def load_share(smap: SwingMap, candidates: Mapping[str, FootholdCandidates]) -> np.ndarray:
    """Smallest share of the total normal force carried by one support foot, per stance.

    ``min_i (n_i . F_i) / sum_j (n_j . F_j)`` with the optimal forces F_i of the map (world
    frame); ``-inf`` where the stance has no force solution. On level ground with vertical forces
    this is the smallest barycentric coordinate of the CoM in the support triangle: 0 on an edge
    (about to tip), 1/3 at the centroid. The map uses it to rank stances of equal margin.
    """
    n = len(smap)
    share = np.full(n, -np.inf)
    if n == 0:
        return share
    normal = np.zeros((n, len(smap.support_legs)))
    for j, leg in enumerate(smap.support_legs):
        normals = candidates[leg].normals[smap.combos[:, j]]
        normal[:, j] = np.einsum("nj,nj->n", smap.forces_in_world[:, j], normals)
    total = normal.sum(axis=1)
    ok = smap.feasible & np.isfinite(total) & (total > 0.0)
    share[ok] = np.min(normal[ok], axis=1) / total[ok]
    return share


def _com_margins_of(
    evaluator: StanceEvaluator,
    base_pose: Any,
    candidates: Mapping[str, FootholdCandidates],
    maps: Sequence[SwingMap],
    ranked: Sequence[tuple],
) -> list[float]:
    """Exact CoM margins (m, :func:`planner.com_margin.com_margins`) of the ranked stances
    ``(..., map index, row)``, one batch per contact count; ``-inf`` without a solution."""
    out = [-math.inf] * len(ranked)
    groups: dict[int, list[int]] = {}
    for i, item in enumerate(ranked):
        groups.setdefault(len(maps[item[3]].support_legs), []).append(i)
    o = np.asarray(base_pose.position, dtype=float)
    for k, items in groups.items():
        positions, normals, mu, force, moment, A, b = [], [], [], [], [], [], []
        for i in items:
            smap, row = maps[ranked[i][3]], ranked[i][4]
            idx = smap.combos[row]
            cands = [candidates[leg] for leg in smap.support_legs]
            positions.append([c.positions[j] - o for c, j in zip(cands, idx, strict=True)])
            normals.append([c.normals[j] for c, j in zip(cands, idx, strict=True)])
            mu.append([c.mu[j] for c, j in zip(cands, idx, strict=True)])
            force.append(smap.force_in_world[row])
            moment.append(smap.moment_about_base_in_world[row])
            if all(c.limit_matrices is not None for c in cands):
                A.append([c.limit_matrices[j] for c, j in zip(cands, idx, strict=True)])
                b.append([c.limit_bounds[j] for c, j in zip(cands, idx, strict=True)])
        A_all = np.array(A) if len(A) == len(items) and A else None
        b_all = np.array(b) if A_all is not None else None
        positions, normals, mu = np.array(positions), np.array(normals), np.array(mu)
        caps: Any = None
        if evaluator.max_normal_force is not None:
            caps = np.full((len(items), k), evaluator.max_normal_force)
        if evaluator.tethers:
            points, directions, _ = evaluator.cables(base_pose)
            positions, normals, mu, _, caps, A_all, b_all = _with_cables(
                evaluator, positions, normals, mu, np.ones(k), A_all, b_all, points - o, directions
            )
        limits = {}
        if A_all is not None:
            limits = {"limit_matrices": A_all, "limit_bounds": b_all}
        result = com_margins(
            positions,
            normals,
            mu,
            np.array(force),
            np.array(moment),
            evaluator.weight_in_world,
            max_force=caps,
            **limits,
        )
        for j, i in enumerate(items):
            out[i] = float(result.distance[j])
    return out


def _best_stances(
    evaluator: StanceEvaluator,
    base_pose: Any,
    candidates: Mapping[str, FootholdCandidates],
    maps: Sequence[SwingMap],
    n_best: int,
    verify: bool,
) -> list[BestStance]:
    ranked: list[tuple[float, float, float, int, int]] = []
    for m_index, smap in enumerate(maps):
        value = np.where(smap.standable, smap.min_margin, -np.inf)
        mean = np.full(len(smap), -np.inf)
        if len(smap):
            mean[smap.standable] = np.mean(smap.margins[smap.standable], axis=1)
        limit = min(len(smap), max(4 * n_best, n_best + 20))
        if limit == 0:
            continue
        # margins agree to round-off on whole families of stances (flat ground: 1 everywhere),
        # so they are compared to 1e-9 and ties go to the stance whose least loaded foot
        # carries the largest share of the load (the one farthest from tipping)
        share = load_share(smap, candidates)
        top = np.lexsort((-share, -np.round(mean, 9), -np.round(value, 9)))[:limit]
        ranked.extend(
            (round(float(value[r]), 9), round(float(mean[r]), 9), float(share[r]), m_index, int(r))
            for r in top
            if np.isfinite(value[r])
        )
    # the CoM margins of the ranked stances, one batch; those meeting the threshold first, then
    # by margin against slip and mean margin, ties by CoM margin (the farthest from tipping)
    com = _com_margins_of(evaluator, base_pose, candidates, maps, ranked)
    threshold = evaluator.min_com_margin
    order = sorted(
        range(len(ranked)),
        key=lambda i: (
            not com[i] >= threshold,
            -ranked[i][0],
            -ranked[i][1],
            -round(com[i], 9),
            ranked[i][3],
            ranked[i][4],
        ),
    )
    best: list[BestStance] = []
    task = progress_task("checking the best stances", total=n_best, unit="kept") if verify else None
    tried = 0
    for i in order:
        m_index, row = ranked[i][3], ranked[i][4]
        if len(best) >= n_best:
            break
        entry = best_stance(evaluator, base_pose, candidates, maps[m_index], row)
        entry = replace(entry, com_margin=com[i] if math.isfinite(com[i]) else None)
        if verify:
            evaluation = evaluator.evaluate(stance_of(evaluator, entry, base_pose, candidates))
            tried += 1
            if not (
                evaluation.reachable and not evaluation.collision_pairs and evaluation.feasible
            ):
                logger.info(
                    "best stance %s rejected: %s", entry.candidate_indices, evaluation.reason
                )
                task.update(detail=f"{tried} checked")
                continue
            entry = replace(entry, evaluation=evaluation)
            task.update(len(best) + 1, detail=f"{tried} checked")
        best.append(entry)
    if task is not None:
        task.update(total=len(best))
        task.finish(detail=f"{len(best)} kept of {tried} checked")
    return best
