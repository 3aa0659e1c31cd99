"""The opening problem for any k: Newton on the opening scale over a vectorised conic interior
point method (all stances of a batch at once).

The problem (Section 4.1 with the cones opened exactly, :mod:`forcedist.general`)::

    s* = min t   s.t.   sum_i A_i F_i + w = 0,                 (equilibrium, 6 rows)
                        |T_i| <= c_i(t) N_i                    (friction cone i opened to t)
                        T_i = 0, N_i >= 0                      (mu_i = 0: cable, frictionless)
                        G_i F_i <= b_i                         (linear limits; max_force a row)

with F_i = N_i n_i + T_i1 e1_i + T_i2 e2_i in the contact's frame (n_i, e1_i, e2_i) and
c_i(t) = tan tau_i(t) the opening of Eq. (15) with saturation: tau_i = phi_i min(t, P_i) / P_i
(angle) or atan(mu_i min(t, P_i) / P_i) (friction). Every cone is at its real angle for
t >= t_max = max_i P_i.

Feasibility at a fixed t is convex; its margin is the phase-one value (a second-order cone
program, SOCP)::

    delta*(t) = max delta   s.t.   equilibrium,  (c_i(t) N_i - delta, T_i) in Q^3,
                                   N_i - delta >= 0 (cables),
                                   G_i F_i + delta |G_i| <= b_i,  N_i <= CAP

(Q^3 the second-order cone, CAP = :data:`SQUEEZE_CAP` x the load bounding the squeeze), so
the stance is feasible at t iff delta*(t) >= 0, and delta* is non-decreasing in t. Its
derivative is the envelope ``d delta* / dt = sum_i z_i0 c_i'(t) N_i`` (z_i the cone
multipliers, normalised by ``sum_i z_i0 + sum_ij |G_ij| zeta_ij = 1``).

Method:

1. delta*(t_max) by the interior point method below: < 0 proves infeasibility, its dual is the
   separating wrench (``y . w - sum zeta . b = -delta* > 0`` with every
   v_i = A_i^T y + G_i^T zeta_i in the dual of its real cone: the conic Farkas lemma).
2. Otherwise Newton's method on delta*(t) = 0, safeguarded by a certified bracket [lo, hi]:
   a solve with delta* >= 0 gives forces with hi = U(f) (their largest opening demand, <= t),
   one with delta* < 0 a Farkas bound lo = L(y); the next t is the Newton point
   ``t - delta*/delta*'`` when it lies inside the bracket, its middle otherwise. Each solve
   starts from the previous one's primal-dual point (delta shifted so that the primal point
   stays inside the moved cones), so it needs a few iterations only.
3. The interior point method (per fixed t): Mehrotra's predictor-corrector on the KKT system,
   Nesterov-Todd scaling of every cone block, the per-contact 3 x 3 blocks
   ``H_i = D W_i^2 D + G_i^T diag(zeta_i / s_i) G_i`` (D = diag(c_i, 1, 1)) eliminated in closed
   form, one 7 x 7 system in (dy, d delta) per stance and iteration (two rounds of iterative
   refinement in extended precision). An iteration costs O(k) per stance plus that solve,
   whatever the batch size: the stances in the middle of a solve are held with the stance axis
   last (:class:`_Stack`) and stepped together, each stance at its own t and its own iteration
   of its own solve (:class:`_Pool`), so that no stance waits for the slowest solve of a round;
   a stance's arithmetic does not depend on the batch it is in (the same bits alone or among
   thousands).

Result (scaled units inside, the problem's units out): the optimal forces (projected onto
exact equilibrium, inside the cones at U(f) and inside the limits) with U(f); the dual of the
last infeasible solve made strict (``y' = y + eps w / |w|^2``) with its Farkas bound L(y'); s* is
certified to lie in [L, U]. Stances whose bracket does not close (iteration limits, a force at
the squeeze cap: unbounded squeeze, a failed step) are left undecided for the caller's other
paths.
"""

from __future__ import annotations

import contextlib
import functools
from typing import NamedTuple

import numpy as np

from forcedist.opening import check_opening

__all__ = ["INFEASIBLE", "OPTIMAL", "UNDECIDED", "ZERO", "InteriorSolution", "solve_interior"]

UNDECIDED = 0
OPTIMAL = 1
INFEASIBLE = 2
ZERO = 3

#: Largest normal force (multiple of the load scale) in the phase-one problems; a force near it
#: at the optimum means unbounded squeeze (the stance is left undecided).
SQUEEZE_CAP = 1e4
_E0 = np.array([1.0, 0.0, 0.0])
WARM = True
COLD_BELOW = 1e-5
#: A solve whose previous delta was below this runs in extended precision.
EXTENDED_BELOW = 1e-4
REFINE = 0
#: Width of the certified bracket [L, U] of s* (relative to max(1, s*)) at which a stance is
#: optimal (the README's promise is 1e-7).
BRACKET = 1e-6
#: The outer search stops at this relative bracket and hands over to the KKT polish.
POLISH_FROM = 1e-3
#: Interior point iterations at most of the solves after the first in the polish mode: each
#: stance still searched then has a converged solve to polish from, and a solve near the root
#: that needs more (the conditioning near delta* = 0) ends the search without improving it.
LATER_ITER = 12
#: Thresholds of "unloaded" (|F_i| relative to the largest) of the polish's active-set guesses,
#: tried in turn on the stances the previous guess left uncertified.
ZERO_RELS = (1e-4, 1e-3, 1e-2, 3e-2, 1e-1)
#: Levenberg-Marquardt damping of the polish's force block (the Jacobian only, not the
#: residual: the root is the KKT point's). Four feet and more often have a non-unique optimum
#: (internal forces): the undamped KKT matrix is then singular and Newton diverges.
POLISH_REG = 1e-8
#: More contacts than this skip the polish (dense KKT matrix) for the strict bracket.
POLISH_MAX_K = 24
#: The polish gives a stance up after this many Newton steps along which its residual did not
#: decrease at all (8 halvings): on hard k = 5..8 stances those end converged in ~3% of cases
#: (a wrong active set), and each such step costs 9 evaluations of the KKT system.
POLISH_STALLS = 3
#: Widening of every friction cone's c_i = tan(tau_i) in the separating-wrench retry at t_max
#: (a stance found infeasible whose dual iterate misses a real dual cone by round-off): the
#: dual cones of the wider cones lie strictly inside the real ones. Only the sign of the
#: answer is used: the wrench is certified against the real cones (``_farkas``).
WIDEN_SEPARATE = 1.001
#: The outer step (verdicts, bracket, next t) runs on the stances whose solve ended once they are
#: this share of the stances still in a solve (or when none is left).
OUTER_BATCH = 0.2


class InteriorSolution(NamedTuple):
    """Output of :func:`solve_interior` for N stances of k contacts (units of the inputs).

    Attributes:
        status: (N,) UNDECIDED, OPTIMAL or INFEASIBLE.
        opening_scale: (N,) s* = U(f) of ``forces`` (NaN unless OPTIMAL).
        lower: (N,) the strict Farkas bound L of ``dual_wrench`` (OPTIMAL; s* >= lower),
            +inf (INFEASIBLE: a separating wrench), NaN otherwise.
        forces: (N, k, 3) forces in exact equilibrium inside their cones at s* and inside the
            limits (NaN unless OPTIMAL).
        dual_wrench: (N, 6) the certificate's wrench y, NaN where UNDECIDED.
        limit_multipliers: (N, k, m) zeta >= 0 of the given limit rows (with ``dual_wrench``).
        cone_multipliers: (N, k) lambda_i = |v_i| |F_i| at the optimum (NaN elsewhere).
        iterations: (N,) interior point iterations taken (all solves).
        solves: (N,) phase-one solves (values of t tried).
        exact: (N,) the optimum came from the KKT polish (``lower`` is then the non-strict
            bound of the KKT multiplier wrench, U - L <= 1e-9 max(1, U)); False: the IPM's
            strict bracket (U - L <= BRACKET max(1, U)).
    """

    status: np.ndarray
    opening_scale: np.ndarray
    lower: np.ndarray
    forces: np.ndarray
    dual_wrench: np.ndarray
    limit_multipliers: np.ndarray
    cone_multipliers: np.ndarray
    iterations: np.ndarray
    solves: np.ndarray
    exact: np.ndarray


# -- frames, openings, small dense solves ----------------------------------------------------------


def _frames(normals):
    """Tangent vectors (e1, e2) per unit normal, e1 x e2 = n."""
    helper = np.zeros_like(normals)
    axis = np.argmin(np.abs(normals), axis=-1)
    np.put_along_axis(helper, axis[..., None], 1.0, axis=-1)
    e1 = np.cross(normals, helper)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    return e1, np.cross(normals, e1)


def _opening(t, phi, mu, P, angle):
    """c_i(t) = tan tau_i(t) and c_i'(t) (0 where saturated), (M, k)."""
    tt = t[:, None]
    frac = np.minimum(tt / P, 1.0)
    if angle:
        c = np.tan(phi * frac)
        c1 = (1.0 + c * c) * phi / P
    else:
        c = mu * frac
        c1 = mu / P
    return c, np.where(tt >= P, 0.0, c1)


try:  # numpy's stacked LU solve without its raise on a singular block (numpy >= 1.8)
    from numpy.linalg import _umath_linalg

    _STACKED_SOLVE = _umath_linalg.solve
except (ImportError, AttributeError):  # pragma: no cover (a numpy without it: the public path)
    _STACKED_SOLVE = None


def _safe_solve(A, b):
    """np.linalg.solve of stacked systems (M, n, n) x = (M, n); NaN rows where singular.

    np.linalg.solve runs LAPACK's LU (``gesv``) block by block, fills a singular block's
    solution with NaN and then raises for the whole stack: its gufunc
    (``numpy.linalg._umath_linalg.solve``, what np.linalg.solve calls) is called here directly
    with the floating-point warnings ignored, so every block gets the solution it has alone in
    one pass. Without that gufunc: singular blocks found by the same LU's determinant sign
    (``slogdet``: sign 0 iff a pivot is exactly zero), replaced by the identity for one more
    stacked solve and answered NaN."""
    if _STACKED_SOLVE is not None and A.dtype == np.float64 and b.dtype == np.float64:
        with np.errstate(invalid="ignore", over="ignore", divide="ignore", under="ignore"):
            return _STACKED_SOLVE(A, b[..., None], signature="dd->d")[..., 0]
    try:
        return np.linalg.solve(A, b[..., None])[..., 0]
    except np.linalg.LinAlgError:
        pass
    sign, _logdet = np.linalg.slogdet(A)
    singular = ~(sign != 0)
    eye = np.eye(A.shape[-1], dtype=A.dtype)
    out = np.full(b.shape, np.nan, dtype=b.dtype)
    ok = ~singular
    try:
        out[ok] = np.linalg.solve(np.where(singular[:, None, None], eye, A)[ok], b[ok, :, None])[
            ..., 0
        ]
    except np.linalg.LinAlgError:  # (a zero pivot slogdet did not see: one block at a time)
        for i in np.nonzero(ok)[0]:
            with contextlib.suppress(np.linalg.LinAlgError):
                out[i] = np.linalg.solve(A[i], b[i])
    return out


def _solve_small(K, rhs):
    """Solve K x = rhs for (M, n, n) blocks by Gaussian elimination with partial pivoting, in
    the dtype of K (numpy's LAPACK has no extended precision)."""
    if K.dtype == np.float64:
        return _safe_solve(K, rhs)
    A = K.copy()
    b = rhs.copy()
    M, n, _ = A.shape
    rows = np.arange(M)
    for j in range(n):
        piv = j + np.argmax(np.abs(A[:, j:, j]), axis=-1)
        Aj = A[rows, j].copy()
        A[rows, j] = A[rows, piv]
        A[rows, piv] = Aj
        bj = b[rows, j].copy()
        b[rows, j] = b[rows, piv]
        b[rows, piv] = bj
        pivot = A[:, j, j]
        f = A[:, j + 1 :, j] / pivot[:, None]
        A[:, j + 1 :, j:] -= f[..., None] * A[:, None, j, j:]
        b[:, j + 1 :] -= f * b[:, j : j + 1]
    x = np.empty_like(b)
    for j in range(n - 1, -1, -1):
        x[:, j] = (b[:, j] - np.sum(A[:, j, j + 1 :] * x[:, j + 1 :], axis=-1)) / A[:, j, j]
    return x


# -- the stances ----------------------------------------------------------------------------------


