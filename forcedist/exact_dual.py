"""Exact three-contact optimum by the dual (support-function) formulation: :func:`solve_dual`.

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

Newton. The four equations ``sum_i L_i g_i(L_i^T u; tau_i(t)) = T``, ``u . u_ref = 1`` in (u, t)
are solved by damped Newton with the analytic Jacobian (``(N, 4, 4)`` solves over the batch), a
backtracking line search on the residual norm that rejects steps where some h_i is infinite, and
u renormalised to the unit sphere after every step (the equations are homogeneous of degree 0 in
u). Start: the IRLS point of :func:`forcedist.exact3._initial_point`, t0 its largest opening
demand, u0 the least-squares dual of the multiplier estimate L_i^T u = lambda_i grad_g theta_i.

Certificate (the ``"kkt"`` kind of :func:`forcedist.exact.verify_certificate`). The forces
F_i = d_i e + P g_i balance the load and lie on their cones at tau_i(t); the dual wrench y with
``A_i^T y = y_F + y_M x r_i = -gamma w_i`` (w_i = P v_i - kappa_i e) exists in closed form
(:func:`_dual_wrench`); it has y . w = 0 and
A_i^T y on the boundary of the dual of the cone at tau_i(t), so its Farkas bound L(y) = s*; the
multipliers lambda_i = gamma |w_i| |F_i| > 0 (normalised by sum_i lambda_i tau_i'(s*) = 1) are the
KKT multipliers of ``min s : theta_i(F_i) <= tau_i(s)``. A stance is certified when the Newton
residual is round-off, the equilibrium residual <= 1e-10 (scaled units), s* > 0, every
lambda_i > 0 (saturated cones included) and L(y) >= U(f) - 1e-10 max(1, U(f)) with U(f) the
largest opening demand of the forces (= s*).

Saturated cones. tau_i(t) = tau_i(min(t, P_i)): a cone with t >= P_i stays at its real angle
phi_i (its support point no longer depends on t, d tau_i/dt = 0) inside the same Newton; its
multiplier is that of theta_i <= phi_i, the normalisation runs over the unsaturated cones only
(at least one must be active), and its dual vector is moved into the interior of the real dual
cone by a relative 1e-11 of kappa_i (:func:`_saturated_kappa`) so that L(y) does not hinge on
round-off at exactly the real angle (y . w then is a relative 1e-11, inside the 1e-9 allowance).

One inactive contact j (lambda_j = 0, F_j strictly inside its cone). Then L_j^T u = 0, so
u = +-(rho_jy, -rho_jx, 1) / |.| (the moment about r_j), and the u-component of the equations is
the scalar ``f(t) = sum_{i != j} h_i(L_i^T u; tau_i(t)) - u . T = 0`` (:func:`_inactive_root`:
f is non-decreasing in t, f' = sum_i d_i (dkappa_i/dc_i) dc_i/dt; safeguarded Newton in
(0, max_i P_i]). Every root is a lower bound on s* (u . T > H(u, t) below it); g_j = the first
two components of T - sum_{i != j} L_i g_i (the third is f = 0) makes the forces balance, and
the candidate is an optimum iff F_j lies strictly inside C_j(tau_j(t)). The six candidates
(j, sign) are tried on the stances Newton leaves, each through the same certificate (kappa_j = 0,
w_j = 0, lambda_j = 0; the first certified one is kept: any two certified ones agree).
Newton runs ``first_iter`` iterations first; the one-inactive candidates are tried on the stances
it leaves (an optimum at a kink of H, where Newton cannot converge), and only the stances those
leave get the rest of ``max_iter``.

Infeasible stances (``DualSolution.infeasible``). No solution exists in the real cones iff some u
has ``f(u) = u . T - H(u) > 0`` with H at the real cones (tau_i = phi_i), and then the dual wrench
y of :func:`_dual_wrench` with ``A_i^T y = kappa_i e - P v_i`` (kappa_i the support multipliers)
is a separating wrench: ``-A_i^T y`` lies in the polar of the real cone i, and for any
equilibrium forces (F_i . e = d_i, sum_i L_i g_i = T)
``y . w = -sum_i A_i^T y . F_i = u . T - sum_i kappa_i d_i = f(u) > 0`` (Farkas). In order, each
step only on the stances the previous ones leave (cheap, certain exits first):

1. Empty section (closed form, :func:`_empty_section_certificate`): d_i < 0 while e lies inside
   the dual of the real cone i (n_i . e > sin phi_i: every force of the cone has F . e >= 0),
   or d_i > 0 while -e does. u = 0 and kappa = +-1 at contact i give y . w = |d_i| > 0.
2. Eight directions: the six inactive-contact directions (L_j^T u = 0, h_j = 0) and +-T/|T|.
3. The optimality Newton (above).
4. Ascent of the concave, positively homogeneous f on the unit sphere (:func:`_ascent`) from
   the Newton iterate, +-u0, -T/|T| and 26 fixed directions (H is finite only on part of the
   sphere when a section is a parabola or hyperbola): tangent-plane Newton and a projected
   gradient step, until f > 1e-13 (1 + |T|).

The multipliers are moved into the interior of the dual cones by a relative 1e-12 .. 1e-6
(:func:`_separating_from_direction`) and every certificate is checked by
:func:`farkas_separates` (the conditions under which :func:`forcedist.general.lower_bound`
returns +inf, so :func:`forcedist.exact.verify_certificate` accepts it), in the scaled units and
again in the units of the inputs. d_i < 0 with a hyperbolic section (the plane cuts the cone
below the apex) is handled by :func:`support_points` (the other root).
Everything else (two inactive contacts, unbounded squeeze, non-convergence) is left to the
caller's existing path.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np

__all__ = [
    "DualSolution",
    "PlaneFrame",
    "SupportPoints",
    "farkas_separates",
    "plane_frame",
    "solve_dual",
    "support_points",
]

_HALF_PI = 0.5 * np.pi
# fixed start directions of the separating ascent (the 26 of {-1, 0, 1}^3 without 0): H is
# finite only on part of the sphere when a section is a parabola or hyperbola
_GRID = [
    (i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)
]


@dataclass(frozen=True)
class PlaneFrame:
    """The contact-plane frame of stacked 3-contact problems (arrays over N stances).

    Attributes:
        e_delta: (N, 3) unit plane normal, oriented so that sum_i n_i . e_delta > 0.
        basis: (N, 3, 2) orthonormal in-plane basis P = [b1 b2], b1 x b2 = e_delta.
        rho: (N, 3, 2) in-plane contact coordinates rho_i = P^T r_i.
        height: (N,) h = e_delta . r_i (the same for the three points).
        d: (N, 3) fixed normal components d_i = F_i . e_delta (Eq. 5).
        target: (N, 3) T = (G, m) = (-P^T F_O, -e_delta . M_O).
    """

    e_delta: np.ndarray
    basis: np.ndarray
    rho: np.ndarray
    height: np.ndarray
    d: np.ndarray
    target: np.ndarray


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def plane_frame(positions, normals, force, moment) -> PlaneFrame:
    """The frame of the module docstring for positions (N, 3, 3), unit normals (N, 3, 3) and the
    wrench (F_O, M_O) about the origin, (N, 3) each."""
    r = np.asarray(positions, dtype=float)
    n = np.asarray(normals, dtype=float)
    F = np.asarray(force, dtype=float)
    M = np.asarray(moment, dtype=float)
    e = _unit(np.cross(r[:, 1] - r[:, 0], r[:, 2] - r[:, 0]))
    flip = np.sum(n @ e[..., None], axis=(1, 2)) < 0
    e = np.where(flip[:, None], -e, e)
    b1 = _unit(r[:, 1] - r[:, 0])
    b2 = np.cross(e, b1)
    P = np.stack([b1, b2], axis=-1)  # (N, 3, 2)
    rho = r @ P  # (N, 3, 2)
    h = np.einsum("nkd,nd->n", r, e) / 3.0
    G = -np.einsum("ndj,nd->nj", P, F)
    m = -np.sum(e * M, axis=-1)
    PM = np.einsum("ndj,nd->nj", P, M)
    JtPM = np.stack([PM[:, 1], -PM[:, 0]], axis=-1)  # J^T x = (x2, -x1)
    Lam = np.concatenate([np.ones((r.shape[0], 1, 3)), np.swapaxes(rho, 1, 2)], axis=1)
    rhs = np.concatenate([-np.sum(e * F, axis=-1)[:, None], h[:, None] * G + JtPM], axis=-1)
    d = np.linalg.solve(Lam, rhs[..., None])[..., 0]
    return PlaneFrame(e, P, rho, h, d, np.concatenate([G, m[:, None]], axis=-1))


@dataclass(frozen=True)
class SupportPoints:
    """Support points of the conic sections C_i in directions v (arrays of any batch shape).

    Attributes:
        g: (..., 2) the maximiser of v . g over C (in-plane part of the force F = d e + P g).
        h: (...) the support function value h(v) = v . g = d kappa* (+inf where invalid).
        valid: (...) the section is bounded in direction v (and d > 0).
        kappa: (...) the multiplier kappa* of the fixed normal component.
        lam: (...) the multiplier lambda = S / (2 d) of the cone constraint F^T Q F <= 0.
        hess: (..., 2, 2) Hessian of h in v (None unless asked for).
        dg_dc: (..., 2) derivative of g in c = 1 / sin^2(tau) (None unless asked for).
    """

    g: np.ndarray
    h: np.ndarray
    valid: np.ndarray
    kappa: np.ndarray
    lam: np.ndarray
    hess: np.ndarray | None = None
    dg_dc: np.ndarray | None = None


def support_points(v, n_p, b, d, c, derivatives: bool = False) -> SupportPoints:
    """Closed-form support points (module docstring) of C = {g : angle(d e + P g, n) <= tau}.

    Args:
        v: (..., 2) directions; n_p = P^T n (..., 2); b = n . e (...); d = F . e (...);
        c = 1 / sin^2(tau) (...).
        derivatives: also return the Hessian of h and dg/dc.
    """
    a = np.sum(n_p * v, axis=-1)
    A = 1.0 - c * b * b
    B = c * a * b
    C = np.sum(v * v, axis=-1) - c * a * a
    D = B * B - A * C
    with np.errstate(all="ignore"):
        S0 = np.sqrt(D)
        # d > 0: the smallest kappa with w(kappa) in the polar cone (the root where q decreases);
        # d < 0: the largest one (the root where q increases), a bounded interval only for a
        # hyperbolic section (A > 0); the formulas below then hold with S -> -S
        neg = d < 0.0
        k_lo = np.where(B >= 0.0, (-B - S0) / A, C / (S0 - B))
        k_hi = np.where(B <= 0.0, (-B + S0) / A, C / (-B - S0))
        kappa = np.where(neg, k_hi, k_lo)
        S = np.where(neg, -S0, S0)
        nu = a - kappa * b
        valid = (
            (D > 0.0)
            & np.isfinite(kappa)
            & (nu < 0.0)
            & (S0 > 0.0)
            & ((d > 0.0) | (neg & (A > 0.0)))
        )
        g = (d / S)[..., None] * (v - (c * nu)[..., None] * n_p)
    g = np.where(valid[..., None], g, np.nan)
    h = np.where(valid, d * kappa, np.inf)
    lam = np.where(valid, S / (2.0 * d), np.nan)
    if not derivatives:
        return SupportPoints(g, h, valid, kappa, lam)
    with np.errstate(all="ignore"):
        nn = n_p[..., :, None] * n_p[..., None, :]
        ng = n_p[..., :, None] * g[..., None, :]
        eye = np.eye(2)
        hess = (
            (d / S)[..., None, None] * (eye - c[..., None, None] * nn)
            + (c * b / S)[..., None, None] * (ng + np.swapaxes(ng, -1, -2))
            + (A / (d * S))[..., None, None] * (g[..., :, None] * g[..., None, :])
        )
        k_c = -nu * nu / (2.0 * S)
        dg_dc = ((d / S) * (c * b * k_c - nu))[..., None] * n_p + g * ((b * nu + A * k_c) / S)[
            ..., None
        ]
    return SupportPoints(g, h, valid, kappa, lam, hess, dg_dc)


def _openings(t, phi, mu, P, opening):
    """c_i(t) = 1 / sin^2 tau_i(t), dc_i/dt and tau_i(t), tau_i'(t) (unsaturated), (M, 3)."""
    t = t[:, None]
    if opening == "angle":
        k = phi / P
        tau = k * t
        s = np.sin(tau)
        c = 1.0 / (s * s)
        dc = -2.0 * np.cos(tau) / (s * s * s) * k
        dtau = k + 0.0 * t
    else:
        k = mu / P
        ms = k * t
        tau = np.arctan(ms)
        c = 1.0 + 1.0 / (ms * ms)
        dc = -2.0 / (ms * ms * ms) * k
        dtau = k / (1.0 + ms * ms)
    return c, dc, tau, dtau


