"""Fast exact margin against slip: a vectorised Newton method on the optimality conditions.

Three contacts use the paper's parametrisation of the solution space (Section 3.2,
:mod:`forcedist.component_frame`): ``F_Ci = a_i + B_i p`` with p = (F_C1a, F_C2b, F_C3g), each
B_i having two nonzero columns, so contact i's cone is a conic in two of the three parameters
(Eqs. 9-11). The same engine, :func:`minimax_newton`, runs on any affine parametrisation of the
equilibrium forces (k >= 4 contacts use an orthonormal null-space basis, :mod:`forcedist.batch`).

Formulation
-----------
With theta_i(p) the angle between F_i(p) and n_i (Eq. 13) and the opening of cone i at scale s::

    tau_i(s) = phi_i s / P_i           (angle opening, Eq. 15)
    tau_i(s) = atan(mu_i s / P_i)      (friction opening)

the exact problem (see :mod:`forcedist.general`) is ``min s`` subject to
``theta_i(p) <= tau_i(s)`` for unsaturated cones and ``theta_i(p) <= phi_i`` for saturated ones
(s >= P_i). Its Lagrangian is ``L = s + sum_i lambda_i (theta_i(p) - tau_i(s))``; the optimality
(KKT) conditions on an active set are the square system::

    sum_i lambda_i grad_p theta_i = 0                    (m equations)
    sum_{i unsaturated} lambda_i tau_i'(s) = 1           (1 equation)
    theta_i(p) = tau_i(s)  (i active, unsaturated),  theta_i(p) = phi_i  (i saturated)
    lambda_i = 0           (i inactive)

in the m + 1 + k unknowns (p, s, lambda). Each theta_i is pseudo-convex on the half-space
n_i . F_i > 0 (tan theta = |F_t| / F_n is a ratio of a convex and a positive affine function),
so a KKT point with lambda >= 0 that satisfies all constraints is a global optimum. The method:

1. s* = 0 test: the cones are rays; ``sum lambda_i A_i n_i = -w`` is solved exactly by least
   squares and accepted when its residual is round-off and lambda >= 0.
2. A cheap start: iteratively reweighted least squares for ``min sum_i (c_i rho_i / N_i)^{2q}``
   (rho_i, N_i the tangential and normal force), q = 1, 2, 4, each step one m x m solve.
3. Damped Newton on the KKT system above, all stances at once (stacked np.linalg.solve), with a
   backtracking line search on the residual norm; active set: all contacts, then contacts with
   negative multipliers become inactive, cones with s > P_i saturated, and Newton is rerun.
4. Certification: residuals, signs, every cone at s*; the dual wrench y (A_i^T y = -lambda_i
   grad_F theta_i, least squares) is part of the certificate. Stances that fail go to the
   general conic path (:func:`forcedist.general.solve_general`); the caller counts them.

Feasibility of the real cones is decided first by :func:`phase_one`, a convex problem
(signed distances to the cone boundaries, ``g_i = |F_t| cos phi_i - N_i sin phi_i``) whose
multipliers give an exact separating wrench when no solution exists, and whose iterates give a
strictly feasible start (all theta_i < phi_i < pi/2, where theta is pseudo-convex) otherwise.

Hessian of theta (F = N n + rho t, |t| = 1, e = n x t, r^2 = |F|^2)::

    grad theta   = (N t - rho n) / r^2
    hess theta   = N / (rho r^2) e e^T
                   + [(rho^2 - N^2)(t n^T + n t^T) - 2 N rho (t t^T - n n^T)] / r^4
"""

from __future__ import annotations

import contextlib
import logging
from dataclasses import dataclass

import numpy as np

__all__ = [
    "MinimaxResult",
    "PhaseOneResult",
    "component_parametrisation",
    "dual_wrench_of",
    "minimax_newton",
    "normal_only_solution",
    "phase_one",
    "separating_check",
]

log = logging.getLogger(__name__)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def component_parametrisation(positions, force, moment) -> tuple[np.ndarray, np.ndarray]:
    """The paper's parametrisation F_Ci = a_i + B_i p of stacked 3-contact problems.

    Args:
        positions: r_i, shape (N, 3, 3) (stance, contact, xyz).
        force, moment: the external wrench (F_O, M_O) about the origin, shape (N, 3) each.

    Returns:
        ``(a, B)`` with a of shape (N, 3, 3) and B of shape (N, 3, 3, 3): ``B[n, i]`` is B_i (column
        j multiplies p_j, p = (F_C1a, F_C2b, F_C3g)). Identical to
        :class:`forcedist.component_frame.ComponentFrame` (Eqs. 5-8) for each stance.
    """
    r = np.asarray(positions, dtype=float)
    F = np.asarray(force, dtype=float)
    M = np.asarray(moment, dtype=float)
    r1, r2, r3 = r[:, 0], r[:, 1], r[:, 2]
    e_a = _unit(r2 - r1)
    e_b = _unit(r3 - r2)
    e_g = _unit(r1 - r3)
    e_d = _unit(np.cross(r2 - r1, r3 - r1))
    M1 = M - np.cross(r1, F)
    M2 = M - np.cross(r2, F)
    M3 = M - np.cross(r3, F)

    def dot(u, v):
        return np.sum(u * v, axis=-1)

    F3d = -dot(e_a, M1) / dot(e_a, np.cross(r3 - r1, e_d))
    F1d = -dot(e_b, M2) / dot(e_b, np.cross(r1 - r2, e_d))
    F2d = -dot(e_g, M3) / dot(e_g, np.cross(r2 - r3, e_d))
    S_b = -dot(e_d, M1) / dot(e_d, np.cross(r2 - r1, e_b))
    S_g = -dot(e_d, M2) / dot(e_d, np.cross(r3 - r2, e_g))
    S_a = -dot(e_d, M3) / dot(e_d, np.cross(r1 - r3, e_a))
    a = np.stack(
        [
            S_g[:, None] * e_g + F1d[:, None] * e_d,
            S_a[:, None] * e_a + F2d[:, None] * e_d,
            S_b[:, None] * e_b + F3d[:, None] * e_d,
        ],
        axis=1,
    )
    zero = np.zeros_like(e_a)
    B = np.stack(
        [
            np.stack([e_a, zero, -e_g], axis=-1),
            np.stack([-e_a, e_b, zero], axis=-1),
            np.stack([zero, -e_b, e_g], axis=-1),
        ],
        axis=1,
    )
    return a, B


