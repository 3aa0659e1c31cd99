"""The CoM margin: how far the centre of mass can move before no force solution exists.

A stance's *margin against slip* (Eq. 24) says how close its feet are to slipping at the present
centre of mass. The *CoM margin* measures tipping robustness: how far (m) the whole-body centre of
mass c may move in the worst horizontal direction while the contacts can still hold the robot,
i.e. the distance from c to the boundary of the *feasible CoM region* (the "feasible region" of
Orsolino et al., "Feasible Region: an Actuation-Aware Extension of the Support Region", IEEE T-RO
36(4), 2020). On level ground with enough friction and no torque limits the region is the support
polygon and the CoM margin is the distance to its nearest edge.

Model (problem frame of :mod:`planner.stance`: an origin o, world axes). The contacts (positions
r_i, normals n_i, friction mu_i, optional normal-force caps and linear force limits
``A_i F_i <= b_i``, the joint-torque rows of API.md section A) are fixed; the external wrench is
``(F_O, M_O)`` with the weight ``W = m g`` acting at c. Moving c by delta changes only the moment,
``M_O(delta) = M_O + delta x W``: a virtual displacement of the weight's line of action at the
fixed configuration q (the torque rows' ``g(q)`` and Jacobians stay those of q, as in the feasible
region), and only the part of delta perpendicular to W matters ("horizontal" for gravity along
-z). In the orthonormal basis (e1, e2) of W^perp (:func:`horizontal_basis`), delta = u1 e1 + u2 e2
and the feasible CoM region is

    R = { u in R^2 : exists F_i with |F_i - (n_i . F_i) n_i| <= mu_i n_i . F_i (the REAL cone),
          A_i F_i <= b_i, n_i . F_i <= cap_i, sum F_i + F_O = 0,
          sum r_i x F_i + M_O + (u1 e1 + u2 e2) x W = 0 }.

The real cones (s* finite, margin against slip >= 0), not cones shrunk to the planner's slip
threshold: the two margins measure different things and the slip threshold is checked on its own
(a CoM displaced by ``com_margin`` still has a force solution, whose slip margin may be 0). R is
the projection of a convex set under a linear map, hence convex, and for 0 in R

    com_margin = dist(0, boundary R) = min_{|d| = 1} h_R(d),    h_R(d) = max_{u in R} d . u.

It is ``-inf`` when 0 is not in R (no force solution at the present CoM).

Exact value (:func:`com_margins`): the iterative projection of Bretl & Lall ("Testing static
equilibrium for legged robots", IEEE T-RO 24(4), 2008), the method of the feasible region. Each
support value h_R(d) is one second-order cone program in (F, u): maximise d . u subject to the
constraints above and a box |u_a| <= ``max_distance`` (Clarabel, interior point, tolerances 1e-10
on forces in units of |W|); the programs of every direction of every stance of a round are ONE
block-diagonal Clarabel problem. Its maximiser u*(d) is a point of R on its boundary, the line
d . u = h_R(d) supports R. After each round:

- inner polygon P_in = conv{u*(d_s)} is inside R, so L = dist(0, boundary P_in) <= com_margin;
- outer polygon P_out = intersection of {d_s . u <= h_R(d_s)} contains R, so
  U = min_s h_R(d_s) >= com_margin (the distance from an interior point to the boundary of an
  intersection of half-planes is the smallest distance to one of their lines).

The next round adds the outward normals of the edges of P_in closer to 0 than U; a new support
point on an edge's line proves that edge is on the boundary of R. It stops when U - L <=
``tolerance`` (default 1e-4 m): the result is L with the bracket [L, U]. Directions start at N
(default 8) even angles. A region reaching the box in every direction is ``bounded = False``.

Threshold test (:func:`com_margins_at_least`, what a search calls per stance), cheapest first:

1. Linear certificate, no solver (:func:`linear_com_margin_bound`): with the stance's own
   equilibrium forces F* and the least-norm change ``dF = G u`` balancing the extra moment
   (``G = -A^+ B``, A the 6 x 3k equilibrium matrix, B the moment of a unit displacement), every
   cone keeps ``mu n . F - |F_t| >= 0`` and every linear limit its row for all |u| <= rho with
   rho = min over constraints of slack / |row of G| (the slack of a concave constraint drops by at
   most its Lipschitz constant times |dF|). rho >= T proves the margin >= T.
2. Otherwise the exact rounds above, stopped as soon as L >= T (true) or U < T (false); the first
   round (N = 8 support programs, one solver call) usually decides.
"""

from __future__ import annotations

import logging
import math
from typing import Any, NamedTuple

