"""A quasistatic plan and its ``plan.json`` file.

A :class:`Plan` is a sequence of :class:`PlanState` s from a scenario's start to its goal. Every
state is a static equilibrium of the robot at configuration ``q`` with its contacts: the contact
forces ``forces`` (the force of the environment on the robot at each contact, world frame, contact
order) balance the external wrench (F_O, M_O) of the body about the base origin O::

    sum_i F_i + F_O = 0,        sum_i (p_i - o) x F_i + M_O = 0

with p_i the contact points and o the base origin, all in world coordinates (the forcedist sign
convention, paper Eqs. 1-4). ``margins`` are the margins against slip N_i = 1 - phi*_i / phi_i of
Eq. (24) at the optimal opening scale ``opening_scale`` (s*, Eq. 15).

``plan.json`` contract (keys may be added, never renamed)::

    {"scenario", "robot", "seed", "margin_threshold", "foot_radius": {leg: r},
     "goal": {"position", "tolerance"}, "payload": null | {"force", "moment"},
     "states": [{"base": {"position", "quaternion" (x, y, z, w)}, "q" (Pinocchio order, nq),
                 "contacts": [{"leg", "frame", "position" (contact point, world), "normal", "mu",
                               "priority"}],
                 "wrench": {"force", "moment"} (external wrench about the base origin, world),
                 "forces" (contact order), "margins", "opening_scale", "swing_leg",
                 + "phase", "stance"}],
     "summary": {...}}

Added keys: top level ``"format"`` (``"stanceplan-plan/1"``), ``"opening"`` (how the cones open,
``"angle"`` or ``"friction"``) and ``"goal_metric"``; per state ``"phase"`` (``"start"``,
``"support"``, ``"lift"``, ``"swing"``, ``"place"``) and ``"stance"`` (index of the stance, i.e. of
the support phase, the state belongs to).

Physics keys (issue 13; absent in older plans, read as ``None``): per state ``"com_margin"`` (m:
how far the centre of mass can move horizontally before the contacts have no force solution,
:mod:`planner.com_margin`), ``"torques"`` (``{leg: [N m per leg joint, chain order]}``, every leg,
``tau = g(q) - sum_i J_i^T F_i``) and ``"torque_ratio"`` (``max_j |tau_j| / tau_max_j`` over the
actuated leg joints); top level ``"min_com_margin"`` (m, the threshold every state meets) and
``"effort_limits"`` (``{joint: tau_max in N m}``, the actuator limits the plan was made under) and
``"max_normal_force"`` (N, the optional normal-force cap, ``null`` when none).

Search keys of ``"summary"`` (issue 13): ``"failure"`` (``null`` for a plan that reaches its goal,
else ``{"stage": "start" | "frontier" | "budget" | "backstop", "check": the first failing check,
"message": one line}``, :class:`planner.search.PlanFailure`), ``"expansions"`` and
``"evaluations"`` (the search's deterministic counts) with their budget ``"max_expansions"`` and
``"max_evaluations"``, ``"time_limit"`` (the wall-clock backstop, s), ``"pruned"`` (nodes dropped
by the bounded backtracking) and ``"body_alignment"``.

Tether keys (issue 14; absent in older plans): every contact has ``"kind"``, ``"foot"`` or
``"tether"``. A tether contact (after the feet, a cable of :mod:`scenarios.tether`) has its name in
``"leg"``, the robot frame it is fixed to in ``"frame"``, the attachment point a in ``"position"``,
the unit cable direction ``d = (anchor - a) / |anchor - a|`` in ``"normal"``, ``"mu": 0``, and
``"anchor"`` (world point), ``"offset"`` (the attachment in ``frame``, m), ``"max_tension"`` (N) and
``"tension"`` (``d . F``, N, written for reading; recomputed from ``"forces"``). Its force pulls
along d with ``0 <= tension <= max_tension``. Its entry in ``"margins"`` is 1: the cable force lies
on the cable (phi*_i = 0, so N_i = 1 - phi*_i / phi_i = 1 in the limit of a vanishing cone;
forcedist reports mu = 0 contacts as 0 and leaves them out of the min); :attr:`PlanState.min_margin`
and :attr:`PlanState.legs` count the feet only.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from planner.errors import PlanFormatError, PlannerError
from planner.output_files import atomic_write_text

__all__ = [
    "CONTACT_KINDS",
    "PHASES",
    "PLAN_FORMAT",
    "Plan",
    "PlanContact",
    "PlanFormatError",
    "PlanPayload",
    "PlanState",
    "read_plan",
    "write_plan",
]

PLAN_FORMAT = "stanceplan-plan/1"
#: The kinds of a plan contact (``PlanContact.kind``).
CONTACT_KINDS: tuple[str, ...] = ("foot", "tether")
PHASES: tuple[str, ...] = ("start", "support", "lift", "swing", "place")


def _array(value: Any, shape: tuple[int | None, ...], name: str) -> np.ndarray:
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise PlanFormatError(f"{name} must be numbers, got {value!r}") from e
    if array.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(array.shape, shape, strict=False)
    ):
        shown = tuple("k" if s is None else s for s in shape)
        raise PlanFormatError(f"{name} must have shape {shown}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise PlanFormatError(f"{name} must be finite, got {array.tolist()}")
    array.setflags(write=False)
    return array


def _key(data: Mapping[str, Any], key: str, where: str) -> Any:
    if not isinstance(data, Mapping):
        raise PlanFormatError(f"{where} must be an object, got {type(data).__name__}")
    if key not in data:
        raise PlanFormatError(f"{where} is missing key {key!r}")
    return data[key]


def _float(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PlanFormatError(f"{name} must be a number, got {value!r}")
    return float(value)


def _optional_float(value: Any, name: str) -> float | None:
    return None if value is None else _float(value, name)


def _optional_torques(value: Any, name: str) -> dict[str, Any] | None:
    if value is None:
        return None
    if not isinstance(value, Mapping):
        raise PlanFormatError(f"{name} must be an object {{leg: [N m, ...]}}, got {value!r}")
    return dict(value)


def _finite_or_none(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def _int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise PlanFormatError(f"{name} must be an integer, got {value!r}")
    return int(value)


class PlanPayload(NamedTuple):
    """The payload wrench of a plan, world frame: force (N) and moment about the base origin
    (N m), added to gravity in every state's wrench."""

    force_in_world: np.ndarray
    moment_about_base_in_world: np.ndarray