def normal_only_solution(positions, normals, wrench, tol: float = 1e-11):
    """The exact s* = 0 test: forces F_i = lambda_i n_i, lambda_i >= 0, in equilibrium.

    Solves ``sum_i lambda_i n_i = -F_O``, ``sum_i lambda_i r_i x n_i = -M_O`` by least squares
    (minimum norm; when the 6 x k matrix has rank k - 1, the one-parameter family is searched
    for a nonnegative member, the middle of the admissible interval). Accepted when the residual
    is below ``tol`` relative to the load and lambda >= 0.

    Returns:
        ``(ok (N,), lam (N, k))``.
    """
    r = np.asarray(positions, dtype=float)
    n = np.asarray(normals, dtype=float)
    w = np.asarray(wrench, dtype=float)
    G = np.concatenate([n, np.cross(r, n)], axis=-1).transpose(0, 2, 1)  # (N, 6, k)
    scale = np.linalg.norm(w, axis=-1) + 1e-300
    U, S, Vt = np.linalg.svd(G, full_matrices=False)  # (N,6,k), (N,k), (N,k,k)
    cutoff = 1e-10 * S[:, :1]
    inv = np.where(cutoff < S, 1.0 / np.where(cutoff < S, S, 1.0), 0.0)
    coeff = np.einsum("nji,nj->ni", U, -w) * inv
    lam = np.einsum("ni,nil->nl", coeff, Vt)
    rank = np.sum(cutoff < S, axis=-1)
    k = G.shape[-1]
    # one-dimensional family lam + t z (rank k - 1): pick the middle of {t : lam + t z >= 0}
    z = Vt[:, -1, :]
    family = rank == k - 1
    if np.any(family):
        with np.errstate(divide="ignore", invalid="ignore"):
            bounds = -lam / z
        lower = np.max(np.where(z > 0, bounds, -np.inf), axis=-1)
        upper = np.min(np.where(z < 0, bounds, np.inf), axis=-1)
        zero_z = np.abs(z) <= 1e-14
        ok_zero = np.all(~zero_z | (lam >= -1e-14 * scale[:, None]), axis=-1)
        good = family & (lower <= upper) & ok_zero
        t = np.where(
            np.isfinite(lower) & np.isfinite(upper),
            0.5 * (lower + upper),
            np.where(np.isfinite(lower), lower, np.where(np.isfinite(upper), upper, 0.0)),
        )
        t = np.where(good, t, 0.0)
        lam = lam + t[:, None] * z
    residual = np.linalg.norm(np.einsum("njk,nk->nj", G, lam) + w, axis=-1)
    ok = (residual <= tol * scale) & np.all(lam >= -1e-13 * scale[:, None], axis=-1)
    ok |= scale <= 1e-290  # zero load: all forces zero
    lam = np.maximum(lam, 0.0)
    return ok, lam


# -- the engine ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class MinimaxResult:
    """Output of :func:`minimax_newton` (arrays over N stances, k contacts, m parameters).

    Attributes:
        certified: the KKT conditions hold to tolerance (a global optimum, see module docstring).
        p: parameters (N, m); forces: a + B p (N, k, 3).
        s: opening scale s* (N,) (U(f): the largest opening demand of the returned forces).
        lam: cone multipliers (N, k) (lambda_i of the Lagrangian above; 0 for inactive cones).
        saturated: (N, k) cones at their real angle with s* > P_i.
        iterations: Newton iterations used (N,).
    """

    certified: np.ndarray
    p: np.ndarray
    forces: np.ndarray
    s: np.ndarray
    lam: np.ndarray
    saturated: np.ndarray
    active: np.ndarray
    iterations: np.ndarray
    kkt_residual: np.ndarray


def _angles(a, B, n, p, second: bool = True):
    """theta (N,k), its p-gradient (N,k,m) and p-Hessian (N,k,m,m), and the forces."""
    F = a + np.einsum("nkdm,nm->nkd", B, p)
    N = np.sum(F * n, axis=-1)
    t = F - N[..., None] * n
    rho = np.sqrt(np.sum(t * t, axis=-1))
    rho_safe = np.maximum(rho, 1e-300)
    th = np.arctan2(rho, N)
    that = t / rho_safe[..., None]
    r2 = rho * rho + N * N
    r2s = np.maximum(r2, 1e-300)
    gF = (N[..., None] * that - rho[..., None] * n) / r2s[..., None]
    gp = np.einsum("nkdm,nkd->nkm", B, gF)
    if not second:
        return F, th, gp, None, gF
    e = np.cross(n, that)
    tn = that[..., :, None] * n[..., None, :]
    HF = (N / (rho_safe * r2s))[..., None, None] * (e[..., :, None] * e[..., None, :])
    HF = HF + (
        ((rho * rho - N * N) / (r2s * r2s))[..., None, None] * (tn + np.swapaxes(tn, -1, -2))
        - (2.0 * N * rho / (r2s * r2s))[..., None, None]
        * (that[..., :, None] * that[..., None, :] - n[..., :, None] * n[..., None, :])
    )
    Hp = np.einsum("nkdm,nkde,nkel->nkml", B, HF, B)
    return F, th, gp, Hp, gF