def _openings_sat(t, phi, mu, P, opening):
    """As :func:`_openings` with saturation: tau_i(t) = tau_i(min(t, P_i)) (the cone stops at its
    real angle phi_i once t >= P_i; there dc_i/dt = dtau_i/dt = 0). Also the mask t >= P_i."""
    tt = np.minimum(t[:, None], P)
    sat = t[:, None] >= P
    if opening == "angle":
        k = phi / P
        tau = k * tt
        s = np.sin(tau)
        c = 1.0 / (s * s)
        dc = np.where(sat, 0.0, -2.0 * np.cos(tau) / (s * s * s) * k)
        dtau = np.where(sat, 0.0, k)
    else:
        k = mu / P
        ms = k * tt
        tau = np.arctan(ms)
        c = 1.0 + 1.0 / (ms * ms)
        dc = np.where(sat, 0.0, -2.0 / (ms * ms * ms) * k)
        dtau = np.where(sat, 0.0, k / (1.0 + ms * ms))
    return c, dc, tau, dtau, sat


@dataclass(frozen=True)
class DualSolution:
    """Output of :func:`solve_dual` (arrays over N stances; units of the inputs).

    Attributes:
        certified: (N,) the optimum is certified (module docstring); elsewhere the other
            fields are NaN and the caller must use another path.
        s: (N,) s* = U(f), the largest opening demand of the forces.
        forces: (N, 3, 3) F_i = d_i e + P g_i, on their cones at tau_i(s*).
        lam: (N, 3) KKT multipliers (A_i^T y = -lambda_i grad_F theta_i, sum lambda_i tau_i' = 1).
        dual_wrench: (N, 6) y (same units as the inputs: positions and wrench as given).
        u: (N, 3) the unit dual direction u* (grad_u H(u*, s*) = T).
        lower: (N,) the Farkas bound L(y) of the dual wrench (>= s* - 1e-10 max(1, s*)).
        iterations: (N,) Newton iterations.
        residual: (N,) final |sum_i L_i g_i - T|.
    """

    certified: np.ndarray
    s: np.ndarray
    forces: np.ndarray
    lam: np.ndarray
    dual_wrench: np.ndarray
    u: np.ndarray
    lower: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    infeasible: np.ndarray