@dataclass(frozen=True)
class PlanContact:
    """One contact of a state.

    Attributes:
        leg: short leg name (``"LF"``).
        frame: the leg's foot frame (URDF name).
        position: contact point p_i in the world, one foot radius below the foot frame centre
            along the normal: ``p = foot_frame - radius * normal`` (m).
        normal: unit outward surface normal n_i (into the robot), world frame.
        mu: friction coefficient mu_i (cone half-angle atan(mu_i), Eq. 12).
        priority: contact point priority P_i > 0 (Eq. 15).
        kind: ``"foot"`` or ``"tether"`` (a cable: ``leg`` is the tether's name, ``frame`` the
            frame it is fixed to, ``position`` its attachment point a, ``normal`` the unit cable
            direction toward ``anchor``, ``mu`` 0; see the module docstring).
        anchor: a tether's anchor (world, m); ``None`` for a foot.
        max_tension: a tether's largest tension (N); ``None`` for a foot.
        offset: a tether's attachment point in ``frame`` (m); ``None`` for a foot.
    """

    leg: str
    frame: str
    position: np.ndarray
    normal: np.ndarray
    mu: float
    priority: float
    kind: str = "foot"
    anchor: np.ndarray | None = None
    max_tension: float | None = None
    offset: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _array(self.position, (3,), f"{self.leg} position"))
        normal = _array(self.normal, (3,), f"{self.leg} normal")
        length = float(np.linalg.norm(normal))
        if length <= 1e-12:
            raise PlanFormatError(f"contact {self.leg!r} normal has zero length")
        unit = normal / length
        unit.setflags(write=False)
        object.__setattr__(self, "normal", unit)
        object.__setattr__(self, "mu", float(self.mu))
        object.__setattr__(self, "priority", float(self.priority))
        if self.kind not in CONTACT_KINDS:
            raise PlanFormatError(
                f"contact {self.leg!r} kind must be one of {list(CONTACT_KINDS)}, got {self.kind!r}"
            )
        if self.kind == "tether":
            if self.anchor is None or self.max_tension is None:
                raise PlanFormatError(f"tether {self.leg!r} needs an anchor and a max_tension")
            object.__setattr__(self, "anchor", _array(self.anchor, (3,), f"{self.leg} anchor"))
            offset = np.zeros(3) if self.offset is None else self.offset
            object.__setattr__(self, "offset", _array(offset, (3,), f"{self.leg} offset"))
            tension = float(self.max_tension)
            if not (math.isfinite(tension) and tension > 0.0):
                raise PlanFormatError(
                    f"tether {self.leg!r} max_tension must be > 0 N, got {tension}"
                )
            object.__setattr__(self, "max_tension", tension)
        elif self.anchor is not None or self.max_tension is not None or self.offset is not None:
            raise PlanFormatError(f"foot contact {self.leg!r} has tether keys")

    @property
    def is_tether(self) -> bool:
        """Whether this contact is a tether's cable."""
        return self.kind == "tether"

    def to_dict(self) -> dict[str, Any]:
        out = {
            "leg": self.leg,
            "frame": self.frame,
            "position": self.position.tolist(),
            "normal": self.normal.tolist(),
            "mu": self.mu,
            "priority": self.priority,
            "kind": self.kind,
        }
        if self.is_tether:
            out["anchor"] = self.anchor.tolist()
            out["offset"] = self.offset.tolist()
            out["max_tension"] = self.max_tension
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "contact") -> PlanContact:
        leg = _key(data, "leg", where)
        if not isinstance(leg, str):
            raise PlanFormatError(f"{where}.leg must be a string, got {leg!r}")
        kind = data.get("kind", "foot")
        tether: dict[str, Any] = {}
        if kind == "tether":
            tether = {
                "anchor": _key(data, "anchor", where),
                "max_tension": _float(_key(data, "max_tension", where), f"{where}.max_tension"),
                "offset": data.get("offset"),
            }
        return cls(
            leg=leg,
            frame=str(_key(data, "frame", where)),
            position=_key(data, "position", where),
            normal=_key(data, "normal", where),
            mu=_float(_key(data, "mu", where), f"{where}.mu"),
            priority=_float(_key(data, "priority", where), f"{where}.priority"),
            kind=str(kind),
            **tether,
        )