def _targets(s, phi, P, mu, opening, sat):
    """tau_i(s), tau_i'(s), tau_i''(s) (N,k); saturated cones: phi_i, 0, 0."""
    s = s[:, None]
    if opening == "angle":
        tau = phi * s / P
        d1 = phi / P + 0.0 * s
        d2 = 0.0 * tau
    else:
        kk = mu / P
        x = kk * s
        tau = np.arctan(x)
        d1 = kk / (1.0 + x * x)
        d2 = -2.0 * kk**3 * s / (1.0 + x * x) ** 2
    tau = np.where(sat, phi, tau)
    d1 = np.where(sat, 0.0, d1)
    d2 = np.where(sat, 0.0, d2)
    return tau, d1, d2


def _residual(th, gp, lam, s, tau, d1, active):
    Rp = np.einsum("nk,nkm->nm", lam, gp)
    Rs = np.sum(lam * d1, axis=-1) - 1.0
    Rc = np.where(active, th - tau, lam)
    return np.concatenate([Rp, Rs[:, None], Rc], axis=-1)


def _initial_point(a, B, n, c, iterations=(1, 1, 2, 4)):
    """IRLS for min sum_i (c_i rho_i / N_i)^(2q): a start for Newton (p of shape (N, m))."""
    Nst, k, _, m = B.shape
    T = np.eye(3) - n[..., :, None] * n[..., None, :]  # (N,k,3,3)
    TB = np.einsum("nkde,nkem->nkdm", T, B)
    Ta = np.einsum("nkde,nke->nkd", T, a)
    BtTB = np.einsum("nkdm,nkdl->nkml", TB, TB)
    BtTa = np.einsum("nkdm,nkd->nkm", TB, Ta)
    Nbar = np.maximum(np.linalg.norm(np.sum(a, axis=1), axis=-1) / k, 1e-12)  # ~ load per foot
    normal = np.broadcast_to(Nbar[:, None], (Nst, k))
    p = np.zeros((Nst, m))
    q_prev_sigma = None
    for q in iterations:
        Nn = np.maximum(normal, 0.05 * Nbar[:, None])
        w = (c / Nn) ** 2
        if q > 1 and q_prev_sigma is not None:
            rel = q_prev_sigma / np.max(q_prev_sigma, axis=-1, keepdims=True)
            w = w * rel ** (2 * (q - 1))
        w = w / np.max(w, axis=-1, keepdims=True)
        M = np.einsum("nk,nkml->nml", w, BtTB) + 1e-12 * np.eye(m)
        rhs = -np.einsum("nk,nkm->nm", w, BtTa)
        p = np.linalg.solve(M, rhs[..., None])[..., 0]
        F = a + np.einsum("nkdm,nm->nkd", B, p)
        normal = np.sum(F * n, axis=-1)
        rho = np.linalg.norm(F - normal[..., None] * n, axis=-1)
        q_prev_sigma = c * rho / np.maximum(normal, 0.05 * Nbar[:, None])
    return p


def _solve_stacked(J, R):
    """Solve J x = -R for stacked systems; singular ones get NaN."""
    try:
        return np.linalg.solve(J, -R[..., None])[..., 0]
    except np.linalg.LinAlgError:
        out = np.full(R.shape, np.nan)
        for i in range(J.shape[0]):
            with contextlib.suppress(np.linalg.LinAlgError):
                out[i] = np.linalg.solve(J[i], -R[i])
        return out