import numpy as np

from planner.errors import PlannerError

__all__ = [
    "ComMargin",
    "ComMarginError",
    "ComMargins",
    "com_margin",
    "com_margin_at_least",
    "com_margins",
    "com_margins_at_least",
    "horizontal_basis",
    "linear_com_margin_bound",
]

logger = logging.getLogger(__name__)

#: Directions of the first round of :func:`com_margins`.
DEFAULT_DIRECTIONS = 8
#: Width of the bracket [L, U] of :func:`com_margins` (m).
DEFAULT_TOLERANCE = 1e-4
#: Largest CoM displacement tried by default (m): the region counts as unbounded beyond it.
DEFAULT_MAX_DISTANCE = 2.0


class ComMarginError(PlannerError, ValueError):
    """Bad input to the CoM margin (shapes, non-finite values, a zero weight, bad settings), or
    the conic solver failing on a stance (the message names it)."""


class ComMargin(NamedTuple):
    """The CoM margin of a stance (see the module docstring).

    Attributes:
        distance: L, the lower bound of the distance (m) from the centre of mass to the boundary
            of the feasible CoM region; ``-inf`` when the stance has no force solution at its
            centre of mass.
        upper: U, the upper bound (m): a supporting line of the region at that distance
            (``inf`` for a region reaching ``max_distance`` in every direction).
        direction_in_world: (3,) unit direction (perpendicular to the weight) of the nearest
            supporting line found (the worst direction); zeros when infeasible.
        bounded: a supporting line was found within ``max_distance``.
        programs: support programs solved (one per direction and stance).
        calls: conic solver calls.
    """

    distance: float
    upper: float
    direction_in_world: np.ndarray
    bounded: bool
    programs: int
    calls: int

    @property
    def gap(self) -> float:
        """``upper - distance`` (m): the width of the bracket."""
        return float(self.upper - self.distance)


class ComMargins(NamedTuple):
    """The CoM margins of S stances (:func:`com_margins`): the fields of :class:`ComMargin` as
    arrays, ``distance`` (S,), ``upper`` (S,), ``direction_in_world`` (S, 3), ``bounded`` (S,);
    ``programs`` and ``calls`` count the whole batch."""

    distance: np.ndarray
    upper: np.ndarray
    direction_in_world: np.ndarray
    bounded: np.ndarray
    programs: int
    calls: int

    def __len__(self) -> int:
        return int(self.distance.shape[0])

    def item(self, j: int) -> ComMargin:
        """The :class:`ComMargin` of stance ``j`` (``programs`` and ``calls`` of the batch)."""
        return ComMargin(
            float(self.distance[j]),
            float(self.upper[j]),
            self.direction_in_world[j].copy(),
            bool(self.bounded[j]),
            self.programs,
            self.calls,
        )