class _Geometry(NamedTuple):
    """Per-stance data in scaled units and the contacts' local frames."""

    B: np.ndarray  # (N, k, 6, 3) A_i R_i
    R: np.ndarray  # (N, k, 3, 3) columns n, e1, e2
    G: np.ndarray  # (N, k, m, 3) limit rows in the local frame, last row the squeeze cap
    b: np.ndarray  # (N, k, m)
    rho: np.ndarray  # (N, k, m) |G_ij| (0 for the cap row): the phase-one shrink of a row
    w: np.ndarray  # (N, 6)
    phi: np.ndarray
    mu: np.ndarray
    P: np.ndarray
    friction: np.ndarray
    t_max: np.ndarray

    def take(self, idx) -> _Geometry:
        return _Geometry(*(a[idx] for a in self))


class _Point(NamedTuple):
    """A primal-dual point of the phase-one SOCP at a fixed t (scaled units, local frames)."""

    u: np.ndarray  # (M, k, 3) forces (N, T1, T2)
    delta: np.ndarray  # (M,)
    y: np.ndarray  # (M, 6)
    z: np.ndarray  # (M, k, 3) cone multipliers
    s: np.ndarray  # (M, k, m) row slacks
    zeta: np.ndarray  # (M, k, m) row multipliers

    def take(self, idx) -> _Point:
        return _Point(*(a[idx] for a in self))


def _start(geo: _Geometry, t, c) -> _Point:
    """Equal normal forces, delta keeping them inside, unit cone multipliers."""
    M, k = geo.mu.shape
    m = geo.G.shape[2]
    u = np.zeros((M, k, 3))
    u[..., 0] = 1.0
    delta = np.min(c, axis=-1) * 0.5 - 0.5  # x0 = c - delta >= 0.5 c + 0.5
    delta = np.minimum(delta, 0.0)
    z = np.zeros((M, k, 3))
    z[..., 0] = 1.0
    s = np.maximum(
        geo.b - np.einsum("nkma,nka->nkm", geo.G, u) - geo.rho * delta[:, None, None], 1.0
    )
    zeta = 1.0 / s
    del m
    return _Point(u, delta, np.zeros((M, 6)), z, s, zeta)


def _inner(
    geo: _Geometry,
    t,
    pt: _Point,
    angle: bool,
    tol: float,
    max_iter: int,
    kappa,
    ext=None,
    sharp: bool = True,
    widen: float = 1.0,
):
    """Interior point iterations on the phase-one SOCP at t (module docstring, step 3), all
    stances of ``geo`` at once (:class:`_Pool`), ``ext`` (M,) bool: these in extended
    precision. Returns the final point, converged (M,) and iterations (M,). ``sharp``: a stance
    may stop once the sign of delta is known (see :func:`_step_stack`); ``widen``: every
    friction cone's c_i(t) multiplied by it (the separating-wrench retry of
    :func:`solve_interior`)."""
    M = geo.mu.shape[0]
    out = _Point(*(np.array(a, dtype=np.float64) for a in pt))
    conv = np.zeros(M, dtype=bool)
    iters = np.zeros(M, dtype=int)
    pool = _Pool(geo, angle, tol, sharp, widen)
    pool.enter(np.arange(M), t, pt, np.asarray(kappa), ext, max_iter)
    while pool.size:
        rows, p, cv, it = pool.advance()
        for a, b in zip(out, p, strict=True):
            a[rows] = b
        conv[rows] = cv
        iters[rows] = it
    return out, conv, iters


class _WorkingSet:
    """Stances in the middle of a phase-one solve, in one dtype and the stacked layout, with
    the iterations each has taken in its solve and may take."""

    def __init__(self):
        self.idx = np.zeros(0, dtype=int)
        self.used = np.zeros(0, dtype=int)
        self.cap = np.zeros(0, dtype=int)
        self.g: _Stack | None = None
        self.p: _StackPoint | None = None

    def add(self, rows, g: _Stack, p: _StackPoint, cap: int):
        if self.g is None or self.idx.size == 0:
            self.g, self.p = g, p
        else:
            join = lambda old, new: (  # noqa: E731
                np.concatenate([a, b], axis=-1) for a, b in zip(old, new, strict=True)
            )
            self.g, self.p = _Stack(*join(self.g, g)), _StackPoint(*join(self.p, p))
        self.idx = np.concatenate([self.idx, rows])
        self.used = np.concatenate([self.used, np.zeros(rows.size, dtype=int)])
        self.cap = np.concatenate([self.cap, np.full(rows.size, cap)])

    def step(self, tol, sharp):
        """One interior point step of every stance; returns the stances whose solve ended:
        (rows, their points (stacked), converged, iterations of the solve).

        """
        new, ok, failed = _step_stack(self.g, self.p, tol, sharp)
        self.used += 1
        leave = ok | failed | (self.used >= self.cap)
        ended = (self.idx[leave], new.take(leave), ok[leave], self.used[leave])
        if leave.any():
            keep = ~leave
            self.idx, self.used, self.cap = self.idx[keep], self.used[keep], self.cap[keep]
            self.g, self.p = self.g.take(keep), new.take(keep)
        else:
            self.p = new
        return ended


class _Pool:
    """The stances of :func:`solve_interior` in the middle of a phase-one solve: a float64 and
    an extended-precision :class:`_WorkingSet` (x87 80-bit on x86-64: near the optimum the cone
    scalings span many decades and float64 steps lose the last digits a verdict needs)."""

    def __init__(self, geo: _Geometry, angle: bool, tol: float, sharp=True, widen=1.0):
        self.geo, self.angle, self.tol, self.sharp, self.widen = geo, angle, tol, sharp, widen
        self.sets = {np.dtype(np.float64): _WorkingSet(), np.dtype(np.longdouble): _WorkingSet()}

    @property
    def size(self) -> int:
        return sum(ws.idx.size for ws in self.sets.values())

    def enter(self, rows, t, pt: _Point, kappa, ext, cap: int):
        """Stances ``rows`` (with t, start point, kappa of those rows) start a solve of at most
        ``cap`` iterations; ``ext`` (bool per row or None): in extended precision."""
        ext = np.zeros(rows.size, dtype=bool) if ext is None else ext
        for mask, dtype in ((~ext, np.float64), (ext, np.longdouble)):
            if not np.any(mask):
                continue
            g = self.geo.take(rows[mask])
            if dtype != np.float64:
                g = _Geometry(*(a.astype(dtype) if a.dtype.kind == "f" else a for a in g))
            tm = np.asarray(t)[mask].astype(dtype)
            c = _opening(tm, g.phi, g.mu, g.P, self.angle)[0]
            c = np.where(g.friction, c * self.widen if self.widen != 1.0 else c, 1.0)
            kap = np.asarray(kappa)[mask].astype(dtype)
            point = _Point(*(np.asarray(a)[mask].astype(dtype) for a in pt))
            self.sets[np.dtype(dtype)].add(
                rows[mask], _stack(g, c, kap, ~g.friction), _relayout_point(point, _StackPoint), cap
            )

    def advance(self):
        """One interior point step of every stance in the pool; returns the stances whose solve
        ended: rows, their points (:class:`_Point`, float64), converged, iterations."""
        parts = [ws.step(self.tol, self.sharp) for ws in self.sets.values() if ws.idx.size]
        rows = np.concatenate([r for r, *_ in parts])
        points = [_relayout_point(p, _Point) for _r, p, *_ in parts]
        point = _Point(
            *(np.concatenate([a.astype(np.float64) for a in f]) for f in zip(*points, strict=True))
        )
        conv = np.concatenate([cv for _r, _p, cv, _it in parts])
        its = np.concatenate([it for *_, it in parts])
        return rows, point, conv, its


# -- the interior point step in structure-of-arrays form -------------------------------------------
#
# The working set of :func:`_inner` is held with the stance axis last and the components first:
# a contact's 3-vector is (3, k, M), a 3 x 3 block (3, 3, k, M), a row quantity (m, k, M), a
# stance's 6-vector (6, M). Every elementwise operation then runs over contiguous memory and the
# sums over contacts are sums over a leading axis (numpy reduces a short last axis row by row,
# ~10x slower); the 7 x 7 system of a step is assembled once and solved by LAPACK's LU for
# each right-hand side.


class _Stack(NamedTuple):
    """:class:`_Geometry` of the working set, stance axis last (see above)."""

    B: np.ndarray  # (6, 3, k, M) B_i[r, a]
    G: np.ndarray  # (m, 3, k, M)
    b: np.ndarray  # (m, k, M)
    rho: np.ndarray  # (m, k, M)
    w: np.ndarray  # (6, M)
    c: np.ndarray  # (k, M) c_i(t) (1 for a cable)
    kappa: np.ndarray  # (k, M)
    cab: np.ndarray  # (k, M) bool

    def take(self, idx) -> _Stack:
        idx = _indices(idx)
        return _Stack(*(_take(a, idx) for a in self))


class _StackPoint(NamedTuple):
    """:class:`_Point` of the working set, stance axis last."""

    u: np.ndarray  # (3, k, M)
    delta: np.ndarray  # (M,)
    y: np.ndarray  # (6, M)
    z: np.ndarray  # (3, k, M)
    s: np.ndarray  # (m, k, M)
    zeta: np.ndarray  # (m, k, M)

    def take(self, idx) -> _StackPoint:
        idx = _indices(idx)
        return _StackPoint(*(_take(a, idx) for a in self))


def _take(a, idx):
    """The stances ``idx`` of a stacked array, C-contiguous (``a[..., idx]`` is not, and numpy
    would then sum its leading axes pairwise: a stance's arithmetic must not depend on its
    batch)."""
    return np.take(a, idx, axis=-1)


def _indices(idx):
    """Stance indices of a boolean mask or of indices (for :func:`_take`)."""
    idx = np.asarray(idx)
    return np.flatnonzero(idx) if idx.dtype == bool else idx


def _stack(g: _Geometry, c, kappa, cab) -> _Stack:
    """The working set's data with the stance axis last."""
    return _Stack(
        np.ascontiguousarray(np.transpose(g.B, (2, 3, 1, 0))),
        np.ascontiguousarray(np.transpose(g.G, (2, 3, 1, 0))),
        np.ascontiguousarray(np.transpose(g.b, (2, 1, 0))),
        np.ascontiguousarray(np.transpose(g.rho, (2, 1, 0))),
        np.ascontiguousarray(g.w.T),
        np.ascontiguousarray(c.T),
        np.ascontiguousarray(kappa.T),
        np.ascontiguousarray(cab.T),
    )


def _relayout_point(p: _Point | _StackPoint, into: type) -> _Point | _StackPoint:
    """An interior point in the other layout (``_Point`` stance-first <-> ``_StackPoint``
    stance-last): the axis reversal is its own inverse, so one function serves both ways."""
    t3 = (2, 1, 0)
    return into(
        np.ascontiguousarray(np.transpose(p.u, t3)),
        p.delta.copy(),
        np.ascontiguousarray(p.y.T),
        np.ascontiguousarray(np.transpose(p.z, t3)),
        np.ascontiguousarray(np.transpose(p.s, t3)),
        np.ascontiguousarray(np.transpose(p.zeta, t3)),
    )


def _sum_rows(a):
    """Sum of (m, k, M) over the rows and contacts: (M,)."""
    return a.reshape(-1, a.shape[-1]).sum(axis=0)


def _max_rows(a):
    """Largest entry of (m, k, M) over the rows and contacts: (M,)."""
    return a.reshape(-1, a.shape[-1]).max(axis=0)


def _min_rows(a):
    """Smallest entry of (m, k, M) over the rows and contacts: (M,)."""
    return a.reshape(-1, a.shape[-1]).min(axis=0)


def _bt_stack(B, y):
    """B_i^T y (3, k, M) of B (6, 3, k, M), y (6, M)."""
    out = B[0] * y[0]
    for r in range(1, B.shape[0]):
        out += B[r] * y[r]
    return out


def _bsum_stack(B, u):
    """sum_i B_i u_i (6, M) of B (6, 3, k, M), u (3, k, M)."""
    return (B[:, 0] * u[0] + B[:, 1] * u[1] + B[:, 2] * u[2]).sum(axis=1)


def _gt_stack(G, zeta):
    """G_i^T zeta_i (3, k, M) of rows G (m, 3, k, M), zeta (m, k, M)."""
    if G.shape[0] == 1:
        return G[0] * zeta[0][None]
    out = G[0] * zeta[0]
    for j in range(1, G.shape[0]):
        out += G[j] * zeta[j]
    return out


