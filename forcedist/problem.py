"""Contacts and the contact force distribution problem.

A :class:`ContactProblem` holds k point contacts with friction and the known external wrench
(F_O, M_O) acting on the body, the moment taken about the origin O of the frame the contact
positions are given in (the paper's body frame, Eqs. 1-4).

Static equilibrium of the body (the sign convention used everywhere in stanceplan)::

    sum_i F_Ci + F_O = 0
    sum_i r_Ci x F_Ci + M_O = 0

where F_Ci is the force the environment exerts on the robot at contact C_i. Written with the
equilibrium matrix ``A`` (6 x 3k) this is ``A f + w = 0`` with ``f = (F_C1, ..., F_Ck)`` stacked
and ``w = (F_O, M_O)``.

A force is inside the friction cone of contact i (unit normal n_i, coefficient mu_i) when::

    F^T (I - (1 + mu_i^2) n_i n_i^T) F <= 0   and   n_i . F >= 0

i.e. the angle between F and n_i is at most phi_i = atan(mu_i) (Eq. 12). A contact with
``mu = 0`` is a unilateral contact along its normal: a cable or tether pulling along ``normal``,
or a frictionless support.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from forcedist.errors import (
    DegenerateContactsError,
    ForceLimitError,
    FrictionError,
    NonFiniteError,
    PriorityError,
    ShapeError,
    ZeroNormalError,
)
from forcedist.problem_format import ProblemRecord, parse_problem

__all__ = ["Contact", "ContactProblem", "cross_matrix"]


def cross_matrix(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix [v]x with [v]x u = v x u."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _norm(v: np.ndarray) -> float:
    """|v| without overflow or underflow of the squares (loads of 1e-300 .. 1e300)."""
    top = float(np.max(np.abs(v)))
    return top * float(np.linalg.norm(v / top)) if top > 0 else 0.0


def _vector3(value: Any, name: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise ShapeError(f"{name} must be 3 numbers, got {value!r}") from e
    if array.shape != (3,):
        raise ShapeError(f"{name} must have shape (3,), got shape {array.shape}: {value!r}")
    if not np.all(np.isfinite(array)):
        raise NonFiniteError(f"{name} must be finite, got {array.tolist()}")
    return array


def _scalar(value: Any, name: str) -> float:
    if isinstance(value, bool):
        raise ShapeError(f"{name} must be a number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError) as e:
        raise ShapeError(f"{name} must be a number, got {value!r}") from e
    if not math.isfinite(number):
        raise NonFiniteError(f"{name} must be finite, got {number}")
    return number


@dataclass(frozen=True)
class Contact:
    """A point contact with Coulomb friction.

    Attributes:
        position: contact point r_i in the problem frame (any length unit).
        normal: unit surface normal n_i, pointing from the surface into the robot (the direction
            a pushing foot force has). Given any length > 0, it is normalised.
        mu: friction coefficient mu_i >= 0; the real cone half-angle is phi_i = atan(mu_i).
            ``mu = 0`` makes a unilateral contact along ``normal`` (e.g. a cable).
        priority: contact point priority P_i > 0 (Eq. 15); larger is higher priority, i.e. the
            cone opens more slowly and the contact keeps a larger margin against slip.
        max_force: optional largest normal force n_i . F_i (same unit as the load). ``None``
            means unlimited. It is the one-row case of the linear limits below.
        name: optional label (a leg name), carried through to results.
        limit_matrix: optional linear force limits G_i, shape (m, 3), problem frame: the force
            must satisfy ``G_i @ F_i <= limit_bounds`` (row-wise). E.g. joint torque limits of
            the leg of this contact: tau = g(q) - J_i^T F_i and |tau_j| <= tau_max_j give the
            rows ``J_ij . F_i <= tau_max_j + g_j`` and ``-J_ij . F_i <= tau_max_j - g_j``.
            ``None`` (or m = 0) means no limits.
        limit_bounds: the bounds b_i, shape (m,), in load units (N for a force row, N m for a
            torque row); any finite values (a negative bound excludes F_i = 0).
    """

    position: np.ndarray
    normal: np.ndarray
    mu: float
    priority: float = 1.0
    max_force: float | None = None
    name: str | None = None
    limit_matrix: np.ndarray | None = None
    limit_bounds: np.ndarray | None = None

    def __post_init__(self) -> None:
        label = f"contact {self.name!r}" if self.name else "contact"
        position = _vector3(self.position, f"{label} position")
        normal = _vector3(self.normal, f"{label} normal")
        length = math.hypot(*normal.tolist())  # no overflow: a normal (0, 0, 1e300) is fine
        if length <= 1e-12:
            raise ZeroNormalError(f"{label} normal has zero length: {normal.tolist()}")
        mu = _scalar(self.mu, f"{label} mu")
        if mu < 0.0:
            raise FrictionError(f"{label} mu must be >= 0, got {mu}")
        priority = _scalar(self.priority, f"{label} priority")
        if priority <= 0.0:
            raise PriorityError(f"{label} priority must be > 0, got {priority}")
        max_force = self.max_force
        if max_force is not None:
            max_force = _scalar(max_force, f"{label} max_force")
            if max_force <= 0.0:
                raise ForceLimitError(f"{label} max_force must be > 0, got {max_force}")
        matrix, bounds = _limits(self.limit_matrix, self.limit_bounds, label)
        position.setflags(write=False)
        unit = normal / length
        unit.setflags(write=False)
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "normal", unit)
        object.__setattr__(self, "mu", mu)
        object.__setattr__(self, "priority", priority)
        object.__setattr__(self, "max_force", max_force)
        object.__setattr__(self, "limit_matrix", matrix)
        object.__setattr__(self, "limit_bounds", bounds)

    @property
    def cone_angle(self) -> float:
        """Real friction cone half-angle phi_i = atan(mu_i), radians (Eq. 12)."""
        return math.atan(self.mu)

    @property
    def num_limits(self) -> int:
        """Number m of linear limit rows (``max_force`` not counted)."""
        return 0 if self.limit_matrix is None else int(self.limit_matrix.shape[0])

    def limit_violation(self, force: Any) -> float:
        """max(0, max_j (G_i F_i - b_i)_j, n_i . F_i - max_force): how far ``force`` (3,)
        leaves the limits (load units; 0 inside them or without limits)."""
        force = np.asarray(force, dtype=float)
        worst = 0.0
        if self.max_force is not None:
            worst = max(worst, float(self.normal @ force) - self.max_force)
        if self.limit_matrix is not None:
            worst = max(worst, float(np.max(self.limit_matrix @ force - self.limit_bounds)))
        return worst

    def without_limits(self) -> Contact:
        """The same contact without ``max_force`` and linear limits (a relaxation)."""
        return Contact(self.position, self.normal, self.mu, self.priority, None, self.name)

    def to_dict(self) -> dict[str, Any]:
        """The contact as the JSON object of the ``stanceplan solve`` contract."""
        out: dict[str, Any] = {
            "position": self.position.tolist(),
            "normal": self.normal.tolist(),
            "mu": self.mu,
            "priority": self.priority,
        }
        if self.max_force is not None:
            out["max_force"] = self.max_force
        if self.limit_matrix is not None:
            out["force_limits"] = {
                "matrix": self.limit_matrix.tolist(),
                "bound": self.limit_bounds.tolist(),
            }
        if self.name is not None:
            out["name"] = self.name
        return out


def _limits(matrix: Any, bounds: Any, label: str) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Checked (G, b) of a contact's linear force limits, read-only arrays, or (None, None)."""
    if matrix is None and bounds is None:
        return None, None
    if matrix is None or bounds is None:
        raise ShapeError(
            f"{label} force limits need both limit_matrix (m, 3) and limit_bounds (m,), got "
            f"{'limit_bounds' if matrix is None else 'limit_matrix'} alone"
        )
    try:
        G = np.array(matrix, dtype=float)
        b = np.array(bounds, dtype=float)
    except (TypeError, ValueError) as e:
        raise ShapeError(f"{label} force limits must be numbers: {e}") from e
    if G.ndim == 1 and G.size == 3:
        G = G[None]
    b = np.atleast_1d(b)
    if G.size == 0 and b.size == 0:
        return None, None
    if G.ndim != 2 or G.shape[1] != 3:
        raise ShapeError(f"{label} limit_matrix must have shape (m, 3), got shape {G.shape}")
    if b.shape != (G.shape[0],):
        raise ShapeError(
            f"{label} limit_bounds must have shape ({G.shape[0]},) like the matrix rows, got "
            f"shape {b.shape}"
        )
    if not (np.all(np.isfinite(G)) and np.all(np.isfinite(b))):
        raise NonFiniteError(
            f"{label} force limits must be finite, got {G.tolist()} <= {b.tolist()}"
        )
    G.setflags(write=False)
    b.setflags(write=False)
    return G, b


