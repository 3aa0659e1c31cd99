"""The optimum of ONE stance of a few friction contacts (4 .. :data:`MAX_CONTACTS`, no cables, no
force limits) from its three-contact sub-stances, in plain Python floats:
:func:`solve_dual_scalar`.

The dual max-min (:mod:`forcedist.bounds`): for a dual wrench y (6,) with y . w >= 0 the
opening scale at which every v_i = A_i^T y = y_F + y_M x r_i still lies in the dual of cone i,

    L(y) = min_i tau_i(y),   tau_i(y) = P_i room_i(y) / phi_i   (angle, Eq. 15)
                                     or P_i tan(room_i(y)) / mu_i  (friction),
    room_i(y) = pi/2 - angle(v_i, n_i)   (tau_i = +inf where room_i >= phi_i: a saturated cone),

is a lower bound on s*, and s* = max_y L(y) (strong conic duality). At the optimum a few
contacts are active (tau_i(y*) = s*, F_i != 0 on the boundary ray of cone i at s* orthogonal to
v_i) and the others are unloaded. Any three-contact sub-stance S has s*_S >= s* (fewer contacts
can only need more opening) and its dual wrench y_S (the three-contact kernel's, exact and
certified, :func:`forcedist.exact_scalar.solve_scalar`) proves s* >= L(y_S) over all k
contacts. The sub-stances are solved likeliest first (those keeping the contacts that carry
the most load in the minimum-norm equilibrium forces, :func:`_sub_stance_order`), so that step 1
usually stops at the first or second. So:

1. **A sub-stance that proves the optimum**: if L(y_S) >= s*_S over all k contacts, the
   sub-stance's forces (the others unloaded) are optimal: s* = s*_S with a ``"kkt"`` certificate
   (y_S, the sub-stance's cone multipliers, zeros elsewhere). An infeasible sub-stance whose
   separating wrench also separates the load from the other contacts' real cones (L = +inf,
   strict) proves the stance infeasible (``"separating_wrench"``).
2. **Otherwise an active-set Newton** from the best sub-stances (smallest s*_S first, up to
   :data:`START_TRIES` of them): the working set
   W = S plus the contact whose dual cone y_S violates most, the square (7 + |W|)-system in
   (y, t, N_W)::

       sum_{i in W} N_i A_i d_i(y) + w = 0           (6 rows; y . w = 0 follows)
       room_i(y) = rho_i(t),   i in W                (rho_i(t) = tau_i^{-1}: the opening angle)
       |y| = 1

   with d_i(y) the unit ray of cone i orthogonal to v_i in the plane of (v_i, n_i)
   (F_i = N_i d_i), solved by Newton (exact Jacobian: d d_i / d v = e d^T / |v| -
   (v_n / (|v| q)) p p^T, e = -v / |v|, p = n x t_hat, q = |v_t|). A negative N_i drops contact
   i, a violated inactive cone adds its contact (up to 5 active, the generic maximum), each
   change restarts Newton from the last point.
3. **Every sub-stance infeasible, none separating every contact**: the nearest point of the
   real cones' wrench cone to -w (the stance is infeasible iff it is not -w itself), by the same
   Newton with t replaced by the distance: ``sum N_i A_i d_i(y) + w = t y``,
   room_i(y) = phi_i (i in W), |y| = 1 (then y . w = t > 0 and y separates), from a sub-stance's
   separating wrench (up to :data:`START_TRIES` of them) with W = its contacts plus the one
   whose real dual cone it violates most;
   the first iterate that passes the strict separating test over all contacts is the answer.

Everything is checked in the problem's units before it is returned (the closed-form tests of
:func:`forcedist.exact.verify_certificate`, by :mod:`forcedist.scaled_stance`'s checks:
equilibrium to 1e-10 of the load, U(f) = s*, the non-strict Farkas bound L(y) >= s* - 5e-8
max(1, s*), or the strict separating test); what is not certified returns None and the caller's
interior point kernels take it. Three-contact sub-stances cost ~70 us each, so the kernel pays
off for few contacts only (:data:`MAX_CONTACTS`). Frames and units as in
:mod:`forcedist.scaled_stance` (scaled units, contact frames (n, e1, e2) inside the Newton).
"""

from __future__ import annotations

import logging
import math
from itertools import combinations
from typing import NamedTuple

import numpy as np