def _gu_stack(G, u):
    """G_i u_i (m, k, M) of rows G (m, 3, k, M), u (3, k, M)."""
    return G[:, 0] * u[0] + G[:, 1] * u[1] + G[:, 2] * u[2]


def _matvec(A, v):
    """A_i v_i (3, k, M) of blocks A (3, 3, k, M) and v (3, k, M)."""
    return A[:, 0] * v[0] + A[:, 1] * v[1] + A[:, 2] * v[2]


def _jordan_stack(a, b):
    """a o b = (a . b, a0 b1 + b0 a1) of (3, k, M) blocks."""
    out = a[0] * b + b[0] * a
    out[0] = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    return out


def _cone_step_stack(x, dx):
    """Largest alpha (<= 1e30) with x + alpha dx in Q^3, per block of (3, n, M) blocks: (n, M)
    (the roots of |x0 + a dx0|^2 = |x1 + a dx1|^2: a alpha^2 + b alpha + c = 0, and the apex
    x0 + alpha dx0 = 0). Called under the caller's ``np.errstate(all="ignore")`` (divisions by
    zero give inf/NaN, replaced by 1e30)."""
    x0, x1, x2 = x
    d0, d1, d2 = dx
    a = d0 * d0 - d1 * d1 - d2 * d2
    b = 2.0 * (x0 * d0 - x1 * d1 - x2 * d2)
    c = x0 * x0 - x1 * x1 - x2 * x2
    disc = b * b - 4.0 * a * c
    sq = np.sqrt(np.maximum(disc, 0.0))
    big = 1e30
    two_a = 2.0 * a
    r_minus = (-b - sq) / two_a
    r_plus = (-b + sq) / two_a
    lin = np.where(b < 0, -c / b, big)
    apex = np.where(d0 < 0, -x0 / d0, big)
    roots = np.minimum(np.where(r_minus > 0, r_minus, big), np.where(r_plus > 0, r_plus, big))
    alpha = np.where(np.abs(a) > 1e-300, roots, lin)
    alpha = np.where((disc < 0) | ~np.isfinite(alpha), big, alpha)
    return np.minimum(alpha, apex)


class _StepCtx(NamedTuple):
    """One step's factored system (:func:`_step_stack`), stance axis last."""

    B: np.ndarray
    G: np.ndarray
    rho: np.ndarray
    c: np.ndarray
    kappa: np.ndarray
    cab: np.ndarray
    W: np.ndarray  # (3, 3, k, M)
    Winv: np.ndarray
    lam: np.ndarray  # (3, k, M)
    Hinv: np.ndarray  # (3, 3, k, M)
    Hq: np.ndarray  # (3, k, M)
    K: np.ndarray  # (M, 7, 7) the reduced system in (dy, d delta), stance axis first (LAPACK)
    zeta: np.ndarray
    s: np.ndarray

    def take(self, idx) -> _StepCtx:
        return _StepCtx(
            *(
                a[idx] if name == "K" else _take(a, _indices(idx))
                for name, a in self._asdict().items()
            )
        )


def _no_cables_stack(v, cab, any_cab):
    """v (3, k, M) with the tangential components of cable blocks zeroed."""
    if not any_cab:
        return v
    out = v.copy()
    out[1:] = np.where(cab, 0.0, v[1:])
    return out


def _solve7(ctx: _StepCtx, r6, r7):
    """(dy, d delta) of the reduced 7 x 7 system (LU with partial pivoting: the system is
    indefinite in floating point near the optimum, where H spans many decades)."""
    sol = _solve_small(ctx.K, np.concatenate([r6, r7[None]], axis=0).T)
    return np.ascontiguousarray(sol[:, :6].T), np.ascontiguousarray(sol[:, 6])


def _direction_stack(ctx: _StepCtx, rc, rsc, r1, r3, rs_eq, rd, any_cab):
    """The reduced (dy, d delta) solve of a step and the back-substitution for the
    right-hand sides rc (complementarity of the cone blocks), rsc (of the rows), r1, r3, rs_eq,
    rd (the residuals of stationarity in F, equilibrium, the rows and stationarity in delta).
    The cone multipliers' step comes from the (linear) stationarity in F, not from W^2 dx: near
    the optimum W^2 spans many decades and would amplify the rounding of dx."""
    B, G, rho, c, kappa, cab = ctx.B, ctx.G, ctx.rho, ctx.c, ctx.kappa, ctx.cab
    lam, zeta, s = ctx.lam, ctx.zeta, ctx.s
    l0, la, lb = lam
    det = np.maximum(l0 * l0 - (la * la + lb * lb), 1e-300)
    d0 = (l0 * rc[0] - (la * rc[1] + lb * rc[2])) / det
    dcomp = np.empty_like(rc)
    dcomp[0] = d0
    dcomp[1:] = (rc[1:] - lam[1:] * d0) / l0
    Wd = _matvec(ctx.W, dcomp)
    rs_scaled = (rsc + zeta * rs_eq) / s
    DWd = Wd.copy()
    DWd[0] = c * Wd[0]
    gv = _no_cables_stack(-r1 + DWd - _gt_stack(G, rs_scaled), cab, any_cab)
    Hg = _matvec(ctx.Hinv, gv)
    r6 = _bsum_stack(B, Hg) + r3
    rhs_d = -rd - (kappa * Wd[0]).sum(axis=0) - _sum_rows(rho * rs_scaled)
    r7 = (ctx.Hq * gv).reshape(-1, gv.shape[-1]).sum(axis=0) - rhs_d
    dy, dd = _solve7(ctx, r6, r7)
    Bdy = _bt_stack(B, dy)
    du = _no_cables_stack(Hg - ctx.Hq * dd - _matvec(ctx.Hinv, Bdy), cab, any_cab)
    dx = du.copy()
    dx[0] = c * du[0] - dd * kappa
    dx = _no_cables_stack(dx, cab, any_cab)
    ds = -rs_eq - _gu_stack(G, du) - rho * dd
    dzeta = (rsc - zeta * ds) / s
    dz = Bdy + _gt_stack(G, dzeta) + r1
    dz[0] /= c
    dz = _no_cables_stack(dz, cab, any_cab)
    return du, dd, dy, dx, dz, ds, dzeta


def _step_stack(g: _Stack, p: _StackPoint, tol, sharp=True):
    """One Mehrotra predictor-corrector step (module docstring, step 3) of every stance of the
    working set ``g`` at its point ``p`` (the stacked layout); returns (point, converged before
    it, failed). ``sharp``: a stance also counts as converged once the sign of delta is known to
    20%: the primal point is feasible with delta > 0, or the dual point has a positive Farkas
    margin (the caller checks both).

    A single stance is stepped as two copies of itself: numpy sums a reduction axis that is the
    only one pairwise (in another order than row by row), and a stance's arithmetic must not
    depend on the batch it is in."""
    if g.c.shape[1] == 1:
        two = np.zeros(2, dtype=int)
        new, ok, failed = _step_stack(g.take(two), p.take(two), tol, sharp)
        return new.take(two[:1]), ok[:1], failed[:1]
    B, G, b, rho, w, c, kappa, cab = g
    k, M = c.shape
    m = G.shape[0]
    any_cab = bool(cab.any())
    u, delta, y, z, s, zeta = p
    x = u.copy()
    x[0] = c * u[0] - delta * kappa
    x = _no_cables_stack(x, cab, any_cab)
    zc = _no_cables_stack(z, cab, any_cab)
    # residuals
    v = _bt_stack(B, y) + _gt_stack(G, zeta)
    Dzc = zc.copy()
    Dzc[0] = c * zc[0]
    r1 = _no_cables_stack(v - Dzc, cab, any_cab)
    r3 = _bsum_stack(B, u) + w
    rs_eq = s + _gu_stack(G, u) + rho * delta - b
    rd = (kappa * zc[0]).sum(axis=0) + _sum_rows(rho * zeta) - 1.0
    gap = (x * zc).reshape(-1, M).sum(axis=0) + _sum_rows(s * zeta)
    mu_c = gap / (k + k * m)
    size = 1.0 + np.abs(y).max(axis=0)
    r1_max = _max_rows(np.abs(r1)) / size
    r3_max = np.abs(r3).max(axis=0)
    rs_max = _max_rows(np.abs(rs_eq))
    primal_res = np.maximum(r3_max, rs_max)
    dual_res = np.maximum(r1_max, np.abs(rd))
    res = np.maximum(primal_res, dual_res)
    converged = (res <= 0.1 * tol) & (gap <= tol)
    margin = (y * w).sum(axis=0) - _sum_rows(zeta * b)
    abs_delta = np.abs(delta)
    if sharp:
        known = gap <= 0.2 * abs_delta
        converged |= known & (primal_res <= 1e-3 * abs_delta) & (delta > 0)
        converged |= known & (dual_res <= 1e-3 * abs_delta) & (margin > 0) & (delta < 0)
    res = (x, zc, r1, r3, rs_eq, rd, gap, mu_c)
    if not converged.any():
        moved, failed = _move_stack(g, p, res)
        return moved, converged, failed
    # the converged stances stay where they are: the step of the others only
    moving = np.nonzero(~converged)[0]
    failed = np.zeros(M, dtype=bool)
    if moving.size == 0:
        return p, converged, failed
    rows = moving if moving.size > 1 else np.repeat(moving, 2)
    moved_r, failed_r = _move_stack(g.take(rows), p.take(rows), tuple(_take(a, rows) for a in res))
    moved = _StackPoint(*(a.copy() for a in p))
    for a, b_ in zip(moved, moved_r, strict=True):
        a[..., rows] = b_
    failed[rows] = failed_r
    return moved, converged, failed


