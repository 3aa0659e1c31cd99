"""The opening problem of ONE stance of a few contacts (3 .. 12; cables, force limits) in plain
Python floats: :func:`solve_interior_scalar`.

The same formulation and algorithm as :mod:`forcedist.interior` (its module docstring has the
derivation), written for a single stance with the ``math`` module, lists and hand-unrolled 3 x 3
/ 7 x 7 algebra, so that an interior point iteration of a 4-contact stance costs about what 3,000
Python float additions do (~75 us on the quiet development machine) instead of the ~1 ms that
numpy's per-call overhead costs on arrays of one stance. The problem (Section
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
u_i = (N_i, T_i1, T_i2) = R_i^T F_i, B_i = A_i R_i (6 x 3)
(:func:`forcedist.scaled_stance.scale_stance`, shared with :mod:`forcedist.dual_scalar`). The
result is in the problem's frame and units; forces are the environment's on the robot
(n_i . F_i >= 0).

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
   or the Newton correction is :data:`forcedist.interior.POLISH_FROM` x max(:data:`CLOSE_FLOOR`,
   s) wide.
3. The KKT polish from the solved point nearest the root: Newton on the KKT system of
   ``min t`` on a guessed active set (:func:`forcedist.interior._polish` has the equations;
   4k + 7 + k m unknowns, one dense solve per step), the guesses of
   :data:`forcedist.interior.ZERO_RELS` in turn.

Certificates (the layout of :func:`forcedist.exact.solve_interior_one`, checked in plain floats
in the problem's units by the closed-form tests of :func:`forcedist.exact.verify_certificate`
with tighter tolerances, :mod:`forcedist.scaled_stance`): ``"kkt"`` (forces in equilibrium to
1e-10 of the load scale, inside every limit, U(f) = s*, multipliers lambda_i >= 0, and the
non-strict Farkas bound of the dual wrench L(y, z, zeta) >= s* - 5e-8 max(1, s*)),
``"separating_wrench"`` (L = +inf) or
``"zero"`` (s* = 0: forces along the normals, one more phase-one solve with every contact a ray,
where the polish declines the non-unique optimum of a search that ended at s* <= 1e-4). Stances
the kernel does not decide this way (a solve that does not converge, an unbounded squeeze, a
degenerate optimum the polish declines, no friction contact, fewer than :data:`MIN_CONTACTS` or
more than :data:`MAX_CONTACTS` contacts) return None: the caller's numpy path takes them. Loads
and priorities far from O(1) are the caller's to scale first (:func:`forcedist.units.normalised`,
as :func:`forcedist.exact.solve_exact` does).
"""

from __future__ import annotations

import logging
import math
from typing import NamedTuple

import numpy as np

from forcedist.dense_lu import lu_factor, lu_solve
from forcedist.interior import (
    BRACKET,
    COLD_BELOW,
    LATER_ITER,
    POLISH_FROM,
    POLISH_REG,
    SQUEEZE_CAP,
    ZERO_RELS,
)
from forcedist.opening import check_opening
from forcedist.problem import ContactProblem
from forcedist.result import ForceDistribution
from forcedist.scaled_stance import (
    ScaledStance,
    certified_optimum,
    limit_multipliers_in_problem_units,
    lower_bound_scalar,
    scale_stance,
    separating_result,
    wrench_in_problem_units,
)

__all__ = ["MAX_CONTACTS", "MIN_CONTACTS", "covers", "solve_interior_scalar"]

log = logging.getLogger(__name__)