@dataclass(frozen=True)
class PlanState:
    """One quasistatic state of a plan.

    Attributes:
        base_position: base frame origin o in the world (m); equals ``q[:3]``.
        base_quaternion: base orientation (x, y, z, w); equals ``q[3:7]``.
        q: full configuration (nq,), Pinocchio order (free flyer first).
        contacts: the contacts, in the order of ``forces`` and ``margins``.
        wrench_force: F_O, the external force on the robot (gravity m g at the CoM + payload),
            world frame (N).
        wrench_moment: M_O, the external moment about the base origin o, world frame (N m).
        forces: F_i (k, 3), force of the environment on the robot at contact i, world frame;
            ``sum F_i + F_O = 0`` and ``sum (p_i - o) x F_i + M_O = 0``.
        margins: margins against slip N_i of Eq. (24), shape (k,).
        opening_scale: optimal opening scale s* (Eq. 15), ``None`` when unbounded/unknown.
        swing_leg: the leg that is (or is about to be) lifted in this phase, ``None`` if none.
        phase: ``"start"``, ``"support"``, ``"lift"``, ``"swing"`` or ``"place"``.
        stance: index of the stance (support phase) the state belongs to.
        com_margin: CoM margin (m), ``None`` when not computed.
        torques: leg -> joint torques (N m, the leg's joint order), every leg; ``None`` when not
            computed.
        torque_ratio: ``max_j |tau_j| / tau_max_j`` (``None`` when not computed).
    """

    base_position: np.ndarray
    base_quaternion: np.ndarray
    q: np.ndarray
    contacts: tuple[PlanContact, ...]
    wrench_force: np.ndarray
    wrench_moment: np.ndarray
    forces: np.ndarray
    margins: np.ndarray
    opening_scale: float | None
    swing_leg: str | None
    phase: str = "support"
    stance: int = 0
    com_margin: float | None = None
    torques: Mapping[str, np.ndarray] | None = None
    torque_ratio: float | None = None

    def __post_init__(self) -> None:
        contacts = tuple(self.contacts)
        k = len(contacts)
        object.__setattr__(self, "contacts", contacts)
        object.__setattr__(self, "base_position", _array(self.base_position, (3,), "base position"))
        quat = _array(self.base_quaternion, (4,), "base quaternion")
        norm = float(np.linalg.norm(quat))
        if abs(norm - 1.0) > 1e-6:
            raise PlanFormatError(f"base quaternion must have unit norm, got norm {norm}")
        object.__setattr__(self, "base_quaternion", quat)
        object.__setattr__(self, "q", _array(self.q, (None,), "q"))
        object.__setattr__(self, "wrench_force", _array(self.wrench_force, (3,), "wrench force"))
        object.__setattr__(self, "wrench_moment", _array(self.wrench_moment, (3,), "wrench moment"))
        object.__setattr__(self, "forces", _array(self.forces, (k, 3), "forces"))
        object.__setattr__(self, "margins", _array(self.margins, (k,), "margins"))
        if self.opening_scale is not None:
            object.__setattr__(self, "opening_scale", float(self.opening_scale))
        if self.phase not in PHASES:
            raise PlanFormatError(f"phase must be one of {list(PHASES)}, got {self.phase!r}")
        if self.com_margin is not None:
            object.__setattr__(self, "com_margin", float(self.com_margin))
        if self.torque_ratio is not None:
            object.__setattr__(self, "torque_ratio", float(self.torque_ratio))
        if self.torques is not None:
            if not isinstance(self.torques, Mapping):
                raise PlanFormatError("torques must be an object {leg: [N m, ...]}")
            torques = {
                str(leg): _array(tau, (None,), f"torques of leg {leg}")
                for leg, tau in self.torques.items()
            }
            object.__setattr__(self, "torques", torques)

    @property
    def legs(self) -> tuple[str, ...]:
        """Legs with a foot in contact, contact order (tethers are not legs)."""
        return tuple(c.leg for c in self.contacts if not c.is_tether)

    @property
    def tethers(self) -> tuple[PlanContact, ...]:
        """The state's tether contacts (cables), contact order."""
        return tuple(c for c in self.contacts if c.is_tether)

    @property
    def tether_tensions(self) -> dict[str, float]:
        """Tether name -> tension ``d . F`` (N) of its cable."""
        return {
            c.leg: float(np.dot(c.normal, self.forces[i]))
            for i, c in enumerate(self.contacts)
            if c.is_tether
        }

    @property
    def min_margin(self) -> float:
        """Smallest margin of the state's feet (``-inf`` without a foot in contact)."""
        feet = [m for m, c in zip(self.margins, self.contacts, strict=True) if not c.is_tether]
        return float(np.min(feet)) if feet else -math.inf

    def contact(self, leg: str) -> PlanContact | None:
        """The contact of ``leg``, ``None`` when it is swinging."""
        for c in self.contacts:
            if c.leg == leg:
                return c
        return None

    def to_dict(self) -> dict[str, Any]:
        return {
            "base": {
                "position": self.base_position.tolist(),
                "quaternion": self.base_quaternion.tolist(),
            },
            "q": self.q.tolist(),
            "contacts": [self._contact_dict(i) for i in range(len(self.contacts))],
            "wrench": {"force": self.wrench_force.tolist(), "moment": self.wrench_moment.tolist()},
            "forces": self.forces.tolist(),
            "margins": self.margins.tolist(),
            "opening_scale": self.opening_scale,
            "swing_leg": self.swing_leg,
            "phase": self.phase,
            "stance": self.stance,
            "com_margin": _finite_or_none(self.com_margin),
            "torques": None
            if self.torques is None
            else {leg: tau.tolist() for leg, tau in self.torques.items()},
            "torque_ratio": _finite_or_none(self.torque_ratio),
        }

    def _contact_dict(self, i: int) -> dict[str, Any]:
        out = self.contacts[i].to_dict()
        if self.contacts[i].is_tether:
            out["tension"] = float(np.dot(self.contacts[i].normal, self.forces[i]))
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "state") -> PlanState:
        base = _key(data, "base", where)
        wrench = _key(data, "wrench", where)
        raw_contacts = _key(data, "contacts", where)
        if not isinstance(raw_contacts, list):
            raise PlanFormatError(f"{where}.contacts must be a list")
        contacts = tuple(
            PlanContact.from_dict(c, f"{where}.contacts[{i}]") for i, c in enumerate(raw_contacts)
        )
        opening_scale = _key(data, "opening_scale", where)
        swing = _key(data, "swing_leg", where)
        if swing is not None and not isinstance(swing, str):
            raise PlanFormatError(f"{where}.swing_leg must be a leg name or null, got {swing!r}")
        forces = _key(data, "forces", where)
        if len(contacts) == 0 and forces == []:
            forces = np.zeros((0, 3))
        state = cls(
            base_position=_key(base, "position", f"{where}.base"),
            base_quaternion=_key(base, "quaternion", f"{where}.base"),
            q=_key(data, "q", where),
            contacts=contacts,
            wrench_force=_key(wrench, "force", f"{where}.wrench"),
            wrench_moment=_key(wrench, "moment", f"{where}.wrench"),
            forces=forces,
            margins=_key(data, "margins", where),
            opening_scale=None
            if opening_scale is None
            else _float(opening_scale, f"{where}.opening_scale"),
            swing_leg=swing,
            phase=str(data.get("phase", "support")),
            stance=_int(data.get("stance", 0), f"{where}.stance"),
            com_margin=_optional_float(data.get("com_margin"), f"{where}.com_margin"),
            torques=_optional_torques(data.get("torques"), f"{where}.torques"),
            torque_ratio=_optional_float(data.get("torque_ratio"), f"{where}.torque_ratio"),
        )
        for i, (c, raw) in enumerate(zip(state.contacts, raw_contacts, strict=True)):
            written = raw.get("tension") if c.is_tether else None
            if written is None:
                continue
            tension = float(np.dot(c.normal, state.forces[i]))
            value = _float(written, f"{where}.contacts[{i}].tension")
            if abs(value - tension) > 1e-6 * max(1.0, abs(tension)):
                raise PlanFormatError(
                    f"{where}.contacts[{i}].tension {value:.6g} N differs from its force along "
                    f"the cable, {tension:.6g} N"
                )
        return state