def _move_stack(g: _Stack, p: _StackPoint, res):
    """The step of :func:`_step_stack` from the residuals ``res`` = (x, zc, r1, r3, rs_eq, rd,
    gap, mu_c) at p (no stance converged); returns (point, failed)."""
    B, G, _b, rho, _w, c, kappa, cab = g
    k, M = c.shape
    m = G.shape[0]
    any_cab = bool(cab.any())
    u, delta, y, z, s, zeta = p
    x, zc, r1, r3, rs_eq, rd, gap, mu_c = res
    # Nesterov-Todd scaling of every cone block (W^2 x = z, lam = W x = W^-1 z)
    x0, x1, x2 = x
    z0, z1, z2 = zc
    xn = np.sqrt(np.maximum(x0 * x0 - x1 * x1 - x2 * x2, 1e-300))
    zn = np.sqrt(np.maximum(z0 * z0 - z1 * z1 - z2 * z2, 1e-300))
    xb = x / xn
    zb = zc / zn
    gamma2 = 2.0 * np.sqrt(np.maximum(0.5 * (1.0 + (xb * zb).sum(axis=0)), 1e-300))
    w0 = (zb[0] + xb[0]) / gamma2
    w1 = (zb[1] - xb[1]) / gamma2
    w2 = (zb[2] - xb[2]) / gamma2
    beta = np.sqrt(zn / xn)
    qq = 1.0 + w0
    a11 = w1 * w1 / qq + 1.0
    a12 = w1 * w2 / qq
    a22 = w2 * w2 / qq + 1.0
    Wb = np.empty((3, 3, k, M), dtype=x.dtype)
    Wb[0, 0], Wb[0, 1], Wb[0, 2] = w0, w1, w2
    Wb[1, 0], Wb[1, 1], Wb[1, 2] = w1, a11, a12
    Wb[2, 0], Wb[2, 1], Wb[2, 2] = w2, a12, a22
    W = Wb * beta
    Winv = Wb / beta
    Winv[0, 1:] *= -1.0
    Winv[1:, 0] *= -1.0
    lam = _matvec(W, x)
    W00, W01, W02, W11, W12, W22 = W[0, 0], W[0, 1], W[0, 2], W[1, 1], W[1, 2], W[2, 2]
    S00 = W00 * W00 + W01 * W01 + W02 * W02
    S01 = W00 * W01 + W01 * W11 + W02 * W12
    S02 = W00 * W02 + W01 * W12 + W02 * W22
    S11 = W01 * W01 + W11 * W11 + W12 * W12
    S12 = W01 * W02 + W11 * W12 + W12 * W22
    S22 = W02 * W02 + W12 * W12 + W22 * W22
    ratio = zeta / s
    # H_i = D W_i^2 D + G_i^T diag(zeta_i / s_i) G_i, its inverse by the adjugate
    H00 = c * S00 * c
    H01 = c * S01
    H02 = c * S02
    H11, H12, H22 = S11, S12, S22
    H00 = H00 + ratio[m - 1]  # (the squeeze cap row, G = e0)
    for j in range(m - 1):
        rj = ratio[j]
        gj0, gj1, gj2 = G[j]
        H00 = H00 + rj * (gj0 * gj0)
        H01 = H01 + rj * (gj0 * gj1)
        H02 = H02 + rj * (gj0 * gj2)
        H11 = H11 + rj * (gj1 * gj1)
        H12 = H12 + rj * (gj1 * gj2)
        H22 = H22 + rj * (gj2 * gj2)
    A_ = H11 * H22 - H12 * H12
    B_ = H02 * H12 - H01 * H22
    C_ = H01 * H12 - H02 * H11
    det = H00 * A_ + H01 * B_ + H02 * C_
    Hinv = np.empty((3, 3, k, M), dtype=x.dtype)
    Hinv[0, 0] = A_
    Hinv[0, 1] = Hinv[1, 0] = B_
    Hinv[0, 2] = Hinv[2, 0] = C_
    Hinv[1, 1] = H00 * H22 - H02 * H02
    Hinv[1, 2] = Hinv[2, 1] = H01 * H02 - H00 * H12
    Hinv[2, 2] = H00 * H11 - H01 * H01
    Hinv /= det
    if any_cab:
        Hinv = np.where(cab, 0.0, Hinv)
        Hinv[0, 0] = np.where(cab, 1.0 / H00, Hinv[0, 0])
    # the d delta column: q = -H D^-1 e0 + G^T a, a = (zeta / s)(g0 + rho), g0 = G D^-1 e0, so
    # H^-1 q = -D^-1 e0 + H^-1 G^T a and q^T H^-1 q - W2_00 - rho^2 zeta / s = -sum (zeta /
    # s)(g0 + rho)^2 + a^T G H^-1 G^T a: closed forms without the cancellation of W^2 (many
    # decades near the optimum) against its inverse)
    g0r = kappa * G[:, 0] / c + rho
    a_row = ratio * g0r
    Ga = _gt_stack(G, a_row)
    HGa = _matvec(Hinv, Ga)
    Hq = HGa.copy()
    Hq[0] -= kappa / c
    Hq = _no_cables_stack(Hq, cab, any_cab)
    # the 7 x 7 system in (dy, d delta): B H^-1 B^T, B Hq, and its corner
    BH = B[:, 0:1] * Hinv[0] + B[:, 1:2] * Hinv[1] + B[:, 2:3] * Hinv[2]  # (6, 3, k, M)
    K = np.empty((7, 7, M), dtype=x.dtype)
    K[:6, :6] = (
        BH[:, None, 0] * B[None, :, 0]
        + BH[:, None, 1] * B[None, :, 1]
        + BH[:, None, 2] * B[None, :, 2]
    ).sum(axis=2)
    K[:6, 6] = _bsum_stack(B, Hq)
    K[6, :6] = K[:6, 6]
    K[6, 6] = (Ga * HGa).reshape(-1, M).sum(axis=0) - _sum_rows(ratio * g0r * g0r)
    Kt = np.ascontiguousarray(np.transpose(K, (2, 0, 1)))
    ctx = _StepCtx(B, G, rho, c, kappa, cab, W, Winv, lam, Hinv, Hq, Kt, zeta, s)
    refine = REFINE if x.dtype == np.float64 else 2

    def direction(ctx_, rc, rsc, r1_, r3_, rs_eq_, rd_):
        step = _direction_stack(ctx_, rc, rsc, r1_, r3_, rs_eq_, rd_, any_cab)
        for _ in range(refine):  # iterative refinement
            du, _dd, dy, dx_, dz_, _ds, dzeta = step
            e3 = _bsum_stack(ctx_.B, du) + r3_
            Ddz = dz_.copy()
            Ddz[0] = ctx_.c * dz_[0]
            e1 = _bt_stack(ctx_.B, dy) + _gt_stack(ctx_.G, dzeta) - Ddz + r1_
            e1 = _no_cables_stack(e1, ctx_.cab, any_cab)
            ed = (ctx_.kappa * dz_[0]).sum(axis=0) + _sum_rows(ctx_.rho * dzeta) + rd_
            ec = _jordan_stack(ctx_.lam, _matvec(ctx_.W, dx_) + _matvec(ctx_.Winv, dz_)) - rc
            ec = _no_cables_stack(ec, ctx_.cab, any_cab)
            zr = np.zeros_like(rsc)
            fix = _direction_stack(ctx_, -ec, zr, e1, e3, zr, ed, any_cab)
            step = tuple(a + f for a, f in zip(step, fix, strict=True))
        return step

    # the step to the boundary of every cone block (x and z side by side) and every row slack
    # and multiplier (s and zeta side by side)
    xz = np.concatenate([x, zc], axis=1)
    sz = np.concatenate([s, zeta], axis=0)

    def max_step(xz_, sz_, dx, dz, ds, dzeta):
        a = _cone_step_stack(xz_, np.concatenate([dx, dz], axis=1)).min(axis=0)
        dsz = np.concatenate([ds, dzeta], axis=0)
        pos = np.where(dsz < 0, -sz_ / dsz, 1e30)
        return np.minimum(a, _min_rows(pos))

    # predictor (affine scaling)
    lam_lam = _jordan_stack(lam, lam)
    du, dd, dy, dx, dz, ds, dzeta = direction(ctx, -lam_lam, -s * zeta, r1, r3, rs_eq, rd)
    a_aff = np.minimum(1.0, max_step(xz, sz, dx, dz, ds, dzeta))
    gap_aff = ((x + a_aff * dx) * (zc + a_aff * dz)).reshape(-1, M).sum(axis=0) + _sum_rows(
        (s + a_aff * ds) * (zeta + a_aff * dzeta)
    )
    sigma = np.clip((np.maximum(gap_aff, 0.0) / np.maximum(gap, 1e-300)) ** 3, 0.0, 1.0)
    # corrector with the second-order term, in the scaled space
    Wdx = _matvec(W, dx)
    Wdz = _matvec(Winv, dz)
    sm = sigma * mu_c
    rc = -lam_lam - _jordan_stack(Wdz, Wdx)
    rc[0] += sm
    rsc = sm - s * zeta - ds * dzeta
    du, dd, dy, dx, dz, ds, dzeta = direction(ctx, rc, rsc, r1, r3, rs_eq, rd)
    alpha = np.minimum(1.0, 0.99 * max_step(xz, sz, dx, dz, ds, dzeta))
    # a short step (lost centrality): a centring step instead (sigma = 0.5, no corrector)
    short = alpha < 0.2
    if short.any():
        sh = np.nonzero(short)[0]
        if sh.size == 1:  # (two copies of a single stance: see the top of this function)
            sh = np.repeat(sh, 2)
        half = 0.5 * mu_c[sh]
        rc_s = -_take(lam_lam, sh)
        rc_s[0] += half
        alt = direction(
            ctx.take(sh),
            rc_s,
            half - _take(s, sh) * _take(zeta, sh),
            _take(r1, sh),
            _take(r3, sh),
            _take(rs_eq, sh),
            rd[sh],
        )
        a_alt = np.minimum(1.0, 0.99 * max_step(_take(xz, sh), _take(sz, sh), *alt[3:]))
        use = a_alt > alpha[sh]
        rows = sh[use]
        for a, b_ in zip((du, dd, dy, dx, dz, ds, dzeta), alt, strict=True):
            a[..., rows] = b_[..., use]
        alpha[rows] = a_alt[use]
    failed = ~np.isfinite(alpha) | (alpha < 1e-12)
    failed |= ~(np.isfinite(du).reshape(-1, M).all(axis=0) & np.isfinite(dy).all(axis=0))
    stay = failed  # (NaN steps must not reach the point)
    alpha = np.where(stay, 0.0, alpha)
    moved = _StackPoint(
        u + alpha * du,
        delta + alpha * dd,
        y + alpha * dy,
        z + alpha * dz,
        s + alpha * ds,
        zeta + alpha * dzeta,
    )
    if stay.any():
        moved = _StackPoint(*(np.where(stay, a, b_) for a, b_ in zip(p, moved, strict=True)))
    return moved, failed


# -- the driver ------------------------------------------------------------------------------------