def horizontal_basis(weight: Any) -> np.ndarray:
    """(2, 3) orthonormal basis (e1, e2) of the plane perpendicular to ``weight``, right-handed
    about "up" (-weight). For gravity along -z: e1 = x, e2 = y (world)."""
    w = np.asarray(weight, dtype=float).reshape(3)
    norm = float(np.linalg.norm(w))
    if not (math.isfinite(norm) and norm > 0.0):
        raise ComMarginError(f"the weight must be a finite non-zero vector, got {w.tolist()}")
    axis = w / norm
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = helper - axis * float(axis @ helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(-axis, e1)
    return np.array([e1, e2])


# -- inputs -------------------------------------------------------------------------------


class _Stances(NamedTuple):
    """Validated, stacked inputs of S stances of k contacts (forces in newtons)."""

    positions: np.ndarray  # (S, k, 3)
    normals: np.ndarray  # (S, k, 3) unit
    mu: np.ndarray  # (S, k)
    force: np.ndarray  # (S, 3)
    moment: np.ndarray  # (S, 3)
    weight: np.ndarray  # (S, 3)
    caps: np.ndarray | None  # (S, k), inf where none
    limit_matrices: np.ndarray | None  # (S, k, m, 3)
    limit_bounds: np.ndarray | None  # (S, k, m)

    @property
    def count(self) -> int:
        return int(self.positions.shape[0])

    @property
    def contacts(self) -> int:
        return int(self.positions.shape[1])

    def subset(self, rows: np.ndarray) -> _Stances:
        return _Stances(*(None if a is None else a[rows] for a in self))


def _stacked(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
        array = np.broadcast_to(array, shape)
    except (TypeError, ValueError) as e:
        raise ComMarginError(f"{name} must be numbers of shape {shape}: {e}") from e
    if not np.all(np.isfinite(array)):
        raise ComMarginError(f"{name} must be finite")
    return np.ascontiguousarray(array, dtype=float)


def _stances(
    positions, normals, mu, force, moment, weight, max_force, limit_matrices, limit_bounds
) -> _Stances:
    try:
        positions = np.asarray(positions, dtype=float)
    except (TypeError, ValueError) as e:
        raise ComMarginError(f"positions must be numbers: {e}") from e
    if positions.ndim != 3 or positions.shape[2] != 3 or positions.shape[1] < 2:
        raise ComMarginError(
            f"positions must have shape (S, k, 3) with k >= 2 contacts, got {positions.shape}"
        )
    S, k, _ = positions.shape
    positions = _stacked("positions", positions, (S, k, 3))
    normals = _stacked("normals", normals, (S, k, 3))
    lengths = np.linalg.norm(normals, axis=-1, keepdims=True)
    if np.any(lengths <= 1e-12):
        raise ComMarginError("every contact normal must be non-zero")
    mu = _stacked("mu", mu, (S, k))
    if np.any(mu < 0.0):
        raise ComMarginError(f"mu must be >= 0, got {float(mu.min())}")
    weight = _stacked("weight", weight, (S, 3))
    if np.any(np.linalg.norm(weight, axis=1) <= 0.0):
        raise ComMarginError("the weight (the force acting at the CoM) must be non-zero")
    caps = None
    if max_force is not None:
        try:
            caps = np.array(np.broadcast_to(np.asarray(max_force, dtype=float), (S, k)))
        except (TypeError, ValueError) as e:
            raise ComMarginError(f"max_force must be numbers of shape ({S}, {k}): {e}") from e
        caps[np.isnan(caps)] = np.inf
        if np.any(caps <= 0.0):
            raise ComMarginError("max_force must be > 0 N (inf: no cap)")
        if np.all(np.isinf(caps)):
            caps = None
    matrices = bounds = None
    if limit_matrices is not None or limit_bounds is not None:
        if limit_matrices is None or limit_bounds is None:
            raise ComMarginError("limit_matrices and limit_bounds must be given together")
        A = np.asarray(limit_matrices, dtype=float)
        b = np.asarray(limit_bounds, dtype=float)
        if A.ndim != 4 or A.shape[:2] != (S, k) or A.shape[3] != 3 or b.shape != A.shape[:3]:
            raise ComMarginError(
                f"limit_matrices must have shape (S, k, m, 3) = ({S}, {k}, m, 3) and "
                f"limit_bounds (S, k, m); got {A.shape} and {b.shape}"
            )
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(b))):
            raise ComMarginError("limit_matrices and limit_bounds must be finite")
        if A.shape[2] > 0:
            matrices, bounds = np.ascontiguousarray(A), np.ascontiguousarray(b)
    return _Stances(
        positions,
        normals / lengths,
        mu,
        _stacked("force", force, (S, 3)),
        _stacked("moment", moment, (S, 3)),
        weight,
        caps,
        matrices,
        bounds,
    )


def _one(value: Any) -> Any:
    """A single stance's array with a leading batch axis (``None`` stays ``None``)."""
    return None if value is None else np.asarray(value, dtype=float)[None]


# -- the support programs -----------------------------------------------------------------


