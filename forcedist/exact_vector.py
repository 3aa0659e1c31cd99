"""Exact three-contact optimum of many stances at once, one array per scalar: :func:`solve_vector`.

The algorithm of :mod:`forcedist.exact_scalar` (read its module docstring for the derivation)
vectorised over stances in structure-of-arrays form: every scalar of the plain-float
kernel becomes an (M,) array over the stances still being worked on, every per-contact scalar a
(3, M) array (contact first), so that one numpy call does the work of one float operation for all
stances and no (M, 3, 2) / einsum / per-stance LAPACK call appears in the iteration. Stances
leave the working set as soon as they are decided, so later iterations cost only what is left.

Frame and notation (scaled units: positions centred on their mean and divided by the contact
spread ``length = max_i |r_i - c|``, forces divided by ``load = |F_O| + |M_c| / length``):

* e = unit((r_2 - r_1) x (r_3 - r_1)), flipped so that sum_i n_i . e > 0; P = [b1 b2];
  rho_i = (x_i, y_i) = P^T r_i; h = e . r_i.
* Eq. (5): F_i . e = d_i fixed by equilibrium (Cramer's rule);
  F_i = d_i e + P g_i and ``sum_i L_i g_i = T = (G, m)``, L_i g = (g_x, g_y, x_i g_y - y_i g_x).
* Opening (Eq. 15): tau_i(t) = phi_i min(t, P_i) / P_i (angle) or atan(mu_i min(t, P_i) / P_i)
  (friction), c_i = 1 / sin^2 tau_i, support points g_i(v) = d_i (v - c_i nu n_p) / S.

Steps, each only on the stances the previous ones leave:

1. s* = 0 (``status = ZERO``): F_i = lambda_i n_i with lambda_i = d_i / b_i (the only normal-only
   candidate, Eq. 5), in-plane residual <= 1e-11 of the load, lambda_i >= -1e-13.
2. An empty section (``status = INFEASIBLE``, closed form): d_i < 0 while every force of the
   real cone i has F . e >= 0, or the mirror case; separating wrench of
   the empty-section certificate of :mod:`forcedist.exact_scalar`, checked in the units of the
   inputs by the stricter test of :func:`forcedist.exact_scalar._empty_section`.
   A plane below the apex of a cone (d_i < 0 with a non-empty section, one branch of a
   hyperbola) takes the other root of the support point (S -> -S, as in
   the support point of :mod:`forcedist.exact_scalar`); a stance with some d_i = 0 is left
   undecided.
3. Start (as :mod:`forcedist.exact_scalar`): one weighted least-squares step in Lagrangian
   form, weights (c_i / N_i)^2 with the normal forces N_i = d_i / b_i of the s* = 0 candidate;
   t0 the largest opening demand of its forces, u0 its Lagrange multiplier (normalised).
   Then the infeasibility test of step 7 with the three cheapest directions +-T/|T| and u0: a
   stance they separate (about half of the hard family's infeasible ones) skips steps 4-6,
   which cannot converge on it (2x fewer CPU seconds on the hard family, same verdicts).
4. One inactive contact first where its dual vector |L_j^T u0| is clearly the shortest
   (< 0.55 of the next): u = +-(y_j, -x_j, 1) / |.|, the scalar root of
   ``f(t) = sum_{i != j} h_i(L_i^T u; tau_i(t)) - u . T`` (f is non-decreasing, -inf where a
   section is empty at t: safeguarded Newton in the bracket (1e-6 max P, max P]), g_j from the
   two remaining equations.
5. Newton on the dual optimality conditions ``sum_i L_i g_i(L_i^T u; tau_i(t)) = T`` in (u, t),
   u on the unit sphere: the step solves ``K Q z + (dR/dt) dt = -R`` with Q an orthonormal basis
   of the tangent plane at u (K = sum_i L_i Hess h_i L_i^T has K u = 0, h_i being positively
   homogeneous; this is the bordered 4 x 4 system of :mod:`forcedist.exact_scalar` with the
   gauge row u . du = 0 eliminated), Cramer's rule, the step shortened to |dt| <= t / 2 and
   |du| <= 1/2, backtracking on |R| (up to 3 halvings,
   ``|R_new| <= (1 - 1e-4 alpha) |R|``; a stance whose line search fails leaves for step 7),
   u <- unit(u + alpha Q z).
6. All six one-inactive candidates (j = 1..3, both signs) of the stances left, in one stacked
   call. Every root is a lower bound on s*; the largest one is kept with its u.
7. Infeasible stances (``status = INFEASIBLE``): a direction u with
   ``u . T - H(u) > 1e-13 (1 + |T|)`` at the real cones among the six inactive directions,
   +-T/|T|, u0, Newton's last iterate and 26 fixed directions; last of all (after step 8, on
   the stances still undecided) the ascent of that concave function on the sphere
   (tangent-plane Newton, the projected gradient where that fails) from the best of them.
   y = the dual wrench of (u, kappa) with kappa moved into the polar cone by
   a relative 1e-12 .. 1e-6 (:func:`forcedist.exact_scalar._separating_from_direction`),
   checked in the units of the inputs.
8. Newton again (step 5, 12 iterations) from the largest one-inactive root of step 6, moved off
   the kink L_j^T u = 0 by 1e-2 (then 1e-1) towards the outward normal of C_j at the force g_j
   that root left outside its cone: a nearly inactive contact (lambda_j small, u* close to that
   root), where the first Newton stalls.

Every candidate passes the certificate of :func:`forcedist.exact_scalar._certify`, vectorised:
Newton converged (|R| <= 1e-13 (1 + |T|)), equilibrium residual <= 1e-10 of the load, every force
inside its real cone, U(f) = t to 1e-9, every active multiplier lambda_i = gamma |w_i| |F_i| > 0
(gamma normalises sum_i lambda_i tau_i'(s*) = 1; saturated cones have tau_i' = 0 and kappa_i moved
by sign(d_i) 1e-11 into the polar cone), an inactive force strictly inside its cone, |y . w| <= 1e-9
|y| |w|
and the Farkas bound L(y) >= U(f) - 1e-10 max(1, U(f)). What no step decides stays
``UNDECIDED`` for the caller's other paths (:func:`forcedist.interior.solve_interior`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forcedist.exact_scalar import _adjugate3

__all__ = ["INFEASIBLE", "OPTIMAL", "UNDECIDED", "ZERO", "VectorSolution", "solve_vector"]

UNDECIDED = 0
OPTIMAL = 1
ZERO = 2
INFEASIBLE = 3

_HALF_PI = 0.5 * np.pi
# 26 fixed directions (unit) for the separation search: the cube's corners, edges and faces
_GRID = [
    np.array((i, j, k)) / np.sqrt(i * i + j * j + k * k)
    for i in (-1, 0, 1)
    for j in (-1, 0, 1)
    for k in (-1, 0, 1)
    if (i, j, k) != (0, 0, 0)
]
_STEP_T = 0.5  # a Newton step changes t by at most this fraction of t (step 5)
_STEP_U = 0.5  # and turns u by at most ~this angle (rad)
_LINE_SEARCH = 3  # halvings of the first Newton's step (step 5)
_RESTART_ITER = 12  # Newton iterations of a restart (step 8)
_RESTART_OFFSETS = (1e-2, 1e-1)  # moves of u off the kink L_j^T u = 0 (step 8)
_CLEAR = 0.55  # |L_j^T u0| below this fraction of the next: contact j inactive first (step 4)


@dataclass(frozen=True)
class VectorSolution:
    """Output of :func:`solve_vector` (arrays over N stances; units of the inputs).

    Attributes:
        status: (N,) int, :data:`OPTIMAL` (KKT certificate), :data:`ZERO` (s* = 0),
            :data:`INFEASIBLE` (separating wrench) or :data:`UNDECIDED` (other fields NaN).
        opening_scale: (N,) s* = U(f), the largest opening demand of ``forces``.
        forces: (N, 3, 3) contact forces F_i, in equilibrium, on their cones at s*.
        cone_multipliers: (N, 3) lambda_i >= 0 (0 for an inactive contact), with
            sum_i lambda_i tau_i'(s*) = 1.
        dual_wrench: (N, 6) y = (y_F, y_M): the KKT multiplier of the equilibrium equations at
            an optimum, the separating wrench of an infeasible stance.
        lower: (N,) the non-strict Farkas bound L(y) (= s* to round-off) at an optimum.
        iterations: (N,) Newton iterations.
        inactive: (N,) the contact with multiplier 0 (-1: none).
    """

    status: np.ndarray
    opening_scale: np.ndarray
    forces: np.ndarray
    cone_multipliers: np.ndarray
    dual_wrench: np.ndarray
    lower: np.ndarray
    iterations: np.ndarray
    inactive: np.ndarray


def _cross(a, b):
    """a x b for (3, ...) arrays (component first)."""
    return np.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _norm(a):
    return np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


class _Set:
    """Per-stance constants of the stances being worked on, packed into two arrays so that
    taking a subset costs two fancy-index calls: per-contact fields (3, M) and per-stance
    fields (M,), read as attributes (views into the packed arrays)."""

    def __init__(self, contact=None, stance=None, *, _packed=None):
        if _packed is None:
            self._cn, self._sn = tuple(contact), tuple(stance)
            M = next(iter(stance.values())).shape[-1]
            self._C = np.stack([np.broadcast_to(contact[k], (3, M)) for k in self._cn])
            self._S = np.stack([np.broadcast_to(stance[k], (M,)) for k in self._sn])
        else:
            self._cn, self._sn, self._C, self._S = _packed
        for i, k in enumerate(self._cn):
            setattr(self, k, self._C[i])
        for i, k in enumerate(self._sn):
            setattr(self, k, self._S[i])

    @property
    def size(self) -> int:
        return self._S.shape[-1]

    def take(self, idx):
        return _Set(_packed=(self._cn, self._sn, self._C[..., idx], self._S[..., idx]))


def _openings(st, t, angle):
    """c_i, dc_i/dt (3, M) at opening scale t (M,) with saturation (t >= P_i: the real cone)."""
    free = t < st.P
    tt = np.minimum(t, st.P)
    if angle:
        s = np.sin(st.k * tt)
        c = 1.0 / (s * s)
        # dc/dt = -2 cos(tau) k / sin^3(tau), with cos(tau) = sqrt(1 - s^2) (0 < tau <= pi/2)
        dc = np.sqrt(1.0 - s * s) * c / s * st.m2k * free
    else:
        ms = st.k * tt
        ims = 1.0 / ms
        c = 1.0 + ims * ims
        dc = ims * ims * ims * st.m2k * free
    return c, dc


def _support(st, vx, vy, c):
    """Closed-form support points (the support point of :mod:`forcedist.exact_scalar`) of the three
    sections in directions v = (vx, vy) (3, M): (gx, gy, kappa, S, nu, A, valid). d_i > 0: the
    root kappa = (-B - S) / A where q decreases; d_i < 0 (a hyperbola branch, A > 0): the other
    root, with S replaced by -S in every formula (so that lambda = S / 2d stays > 0)."""
    a = st.npx * vx + st.npy * vy
    A = 1.0 - c * st.bb
    B = c * a * st.b
    C = vx * vx + vy * vy - c * a * a
    D = B * B - A * C
    S = np.sqrt(D)
    if np.all(st.sgn_d > 0.0):  # the common case: every plane above the apex
        kappa = np.where(B >= 0.0, (-B - S) / A, C / (S - B))
        nu = a - kappa * st.b
        valid = (D > 0.0) & (nu < 0.0) & np.isfinite(kappa)
    else:
        pos = st.sgn_d > 0.0
        # the stable forms of (-B - S) / A (d > 0) and (-B + S) / A (d < 0)
        up = B >= 0.0
        q = -(B + np.where(up, S, -S))
        kappa = np.where(up == pos, q / A, C / q)
        S = S * st.sgn_d
        nu = a - kappa * st.b
        valid = (D > 0.0) & (nu < 0.0) & np.isfinite(kappa) & (pos | (A > 0.0))
    f = st.d / S
    cn = c * nu
    gx = f * (vx - cn * st.npx)
    gy = f * (vy - cn * st.npy)
    return gx, gy, kappa, S, nu, A, valid


def _evaluate(st, u1, u2, u3, t, angle, jacobian=True, real=False):
    """Residual R = sum_i L_i g_i - T (3 arrays), |R| (inf outside the domain of H), the support
    points and (optionally) the Jacobian entries in (u, t). ``real``: t = inf, the real cones
    (any t >= max_i P_i)."""
    c, dc = _openings(st, t, angle)
    vx = u1 - st.y * u3
    vy = u2 + st.x * u3
    gx, gy, kappa, S, nu, A, valid = _support(st, vx, vy, c)
    ok = valid[0] & valid[1] & valid[2]
    if not real:
        ok &= (t > 0.0) & (t < st.t_max)
    R0 = gx[0] + gx[1] + gx[2] - st.Gx
    R1 = gy[0] + gy[1] + gy[2] - st.Gy
    mz = st.x * gy - st.y * gx
    R2 = mz[0] + mz[1] + mz[2] - st.m
    norm = np.sqrt(R0 * R0 + R1 * R1 + R2 * R2)
    norm = np.where(ok & np.isfinite(norm), norm, np.inf)
    sp = (gx, gy, kappa, S)
    if not jacobian:
        return norm, (R0, R1, R2), sp, None
    iS = 1.0 / S
    f = st.d * iS
    cbS = c * st.b * iS
    hAdS = 0.5 * A * iS / st.d
    qx = cbS * st.npx + hAdS * gx
    qy = cbS * st.npy + hAdS * gy
    fc = f * c
    fcx = fc * st.npx
    fcy = fc * st.npy
    h11 = f - fcx * st.npx + 2.0 * qx * gx
    h12 = qx * gy + qy * gx - fcx * st.npy
    h22 = f - fcy * st.npy + 2.0 * qy * gy
    k_c = -0.5 * nu * nu * iS
    qa = f * (c * st.b * k_c - nu) * dc
    qb = (st.b * nu + A * k_c) * iS * dc
    dgx = qa * st.npx + gx * qb
    dgy = qa * st.npy + gy * qb
    J00 = h11.sum(0)
    J01 = h12.sum(0)
    J11 = h22.sum(0)
    xh12 = st.x * h12
    yh12 = st.y * h12
    J02 = (xh12 - st.y * h11).sum(0)
    J12 = (st.x * h22 - yh12).sum(0)
    J22 = (st.y * (st.y * h11 - xh12) + st.x * (st.x * h22 - yh12)).sum(0)
    J03 = dgx.sum(0)
    J13 = dgy.sum(0)
    J23 = (st.x * dgy - st.y * dgx).sum(0)
    return norm, (R0, R1, R2), sp, (J00, J01, J02, J11, J12, J22, J03, J13, J23)


def _step(u1, u2, u3, R, J):
    """Newton step (du (3 arrays), dt): K Q z + j_t dt = -R, du = Q z (module docstring)."""
    J00, J01, J02, J11, J12, J22, J03, J13, J23 = J
    # an orthonormal basis (q, w) of the tangent plane at u
    use_x = np.abs(u1) <= np.abs(u2)
    ax = np.where(use_x, 0.0, u3)  # e_x x u = (0, -u3, u2); e_y x u = (u3, 0, -u1)
    ay = np.where(use_x, -u3, 0.0)
    az = np.where(use_x, u2, -u1)
    la = 1.0 / np.sqrt(ax * ax + ay * ay + az * az)
    qx, qy, qz = ax * la, ay * la, az * la
    wx, wy, wz = u2 * qz - u3 * qy, u3 * qx - u1 * qz, u1 * qy - u2 * qx
    # columns of the 3 x 3 system: K q, K w, j_t
    a0 = J00 * qx + J01 * qy + J02 * qz
    a1 = J01 * qx + J11 * qy + J12 * qz
    a2 = J02 * qx + J12 * qy + J22 * qz
    b0 = J00 * wx + J01 * wy + J02 * wz
    b1 = J01 * wx + J11 * wy + J12 * wz
    b2 = J02 * wx + J12 * wy + J22 * wz
    r0, r1, r2 = -R[0], -R[1], -R[2]
    # Cramer: det = a . (b x j), z_q = r . (b x j) / det, z_w = a . (r x j) / det, dt = a . (b x r)
    bj0 = b1 * J23 - b2 * J13
    bj1 = b2 * J03 - b0 * J23
    bj2 = b0 * J13 - b1 * J03
    det = a0 * bj0 + a1 * bj1 + a2 * bj2
    idet = 1.0 / det
    zq = (r0 * bj0 + r1 * bj1 + r2 * bj2) * idet
    zw = (
        a0 * (r1 * J23 - r2 * J13) + a1 * (r2 * J03 - r0 * J23) + a2 * (r0 * J13 - r1 * J03)
    ) * idet
    dt = (a0 * (b1 * r2 - b2 * r1) + a1 * (b2 * r0 - b0 * r2) + a2 * (b0 * r1 - b1 * r0)) * idet
    return zq * qx + zw * wx, zq * qy + zw * wy, zq * qz + zw * wz, dt


def _newton(st, u1, u2, u3, t, angle, max_iter, tol, line_search=3, alternative=None):
    """Damped Newton (module docstring, step 5) from (u, t). The full step is tried on every
    stance in one call; the stances it does not improve try ``alpha = 1/2 .. 1/2^line_search``
    in one stacked call (the first that passes is taken); a stance none passes stops. A start
    outside the domain of the support functions takes ``alternative(rows)`` (another u, 3
    arrays, for those stances) where given, then has its opening widened.

    Returns the final iterate (u, t), the support points there, converged (M,), alive (M,: not
    converged but still improving when ``max_iter`` ran out) and the iteration counts."""
    M = t.shape[0]
    out_u = [u1.copy(), u2.copy(), u3.copy()]
    out_t = t.copy()
    out_sp = [np.full((3, M), np.nan) for _ in range(4)]
    conv = np.zeros(M, dtype=bool)
    alive = np.zeros(M, dtype=bool)
    iters = np.zeros(M, dtype=int)
    norm, R, sp, J = _evaluate(st, u1, u2, u3, t, angle)

    def reevaluate(bad):
        """Evaluate again the stances ``bad`` (their u or t changed), in place."""
        bn, bR, bsp, bJ = _evaluate(st.take(bad), u1[bad], u2[bad], u3[bad], t[bad], angle)
        norm[bad] = bn
        for arr, val in zip(R + J, bR + bJ, strict=True):
            arr[bad] = val
        for arr, val in zip(sp, bsp, strict=True):
            arr[:, bad] = val

    norm = norm.copy()
    t = t.copy()
    bad = np.nonzero(~np.isfinite(norm))[0]
    if alternative is not None and bad.size:
        u1, u2, u3 = u1.copy(), u2.copy(), u3.copy()
        u1[bad], u2[bad], u3[bad] = alternative(bad)
        reevaluate(bad)
    for _ in range(6):  # a start outside the domain of H: widen the opening
        bad = np.nonzero(~np.isfinite(norm))[0]
        if bad.size == 0:
            break
        t[bad] = np.minimum(2.0 * t[bad], 0.9 * st.t_max[bad])
        reevaluate(bad)
    alphas = 0.5 ** np.arange(1, line_search + 1)
    todo = np.arange(M)
    for it in range(max_iter + 1):
        done = norm <= tol
        if np.any(done):
            gi = todo[done]
            conv[gi] = True
            for arr, val in zip(out_u, (u1, u2, u3), strict=True):
                arr[gi] = val[done]
            out_t[gi] = t[done]
            for arr, val in zip(out_sp, sp, strict=True):
                arr[:, gi] = val[:, done]
        keep = ~done & np.isfinite(norm)
        if it == max_iter or not np.any(keep):
            gi = todo[keep]
            alive[gi] = True
            for arr, val in zip(out_u, (u1, u2, u3), strict=True):
                arr[gi] = val[keep]
            out_t[gi] = t[keep]
            break
        if not np.all(keep):
            todo = todo[keep]
            st = st.take(keep)
            u1, u2, u3, t, norm = u1[keep], u2[keep], u3[keep], t[keep], norm[keep]
            tol = tol[keep]
            R = tuple(x[keep] for x in R)
            J = tuple(x[keep] for x in J)
            sp = tuple(x[:, keep] for x in sp)
        du1, du2, du3, dt = _step(u1, u2, u3, R, J)
        iters[todo] += 1
        finite = np.isfinite(du1) & np.isfinite(du2) & np.isfinite(du3) & np.isfinite(dt)
        du1, du2, du3, dt = (np.where(finite, x, 0.0) for x in (du1, du2, du3, dt))

        # the full step for all, in place of the old iterate
        # the step shortened to |dt| <= 0.5 t and |du| <= 0.5 (it left the domain of H, where a
        # section is unbounded in direction L_i^T u, on ~14% of the first steps)
        lim = np.minimum(
            _STEP_T * t / np.maximum(np.abs(dt), 1e-300),
            _STEP_U / np.maximum(np.sqrt(du1 * du1 + du2 * du2 + du3 * du3), 1e-300),
        )
        a0 = np.minimum(1.0, lim)
        du1, du2, du3, dt = du1 * a0, du2 * a0, du3 * a0, dt * a0
        state = ((u1, u2, u3), (du1, du2, du3), t, dt, norm, finite)
        good, (n1, n2, n3, nt), nn, nR, nsp, nJ = _trial(st, state, slice(None), 1.0, angle)
        nn = np.where(good, nn, np.inf)  # rejected: tried again below, else the stance stops
        pend = np.nonzero(~good & finite)[0]
        if pend.size:
            L = alphas.size
            rows = np.tile(pend, L)
            a_ = np.repeat(alphas, pend.size)
            ok, (v1, v2, v3, tt), tn, tR, tsp, tJ = _trial(st.take(rows), state, rows, a_, angle)
            okm = ok.reshape(L, pend.size)
            hit = np.any(okm, axis=0)
            first = np.argmax(okm, axis=0)[hit] * pend.size + np.nonzero(hit)[0]
            gi = pend[hit]
            for arr, val in zip((n1, n2, n3, nt, nn), (v1, v2, v3, tt, tn), strict=True):
                arr[gi] = val[first]
            for arr, val in zip(nR + nJ, tR + tJ, strict=True):
                arr[gi] = val[first]
            for arr, val in zip(nsp, tsp, strict=True):
                arr[:, gi] = val[:, first]
        # a stance whose line search failed keeps its last iterate as the output
        failed = ~np.isfinite(nn)
        if np.any(failed):
            gi = todo[failed]
            for arr, val in zip(out_u, (u1, u2, u3), strict=True):
                arr[gi] = val[failed]
            out_t[gi] = t[failed]
        u1, u2, u3, t, norm = n1, n2, n3, nt, nn
        R, J, sp = nR, nJ, nsp
    return out_u, out_t, out_sp, conv, alive, iters


def _trial(sub, state, rows, alpha, angle):
    """The Newton trial point u <- unit(u + alpha du), t <- t + alpha dt of the stances ``rows``
    (``sub`` their constants): (accepted, (u1, u2, u3, t), |R|, R, support points, J)."""
    (u1, u2, u3), (du1, du2, du3), t, dt, norm, finite = state
    v1 = u1[rows] + alpha * du1[rows]
    v2 = u2[rows] + alpha * du2[rows]
    v3 = u3[rows] + alpha * du3[rows]
    ln = 1.0 / np.sqrt(v1 * v1 + v2 * v2 + v3 * v3)
    v1, v2, v3 = v1 * ln, v2 * ln, v3 * ln
    tt = t[rows] + alpha * dt[rows]
    tn, tR, tsp, tJ = _evaluate(sub, v1, v2, v3, tt, angle)
    good = finite[rows] & (tn <= (1.0 - 1e-4 * alpha) * norm[rows])
    return good, (v1, v2, v3, tt), tn, tR, tsp, tJ


def _inactive_root(st, j, sign, t_start, angle, iterations=24, tol=1e-15):
    """Contact j (M,) inactive: the root t of f(t) = sum_{i != j} h_i(L_i^T u; tau_i(t)) - u . T,
    u = sign (y_j, -x_j, 1) / |.| (:func:`forcedist.exact_scalar._inactive_root`): safeguarded
    Newton in (1e-6 max P, max P], from t_start where it lies inside. Returns (u1, u2, u3, t,
    found (M,), support points at t, g_j = (gx, gy))."""
    M = j.shape[0]
    cols = np.arange(M)
    others = np.arange(3)[:, None] != j[None, :]
    rjx, rjy = st.x[j, cols], st.y[j, cols]
    ln = sign / np.sqrt(rjx * rjx + rjy * rjy + 1.0)
    u1, u2, u3 = rjy * ln, -rjx * ln, ln
    uT = u1 * st.Gx + u2 * st.Gy + u3 * st.m

    def f(s, t, sel):
        c, dc = _openings(s, t, angle)
        vx = u1[sel] - s.y * u3[sel]
        vy = u2[sel] + s.x * u3[sel]
        gx, gy, kappa, S, nu, _A, valid = _support(s, vx, vy, c)
        oth = others[:, sel]
        valid = np.all(valid | ~oth, axis=0)
        # an empty section (the plane misses the cone at tau_i(t): d_i b_i < 0 and
        # sin tau_i <= |b_i|): no solution at t, f = -inf (t < s*)
        empty = np.any(oth & (s.d * s.b < 0.0) & ~(c * s.bb < 1.0), axis=0)
        val = np.where(oth, s.d * kappa, 0.0).sum(0) - uT[sel]
        dval = np.where(oth, s.d * (-0.5 * nu * nu / S) * dc, 0.0).sum(0)
        val = np.where(valid & np.isfinite(val), val, np.inf)
        val = np.where(empty, -np.inf, val)
        return val, dval, (gx, gy, kappa, S)

    # f is non-decreasing: a bracket (lo, hi] shrinks around the root; an iterate with
    # |f| <= tol is a root (f(hi) >= 0 then holds; f(lo) < 0 is checked first)
    hi = np.max(st.P, axis=0)
    lo = 1e-6 * hi
    t = np.where((t_start > lo) & (t_start < hi), t_start, 0.5 * (lo + hi))
    found = np.zeros(M, dtype=bool)
    sp = [np.full((3, M), np.nan) for _ in range(4)]
    todo = np.nonzero(f(st, lo, np.arange(M))[0] < 0.0)[0]  # else no root in (lo, hi]
    scale = 1.0 + np.abs(uT)
    s, s_rows = st, np.arange(M)  # the working set, compacted when it has halved
    for _ in range(iterations):
        if todo.size == 0:
            break
        if todo.size < 0.5 * s_rows.size:
            s, s_rows = st.take(todo), todo
        pick = np.searchsorted(s_rows, todo)
        ft, dft, spt = f(s, t[s_rows], s_rows)
        ft, dft = ft[pick], dft[pick]
        tt = t[todo]
        done = np.isfinite(ft) & (np.abs(ft) <= tol * scale[todo])
        gi = todo[done]
        found[gi] = True
        for arr, val in zip(sp, spt, strict=True):
            arr[:, gi] = val[:, pick[done]]
        pos = ft > 0.0
        h_ = np.where(pos, tt, hi[todo])
        l_ = np.where(pos, lo[todo], tt)
        hi[todo], lo[todo] = h_, l_
        tn = tt - ft / dft
        bad = ~np.isfinite(tn) | ~(dft > 0.0) | (tn <= l_) | (tn >= h_)
        t[todo] = np.where(done, tt, np.where(bad, 0.5 * (l_ + h_), tn))
        todo = todo[~done & (h_ - l_ > 1e-15 * h_)]
    gx, gy = sp[0], sp[1]
    gjx = st.Gx - np.where(others, gx, 0.0).sum(0)
    gjy = st.Gy - np.where(others, gy, 0.0).sum(0)
    return u1, u2, u3, t, found, tuple(sp), (gjx, gjy)


def _certify(st, ct, u1, u2, u3, t, sp, j, gj, angle):
    """The certificate (module docstring) at (u, t) with support points ``sp`` (3, M) and
    inactive contact ``j`` (M,; -1: none) whose in-plane force is ``gj``. Returns (certified,
    s*, scaled forces (3 contacts, 3 axes, M), lambda (3, M), scaled y (6, M), lower)."""
    gx, gy, kappa, S = sp
    inactive = np.arange(3)[:, None] == j[None, :]
    if gj is not None:
        gx = np.where(inactive, gj[0], gx)
        gy = np.where(inactive, gj[1], gy)
    ex, ey, ez = ct.ex, ct.ey, ct.ez
    p1x, p1y, p1z = ct.p1x, ct.p1y, ct.p1z
    p2x, p2y, p2z = ct.p2x, ct.p2y, ct.p2z
    Fx = st.d * ex + gx * p1x + gy * p2x
    Fy = st.d * ey + gx * p1y + gy * p2y
    Fz = st.d * ez + gx * p1z + gy * p2z
    sx, sy, sz = ct.sx, ct.sy, ct.sz
    sFx = Fx.sum(0) + ct.fx
    sFy = Fy.sum(0) + ct.fy
    sFz = Fz.sum(0) + ct.fz
    sMx = (sy * Fz - sz * Fy).sum(0) + ct.mx
    sMy = (sz * Fx - sx * Fz).sum(0) + ct.my
    sMz = (sx * Fy - sy * Fx).sum(0) + ct.mz
    eq = np.maximum(
        np.maximum(np.maximum(np.abs(sFx), np.abs(sFy)), np.abs(sFz)),
        np.maximum(np.maximum(np.abs(sMx), np.abs(sMy)), np.abs(sMz)) / ct.spread,
    )
    nx, ny, nz = ct.nx, ct.ny, ct.nz
    N = Fx * nx + Fy * ny + Fz * nz
    tx, ty, tz = Fx - N * nx, Fy - N * ny, Fz - N * nz
    theta = np.arctan2(np.sqrt(tx * tx + ty * ty + tz * tz), N)
    tan_theta = np.tan(np.minimum(theta, _HALF_PI))
    dem = st.P * theta / ct.phi if angle else st.P * tan_theta / ct.mu
    upper = np.max(dem, axis=0)
    sat = t >= st.P
    frac = np.where(sat, 1.0, t / st.P)
    tau = ct.phi * frac if angle else np.arctan(ct.mu * frac)
    vx = u1 - st.y * u3
    vy = u2 + st.x * u3
    # saturated cones: kappa moved into the polar cone (towards the inside of its admissible
    # interval: up for d_i > 0, down for d_i < 0, a hyperbola branch)
    nudge = 1e-11 * (np.abs(kappa) + np.sqrt(vx * vx + vy * vy))
    kap = np.where(sat, kappa + np.where(st.d > 0.0, nudge, -nudge), kappa)
    kap = np.where(inactive, 0.0, kap)
    if angle:
        dtau = np.where(sat, 0.0, st.k)
    else:
        ms = st.k * t
        dtau = np.where(sat, 0.0, st.k / (1.0 + ms * ms))
    wx = p1x * vx + p2x * vy - kap * ex
    wy = p1y * vx + p2y * vy - kap * ey
    wz = p1z * vx + p2z * vy - kap * ez
    lam_raw = np.sqrt((wx * wx + wy * wy + wz * wz) * (Fx * Fx + Fy * Fy + Fz * Fz))
    lam_raw = np.where(inactive, 0.0, lam_raw)
    gamma = 1.0 / (lam_raw * dtau).sum(0)
    lam = gamma * lam_raw
    y = gamma * _dual_wrench(st, ct, u1, u2, u3, kap)
    yF, yM = y[:3], y[3:]
    yn = np.sqrt((y * y).sum(0))
    yw = (
        yF[0] * ct.fx
        + yF[1] * ct.fy
        + yF[2] * ct.fz
        + yM[0] * ct.mx
        + yM[1] * ct.my
        + yM[2] * ct.mz
    )
    lower = _bound(st, ct, y, yn, angle)
    certified = (
        (t > 0.0)
        & np.all(inactive | (S * st.d > 0.0), axis=0)
        & np.all(theta <= ct.phi * (1.0 + 1e-12), axis=0)
        & np.all(~inactive | (theta < tau * (1.0 - 1e-9)), axis=0)
        & np.any(~inactive & ~sat, axis=0)
        & (eq <= ct.eq_tol)
        & (np.abs(upper - t) <= 1e-9 * np.maximum(1.0, t))
        & (gamma > 0.0)
        & np.isfinite(gamma)
        & np.all(inactive | (lam > 0.0), axis=0)
        & np.isfinite(yn)
        & (np.abs(yw) <= 1e-9 * yn * ct.wn)
        & (lower >= upper - 1e-10 * np.maximum(1.0, upper))
    )
    forces = np.stack([Fx, Fy, Fz], axis=1)  # (3 contacts, 3 axes, M)
    return certified, upper, forces, lam, y, lower


def _dual_wrench(st, ct, u1, u2, u3, kap):
    """y (6, M) with A_i^T y = y_F + y_M x r_i = -(P v_i - kappa_i e), v_i = L_i^T u (scaled
    units; the dual wrench of :mod:`forcedist.exact_scalar`): with kappa_i = k0 + k1 . rho_i (the
    affine interpolant of the three kappa_i), y_M = -u_3 e + P (k1_y, -k1_x) and
    y_F = -P u_12 + k0 e - h (y_M,pl x e), y_M,pl = P (k1_y, -k1_x)."""
    ka, kb, kc = kap
    x1, x2, x3 = st.x
    y1, y2, y3 = st.y
    k1x = ((kb - ka) * (y3 - y1) - (kc - ka) * (y2 - y1)) / ct.det
    k1y = ((x2 - x1) * (kc - ka) - (x3 - x1) * (kb - ka)) / ct.det
    k0 = ka - k1x * x1 - k1y * y1
    ex, ey, ez = ct.ex, ct.ey, ct.ez
    plx = ct.p1x * k1y - ct.p2x * k1x
    ply = ct.p1y * k1y - ct.p2y * k1x
    plz = ct.p1z * k1y - ct.p2z * k1x
    cx_, cy_, cz_ = ply * ez - plz * ey, plz * ex - plx * ez, plx * ey - ply * ex
    return np.stack(
        [
            -(ct.p1x * u1 + ct.p2x * u2) + k0 * ex - ct.h * cx_,
            -(ct.p1y * u1 + ct.p2y * u2) + k0 * ey - ct.h * cy_,
            -(ct.p1z * u1 + ct.p2z * u2) + k0 * ez - ct.h * cz_,
            -u3 * ex + plx,
            -u3 * ey + ply,
            -u3 * ez + plz,
        ]
    )


def _separates(ct, yo):
    """(M,) bool: the dual wrench yo (6, M, units of the inputs) separates the load from the
    real cones, by the test of :func:`forcedist.bounds.lower_bound` (= +inf) made slightly
    stricter (as :func:`forcedist.exact_scalar._empty_section`): ``y . w > 1e-12 |y| |w|`` and
    every v_i = y_F + y_M x r_i has ``|v_i| <= 0.5e-14 max(1, |y|)`` or
    ``pi/2 - angle(v_i, n_i) >= atan(mu_i) + 1e-12``."""
    yn = np.sqrt((yo * yo).sum(0))
    F0 = np.stack([ct.Fx0, ct.Fy0, ct.Fz0])
    M0 = np.stack([ct.Mx0, ct.My0, ct.Mz0])
    wn = np.sqrt((F0 * F0).sum(0) + (M0 * M0).sum(0))
    ok = np.isfinite(yn) & (yn > 0.0)
    ok &= (yo[:3] * F0).sum(0) + (yo[3:] * M0).sum(0) > 1e-12 * yn * wn
    oF, oM = yo[:3], yo[3:]
    vx = oF[0] + oM[1] * ct.oz - oM[2] * ct.oy
    vy = oF[1] + oM[2] * ct.ox - oM[0] * ct.oz
    vz = oF[2] + oM[0] * ct.oy - oM[1] * ct.ox
    tiny = np.sqrt(vx * vx + vy * vy + vz * vz) <= 0.5e-14 * np.maximum(1.0, yn)
    vn = vx * ct.nx + vy * ct.ny + vz * ct.nz
    tx, ty, tz = vx - vn * ct.nx, vy - vn * ct.ny, vz - vn * ct.nz
    room = _HALF_PI - np.arctan2(np.sqrt(tx * tx + ty * ty + tz * tz), vn)
    return ok & np.all(tiny | (room >= ct.phi + 1e-12), axis=0)


def _bound(st, ct, y, yn, angle):
    """Non-strict Farkas bound L(y) of :func:`forcedist.bounds.lower_bound` (no caps) in scaled
    units, (M,): the largest s with every v_i = y_F + y_M x r_i in the dual of its cone at s."""
    sx, sy, sz = ct.sx, ct.sy, ct.sz
    vx = y[0] + y[4] * sz - y[5] * sy
    vy = y[1] + y[5] * sx - y[3] * sz
    vz = y[2] + y[3] * sy - y[4] * sx
    nx, ny, nz = ct.nx, ct.ny, ct.nz
    vn = vx * nx + vy * ny + vz * nz
    tx, ty, tz = vx - vn * nx, vy - vn * ny, vz - vn * nz
    room = _HALF_PI - np.arctan2(np.sqrt(tx * tx + ty * ty + tz * tz), vn)
    r0 = np.maximum(room, 0.0)
    lim = st.P * r0 / ct.phi if angle else st.P * np.tan(r0) / ct.mu
    lim = np.where(room >= ct.phi, np.inf, lim)
    lim = np.where(room < -1e-15, -np.inf, lim)
    tiny = np.sqrt(vx * vx + vy * vy + vz * vz) <= 1e-14 * np.maximum(1.0, yn)
    lim = np.where(tiny, np.inf, lim)
    return np.min(lim, axis=0)


def _to_original(y, ct):
    """A scaled dual wrench y (6, M) in the units of the inputs
    (:func:`forcedist.units.dual_to_original`)."""
    from forcedist.units import dual_to_original as _dual_to_original

    centre = np.stack([ct.cx, ct.cy, ct.cz], axis=-1)
    return _dual_to_original(y.T, centre, ct.length, ct.load).T


def solve_vector(
    positions,
    normals,
    mu,
    priorities,
    force,
    moment,
    opening: str = "angle",
    max_iter: int = 10,
    tol: float = 1e-13,
) -> VectorSolution:
    """Exact s*, forces and certificates of N three-contact stances (module docstring).

    Args:
        positions: (N, 3, 3) contact points; normals: (N, 3, 3) unit normals; mu (N, 3) with
            every mu_i > 0; priorities (N, 3) > 0; force, moment: (N, 3), the external wrench
            about the origin. Inputs must already be validated (no contact plane, NaN and
            non-positive values are the caller's to reject: :func:`forcedist.batch.solve_batch`).
        opening: ``"angle"`` (Eq. 15) or ``"friction"``.
        max_iter: Newton iterations; tol: its residual tolerance (scaled units, times 1 + |T|).

    Returns:
        :class:`VectorSolution`; ``UNDECIDED`` stances must be solved another way.
    """
    angle = opening == "angle"
    Nst = np.shape(positions)[0]
    status = np.zeros(Nst, dtype=np.int8)
    s_out = np.full(Nst, np.nan)
    forces = np.full((Nst, 3, 3), np.nan)
    lam_out = np.full((Nst, 3), np.nan)
    y_out = np.full((Nst, 6), np.nan)
    lower_out = np.full(Nst, np.nan)
    iters = np.zeros(Nst, dtype=int)
    inactive_out = np.full(Nst, -1)
    with np.errstate(all="ignore"):
        st, ct = _stances(positions, normals, mu, priorities, force, moment, angle)
        load = ct.load
        zero_load = load == 0.0
        status[zero_load] = ZERO
        s_out[zero_load] = 0.0
        forces[zero_load] = 0.0
        # -- 1. s* = 0: lambda_i = d_i / b_i
        d, bn, x, y = st.d, st.b, st.x, st.y
        lz = d / bn
        gxz, gyz = lz * st.npx, lz * st.npy
        R0 = gxz.sum(0) - st.Gx
        R1 = gyz.sum(0) - st.Gy
        R2 = (x * gyz - y * gxz).sum(0) - st.m
        wn = ct.wn
        zero = (
            ~zero_load
            & np.all(np.abs(bn) > 1e-9, axis=0)
            & np.all(lz >= -1e-13 * wn, axis=0)
            & (np.sqrt(R0 * R0 + R1 * R1 + R2 * R2) <= 1e-11 * wn)
        )
        gi = np.nonzero(zero)[0]
        status[gi] = ZERO
        s_out[gi] = 0.0
        lam = (np.maximum(lz[:, gi], 0.0) * load[gi]).T  # (G, 3 contacts)
        forces[gi] = lam[..., None] * np.stack([ct.nx, ct.ny, ct.nz], axis=-1)[:, gi].swapaxes(0, 1)
        # -- 2. an empty section (closed form)
        sin_phi = ct.mu / np.sqrt(1.0 + ct.mu * ct.mu)
        sg = np.where(bn > sin_phi, 1.0, np.where(bn < -sin_phi, -1.0, 0.0))
        bad = sg * d < 0.0
        cand = np.nonzero(~zero_load & ~zero & np.any(bad, axis=0))[0]
        if cand.size:
            ok, y_sep = _empty_section(st.take(cand), ct.take(cand), sg[:, cand], bad[:, cand])
            gi = cand[ok]
            status[gi] = INFEASIBLE
            y_out[gi] = y_sep[:, ok].T
        # -- the rest: every d_i != 0 (d_i < 0: a hyperbola branch on the far nappe)
        work = np.nonzero((status == UNDECIDED) & np.all(d != 0.0, axis=0) & (load > 0.0))[0]
        work = work[np.isfinite(load[work])]
        if work.size:
            _solve_rest(
                work,
                st.take(work),
                ct.take(work),
                angle,
                max_iter,
                tol,
                (status, s_out, forces, lam_out, y_out, lower_out, iters, inactive_out),
            )
    return VectorSolution(status, s_out, forces, lam_out, y_out, lower_out, iters, inactive_out)


def _stances(positions, normals, mu, priorities, force, moment, angle):
    """Units, the plane frame and Eq. (5) of N stances (module docstring), as the Newton
    constants ``st`` and the certificate constants ``ct`` (:class:`_Set`, scaled units; ``ct``
    also holds the inputs and the units: ``load``, ``length`` and the centre ``cx, cy, cz``)."""
    X = np.ascontiguousarray(np.asarray(positions, dtype=float).transpose(2, 1, 0))
    nrm = np.ascontiguousarray(np.asarray(normals, dtype=float).transpose(2, 1, 0))
    mu = np.ascontiguousarray(np.asarray(mu, dtype=float).T)
    P = np.ascontiguousarray(np.asarray(priorities, dtype=float).T)
    F0 = np.ascontiguousarray(np.asarray(force, dtype=float).T)
    M0 = np.ascontiguousarray(np.asarray(moment, dtype=float).T)
    # units: centre, spread, load
    c = X.mean(axis=1)  # (3 axes, N)
    rel = X - c[:, None, :]  # (3 axes, 3 contacts, N)
    length = np.sqrt(np.max((rel * rel).sum(0), axis=0))
    il = 1.0 / length
    s = rel * il
    Mc = M0 - _cross(c, F0)
    load = _norm(F0) + _norm(Mc) * il
    iF = 1.0 / load
    f = F0 * iF
    mom = Mc * (iF * il)
    # plane frame (Eq. 5)
    a = s[:, 1] - s[:, 0]
    b = s[:, 2] - s[:, 0]
    e = _cross(a, b)
    e = e / _norm(e)
    e = np.where((nrm.sum(1) * e).sum(0) < 0.0, -e, e)
    p1 = a / _norm(a)
    p2 = _cross(e, p1)
    x = (s * p1[:, None]).sum(0)  # (3 contacts, N)
    y = (s * p2[:, None]).sum(0)
    h = (s * e[:, None]).sum(0).mean(0)
    Gx = -(p1 * f).sum(0)
    Gy = -(p2 * f).sum(0)
    m = -(e * mom).sum(0)
    q0 = -(e * f).sum(0)
    q1 = h * Gx + (p2 * mom).sum(0)
    q2 = h * Gy - (p1 * mom).sum(0)
    x1, x2, x3 = x
    y1, y2, y3 = y
    det = (x2 - x1) * (y3 - y1) - (x3 - x1) * (y2 - y1)
    d = np.stack(
        [
            (q0 * (x2 * y3 - x3 * y2) + q1 * (y2 - y3) + q2 * (x3 - x2)) / det,
            (q0 * (x3 * y1 - x1 * y3) + q1 * (y3 - y1) + q2 * (x1 - x3)) / det,
            (q0 * (x1 * y2 - x2 * y1) + q1 * (y1 - y2) + q2 * (x2 - x1)) / det,
        ]
    )
    npx = (nrm * p1[:, None]).sum(0)
    npy = (nrm * p2[:, None]).sum(0)
    bn = (nrm * e[:, None]).sum(0)
    phi = np.arctan(mu)
    k = phi / P if angle else mu / P
    # scaled equilibrium tolerance: spread and load of the scaled stance (both ~1)
    spread = np.sqrt(np.max((s * s).sum(0), axis=0))
    rm = mom - _cross(s.mean(axis=1), f)
    eq_tol = 1e-10 * np.maximum(_norm(f) + _norm(rm) / spread, 1e-300)
    st = _Set(
        {
            "x": x,
            "y": y,
            "npx": npx,
            "npy": npy,
            "b": bn,
            "bb": bn * bn,
            "d": d,
            "k": k,
            "P": P,
            "m2k": -2.0 * k,
            "sgn_d": np.sign(d),
        },
        {"t_max": np.max(P, axis=0) * (1.0 - 1e-12), "Gx": Gx, "Gy": Gy, "m": m},
    )
    ct = _Set(
        {
            "sx": s[0],
            "sy": s[1],
            "sz": s[2],
            "nx": nrm[0],
            "ny": nrm[1],
            "nz": nrm[2],
            "phi": phi,
            "mu": mu,
            "ox": X[0],
            "oy": X[1],
            "oz": X[2],
        },
        {
            "ex": e[0],
            "ey": e[1],
            "ez": e[2],
            "p1x": p1[0],
            "p1y": p1[1],
            "p1z": p1[2],
            "p2x": p2[0],
            "p2y": p2[1],
            "p2z": p2[2],
            "fx": f[0],
            "fy": f[1],
            "fz": f[2],
            "mx": mom[0],
            "my": mom[1],
            "mz": mom[2],
            "h": h,
            "det": det,
            "spread": spread,
            "eq_tol": eq_tol,
            "wn": np.sqrt((f * f).sum(0) + (mom * mom).sum(0)),
            "Fx0": F0[0],
            "Fy0": F0[1],
            "Fz0": F0[2],
            "Mx0": M0[0],
            "My0": M0[1],
            "Mz0": M0[2],
            "load": load,
            "length": length,
            "cx": c[0],
            "cy": c[1],
            "cz": c[2],
        },
    )
    return st, ct


def _empty_section(st, ct, sg, bad):
    """Separating wrench of an empty section (:func:`forcedist.exact_scalar._empty_section`),
    vectorised: kappa_i = s_i at the offending contacts, eps s_i elsewhere, u = 0; checked in
    the units of the inputs by :func:`_separates`. Returns (ok (M,), y (6, M))."""
    d = st.d
    gain = np.where(bad, -sg * d, 0.0).sum(0)
    cost = np.where(bad, 0.0, np.abs(d)).sum(0)
    eps = np.minimum(1e-3, 0.25 * gain / np.maximum(cost, 1e-300))
    kap = np.where(bad, sg, eps * sg)
    zero = np.zeros(d.shape[1])
    yo = _to_original(_dual_wrench(st, ct, zero, zero, zero, kap), ct)
    return (-(kap * d).sum(0) > 0.0) & _separates(ct, yo), yo


def _solve_rest(work, st, ct, angle, max_iter, tol, out):
    """Steps 3-8 of the module docstring on the stances ``work`` (every d_i != 0)."""
    status, s_out, forces, lam_out, y_out, lower_out, iters, inactive_out = out
    M = work.size
    x, y, d, npx, npy, bn = st.x, st.y, st.d, st.npx, st.npy, st.b
    Gx, Gy, m = st.Gx, st.Gy, st.m
    f = np.stack([ct.fx, ct.fy, ct.fz])
    cw = 1.0 / st.k

    # -- 3. start: one weighted least-squares step in Lagrangian form (exact_scalar's start):
    # minimise sum_i w_i Q_i(g_i) / 2 over the equilibrium forces, Q_i the squared tangential
    # force, w_i = (c_i / N_i)^2 with N_i = d_i / b_i (the s* = 0 candidate, floored at 5% of the
    # mean load); g_i = l_i n_p + A_i^-1 L_i^T mu / w_i, A_i^-1 = I + n_p n_p^T / b_i^2, and
    # (sum_i L_i A_i^-1 L_i^T / w_i) mu = T - sum_i L_i l_i n_p; u0 = mu / |mu|
    Nbar = np.maximum(_norm(f) / 3.0, 1e-12)
    floor = 0.05 * Nbar
    with np.errstate(divide="ignore", invalid="ignore"):
        w = cw / np.maximum(np.where(bn > 0.0, d / bn, 0.0), floor)
        wmax = np.max(w, axis=0)
        good = (wmax > 0.0) & np.isfinite(wmax)
        iw = (wmax / w) ** 2
    beta = 1.0 / np.maximum(bn * bn, 1e-6)  # b_i -> 0 (a normal in the contact plane)
    e11 = 1.0 + npx * npx * beta
    e12 = npx * npy * beta
    e22 = 1.0 + npy * npy * beta
    l0 = d * bn * (1.0 + (npx * npx + npy * npy) * beta)  # A_i^-1 (d_i b_i n_p) = l0 n_p
    g0x, g0y = l0 * npx, l0 * npy
    c1 = x * e12 - y * e11  # rows of L_i A_i^-1: (e11, e12), (e12, e22), (c1, c2)
    c2 = x * e22 - y * e12
    u1, u2, u3 = _solve3_sym(
        (iw * e11).sum(0),
        (iw * e12).sum(0),
        (iw * c1).sum(0),
        (iw * e22).sum(0),
        (iw * c2).sum(0),
        (iw * (x * c2 - y * c1)).sum(0),
        Gx - g0x.sum(0),
        Gy - g0y.sum(0),
        m - (x * g0y - y * g0x).sum(0),
    )
    vx = u1 - y * u3
    vy = u2 + x * u3
    gx = g0x + iw * (e11 * vx + e12 * vy)
    gy = g0y + iw * (e12 * vx + e22 * vy)
    N = d * bn + npx * gx + npy * gy
    rh = np.sqrt(np.maximum(d * d + gx * gx + gy * gy - N * N, 0.0))
    th = np.arctan2(rh, N)
    dem = cw * th if angle else cw * np.tan(np.minimum(th, 1.5))
    t0 = np.max(dem, axis=0)
    lu = np.sqrt(u1 * u1 + u2 * u2 + u3 * u3)
    good &= np.isfinite(lu) & (lu > 0.0) & np.isfinite(t0)
    u1, u2, u3 = u1 / lu, u2 / lu, u3 / lu
    it0 = 1.0 / np.maximum(t0, 1e-300)

    def outward_start(rows):
        """The fallback start of the stances ``rows`` where u0 leaves a support function's
        domain (a section unbounded in direction L_i^T u0, e.g. a normal near the contact
        plane): the least-squares fit of the sections' outward normals grad theta_i at the
        start forces, lambda_i = (demand_i / t0)^3
        (:func:`forcedist.exact_scalar._gradient_dual`)."""
        Nr, rr, npxr, npyr, xr, yr = (
            N[:, rows],
            rh[:, rows],
            npx[:, rows],
            npy[:, rows],
            x[:, rows],
            y[:, rows],
        )
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            lam = (dem[:, rows] * it0[rows]) ** 3
            lam = np.maximum(lam, 1e-3 * np.max(lam, axis=0))
            irh = 1.0 / np.maximum(rr, 1e-300)
            nux = Nr * (gx[:, rows] - Nr * npxr) * irh - rr * npxr
            nuy = Nr * (gy[:, rows] - Nr * npyr) * irh - rr * npyr
            sc = lam / np.maximum(np.sqrt(nux * nux + nuy * nuy), 1e-300)
            a1, a2 = (sc * nux).sum(0) / 3.0, (sc * nuy).sum(0) / 3.0
            a3 = (xr * sc * nuy - yr * sc * nux).sum(0) / (xr * xr + yr * yr).sum(0)
            la = np.sqrt(a1 * a1 + a2 * a2 + a3 * a3)
            return a1 / la, a2 / la, a3 / la

    t0 = np.maximum(t0, 1e-6)
    # the likely inactive contact: the shortest dual vector L_j^T u0, signed like u0
    vn = np.sqrt((u1 - y * u3) ** 2 + (u2 + x * u3) ** 2)
    order = np.argsort(vn, axis=0)
    cols = np.arange(M)
    jf = order[0]
    sf = np.where(u1 * y[jf, cols] - u2 * x[jf, cols] + u3 >= 0.0, 1.0, -1.0)
    vs = np.take_along_axis(vn, order, axis=0)
    clear = good & (vs[0] < _CLEAR * vs[1])
    decided = ~good
    tol_abs = tol * (1.0 + np.sqrt(Gx * Gx + Gy * Gy + m * m))

    def record(rows, cert, j):
        """Certified candidates of the stances ``rows`` (indices into the working set)."""
        certified, upper, Fs, lam_c, y_c, lower = cert
        ok = np.nonzero(certified)[0]
        gl = rows[ok]
        decided[gl] = True
        g = work[gl]
        status[g] = OPTIMAL
        s_out[g] = upper[ok]
        forces[g] = (Fs[:, :, ok] * ct.load[gl]).transpose(2, 0, 1)
        lam_out[g] = lam_c[:, ok].T
        y_out[g] = _to_original(y_c[:, ok], ct.take(gl)).T
        lower_out[g] = lower[ok]
        inactive_out[g] = j[ok]

    def certify_converged(rows, sub, v, t, sp, conv):
        """The certificate of the stances ``rows`` whose Newton converged (no inactive
        contact), recorded where it holds."""
        ci = np.nonzero(conv)[0]
        if ci.size == 0:
            return
        none = np.full(ci.size, -1)
        spc = tuple(a_[:, ci] for a_ in sp)
        v1, v2, v3 = (x[ci] for x in v)
        cert = _certify(sub.take(ci), ct.take(rows[ci]), v1, v2, v3, t[ci], spc, none, None, angle)
        record(rows[ci], cert, none)

    def try_inactive(rows, j, sign):
        if rows.size == 0:
            return
        sub = st.take(rows)
        u1_, u2_, u3_, t_, found, sp, gj = _inactive_root(sub, j, sign, t0[rows], angle)
        fi = np.nonzero(found)[0]
        if fi.size == 0:
            return
        sub = sub.take(fi)
        sp = tuple(a_[:, fi] for a_ in sp)
        gj = (gj[0][fi], gj[1][fi])
        cert = _certify(
            sub, ct.take(rows[fi]), u1_[fi], u2_[fi], u3_[fi], t_[fi], sp, j[fi], gj, angle
        )
        record(rows[fi], cert, j[fi])
        # the largest root so far (a lower bound on s*) and its direction: a restart point
        # (``rows`` may repeat a stance: the candidates are taken in increasing t, so that the
        # last, largest one is kept)
        cand = np.nonzero(~cert[0])[0]
        cand = cand[np.argsort(t_[fi][cand], kind="stable")]
        cand = cand[t_[fi][cand] > best_t[rows[fi][cand]]]
        bi = rows[fi][cand]
        best_t[bi] = t_[fi][cand]
        best_u[:, bi] = np.stack([u1_[fi], u2_[fi], u3_[fi]])[:, cand]
        best_j[bi] = j[fi][cand]
        best_g[:, bi] = np.stack(gj)[:, cand]

    best_t = np.full(M, -np.inf)
    best_u = np.full((3, M), np.nan)
    best_j = np.zeros(M, dtype=int)
    best_g = np.full((2, M), np.nan)

    # -- 3b. infeasible stances, the cheap directions first (+-T/|T| and u0, step 7's test):
    # a stance they separate skips Newton and the one-inactive roots, which cannot converge on
    # it (about half of the hard family's infeasible stances)
    rows = np.nonzero(good)[0]
    if rows.size:
        sub, csub = st.take(rows), ct.take(rows)
        Tn = np.sqrt(Gx[rows] ** 2 + Gy[rows] ** 2 + m[rows] ** 2)
        cands = [np.stack([Gx[rows], Gy[rows], m[rows]]) / (sg * Tn) for sg in (1.0, -1.0)]
        cands.append(np.stack([u1[rows], u2[rows], u3[rows]]))
        ok, y_sep, _best = _separate(sub, csub, cands)
        g = work[rows[ok]]
        status[g] = INFEASIBLE
        y_out[g] = y_sep[:, ok].T
        decided[rows[ok]] = True
    # -- 4. one inactive contact first where it is clearly the likely one
    rows = np.nonzero(clear & ~decided)[0]
    try_inactive(rows, jf[rows], sf[rows])
    # -- 5. Newton
    u_last = np.stack([u1, u2, u3])
    t_last = t0.copy()
    still = np.zeros(M, dtype=bool)  # still improving when the iterations ran out
    rows = np.nonzero(~decided)[0]
    if rows.size:
        sub = st.take(rows)
        (v1, v2, v3), tN, sp, conv, alive, it = _newton(
            sub,
            u1[rows],
            u2[rows],
            u3[rows],
            t0[rows],
            angle,
            max_iter,
            tol_abs[rows],
            _LINE_SEARCH,
            lambda bad: outward_start(rows[bad]),
        )
        iters[work[rows]] = it
        u_last[:, rows] = np.stack([v1, v2, v3])
        t_last[rows] = tN
        still[rows] = alive
        certify_converged(rows, sub, (v1, v2, v3), tN, sp, conv)

    # -- 6. all one-inactive candidates (contacts j, both signs), in one stacked call
    rows = np.nonzero(~decided & good)[0]
    if rows.size:
        js, signs, rs = [], [], []
        for jj in range(3):
            for sg in (1.0, -1.0):
                # (jf, sf) of the clear stances was tried in step 4
                keep = ~(clear[rows] & (jf[rows] == jj) & (sf[rows] == sg))
                rs.append(rows[keep])
                js.append(np.full(keep.sum(), jj))
                signs.append(np.full(keep.sum(), sg))
        try_inactive(np.concatenate(rs), np.concatenate(js), np.concatenate(signs))
    # -- 7. infeasible: a direction u with u . T > H(u) at the real cones (a separating wrench);
    # the ascent from the best of them after step 8, on the stances still left
    best_dir = np.full((3, M), np.nan)
    rows = np.nonzero(~decided & good)[0]
    if rows.size:
        sub, csub = st.take(rows), ct.take(rows)
        cands = [_inactive_u(sub, j, sg) for j in range(3) for sg in (1.0, -1.0)]
        Tn = np.sqrt(Gx[rows] ** 2 + Gy[rows] ** 2 + m[rows] ** 2)
        cands += [np.stack([Gx[rows], Gy[rows], m[rows]]) / (sg * Tn) for sg in (1.0, -1.0)]
        cands += [u_last[:, rows], np.stack([u1[rows], u2[rows], u3[rows]])]
        cands += [np.broadcast_to(g, (rows.size, 3)).T for g in _GRID]
        ok, y_sep, best_dir[:, rows] = _separate(sub, csub, cands)
        g = work[rows[ok]]
        status[g] = INFEASIBLE
        y_out[g] = y_sep[:, ok].T
        decided[rows[ok]] = True
    # -- 8. Newton again: from the best one-inactive root, moved off the kink L_j^T u = 0
    # towards the outward normal of C_j at the force g_j it left outside (a nearly inactive
    # contact: lambda_j small, u* close to that root); and on from the last iterate where the
    # first Newton was still improving when its iterations ran out
    for eps in _RESTART_OFFSETS:
        cont = np.nonzero(~decided & still)[0]
        rows = np.nonzero(~decided & ~still & np.isfinite(best_t))[0]
        if rows.size + cont.size == 0:
            break
        j = best_j[rows]
        gx_, gy_ = best_g[0, rows], best_g[1, rows]
        npx_, npy_ = npx[j, rows], npy[j, rows]
        N_ = d[j, rows] * bn[j, rows] + npx_ * gx_ + npy_ * gy_
        rh_ = np.sqrt(np.maximum(d[j, rows] ** 2 + gx_ * gx_ + gy_ * gy_ - N_ * N_, 1e-300))
        nx_ = N_ * (gx_ - N_ * npx_) / rh_ - rh_ * npx_
        ny_ = N_ * (gy_ - N_ * npy_) / rh_ - rh_ * npy_
        ln_ = eps / np.sqrt(nx_ * nx_ + ny_ * ny_)
        w1 = np.concatenate([best_u[0, rows] + ln_ * nx_, u_last[0, cont]])
        w2 = np.concatenate([best_u[1, rows] + ln_ * ny_, u_last[1, cont]])
        w3 = np.concatenate([best_u[2, rows], u_last[2, cont]])
        tw = np.concatenate([best_t[rows], t_last[cont]])
        still[cont] = False  # continued once
        rows = np.concatenate([rows, cont])
        lw = np.sqrt(w1 * w1 + w2 * w2 + w3 * w3)
        sub = st.take(rows)
        (v1, v2, v3), tN, sp, conv, _alive, it = _newton(
            sub, w1 / lw, w2 / lw, w3 / lw, tw, angle, _RESTART_ITER, tol_abs[rows]
        )
        iters[work[rows]] += it
        certify_converged(rows, sub, (v1, v2, v3), tN, sp, conv)
    rows = np.nonzero(~decided & good & np.isfinite(best_dir[0]))[0]
    if rows.size:
        ok, y_sep = _ascent(st.take(rows), ct.take(rows), best_dir[:, rows], angle)
        g = work[rows[ok]]
        status[g] = INFEASIBLE
        y_out[g] = y_sep[:, ok].T
        decided[rows[ok]] = True


def _inactive_u(st, j, sign):
    """u (3, M) with L_j^T u = 0: u = sign (y_j, -x_j, 1) / |.| (the moment about r_j)."""
    rjx, rjy = st.x[j], st.y[j]
    ln = sign / np.sqrt(rjx * rjx + rjy * rjy + 1.0)
    return np.stack([rjy * ln, -rjx * ln, np.broadcast_to(ln, rjx.shape)])


def _separate(st, ct, cands):
    """Certified infeasibility from candidate directions (a list of (3, M) unit vectors), all
    evaluated in one stacked call at the real cones (as
    :func:`forcedist.exact_scalar._separating_from_direction`): where ``gap = u . T - H(u) >
    1e-13 (1 + |T|)`` (contacts with L_i^T u = 0 contribute h_i = 0), y = :func:`_dual_wrench`
    (u, kappa') with kappa'_i = kappa_i + sign(d_i) beta (|kappa_i| + |v_i|) (kappa'_i = beta
    s_i where v_i = 0), beta = 1e-12, 1e-10, 1e-8, 1e-6: -A_i^T y lies strictly in the polar of
    the real cone and ``y . w = gap - O(beta) > 0`` (Farkas), checked in the units of the inputs
    (:func:`_separates`). Returns (ok (M,), y (6, M), units of the inputs)."""
    M = st.size
    C = len(cands)
    rows = np.tile(np.arange(M), C)
    sub = st.take(rows)
    u1, u2, u3 = np.concatenate(cands, axis=1)
    mu = ct.mu[:, rows]
    c = 1.0 + 1.0 / (mu * mu)
    vx = u1 - sub.y * u3
    vy = u2 + sub.x * u3
    _gx, _gy, kappa, _S, _nu, _A, valid = _support(sub, vx, vy, c)
    vn = np.sqrt(vx * vx + vy * vy)
    zero = vn <= 1e-12
    valid = np.all(valid | zero, axis=0)
    h = np.where(zero, 0.0, sub.d * kappa)
    Tn = np.sqrt(sub.Gx**2 + sub.Gy**2 + sub.m**2)
    gap = u1 * sub.Gx + u2 * sub.Gy + u3 * sub.m - h.sum(0)
    try_ = valid & np.isfinite(gap) & (gap > 1e-13 * (1.0 + Tn))
    sin_phi = mu / np.sqrt(1.0 + mu * mu)
    sg = np.where(sub.b > sin_phi, 1.0, np.where(sub.b < -sin_phi, -1.0, 0.0))
    # the best candidate of each stance (largest finite gap): the ascent's start
    gm = np.where(valid & np.isfinite(gap), gap, -np.inf).reshape(C, M)
    pick = np.argmax(gm, axis=0)
    best = np.stack([u1, u2, u3]).reshape(3, C, M)[:, pick, np.arange(M)]
    best[:, ~np.isfinite(gm[pick, np.arange(M)])] = np.nan
    ok = np.zeros(M, dtype=bool)
    y = np.full((6, M), np.nan)
    for beta in (1e-12, 1e-10, 1e-8, 1e-6):
        pend = np.nonzero(try_ & ~ok[rows])[0]
        if pend.size == 0:
            break
        s2, c2 = sub.take(pend), ct.take(rows[pend])
        kz = kappa[:, pend]
        k2 = np.where(
            zero[:, pend],
            beta * sg[:, pend],
            kz + np.sign(s2.d) * beta * (np.abs(kz) + vn[:, pend]),
        )
        yo = _to_original(_dual_wrench(s2, c2, u1[pend], u2[pend], u3[pend], k2), c2)
        good = _separates(c2, yo)
        hit = pend[good]
        # a stance may succeed with several candidates: keep the first
        first = np.unique(rows[hit], return_index=True)[1]
        gi = rows[hit][first]
        ok[gi] = True
        y[:, gi] = yo[:, good][:, first]
    return ok, y, best


def _ascent(st, ct, u, angle, max_iter=12):
    """Maximise the concave, positively homogeneous f(u) = u . T - H(u) (real cones) on the unit
    sphere from ``u`` (3, M) (infeasible stances, :mod:`forcedist.exact_scalar`): grad f = T -
    sum_i L_i g_i = -R, Hess f = -K; the tangent-plane Newton step du = Q (Q^T K Q)^-1 Q^T grad
    f (the projected gradient where it is not an ascent direction) with the best of the step
    lengths 1, 1/2, ..., 1/64 (one stacked evaluation), taken where f increases. After every
    step a stance with f > 1e-13 (1 + |T|) is tried by :func:`_separate`; a stance stops when f
    no longer increases, or increases by less than 1e-10 (1 + |f|) while f <= 0 (a maximum <= 0:
    no separation, a feasible stance). Returns (ok (M,), y (6, M) in the units of the inputs)."""
    M = st.size
    ok = np.zeros(M, dtype=bool)
    y = np.full((6, M), np.nan)
    u1, u2, u3 = u.copy()
    todo = np.arange(M)

    def gap_of(s, v1, v2, v3):
        norm, R, sp, J = _evaluate(s, v1, v2, v3, np.full(v1.size, np.inf), angle, True, real=True)
        g = v1 * s.Gx + v2 * s.Gy + v3 * s.m - (s.d * sp[2]).sum(0)
        return np.where(np.isfinite(norm), g, -np.inf), R, J

    gap, R, J = gap_of(st, u1, u2, u3)
    for _ in range(max_iter):
        if todo.size == 0:
            break
        s = st.take(todo)
        w1, w2, w3 = u1[todo], u2[todo], u3[todo]
        g0 = gap[todo]
        gr = (-R[0][todo], -R[1][todo], -R[2][todo])
        K = tuple(x[todo] for x in J[:6])
        # tangent basis (q, w) at u and the 2 x 2 Newton system (Q^T K Q) z = Q^T grad
        use_x = np.abs(w1) <= np.abs(w2)
        ax = np.where(use_x, 0.0, w3)
        ay = np.where(use_x, -w3, 0.0)
        az = np.where(use_x, w2, -w1)
        la = 1.0 / np.sqrt(ax * ax + ay * ay + az * az)
        qx, qy, qz = ax * la, ay * la, az * la
        ox, oy, oz = w2 * qz - w3 * qy, w3 * qx - w1 * qz, w1 * qy - w2 * qx
        K00, K01, K02, K11, K12, K22 = K

        def Kv(vx, vy, vz, K00=K00, K01=K01, K02=K02, K11=K11, K12=K12, K22=K22):
            return (
                K00 * vx + K01 * vy + K02 * vz,
                K01 * vx + K11 * vy + K12 * vz,
                K02 * vx + K12 * vy + K22 * vz,
            )

        kq = Kv(qx, qy, qz)
        ko = Kv(ox, oy, oz)
        a11 = qx * kq[0] + qy * kq[1] + qz * kq[2]
        a12 = ox * kq[0] + oy * kq[1] + oz * kq[2]
        a22 = ox * ko[0] + oy * ko[1] + oz * ko[2]
        b1 = qx * gr[0] + qy * gr[1] + qz * gr[2]
        b2 = ox * gr[0] + oy * gr[1] + oz * gr[2]
        det = a11 * a22 - a12 * a12
        z1 = (a22 * b1 - a12 * b2) / det
        z2 = (a11 * b2 - a12 * b1) / det
        d1, d2, d3 = z1 * qx + z2 * ox, z1 * qy + z2 * oy, z1 * qz + z2 * oz
        pg = (b1 * qx + b2 * ox, b1 * qy + b2 * oy, b1 * qz + b2 * oz)  # projected gradient
        bad = ~(np.isfinite(d1) & np.isfinite(d2) & np.isfinite(d3)) | (z1 * b1 + z2 * b2 <= 0.0)
        bad |= np.sqrt(d1 * d1 + d2 * d2 + d3 * d3) > 1.0  # at most ~1 rad
        scale = 0.5 / np.maximum(np.sqrt(b1 * b1 + b2 * b2), 1e-300)
        d1 = np.where(bad, pg[0] * scale, d1)
        d2 = np.where(bad, pg[1] * scale, d2)
        d3 = np.where(bad, pg[2] * scale, d3)
        # alpha = 1, 1/2, ..., 1/64 in one stacked call; the best increase is taken
        L = 7
        a_ = np.repeat(0.5 ** np.arange(L), todo.size)
        rr = np.tile(np.arange(todo.size), L)
        v1 = w1[rr] + a_ * d1[rr]
        v2 = w2[rr] + a_ * d2[rr]
        v3 = w3[rr] + a_ * d3[rr]
        ln = 1.0 / np.sqrt(v1 * v1 + v2 * v2 + v3 * v3)
        v1, v2, v3 = v1 * ln, v2 * ln, v3 * ln
        gn, Rn, Jn = gap_of(s.take(rr), v1, v2, v3)
        gm = np.where(np.isfinite(gn), gn, -np.inf).reshape(L, todo.size)
        pick = np.argmax(gm, axis=0)
        moved = gm[pick, np.arange(todo.size)] > g0
        sel = pick[moved] * todo.size + np.nonzero(moved)[0]
        gi = todo[moved]
        u1[gi], u2[gi], u3[gi] = v1[sel], v2[sel], v3[sel]
        gap[gi] = gn[sel]
        for arr, val in zip(R, Rn, strict=True):
            arr[gi] = val[sel]
        for arr, val in zip(J, Jn, strict=True):
            arr[gi] = val[sel]
        Tn = np.sqrt(s.Gx**2 + s.Gy**2 + s.m**2)
        cand = np.nonzero(moved & (gap[todo] > 1e-13 * (1.0 + Tn)))[0]
        if cand.size:
            ci = todo[cand]
            got, yc, _best = _separate(
                st.take(ci), ct.take(ci), [np.stack([u1[ci], u2[ci], u3[ci]])]
            )
            ok[ci[got]] = True
            y[:, ci[got]] = yc[:, got]
        # converged to a maximum <= 0 (no separation: a feasible stance): stop
        stalled = gap[todo] - g0 <= 1e-10 * (1.0 + np.abs(g0))
        todo = todo[moved & ~ok[todo] & ~(stalled & (gap[todo] <= 0.0))]
    return ok, y


def _solve3_sym(a00, a01, a02, a11, a12, a22, r0, r1, r2):
    """x with A x = r for a symmetric 3 x 3 A given by its upper triangle (Cramer's rule)."""
    c00, c01, c02, c11, c12, c22, det = _adjugate3(a00, a01, a02, a11, a12, a22)
    idet = 1.0 / det
    return (
        (c00 * r0 + c01 * r1 + c02 * r2) * idet,
        (c01 * r0 + c11 * r1 + c12 * r2) * idet,
        (c02 * r0 + c12 * r1 + c22 * r2) * idet,
    )