class _Stances:
    """Per-stance constants of the Newton iteration (a subset of the batch)."""

    def __init__(self, fr: PlaneFrame, normals, mu, P, opening, idx=None):
        sel = slice(None) if idx is None else idx
        self.opening = opening
        self.rho = fr.rho[sel]
        self.d = fr.d[sel]
        self.T = fr.target[sel]
        basis = fr.basis[sel]
        n = normals[sel]
        self.n_p = n @ basis  # (M, 3, 2)
        self.b = np.einsum("nkd,nd->nk", n, fr.e_delta[sel])
        self.mu = mu[sel]
        self.phi = np.arctan(self.mu)
        self.P = P[sel]
        M = self.rho.shape[0]
        L = np.zeros((M, 3, 3, 2))
        L[:, :, 0, 0] = 1.0
        L[:, :, 1, 1] = 1.0
        L[:, :, 2, 0] = -self.rho[..., 1]
        L[:, :, 2, 1] = self.rho[..., 0]
        self.L = L
        # beyond max_i P_i every cone is saturated (the t-column of the Jacobian vanishes)
        self.t_max = np.max(self.P, axis=-1) * (1.0 - 1e-12) + 0.0 * M

    def take(self, idx):
        out = object.__new__(_Stances)
        for key, value in self.__dict__.items():
            out.__dict__[key] = value[idx] if isinstance(value, np.ndarray) else value
        return out

    def evaluate(self, u, t, jacobian: bool = True):
        """Residual R (M, 3), validity (M,), support points and (optionally) J (M, 4, 4).

        Written out with L_i = [[1, 0], [0, 1], [-rho_y, rho_x]]: v_i = L_i^T u =
        (u_1 - rho_y u_3, u_2 + rho_x u_3), L_i g = (g_x, g_y, rho_x g_y - rho_y g_x).
        """
        rx, ry = self.rho[..., 0], self.rho[..., 1]
        v = np.stack([u[:, :1] - ry * u[:, 2:3], u[:, 1:2] + rx * u[:, 2:3]], axis=-1)
        with np.errstate(all="ignore"):
            c, dc, _tau, _dtau, _sat = _openings_sat(t, self.phi, self.mu, self.P, self.opening)
        sp = support_points(v, self.n_p, self.b, self.d, c, derivatives=jacobian)
        ok = np.all(sp.valid, axis=-1) & (t > 0.0) & (t < self.t_max)
        gx, gy = sp.g[..., 0], sp.g[..., 1]
        R = np.stack([gx.sum(axis=-1), gy.sum(axis=-1), (rx * gy - ry * gx).sum(axis=-1)], axis=-1)
        R = np.where(ok[:, None], R - self.T, np.inf)
        if not jacobian:
            return R, ok, sp, None
        H = sp.hess
        h11, h12, h22 = H[..., 0, 0], H[..., 0, 1], H[..., 1, 1]
        J = np.empty((u.shape[0], 4, 4))
        J[:, 0, 0] = h11.sum(axis=-1)
        J[:, 0, 1] = J[:, 1, 0] = h12.sum(axis=-1)
        J[:, 1, 1] = h22.sum(axis=-1)
        J[:, 0, 2] = J[:, 2, 0] = (rx * h12 - ry * h11).sum(axis=-1)
        J[:, 1, 2] = J[:, 2, 1] = (rx * h22 - ry * h12).sum(axis=-1)
        J[:, 2, 2] = (ry * ry * h11 - 2.0 * rx * ry * h12 + rx * rx * h22).sum(axis=-1)
        dgx, dgy = sp.dg_dc[..., 0] * dc, sp.dg_dc[..., 1] * dc
        J[:, 0, 3] = dgx.sum(axis=-1)
        J[:, 1, 3] = dgy.sum(axis=-1)
        J[:, 2, 3] = (rx * dgy - ry * dgx).sum(axis=-1)
        J[:, 3, :3] = u
        J[:, 3, 3] = 0.0
        return R, ok, sp, J


def _start(positions, normals, mu, P, opening, force, moment, fr: PlaneFrame):
    """(u0, t0): IRLS point (forcedist.exact3) -> largest demand and least-squares dual."""
    from forcedist.exact3 import _initial_point, component_parametrisation

    phi = np.arctan(mu)
    a, B = component_parametrisation(positions, force, moment)
    cw = P / (phi if opening == "angle" else mu)
    p = _initial_point(a, B, normals, cw)
    F = a + np.einsum("nkdm,nm->nkd", B, p)
    N = np.sum(F * normals, axis=-1)
    tan_v = F - N[..., None] * normals
    rho = np.linalg.norm(tan_v, axis=-1)
    theta = np.arctan2(rho, N)
    that = tan_v / np.maximum(rho, 1e-300)[..., None]
    r2 = np.maximum(rho * rho + N * N, 1e-300)
    gF = (N[..., None] * that - rho[..., None] * normals) / r2[..., None]
    demand = cw * theta if opening == "angle" else cw * np.tan(np.minimum(theta, 1.5))
    t0 = np.max(demand, axis=-1)
    # multipliers of the IRLS objective sum_i sigma_i^(2q) at its last weights (q = 4):
    # lambda_i ~ sigma_i^(2q - 1) d sigma_i / d theta_i
    rel = demand / np.maximum(t0[:, None], 1e-300)
    lam = rel**7 * (cw if opening == "angle" else cw * (1.0 + np.tan(np.minimum(theta, 1.5)) ** 2))
    lam = np.maximum(lam, 1e-3 * np.max(lam, axis=-1, keepdims=True))
    nu = np.einsum("ndj,nkd->nkj", fr.basis, gF)  # grad_g theta_i
    nu = nu / np.maximum(np.linalg.norm(nu, axis=-1, keepdims=True), 1e-300)
    # least squares: L_i^T u = lam_i nu_i
    L = np.zeros((*positions.shape[:2], 3, 2))
    L[:, :, 0, 0] = 1.0
    L[:, :, 1, 1] = 1.0
    L[:, :, 2, 0] = -fr.rho[..., 1]
    L[:, :, 2, 1] = fr.rho[..., 0]
    LLt = np.einsum("nkab,nkcb->nac", L, L)
    rhs = np.einsum("nkab,nkb->na", L, lam[..., None] * nu)
    u0 = np.linalg.solve(LLt, rhs[..., None])[..., 0]
    u0 = _unit(u0)
    return u0, np.maximum(t0, 1e-6)


