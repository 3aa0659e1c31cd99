"""The opening problem of ONE stance of k >= 4 contacts in plain Python floats:
:func:`solve_interior_scalar`.

The same formulation and algorithm as :mod:`forcedist.interior` (its module docstring has the
derivation), written for a single stance with the ``math`` module, lists and hand-unrolled 3 x 3
/ 7 x 7 algebra, so that an interior point iteration of a 4-contact stance costs ~0.1 ms instead
of the ~1 ms that numpy's per-call overhead costs on arrays of one stance. The problem (Section
4.1 with the cones opened exactly, :mod:`forcedist.general`)::

    s* = min t   s.t.   sum_i A_i F_i + w = 0,           A_i = [I; [r_i]x]   (6 rows)
                        theta_i(F_i) <= tau_i(t)          (friction contacts, Eq. 15)
                        F_i = N_i n_i, N_i >= 0           (mu_i = 0: cables)
                        G_i F_i <= b_i                    (``max_force`` as the row n_i^T,
                                                           linear limits)

with theta_i the angle of F_i from n_i (Eq. 13) and tau_i(t) = phi_i min(t, P_i) / P_i
(``"angle"``) or atan(mu_i min(t, P_i) / P_i) (``"friction"``), phi_i = atan(mu_i).

Frames and units. Inside the kernel every stance is in scaled units (positions about their mean
c over the spread ``length = max_i |r_i - c|``, forces over ``load = |F_O| + |M_c| / length``,
M_c = M_O - c x F_O) and every force in its contact frame (n_i, e1_i, e2_i), e1 x e2 = n:
u_i = (N_i, T_i1, T_i2) = R_i^T F_i, B_i = A_i R_i (6 x 3). The result is in the problem's
frame and units; forces are the environment's on the robot (n_i . F_i >= 0).

Method (as :func:`forcedist.interior.solve_interior` in its polish mode):

1. Phase one at a fixed t, the second-order cone program (SOCP)::

       delta*(t) = max delta   s.t.   sum_i B_i u_i + w = 0,
                                      (c_i(t) N_i - kappa_i delta, T_i) in Q^3   (c_i = tan tau_i)
                                      N_i - kappa_i delta >= 0, T_i = 0           (cables)
                                      G_i u_i + rho_i delta + s_i = b_i, s_i >= 0 (rho_i = |G_i|)

   (the last row of every contact the squeeze cap N_i <= :data:`SQUEEZE_CAP`, rho = 0), by
   Mehrotra's predictor-corrector with Nesterov-Todd scaling of every Q^3 block; the per-contact
   3 x 3 blocks ``H_i = D_i W_i^2 D_i + G_i^T diag(zeta_i / s_i) G_i`` (D_i = diag(c_i, 1, 1))
   are eliminated in closed form, leaving one 7 x 7 system in (dy, d delta) per iteration.
   delta*(t_max) < 0 with a dual y whose Farkas bound is +inf proves infeasibility (the conic
   Farkas lemma: v_i = A_i^T y + G_i^T zeta_i in the dual of every real cone and
   ``y . w - sum zeta . b > 0``): the separating wrench.
2. Newton's method on delta*(t) = 0 (``d delta*/dt = sum_i z_i0 c_i'(t) N_i``, the envelope
   theorem), safeguarded by the certified bracket [L(y), U(f)], warm-started, until the bracket
   or the Newton correction is :data:`forcedist.interior.POLISH_FROM` (relative) wide.
3. The KKT polish from the solved point nearest the root: Newton on the KKT system of
   ``min t`` on a guessed active set (:func:`forcedist.interior._polish` has the equations;
   4k + 7 + k m unknowns, one dense solve per step), the guesses of
   :data:`forcedist.interior.ZERO_RELS` in turn.

Certificates (the layout of :func:`forcedist.exact.solve_interior_one`, checked here in plain
floats in the problem's units by the closed-form tests of :func:`forcedist.exact.verify_certificate`
with tighter tolerances): ``"kkt"`` (forces in equilibrium to 1e-10 of the load scale, inside
every limit, U(f) = s*, multipliers lambda_i >= 0, and the non-strict Farkas bound of the dual
wrench L(y, z, zeta) >= s* - 5e-8 max(1, s*)), or ``"separating_wrench"`` (L = +inf). Stances
the kernel does not decide this way (a solve that does not converge, an unbounded squeeze, s*
~ 0, a degenerate optimum the polish declines, no friction contact, more than
:data:`MAX_CONTACTS` contacts) return None: the caller's numpy path takes them.
"""

from __future__ import annotations

import logging
import math
from typing import Any, NamedTuple

import numpy as np

from forcedist.interior import (
    BRACKET,
    COLD_BELOW,
    LATER_ITER,
    POLISH_FROM,
    POLISH_REG,
    SQUEEZE_CAP,
    ZERO_RELS,
)
from forcedist.opening import check_opening, intermediate_mu, margins_from_mu_star
from forcedist.problem import ContactProblem
from forcedist.result import ForceDistribution

__all__ = ["MAX_CONTACTS", "MIN_CONTACTS", "solve_interior_scalar"]

log = logging.getLogger(__name__)

#: The contact counts this kernel takes (the measured crossover with the numpy kernel, see the
#: README's forcedist section); other counts return None.
MIN_CONTACTS = 4
MAX_CONTACTS = 8
_INF = math.inf
_HALF_PI = 0.5 * math.pi
_BIG = 1e30


class _Stance(NamedTuple):
    """One stance in scaled units and contact frames (module docstring)."""

    k: int
    m: int  # rows per contact (user rows padded, then the squeeze cap row)
    B: list  # B[i][r] = (B_i)_{r, :} (6 rows of 3)
    R: list  # R[i] = (n, e1, e2), the columns of R_i
    G: list  # G[i][j] = row j of contact i in its frame (3,)
    b: list  # b[i][j]
    rho: list  # rho[i][j] = |G_ij| (0 for the cap row)
    w: list  # (6,)
    phi: list
    mu: list
    P: list
    fr: list  # friction contact (mu > 0)
    t_max: float
    angle: bool


class _Point(NamedTuple):
    """A primal-dual point of the phase-one SOCP (scaled units, contact frames)."""

    u: list  # k x 3
    delta: float
    y: list  # 6
    z: list  # k x 3
    s: list  # k x m
    zeta: list  # k x m


# -- small algebra -------------------------------------------------------------------------------


def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _mat3vec(M, v):
    return [
        M[0][0] * v[0] + M[0][1] * v[1] + M[0][2] * v[2],
        M[1][0] * v[0] + M[1][1] * v[1] + M[1][2] * v[2],
        M[2][0] * v[0] + M[2][1] * v[1] + M[2][2] * v[2],
    ]


def _bt(Bi, y):
    """B_i^T y (3,) of the 6 x 3 rows ``Bi``."""
    a0 = a1 = a2 = 0.0
    for r in range(6):
        yr = y[r]
        row = Bi[r]
        a0 += row[0] * yr
        a1 += row[1] * yr
        a2 += row[2] * yr
    return [a0, a1, a2]


def _bsum(B, us, out):
    """out += sum_i B_i u_i (6,)."""
    for Bi, ui in zip(B, us, strict=True):
        u0, u1, u2 = ui
        for r in range(6):
            row = Bi[r]
            out[r] += row[0] * u0 + row[1] * u1 + row[2] * u2
    return out