def _tangents(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents (t1, t2) of unit normals (..., 3), t1 x t2 = n."""
    helper = np.zeros_like(normals)
    axis = np.argmin(np.abs(normals), axis=-1)
    np.put_along_axis(helper, axis[..., None], 1.0, axis=-1)
    t1 = np.cross(normals, helper)
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    return t1, np.cross(normals, t1)


def _cross_matrices(r: np.ndarray) -> np.ndarray:
    """[r]x for r (..., 3): (..., 3, 3) with [r]x v = r x v."""
    out = np.zeros((*r.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -r[..., 2], r[..., 1]
    out[..., 1, 0], out[..., 1, 2] = r[..., 2], -r[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -r[..., 1], r[..., 0]
    return out


def _clarabel_settings(clarabel: Any) -> Any:
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = 200
    for name in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
        setattr(settings, name, 1e-10)
    return settings


def _support_programs(
    st: _Stances, stance: np.ndarray, dirs: np.ndarray, reach: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Solve B support programs in one block-diagonal Clarabel call; block j: stance
    ``stance[j]``, direction ``dirs[j]`` (2,) in that stance's horizontal basis, box
    ``reach[stance[j]]``. Returns (u* (B, 2), solved (B,)); a failed joint solve is retried block
    by block."""
    u, ok = _solve_blocks(st, stance, dirs, reach)
    if not ok.all() and stance.size > 1:
        for j in np.flatnonzero(~ok):
            u[j], ok[j] = (
                a[0] for a in _solve_blocks(st, stance[j : j + 1], dirs[j : j + 1], reach)
            )
    return u, ok


def _local_programs(st: _Stances, stance: np.ndarray, dirs: np.ndarray, reach: np.ndarray):
    """Per-block dense pieces of the support programs, variables x = (F_1..F_k / |W|, u1, u2):

    - zero cone (6 rows): ``sum F + F_O/|W| = 0``, ``sum r x F + M_O/|W| + (u1 e1 + u2 e2) x W/|W|
      = 0``;
    - nonnegative cone: ``-n.F <= 0``, ``n.F <= cap/|W|``, ``A F <= b/|W|``, ``|u_a| <= reach``;
    - second-order cones: ``(mu n.F, t1.F, t2.F)`` per contact (s = -C x);
    - objective ``-d . u``.
    """
    B = int(stance.size)
    k = st.contacts
    nv = 3 * k + 2
    pos, nrm, mu = st.positions[stance], st.normals[stance], st.mu[stance]
    w = st.weight[stance]
    scale = np.linalg.norm(w, axis=1)
    what = w / scale[:, None]
    basis = np.array([horizontal_basis(v) for v in w])  # (B, 2, 3)
    Z = np.zeros((B, 6, nv))
    for i in range(k):
        Z[:, 0:3, 3 * i : 3 * i + 3] = np.eye(3)
    Z[:, 3:6, : 3 * k] = _cross_matrices(pos).transpose(0, 2, 1, 3).reshape(B, 3, 3 * k)
    Z[:, 3:6, 3 * k] = np.cross(basis[:, 0], what)
    Z[:, 3:6, 3 * k + 1] = np.cross(basis[:, 1], what)
    z_rhs = -np.concatenate([st.force[stance], st.moment[stance]], axis=1) / scale[:, None]
    pieces, rhs = [], []
    push = np.zeros((B, k, nv))
    for i in range(k):
        push[:, i, 3 * i : 3 * i + 3] = -nrm[:, i]
    pieces.append(push)
    rhs.append(np.zeros((B, k)))
    if st.caps is not None:
        caps = st.caps[stance]
        finite = np.isfinite(caps)
        rows = np.zeros((B, k, nv))
        for i in range(k):
            rows[:, i, 3 * i : 3 * i + 3] = np.where(finite[:, i, None], nrm[:, i], 0.0)
        pieces.append(rows)
        rhs.append(np.where(finite, caps, 0.0) / scale[:, None])
    if st.limit_matrices is not None:
        A = st.limit_matrices[stance]  # (B, k, m, 3)
        m = A.shape[2]
        rows = np.zeros((B, k, m, nv))
        for i in range(k):
            rows[:, i, :, 3 * i : 3 * i + 3] = A[:, i]
        pieces.append(rows.reshape(B, k * m, nv))
        rhs.append((st.limit_bounds[stance] / scale[:, None, None]).reshape(B, k * m))
    box = np.zeros((B, 4, nv))
    box[:, 0, 3 * k], box[:, 1, 3 * k] = 1.0, -1.0
    box[:, 2, 3 * k + 1], box[:, 3, 3 * k + 1] = 1.0, -1.0
    pieces.append(box)
    rhs.append(np.repeat(reach[stance][:, None], 4, axis=1))
    N = np.concatenate(pieces, axis=1)
    n_rhs = np.concatenate(rhs, axis=1)
    t1, t2 = _tangents(nrm)
    C = np.zeros((B, 3 * k, nv))
    for i in range(k):
        C[:, 3 * i, 3 * i : 3 * i + 3] = -mu[:, i, None] * nrm[:, i]
        C[:, 3 * i + 1, 3 * i : 3 * i + 3] = -t1[:, i]
        C[:, 3 * i + 2, 3 * i : 3 * i + 3] = -t2[:, i]
    q = np.zeros((B, nv))
    q[:, 3 * k :] = -dirs
    return Z, z_rhs, N, n_rhs, C, q


def _block_sparse(blocks: np.ndarray, row0: int, nv: int) -> tuple[np.ndarray, ...]:
    """COO (rows, cols, values) of dense per-block pieces (B, r, nv) stacked block after block
    from global row ``row0``, block j's variables at columns j nv .. (j + 1) nv - 1."""
    b, r, c = np.nonzero(blocks)
    return row0 + b * blocks.shape[1] + r, b * nv + c, blocks[b, r, c]


def _solve_blocks(
    st: _Stances, stance: np.ndarray, dirs: np.ndarray, reach: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    import clarabel
    import scipy.sparse as sparse

    B = int(stance.size)
    k = st.contacts
    nv = 3 * k + 2
    Z, z_rhs, N, n_rhs, C, q = _local_programs(st, stance, dirs, reach)
    n_zero, n_non, n_soc = Z.shape[1] * B, N.shape[1] * B, C.shape[1] * B
    parts = [
        _block_sparse(Z, 0, nv),
        _block_sparse(N, n_zero, nv),
        _block_sparse(C, n_zero + n_non, nv),
    ]
    rows = np.concatenate([p[0] for p in parts])
    cols = np.concatenate([p[1] for p in parts])
    vals = np.concatenate([p[2] for p in parts])
    A = sparse.csc_matrix((vals, (rows, cols)), shape=(n_zero + n_non + n_soc, B * nv))
    b = np.concatenate([z_rhs.reshape(-1), n_rhs.reshape(-1), np.zeros(n_soc)])
    P = sparse.csc_matrix((B * nv, B * nv))
    cones = [clarabel.ZeroConeT(n_zero), clarabel.NonnegativeConeT(n_non)]
    cones += [clarabel.SecondOrderConeT(3)] * (B * k)
    try:
        solution = clarabel.DefaultSolver(
            P, q.reshape(-1), A, b, cones, _clarabel_settings(clarabel)
        ).solve()
    except Exception as e:  # clarabel raises plain exceptions on bad data
        raise ComMarginError(f"the conic solver failed on the support programs: {e}") from e
    status = str(solution.status)
    x = np.array(solution.x, dtype=float).reshape(B, nv)
    ok = np.full(B, status in ("Solved", "AlmostSolved"))
    if not ok.any():
        logger.debug("support programs: clarabel status %s for %d blocks", status, B)
    return x[:, 3 * k :], ok & np.all(np.isfinite(x), axis=1)


# -- polygons -----------------------------------------------------------------------------


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise, no repeated point) of 2-D points (monotone chain)."""
    pts = np.unique(np.round(points, 12), axis=0)
    if len(pts) <= 2:
        return pts
    pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]

    def half(seq: np.ndarray) -> list[np.ndarray]:
        out: list[np.ndarray] = []
        for p in seq:
            while len(out) >= 2:
                a, b = out[-2], out[-1]
                if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) > 1e-15:
                    break
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _inner_edges(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edges of conv(points): the signed distance of 0 to each edge's line (> 0: 0 is inside)
    and each edge's outward unit normal. A hull of fewer than 3 points has no interior:
    distance -inf (one entry), no normal."""
    hull = _hull(points)
    if len(hull) < 3:
        return np.array([-math.inf]), np.zeros((0, 2))
    a, b = hull, np.roll(hull, -1, axis=0)
    edge = b - a
    length = np.linalg.norm(edge, axis=1)
    signed = (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]) / length
    normals = np.stack([edge[:, 1], -edge[:, 0]], axis=1) / length[:, None]
    return signed, normals