@dataclass(frozen=True)
class Plan:
    """A quasistatic plan: the states from the start stance toward the goal.

    Attributes:
        scenario: scenario name (or TOML path) the plan was made for.
        robot: robot name (``robots.load_robot`` name).
        seed: the random seed of the search (OMPL's RNG).
        margin_threshold: the smallest margin every state must keep.
        foot_radius: foot radius r per leg (m); contact = foot frame centre - r n.
        goal_position: goal of the base (world, m).
        goal_tolerance: largest allowed distance of the last base to the goal (m), measured with
            ``goal_metric`` (``"xyz"``: Euclidean, ``"xy"``: horizontal).
        payload: ``None`` or a :class:`PlanPayload` (force, moment about the base origin, world
            frame); a ``(force, moment)`` pair is converted.
        states: the states.
        summary: free-form summary (success, stances, states, min_margin, seconds, ...).
        opening: how the friction cones open, ``"angle"`` (Eq. 15) or ``"friction"``.
        goal_metric: ``"xyz"`` or ``"xy"``.
        com_margin_threshold: the CoM margin (m) every state must keep (0: none required);
            written as the top-level ``"min_com_margin"``.
        effort_limits: joint -> actuator torque limit tau_max (N m) the plan was made under,
            ``None`` when unknown (older plans).
        max_normal_force: the normal-force cap of every contact (N) the plan was made under,
            ``None`` when uncapped.
    """

    scenario: str
    robot: str
    seed: int
    margin_threshold: float
    foot_radius: Mapping[str, float]
    goal_position: np.ndarray
    goal_tolerance: float
    payload: PlanPayload | None
    states: tuple[PlanState, ...]
    summary: Mapping[str, Any] = field(default_factory=dict)
    opening: str = "angle"
    goal_metric: str = "xyz"
    com_margin_threshold: float = 0.0
    effort_limits: Mapping[str, float] | None = None
    max_normal_force: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "states", tuple(self.states))
        object.__setattr__(self, "com_margin_threshold", float(self.com_margin_threshold))
        if self.effort_limits is not None:
            object.__setattr__(
                self, "effort_limits", {str(k): float(v) for k, v in self.effort_limits.items()}
            )
        object.__setattr__(self, "goal_position", _array(self.goal_position, (3,), "goal position"))
        object.__setattr__(self, "foot_radius", {k: float(v) for k, v in self.foot_radius.items()})
        if self.payload is not None:
            force, moment = self.payload
            object.__setattr__(
                self,
                "payload",
                PlanPayload(
                    _array(force, (3,), "payload force"), _array(moment, (3,), "payload moment")
                ),
            )
        if self.goal_metric not in ("xyz", "xy"):
            raise PlanFormatError(f"goal_metric must be 'xyz' or 'xy', got {self.goal_metric!r}")

    @property
    def min_margin(self) -> float:
        """Smallest margin over all states (``-inf`` for an empty plan)."""
        return min((s.min_margin for s in self.states), default=-math.inf)

    @property
    def smallest_com_margin(self) -> float | None:
        """Smallest CoM margin (m) over the states that carry one (``None`` if none does)."""
        values = [s.com_margin for s in self.states if s.com_margin is not None]
        return min(values) if values else None

    @property
    def largest_torque_ratio(self) -> float | None:
        """Largest ``|tau_j| / tau_max_j`` over the states that carry one (``None`` if none)."""
        values = [s.torque_ratio for s in self.states if s.torque_ratio is not None]
        return max(values) if values else None

    @property
    def num_stances(self) -> int:
        """Number of distinct stances (support phases) in the plan."""
        return len({s.stance for s in self.states})

    def distance_to_goal(self, position: Sequence[float] | None = None) -> float:
        """Distance of ``position`` (default: the last base) to the goal with ``goal_metric``."""
        if position is None:
            if not self.states:
                return math.inf
            position = self.states[-1].base_position
        delta = np.asarray(position, dtype=float) - self.goal_position
        if self.goal_metric == "xy":
            delta = delta[:2]
        return float(np.linalg.norm(delta))

    def with_summary(self, **items: Any) -> Plan:
        """A copy with ``items`` merged into the summary."""
        summary = dict(self.summary)
        summary.update(items)
        return replace(self, summary=summary)

    def to_dict(self) -> dict[str, Any]:
        """The ``plan.json`` object (module docstring)."""
        return {
            "format": PLAN_FORMAT,
            "scenario": self.scenario,
            "robot": self.robot,
            "seed": int(self.seed),
            "margin_threshold": float(self.margin_threshold),
            "opening": self.opening,
            "foot_radius": dict(self.foot_radius),
            "goal": {
                "position": self.goal_position.tolist(),
                "tolerance": float(self.goal_tolerance),
            },
            "goal_metric": self.goal_metric,
            "payload": None
            if self.payload is None
            else {
                "force": self.payload.force_in_world.tolist(),
                "moment": self.payload.moment_about_base_in_world.tolist(),
            },
            "min_com_margin": float(self.com_margin_threshold),
            "effort_limits": None if self.effort_limits is None else dict(self.effort_limits),
            "max_normal_force": _finite_or_none(self.max_normal_force),
            "states": [s.to_dict() for s in self.states],
            "summary": _jsonable(dict(self.summary)),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Plan:
        """Read the ``plan.json`` object; :class:`PlanFormatError` names a bad or missing key."""
        if not isinstance(data, Mapping):
            raise PlanFormatError(f"a plan must be a JSON object, got {type(data).__name__}")
        goal = _key(data, "goal", "plan")
        raw_payload = _key(data, "payload", "plan")
        payload = None
        if raw_payload is not None:
            payload = (
                _key(raw_payload, "force", "plan.payload"),
                _key(raw_payload, "moment", "plan.payload"),
            )
        raw_states = _key(data, "states", "plan")
        if not isinstance(raw_states, list):
            raise PlanFormatError("plan.states must be a list")
        foot_radius = _key(data, "foot_radius", "plan")
        if not isinstance(foot_radius, Mapping):
            raise PlanFormatError("plan.foot_radius must be an object {leg: radius}")
        summary = data.get("summary", {})
        limits = data.get("effort_limits")
        if limits is not None and not isinstance(limits, Mapping):
            raise PlanFormatError("plan.effort_limits must be an object {joint: N m}")
        return cls(
            scenario=str(_key(data, "scenario", "plan")),
            robot=str(_key(data, "robot", "plan")),
            seed=_int(_key(data, "seed", "plan"), "seed"),
            margin_threshold=_float(_key(data, "margin_threshold", "plan"), "margin_threshold"),
            foot_radius={str(k): _float(v, f"foot_radius.{k}") for k, v in foot_radius.items()},
            goal_position=_key(goal, "position", "plan.goal"),
            goal_tolerance=_float(_key(goal, "tolerance", "plan.goal"), "goal.tolerance"),
            payload=payload,
            states=tuple(PlanState.from_dict(s, f"states[{i}]") for i, s in enumerate(raw_states)),
            summary=dict(summary) if isinstance(summary, Mapping) else {},
            opening=str(data.get("opening", "angle")),
            goal_metric=str(data.get("goal_metric", "xyz")),
            com_margin_threshold=_float(data.get("min_com_margin", 0.0), "min_com_margin"),
            effort_limits=None
            if limits is None
            else {str(k): _float(v, f"effort_limits.{k}") for k, v in limits.items()},
            max_normal_force=_optional_float(data.get("max_normal_force"), "max_normal_force"),
        )


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_plan(plan: Plan, path: str | Path) -> Path:
    """Write ``plan`` as JSON to ``path`` (parent directories are created); return the path.

    The file is replaced atomically (:func:`planner.output_files.atomic_write_text`): a failed
    or interrupted write leaves the previous file as it was.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise PlannerError(f"cannot write plan to {path}: {e}") from e
    atomic_write_text(path, json.dumps(plan.to_dict(), indent=1) + "\n")  # OutputError
    return path


def read_plan(path: str | Path) -> Plan:
    """Read a ``plan.json`` file; :class:`PlanFormatError` when it is not a valid plan."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise PlanFormatError(f"cannot read plan file {path}: {e}") from e
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise PlanFormatError(f"{path} is not JSON: {e}") from e
    try:
        return Plan.from_dict(data)
    except PlanFormatError as e:
        raise PlanFormatError(f"{path}: {e}") from e
