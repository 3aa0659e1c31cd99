"""The solution space of a three-contact problem and the existence check of Section 4.2.

For cone openings mu* (the real mu, Eqs. 9-11, or intermediate ones, Eqs. 17-19) the solution
space is the set of free parameters p = (F_C1a, F_C2b, F_C3g) with::

    E*_C1(F_C3g, F_C1a) <= 0,   E*_C2(F_C1a, F_C2b) <= 0,   E*_C3(F_C2b, F_C3g) <= 0

each on its physical branch (n_i . F_Ci >= 0); every such p gives contact forces
F_Ci = a_i + B_i p in exact equilibrium inside every cone (the solution volume of Fig. 6).

Existence check (Section 4.2, Figs. 7-9): the sweep variable F_C1a ranges over the common part of
the projections of E*_C1 and E*_C2 on the F_C1a axis (Eq. 20; cut to [-bound, bound] when a
projection is unbounded). For each sweep value t = F_C1a, E*_C2 gives an interval of F_C2b and
E*_C1 an interval of F_C3g: together a rectangle in the (F_C2b, F_C3g) plane of E*_C3 (the paper
draws it as a parallelogram). A solution with F_C1a = t exists iff this rectangle meets the
physical region of E*_C3. Both are convex, so they meet iff a corner lies in E*_C3, an edge
crosses it (1-D quadratic on each edge, :func:`forcedist.conics.quadratic_interval`), or E*_C3 lies
inside the rectangle (tested with its centre, only possible for an ellipse). This test is exact
for each t; only the sweep over t is discrete (``sweep_step``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from forcedist.component_frame import ComponentFrame, ForceComponents, GraphPoints, component_frame
from forcedist.conics import Conic, Interval, contact_conics
from forcedist.errors import ParameterError, ShapeError
from forcedist.problem import ContactProblem

__all__ = [
    "DEFAULT_FORCE_BOUND_FACTOR",
    "DEFAULT_SWEEP_DIVISIONS",
    "ExistenceCheck",
    "Rectangle",
    "RectangleIntersection",
    "SolutionSpace",
    "force_scale",
]

#: Default force bound = this factor times the load's force scale (:func:`force_scale`):
#: every free parameter is limited to |F_C1a|, |F_C2b|, |F_C3g| <= bound where a projection or a
#: section is unbounded (hyperbolic or parabolic conics, the remark under Eq. 20).
DEFAULT_FORCE_BOUND_FACTOR = 1.0e3

#: Default number of sweep steps over the interval of Eq. (20): sweep_step = width / 40.
#: This is the paper's sweep: its Figs. 8 and 9 show F_C1a = 0.907 = 0.779 + 8 w/40 and
#: F_C1a = 1.211 = 0.779 + 27 w/40 on [0.779, 1.419] (w = 0.640), and it reproduces Eq. (21).
#: A finer sweep finds the first intersection closer to the true first contact (about
#: F_C1a = 1.206 in the example) but, the feasible set at mu* being a thin sliver there,
#: farther from the paper's printed point.
DEFAULT_SWEEP_DIVISIONS = 40

_CHUNK = 2048
_NUDGE = 1e-6
#: Relative round-off allowance of the existence check: E <= _TOL * scale^2 counts as inside,
#: so that a tangency (a rectangle of one point at an end of the sweep interval) is decided the
#: same way in every frame.
_TOL = 1e-12
_MAX_SWEEP_VALUES = 5_000_000


class Rectangle(NamedTuple):
    """The (F_C2b, F_C3g) rectangle of a sweep value (Fig. 8).

    Attributes:
        F_C1a: the sweep value.
        F_C2b: interval of F_C2b with (F_C1a, F_C2b) in E*_C2.
        F_C3g: interval of F_C3g with (F_C3g, F_C1a) in E*_C1.
    """

    F_C1a: float
    F_C2b: Interval
    F_C3g: Interval

    @property
    def empty(self) -> bool:
        """True when either interval is empty (no rectangle)."""
        return self.F_C2b.empty or self.F_C3g.empty


class RectangleIntersection(NamedTuple):
    """The intersection of a sweep value's rectangle with E*_C3.

    Attributes:
        nonempty: whether they meet (a solution exists with this F_C1a).
        point: (F_C2b, F_C3g) of the chosen point: ``first`` moved by 1e-6 of the way towards
            the centroid of ``vertices`` (strictly inside when the intersection has an interior,
            by convexity), or None.
        first: the first point of the intersection in the sweep order: smallest F_C3g, then
            smallest F_C2b (exact, on the boundary), or None. In the paper's example this is the
            crossing of E*_C3 with the E*_C2 edge of the rectangle, as Eq. (21).
        vertices: points of the intersection found by the test (rectangle corners inside E*_C3,
            ends of the edge crossings, the lowest point of E*_C3 when inside), shape (m, 2).
    """

    nonempty: bool
    point: np.ndarray | None
    first: np.ndarray | None
    vertices: np.ndarray


class ExistenceCheck(NamedTuple):
    """The result of the existence check of Section 4.2.

    Attributes:
        exists: whether a solution was found.
        parameters: p = (F_C1a, F_C2b, F_C3g) of the returned point (Eq. 21): the first
            intersection point nudged strictly inside (see :class:`RectangleIntersection`), or None.
        first: p of the exact first intersection point (on the boundary), or None.
        sweep_value: the F_C1a value of the first intersection, or None.
        interval: the sweep interval of F_C1a (Eq. 20), possibly cut by the force bound.
        sweep_step: the step used over the interval.
        values_tested: how many sweep values were tested.
    """

    exists: bool
    parameters: np.ndarray | None
    first: np.ndarray | None
    sweep_value: float | None
    interval: Interval
    sweep_step: float
    values_tested: int


def force_scale(problem: ContactProblem) -> float:
    """A force scale of the load invariant under rigid motions: ||F_O|| + ||M_c|| / L.

    M_c = M_O - c x F_O is the external moment about the centroid c of the contact points and L
    the largest distance of a contact point from c (unlike ``problem.load_scale``, which takes
    the moment about the frame origin). Scales with the load by k.
    """
    positions = problem.positions
    c = positions.mean(axis=0)
    spread = max(float(np.max(np.linalg.norm(positions - c, axis=1))), 1e-12)
    moment = problem.moment - np.cross(c, problem.force)
    return float(np.linalg.norm(problem.force) + np.linalg.norm(moment) / spread)


class SolutionSpace:
    """The solution space of a 3-contact problem for cone openings mu* (Sections 3.2, 4.2).

    Args:
        problem: a :class:`ContactProblem` with 3 non-collinear contacts.
        mu_star: cone openings (3,), default the real friction coefficients.
        force_bound: the bound |p_j| <= force_bound applied where projections or sections are
            unbounded; default ``DEFAULT_FORCE_BOUND_FACTOR * force_scale(problem)``.
        frame: a precomputed :class:`ComponentFrame` of ``problem`` (saves work in loops).

    Attributes:
        problem, frame, mu_star, force_bound, conics (E_C1, E_C2, E_C3), scale (force scale).
    """

    def __init__(
        self,
        problem: ContactProblem,
        mu_star=None,
        force_bound: float | None = None,
        frame: ComponentFrame | None = None,
    ) -> None:
        self.problem = problem
        self.frame = frame if frame is not None else component_frame(problem)
        mu_star = problem.mu if mu_star is None else np.asarray(mu_star, dtype=float)
        if mu_star.shape != (3,):
            raise ShapeError(f"mu_star must have 3 values, got shape {mu_star.shape}")
        if not np.all(np.isfinite(mu_star)) or np.any(mu_star < 0.0):
            raise ParameterError(f"mu_star must be finite and >= 0, got {mu_star.tolist()}")
        self.mu_star = mu_star.copy()
        self.mu_star.setflags(write=False)
        scale = force_scale(problem)
        if not scale > 0.0:
            scale = float(np.max(np.linalg.norm(self.frame.offsets, axis=1))) or 1.0
        self.scale = scale
        if force_bound is None:
            force_bound = DEFAULT_FORCE_BOUND_FACTOR * scale
        force_bound = float(force_bound)
        if not (force_bound > 0.0 and math.isfinite(force_bound)):
            raise ParameterError(f"force_bound must be finite and > 0, got {force_bound}")
        self.force_bound = force_bound
        self.conics: tuple[Conic, Conic, Conic] = contact_conics(self.frame, self.mu_star, scale)

    def __repr__(self) -> str:
        return f"SolutionSpace(mu_star={self.mu_star.tolist()}, force_bound={self.force_bound})"

    # -- maps -----------------------------------------------------------------------------------

    def forces(self, p) -> np.ndarray:
        """Cartesian forces F_Ci = a_i + B_i p, shape (..., 3, 3) (problem frame)."""
        return self.frame.forces(p)

    def components(self, p) -> ForceComponents:
        """The nine force components of p (component frame)."""
        return self.frame.components(p)

    def graph_points(self, p) -> GraphPoints:
        """P1, P2, P3 of p on the force space graph."""
        return self.frame.graph_points(p)

    def conic_values(self, p) -> np.ndarray:
        """(E*_C1(P1), E*_C2(P2), E*_C3(P3)) at p, shape (..., 3); <= 0 inside."""
        points = self.graph_points(p)
        return np.stack(
            [c.evaluate(P[..., 0], P[..., 1]) for c, P in zip(self.conics, points, strict=True)],
            axis=-1,
        )

    def contains(self, p, tol: float = 1e-9):
        """Whether p is in the solution space: each P_i in the physical region of E*_Ci.

        ``tol`` is relative to the force scale (see :meth:`Conic.contains`). Broadcasts over
        leading dimensions of p (..., 3).
        """
        points = self.graph_points(p)
        inside = [
            c.contains(P[..., 0], P[..., 1], tol) for c, P in zip(self.conics, points, strict=True)
        ]
        return inside[0] & inside[1] & inside[2]

    # -- the existence check (Section 4.2) ------------------------------------------------------

    def sweep_interval(self) -> Interval:
        """The interval of F_C1a (Eq. 20): projection of E*_C1 on its y axis (F_C1a) intersected
        with that of E*_C2 on its x axis (F_C1a), cut to [-force_bound, force_bound]."""
        e1, e2, _ = self.conics
        return e1.projection(1, self.force_bound).intersect(e2.projection(0, self.force_bound))

    def rectangles(self, t):
        """Vectorised rectangles of sweep values t (N,): (b0, b1, g0, g1) arrays with
        F_C2b in [b0, b1] (from E*_C2) and F_C3g in [g0, g1] (from E*_C1)."""
        e1, e2, _ = self.conics
        t = np.asarray(t, dtype=float)
        b0, b1 = e2.section(0, t, self.force_bound, _TOL)
        g0, g1 = e1.section(1, t, self.force_bound, _TOL)
        return b0, b1, g0, g1

    def rectangle(self, t: float) -> Rectangle:
        """The (F_C2b, F_C3g) rectangle of the sweep value F_C1a = t (Fig. 8)."""
        b0, b1, g0, g1 = self.rectangles(np.array([t]))
        return Rectangle(
            float(t), Interval(float(b0[0]), float(b1[0])), Interval(float(g0[0]), float(g1[0]))
        )

    def _lowest_point_of_e3(self) -> np.ndarray | None:
        """The point of E*_C3's physical region with the smallest F_C3g (None if unbounded below
        or empty): the tangent point at the lower end of its projection on the F_C3g axis."""
        e3 = self.conics[2]
        lower = e3.projection(1).lower
        if not math.isfinite(lower):
            return None
        s, e = e3.section(1, lower, tol=1e-12)
        if s <= e and math.isfinite(float(s)) and math.isfinite(float(e)):
            return np.array([0.5 * (float(s) + float(e)), lower])
        A, _, C, D, _, _ = e3.coefficients
        if A == 0.0:
            return None
        return np.array([-(C * lower + D) / (2.0 * A), lower])

    def _intersections(self, t: np.ndarray):
        """Vectorised rectangle / E*_C3 test; returns (nonempty (N,), candidate points (N, m, 2)
        with NaN where a candidate is not in the intersection)."""
        e3 = self.conics[2]
        b0, b1, g0, g1 = self.rectangles(t)
        valid = (b0 <= b1) & (g0 <= g1)
        # keep invalid entries finite so that no inf - inf arithmetic happens below
        b0, b1 = np.where(valid, b0, 0.0), np.where(valid, b1, 0.0)
        g0, g1 = np.where(valid, g0, 0.0), np.where(valid, g1, 0.0)
        nan = np.full_like(t, np.nan)
        candidates = []

        def add(ok, x, y):
            candidates.append(np.where(ok, x, nan))
            candidates.append(np.where(ok, y, nan))

        # corners (x = F_C2b, y = F_C3g)
        for x, y in ((b0, g0), (b0, g1), (b1, g0), (b1, g1)):
            add(valid & e3.contains(x, y, tol=_TOL), x, y)
        # horizontal edges y = g, x in [b0, b1]; vertical edges x = b, y in [g0, g1]
        for g in (g0, g1):
            s, e = e3.section(1, g, None, _TOL, b0, b1)
            ok = valid & (s <= e)
            add(ok, np.where(ok, s, 0.0), g)
            add(ok, np.where(ok, e, 0.0), g)
        for b in (b0, b1):
            s, e = e3.section(0, b, None, _TOL, g0, g1)
            ok = valid & (s <= e)
            add(ok, b, np.where(ok, s, 0.0))
            add(ok, b, np.where(ok, e, 0.0))
        # the lowest point of E*_C3 inside the rectangle (also covers E*_C3 inside it)
        low = self._lowest_point_of_e3()
        if low is not None:
            cx, cy = low
            add(valid & (b0 <= cx) & (cx <= b1) & (g0 <= cy) & (cy <= g1), cx, cy)
        points = np.stack(candidates, axis=-1).reshape(t.shape[0], -1, 2)
        nonempty = np.any(np.isfinite(points[..., 0]), axis=-1)
        return nonempty, points

    def intersect_rectangle(self, t: float) -> RectangleIntersection:
        """The exact intersection test of the rectangle of F_C1a = t with E*_C3 (Figs. 8, 9)."""
        nonempty, points = self._intersections(np.array([float(t)]))
        return self._as_intersection(bool(nonempty[0]), points[0])

    @staticmethod
    def _as_intersection(nonempty: bool, points: np.ndarray) -> RectangleIntersection:
        vertices = points[np.isfinite(points[:, 0])]
        if not nonempty or vertices.shape[0] == 0:
            return RectangleIntersection(False, None, None, np.zeros((0, 2)))
        order = np.lexsort((vertices[:, 0], vertices[:, 1]))
        first = vertices[order[0]]
        centroid = vertices.mean(axis=0)
        # a hair towards the centroid: strictly inside when the intersection has an interior
        point = first + _NUDGE * (centroid - first)
        return RectangleIntersection(True, point, first, vertices)

    def sweep_values(self, interval: Interval, sweep_step: float | None = None):
        """The sweep values lower, lower + h, ..., and upper (h = sweep_step, default
        width / DEFAULT_SWEEP_DIVISIONS) and the step h."""
        width = interval.width
        if sweep_step is None:
            step = width / DEFAULT_SWEEP_DIVISIONS if width > 0.0 else 0.0
        else:
            step = float(sweep_step)
            if not (step > 0.0 and math.isfinite(step)):
                raise ParameterError(f"sweep_step must be finite and > 0, got {sweep_step!r}")
        if width == 0.0 or step == 0.0:
            return np.array([interval.lower]), step
        count = math.floor(width / step + 1e-9)
        if count + 2 > _MAX_SWEEP_VALUES:
            raise ParameterError(
                f"sweep_step {step:g} gives {count} sweep values over an interval of width "
                f"{width:g} (at most {_MAX_SWEEP_VALUES}); use a larger step or a smaller "
                "force bound"
            )
        values = interval.lower + step * np.arange(count + 1)
        if values[-1] < interval.upper:
            values = np.append(values, interval.upper)
        return values, step

    def check_existence(self, sweep_step: float | None = None) -> ExistenceCheck:
        """Sweep F_C1a over the interval of Eq. (20) from its lower end; stop at the first value
        whose rectangle meets E*_C3 (Section 4.2).

        Returns the first intersection point as p (Eq. 21). The point is the centroid of the
        intersection's test points, so it lies in all three conic regions up to round-off.
        """
        interval = self.sweep_interval()
        if interval.empty:
            step = 0.0 if sweep_step is None else float(sweep_step)
            return ExistenceCheck(False, None, None, None, interval, step, 0)
        values, step = self.sweep_values(interval, sweep_step)
        tested = 0
        for begin in range(0, values.shape[0], _CHUNK):
            chunk = values[begin : begin + _CHUNK]
            nonempty, points = self._intersections(chunk)
            hits = np.flatnonzero(nonempty)
            if hits.size:
                k = int(hits[0])
                tested += k + 1
                found = self._as_intersection(True, points[k])
                t = float(chunk[k])
                p = np.array([t, found.point[0], found.point[1]])
                first = np.array([t, found.first[0], found.first[1]])
                return ExistenceCheck(True, p, first, t, interval, step, tested)
            tested += chunk.shape[0]
        return ExistenceCheck(False, None, None, None, interval, step, tested)