def _sym3_inv(H):
    """Inverse of a symmetric 3 x 3 matrix by the adjugate (nested lists)."""
    a, b, c = H[0]
    d, e, f = H[1][1], H[1][2], H[2][2]
    A = d * f - e * e
    Bc = c * e - b * f
    C = b * e - c * d
    D = a * f - c * c
    E = b * c - a * e
    F = a * d - b * b
    det = a * A + b * Bc + c * C
    if det == 0.0 or not math.isfinite(det):
        return None
    r = 1.0 / det
    return [[A * r, Bc * r, C * r], [Bc * r, D * r, E * r], [C * r, E * r, F * r]]


def _lu(K):
    """LU factors with partial pivoting of a small square matrix (list of rows, copied), or None
    where singular."""
    n = len(K)
    A = [row[:] for row in K]
    piv = list(range(n))
    for j in range(n):
        p = max(range(j, n), key=lambda r: abs(A[r][j]))
        if A[p][j] == 0.0 or not math.isfinite(A[p][j]):
            return None
        if p != j:
            A[j], A[p] = A[p], A[j]
            piv[j], piv[p] = piv[p], piv[j]
        Aj = A[j]
        inv = 1.0 / Aj[j]
        for r in range(j + 1, n):
            Ar = A[r]
            f = Ar[j] * inv
            if f != 0.0:
                Ar[j] = f
                for c in range(j + 1, n):
                    Ar[c] -= f * Aj[c]
            else:
                Ar[j] = 0.0
    return A, piv


def _lu_solve(fac, rhs):
    A, piv = fac
    n = len(A)
    x = [rhs[p] for p in piv]
    for i in range(n):
        Ai = A[i]
        acc = x[i]
        for j in range(i):
            acc -= Ai[j] * x[j]
        x[i] = acc
    for i in range(n - 1, -1, -1):
        Ai = A[i]
        acc = x[i]
        for j in range(i + 1, n):
            acc -= Ai[j] * x[j]
        x[i] = acc / Ai[i]
    return x


# -- second-order cone blocks (Q^3) --------------------------------------------------------------


def _nt(x, z):
    """Nesterov-Todd scaling of one Q^3 block (as ECOS): W (symmetric, W^2 x = z), W^-1 and
    lam = W x, with W = beta [[w0, w1^T], [w1, I + w1 w1^T / (1 + w0)]]."""
    xn = math.sqrt(max(x[0] * x[0] - x[1] * x[1] - x[2] * x[2], 1e-300))
    zn = math.sqrt(max(z[0] * z[0] - z[1] * z[1] - z[2] * z[2], 1e-300))
    xb0, xb1, xb2 = x[0] / xn, x[1] / xn, x[2] / xn
    zb0, zb1, zb2 = z[0] / zn, z[1] / zn, z[2] / zn
    gamma = math.sqrt(max(0.5 * (1.0 + xb0 * zb0 + xb1 * zb1 + xb2 * zb2), 1e-300))
    g2 = 2.0 * gamma
    w0 = (zb0 + xb0) / g2
    w1 = (zb1 - xb1) / g2
    w2 = (zb2 - xb2) / g2
    beta = math.sqrt(zn / xn)
    q = 1.0 / (1.0 + w0)
    a11 = 1.0 + w1 * w1 * q
    a12 = w1 * w2 * q
    a22 = 1.0 + w2 * w2 * q
    W = [[beta * w0, beta * w1, beta * w2], [beta * w1, beta * a11, beta * a12]]
    W.append([beta * w2, beta * a12, beta * a22])
    ib = 1.0 / beta
    Wi = [[ib * w0, -ib * w1, -ib * w2], [-ib * w1, ib * a11, ib * a12]]
    Wi.append([-ib * w2, ib * a12, ib * a22])
    return W, Wi, _mat3vec(W, x)


def _jordan(a, b):
    """a o b = (a . b, a0 b1 + b0 a1)."""
    return [
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2],
        a[0] * b[1] + b[0] * a[1],
        a[0] * b[2] + b[0] * a[2],
    ]


def _arrow_solve(lam, r):
    """d with lam o d = r."""
    l0, l1, l2 = lam
    det = max(l0 * l0 - l1 * l1 - l2 * l2, 1e-300)
    d0 = (l0 * r[0] - l1 * r[1] - l2 * r[2]) / det
    return [d0, (r[1] - l1 * d0) / l0, (r[2] - l2 * d0) / l0]


def _cone_step(x, dx):
    """Largest alpha (<= 1e30) with x + alpha dx in Q^3 (the roots of
    |x0 + a dx0|^2 = |x1 + a dx1|^2 and the apex x0 + alpha dx0 = 0)."""
    x0, x1, x2 = x
    d0, d1, d2 = dx
    a = d0 * d0 - d1 * d1 - d2 * d2
    b = 2.0 * (x0 * d0 - x1 * d1 - x2 * d2)
    c = x0 * x0 - x1 * x1 - x2 * x2
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        alpha = _BIG
    elif abs(a) > 1e-300:
        sq = math.sqrt(disc)
        alpha = _BIG
        for r in ((-b - sq) / (2.0 * a), (-b + sq) / (2.0 * a)):
            if 0.0 < r < alpha:
                alpha = r
    else:
        alpha = -c / b if b < 0 else _BIG
    if not math.isfinite(alpha):
        alpha = _BIG
    if d0 < 0.0:
        alpha = min(alpha, -x0 / d0)
    return alpha


# -- the stance ----------------------------------------------------------------------------------


def _setup(problem: ContactProblem, angle: bool) -> tuple[_Stance, tuple]:
    """The stance in scaled units and contact frames, and (centre, length, load, rows) with
    ``rows`` the user rows per contact (their count before padding)."""
    pos = problem.positions.tolist()
    nrm = problem.normals.tolist()
    mu = problem.mu.tolist()
    P = problem.priorities.tolist()
    Fo = problem.force.tolist()
    Mo = problem.moment.tolist()
    k = len(pos)
    cx = sum(p[0] for p in pos) / k
    cy = sum(p[1] for p in pos) / k
    cz = sum(p[2] for p in pos) / k
    rel = [(p[0] - cx, p[1] - cy, p[2] - cz) for p in pos]
    length = max(math.sqrt(_dot3(r, r)) for r in rel)
    length = length if length > 0 else 1.0
    Mc = [
        Mo[0] - (cy * Fo[2] - cz * Fo[1]),
        Mo[1] - (cz * Fo[0] - cx * Fo[2]),
        Mo[2] - (cx * Fo[1] - cy * Fo[0]),
    ]
    load = math.sqrt(_dot3(Fo, Fo)) + math.sqrt(_dot3(Mc, Mc)) / length
    load = load if load > 0 else 1.0
    w = [f / load for f in Fo] + [mm / (load * length) for mm in Mc]
    B, Rs = [], []
    for i in range(k):
        n = nrm[i]
        j = min(range(3), key=lambda a, n=n: abs(n[a]))
        h = [0.0, 0.0, 0.0]
        h[j] = 1.0
        e1 = [n[1] * h[2] - n[2] * h[1], n[2] * h[0] - n[0] * h[2], n[0] * h[1] - n[1] * h[0]]
        ne = math.sqrt(_dot3(e1, e1))
        e1 = [e / ne for e in e1]
        e2 = [n[1] * e1[2] - n[2] * e1[1], n[2] * e1[0] - n[0] * e1[2], n[0] * e1[1] - n[1] * e1[0]]
        cols = (n, e1, e2)
        r = [a / length for a in rel[i]]
        mom = [
            [r[1] * d[2] - r[2] * d[1], r[2] * d[0] - r[0] * d[2], r[0] * d[1] - r[1] * d[0]]
            for d in cols
        ]
        Bi = [[cols[a][q] for a in range(3)] for q in range(3)]
        Bi += [[mom[a][q] for a in range(3)] for q in range(3)]
        B.append(Bi)
        Rs.append(cols)
    user = [int(c.max_force is not None) + c.num_limits for c in problem.contacts]
    G, b, rho = [], [], []
    if max(user) > 0:
        Gw, bw = problem.limit_rows()
        Gw = Gw.tolist()
        bw = bw.tolist()
    for i in range(k):
        Gi, bi, ri = [], [], []
        if max(user) > 0:
            n, e1, e2 = Rs[i]
            for row, bound in zip(Gw[i], bw[i], strict=True):
                loc = [_dot3(row, n), _dot3(row, e1), _dot3(row, e2)]
                Gi.append(loc)
                bi.append(bound / load)
                ri.append(math.sqrt(_dot3(loc, loc)))
        Gi.append([1.0, 0.0, 0.0])
        bi.append(SQUEEZE_CAP)
        ri.append(0.0)
        G.append(Gi)
        b.append(bi)
        rho.append(ri)
    phi = [math.atan(a) for a in mu]
    fr = [a > 0 for a in mu]
    t_max = max([p for p, f in zip(P, fr, strict=True) if f] or [0.0])
    t_max = t_max if t_max > 0 else 1.0
    st = _Stance(k, len(G[0]), B, Rs, G, b, rho, w, phi, mu, P, fr, t_max, angle)
    return st, ((cx, cy, cz), length, load, user)