from forcedist.dense_lu import lu_factor, lu_solve
from forcedist.exact_scalar import solve_scalar
from forcedist.opening import check_opening
from forcedist.problem import ContactProblem
from forcedist.result import ForceDistribution
from forcedist.scaled_stance import (
    balances,
    certified_optimum,
    kkt_result,
    scale_stance,
    separating_result,
    upper_bound_scalar,
    wrench_in_problem_units,
    wrench_in_scaled_units,
)

__all__ = ["MAX_CONTACTS", "MIN_CONTACTS", "solve_dual_scalar"]

log = logging.getLogger(__name__)

#: The contact counts this kernel takes (others return None). Measured on the hard family
#: (benchmarks/bench_dual_scalar.py, interleaved): the C(k, 3) sub-stances cost ~30 us
#: (infeasible) to ~120 us (feasible) each; 7 contacts (35 of them) were no faster than the
#: interior point kernel.
MIN_CONTACTS = 4
MAX_CONTACTS = 6
#: Largest working set of the active-set Newton (a generic optimum has at most 5 active
#: contacts: 4 dimensions of y on the sphere in y . w = 0, plus t).
MAX_ACTIVE = 5
#: A Newton residual (scaled units: forces and radians) that no step decreases any more counts
#: as converged below this (the certificate's checks follow, in the problem's units).
ROUND_OFF = 1e-11
#: Newton iterations per working set.
NEWTON_ITER = 12
#: Sub-stances (smallest s*_S first) the active-set Newton starts from before it gives up.
START_TRIES = 3
_INF = math.inf
_HALF_PI = 0.5 * math.pi


def solve_dual_scalar(problem: ContactProblem, opening: str = "angle") -> ForceDistribution | None:
    """s*, forces and certificate of one stance (module docstring), or None where the kernel
    leaves it to the caller.

    Args:
        problem: :data:`MIN_CONTACTS` .. :data:`MAX_CONTACTS` contacts, every mu_i > 0, no
            ``max_force`` and no linear limits (else None).
        opening: ``"angle"`` (Eq. 15) or ``"friction"``.

    Returns:
        A certified :class:`~forcedist.result.ForceDistribution` (``extras["solver"] =
        "interior"`` (the dispatcher's stage), ``extras["kernel"] = "dual"``,
        ``extras["certified"] = True``; certificate ``"kkt"`` or ``"separating_wrench"``), or
        None.
    """
    opening = check_opening(opening)
    k = problem.num_contacts
    if not MIN_CONTACTS <= k <= MAX_CONTACTS or problem.has_limits:
        return None
    mu = problem.mu.tolist()
    if min(mu) <= 0.0:
        return None
    pos = problem.positions.tolist()
    nrm = problem.normals.tolist()
    P = problem.priorities.tolist()
    force = problem.force.tolist()
    moment = problem.moment.tolist()
    ctx = _Bound(pos, nrm, [math.atan(a) for a in mu], mu, P, force + moment, opening == "angle")
    feasible, separating = [], []
    for tri in _sub_stance_order(pos, force, moment):
        sol = solve_scalar(
            [pos[i] for i in tri],
            [nrm[i] for i in tri],
            [mu[i] for i in tri],
            [P[i] for i in tri],
            force,
            moment,
            opening,
        )
        if not sol.certified:
            continue
        if sol.kind == "separating":
            y = list(sol.dual_wrench)
            if _bound(ctx, y, strict=True) == _INF:
                return _separated(problem, y, opening)
            separating.append((tri, y))
            continue
        if sol.kind != "kkt":
            continue  # s* = 0 of a sub-stance: solve_exact's s* = 0 test covers the stance
        s = sol.opening_scale
        y = list(sol.dual_wrench)
        lower = _bound(ctx, y, strict=False)
        if lower >= s - 5e-8 * max(1.0, s):
            result = _from_sub_stance(problem, tri, sol, lower, opening)
            if result is not None:
                return result
        feasible.append((s, tri, sol))
    feasible.sort(key=lambda c: c[0])
    for best in feasible[:START_TRIES]:
        result = _grow(problem, opening, best)
        if result is not None:
            return result
    if feasible:
        return None
    # every sub-stance infeasible and none separates every contact: the nearest-point Newton
    for tri, y in separating[:START_TRIES]:
        result = _separate(problem, opening, tri, y)
        if result is not None:
            return result
    return None