#: The contact counts this kernel takes; other counts return None. Three contacts reach it only
#: where the three-contact kernels (:mod:`forcedist.exact_scalar`, :mod:`forcedist.exact_vector`)
#: do not apply: cables and force limits (a chimney's torque rows). Above 12 contacts the numpy
#: kernel's cost per iteration (call-bound, flat in k) catches up with this one's (linear in k):
#: measured on the hard family, interleaved, this kernel's median is 3x the numpy kernel's
#: speed at k = 4 .. 8 and 1.8x at k = 12 and 16, where it declines more stances (each then
#: paid twice) and its mean gain is only 1.2x.
MIN_CONTACTS = 3
MAX_CONTACTS = 12
_INF = math.inf
_HALF_PI = 0.5 * math.pi
_BIG = 1e30
#: The outer search hands over to the polish at a bracket (or Newton correction) of
#: POLISH_FROM x max(CLOSE_FLOOR, s) (relative to s: priorities over decades give s* << 1, and
#: the polish needs a start near the root relative to s*; forcedist.interior uses max(1, s)).
#: Measured: standard 6- and 8-contact stances with priorities in {0.01, 1, 30} declined 7 of
#: 12 -> 2 and 4 of 12, at ~5% more IPM iterations on the hard family.
CLOSE_FLOOR = 0.1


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


# -- second-order cone blocks (Q^3) --------------------------------------------------------------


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


def _opening(st: ScaledStance, t: float):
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


def _start(st: ScaledStance, c) -> _Point:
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