def minimax_newton(
    a,
    B,
    normals,
    mu,
    priorities,
    opening: str = "angle",
    max_iter: int = 30,
    rounds: int = 4,
    tol: float = 1e-12,
    start=None,
    saturate: bool = True,
) -> MinimaxResult:
    """Exact s* on the parametrised equilibrium forces F_i = a_i + B_i p (all mu_i > 0).

    Args:
        a: (N, k, 3); B: (N, k, 3, m); normals: unit normals (N, k, 3); mu, priorities: (N, k).
            Forces should be pre-scaled to O(1) (the tolerances are absolute in radians and in
            the scaled force unit).
        opening: ``"angle"`` or ``"friction"``.
        max_iter: Newton iterations per active-set round; rounds: active-set rounds.
        tol: KKT residual tolerance (radians / scaled force units).

    Returns:
        :class:`MinimaxResult`; ``certified`` False where the caller must fall back.
    """
    a = np.asarray(a, dtype=float)
    B = np.asarray(B, dtype=float)
    n = np.asarray(normals, dtype=float)
    mu = np.asarray(mu, dtype=float)
    P = np.asarray(priorities, dtype=float)
    Nst, k, _, m = B.shape
    phi = np.arctan(mu)
    c = P / (phi if opening == "angle" else mu)
    if start is not None:
        p, s, lam, active, sat = (np.array(x) for x in start)
        active = active.astype(bool)
        sat = sat.astype(bool)
        lam = np.where(active, lam, 0.0)
    else:
        p = _initial_point(a, B, n, c)
        _F, th, gp, _Hp, _ = _angles(a, B, n, p)
        s = np.max(c * np.tan(np.minimum(th, 1.5)) if opening == "friction" else c * th, axis=-1)
        active = np.ones((Nst, k), dtype=bool)
        sat = np.zeros((Nst, k), dtype=bool)
        _tau, d1, _d2 = _targets(s, phi, P, mu, opening, sat)
        # multipliers: least squares on stationarity with sum lam tau' = 1
        G = gp
        Mk = np.einsum("nkm,nlm->nkl", G, G)
        Mk = Mk + 1e-9 * np.eye(k) * np.max(np.abs(G), axis=(1, 2))[:, None, None] ** 2
        v = np.linalg.solve(Mk, d1[..., None])[..., 0]
        lam = v / np.sum(v * d1, axis=-1, keepdims=True)
        lam = np.clip(lam, 0.0, None)
        lam = lam / np.maximum(np.sum(lam * d1, axis=-1, keepdims=True), 1e-300)
    nvar = m + 1 + k
    iterations = np.zeros(Nst, dtype=int)
    done = np.zeros(Nst, dtype=bool)
    eye_k = np.eye(k, dtype=bool)
    for _round in range(rounds):
        todo = ~done
        for _ in range(max_iter):
            idx = np.nonzero(todo)[0]
            if idx.size == 0:
                break
            a_, B_, n_ = a[idx], B[idx], n[idx]
            p_, s_, lam_ = p[idx], s[idx], lam[idx]
            act_, sat_ = active[idx], sat[idx]
            phi_, P_, mu_ = phi[idx], P[idx], mu[idx]
            _F, th_, gp_, Hp_, _ = _angles(a_, B_, n_, p_)
            tau_, d1_, d2_ = _targets(s_, phi_, P_, mu_, opening, sat_)
            R = _residual(th_, gp_, lam_, s_, tau_, d1_, act_)
            merit = np.sum(R * R, axis=-1)
            conv = np.max(np.abs(R), axis=-1) <= tol
            if np.any(conv):
                todo[idx[conv]] = False
                keep = ~conv
                idx = idx[keep]
                if idx.size == 0:
                    break
                a_, B_, n_, p_, s_, lam_ = (
                    a_[keep],
                    B_[keep],
                    n_[keep],
                    p_[keep],
                    s_[keep],
                    lam_[keep],
                )
                act_, sat_, phi_, P_, mu_ = act_[keep], sat_[keep], phi_[keep], P_[keep], mu_[keep]
                th_, gp_, Hp_ = th_[keep], gp_[keep], Hp_[keep]
                tau_, d1_, d2_, R, merit = tau_[keep], d1_[keep], d2_[keep], R[keep], merit[keep]
            M = idx.size
            J = np.zeros((M, nvar, nvar))
            J[:, :m, :m] = np.einsum("nk,nkml->nml", lam_, Hp_)
            J[:, :m, m + 1 :] = np.swapaxes(gp_, 1, 2)
            J[:, m, m] = np.sum(lam_ * d2_, axis=-1)
            J[:, m, m + 1 :] = d1_
            J[:, m + 1 :, :m] = np.where(act_[..., None], gp_, 0.0)
            J[:, m + 1 :, m] = np.where(act_, -d1_, 0.0)
            J[:, m + 1 :, m + 1 :] = np.where(eye_k & ~act_[:, :, None], 1.0, 0.0)
            step = _solve_stacked(J, R)
            bad = ~np.all(np.isfinite(step), axis=-1)
            step[bad] = 0.0
            alpha = np.ones(M)
            accepted = np.zeros(M, dtype=bool)
            new_p, new_s, new_l = p_.copy(), s_.copy(), lam_.copy()
            for _ls in range(30):
                trial_p = p_ + alpha[:, None] * step[:, :m]
                trial_s = s_ + alpha * step[:, m]
                trial_l = lam_ + alpha[:, None] * step[:, m + 1 :]
                _, th_t, gp_t, _, _ = _angles(a_, B_, n_, trial_p, second=False)
                tau_t, d1_t, _ = _targets(trial_s, phi_, P_, mu_, opening, sat_)
                R_t = _residual(th_t, gp_t, trial_l, trial_s, tau_t, d1_t, act_)
                merit_t = np.sum(R_t * R_t, axis=-1)
                ok = ~accepted & (merit_t < merit * (1.0 - 1e-4 * alpha)) & ~bad
                ok |= ~accepted & (merit_t <= 1e-30) & ~bad
                new_p[ok], new_s[ok], new_l[ok] = trial_p[ok], trial_s[ok], trial_l[ok]
                accepted |= ok
                if np.all(accepted | bad):
                    break
                alpha = np.where(accepted, alpha, 0.5 * alpha)
            stuck = ~accepted
            p[idx], s[idx], lam[idx] = new_p, new_s, new_l
            iterations[idx] += 1
            if np.any(stuck):
                todo[idx[stuck]] = False  # no progress: leave for the active-set check / fallback
        # active-set update
        F, th, gp, _Hp, _gF = _angles(a, B, n, p, second=False)
        tau, d1, _d2 = _targets(s, phi, P, mu, opening, sat)
        R = _residual(th, gp, lam, s, tau, d1, active)
        kkt = np.max(np.abs(R), axis=-1)
        changed = np.zeros(Nst, dtype=bool)
        neg = active & (lam < -1e-12)
        # drop the most negative multiplier
        if np.any(neg):
            worst = np.argmin(np.where(neg, lam, np.inf), axis=-1)
            rows = np.nonzero(np.any(neg, axis=-1))[0]
            active[rows, worst[rows]] = False
            lam[rows, worst[rows]] = 0.0
            changed[rows] = True
        # cones asked to open beyond their real angle saturate
        over = active & ~sat & (s[:, None] > P * (1.0 + 1e-12)) & saturate
        if np.any(over):
            rows = np.nonzero(np.any(over, axis=-1))[0]
            sat[over] = True
            changed[rows] = True
        # inactive cones violated: reactivate
        viol = ~active & (th > tau + 1e-12)
        if np.any(viol):
            active[viol] = True
            changed[np.any(viol, axis=-1)] = True
        done = ~changed & (kkt <= 1e-9)
        if np.all(done):
            break
    F, th, gp, _Hp, _gF = _angles(a, B, n, p, second=False)
    tau, d1, _d2 = _targets(s, phi, P, mu, opening, sat)
    R = _residual(th, gp, lam, s, tau, d1, active)
    kkt = np.max(np.abs(R), axis=-1)
    normal = np.sum(F * n, axis=-1)
    # opening demand of the returned forces
    with np.errstate(divide="ignore", invalid="ignore"):
        demand = c * (th if opening == "angle" else np.tan(np.minimum(th, 1.5707963)))
    inside_real = np.all(th <= phi + 1e-12, axis=-1) | (not saturate)
    s_out = np.max(np.where(sat, 0.0, demand), axis=-1)
    s_out = np.maximum(s_out, np.max(np.where(sat, P, 0.0), axis=-1) * 0.0)
    certified = (
        (kkt <= 1e-9)
        & np.all(lam >= -1e-12, axis=-1)
        & inside_real
        & np.all(normal > 0.0, axis=-1)
        & np.all(~sat | (s_out[:, None] >= P * (1 - 1e-9)), axis=-1)
        & np.all(demand <= s_out[:, None] * (1 + 1e-12) + 1e-15, axis=-1)
        & np.all(th < np.pi / 2, axis=-1)
        & np.isfinite(s_out)
        & np.any(active & ~sat, axis=-1)
    )
    return MinimaxResult(certified, p, F, s_out, lam, sat, active, iterations, kkt)