def _sub_stance_order(pos, force, moment) -> list[tuple[int, int, int]]:
    """The three-contact sub-stances, the likeliest to prove the optimum first: by decreasing
    sum of :func:`_min_norm_loads` (the contacts carrying the most load are kept), else (the
    contacts collinear) in lexicographic order. On the hard family this cuts the sub-stances
    solved before a certificate from 2.2 to 1.4 at k = 4 and from 7.6 to 3.6 at k = 6 (the
    kernel stops at the first that proves the optimum or infeasibility)."""
    triples = list(combinations(range(len(pos)), 3))
    load = _min_norm_loads(pos, force, moment)
    if load is not None:
        triples.sort(key=lambda t: -(load[t[0]] + load[t[1]] + load[t[2]]))
    return triples


def _min_norm_loads(pos, force, moment) -> list[float] | None:
    """|F_i| of the minimum-norm equilibrium forces (the least-squares solution of
    sum_i F_i = -F_O, sum_i r_i x F_i = -M_O, no cones), or None for collinear contacts.

    About the centroid c (r_i' = r_i - c, M' = M_O - c x F_O) the normal matrix
    sum_i A_i A_i^T of A_i = [I; [r_i']x] is block diagonal, diag(k I, Q) with
    Q = sum_i (|r_i'|^2 I - r_i' r_i'^T), so F_i = -F_O / k + r_i' x (Q^{-1} M')."""
    k = len(pos)
    c = [sum(r[a] for r in pos) / k for a in range(3)]
    rel = [(r[0] - c[0], r[1] - c[1], r[2] - c[2]) for r in pos]
    q = [[0.0] * 3 for _ in range(3)]
    for r in rel:
        rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
        for a in range(3):
            qa = q[a]
            for b in range(3):
                qa[b] -= r[a] * r[b]
            qa[a] += rr
    m = (
        moment[0] - (c[1] * force[2] - c[2] * force[1]),
        moment[1] - (c[2] * force[0] - c[0] * force[2]),
        moment[2] - (c[0] * force[1] - c[1] * force[0]),
    )
    (a, b, d), (_, e, f), (_, _, g) = q  # Q is symmetric
    adj = [
        [e * g - f * f, d * f - b * g, b * f - d * e],
        [d * f - b * g, a * g - d * d, b * d - a * f],
        [b * f - d * e, b * d - a * f, a * e - b * b],
    ]
    det = a * adj[0][0] + b * adj[1][0] + d * adj[2][0]
    if not abs(det) > 1e-9 * (a + e + g) ** 3:
        return None
    y = [(adj[i][0] * m[0] + adj[i][1] * m[1] + adj[i][2] * m[2]) / det for i in range(3)]
    loads = []
    for r in rel:
        f0 = -force[0] / k + (r[1] * y[2] - r[2] * y[1])
        f1 = -force[1] / k + (r[2] * y[0] - r[0] * y[2])
        f2 = -force[2] / k + (r[0] * y[1] - r[1] * y[0])
        loads.append(math.sqrt(f0 * f0 + f1 * f1 + f2 * f2))
    return loads if all(math.isfinite(x) for x in loads) else None


class _Bound(NamedTuple):
    """What the Farkas bound of a stance without limits needs, as Python floats (problem
    units): positions, unit normals, phi_i = atan(mu_i), mu, priorities, the wrench (6,)."""

    pos: list
    nrm: list
    phi: list
    mu: list
    P: list
    wrench: list
    angle: bool