def solve_dual(
    positions,
    normals,
    mu,
    priorities,
    force,
    moment,
    opening: str = "angle",
    max_iter: int = 16,
    tol: float = 1e-13,
    inactive: bool = True,
    separate: bool = True,
    separate_iter: int = 12,
    first_iter: int = 8,
) -> DualSolution:
    """Exact s* of N three-contact stances by Newton on the dual optimality conditions.

    Args:
        positions: (N, 3, 3) contact points; normals: (N, 3, 3) normals (any length > 0);
        mu, priorities: (N, 3), all mu_i > 0; force, moment: (N, 3) the external wrench about
            the origin. Internally centred and scaled like :func:`forcedist.batch.solve_batch`
            (contact spread 1, load scale 1); results are in the units of the inputs.
        opening: ``"angle"`` or ``"friction"``.
        max_iter: Newton iterations; tol: residual tolerance |sum L_i g_i - T| (scaled units).
        inactive: also try the one-inactive-contact candidates on the stances Newton leaves.
        first_iter: Newton iterations before the one-inactive-contact candidates are tried
            (the rest of ``max_iter`` is spent on the stances those leave).
        separate: certify infeasibility (module docstring, "Infeasible stances"): the
            closed-form empty-section test and a few directions before the Newton, the ascent
            of u . T - H(u) (at most ``separate_iter`` steps) on the stances it leaves.

    Returns:
        :class:`DualSolution`; stances with ``certified = False`` must be solved another way.
    """
    r0 = np.asarray(positions, dtype=float)
    n = np.asarray(normals, dtype=float)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    mu = np.asarray(mu, dtype=float)
    P = np.asarray(priorities, dtype=float)
    force0 = np.asarray(force, dtype=float)
    moment0 = np.asarray(moment, dtype=float)
    Nst = r0.shape[0]
    # units (the answer does not depend on them): centre, contact spread, load scale
    centre = r0.mean(axis=1)
    rel = r0 - centre[:, None, :]
    length = np.max(np.linalg.norm(rel, axis=-1), axis=-1)
    length = np.where(length > 0, length, 1.0)
    r = rel / length[:, None, None]
    M_c = moment0 - np.cross(centre, force0)
    load = np.linalg.norm(force0, axis=-1) + np.linalg.norm(M_c, axis=-1) / length
    load = np.where(load > 0, load, 1.0)
    force = force0 / load[:, None]
    moment = M_c / (load * length)[:, None]
    wrench = np.concatenate([force, moment], axis=-1)
    out = {
        "certified": np.zeros(Nst, dtype=bool),
        "s": np.full(Nst, np.nan),
        "forces": np.full((Nst, 3, 3), np.nan),
        "lam": np.full((Nst, 3), np.nan),
        "y": np.full((Nst, 6), np.nan),
        "lower": np.full(Nst, np.nan),
    }
    infeasible = np.zeros(Nst, dtype=bool)
    u = np.full((Nst, 3), np.nan)
    iters = np.zeros(Nst, dtype=int)
    res = np.full(Nst, np.inf)
    with np.errstate(all="ignore"):
        fr = plane_frame(r, n, force, moment)
        st = _Stances(fr, n, mu, P, opening)
        # (1) an empty section C_i (the plane F . e = d_i misses the real cone): closed form
        ok, y_sep = _empty_section_certificate(st, fr, r, n, mu, wrench)
        infeasible |= ok
        out["y"][ok] = y_sep[ok]
        # (2) cheap directions: u . T > H(u) at the real cones
        idx = np.nonzero(~infeasible)[0]
        if idx.size:
            sub, frs = st.take(idx), _take_frame(fr, idx)
            cands = [_inactive_direction(sub, j, sg) for j in range(3) for sg in (1.0, -1.0)]
            cands += [-_unit(sub.T), _unit(sub.T)]
            ok, y_sep, _best_u, _best_gap = _try_directions(
                sub, frs, r[idx], n[idx], mu[idx], wrench[idx], cands
            )
            infeasible[idx[ok]] = True
            out["y"][idx[ok]] = y_sep[ok]
        # (3) the optimality Newton (and one inactive contact) on the rest
        idx = np.nonzero(~infeasible)[0]
        if idx.size:
            sub, frs = st.take(idx), _take_frame(fr, idx)
            ri, ni, mui, Pi, fi, mi = r[idx], n[idx], mu[idx], P[idx], force[idx], moment[idx]
            u0, t0 = _start(ri, ni, mui, Pi, opening, fi, mi, frs)
            scale = 1.0 + np.linalg.norm(frs.target, axis=-1)
            # a first round of Newton; an optimum with an inactive contact (a kink of H, where
            # Newton cannot converge) is found by the 1-D roots instead, and only the stances
            # left continue the Newton from where they stopped
            first = min(max_iter, first_iter) if inactive else max_iter
            conv, it_, res_ = _newton_state(sub, u0, t0, first, tol * scale)
            u_i, t_i, c_i = conv.u.copy(), conv.t.copy(), conv.converged.copy()
            o = _certify(sub, frs, ri, ni, mui, Pi, fi, mi, opening, u_i, t_i, c_i)
            if inactive:
                left = np.nonzero(~o["certified"])[0]
                if left.size:
                    res_in, u_in, _t_in = _solve_inactive(
                        sub, frs, ri, ni, mui, Pi, fi, mi, opening, left
                    )
                    got = left[res_in["certified"]]
                    for key in out:
                        o[key][got] = res_in[key][res_in["certified"]]
                    u_i[got] = u_in[res_in["certified"]]
                    res_ = res_.copy()
                    res_[got] = 0.0
                left = np.nonzero(~o["certified"] & ~c_i)[0]
                if left.size and max_iter > first:
                    s2, fr2 = sub.take(left), _take_frame(frs, left)
                    c2, it2, res2 = _newton_state(
                        s2, u_i[left], t_i[left], max_iter - first, (tol * scale)[left]
                    )
                    o2 = _certify(
                        s2,
                        fr2,
                        ri[left],
                        ni[left],
                        mui[left],
                        Pi[left],
                        fi[left],
                        mi[left],
                        opening,
                        c2.u,
                        c2.t,
                        c2.converged,
                    )
                    for key in out:
                        o[key][left] = o2[key]
                    u_i[left], t_i[left] = c2.u, c2.t
                    it_[left] += it2
                    res_[left] = res2
            for key in out:
                out[key][idx] = o[key]
            u[idx], iters[idx], res[idx] = u_i, it_, res_
            # (4) ascent of u . T - H(u) at the real cones on the stances left undecided
            left = np.nonzero(~o["certified"])[0]
            if left.size and separate:
                gl = idx[left]
                s2, fr2 = sub.take(left), _take_frame(frs, left)
                starts = [u_i[left], u0[left], -u0[left], -_unit(s2.T)]
                ok, y_sep, u_sep = _ascent(
                    s2, fr2, r[gl], n[gl], mu[gl], wrench[gl], starts, separate_iter
                )
                infeasible[gl[ok]] = True
                out["y"][gl[ok]] = y_sep[ok]
                u[gl[ok]] = u_sep[ok]
    y = out["y"]
    yM = y[:, 3:] / length[:, None]
    yF = y[:, :3] + np.cross(centre, y[:, 3:]) / length[:, None]
    y = np.concatenate([yF, yM], axis=-1) / load[:, None]
    # the separating wrenches once more in the units of the inputs (round-off of the change)
    w0 = np.concatenate([force0, moment0], axis=-1)
    kept = infeasible & farkas_separates(r0, n, mu, w0, np.where(infeasible[:, None], y, 0.0))
    y = np.where((out["certified"] | kept)[:, None], y, np.nan)
    return DualSolution(
        out["certified"],
        out["s"],
        out["forces"] * load[:, None, None],
        out["lam"],
        y,
        u,
        out["lower"],
        iters,
        res,
        kept,
    )


def _take_frame(fr: PlaneFrame, idx) -> PlaneFrame:
    return PlaneFrame(*(getattr(fr, k)[idx] for k in PlaneFrame.__dataclass_fields__))


def farkas_separates(positions, normals, mu, wrench, y) -> np.ndarray:
    """(N,) bool: y is a separating wrench for the real cones, by exactly the test of
    :func:`forcedist.general.lower_bound` returning +inf (so that
    :func:`forcedist.exact.verify_certificate` accepts it): ``y . w > 0`` and every
    ``v_i = A_i^T y = y_F + y_M x r_i`` is (numerically) zero, ``|v_i| <= 1e-14 max(1, |y|)``, or
    lies in the dual of the real cone, ``pi/2 - angle(v_i, n_i) >= atan(mu_i)``.

    Farkas: any equilibrium ``sum_i A_i F_i + w = 0`` with F_i in the cones would give
    ``0 <= sum_i v_i . F_i = -y . w < 0``. Arrays: positions, normals (unit) (N, 3, 3), mu (N, 3),
    wrench (N, 6) = (F_O, M_O) about the origin of the positions, y (N, 6).
    """
    v = y[:, None, :3] + np.cross(y[:, None, 3:], positions)
    vn = np.sum(v * normals, axis=-1)
    vt = np.linalg.norm(v - vn[..., None] * normals, axis=-1)
    with np.errstate(all="ignore"):
        room = _HALF_PI - np.arctan2(vt, vn)
        tiny = (
            np.linalg.norm(v, axis=-1)
            <= 1e-14 * np.maximum(1.0, np.linalg.norm(y, axis=-1))[:, None]
        )
        inside = tiny | (room >= np.arctan(mu))
        return (
            np.all(inside, axis=-1)
            & (np.sum(y * wrench, axis=-1) > 0.0)
            & np.all(np.isfinite(y), axis=-1)
        )