# -- interior point: the globally convergent first stage -------------------------------------------


def _angles_psd(a, B, n, p):
    """theta (N,k), p-gradient (N,k,m) and the PSD part of its p-Hessian (N,k,m,m).

    The PSD part keeps ``N / (rho r^2) e e^T`` (the curvature of the cone around its axis) and
    drops the traceless (t, n) block of the exact Hessian (eigenvalues +-1/r^2); rho is smoothed
    as sqrt(rho^2 + eps^2) so that forces along the normal stay differentiable.
    """
    F = a + np.einsum("nkdm,nm->nkd", B, p)
    N = np.sum(F * n, axis=-1)
    t = F - N[..., None] * n
    scale = np.sqrt(np.sum(F * F, axis=-1)) + 1e-300
    eps = 1e-9 * scale
    rho = np.sqrt(np.sum(t * t, axis=-1) + eps * eps)
    th = np.arctan2(rho, N)
    that = t / rho[..., None]
    r2 = rho * rho + N * N
    gF = (N[..., None] * that - rho[..., None] * n) / r2[..., None]
    gp = np.einsum("nkdm,nkd->nkm", B, gF)
    e = np.cross(n, that)
    Be = np.einsum("nkdm,nkd->nkm", B, e)
    coef = np.maximum(N, 0.0) / (rho * r2)
    Hp = coef[..., None, None] * (Be[..., :, None] * Be[..., None, :])
    return F, th, gp, Hp