def _bound(ctx: _Bound, y, strict: bool) -> float:
    """L(y) of :func:`forcedist.bounds.lower_bound` for a stance without limits (no cap or
    limit multipliers): the same tests and tolerances as
    :func:`forcedist.scaled_stance.lower_bound_scalar`, with the stance's lists made once."""
    wr = ctx.wrench
    margin = sum(a * b for a, b in zip(y, wr, strict=True))
    yn = math.sqrt(sum(a * a for a in y))
    if strict and not margin > 0.0:
        return -_INF
    if not strict and margin < -1e-9 * yn * math.sqrt(sum(a * a for a in wr)):
        return -_INF
    y0, y1, y2, y3, y4, y5 = y
    floor = 1e-14 * max(1.0, yn)
    L = _INF
    for r, n, phi, mu, P in zip(ctx.pos, ctx.nrm, ctx.phi, ctx.mu, ctx.P, strict=True):
        v0 = y0 + y4 * r[2] - y5 * r[1]
        v1 = y1 + y5 * r[0] - y3 * r[2]
        v2 = y2 + y3 * r[1] - y4 * r[0]
        vn = v0 * n[0] + v1 * n[1] + v2 * n[2]
        t0, t1, t2 = v0 - vn * n[0], v1 - vn * n[1], v2 - vn * n[2]
        vt = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
        if math.sqrt(v0 * v0 + v1 * v1 + v2 * v2) <= floor:
            continue
        room = _HALF_PI - math.atan2(vt, vn)
        if room < -1e-15:
            return -_INF
        if phi == 0.0 or room >= phi * (1.0 - 1e-12):
            continue
        rr = max(room, 0.0)
        L = min(L, P * rr / phi if ctx.angle else P * math.tan(rr) / mu)
    return L


def _separated(problem: ContactProblem, y, opening) -> ForceDistribution:
    """The ``"separating_wrench"`` answer of a wrench checked by the strict Farkas test."""
    k = problem.num_contacts
    return separating_result(problem, y, [0.0] * k, [None] * k, opening, kernel="dual")


def _from_sub_stance(problem, tri, sol, lower, opening) -> ForceDistribution | None:
    """Step 1 of the module docstring: the sub-stance's forces with the others unloaded, its
    dual wrench proving L(y) >= s* over all contacts; checked (equilibrium, U(f) = s*) in the
    problem's units."""
    k = problem.num_contacts
    forces = [[0.0, 0.0, 0.0] for _ in range(k)]
    lam = [0.0] * k
    for j, i in enumerate(tri):
        forces[i] = list(sol.forces[j])
        lam[i] = sol.cone_multipliers[j]
    if not balances(problem, forces):
        return None
    s_star = upper_bound_scalar(problem, forces, opening)
    if not math.isfinite(s_star) or not lower >= s_star - 5e-8 * max(1.0, s_star):
        return None
    F, y = np.array(forces), list(sol.dual_wrench)
    caps, limits = [0.0] * k, [None] * k
    return kkt_result(problem, F, y, lam, caps, limits, s_star, lower, opening, kernel="dual")


# -- the active-set Newton (scaled units, contact frames) ---------------------------------------


def _rho(st, i, t):
    """The opening angle rho_i(t) of cone i (Eq. 15 with saturation) and d rho_i / dt."""
    P = st.P[i]
    if t >= P:
        return st.phi[i], 0.0
    if st.angle:
        return st.phi[i] * t / P, st.phi[i] / P
    c = st.mu[i] * t / P
    return math.atan(c), st.mu[i] / P / (1.0 + c * c)


def _v(Bi, y):
    """v_i = B_i^T y in contact i's frame (normal, e1, e2)."""
    a0 = a1 = a2 = 0.0
    for r in range(6):
        yr = y[r]
        row = Bi[r]
        a0 += row[0] * yr
        a1 += row[1] * yr
        a2 += row[2] * yr
    return a0, a1, a2