def _plane_signs(st):
    """s_i = +1 where e lies strictly inside the dual of the real cone i (n_i . e > sin phi_i:
    the section is an ellipse and every F in the cone has F . e >= 0), -1 where -e does
    (n_i . e < -sin phi_i), 0 otherwise (the plane through the apex cuts the cone)."""
    sin_phi = st.mu / np.sqrt(1.0 + st.mu * st.mu)
    return np.where(st.b > sin_phi, 1.0, np.where(st.b < -sin_phi, -1.0, 0.0))


def _empty_section_certificate(st, fr, r, n, mu, wrench):
    """Infeasibility decided by one contact: C_i is empty when d_i < 0 while every force of the
    real cone has F . e >= 0 (s_i = +1 of :func:`_plane_signs`), or d_i > 0 while F . e <= 0
    (s_i = -1). Certificate (u = 0, A_i^T y = kappa_i e, :func:`_dual_wrench`): kappa_i = s_i at
    the offending contact(s), kappa_j = eps s_j elsewhere (s_j = 0: A_j^T y = 0; eps = min(1e-3,
    a quarter of sum_bad |d_i| / sum_others |d_j|)), so that
    ``A_j^T y = kappa_j e`` lies in the dual of every real cone and
    ``y . w = -sum_j kappa_j d_j > 0``. Returns (ok (N,), y (N, 6)) in the units of the inputs."""
    sg = _plane_signs(st)
    bad = sg * st.d < 0.0
    # the others' share -eps sum_j s_j d_j of y . w stays below a quarter of the offending one
    gain = np.sum(np.where(bad, -sg * st.d, 0.0), axis=-1)
    cost = np.sum(np.where(bad, 0.0, np.abs(st.d)), axis=-1)
    eps = np.minimum(1e-3, 0.25 * gain / np.maximum(cost, 1e-300))[:, None]
    kappa = np.where(bad, sg, eps * sg)
    yw = -np.sum(kappa * st.d, axis=-1)
    ok = np.any(bad, axis=-1) & (yw > 0.0)
    if not np.any(ok):
        return ok, np.full((r.shape[0], 6), np.nan)
    y = _dual_wrench(fr, np.zeros((r.shape[0], 3)), kappa)
    ok &= farkas_separates(r, n, mu, wrench, y)
    return ok, y


def _real_eval(st, u, hessian: bool = False):
    """u . T - H(u) at the real cones (tau_i = phi_i), with its gradient T - sum_i L_i g_i and
    (optionally) K = sum_i L_i Hess h_i L_i^T; contacts with L_i^T u = 0 contribute h_i = 0
    (kappa_i = 0). Returns (gap (M,), -inf where some h_i = inf; grad (M, 3); K; kappa (M, 3);
    v (M, 3, 2); zero (M, 3))."""
    rx, ry = st.rho[..., 0], st.rho[..., 1]
    v = np.stack([u[:, :1] - ry * u[:, 2:3], u[:, 1:2] + rx * u[:, 2:3]], axis=-1)
    c = 1.0 + 1.0 / (st.mu * st.mu)
    sp = support_points(v, st.n_p, st.b, st.d, c, derivatives=hessian)
    zero = np.linalg.norm(v, axis=-1) <= 1e-12 * np.linalg.norm(u, axis=-1)[:, None]
    valid = np.all(sp.valid | zero, axis=-1)
    h = np.where(zero, 0.0, sp.h)
    gap = np.where(valid, np.sum(u * st.T, axis=-1) - np.sum(h, axis=-1), -np.inf)
    g = np.where(zero[..., None], 0.0, sp.g)
    gx, gy = g[..., 0], g[..., 1]
    Lg = np.stack([gx.sum(axis=-1), gy.sum(axis=-1), (rx * gy - ry * gx).sum(axis=-1)], axis=-1)
    grad = st.T - Lg
    kappa = np.where(zero, 0.0, sp.kappa)
    K = None
    if hessian:
        H = np.where(zero[..., None, None], 0.0, sp.hess)
        h11, h12, h22 = H[..., 0, 0], H[..., 0, 1], H[..., 1, 1]
        K = np.empty((u.shape[0], 3, 3))
        K[:, 0, 0] = h11.sum(axis=-1)
        K[:, 0, 1] = K[:, 1, 0] = h12.sum(axis=-1)
        K[:, 1, 1] = h22.sum(axis=-1)
        K[:, 0, 2] = K[:, 2, 0] = (rx * h12 - ry * h11).sum(axis=-1)
        K[:, 1, 2] = K[:, 2, 1] = (rx * h22 - ry * h12).sum(axis=-1)
        K[:, 2, 2] = (ry * ry * h11 - 2.0 * rx * ry * h12 + rx * rx * h22).sum(axis=-1)
    return gap, grad, K, kappa, v, zero


def _separating_from_direction(st, fr, r, n, mu, wrench, u, kappa, v, zero):
    """The separating wrench of a direction u with u . T > H(u) (real cones).

    y = :func:`_dual_wrench` (fr, u, kappa') has ``A_i^T y = -(P v_i - kappa'_i e)`` and
    ``y . w = u . T - sum_i kappa'_i d_i`` (for any equilibrium forces, F_i . e = d_i). With
    kappa' = kappa* (the support multipliers) -w_i lies on the boundary of the real dual cone and
    y . w = u . T - H(u) > 0; kappa' = kappa* + sign(d_i) beta (|kappa*| + |v_i|) (beta = 1e-12
    .. 1e-6: q(kappa) decreases through kappa* for d_i > 0 and increases for d_i < 0, so w_i
    moves into the polar cone) makes the membership
    strict against round-off; contacts with v_i = 0 take kappa'_j = beta s_j
    (:func:`_plane_signs`). The smallest beta that passes :func:`farkas_separates` is used.
    Returns (ok (M,), y (M, 6))."""
    M = u.shape[0]
    ok = np.zeros(M, dtype=bool)
    y = np.full((M, 6), np.nan)
    sg = _plane_signs(st)
    vn = np.linalg.norm(v, axis=-1)
    for beta in (1e-12, 1e-10, 1e-8, 1e-6):
        todo = np.nonzero(~ok)[0]
        if todo.size == 0:
            break
        kz = kappa[todo]
        bump = np.sign(st.d[todo]) * beta * (np.abs(kz) + vn[todo])
        k2 = np.where(zero[todo], beta * sg[todo], kz + bump)
        trial = _dual_wrench(_take_frame(fr, todo), u[todo], k2)
        good = farkas_separates(r[todo], n[todo], mu[todo], wrench[todo], trial)
        ok[todo[good]] = True
        y[todo[good]] = trial[good]
    return ok, y


def _try_directions(st, fr, r, n, mu, wrench, cands):
    """Certify infeasibility from a list of directions (each (M, 3), unit), all evaluated in one
    stacked call; the best direction (largest u . T - H(u)) of each stance is tried first, then
    the other separating ones. Returns (ok, y, best u, its gap)."""
    M = st.T.shape[0]
    C = len(cands)
    U = np.concatenate(cands)  # (C M, 3), candidate-major
    rows = np.tile(np.arange(M), C)
    gap, _grad, _K, kappa, v, zero = _real_eval(st.take(rows), U)
    gapm = gap.reshape(C, M)
    order = np.argsort(-gapm, axis=0, kind="stable")
    best = order[0]
    best_u = U.reshape(C, M, 3)[best, np.arange(M)]
    best_gap = gapm[best, np.arange(M)]
    ok = np.zeros(M, dtype=bool)
    y = np.full((M, 6), np.nan)
    tol = 1e-13 * (1.0 + np.linalg.norm(st.T, axis=-1))
    for rank in range(C):
        ci = order[rank]
        todo = np.nonzero(~ok & (gapm[ci, np.arange(M)] > tol))[0]
        if todo.size == 0:
            break
        flat = ci[todo] * M + todo
        got, yt = _separating_from_direction(
            st.take(todo),
            _take_frame(fr, todo),
            r[todo],
            n[todo],
            mu[todo],
            wrench[todo],
            U[flat],
            kappa[flat],
            v[flat],
            zero[flat],
        )
        ok[todo[got]] = True
        y[todo[got]] = yt[got]
    return ok, y, best_u, best_gap


