"""Section 5 criteria on the solution volume: inscribed sphere, bounding box, inscribed box.

The solution volume (Section 5, Fig. 6) of a three-contact problem is the set of free parameters
p = (F_C1a, F_C2b, F_C3g) (the component frame of :mod:`forcedist.component_frame`) whose forces
``F_Ci = a_i + B_i p`` lie inside the *real* friction cones::

    V = { p : F_Ci(p)^T (I - (1 + mu_i^2) n_i n_i^T) F_Ci(p) <= 0,  n_i . F_Ci(p) >= 0,  i = 1..3 }

Contact i's force depends on two of the three parameters only (x, y) = (p[jx], p[jy]),
``CONIC_VARIABLES[i]``, so its constraint is a *cylinder* over the convex 2-D region R_i of the
conic E_Ci (Eqs. 9-11) along the third axis: V is the intersection of three convex cylinders with
orthogonal axes, a convex set. All three criteria are computed in p-space with its Euclidean
metric (the paper's Fig. 6 axes), in units of force (the unit of the load).

Largest inscribed sphere (:func:`inscribed_sphere`)
    A ball B(c, r) lies in cylinder i iff the disk of radius r about c's projection
    q_i = (c[jx], c[jy]) lies in R_i, i.e. iff ``r <= d_i(q_i)``, the 2-D distance from q_i to the
    boundary of R_i. d_i is concave on R_i (R_i convex), so::

        r* = max_c  min_i d_i(q_i(c))          (a concave maximisation)

    solved by the exchange (cutting-plane) method: R_i is the intersection of its tangent
    half-planes ``nu . x <= nu . b`` (b on the boundary, nu the outward unit normal
    grad E(b) / |grad E(b)|), so r* is the value of the semi-infinite LP
    ``max r  s.t.  nu . q_i(c) + r <= nu . b`` over all tangents; finitely many tangents give an
    LP whose value is an *upper bound* of r*, every evaluated centre a *lower bound*
    min_i d_i. Each iteration adds, for the LP's centre, the tangent at the nearest boundary
    point of every R_i (the cut that is tight for d_i) - or, for a centre outside R_i, the tangent
    where the segment from the best centre so far leaves R_i (a separating cut) - until the
    bracket is below ``rtol * r`` (or stops improving at the LP's precision, ~1e-9 relative).
    When a single cylinder limits the sphere it can slide along that cylinder's axis and the
    optimal centre is not unique: the best centre the exchange method evaluated is returned.
    d_i is exact up to round-off: the nearest boundary point solves
    the Lagrange conditions ``E(b) = 0``, ``(b - q) x grad E(b) = 0`` by Newton's method, started
    from the best of 256 exact ray exits (the distance to the boundary is the smallest exit
    distance over all rays from q). The radius is the paper's quality of the solution space; the
    solution returned is the centre, whose Section 5 margin 1 - |p - c| / r is 1 (see
    :func:`sphere_margin`).

Bounding box (:func:`bounding_box`) and largest box of a side ratio (:func:`inscribed_box`)
    The extremes ``min / max p_j over V`` are second-order cone programs (the cones are
    ``(mu_i n_i . F_i, t1_i . F_i, t2_i . F_i) in SOC``, affine in p), solved by Clarabel; the
    box centre is their midpoint, which need not lie in V (``centre_inside`` says so; the forces
    are returned anyway). The largest box with sides ``t (a, b, c)`` (ratio normalised to
    max = 1) about a centre c lies in the convex V iff its 8 vertices do, which is again an
    SOCP in (c, t): 4 vertex projections per cylinder, 12 cone constraints. This is exact.

Unbounded volumes
    Hyperbolic and parabolic sections (opposing contacts, Eq. 20's remark) make V unbounded,
    and possibly the inscribed sphere and box infinite. Every criterion is therefore computed
    inside the force bound box ``|p_j| <= force_bound`` (default ``DEFAULT_FORCE_BOUND_FACTOR x
    force_scale(problem)`` = 1000 x the load scale, as :class:`~forcedist.solution_space.
    SolutionSpace`). When that box limits the result (the sphere or box touches it, or a bounding
    box face is the bound) the result says so (``bound_active`` / ``clipped``) and the
    :class:`~forcedist.result.ForceDistribution` has ``bounded = False``.

Results (:func:`solve_sphere`, :func:`solve_box`)
    A :class:`~forcedist.result.ForceDistribution` with ``method`` ``"sphere"`` or ``"box"``,
    ``opening = "angle"``, ``opening_scale = None`` (no cone opening is involved), ``mu_star`` the
    real mu, forces ``F_Ci = a_i + B_i p`` at the chosen centre (in equilibrium to round-off) and
    ``margins`` the actual margins against slip of those forces, Eq. (14):
    ``N_i = 1 - theta_i / phi_i`` with theta_i the angle between F_Ci and n_i (Eq. 13),
    phi_i = atan(mu_i); 0 for mu_i = 0. They are *not* clipped: a bounding box centre outside V
    gives a negative margin at the contact whose cone it leaves.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from forcedist.bounds import cone_angles, tangent_bases
from forcedist.component_frame import CONIC_VARIABLES, PARAMETER_NAMES, ComponentFrame
from forcedist.component_frame import component_frame as _component_frame
from forcedist.conics import Conic, quadratic_interval
from forcedist.errors import ForcedistError, ParameterError
from forcedist.problem import ContactProblem
from forcedist.result import ForceDistribution
from forcedist.solution_space import DEFAULT_FORCE_BOUND_FACTOR, force_scale

__all__ = [
    "BoundingBox",
    "BoxRatioError",
    "CriteriaSolverError",
    "InscribedBox",
    "InscribedSphere",
    "bounding_box",
    "inscribed_box",
    "inscribed_sphere",
    "parse_box_ratio",
    "region_distance",
    "slip_margins",
    "solve_box",
    "solve_sphere",
    "sphere_margin",
]

log = logging.getLogger(__name__)

#: Relative bracket of the inscribed sphere radius at which the exchange method stops.
SPHERE_RTOL = 1e-9
#: Largest number of exchange (LP) iterations of :func:`inscribed_sphere`.
SPHERE_MAX_ITERATIONS = 400
#: Number of exact ray exits used to seed each nearest boundary point.
_RAYS = 256
#: Initial tangents per region (ray exits from the interior point).
_INITIAL_TANGENTS = 24
#: Relative tolerance (of the force scale) for "inside" and "touches the bound".
_INSIDE_TOL = 1e-9
#: The exchange method also stops when its upper bound has not moved over this many iterations.
_STALL = 5


class BoxRatioError(ParameterError):
    """A box side ratio is not three finite numbers > 0."""


class CriteriaSolverError(ForcedistError, RuntimeError):
    """The conic or LP solver failed on a Section 5 subproblem (wraps the third-party status)."""


# -- results --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class InscribedSphere:
    """The largest sphere inside the solution volume (within the force bound box).

    All lengths are in p-space, in force units (p = (F_C1a, F_C2b, F_C3g)).

    Attributes:
        feasible: whether the volume is non-empty (inside the force bound box).
        centre: c (3,), or None when infeasible.
        radius: r* (the largest of the evaluated lower bounds), 0 when the volume has no
            interior, None when infeasible.
        radius_upper_bound: the final LP value, a proven upper bound of r* (r* in
            [radius, radius_upper_bound]).
        distances: d_i(q_i(c)) (3,), the 2-D distance of c's projection to each region's boundary
            (the smallest ones are the touching cylinders).
        touch_points: for each contact, the point of the sphere's surface nearest to cylinder
            i's boundary (3,) each, shape (3, 3): c + d_i nu_i (nu_i embedded in axes jx, jy).
        bound_active: the sphere touches the force bound box (|c_j| + r >= bound): the volume
            may contain larger spheres (unbounded volume).
        force_bound: the bound used.
        iterations: exchange iterations used.
    """

    feasible: bool
    centre: np.ndarray | None
    radius: float | None
    radius_upper_bound: float | None
    distances: np.ndarray | None
    touch_points: np.ndarray | None
    bound_active: bool
    force_bound: float
    iterations: int


@dataclass(frozen=True)
class BoundingBox:
    """The smallest axis-aligned box containing the solution volume (within the force bound).

    Attributes:
        feasible: whether the volume is non-empty.
        lower, upper: min and max of each p_j over V, shape (3,) (None when infeasible).
        centre: (lower + upper) / 2, shape (3,).
        centre_inside: whether the centre lies in V (relative tolerance 1e-9 of the force scale).
        lower_points, upper_points: the extreme points of V on each face, shape (3, 3) (row j
            attains lower[j] / upper[j]).
        clipped: per axis, whether a face is the force bound (V unbounded along p_j), shape (3,).
        force_bound: the bound used.
    """

    feasible: bool
    lower: np.ndarray | None
    upper: np.ndarray | None
    centre: np.ndarray | None
    centre_inside: bool
    lower_points: np.ndarray | None
    upper_points: np.ndarray | None
    clipped: np.ndarray
    force_bound: float


@dataclass(frozen=True)
class InscribedBox:
    """The largest box of given side ratio inside the solution volume (within the force bound).

    Attributes:
        feasible: whether the volume is non-empty.
        ratio: the side ratio normalised to max = 1, shape (3,).
        centre: the box centre (3,), or None.
        sides: side lengths t * ratio (3,), or None.
        vertices: the 8 vertices, shape (8, 3), or None.
        bound_active: the box touches the force bound box (it could be larger without it).
        force_bound: the bound used.
    """

    feasible: bool
    ratio: np.ndarray
    centre: np.ndarray | None
    sides: np.ndarray | None
    vertices: np.ndarray | None
    bound_active: bool
    force_bound: float


# -- helpers --------------------------------------------------------------------------------------


def parse_box_ratio(ratio) -> np.ndarray:
    """A side ratio (a, b, c) as a (3,) array normalised to max = 1.

    Accepts three numbers or a string ``"a,b,c"``. Raises :class:`BoxRatioError` unless there
    are exactly three finite numbers > 0.
    """
    values = ratio
    if isinstance(ratio, str):
        values = [v.strip() for v in ratio.split(",")]
    try:
        array = np.asarray([float(v) for v in values], dtype=float)
    except (TypeError, ValueError) as e:
        raise BoxRatioError(f"box ratio must be three numbers a,b,c > 0, got {ratio!r}") from e
    if array.shape != (3,) or not np.all(np.isfinite(array)) or np.any(array <= 0.0):
        raise BoxRatioError(f"box ratio must be three finite numbers > 0, got {ratio!r}")
    return array / array.max()


def slip_margins(problem: ContactProblem, forces) -> np.ndarray:
    """Actual margins against slip of ``forces`` (k, 3): N_i = 1 - theta_i / phi_i (Eq. 14).

    theta_i is the angle between F_i and n_i (Eq. 13), phi_i = atan(mu_i) (Eq. 12); 0 where
    mu_i = 0. Not clipped: a force outside its cone has N_i < 0.
    """
    theta = cone_angles(problem.normals, np.asarray(forces, dtype=float).reshape(-1, 3))
    phi = np.arctan(problem.mu)
    with np.errstate(divide="ignore", invalid="ignore"):
        margins = 1.0 - theta / phi
    return np.where(phi > 0.0, margins, 0.0)


def sphere_margin(p, centre, radius: float) -> float:
    """The Section 5 margin of a solution p: 1 - |p - c| / r (1 at the centre, 0 on the sphere).

    Negative outside the sphere; ``nan`` for r = 0 unless p = c (then 1).
    """
    distance = float(np.linalg.norm(np.asarray(p, dtype=float) - np.asarray(centre, dtype=float)))
    if radius > 0.0:
        return 1.0 - distance / radius
    return 1.0 if distance == 0.0 else math.nan


def _check_bound(force_bound, scale: float) -> float:
    if force_bound is None:
        return DEFAULT_FORCE_BOUND_FACTOR * scale
    bound = float(force_bound)
    if not (bound > 0.0 and math.isfinite(bound)):
        raise ParameterError(f"force_bound must be finite and > 0, got {force_bound!r}")
    return bound


@dataclass(frozen=True)
class _Volume:
    """The volume in normalised units p^ = p / S (S = force_scale), with the force bound."""

    frame: ComponentFrame
    scale: float
    bound: float  # normalised
    mu: np.ndarray
    offsets: np.ndarray  # a_i / S
    regions: tuple[Conic, Conic, Conic]  # conics in normalised coordinates, real mu

    @classmethod
    def of(cls, problem: ContactProblem, force_bound=None) -> _Volume:
        frame = _component_frame(problem)  # ShapeError unless 3 contacts
        scale = force_scale(problem)
        if not scale > 0.0:
            scale = float(np.max(np.linalg.norm(frame.offsets, axis=1))) or 1.0
        bound = _check_bound(force_bound, scale) / scale
        offsets = frame.offsets / scale
        regions = []
        for i, (jx, jy) in enumerate(CONIC_VARIABLES):
            u, v = frame.edge_vectors(i)
            regions.append(
                Conic.from_cone(
                    offsets[i],
                    u,
                    v,
                    frame.normals[i],
                    float(problem.mu[i]),
                    (PARAMETER_NAMES[jx], PARAMETER_NAMES[jy]),
                    f"E_C{i + 1}",
                    1.0,
                )
            )
        return cls(frame, scale, bound, problem.mu, offsets, tuple(regions))

    def contains(self, p_hat, tol: float = _INSIDE_TOL):
        """Membership of normalised points (..., 3), relative tolerance ``tol``."""
        p_hat = np.asarray(p_hat, dtype=float)
        inside = np.ones(p_hat.shape[:-1], dtype=bool)
        for region, (jx, jy) in zip(self.regions, CONIC_VARIABLES, strict=True):
            inside &= region.contains(p_hat[..., jx], p_hat[..., jy], tol)
        return inside


# -- Clarabel SOCPs -------------------------------------------------------------------------------


def _clarabel():
    try:
        import clarabel
        import scipy.sparse as sparse
    except ImportError as e:  # pragma: no cover - declared dependencies
        raise CriteriaSolverError(f"the Section 5 criteria need clarabel and scipy: {e}") from e
    return clarabel, sparse


def _cone_rows(volume: _Volume, i: int, point_map: np.ndarray, point_offset: np.ndarray):
    """Rows (A, b) of contact i's cone at the parameter point p^ = point_map z + point_offset
    (z the decision vector): ``s = b - A z`` in SOC3 (mu n.F, t1.F, t2.F) and ``n.F >= 0``."""
    n = volume.frame.normals[i]
    e1, e2 = tangent_bases(n[None, :])
    e1, e2 = e1[0], e2[0]
    B = volume.frame.jacobians[i]
    a = volume.offsets[i] + B @ point_offset
    J = B @ point_map  # dF/dz
    mu = float(volume.mu[i])
    soc_G = np.vstack([mu * n @ J, e1 @ J, e2 @ J])
    soc_h = np.array([mu * n @ a, e1 @ a, e2 @ a])
    # clarabel: s = b - A z in K  <=>  A = -G, b = h for  G z + h in K
    return -soc_G, soc_h, -(n @ J)[None, :], np.array([n @ a])


def _solve_socp(q, soc_blocks, lin_A, lin_b):
    """min q . z  s.t.  lin_b - lin_A z >= 0  and each (A, b) of soc_blocks: b - A z in SOC3.

    Returns (status, z) with status "solved", "infeasible" or raises CriteriaSolverError.
    """
    clarabel, sparse = _clarabel()
    rows = [lin_A] + [A for A, _ in soc_blocks]
    rhs = [lin_b] + [b for _, b in soc_blocks]
    cones = [clarabel.NonnegativeConeT(lin_A.shape[0])]
    cones += [clarabel.SecondOrderConeT(3) for _ in soc_blocks]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = 200
    for name in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
        setattr(settings, name, 1e-11)
    n = q.shape[0]
    try:
        solver = clarabel.DefaultSolver(
            sparse.csc_matrix((n, n)),
            np.asarray(q, dtype=float),
            sparse.csc_matrix(np.vstack(rows)),
            np.concatenate(rhs),
            cones,
            settings,
        )
        solution = solver.solve()
    except Exception as e:  # clarabel raises plain exceptions on bad data
        raise CriteriaSolverError(f"clarabel failed: {e}") from e
    status = str(solution.status)
    x = np.asarray(solution.x, dtype=float)
    if status in ("Solved", "AlmostSolved") and np.all(np.isfinite(x)):
        return "solved", x
    if "Infeasible" in status:
        return "infeasible", None
    raise CriteriaSolverError(f"clarabel returned status {status}")


def _box_rows(nvar: int, bound: float, centre_cols=(0, 1, 2), half_widths=None):
    """Rows of |p_j| (+ t w_j / 2) <= bound: returns (A, b) with b - A z >= 0."""
    rows, rhs = [], []
    for j, col in enumerate(centre_cols):
        for sign in (1.0, -1.0):
            row = np.zeros(nvar)
            row[col] = sign
            if half_widths is not None:
                row[-1] = half_widths[j]
            rows.append(row)
            rhs.append(bound)
    return np.array(rows), np.array(rhs)


def _max_slack_point(volume: _Volume):
    """The point of V (within the bound) with the largest uniform cone slack tau:
    max tau s.t. (mu_i n.F_i - tau, t1.F_i, t2.F_i) in SOC, n.F_i >= 0, |p_j| <= bound, tau <= 1.

    Returns (tau, p^) or (None, None) when the solver proves infeasibility.
    """
    nvar = 4
    blocks, lin_A, lin_b = [], [], []
    point_map = np.zeros((3, nvar))
    point_map[:, :3] = np.eye(3)
    for i in range(3):
        A, b, nA, nb = _cone_rows(volume, i, point_map, np.zeros(3))
        A = A.copy()
        A[0, 3] = 1.0  # first component mu n.F - tau
        blocks.append((A, b))
        lin_A.append(nA)
        lin_b.append(nb)
    box_A, box_b = _box_rows(nvar, volume.bound)
    cap = np.zeros((1, nvar))
    cap[0, 3] = 1.0
    lin_A = np.vstack([*lin_A, box_A, cap])
    lin_b = np.concatenate([*lin_b, box_b, [1.0]])
    q = np.zeros(nvar)
    q[3] = -1.0
    status, z = _solve_socp(q, blocks, lin_A, lin_b)
    if status != "solved":
        return None, None
    return float(z[3]), z[:3]


# -- 2-D geometry of one region -------------------------------------------------------------------


def _gradient(region: Conic, x) -> np.ndarray:
    """grad E at x (2,): 2 (M x + beta)."""
    A, B, C, D, E, _ = region.coefficients
    return np.array([2 * A * x[0] + C * x[1] + D, C * x[0] + 2 * B * x[1] + E])


def _ray_exits(region: Conic, q, directions) -> np.ndarray:
    """Exact exit distance t >= 0 of the rays q + t w (w unit rows of ``directions``) from the
    physical region (q inside): the larger root of E(q + t w) = 0 on the physical branch."""
    A, B, C, D, E, _ = region.coefficients
    lx, ly, lc = region.branch
    wx, wy = directions[:, 0], directions[:, 1]
    c2 = A * wx * wx + B * wy * wy + C * wx * wy
    c1 = (2 * A * q[0] + C * q[1] + D) * wx + (2 * B * q[1] + C * q[0] + E) * wy
    c0 = region.evaluate(q[0], q[1])
    c0 = min(float(c0), 0.0) * np.ones_like(wx)  # q is inside (round-off)
    _, end = quadratic_interval(c2, c1, c0, lx * wx + ly * wy, lx * q[0] + ly * q[1] + lc)
    return np.maximum(end, 0.0)


def _newton_nearest(region: Conic, q, x0, iterations: int = 30):
    """Newton on E(x) = 0, (x - q) x grad E(x) = 0 from x0; returns x or None."""
    A, B, C, _, _, _ = region.coefficients
    M = np.array([[A, C / 2], [C / 2, B]])
    x = np.array(x0, dtype=float)
    size = max(1.0, float(np.linalg.norm(x - q)))
    for _ in range(iterations):
        h = 0.5 * _gradient(region, x)  # M x + beta
        d = x - q
        g = np.array([float(region.evaluate(x[0], x[1])), d[0] * h[1] - d[1] * h[0]])
        J = np.array(
            [
                [2 * h[0], 2 * h[1]],
                [h[1] + d[0] * M[1, 0] - d[1] * M[0, 0], d[0] * M[1, 1] - h[0] - d[1] * M[0, 1]],
            ]
        )
        try:
            step = np.linalg.solve(J, -g)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(step)):
            return None
        x = x + step
        if np.linalg.norm(step) <= 1e-15 * size:
            break
    h = 0.5 * _gradient(region, x)
    scale_g = max(1e-300, float(np.linalg.norm(h)))
    if abs(float(region.evaluate(x[0], x[1]))) > 1e-12 * scale_g * size:
        return None
    return x


def _outward_normal(region: Conic, b, fallback) -> np.ndarray:
    g = _gradient(region, b)
    norm = float(np.linalg.norm(g))
    if norm <= 1e-14:
        g = np.asarray(fallback, dtype=float)
        norm = float(np.linalg.norm(g))
        if norm == 0.0:
            return np.array([1.0, 0.0])
    return g / norm


_ANGLES = np.linspace(0.0, 2.0 * np.pi, _RAYS, endpoint=False)
_DIRECTIONS = np.column_stack([np.cos(_ANGLES), np.sin(_ANGLES)])


def _nearest_boundary(region: Conic, q, candidates: int = 3):
    """Distances, boundary points and outward normals of the local nearest boundary points of the
    region from an inside point q (2,), the global one first: list of (d, b, nu)."""
    q = np.asarray(q, dtype=float)
    exits = _ray_exits(region, q, _DIRECTIONS)
    finite = np.isfinite(exits)
    if not np.any(finite):
        return []  # the whole plane (cannot happen for a real cone with mu finite)
    if np.min(exits) == 0.0:
        k = int(np.argmin(exits))
        return [(0.0, q.copy(), _outward_normal(region, q, _DIRECTIONS[k]))]
    safe = np.where(finite, exits, np.inf)
    minima = np.flatnonzero((safe <= np.roll(safe, 1)) & (safe <= np.roll(safe, -1)) & finite)
    order = minima[np.argsort(safe[minima])][:candidates]
    out = []
    for k in order:
        x0 = q + safe[k] * _DIRECTIONS[k]
        b = _newton_nearest(region, q, x0)
        ok = b is not None and float(region.normal_force(b[0], b[1])) >= -1e-12
        if ok:
            d = float(np.linalg.norm(b - q))
            ok = d <= safe[k] * (1.0 + 1e-9) + 1e-15
        if not ok:
            b, d = _refine_by_rays(region, q, k, safe)
        out.append((d, b, _outward_normal(region, b, b - q)))
    out.sort(key=lambda item: item[0])
    return out


def _refine_by_rays(region: Conic, q, k: int, exits: np.ndarray):
    """Golden-section refinement of the smallest ray exit around sample k (fallback)."""
    step = 2.0 * np.pi / _RAYS
    lo, hi = _ANGLES[k] - step, _ANGLES[k] + step

    def exit_at(theta: float) -> float:
        w = np.array([[math.cos(theta), math.sin(theta)]])
        return float(_ray_exits(region, q, w)[0])

    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = exit_at(c), exit_at(d)
    for _ in range(80):
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = exit_at(c)
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = exit_at(d)
    theta = 0.5 * (a + b)
    t = exit_at(theta)
    return q + t * np.array([math.cos(theta), math.sin(theta)]), t


def region_distance(region: Conic, q) -> float:
    """Signed 2-D distance d(q) from q to the boundary of a conic's physical region.

    Positive inside (the radius of the largest disk about q inside the region, exact up to
    round-off), ``-inf`` marks a point outside (this function does not measure outside
    distances). Coordinates are those of ``region``.
    """
    q = np.asarray(q, dtype=float)
    if not bool(region.contains(q[0], q[1], 0.0)):
        return -math.inf
    near = _nearest_boundary(region, q, candidates=3)
    return near[0][0] if near else math.inf


def _segment_exit(region: Conic, q_in, q_out):
    """The boundary point where the segment q_in -> q_out leaves the region (q_in inside)."""
    direction = np.asarray(q_out, dtype=float) - np.asarray(q_in, dtype=float)
    length = float(np.linalg.norm(direction))
    if length == 0.0:
        return np.asarray(q_in, dtype=float)
    w = (direction / length)[None, :]
    t = float(_ray_exits(region, q_in, w)[0])
    return q_in + min(t, length) * w[0]


# -- the inscribed sphere -------------------------------------------------------------------------


def _linprog(c, A_ub, b_ub):
    try:
        from scipy.optimize import linprog
    except ImportError as e:  # pragma: no cover
        raise CriteriaSolverError(f"the inscribed sphere needs scipy: {e}") from e
    try:
        res = linprog(
            c,
            A_ub=A_ub,
            b_ub=b_ub,
            bounds=[(None, None)] * c.shape[0],
            method="highs",
            options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
        )
    except (ValueError, RuntimeError) as e:
        raise CriteriaSolverError(f"HiGHS failed: {e}") from e
    if res.status != 0:
        raise CriteriaSolverError(f"HiGHS returned status {res.status}: {res.message}")
    return res.x


def _distances(volume: _Volume, p_hat):
    """(d_i, nearest-point lists) of the projections of p^ (d_i = -inf outside region i)."""
    out = []
    for region, (jx, jy) in zip(volume.regions, CONIC_VARIABLES, strict=True):
        q = np.array([p_hat[jx], p_hat[jy]])
        if not bool(region.contains(q[0], q[1], 0.0)):
            out.append((-math.inf, []))
            continue
        near = _nearest_boundary(region, q)
        out.append((near[0][0] if near else math.inf, near))
    return out


def _cut(i: int, nu, b) -> tuple[np.ndarray, float]:
    """LP row of nu . (c[jx], c[jy]) + r <= nu . b over z = (c0, c1, c2, r)."""
    jx, jy = CONIC_VARIABLES[i]
    row = np.zeros(4)
    row[jx] += nu[0]
    row[jy] += nu[1]
    row[3] = 1.0
    return row, float(nu @ b)


def inscribed_sphere(
    problem: ContactProblem,
    force_bound: float | None = None,
    rtol: float = SPHERE_RTOL,
    max_iterations: int = SPHERE_MAX_ITERATIONS,
) -> InscribedSphere:
    """The largest sphere in the solution volume (p-space, force units; see the module docstring).

    Args:
        problem: exactly 3 non-collinear contacts (real cones mu_i).
        force_bound: the box |p_j| <= force_bound the sphere must also stay in (default
            1000 x the load scale); it matters only for unbounded volumes (``bound_active``).
        rtol: stop when radius_upper_bound - radius <= rtol * radius (+ 1e-12 force scale).
        max_iterations: exchange iterations (LPs) at most; the bracket is reported either way.

    Raises:
        ShapeError / DegenerateContactsError: not 3 non-collinear contacts.
        ParameterError: bad force_bound or rtol.
        CriteriaSolverError: the LP or SOCP solver failed.
    """
    if not (rtol > 0.0 and math.isfinite(rtol)):
        raise ParameterError(f"rtol must be finite and > 0, got {rtol!r}")
    volume = _Volume.of(problem, force_bound)
    S = volume.scale
    bound = volume.bound * S
    tau, p0 = _max_slack_point(volume)
    if tau is None or tau < -1e-9:
        return InscribedSphere(False, None, None, None, None, None, False, bound, 0)
    rows: list[np.ndarray] = []
    rhs: list[float] = []
    box_A, box_b = _box_rows(4, volume.bound, half_widths=(1.0, 1.0, 1.0))
    best_p = p0
    evaluated = _distances(volume, p0)
    best_f = min(min(d for d, _ in evaluated), volume.bound - float(np.max(np.abs(p0))))
    # initial tangents: exits of rays from the interior point's projections
    angles = np.linspace(0.0, 2 * np.pi, _INITIAL_TANGENTS, endpoint=False)
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    for i, (region, (jx, jy)) in enumerate(zip(volume.regions, CONIC_VARIABLES, strict=True)):
        q = np.array([p0[jx], p0[jy]])
        exits = _ray_exits(region, q, directions)
        for t, w in zip(exits, directions, strict=True):
            if math.isfinite(t):
                b = q + t * w
                row, h = _cut(i, _outward_normal(region, b, w), b)
                rows.append(row)
                rhs.append(h)
    upper = math.inf
    iterations = 0
    z = None
    history: list[float] = []
    for iterations in range(1, max_iterations + 1):  # noqa: B007 - reported
        for i, (d, near) in enumerate(evaluated):
            for dist, b, nu in near:
                if dist <= 1.01 * d + 1e-15:  # the tight cut(s)
                    row, h = _cut(i, nu, b)
                    rows.append(row)
                    rhs.append(h)
        A = np.vstack([np.array(rows), box_A])
        b_ub = np.concatenate([np.array(rhs), box_b])
        z = _linprog(np.array([0.0, 0.0, 0.0, -1.0]), A, b_ub)
        upper = float(z[3])
        history.append(upper)
        if upper - max(best_f, 0.0) <= rtol * max(best_f, 0.0) + 1e-12:
            break
        if len(history) > _STALL and history[-_STALL - 1] - upper <= rtol * max(best_f, 0.0):
            break  # the LP's own precision (HiGHS tolerance 1e-10) is reached
        c = z[:3]
        evaluated = _distances(volume, c)
        # centres outside a region: separating tangent on the segment from the best centre
        for i, (d, _) in enumerate(evaluated):
            if d == -math.inf:
                jx, jy = CONIC_VARIABLES[i]
                region = volume.regions[i]
                q_in = np.array([best_p[jx], best_p[jy]])
                b = _segment_exit(region, q_in, np.array([c[jx], c[jy]]))
                row, h = _cut(i, _outward_normal(region, b, np.array([c[jx], c[jy]]) - q_in), b)
                rows.append(row)
                rhs.append(h)
        f = min(min(d for d, _ in evaluated), volume.bound - float(np.max(np.abs(c))))
        if f > best_f:
            best_f, best_p = f, c.copy()
        if any(d == -math.inf for d, _ in evaluated):
            evaluated = [(d, []) for d, _ in evaluated]  # only the separating cuts this round
    if upper - max(best_f, 0.0) > 1e-7 * max(best_f, 0.0) + 1e-12:
        log.warning(
            "inscribed sphere: bracket [%g, %g] after %d iterations", best_f, upper, iterations
        )
    final = _distances(volume, best_p)
    distances = np.array([d for d, _ in final])
    radius = max(float(min(distances.min(), volume.bound - np.max(np.abs(best_p)))), 0.0)
    touch = np.empty((3, 3))
    for i, (_, near) in enumerate(final):
        jx, jy = CONIC_VARIABLES[i]
        point = best_p.copy()
        if near:
            point[jx], point[jy] = near[0][1]
        touch[i] = point
    bound_active = bool(volume.bound - float(np.max(np.abs(best_p))) <= radius * (1 + 1e-6) + 1e-12)
    return InscribedSphere(
        True,
        best_p * S,
        radius * S,
        max(upper, radius) * S,
        distances * S,
        touch * S,
        bound_active,
        bound,
        iterations,
    )


# -- the bounding box and the inscribed box -------------------------------------------------------


def _volume_blocks(volume: _Volume, nvar: int, point_map: np.ndarray, point_offset=None):
    """Cone blocks and n.F >= 0 rows of all three contacts at p^ = point_map z + point_offset."""
    offset = np.zeros(3) if point_offset is None else point_offset
    blocks, lin_A, lin_b = [], [], []
    for i in range(3):
        A, b, nA, nb = _cone_rows(volume, i, point_map, offset)
        blocks.append((A, b))
        lin_A.append(nA)
        lin_b.append(nb)
    return blocks, lin_A, lin_b


def bounding_box(problem: ContactProblem, force_bound: float | None = None) -> BoundingBox:
    """The axis-aligned bounding box of the solution volume and its centre (Section 5).

    ``lower[j] = min p_j``, ``upper[j] = max p_j`` over V cut by ``|p_j| <= force_bound``: six
    SOCPs (Clarabel). ``clipped[j]`` is True when a face is the force bound (V unbounded along
    p_j, or reaching beyond the bound). The centre is the midpoint; being the centre of the box,
    not of V, it may lie outside V (``centre_inside = False``).

    Raises:
        ShapeError / DegenerateContactsError: not 3 non-collinear contacts.
        ParameterError: bad force_bound. CriteriaSolverError: the SOCP solver failed.
    """
    volume = _Volume.of(problem, force_bound)
    S = volume.scale
    bound = volume.bound * S
    point_map = np.eye(3)
    blocks, lin_A, lin_b = _volume_blocks(volume, 3, point_map)
    box_A, box_b = _box_rows(3, volume.bound)
    lin_A = np.vstack([*lin_A, box_A])
    lin_b = np.concatenate([*lin_b, box_b])
    lower, upper = np.empty(3), np.empty(3)
    lower_points, upper_points = np.empty((3, 3)), np.empty((3, 3))
    for j in range(3):
        for sign, values, points in ((1.0, lower, lower_points), (-1.0, upper, upper_points)):
            q = np.zeros(3)
            q[j] = sign
            status, z = _solve_socp(q, blocks, lin_A, lin_b)
            if status != "solved":
                clipped = np.zeros(3, dtype=bool)
                return BoundingBox(False, None, None, None, False, None, None, clipped, bound)
            values[j] = z[j]
            points[j] = z
    clipped = (lower <= -volume.bound * (1 - 1e-9)) | (upper >= volume.bound * (1 - 1e-9))
    centre = 0.5 * (lower + upper)
    inside = bool(volume.contains(centre))
    return BoundingBox(
        True,
        lower * S,
        upper * S,
        centre * S,
        inside,
        lower_points * S,
        upper_points * S,
        clipped,
        bound,
    )


_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)


def inscribed_box(problem: ContactProblem, ratio, force_bound: float | None = None) -> InscribedBox:
    """The largest box with sides t (a, b, c) inside the solution volume (Section 5).

    ``max t`` over (centre c, t) such that every vertex ``c + t (sigma . ratio) / 2``
    (sigma in {-1, 1}^3) lies in V and in the force bound box: an SOCP (Clarabel) with, per
    contact, the 4 distinct vertex projections on its two parameters. Exact, V being convex.
    The ratio is normalised to max = 1, so t is the longest side. When the optimal centre is not
    unique (the box can slide), Clarabel's interior-point solution - a central point of the
    optimal set - is returned.

    Raises:
        BoxRatioError: the ratio is not three finite numbers > 0.
        ShapeError / DegenerateContactsError: not 3 non-collinear contacts.
        ParameterError: bad force_bound. CriteriaSolverError: the SOCP solver failed.
    """
    ratio = parse_box_ratio(ratio)
    volume = _Volume.of(problem, force_bound)
    S = volume.scale
    bound = volume.bound * S
    nvar = 4
    half = 0.5 * ratio
    blocks, lin_A, lin_b = [], [], []
    for i, (jx, jy) in enumerate(CONIC_VARIABLES):
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                point_map = np.zeros((3, nvar))
                point_map[:, :3] = np.eye(3)
                point_map[jx, 3] = sx * half[jx]
                point_map[jy, 3] = sy * half[jy]
                A, b, nA, nb = _cone_rows(volume, i, point_map, np.zeros(3))
                blocks.append((A, b))
                lin_A.append(nA)
                lin_b.append(nb)
    box_A, box_b = _box_rows(nvar, volume.bound, half_widths=half)
    nonneg = np.zeros((1, nvar))
    nonneg[0, 3] = -1.0  # t >= 0
    lin_A = np.vstack([*lin_A, box_A, nonneg])
    lin_b = np.concatenate([*lin_b, box_b, [0.0]])
    q = np.zeros(nvar)
    q[3] = -1.0
    status, z = _solve_socp(q, blocks, lin_A, lin_b)
    if status != "solved":
        return InscribedBox(False, ratio, None, None, None, False, bound)
    centre, t = z[:3], max(float(z[3]), 0.0)
    sides = t * ratio
    vertices = centre + _SIGNS * (0.5 * sides)
    room = volume.bound - np.abs(centre) - 0.5 * sides
    bound_active = bool(np.min(room) <= 1e-7 * max(t, 1e-12))
    return InscribedBox(True, ratio, centre * S, sides * S, vertices * S, bound_active, bound)


# -- ForceDistribution results --------------------------------------------------------------------


def _distribution(
    problem: ContactProblem,
    method: str,
    frame: ComponentFrame | None,
    p,
    bounded: bool,
    extras: dict[str, Any],
) -> ForceDistribution:
    mu = problem.mu
    if p is None:
        return ForceDistribution(False, method, "angle", None, mu, None, None, True, extras)
    p = np.asarray(p, dtype=float)
    forces = frame.forces(p)
    extras = dict(extras)
    extras["parameters"] = p.tolist()
    extras["components"] = frame.components(p).to_dict()
    extras["residual"] = float(np.abs(problem.residual(forces)).max())
    return ForceDistribution(
        True, method, "angle", None, mu, forces, slip_margins(problem, forces), bounded, extras
    )


def solve_sphere(problem: ContactProblem, force_bound: float | None = None) -> ForceDistribution:
    """The centre of the largest inscribed sphere of the solution volume (Section 5).

    ``method = "sphere"``; forces at the centre p = c, margins of Eq. (14) at those forces.
    ``extras``: ``criterion = "inscribed_sphere"``, ``radius`` (the quality of the solution
    space), ``radius_upper_bound``, ``centre``, ``distances`` (to each cylinder), ``touch_points``,
    ``sphere_margin`` (1: the solution is the centre), ``bound_active``, ``force_bound``,
    ``iterations``. ``bounded = False`` when the force bound limits the sphere.
    """
    sphere = inscribed_sphere(problem, force_bound)
    extras: dict[str, Any] = {
        "criterion": "inscribed_sphere",
        "force_bound": sphere.force_bound,
        "bound_active": sphere.bound_active,
        "parameter_names": list(PARAMETER_NAMES),
    }
    if not sphere.feasible:
        return _distribution(problem, "sphere", None, None, True, extras)
    extras.update(
        radius=sphere.radius,
        radius_upper_bound=sphere.radius_upper_bound,
        centre=sphere.centre.tolist(),
        distances=sphere.distances.tolist(),
        touch_points=sphere.touch_points.tolist(),
        sphere_margin=sphere_margin(sphere.centre, sphere.centre, sphere.radius),
        iterations=sphere.iterations,
    )
    frame = _component_frame(problem)
    return _distribution(problem, "sphere", frame, sphere.centre, not sphere.bound_active, extras)


def solve_box(
    problem: ContactProblem, ratio=None, force_bound: float | None = None
) -> ForceDistribution:
    """The centre of a box criterion of the solution volume (Section 5), ``method = "box"``.

    ``ratio = None``: the centre of the bounding box (``criterion = "bounding_box"``; extras
    ``lower``, ``upper``, ``centre``, ``centre_inside``, ``clipped``, ``lower_points``,
    ``upper_points``). When the centre lies outside V the forces are still returned (their
    margins, Eq. 14, are then negative where they leave a cone) and ``centre_inside = False``.

    ``ratio = (a, b, c)``: the centre of the largest inscribed box of that side ratio
    (``criterion = "inscribed_box"``; extras ``ratio``, ``sides``, ``centre``, ``vertices``).

    ``bounded = False`` when the force bound cuts the box (an unbounded volume).
    """
    frame = _component_frame(problem)
    extras: dict[str, Any] = {"parameter_names": list(PARAMETER_NAMES)}
    if ratio is None:
        box = bounding_box(problem, force_bound)
        extras.update(criterion="bounding_box", force_bound=box.force_bound)
        if not box.feasible:
            return _distribution(problem, "box", frame, None, True, extras)
        extras.update(
            lower=box.lower.tolist(),
            upper=box.upper.tolist(),
            centre=box.centre.tolist(),
            centre_inside=box.centre_inside,
            clipped=box.clipped.tolist(),
            lower_points=box.lower_points.tolist(),
            upper_points=box.upper_points.tolist(),
            bound_active=bool(np.any(box.clipped)),
        )
        return _distribution(problem, "box", frame, box.centre, not np.any(box.clipped), extras)
    inscribed = inscribed_box(problem, ratio, force_bound)
    extras.update(
        criterion="inscribed_box",
        force_bound=inscribed.force_bound,
        ratio=inscribed.ratio.tolist(),
        bound_active=inscribed.bound_active,
    )
    if not inscribed.feasible:
        return _distribution(problem, "box", frame, None, True, extras)
    extras.update(
        centre=inscribed.centre.tolist(),
        sides=inscribed.sides.tolist(),
        vertices=inscribed.vertices.tolist(),
        centre_inside=True,
    )
    return _distribution(
        problem, "box", frame, inscribed.centre, not inscribed.bound_active, extras
    )