def _newton(st, y, t, W, N, max_iter=None, tol=1e-13, separate=None):
    """Newton on the square system of the module docstring for the working set W from
    (y, t, N_W), backtracking on the residual with 0 < t <= t_max. Returns (y, t, N,
    converged).

    ``separate`` (a callable of y returning True when y is a separating wrench): the system of
    the nearest point of the real cones' wrench cone to -w instead, ``sum N_i A_i d_i(y) + w =
    t y`` (t = y . w > 0 the distance), room_i(y) = phi_i, |y| = 1; it stops at the first
    iterate that ``separate`` accepts (converged = True) and ignores the tolerance."""
    a = len(W)
    n = 7 + a
    w = st.w
    for _it in range(NEWTON_ITER if max_iter is None else max_iter):
        if separate is not None and separate(y):
            return y, t, N, True
        K = [[0.0] * n for _ in range(n)]
        rhs = [0.0] * n
        res = list(w)
        worst = 0.0
        for j, i in enumerate(W):
            Bi = st.B[i]
            vn, v1, v2 = _v(Bi, y)
            q = math.sqrt(v1 * v1 + v2 * v2)
            rr = math.sqrt(vn * vn + q * q)
            if q <= 1e-300 or rr <= 1e-300:
                return y, t, N, False
            t1, t2 = v1 / q, v2 / q
            d0, d1, d2 = q / rr, -vn / rr * t1, -vn / rr * t2
            e0, e1, e2 = -vn / rr, -q / rr * t1, -q / rr * t2
            room = math.atan2(vn, q)
            rho, drho = _rho(st, i, t) if separate is None else (st.phi[i], 0.0)
            Nj = N[j]
            col, row = 7 + j, 6 + j
            bd, be, bp = [0.0] * 6, [0.0] * 6, [0.0] * 6
            for r in range(6):
                br = Bi[r]
                b = br[0] * d0 + br[1] * d1 + br[2] * d2
                bd[r] = b
                be[r] = br[0] * e0 + br[1] * e1 + br[2] * e2
                bp[r] = br[2] * t1 - br[1] * t2
                res[r] += Nj * b
                K[r][col] = b
                K[row][r] = b
            if Nj != 0.0:
                ce = Nj / rr
                cp = -vn / (rr * q) * Nj
                for r in range(6):
                    Kr = K[r]
                    er = ce * be[r]
                    pr = cp * bp[r]
                    for c in range(6):
                        Kr[c] += er * bd[c] + pr * bp[c]
            K[row][6] = -rr * drho
            rhs[row] = -rr * (room - rho)
            worst = max(worst, abs(room - rho))
        for r in range(6):
            K[n - 1][r] = y[r]
            rhs[r] = -w[r]  # the N columns carry N itself; the y block uses the current N
            if separate is not None:
                # - t y: the t column carries t itself, the y block gets - t I
                res[r] -= t * y[r]
                K[r][6] = -y[r]
                K[r][r] -= t
        worst = max(worst, max(abs(c) for c in res))
        if worst <= tol:
            return y, t, N, True if separate is None else separate(y)
        fac = lu_factor(K)
        if fac is None:
            return y, t, N, False
        x = lu_solve(fac, rhs)
        # backtracking on the residual (a full step far from the root may overshoot)
        alpha = 1.0
        for _half in range(8):
            yn = [y[r] + alpha * x[r] for r in range(6)]
            size = math.sqrt(sum(c * c for c in yn))
            yn = [c / size for c in yn]
            tn = t + alpha * (x[6] if separate is None else x[6] - t)
            Nn = [N[j] + alpha * (x[7 + j] - N[j]) for j in range(a)]
            if 0.0 < tn <= (st.t_max if separate is None else _INF):
                rn = _residual(st, yn, tn, W, Nn, separate is not None)
                if rn <= (1.0 - 1e-4 * alpha) * worst:
                    break
            alpha *= 0.5
        else:
            # no decrease: at round-off (the caller's checks in the problem's units decide)
            return y, t, N, worst <= ROUND_OFF and separate is None
        y, t, N = yn, tn, Nn
    if separate is not None:
        return y, t, N, separate(y)
    return y, t, N, _residual(st, y, t, W, N) <= ROUND_OFF


def _residual(st, y, t, W, N, separate=False) -> float:
    """max |residual| of the square system at (y, t, N_W) (``separate``: of the nearest-point
    system, t the distance)."""
    res = [st.w[r] - (t * y[r] if separate else 0.0) for r in range(6)]
    worst = 0.0
    for j, i in enumerate(W):
        Bi = st.B[i]
        vn, v1, v2 = _v(Bi, y)
        q = math.sqrt(v1 * v1 + v2 * v2)
        rr = math.sqrt(vn * vn + q * q)
        if q <= 1e-300 or rr <= 1e-300:
            return _INF
        d0, d1, d2 = q / rr, -vn / rr * v1 / q, -vn / rr * v2 / q
        Nj = N[j]
        for r in range(6):
            br = Bi[r]
            res[r] += Nj * (br[0] * d0 + br[1] * d1 + br[2] * d2)
        rho = st.phi[i] if separate else _rho(st, i, t)[0]
        worst = max(worst, abs(math.atan2(vn, q) - rho))
    return max(worst, max(abs(c) for c in res))