def _ascent(st, fr, r, n, mu, wrench, starts, max_iter):
    """Maximise the concave, positively homogeneous f(u) = u . T - H(u) (real cones) on the unit
    sphere, from the best of ``starts`` and 26 fixed directions, until f > 1e-13 (1 + |T|) gives a
    separating wrench (:func:`_separating_from_direction`). Newton in the tangent plane: with
    grad f = T - sum_i L_i g_i and Hess f = -K (K u = 0 by homogeneity),
    ``[[K, u], [u^T, 0]] (delta, m) = (grad f, 0)``, u <- unit(u + alpha delta), alpha halved
    until f increases (and stays finite); also a projected-gradient step (H has kinks where some
    L_i^T u = 0, near which Newton stalls), the better of the two is kept (only when the full
    Newton step fails); a stance stops once f <= 0 no longer increases (a maximum <= 0: no
    separation). Returns (ok (M,), y (M, 6), u (M, 3))."""
    M = st.T.shape[0]
    grid = [np.broadcast_to(_unit(np.array(g, dtype=float)), (M, 3)) for g in _GRID]
    ok, y, u, gap = _try_directions(st, fr, r, n, mu, wrench, [_unit(s) for s in starts] + grid)
    tol = 1e-13 * (1.0 + np.linalg.norm(st.T, axis=-1))
    todo = np.nonzero(~ok & np.isfinite(gap))[0]
    for _ in range(max_iter):
        if todo.size == 0:
            break
        s2 = st.take(todo)
        uc = u[todo]
        g0, grad, K, _kappa, _v, _zero = _real_eval(s2, uc, hessian=True)
        A = np.zeros((todo.size, 4, 4))
        A[:, :3, :3] = K
        A[:, :3, 3] = uc
        A[:, 3, :3] = uc
        rhs = np.concatenate([grad, np.zeros((todo.size, 1))], axis=-1)
        step = _solve(A, rhs)[:, :3]
        proj = grad - np.sum(grad * uc, axis=-1, keepdims=True) * uc
        bad = ~np.all(np.isfinite(step), axis=-1) | (np.sum(step * proj, axis=-1) <= 0.0)
        step = np.where(bad[:, None], proj, step)
        # and a projected-gradient step of 0.5 rad (Newton stalls near a kink of H, where some
        # L_i^T u = 0); the better of the two backtracked trials is taken
        gstep = 0.5 * _unit(proj)
        moved = np.zeros(todo.size, dtype=bool)
        full = np.zeros(todo.size, dtype=bool)
        for direction in (step, gstep):
            pend = np.nonzero(np.all(np.isfinite(direction), axis=-1) & ~full)[0]
            if pend.size == 0:
                continue
            # the backtracking alphas 1, 1/2, ..., 1/512 in one stacked evaluation
            alphas = 0.5 ** np.arange(10)
            tu = _unit(uc[pend][None] + alphas[:, None, None] * direction[pend][None])
            tg = _real_eval(s2.take(np.tile(pend, alphas.size)), tu.reshape(-1, 3))[0]
            tg = tg.reshape(alphas.size, pend.size)
            good = np.isfinite(tg) & (tg > np.maximum(g0[pend], gap[todo[pend]])[None])
            first = np.argmax(good, axis=0)
            hit = np.any(good, axis=0)
            gi = pend[hit]
            u[todo[gi]] = tu[first[hit], np.nonzero(hit)[0]]
            gap[todo[gi]] = tg[first[hit], np.nonzero(hit)[0]]
            moved[gi] = True
            full[gi] |= first[hit] == 0  # a full Newton step: no gradient trial needed
        cand = np.nonzero(moved & (gap[todo] > tol[todo]))[0]
        if cand.size:
            ci = todo[cand]
            _g, _gr, _K, kappa, v, zero = _real_eval(st.take(ci), u[ci])
            got, yt = _separating_from_direction(
                st.take(ci),
                _take_frame(fr, ci),
                r[ci],
                n[ci],
                mu[ci],
                wrench[ci],
                u[ci],
                kappa,
                v,
                zero,
            )
            ok[ci[got]] = True
            y[ci[got]] = yt[got]
        # converged to a maximum <= 0 (a feasible stance: sup f = 0 at s* <= max P_i): stop
        stalled = gap[todo] - g0 <= 1e-10 * (1.0 + np.abs(g0))
        todo = todo[moved & ~ok[todo] & ~(stalled & (gap[todo] <= 0.0))]
    return ok, y, u


@dataclass(frozen=True)
class _NewtonState:
    u: np.ndarray
    t: np.ndarray
    converged: np.ndarray


def _newton_state(st, u, t, max_iter, tol):
    """:func:`_newton` keeping the final (u, t) of every stance."""
    M = u.shape[0]
    u_out = u.copy()
    t_out = t.copy()
    conv = np.zeros(M, dtype=bool)
    iters = np.zeros(M, dtype=int)
    res = np.full(M, np.inf)
    todo = np.arange(M)
    sub = st
    R, ok, _sp, J = sub.evaluate(u, t)
    for _ in range(6):  # a start outside the domain of H: widen the opening
        bad = ~ok
        if not np.any(bad):
            break
        t = np.where(bad, np.minimum(2.0 * t, 0.9 * sub.t_max), t)
        R, ok, _sp, J = sub.evaluate(u, t)
    norm = np.linalg.norm(R, axis=-1)
    tol = np.broadcast_to(tol, (M,)).copy()
    for _it in range(max_iter + 1):
        u_out[todo], t_out[todo], res[todo] = u, t, norm
        done_now = ok & (norm <= tol[todo])
        conv[todo[done_now]] = True
        keep = ok & ~done_now
        if _it == max_iter or not np.any(keep):
            break
        todo, u, t, R, J, norm = todo[keep], u[keep], t[keep], R[keep], J[keep], norm[keep]
        sub = sub.take(keep)
        rhs = np.concatenate([-R, np.zeros((todo.size, 1))], axis=-1)
        step = _solve(J, rhs)
        finite = np.all(np.isfinite(step), axis=-1)
        step = np.where(finite[:, None], step, 0.0)
        alpha = np.ones(todo.size)
        accepted = np.zeros(todo.size, dtype=bool)
        new = [u.copy(), t.copy(), R.copy(), J.copy(), norm.copy()]
        pending = np.nonzero(finite)[0]
        for _ls in range(8):
            if pending.size == 0:
                break
            a_ = alpha[pending]
            tu = _unit(u[pending] + a_[:, None] * step[pending, :3])
            tt = t[pending] + a_ * step[pending, 3]
            tR, tok, _tsp, tJ = sub.take(pending).evaluate(tu, tt)
            tn = np.linalg.norm(tR, axis=-1)
            good = tok & (tn <= (1.0 - 1e-4 * a_) * norm[pending])
            gi = pending[good]
            accepted[gi] = True
            for arr, val in zip(new, (tu, tt, tR, tJ, tn), strict=True):
                arr[gi] = val[good]
            alpha[pending[~good]] *= 0.5
            pending = pending[~good]
        iters[todo] += 1
        u, t, R, J, norm = new
        ok = accepted
    return _NewtonState(u_out, t_out, conv), iters, res