def solve_interior(
    positions,
    normals,
    mu,
    priorities,
    force,
    moment,
    opening: str = "angle",
    limit_matrices=None,
    limit_bounds=None,
    tol: float = 1e-9,
    max_solves: int = 16,
    max_iter: int = 20,
    polish: bool = True,
    _close: float = BRACKET,
) -> InteriorSolution:
    """s*, forces and certificates of N stances of k >= 2 contacts (module docstring).

    Args:
        positions (N, k, 3), normals (N, k, 3) (unit), mu (N, k) (0: cable), priorities (N, k),
        force and moment (N, 3) about each stance's origin (problem frame and units);
        limit_matrices (N, k, m, 3) and limit_bounds (N, k, m): G F_i <= b (``max_force`` as
        the row n_i^T; padding rows all zero with a bound >= 0), or None.
        opening: ``"angle"`` or ``"friction"``.
        tol: interior point tolerance (scaled units); max_solves: values of t at most;
        max_iter: interior point iterations per solve at most (at least 20 + 2 sqrt(k)).
        polish: hand over to the KKT polish near the root (step 2 stops at a 1e-4 bracket);
            the stances it leaves undecided (a degenerate optimum: non-unique multipliers, e.g.
            mirror-symmetric feet with their torque rows binding) are solved once more with
            ``polish=False``: the outer search then steps across the root on purpose
            (Newton's point moved past it by a tenth of the step, at least a quarter of the
            bracket) until the strict bracket is :data:`BRACKET` wide: first only until it is
            :data:`POLISH_FROM` wide, where the KKT polish usually succeeds from the solve
            nearest the root (the polish-mode search may have stopped far from it: its stop on a
            small Newton step is fooled where delta*(t) is flat), then, for the stances that
            leaves, to :data:`BRACKET`.
        _close: (internal, ``polish=False``) the relative bracket width of that stop.
    """
    opening = check_opening(opening)
    angle = opening == "angle"
    geo, centre, length, load, m_user = _setup(
        positions, normals, mu, priorities, force, moment, limit_matrices, limit_bounds
    )
    Nst, k = geo.mu.shape
    # the polish's KKT matrix is dense, (4k + 7 + k m)^2: many contacts take the bracket
    polish = polish and k <= POLISH_MAX_K
    # interior point iterations grow with the number of cone blocks (~ sqrt(k))
    max_iter = max(max_iter, int(20 + 2 * np.sqrt(k)))
    G = geo.G
    phi, mu, P, friction, t_max = geo.phi, geo.mu, geo.P, geo.friction, geo.t_max
    status = np.zeros(Nst, dtype=int)
    out_s = np.full(Nst, np.nan)
    out_lower = np.full(Nst, np.nan)
    out_F = np.full((Nst, k, 3), np.nan)
    out_y = np.full((Nst, 6), np.nan)
    out_zeta = np.full((Nst, k, m_user), np.nan)
    out_lam = np.full((Nst, k), np.nan)
    iters = np.zeros(Nst, dtype=int)
    solves = np.zeros(Nst, dtype=int)
    # bracket: hi with its forces (scaled, local), lo with its dual
    lo = np.zeros(Nst)
    hi = np.full(Nst, np.inf)
    u_hi = np.full((Nst, k, 3), np.nan)
    # the solved point nearest the root (smallest |delta|): the polish starts there
    near_u = np.full((Nst, k, 3), np.nan)
    near_y = np.full((Nst, 6), np.nan)
    near_zeta = np.full(G.shape[:3], np.nan)
    near_t = np.full(Nst, np.nan)
    near_d = np.full(Nst, np.inf)
    y_lo = np.full((Nst, 6), np.nan)
    zeta_lo = np.full(G.shape[:3], np.nan)
    have_lo = np.zeros(Nst, dtype=bool)
    retried = np.zeros(Nst, dtype=bool)

    t = t_max.copy()
    c0 = np.where(friction, _opening(t, phi, mu, P, angle)[0], 1.0)
    pt = _start(geo, t, c0)
    # the shrink of cone i in the phase-one problem: c_i'(t) N_i, so that delta* ~ t - s*
    # near the root (before the first solve: c_i / k)
    kappa = c0 / k
    # (after the first solve every active stance has a converged point for the polish: a later
    # solve that does not converge quickly would only stop the search)
    later_cap = max_iter if not polish else min(max_iter, LATER_ITER)
    # every stance runs its own sequence of solves: the interior point iterations of all the
    # stances in the middle of a solve are one step of the pool, and a stance whose solve has
    # ended (converged, failed or out of iterations) goes through the outer step below and, with
    # its next t, back into the pool (no stance waits for the slowest solve of a round)
    pool = _Pool(geo, angle, tol)
    with np.errstate(all="ignore"):
        pool.enter(np.arange(Nst), t, pt, kappa, None, max_iter)
        ended = []
        while pool.size:
            # the stances whose solve ended wait for OUTER_BATCH of the pool's size to join them
            # (each outer step costs ~100 numpy calls whatever its size)
            ended.append(pool.advance())
            waiting = sum(e[0].size for e in ended)
            if waiting == 0 or waiting < OUTER_BATCH * pool.size:
                continue
            active, p, conv, it = _joined(ended)
            ended = []
            g = geo.take(active)
            first = solves[active] == 0
            iters[active] += it
            solves[active] += 1
            for a, b_ in zip(pt, p, strict=True):
                a[active] = b_
            # verdicts at t
            c1_a = _opening(t[active], g.phi, g.mu, g.P, angle)[1]
            feas = conv & (p.delta >= 0)
            infe = conv & (p.delta < 0)
            # feasible: the forces' largest demand is an upper bound (<= t)
            if np.any(feas):
                fi = active[feas]
                U = _demand(g.take(feas), p.u[feas], angle)
                better = hi[fi] > U
                hi[fi[better]] = U[better]
                u_hi[fi[better]] = p.u[feas][better]
            if np.any(infe):
                ii = active[infe]
                L = _farkas(g.take(infe), p.y[infe], p.zeta[infe], angle, strict=True)
                first_i = first[infe]
                if first_i.any():
                    # infeasible with the real cones (the first solve, at t_max): a separating
                    # wrench
                    sep = first_i & np.isinf(L) & (L > 0)
                    done = ii[sep]
                    status[done] = INFEASIBLE
                    out_lower[done] = np.inf
                    out_y[done] = _to_original(
                        p.y[infe][sep], centre[done], length[done], load[done]
                    )
                    out_zeta[done] = p.zeta[infe][sep][..., :m_user] / load[done, None, None]
                    # not strict: a contact's dual vector v_j outside its real dual cone by
                    # round-off, either ~0 (a contact the wrench does not use: its angle is
                    # noise) or on the cone's edge (approached within the sharp stop's
                    # residual). First the wrench repaired (_repair_wrench), then once more at
                    # t_max with every friction cone widened, whose dual cones lie strictly
                    # inside the real ones (and that dual repaired too); every candidate is
                    # checked against the real cones (_farkas)
                    wi = np.nonzero(first_i & ~sep)[0]
                    if wi.size:
                        gw = g.take(infe).take(wi)
                        yw, zw = p.y[infe][wi], p.zeta[infe][wi]
                        yr = _repair_wrench(gw, yw, zw)
                        Lr = _farkas(gw, yr, zw, angle, strict=True)
                        okr = np.isinf(Lr) & (Lr > 0)
                        done = ii[wi[okr]]
                        status[done] = INFEASIBLE
                        out_lower[done] = np.inf
                        out_y[done] = _to_original(yr[okr], centre[done], length[done], load[done])
                        out_zeta[done] = zw[okr][..., :m_user] / load[done, None, None]
                        wi, gw = wi[~okr], gw.take(~okr)
                    if wi.size:
                        tw = t[ii[wi]]
                        cw = np.where(gw.friction, _opening(tw, gw.phi, gw.mu, gw.P, angle)[0], 1)
                        cw = cw * np.where(gw.friction, WIDEN_SEPARATE, 1.0)
                        pw, convw, itw = _inner(
                            gw,
                            tw,
                            _start(gw, tw, cw),
                            angle,
                            tol,
                            max_iter,
                            cw / k,
                            widen=WIDEN_SEPARATE,
                        )
                        iters[ii[wi]] += itw
                        yw = pw.y
                        Lw = _farkas(gw, yw, pw.zeta, angle, strict=True)
                        fix = ~(np.isinf(Lw) & (Lw > 0))
                        if fix.any():
                            yw = yw.copy()
                            yw[fix] = _repair_wrench(gw.take(fix), yw[fix], pw.zeta[fix])
                            Lw[fix] = _farkas(gw.take(fix), yw[fix], pw.zeta[fix], angle, True)
                        okw = convw & (pw.delta < 0) & np.isinf(Lw) & (Lw > 0)
                        done = ii[wi[okw]]
                        status[done] = INFEASIBLE
                        out_lower[done] = np.inf
                        out_y[done] = _to_original(yw[okw], centre[done], length[done], load[done])
                        out_zeta[done] = pw.zeta[okw][..., :m_user] / load[done, None, None]
                better = lo[ii] < L
                lo[ii[better]] = L[better]
                y_lo[ii[better]] = p.y[infe][better]
                zeta_lo[ii[better]] = p.zeta[infe][better]
                have_lo[ii[better]] = True
            # (a converged solve's point; a failed solve's iterate only while none converged)
            weight = np.where(conv, np.abs(p.delta), 1e30 + np.abs(p.delta))
            closer = np.isfinite(p.delta) & (weight < near_d[active])
            closer &= np.all(np.isfinite(p.u), axis=(1, 2)) & np.all(np.isfinite(p.y), axis=-1)
            ci = active[closer]
            near_u[ci] = p.u[closer]
            near_y[ci] = p.y[closer]
            near_zeta[ci] = p.zeta[closer]
            near_t[ci] = t[active][closer]
            near_d[ci] = weight[closer]
            # next t: Newton on delta*(t), inside the bracket
            slope = np.sum(np.where(g.friction, p.z[..., 0] * c1_a * p.u[..., 0], 0.0), axis=-1)
            t_new = t[active] - p.delta / np.where(slope > 0, slope, np.nan)
            lo_a, hi_a = lo[active], np.minimum(hi[active], t_max[active])
            # close to the root: step just past it, so that the next solve certifies the other
            # side of the bracket
            eps = 0.25 * BRACKET * np.maximum(1.0, np.abs(t_new))
            if polish:
                near = np.abs(t_new - t[active]) <= 4.0 * eps
                t_new = np.where(near & (p.delta >= 0), t_new - eps, t_new)
                t_new = np.where(near & (p.delta < 0), t_new + eps, t_new)
            else:
                # land on the other side of the root: Newton's error is O(step^2), so a tenth
                # of the step past it crosses the root while the bracket shrinks tenfold
                past_by = np.maximum(eps, 0.1 * np.abs(t_new - t[active]))
                t_new = np.where(p.delta >= 0, t_new - past_by, t_new + past_by)
            inside = np.isfinite(t_new) & (t_new > lo_a) & (t_new < hi_a)
            # a Newton point at or beyond the best upper bound: the root is just below it
            below = hi_a - 2.0 * 0.25 * BRACKET * np.maximum(1.0, hi_a)
            past = np.isfinite(t_new) & (t_new >= hi_a) & (below > lo_a)
            # no usable Newton point: the middle of the bracket, geometric where it spans
            # decades (priorities over decades: cones that saturate at very different t)
            lo_eff = np.maximum(lo_a, 1e-3 * hi_a)
            spread = (np.max(g.P, axis=-1) / np.min(g.P, axis=-1)) > 10.0
            middle = np.where(
                spread & (hi_a > 4.0 * lo_eff), np.sqrt(lo_eff * hi_a), 0.5 * (lo_a + hi_a)
            )
            t_new = np.where(inside, t_new, np.where(past, below, middle))
            width = hi_a - lo_a
            closing = POLISH_FROM if polish else _close
            closed = np.isfinite(width) & (width <= closing * np.maximum(1.0, hi_a))
            # near the root (Newton's correction below POLISH_FROM): the polish takes over from
            # this point; a solve closer to the root would only fight the conditioning
            newton = t[active] - p.delta / np.where(slope > 0, slope, np.nan)
            if polish:
                closed |= (
                    conv
                    & np.isfinite(newton)
                    & (np.abs(newton - t[active]) <= POLISH_FROM * np.maximum(1.0, t[active]))
                )
            # a solve that did not converge is tried once more from a cold start at the same t
            # (a warm start near a saturation or near the root can lose its centrality)
            retry = ~conv & ~retried[active] & (status[active] == UNDECIDED) & ~closed
            retry &= not polish
            retried[active] = retry  # (one retry per failed solve: a converged one resets it)
            t_new = np.where(retry, t[active], t_new)
            stop = closed | (~conv & ~retry) | (status[active] != UNDECIDED)
            # warm start at t_new: shift delta so that the primal point stays inside the cones
            go = ~stop & (solves[active] < max_solves)
            keep = active[go]
            if keep.size:
                tk = t_new[go]
                gk = geo.take(keep)
                cn = np.where(gk.friction, _opening(tk, gk.phi, gk.mu, gk.P, angle)[0], 1.0)
                uk = pt.u[keep]
                slack = cn * uk[..., 0] - np.sqrt(uk[..., 1] ** 2 + uk[..., 2] ** 2)
                c1n = _opening(tk, gk.phi, gk.mu, gk.P, angle)[1]
                kn = np.where(gk.friction, c1n * np.abs(uk[..., 0]), 0.0)
                kn = np.maximum(kn, 0.05 * np.mean(kn, axis=-1, keepdims=True) + 1e-9)
                # the multipliers of the new shrink: z0 kappa summed to 1 as before
                scale_k = np.sum(kn * pt.z[keep][..., 0], axis=-1) + np.sum(
                    gk.rho * pt.zeta[keep], axis=(1, 2)
                )
                kn = kn / np.where(scale_k > 0, scale_k, 1.0)[:, None]
                kappa[keep] = kn
                scale_x = np.mean(cn * np.abs(uk[..., 0]), axis=-1) + 1e-3
                d_new = np.min((slack - 0.1 * scale_x[:, None]) / kn, axis=-1)
                pt.s[keep] += gk.rho * (pt.delta[keep] - d_new)[:, None, None]
                pt.delta[keep] = d_new
                # the multipliers back off their cones' boundaries (the point is re-centred
                # by the next iterations)
                zk = pt.z[keep]
                zroom = zk[..., 0] - np.sqrt(zk[..., 1] ** 2 + zk[..., 2] ** 2)
                zscale = np.mean(np.abs(zk[..., 0]), axis=-1, keepdims=True) + 1e-3
                zk[..., 0] += np.maximum(0.1 * zscale - zroom, 0.0)
                pt.z[keep] = zk
                zt = pt.zeta[keep]
                pt.zeta[keep] = np.maximum(zt, 1e-3 * np.mean(zt, axis=(1, 2), keepdims=True))
                st_ = pt.s[keep]
                pt.s[keep] = np.maximum(st_, 1e-3 * np.mean(st_, axis=(1, 2), keepdims=True))
                # near the root a warm start has lost its centrality: start afresh there
                fresh = (np.abs(p.delta[go]) < COLD_BELOW) | retry[go]
                if not WARM or not polish:  # (the bracket mode: robust cold starts)
                    fresh[:] = True
                if np.any(fresh):
                    rows = keep[fresh]
                    cold = _start(gk.take(fresh), tk[fresh], cn[fresh])
                    for a_, b_ in zip(pt, cold, strict=True):
                        a_[rows] = b_
                    again = retry[go][fresh]
                    kappa[rows[again]] = cn[fresh][again] / k
                t[keep] = tk
                ext = np.abs(pt.delta[keep]) < EXTENDED_BELOW
                pool.enter(keep, tk, pt.take(keep), kappa[keep], ext, later_cap)
    exact = np.zeros(Nst, dtype=bool)
    # no friction contact (all rays): a feasible solve is the answer, s* = 0
    rays_only = (status == UNDECIDED) & ~np.any(friction, axis=-1) & np.isfinite(hi)
    ri = np.nonzero(rays_only)[0]
    if ri.size:
        g = geo.take(ri)
        u = _project(g, u_hi[ri])
        viol = np.max(
            np.einsum("nkma,nka->nkm", g.G[..., :-1, :], u) - g.b[..., :-1],
            axis=(1, 2),
            initial=-np.inf,
        )
        good = (np.min(u[..., 0], axis=-1) >= -1e-13) & (viol <= 1e-11)
        gi = ri[good]
        status[gi] = OPTIMAL
        exact[gi] = True
        out_s[gi] = 0.0
        out_lower[gi] = 0.0
        out_F[gi] = np.einsum("nkda,nka->nkd", g.R[good], u[good]) * load[gi, None, None]
    # the exact finish from the best feasible point, else the bracket where it closed
    oi = np.nonzero((status == UNDECIDED) & np.isfinite(hi))[0]
    if oi.size:
        out = (status, out_s, out_lower, out_F, out_y, out_zeta, out_lam, exact)
        with np.errstate(all="ignore"):
            near = (near_u, near_y, near_zeta, near_t, near_d)
            state = (u_hi, near, y_lo, zeta_lo, have_lo)
            _finish(oi, geo, state, (centre, length, load, m_user), angle, out, polish)
    # s* = 0 where the forces along the normals alone carry the load (every contact a ray: one
    # solve without cones), tried on every stance still undecided: s* ~ 0 (hi <= 1e-4), a phase
    # one that did not converge (many contacts: the squeeze runs to its cap), a search that did
    # not close its bracket near 0 (before the costlier strict-bracket rerun below)
    # (not in the strict-bracket calls: their stances are the first call's that this left)
    tiny = np.nonzero(status == UNDECIDED)[0] if polish else np.zeros(0, dtype=int)
    if tiny.size and k < 6:
        # (fewer than six contacts: their normal forces span at most k of the six dimensions of
        # the wrench; a load off that span (its least-squares residual) has no such solution)
        Bn = np.swapaxes(geo.B[tiny][..., 0], 1, 2)  # (M, 6, k)
        wt = geo.w[tiny]
        N = np.einsum("nkr,nr->nk", np.linalg.pinv(Bn), -wt)
        off = np.linalg.norm(np.einsum("nrk,nk->nr", Bn, N) + wt, axis=-1)
        tiny = tiny[off <= 1e-6 * (1.0 + np.linalg.norm(wt, axis=-1))]
    if tiny.size and np.any(friction[tiny]):
        rays = solve_interior(
            positions[tiny],
            normals[tiny],
            np.zeros_like(mu[tiny]),
            P[tiny],
            force[tiny],
            moment[tiny],
            opening,
            None if limit_matrices is None else np.asarray(limit_matrices)[tiny],
            None if limit_bounds is None else np.asarray(limit_bounds)[tiny],
            tol,
            1,
            max_iter,
        )
        ok = rays.status == OPTIMAL
        zi = tiny[ok]
        status[zi] = ZERO
        out_s[zi] = 0.0
        out_lower[zi] = 0.0
        out_F[zi] = rays.forces[ok]
        exact[zi] = True
        iters[tiny] += rays.iterations
        solves[tiny] += rays.solves
    # the polish declined (degenerate optimum): the strict bracket, crossing the root on purpose
    squeezed = np.nanmax(u_hi[..., 0], axis=-1, initial=-np.inf) > 0.1 * SQUEEZE_CAP
    again = np.nonzero((status == UNDECIDED) & np.isfinite(hi) & ~squeezed)[0] if polish else []
    for close in (POLISH_FROM, BRACKET) if len(again) else ():
        rows = again[status[again] == UNDECIDED]
        if rows.size == 0:
            break
        sub = solve_interior(
            positions[rows],
            normals[rows],
            mu[rows],
            P[rows],
            force[rows],
            moment[rows],
            opening,
            None if limit_matrices is None else np.asarray(limit_matrices)[rows],
            None if limit_bounds is None else np.asarray(limit_bounds)[rows],
            tol,
            max_solves,
            max_iter,
            polish=False,
            _close=close,
        )
        iters[rows] += sub.iterations
        solves[rows] += sub.solves
        done = sub.status != UNDECIDED
        for mine, theirs in zip(
            (status, out_s, out_lower, out_F, out_y, out_zeta, out_lam, exact),
            (sub.status, *sub[1:7], sub.exact),
            strict=True,
        ):
            mine[rows[done]] = theirs[done]
    return InteriorSolution(
        status, out_s, out_lower, out_F, out_y, out_zeta, out_lam, iters, solves, exact
    )


