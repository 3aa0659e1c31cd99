"""Exact three-contact optimum of ONE stance in plain Python floats: :func:`solve_scalar`.

The dual (support-function) formulation below, written for a single stance with the ``math``
module, tuples and hand-unrolled 2 x 2 / 3 x 3 algebra, so that one stance costs tens of
microseconds instead of the milliseconds of numpy's per-call overhead. Nothing of numpy is used
until the result is packed (:func:`solve_exact_scalar`). :mod:`forcedist.exact_vector` is the
same algorithm vectorised over stances.

The derivation
--------------
The paper's structure of the three-contact solution space (Section 3.2) makes the exact problem a
small, smooth root-finding problem. Frame and notation (problem frame, any units):

* e = e_delta, the unit normal of the contact plane (oriented so that sum_i n_i . e > 0), and an
  orthonormal in-plane basis P = [b1 b2] (3 x 2) with b1 x b2 = e. The contact points are
  r_i = P rho_i + h e (rho_i in R^2, h the height of the plane).
* Eq. (5): every equilibrium force has a FIXED e-component, F_i . e = d_i (the paper's F_C1d,
  F_C2d, F_C3d; the in-plane edge components do not enter it). Here d solves the 3 x 3 system
  (force along e and moment about the two in-plane axes)::

      sum_i d_i = -e . F_O,     sum_i d_i rho_i = h G + J^T (P^T M_O),   J = [[0, -1], [1, 0]]

  (J rotates by +90 degrees in the plane).
* F_i = d_i e + P g_i with g_i in R^2 the in-plane part. The remaining equilibrium equations are
  linear in g: ``sum_i g_i = G := -P^T F_O`` and ``sum_i cross2(rho_i, g_i) = m := -e . M_O``,
  i.e. ``sum_i L_i g_i = T`` with L_i = [[1, 0], [0, 1], [-rho_iy, rho_ix]] and T = (G, m).

At opening scale t, contact i allows C_i(tau) = {g : angle(d_i e + P g, n_i) <= tau}, tau_i(t) =
phi_i t / P_i (angle opening, Eq. 15) or atan(mu_i t / P_i) (friction opening), a convex conic
section (ellipse, parabola or one branch of a hyperbola). T is feasible at t iff
``u . T <= H(u, t) = sum_i h_i(L_i^T u; tau_i(t))`` for every u in R^3 (h_i the support function
of C_i), and at the optimum s* there is u* with ``grad_u H(u*, s*) = sum_i L_i g_i(L_i^T u*) = T``.

Support point (closed form). With c = 1 / sin^2(tau) = (1 + mu*^2) / mu*^2, Q = I - (1 + mu*^2)
n n^T (the cone is F^T Q F <= 0, n . F >= 0) and w(kappa) = P v - kappa e, the Lagrange conditions
of ``max v . g`` give F = Q^{-1} w / (2 lambda) with w on the boundary of the polar cone,
``q(kappa) = w^T Q^{-1} w = |v|^2 + kappa^2 - c (a - kappa b)^2 = 0`` (a = n_p . v, n_p = P^T n,
b = n . e), i.e. ``A kappa^2 + 2 B kappa + C = 0`` with A = 1 - c b^2, B = c a b, C = |v|^2 - c a^2.
By LP-type duality h(v) = min { kappa d : P v - kappa e in the polar cone } (d > 0), and the
minimising endpoint is the root where q decreases: ``kappa* = (-B - S) / A``, S = sqrt(B^2 - A C)
(evaluated as C / (S - B) when B < 0). It is valid (C_i bounded in direction v) iff S is real and
w(kappa*) lies on the polar nappe, ``a - kappa* b < 0``; otherwise h = +inf (the unbounded
directions of a parabola or hyperbola). For d < 0 (the plane misses the apex on the other side:
a hyperbola branch, A > 0, otherwise the section is empty) h(v) = d max{kappa : ...} takes the
other root kappa* = (-B + S) / A, and every formula below holds with S replaced by -S (so that
lambda = S / 2d stays > 0). Then::

    h(v) = d kappa*,   g(v) = grad h = d (v - c nu n_p) / S,   nu = a - kappa* b,   lambda = S / 2d
    Hess h = (d / S)(I - c n_p n_p^T) + (c b / S)(n_p g^T + g n_p^T) + (A / (d S)) g g^T
    dg/dc  = (d / S)(c b k_c - nu) n_p + g (b nu + A k_c) / S,     k_c = -nu^2 / (2 S)

Certificate (the ``"kkt"`` kind of :func:`forcedist.exact.verify_certificate`). The forces
F_i = d_i e + P g_i balance the load and lie on their cones at tau_i(t); the dual wrench y with
``A_i^T y = y_F + y_M x r_i = -gamma w_i`` (w_i = P v_i - kappa_i e) exists in closed form
(the closed form of :func:`_certify`); it has y . w = 0 and
A_i^T y on the boundary of the dual of the cone at tau_i(t), so its Farkas bound L(y) = s*; the
multipliers lambda_i = gamma |w_i| |F_i| > 0 (normalised by sum_i lambda_i tau_i'(s*) = 1) are the
KKT multipliers of ``min s : theta_i(F_i) <= tau_i(s)``. A stance is certified when the Newton
residual is round-off, the equilibrium residual <= 1e-10 (scaled units), s* > 0, every
lambda_i > 0 (saturated cones included) and L(y) >= U(f) - 1e-10 max(1, U(f)) with U(f) the
largest opening demand of the forces (= s*).

Infeasible stances. No solution exists in the real cones iff some u has
``f(u) = u . T - H(u) > 0`` with H at the real cones (tau_i = phi_i), and then the dual wrench y
with ``A_i^T y = kappa_i e - P v_i`` (kappa_i the support multipliers; the same closed form as
the optimum's, gamma = 1) is a separating wrench: ``-A_i^T y`` lies in the polar of the real
cone i, and for any equilibrium forces (F_i . e = d_i, sum_i L_i g_i = T)
``y . w = -sum_i A_i^T y . F_i = u . T - sum_i kappa_i d_i = f(u) > 0`` (Farkas). This kernel
decides two kinds: an empty section (closed form, :func:`_empty_section`: d_i < 0 while e lies
inside the dual of the real cone i, n_i . e > sin phi_i, or the mirror case; u = 0 and
kappa = +-1 at contact i give y . w = |d_i| > 0), and a one-inactive direction u
(L_j^T u = 0, h_j = 0) found to separate by the inactive root's bisection
(:func:`_separating_from_direction`). :mod:`forcedist.exact_vector` adds fixed directions and an
ascent of the concave f on the unit sphere.

The kernel
----------

Frame and notation (scaled units: positions centred on their mean and divided by the contact
spread ``length = max_i |r_i - c|``, forces divided by ``load = |F_O| + |M_c| / length``,
M_c = M_O - c x F_O the moment about the centre c; the answer does not depend on the units):

* e = unit((r_2 - r_1) x (r_3 - r_1)), flipped so that sum_i n_i . e > 0; P = [b1 b2] with
  b1 = unit(r_2 - r_1), b2 = e x b1; rho_i = P^T r_i; h = e . r_i (the plane's height).
* Eq. (5): F_i . e = d_i is fixed by equilibrium,
  ``sum_i d_i = -e . F_O``, ``sum_i d_i rho_i = h G + J^T (P^T M_O)`` (solved by Cramer's rule),
  G = -P^T F_O, J^T (x, y) = (y, -x).
* F_i = d_i e + P g_i; the rest of equilibrium is ``sum_i L_i g_i = T = (G, m)``, m = -e . M_O,
  L_i g = (g_x, g_y, rho_ix g_y - rho_iy g_x).
* Opening (Eq. 15): tau_i(t) = phi_i t / P_i (angle) or atan(mu_i t / P_i) (friction),
  c_i = 1 / sin^2 tau_i; the in-plane section C_i(tau_i) has the closed-form support point
  g_i(v) = d (v - c nu n_p) / S above (same Hessian and dg/dc).

Newton (:func:`_newton`): the 3 equations ``sum_i L_i g_i(L_i^T u; tau_i(t)) = T`` in (u, t)
with the step tangent to the unit sphere (``u . du = 0``, u renormalised after every step);
the rank-one Hessians of the support functions make J_u symmetric positive semidefinite with
J_u u = 0, so the step is two solves with the SPD matrix J_u + tr(J_u) u u^T; backtracking on
the residual norm (step halved up to 8 times, a step is taken when
``|R_new| <= (1 - 1e-4 alpha) |R|`` and every support point exists). Start: one
reweighted least-squares step of an IRLS (iteratively reweighted least squares), in its
Lagrangian form: minimise sum_i w_i Q_i(g_i) over the equilibrium forces, Q_i the squared
tangential force, weights w_i = (c_i / N_i)^2 with the normal forces N_i = d_i / b_i of the
s* = 0 candidate F_i = N_i n_i (further steps and that IRLS's sharpening cost more Newton
iterations here than they save, measured on the benchmark's stances). Its Lagrange multiplier
mu (a 3 x 3 solve) is u0, and t0 is the largest opening demand of its forces. Where u0 lies
outside the domain of a support function (a section unbounded in direction L_i^T u0, e.g. a
normal near the contact plane), Newton starts from the least-squares fit of the sections'
outward normals at the start forces instead (:func:`_gradient_dual`).

Certificate (the ``"kkt"`` kind of :func:`forcedist.exact.verify_certificate`), checked in
scaled units (the certificate above): Newton converged
(|R| <= 1e-13 (1 + |T|)), equilibrium residual <= 1e-10 of the load, every force inside its
real cone, 0 < s* < min_i P_i (1 - 1e-9) (no saturation), every cone multiplier
lambda_i = gamma |w_i| |F_i| > 0 (w_i = P v_i - kappa_i e, gamma normalising
sum_i lambda_i tau_i'(s*) = 1), |y . w| <= 1e-9 |y| |w|, the Farkas bound L(y) >= U(f) - 1e-10
max(1, U(f)), |U(f) - t| <= 1e-9 max(1, t), with U(f) = max_i sigma_i(F_i) the largest opening
demand. The dual wrench is y = gamma (y_F, y_M), y_M = -u_3 e + P (k1_y, -k1_x),
y_F = -P u_12 + k0 e - h (y_M,pl x e), (k0, k1) the affine interpolant of the kappa_i.

Also covered: saturated cones (t >= P_i: the real cone,
c_i = 1 + 1/mu_i^2, dc_i/dt = tau_i'= 0, kappa_i + sign(d_i) 1e-11 (|kappa_i| + |v_i|) in the
dual wrench (into the polar cone: kappa* is the lower end of the admissible interval of
kappa for d_i > 0, its upper end for d_i < 0), at least one active unsaturated cone, margin exactly
0); one inactive contact j
(u = +-(rho_jy, -rho_jx, 1)/|.|, scalar root of f(t) = sum_{i != j} h_i(L_i^T u; tau_i(t)) -
u . T by safeguarded Newton, g_j from the two remaining equations, F_j strictly inside its cone,
kappa_j = 0, lambda_j = 0; the contact with the shortest L_j^T u0 is tried first, before Newton
when it is clearly the shortest); s* = 0 (``kind = "zero"``: lambda_i = d_i / b_i is the only
normal-only candidate since F_i . e = d_i, accepted when the in-plane residual is <= 1e-11 of
the load and lambda_i >= -1e-13; :func:`forcedist.zero_opening.normal_only_solution`); zero load.

Infeasible stances decided in closed form (``kind = "separating"``, :func:`_empty_section`):
some d_i < 0 while every force of the real cone i has F . e >= 0 (or the mirror case), with the
separating wrench of step 1 above, checked by the strict test of
:func:`_check_separating` (:func:`forcedist.bounds.lower_bound` = +inf, made stricter) in the units
of the inputs; :func:`solve_exact_scalar` returns it with the ``"separating_wrench"``
certificate of :func:`forcedist.exact.solve_exact`'s numpy path.

Where Newton does not converge from its starts (a start far from s*, the kink of a cone that
saturates on the way, the domain boundary of a hyperbola branch), the ascent of
tau(u) = the root t of H(u, t) = u . T over the unit sphere (:func:`_ascent`): every u gives
the lower bound tau(u) <= s* (u separates T from the sections below it), tau is quasiconcave
({u : tau(u) >= t} is the convex cone {u : u . T >= H(u, t)}), and max_u tau(u) = s* (strong
duality); the iterate stays on the surface t = tau(u), steps are one Newton step from there or
a gradient step (grad tau = -R_tan / H_t), taken when tau grows; its optimum goes through the
same certificate. A start with f_u(max P) < 0 gives a separating wrench.

Not covered (``certified = False``, the caller takes the existing path): mu_i = 0, a
``max_force``, d_i = 0, two inactive contacts, an ascent that stalls (a ridge of tau) or does
not converge in 25 steps, other infeasible stances (``"separated"``: some u separates T from
the real cones but its wrench fails the strict check). On the hard benchmark family (seeds 7,
8, 21, 22) that is about 1 stance in 1,500 (was 1 in 170).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from forcedist.problem import ContactProblem
from forcedist.result import ForceDistribution

__all__ = ["ScalarSolution", "solve_exact_scalar", "solve_scalar"]

_HALF_PI = 0.5 * math.pi
_INF = math.inf
_sqrt = math.sqrt
_sin = math.sin
_cos = math.cos
_atan = math.atan
_atan2 = math.atan2
_tan = math.tan


class ScalarSolution(NamedTuple):
    """Output of :func:`solve_scalar` (units of the inputs; problem frame).

    Attributes:
        certified: the optimum is certified (module docstring); otherwise ``reason`` says why
            and the numeric fields are ``None``.
        reason: ``""`` when certified, else a short label (``"mu=0"``, ``"not converged"``, ...).
        opening_scale: s* = U(f), the largest opening demand of ``forces`` (original units).
        forces: ((F_1x, F_1y, F_1z), ...): F_i = load (d_i e + P g_i), on their cones at s*.
        cone_multipliers: (lambda_1, lambda_2, lambda_3) > 0, sum_i lambda_i tau_i'(s*) = 1.
        dual_wrench: (y_F, y_M) 6 floats, the KKT multiplier of the equilibrium equations in
            the original units (A_i^T y = -lambda_i grad_F theta_i(F_i)).
        lower: the non-strict Farkas bound L(y) of :func:`forcedist.bounds.lower_bound`
            (original units; = s* to round-off).
        iterations: Newton iterations taken.
        residual: final |sum_i L_i g_i - T| (scaled units).
        kind: ``"kkt"``, ``"zero"`` (s* = 0) or ``"separating"`` (infeasible).
        components: the nine force components of Section 3.2 (:data:`_COMPONENT_ORDER`) of
            ``forces`` (feasible results).
    """

    certified: bool
    reason: str
    opening_scale: float | None = None
    forces: tuple | None = None
    cone_multipliers: tuple | None = None
    dual_wrench: tuple | None = None
    lower: float | None = None
    iterations: int = 0
    residual: float = _INF
    kind: str = "kkt"
    components: tuple | None = None


def _fail(reason: str, iterations: int = 0, residual: float = _INF) -> ScalarSolution:
    return ScalarSolution(False, reason, iterations=iterations, residual=residual)


def _newton(cons, angle, Gx, Gy, m, u1, u2, u3, t, t_max, tol_abs, max_iter):
    """Newton on the dual optimality conditions ``R(u, t) = sum_i L_i g_i(L_i^T u; tau_i(t)) - T
    = 0`` from (u, t), |u| = 1 (module docstring; support points inlined).

    ``cons[i] = (rho_ix, rho_iy, n_px, n_py, b, d, k, b^2, P_i, c_sat, |n_p|^2, 1/d)``.

    Step: h_i is homogeneous of degree one in v = L_i^T u, so its 2 x 2 Hessian is
    ``H_i = sigma_i w w^T`` with w = (-v_y, v_x), sigma_i = tr H_i / |v|^2 (tr H_i from the
    closed form of the support point formula of the module docstring), and J_u = sum_i L_i H_i L_i^T
    is symmetric positive semidefinite with J_u u = 0. The Newton step (du, dt) solves
    ``J_u du + J_t dt = -R``, ``u . du = 0``: with the SPD M = J_u + tr(J_u) u u^T,
    ``a = M^-1 (-R)``, ``b = M^-1 J_t``, dt = (u . a) / (u . b), du = a - dt b (Cramer's rule on
    the adjugate of M). u is renormalised after the step; backtracking halves the step (up to 8
    times) until ``|R_new| <= (1 - 1e-4 alpha) |R|`` and every support point exists. A start
    outside the domain of the support points is widened (t doubled, at most 0.9 t_max) up to 6
    times. A trial after a step from |R| <= 1e6 tol_abs (expected to converge) is evaluated
    without J and keeps its support points; a converged Jacobian evaluation is repeated that way.

    Returns None (start outside the domain) or ``(converged, u1, u2, u3, t, sps, iterations,
    |R|)`` with ``sps[i] = (g_x, g_y, kappa, S)`` at the converged iterate (else None).
    """
    first = True
    widen = 0
    iters = 0
    ls = 0
    alpha = 1.0
    norm = _INF
    su1 = su2 = su3 = st = 0.0
    v1, v2, v3, tt = u1, u2, u3, t
    sps = None
    jacobian = True
    jac_floor = 1e6 * tol_abs
    while True:
        ok = 0.0 < tt < t_max
        if ok:
            R0 = -Gx
            R1 = -Gy
            R2 = -m
            J00 = J01 = J11 = J02 = J12 = J22 = J03 = J13 = J23 = 0.0
            trial = None if jacobian else []
            for rx, ry, npx, npy, b, d, k, bb, P_i, c_sat, nn, id_ in cons:
                # _opening_c inlined: this loop is the kernel's hot path (a call per contact
                # and evaluation costs ~2% of a solve)
                if tt >= P_i:
                    c = c_sat
                    dc = 0.0
                elif angle:
                    tau = k * tt
                    s = _sin(tau)
                    c = 1.0 / (s * s)
                    dc = -2.0 * _cos(tau) * c / s * k
                else:
                    ms = k * tt
                    c = 1.0 + 1.0 / (ms * ms)
                    dc = -2.0 / (ms * ms * ms) * k
                vx = v1 - ry * v3
                vy = v2 + rx * v3
                a = npx * vx + npy * vy
                vv = vx * vx + vy * vy
                A = 1.0 - c * bb
                ca = c * a
                B = ca * b
                C = vv - ca * a
                D = B * B - A * C
                if not D > 0.0:
                    ok = False
                    break
                S = _sqrt(D)
                if d < 0.0:  # a hyperbola branch: the other root, S -> -S (module docstring)
                    if not A > 0.0:
                        ok = False
                        break
                    kappa = (S - B) / A if B <= 0.0 else -C / (B + S)
                    S = -S
                elif B >= 0.0:
                    if A == 0.0:
                        ok = False
                        break
                    kappa = (-B - S) / A
                else:
                    kappa = C / (S - B)
                nu = a - kappa * b
                if not nu < 0.0 or not -_INF < kappa < _INF:
                    ok = False
                    break
                iS = 1.0 / S
                f = d * iS
                cn = c * nu
                gx = f * (vx - cn * npx)
                gy = f * (vy - cn * npy)
                R0 += gx
                R1 += gy
                R2 += rx * gy - ry * gx
                if not jacobian:
                    trial.append((gx, gy, kappa, S))
                    continue
                # tr H = 2 f - f c |n_p|^2 + 2 (c b / S) n_p . g + (A / (d S)) |g|^2
                cb = c * b
                sig = (
                    2.0 * f
                    - f * c * nn
                    + iS * (2.0 * cb * (npx * gx + npy * gy) + A * id_ * (gx * gx + gy * gy))
                ) / vv
                lz = rx * vx + ry * vy  # L_i w = (-v_y, v_x, lz)
                wy = sig * vy
                wx = sig * vx
                J00 += wy * vy
                J01 -= wy * vx
                J11 += wx * vx
                J02 -= wy * lz
                J12 += wx * lz
                J22 += sig * lz * lz
                # dg/dt = (dg/dc) dc/dt
                k_c = -0.5 * nu * nu * iS
                qa = f * (cb * k_c - nu) * dc
                qb = (b * nu + A * k_c) * iS * dc
                dgx = qa * npx + gx * qb
                dgy = qa * npy + gy * qb
                J03 += dgx
                J13 += dgy
                J23 += rx * dgy - ry * dgx
            if ok:
                new_norm = _sqrt(R0 * R0 + R1 * R1 + R2 * R2)
                ok = new_norm < _INF
        if first:
            if not ok:
                if widen == 6:
                    return None
                widen += 1
                tt = min(2.0 * tt, 0.9 * t_max)
                continue
            first = False
        elif not (ok and new_norm <= (1.0 - 1e-4 * alpha) * norm):
            ls += 1
            if ls == 8:
                return False, u1, u2, u3, t, sps, iters, norm
            alpha *= 0.5
            v1, v2, v3 = u1 + alpha * su1, u2 + alpha * su2, u3 + alpha * su3
            ln = _sqrt(v1 * v1 + v2 * v2 + v3 * v3)
            v1, v2, v3 = v1 / ln, v2 / ln, v3 / ln
            tt = t + alpha * st
            continue
        u1, u2, u3, t, norm, sps = v1, v2, v3, tt, new_norm, trial
        if norm <= tol_abs:
            if sps is not None:
                return True, u1, u2, u3, t, sps, iters, norm
            jacobian = False  # converged at a Jacobian evaluation: the support points here
            first = True
            continue
        if iters == max_iter:
            return False, u1, u2, u3, t, sps, iters, norm
        if not jacobian:  # the step predicted to converge did not: evaluate J here
            jacobian = True
            first = True
            continue
        iters += 1
        # the step on the adjugate of M = J_u + tr(J_u) u u^T
        sc = J00 + J11 + J22
        M00 = J00 + sc * u1 * u1
        M11 = J11 + sc * u2 * u2
        M22 = J22 + sc * u3 * u3
        M01 = J01 + sc * u1 * u2
        M02 = J02 + sc * u1 * u3
        M12 = J12 + sc * u2 * u3
        # _adjugate3 inlined (the hot path, as above)
        C00 = M11 * M22 - M12 * M12
        C01 = M02 * M12 - M01 * M22
        C02 = M01 * M12 - M02 * M11
        C11 = M00 * M22 - M02 * M02
        C12 = M01 * M02 - M00 * M12
        C22 = M00 * M11 - M01 * M01
        det = M00 * C00 + M01 * C01 + M02 * C02
        a0 = -(C00 * R0 + C01 * R1 + C02 * R2)
        a1 = -(C01 * R0 + C11 * R1 + C12 * R2)
        a2 = -(C02 * R0 + C12 * R1 + C22 * R2)
        b0 = C00 * J03 + C01 * J13 + C02 * J23
        b1 = C01 * J03 + C11 * J13 + C12 * J23
        b2 = C02 * J03 + C12 * J13 + C22 * J23
        ub = u1 * b0 + u2 * b1 + u3 * b2
        if not (det != 0.0 and ub != 0.0 and -_INF < ub < _INF and -_INF < det < _INF):
            return False, u1, u2, u3, t, sps, iters, norm
        st = (u1 * a0 + u2 * a1 + u3 * a2) / ub
        idet = 1.0 / det
        su1 = (a0 - st * b0) * idet
        su2 = (a1 - st * b1) * idet
        su3 = (a2 - st * b2) * idet
        if not -_INF < st + su1 + su2 + su3 < _INF:
            return False, u1, u2, u3, t, sps, iters, norm
        alpha = 1.0
        ls = 0
        # from |R| <= 1e6 tol_abs the quadratic step mostly lands within tol_abs: no J there
        jacobian = norm > jac_floor
        v1, v2, v3 = u1 + su1, u2 + su2, u3 + su3
        ln = _sqrt(v1 * v1 + v2 * v2 + v3 * v3)
        v1, v2, v3 = v1 / ln, v2 / ln, v3 / ln
        tt = t + st


def _gradient_dual(rows, t0):
    """u0 from the outward normals of the sections at the start forces: the least-squares u
    of L_i^T u = lambda_i grad_g theta_i / |grad_g theta_i|, lambda_i = (demand_i / t0)^3
    (floored at 1e-3 of the largest), normalised; ``rows[i] = (N_i, |F_i,t|, g_ix, g_iy, n_pix,
    n_piy, x_i, y_i, demand_i)``. The contact points (x_i, y_i) are centred, so
    sum_i L_i L_i^T = diag(3, 3, sum_i (x_i^2 + y_i^2)). None when degenerate."""
    it0 = 1.0 / max(t0, 1e-300)
    lams = [(dem * it0) ** 3 for *_r, dem in rows]
    lfl = 1e-3 * max(lams)
    R0 = R1 = R2 = A22 = 0.0
    for (N, rh, gx, gy, npx, npy, rx, ry, _dem), lam in zip(rows, lams, strict=True):
        irh = 1.0 / max(rh, 1e-300)
        nux = N * (gx - N * npx) * irh - rh * npx  # grad_g theta_i (up to a positive factor)
        nuy = N * (gy - N * npy) * irh - rh * npy
        sc = max(lam, lfl) / max(_sqrt(nux * nux + nuy * nuy), 1e-300)
        sx, sy = sc * nux, sc * nuy
        R0 += sx
        R1 += sy
        R2 += rx * sy - ry * sx
        A22 += rx * rx + ry * ry
    u1, u2, u3 = R0 / 3.0, R1 / 3.0, R2 / A22
    lu = _sqrt(u1 * u1 + u2 * u2 + u3 * u3)
    if not 0.0 < lu < _INF:
        return None
    return u1 / lu, u2 / lu, u3 / lu


def _adjugate3(m00, m01, m02, m11, m12, m22):
    """(c00, c01, c02, c11, c12, c22, det): the adjugate and the determinant of the symmetric
    3 x 3 matrix with upper triangle (m00, m01, m02, m11, m12, m22), so A^-1 = adj(A) / det
    (Cramer's rule). Plain arithmetic: Python floats or numpy arrays alike."""
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    return c00, c01, c02, c11, c12, c22, m00 * c00 + m01 * c01 + m02 * c02


def _opening_c(k, P_i, c_sat, t, angle):
    """(c_i, dc_i/dt) at opening scale t with saturation (t >= P_i: the real cone, dc/dt = 0):
    c = 1 / sin^2 tau_i, tau_i = k_i t (angle, k_i = phi_i / P_i) or atan(k_i t) (friction,
    k_i = mu_i / P_i)."""
    if t >= P_i:
        return c_sat, 0.0
    if angle:
        tau = k * t
        s = _sin(tau)
        c = 1.0 / (s * s)
        return c, -2.0 * _cos(tau) * c / s * k
    ms = k * t
    return 1.0 + 1.0 / (ms * ms), -2.0 / (ms * ms * ms) * k


def _unit2(x, y):
    s = _sqrt(x * x + y * y)
    return x / s, y / s


def solve_scalar(
    positions,
    normals,
    mu,
    priorities,
    force,
    moment,
    opening: str = "angle",
    max_iter: int = 16,
    tol: float = 1e-13,
) -> ScalarSolution:
    """Exact s* of one three-contact stance by Newton on the dual optimality conditions.

    Args:
        positions: 3 contact points (3 floats each), problem frame; normals: 3 normals (any
            length > 0); mu, priorities: 3 floats each (mu_i > 0, P_i > 0); force, moment: the
            external wrench (F_O, M_O) about the origin, 3 floats each.
        opening: ``"angle"`` (Eq. 15) or ``"friction"`` (not checked here).
        max_iter: Newton iterations; tol: residual tolerance relative to 1 + |T| (scaled units).

    Returns:
        :class:`ScalarSolution`; when ``certified`` is False the stance must be solved another
        way (module docstring lists the cases).
    """
    pos = [[float(x) for x in r] for r in positions]
    nrm = []
    for n in normals:
        nx, ny, nz = (float(x) for x in n)
        ln = _sqrt(nx * nx + ny * ny + nz * nz)
        nrm.append((nx / ln, ny / ln, nz / ln))
    return _solve(
        pos,
        nrm,
        [float(x) for x in mu],
        [float(x) for x in priorities],
        [float(x) for x in force],
        [float(x) for x in moment],
        opening == "angle",
        max_iter,
        tol,
    )


def _solve(positions, nrm, mu, Pr, force, moment, angle, max_iter=16, tol=1e-13):
    """:func:`solve_scalar` on Python floats: positions (3 x 3), unit normals, mu, P (3 each),
    force, moment (3 each); ``angle``: the angle opening (else friction)."""
    mu1, mu2, mu3 = mu
    if not (mu1 > 0.0 and mu2 > 0.0 and mu3 > 0.0):
        return _fail("mu=0")
    P1, P2, P3 = Pr
    (r1x, r1y, r1z), (r2x, r2y, r2z), (r3x, r3y, r3z) = positions
    Fx, Fy, Fz = force
    Mx, My, Mz = moment
    # -- units: centre, spread, load
    cx = (r1x + r2x + r3x) / 3.0
    cy = (r1y + r2y + r3y) / 3.0
    cz = (r1z + r2z + r3z) / 3.0
    a1x, a1y, a1z = r1x - cx, r1y - cy, r1z - cz
    a2x, a2y, a2z = r2x - cx, r2y - cy, r2z - cz
    a3x, a3y, a3z = r3x - cx, r3y - cy, r3z - cz
    length = _sqrt(
        max(
            a1x * a1x + a1y * a1y + a1z * a1z,
            a2x * a2x + a2y * a2y + a2z * a2z,
            a3x * a3x + a3y * a3y + a3z * a3z,
        )
    )
    if not length > 0.0:
        return _fail("coincident contacts")
    il = 1.0 / length
    s1x, s1y, s1z = a1x * il, a1y * il, a1z * il
    s2x, s2y, s2z = a2x * il, a2y * il, a2z * il
    s3x, s3y, s3z = a3x * il, a3y * il, a3z * il
    # -- plane frame (Eq. 5), and the test of ContactProblem.require_contact_plane in the clear
    # cases (original units: edges longer than 2e-12 max(longest, 1), twice the area above
    # 2e-12 longest^2, twice that method's thresholds); closer cases fail "no contact plane"
    ax, ay, az = s2x - s1x, s2y - s1y, s2z - s1z
    bx, by, bz = s3x - s1x, s3y - s1y, s3z - s1z
    ex, ey, ez = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    le = _sqrt(ex * ex + ey * ey + ez * ez)
    la = _sqrt(ax * ax + ay * ay + az * az)
    lc = _sqrt(bx * bx + by * by + bz * bz)
    gx, gy, gz = s3x - s2x, s3y - s2y, s3z - s2z
    lb = _sqrt(gx * gx + gy * gy + gz * gz)
    longest = length * max(la, lb, lc)
    if not (
        length * min(la, lb, lc) > 2e-12 * max(longest, 1.0)
        and le * length * length > 2e-12 * longest * longest
    ):
        return _fail("no contact plane")
    Mcx = Mx - (cy * Fz - cz * Fy)
    Mcy = My - (cz * Fx - cx * Fz)
    Mcz = Mz - (cx * Fy - cy * Fx)
    load = _sqrt(Fx * Fx + Fy * Fy + Fz * Fz) + _sqrt(Mcx * Mcx + Mcy * Mcy + Mcz * Mcz) * il
    if load == 0.0:  # zero load: s* = 0 with zero forces
        zero = (0.0, 0.0, 0.0)
        return ScalarSolution(
            True, "", 0.0, (zero, zero, zero), kind="zero", residual=0.0, components=(0.0,) * 9
        )
    if not 0.0 < load < _INF:
        return _fail("load")
    iF = 1.0 / load
    iM = iF * il
    fx, fy, fz = Fx * iF, Fy * iF, Fz * iF
    mx, my, mz = Mcx * iM, Mcy * iM, Mcz * iM
    ex, ey, ez = ex / le, ey / le, ez / le
    (n1x, n1y, n1z), (n2x, n2y, n2z), (n3x, n3y, n3z) = nrm
    sd = 1.0  # e = sd e_delta, e_delta = unit((r_2 - r_1) x (r_3 - r_1)) of Section 3.2
    if (n1x + n2x + n3x) * ex + (n1y + n2y + n3y) * ey + (n1z + n2z + n3z) * ez < 0.0:
        ex, ey, ez = -ex, -ey, -ez
        sd = -1.0
    p1x, p1y, p1z = ax / la, ay / la, az / la
    p2x, p2y, p2z = ey * p1z - ez * p1y, ez * p1x - ex * p1z, ex * p1y - ey * p1x
    x1 = s1x * p1x + s1y * p1y + s1z * p1z
    y1 = s1x * p2x + s1y * p2y + s1z * p2z
    x2 = s2x * p1x + s2y * p1y + s2z * p1z
    y2 = s2x * p2x + s2y * p2y + s2z * p2z
    x3 = s3x * p1x + s3y * p1y + s3z * p1z
    y3 = s3x * p2x + s3y * p2y + s3z * p2z
    h = ((s1x + s2x + s3x) * ex + (s1y + s2y + s3y) * ey + (s1z + s2z + s3z) * ez) / 3.0
    Gx = -(p1x * fx + p1y * fy + p1z * fz)
    Gy = -(p2x * fx + p2y * fy + p2z * fz)
    m = -(ex * mx + ey * my + ez * mz)
    q0 = -(ex * fx + ey * fy + ez * fz)
    q1 = h * Gx + (p2x * mx + p2y * my + p2z * mz)
    q2 = h * Gy - (p1x * mx + p1y * my + p1z * mz)
    det = (x2 - x1) * (y3 - y1) - (x3 - x1) * (y2 - y1)
    if det == 0.0:
        return _fail("no contact plane")
    d1 = (q0 * (x2 * y3 - x3 * y2) + q1 * (y2 - y3) + q2 * (x3 - x2)) / det
    d2 = (q0 * (x3 * y1 - x1 * y3) + q1 * (y3 - y1) + q2 * (x1 - x3)) / det
    d3 = (q0 * (x1 * y2 - x2 * y1) + q1 * (y1 - y2) + q2 * (x2 - x1)) / det
    Tn = _sqrt(Gx * Gx + Gy * Gy + m * m)
    # n_p = P^T n_i, b_i = n_i . e
    np1x = n1x * p1x + n1y * p1y + n1z * p1z
    np1y = n1x * p2x + n1y * p2y + n1z * p2z
    np2x = n2x * p1x + n2y * p1y + n2z * p1z
    np2y = n2x * p2x + n2y * p2y + n2z * p2z
    np3x = n3x * p1x + n3y * p1y + n3z * p1z
    np3y = n3x * p2x + n3y * p2y + n3z * p2z
    b1 = n1x * ex + n1y * ey + n1z * ez
    b2 = n2x * ex + n2y * ey + n2z * ez
    b3 = n3x * ex + n3y * ey + n3z * ez
    # the unit edges e_a, e_b, e_g of Section 3.2 in plane coordinates
    eax, eay = _unit2(x2 - x1, y2 - y1)
    ebx, eby = _unit2(x3 - x2, y3 - y2)
    egx, egy = _unit2(x1 - x3, y1 - y3)
    edges = (eax, eay, ebx, eby, egx, egy)
    # -- s* = 0 (forcedist.zero_opening.normal_only_solution): F_i = lambda_i n_i. Every equilibrium
    # solution has F_i . e = d_i (Eq. 5), so lambda_i = d_i / b_i is the only candidate; the
    # other three equations (sum_i L_i g_i = T with g_i = lambda_i n_p,i) decide it.
    wn = _sqrt(fx * fx + fy * fy + fz * fz + mx * mx + my * my + mz * mz)
    if abs(b1) > 1e-9 and abs(b2) > 1e-9 and abs(b3) > 1e-9:
        l1, l2, l3 = d1 / b1, d2 / b2, d3 / b3
        floor0 = -1e-13 * wn
        if l1 >= floor0 and l2 >= floor0 and l3 >= floor0:
            g1x, g1y, g2x, g2y = l1 * np1x, l1 * np1y, l2 * np2x, l2 * np2y
            g3x, g3y = l3 * np3x, l3 * np3y
            R0 = g1x + g2x + g3x - Gx
            R1 = g1y + g2y + g3y - Gy
            R2 = x1 * g1y - y1 * g1x + x2 * g2y - y2 * g2x + x3 * g3y - y3 * g3x - m
            if _sqrt(R0 * R0 + R1 * R1 + R2 * R2) <= 1e-11 * wn:
                l1, l2, l3 = max(l1, 0.0), max(l2, 0.0), max(l3, 0.0)
                comps = _plane_components(
                    ((l1 * np1x, l1 * np1y), (l2 * np2x, l2 * np2y), (l3 * np3x, l3 * np3y)),
                    (l1 * b1, l2 * b2, l3 * b3),
                    edges,
                    load,
                    sd,
                )
                l1, l2, l3 = l1 * load, l2 * load, l3 * load
                forces = tuple(
                    (lam * nx_, lam * ny_, lam * nz_)
                    for lam, (nx_, ny_, nz_) in zip((l1, l2, l3), nrm, strict=True)
                )
                return ScalarSolution(
                    True, "", 0.0, forces, kind="zero", residual=0.0, components=comps
                )
    if not (d1 > 0.0 and d2 > 0.0 and d3 > 0.0):
        sep = _empty_section(
            (d1, d2, d3),
            (b1, b2, b3),
            mu,
            ((x1, y1), (x2, y2), (x3, y3)),
            (ex, ey, ez, p1x, p1y, p1z, p2x, p2y, p2z, h, det),
            (il, iF, cx, cy, cz),
            positions,
            nrm,
            force,
            moment,
        )
        if sep is not None:
            return sep
    if not (d1 != 0.0 and d2 != 0.0 and d3 != 0.0):
        return _fail("d=0")  # the plane through an apex (a degenerate section)
    phi1, phi2, phi3 = _atan(mu1), _atan(mu2), _atan(mu3)
    if angle:
        k1, k2, k3 = phi1 / P1, phi2 / P2, phi3 / P3
    else:
        k1, k2, k3 = mu1 / P1, mu2 / P2, mu3 / P3
    cw1, cw2, cw3 = 1.0 / k1, 1.0 / k2, 1.0 / k3
    # beyond max_i P_i every cone is saturated (the t-column of the Jacobian vanishes)
    t_max = max(P1, P2, P3) * (1.0 - 1e-12)
    # saturated cones (t >= P_i) stay at their real angle: c_i = 1 / sin^2 phi_i = 1 + 1/mu_i^2
    cs1, cs2, cs3 = 1.0 + 1.0 / (mu1 * mu1), 1.0 + 1.0 / (mu2 * mu2), 1.0 + 1.0 / (mu3 * mu3)
    bb1, bb2, bb3 = b1 * b1, b2 * b2, b3 * b3
    # per contact: (rho_x, rho_y, n_px, n_py, b, d, k, b^2, P, c_sat, |n_p|^2, 1/d)
    cons = (
        (x1, y1, np1x, np1y, b1, d1, k1, bb1, P1, cs1, np1x * np1x + np1y * np1y, 1.0 / d1),
        (x2, y2, np2x, np2y, b2, d2, k2, bb2, P2, cs2, np2x * np2x + np2y * np2y, 1.0 / d2),
        (x3, y3, np3x, np3y, b3, d3, k3, bb3, P3, cs3, np3x * np3x + np3y * np3y, 1.0 / d3),
    )

    # -- start: the weighted least-squares point of one IRLS step (weights w_i = (c_i / N_i)^2,
    # N_i = l_i = d_i / b_i the normal forces of the s* = 0 candidate F_i = l_i n_i, floored at
    # 5% of the mean load): minimise sum_i w_i Q_i(g_i) / 2 subject to sum_i L_i g_i = T, with
    # Q_i(g) = |F_i|^2 - (F_i . n_i)^2 = g^T A_i g - 2 d_i b_i n_p . g + const the squared
    # tangential force, A_i = I - n_p n_p^T (A_i^-1 = I + n_p n_p^T / b_i^2). Stationarity:
    # w_i (A_i g_i - d_i b_i n_p) = L_i^T mu, so g_i = l_i n_p + A_i^-1 L_i^T mu / w_i and
    # (sum_i L_i A_i^-1 L_i^T / w_i) mu = T - sum_i L_i l_i n_p (3 x 3); u0 = mu / |mu|.
    Nbar = max(_sqrt(fx * fx + fy * fy + fz * fz) / 3.0, 1e-12)
    floor = 0.05 * Nbar
    w1 = cw1 / max(d1 / b1 if b1 > 0.0 else 0.0, floor)
    w2 = cw2 / max(d2 / b2 if b2 > 0.0 else 0.0, floor)
    w3 = cw3 / max(d3 / b3 if b3 > 0.0 else 0.0, floor)
    wmax = max(w1, w2, w3)
    if not 0.0 < wmax < _INF:
        return _fail("start")
    M00 = M01 = M11 = M02 = M12 = M22 = 0.0
    r0, r1, r2 = Gx, Gy, m
    start = []
    for w, rx, ry, npx, npy, b, d in (
        (w1, x1, y1, np1x, np1y, b1, d1),
        (w2, x2, y2, np2x, np2y, b2, d2),
        (w3, x3, y3, np3x, np3y, b3, d3),
    ):
        iw = (wmax / w) ** 2
        beta = 1.0 / max(b * b, 1e-6)  # b_i -> 0 (a normal in the contact plane): regularised
        e11 = 1.0 + npx * npx * beta
        e12 = npx * npy * beta
        e22 = 1.0 + npy * npy * beta
        l0 = d * b * (1.0 + (npx * npx + npy * npy) * beta)  # A_i^-1 (d_i b_i n_p) = l0 n_p
        g0x, g0y = l0 * npx, l0 * npy
        r0 -= g0x
        r1 -= g0y
        r2 -= rx * g0y - ry * g0x
        c1 = rx * e12 - ry * e11  # rows of L_i A_i^-1: (e11, e12), (e12, e22), (c1, c2)
        c2 = rx * e22 - ry * e12
        M00 += iw * e11
        M01 += iw * e12
        M11 += iw * e22
        M02 += iw * c1
        M12 += iw * c2
        M22 += iw * (rx * c2 - ry * c1)
        start.append((iw, rx, ry, e11, e12, e22, g0x, g0y))
    C00, C01, C02, C11, C12, C22, det3 = _adjugate3(M00, M01, M02, M11, M12, M22)
    if not (det3 > 0.0 and det3 < _INF):
        return _fail("start")
    im = 1.0 / det3
    u1 = (C00 * r0 + C01 * r1 + C02 * r2) * im
    u2 = (C01 * r0 + C11 * r1 + C12 * r2) * im
    u3 = (C02 * r0 + C12 * r1 + C22 * r2) * im
    gs = []
    for iw, rx, ry, e11, e12, e22, g0x, g0y in start:
        vx = u1 - ry * u3
        vy = u2 + rx * u3
        gs.append((g0x + iw * (e11 * vx + e12 * vy), g0y + iw * (e12 * vx + e22 * vy)))
    (g1x, g1y), (g2x, g2y), (g3x, g3y) = gs
    N1 = d1 * b1 + np1x * g1x + np1y * g1y
    N2 = d2 * b2 + np2x * g2x + np2y * g2y
    N3 = d3 * b3 + np3x * g3x + np3y * g3y
    t1 = d1 * d1 + g1x * g1x + g1y * g1y - N1 * N1
    t2 = d2 * d2 + g2x * g2x + g2y * g2y - N2 * N2
    t3 = d3 * d3 + g3x * g3x + g3y * g3y - N3 * N3
    rh1 = _sqrt(t1) if t1 > 0.0 else 0.0
    rh2 = _sqrt(t2) if t2 > 0.0 else 0.0
    rh3 = _sqrt(t3) if t3 > 0.0 else 0.0
    # t0: the largest opening demand of the start; u0 = mu / |mu|
    th1, th2, th3 = _atan2(rh1, N1), _atan2(rh2, N2), _atan2(rh3, N3)
    if angle:
        dem1, dem2, dem3 = cw1 * th1, cw2 * th2, cw3 * th3
    else:
        dem1, dem2, dem3 = (
            cw1 * _tan(min(th1, 1.5)),
            cw2 * _tan(min(th2, 1.5)),
            cw3 * _tan(min(th3, 1.5)),
        )
    t0 = max(dem1, dem2, dem3)
    lu = _sqrt(u1 * u1 + u2 * u2 + u3 * u3)
    if not 0.0 < lu < _INF:
        return _fail("start")
    u1, u2, u3 = u1 / lu, u2 / lu, u3 / lu
    u_start = (u1, u2, u3)
    t = max(t0, 1e-6)

    ctx = (
        cons,
        nrm,
        ((s1x, s1y, s1z), (s2x, s2y, s2z), (s3x, s3y, s3z)),
        mu,
        Pr,
        (phi1, phi2, phi3),
        angle,
        (ex, ey, ez, p1x, p1y, p1z, p2x, p2y, p2z, h, det),
        (fx, fy, fz, mx, my, mz, wn),
        (load, il, iF, cx, cy, cz),
        edges,
        sd,
        (positions, force, moment),
    )
    # The contact whose dual vector L_j^T u0 is the shortest is the likely inactive one (lambda_j
    # = 0 means L_j^T u* = 0); when it is clearly the shortest, its candidate goes first (saves
    # a failing Newton), signed like u0.
    q1x, q1y = u1 - y1 * u3, u2 + x1 * u3
    q2x, q2y = u1 - y2 * u3, u2 + x2 * u3
    q3x, q3y = u1 - y3 * u3, u2 + x3 * u3
    (vq0, jf), (vq1, j1), (_vq2, j2) = sorted(
        ((q1x * q1x + q1y * q1y, 0), (q2x * q2x + q2y * q2y, 1), (q3x * q3x + q3y * q3y, 2))
    )
    order = (jf, j1, j2)
    rjx, rjy = cons[jf][0], cons[jf][1]
    sf = 1.0 if u1 * rjy - u2 * rjx + u3 >= 0.0 else -1.0
    # infeasible stances that +-T/|T| or u0 separate: decided before Newton, which cannot
    # converge on them (as step 3b of forcedist.exact_vector)
    sep = _direction_test(ctx, Gx, Gy, m, u_start, grid=False)
    if sep is not None:
        return sep
    tried = None
    if vq0 < 0.3025 * vq1:  # |L_j^T u0| < 0.55 |L_k^T u0|
        tried = (jf, sf)
        sol = _try_inactive(ctx, cons, angle, Gx, Gy, m, jf, sf, 0, _INF, t0)
        if sol is not None:
            return sol
    reason = "start outside the domain"
    iters = 0
    norm = _INF
    tol_abs = tol * (1.0 + Tn)
    out = _newton(cons, angle, Gx, Gy, m, u1, u2, u3, t, t_max, tol_abs, max_iter)
    if out is None:
        # u0 outside the domain of some support function (a section unbounded in direction
        # L_i^T u0, e.g. a normal near the contact plane): the least-squares dual of
        # L_i^T u = lambda_i grad theta_i / |grad theta_i| at the start forces instead, whose
        # directions are outward normals of the sections there (:func:`_gradient_dual`)
        w = _gradient_dual(
            (
                (N1, rh1, g1x, g1y, np1x, np1y, x1, y1, dem1),
                (N2, rh2, g2x, g2y, np2x, np2y, x2, y2, dem2),
                (N3, rh3, g3x, g3y, np3x, np3y, x3, y3, dem3),
            ),
            t0,
        )
        if w is not None:
            out = _newton(cons, angle, Gx, Gy, m, *w, t, t_max, tol_abs, max_iter)
    if out is None:
        # still outside (hyperbola branches, d_i < 0, bound the directions of finite support
        # from both sides): the fixed directions inside every domain at t, best residual first
        for _r, u in _domain_starts(cons, angle, Gx, Gy, m, t)[:3]:
            out = _newton(cons, angle, Gx, Gy, m, *u, t, t_max, tol_abs, max_iter)
            if out is not None and out[0]:
                break
    if out is not None:
        converged, u1, u2, u3, t, sps, iters, norm = out
        reason = "not converged"
        if not converged and norm <= 1e3 * tol_abs:
            # stalled at the round-off floor: the certificate decides
            cs = [_opening_c(c[6], c[8], c[9], t, angle)[0] for c in cons]
            at = _supports_at(cons, cs, (u1, u2, u3), Gx, Gy, m)
            if at is not None:
                converged, sps = True, at[1]
        if converged:
            sol = _certify(ctx, u1, u2, u3, t, sps, -1, 0.0, 0.0, iters, norm)
            if sol.certified:
                return sol
            reason = sol.reason

    # -- one inactive contact j (lambda_j = 0): the scalar root of f(t) along u = +-(moment
    # about r_j); the likely inactive contact first
    for j in order:
        for sign in (sf, -sf) if j == jf else (1.0, -1.0):
            if (j, sign) == tried:
                continue
            sol = _try_inactive(ctx, cons, angle, Gx, Gy, m, j, sign, iters, norm, t0)
            if sol is not None:
                return sol
    # -- Newton did not converge from its starts (a start far from s*, a kink of a saturating
    # cone on the way, a domain boundary of a hyperbola branch): the ascent of tau(u)
    starts = [(u1, u2, u3), u_start]
    if Tn > 0.0:
        starts += [(Gx / Tn, Gy / Tn, m / Tn), (-Gx / Tn, -Gy / Tn, -m / Tn)]
    up = _ascent(cons, angle, Gx, Gy, m, (starts, _GRID), t_max, tol_abs, max(Pr))
    if up is not None:
        if up[0] is _SEPARATING:
            sep = _separating_from_direction(ctx, up[1], up[2], -1)
            if sep is not None:
                return sep
        else:
            (a1, a2, a3), t_a, sps_a, it_a, norm_a = up
            sol = _certify(ctx, a1, a2, a3, t_a, sps_a, -1, 0.0, 0.0, iters + it_a, norm_a)
            if sol.certified:
                return sol
            reason = "ascent: " + sol.reason
    # -- infeasible? a direction with u . T > H(u) at the real cones separates
    sep = _direction_test(ctx, Gx, Gy, m, (u1, u2, u3))
    if sep is not None:
        return sep
    return _fail(reason, iters, norm)


def _residual(cons, sps, Gx, Gy, m):
    """R = sum_i L_i g_i - T (3 floats) of the support points ``sps[i] = (g_x, g_y, ...)``."""
    R0, R1, R2 = -Gx, -Gy, -m
    for con, sp in zip(cons, sps, strict=True):
        gx, gy = sp[0], sp[1]
        R0 += gx
        R1 += gy
        R2 += con[0] * gy - con[1] * gx
    return R0, R1, R2


def _ascent(cons, angle, Gx, Gy, m, starts, t_max, tol_abs, hi, iterations=25):
    """s* = max over unit u of tau(u), by ascent on the sphere (the fallback of :func:`_solve`).

    tau(u) is the root of f_u(t) = H(u, t) - u . T (:func:`_root_along` over the three
    contacts): every direction u with t < tau(u) separates T from the sections at t, so
    tau(u) <= s*, with equality at the optimal dual u* (strong duality of the support
    function form, module docstring). {u : tau(u) >= t} = {u : u . T >= H(u, t)} is a convex
    cone (H is convex and positively homogeneous in u), so tau is quasiconcave and the ascent
    has no spurious local maxima. At (u, tau(u)) the residual R = grad_u H - T of the
    optimality conditions has u . R = f_u(tau) = 0, and its tangential part is
    -H_t grad tau (H_t = dH/dt > 0): R = 0 there is the optimum.

    ``starts``: groups of unit directions, the next group tried only when no direction of the
    previous one has a root. The best start (largest tau) is improved by one Newton step of
    :func:`_newton` from (u, tau(u)) (a point on the surface f = 0, where Newton's model is
    good), taken when tau grows at u + alpha du (alpha = 1, 1/2, 1/4), else by a step along
    the gradient direction -R (|step| = 0.5, quartered down to 1e-6 while tau does not
    grow). Ends when |R| <= tol_abs
    (converged), when no step makes tau grow, or after ``iterations`` steps.

    Returns None (no start with a root, or stalled), ``(_SEPARATING, u, sps)`` (a start or
    step found f_u(max P) < 0: u separates T from the real cones), or
    ``(u, tau(u), sps, iterations, |R|)`` at convergence.
    """
    best = None
    for group in starts:
        for u in group:
            root = _root_along(cons, angle, u, Gx, Gy, m, hi)
            if root is None:
                continue
            if root[0] is _SEPARATING:
                return root
            if best is None or root[0] > best[1]:
                best = (u, root[0], root[1])
        if best is not None:
            break
    if best is None:
        return None
    u, t, sps = best
    for it in range(iterations):
        R0, R1, R2 = _residual(cons, sps, Gx, Gy, m)
        norm = _sqrt(R0 * R0 + R1 * R1 + R2 * R2)
        if norm <= tol_abs:
            return u, t, sps, it, norm
        moved = None
        out = _newton(cons, angle, Gx, Gy, m, *u, t, t_max, tol_abs, 1)
        if out is not None:
            if out[0]:
                return out[1:4], out[4], out[5], it + 1, out[7]
            d1, d2, d3 = out[1] - u[0], out[2] - u[1], out[3] - u[2]
            if d1 or d2 or d3:
                for alpha in (1.0, 0.5, 0.25):
                    moved = _climb(cons, angle, u, (d1, d2, d3), alpha, t, Gx, Gy, m, hi)
                    if moved is not None:
                        break
        if moved is None:
            # the gradient direction of tau on the sphere: -R (u . R = 0 up to round-off)
            ur = u[0] * R0 + u[1] * R1 + u[2] * R2
            g1, g2, g3 = -(R0 - ur * u[0]), -(R1 - ur * u[1]), -(R2 - ur * u[2])
            gn = _sqrt(g1 * g1 + g2 * g2 + g3 * g3)
            if not gn > 0.0:
                return None
            beta = 0.5 / gn
            while beta * gn >= 1e-6 and moved is None:
                moved = _climb(cons, angle, u, (g1, g2, g3), beta, t, Gx, Gy, m, hi)
                beta *= 0.25
        if moved is None:
            return None
        if moved[0] is _SEPARATING:
            return moved
        u, t, sps = moved
    return None


def _climb(cons, angle, u, d, alpha, t, Gx, Gy, m, hi):
    """tau at v = unit(u + alpha d) when it exceeds ``t`` = tau(u): ``(v, tau(v), sps)``,
    ``(_SEPARATING, v, sps)``, or None."""
    v1, v2, v3 = u[0] + alpha * d[0], u[1] + alpha * d[1], u[2] + alpha * d[2]
    ln = _sqrt(v1 * v1 + v2 * v2 + v3 * v3)
    if not ln > 0.0:
        return None
    v = (v1 / ln, v2 / ln, v3 / ln)
    root = _root_along(cons, angle, v, Gx, Gy, m, hi, t)
    if root is None:
        return None
    if root[0] is _SEPARATING:
        return root
    return (v, root[0], root[1]) if root[0] > t else None


# fixed directions of the separating test (the 26 of {-1, 0, 1}^3 without 0, normalised)
_GRID = [
    (
        i / _sqrt(i * i + j * j + k * k),
        j / _sqrt(i * i + j * j + k * k),
        k / _sqrt(i * i + j * j + k * k),
    )
    for i in (-1, 0, 1)
    for j in (-1, 0, 1)
    for k in (-1, 0, 1)
    if (i, j, k) != (0, 0, 0)
]


def _supports_at(cons, cs, u, Gx, Gy, m):
    """The support points ``sps[i] = (g_x, g_y, kappa, S)`` of the sections with
    c_i = ``cs[i]`` in direction L_i^T u and the residual |R(u)| of the optimality conditions,
    or None outside the domain of a support function."""
    u1, u2, u3 = u
    R0, R1, R2 = -Gx, -Gy, -m
    sps = []
    for (rx, ry, npx, npy, b, d, _k, bb, _P, _cs, _nn, _id), c in zip(cons, cs, strict=True):
        vx = u1 - ry * u3
        vy = u2 + rx * u3
        a = npx * vx + npy * vy
        A = 1.0 - c * bb
        B = c * a * b
        C = vx * vx + vy * vy - c * a * a
        D = B * B - A * C
        if not D > 0.0:
            return None
        S = _sqrt(D)
        if d < 0.0:
            if not A > 0.0:
                return None
            kappa = (S - B) / A if B <= 0.0 else -C / (B + S)
            S = -S
        elif B >= 0.0:
            if A == 0.0:
                return None
            kappa = (-B - S) / A
        else:
            kappa = C / (S - B)
        nu = a - kappa * b
        if not nu < 0.0 or not -_INF < kappa < _INF:
            return None
        f = d / S
        gx = f * (vx - c * nu * npx)
        gy = f * (vy - c * nu * npy)
        R0 += gx
        R1 += gy
        R2 += rx * gy - ry * gx
        sps.append((gx, gy, kappa, S))
    return _sqrt(R0 * R0 + R1 * R1 + R2 * R2), sps


def _domain_starts(cons, angle, Gx, Gy, m, t):
    """The directions of ``_GRID`` (and +-T/|T|) at which every support function at opening
    scale t exists, as (|R(u, t)|, u) sorted by the residual of the optimality conditions."""
    Tn = _sqrt(Gx * Gx + Gy * Gy + m * m)
    cands = [(Gx / Tn, Gy / Tn, m / Tn), (-Gx / Tn, -Gy / Tn, -m / Tn)] if Tn > 0 else []
    cands.extend(_GRID)
    cs = [_opening_c(c[6], c[8], c[9], t, angle)[0] for c in cons]
    out = []
    for u in cands:
        at = _supports_at(cons, cs, u, Gx, Gy, m)
        if at is not None:
            out.append((at[0], u))
    out.sort()
    return out


def _direction_test(ctx, Gx, Gy, m, u_last=None, grid=True):
    """Infeasibility by a fixed set of directions (the candidates of
    :mod:`forcedist.exact_vector`: +-T/|T|, the last Newton direction, the 26 of ``_GRID``):
    the first u with u . T > H(u) at the real cones whose separating wrench passes
    :func:`_check_separating`, as a ``kind="separating"`` solution, else None. ``grid=False``:
    the first three candidates only (the cheap test before Newton)."""
    cons = ctx[0]
    Tn = _sqrt(Gx * Gx + Gy * Gy + m * m)
    cands = [(Gx / Tn, Gy / Tn, m / Tn), (-Gx / Tn, -Gy / Tn, -m / Tn)] if Tn > 0 else []
    if u_last is not None:
        cands.append(u_last)
    if grid:
        cands.extend(_GRID)
    for u in cands:
        sps = _real_support(cons, u)
        if sps is None:
            continue
        support = sum(c[5] * sp[2] for c, sp in zip(cons, sps, strict=True))
        gap = u[0] * Gx + u[1] * Gy + u[2] * m - support
        if gap > 1e-13 * (1.0 + Tn):
            sep = _separating_from_direction(ctx, u, sps, -1)
            if sep is not None:
                return sep
    return None


def _real_support(cons, u):
    """Support points (g_x, g_y, kappa, S) of the three sections at their real cones in the
    direction L_i^T u (the closed form of the module docstring: for d_i > 0 the smaller root
    kappa*, for d_i < 0, a hyperbola branch with A > 0, the larger), or None where a section
    is unbounded in that direction (or v_i = 0, or d_i = 0)."""
    u1, u2, u3 = u
    out = []
    for rx, ry, npx, npy, b, d, _k, bb, _P, c, _nn, _id in cons:
        vx = u1 - ry * u3
        vy = u2 + rx * u3
        a = npx * vx + npy * vy
        A = 1.0 - c * bb
        B = c * a * b
        C = vx * vx + vy * vy - c * a * a
        D = B * B - A * C
        if not D > 0.0:
            return None
        S = _sqrt(D)
        if d > 0.0:
            if B >= 0.0:
                if A == 0.0:
                    return None
                kappa = (-B - S) / A
            else:
                kappa = C / (S - B)
        elif d < 0.0 and A > 0.0:
            kappa = (S - B) / A if B <= 0.0 else -C / (B + S)
            S = -S
        else:
            return None
        nu = a - kappa * b
        if not nu < 0.0 or not -_INF < kappa < _INF:
            return None
        fS = d / S
        cn = c * nu
        out.append((fS * (vx - cn * npx), fS * (vy - cn * npy), kappa, S))
    return out


def _empty_section(ds, bs, mu, rho, frame, units, positions, nrm, force, moment):
    """Infeasibility decided by one contact in closed form (step 1 of the infeasible stances of
    the module docstring, the empty-section certificate (module docstring, infeasible step 1)).

    The plane section C_i = {g : d_i e + P g in the real cone i} is empty when d_i < 0 while
    every force of the cone has F . e >= 0 (s_i = +1: b_i = n_i . e > sin phi_i, e strictly
    inside the dual cone), or d_i > 0 while F . e <= 0 (s_i = -1: b_i < -sin phi_i). Since every
    equilibrium solution has F_i . e = d_i (Eq. 5), no solution exists. Separating wrench
    (u = 0 in the dual wrench of the module docstring): A_i^T y = kappa_i e with kappa_i = s_i
    at the offending contacts and kappa_j = eps s_j elsewhere (eps = min(1e-3, a quarter of
    sum_bad |d_i| / sum_others |d_j|)), so that every A_j^T y lies in the dual of its real cone
    (or is 0) and ``y . w = -sum_j kappa_j d_j > 0`` (Farkas). y (the affine interpolant
    kappa_i = k0 + k1 . rho_i): y_M = P (k1_y, -k1_x), y_F = k0 e - h (y_M x e) in scaled units,
    then in the units of the inputs.

    Checked in the units of the inputs by the test of :func:`
    farkas_separates` (= :func:`forcedist.bounds.lower_bound` returning +inf) made slightly
    stricter, so that round-off in numpy's version cannot disagree: ``y . w > 1e-12 |y| |w|``,
    every v_i = y_F + y_M x r_i either ``|v_i| <= 0.5e-14 max(1, |y|)`` or
    ``pi/2 - angle(v_i, n_i) >= atan(mu_i) + 1e-12``. Returns a ``kind="separating"``
    :class:`ScalarSolution` (``dual_wrench`` set) or None (not decided here)."""
    sg = []
    for b, mu_i in zip(bs, mu, strict=True):
        sin_phi = mu_i / _sqrt(1.0 + mu_i * mu_i)
        sg.append(1.0 if b > sin_phi else (-1.0 if b < -sin_phi else 0.0))
    bad = [s * d < 0.0 for s, d in zip(sg, ds, strict=True)]
    if not (bad[0] or bad[1] or bad[2]):
        return None
    gain = 0.0
    cost = 0.0
    for s, d, bd in zip(sg, ds, bad, strict=True):
        if bd:
            gain -= s * d
        else:
            cost += abs(d)
    eps = min(1e-3, 0.25 * gain / max(cost, 1e-300))
    ka, kb, kc = (s if bd else eps * s for s, bd in zip(sg, bad, strict=True))
    if not -(ka * ds[0] + kb * ds[1] + kc * ds[2]) > 0.0:
        return None
    ex, ey, ez, p1x, p1y, p1z, p2x, p2y, p2z, h, det = frame
    (x1, y1), (x2, y2), (x3, y3) = rho
    k1x = ((kb - ka) * (y3 - y1) - (kc - ka) * (y2 - y1)) / det
    k1y = ((x2 - x1) * (kc - ka) - (x3 - x1) * (kb - ka)) / det
    k0 = ka - k1x * x1 - k1y * y1
    yMx = p1x * k1y - p2x * k1x
    yMy = p1y * k1y - p2y * k1x
    yMz = p1z * k1y - p2z * k1x
    yFx = k0 * ex - h * (yMy * ez - yMz * ey)
    yFy = k0 * ey - h * (yMz * ex - yMx * ez)
    yFz = k0 * ez - h * (yMx * ey - yMy * ex)
    return _check_separating(
        (yFx, yFy, yFz, yMx, yMy, yMz), units, positions, nrm, mu, force, moment
    )


def _check_separating(ys, units, positions, nrm, mu, force, moment):
    """A separating wrench y (scaled units) checked in the units of the inputs (the strict test
    of :func:`_empty_section`'s docstring): the ``kind="separating"`` solution or None."""
    yFx, yFy, yFz, yMx, yMy, yMz = ys
    il, iF, cx, cy, cz = units
    iml = il * iF
    oMx, oMy, oMz = yMx * iml, yMy * iml, yMz * iml
    oFx = (yFx + (cy * yMz - cz * yMy) * il) * iF
    oFy = (yFy + (cz * yMx - cx * yMz) * il) * iF
    oFz = (yFz + (cx * yMy - cy * yMx) * il) * iF
    y = (oFx, oFy, oFz, oMx, oMy, oMz)
    yn = _sqrt(sum(x * x for x in y))
    if not 0.0 < yn < _INF:
        return None
    Fx, Fy, Fz = force
    Mx, My, Mz = moment
    wn = _sqrt(Fx * Fx + Fy * Fy + Fz * Fz + Mx * Mx + My * My + Mz * Mz)
    if not oFx * Fx + oFy * Fy + oFz * Fz + oMx * Mx + oMy * My + oMz * Mz > 1e-12 * yn * wn:
        return None
    tiny = 0.5e-14 * max(1.0, yn)
    for (sx, sy, sz), (nx, ny, nz), mu_i in zip(positions, nrm, mu, strict=True):
        vx = oFx + oMy * sz - oMz * sy
        vy = oFy + oMz * sx - oMx * sz
        vz = oFz + oMx * sy - oMy * sx
        if _sqrt(vx * vx + vy * vy + vz * vz) <= tiny:
            continue
        vn = vx * nx + vy * ny + vz * nz
        tx, ty, tz = vx - vn * nx, vy - vn * ny, vz - vn * nz
        if not _HALF_PI - _atan2(_sqrt(tx * tx + ty * ty + tz * tz), vn) >= _atan(mu_i) + 1e-12:
            return None
    return ScalarSolution(True, "", dual_wrench=y, kind="separating", residual=0.0)


def _try_inactive(ctx, cons, angle, Gx, Gy, m, j, sign, iters, norm, t_start=None):
    """The candidate with contact j inactive (:func:`_inactive_root`) through the certificate:
    the certified solution, a failure when u separates T from the real cones (infeasible, left
    to the caller), or None (not this candidate). ``t_start``: the first Newton iterate of
    the root (the IRLS estimate of s*), when it lies inside the bracket. A force F_j outside
    its intermediate cone (N_j <= 0 or |F_j,t| > tan(tau_j) N_j in plane coordinates, which
    :func:`_certify` would reject) ends the candidate before the certificate."""
    P = ctx[4]
    root = _inactive_root(cons, angle, Gx, Gy, m, j, sign, max(P), t_start)
    if root is None:
        return None
    if root[0] is _SEPARATING:
        # u separates T from the real cones (with contact j's dual vector 0): its dual wrench,
        # made strict, is a separating wrench
        sep = _separating_from_direction(ctx, root[1], root[2], j)
        return sep if sep is not None else _fail("separated", iters, norm)
    t_j, (v1, v2, v3), sps, gjx, gjy = root
    _x, _y, npx, npy, b, d, k, _bb, P_j, _cs, _nn, _id = cons[j]
    N = d * b + npx * gjx + npy * gjy
    tt = d * d + gjx * gjx + gjy * gjy - N * N
    tau = k * min(t_j, P_j)
    tan_tau = _tan(tau) if angle else tau
    if not (N > 0.0 and tt <= tan_tau * tan_tau * N * N):
        return None
    sol = _certify(ctx, v1, v2, v3, t_j, sps, j, gjx, gjy, iters, 0.0)
    return sol if sol.certified else None


_SEPARATING = object()


def _separating_from_direction(ctx, u, sps, j):
    """The separating wrench of a direction u with u . T > H(u) at the real cones and
    L_j^T u = 0 (:func:`_inactive_root`'s ``_SEPARATING``; :func:`forcedist.exact_vector.
    _separate` in plain floats): y = the dual wrench of (u, kappa') with
    kappa'_i = kappa_i + sign(d_i) beta (|kappa_i| + |v_i|) and kappa'_j = beta s_j (s_j the
    side of e the real cone j lies on, 0 if both), beta = 1e-12 .. 1e-6, so that -A_i^T y lies
    strictly in the polar of every real cone and y . w = gap - O(beta) > 0; checked in the units
    of the inputs by :func:`_check_separating`. Returns the ``kind="separating"`` solution or
    None."""
    cons, _nrm, _spos, mu, _Pr, _phis, _angle, frame, _w, units, _e, _sd, orig = ctx
    positions, force, moment = orig
    nrm = ctx[1]
    ex, ey, ez, p1x, p1y, p1z, p2x, p2y, p2z, h, det = frame
    _load, il, iF, cx, cy, cz = units
    u1, u2, u3 = u
    x1, y1 = cons[0][0], cons[0][1]
    x2, y2 = cons[1][0], cons[1][1]
    x3, y3 = cons[2][0], cons[2][1]
    s_j = 0.0
    if j >= 0:
        mu_j = mu[j]
        b_j = cons[j][4]
        sin_phi = mu_j / _sqrt(1.0 + mu_j * mu_j)
        s_j = 1.0 if b_j > sin_phi else (-1.0 if b_j < -sin_phi else 0.0)
    for beta in (1e-12, 1e-10, 1e-8, 1e-6):
        kap = [0.0, 0.0, 0.0]
        for i in (0, 1, 2):
            if i == j:
                kap[i] = beta * s_j
                continue
            rx, ry, d = cons[i][0], cons[i][1], cons[i][5]
            kappa = sps[i if (j < 0 or i < j) else i - 1][2]
            vx, vy = u1 - ry * u3, u2 + rx * u3
            kap[i] = kappa + (1.0 if d > 0 else -1.0) * beta * (
                abs(kappa) + _sqrt(vx * vx + vy * vy)
            )
        ka, kb, kc = kap
        k1x = ((kb - ka) * (y3 - y1) - (kc - ka) * (y2 - y1)) / det
        k1y = ((x2 - x1) * (kc - ka) - (x3 - x1) * (kb - ka)) / det
        k0 = ka - k1x * x1 - k1y * y1
        plx = p1x * k1y - p2x * k1x
        ply = p1y * k1y - p2y * k1x
        plz = p1z * k1y - p2z * k1x
        yMx, yMy, yMz = -u3 * ex + plx, -u3 * ey + ply, -u3 * ez + plz
        cxx, cxy, cxz = ply * ez - plz * ey, plz * ex - plx * ez, plx * ey - ply * ex
        yFx = -(p1x * u1 + p2x * u2) + k0 * ex - h * cxx
        yFy = -(p1y * u1 + p2y * u2) + k0 * ey - h * cxy
        yFz = -(p1z * u1 + p2z * u2) + k0 * ez - h * cxz
        sol = _check_separating(
            (yFx, yFy, yFz, yMx, yMy, yMz),
            (il, iF, cx, cy, cz),
            positions,
            nrm,
            mu,
            force,
            moment,
        )
        if sol is not None:
            return sol
    return None


def _inactive_root(cons, angle, Gx, Gy, m, j, sign, hi, t_start=None, iterations=24, tol=1e-15):
    """Contact j inactive: the root t of f(t) = sum_{i != j} h_i(L_i^T u; tau_i(t)) - u . T with
    u = sign (rho_jy, -rho_jx, 1) / |.| (the one-inactive root of the module docstring), by
    :func:`_root_along` over the two other contacts.

    Returns None (no root there, or not converged), ``_SEPARATING`` (u separates T from the
    real cones), else ``(t, u, sps, g_jx, g_jy)`` with the support points
    ``sps[i] = (g_x, g_y, kappa, S)`` (i != j; None at j) and g_j the first two components of
    T - sum_{i != j} L_i g_i (the third is f(t) = 0).
    """
    rjx, rjy = cons[j][0], cons[j][1]
    ln = sign / _sqrt(rjx * rjx + rjy * rjy + 1.0)
    u = (rjy * ln, -rjx * ln, ln)
    others = [cons[i] for i in (0, 1, 2) if i != j]
    root = _root_along(others, angle, u, Gx, Gy, m, hi, t_start, iterations, tol)
    if root is None or root[0] is _SEPARATING:
        return root
    t, sps = root
    (gax, gay, _ka, _Sa), (gbx, gby, _kb, _Sb) = sps
    sps.insert(j, None)
    return t, u, sps, Gx - gax - gbx, Gy - gay - gby


def _root_along(members, angle, u, Gx, Gy, m, hi, t_start=None, iterations=24, tol=1e-15):
    """The root t of f(t) = sum_{i in members} h_i(L_i^T u; tau_i(t)) - u . T (``members``: rows
    of ``cons``; all three contacts: tau(u) of :func:`_ascent`, two: the one-inactive root).

    f is non-decreasing in t (f' = sum_i d_i (dkappa_i/dc_i) dc_i/dt, dkappa/dc = -nu^2 / 2S),
    +inf where a section is unbounded in direction L_i^T u, -inf where a section is empty
    (d_i b_i < 0 and sin tau_i(t) <= |b_i|: the plane misses the cone, no solution at t, so
    t < s*; for d_i < 0 this bounds s* below by the t where the hyperbola branch appears).
    Safeguarded Newton in the bracket (1e-6 max P, max P], started at ``t_start`` when it lies
    inside (e.g. the IRLS estimate of s*), else at the midpoint; the signs of f at the ends of
    the bracket are evaluated only when a step leaves it and the bracket is bisected.
    Returns None (no root there, or not converged), ``(_SEPARATING, u, sps)`` when that
    bisection finds f(max P) < 0 (u separates T from the real cones), else ``(t, sps)`` with
    the support points ``sps[i] = (g_x, g_y, kappa, S)`` of the members at t.
    """
    u1, u2, u3 = u
    uT = u1 * Gx + u2 * Gy + u3 * m
    others = members

    def f(t):
        val = -uT
        dval = 0.0
        sps = []
        cds = []
        for con in others:
            c, dc = _opening_c(con[6], con[8], con[9], t, angle)
            if con[4] * con[5] < 0.0 and not c * con[7] < 1.0:
                # an empty section (the plane misses the cone at tau_i(t): d_i b_i < 0 and
                # sin tau_i <= |b_i|): no solution at t, h_i = -inf, so t < s*
                return -_INF, 0.0, None
            cds.append((c, dc))
        for (rx, ry, npx, npy, b, d, _k, bb, _P, _cs, _nn, _id), (c, dc) in zip(
            others, cds, strict=True
        ):
            vx = u1 - ry * u3
            vy = u2 + rx * u3
            a = npx * vx + npy * vy
            A = 1.0 - c * bb
            B = c * a * b
            C = vx * vx + vy * vy - c * a * a
            D = B * B - A * C
            if not D > 0.0:
                return _INF, 0.0, None
            S = _sqrt(D)
            if d < 0.0:  # a hyperbola branch: the other root, S -> -S
                if not A > 0.0:
                    return _INF, 0.0, None
                kappa = (S - B) / A if B <= 0.0 else -C / (B + S)
                S = -S
            elif B >= 0.0:
                if A == 0.0:
                    return _INF, 0.0, None
                kappa = (-B - S) / A
            else:
                kappa = C / (S - B)
            nu = a - kappa * b
            if not nu < 0.0 or not -_INF < kappa < _INF:
                return _INF, 0.0, None
            val += d * kappa
            fS = d / S
            dval += -0.5 * fS * nu * nu * dc
            cn = c * nu
            sps.append((fS * (vx - cn * npx), fS * (vy - cn * npy), kappa, S))
        return val, dval, sps

    scale = 1.0 + abs(uT)
    lo = 1e-6 * hi
    # f(lo) < 0 and f(hi) >= 0 are established only when a bisection needs them (a root is a
    # root; f is non-decreasing, so f(t) >= 0 anywhere also proves f(hi) >= 0)
    lo_known = hi_known = False
    t = t_start if t_start is not None and lo < t_start < hi else 0.5 * (lo + hi)
    for _ in range(iterations):
        ft, dft, sps = f(t)
        if ft < _INF and abs(ft) <= tol * scale:
            break
        if ft > 0.0:
            hi, hi_known = t, True
        else:
            lo, lo_known = t, True
        tn = t - ft / dft if (dft > 0.0 and ft < _INF) else lo - 1.0
        if not lo < tn < hi:
            if not hi_known:
                f_hi, _df, sps_hi = f(hi)
                if f_hi == -_INF:
                    return None  # a section empty at its real cone (_empty_section's case)
                if f_hi < 0.0:
                    return (_SEPARATING, (u1, u2, u3), sps_hi)
                hi_known = True
            if not lo_known:
                if not f(lo)[0] < 0.0:
                    return None  # no sign change in (1e-6 max P, max P) (the wrong sign of u)
                lo_known = True
            tn = 0.5 * (lo + hi)
        if not hi - lo > 1e-15 * hi:
            return None
        t = tn
    else:
        return None
    return t, sps


def _certify(ctx, u1, u2, u3, t, sps, j, gjx, gjy, iters, norm):
    """The closed-form certificate of the certificate of the module docstring at (u, t), scaled
    units: ``sps[i] = (g_x, g_y, kappa, S)`` the support points; contact ``j`` (-1: none) is
    inactive with in-plane force (gjx, gjy), kappa_j = 0, w_j = 0, lambda_j = 0, and must lie
    strictly inside its cone at tau_j(t). Saturated cones (t >= P_i) stay at their real angle
    (tau_i' = 0) and get kappa_i + sign(d_i) 1e-11 (|kappa_i| + |v_i|) (strictly inside the
    polar cone). Returns a certified :class:`ScalarSolution` (original units) or a
    failure with the reason."""
    cons, nrm, spos, mu, Pr, phis, angle, frame, wrench, units, edges, sd, _orig = ctx
    ex, ey, ez, p1x, p1y, p1z, p2x, p2y, p2z, h, det = frame
    fx, fy, fz, mx, my, mz, wn = wrench
    if not t > 0.0:
        return _fail("t<=0", iters, norm)
    forces_s = []
    planar = []
    upper = 0.0
    lam_raw = [0.0, 0.0, 0.0]
    dtaus = [0.0, 0.0, 0.0]
    kap = [0.0, 0.0, 0.0]
    free = False
    sFx, sFy, sFz = fx, fy, fz
    sMx, sMy, sMz = mx, my, mz
    for i in (0, 1, 2):
        rx, ry, _npx, _npy, _b, d, k, _bb, P_i, _cs, _nn, _id = cons[i]
        nx, ny, nz = nrm[i]
        sx, sy, sz = spos[i]
        phi = phis[i]
        if i == j:
            gx, gy = gjx, gjy
        else:
            gx, gy, kappa, S = sps[i]
            if not S * d > 0.0:  # lambda_i = S / 2 d_i > 0 (S < 0 on a hyperbola branch)
                return _fail("lambda<=0", iters, norm)
        Fix = d * ex + gx * p1x + gy * p2x
        Fiy = d * ey + gx * p1y + gy * p2y
        Fiz = d * ez + gx * p1z + gy * p2z
        forces_s.append((Fix, Fiy, Fiz))
        planar.append((gx, gy))
        sFx += Fix
        sFy += Fiy
        sFz += Fiz
        sMx += sy * Fiz - sz * Fiy
        sMy += sz * Fix - sx * Fiz
        sMz += sx * Fiy - sy * Fix
        N = Fix * nx + Fiy * ny + Fiz * nz
        tx, ty, tz = Fix - N * nx, Fiy - N * ny, Fiz - N * nz
        theta = _atan2(_sqrt(tx * tx + ty * ty + tz * tz), N)
        # round-off at exactly the real angle (saturated cones): 1e-12 relative
        if not theta <= phi * (1.0 + 1e-12):
            return _fail("outside the real cone", iters, norm)
        dem = P_i * theta / phi if angle else P_i * _tan(min(theta, _HALF_PI)) / mu[i]
        if dem > upper:
            upper = dem
        sat = t >= P_i
        if i == j:
            frac = 1.0 if sat else t / P_i
            tau = phi * frac if angle else _atan(mu[i] * frac)
            if not theta < tau * (1.0 - 1e-9):
                return _fail("inactive force on its cone", iters, norm)
            continue
        vx, vy = u1 - ry * u3, u2 + rx * u3
        if sat:
            # into the polar cone: kappa* is the lower end of the admissible interval for
            # d_i > 0, its upper end for d_i < 0 (a hyperbola branch)
            nudge = 1e-11 * (abs(kappa) + _sqrt(vx * vx + vy * vy))
            kappa += nudge if d > 0.0 else -nudge
        else:
            free = True
            if angle:
                dtaus[i] = k
            else:
                ms = k * t
                dtaus[i] = k / (1.0 + ms * ms)
        kap[i] = kappa
        wx = p1x * vx + p2x * vy - kappa * ex
        wy = p1y * vx + p2y * vy - kappa * ey
        wz = p1z * vx + p2z * vy - kappa * ez
        lam_raw[i] = _sqrt((wx * wx + wy * wy + wz * wz) * (Fix * Fix + Fiy * Fiy + Fiz * Fiz))
    if not free:
        return _fail("all cones saturated", iters, norm)
    # equilibrium residual <= 1e-10 of the load (scaled units: the spread max_i |s_i| and the
    # load |f| + |m| are 1 up to round-off)
    if not max(abs(sFx), abs(sFy), abs(sFz), abs(sMx), abs(sMy), abs(sMz)) <= 1e-10:
        return _fail("equilibrium", iters, norm)
    if not abs(upper - t) <= 1e-9 * max(1.0, t):
        return _fail("demand", iters, norm)
    gsum = lam_raw[0] * dtaus[0] + lam_raw[1] * dtaus[1] + lam_raw[2] * dtaus[2]
    if not 0.0 < gsum < _INF:
        return _fail("lambda<=0", iters, norm)
    gamma = 1.0 / gsum
    lam = (gamma * lam_raw[0], gamma * lam_raw[1], gamma * lam_raw[2])
    if not ((j == 0 or lam[0] > 0.0) and (j == 1 or lam[1] > 0.0) and (j == 2 or lam[2] > 0.0)):
        return _fail("lambda<=0", iters, norm)
    # dual wrench: kappa_i = k0 + k1 . rho_i (affine interpolant)
    ka, kb, kc = kap
    x1, y1 = cons[0][0], cons[0][1]
    x2, y2 = cons[1][0], cons[1][1]
    x3, y3 = cons[2][0], cons[2][1]
    k1x = ((kb - ka) * (y3 - y1) - (kc - ka) * (y2 - y1)) / det
    k1y = ((x2 - x1) * (kc - ka) - (x3 - x1) * (kb - ka)) / det
    k0 = ka - k1x * x1 - k1y * y1
    plx = p1x * k1y - p2x * k1x
    ply = p1y * k1y - p2y * k1x
    plz = p1z * k1y - p2z * k1x
    yMx = gamma * (-u3 * ex + plx)
    yMy = gamma * (-u3 * ey + ply)
    yMz = gamma * (-u3 * ez + plz)
    cxx, cxy, cxz = ply * ez - plz * ey, plz * ex - plx * ez, plx * ey - ply * ex
    yFx = gamma * (-(p1x * u1 + p2x * u2) + k0 * ex - h * cxx)
    yFy = gamma * (-(p1y * u1 + p2y * u2) + k0 * ey - h * cxy)
    yFz = gamma * (-(p1z * u1 + p2z * u2) + k0 * ez - h * cxz)
    ys = (yFx, yFy, yFz, yMx, yMy, yMz)
    yn = _sqrt(yFx * yFx + yFy * yFy + yFz * yFz + yMx * yMx + yMy * yMy + yMz * yMz)
    if not yn < _INF:
        return _fail("dual wrench", iters, norm)
    yw = yFx * fx + yFy * fy + yFz * fz + yMx * mx + yMy * my + yMz * mz
    if not abs(yw) <= 1e-9 * yn * wn:
        return _fail("y.w", iters, norm)
    lower_s = _bound(spos, nrm, mu, Pr, phis, ys, yn, angle)
    if not lower_s >= upper - 1e-10 * max(1.0, upper):
        return _fail("farkas bound", iters, norm)

    # -- back to the original units
    load, il, iF, cx, cy, cz = units
    (F1x, F1y, F1z), (F2x, F2y, F2z), (F3x, F3y, F3z) = forces_s
    forces = (
        (load * F1x, load * F1y, load * F1z),
        (load * F2x, load * F2y, load * F2z),
        (load * F3x, load * F3y, load * F3z),
    )
    iml = il * iF
    oMx, oMy, oMz = yMx * iml, yMy * iml, yMz * iml
    oFx = (yFx + (cy * yMz - cz * yMy) * il) * iF
    oFy = (yFy + (cz * yMx - cx * yMz) * il) * iF
    oFz = (yFz + (cx * yMy - cy * yMx) * il) * iF
    # U(f) and L(y) are invariant under the change of units (the angles of F_i and of
    # A_i^T y = (A_i^T y)_scaled / load do not change): the scaled values are the original ones
    # up to round-off, and forcedist.bounds.upper_bound / lower_bound(strict=False) give them
    ds = (cons[0][5], cons[1][5], cons[2][5])
    components = _plane_components(planar, ds, edges, load, sd)
    y = (oFx, oFy, oFz, oMx, oMy, oMz)
    return ScalarSolution(True, "", upper, forces, lam, y, lower_s, iters, norm, "kkt", components)


def _bound(positions, nrm, mu, Pr, phis, y, ynorm, angle):
    """Non-strict Farkas bound L(y) of :func:`forcedist.bounds.lower_bound` (no caps; the
    y . w condition is checked by the caller): the largest s with every v_i = y_F + y_M x r_i
    in the dual of the intermediate cone at s, i.e. angle(v_i, n_i) <= pi/2 - phi*_i(s);
    ``phis[i] = atan(mu_i)``."""
    yFx, yFy, yFz, yMx, yMy, yMz = y
    out = _INF
    vfloor = 1e-28 * max(1.0, ynorm * ynorm)
    for (sx, sy, sz), (nx, ny, nz), mu_i, P_i, phi in zip(
        positions, nrm, mu, Pr, phis, strict=True
    ):
        vx = yFx + yMy * sz - yMz * sy
        vy = yFy + yMz * sx - yMx * sz
        vz = yFz + yMx * sy - yMy * sx
        if vx * vx + vy * vy + vz * vz <= vfloor:
            continue  # v_i = 0 (|v_i| <= 1e-14 max(1, |y|)) lies in every dual cone
        vn = vx * nx + vy * ny + vz * nz
        tx, ty, tz = vx - vn * nx, vy - vn * ny, vz - vn * nz
        room = _HALF_PI - _atan2(_sqrt(tx * tx + ty * ty + tz * tz), vn)
        if room < -1e-15:
            return -_INF
        if phi == 0.0 or room >= phi:
            continue
        lim = P_i * max(room, 0.0) / phi if angle else P_i * _tan(max(room, 0.0)) / mu_i
        if lim < out:
            out = lim
    return out


def _plane_components(planar, ds, edges, scale, sd):
    """The nine force components of Section 3.2 (:data:`_COMPONENT_ORDER`) of the forces
    F_i = scale (d_i e + P g_i), ``planar[i] = g_i``, ``ds[i] = d_i``: the in-plane part of F_i
    resolved on its two edges (e_a, e_g), (e_a, e_b), (e_b, e_g) (``edges`` = the unit edges
    e_a, e_b, e_g in plane coordinates; g = alpha e_1 + beta e_2 by 2 x 2 Cramer's rule) and
    F_C.d = F_i . e_delta = sd scale d_i (e = sd e_delta)."""
    eax, eay, ebx, eby, egx, egy = edges
    (g1x, g1y), (g2x, g2y), (g3x, g3y) = planar
    d1, d2, d3 = ds
    f1 = scale / (eax * egy - eay * egx)
    f2 = scale / (eax * eby - eay * ebx)
    f3 = scale / (ebx * egy - eby * egx)
    sds = sd * scale
    return (
        (g1x * egy - g1y * egx) * f1,
        (eax * g1y - eay * g1x) * f1,
        sds * d1,
        (g2x * eby - g2y * ebx) * f2,
        (eax * g2y - eay * g2x) * f2,
        sds * d2,
        (g3x * egy - g3y * egx) * f3,
        (ebx * g3y - eby * g3x) * f3,
        sds * d3,
    )


_COMPONENT_ORDER = (
    "F_C1a",
    "F_C1g",
    "F_C1d",
    "F_C2a",
    "F_C2b",
    "F_C2d",
    "F_C3b",
    "F_C3g",
    "F_C3d",
)


def solve_exact_scalar(problem: ContactProblem, opening: str = "angle") -> ForceDistribution | None:
    """:func:`forcedist.exact.solve_exact`'s result for a 3-contact ``problem`` by the scalar
    kernel, or None when the kernel does not certify it (the caller takes its existing path).

    The result has the same fields as the fast path of ``solve_exact``: ``opening_scale`` =
    U(f) (:func:`forcedist.bounds.upper_bound` of the returned forces), mu_star (Eq. 15),
    margins (Eq. 24), and ``extras = {"solver": "newton", "certificate": {"kind": "kkt",
    "dual_wrench", "cone_multipliers", "upper", "lower"}, "components": {...}}``.
    ``opening`` must already be checked (:func:`forcedist.opening.check_opening`).

    Raises:
        DegenerateContactsError: as :meth:`ContactProblem.require_contact_plane` (no plane).
    """
    contacts = problem.contacts
    if len(contacts) != 3:
        return None
    c1, c2, c3 = contacts
    if not (c1.max_force is None and c2.max_force is None and c3.max_force is None):
        return None
    mu = [c1.mu, c2.mu, c3.mu]  # mu_i = 0 (a cable): _solve declines
    Pr = [c1.priority, c2.priority, c3.priority]
    positions = [c1.position.tolist(), c2.position.tolist(), c3.position.tolist()]
    normals = [c1.normal.tolist(), c2.normal.tolist(), c3.normal.tolist()]
    # Contact normals are unit already (forcedist.problem.Contact normalises them)
    sol = _solve(
        positions,
        normals,
        mu,
        Pr,
        problem.force.tolist(),
        problem.moment.tolist(),
        opening == "angle",
    )
    if not sol.certified:
        if sol.reason in ("no contact plane", "coincident contacts"):
            problem.require_contact_plane()  # raises unless the plane is merely close
        return None
    if sol.kind == "separating":  # infeasible: the result solve_exact's numpy path returns
        extras = {
            "solver": "newton",
            "certificate": {
                "kind": "separating_wrench",
                "dual_wrench": list(sol.dual_wrench),
                "cap_multipliers": [0.0, 0.0, 0.0],
                "verified": True,
            },
            "certified": True,  # the kernel checked the wrench in the units of the inputs
        }
        return ForceDistribution(
            False, "exact", opening, None, np.array(mu), None, None, True, extras
        )
    angle = opening == "angle"
    s = sol.opening_scale
    mu_star = []
    margins = []
    for mu_i, P_i in zip(mu, Pr, strict=True):
        if s >= P_i:  # saturated: the real cone, margin exactly 0 (Eq. 24)
            mu_star.append(_tan(_atan(mu_i)) if angle else mu_i)
            margins.append(0.0)
            continue
        frac = max(s / P_i, 0.0)
        if angle:  # phi*_i = phi_i frac (Eq. 15), so Eq. (24) gives 1 - frac
            mu_star.append(_tan(_atan(mu_i) * frac))
            margins.append(1.0 - frac)
        else:
            ms = mu_i * frac
            mu_star.append(ms)
            margins.append(min(max(1.0 - _atan(ms) / _atan(mu_i), 0.0), 1.0))
    if sol.kind == "zero":
        certificate = {"kind": "zero", "upper": 0.0, "lower": 0.0}
        solver = "zero"
    else:
        certificate = {
            "kind": "kkt",
            "dual_wrench": list(sol.dual_wrench),
            "cone_multipliers": list(sol.cone_multipliers),
            "upper": s,
            "lower": sol.lower,
        }
        solver = "newton"
    extras = {
        "solver": solver,
        "certificate": certificate,
        "components": dict(zip(_COMPONENT_ORDER, sol.components, strict=True)),
        "certified": True,  # the kernel's own certificate check (module docstring)
    }
    return ForceDistribution(
        True,
        "exact",
        opening,
        s,
        np.array(mu_star),
        np.array(sol.forces),
        np.array(margins),
        True,
        extras,
    )