def _solve(J, rhs):
    try:
        return np.linalg.solve(J, rhs[..., None])[..., 0]
    except np.linalg.LinAlgError:
        out = np.full(rhs.shape, np.nan)
        for i in range(J.shape[0]):
            with contextlib.suppress(np.linalg.LinAlgError):
                out[i] = np.linalg.solve(J[i], rhs[i])
        return out


def _dual_wrench(fr: PlaneFrame, u, kappa):
    """y (N, 6) with A_i^T y = y_F + y_M x r_i = -(P v_i - kappa_i e), v_i = L_i^T u.

    With P v_i = P u_12 + u_3 e x r_i and kappa_i = k0 + k1 . rho_i (the affine interpolant of
    the three kappa_i): y_M = -u_3 e + P (k1_y, -k1_x), y_F = -P u_12 + k0 e - h (y_M,pl x e),
    y_M,pl = P (k1_y, -k1_x) the in-plane part of y_M.
    """
    e, Pb, rho, h = fr.e_delta, fr.basis, fr.rho, fr.height
    Lam = np.concatenate([np.ones((e.shape[0], 3, 1)), rho], axis=-1)  # rows (1, rho_i)
    k = np.linalg.solve(Lam, kappa[..., None])[..., 0]  # (k0, k1x, k1y)
    ym_pl = np.einsum("ndj,nj->nd", Pb, np.stack([k[:, 2], -k[:, 1]], axis=-1))
    yM = -u[:, 2:3] * e + ym_pl
    yF = -np.einsum("ndj,nj->nd", Pb, u[:, :2]) + k[:, :1] * e - h[:, None] * np.cross(ym_pl, e)
    return np.concatenate([yF, yM], axis=-1)


def _certify(
    st, fr, r, n, mu, P, force, moment, opening, u, t, converged, inactive=None, g_inactive=None
):
    """Forces, multipliers, dual wrench and the closed-form checks of the module docstring.

    ``inactive`` (N, 3) marks at most one contact per stance whose force is strictly inside its
    cone (multiplier 0, L_j^T u = 0, kappa_j = 0); its in-plane part is ``g_inactive`` (N, 2).
    Cones with t >= P_i are saturated (tau_i = phi_i, tau_i' = 0); their dual vectors are moved
    into the interior of the dual of the real cone by a relative 1e-11 of kappa_i (see
    :func:`_saturated_kappa`), so that the Farkas bound L(y) does not hinge on round-off at
    exactly the real angle.
    """
    Nst = r.shape[0]
    if inactive is None:
        inactive = np.zeros((Nst, 3), dtype=bool)
    with np.errstate(all="ignore"):
        rx, ry = st.rho[..., 0], st.rho[..., 1]
        v = np.stack([u[:, :1] - ry * u[:, 2:3], u[:, 1:2] + rx * u[:, 2:3]], axis=-1)
        c, _dc, tau, dtau, sat = _openings_sat(t, st.phi, st.mu, st.P, opening)
        sp = support_points(v, st.n_p, st.b, st.d, c)
        active = ~inactive
        valid = np.all(sp.valid | inactive, axis=-1)
        g = sp.g
        kappa = np.where(inactive, 0.0, sp.kappa)
        if g_inactive is not None:
            g = np.where(inactive[..., None], g_inactive[:, None, :], g)
        forces = fr.d[..., None] * fr.e_delta[:, None, :] + np.einsum("ndj,nkj->nkd", fr.basis, g)
        # equilibrium residual, scaled by the load
        res_F = forces.sum(axis=1) + force
        res_M = np.cross(r, forces).sum(axis=1) + moment
        spread = np.max(np.linalg.norm(r - r.mean(axis=1, keepdims=True), axis=-1), axis=-1)
        load = np.linalg.norm(force, axis=-1) + np.linalg.norm(
            moment - np.cross(r.mean(axis=1), force), axis=-1
        ) / np.maximum(spread, 1e-300)
        eq = np.maximum(np.max(np.abs(res_F), axis=-1), np.max(np.abs(res_M), axis=-1) / spread)
        balanced = eq <= 1e-10 * np.maximum(load, 1e-300)
        # opening demand of each force: U(f)
        N = np.sum(forces * n, axis=-1)
        tang = np.linalg.norm(forces - N[..., None] * n, axis=-1)
        theta = np.arctan2(tang, N)
        phi = np.arctan(mu)
        if opening == "angle":
            demand = P * theta / phi
        else:
            demand = P * np.tan(np.minimum(theta, _HALF_PI)) / mu
        # round-off at exactly the real angle (saturated cones): 1e-12 relative
        inside_real = np.all(theta <= phi * (1.0 + 1e-12), axis=-1)
        upper = np.max(demand, axis=-1)
        # the inactive force is strictly inside its cone at tau(t)
        strict = np.all(~inactive | (theta < tau * (1.0 - 1e-9)), axis=-1)
        # dual wrench, scaled so that sum_{i unsaturated} lambda_i tau_i' = 1
        kappa = _saturated_kappa(sp, kappa, sat & active, v, st)
        w = np.einsum("ndj,nkj->nkd", fr.basis, v) - kappa[..., None] * fr.e_delta[:, None, :]
        w = np.where(inactive[..., None], 0.0, w)
        lam_raw = np.linalg.norm(w, axis=-1) * np.linalg.norm(forces, axis=-1)
        gamma = 1.0 / np.sum(lam_raw * dtau, axis=-1)
        lam = gamma[:, None] * lam_raw
        y = gamma[:, None] * _dual_wrench(fr, u, kappa)
        lower = _farkas_bound(r, n, mu, P, opening, y)
        wrench = np.concatenate([force, moment], axis=-1)
        yw = np.sum(y * wrench, axis=-1)
        yw_ok = np.abs(yw) <= 1e-9 * np.linalg.norm(y, axis=-1) * np.linalg.norm(wrench, axis=-1)
        certified = (
            converged
            & valid
            & balanced
            & inside_real
            & strict
            & (t > 0)
            & np.all(inactive | (sp.lam > 0), axis=-1)
            & np.any(active & ~sat, axis=-1)
            & (gamma > 0)
            & np.all(inactive | (lam > 0), axis=-1)
            & yw_ok
            & (lower >= upper - 1e-10 * np.maximum(1.0, upper))
            & (np.abs(upper - t) <= 1e-9 * np.maximum(1.0, t))
            & np.all(np.isfinite(y), axis=-1)
        )
    nan = np.nan
    return {
        "certified": certified,
        "s": np.where(certified, upper, nan),
        "forces": np.where(certified[:, None, None], forces, nan),
        "lam": np.where(certified[:, None], lam, nan),
        "y": np.where(certified[:, None], y, nan),
        "lower": np.where(certified, lower, nan),
        "tau": tau,
        "n": Nst,
    }


def _saturated_kappa(sp, kappa, sat, v, st):
    """kappa_i + sign(d_i) 1e-11 (|kappa_i| + |v_i|) for saturated cones.

    q(kappa) = w^T Q^{-1} w decreases through its root kappa* (q' = -2 S < 0) for d_i > 0 (and
    increases for d_i < 0, where kappa* is the upper root), so the larger (smaller) kappa puts
    w_i = P v_i - kappa_i e strictly inside the polar of the real cone: A_i^T y then lies strictly
    inside the dual of the real cone (the Farkas limit of contact i is +inf instead of P_i up to
    round-off), at the price of y . w = -gamma 1e-11 (...) |d_i| (a relative 1e-11, well within
    the 1e-9 allowance of the non-strict bound)."""
    bump = 1e-11 * (np.abs(kappa) + np.linalg.norm(v, axis=-1))
    return np.where(sat, kappa + np.sign(st.d) * bump, kappa)