def interior_point(
    a,
    B,
    normals,
    mu,
    priorities,
    opening: str = "angle",
    max_iter: int = 60,
    tol: float = 1e-11,
    p0=None,
    real_cones: bool = True,
):
    """Primal-dual interior point: ``min s`` s.t. ``theta_i(p) <= tau_i(s)``, ``theta_i <= phi_i``.

    Each contact has two constraints (opening and real cone, so saturation needs no active-set
    guess); slacks w > 0 and multipliers lambda > 0 follow the perturbed KKT conditions
    ``w lambda = mu_b`` with mu_b -> 0. The Newton system is condensed to (m+1) x (m+1) per
    stance and uses the positive semi-definite part of the Hessian of theta (see
    :func:`_angles_psd`), which keeps every step a descent step.

    Returns ``(p, s, lam_open, lam_real, converged, iterations)``: arrays over stances.
    """
    a = np.asarray(a, dtype=float)
    B = np.asarray(B, dtype=float)
    n = np.asarray(normals, dtype=float)
    mu = np.asarray(mu, dtype=float)
    P = np.asarray(priorities, dtype=float)
    Nst, k, _, m = B.shape
    phi = np.arctan(mu)
    c = P / (phi if opening == "angle" else mu)
    limit = phi if real_cones else np.full_like(phi, 10.0)  # 10 rad: never active
    p = _initial_point(a, B, n, c) if p0 is None else np.array(p0, dtype=float)
    _F, th, _gp, _Hp = _angles_psd(a, B, n, p)
    s = np.max(c * (th if opening == "angle" else np.tan(np.minimum(th, 1.4))), axis=-1)
    s = np.maximum(s, 1e-3 * np.max(P, axis=-1))

    def h(s_):
        s2 = s_[:, None]
        if opening == "angle":
            return phi * s2 / P, phi / P + 0 * s2, 0 * s2
        kk = mu / P
        x = kk * s2
        return np.arctan(x), kk / (1 + x * x), -2 * kk**3 * s2 / (1 + x * x) ** 2

    hv, h1, _h2 = h(s)
    cons = np.concatenate([th - hv, th - limit], axis=-1)  # (N, 2k)
    w = np.maximum(-cons, 1e-2)
    lam = np.concatenate(
        [np.broadcast_to(1.0 / (k * h1), (Nst, k)), np.full((Nst, k), 1e-2)], axis=-1
    )
    lam = np.array(lam)
    nv = m + 1
    converged = np.zeros(Nst, dtype=bool)
    iterations = np.zeros(Nst, dtype=int)
    active = np.arange(Nst)
    for _it in range(max_iter):
        if active.size == 0:
            break
        a_, B_, n_ = a[active], B[active], n[active]
        p_, s_, w_, l_ = p[active], s[active], w[active], lam[active]
        phi_ = phi[active]
        lim_ = limit[active]
        M = active.size

        def evaluate(pp, ss, ww, ll, idx_phi=phi_, aa=a_, BB=B_, nn=n_, sel=active, lim=lim_):
            _F, th_, gp_, Hp_ = _angles_psd(aa, BB, nn, pp)
            if opening == "angle":
                hv_ = idx_phi * ss[:, None] / P[sel]
                h1_ = idx_phi / P[sel] + 0 * hv_
                h2_ = 0 * hv_
            else:
                kk = mu[sel] / P[sel]
                x = kk * ss[:, None]
                hv_ = np.arctan(x)
                h1_ = kk / (1 + x * x)
                h2_ = -2 * kk**3 * ss[:, None] / (1 + x * x) ** 2
            cons_ = np.concatenate([th_ - hv_, th_ - lim], axis=-1)
            # gradients of constraints in (p, s): (M, 2k, m+1)
            Jc = np.zeros((pp.shape[0], 2 * k, nv))
            Jc[:, :k, :m] = gp_
            Jc[:, k:, :m] = gp_
            Jc[:, :k, m] = -h1_
            rd = np.einsum("nj,njv->nv", ll, Jc)
            rd[:, m] += 1.0
            rp = cons_ + ww
            return cons_, Jc, rd, rp, Hp_, h2_

        _cons, Jc, rd, rp, Hp_, h2_ = evaluate(p_, s_, w_, l_)
        gap = np.sum(w_ * l_, axis=-1) / (2 * k)
        err = np.maximum(np.max(np.abs(rd), axis=-1), np.max(np.abs(rp), axis=-1))
        conv = (err <= tol) & (gap <= tol)
        if np.any(conv):
            converged[active[conv]] = True
        sigma_c = 0.1
        target = sigma_c * gap
        rc = w_ * l_ - target[:, None]
        lo = l_[:, :k] + l_[:, k:]
        W = np.zeros((M, nv, nv))
        W[:, :m, :m] = np.einsum("nk,nkml->nml", lo, Hp_)
        W[:, m, m] = np.sum(l_[:, :k] * (-h2_), axis=-1)
        D = l_ / w_
        Kmat = W + np.einsum("njv,nj,nju->nvu", Jc, D, Jc)
        Kmat += 1e-14 * np.eye(nv)
        rhs = -rd - np.einsum("njv,nj->nv", Jc, (-rc + l_ * rp) / w_)
        dx = _solve_stacked(Kmat, -rhs)
        bad = ~np.all(np.isfinite(dx), axis=-1)
        dx[bad] = 0.0
        dw = -rp - np.einsum("njv,nv->nj", Jc, dx)
        dl = (-rc - l_ * dw) / w_
        # fraction to the boundary
        with np.errstate(divide="ignore", invalid="ignore"):
            aw = np.min(np.where(dw < 0, -0.995 * w_ / dw, np.inf), axis=-1)
            al = np.min(np.where(dl < 0, -0.995 * l_ / dl, np.inf), axis=-1)
        alpha = np.minimum(1.0, np.minimum(aw, al))
        # backtracking on the primal-dual residual
        merit0 = np.sum(rd * rd, -1) + np.sum(rp * rp, -1) + np.sum(rc * rc, -1)
        acc = np.zeros(M, dtype=bool)
        new = [p_.copy(), s_.copy(), w_.copy(), l_.copy()]
        for _ls in range(12):
            tp = p_ + alpha[:, None] * dx[:, :m]
            ts = s_ + alpha * dx[:, m]
            tw = w_ + alpha[:, None] * dw
            tl = l_ + alpha[:, None] * dl
            _, _, trd, trp, _, _ = evaluate(tp, ts, tw, tl)
            trc = tw * tl - target[:, None]
            merit = np.sum(trd * trd, -1) + np.sum(trp * trp, -1) + np.sum(trc * trc, -1)
            ok = ~acc & (merit <= (1 - 1e-4 * alpha) * merit0)
            for arr, val in zip(new, (tp, ts, tw, tl), strict=True):
                arr[ok] = val[ok]
            acc |= ok
            if np.all(acc):
                break
            alpha = np.where(acc, alpha, 0.5 * alpha)
        # take the last (small) step anyway where nothing was accepted: keeps the iteration moving
        for arr, val in zip(new, (tp, ts, tw, tl), strict=True):
            arr[~acc] = val[~acc]
        diverged = ~np.isfinite(new[1]) | (new[1] > 10.0 * np.max(P[active], axis=-1))
        diverged |= ~np.all(np.isfinite(new[0]), axis=-1) | (np.max(np.abs(new[0]), axis=-1) > 1e8)
        keep = ~conv & ~diverged
        p[active], s[active], w[active], lam[active] = new
        iterations[active] += 1
        active = active[keep]
    return p, s, lam[:, :k], lam[:, k:], converged, iterations


# -- phase one: a convex feasibility problem with an exact Farkas certificate ------------------


def _signed_cone_distance(a, B, n, p, cphi, sphi, eps):
    """g_i = rho_eps,i cos(phi_i) - N_i sin(phi_i) and its p-gradient (N,k,m) and p-Hessian.

    rho_eps = sqrt(|F_t|^2 + eps^2) (smoothed tangential force), N = n . F. For eps = 0 this is
    |F| sin(theta - phi): the signed distance of F to the boundary of the cone of half-angle phi
    (negative inside). g is convex in F (a norm minus a linear function).
    """
    F = a + (B @ p[:, None, :, None])[..., 0]
    N = np.sum(F * n, axis=-1)
    t = F - N[..., None] * n
    rho2 = np.sum(t * t, axis=-1)
    rho_e = np.sqrt(rho2 + eps * eps)
    g = rho_e * cphi - N * sphi
    that = t / rho_e[..., None]
    gF = cphi[..., None] * that - sphi[..., None] * n  # (N,k,3)
    Bt = np.swapaxes(B, -1, -2)  # (N,k,m,3)
    gp = (Bt @ gF[..., None])[..., 0]  # (N,k,m)
    # Hessian in F: cos(phi) (T - that that^T) / rho_e, T = I - n n^T
    Bn = (Bt @ n[..., None])[..., 0]  # (N,k,m)
    Bth = (Bt @ that[..., None])[..., 0]
    BtB = Bt @ B
    coef = cphi / rho_e
    Hp = coef[..., None, None] * (
        BtB - Bn[..., :, None] * Bn[..., None, :] - Bth[..., :, None] * Bth[..., None, :]
    )
    return F, N, g, gF, gp, Hp