@dataclass(frozen=True)
class ContactProblem:
    """k point contacts and the external wrench (F_O, M_O) about the frame origin O.

    Attributes:
        contacts: the contacts C_1..C_k (k >= 2).
        force: external force F_O on the body (gravity, payload), problem frame.
        moment: external moment M_O about the origin O of the problem frame.
    """

    contacts: tuple[Contact, ...]
    force: np.ndarray
    moment: np.ndarray
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        contacts = tuple(self.contacts)
        if len(contacts) < 2:
            raise ShapeError(f"a problem needs at least 2 contacts, got {len(contacts)}")
        for i, contact in enumerate(contacts):
            if not isinstance(contact, Contact):
                raise ShapeError(f"contact {i} must be a Contact, got {type(contact).__name__}")
        force = _vector3(self.force, "wrench force")
        moment = _vector3(self.moment, "wrench moment")
        force.setflags(write=False)
        moment.setflags(write=False)
        object.__setattr__(self, "contacts", contacts)
        object.__setattr__(self, "force", force)
        object.__setattr__(self, "moment", moment)

    # -- construction ---------------------------------------------------------------------------

    @classmethod
    def from_arrays(
        cls,
        positions: Any,
        normals: Any,
        mu: Any,
        force: Any,
        moment: Any,
        priorities: Any = None,
        max_forces: Any = None,
        names: Sequence[str] | None = None,
        limit_matrices: Sequence[Any] | None = None,
        limit_bounds: Sequence[Any] | None = None,
    ) -> ContactProblem:
        """Build a problem from arrays: positions and normals (k, 3), mu and priorities (k,).

        ``max_forces`` (k,) entries may be None; ``limit_matrices`` and ``limit_bounds`` are
        per-contact lists of (m_i, 3) and (m_i,) arrays (an entry may be None: no limits), see
        :class:`Contact`.
        """
        try:
            positions = np.asarray(positions, dtype=float)
            normals = np.asarray(normals, dtype=float)
            mu = np.atleast_1d(np.asarray(mu, dtype=float))
        except (TypeError, ValueError) as e:
            raise ShapeError(f"positions, normals and mu must be numeric arrays: {e}") from e
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise ShapeError(f"positions must have shape (k, 3), got {positions.shape}")
        k = positions.shape[0]
        if normals.shape != (k, 3):
            raise ShapeError(
                f"normals must have shape ({k}, 3) like positions, got {normals.shape}"
            )
        if mu.shape != (k,):
            raise ShapeError(f"mu must have {k} values (one per contact), got shape {mu.shape}")
        if priorities is None:
            priorities = np.ones(k)
        priorities = np.atleast_1d(np.asarray(priorities, dtype=float))
        if priorities.shape != (k,):
            raise ShapeError(f"priorities must have {k} values, got shape {priorities.shape}")
        if max_forces is None:
            max_forces = [None] * k
        if len(max_forces) != k:
            raise ShapeError(f"max_forces must have {k} values, got {len(max_forces)}")
        if names is not None and len(names) != k:
            raise ShapeError(f"names must have {k} values, got {len(names)}")
        if limit_matrices is None:
            limit_matrices = [None] * k
        if limit_bounds is None:
            limit_bounds = [None] * k
        if len(limit_matrices) != k or len(limit_bounds) != k:
            raise ShapeError(
                f"limit_matrices and limit_bounds must have {k} entries (one per contact, None "
                f"for none), got {len(limit_matrices)} and {len(limit_bounds)}"
            )
        contacts = tuple(
            Contact(
                positions[i],
                normals[i],
                mu[i],
                priorities[i],
                max_forces[i],
                None if names is None else names[i],
                limit_matrices[i],
                limit_bounds[i],
            )
            for i in range(k)
        )
        return cls(contacts, force, moment)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ContactProblem:
        """Build a problem from the JSON object of the ``stanceplan solve`` contract.

        ``{"contacts": [{"position", "normal", "mu", "priority" (optional, default 1),
        "max_force" (optional), "name" (optional)}, ...], "wrench": {"force", "moment"}}``;
        the format and its checks (keys, JSON numbers, magnitudes, contact count) are those of
        :func:`forcedist.problem_format.parse_problem`, the physical ones those of
        :class:`Contact` (with the contact's index in the message).
        """
        return cls.from_record(parse_problem(data))

    @classmethod
    def from_record(cls, record: ProblemRecord) -> ContactProblem:
        """Build a problem from a checked :class:`~forcedist.problem_format.ProblemRecord`."""
        contacts = []
        for i in range(record.num_contacts):
            limits = record.limits[i] if record.limits is not None else None
            try:
                contacts.append(
                    Contact(
                        position=record.positions[i],
                        normal=record.normals[i],
                        mu=record.mu[i],
                        priority=record.priorities[i],
                        max_force=record.max_forces[i],
                        name=f"C{i + 1}" if record.names[i] is None else record.names[i],
                        limit_matrix=None if limits is None else limits[0],
                        limit_bounds=None if limits is None else limits[1],
                    )
                )
            except (
                ShapeError,
                NonFiniteError,
                ZeroNormalError,
                FrictionError,
                PriorityError,
                ForceLimitError,
            ) as e:
                raise type(e)(f"contacts[{i}]: {e}") from e
        return cls(tuple(contacts), record.force, record.moment)

    def to_dict(self) -> dict[str, Any]:
        """The problem as the JSON object of the ``stanceplan solve`` contract."""
        return {
            "contacts": [c.to_dict() for c in self.contacts],
            "wrench": {"force": self.force.tolist(), "moment": self.moment.tolist()},
        }

    # -- arrays ---------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.contacts)

    @property
    def num_contacts(self) -> int:
        """Number k of contacts."""
        return len(self.contacts)

    @property
    def positions(self) -> np.ndarray:
        """Contact positions r_i, shape (k, 3)."""
        return np.array([c.position for c in self.contacts])

    @property
    def normals(self) -> np.ndarray:
        """Unit normals n_i, shape (k, 3)."""
        return np.array([c.normal for c in self.contacts])

    @property
    def mu(self) -> np.ndarray:
        """Friction coefficients mu_i, shape (k,)."""
        return np.array([c.mu for c in self.contacts])

    @property
    def priorities(self) -> np.ndarray:
        """Priorities P_i, shape (k,)."""
        return np.array([c.priority for c in self.contacts])

    @property
    def max_forces(self) -> np.ndarray:
        """Normal force limits, shape (k,), ``inf`` where unlimited."""
        return np.array([np.inf if c.max_force is None else c.max_force for c in self.contacts])

    @property
    def has_limits(self) -> bool:
        """Whether some contact has a ``max_force`` or linear force limits."""
        return any(c.max_force is not None or c.limit_matrix is not None for c in self.contacts)

    def limit_violation(self, forces: Any) -> float:
        """The largest violation of any contact's limits by ``forces`` (k, 3), load units."""
        forces = np.asarray(forces, dtype=float).reshape(self.num_contacts, 3)
        return max(c.limit_violation(f) for c, f in zip(self.contacts, forces, strict=True))

    def without_limits(self) -> ContactProblem:
        """The same problem with every ``max_force`` and linear limit dropped (a relaxation:
        its s* is a lower bound of this problem's)."""
        return ContactProblem(
            tuple(c.without_limits() for c in self.contacts), self.force, self.moment
        )

    def limit_rows(self, rows: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Every contact's force limits as rows ``G_i F_i <= b_i``: (G (k, m, 3), b (k, m)).

        Row 0 of a contact with a ``max_force`` is n_i^T <= max_force, then its
        ``limit_matrix`` rows; contacts with fewer rows are padded with all-zero rows with
        bound 1 (always satisfied). m = the largest count, or ``rows`` (>= it).
        """
        counts = [int(c.max_force is not None) + c.num_limits for c in self.contacts]
        m = max(counts) if rows is None else rows
        if m < max(counts):
            raise ShapeError(f"rows must be >= {max(counts)}, got {rows}")
        G = np.zeros((self.num_contacts, m, 3))
        b = np.ones((self.num_contacts, m))
        for i, c in enumerate(self.contacts):
            j = 0
            if c.max_force is not None:
                G[i, 0] = c.normal
                b[i, 0] = c.max_force
                j = 1
            if c.limit_matrix is not None:
                G[i, j : j + c.num_limits] = c.limit_matrix
                b[i, j : j + c.num_limits] = c.limit_bounds
        return G, b

    def split_limit_multipliers(
        self, zeta: np.ndarray
    ) -> tuple[list[float], list[list[float] | None]]:
        """Multipliers of :meth:`limit_rows` (k, m) as (cap_multipliers (k,),
        limit_multipliers: per contact its m_i values or None), the certificate layout."""
        caps: list[float] = []
        limits: list[list[float] | None] = []
        for i, c in enumerate(self.contacts):
            j = 0
            if c.max_force is not None:
                caps.append(float(zeta[i, 0]))
                j = 1
            else:
                caps.append(0.0)
            if c.limit_matrix is None:
                limits.append(None)
            else:
                limits.append([float(v) for v in zeta[i, j : j + c.num_limits]])
        return caps, limits

    @property
    def wrench(self) -> np.ndarray:
        """w = (F_O, M_O), shape (6,)."""
        return np.concatenate([self.force, self.moment])

    @property
    def load_scale(self) -> float:
        """A force scale of the load: ||F_O|| + ||M_O|| / L with L the contact spread (> 0)."""
        positions = self.positions
        spread = float(np.max(np.linalg.norm(positions - positions.mean(axis=0), axis=1)))
        spread = max(spread, 1e-12)
        return _norm(self.force) + _norm(self.moment) / spread

    def equilibrium_matrix(self) -> np.ndarray:
        """A (6 x 3k) with rows [I ... I; [r_1]x ... [r_k]x]: equilibrium is A f + w = 0."""
        k = self.num_contacts
        A = np.zeros((6, 3 * k))
        for i, c in enumerate(self.contacts):
            A[:3, 3 * i : 3 * i + 3] = np.eye(3)
            A[3:, 3 * i : 3 * i + 3] = cross_matrix(c.position)
        return A

    def residual(self, forces: Any) -> np.ndarray:
        """Equilibrium residual (sum F_i + F_O, sum r_i x F_i + M_O), shape (6,)."""
        forces = np.asarray(forces, dtype=float).reshape(self.num_contacts, 3)
        total_force = forces.sum(axis=0) + self.force
        total_moment = np.cross(self.positions, forces).sum(axis=0) + self.moment
        return np.concatenate([total_force, total_moment])

    def require_contact_plane(self) -> None:
        """Raise :class:`DegenerateContactsError` unless the first three points span a plane.

        The paper's three-contact analysis resolves forces along the triangle edges and the
        contact plane normal (Section 3.2), which needs three non-collinear points.
        """
        if self.num_contacts != 3:
            raise ShapeError(
                f"the three-contact analysis needs exactly 3 contacts, got {self.num_contacts}"
            )
        r1, r2, r3 = self.positions
        edges = [r2 - r1, r3 - r2, r1 - r3]
        lengths = [float(np.linalg.norm(e)) for e in edges]
        longest = max(lengths)
        for (i, j), length in zip(((1, 2), (2, 3), (3, 1)), lengths, strict=True):
            if length <= 1e-12 * max(longest, 1.0):
                where = self.contacts[i - 1].position.tolist()
                raise DegenerateContactsError(f"contact points C{i} and C{j} coincide at {where}")
        area2 = float(np.linalg.norm(np.cross(edges[0], -edges[2])))
        if area2 <= 1e-12 * longest**2:
            raise DegenerateContactsError(
                "contact points are collinear (no contact plane): "
                f"{[c.position.tolist() for c in self.contacts]}"
            )

    # -- invariance helpers ---------------------------------------------------------------------

    def transformed(self, rotation: Any, translation: Any) -> ContactProblem:
        """The same physical problem after the rigid motion x -> R x + t of everything.

        Positions map to R r + t, normals to R n, the force to F'_O = R F_O, and the moment about
        the new origin to M'_O = R M_O + t x (R F_O), so that a solution F_Ci maps to R F_Ci;
        limit rows rotate with the frame, G' = G R^T (G F = G R^T (R F)), bounds unchanged.
        """
        R = np.asarray(rotation, dtype=float)
        t = np.asarray(translation, dtype=float)
        contacts = tuple(
            Contact(
                R @ c.position + t,
                R @ c.normal,
                c.mu,
                c.priority,
                c.max_force,
                c.name,
                None if c.limit_matrix is None else c.limit_matrix @ R.T,
                c.limit_bounds,
            )
            for c in self.contacts
        )
        force = R @ self.force
        moment = R @ self.moment + np.cross(t, force)
        return ContactProblem(contacts, force, moment)

    def permuted(self, order: Sequence[int]) -> ContactProblem:
        """The same problem with the contacts taken in ``order``."""
        return ContactProblem(tuple(self.contacts[i] for i in order), self.force, self.moment)

    def scaled_load(self, k: float) -> ContactProblem:
        """The same contacts with the load (F_O, M_O) multiplied by k > 0, and every force bound
        (``max_force``, ``limit_bounds``) too, so that forces scale by k and s* is unchanged."""
        contacts = tuple(
            Contact(
                c.position,
                c.normal,
                c.mu,
                c.priority,
                None if c.max_force is None else k * c.max_force,
                c.name,
                c.limit_matrix,
                None if c.limit_bounds is None else k * c.limit_bounds,
            )
            for c in self.contacts
        )
        return ContactProblem(contacts, k * self.force, k * self.moment)