def _joined(ended):
    """The solves of several :meth:`_Pool.advance` calls as one: rows, point, converged,
    iterations."""
    if len(ended) == 1:
        return ended[0]
    rows = np.concatenate([e[0] for e in ended])
    point = _Point(*(np.concatenate(f) for f in zip(*(e[1] for e in ended), strict=True)))
    conv = np.concatenate([e[2] for e in ended])
    return rows, point, conv, np.concatenate([e[3] for e in ended])


def _setup(positions, normals, mu, priorities, force, moment, limit_matrices, limit_bounds):
    """Scaled units (positions about their centre over the spread, forces over the load scale),
    local frames, limit rows: the stances' :class:`_Geometry`, centre, length, load, m_user."""
    pos = np.asarray(positions, dtype=float)
    n = np.asarray(normals, dtype=float)
    mu = np.asarray(mu, dtype=float)
    P = np.asarray(priorities, dtype=float)
    Fo = np.asarray(force, dtype=float)
    Mo = np.asarray(moment, dtype=float)
    Nst, k, _ = pos.shape
    centre = pos.mean(axis=1)
    rel = pos - centre[:, None, :]
    length = np.max(np.linalg.norm(rel, axis=-1), axis=-1)
    length = np.where(length > 0, length, 1.0)
    r = rel / length[:, None, None]
    Mc = Mo - np.cross(centre, Fo)
    load = np.linalg.norm(Fo, axis=-1) + np.linalg.norm(Mc, axis=-1) / length
    load = np.where(load > 0, load, 1.0)
    w = np.concatenate([Fo / load[:, None], Mc / (load * length)[:, None]], axis=-1)
    e1, e2 = _frames(n)
    R = np.stack([n, e1, e2], axis=-1)
    Rt = np.swapaxes(R, -1, -2)
    B = np.concatenate([R, np.swapaxes(np.cross(r[..., None, :], Rt), -1, -2)], axis=-2)
    cap = np.zeros((Nst, k, 1, 3))
    cap[..., 0, 0] = 1.0
    if limit_matrices is None:
        G, bnd, m_user = cap, np.full((Nst, k, 1), SQUEEZE_CAP), 0
        rho = np.zeros((Nst, k, 1))
    else:
        Gu = np.einsum("nkmd,nkda->nkma", np.asarray(limit_matrices, dtype=float), R)
        m_user = Gu.shape[2]
        G = np.concatenate([Gu, cap], axis=2)
        bu = np.asarray(limit_bounds, dtype=float) / load[:, None, None]
        bnd = np.concatenate([bu, np.full((Nst, k, 1), SQUEEZE_CAP)], axis=2)
        rho = np.concatenate([np.linalg.norm(Gu, axis=-1), np.zeros((Nst, k, 1))], axis=2)
    phi = np.arctan(mu)
    friction = mu > 0
    t_max = np.max(np.where(friction, P, 0.0), axis=-1)
    t_max = np.where(t_max > 0, t_max, 1.0)
    geo = _Geometry(B, R, G, bnd, rho, w, phi, mu, P, friction, t_max)
    return geo, centre, length, load, m_user


def _demand(g: _Geometry, u, angle):
    """U(f) = max_i sigma_i of local forces u (scaled units), +inf outside a real cone."""
    N = u[..., 0]
    T = np.sqrt(u[..., 1] ** 2 + u[..., 2] ** 2)
    theta = np.arctan2(T, N)
    with np.errstate(divide="ignore", invalid="ignore"):
        sigma = g.P * theta / g.phi if angle else g.P * (T / N) / g.mu
    inside = theta <= g.phi * (1 + 1e-9) + 1e-12
    sigma = np.where(inside, np.minimum(sigma, np.where(g.friction, g.P, 0.0)), np.inf)
    sigma = np.where(~g.friction & (1e-12 * (1 + np.abs(N)) >= T) & (N >= 0), 0.0, sigma)
    sigma = np.where(theta <= 1e-12, 0.0, sigma)
    return np.max(sigma, axis=-1)


def _farkas(g: _Geometry, y, zeta, angle, strict=True):
    """The Farkas bound L(y, zeta) (scaled units, the cap row dropped): the largest s with every
    v_i = B_i^T y + G_i^T zeta_i in K_i(s)^*, given y . w - zeta . b > 0 (strict) or >= 0."""
    zu = zeta.copy()
    zu[..., -1] = 0.0
    v = np.einsum("nkra,nr->nka", g.B, y) + np.einsum("nkma,nkm->nka", g.G, zu)
    margin = np.sum(y * g.w, axis=-1) - np.sum(zu * g.b, axis=(1, 2))
    vn = v[..., 0]
    vt = np.sqrt(v[..., 1] ** 2 + v[..., 2] ** 2)
    room = np.pi / 2 - np.arctan2(vt, vn)
    with np.errstate(divide="ignore", invalid="ignore"):
        lim = (
            g.P * np.maximum(room, 0) / g.phi if angle else g.P * np.tan(np.maximum(room, 0)) / g.mu
        )
    lim = np.where(room >= g.phi * (1 - 1e-12), np.inf, lim)
    lim = np.where(room < -1e-15, -np.inf, lim)
    vnorm = np.sqrt(vn * vn + vt * vt)
    tiny = vnorm <= 1e-14 * (1.0 + np.max(np.abs(y), axis=-1))[:, None]
    lim = np.where(tiny, np.inf, lim)
    lim = np.where(~g.friction, np.where(vn >= -1e-15 * (1 + vnorm), np.inf, -np.inf), lim)
    L = np.min(lim, axis=-1)
    ok = margin > 0 if strict else margin >= -1e-12 * (1 + np.max(np.abs(y), axis=-1))
    return np.where(ok, L, -np.inf)


def _repair_wrench(g: _Geometry, y, zeta):
    """A candidate separating wrench y' = y + d near y (scaled units) whose dual vectors
    v_j = B_j^T y' + G_j^T zeta_j (cap row dropped) lie on their cones' axes for the contacts j
    where they miss the real dual cone (room_j = pi/2 - angle(v_j, n_j) < phi_j; a cable: v_jN
    < 0): d is the least-norm solution of ``B_j^T d = |v_j| e0 - v_j`` over those contacts
    (exact for up to two of them). The change is of the size of those |v_j| (~0 for a contact
    the wrench does not use, the round-off for one on its cone's edge), so the other contacts'
    v_i and y . w - zeta . b barely move; the caller accepts y' only where its Farkas bound
    (:func:`_farkas`) is +inf."""
    zu = zeta.copy()
    zu[..., -1] = 0.0
    v = np.einsum("nkra,nr->nka", g.B, y) + np.einsum("nkma,nkm->nka", g.G, zu)
    vt = np.sqrt(v[..., 1] ** 2 + v[..., 2] ** 2)
    room = np.pi / 2 - np.arctan2(vt, v[..., 0])
    bad = np.where(g.friction, room < g.phi * (1.0 + 1e-9), v[..., 0] < 0.0)
    target = np.linalg.norm(v, axis=-1)[..., None] * _E0 - v
    M, k = bad.shape
    A = np.where(bad[..., None, None], np.swapaxes(g.B, -1, -2), 0.0).reshape(M, 3 * k, 6)
    rhs = np.where(bad[..., None], target, 0.0).reshape(M, 3 * k)
    d = np.einsum("nij,nj->ni", np.linalg.pinv(A), rhs)
    return y + d


def _to_original(ys, centre, length, load):
    """A dual wrench of the scaled units back to the problem's (y = T^T y' / load)."""
    yF, yM = ys[:, :3], ys[:, 3:]
    return (
        np.concatenate([yF + np.cross(centre, yM) / length[:, None], yM / length[:, None]], -1)
        / load[:, None]
    )


def _project(g: _Geometry, u):
    """Local forces moved (least squares) onto exact equilibrium; cables only along n,
    unloaded contacts not at all."""
    M, k = u.shape[:2]
    u = np.where((~g.friction)[..., None], u * _E0, u)
    Bf = np.where((~g.friction)[..., None, None], g.B * _E0, g.B)
    # an unloaded contact stays unloaded (a correction would give it an arbitrary direction)
    mag = np.linalg.norm(u, axis=-1)
    idle = mag <= 1e-12 * np.max(mag, axis=-1, keepdims=True)
    Bf = np.where(idle[..., None, None], 0.0, Bf)
    u = np.where(idle[..., None], 0.0, u)
    Bflat = np.swapaxes(Bf, 1, 2).reshape(M, 6, 3 * k)
    res = np.einsum("nkra,nka->nr", g.B, u) + g.w
    corr = np.einsum(
        "nri,nr->ni",
        Bflat,
        _safe_solve(np.einsum("nri,nsi->nrs", Bflat, Bflat), res),
    )
    return u - corr.reshape(M, k, 3)