def _inactive_direction(st, j, sign):
    """u (M, 3) with L_j^T u = 0: u = sign (rho_jy, -rho_jx, 1) / |.| (the moment about r_j)."""
    rho = st.rho[:, j]
    u = np.stack([rho[:, 1], -rho[:, 0], np.ones(rho.shape[0])], axis=-1)
    return sign * _unit(u)


def _inactive_root(st, u, j, iterations: int = 24, tol: float = 1e-15, skip=None):
    """Root t of f(t) = sum_{i != j} h_i(L_i^T u; tau_i(t)) - u . T (contact j inactive).

    f is non-decreasing in t (the sections C_i(tau_i(t)) grow with t, and stop growing once
    saturated), f = +inf where some section is unbounded in direction L_i^T u. Every root is a
    lower bound on s* (u . T > H(u, t) for t below it: infeasible by the support-function test),
    and an upper bound once g_j = (T - sum_{i != j} L_i g_i)_{12} lies in C_j(tau_j(t)).
    Safeguarded Newton (f' = sum_i d_i (dkappa_i/dc_i) dc_i/dt) in the bracket (0, max_i P_i];
    returns (t, converged, f(max P) < 0: no root, u separates T from the real cones).
    """
    M = u.shape[0]
    rx, ry = st.rho[..., 0], st.rho[..., 1]
    v = np.stack([u[:, :1] - ry * u[:, 2:3], u[:, 1:2] + rx * u[:, 2:3]], axis=-1)
    others = np.ones(3, dtype=bool)
    others[j] = False
    uT = np.sum(u * st.T, axis=-1)
    scale = 1.0 + np.abs(uT)

    def f(t, sel):
        c, dc, _tau, _dtau, _sat = _openings_sat(t, st.phi[sel], st.mu[sel], st.P[sel], st.opening)
        vs, d, b = v[sel], st.d[sel], st.b[sel]
        sp = support_points(vs, st.n_p[sel], b, d, c)
        a = np.sum(st.n_p[sel] * vs, axis=-1)
        nu = a - sp.kappa * b
        S = 2.0 * d * sp.lam
        dh = d * (-nu * nu / (2.0 * S)) * dc
        h = np.where(others, sp.h, 0.0)
        dh = np.where(others, dh, 0.0)
        return np.sum(h, axis=-1) - uT[sel], np.sum(dh, axis=-1)

    hi = np.max(st.P, axis=-1)
    lo = np.zeros(M)
    both = np.concatenate([hi, 1e-6 * hi])
    f_both, _ = f(both, np.concatenate([np.arange(M), np.arange(M)]))
    f_hi, f_lo = f_both[:M], f_both[M:]
    separating = np.isfinite(f_hi) & (f_hi < 0)
    if skip is not None:
        separating = separating & ~skip
    # no sign change in (1e-6 max P, max P): no root there (the wrong sign of u, mostly)
    lost = ~(np.isfinite(f_lo) & (f_lo < 0)) | separating
    lo = np.where(lost, lo, 1e-6 * hi)
    t = 0.5 * (lo + hi)
    conv = np.zeros(M, dtype=bool)
    todo = np.nonzero(~lost & (True if skip is None else ~skip))[0]
    for _ in range(iterations):
        if todo.size == 0:
            break
        tt = t[todo]
        ft, dft = f(tt, todo)
        done = np.isfinite(ft) & (np.abs(ft) <= tol * scale[todo])
        conv[todo[done]] = True
        pos = ~np.isfinite(ft) | (ft > 0)
        h_, l_ = np.where(pos, tt, hi[todo]), np.where(pos, lo[todo], tt)
        hi[todo], lo[todo] = h_, l_
        tn = tt - ft / dft
        bad = ~np.isfinite(tn) | (tn <= l_) | (tn >= h_)
        t[todo] = np.where(done, tt, np.where(bad, 0.5 * (l_ + h_), tn))
        todo = todo[~done & (h_ - l_ > 1e-15 * h_)]
    return t, conv & ~separating, separating


def _solve_inactive(st, fr, r, n, mu, P, force, moment, opening, idx):
    """Certified optima with one inactive contact for the stances ``idx`` (module docstring,
    case (a)): for j = 1..3 and both signs of u, the 1-D root of :func:`_inactive_root`, then
    g_j from the two remaining equations and the certificate of :func:`_certify`. Returns the
    certificate dictionary over ``idx`` and the (u, t, iterations) used."""
    M = idx.size
    sub = st.take(idx)
    frs = PlaneFrame(*(getattr(fr, k)[idx] for k in PlaneFrame.__dataclass_fields__))
    best = {
        "certified": np.zeros(M, dtype=bool),
        "s": np.full(M, np.nan),
        "forces": np.full((M, 3, 3), np.nan),
        "lam": np.full((M, 3), np.nan),
        "y": np.full((M, 6), np.nan),
        "lower": np.full(M, np.nan),
    }
    u_best = np.full((M, 3), np.nan)
    t_best = np.full(M, np.nan)
    skip = np.zeros(M, dtype=bool)  # certified, or separated from the real cones
    for j in range(3):
        for sign in (1.0, -1.0):
            u = _inactive_direction(sub, j, sign)
            t, conv, sep = _inactive_root(sub, u, j, skip=skip)
            skip |= sep
            # g_j: the two in-plane force equations (the moment equation is f(t) = 0)
            ci = np.nonzero(conv & ~skip)[0]
            if ci.size == 0:
                continue
            s2 = sub.take(ci)
            rx, ry = s2.rho[..., 0], s2.rho[..., 1]
            uc, tc = u[ci], t[ci]
            v = np.stack([uc[:, :1] - ry * uc[:, 2:3], uc[:, 1:2] + rx * uc[:, 2:3]], axis=-1)
            c, _dc, _tau, _dtau, _sat = _openings_sat(tc, s2.phi, s2.mu, s2.P, opening)
            sp = support_points(v, s2.n_p, s2.b, s2.d, c)
            others = np.arange(3) != j
            g_j = s2.T[:, :2] - np.sum(np.where(others[None, :, None], sp.g, 0.0), axis=1)
            inactive = np.zeros((ci.size, 3), dtype=bool)
            inactive[:, j] = True
            gi = idx[ci]
            fr2 = PlaneFrame(*(getattr(frs, k)[ci] for k in PlaneFrame.__dataclass_fields__))
            out = _certify(
                s2,
                fr2,
                r[gi],
                n[gi],
                mu[gi],
                P[gi],
                force[gi],
                moment[gi],
                opening,
                uc,
                tc,
                np.ones(ci.size, dtype=bool),
                inactive,
                g_j,
            )
            new = ci[out["certified"]]
            for key in ("certified", "s", "forces", "lam", "y", "lower"):
                best[key][new] = out[key][out["certified"]]
            u_best[new] = u[new]
            t_best[new] = t[new]
            skip[new] = True
    return best, u_best, t_best


def _farkas_bound(r, n, mu, P, opening, y):
    """Vectorised non-strict Farkas bound L(y) of :func:`forcedist.general.lower_bound`
    (the y . w condition is checked separately)."""
    v = y[:, None, :3] + np.cross(y[:, None, 3:], r)
    vn = np.sum(v * n, axis=-1)
    vt = np.linalg.norm(v - vn[..., None] * n, axis=-1)
    beta = np.arctan2(vt, vn)
    room = _HALF_PI - beta
    phi = np.arctan(mu)
    if opening == "angle":
        lim = P * np.maximum(room, 0.0) / phi
    else:
        lim = P * np.tan(np.maximum(room, 0.0)) / mu
    lim = np.where(room >= phi, np.inf, lim)
    lim = np.where(room < -1e-15, -np.inf, lim)
    scale = np.linalg.norm(v, axis=-1)
    lim = np.where(
        scale <= 1e-14 * np.maximum(1.0, np.linalg.norm(y, axis=-1))[:, None], np.inf, lim
    )
    return np.min(lim, axis=-1)