def _opening(st: _Stance, t: float):
    """c_i(t) = tan tau_i(t) (1 for cables) and c_i'(t) (0 where saturated or a cable)."""
    c, c1 = [], []
    for phi, mu, P, fr in zip(st.phi, st.mu, st.P, st.fr, strict=True):
        if not fr:
            c.append(1.0)
            c1.append(0.0)
            continue
        frac = min(t / P, 1.0)
        if st.angle:
            ci = math.tan(phi * frac)
            d = (1.0 + ci * ci) * phi / P
        else:
            ci = mu * frac
            d = mu / P
        c.append(ci)
        c1.append(0.0 if t >= P else d)
    return c, c1


def _start(st: _Stance, c) -> _Point:
    """Equal normal forces, delta keeping them inside, unit cone multipliers."""
    k = st.k
    delta = min(min(c) * 0.5 - 0.5, 0.0)
    u = [[1.0, 0.0, 0.0] for _ in range(k)]
    z = [[1.0, 0.0, 0.0] for _ in range(k)]
    s, zeta = [], []
    for i in range(k):
        si = [
            max(bij - g[0] - rij * delta, 1.0)
            for g, bij, rij in zip(st.G[i], st.b[i], st.rho[i], strict=True)
        ]
        s.append(si)
        zeta.append([1.0 / a for a in si])
    return _Point(u, delta, [0.0] * 6, z, s, zeta)


# -- one interior point iteration ------------------------------------------------------------------