def _step(st: ScaledStance, c, p: _Point, kappa, tol):
    """One Mehrotra predictor-corrector step of the phase-one SOCP at the opening ``c``
    (:func:`forcedist.interior._ipm_step` for one stance, the 3-vectors and symmetric 3 x 3
    blocks unrolled into scalars). Returns (point, converged before the step, failed)."""
    k, m = st.k, st.m
    Bf, G, b, rho, fr, w = st.Bf, st.G, st.b, st.rho, st.fr, st.w
    u, delta, y, z, s, zeta = p
    y0, y1, y2, y3, y4, y5 = y
    q0, q1, q2, q3, q4, q5 = w
    margin = y0 * q0 + y1 * q1 + y2 * q2 + y3 * q3 + y4 * q4 + y5 * q5
    xs, zcs, r1s, rss = [], [], [], []
    rd = -1.0
    gap = 0.0
    r1_max = rs_max = 0.0
    for i in range(k):
        p00, p01, p02, p10, p11, p12, p20, p21, p22, p30, p31, p32, p40, p41, p42, p50, p51, p52 = (
            Bf[i]
        )
        u0, u1, u2 = u[i]
        q0 += p00 * u0 + p01 * u1 + p02 * u2
        q1 += p10 * u0 + p11 * u1 + p12 * u2
        q2 += p20 * u0 + p21 * u1 + p22 * u2
        q3 += p30 * u0 + p31 * u1 + p32 * u2
        q4 += p40 * u0 + p41 * u1 + p42 * u2
        q5 += p50 * u0 + p51 * u1 + p52 * u2
        v0 = p00 * y0 + p10 * y1 + p20 * y2 + p30 * y3 + p40 * y4 + p50 * y5
        v1 = p01 * y0 + p11 * y1 + p21 * y2 + p31 * y3 + p41 * y4 + p51 * y5
        v2 = p02 * y0 + p12 * y1 + p22 * y2 + p32 * y3 + p42 * y4 + p52 * y5
        Gi, bi, ri, si, zi_ = G[i], b[i], rho[i], s[i], zeta[i]
        rsi = []
        for j in range(m):
            g0, g1, g2 = Gi[j]
            zj = zi_[j]
            sj = si[j]
            v0 += g0 * zj
            v1 += g1 * zj
            v2 += g2 * zj
            e = sj + g0 * u0 + g1 * u1 + g2 * u2 + ri[j] * delta - bi[j]
            rsi.append(e)
            if abs(e) > rs_max:
                rs_max = abs(e)
            rd += ri[j] * zj
            gap += sj * zj
            margin -= zj * bi[j]
        ci = c[i]
        ki = kappa[i]
        z0, z1, z2 = z[i]
        if fr[i]:
            x0, x1, x2 = ci * u0 - delta * ki, u1, u2
            a0, a1, a2 = v0 - ci * z0, v1 - z1, v2 - z2
        else:
            x0, x1, x2 = u0 - delta * ki, 0.0, 0.0
            z1 = z2 = 0.0
            a0, a1, a2 = v0 - z0, 0.0, 0.0
        xs.append((x0, x1, x2))
        zcs.append((z0, z1, z2))
        r1s.append((a0, a1, a2))
        rss.append(rsi)
        rd += ki * z0
        gap += x0 * z0 + x1 * z1 + x2 * z2
        r1_max = max(r1_max, abs(a0), abs(a1), abs(a2))
    r3 = (q0, q1, q2, q3, q4, q5)
    mu_c = gap / (k + k * m)
    r1_max /= 1.0 + max(abs(y0), abs(y1), abs(y2), abs(y3), abs(y4), abs(y5))
    r3_max = max(abs(q0), abs(q1), abs(q2), abs(q3), abs(q4), abs(q5))
    primal_res = max(r3_max, rs_max)
    dual_res = max(r1_max, abs(rd))
    converged = max(primal_res, dual_res) <= 0.1 * tol and gap <= tol
    ad = abs(delta)
    if gap <= 0.2 * ad:
        converged |= primal_res <= 1e-3 * ad and delta > 0
        converged |= dual_res <= 1e-3 * ad and margin > 0 and delta < 0
    if converged:
        return p, True, False
    # Nesterov-Todd scaling, the eliminated blocks H_i^-1 and the 7 x 7 matrix (upper triangle)
    K = [0.0] * 21
    K6 = [0.0] * 6
    k66 = 0.0
    blocks = []
    sqrt = math.sqrt
    for i in range(k):
        x0, x1, x2 = xs[i]
        z0, z1, z2 = zcs[i]
        xn = sqrt(max(x0 * x0 - x1 * x1 - x2 * x2, 1e-300))
        zn = sqrt(max(z0 * z0 - z1 * z1 - z2 * z2, 1e-300))
        xb0, xb1, xb2 = x0 / xn, x1 / xn, x2 / xn
        zb0, zb1, zb2 = z0 / zn, z1 / zn, z2 / zn
        g2_ = 2.0 * sqrt(max(0.5 * (1.0 + xb0 * zb0 + xb1 * zb1 + xb2 * zb2), 1e-300))
        w0 = (zb0 + xb0) / g2_
        w1 = (zb1 - xb1) / g2_
        w2 = (zb2 - xb2) / g2_
        beta = sqrt(zn / xn)
        qq = 1.0 / (1.0 + w0)
        a11 = 1.0 + w1 * w1 * qq
        a12 = w1 * w2 * qq
        a22 = 1.0 + w2 * w2 * qq
        W00, W01, W02, W11, W12, W22 = (
            beta * w0,
            beta * w1,
            beta * w2,
            beta * a11,
            beta * a12,
            beta * a22,
        )
        ib = 1.0 / beta
        Wi = (ib * w0, -ib * w1, -ib * w2, ib * a11, ib * a12, ib * a22)
        lam = (
            W00 * x0 + W01 * x1 + W02 * x2,
            W01 * x0 + W11 * x1 + W12 * x2,
            W02 * x0 + W12 * x1 + W22 * x2,
        )
        S00 = W00 * W00 + W01 * W01 + W02 * W02
        S01 = W00 * W01 + W01 * W11 + W02 * W12
        S02 = W00 * W02 + W01 * W12 + W02 * W22
        S11 = W01 * W01 + W11 * W11 + W12 * W12
        S12 = W01 * W02 + W11 * W12 + W12 * W22
        S22 = W02 * W02 + W12 * W12 + W22 * W22
        ci = c[i]
        ki = kappa[i]
        H00, H01, H02, H11, H12, H22 = ci * ci * S00, ci * S01, ci * S02, S11, S12, S22
        Ga0 = Ga1 = Ga2 = 0.0
        Gi, ri, si, zi_ = G[i], rho[i], s[i], zeta[i]
        ratio = []
        for j in range(m):
            g0, g1, g2 = Gi[j]
            rj = zi_[j] / si[j]
            ratio.append(rj)
            if g0 != 0.0 or g1 != 0.0 or g2 != 0.0:
                H00 += rj * g0 * g0
                H01 += rj * g0 * g1
                H02 += rj * g0 * g2
                H11 += rj * g1 * g1
                H12 += rj * g1 * g2
                H22 += rj * g2 * g2
            e = ki * g0 / ci + ri[j]
            aj = rj * e
            Ga0 += aj * g0
            Ga1 += aj * g1
            Ga2 += aj * g2
            k66 -= rj * e * e
        if fr[i]:
            A_ = H11 * H22 - H12 * H12
            B_ = H02 * H12 - H01 * H22
            C_ = H01 * H12 - H02 * H11
            det = H00 * A_ + H01 * B_ + H02 * C_
            if det == 0.0 or not math.isfinite(det):
                return p, False, True
            rdet = 1.0 / det
            h00, h01, h02 = A_ * rdet, B_ * rdet, C_ * rdet
            h11 = (H00 * H22 - H02 * H02) * rdet
            h12 = (H01 * H02 - H00 * H12) * rdet
            h22 = (H00 * H11 - H01 * H01) * rdet
        else:
            h00, h01, h02, h11, h12, h22 = 1.0 / H00, 0.0, 0.0, 0.0, 0.0, 0.0
        HGa0 = h00 * Ga0 + h01 * Ga1 + h02 * Ga2
        HGa1 = h01 * Ga0 + h11 * Ga1 + h12 * Ga2
        HGa2 = h02 * Ga0 + h12 * Ga1 + h22 * Ga2
        k66 += Ga0 * HGa0 + Ga1 * HGa1 + Ga2 * HGa2
        Hq0, Hq1, Hq2 = HGa0 - ki / ci, HGa1, HGa2
        (
            p00,
            p01,
            p02,
            p10,
            p11,
            p12,
            p20,
            p21,
            p22,
            p30,
            p31,
            p32,
            p40,
            p41,
            p42,
            p50,
            p51,
            p52,
        ) = Bf[i]
        # rows of B_i H_i^-1 (H_i^-1 symmetric), then B_i H_i^-1 B_i^T (upper triangle) and B_i Hq_i
        e00 = p00 * h00 + p01 * h01 + p02 * h02
        e01 = p00 * h01 + p01 * h11 + p02 * h12
        e02 = p00 * h02 + p01 * h12 + p02 * h22
        K6[0] += p00 * Hq0 + p01 * Hq1 + p02 * Hq2
        e10 = p10 * h00 + p11 * h01 + p12 * h02
        e11 = p10 * h01 + p11 * h11 + p12 * h12
        e12 = p10 * h02 + p11 * h12 + p12 * h22
        K6[1] += p10 * Hq0 + p11 * Hq1 + p12 * Hq2
        e20 = p20 * h00 + p21 * h01 + p22 * h02
        e21 = p20 * h01 + p21 * h11 + p22 * h12
        e22 = p20 * h02 + p21 * h12 + p22 * h22
        K6[2] += p20 * Hq0 + p21 * Hq1 + p22 * Hq2
        e30 = p30 * h00 + p31 * h01 + p32 * h02
        e31 = p30 * h01 + p31 * h11 + p32 * h12
        e32 = p30 * h02 + p31 * h12 + p32 * h22
        K6[3] += p30 * Hq0 + p31 * Hq1 + p32 * Hq2
        e40 = p40 * h00 + p41 * h01 + p42 * h02
        e41 = p40 * h01 + p41 * h11 + p42 * h12
        e42 = p40 * h02 + p41 * h12 + p42 * h22
        K6[4] += p40 * Hq0 + p41 * Hq1 + p42 * Hq2
        e50 = p50 * h00 + p51 * h01 + p52 * h02
        e51 = p50 * h01 + p51 * h11 + p52 * h12
        e52 = p50 * h02 + p51 * h12 + p52 * h22
        K6[5] += p50 * Hq0 + p51 * Hq1 + p52 * Hq2
        K[0] += e00 * p00 + e01 * p01 + e02 * p02
        K[1] += e00 * p10 + e01 * p11 + e02 * p12
        K[2] += e00 * p20 + e01 * p21 + e02 * p22
        K[3] += e00 * p30 + e01 * p31 + e02 * p32
        K[4] += e00 * p40 + e01 * p41 + e02 * p42
        K[5] += e00 * p50 + e01 * p51 + e02 * p52
        K[6] += e10 * p10 + e11 * p11 + e12 * p12
        K[7] += e10 * p20 + e11 * p21 + e12 * p22
        K[8] += e10 * p30 + e11 * p31 + e12 * p32
        K[9] += e10 * p40 + e11 * p41 + e12 * p42
        K[10] += e10 * p50 + e11 * p51 + e12 * p52
        K[11] += e20 * p20 + e21 * p21 + e22 * p22
        K[12] += e20 * p30 + e21 * p31 + e22 * p32
        K[13] += e20 * p40 + e21 * p41 + e22 * p42
        K[14] += e20 * p50 + e21 * p51 + e22 * p52
        K[15] += e30 * p30 + e31 * p31 + e32 * p32
        K[16] += e30 * p40 + e31 * p41 + e32 * p42
        K[17] += e30 * p50 + e31 * p51 + e32 * p52
        K[18] += e40 * p40 + e41 * p41 + e42 * p42
        K[19] += e40 * p50 + e41 * p51 + e42 * p52
        K[20] += e50 * p50 + e51 * p51 + e52 * p52
        blocks.append(
            (
                (W00, W01, W02, W11, W12, W22),
                Wi,
                lam,
                (h00, h01, h02, h11, h12, h22),
                (Hq0, Hq1, Hq2),
                ratio,
            )
        )
    Km = [[0.0] * 7 for _ in range(7)]
    idx = 0
    for r in range(6):
        for q_ in range(r, 6):
            Km[r][q_] = Km[q_][r] = K[idx]
            idx += 1
        Km[r][6] = Km[6][r] = K6[r]
    Km[6][6] = k66
    fac = lu_factor(Km)
    if fac is None:
        return p, False, True
    ctx = (blocks, fac, r1s, r3, rss, rd)

    def direction(rc, rsc):
        return _direction(st, c, p, kappa, ctx, rc, rsc)

    def max_step(d):
        _du, _dd, _dy, dx, dz, ds, dzeta = d
        a = _BIG
        for i in range(k):
            a = min(a, _cone_step(xs[i], dx[i]), _cone_step(zcs[i], dz[i]))
            si, zi_, dsi, dzi = s[i], zeta[i], ds[i], dzeta[i]
            for j in range(m):
                if dsi[j] < 0:
                    a = min(a, -si[j] / dsi[j])
                if dzi[j] < 0:
                    a = min(a, -zi_[j] / dzi[j])
        return a

    lam_lam = []
    for blk in blocks:
        l0, l1, l2 = blk[2]
        lam_lam.append((l0 * l0 + l1 * l1 + l2 * l2, 2.0 * l0 * l1, 2.0 * l0 * l2))
    sz = [[s[i][j] * zeta[i][j] for j in range(m)] for i in range(k)]
    # predictor (affine scaling)
    d = direction([(-a, -b_, -c_) for a, b_, c_ in lam_lam], [[-a for a in row] for row in sz])
    if d is None:
        return p, False, True
    a_aff = min(1.0, max_step(d))
    _du, _dd, _dy, dx, dz, ds, dzeta = d
    gap_aff = 0.0
    for i in range(k):
        x0, x1, x2 = xs[i]
        z0, z1, z2 = zcs[i]
        d0, d1, d2 = dx[i]
        e0, e1, e2 = dz[i]
        gap_aff += (x0 + a_aff * d0) * (z0 + a_aff * e0) + (x1 + a_aff * d1) * (z1 + a_aff * e1)
        gap_aff += (x2 + a_aff * d2) * (z2 + a_aff * e2)
        si, zi_, dsi, dzi = s[i], zeta[i], ds[i], dzeta[i]
        for j in range(m):
            gap_aff += (si[j] + a_aff * dsi[j]) * (zi_[j] + a_aff * dzi[j])
    sigma = min(max((max(gap_aff, 0.0) / max(gap, 1e-300)) ** 3, 0.0), 1.0)
    # corrector with the second-order term, in the scaled space
    sm = sigma * mu_c
    rc = []
    for i in range(k):
        W00, W01, W02, W11, W12, W22 = blocks[i][0]
        V00, V01, V02, V11, V12, V22 = blocks[i][1]
        d0, d1, d2 = dx[i]
        e0, e1, e2 = dz[i]
        a0 = W00 * d0 + W01 * d1 + W02 * d2
        a1 = W01 * d0 + W11 * d1 + W12 * d2
        a2 = W02 * d0 + W12 * d1 + W22 * d2
        b0 = V00 * e0 + V01 * e1 + V02 * e2
        b1 = V01 * e0 + V11 * e1 + V12 * e2
        b2 = V02 * e0 + V12 * e1 + V22 * e2
        ll = lam_lam[i]
        rc.append(
            (
                sm - ll[0] - (a0 * b0 + a1 * b1 + a2 * b2),
                -ll[1] - (b0 * a1 + a0 * b1),
                -ll[2] - (b0 * a2 + a0 * b2),
            )
        )
    rsc = [[sm - sz[i][j] - ds[i][j] * dzeta[i][j] for j in range(m)] for i in range(k)]
    d = direction(rc, rsc)
    if d is None:
        return p, False, True
    alpha = min(1.0, 0.99 * max_step(d))
    if alpha < 0.2:
        # a short step (lost centrality): a centring step instead (sigma = 0.5, no corrector)
        hm = 0.5 * mu_c
        alt = direction(
            [(hm - a, -b_, -c_) for a, b_, c_ in lam_lam], [[hm - a for a in row] for row in sz]
        )
        if alt is not None:
            a_alt = min(1.0, 0.99 * max_step(alt))
            if a_alt > alpha:
                d, alpha = alt, a_alt
    if not math.isfinite(alpha) or alpha < 1e-12:
        return p, False, True
    du, ddelta, dy, _dx, dz, ds, dzeta = d
    new = _Point(
        [
            (a0 + alpha * d0, a1 + alpha * d1, a2 + alpha * d2)
            for (a0, a1, a2), (d0, d1, d2) in zip(u, du, strict=True)
        ],
        delta + alpha * ddelta,
        [y[r] + alpha * dy[r] for r in range(6)],
        [
            (a0 + alpha * d0, a1 + alpha * d1, a2 + alpha * d2)
            for (a0, a1, a2), (d0, d1, d2) in zip(z, dz, strict=True)
        ],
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
    Bf, G, rho, fr = st.Bf, st.G, st.rho, st.fr
    zeta, s = p.zeta, p.s
    blocks, fac, r1s, r3, rss, rd = ctx
    t0, t1, t2, t3, t4, t5 = r3
    top6 = 0.0
    rhs_d = -rd
    Hgs, rsc_s = [], []
    for i in range(k):
        W, _Wi, lam, h, Hq, _ratio = blocks[i]
        # arrow solve lam o d = rc_i
        l0, l1, l2 = lam
        r0, r1_, r2 = rc[i]
        det = max(l0 * l0 - l1 * l1 - l2 * l2, 1e-300)
        d0 = (l0 * r0 - l1 * r1_ - l2 * r2) / det
        d1 = (r1_ - l1 * d0) / l0
        d2 = (r2 - l2 * d0) / l0
        W00, W01, W02, W11, W12, W22 = W
        Wd0 = W00 * d0 + W01 * d1 + W02 * d2
        Wd1 = W01 * d0 + W11 * d1 + W12 * d2
        Wd2 = W02 * d0 + W12 * d1 + W22 * d2
        a0, a1, a2 = r1s[i]
        gv0 = -a0 + c[i] * Wd0
        gv1 = -a1 + Wd1
        gv2 = -a2 + Wd2
        Gi, ri, si, zi_, rsi, rci = G[i], rho[i], s[i], zeta[i], rss[i], rsc[i]
        e_i = []
        for j in range(m):
            e = (rci[j] + zi_[j] * rsi[j]) / si[j]
            e_i.append(e)
            g0, g1, g2 = Gi[j]
            gv0 -= g0 * e
            gv1 -= g1 * e
            gv2 -= g2 * e
            rhs_d -= ri[j] * e
        if not fr[i]:
            gv1 = gv2 = 0.0
        h00, h01, h02, h11, h12, h22 = h
        Hg0 = h00 * gv0 + h01 * gv1 + h02 * gv2
        Hg1 = h01 * gv0 + h11 * gv1 + h12 * gv2
        Hg2 = h02 * gv0 + h12 * gv1 + h22 * gv2
        rhs_d -= kappa[i] * Wd0
        top6 += Hq[0] * gv0 + Hq[1] * gv1 + Hq[2] * gv2
        p00, p01, p02, p10, p11, p12, p20, p21, p22, p30, p31, p32, p40, p41, p42, p50, p51, p52 = (
            Bf[i]
        )
        t0 += p00 * Hg0 + p01 * Hg1 + p02 * Hg2
        t1 += p10 * Hg0 + p11 * Hg1 + p12 * Hg2
        t2 += p20 * Hg0 + p21 * Hg1 + p22 * Hg2
        t3 += p30 * Hg0 + p31 * Hg1 + p32 * Hg2
        t4 += p40 * Hg0 + p41 * Hg1 + p42 * Hg2
        t5 += p50 * Hg0 + p51 * Hg1 + p52 * Hg2
        Hgs.append((Hg0, Hg1, Hg2))
        rsc_s.append(e_i)
    sol = lu_solve(fac, [t0, t1, t2, t3, t4, t5, top6 - rhs_d])
    y0, y1, y2, y3, y4, y5, dd = sol
    if not math.isfinite(y0 + y1 + y2 + y3 + y4 + y5 + dd):
        return None  # (an overflowing sum is a failure too)
    du, dx, dz, ds, dzeta = [], [], [], [], []
    for i in range(k):
        p00, p01, p02, p10, p11, p12, p20, p21, p22, p30, p31, p32, p40, p41, p42, p50, p51, p52 = (
            Bf[i]
        )
        b0 = p00 * y0 + p10 * y1 + p20 * y2 + p30 * y3 + p40 * y4 + p50 * y5
        b1 = p01 * y0 + p11 * y1 + p21 * y2 + p31 * y3 + p41 * y4 + p51 * y5
        b2 = p02 * y0 + p12 * y1 + p22 * y2 + p32 * y3 + p42 * y4 + p52 * y5
        _W, _Wi, _lam, h, Hq, _ratio = blocks[i]
        h00, h01, h02, h11, h12, h22 = h
        Hg0, Hg1, Hg2 = Hgs[i]
        u0 = Hg0 - Hq[0] * dd - (h00 * b0 + h01 * b1 + h02 * b2)
        u1 = Hg1 - Hq[1] * dd - (h01 * b0 + h11 * b1 + h12 * b2)
        u2 = Hg2 - Hq[2] * dd - (h02 * b0 + h12 * b1 + h22 * b2)
        ci = c[i]
        a0, a1, a2 = r1s[i]
        acc0, acc1, acc2 = b0 + a0, b1 + a1, b2 + a2
        Gi, ri, si, zi_, rsi, rci = G[i], rho[i], s[i], zeta[i], rss[i], rsc[i]
        if not fr[i]:
            u1 = u2 = 0.0
        dsi, dzi = [], []
        for j in range(m):
            g0, g1, g2 = Gi[j]
            dsj = -rsi[j] - (g0 * u0 + g1 * u1 + g2 * u2) - ri[j] * dd
            dzj = (rci[j] - zi_[j] * dsj) / si[j]
            dsi.append(dsj)
            dzi.append(dzj)
            acc0 += g0 * dzj
            acc1 += g1 * dzj
            acc2 += g2 * dzj
        du.append((u0, u1, u2))
        if fr[i]:
            dx.append((ci * u0 - dd * kappa[i], u1, u2))
            dz.append((acc0 / ci, acc1, acc2))
        else:
            dx.append((u0 - dd * kappa[i], 0.0, 0.0))
            dz.append((acc0, 0.0, 0.0))
        ds.append(dsi)
        dzeta.append(dzi)
    return du, dd, [y0, y1, y2, y3, y4, y5], dx, dz, ds, dzeta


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


def _demand(st: ScaledStance, u) -> float:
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


def _farkas(st: ScaledStance, y, zeta, strict: bool) -> float:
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


def _project(st: ScaledStance, u):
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
    fac = lu_factor(M)
    if fac is None:
        return None
    lam = lu_solve(fac, res)
    for i, a in cols:
        u[i][a] -= sum(st.B[i][r][a] * lam[r] for r in range(6))
    return u


# -- the KKT polish --------------------------------------------------------------------------------


def _tau(st: ScaledStance, t: float):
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


def _polish(st: ScaledStance, u0, t0, y0, zeta0, cone, zero, rows, max_iter=12):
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


def _polish_guess(st: ScaledStance, u0, t0, y0, zeta0, zero_rel):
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


def _search(st: ScaledStance, tol=1e-9, max_solves=16) -> _Search:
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
        closed = math.isfinite(width) and width <= POLISH_FROM * max(CLOSE_FLOOR, hi_a)
        closed |= math.isfinite(newton) and abs(newton - t) <= POLISH_FROM * max(CLOSE_FLOOR, t)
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


def covers(problem: ContactProblem) -> bool:
    """The stances this kernel takes: :data:`MIN_CONTACTS` .. :data:`MAX_CONTACTS` contacts, at
    least one with friction (mu_i > 0); :func:`solve_interior_scalar` returns None at once for
    the others."""
    return MIN_CONTACTS <= problem.num_contacts <= MAX_CONTACTS and bool(np.any(problem.mu > 0))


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
        certificate kinds ``"kkt"``, ``"zero"`` or ``"separating_wrench"``), or None.
    """
    opening = check_opening(opening)
    k = problem.num_contacts
    if not covers(problem):
        return None
    st, units = scale_stance(problem, opening == "angle")
    found = _search(st)
    if found.status == "infeasible":
        return _infeasible(problem, st, units, found, opening)
    if found.status != "open":
        log.debug("interior_scalar: search undecided (%d contacts)", k)
        return None
    u0, y0, zeta0, t0 = found.near
    for zero_rel in ZERO_RELS:
        got = _polish_guess(st, u0, t0, y0, zeta0, zero_rel)
        if got is not None:
            u, _U, _L, y, lam, zeta = got
            result = certified_optimum(
                problem, st, units, u, y, lam, zeta, opening, kernel="scalar"
            )
            if result is not None:
                return result
    if found.hi <= 1e-4:
        # s* ~ 0 (the polish declines the non-unique optimum): forces along the normals alone
        return _along_normals(problem, st, units, opening)
    log.debug("interior_scalar: every polish guess declined (%d contacts, U = %g)", k, found.hi)
    return None


def _along_normals(problem, st, units, opening):
    """The s* = 0 answer: one phase-one solve with every contact a ray (F_i = N_i n_i, the
    limit rows kept), projected onto exact equilibrium (``"zero"`` certificate), or None. Fewer
    than 6 rays never make the 6 x 6 block of the reduced system regular (k rank-one blocks):
    None (the caller's s* = 0 test, :func:`forcedist.zero_opening.normal_only_solution`, takes
    those by least squares)."""
    k = st.k
    if k < 6:
        return None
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
    return certified_optimum(
        problem, st, units, u, None, None, None, opening, kernel="scalar", zero=True
    )


# -- results in the problem's units, checked -------------------------------------------------------


def _infeasible(problem, st, units, found, opening):
    y = wrench_in_problem_units(found.y, units)
    caps, limits = limit_multipliers_in_problem_units(problem, found.zeta, units)
    if lower_bound_scalar(problem, y, caps, limits, opening, strict=True) != _INF:
        return None
    return separating_result(problem, y, caps, limits, opening, kernel="scalar")