class _Region:
    """The iterative projection of one stance: directions d_s (unit, 2-D), support points
    u*(d_s) and values h(d_s)."""

    def __init__(self) -> None:
        self.dirs = np.zeros((0, 2))
        self.points = np.zeros((0, 2))
        self.values = np.zeros(0)

    def add(self, dirs: np.ndarray, points: np.ndarray) -> None:
        self.dirs = np.vstack([self.dirs, dirs])
        self.points = np.vstack([self.points, points])
        self.values = np.concatenate([self.values, np.einsum("ij,ij->i", dirs, points)])

    def bounds(self) -> tuple[float, float, np.ndarray, np.ndarray]:
        """(L, U, edge distances, edge normals): L = dist(0, boundary of the inner polygon)
        (negative when 0 is outside it), U = min_s h(d_s)."""
        signed, normals = _inner_edges(self.points)
        return float(np.min(signed)), float(np.min(self.values)), signed, normals

    def new_directions(self, tolerance: float) -> np.ndarray:
        """Outward normals of the inner polygon's edges closer to 0 than U (minus half the
        tolerance) that are not directions yet."""
        _, upper, signed, normals = self.bounds()
        if normals.shape[0] == 0:
            return np.zeros((0, 2))
        wanted = normals[signed < upper - 0.5 * tolerance]
        keep = []
        for d in wanted:
            if np.max(self.dirs @ d) < 1.0 - 1e-12 and all(
                float(e @ d) < 1.0 - 1e-12 for e in keep
            ):
                keep.append(d)
        return np.array(keep).reshape(-1, 2)