def _finish(idx, geo, state, units, angle, out, polish=True):
    """The KKT polish from the best feasible point, certified by U(f) and the non-strict
    Farkas bound of its multipliers; where it fails, the IPM's strict bracket if it closed.
    ``state``: the outer search's (u_hi, near point, y_lo, zeta_lo, have_lo); ``units``:
    (centre, length, load, m_user) of :func:`_setup`."""
    u_hi, near, y_lo, zeta_lo, have_lo = state
    centre, length, load, m_user = units
    exact = out[-1]
    near_u, near_y, near_zeta, near_t, _near_d = near
    # the active-set guess is tried with growing thresholds of "unloaded" (a contact whose force
    # is dying at the optimum may still carry 1e-4 .. 1e-1 of the load at the point nearest the
    # root, typical of cables and limit rows that bind): each guess's polished point is certified
    # independently below, so a wrong guess costs time, never a wrong answer
    # (the first guess on every stance, the others at once on the stances it leaves, each
    # stance's first certified guess kept: one polish call for the few hard stances)
    todo = np.ones(idx.size, dtype=bool)
    rels = ZERO_RELS if geo.mu.shape[1] <= POLISH_MAX_K else ()
    for guesses in (rels[:1], rels[1:]) if rels else ():
        ti = np.nonzero(todo)[0]
        if ti.size == 0 or not guesses:
            break
        sub = idx[ti]
        rows = np.tile(sub, len(guesses))
        zero_rel = np.repeat(np.asarray(guesses, dtype=float), sub.size)[:, None]
        g = geo.take(rows)
        ok, u, U, L, y, lam, zeta = _polish_guess(
            g, near_u[rows], near_t[rows], near_y[rows], near_zeta[rows], zero_rel, angle
        )
        ok = ok.reshape(len(guesses), sub.size)
        good = ok.any(axis=0)
        pick = (np.argmax(ok, axis=0) * sub.size + np.arange(sub.size))[good]
        exact[sub[good]] = True
        found = (U[pick], L[pick], u[pick], y[pick], zeta[pick], np.maximum(lam[pick], 0.0))
        _store(out, sub[good], g.R[pick], found, centre, length, load, m_user)
        todo[ti[good]] = False
    ok = ~todo
    g = geo.take(idx)
    # the rest: the IPM's strict bracket where it closed
    rest = ~ok & have_lo[idx]
    if np.any(rest):
        ri = idx[rest]
        gr = g.take(rest)
        ur = _project(gr, u_hi[ri])
        Ur = _demand(gr, ur, angle)
        Lr = _farkas(gr, y_lo[ri], zeta_lo[ri], angle, strict=True)
        vr = np.max(
            np.einsum("nkma,nka->nkm", gr.G[..., :-1, :], ur) - gr.b[..., :-1],
            axis=(1, 2),
            initial=-np.inf,
        )
        good = np.isfinite(Ur) & (Ur - Lr <= BRACKET * np.maximum(1.0, Ur)) & (vr <= 1e-11)
        good &= np.max(ur[..., 0], axis=-1) <= 0.1 * SQUEEZE_CAP
        gj = ri[good]
        v = np.einsum("nkra,nr->nka", gr.B[good], y_lo[gj])
        lam_r = np.linalg.norm(v, axis=-1) * np.linalg.norm(ur[good], axis=-1)
        found = (Ur[good], Lr[good], ur[good], y_lo[gj], zeta_lo[gj], lam_r)
        _store(out, gj, gr.R[good], found, centre, length, load, m_user)


def _store(out, rows, R, found, centre, length, load, m_user):
    """Write OPTIMAL stances ``rows`` into :func:`solve_interior`'s outputs ``out`` from scaled,
    local-frame results ``found = (U, L, u, y, zeta, lambda)`` (R: their contact frames): forces
    R u x load, the dual wrench and limit multipliers (>= 0) back in the problem's units."""
    status, out_s, out_lower, out_F, out_y, out_zeta, out_lam, _exact = out
    U, L, u, y, zeta, lam = found
    ld = load[rows]
    status[rows] = OPTIMAL
    out_F[rows] = np.einsum("nkda,nka->nkd", R, u) * ld[:, None, None]
    out_s[rows] = U
    out_lower[rows] = L
    out_y[rows] = _to_original(y, centre[rows], length[rows], ld)
    out_zeta[rows] = np.maximum(zeta[..., :m_user], 0.0) / ld[:, None, None]
    out_lam[rows] = lam


def _polish_guess(g, u0, t0, y0, zeta0, zero_rel, angle):
    """One active-set guess at the point (u0, t0, y0, zeta0) nearest the root,
    polished by :func:`_polish` and certified: U(f) of the projected forces against the
    non-strict Farkas bound L of the polished multipliers (U - L <= 1e-9 max(1, U)), limits to
    1e-11, multipliers >= 0, no force near the squeeze cap. Unloaded: |F_i| <= zero_rel
    max_j |F_j| (``zero_rel`` a number or (M, 1), per stance). Returns ok (M,), forces u (local,
    scaled), U, L, y, lambda, zeta (with the cap row's zero multiplier)."""
    # the active set: unloaded contacts, cones whose dual vector v_i = B_i^T y + G_i^T zeta_i is
    # not ~0 (v_i = 0 for an inactive cone at the optimum), limit rows with ~0 slack and a
    # multiplier that is not ~0
    mag = np.linalg.norm(u0, axis=-1)
    zero = mag <= zero_rel * np.max(mag, axis=-1, keepdims=True)
    zh = zeta0.copy()
    zh[..., -1] = 0.0
    v = np.einsum("nkra,nr->nka", g.B, y0) + np.einsum("nkma,nkm->nka", g.G, zh)
    vmag = np.linalg.norm(v, axis=-1)
    dual_on = vmag >= 1e-3 * np.max(np.where(zero, 0.0, vmag), axis=-1, keepdims=True)
    # (complementarity: a loaded contact whose dual vector is not ~0 is on its cone's boundary)
    cone = g.friction & ~zero & dual_on
    slack = g.b[..., :-1] - np.einsum("nkma,nka->nkm", g.G[..., :-1, :], u0)
    rows_dual = zh[..., :-1] * np.linalg.norm(g.G[..., :-1, :], axis=-1)
    vmax = np.max(np.where(zero, 0.0, vmag), axis=-1)[:, None, None]
    rows = (slack <= 1e-2 * (1.0 + np.abs(g.b[..., :-1]))) & (rows_dual >= 1e-3 * vmax)
    # (a start at t_max = max P_i, the first solve, has every tau_i'(t) = 0 there: just below)
    t0 = np.minimum(t0, g.t_max * (1.0 - 1e-7))
    conv, u, _t, y, lam, zeta = _polish(g, u0, t0, y0, zeta0[..., :-1], cone, zero, rows, angle)
    # certificate of the polished point
    u = _project(g, u)
    U = _demand(g, u, angle)
    zfull = np.concatenate([zeta, np.zeros((*zeta.shape[:2], 1))], axis=2)
    L = _farkas(g, y, zfull, angle, strict=False)
    viol = np.max(
        np.einsum("nkma,nka->nkm", g.G[..., :-1, :], u) - g.b[..., :-1],
        axis=(1, 2),
        initial=-np.inf,
    )
    ok = conv & np.isfinite(U) & (1e-9 * np.maximum(1.0, U) >= U - L) & (viol <= 1e-11)
    ok &= np.all(lam >= -1e-12, axis=-1) & np.all(zeta >= -1e-12, axis=(1, 2))
    ok &= np.max(u[..., 0], axis=-1) <= 0.1 * SQUEEZE_CAP
    return ok, u, U, L, y, lam, zfull


# -- the exact finish: Newton on the KKT system of the opening problem ---------------------------


def _theta_grad_hess(u, hess=True):
    """theta = atan2(|T|, N) of local forces u (M, k, 3), its gradient and (``hess``) Hessian
    (local frame (n, e1, e2)), with t = T / |T|, r^2 = |T|^2 + N^2::

        grad theta = (-|T|, N t) / r^2,
        H_00 = c,  H_0j = b t_j,  H_ij = a (delta_ij - t_i t_j) - c t_i t_j   (i, j tangential)

    where a = N / (|T| r^2), b = (|T|^2 - N^2) / r^4, c = 2 N |T| / r^4 (None without ``hess``).
    """
    N = u[..., 0]
    T = u[..., 1:]
    rho = np.sqrt(np.sum(T * T, axis=-1))
    r2 = rho * rho + N * N
    th = np.arctan2(rho, N)
    tt = T / np.maximum(rho, 1e-300)[..., None]
    grad = np.empty_like(u)
    grad[..., 0] = -rho / r2
    grad[..., 1:] = (N / r2)[..., None] * tt
    if not hess:
        return th, grad, None
    r4 = r2 * r2
    a = N / np.maximum(rho, 1e-300) / r2
    b = (rho * rho - N * N) / r4
    c = 2.0 * N * rho / r4
    t1, t2 = tt[..., 0], tt[..., 1]
    t11, t12, t22 = t1 * t1, t1 * t2, t2 * t2
    H = np.empty((*u.shape, 3), dtype=u.dtype)
    H[..., 0, 0] = c
    H[..., 0, 1] = H[..., 1, 0] = b * t1
    H[..., 0, 2] = H[..., 2, 0] = b * t2
    H[..., 1, 1] = a * (1.0 - t11) - c * t11
    H[..., 2, 2] = a * (1.0 - t22) - c * t22
    H[..., 1, 2] = H[..., 2, 1] = a * -t12 - c * t12
    return th, grad, H


def _tau(t, phi, mu, P, angle):
    """tau_i(t), tau_i'(t), tau_i''(t) with saturation, (M, k)."""
    tt = t[:, None]
    sat = tt >= P
    frac = np.minimum(tt / P, 1.0)
    if angle:
        tau = phi * frac
        d1 = phi / P + 0.0 * tt
        d2 = np.zeros_like(tau)
    else:
        x = mu * frac
        tau = np.arctan(x)
        d1 = (mu / P) / (1.0 + x * x)
        d2 = -2.0 * (mu / P) ** 2 * x / (1.0 + x * x) ** 2
    return tau, np.where(sat, 0.0, d1), np.where(sat, 0.0, d2)


class _KKT(NamedTuple):
    """Per-stance data of :func:`_polish`'s KKT system (scaled units, local frames; the cap row
    excluded from G, b) and its active set."""

    B: np.ndarray  # (M, k, 6, 3)
    w: np.ndarray  # (M, 6)
    G: np.ndarray  # (M, k, m, 3)
    b: np.ndarray  # (M, k, m)
    phi: np.ndarray  # (M, k)
    mu: np.ndarray
    P: np.ndarray
    zero: np.ndarray  # (M, k) unloaded contacts
    loaded_f: np.ndarray  # (M, k) loaded friction contacts
    loaded_c: np.ndarray  # (M, k) loaded cables
    cone: np.ndarray  # (M, k) active cones
    rows: np.ndarray  # (M, k, m) active limit rows

    def take(self, idx) -> _KKT:
        return _KKT(*(a[idx] for a in self))


_EYE3 = np.eye(3)
_CABLE_U = np.diag([0.0, 1.0, 1.0])