def dual_wrench_of(positions, v):
    """Least-squares y (N,6) with A_i^T y = y_F + y_M x r_i = v_i for all i (v of shape (N,k,3)).

    The normal equations (sum_i A_i A_i^T) y = sum_i A_i v_i, with A_i = [I; [r_i]x], are solved
    in closed form per stance (6 x 6).
    """
    r = positions
    k = r.shape[1]
    x, y_, z = r[..., 0], r[..., 1], r[..., 2]
    Nst = r.shape[0]
    M = np.zeros((Nst, 6, 6))
    M[:, 0, 0] = M[:, 1, 1] = M[:, 2, 2] = k
    # A_i A_i^T = [[I, [r]x^T], [[r]x, [r]x [r]x^T]]
    cx = np.zeros((Nst, k, 3, 3))
    cx[..., 0, 1], cx[..., 0, 2] = -z, y_
    cx[..., 1, 0], cx[..., 1, 2] = z, -x
    cx[..., 2, 0], cx[..., 2, 1] = -y_, x
    S = cx.sum(axis=1)
    M[:, 3:, :3] = S
    M[:, :3, 3:] = np.swapaxes(S, -1, -2)
    M[:, 3:, 3:] = np.sum(cx @ np.swapaxes(cx, -1, -2), axis=1)
    rhs = np.concatenate([v.sum(axis=1), np.sum(np.cross(r, v), axis=1)], axis=-1)
    return np.linalg.solve(M, rhs[..., None])[..., 0]


def separating_check(positions, normals, mu, wrench, y):
    """Exact Farkas test (N,): y . w > 0 and v_i = A_i^T y in the dual of every real cone
    (angle of v_i from n_i at most pi/2 - atan(mu_i); v_i = 0 allowed)."""
    v = y[:, None, :3] + np.cross(y[:, None, 3:], positions)
    vn = np.sum(v * normals, axis=-1)
    vt = np.linalg.norm(v - vn[..., None] * normals, axis=-1)
    vnorm = np.linalg.norm(v, axis=-1)
    inside = (np.arctan2(vt, vn) <= np.pi / 2 - np.arctan(mu)) | (vnorm == 0.0)
    return np.all(inside, axis=-1) & (np.sum(y * wrench, axis=-1) > 0.0)


def _farkas_from_multipliers(positions, normals, mu, wrench, lam, gF):
    """A separating wrench from phase-one multipliers, checked exactly.

    y: least squares A_i^T y = v_i = -lambda_i grad_F g_i (lambda normalised to sum 1). The
    contacts with negligible lambda_i should have A_i^T y = 0, which round-off may push just
    outside the dual cone; y + eps |y| d with A_i^T d ~ n_i there (and ~0 elsewhere) moves them
    strictly inside while the active ones keep their angular margin. The smallest eps of a short
    list that passes :func:`separating_check` is used. Returns ``(ok (M,), y (M, 6))``.
    """
    lam = lam / np.sum(lam, axis=-1, keepdims=True)
    v = -lam[..., None] * gF
    y = dual_wrench_of(positions, v)
    small = lam < 1e-3 * np.max(lam, axis=-1, keepdims=True)
    d = dual_wrench_of(positions, np.where(small[..., None], normals, 0.0))
    ny = np.linalg.norm(y, axis=-1, keepdims=True)
    nd = np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-300)
    ok = np.zeros(y.shape[0], dtype=bool)
    best = y.copy()
    for eps in (0.0, 1e-10, 1e-8, 1e-6, 1e-4):
        trial = y + (eps * ny / nd) * d
        good = ~ok & separating_check(positions, normals, mu, wrench, trial)
        best[good] = trial[good]
        ok |= good
        if np.all(ok):
            break
    return ok, best


@dataclass(frozen=True)
class PhaseOneResult:
    """Output of :func:`phase_one` (arrays over N stances).

    Attributes:
        feasible: a p with every force strictly inside its real cone was found (``p``).
        infeasible: a separating wrench ``y`` was found and checked exactly
            (:func:`separating_check`): no equilibrium forces exist inside the real cones.
        p: last iterate (N, m); y: dual wrench (N, 6) (NaN where not certified).
        iterations: (N,); lam: last multipliers (N, k); t: last level (N,).
    """

    feasible: np.ndarray
    infeasible: np.ndarray
    p: np.ndarray
    y: np.ndarray
    iterations: np.ndarray
    lam: np.ndarray
    t: np.ndarray


