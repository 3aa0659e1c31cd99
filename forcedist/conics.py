"""Conic sections of the friction cones in the free parameters (Eqs. 9-11, 17-19, 20).

A force F is inside the friction cone of coefficient mu about the unit normal n when::

    F^T (I - (1 + mu^2) n n^T) F <= 0      and      n . F >= 0          (physical branch)

With the parametrisation of :mod:`forcedist.component_frame`, contact i's force depends on two of
the free parameters only, ``F_Ci = a_i + u x + v y``, so its cone is the conic::

    E_Ci(x, y) = A x^2 + B y^2 + C xy + D x + E y + F <= 0

with (unnormalised, exactly the paper's coefficients, stored in the paper's order
``(x^2, y^2, xy, x, y, 1)``)::

    A = u^T Q u,  B = v^T Q v,  C = 2 u^T Q v,  D = 2 a^T Q u,  E = 2 a^T Q v,  F = a^T Q a,
    Q = I - (1 + mu^2) n n^T

and the physical branch is the half-plane ``n . F = lx x + ly y + lc >= 0``
(``lx = n . u``, ``ly = n . v``, ``lc = n . a``). The variables are E_C1(F_C3g, F_C1a),
E_C2(F_C1a, F_C2b), E_C3(F_C2b, F_C3g).

The physical region {E <= 0, n . F >= 0} is the section of a convex cone by a plane, hence convex:
a filled ellipse, the inside of a parabola, the inside of one branch of a hyperbola, or (when the
plane passes through the apex or mu = 0) a point, a ray or a wedge. Its projections on the axes
are intervals, unbounded for hyperbolas and parabolas (the remark under Eq. 20): a force bound
``|x|, |y| <= bound`` then makes them finite.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import NamedTuple

import numpy as np

from forcedist.component_frame import CONIC_VARIABLES, PARAMETER_NAMES, ComponentFrame
from forcedist.errors import ParameterError, ShapeError

__all__ = [
    "Conic",
    "ConicKind",
    "Interval",
    "contact_conics",
    "quadratic_interval",
]


class ConicKind(StrEnum):
    """Classification of a conic by its 3x3 and 2x2 determinants."""

    ELLIPSE = "ellipse"
    PARABOLA = "parabola"
    HYPERBOLA = "hyperbola"
    DEGENERATE = "degenerate"


class Interval(NamedTuple):
    """A closed interval [lower, upper]; infinite ends allowed; empty when lower > upper.

    ``clipped`` is True when a force bound cut an otherwise unbounded (or larger) interval.
    """

    lower: float
    upper: float
    clipped: bool = False

    @property
    def empty(self) -> bool:
        """True when the interval has no point."""
        return not self.lower <= self.upper

    @property
    def bounded(self) -> bool:
        """True when both ends are finite (an empty interval counts as bounded)."""
        return self.empty or (math.isfinite(self.lower) and math.isfinite(self.upper))

    @property
    def width(self) -> float:
        """upper - lower (0 for an empty interval)."""
        return 0.0 if self.empty else self.upper - self.lower

    def intersect(self, other: Interval) -> Interval:
        """The common part of two intervals."""
        return Interval(
            max(self.lower, other.lower),
            min(self.upper, other.upper),
            self.clipped or other.clipped,
        )

    def clip(self, bound: float | None) -> Interval:
        """The part inside [-bound, bound] (``clipped`` set when that removed something)."""
        if bound is None or self.empty:
            return self
        lower, upper = max(self.lower, -bound), min(self.upper, bound)
        return Interval(lower, upper, self.clipped or lower > self.lower or upper < self.upper)

    def contains(self, value: float, tol: float = 0.0) -> bool:
        """lower - tol <= value <= upper + tol."""
        return self.lower - tol <= value <= self.upper + tol


EMPTY = Interval(math.inf, -math.inf)


def _roots(c2, c1, c0):
    """Real roots (r1 <= r2) of c2 t^2 + c1 t + c0 with the cancellation-free formula.

    Returns (r1, r2, disc). Where c2 == 0 one root is -c0/c1 and the other +-inf; where disc < 0
    the roots are NaN.
    """
    disc = c1 * c1 - 4.0 * c2 * c0
    sq = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
    qq = -0.5 * (c1 + np.copysign(sq, c1))
    with np.errstate(divide="ignore", invalid="ignore"):
        ra = np.where(qq != 0.0, qq / np.where(c2 != 0.0, c2, np.nan), 0.0)
        rb = np.where(qq != 0.0, c0 / np.where(qq != 0.0, qq, 1.0), 0.0)
    r1 = np.fmin(ra, rb)
    r2 = np.fmax(ra, rb)
    return r1, r2, disc


def quadratic_interval(c2, c1, c0, l1=0.0, l0=1.0, lower=-np.inf, upper=np.inf):
    """The interval {t in [lower, upper]: c2 t^2 + c1 t + c0 <= 0 and l1 t + l0 >= 0}.

    The 1-D building block of every section, projection and edge test: along a line, the
    physical region of a conic is an interval because it is convex. Broadcasts over its
    arguments. Returns ``(start, end)`` arrays; the set is empty where ``start > end``.

    The quadratic's sublevel set is [r1, r2] (c2 > 0), (-inf, r1] U [r2, inf) or everything
    (c2 < 0), or a half-line (c2 = 0); intersected with the half-line of the linear (branch)
    constraint and [lower, upper]. If two pieces survive (only at the apex of a degenerate
    conic, where they touch), their hull is returned.
    """
    c2, c1, c0, l1, l0, lower, upper = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (c2, c1, c0, l1, l0, lower, upper))
    )
    # scale each quadratic and each linear form to unit size (no under- or overflow)
    m = np.maximum(np.maximum(np.abs(c2), np.abs(c1)), np.abs(c0))
    m = np.where(m > 0.0, m, 1.0)
    c2, c1, c0 = c2 / m, c1 / m, c0 / m
    ml = np.maximum(np.abs(l1), np.abs(l0))
    ml = np.where(ml > 0.0, ml, 1.0)
    l1, l0 = l1 / ml, l0 / ml
    r1, r2, disc = _roots(c2, c1, c0)
    inf = np.inf
    real = disc >= 0.0
    # c2 > 0 : [r1, r2]
    # c2 < 0 : (-inf, r1] and [r2, inf), or everything when disc < 0
    # c2 = 0 : c1 > 0: (-inf, -c0/c1]; c1 < 0: [-c0/c1, inf); c1 = 0: all if c0 <= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        lin_root = np.where(c1 != 0.0, -c0 / np.where(c1 != 0.0, c1, 1.0), 0.0)
    pos, neg, flat = c2 > 0.0, c2 < 0.0, c2 == 0.0
    a_lo = np.select(
        [pos & real, pos, neg, flat & (c1 > 0.0), flat & (c1 < 0.0), flat & (c0 <= 0.0)],
        [r1, inf, -inf, -inf, lin_root, -inf],
        inf,
    )
    a_hi = np.select(
        [
            pos & real,
            pos,
            neg & real,
            neg,
            flat & (c1 > 0.0),
            flat & (c1 < 0.0),
            flat & (c0 <= 0.0),
        ],
        [r2, -inf, r1, inf, lin_root, inf, inf],
        -inf,
    )
    b_lo = np.where(neg & real, r2, inf)
    b_hi = np.where(neg & real, inf, -inf)
    # linear constraint l1 t + l0 >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        l_root = np.where(l1 != 0.0, -l0 / np.where(l1 != 0.0, l1, 1.0), 0.0)
    l_lo = np.select([l1 > 0.0, l1 < 0.0, l0 >= 0.0], [l_root, -inf, -inf], inf)
    l_hi = np.select([l1 > 0.0, l1 < 0.0, l0 >= 0.0], [inf, l_root, inf], -inf)
    lo_bound = np.maximum(l_lo, lower)
    hi_bound = np.minimum(l_hi, upper)
    a_lo, a_hi = np.maximum(a_lo, lo_bound), np.minimum(a_hi, hi_bound)
    b_lo, b_hi = np.maximum(b_lo, lo_bound), np.minimum(b_hi, hi_bound)
    a_ok, b_ok = a_lo <= a_hi, b_lo <= b_hi
    start = np.where(a_ok, np.where(b_ok, np.minimum(a_lo, b_lo), a_lo), b_lo)
    end = np.where(a_ok, np.where(b_ok, np.maximum(a_hi, b_hi), a_hi), b_hi)
    empty = ~(a_ok | b_ok)
    start = np.where(empty, inf, start)
    end = np.where(empty, -inf, end)
    return start, end


@dataclass(frozen=True)
class Conic:
    """A friction cone as a conic section in two free parameters, with its physical branch.

    Attributes:
        coefficients: (A, B, C, D, E, F) of A x^2 + B y^2 + C xy + D x + E y + F, the paper's
            order (x^2, y^2, xy, x, y, 1), unnormalised (Eqs. 9-11, 17-19).
        branch: (lx, ly, lc) with n . F = lx x + ly y + lc; physical where >= 0.
        mu: the (intermediate) friction coefficient of the cone.
        variables: names of (x, y), e.g. ("F_C3g", "F_C1a") for E_C1.
        name: "E_C1", "E_C2" or "E_C3".
        scale: a force scale (same unit as x, y) used for relative tolerances.
    """

    coefficients: np.ndarray
    branch: np.ndarray
    mu: float
    variables: tuple[str, str] = ("x", "y")
    name: str = "E"
    scale: float = 1.0

    @classmethod
    def from_cone(
        cls,
        offset,
        u,
        v,
        normal,
        mu: float,
        variables: tuple[str, str] = ("x", "y"),
        name: str = "E",
        scale: float | None = None,
    ) -> Conic:
        """The conic of the cone (n, mu) for the affine force F = offset + u x + v y.

        ``normal`` must be a unit vector; mu >= 0.
        """
        a, u, v, n = (np.asarray(w, dtype=float) for w in (offset, u, v, normal))
        if mu < 0.0 or not math.isfinite(mu):
            raise ParameterError(f"{name}: friction coefficient must be finite and >= 0, got {mu}")
        Q = np.eye(3) - (1.0 + mu * mu) * np.outer(n, n)
        coefficients = np.array(
            [u @ Q @ u, v @ Q @ v, 2.0 * u @ Q @ v, 2.0 * a @ Q @ u, 2.0 * a @ Q @ v, a @ Q @ a]
        )
        branch = np.array([n @ u, n @ v, n @ a])
        if scale is None:
            scale = float(np.linalg.norm(a))
        scale = scale if scale > 0.0 and math.isfinite(scale) else 1.0
        coefficients.setflags(write=False)
        branch.setflags(write=False)
        return cls(coefficients, branch, float(mu), tuple(variables), name, float(scale))

    # -- evaluation -----------------------------------------------------------------------------

    def evaluate(self, x, y):
        """E(x, y) = A x^2 + B y^2 + C xy + D x + E y + F (broadcasts)."""
        A, B, C, D, E, F = self.coefficients
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        return A * x * x + B * y * y + C * x * y + D * x + E * y + F

    def normal_force(self, x, y):
        """n . F at (x, y): the physical branch is where this is >= 0 (broadcasts)."""
        lx, ly, lc = self.branch
        return lx * np.asarray(x, dtype=float) + ly * np.asarray(y, dtype=float) + lc

    def contains(self, x, y, tol: float = 1e-12):
        """Whether (x, y) is in the physical region E <= 0, n . F >= 0 (broadcasts).

        ``tol`` is relative: E <= tol * scale^2 and n . F >= -tol * scale.
        """
        return (self.evaluate(x, y) <= tol * self.scale**2) & (
            self.normal_force(x, y) >= -tol * self.scale
        )

    def matrix(self) -> np.ndarray:
        """The symmetric 3x3 matrix M with E(x, y) = (x, y, 1) M (x, y, 1)^T."""
        A, B, C, D, E, F = self.coefficients
        return np.array([[A, C / 2, D / 2], [C / 2, B, E / 2], [D / 2, E / 2, F]])

    # -- classification -------------------------------------------------------------------------

    @property
    def kind(self) -> ConicKind:
        """Ellipse, parabola, hyperbola (by AB - C^2/4 >, =, < 0) or degenerate (det M = 0).

        Determinants are taken in units of ``scale`` with a relative tolerance of 1e-9.
        """
        s = self.scale
        M = self.matrix() * np.array(
            [[1.0, 1.0, 1.0 / s], [1.0, 1.0, 1.0 / s], [1 / s, 1 / s, 1 / s**2]]
        )
        norm = float(np.abs(M).max()) or 1.0
        if abs(np.linalg.det(M)) <= 1e-9 * norm**3:
            return ConicKind.DEGENERATE
        A, B, C = self.coefficients[:3]
        det2 = A * B - C * C / 4.0
        if abs(det2) <= 1e-9 * max(A * A + B * B + C * C / 2.0, 1e-300):
            return ConicKind.PARABOLA
        return ConicKind.ELLIPSE if det2 > 0.0 else ConicKind.HYPERBOLA

    def center(self) -> np.ndarray | None:
        """The centre (where the gradient of E vanishes), or None for a parabola."""
        A, B, C, D, E, _ = self.coefficients
        H = np.array([[2 * A, C], [C, 2 * B]])
        if abs(np.linalg.det(H)) <= 1e-12 * max(float(np.abs(H).max()) ** 2, 1e-300):
            return None
        return np.linalg.solve(H, [-D, -E])

    # -- sections and projections ---------------------------------------------------------------

    def section(
        self,
        axis: int,
        value,
        bound: float | None = None,
        tol: float = 0.0,
        lower=-np.inf,
        upper=np.inf,
    ):
        """The other variable's interval of the physical region at a fixed value of one variable.

        ``axis = 0`` fixes x = value and returns the y-interval; ``axis = 1`` fixes y = value and
        returns the x-interval. Broadcasts over ``value`` (and ``lower``, ``upper``); returns
        ``(start, end)`` arrays (empty where start > end), limited to [lower, upper] and to
        [-bound, bound] when a bound is given. ``tol`` loosens E <= 0 to E <= tol * scale^2.
        """
        A, B, C, D, E, F = self.coefficients
        lx, ly, lc = self.branch
        w = np.asarray(value, dtype=float)
        limit = np.inf if bound is None else float(bound)
        lo = np.maximum(np.asarray(lower, dtype=float), -limit)
        hi = np.minimum(np.asarray(upper, dtype=float), limit)
        shift = tol * self.scale**2
        if axis == 0:  # x = w fixed, unknown y
            return quadratic_interval(
                B, C * w + E, A * w * w + D * w + F - shift, ly, lx * w + lc, lo, hi
            )
        if axis == 1:  # y = w fixed, unknown x
            return quadratic_interval(
                A, C * w + D, B * w * w + E * w + F - shift, lx, ly * w + lc, lo, hi
            )
        raise ParameterError(f"axis must be 0 (x) or 1 (y), got {axis!r}")

    def projection(self, axis: int, bound: float | None = None) -> Interval:
        """The projection of the physical region on axis 0 (x) or 1 (y) (Eq. 20).

        The ends of the projection of a convex conic region are where the boundary has a tangent
        perpendicular to the axis (a double root of the section) or an asymptote parallel to it,
        so the candidate ends are the real roots of the section's discriminant (or the asymptote
        when the section's leading coefficient vanishes); the projection is the hull of the
        pieces between candidates whose section is non-empty. An unbounded projection is cut to
        [-bound, bound] when ``bound`` is given (``clipped`` is then True).
        """
        if axis not in (0, 1):
            raise ParameterError(f"axis must be 0 (x) or 1 (y), got {axis!r}")
        A, B, C, D, E, F = self.coefficients
        # the projected variable is w, the eliminated one z: E = a2 z^2 + (C w + b1) z + c(w)
        if axis == 0:  # project on x: eliminate y
            a2, b1, w2, w1, w0 = B, E, A, D, F
        else:
            a2, b1, w2, w1, w0 = A, D, B, E, F
        s = self.scale
        candidates: list[float] = []
        quad = max(abs(A) + abs(B) + abs(C), 1e-300)
        if abs(a2) > 1e-12 * quad:
            # disc(w) = (C w + b1)^2 - 4 a2 (w2 w^2 + w1 w + w0)
            q2 = C * C - 4.0 * a2 * w2
            q1 = 2.0 * C * b1 - 4.0 * a2 * w1
            q0 = b1 * b1 - 4.0 * a2 * w0
            if abs(q2) <= 1e-12 * quad * quad:
                if q1 != 0.0:
                    candidates.append(-q0 / q1)
            else:
                r1, r2, disc = _roots(np.float64(q2), np.float64(q1), np.float64(q0))
                if disc >= 0.0:
                    candidates += [float(r1), float(r2)]
        elif C != 0.0:
            candidates.append(-b1 / C)
        candidates = sorted(c for c in candidates if math.isfinite(c))
        # pieces: (-inf, c0), {c0}, (c0, c1), {c1}, ..., (c_last, inf)
        pieces: list[tuple[float, float, float]] = []  # (inf of piece, sup of piece, test point)
        if not candidates:
            pieces.append((-math.inf, math.inf, 0.0))
        else:
            pad = max(s, abs(candidates[0]), abs(candidates[-1]))
            pieces.append((-math.inf, candidates[0], candidates[0] - pad))
            for j, c in enumerate(candidates):
                pieces.append((c, c, c))
                if j + 1 < len(candidates):
                    nxt = candidates[j + 1]
                    pieces.append((c, nxt, 0.5 * (c + nxt)))
            pieces.append((candidates[-1], math.inf, candidates[-1] + pad))
        tests = np.array([t for _, _, t in pieces])
        start, end = self.section(axis, tests)
        nonempty = start <= end
        if not nonempty.any():
            return EMPTY
        index = np.flatnonzero(nonempty)
        interval = Interval(pieces[index[0]][0], pieces[index[-1]][1])
        return interval.clip(bound)

    def is_empty(self) -> bool:
        """True when no physical point satisfies E <= 0 (the cone misses the parameter plane)."""
        return self.projection(0).empty


def contact_conics(
    frame: ComponentFrame, mu_star, scale: float | None = None
) -> tuple[Conic, Conic, Conic]:
    """The conics E_C1, E_C2, E_C3 of the cones with coefficients ``mu_star`` (Eqs. 9-11, 17-19).

    E_C1 is in (F_C3g, F_C1a), E_C2 in (F_C1a, F_C2b), E_C3 in (F_C2b, F_C3g). With the real mu
    these are Eqs. (9)-(11); with intermediate mu* (Eq. 16) Eqs. (17)-(19). ``scale`` (a force
    scale for tolerances) defaults to the largest |a_i|.
    """
    mu_star = np.asarray(mu_star, dtype=float)
    if mu_star.shape != (3,):
        raise ShapeError(f"mu_star must have 3 values, got shape {mu_star.shape}")
    if scale is None:
        scale = float(np.max(np.linalg.norm(frame.offsets, axis=1)))
    conics = []
    for i in range(3):
        jx, jy = CONIC_VARIABLES[i]
        u, v = frame.edge_vectors(i)
        conics.append(
            Conic.from_cone(
                frame.offsets[i],
                u,
                v,
                frame.normals[i],
                float(mu_star[i]),
                (PARAMETER_NAMES[jx], PARAMETER_NAMES[jy]),
                f"E_C{i + 1}",
                scale,
            )
        )
    return conics[0], conics[1], conics[2]