def com_margins(
    positions: Any,
    normals: Any,
    mu: Any,
    force: Any,
    moment: Any,
    weight: Any,
    *,
    max_force: Any = None,
    limit_matrices: Any = None,
    limit_bounds: Any = None,
    max_distance: float = DEFAULT_MAX_DISTANCE,
    directions: int = DEFAULT_DIRECTIONS,
    tolerance: float = DEFAULT_TOLERANCE,
    max_rounds: int = 20,
    stop_at: Any = None,
    enough: Any = None,
) -> ComMargins:
    """The CoM margins of S stances of k contacts (module docstring: model, iterative
    projection, bracket); one Clarabel call per round for all of them.

    Args:
        positions: (S, k, 3) contact points relative to each stance's origin o (world axes).
        normals: (S, k, 3) contact normals (into the robot); mu: (S, k) friction coefficients.
        force, moment: (S, 3) the external wrench (F_O, M_O) at the present CoM, about o.
        weight: (S, 3) or (3,): W, the part of F_O acting at the CoM (m g); a payload stays.
        max_force: optional normal-force caps (S, k) (``inf``: none).
        limit_matrices, limit_bounds: optional per-contact linear force limits
            ``A_i F_i <= b_i``, (S, k, m, 3) and (S, k, m) (all-zero padding rows, bound >= 0).
        max_distance: half-width of the box of CoM displacements (m); a region reaching it
            in every direction is ``bounded = False``.
        directions: N, directions of the first round (>= 3, evenly spaced from e1).
        tolerance: width of the bracket [L, U] (m) at which a stance is done.
        max_rounds: rounds (solver calls) at most.
        stop_at: optional thresholds T (S,) (m): a stance is also done once L >= T or U < T
            (what the threshold test needs).
        enough: optional distances (S,) (m): a stance is also done once L >= enough (its
            ``distance`` is then a lower bound at least ``enough``, exact below it).
    """
    if not (isinstance(directions, (int, np.integer)) and directions >= 3):
        raise ComMarginError(f"directions must be an integer >= 3, got {directions!r}")
    tolerance = float(tolerance)
    if not (math.isfinite(tolerance) and tolerance > 0.0):
        raise ComMarginError(f"tolerance must be > 0 m, got {tolerance!r}")
    max_distance = float(max_distance)
    if not (math.isfinite(max_distance) and max_distance > tolerance):
        raise ComMarginError(f"max_distance must be > tolerance, got {max_distance!r}")
    st = _stances(
        positions, normals, mu, force, moment, weight, max_force, limit_matrices, limit_bounds
    )
    S = st.count
    stops = None if stop_at is None else np.broadcast_to(np.asarray(stop_at, float), (S,))
    enoughs = None if enough is None else np.broadcast_to(np.asarray(enough, float), (S,))
    reach = np.full(S, max_distance)
    angles = 2.0 * np.pi * np.arange(directions) / directions
    first = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    regions = [_Region() for _ in range(S)]
    failed = np.zeros(S, dtype=bool)
    pending = {j: first for j in range(S)}
    programs = calls = 0
    for _ in range(max_rounds):
        if not pending:
            break
        stance = np.concatenate([np.full(len(d), j) for j, d in pending.items()])
        dirs = np.vstack(list(pending.values()))
        u, ok = _support_programs(st, stance, dirs, reach)
        programs += int(stance.size)
        calls += 1
        for j in np.unique(stance[~ok]):
            failed[j] = True  # infeasible support programs: no force solution anywhere
        next_pending = {}
        for j in pending:
            if failed[j]:
                continue
            rows = stance == j
            regions[j].add(dirs[rows], u[rows])
            lower, upper, _, _ = regions[j].bounds()
            if upper < 0.0 or upper - lower <= tolerance:
                continue
            if stops is not None and (lower >= stops[j] or upper < stops[j]):
                continue
            if enoughs is not None and lower >= enoughs[j]:
                continue
            new = regions[j].new_directions(tolerance)
            if len(new):
                next_pending[j] = new
        pending = next_pending
    else:
        if pending:
            logger.debug("com_margins: %d stances left after %d rounds", len(pending), max_rounds)
    distance = np.full(S, -math.inf)
    upper_out = np.full(S, -math.inf)
    direction = np.zeros((S, 3))
    bounded = np.ones(S, dtype=bool)
    for j in range(S):
        if failed[j]:
            continue
        lower, upper, _, _ = regions[j].bounds()
        if upper < -1e-9:
            continue  # a supporting line separates 0 from R: no force solution at the CoM
        distance[j] = max(lower, 0.0) if upper >= 0.0 else 0.0
        distance[j] = min(distance[j], max(upper, 0.0))
        upper_out[j] = max(upper, 0.0)
        bounded[j] = upper < max_distance * (1.0 - 1e-9)
        worst = regions[j].dirs[int(np.argmin(regions[j].values))]
        direction[j] = worst @ horizontal_basis(st.weight[j])
        if not bounded[j]:
            upper_out[j] = math.inf
    return ComMargins(distance, upper_out, direction, bounded, programs, calls)