def _kkt_system(c: _KKT, x, angle, jac=True):
    """Residual R (M, n) of the KKT system of :func:`_polish` at x = (u, t, y, lambda, zeta)
    and (``jac``) its Jacobian (M, n, n) with the damping :data:`POLISH_REG` of the friction
    contacts' force block (else None)."""
    M, k = c.mu.shape
    m = c.G.shape[2]
    n = x.shape[1]
    iu, it_, iy, il, iz = 0, 3 * k, 3 * k + 1, 3 * k + 7, 3 * k + 7 + k
    uu = x[:, iu:it_].reshape(M, k, 3)
    tt = x[:, it_]
    yy = x[:, iy:il]
    ll = x[:, il:iz]
    zz = x[:, iz:].reshape(M, k, m)
    zero, loaded_f, loaded_c, cone, rows = c.zero, c.loaded_f, c.loaded_c, c.cone, c.rows
    th, gr, H = _theta_grad_hess(uu, jac)
    tau, t1, t2 = _tau(tt, c.phi, c.mu, c.P, angle)
    R = np.empty((M, n))
    # equilibrium rows 0..5
    R[:, :6] = np.einsum("nkra,nka->nr", c.B, uu) + c.w
    vv = np.einsum("nkra,nr->nka", c.B, yy) + np.einsum("nkma,nkm->nka", c.G, zz)
    # contact rows: unloaded u_i = 0; loaded friction: stationarity; loaded cable: v_N = 0, T = 0
    stat = vv + ll[..., None] * gr
    Ri = np.where(zero[..., None], uu, stat)
    cab_r = uu.copy()
    cab_r[..., 0] = vv[..., 0]
    Ri = np.where(loaded_c[..., None], cab_r, Ri)
    R[:, 6 : 6 + 3 * k] = Ri.reshape(M, 3 * k)
    # cone rows
    rc = 6 + 3 * k
    R[:, rc : rc + k] = np.where(cone, th - tau, ll)
    # limit rows
    rl = rc + k
    lim_res = np.einsum("nkma,nka->nkm", c.G, uu) - c.b
    R[:, rl : rl + k * m] = np.where(rows, lim_res, zz).reshape(M, -1)
    rt = rl + k * m
    R[:, rt] = np.sum(ll * t1, axis=-1) - 1.0
    if not jac:
        return R, None
    J = np.zeros((M, n, n))
    fi3 = loaded_f[..., None, None]
    # force blocks: lambda_i H_i + reg I (friction), I (unloaded), diag(0, 1, 1) (cable)
    blk_u = np.where(fi3, ll[..., None, None] * H, 0.0)
    blk_u = np.where(zero[..., None, None], _EYE3, blk_u)
    blk_u = np.where(loaded_c[..., None, None], _CABLE_U, blk_u)
    blk_u = blk_u + np.where(fi3, POLISH_REG * _EYE3, 0.0)
    # y columns: B_i^T (friction), its normal row (cable)
    Bt = np.swapaxes(c.B, -1, -2)  # (M, k, 3, 6)
    by = np.where(fi3, Bt, 0.0)
    by[..., 0, :] = np.where((loaded_f | loaded_c)[..., None], Bt[..., 0, :], 0.0)
    Gt = np.swapaxes(c.G, -1, -2)  # (M, k, 3, m)
    gz = np.where(fi3, Gt, 0.0)
    gz[..., 0, :] = np.where((loaded_f | loaded_c)[..., None], Gt[..., 0, :], 0.0)
    grf = np.where(loaded_f[..., None], gr, 0.0)
    cone_g = np.where(cone[..., None], gr, 0.0)
    cone_t = np.where(cone, -t1, 0.0)
    cone_l = np.where(cone, 0.0, 1.0)
    grows = np.where(rows[..., None], c.G, 0.0)
    lim_l = np.where(rows, 0.0, 1.0)
    t_row = np.sum(ll * t2, axis=-1)
    # every block into its place with one scatter (the entries are disjoint, see _kkt_layout)
    vals = np.concatenate(
        [
            a.reshape(M, -1)
            for a in (blk_u, by, grf, gz, c.B, cone_g, cone_t, cone_l, grows, lim_l, t_row, t1)
        ],
        axis=1,
    )
    J.reshape(M, n * n)[:, _kkt_layout(k, m)] = vals
    return R, J


@functools.lru_cache(maxsize=64)
def _kkt_layout(k: int, m: int) -> np.ndarray:
    """Flat positions (row n + column) in the (n, n) Jacobian of :func:`_kkt_system` of the
    blocks, in the order and C layout of its ``vals``: contact rows 6 + 3i + a against the
    forces (lambda_i H_i, (k, 3, 3)), y ((k, 3, 6)), lambda_i ((k, 3)) and zeta_i ((k, 3, m));
    equilibrium rows r against the forces (B, (k, 6, 3)); cone rows against the forces
    ((k, 3)), t ((k,)) and lambda_i ((k,)); limit rows against the forces ((k, m, 3)) and
    zeta ((k, m)); the last row against t (scalar) and lambda ((k,))."""
    n = 4 * k + 7 + k * m
    it_, iy, il, iz = 3 * k, 3 * k + 1, 3 * k + 7, 3 * k + 7 + k
    rc, rl = 6 + 3 * k, 6 + 4 * k
    rt = rl + k * m
    i = np.arange(k)
    a3 = np.arange(3)
    r6 = np.arange(6)
    j = np.arange(m)
    crow = (6 + 3 * i)[:, None] + a3[None, :]  # (k, 3)
    ucol = (3 * i)[:, None] + a3[None, :]  # (k, 3)
    zcol = (iz + m * i)[:, None] + j[None, :]  # (k, m)
    lrow = (rl + m * i)[:, None] + j[None, :]  # (k, m)
    parts = [
        (crow[:, :, None], ucol[:, None, :]),
        (crow[:, :, None], (iy + r6)[None, None, :]),
        (crow, (il + i)[:, None]),
        (crow[:, :, None], zcol[:, None, :]),
        (r6[None, :, None], ucol[:, None, :]),
        ((rc + i)[:, None], ucol),
        (rc + i, np.full(k, it_)),
        (rc + i, il + i),
        (lrow[:, :, None], ucol[:, None, :]),
        (lrow, zcol),
        (np.array([rt]), np.array([it_])),
        (np.full(k, rt), il + i),
    ]
    flat = [np.broadcast_arrays(r, col) for r, col in parts]
    return np.concatenate([(r * n + col).ravel() for r, col in flat])


def _polish(g: _Geometry, u, t, y, zeta, cone, zero, rows, angle, max_iter=12):
    """Newton on the KKT system with the active set (cone: active cones, zero: unloaded contacts,
    rows: active limit rows; the cap row excluded) from (u, t, y, zeta) (scaled units):

        sum_i B_i u_i + w = 0,
        B_i^T y + G_i^T zeta_i + lambda_i grad theta_i = 0   (loaded friction contact)
        u_i = 0 (unloaded), T_i = 0 and (B_i^T y + G_i^T zeta_i)_N = 0 (loaded cable),
        theta_i - tau_i(t) = 0 (active cone) else lambda_i = 0,
        G_ij u_i - b_ij = 0 (active row) else zeta_ij = 0,
        sum_i lambda_i tau_i'(t) = 1,

    a square system of 4k + 7 + k m unknowns per stance (:func:`_kkt_system`); a damping of the
    force block in the Jacobian (:data:`POLISH_REG`) regularises a non-unique optimum. Each
    stance leaves the iteration once its residual is below 1e-13 (the others go on alone), and
    the halving line search (at most 8 halvings, the residual's max norm must decrease) runs on
    the stances whose full step does not decrease it. Returns converged (M,), u, t, y, lambda,
    zeta."""
    M, k = g.mu.shape
    G = g.G[..., :-1, :]
    b = g.b[..., :-1]
    m = G.shape[2]
    friction = g.friction
    cab = ~friction
    loaded_f = friction & ~zero
    loaded_c = cab & ~zero
    cone = cone & loaded_f
    rows = rows & ~zero[..., None]
    iu, it_, iy, il, iz = 0, 3 * k, 3 * k + 1, 3 * k + 7, 3 * k + 7 + k
    # starting multipliers: lambda_i = |v_i| |u_i| on the active cones, scaled to sum tau' = 1
    v = np.einsum("nkra,nr->nka", g.B, y) + np.einsum("nkma,nkm->nka", G, zeta)
    lam = np.where(cone, np.linalg.norm(v, axis=-1) * np.linalg.norm(u, axis=-1), 0.0)
    _tau0, d1, _d2 = _tau(t, g.phi, g.mu, g.P, angle)
    scale = np.sum(lam * d1, axis=-1)
    ok_scale = scale > 0
    scale = np.where(ok_scale, scale, 1.0)
    lam = lam / scale[:, None]
    y = y / scale[:, None]
    zeta = np.where(rows, zeta, 0.0) / scale[:, None, None]
    u = np.where(zero[..., None], 0.0, u)
    u = np.where(loaded_c[..., None], u * _E0, u)
    x = np.concatenate([u.reshape(M, -1), t[:, None], y, lam, zeta.reshape(M, -1)], axis=-1)
    ctx = _KKT(g.B, g.w, G, b, g.phi, g.mu, g.P, zero, loaded_f, loaded_c, cone, rows)
    # the working set (stances not yet converged), its data taken again only when it shrinks
    idx = np.arange(M)
    c_w, x_w = ctx, x
    stalls = np.zeros(M, dtype=int)
    for _it in range(max_iter):
        R, J = _kkt_system(c_w, x_w, angle)
        e = np.max(np.abs(R), axis=-1)
        done = e <= 1e-13
        if done.any():
            x[idx[done]] = x_w[done]
            keep = ~done
            idx, x_w, stalls = idx[keep], x_w[keep], stalls[keep]
            if idx.size == 0:
                break
            c_w, R, J, e = c_w.take(keep), R[keep], J[keep], e[keep]
        step = -_safe_solve(J, R)
        step = np.where(np.isfinite(step), step, 0.0)
        # damped: the first of alpha = 1, 1/2, .., 1/128 that decreases the residual (else
        # 1/256); the full step for every stance at once, the halvings for the stances it did not
        # decrease, all seven at once
        alpha = np.ones(idx.size)
        Rt, _ = _kkt_system(c_w, x_w + alpha[:, None] * step, angle, jac=False)
        ws = np.nonzero(~(np.max(np.abs(Rt), axis=-1) < e))[0]
        if ws.size:
            halves = 0.5 ** np.arange(1, 8)
            xt = x_w[ws][None] + halves[:, None, None] * step[ws][None]
            Rt, _ = _kkt_system(
                c_w.take(np.tile(ws, 7)), xt.reshape(-1, xt.shape[-1]), angle, False
            )
            better = (np.max(np.abs(Rt), axis=-1) < np.tile(e[ws], 7)).reshape(7, ws.size)
            some = better.any(axis=0)
            alpha[ws] = np.where(some, halves[np.argmax(better, axis=0)], 0.5**8)
            stalls[ws[~some]] += 1
        x_w = x_w + alpha[:, None] * step
        # a stance whose residual did not decrease along its step POLISH_STALLS times is
        # given up (its active set is wrong: the next guess or the bracket decides it)
        quit_ = stalls >= POLISH_STALLS
        if quit_.any():
            x[idx[quit_]] = x_w[quit_]
            keep = ~quit_
            idx, x_w, stalls, c_w = idx[keep], x_w[keep], stalls[keep], c_w.take(keep)
            if idx.size == 0:
                break
    x[idx] = x_w
    R, _ = _kkt_system(ctx, x, angle, jac=False)
    converged = np.max(np.abs(R), axis=-1) <= 1e-12
    converged &= ok_scale & np.all(np.isfinite(x), axis=-1)
    return (
        converged,
        x[:, iu:it_].reshape(M, k, 3),
        x[:, it_],
        x[:, iy:il],
        x[:, il:iz],
        x[:, iz:].reshape(M, k, m),
    )


def feasible_at(
    positions,
    normals,
    mu,
    priorities,
    force,
    moment,
    scale,
    opening: str = "angle",
    limit_matrices=None,
    limit_bounds=None,
    tol: float = 1e-9,
    max_iter: int = 30,
) -> np.ndarray:
    """Whether each stance has a solution with every cone opened to ``scale`` (N,) (Eq. 15 with
    saturation): one phase-one solve per stance (module docstring, step 3). Returns (N,) int:
    1 (feasible: a point with delta* >= 0, forces inside the cones at ``scale``), 0 (infeasible:
    delta* < 0 with a positive Farkas margin), -1 (undecided: the solver did not settle the
    sign, e.g. ``scale`` within round-off of s*)."""
    opening = check_opening(opening)
    angle = opening == "angle"
    geo, _c, _l, _ld, _m = _setup(
        positions, normals, mu, priorities, force, moment, limit_matrices, limit_bounds
    )
    k = geo.mu.shape[1]
    t = np.broadcast_to(np.asarray(scale, dtype=float), geo.mu.shape[:1]).copy()
    c0 = np.where(geo.friction, _opening(t, geo.phi, geo.mu, geo.P, angle)[0], 1.0)
    with np.errstate(all="ignore"):
        pt = _start(geo, t, c0)
        p, conv, _it = _inner(geo, t, pt, angle, tol, max_iter, c0 / k)
    out = np.full(t.shape, -1, dtype=int)
    out[conv & (p.delta >= 0)] = 1
    if np.any(conv & (p.delta < 0)):
        no = conv & (p.delta < 0)
        L = _farkas(geo.take(no), p.y[no], p.zeta[no], angle, strict=True)
        rows = np.nonzero(no)[0]
        proven = t[no] * (1 - 1e-12) <= L
        out[rows[proven]] = 0
    return out