def _step(st: _Stance, c, p: _Point, kappa, tol):
    """One Mehrotra predictor-corrector step of the phase-one SOCP at the opening ``c``
    (:func:`forcedist.interior._ipm_step` for one stance). Returns (point, converged before the
    step, failed)."""
    k, m = st.k, st.m
    B, G, b, rho, fr, w = st.B, st.G, st.b, st.rho, st.fr, st.w
    u, delta, y, z, s, zeta = p
    x, zc, r1 = [], [], []
    r3 = list(w)
    _bsum(B, u, r3)
    rs = []
    rd = -1.0
    gap = 0.0
    margin = y[0] * w[0] + y[1] * w[1] + y[2] * w[2] + y[3] * w[3] + y[4] * w[4] + y[5] * w[5]
    r1_max = rs_max = 0.0
    for i in range(k):
        ui, zi, ci, ki = u[i], z[i], c[i], kappa[i]
        v = _bt(B[i], y)
        rsi = []
        for j in range(m):
            g = G[i][j]
            zj = zeta[i][j]
            v[0] += g[0] * zj
            v[1] += g[1] * zj
            v[2] += g[2] * zj
            e = s[i][j] + _dot3(g, ui) + rho[i][j] * delta - b[i][j]
            rsi.append(e)
            rs_max = max(rs_max, abs(e))
            rd += rho[i][j] * zj
            gap += s[i][j] * zj
            margin -= zj * b[i][j]
        rs.append(rsi)
        if fr[i]:
            xi = [ci * ui[0] - delta * ki, ui[1], ui[2]]
            zci = zi
            r1i = [v[0] - ci * zi[0], v[1] - zi[1], v[2] - zi[2]]
        else:
            xi = [ui[0] - delta * ki, 0.0, 0.0]
            zci = [zi[0], 0.0, 0.0]
            r1i = [v[0] - zi[0], 0.0, 0.0]
        x.append(xi)
        zc.append(zci)
        r1.append(r1i)
        rd += ki * zci[0]
        gap += _dot3(xi, zci)
        r1_max = max(r1_max, abs(r1i[0]), abs(r1i[1]), abs(r1i[2]))
    mu_c = gap / (k + k * m)
    r1_max /= 1.0 + max(abs(a) for a in y)
    r3_max = max(abs(a) for a in r3)
    primal_res = max(r3_max, rs_max)
    dual_res = max(r1_max, abs(rd))
    converged = max(primal_res, dual_res) <= 0.1 * tol and gap <= tol
    ad = abs(delta)
    if gap <= 0.2 * ad:
        converged |= primal_res <= 1e-3 * ad and delta > 0
        converged |= dual_res <= 1e-3 * ad and margin > 0 and delta < 0
    if converged:
        return p, True, False
    # scaling, the eliminated blocks and the 7 x 7 matrix
    Ws, Wis, lams, Hinvs, Hqs, ratios = [], [], [], [], [], []
    K = [[0.0] * 7 for _ in range(7)]
    k66 = 0.0
    for i in range(k):
        W, Wi, lam = _nt(x[i], zc[i])
        ci, ki = c[i], kappa[i]
        W2 = [[_dot3(W[a], W[q]) for q in range(3)] for a in range(3)]  # (W symmetric)
        dd = (ci, 1.0, 1.0)
        H = [[dd[a] * W2[a][q] * dd[q] for q in range(3)] for a in range(3)]
        ratio = [zeta[i][j] / s[i][j] for j in range(m)]
        Ga = [0.0, 0.0, 0.0]
        for j in range(m):
            g = G[i][j]
            rj = ratio[j]
            if rj != 0.0 and (g[0] != 0.0 or g[1] != 0.0 or g[2] != 0.0):
                for a in range(3):
                    ga = rj * g[a]
                    Ha = H[a]
                    Ha[0] += ga * g[0]
                    Ha[1] += ga * g[1]
                    Ha[2] += ga * g[2]
            aj = rj * (ki * g[0] / ci + rho[i][j])
            Ga[0] += aj * g[0]
            Ga[1] += aj * g[1]
            Ga[2] += aj * g[2]
            k66 -= rj * (ki * g[0] / ci + rho[i][j]) ** 2
        if fr[i]:
            Hinv = _sym3_inv(H)
            if Hinv is None:
                return p, False, True
        else:
            Hinv = [[1.0 / H[0][0], 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
        HGa = _mat3vec(Hinv, Ga)
        Hq = [HGa[0] - ki / ci, HGa[1], HGa[2]]
        if not fr[i]:
            Hq = [Hq[0], 0.0, 0.0]
        k66 += _dot3(Ga, HGa)
        Bi = B[i]
        BH = [_mat3vec(Hinv, row) for row in Bi]  # rows of B_i H^-1 (H^-1 symmetric)
        for r in range(6):
            br = BH[r]
            Kr = K[r]
            for q in range(r, 6):
                Kr[q] += _dot3(br, Bi[q])
            Kr[6] += _dot3(Bi[r], Hq)
        Ws.append(W)
        Wis.append(Wi)
        lams.append(lam)
        Hinvs.append(Hinv)
        Hqs.append(Hq)
        ratios.append(ratio)
    for r in range(6):
        for q in range(r):
            K[r][q] = K[q][r]
        K[6][r] = K[r][6]
    K[6][6] = k66
    fac = _lu(K)
    if fac is None:
        return p, False, True
    ctx = (Ws, lams, Hinvs, Hqs, fac, r1, r3, rs, rd)

    def direction(rc, rsc):
        return _direction(st, c, p, kappa, ctx, rc, rsc)

    def max_step(d):
        _du, _dd, _dy, dx, dz, ds, dzeta = d
        a = _BIG
        for i in range(k):
            a = min(a, _cone_step(x[i], dx[i]), _cone_step(zc[i], dz[i]))
            for j in range(m):
                if ds[i][j] < 0:
                    a = min(a, -s[i][j] / ds[i][j])
                if dzeta[i][j] < 0:
                    a = min(a, -zeta[i][j] / dzeta[i][j])
        return a

    lam_lam = [_jordan(lam, lam) for lam in lams]
    sz = [[s[i][j] * zeta[i][j] for j in range(m)] for i in range(k)]
    # predictor (affine scaling)
    d = direction([[-a for a in ll] for ll in lam_lam], [[-a for a in row] for row in sz])
    if d is None:
        return p, False, True
    a_aff = min(1.0, max_step(d))
    _du, _dd, _dy, dx, dz, ds, dzeta = d
    gap_aff = 0.0
    for i in range(k):
        xi, zi, dxi, dzi = x[i], zc[i], dx[i], dz[i]
        gap_aff += sum((xi[a] + a_aff * dxi[a]) * (zi[a] + a_aff * dzi[a]) for a in range(3))
        for j in range(m):
            gap_aff += (s[i][j] + a_aff * ds[i][j]) * (zeta[i][j] + a_aff * dzeta[i][j])
    sigma = min(max((max(gap_aff, 0.0) / max(gap, 1e-300)) ** 3, 0.0), 1.0)
    # corrector with the second-order term, in the scaled space
    sm = sigma * mu_c
    rc = []
    for i in range(k):
        Wdx = _mat3vec(Ws[i], dx[i])
        Wdz = _mat3vec(Wis[i], dz[i])
        jj = _jordan(Wdz, Wdx)
        ll = lam_lam[i]
        rc.append([sm - ll[0] - jj[0], -ll[1] - jj[1], -ll[2] - jj[2]])
    rsc = [[sm - sz[i][j] - ds[i][j] * dzeta[i][j] for j in range(m)] for i in range(k)]
    d = direction(rc, rsc)
    if d is None:
        return p, False, True
    alpha = min(1.0, 0.99 * max_step(d))
    if alpha < 0.2:
        # a short step (lost centrality): a centring step instead (sigma = 0.5, no corrector)
        hm = 0.5 * mu_c
        alt = direction(
            [[hm - ll[0], -ll[1], -ll[2]] for ll in lam_lam],
            [[hm - a for a in row] for row in sz],
        )
        if alt is not None:
            a_alt = min(1.0, 0.99 * max_step(alt))
            if a_alt > alpha:
                d, alpha = alt, a_alt
    if not math.isfinite(alpha) or alpha < 1e-12:
        return p, False, True
    du, ddelta, dy, _dx, dz, ds, dzeta = d
    new = _Point(
        [[ui[a] + alpha * dui[a] for a in range(3)] for ui, dui in zip(u, du, strict=True)],
        delta + alpha * ddelta,
        [y[r] + alpha * dy[r] for r in range(6)],
        [[zi[a] + alpha * dzi[a] for a in range(3)] for zi, dzi in zip(z, dz, strict=True)],
        [
            [a + alpha * da for a, da in zip(si, dsi, strict=True)]
            for si, dsi in zip(s, ds, strict=True)
        ],
        [
            [a + alpha * da for a, da in zip(zi, dzi, strict=True)]
            for zi, dzi in zip(zeta, dzeta, strict=True)
        ],
    )
    return new, False, False


def _direction(st, c, p, kappa, ctx, rc, rsc):
    """The reduced (dy, d delta) solve and back-substitution for the complementarity right-hand
    sides ``rc`` (cones) and ``rsc`` (rows) (:func:`forcedist.interior._solve_direction`)."""
    k, m = st.k, st.m
    B, G, rho, fr = st.B, st.G, st.rho, st.fr
    _u, _delta, _y, zeta, s = p.u, p.delta, p.y, p.zeta, p.s
    Ws, lams, Hinvs, Hqs, fac, r1, r3, rs, rd = ctx
    rhs = [*r3, 0.0]
    Wds, Hgs, rss = [], [], []
    rhs_d = -rd
    top = [0.0] * 6
    for i in range(k):
        dcomp = _arrow_solve(lams[i], rc[i])
        Wd = _mat3vec(Ws[i], dcomp)
        ci = c[i]
        gv = [-r1[i][0] + ci * Wd[0], -r1[i][1] + Wd[1], -r1[i][2] + Wd[2]]
        rsi = []
        for j in range(m):
            e = (rsc[i][j] + zeta[i][j] * rs[i][j]) / s[i][j]
            rsi.append(e)
            g = G[i][j]
            gv[0] -= g[0] * e
            gv[1] -= g[1] * e
            gv[2] -= g[2] * e
            rhs_d -= rho[i][j] * e
        if not fr[i]:
            gv = [gv[0], 0.0, 0.0]
        Hg = _mat3vec(Hinvs[i], gv)
        rhs_d -= kappa[i] * Wd[0]
        rhs[6] += _dot3(Hqs[i], gv)
        Wds.append(Wd)
        Hgs.append(Hg)
        rss.append(rsi)
    _bsum(B, Hgs, top)
    for r in range(6):
        rhs[r] += top[r]
    rhs[6] -= rhs_d
    sol = _lu_solve(fac, rhs)
    if not all(math.isfinite(a) for a in sol):
        return None
    dy, dd = sol[:6], sol[6]
    du, dx, dz, ds, dzeta = [], [], [], [], []
    for i in range(k):
        ci = c[i]
        Bty = _bt(B[i], dy)
        HB = _mat3vec(Hinvs[i], Bty)
        Hg, Hq = Hgs[i], Hqs[i]
        dui = [Hg[a] - Hq[a] * dd - HB[a] for a in range(3)]
        if not fr[i]:
            dui = [dui[0], 0.0, 0.0]
        dxi = [ci * dui[0] - dd * kappa[i], dui[1], dui[2]]
        if not fr[i]:
            dxi = [dxi[0], 0.0, 0.0]
        dsi, dzi = [], []
        acc = [Bty[0] + r1[i][0], Bty[1] + r1[i][1], Bty[2] + r1[i][2]]
        for j in range(m):
            g = G[i][j]
            dsj = -rs[i][j] - _dot3(g, dui) - rho[i][j] * dd
            dzj = (rsc[i][j] - zeta[i][j] * dsj) / s[i][j]
            dsi.append(dsj)
            dzi.append(dzj)
            acc[0] += g[0] * dzj
            acc[1] += g[1] * dzj
            acc[2] += g[2] * dzj
        dzc = [acc[0] / ci, acc[1], acc[2]] if fr[i] else [acc[0], 0.0, 0.0]
        du.append(dui)
        dx.append(dxi)
        dz.append(dzc)
        ds.append(dsi)
        dzeta.append(dzi)
    return du, dd, dy, dx, dz, ds, dzeta


def _inner(st, t, pt, tol, max_iter, kappa):
    """Interior point iterations at t. Returns (point, converged, iterations)."""
    c, _c1 = _opening(st, t)
    p = pt
    for it in range(max_iter):
        new, ok, failed = _step(st, c, p, kappa, tol)
        if ok:
            return p, True, it + 1
        if failed:
            return p, False, it + 1
        p = new
    return p, False, max_iter


# -- the certificates in scaled units (forcedist.interior._demand, _farkas, _project) -----------


def _demand(st: _Stance, u) -> float:
    """U(f) = max_i sigma_i of local forces (scaled units), +inf outside a real cone."""
    worst = 0.0
    for i in range(st.k):
        N, T1, T2 = u[i]
        T = math.sqrt(T1 * T1 + T2 * T2)
        theta = math.atan2(T, N)
        if theta <= 1e-12:
            continue
        if not st.fr[i]:
            if 1e-12 * (1 + abs(N)) >= T and N >= 0:
                continue
            return _INF
        if theta > st.phi[i] * (1 + 1e-9) + 1e-12:
            return _INF
        P = st.P[i]
        sig = P * theta / st.phi[i] if st.angle else (P * (T / N) / st.mu[i] if N > 0 else _INF)
        worst = max(worst, min(sig, P))
    return worst


def _farkas(st: _Stance, y, zeta, strict: bool) -> float:
    """The Farkas bound L(y, zeta) (scaled units; zeta without the cap row's multiplier)."""
    margin = sum(a * b for a, b in zip(y, st.w, strict=True))
    ymax = max(abs(a) for a in y)
    L = _INF
    for i in range(st.k):
        v = _bt(st.B[i], y)
        for j in range(st.m - 1):
            g = st.G[i][j]
            zj = zeta[i][j]
            margin -= zj * st.b[i][j]
            v = [v[0] + g[0] * zj, v[1] + g[1] * zj, v[2] + g[2] * zj]
        vn = v[0]
        vt = math.sqrt(v[1] * v[1] + v[2] * v[2])
        vnorm = math.sqrt(vn * vn + vt * vt)
        if vnorm <= 1e-14 * (1.0 + ymax):
            continue
        if not st.fr[i]:
            if vn < -1e-15 * (1 + vnorm):
                L = -_INF
            continue
        room = _HALF_PI - math.atan2(vt, vn)
        phi = st.phi[i]
        if room < -1e-15:
            L = -_INF
        elif room < phi * (1 - 1e-12):
            r = max(room, 0.0)
            lim = st.P[i] * r / phi if st.angle else st.P[i] * math.tan(r) / st.mu[i]
            L = min(L, lim)
    ok = margin > 0 if strict else margin >= -1e-12 * (1 + ymax)
    return L if ok else -_INF


def _project(st: _Stance, u):
    """Local forces moved (least squares) onto exact equilibrium; cables only along n,
    unloaded contacts not at all."""
    k = st.k
    u = [list(ui) if st.fr[i] else [ui[0], 0.0, 0.0] for i, ui in enumerate(u)]
    mags = [math.sqrt(_dot3(ui, ui)) for ui in u]
    big = max(mags)
    idle = [a <= 1e-12 * big for a in mags]
    cols = []  # the usable columns of B: (contact, axis)
    for i in range(k):
        if idle[i]:
            u[i] = [0.0, 0.0, 0.0]
            continue
        for a in range(3 if st.fr[i] else 1):
            cols.append((i, a))
    res = list(st.w)
    _bsum(st.B, u, res)
    M = [[0.0] * 6 for _ in range(6)]
    for i, a in cols:
        col = [st.B[i][r][a] for r in range(6)]
        for r in range(6):
            for q in range(6):
                M[r][q] += col[r] * col[q]
    fac = _lu(M)
    if fac is None:
        return None
    lam = _lu_solve(fac, res)
    for i, a in cols:
        u[i][a] -= sum(st.B[i][r][a] * lam[r] for r in range(6))
    return u


# -- the KKT polish --------------------------------------------------------------------------------


def _tau(st: _Stance, t: float):
    """tau_i(t), tau_i'(t), tau_i''(t) with saturation."""
    tau, d1, d2 = [], [], []
    for phi, mu, P in zip(st.phi, st.mu, st.P, strict=True):
        frac = min(t / P, 1.0)
        if st.angle:
            tau.append(phi * frac)
            a1, a2 = phi / P, 0.0
        else:
            xx = mu * frac
            tau.append(math.atan(xx))
            a1 = (mu / P) / (1.0 + xx * xx)
            a2 = -2.0 * (mu / P) ** 2 * xx / (1.0 + xx * xx) ** 2
        sat = t >= P
        d1.append(0.0 if sat else a1)
        d2.append(0.0 if sat else a2)
    return tau, d1, d2


def _theta(ui, hess: bool):
    """theta = atan2(|T|, N) of a local force, its gradient and (hess) Hessian."""
    N, T1, T2 = ui
    r = math.sqrt(T1 * T1 + T2 * T2)
    r2 = r * r + N * N
    th = math.atan2(r, N)
    rs = max(r, 1e-300)
    t1, t2 = T1 / rs, T2 / rs
    grad = [-r / r2, N / r2 * t1, N / r2 * t2]
    if not hess:
        return th, grad, None
    a = N / rs / r2
    bb = (r * r - N * N) / (r2 * r2)
    cc = 2.0 * N * r / (r2 * r2)
    # a (Pm - t t^T) + bb (t n^T + n t^T) - cc (t t^T - n n^T), t = (0, t1, t2), n = e0
    H = [
        [cc, bb * t1, bb * t2],
        [bb * t1, a * (1 - t1 * t1) - cc * t1 * t1, -a * t1 * t2 - cc * t1 * t2],
        [bb * t2, -a * t1 * t2 - cc * t1 * t2, a * (1 - t2 * t2) - cc * t2 * t2],
    ]
    return th, grad, H


def _polish(st: _Stance, u0, t0, y0, zeta0, cone, zero, rows, max_iter=12):
    """Newton on the KKT system on an active set (:func:`forcedist.interior._polish` for one
    stance): unknowns (u (3k), t, y (6), lambda (k), zeta (k m')) with m' = st.m - 1 user rows.
    Returns (converged, u, t, y, lambda, zeta) or None."""
    k = st.k
    m = st.m - 1
    B, G, b, fr = st.B, st.G, st.b, st.fr
    lf = [fr[i] and not zero[i] for i in range(k)]
    lc = [(not fr[i]) and not zero[i] for i in range(k)]
    cone = [cone[i] and lf[i] for i in range(k)]
    rows = [[rows[i][j] and not zero[i] for j in range(m)] for i in range(k)]
    n = 4 * k + 7 + k * m
    it_, iy, il, iz = 3 * k, 3 * k + 1, 3 * k + 7, 4 * k + 7
    lam = []
    for i in range(k):
        v = _bt(B[i], y0)
        for j in range(m):
            g = G[i][j]
            v = [v[0] + g[0] * zeta0[i][j], v[1] + g[1] * zeta0[i][j], v[2] + g[2] * zeta0[i][j]]
        lam.append(math.sqrt(_dot3(v, v)) * math.sqrt(_dot3(u0[i], u0[i])) if cone[i] else 0.0)
    _tau0, d1, _d2 = _tau(st, t0)
    scale = sum(a * d for a, d in zip(lam, d1, strict=True))
    if not scale > 0:
        return None
    x = [0.0] * n
    for i in range(k):
        ui = u0[i]
        if zero[i]:
            ui = [0.0, 0.0, 0.0]
        elif lc[i]:
            ui = [ui[0], 0.0, 0.0]
        x[3 * i : 3 * i + 3] = ui
        x[il + i] = lam[i] / scale
        for j in range(m):
            x[iz + m * i + j] = zeta0[i][j] / scale if rows[i][j] else 0.0
    x[it_] = t0
    for r in range(6):
        x[iy + r] = y0[r] / scale
    reg = POLISH_REG
    rc, rl = 6 + 3 * k, 6 + 4 * k
    rt = rl + k * m

    def residual(x, jac):
        tt = x[it_]
        yy = x[iy:il]
        tau, t1, t2 = _tau(st, tt)
        R = [0.0] * n
        J = [[0.0] * n for _ in range(n)] if jac else None
        us = [x[3 * i : 3 * i + 3] for i in range(k)]
        eq = list(st.w)
        _bsum(B, us, eq)
        R[:6] = eq
        for i in range(k):
            ui = us[i]
            r0 = 6 + 3 * i
            li = x[il + i]
            v = _bt(B[i], yy)
            for j in range(m):
                g = G[i][j]
                zj = x[iz + m * i + j]
                v = [v[0] + g[0] * zj, v[1] + g[1] * zj, v[2] + g[2] * zj]
            need = lf[i] or cone[i]
            th, gr, H = _theta(ui, jac and lf[i]) if need else (0.0, None, None)
            if zero[i]:
                R[r0 : r0 + 3] = ui
            elif lf[i]:
                R[r0 : r0 + 3] = [v[a] + li * gr[a] for a in range(3)]
            else:
                R[r0 : r0 + 3] = [v[0], ui[1], ui[2]]
            R[rc + i] = th - tau[i] if cone[i] else li
            for j in range(m):
                if rows[i][j]:
                    R[rl + m * i + j] = _dot3(G[i][j], ui) - b[i][j]
                else:
                    R[rl + m * i + j] = x[iz + m * i + j]
            if not jac:
                continue
            ci = 3 * i
            for r in range(6):
                for a in range(3):
                    J[r][ci + a] = B[i][r][a]
            if zero[i]:
                for a in range(3):
                    J[r0 + a][ci + a] = 1.0
            elif lf[i]:
                for a in range(3):
                    Ja = J[r0 + a]
                    for q in range(3):
                        Ja[ci + q] = li * H[a][q]
                    Ja[ci + a] += reg
                    for r in range(6):
                        Ja[iy + r] = B[i][r][a]
                    Ja[il + i] = gr[a]
                    for j in range(m):
                        Ja[iz + m * i + j] = G[i][j][a]
            else:
                J[r0 + 1][ci + 1] = 1.0
                J[r0 + 2][ci + 2] = 1.0
                for r in range(6):
                    J[r0][iy + r] = B[i][r][0]
                for j in range(m):
                    J[r0][iz + m * i + j] = G[i][j][0]
            if cone[i]:
                for a in range(3):
                    J[rc + i][ci + a] = gr[a]
                J[rc + i][it_] = -t1[i]
            else:
                J[rc + i][il + i] = 1.0
            for j in range(m):
                r_ = rl + m * i + j
                if rows[i][j]:
                    for a in range(3):
                        J[r_][ci + a] = G[i][j][a]
                else:
                    J[r_][iz + m * i + j] = 1.0
        lam_ = x[il:iz]
        R[rt] = sum(a * d for a, d in zip(lam_, t1, strict=True)) - 1.0
        if jac:
            J[rt][it_] = sum(a * d for a, d in zip(lam_, t2, strict=True))
            for i in range(k):
                J[rt][il + i] = t1[i]
        return R, J

    for _it in range(max_iter):
        R, J = residual(x, True)
        e = max(abs(a) for a in R)
        if e <= 1e-13:
            break
        try:
            step = np.linalg.solve(np.array(J), np.array(R)).tolist()
        except np.linalg.LinAlgError:
            return None
        step = [-a if math.isfinite(a) else 0.0 for a in step]
        alpha = 1.0
        for _ls in range(8):
            xt = [a + alpha * d for a, d in zip(x, step, strict=True)]
            Rt, _ = residual(xt, False)
            if max(abs(a) for a in Rt) < e:
                break
            alpha *= 0.5
        x = [a + alpha * d for a, d in zip(x, step, strict=True)]
    R, _ = residual(x, False)
    ok = max(abs(a) for a in R) <= 1e-12 and all(math.isfinite(a) for a in x)
    u = [x[3 * i : 3 * i + 3] for i in range(k)]
    zeta = [x[iz + m * i : iz + m * i + m] for i in range(k)]
    return ok, u, x[it_], x[iy:il], x[il:iz], zeta


def _polish_guess(st: _Stance, u0, t0, y0, zeta0, zero_rel):
    """One active-set guess at the point nearest the root, polished and certified in scaled
    units (:func:`forcedist.interior._polish_guess`): U(f) of the projected forces against the
    non-strict Farkas bound L of the polished multipliers (U - L <= 1e-9 max(1, U)), limits to
    1e-11, multipliers >= 0, no force near the squeeze cap. Returns (u, U, L, y, lambda, zeta)
    or None."""
    k, m = st.k, st.m - 1
    mag = [math.sqrt(_dot3(a, a)) for a in u0]
    big = max(mag)
    zero = [a <= zero_rel * big for a in mag]
    vmag = []
    for i in range(k):
        v = _bt(st.B[i], y0)
        for j in range(m):
            g = st.G[i][j]
            v = [v[0] + g[0] * zeta0[i][j], v[1] + g[1] * zeta0[i][j], v[2] + g[2] * zeta0[i][j]]
        vmag.append(math.sqrt(_dot3(v, v)))
    vmax = max([0.0] + [vmag[i] for i in range(k) if not zero[i]])
    cone = [st.fr[i] and not zero[i] and vmag[i] >= 1e-3 * vmax for i in range(k)]
    rows = [
        [
            st.b[i][j] - _dot3(st.G[i][j], u0[i]) <= 1e-2 * (1.0 + abs(st.b[i][j]))
            and zeta0[i][j] * st.rho[i][j] >= 1e-3 * vmax
            for j in range(m)
        ]
        for i in range(k)
    ]
    t0 = min(t0, st.t_max * (1.0 - 1e-7))
    out = _polish(st, u0, t0, y0, [z[:m] for z in zeta0], cone, zero, rows)
    if out is None or not out[0]:
        return None
    _ok, u, _t, y, lam, zeta = out
    u = _project(st, u)
    if u is None:
        return None
    U = _demand(st, u)
    L = _farkas(st, y, zeta, strict=False)
    if not (math.isfinite(U) and 1e-9 * max(1.0, U) >= U - L):
        return None
    for i in range(k):
        for j in range(m):
            if _dot3(st.G[i][j], u[i]) - st.b[i][j] > 1e-11:
                return None
    if min(lam) < -1e-12 or min([0.0] + [a for z in zeta for a in z]) < -1e-12:
        return None
    if max(a[0] for a in u) > 0.1 * SQUEEZE_CAP:
        return None
    return u, U, L, y, [max(a, 0.0) for a in lam], zeta


# -- the driver ------------------------------------------------------------------------------------


class _Search(NamedTuple):
    """What the outer search leaves for the finish (scaled units)."""

    status: str  # "infeasible", "open" (a feasible point was found) or "undecided"
    y: list | None  # the separating wrench (infeasible)
    zeta: list | None
    hi: float
    near: tuple | None  # (u, y, zeta, t) of the converged solve nearest the root


def _search(st: _Stance, tol=1e-9, max_solves=16) -> _Search:
    """Steps 1 and 2 of the module docstring (:func:`forcedist.interior.solve_interior`'s outer
    loop in its polish mode, one stance)."""
    k = st.k
    max_iter = max(20, int(20 + 2 * math.sqrt(k)))
    t = st.t_max
    c0, _ = _opening(st, t)
    pt = _start(st, c0)
    kappa = [a / k for a in c0]
    lo, hi = 0.0, _INF
    near, near_d = None, _INF
    spread = max(st.P) / min(st.P) > 10.0
    for solve in range(max_solves):
        cap = max_iter if solve == 0 else min(max_iter, LATER_ITER)
        p, conv, _its = _inner(st, t, pt, tol, cap, kappa)
        if not conv:
            break
        _c, c1 = _opening(st, t)
        if p.delta >= 0:
            hi = min(hi, _demand(st, p.u))
        else:
            L = _farkas(st, p.y, p.zeta, strict=True)
            if solve == 0 and L == _INF:
                return _Search("infeasible", p.y, p.zeta, hi, None)
            lo = max(lo, L)
        if abs(p.delta) < near_d:
            near, near_d = (p.u, p.y, p.zeta, t), abs(p.delta)
        slope = sum(p.z[i][0] * c1[i] * p.u[i][0] for i in range(k) if st.fr[i])
        newton = t - p.delta / slope if slope > 0 else math.nan
        t_new = newton
        hi_a = min(hi, st.t_max)
        eps = 0.25 * BRACKET * max(1.0, abs(t_new)) if math.isfinite(t_new) else 0.0
        if math.isfinite(t_new) and abs(t_new - t) <= 4.0 * eps:
            t_new = t_new - eps if p.delta >= 0 else t_new + eps
        below = hi_a - 2.0 * 0.25 * BRACKET * max(1.0, hi_a)
        if not (math.isfinite(t_new) and lo < t_new < hi_a):
            if math.isfinite(t_new) and t_new >= hi_a and below > lo:
                t_new = below
            else:
                lo_eff = max(lo, 1e-3 * hi_a)
                geometric = spread and hi_a > 4.0 * lo_eff
                t_new = math.sqrt(lo_eff * hi_a) if geometric else 0.5 * (lo + hi_a)
        width = hi_a - lo
        closed = math.isfinite(width) and width <= POLISH_FROM * max(1.0, hi_a)
        closed |= math.isfinite(newton) and abs(newton - t) <= POLISH_FROM * max(1.0, t)
        if closed or not math.isfinite(t_new):
            break
        # warm start at t_new: delta shifted so that the primal point stays inside the cones
        cn, c1n = _opening(st, t_new)
        kn = [max(c1n[i] * abs(p.u[i][0]), 0.0) if st.fr[i] else 0.0 for i in range(k)]
        mean_k = sum(kn) / k
        kn = [max(a, 0.05 * mean_k + 1e-9) for a in kn]
        scale_k = sum(kn[i] * p.z[i][0] for i in range(k))
        scale_k += sum(st.rho[i][j] * p.zeta[i][j] for i in range(k) for j in range(st.m))
        kn = [a / (scale_k if scale_k > 0 else 1.0) for a in kn]
        if abs(p.delta) < COLD_BELOW:
            pt = _start(st, cn)
        else:
            slack = [
                cn[i] * p.u[i][0] - math.sqrt(p.u[i][1] ** 2 + p.u[i][2] ** 2) for i in range(k)
            ]
            scale_x = sum(cn[i] * abs(p.u[i][0]) for i in range(k)) / k + 1e-3
            d_new = min((slack[i] - 0.1 * scale_x) / kn[i] for i in range(k))
            s = [
                [p.s[i][j] + st.rho[i][j] * (p.delta - d_new) for j in range(st.m)]
                for i in range(k)
            ]
            z = []
            zscale = sum(abs(zi[0]) for zi in p.z) / k + 1e-3
            for zi in p.z:
                room = zi[0] - math.sqrt(zi[1] ** 2 + zi[2] ** 2)
                z.append([zi[0] + max(0.1 * zscale - room, 0.0), zi[1], zi[2]])
            zmean = sum(a for row in p.zeta for a in row) / (k * st.m)
            zeta = [[max(a, 1e-3 * zmean) for a in row] for row in p.zeta]
            smean = sum(a for row in s for a in row) / (k * st.m)
            s = [[max(a, 1e-3 * smean) for a in row] for row in s]
            pt = _Point([list(a) for a in p.u], d_new, list(p.y), z, s, zeta)
        kappa = kn
        t = t_new
    if math.isfinite(hi) and near is not None:
        return _Search("open", None, None, hi, near)
    return _Search("undecided", None, None, hi, None)


def solve_interior_scalar(
    problem: ContactProblem, opening: str = "angle"
) -> ForceDistribution | None:
    """s*, forces and certificate of one stance of :data:`MIN_CONTACTS` ..
    :data:`MAX_CONTACTS` contacts (module docstring), or None where the kernel leaves it to the
    caller's other paths.

    Args:
        problem: the stance (cables, ``max_force`` and linear limits included).
        opening: ``"angle"`` (Eq. 15) or ``"friction"``.

    Returns:
        A certified :class:`~forcedist.result.ForceDistribution` (``extras["solver"] =
        "interior"``, ``extras["kernel"] = "scalar"``, ``extras["certified"] = True``; the
        certificate kinds ``"kkt"`` or ``"separating_wrench"``), or None.
    """
    opening = check_opening(opening)
    k = problem.num_contacts
    if not MIN_CONTACTS <= k <= MAX_CONTACTS or not bool(np.any(problem.mu > 0)):
        return None
    st, units = _setup(problem, opening == "angle")
    found = _search(st)
    if found.status == "infeasible":
        return _infeasible(problem, st, units, found, opening)
    if found.status != "open":
        return None
    u0, y0, zeta0, t0 = found.near
    for zero_rel in ZERO_RELS:
        got = _polish_guess(st, u0, t0, y0, zeta0, zero_rel)
        if got is not None:
            result = _optimal(problem, st, units, got, opening)
            if result is not None:
                return result
    if found.hi <= 1e-4:
        # s* ~ 0 (the polish declines the non-unique optimum): forces along the normals alone
        return _along_normals(problem, st, units, opening)
    return None


def _along_normals(problem, st, units, opening):
    """The s* = 0 answer: one phase-one solve with every contact a ray (F_i = N_i n_i, the
    limit rows kept), projected onto exact equilibrium (``"zero"`` certificate), or None."""
    k = st.k
    rays = st._replace(fr=[False] * k, t_max=1.0)
    c, _ = _opening(rays, 1.0)
    p, conv, _its = _inner(
        rays, 1.0, _start(rays, c), 1e-9, max(20, int(20 + 2 * math.sqrt(k))), [1.0 / k] * k
    )
    if not conv or p.delta < 0:
        return None
    u = _project(rays, p.u)
    if u is None or min(a[0] for a in u) < -1e-13:
        return None
    for i in range(k):
        for j in range(st.m - 1):
            if _dot3(st.G[i][j], u[i]) - st.b[i][j] > 1e-11:
                return None
    got = (u, 0.0, 0.0, None, None, None)
    return _optimal(problem, st, units, got, opening, zero=True)


# -- results in the problem's units, checked -------------------------------------------------------


def _to_original(y, units):
    """A dual wrench of the scaled units back to the problem's (y = T^T y' / load)."""
    (cx, cy, cz), length, load, _rows = units
    yF, yM = y[:3], y[3:]
    cross = [cy * yM[2] - cz * yM[1], cz * yM[0] - cx * yM[2], cx * yM[1] - cy * yM[0]]
    return [(yF[a] + cross[a] / length) / load for a in range(3)] + [
        yM[a] / (length * load) for a in range(3)
    ]


def _limit_multipliers(problem, zeta, load, rows):
    """Scaled multipliers of the user rows (k, m') to the certificate's (cap_multipliers,
    limit_multipliers) in load units (padding rows dropped)."""
    k = problem.num_contacts
    arr = np.zeros((k, max(1, max(rows))))
    for i in range(k):
        for j in range(rows[i]):
            arr[i, j] = max(zeta[i][j], 0.0) / load
    return problem.split_limit_multipliers(arr)


def _check_bound(problem, y, caps, limits, opening, strict) -> float:
    """L(y, z, zeta) of :func:`forcedist.bounds.lower_bound` in plain floats (problem units)."""
    pos = problem.positions.tolist()
    nrm = problem.normals.tolist()
    wr = problem.wrench.tolist()
    work = 0.0
    size = math.sqrt(sum(a * a for a in y)) * math.sqrt(sum(a * a for a in wr))
    push = [[0.0, 0.0, 0.0] for _ in pos]
    for i, c in enumerate(problem.contacts):
        if caps[i] > 0:
            work += caps[i] * c.max_force
            size += caps[i] * c.max_force
            push[i] = [caps[i] * a for a in nrm[i]]
        if limits[i] is not None and c.limit_matrix is not None:
            zeta = limits[i]
            Gm = c.limit_matrix.tolist()
            bnd = c.limit_bounds.tolist()
            for j, zj in enumerate(zeta):
                work += zj * bnd[j]
                for a in range(3):
                    push[i][a] += zj * Gm[j][a]
            size += math.sqrt(sum(a * a for a in zeta)) * math.sqrt(sum(a * a for a in bnd))
    margin = sum(a * b for a, b in zip(y, wr, strict=True)) - work
    if strict and not margin > 0.0:
        return -_INF
    if not strict and margin < -1e-9 * size:
        return -_INF
    yn = math.sqrt(sum(a * a for a in y))
    L = _INF
    angle = opening == "angle"
    for i, c in enumerate(problem.contacts):
        r = pos[i]
        n = nrm[i]
        v = [
            y[0] + y[4] * r[2] - y[5] * r[1] + push[i][0],
            y[1] + y[5] * r[0] - y[3] * r[2] + push[i][1],
            y[2] + y[3] * r[1] - y[4] * r[0] + push[i][2],
        ]
        vn = _dot3(v, n)
        t = [v[a] - vn * n[a] for a in range(3)]
        vt = math.sqrt(_dot3(t, t))
        if math.sqrt(_dot3(v, v)) <= 1e-14 * max(1.0, yn):
            continue
        room = _HALF_PI - math.atan2(vt, vn)
        phi = math.atan(c.mu)
        if room < -1e-15:
            return -_INF
        if phi == 0.0 or room >= phi * (1.0 - 1e-12):
            continue
        rr = max(room, 0.0)
        L = min(L, c.priority * rr / phi if angle else c.priority * math.tan(rr) / c.mu)
    return L


def _infeasible(problem, st, units, found, opening):
    y = _to_original(found.y, units)
    load, rows = units[2], units[3]
    caps, limits = _limit_multipliers(problem, found.zeta, load, rows)
    if _check_bound(problem, y, caps, limits, opening, strict=True) != _INF:
        return None
    extras: dict[str, Any] = {
        "solver": "interior",
        "kernel": "scalar",
        "certificate": {
            "kind": "separating_wrench",
            "dual_wrench": y,
            "cap_multipliers": caps,
            "limit_multipliers": limits,
            "verified": True,
        },
        "certified": True,  # the separating wrench checked above
    }
    return ForceDistribution(
        False, "exact", opening, None, problem.mu.copy(), None, None, True, extras
    )


def _optimal(problem, st, units, got, opening, zero=False):
    """The polished optimum in the problem's units, its ``"kkt"`` certificate checked (``zero``:
    forces along the normals, s* = 0, the ``"zero"`` certificate)."""
    u, _U, _L, y_s, lam, zeta = got
    load, rows = units[2], units[3]
    forces = []
    for i in range(st.k):
        n, e1, e2 = st.R[i]
        ui = u[i]
        forces.append([(n[a] * ui[0] + e1[a] * ui[1] + e2[a] * ui[2]) * load for a in range(3)])
    # equilibrium and limits in the problem's units (verify_certificate's tests, tighter)
    pos = problem.positions.tolist()
    scale = max(problem.load_scale, 1e-300)
    res = list(problem.wrench.tolist())
    for r, f in zip(pos, forces, strict=True):
        for a in range(3):
            res[a] += f[a]
        res[3] += r[1] * f[2] - r[2] * f[1]
        res[4] += r[2] * f[0] - r[0] * f[2]
        res[5] += r[0] * f[1] - r[1] * f[0]
    if max(abs(a) for a in res) > 1e-10 * scale:
        return None
    F = np.array(forces)
    if problem.has_limits and problem.limit_violation(F) > 1e-10 * scale:
        return None
    s_star = _upper(problem, forces, opening)
    if not math.isfinite(s_star):
        return None
    mu = problem.mu
    if zero:
        if s_star != 0.0:
            return None
        mu_star = intermediate_mu(mu, problem.priorities, 0.0, opening)
        extras = {"solver": "interior", "kernel": "scalar", "certified": True}
        extras["certificate"] = {"kind": "zero", "upper": 0.0, "lower": 0.0}
        margins = margins_from_mu_star(mu, mu_star)
        return ForceDistribution(True, "exact", opening, 0.0, mu_star, F, margins, True, extras)
    y = _to_original(y_s, units)
    caps, limits = _limit_multipliers(problem, zeta, load, rows)
    lower = _check_bound(problem, y, caps, limits, opening, strict=False)
    if not lower >= s_star - 5e-8 * max(1.0, s_star):
        return None
    certificate = {
        "kind": "kkt",
        "dual_wrench": y,
        "cone_multipliers": lam,
        "cap_multipliers": caps,
        "limit_multipliers": limits,
        "upper": s_star,
        "lower": lower,
    }
    mu_star = intermediate_mu(mu, problem.priorities, s_star, opening)
    extras = {"solver": "interior", "kernel": "scalar", "certificate": certificate}
    extras["certified"] = True  # the closed-form checks above
    margins = margins_from_mu_star(mu, mu_star)
    return ForceDistribution(True, "exact", opening, s_star, mu_star, F, margins, True, extras)


def _upper(problem, forces, opening) -> float:
    """U(f) = max_i sigma_i(F_i) of :func:`forcedist.bounds.upper_bound` in plain floats."""
    worst = 0.0
    nrm = problem.normals.tolist()
    for c, n, f in zip(problem.contacts, nrm, forces, strict=True):
        N = _dot3(f, n)
        t = [f[a] - N * n[a] for a in range(3)]
        T = math.sqrt(_dot3(t, t))
        theta = math.atan2(T, N)
        if theta <= 1e-12:
            continue
        phi = math.atan(c.mu)
        if theta > phi * (1.0 + 1e-9) + 1e-12:
            return _INF
        if opening == "angle":
            sig = c.priority * theta / phi
        else:
            sig = c.priority * math.tan(min(theta, _HALF_PI)) / c.mu
        worst = max(worst, min(sig, c.priority))
    return worst