def com_margin(
    positions: Any,
    normals: Any,
    mu: Any,
    force: Any,
    moment: Any,
    weight: Any,
    *,
    max_force: Any = None,
    limit_matrices: Any = None,
    limit_bounds: Any = None,
    max_distance: float = DEFAULT_MAX_DISTANCE,
    directions: int = DEFAULT_DIRECTIONS,
    tolerance: float = DEFAULT_TOLERANCE,
    max_rounds: int = 20,
) -> ComMargin:
    """The CoM margin of one stance: :func:`com_margins` with S = 1 (positions (k, 3), normals
    (k, 3), mu (k,), force, moment, weight (3,), max_force (k,), limit_matrices (k, m, 3),
    limit_bounds (k, m))."""
    return com_margins(
        _one(positions),
        _one(normals),
        _one(mu),
        _one(force),
        _one(moment),
        _one(weight),
        max_force=_one(max_force),
        limit_matrices=_one(limit_matrices),
        limit_bounds=_one(limit_bounds),
        max_distance=max_distance,
        directions=directions,
        tolerance=tolerance,
        max_rounds=max_rounds,
    ).item(0)


# -- threshold test -----------------------------------------------------------------------


def linear_com_margin_bound(
    positions: Any,
    normals: Any,
    mu: Any,
    forces: Any,
    weight: Any,
    *,
    max_force: Any = None,
    limit_matrices: Any = None,
    limit_bounds: Any = None,
) -> np.ndarray:
    """(S,) a lower bound rho (m) of the CoM margin from equilibrium forces F* (S, k, 3) of the
    present CoM (module docstring, threshold test step 1; no solver).

    ``dF = G u`` with ``G = -A^+ B`` (A: equilibrium matrix, ``B u = (0, (u1 e1 + u2 e2) x W)``)
    keeps equilibrium for any CoM displacement u. Each constraint's slack at F* (cone:
    ``mu n . F - |F_t|``; cap: ``cap - n . F``; limit row: ``b - a . F``) shrinks by at most
    ``(mu |G^T n| + |T^T G|_2) |u|`` (cone) or ``|G^T row| |u|`` (linear), so all hold for
    ``|u| <= rho = min slack / rate``. 0 where F* violates a constraint, and 0 where no such dF
    exists (``A G != -B``: contacts on one line, e.g. two feet, cannot change their moment about
    that line, so the pseudo-inverse's least-squares dF would not keep equilibrium).
    """
    zeros = np.zeros_like(np.asarray(positions, dtype=float))
    st = _stances(
        positions, normals, mu, zeros[:, 0], zeros[:, 0], weight, max_force, limit_matrices,
        limit_bounds,
    )  # fmt: skip
    S, k = st.count, st.contacts
    F = _stacked("forces", forces, (S, k, 3))
    A = np.zeros((S, 6, 3 * k))
    for i in range(k):
        A[:, 0:3, 3 * i : 3 * i + 3] = np.eye(3)
    A[:, 3:6, :] = _cross_matrices(st.positions).transpose(0, 2, 1, 3).reshape(S, 3, 3 * k)
    basis = np.array([horizontal_basis(w) for w in st.weight])
    B = np.zeros((S, 6, 2))
    B[:, 3:6, 0] = np.cross(basis[:, 0], st.weight)
    B[:, 3:6, 1] = np.cross(basis[:, 1], st.weight)
    G = -np.linalg.pinv(A) @ B  # (S, 3k, 2)
    # exact only where A has full row rank; elsewhere (collinear contacts) no certificate
    mismatch = np.max(np.abs(A @ G + B), axis=(1, 2))
    exact = mismatch <= 1e-9 * (1.0 + np.max(np.abs(B), axis=(1, 2)))
    G = G.reshape(S, k, 3, 2)
    n = st.normals
    t1, t2 = _tangents(n)
    normal_force = np.einsum("ski,ski->sk", n, F)
    tangential = np.sqrt(
        np.einsum("ski,ski->sk", t1, F) ** 2 + np.einsum("ski,ski->sk", t2, F) ** 2
    )
    slacks = [st.mu * normal_force - tangential]
    Gn = np.linalg.norm(np.einsum("ski,skia->ska", n, G), axis=-1)
    TG = np.stack([np.einsum("ski,skia->ska", t1, G), np.einsum("ski,skia->ska", t2, G)], axis=2)
    rates = [st.mu * Gn + np.linalg.norm(TG, ord=2, axis=(2, 3))]
    if st.caps is not None:
        slacks.append(np.where(np.isfinite(st.caps), st.caps - normal_force, np.inf))
        rates.append(Gn)
    if st.limit_matrices is not None:
        rows = st.limit_matrices  # (S, k, m, 3)
        slacks.append((st.limit_bounds - np.einsum("skmi,ski->skm", rows, F)).reshape(S, -1))
        rates.append(np.linalg.norm(np.einsum("skmi,skia->skma", rows, G), axis=-1).reshape(S, -1))
    slack = np.concatenate(slacks, axis=1)
    rate = np.concatenate(rates, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(rate > 0.0, np.maximum(slack, 0.0) / rate, np.where(slack >= 0, np.inf, 0))
    return np.where(exact, np.min(ratio, axis=1), 0.0)


def com_margins_at_least(
    positions: Any,
    normals: Any,
    mu: Any,
    force: Any,
    moment: Any,
    weight: Any,
    threshold: float,
    *,
    forces: Any = None,
    max_force: Any = None,
    limit_matrices: Any = None,
    limit_bounds: Any = None,
    directions: int = DEFAULT_DIRECTIONS,
    tolerance: float = DEFAULT_TOLERANCE,
) -> np.ndarray:
    """(S,) whether the CoM margin of each stance is >= ``threshold`` T (m), cheapest test
    first (module docstring): the linear certificate from ``forces`` (S, k, 3) (optional: the
    stances' equilibrium forces at their CoM), then the rounds of :func:`com_margins` with
    ``directions`` first directions, stopped at T. Exact up to ``tolerance``. T <= 0: whether
    each stance has a force solution.
    """
    try:
        T = float(threshold)
    except (TypeError, ValueError) as e:
        raise ComMarginError(f"threshold must be a distance (m), got {threshold!r}") from e
    if not math.isfinite(T):
        raise ComMarginError(f"threshold must be a finite distance (m), got {threshold!r}")
    if not (isinstance(directions, (int, np.integer)) and directions >= 3):
        raise ComMarginError(f"directions must be an integer >= 3, got {directions!r}")
    st = _stances(
        positions, normals, mu, force, moment, weight, max_force, limit_matrices, limit_bounds
    )
    S = st.count
    verdict = np.zeros(S, dtype=int)
    if forces is not None and T > 0.0:
        rho = linear_com_margin_bound(
            st.positions, st.normals, st.mu, forces, st.weight, max_force=st.caps,
            limit_matrices=st.limit_matrices, limit_bounds=st.limit_bounds,
        )  # fmt: skip
        verdict[rho >= T] = 1
    rest = np.flatnonzero(verdict == 0)
    if rest.size:
        sub = st.subset(rest)
        exact = com_margins(
            sub.positions, sub.normals, sub.mu, sub.force, sub.moment, sub.weight,
            max_force=sub.caps, limit_matrices=sub.limit_matrices, limit_bounds=sub.limit_bounds,
            directions=directions, tolerance=tolerance, stop_at=np.full(rest.size, max(T, 0.0)),
        )  # fmt: skip
        ok = (exact.distance >= T) if T > 0.0 else np.isfinite(exact.distance)
        verdict[rest] = np.where(ok, 1, -1)
    return verdict > 0


def com_margin_at_least(
    positions: Any,
    normals: Any,
    mu: Any,
    force: Any,
    moment: Any,
    weight: Any,
    threshold: float,
    *,
    forces: Any = None,
    max_force: Any = None,
    limit_matrices: Any = None,
    limit_bounds: Any = None,
    directions: int = DEFAULT_DIRECTIONS,
    tolerance: float = DEFAULT_TOLERANCE,
) -> bool:
    """:func:`com_margins_at_least` of one stance (arrays as :func:`com_margin`, forces (k, 3))."""
    return bool(
        com_margins_at_least(
            _one(positions), _one(normals), _one(mu), _one(force), _one(moment), _one(weight),
            threshold, forces=_one(forces), max_force=_one(max_force),
            limit_matrices=_one(limit_matrices), limit_bounds=_one(limit_bounds),
            directions=directions, tolerance=tolerance,
        )[0]
    )  # fmt: skip