def phase_one(
    a,
    B,
    normals,
    mu,
    wrench,
    positions,
    p0=None,
    max_iter: int = 40,
    margin: float = 1e-7,
    smoothing: float = 1e-3,
) -> PhaseOneResult:
    """Feasibility of the real cones: ``min_p max_i g_i(p)`` by a primal-dual interior point.

    g_i = |F_t,i| cos(phi~_i) - (n_i . F_i) sin(phi~_i) with phi~_i = atan(mu_i) + margin is
    convex in p (F_i = a_i + B_i p), so this is a convex problem ``min t`` subject to
    ``g_i(p) <= t``. A stance is feasible when some iterate has every g_i < 0 at the real angles
    (forces strictly inside the real cones), and infeasible when the optimum t* > 0: its
    multipliers (lambda_i >= 0, sum 1, sum lambda_i B_i^T grad g_i = 0) give
    ``v_i = -lambda_i grad_F g_i`` on the boundary of the dual of the slightly wider cone
    phi~_i, hence strictly inside the dual of the real cone, and the dual wrench y with
    A_i^T y = v_i has ``y . w = sum_i lambda_i g_i = t* > 0`` (g is positively homogeneous,
    F . grad g = g): the conic Farkas lemma proves infeasibility. Every y is re-checked exactly
    (:func:`separating_check`); the margin (1e-7 rad) keeps that check strict.

    Args: a (N,k,3), B (N,k,3,m), unit normals (N,k,3), mu > 0 (N,k), scaled wrench (N,6) and
    positions (N,k,3) (forces and lengths O(1)).
    """
    Nst, k, _, m = B.shape
    phi_r = np.arctan(mu)
    c_r, s_r = np.cos(phi_r), np.sin(phi_r)
    phi = phi_r + margin
    cphi, sphi = np.cos(phi), np.sin(phi)
    scale = np.maximum(np.linalg.norm(np.sum(a, axis=1), axis=-1), 1e-12)  # ~ the load
    eps = smoothing * scale
    p = _initial_point(a, B, normals, np.ones((Nst, k)), iterations=(1, 1)) if p0 is None else p0
    p = np.array(p, dtype=float)
    F, Nf, g, _gF, _gp, _Hp = _signed_cone_distance(a, B, normals, p, cphi, sphi, eps[:, None])
    t = np.max(g, axis=-1) + 0.5 * scale
    w = t[:, None] - g
    lam = np.full((Nst, k), 1.0 / k)
    feasible = np.zeros(Nst, dtype=bool)
    infeasible = np.zeros(Nst, dtype=bool)
    y_out = np.full((Nst, 6), np.nan)
    p_out = p.copy()
    iterations = np.zeros(Nst, dtype=int)
    act = np.arange(Nst)
    nv = m + 1
    eye = np.eye(nv)
    for _it in range(max_iter + 1):
        if act.size == 0:
            break
        a_, B_, n_ = a[act], B[act], normals[act]
        cp_, sp_, e_ = cphi[act], sphi[act], eps[act][:, None]
        p_, t_, w_, l_ = p[act], t[act], w[act], lam[act]
        F, Nf, g, gF, gp, Hp = _signed_cone_distance(a_, B_, n_, p_, cp_, sp_, e_)
        # strictly inside the real cones?
        rho = np.linalg.norm(F - Nf[..., None] * n_, axis=-1)
        inside = np.all(rho * c_r[act] - Nf * s_r[act] < 0.0, axis=-1)
        # residuals
        rd_p = np.sum(l_[..., None] * gp, axis=1)
        rd_t = 1.0 - np.sum(l_, axis=-1)
        rp = g - t_[:, None] + w_
        gap = np.sum(w_ * l_, axis=-1) / k
        cand = ~inside & (t_ > 0) & (_it >= 2)
        done = inside.copy()
        if np.any(cand):
            ci = np.nonzero(cand)[0]
            ok, y = _farkas_from_multipliers(
                positions[act[ci]], n_[ci], mu[act[ci]], wrench[act[ci]], l_[ci], gF[ci]
            )
            infeasible[act[ci[ok]]] = True
            y_out[act[ci[ok]]] = y[ok]
            done[ci[ok]] = True
        feasible[act[inside]] = True
        p_out[act] = p_
        if _it == max_iter:
            break
        keep = ~done
        act = act[keep]
        if act.size == 0:
            break
        (a_, B_, n_, p_, t_, w_, l_, g, gp, Hp, rd_p, rd_t, rp, gap) = (
            x[keep] for x in (a_, B_, n_, p_, t_, w_, l_, g, gp, Hp, rd_p, rd_t, rp, gap)
        )
        cp_, sp_, e_ = cp_[keep], sp_[keep], e_[keep]
        M = act.size
        J = np.concatenate([gp, -np.ones((M, k, 1))], axis=-1)  # (M,k,nv)
        W = np.zeros((M, nv, nv))
        W[:, :m, :m] = np.sum(l_[..., None, None] * Hp, axis=1)
        rc = w_ * l_ - 0.1 * gap[:, None]
        D = l_ / w_
        Jt = np.swapaxes(J, 1, 2)
        K = W + Jt @ (D[..., None] * J) + 1e-13 * eye
        rd = np.concatenate([rd_p, rd_t[:, None]], axis=-1)
        rhs = -rd - (Jt @ ((-rc + l_ * rp) / w_)[..., None])[..., 0]
        dx = _solve_stacked(K, rhs * -1.0)
        bad = ~np.all(np.isfinite(dx), axis=-1)
        dx[bad] = 0.0
        dw = -rp - (J @ dx[..., None])[..., 0]
        dl = (-rc - l_ * dw) / w_
        with np.errstate(divide="ignore", invalid="ignore"):
            aw = np.min(np.where(dw < 0, -0.99 * w_ / dw, np.inf), axis=-1)
            al = np.min(np.where(dl < 0, -0.99 * l_ / dl, np.inf), axis=-1)
        alpha = np.minimum(1.0, np.minimum(aw, al))
        # primal feasibility w = t - g(p) > 0 is kept exactly: backtrack until it holds
        acc = np.zeros(M, dtype=bool)
        new_p, new_t, new_w = p_.copy(), t_.copy(), w_.copy()
        for _ls in range(20):
            tp = p_ + alpha[:, None] * dx[:, :m]
            tt = t_ + alpha * dx[:, m]
            _F, _N, tg, _, _, _ = _signed_cone_distance(a_, B_, n_, tp, cp_, sp_, e_)
            tw = tt[:, None] - tg
            ok = ~acc & np.all(tw > 0.0, axis=-1)
            new_p[ok], new_t[ok], new_w[ok] = tp[ok], tt[ok], tw[ok]
            acc |= ok
            if np.all(acc):
                break
            alpha = np.where(acc, alpha, 0.5 * alpha)
        p[act], t[act], w[act] = new_p, new_t, new_w
        lam[act] = np.maximum(l_ + alpha[:, None] * dl, 1e-300)
        iterations[act] += 1
    return PhaseOneResult(feasible, infeasible, p_out, y_out, iterations, lam, t)
