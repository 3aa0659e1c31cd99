"""Stance evaluation: can the robot stand here, and how far from slipping is it?

A *stance* is a robot, a base pose and the legs in contact with their footholds (the other legs
swing). :class:`StanceEvaluator` evaluates one in five steps, stopping the verdict at the first
failure (the later quantities are still filled in when they can be computed):

1. **Reach.** Inverse kinematics of every contact leg within its joint limits
   (:func:`robots.solve_stance_ik`): the foot frame is placed one foot radius above the contact
   point along the normal, ``foot = contact + r n``.
2. **Collision** (optional). Self collision and leg/base against the terrain meshes
   (:class:`robots.CollisionChecker`); a contact foot is allowed to touch its terrain.
3. **Load.** The external wrench on the robot for the actual configuration q
   (:func:`robots.body_wrench`): gravity ``F_O = m g`` at the whole-body centre of mass c and the
   optional payload, the moment about the base origin o, ``M_O = (c - o) x m g + M_payload``,
   world axes.
4. **Forces.** The exact optimal contact force distribution with the scenario's leg priorities
   (:func:`forcedist.exact.solve_exact`, cones opened by ``"angle"`` (Eq. 15) by default), each
   foot's force restricted to its friction cone intersected with what its leg's joints can
   deliver at q (``torque_limits``): ``tau = g(q) - J_i^T F_i`` on the leg joints j with
   ``|tau_j| <= tau_max_j`` are the linear force limits (forcedist ``limit_matrix`` rows, API.md
   section A) ``J_ij . F_i <= tau_max_j + g_j`` and ``-J_ij . F_i <= tau_max_j - g_j``, so the
   optimal margin is the optimum under the torque limits. The
   forcedist problem frame is the *base origin with world axes*: contact positions
   ``r_i = p_i - o`` and the wrench (F_O, M_O) above, so that equilibrium reads
   ``sum F_i + F_O = 0`` and ``sum r_i x F_i + M_O = 0`` (Eqs. 1-4). The margins against slip are
   Eq. (24), ``N_i = 1 - phi*_i / phi_i``; the stance's margin is ``min_i N_i``.
5. **Torques.** ``tau = g(q) - sum_i J_i^T F_i`` on the leg joints (:func:`robots.joint_torques`),
   within the actuator limits (:mod:`robots.catalog`); ``J_i`` is the Jacobian of the contact
   point ``p_i`` fixed on the foot sphere (``J_lin + r [n_i]x J_ang``), where forcedist applies
   ``F_i``. With the limits inside step 4 this is a check of the solver (to a relative 1e-6) and
   of the swinging legs (``tau = g(q)``, no force can help them).
6. **CoM margin** (:mod:`planner.com_margin`). The distance (m) from the whole-body centre of
   mass to the boundary of the feasible CoM region of the contacts (real cones, force limits):
   how far the CoM can move horizontally before no force solution exists (tipping robustness;
   on level ground the distance to the support polygon's nearest edge). ``ok`` needs it to be at
   least ``min_com_margin``. Mode ``"exact"`` computes it for every stance with a force solution
   (certified to 1e-4 m); mode ``"capped"`` computes it exactly below ``com_margin_cap`` (default
   twice ``min_com_margin``, 1 cm when that is 0) and stops at a certified lower bound above it
   (what a search's cost needs); mode ``"threshold"`` only decides ``>= min_com_margin`` (a
   closed-form certificate from the stance's forces, else one or two rounds of conic programs,
   for stances that pass steps 1-5), ``com_margin`` is then ``None`` until
   :meth:`StanceEvaluator.com_margins` computes it.

The forces are those of the ground on the robot (a supporting foot pushes up, ``n . F > 0``).

**Tethers** (:class:`scenarios.tether.Tether`, the evaluator's ``tethers``): every stance has one
more contact per tether, after the feet, in steps 4-6: forcedist's cable at the attachment point
a (fixed on the base body, so ``a = o + R p_a``) with ``normal = d = (b - a) / |b - a|`` (b the
anchor), ``mu = 0`` and ``max_force = T_max``, i.e. a pull ``F_t = T d`` with ``0 <= T <= T_max``.
It loads no leg joint (its generalized force ``J_a^T F_t`` has only base rows), has no friction
cone to open (forcedist gives it the margin 0 and leaves it out of the min, Eq. 24), and a cable
longer than the tether's ``max_length`` makes the stance invalid. The evaluation's leg arrays stay
the feet's; the cables are in ``tether_*``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin

import robots
from forcedist.errors import DegenerateContactsError, ShapeError
from forcedist.exact import solve_exact
from forcedist.general import SolverFailureError
from forcedist.opening import check_opening
from forcedist.problem import ContactProblem
from forcedist.result import ForceDistribution
from planner.com_margin import (
    ComMargin,
    com_margins,
    com_margins_at_least,
    linear_com_margin_bound,
)
from planner.errors import StanceFormatError, UnknownLegError
from robots.kinematics import contact_point_jacobian
from robots.robot import GRAVITY

__all__ = [
    "COM_MARGIN_MODES",
    "BatchForces",
    "Stance",
    "StanceEvaluation",
    "StanceEvaluator",
    "contacts_and_wrench_json",
    "solve_stances_batch",
    "tipping_edges",
    "tipping_infeasible",
    "torque_limit_rows",
    "torque_ratio",
]

logger = logging.getLogger(__name__)

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

#: Relative slack on the actuator limits of step 5 (the solver's tolerance on the limit rows).
TORQUE_SLACK = 1e-6

#: How :class:`StanceEvaluator` treats the CoM margin (step 6 of the module docstring).
COM_MARGIN_MODES = ("exact", "capped", "threshold", "off")


def _frozen_array(value: Any) -> np.ndarray:
    """A read-only float copy of ``value``."""
    array = np.array(value, dtype=float)
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class Stance:
    """A base pose and the legs in contact with their footholds.

    Attributes:
        base_pose: pose of the base frame in the world (``q[:7]`` of the free flyer).
        contacts: leg name -> :class:`scenarios.Foothold` (contact point in the world, outward
            surface normal, friction coefficient). Legs not listed swing.
        q_free: leg name -> joint angles (rad, the leg's joint order) of swinging legs; a swinging
            leg not listed keeps the evaluator's reference joints (standing by default). An entry
            for a contact leg is used as its IK seed.
    """

    base_pose: robots.BasePose
    contacts: Mapping[str, Any]
    q_free: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "contacts", dict(self.contacts))
        object.__setattr__(
            self, "q_free", {leg: _frozen_array(q) for leg, q in dict(self.q_free).items()}
        )

    @property
    def contact_legs(self) -> tuple[str, ...]:
        """The contact legs, in the order given."""
        return tuple(self.contacts)


@dataclass(frozen=True)
class StanceEvaluation:
    """The verdict on a stance and everything computed for it.

    Arrays follow the contact order ``legs`` (the robot's leg order restricted to the contacts).

    Attributes:
        ok: IK reached every foothold, no collision (when checked), a force solution exists,
            ``min_margin >= margin_threshold``, every joint torque is within its limit and the
            CoM margin is at least ``min_com_margin``.
        reason: the first failure, e.g. ``"leg LF unreachable (residual 0.031 m)"``,
            ``"collision between FL_LOWER_LEG and terrain:wall"``, ``"no force solution"``,
            ``"margin 0.12 below threshold 0.2"``, ``"torque limit at joint FR_KFE ..."``,
            ``"CoM margin 4.1 mm below threshold 23.2 mm"``; ``None`` when ``ok``.
        q: full configuration (Pinocchio order, nq): the IK result with the base pose.
        legs: contact legs (contact order).
        contact_points_in_world: (k, 3) contact points p_i.
        normals: (k, 3) outward unit surface normals n_i (world).
        mu: (k,) friction coefficients; priorities: (k,) leg priorities P_i (Eq. 15).
        wrench_force_in_world: F_O (3,), N: gravity (+ payload) on the robot.
        wrench_moment_about_base_in_world: M_O (3,), N m, about the base origin, world axes.
        forces_in_world: (k, 3) contact forces (ground on robot), ``None`` when infeasible.
        margins: (k,) margins against slip (Eq. 24), ``None`` when infeasible.
        min_margin: ``min(margins)``; ``-inf`` when infeasible or not evaluated.
        opening_scale: s* of the optimal opening (Eq. 15), ``None`` when infeasible.
        bounded: ``False`` when the optimum lies at infinite internal squeeze (Eq. 20 remark).
        torques: joint torques (:class:`robots.JointTorques`), ``None`` without forces.
        base_pose: the stance's base pose.
        reachable: every contact leg reached its foothold within joint limits.
        collision_pairs: colliding geometry pairs (empty when not checked or free).
        feasible: a force solution exists (forcedist ``feasible``).
        com_in_world: whole-body centre of mass (3,).
        distribution: the forcedist result (``None`` when not solved).
        max_normal_force: the normal force cap used (N), ``None`` when uncapped.
        com_margin: the CoM margin (m, step 6): the certified lower bound of the distance from
            the CoM to the boundary of the feasible CoM region, ``-inf`` without a force
            solution, ``None`` when not computed (mode ``"threshold"`` or ``"off"``, or a stance
            stopped before its forces). In mode ``"capped"`` a value at least the cap may be a
            lower bound (``com_margin_result.upper`` says how far the truth can be).
        com_margin_result: the :class:`planner.com_margin.ComMargin` behind ``com_margin``
            (certificate ``[distance, upper]``, worst direction), ``None`` when not computed.
        min_com_margin: the CoM margin threshold of the verdict (m).
        limit_matrices, limit_bounds: the torque-limit rows of the contacts (k, m, 3) and
            (k, m) (step 4; padding rows zero with bound 0), ``None`` without torque limits.
        tether_names: the tethers (module docstring), in the evaluator's order; the arrays below
            follow it (t rows; empty without tethers).
        tether_points_in_world: (t, 3) attachment points a_j.
        tether_directions: (t, 3) unit cable directions d_j, from a_j toward the anchor.
        tether_max_tensions: (t,) largest tensions T_max,j (N).
        tether_forces_in_world: (t, 3) cable forces on the robot (``T_j d_j``), ``None`` when
            infeasible.
    """

    ok: bool
    reason: str | None
    q: np.ndarray
    legs: tuple[str, ...]
    contact_points_in_world: np.ndarray
    normals: np.ndarray
    mu: np.ndarray
    priorities: np.ndarray
    wrench_force_in_world: np.ndarray
    wrench_moment_about_base_in_world: np.ndarray
    forces_in_world: np.ndarray | None
    margins: np.ndarray | None
    min_margin: float
    opening_scale: float | None
    bounded: bool
    torques: Any | None
    base_pose: robots.BasePose | None = None
    reachable: bool = True
    collision_pairs: tuple[tuple[str, str], ...] = ()
    feasible: bool = False
    com_in_world: np.ndarray | None = None
    distribution: ForceDistribution | None = None
    max_normal_force: float | None = None
    com_margin: float | None = None
    com_margin_result: ComMargin | None = None
    min_com_margin: float = 0.0
    limit_matrices: np.ndarray | None = None
    limit_bounds: np.ndarray | None = None
    tether_names: tuple[str, ...] = ()
    tether_points_in_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    tether_directions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    tether_max_tensions: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tether_forces_in_world: np.ndarray | None = None

    @property
    def tether_tensions(self) -> np.ndarray | None:
        """(t,) cable tensions ``T_j = d_j . F_j`` (N), ``None`` when infeasible."""
        if self.tether_forces_in_world is None:
            return None
        return np.einsum("ij,ij->i", self.tether_directions, self.tether_forces_in_world)

    @property
    def all_forces_in_world(self) -> np.ndarray | None:
        """(k + t, 3) the feet's forces then the tethers' (the force problem's contact order)."""
        if self.forces_in_world is None:
            return None
        if not self.tether_names:
            return self.forces_in_world
        return np.vstack([self.forces_in_world, self.tether_forces_in_world])

    def all_contacts(self) -> _AllContacts:
        """The force problem's contacts (feet, then tethers; :func:`_all_contacts`)."""
        return _all_contacts(
            self.base_position_in_world,
            self.legs,
            self.contact_points_in_world,
            self.normals,
            self.mu,
            self.priorities,
            self.max_normal_force,
            self.limit_matrices,
            self.limit_bounds,
            self.tether_names,
            self.tether_points_in_world,
            self.tether_directions,
            self.tether_max_tensions,
        )

    @property
    def base_position_in_world(self) -> np.ndarray:
        """Base origin o in the world (3,)."""
        return np.asarray(self.q[:3], dtype=float)

    @property
    def wrench_moment_about_world_origin(self) -> np.ndarray:
        """The external moment about the world origin: ``M_W = M_O + o x F_O``."""
        return self.wrench_moment_about_base_in_world + np.cross(
            self.base_position_in_world, self.wrench_force_in_world
        )

    def problem(self) -> ContactProblem:
        """The forcedist problem of this stance: base origin, world axes (see module doc), the
        feet and then the tethers' cables."""
        return self.all_contacts().problem(
            self.wrench_force_in_world, self.wrench_moment_about_base_in_world
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON object: ``{"contacts": [{"leg", "position", "normal", "mu", "priority"}],
        "wrench": {"force", "moment"}, "forces", "margins", "opening_scale", ...}``.

        Positions and the wrench in the world frame, the moment about the *world origin*.
        """
        out = {
            **contacts_and_wrench_json(
                self.legs,
                self.contact_points_in_world,
                self.normals,
                self.mu,
                self.priorities,
                self.wrench_force_in_world,
                self.wrench_moment_about_world_origin,
            ),
            "forces": None if self.forces_in_world is None else self.forces_in_world.tolist(),
            "margins": None if self.margins is None else self.margins.tolist(),
            "opening_scale": None if self.opening_scale is None else float(self.opening_scale),
            "ok": bool(self.ok),
            "reason": self.reason,
            "min_margin": None if not math.isfinite(self.min_margin) else float(self.min_margin),
            "com_margin": None
            if self.com_margin is None or not math.isfinite(self.com_margin)
            else float(self.com_margin),
            "min_com_margin": float(self.min_com_margin),
            "base": {
                "position": self.q[:3].tolist(),
                "quaternion": self.q[3:7].tolist(),
            },
        }
        tethers = [
            {
                "name": name,
                "position": self.tether_points_in_world[j].tolist(),
                "direction": self.tether_directions[j].tolist(),
                "max_tension": float(self.tether_max_tensions[j]),
                "force": None
                if self.tether_forces_in_world is None
                else self.tether_forces_in_world[j].tolist(),
                "tension": None
                if self.tether_forces_in_world is None
                else float(self.tether_tensions[j]),
            }
            for j, name in enumerate(self.tether_names)
        ]
        if tethers:  # with tethers only (the stance JSON of an untethered robot is unchanged)
            out["tethers"] = tethers
        return out


def contacts_and_wrench_json(
    legs: Sequence[str],
    positions_in_world: np.ndarray,
    normals: np.ndarray,
    mu: np.ndarray,
    priorities: np.ndarray,
    force_in_world: np.ndarray,
    moment_about_world_origin: np.ndarray,
) -> dict[str, Any]:
    """The ``"contacts"`` and ``"wrench"`` keys of the stance JSON (``stanceplan score --json``):
    ``{"contacts": [{"leg", "position", "normal", "mu", "priority"}], "wrench": {"force",
    "moment"}}``, world frame, the moment about the world origin (``M_W = M_O + o x F_O``)."""
    return {
        "contacts": [
            {
                "leg": leg,
                "position": positions_in_world[i].tolist(),
                "normal": normals[i].tolist(),
                "mu": float(mu[i]),
                "priority": float(priorities[i]),
            }
            for i, leg in enumerate(legs)
        ],
        "wrench": {
            "force": np.asarray(force_in_world, dtype=float).tolist(),
            "moment": np.asarray(moment_about_world_origin, dtype=float).tolist(),
        },
    }


class _AllContacts(NamedTuple):
    """The contacts of a stance's force problem: the feet, then the tethers' cables.

    Arrays (n = k feet + t tethers): positions (n, 3) relative to the problem origin, normals
    (n, 3), mu (n,) (0 for a cable), priorities (n,), caps (n,) normal-force caps (N; inf: none),
    limit_matrices (n, m, 3) / limit_bounds (n, m) (zero rows for cables) or ``None``, names.
    """

    positions: np.ndarray
    normals: np.ndarray
    mu: np.ndarray
    priorities: np.ndarray
    caps: np.ndarray
    limit_matrices: np.ndarray | None
    limit_bounds: np.ndarray | None
    names: tuple[str, ...]

    def problem(self, force: np.ndarray, moment: np.ndarray) -> ContactProblem:
        """The :class:`forcedist.ContactProblem` with the wrench (F_O, M_O) about the origin."""
        extra: dict[str, Any] = {}
        if self.limit_matrices is not None:
            rows = [np.any(m != 0.0, axis=1) for m in self.limit_matrices]  # drop the padding
            extra["limit_matrices"] = [
                m[r] if r.any() else None for m, r in zip(self.limit_matrices, rows, strict=True)
            ]
            extra["limit_bounds"] = [
                b[r] if r.any() else None for b, r in zip(self.limit_bounds, rows, strict=True)
            ]
        capped = np.isfinite(self.caps)
        return ContactProblem.from_arrays(
            self.positions,
            self.normals,
            self.mu,
            force,
            moment,
            priorities=self.priorities,
            max_forces=[float(c) if f else None for c, f in zip(self.caps, capped, strict=True)]
            if np.any(capped)
            else None,
            names=list(self.names),
            **extra,
        )


def _all_contacts(
    origin: np.ndarray,
    legs: Sequence[str],
    points: np.ndarray,
    normals: np.ndarray,
    mu: np.ndarray,
    priorities: np.ndarray,
    max_normal_force: float | None,
    limit_matrices: np.ndarray | None,
    limit_bounds: np.ndarray | None,
    tether_names: Sequence[str] = (),
    tether_points: np.ndarray | None = None,
    tether_directions: np.ndarray | None = None,
    tether_max_tensions: np.ndarray | None = None,
) -> _AllContacts:
    """:class:`_AllContacts` of k feet (world points, normals, mu, priorities, the normal-force
    cap of every foot, torque rows) and t tethers (attachment points a_j, unit directions d_j,
    largest tensions), positions relative to ``origin``. A cable is ``(a_j - o, d_j, mu 0,
    priority 1, cap T_max,j)`` with no limit rows: forcedist's cable pulling along d_j."""
    k, t = len(legs), len(tether_names)
    foot_cap = math.inf if max_normal_force is None else float(max_normal_force)
    caps = np.full(k, foot_cap)
    origin = np.asarray(origin, dtype=float)
    if not t:
        return _AllContacts(
            np.asarray(points, dtype=float) - origin,
            np.asarray(normals, dtype=float),
            np.asarray(mu, dtype=float),
            np.asarray(priorities, dtype=float),
            caps,
            limit_matrices,
            limit_bounds,
            tuple(legs),
        )
    if limit_matrices is not None:
        m = limit_matrices.shape[1]
        limit_matrices = np.concatenate([limit_matrices, np.zeros((t, m, 3))])
        limit_bounds = np.concatenate([limit_bounds, np.zeros((t, m))])
    return _AllContacts(
        np.vstack([points, tether_points]) - origin,
        np.vstack([normals, tether_directions]),
        np.concatenate([mu, np.zeros(t)]),
        np.concatenate([priorities, np.ones(t)]),
        np.concatenate([caps, np.asarray(tether_max_tensions, dtype=float)]),
        limit_matrices,
        limit_bounds,
        (*legs, *tether_names),
    )


def torque_limit_rows(
    gravity: np.ndarray,
    jacobians: np.ndarray,
    v_indices: Sequence[np.ndarray],
    effort_limits: Sequence[np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """The joint-torque limits of k contacts as linear force limits (API.md section A).

    Contact i's leg (joint columns ``v_indices[i]``, limits tau_max) holds its foot's force F_i
    with ``tau = g_l - J_l^T F_i`` (g_l: the leg rows of g(q); J_l: the leg columns of the
    contact-point Jacobian ``jacobians[i]`` (3, nv), world axes), so ``|tau_j| <= tau_max_j``
    is ``[J_l^T; -J_l^T] F_i <= [tau_max + g_l; tau_max - g_l]``. Joints without a finite
    positive limit give no rows. Returns (k, m, 3) matrices and (k, m) bounds, m = twice the
    largest number of limited joints of a contact leg, padded with zero rows of bound 0.
    """
    k = len(v_indices)
    per: list[tuple[np.ndarray, np.ndarray]] = []
    for i in range(k):
        cols = np.asarray(v_indices[i], dtype=int)
        limits = np.asarray(effort_limits[i], dtype=float)
        keep = np.isfinite(limits) & (limits > 0.0)
        J = np.asarray(jacobians[i], dtype=float)[:, cols[keep]]  # (3, n)
        g = np.asarray(gravity, dtype=float)[cols[keep]]
        per.append((np.vstack([J.T, -J.T]), np.concatenate([limits[keep] + g, limits[keep] - g])))
    m = max((a.shape[0] for a, _ in per), default=0)
    A = np.zeros((k, m, 3))
    b = np.zeros((k, m))
    for i, (a, bound) in enumerate(per):
        A[i, : a.shape[0]] = a
        b[i, : a.shape[0]] = bound
    return A, b


def _foothold_arrays(foothold: Any, leg: str) -> tuple[np.ndarray, np.ndarray, float]:
    """(position, unit normal, mu) of a :class:`scenarios.Foothold` or a similar object/mapping."""
    try:
        if isinstance(foothold, Mapping):
            position, normal, mu = foothold["position"], foothold["normal"], foothold["mu"]
        else:
            position, normal, mu = foothold.position, foothold.normal, foothold.mu
        position = np.asarray(position, dtype=float).reshape(3)
        normal = np.asarray(normal, dtype=float).reshape(3)
        mu = float(mu)
    except (AttributeError, KeyError, TypeError, ValueError) as e:
        raise StanceFormatError(
            f"foothold of leg {leg} must have a position (3,), a normal (3,) and mu, "
            f"got {foothold!r}"
        ) from e
    length = float(np.linalg.norm(normal))
    if not (np.all(np.isfinite(position)) and math.isfinite(length) and length > 1e-12):
        raise StanceFormatError(
            f"foothold of leg {leg}: position and normal must be finite, normal non-zero"
        )
    if not (math.isfinite(mu) and mu >= 0.0):
        raise StanceFormatError(f"foothold of leg {leg}: mu must be >= 0, got {mu}")
    return position, normal / length, mu


@dataclass(frozen=True)
class _Prepared:
    """A stance after reach, collision and load (steps 1-3), waiting for its forces."""

    stance: Stance
    legs: tuple[str, ...]
    points: np.ndarray
    normals: np.ndarray
    mu: np.ndarray
    priorities: np.ndarray
    q: np.ndarray
    reason: str | None
    pairs: tuple[tuple[str, str], ...]
    force: np.ndarray
    moment: np.ndarray
    com: np.ndarray
    gravity: np.ndarray | None = None  # g(q) (nv,)
    jacobians: np.ndarray | None = None  # (k, 3, nv) contact-point Jacobians, world axes
    limit_matrices: np.ndarray | None = None  # (k, m, 3) torque-limit rows
    limit_bounds: np.ndarray | None = None  # (k, m)
    tether_points: np.ndarray | None = None  # (t, 3) attachment points a_j, world
    tether_directions: np.ndarray | None = None  # (t, 3) unit cable directions d_j
    tether_jacobians: np.ndarray | None = None  # (t, 3, nv) attachment-point Jacobians

    def all_contacts(self, evaluator: StanceEvaluator) -> _AllContacts:
        """The force problem's contacts (feet, then the evaluator's tethers)."""
        tethers = evaluator.tethers
        return _all_contacts(
            self.q[:3],
            self.legs,
            self.points,
            self.normals,
            self.mu,
            self.priorities,
            evaluator.max_normal_force,
            self.limit_matrices,
            self.limit_bounds,
            tuple(t.name for t in tethers),
            self.tether_points,
            self.tether_directions,
            evaluator.tether_max_tensions,
        )


class BatchForces(NamedTuple):
    """Forces of N stances from :func:`solve_stances_batch` (NaN rows where infeasible)."""

    feasible: np.ndarray
    opening_scale: np.ndarray
    forces: np.ndarray
    margins: np.ndarray
    mu_star: np.ndarray
    bounded: np.ndarray
    tipping_edge: np.ndarray  # (N,) edge proven to tip (see tipping_edges), -1 where none


def solve_stances_batch(
    positions: np.ndarray,
    normals: np.ndarray,
    mu: np.ndarray,
    priorities: np.ndarray,
    force: np.ndarray,
    moment: np.ndarray,
    opening: str = "angle",
    max_force: Any = None,
    limit_matrices: np.ndarray | None = None,
    limit_bounds: np.ndarray | None = None,
) -> BatchForces:
    """Exact optimal distributions of N stances of k contacts in one forcedist batch call
    (:func:`forcedist.batch.solve_batch`).

    Args: positions (N, k, 3) relative to each problem's origin, normals (N, k, 3), mu (N, k),
    priorities (N, k) or (k,), force (N, 3), moment (N, 3) about the origin (Eqs. 1-4),
    max_force: optional normal-force caps (N): one number for every contact, or (N, k) per
    contact (inf: none; a tether's cable has its largest tension), limit_matrices (N, k, m, 3) and
    limit_bounds (N, k, m): optional linear force limits (the torque-limit rows of
    :func:`torque_limit_rows`).
    """
    from forcedist import batch

    positions = np.asarray(positions, dtype=float)
    normals = np.asarray(normals, dtype=float)
    mu = np.asarray(mu, dtype=float)
    force = np.asarray(force, dtype=float)
    moment = np.asarray(moment, dtype=float)
    n, k = positions.shape[:2]
    priorities = np.broadcast_to(np.asarray(priorities, dtype=float), (n, k))
    feasible = np.zeros(n, dtype=bool)
    scale = np.full(n, np.nan)
    forces = np.full((n, k, 3), np.nan)
    margins = np.full((n, k), np.nan)
    mu_star = mu.copy()
    bounded = np.ones(n, dtype=bool)
    edges = tipping_edges(positions, normals, mu, force, moment)
    rest = np.flatnonzero(edges < 0)
    if rest.size:
        caps = None
        if max_force is not None:
            caps = np.broadcast_to(np.asarray(max_force, dtype=float), (n, k))[rest].copy()
        limits: dict[str, Any] = {}
        if limit_matrices is not None:
            limits["limit_matrices"] = np.asarray(limit_matrices, dtype=float)[rest]
            limits["limit_bounds"] = np.asarray(limit_bounds, dtype=float)[rest]
        with np.errstate(all="ignore"):
            result = batch.solve_batch(
                positions[rest],
                normals[rest],
                mu[rest],
                force[rest],
                moment[rest],
                priorities=np.ascontiguousarray(priorities[rest]),
                max_force=caps,
                opening=opening,
                **limits,
            )
        ok = np.asarray(result.feasible, dtype=bool)
        feasible[rest] = ok
        scale[rest[ok]] = np.asarray(result.opening_scale, dtype=float)[ok]
        forces[rest[ok]] = np.asarray(result.forces, dtype=float)[ok]
        margins[rest[ok]] = np.asarray(result.margins, dtype=float)[ok]
        mu_star[rest] = np.asarray(result.mu_star, dtype=float)
        bounded[rest] = np.asarray(result.bounded, dtype=bool)
    return BatchForces(feasible, scale, forces, margins, mu_star, bounded, edges)


def tipping_infeasible(
    positions: np.ndarray,
    normals: np.ndarray,
    mu: np.ndarray,
    force: np.ndarray,
    moment: np.ndarray,
) -> np.ndarray:
    """Three-contact stances proven infeasible by the moment about a support edge (Eq. 5).

    For the edge line through contacts i and j (unit direction e), only the third contact m has
    a moment about it: moment balance about r_i, projected on e, gives (Eq. 5, the delta
    components of the paper's component frame)

        F_m . w = -(M_O - r_i x F_O) . e,     w = e x (r_m - r_i)   (normal to the contact plane)

    If the whole cone of m (axis n_m, half-angle phi_m = atan(mu_m)) lies on one side of the
    plane w . F = 0 (angle(n_m, +-w) + phi_m <= 90 deg) and the required F_m . w / |w| has the
    other sign, beyond a round-off tolerance of 1e-9 |F_O|, no force in the real cone exists: the
    stance tips over that edge. This is a sufficient
    condition for infeasibility (a proof), not a necessary one; stances it does not reject go to
    the exact solver. Other contact counts than 3 return all False.

    Arrays: positions (N, k, 3) relative to the wrench's origin, normals (N, k, 3), mu (N, k),
    force and moment (N, 3). Returns (N,) bool.
    """
    return tipping_edges(positions, normals, mu, force, moment) >= 0


def tipping_edges(
    positions: np.ndarray,
    normals: np.ndarray,
    mu: np.ndarray,
    force: np.ndarray,
    moment: np.ndarray,
) -> np.ndarray:
    """(N,) index e of the first support edge a stance tips over (see
    :func:`tipping_infeasible`), -1 where none: edge 0 is contacts (0, 1), 1 is (1, 2), 2 is
    (2, 0)."""
    positions = np.asarray(positions, dtype=float)
    n, k = positions.shape[:2]
    out = np.full(n, -1, dtype=int)
    if k != 3 or n == 0:
        return out
    normals = np.asarray(normals, dtype=float)
    unit_n = normals / np.linalg.norm(normals, axis=-1, keepdims=True)
    phi = np.arctan(np.asarray(mu, dtype=float))
    force = np.asarray(force, dtype=float)
    moment = np.asarray(moment, dtype=float)
    tolerance = 1e-9 * (np.linalg.norm(force, axis=-1) + 1e-300)
    for index, (i, j, m) in enumerate(((0, 1, 2), (1, 2, 0), (2, 0, 1))):
        ri = positions[:, i]
        edge = positions[:, j] - ri
        e = edge / np.linalg.norm(edge, axis=-1, keepdims=True)
        w = np.cross(e, positions[:, m] - ri)
        h = np.linalg.norm(w, axis=-1)
        w_hat = w / h[:, None]
        required = -np.einsum("nd,nd->n", moment - np.cross(ri, force), e) / h  # F_m . w_hat
        cos_axis = np.clip(np.einsum("nd,nd->n", unit_n[:, m], w_hat), -1.0, 1.0)
        angle = np.arccos(cos_axis)  # angle(n_m, w_hat)
        above = angle + phi[:, m] <= 0.5 * np.pi  # the cone lies in w . F >= 0
        below = (np.pi - angle) + phi[:, m] <= 0.5 * np.pi  # the cone lies in w . F <= 0
        tips = (above & (required < -tolerance)) | (below & (required > tolerance))
        out[(out < 0) & tips] = index
    return out


class StanceEvaluator:
    """Evaluates stances of one robot on one terrain (see the module docstring for the steps).

    Args:
        robot: a :class:`robots.Robot`.
        terrain: a :class:`scenarios.Terrain` (its meshes are the collision obstacles), or
            ``None`` for no terrain obstacles.
        priorities: leg name -> priority P > 0 (Eq. 15; larger keeps a larger margin). Legs not
            listed get 1.
        payload: optional :class:`robots.Payload` added to gravity.
        margin_threshold: smallest acceptable ``min_margin`` for ``ok``.
        opening: ``"angle"`` (Eq. 15, default) or ``"friction"``.
        check_collisions: run the collision check (step 2).
        q_reference: configuration whose leg joints swinging legs keep and IK starts from
            (default ``robot.q_standing``).
        reuse_ik_seeds: choose each leg's IK solution closest to that leg's last successful
            solution instead of the reference joints (off by default: results then do not depend
            on the order of evaluation).
        max_normal_force: optional cap on each contact's normal force ``n_i . F_i`` (N), the
            ``max_force`` of :class:`forcedist.Contact`; bounds opposing contacts' squeeze.
        min_com_margin: smallest acceptable CoM margin (m, step 6) for ``ok``; 0 accepts any
            stance with a force solution.
        com_margin: ``"exact"`` (compute the CoM margin of every stance with a force solution),
            ``"capped"`` (exact below ``com_margin_cap``, a certified lower bound above it),
            ``"threshold"`` (only test ``>= min_com_margin``, the cheapest mode for searches) or
            ``"off"`` (no CoM margin; ``min_com_margin`` must then be 0).
        com_margin_cap: the cap of mode ``"capped"`` (m); default ``2 min_com_margin``, where a
            search cost that scores ``min(1, com_margin / (2 min_com_margin))`` saturates
            (API.md F: a 4 mm threshold gives an 8 mm cap), and 1 cm when ``min_com_margin``
            is 0.
        torque_limits: keep every joint torque within the robot's actuator limits inside the
            force distribution (step 4); ``False`` solves the cones alone and only checks the
            torques afterwards (step 5).
        tethers: :class:`scenarios.tether.Tether` cables holding the robot in every stance (the
            scenario's ``[[tethers]]``; module docstring): one more contact each, after the feet.
    """

    def __init__(
        self,
        robot: Any,
        terrain: Any = None,
        priorities: Mapping[str, float] | None = None,
        payload: Any = None,
        margin_threshold: float = 0.0,
        opening: str = "angle",
        check_collisions: bool = True,
        q_reference: np.ndarray | None = None,
        reuse_ik_seeds: bool = False,
        max_normal_force: float | None = None,
        min_com_margin: float = 0.0,
        com_margin: str = "exact",
        com_margin_cap: float | None = None,
        torque_limits: bool = True,
        tethers: Sequence[Any] = (),
    ) -> None:
        self.robot = robot
        self.terrain = terrain
        self.leg_names: tuple[str, ...] = tuple(robot.leg_names)
        priorities = dict(priorities or {})
        for leg in priorities:
            self._check_leg(leg)
        self.priorities = {leg: float(priorities.get(leg, 1.0)) for leg in self.leg_names}
        for leg, value in self.priorities.items():
            if not (math.isfinite(value) and value > 0.0):
                raise StanceFormatError(f"priority of leg {leg} must be > 0, got {value}")
        self.payload = payload
        self.margin_threshold = float(margin_threshold)
        self.opening = check_opening(opening)
        self.check_collisions = bool(check_collisions)
        q_ref = robot.q_standing if q_reference is None else q_reference
        self.q_reference = np.array(q_ref, dtype=float)
        if self.q_reference.shape != (robot.model.nq,):
            raise StanceFormatError(
                f"q_reference must have nq = {robot.model.nq} values, got {self.q_reference.shape}"
            )
        self.reuse_ik_seeds = bool(reuse_ik_seeds)
        if max_normal_force is not None and not (
            math.isfinite(float(max_normal_force)) and float(max_normal_force) > 0.0
        ):
            raise StanceFormatError(f"max_normal_force must be > 0 N, got {max_normal_force}")
        self.max_normal_force = None if max_normal_force is None else float(max_normal_force)
        try:
            self.min_com_margin = float(min_com_margin)
        except (TypeError, ValueError) as e:
            raise StanceFormatError(
                f"min_com_margin must be a distance in m, got {min_com_margin!r}"
            ) from e
        if not (math.isfinite(self.min_com_margin) and self.min_com_margin >= 0.0):
            raise StanceFormatError(f"min_com_margin must be >= 0 m, got {min_com_margin!r}")
        if com_margin not in COM_MARGIN_MODES:
            raise StanceFormatError(
                f"com_margin must be one of {', '.join(COM_MARGIN_MODES)}; got {com_margin!r}"
            )
        if com_margin == "off" and self.min_com_margin > 0.0:
            raise StanceFormatError(
                f"com_margin='off' cannot check min_com_margin = {self.min_com_margin} m"
            )
        self.com_margin_mode = com_margin
        if com_margin_cap is None:  # min_com_margin is finite and >= 0 (checked above)
            cap = 2.0 * self.min_com_margin if self.min_com_margin > 0.0 else 0.01
        else:
            try:
                cap = float(com_margin_cap)
            except (TypeError, ValueError) as e:
                raise StanceFormatError(
                    f"com_margin_cap must be a distance in m, got {com_margin_cap!r}"
                ) from e
            if not (math.isfinite(cap) and cap > 0.0):
                raise StanceFormatError(f"com_margin_cap must be > 0 m, got {com_margin_cap!r}")
        self.com_margin_cap = cap
        self.torque_limits = bool(torque_limits)
        self.weight_in_world = float(robot.mass) * np.asarray(GRAVITY, dtype=float)
        self._seeds: dict[str, np.ndarray] = {}
        self._collision_checker: Any = None
        self._joint_names = tuple(name for leg in robot.legs for name in leg.joint_names)
        self._leg_v_indices = np.concatenate([np.asarray(leg.v_indices) for leg in robot.legs])
        self._effort_limits = np.concatenate(
            [np.asarray(leg.effort_limits, dtype=float) for leg in robot.legs]
        )
        self.tethers = tuple(tethers)
        names = [getattr(t, "name", None) for t in self.tethers]
        for name in names:
            if not isinstance(name, str) or name in self.leg_names or names.count(name) > 1:
                raise StanceFormatError(
                    f"tethers need unique names that are not legs ({list(self.leg_names)}), "
                    f"got {names}"
                )
        self.tether_names: tuple[str, ...] = tuple(names)
        self.tether_max_tensions = np.array([t.max_tension for t in self.tethers], dtype=float)
        self._tether_frame_ids = [robot.model.getFrameId(t.frame) for t in self.tethers]

    @classmethod
    def from_scenario(cls, scenario: Any, **overrides: Any) -> StanceEvaluator:
        """The evaluator of a :class:`scenarios.Scenario`: its robot, terrain, leg priorities,
        payload, margin and CoM margin thresholds (keyword ``overrides`` replace any of
        them)."""
        settings = scenario.settings
        kwargs: dict[str, Any] = {
            "robot": scenario.robot,
            "terrain": scenario.terrain,
            "priorities": dict(settings.priorities),
            "payload": scenario.payload,
            "margin_threshold": float(settings.margin_threshold),
            "q_reference": np.asarray(scenario.start.q, dtype=float),
            "opening": getattr(settings, "opening", "angle"),
            "max_normal_force": getattr(settings, "max_normal_force", None),
            "min_com_margin": float(getattr(settings, "min_com_margin", None) or 0.0),
            "tethers": tuple(getattr(scenario, "tethers", ())),
        }
        kwargs.update(overrides)
        return cls(**kwargs)

    # -- helpers --------------------------------------------------------------------------------

    def _check_leg(self, leg: str) -> None:
        if leg not in self.leg_names:
            raise UnknownLegError(
                f"unknown leg {leg!r} of robot {self.robot.name}; legs: {list(self.leg_names)}"
            )

    @property
    def collision_checker(self) -> Any:
        """The :class:`robots.CollisionChecker` with the terrain meshes (built on first use)."""
        if self._collision_checker is None:
            obstacles = [] if self.terrain is None else list(self.terrain.meshes())
            self._collision_checker = robots.CollisionChecker(self.robot, obstacles)
        return self._collision_checker

    def ordered_legs(self, stance: Stance) -> tuple[str, ...]:
        """The contact legs of ``stance`` in the robot's leg order (the contact order)."""
        for leg in stance.contacts:
            self._check_leg(leg)
        for leg in stance.q_free:
            self._check_leg(leg)
        return tuple(leg for leg in self.leg_names if leg in stance.contacts)

    def initial_configuration(self, stance: Stance) -> np.ndarray:
        """q to start from: reference joints, the stance's base pose, ``q_free`` joints and
        (with ``reuse_ik_seeds``) the last IK solutions of the contact legs as seeds."""
        q = self.q_reference.copy()
        q[:7] = stance.base_pose.q7
        for leg_name in self.leg_names:
            leg = self.robot.leg(leg_name)
            if leg_name in stance.q_free:
                values = np.asarray(stance.q_free[leg_name], dtype=float)
                if values.shape != (len(leg.q_indices),):
                    raise StanceFormatError(
                        f"q_free of leg {leg_name} needs {len(leg.q_indices)} joint values, "
                        f"got shape {values.shape}"
                    )
                q[leg.q_indices] = values
            elif self.reuse_ik_seeds and leg_name in stance.contacts and leg_name in self._seeds:
                q[leg.q_indices] = self._seeds[leg_name]
        return q

    def lifted_joints(self, leg: str, base_pose: Any, height: float = 0.04) -> np.ndarray:
        """Joints of a swinging ``leg`` with its foot ``height`` m above the reference foot.

        The reference joints (``q_reference``) at ``base_pose`` put the foot centre at p; the
        leg is solved (IK within limits) for the foot centre ``p + h n``, n the outward normal
        of the closest terrain point (world z without terrain), h = ``height``, halved up to
        three times when unreachable; the reference joints are returned when no lift is
        reachable.
        """
        self._check_leg(leg)
        spec = self.robot.leg(leg)
        q = self.q_reference.copy()
        q[:7] = base_pose.q7
        reference = q[spec.q_indices].copy()
        foot = robots.foot_positions_in_world(self.robot, q)[self.leg_names.index(leg)]
        normal = np.array([0.0, 0.0, 1.0])
        if self.terrain is not None:
            normal = np.asarray(self.terrain.closest_points(foot[None, :]).normal[0], dtype=float)
        h = float(height)
        for _ in range(4):
            target = foot + h * normal  # foot centre; contact point one radius below
            ik = robots.solve_leg_ik(
                self.robot,
                leg,
                base_pose,
                target - spec.foot_radius * normal,
                normal,
                q_leg_init=reference,
            )
            if ik.success:
                return np.asarray(ik.q_leg, dtype=float)
            h /= 2.0
        return reference

    def joint_torques(
        self, q: np.ndarray, legs: Sequence[str], forces: np.ndarray, normals: np.ndarray
    ) -> Any:
        """Quasistatic leg joint torques ``tau = g(q) - sum_i J_ci^T F_i`` (N m).

        The same quantity as :func:`robots.joint_torques` with ``normals_in_world`` (the force
        F_i acts at the contact point fixed on the foot sphere, ``J_ci = J_lin + r [n_i]x J_ang``,
        LOCAL_WORLD_ALIGNED), computed with three Pinocchio calls and numpy only, since this runs
        once per evaluated stance. Returns a :class:`robots.JointTorques` (``base_residual`` the
        six base rows of ``g - sum J^T F``: zero at equilibrium).
        """
        gravity, jacobians = self.contact_statics(q, legs, normals)
        return self._torques(gravity, jacobians, forces)

    def contact_statics(
        self, q: np.ndarray, legs: Sequence[str], normals: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(g(q) (nv,), J (k, 3, nv))``: the generalized gravity and the LOCAL_WORLD_ALIGNED
        Jacobians of the contact points fixed on the foot spheres (``J_lin + r [n_i]x J_ang``),
        three Pinocchio calls."""
        robot = self.robot
        model, data = robot.model, robot.data
        gravity = np.array(pin.computeGeneralizedGravity(model, data, q))
        pin.computeJointJacobians(model, data, q)  # getFrameJacobian places its frame itself
        jacobians = np.zeros((len(legs), 3, model.nv))
        for i, name in enumerate(legs):
            leg = robot.leg(name)
            J = pin.getFrameJacobian(model, data, leg.foot_frame_id, _LWA)
            jacobians[i] = contact_point_jacobian(J[:3], J[3:], leg.foot_radius, normals[i])
        return gravity, jacobians

    def torque_rows(
        self, gravity: np.ndarray, jacobians: np.ndarray, legs: Sequence[str]
    ) -> tuple[np.ndarray, np.ndarray]:
        """The contacts' torque-limit rows (:func:`torque_limit_rows`) with the robot's
        actuator limits."""
        return torque_limit_rows(
            gravity,
            jacobians,
            [self.robot.leg(leg).v_indices for leg in legs],
            [self.robot.leg(leg).effort_limits for leg in legs],
        )

    def tether_jacobians(self, q: np.ndarray) -> np.ndarray:
        """(t, 3, nv) Jacobians of the tethers' attachment points, world axes: the attachment
        frame's LOCAL_WORLD_ALIGNED rows shifted to the point, ``J_a = J_lin - [w]x J_ang`` with
        w = a - frame origin (``a_dot = p_dot + omega x w``). Non-zero on the base columns only
        (the frame is on the base body)."""
        robot = self.robot
        out = np.zeros((len(self.tethers), 3, robot.model.nv))
        if not self.tethers:
            return out
        model, data = robot.model, robot.data
        pin.computeJointJacobians(model, data, q)
        pose = robots.BasePose(q[:3], q[3:7])
        for j, (tether, fid) in enumerate(zip(self.tethers, self._tether_frame_ids, strict=True)):
            J = pin.getFrameJacobian(model, data, fid, _LWA)  # also places data.oMf[fid] at q
            w = tether.attachment_in_world(pose) - np.asarray(data.oMf[fid].translation)
            out[j] = J[:3] - np.cross(w, J[3:].T).T
        return out

    def _torques(
        self,
        gravity: np.ndarray,
        jacobians: np.ndarray,
        forces: np.ndarray,
        tether_jacobians: np.ndarray | None = None,
        tether_forces: np.ndarray | None = None,
    ) -> Any:
        residual = gravity - np.einsum("kdv,kd->v", jacobians, forces)
        if tether_forces is not None and len(tether_forces):
            residual = residual - np.einsum("tdv,td->v", tether_jacobians, tether_forces)
        return robots.JointTorques.from_tau(
            self._joint_names, residual[self._leg_v_indices], self._effort_limits, residual[:6]
        )

    # -- evaluation -----------------------------------------------------------------------------

    def evaluate(self, stance: Stance, q_init: np.ndarray | None = None) -> StanceEvaluation:
        """Evaluate one stance (IK, collision, wrench, exact forces, torques): see module doc.

        ``q_init`` (nq,) overrides the start configuration (the base pose still comes from the
        stance).
        """
        prepared = self._prepare(stance, q_init)
        if isinstance(prepared, StanceEvaluation):
            return prepared
        c = prepared
        distribution, why = self._solve(c)
        return self._com_step([self._finish(c, distribution, why)])[0]

    def evaluate_many(
        self, stances: Sequence[Stance], q_inits: Sequence[np.ndarray | None] | None = None
    ) -> list[StanceEvaluation]:
        """Evaluate many stances: the verdicts of :meth:`evaluate`, with the IK of each leg
        solved for all stances at once (:meth:`_prepare_many`) and the forces of all stances
        with the same number of contacts from one call of the forcedist batch solver
        (:func:`solve_stances_batch`); degenerate contact sets go one by one."""
        if q_inits is None:
            q_inits = [None] * len(stances)
        if len(q_inits) != len(stances):
            raise StanceFormatError(
                f"q_inits must have one entry per stance ({len(stances)}), got {len(q_inits)}"
            )
        prepared = self._prepare_many(stances, q_inits)
        results: list[Any] = list(prepared)
        groups: dict[int, list[int]] = {}
        for i, c in enumerate(prepared):
            if (
                isinstance(c, _Prepared)
                and len(c.legs) >= 1
                and len(c.legs) + len(self.tethers) >= 2
                and not _degenerate(c.all_contacts(self).positions)
            ):
                groups.setdefault(len(c.legs), []).append(i)
        for rows in groups.values():
            group = [prepared[i] for i in rows]
            every = [c.all_contacts(self) for c in group]
            solved = solve_stances_batch(
                np.array([a.positions for a in every]),
                np.array([a.normals for a in every]),
                np.array([a.mu for a in every]),
                np.array([a.priorities for a in every]),
                np.array([c.force for c in group]),
                np.array([c.moment for c in group]),
                self.opening,
                np.array([a.caps for a in every]),
                _stacked_limits([a.limit_matrices for a in every]),
                _stacked_limits([a.limit_bounds for a in every]),
            )
            for j, i in enumerate(rows):
                c = group[j]
                ok = bool(solved.feasible[j])
                distribution = ForceDistribution(
                    feasible=ok,
                    method="exact-batch",
                    opening=self.opening,
                    opening_scale=float(solved.opening_scale[j]) if ok else None,
                    mu_star=solved.mu_star[j],
                    forces=solved.forces[j] if ok else None,
                    margins=solved.margins[j] if ok else None,
                    bounded=bool(solved.bounded[j]),
                )
                edge = int(solved.tipping_edge[j])
                why = None
                if edge >= 0:  # proven to tip: evaluate's answer, with its certificate
                    distribution = _tipped(every[j].names, edge, every[j].mu, self.opening)
                    why = _tipping_reason(every[j].names, edge)
                results[i] = self._finish(c, distribution, why)
        for i, c in enumerate(prepared):
            if isinstance(c, _Prepared) and not isinstance(results[i], StanceEvaluation):
                distribution, why = self._solve(c)
                results[i] = self._finish(c, distribution, why)
        return self._com_step(results)

    def _prepare_many(
        self, stances: Sequence[Stance], q_inits: Sequence[np.ndarray | None]
    ) -> list[Any]:
        """:meth:`_prepare` for many stances, the IK of each leg solved for all of them at once.

        Stances with a ``q_init``, IK seeds (``q_free`` of a contact leg, reused seeds) go one by
        one; the others: each contact point and normal is expressed in its stance's base frame
        (``p_b = R^T (p - o)``, ``n_b = R^T n``) and every leg's targets are solved in one
        :func:`robots.solve_leg_ik_batch` call from the identity base pose, the solution closest
        to the reference joints (exactly what :func:`robots.solve_stance_ik` chooses).
        """
        robot = self.robot
        out: list[Any] = [None] * len(stances)
        batch: list[int] = []
        for i, (stance, q_init) in enumerate(zip(stances, q_inits, strict=True)):
            seeded = q_init is not None or any(leg in stance.q_free for leg in stance.contacts)
            if seeded or self._seeds:  # _seeds is only filled with reuse_ik_seeds
                out[i] = self._prepare(stance, q_init)
            else:
                batch.append(i)
        if not batch:
            return out
        identity = robots.BasePose(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))
        arrays = {}
        frames = {}
        for i in batch:
            legs = self.ordered_legs(stances[i])
            points, normals, mu = self._contact_arrays(stances[i], legs)
            arrays[i] = (legs, points, normals, mu)
            pose = stances[i].base_pose
            frames[i] = (np.asarray(pose.rotation, dtype=float), np.asarray(pose.position, float))
        solved: dict[tuple[int, str], tuple[bool, np.ndarray, float]] = {}
        for leg_name in self.leg_names:
            rows = [i for i in batch if leg_name in stances[i].contacts]
            if not rows:
                continue
            p_base = np.zeros((len(rows), 3))
            n_base = np.zeros((len(rows), 3))
            for j, i in enumerate(rows):
                legs, points, normals, _ = arrays[i]
                k = legs.index(leg_name)
                R, o = frames[i]
                p_base[j] = R.T @ (points[k] - o)
                n_base[j] = R.T @ normals[k]
            leg = robot.leg(leg_name)
            ik = robots.solve_leg_ik_batch(
                robot,
                leg_name,
                identity,
                p_base,
                n_base,
                q_leg_init=self.q_reference[leg.q_indices],
            )
            for j, i in enumerate(rows):
                solved[(i, leg_name)] = (
                    bool(ik.success[j]),
                    np.asarray(ik.q_leg[j], dtype=float),
                    float(ik.residual[j]),
                )
        for i in batch:
            stance = stances[i]
            legs, points, normals, mu = arrays[i]
            q = self.initial_configuration(stance)
            failed = None
            for leg_name in legs:
                ok, q_leg, residual = solved[(i, leg_name)]
                q[robot.leg(leg_name).q_indices] = q_leg
                if not ok and failed is None:
                    failed = (leg_name, residual)
            out[i] = self._after_ik(stance, legs, points, normals, mu, q, failed)
        return out

    def _prepare(self, stance: Stance, q_init: np.ndarray | None) -> Any:
        """Steps 1-3 (reach, collision, load): a :class:`_Prepared`, or the final evaluation
        when a leg is unreachable."""
        legs = self.ordered_legs(stance)
        points, normals, mu = self._contact_arrays(stance, legs)
        if q_init is None:
            q0 = self.initial_configuration(stance)
        else:
            q0 = np.array(q_init, dtype=float)
            if q0.shape != (self.robot.model.nq,):
                raise StanceFormatError(
                    f"q_init must have nq = {self.robot.model.nq} values, got {q0.shape}"
                )
            q0[:7] = stance.base_pose.q7

        # 1. reach
        footholds = {leg: (points[i], normals[i]) for i, leg in enumerate(legs)}
        ik = robots.solve_stance_ik(self.robot, stance.base_pose, footholds, q_init=q0)
        q = np.array(ik.q, dtype=float)
        failed = None
        if not ik.success:
            name = ik.failed_leg  # set whenever success is False: the first leg that did not reach
            failed = (name, float(ik.legs[name].residual))
        return self._after_ik(stance, legs, points, normals, mu, q, failed)

    def _after_ik(
        self,
        stance: Stance,
        legs: tuple[str, ...],
        points: np.ndarray,
        normals: np.ndarray,
        mu: np.ndarray,
        q: np.ndarray,
        failed: tuple[str, float] | None,
    ) -> Any:
        """Steps 2-3 (collision, load) after the IK, or the final evaluation of an unreachable
        stance (``failed`` = (first unreachable leg, its residual))."""
        q[:7] = stance.base_pose.q7
        priorities = np.array([self.priorities[leg] for leg in legs], dtype=float)
        tether_points, tether_directions, tether_reason = self.cables(stance.base_pose)
        tether_fields = {
            "tether_names": self.tether_names,
            "tether_points_in_world": tether_points,
            "tether_directions": tether_directions,
            "tether_max_tensions": self.tether_max_tensions,
        }
        if failed is not None:
            detail = f" (residual {failed[1]:.3f} m)"
            failed_leg = failed[0]
            nan3 = np.full(3, np.nan)
            return StanceEvaluation(
                ok=False,
                reason=f"leg {failed_leg} unreachable{detail}",
                q=q,
                legs=legs,
                contact_points_in_world=points,
                normals=normals,
                mu=mu,
                priorities=priorities,
                wrench_force_in_world=nan3,
                wrench_moment_about_base_in_world=nan3.copy(),
                forces_in_world=None,
                margins=None,
                min_margin=-math.inf,
                opening_scale=None,
                bounded=True,
                torques=None,
                base_pose=stance.base_pose,
                reachable=False,
                max_normal_force=self.max_normal_force,
                min_com_margin=self.min_com_margin,
                **tether_fields,
            )
        if self.reuse_ik_seeds:
            for leg in legs:
                self._seeds[leg] = q[self.robot.leg(leg).q_indices].copy()

        # 2. collision (a cable longer than its tether's max_length fails first)
        reason: str | None = tether_reason
        pairs: tuple[tuple[str, str], ...] = ()
        if self.check_collisions and reason is None:
            report = self.collision_checker.check(q, contact_legs=legs)
            if report.in_collision:
                pairs = tuple(tuple(p) for p in report.pairs)
                first = pairs[0] if pairs else ("?", "?")
                reason = f"collision between {first[0]} and {first[1]}"

        # 3. load, and the statics of the torque limits (step 4)
        wrench = robots.body_wrench(self.robot, q, self.payload)
        gravity, jacobians = self.contact_statics(q, legs, normals)
        limit_matrices = limit_bounds = None
        if self.torque_limits and legs:
            limit_matrices, limit_bounds = self.torque_rows(gravity, jacobians, legs)
        return _Prepared(
            stance=stance,
            legs=legs,
            points=points,
            normals=normals,
            mu=mu,
            priorities=priorities,
            q=q,
            reason=reason,
            pairs=pairs,
            force=np.asarray(wrench.force_in_world, dtype=float),
            moment=np.asarray(wrench.moment_about_base_in_world, dtype=float),
            com=np.asarray(wrench.com_in_world, dtype=float),
            gravity=gravity,
            jacobians=jacobians,
            limit_matrices=limit_matrices,
            limit_bounds=limit_bounds,
            tether_points=tether_points,
            tether_directions=tether_directions,
            tether_jacobians=self.tether_jacobians(q) if self.tethers else None,
        )

    def cables(self, base_pose: Any) -> tuple[np.ndarray, np.ndarray, str | None]:
        """(t, 3) attachment points, (t, 3) unit cable directions of the tethers at a base pose,
        and the reason the stance cannot be held by them (a cable longer than its tether's
        ``max_length``, or an attachment at its anchor), ``None`` when it can."""
        from scenarios.errors import TetherError

        t = len(self.tethers)
        points, directions = np.zeros((t, 3)), np.zeros((t, 3))
        reason = None
        for j, tether in enumerate(self.tethers):
            try:
                cable = tether.cable(base_pose)
            except TetherError as e:
                points[j] = tether.attachment_in_world(base_pose)
                directions[j] = (0.0, 0.0, 1.0)
                reason = reason or str(e)
                continue
            points[j], directions[j] = cable.attachment_in_world, cable.direction_in_world
            if reason is None and tether.too_long(cable.length):
                reason = (
                    f"tether {tether.name} cannot reach: {cable.length:.3f} m to its anchor, "
                    f"longer than its {tether.max_length:.3f} m"
                )
        return points, directions, reason

    def _finish(
        self, c: _Prepared, distribution: ForceDistribution | None, why: str | None
    ) -> StanceEvaluation:
        """Steps 4-5 (forces, threshold, torques) from a force distribution."""
        reason = c.reason
        feasible = distribution is not None and bool(distribution.feasible)
        torques = None
        forces = margins = None
        min_margin = -math.inf
        opening_scale = None
        bounded = True
        if not feasible:
            reason = reason or why or "no force solution"
        tether_forces = None
        if feasible:
            k = len(c.legs)
            every = np.asarray(distribution.forces, dtype=float)
            forces, tether_forces = every[:k], every[k:]  # feet, then the cables
            margins = np.asarray(distribution.margins, dtype=float)[:k]
            min_margin = float(np.min(margins))
            opening_scale = distribution.opening_scale
            bounded = bool(distribution.bounded)
            if reason is None and min_margin < self.margin_threshold:
                reason = f"margin {min_margin:.3g} below threshold {self.margin_threshold:.3g}"
            # 5. torques (inside the limits by step 4, to the solver's tolerance); the cables
            # act on the base rows only
            torques = self._torques(
                c.gravity, c.jacobians, forces, c.tether_jacobians, tether_forces
            )
            if reason is None and np.any(torques.margin < -TORQUE_SLACK):
                reason = _torque_reason(torques)
        return StanceEvaluation(
            ok=reason is None,
            reason=reason,
            q=c.q,
            legs=c.legs,
            contact_points_in_world=c.points,
            normals=c.normals,
            mu=c.mu,
            priorities=c.priorities,
            wrench_force_in_world=c.force,
            wrench_moment_about_base_in_world=c.moment,
            forces_in_world=forces,
            margins=margins,
            min_margin=min_margin,
            opening_scale=opening_scale,
            bounded=bounded,
            torques=torques,
            base_pose=c.stance.base_pose,
            reachable=True,
            collision_pairs=c.pairs,
            feasible=feasible,
            com_in_world=c.com,
            distribution=distribution,
            max_normal_force=self.max_normal_force,
            min_com_margin=self.min_com_margin,
            limit_matrices=c.limit_matrices,
            limit_bounds=c.limit_bounds,
            tether_names=self.tether_names,
            tether_points_in_world=c.tether_points,
            tether_directions=c.tether_directions,
            tether_max_tensions=self.tether_max_tensions,
            tether_forces_in_world=tether_forces,
        )

    # -- CoM margin (step 6) --------------------------------------------------------------------

    def _com_arrays(self, evaluations: Sequence[StanceEvaluation]) -> dict[str, Any]:
        """Stacked :mod:`planner.com_margin` inputs of stances with the same contact count:
        positions relative to the base origin, the wrench about it, the robot's weight m g (a
        payload stays where it is), the normal-force caps; the feet, then the tethers' cables
        (mu = 0, capped at their largest tension)."""
        every = [e.all_contacts() for e in evaluations]
        caps = np.array([a.caps for a in every])
        return {
            "positions": np.array([a.positions for a in every]),
            "normals": np.array([a.normals for a in every]),
            "mu": np.array([a.mu for a in every]),
            "force": np.array([e.wrench_force_in_world for e in evaluations]),
            "moment": np.array([e.wrench_moment_about_base_in_world for e in evaluations]),
            "weight": self.weight_in_world,
            "max_force": caps if np.any(np.isfinite(caps)) else None,
            "limit_matrices": _stacked_limits([a.limit_matrices for a in every]),
            "limit_bounds": _stacked_limits([a.limit_bounds for a in every]),
        }

    def com_margins(
        self, evaluations: Sequence[StanceEvaluation], cap: float | None = None
    ) -> list[ComMargin | None]:
        """The exact CoM margins (:func:`planner.com_margin.com_margins`) of evaluations, all
        stances with the same number of contacts in one batch; ``None`` for a stance without a
        force solution (or fewer than 2 contacts).

        With ``cap`` (m): exact below it, a certified lower bound of at least ``cap`` above it:
        the closed-form certificate of :func:`planner.com_margin.linear_com_margin_bound` from
        the stance's own forces (``upper = inf``, no solver), else the rounds stopped once the
        lower bound reaches ``cap``.
        """
        out: list[ComMargin | None] = [None] * len(evaluations)
        groups: dict[int, list[int]] = {}
        for i, e in enumerate(evaluations):
            if (
                e.feasible
                and e.forces_in_world is not None
                and len(e.legs) + len(e.tether_names) >= 2
            ):
                groups.setdefault(len(e.legs), []).append(i)
        for rows in groups.values():
            group = [evaluations[i] for i in rows]
            arrays = self._com_arrays(group)
            todo = np.arange(len(rows))
            if cap is not None:
                rho = linear_com_margin_bound(
                    arrays["positions"],
                    arrays["normals"],
                    arrays["mu"],
                    np.array([e.all_forces_in_world for e in group]),
                    arrays["weight"],
                    max_force=arrays["max_force"],
                )
                for j in np.flatnonzero(rho >= cap):
                    out[rows[j]] = ComMargin(float(rho[j]), math.inf, np.zeros(3), False, 0, 0)
                todo = np.flatnonzero(rho < cap)
            if todo.size == 0:
                continue
            subset = {
                key: value if key == "weight" or value is None else value[todo]
                for key, value in arrays.items()
            }
            result = com_margins(**subset, enough=cap)
            for j, r in enumerate(todo):
                out[rows[r]] = result.item(j)
        return out

    def with_com_margins(
        self, evaluations: Sequence[StanceEvaluation], cap: float | None = None
    ) -> list[StanceEvaluation]:
        """The evaluations with ``com_margin`` computed (:meth:`com_margins`, exact, or capped
        at ``cap``) where it is missing (the verdict is unchanged)."""
        todo = [i for i, e in enumerate(evaluations) if e.com_margin is None]
        margins = self.com_margins([evaluations[i] for i in todo], cap)
        out = list(evaluations)
        for i, cm in zip(todo, margins, strict=True):
            if cm is not None:
                out[i] = replace(evaluations[i], com_margin=cm.distance, com_margin_result=cm)
        return out

    def plan_fields(self, evaluation: StanceEvaluation) -> dict[str, Any]:
        """The physics keys of a :class:`planner.plan.PlanState` made from ``evaluation``:
        ``com_margin`` (m, ``None`` when not computed), ``torques`` (leg -> joint torques, N m,
        every leg) and ``torque_ratio`` (``max_j |tau_j| / tau_max_j``); ``None`` values
        without forces."""
        torques = evaluation.torques
        if torques is None:
            return {"com_margin": evaluation.com_margin, "torques": None, "torque_ratio": None}
        tau = np.asarray(torques.tau, dtype=float)
        by_leg = {}
        start = 0
        for leg in self.robot.legs:
            by_leg[leg.name] = tau[start : start + leg.n_joints].copy()
            start += leg.n_joints
        return {
            "com_margin": evaluation.com_margin,
            "torques": by_leg,
            "torque_ratio": torque_ratio(tau, torques.effort_limits),
        }

    def plan_contacts(
        self, evaluation: StanceEvaluation
    ) -> tuple[tuple[Any, ...], np.ndarray | None, np.ndarray | None]:
        """The ``contacts``, ``forces`` and ``margins`` of a :class:`planner.plan.PlanState` made
        from ``evaluation``: the feet (leg, foot frame, contact point, normal, mu, priority),
        then the tethers (``kind="tether"``: name, attachment frame, attachment point, cable
        direction, mu 0, anchor, offset, largest tension) with their cable forces and the margin
        1 (plan.py's module docstring). Forces and margins are ``None`` without a force
        solution."""
        from planner.plan import PlanContact

        robot = self.robot
        feet = tuple(
            PlanContact(
                leg=leg,
                frame=robot.leg(leg).foot_frame,
                position=evaluation.contact_points_in_world[i],
                normal=evaluation.normals[i],
                mu=float(evaluation.mu[i]),
                priority=float(evaluation.priorities[i]),
            )
            for i, leg in enumerate(evaluation.legs)
        )
        cables = tuple(
            PlanContact(
                leg=tether.name,
                frame=tether.frame,
                position=evaluation.tether_points_in_world[j],
                normal=evaluation.tether_directions[j],
                mu=0.0,
                priority=1.0,
                kind="tether",
                anchor=tether.anchor_in_world,
                max_tension=tether.max_tension,
                offset=tether.offset_in_frame,
            )
            for j, tether in enumerate(self.tethers)
        )
        forces = evaluation.all_forces_in_world
        margins = evaluation.margins
        if margins is not None and cables:
            margins = np.concatenate([margins, np.ones(len(cables))])
        return feet + cables, forces, margins

    def plan_state(
        self, evaluation: StanceEvaluation, phase: str, stance: int, swing_leg: str | None
    ) -> Any:
        """The :class:`planner.plan.PlanState` of ``evaluation``: the base pose and joints of
        its configuration q, its contacts, forces and margins (:meth:`plan_contacts`), the
        body wrench (world frame, moment about the base) and s*, the physics keys
        (:meth:`plan_fields`), with the search's ``phase``, ``stance`` index and ``swing_leg``."""
        from planner.plan import PlanState

        contacts, forces, margins = self.plan_contacts(evaluation)  # feet, then tethers
        q = np.asarray(evaluation.q, dtype=float)
        return PlanState(
            base_position=q[:3],
            base_quaternion=q[3:7],
            q=q,
            contacts=contacts,
            wrench_force=evaluation.wrench_force_in_world,
            wrench_moment=evaluation.wrench_moment_about_base_in_world,
            forces=forces,
            margins=margins,
            opening_scale=evaluation.opening_scale,
            swing_leg=swing_leg,
            phase=phase,
            stance=stance,
            **self.plan_fields(evaluation),
        )

    def complete_plan_states(self, states: Sequence[Any]) -> list[Any]:
        """Plan states (:class:`planner.plan.PlanState`) with their exact ``com_margin`` filled
        in where it is ``None``: one :func:`planner.com_margin.com_margins` batch per contact
        count, from each state's contacts, wrench, the torque-limit rows at its q and this
        evaluator's robot and caps."""
        todo = [i for i, st in enumerate(states) if st.com_margin is None and len(st.contacts) >= 2]
        out = list(states)
        groups: dict[int, list[int]] = {}
        for i in todo:
            groups.setdefault(len(states[i].contacts), []).append(i)
        foot_cap = math.inf if self.max_normal_force is None else self.max_normal_force
        for _k, rows in groups.items():
            group = [states[i] for i in rows]
            # a tether contact (kind "tether") is a cable: mu 0, capped at its largest tension
            caps = np.array(
                [
                    [float(c.max_tension) if _is_tether(c) else foot_cap for c in st.contacts]
                    for st in group
                ]
            )
            limits: dict[str, Any] = {}
            if self.torque_limits:
                rows_of = []
                for st in group:
                    feet = [i for i, c in enumerate(st.contacts) if not _is_tether(c)]
                    legs = tuple(st.contacts[i].leg for i in feet)
                    normals = np.array([st.contacts[i].normal for i in feet]).reshape(len(feet), 3)
                    gravity, jacobians = self.contact_statics(np.asarray(st.q), legs, normals)
                    a, b = self.torque_rows(gravity, jacobians, legs)
                    full_a = np.zeros((len(st.contacts), a.shape[1], 3))
                    full_b = np.zeros((len(st.contacts), a.shape[1]))
                    full_a[feet], full_b[feet] = a, b
                    rows_of.append((full_a, full_b))
                limits["limit_matrices"] = _stacked_limits([a for a, _ in rows_of])
                limits["limit_bounds"] = _stacked_limits([b for _, b in rows_of])
            result = com_margins(
                np.array([[c.position for c in st.contacts] for st in group])
                - np.array([st.base_position for st in group])[:, None, :],
                np.array([[c.normal for c in st.contacts] for st in group]),
                np.array([[c.mu for c in st.contacts] for st in group]),
                np.array([st.wrench_force for st in group]),
                np.array([st.wrench_moment for st in group]),
                self.weight_in_world,
                max_force=caps if np.any(np.isfinite(caps)) else None,
                **limits,
            )
            for j, i in enumerate(rows):
                out[i] = replace(states[i], com_margin=float(result.distance[j]))
        return out

    def _com_step(self, evaluations: list[StanceEvaluation]) -> list[StanceEvaluation]:
        """Step 6 for evaluations with their forces: the CoM margin (modes ``"exact"`` and
        ``"capped"``) or the threshold test (mode ``"threshold"``, only where everything else
        passed)."""
        if self.com_margin_mode == "off":
            return evaluations
        threshold = self.min_com_margin
        out = list(evaluations)
        if self.com_margin_mode in ("exact", "capped"):
            cap = self.com_margin_cap if self.com_margin_mode == "capped" else None
            out = self.with_com_margins(out, cap)
            for i, e in enumerate(out):
                if e.ok and e.com_margin is not None and e.com_margin < threshold:
                    out[i] = replace(e, ok=False, reason=_com_reason(e.com_margin, threshold))
            return out
        if threshold <= 0.0:
            return out
        groups: dict[int, list[int]] = {}
        for i, e in enumerate(out):
            if e.ok and e.feasible and len(e.legs) + len(e.tether_names) >= 2:
                groups.setdefault(len(e.legs), []).append(i)
        for rows in groups.values():
            group = [out[i] for i in rows]
            passed = com_margins_at_least(
                threshold=threshold,
                forces=np.array([e.all_forces_in_world for e in group]),
                **self._com_arrays(group),
            )
            for j, i in enumerate(rows):
                if not passed[j]:
                    out[i] = replace(out[i], ok=False, reason=_com_reason(None, threshold))
        return out

    def _contact_arrays(
        self, stance: Stance, legs: tuple[str, ...]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k = len(legs)
        points = np.zeros((k, 3))
        normals = np.zeros((k, 3))
        mu = np.zeros(k)
        for i, leg in enumerate(legs):
            points[i], normals[i], mu[i] = _foothold_arrays(stance.contacts[leg], leg)
        return points, normals, mu

    def _solve(self, c: _Prepared) -> tuple[ForceDistribution | None, str | None]:
        """Exact optimal distribution in the base-origin/world-axes frame, under the torque
        limits (step 4), or (None, reason)."""
        every = c.all_contacts(self)
        positions, normals, mu = every.positions, every.normals, every.mu
        force, moment, legs = c.force, c.moment, every.names
        if len(legs) < 2 or not c.legs:
            return None, (
                f"no force solution ({len(c.legs)} foot contact(s), {len(self.tethers)} "
                "tether(s); at least one foot and two contacts needed)"
            )
        if len(legs) == 3:
            edge = int(
                tipping_edges(positions[None], normals[None], mu[None], force[None], moment[None])[
                    0
                ]
            )
            if edge >= 0:
                return _tipped(legs, edge, mu, self.opening), _tipping_reason(legs, edge)
        problem = every.problem(force, moment)
        try:
            result = solve_exact(problem, opening=self.opening)
            if result.bounded and result.extras.get("certified") is False:
                # an answer that fails its own certificate is not a stance to plan with: once
                # more by the general conic path alone, else rejected with the solver's reason
                # (an unbounded squeeze is never certified by design; it stays accepted)
                first = result.extras.get("uncertified_reason", "certificate check failed")
                logger.warning("uncertified stance result (%s): the general path once more", first)
                result = solve_exact(problem, opening=self.opening, fast=False)
                if result.extras.get("certified") is False:
                    why = result.extras.get("uncertified_reason", first)
                    return None, f"no certified force solution ({why})"
            return result, None
        except DegenerateContactsError as e:
            return None, f"no force solution (degenerate contacts: {e})"
        except ShapeError as e:
            return None, f"no force solution ({e})"
        except SolverFailureError as e:
            return None, f"no certified force solution ({e})"


def _is_tether(contact: Any) -> bool:
    """A plan state's tether contact (:class:`planner.plan.PlanContact` ``kind == "tether"``)."""
    return getattr(contact, "kind", "foot") == "tether"


def _tipped(legs: Sequence[str], edge: int, mu: np.ndarray, opening: str) -> ForceDistribution:
    """The infeasible distribution of a stance proven to tip over support edge ``edge``
    (:func:`tipping_edges`), its certificate the edge's two contacts."""
    return ForceDistribution(
        feasible=False,
        method="edge-moment",
        opening=opening,
        opening_scale=None,
        mu_star=np.asarray(mu, dtype=float).copy(),
        forces=None,
        margins=None,
        extras={"certificate": {"kind": "edge_moment", "edge": [legs[edge], legs[(edge + 1) % 3]]}},
    )


def _tipping_reason(legs: Sequence[str], edge: int) -> str:
    """The reason of a stance that tips over support edge ``edge`` (see :func:`tipping_edges`)."""
    return f"no force solution (tips over the edge {legs[edge]}-{legs[(edge + 1) % 3]})"


def _degenerate(points: np.ndarray) -> bool:
    """Coincident or collinear contact points (forcedist would raise): solved one by one."""
    centred = points - points.mean(axis=0)
    spread = float(np.max(np.linalg.norm(centred, axis=1))) if len(points) else 0.0
    if spread <= 1e-9:
        return True
    singular = np.linalg.svd(centred / spread, compute_uv=False)
    return len(singular) < 2 or singular[1] <= 1e-9


def _stacked_limits(arrays: Sequence[np.ndarray | None]) -> np.ndarray | None:
    """Per-stance limit arrays (k, m, ...) stacked to (S, k, m_max, ...), zero-padded; None
    when no stance has any."""
    present = [a for a in arrays if a is not None]
    if not present:
        return None
    m = max(a.shape[1] for a in present)
    shape = present[0].shape
    out = np.zeros((len(arrays), shape[0], m, *shape[2:]))
    for j, a in enumerate(arrays):
        if a is not None:
            out[j, :, : a.shape[1]] = a
    return out


def torque_ratio(tau: Any, effort_limits: Any) -> float:
    """``max_j |tau_j| / tau_max_j`` over the joints with a positive limit (0 without any)."""
    tau = np.abs(np.asarray(tau, dtype=float))
    limits = np.asarray(effort_limits, dtype=float)
    positive = limits > 0.0
    if not np.any(positive):
        return 0.0
    return float(np.max(tau[positive] / limits[positive]))


def _com_reason(com_margin: float | None, threshold: float) -> str:
    """The reason of a stance whose CoM margin is below ``threshold`` (m)."""
    if com_margin is None:
        return f"CoM margin below threshold {threshold * 1000:.1f} mm"
    if not math.isfinite(com_margin):
        return "no force solution"
    return f"CoM margin {com_margin * 1000:.1f} mm below threshold {threshold * 1000:.1f} mm"


def _torque_reason(torques: Any) -> str:
    names = list(torques.names)
    worst = torques.worst_joint
    try:
        j = names.index(worst)
        return (
            f"torque limit at joint {worst} (|{float(torques.tau[j]):.1f}| > "
            f"{float(torques.effort_limits[j]):.1f} N m)"
        )
    except ValueError:
        return f"torque limit at joint {worst}"