def _grow(problem, opening, best) -> ForceDistribution | None:
    """Step 2 of the module docstring from the best sub-stance (s*_S, S, its solution)."""
    s3, tri, sol = best
    st, units = scale_stance(problem, opening == "angle")
    load = units.load
    k = st.k
    # the sub-stance's dual wrench and forces in scaled units and contact frames
    y = wrench_in_scaled_units(sol.dual_wrench, units)
    N = {}
    for j, i in enumerate(tri):
        f = sol.forces[j]
        N[i] = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]) / load
    W = sorted(tri)
    t = s3
    for _round in range(2 * MAX_ACTIVE):
        gap, worst = 0.0, -1
        for i in range(k):
            if i in N:
                continue
            vn, v1, v2 = _v(st.B[i], y)
            g = math.atan2(vn, math.sqrt(v1 * v1 + v2 * v2)) - _rho(st, i, t)[0]
            if g < gap:
                gap, worst = g, i
        if worst < 0:
            return _certify(problem, st, units, y, t, W, [N[i] for i in W], opening)
        if len(W) >= MAX_ACTIVE:
            return None
        N[worst] = 0.0
        W = sorted([*W, worst])
        while True:
            y, t, Nw, ok = _newton(st, y, t, W, [N[i] for i in W])
            if not ok:
                log.debug("dual_scalar: Newton did not converge (%d contacts, W = %s)", k, W)
                return None
            N = dict(zip(W, Nw, strict=True))
            low = min(W, key=lambda i: N[i])
            if N[low] >= -1e-12 or len(W) <= 3:
                break
            del N[low]
            W.remove(low)
        if N[low] < -1e-12:
            return None
    return None


def _separate(problem, opening, tri, y_o) -> ForceDistribution | None:
    """Step 3 of the module docstring: from the separating wrench of the sub-stance ``tri``
    (in the problem's units), the nearest-point Newton on ``tri`` plus the contacts whose real
    dual cones it violates most (one at a time), stopped at the first wrench that passes the
    strict separating test over all contacts."""
    st, units = scale_stance(problem, opening == "angle")
    k = st.k
    mu = problem.mu.tolist()
    ctx = _Bound(
        problem.positions.tolist(),
        problem.normals.tolist(),
        [math.atan(a) for a in mu],
        mu,
        problem.priorities.tolist(),
        problem.wrench.tolist(),
        opening == "angle",
    )

    def separates(y):
        return _bound(ctx, wrench_in_problem_units(y, units), strict=True) == _INF

    y = wrench_in_scaled_units(y_o, units)
    W = sorted(tri)
    N = {i: 0.0 for i in W}
    for _round in range(MAX_ACTIVE - 3):
        gap, worst = 0.0, -1
        for i in range(k):
            if i not in N:
                vn, v1, v2 = _v(st.B[i], y)
                g = math.atan2(vn, math.sqrt(v1 * v1 + v2 * v2)) - st.phi[i]
                if g < gap:
                    gap, worst = g, i
        if worst < 0:
            break
        N[worst] = 0.0
        W = sorted([*W, worst])
        nu = max(sum(y[r] * st.w[r] for r in range(6)), 1e-12)
        y, _nu, Nw, ok = _newton(st, y, nu, W, [N[i] for i in W], separate=separates)
        if ok:
            return _separated(problem, wrench_in_problem_units(y, units), opening)
        N = dict(zip(W, Nw, strict=True))
    return None


def _certify(problem, st, units, y, t, W, N, opening) -> ForceDistribution | None:
    """Forces F_i = N_i d_i(y) of the working set, the KKT multipliers lambda_i = N_i |v_i|
    (normalised by sum_i lambda_i rho_i'(s*) = 1) and the dual wrench y, checked in the
    problem's units (:func:`forcedist.scaled_stance.certified_optimum`)."""
    k = st.k
    u = [[0.0, 0.0, 0.0] for _ in range(k)]
    lam = [0.0] * k
    total = 0.0
    for j, i in enumerate(W):
        vn, v1, v2 = _v(st.B[i], y)
        q = math.sqrt(v1 * v1 + v2 * v2)
        rr = math.sqrt(vn * vn + q * q)
        Nj = max(N[j], 0.0)
        u[i] = [Nj * q / rr, -Nj * vn / rr * v1 / q, -Nj * vn / rr * v2 / q]
        lam[i] = Nj * rr
        total += lam[i] * _rho(st, i, t)[1]
    if total > 0.0:
        lam = [a / total for a in lam]
    zeta = [[0.0] * st.m for _ in range(k)]
    return certified_optimum(problem, st, units, u, y, lam, zeta, opening, kernel="dual")
