"""Exact margin against slip for k >= 4 contacts, vectorised: outer search on s, KKT polish.

For k >= 4 contacts the equilibrium forces are F_i = a_i + B_i p with p in R^m, m = 3k - 6 (the
least-norm solution plus an orthonormal null-space basis,
:func:`forcedist.batch.nullspace_parametrisation`). With the opening of cone i at scale s
(Eq. 15 with saturation, :mod:`forcedist.opening`)::

    tau_i(s) = phi_i min(1, s / P_i)              (angle opening)
    tau_i(s) = atan(mu_i min(1, s / P_i))         (friction opening)

s* is the smallest s for which some p has theta_i(p) <= tau_i(s) for all i (theta_i the angle of
F_i from n_i, Eq. 13). The optimum is often not unique in p (four feet on an incline: vertical
forces on every foot are optimal and the load split is a one-parameter family), which makes the
square KKT Newton of :mod:`forcedist.exact3` singular. Here:

1. **Outer search on s** (certified bracket). The feasibility of the cones at a fixed s is the
   sign of the phase-one value ``v(s) = min_p max_i g_i(p; s)``,
   ``g_i = |F_t,i| cos tau_i(s) - (n_i . F_i) sin tau_i(s)`` (:func:`forcedist.exact3.phase_one`
   with mu_i = tan tau_i(s)), nonincreasing in s. Every phase-one verdict tightens a certified
   bracket [lo, hi]: a strictly feasible p gives ``hi = U(f) = max_i sigma_i(F_i)`` (the largest
   opening demand, :func:`forcedist.general.upper_bound`), a separating wrench y gives
   ``lo = L(y)`` (the Farkas bound, :func:`forcedist.general.lower_bound`); both are usually
   tighter than the tested s. The next s is the bisection point (the bracket ends are already
   the "secant" information the verdicts give). It stops at width ``bracket_tol``.
2. **Polish** on the KKT system of ``min s s.t. theta_i(p) <= tau_i(s)``,
   Lagrangian ``L = s + sum_i lambda_i (theta_i(p) - tau_i(s))``::

       sum_i lambda_i grad_p theta_i = 0,   sum_i lambda_i tau_i'(s) = 1,
       theta_i(p) = tau_i(s)  (i active; tau_i = phi_i for saturated cones, s > P_i),
       lambda_i = 0           (i inactive),

   started from the infeasible side's phase-one multipliers (lambda_i ~ lambda_g,i |F_i|, since
   grad_F g_i = |F_i| grad_F theta_i on the cone boundary) with active set lambda_g,i > 1e-3 max.
   Each step is the minimum-norm least-squares (Moore-Penrose) Newton step, so a non-unique
   primal (or dual) only makes the Jacobian rank deficient, not the step undefined; the
   iteration converges quadratically to a point of the solution manifold. Active-set rounds:
   negative multipliers leave, violated inactive cones enter, cones opened past P_i saturate.
3. **Certificate**: f = a + B p in equilibrium (by construction), U(f) = max_i sigma_i; the
   multiplier wrench y (least squares ``A_i^T y = -lambda_i grad_F theta_i(F_i)``, y . w = 0 as
   theta is homogeneous of degree 0) gives the non-strict Farkas bound L(y). Certified when
   ``U(f) - L(y) <= cert_tol`` (1e-9): s* lies in [L, U]. The result carries the existing
   ``"kkt"`` certificate (dual wrench, cone multipliers, upper, lower) that
   :func:`forcedist.exact.verify_certificate` checks.

Stances with a cable (mu = 0), a normal-force limit or k < 4 are not handled here (``certified``
False); the caller falls back to the general conic path. An optimum at infinite squeeze (the
paper's remark under Eq. 20) makes the polish diverge: not certified either.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from forcedist.exact3 import _angles, _targets, normal_only_solution, phase_one
from forcedist.general import lower_bound, upper_bound
from forcedist.opening import check_opening, intermediate_mu, margins_from_mu_star
from forcedist.problem import ContactProblem
from forcedist.result import ForceDistribution

__all__ = ["ExactKResult", "bisect_and_polish", "polish_general", "solve_exact_k", "solve_k_batch"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ExactKResult:
    """Output of :func:`solve_k_batch` for N stances of k contacts (units of the input).

    Attributes:
        certified: (N,) the optimum is certified: forces in equilibrium inside their cones at
            ``s`` and a multiplier wrench with ``upper - lower <= cert_tol``.
        infeasible: (N,) no solution in the real cones, proven by ``dual_wrench`` (a separating
            wrench checked exactly by phase one: y . w > 0, A_i^T y in every real dual cone).
        zero: (N,) s* = 0 (all forces along their normals).
        s: (N,) s* (= ``upper``; NaN where not certified).
        forces: (N, k, 3) forces at s* (NaN where not certified).
        lam: (N, k) cone multipliers lambda_i (sum lambda_i tau_i'(s*) = 1; 0 inactive).
        dual_wrench: (N, 6) the multiplier wrench y (optimum) or the separating wrench
            (infeasible); NaN elsewhere.
        upper, lower: (N,) the certified bracket U(f), L(y) of s*.
        outer_calls: phase-one calls of the outer search (all stances together).
    """

    certified: np.ndarray
    infeasible: np.ndarray
    zero: np.ndarray
    s: np.ndarray
    forces: np.ndarray
    lam: np.ndarray
    dual_wrench: np.ndarray
    upper: np.ndarray
    lower: np.ndarray
    outer_calls: int


def _farkas_limit(y, pos, normals, mu, P, opening):
    """Vectorised Farkas bound L(y) = min_i (the largest s whose cone i still has
    v_i = A_i^T y in its dual), as :func:`forcedist.general.lower_bound` with z = 0."""
    v = y[:, None, :3] + np.cross(y[:, None, 3:], pos)
    vn = np.sum(v * normals, axis=-1)
    vnorm = np.linalg.norm(v, axis=-1)
    room = np.pi / 2 - np.arctan2(np.linalg.norm(v - vn[..., None] * normals, axis=-1), vn)
    phi = np.arctan(mu)
    with np.errstate(divide="ignore", invalid="ignore"):
        lim = (
            P * np.maximum(room, 0) / phi
            if opening == "angle"
            else P * np.tan(np.maximum(room, 0)) / mu
        )
    lim = np.where(room >= phi, np.inf, lim)
    lim = np.where(room < -1e-15, -np.inf, lim)
    ny = np.maximum(np.linalg.norm(y, axis=-1, keepdims=True), 1.0)
    lim = np.where(vnorm <= 1e-14 * ny, np.inf, lim)
    return np.min(lim, axis=-1)


def _strict_lower(y, wrench, pos, normals, mu, P, opening):
    """Vectorised strict Farkas bound L(y) (general.lower_bound with z = 0, strict=True)."""
    out = _farkas_limit(y, pos, normals, mu, P, opening)
    return np.where(np.sum(y * wrench, axis=-1) > 0, out, -np.inf)


def _outer(a, B, n, mu, P, opening, w, pos, bracket_tol, max_calls, smoothing=1e-5):
    """Certified bracket [lo, hi] of s* by phase-one verdicts (module docstring, step 1).

    Returns feasible (N,), infeasible (N,), y_sep (N, 6), lo, hi, p at hi, p and lam at lo
    (NaN / uniform where never infeasible), and the number of phase-one calls.
    """
    from forcedist.general import cone_angles, opening_demands

    Nst, k, _, _m = B.shape

    def demands(p):
        F = a_s + np.einsum("nkdm,nm->nkd", B_s, p)
        return np.max(opening_demands(cone_angles(n_s, F), mu_s, P_s, opening), axis=-1), F

    one = phase_one(a, B, n, mu, w, pos, smoothing=smoothing)
    calls = 1
    feasible = one.feasible.copy()
    infeasible = one.infeasible & ~one.feasible
    y_sep = np.where(infeasible[:, None], one.y, np.nan)
    lo = np.zeros(Nst)
    hi = np.full(Nst, np.inf)
    p_hi = one.p.copy()
    p_lo = one.p.copy()
    lam_lo = np.full((Nst, k), np.nan)
    have_lo = np.zeros(Nst, dtype=bool)
    s_und = np.full(Nst, np.nan)
    idx = np.nonzero(feasible)[0]
    a_s, B_s, n_s, mu_s, P_s = a[idx], B[idx], n[idx], mu[idx], P[idx]
    hi[idx], _ = demands(one.p[idx])
    todo = idx[hi[idx] - lo[idx] > bracket_tol]
    while todo.size and calls < max_calls:
        a_s, B_s, n_s, mu_s, P_s = a[todo], B[todo], n[todo], mu[todo], P[todo]
        s_t = 0.5 * (lo[todo] + hi[todo])
        mu_t = intermediate_mu(mu_s, P_s, s_t, opening)
        res = phase_one(
            a_s,
            B_s,
            n_s,
            mu_t,
            w[todo],
            pos[todo],
            p0=p_hi[todo],
            max_iter=30,
            smoothing=smoothing,
        )
        calls += 1
        U, _F = demands(res.p)
        yes = res.feasible & np.isfinite(U)
        hi_new = np.where(yes, np.minimum(U, s_t), hi[todo])
        no = res.infeasible & ~res.feasible
        L = _strict_lower(
            np.where(no[:, None], res.y, 0.0), w[todo], pos[todo], n_s, mu_s, P_s, opening
        )
        lo_new = np.where(no, np.maximum(lo[todo], np.maximum(L, s_t)), lo[todo])
        # undecided (s_t within phase one's resolution of s*): the bracket ends stay, but the
        # last iterate is the best start for the polish; stop refining this stance
        und = ~yes & ~no
        s_und[todo[und]] = s_t[und]
        p_hi[todo[yes]] = res.p[yes]
        p_lo[todo[no | und]] = res.p[no | und]
        lam_lo[todo[no | und]] = res.lam[no | und]
        have_lo[todo[no | und]] = True
        hi[todo], lo[todo] = hi_new, lo_new
        keep = (hi_new - lo_new > bracket_tol) & ~und
        todo = todo[keep]
    return feasible, infeasible, y_sep, lo, hi, p_hi, p_lo, lam_lo, have_lo, s_und, calls


def _certify(F, lam, nu, zero, n, mu, P, opening, pos):
    """y (least squares A_i^T y = v_i, v_i = -lambda_i grad_F theta_i or -nu_i for unloaded
    contacts), U(f) and the non-strict Farkas bound L(y) (vectorised
    :func:`forcedist.general.upper_bound` / :func:`~forcedist.general.lower_bound`)."""
    from forcedist.batch import _gradients
    from forcedist.exact3 import dual_wrench_of
    from forcedist.general import cone_angles, opening_demands

    gF = _gradients(np.where(zero[..., None], n, F), n)[0]
    v = np.where(zero[..., None], -nu, -np.where(zero, 0.0, lam)[..., None] * gF)
    y = dual_wrench_of(pos, v)
    U = np.max(opening_demands(cone_angles(n, F), mu, P, opening), axis=-1)
    return y, U, _farkas_limit(y, pos, n, mu, P, opening)


def _multiplier_estimate(a, B, n, mu, P, opening, p, s, active):
    """Least-squares multipliers on the active set at (p, s): minimise
    ``|sum_i lambda_i grad_p theta_i|^2 + (sum_i lambda_i tau_i'(s) - 1)^2`` (lambda_i = 0 off
    the active set), clipped at 0 and renormalised to sum lambda_i tau_i' = 1."""
    phi = np.arctan(mu)
    sat = active & (s[:, None] > P)
    _F, _th, gp, _Hp, _gF = _angles(a, B, n, p, second=False)
    d1 = _targets(s, phi, P, mu, opening, sat)[1]
    G = np.where(active[..., None], np.concatenate([gp, d1[..., None]], axis=-1), 0.0)
    rhs = np.zeros(G.shape[0:1] + G.shape[2:])
    rhs[:, -1] = 1.0
    M = np.einsum("nkj,nlj->nkl", G, G)
    M = M + 1e-12 * (1.0 + np.max(np.abs(M), axis=(1, 2)))[:, None, None] * np.eye(M.shape[-1])
    lam = np.linalg.solve(M, np.einsum("nkj,nj->nk", G, rhs)[..., None])[..., 0]
    lam = np.where(active, np.maximum(lam, 0.0), 0.0)
    norm = np.sum(lam * d1, axis=-1, keepdims=True)
    return np.where(norm > 0, lam / np.where(norm > 0, norm, 1.0), 0.0)


def _kkt_parts(a, B, n, p, s, lam, nu, active, zero, sat, phi, P, mu, opening, second=True):
    """Residual of the KKT system (module docstring, step 2) with unloaded contacts.

    Contacts in ``zero`` carry F_i = a_i + B_i p = 0 (a lifted foot: theta_i is not
    differentiable there) with the multiplier nu_i (3,); Lagrangian
    ``s + sum_active lambda_i (theta_i - tau_i) + sum_zero nu_i . F_i``.
    Rows: stationarity (m), sum lambda tau' - 1, theta_i - tau_i (active) / lambda_i (else),
    F_i (zero) / nu_i (else)."""
    F, th, gp, Hp, gF = _angles(a, B, n, p, second=second)
    gp = np.where(zero[..., None], 0.0, gp)
    if second:
        Hp = np.where(zero[..., None, None], 0.0, Hp)
    tau, d1, d2 = _targets(s, phi, P, mu, opening, sat)
    Rp = np.einsum("nk,nkm->nm", lam, gp) + np.einsum("nkdm,nkd->nm", B, nu)
    Rs = np.sum(lam * d1, axis=-1) - 1.0
    Rc = np.where(active, th - tau, lam)
    Rz = np.where(zero[..., None], F, nu).reshape(F.shape[0], -1)
    R = np.concatenate([Rp, Rs[:, None], Rc, Rz], axis=-1)
    return R, F, th, gp, Hp, gF, tau, d1, d2


def _polish(a, B, n, mu, P, opening, p, s, lam, active, zero, max_iter=40, rounds=5, tol=1e-13):
    """Minimum-norm Newton on the KKT system with active-set rounds (module docstring, step 2).

    Returns p, s, lam, nu, active, zero, sat, converged (N,)."""
    Nst, k, _, m = B.shape
    phi = np.arctan(mu)
    nvar = m + 1 + 4 * k
    eye_k = np.eye(k, dtype=bool)
    eye3k = np.eye(3 * k)
    active = active & ~zero
    sat = active & (s[:, None] > P)
    lam = np.where(active, lam, 0.0)
    nu = np.zeros((Nst, k, 3))
    converged = np.zeros(Nst, dtype=bool)
    for _round in range(rounds):
        todo = np.nonzero(~converged)[0]
        if todo.size == 0:
            break
        for _it in range(max_iter):
            if todo.size == 0:
                break
            a_, B_, n_, mu_, P_, phi_ = a[todo], B[todo], n[todo], mu[todo], P[todo], phi[todo]
            p_, s_, l_, nu_ = p[todo], s[todo], lam[todo], nu[todo]
            act_, z_, sat_ = active[todo], zero[todo], sat[todo]
            R, _F, _th, gp, Hp, _gF, _tau, d1, d2 = _kkt_parts(
                a_, B_, n_, p_, s_, l_, nu_, act_, z_, sat_, phi_, P_, mu_, opening
            )
            err = np.max(np.abs(R), axis=-1)
            small = err <= tol
            M = todo.size
            zz = np.repeat(z_, 3, axis=-1)  # (M, 3k)
            Bf = B_.reshape(M, 3 * k, m)
            J = np.zeros((M, nvar, nvar))
            o = m + 1 + k
            J[:, :m, :m] = np.einsum("nk,nkml->nml", l_, Hp)
            J[:, :m, m + 1 : o] = np.swapaxes(gp, 1, 2)
            J[:, :m, o:] = np.swapaxes(Bf, 1, 2)
            J[:, m, m] = np.sum(l_ * d2, axis=-1)
            J[:, m, m + 1 : o] = d1
            J[:, m + 1 : o, :m] = np.where(act_[..., None], gp, 0.0)
            J[:, m + 1 : o, m] = np.where(act_, -d1, 0.0)
            J[:, m + 1 : o, m + 1 : o] = np.where(eye_k & ~act_[:, :, None], 1.0, 0.0)
            J[:, o:, :m] = np.where(zz[..., None], Bf, 0.0)
            J[:, o:, o:] = np.where(~zz[:, :, None], eye3k, 0.0)
            try:
                step = -np.einsum("nij,nj->ni", np.linalg.pinv(J, rcond=1e-12), R)
            except np.linalg.LinAlgError:  # pragma: no cover - SVD non-convergence
                step = np.zeros((M, nvar))
            step = np.where(np.isfinite(step), step, 0.0)
            merit = np.sum(R * R, axis=-1)
            alpha = np.ones(M)
            acc = np.zeros(M, dtype=bool)
            new = [p_.copy(), s_.copy(), l_.copy(), nu_.copy()]
            for _ls in range(16):
                tp = p_ + alpha[:, None] * step[:, :m]
                ts = s_ + alpha * step[:, m]
                tl = l_ + alpha[:, None] * step[:, m + 1 : o]
                tn = nu_ + alpha[:, None, None] * step[:, o:].reshape(M, k, 3)
                Rt = _kkt_parts(
                    a_, B_, n_, tp, ts, tl, tn, act_, z_, sat_, phi_, P_, mu_, opening, False
                )[0]
                mt = np.sum(Rt * Rt, axis=-1)
                ok = ~acc & ~small & np.isfinite(mt) & (mt < merit * (1 - 1e-4 * alpha))
                for arr, val in zip(new, (tp, ts, tl, tn), strict=True):
                    arr[ok] = val[ok]
                acc |= ok
                if np.all(acc | small):
                    break
                alpha = np.where(acc, alpha, 0.5 * alpha)
            p[todo], s[todo], lam[todo], nu[todo] = new
            keep = ~small & acc
            todo = todo[keep]
        # active-set update on every stance not yet converged
        rows = np.nonzero(~converged)[0]
        a_, B_, n_, mu_, P_, phi_ = a[rows], B[rows], n[rows], mu[rows], P[rows], phi[rows]
        act_, z_, sat_, l_, nu_ = active[rows], zero[rows], sat[rows], lam[rows], nu[rows]
        R, F, th, _gp, _Hp, _gF, _tau, _d1, _d2 = _kkt_parts(
            a_, B_, n_, p[rows], s[rows], l_, nu_, act_, z_, sat_, phi_, P_, mu_, opening, False
        )
        ok_kkt = np.max(np.abs(R), axis=-1) <= 1e-11
        neg = act_ & (l_ < -1e-12)
        over = act_ & ~sat_ & (s[rows][:, None] > P_ * (1 + 1e-12))
        under = sat_ & (s[rows][:, None] < P_ * (1 - 1e-12))
        tau_all = _targets(s[rows], phi_, P_, mu_, opening, s[rows][:, None] >= P_)[0]
        viol = ~act_ & ~z_ & (th > tau_all + 1e-12)
        # an unloaded contact stays unloaded while -nu_i lies in the dual of its cone at s
        v = -nu_
        vn = np.sum(v * n_, axis=-1)
        beta = np.arctan2(np.linalg.norm(v - vn[..., None] * n_, axis=-1), vn)
        release = z_ & (beta > np.pi / 2 - tau_all + 1e-12) & (np.linalg.norm(v, axis=-1) > 1e-12)
        # an active contact whose force collapses becomes unloaded
        Fmag = np.linalg.norm(F, axis=-1)
        collapse = act_ & (Fmag < 1e-6 * np.max(Fmag, axis=-1, keepdims=True))
        change = np.any(neg | over | under | viol | release | collapse, axis=-1)
        converged[rows[ok_kkt & ~change]] = True
        worst = np.argmin(np.where(neg, l_, np.inf), axis=-1)
        has_neg = np.any(neg, axis=-1)
        act_new = (act_ | viol) & ~collapse
        act_new[np.nonzero(has_neg)[0], worst[has_neg]] = False
        z_new = (z_ & ~release) | collapse
        active[rows] = act_new
        zero[rows] = z_new
        sat[rows] = ((sat_ | over) & ~under) & act_new
        lam[rows] = np.where(act_new, np.where(viol, 1e-3, l_), 0.0)
        nu[rows] = np.where(z_new[..., None], nu_, 0.0)
    return p, s, lam, nu, active, zero, sat, converged


def solve_k_batch(
    positions,
    normals,
    mu,
    priorities,
    force,
    moment,
    opening: str = "angle",
    bracket_tol: float = 1e-4,
    cert_tol: float = 1e-9,
    max_calls: int = 24,
) -> ExactKResult:
    """Exact s* of N stances of k >= 4 contacts (all mu_i > 0, no force limits), vectorised.

    Args:
        positions: (N, k, 3) contact points, best centred and scaled to O(1) (as
            :func:`forcedist.batch.solve_batch` does); normals: (N, k, 3) unit normals;
        mu, priorities: (N, k) (mu > 0, P > 0); force, moment: (N, 3) external wrench about the
            origin, best scaled to O(1).
        opening: ``"angle"`` (Eq. 15) or ``"friction"``.
        bracket_tol: width of the outer bracket [lo, hi] before the polish.
        cert_tol: certified when U(f) - L(y) <= cert_tol.
        max_calls: phase-one calls of the outer search at most.

    Returns:
        :class:`ExactKResult` (module docstring); uncertified stances are for the caller's
        fallback.
    """
    from forcedist.batch import nullspace_parametrisation

    opening = check_opening(opening)
    pos = np.asarray(positions, dtype=float)
    n = np.asarray(normals, dtype=float)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    mu = np.asarray(mu, dtype=float)
    P = np.asarray(priorities, dtype=float)
    Fo = np.asarray(force, dtype=float)
    Mo = np.asarray(moment, dtype=float)
    Nst, k, _ = pos.shape
    w = np.concatenate([Fo, Mo], axis=-1)
    certified = np.zeros(Nst, dtype=bool)
    infeasible = np.zeros(Nst, dtype=bool)
    s_out = np.full(Nst, np.nan)
    forces = np.full((Nst, k, 3), np.nan)
    lam_out = np.full((Nst, k), np.nan)
    y_out = np.full((Nst, 6), np.nan)
    upper = np.full(Nst, np.nan)
    lower = np.full(Nst, np.nan)
    calls = 0
    ok0, lam0 = normal_only_solution(pos, n, w)
    zero = ok0.copy()
    s_out[ok0] = upper[ok0] = lower[ok0] = 0.0
    forces[ok0] = lam0[ok0][..., None] * n[ok0]
    certified[ok0] = True
    lam_out[ok0] = 0.0
    idx = np.nonzero(~ok0 & np.all(mu > 0, axis=-1))[0] if k >= 4 else np.zeros(0, dtype=int)
    if idx.size == 0:
        return ExactKResult(
            certified, infeasible, zero, s_out, forces, lam_out, y_out, upper, lower, calls
        )
    with np.errstate(all="ignore"):  # diverging trial points overflow harmlessly
        a, B = nullspace_parametrisation(pos[idx], Fo[idx], Mo[idx])
        n_, mu_, P_, w_, pos_ = n[idx], mu[idx], P[idx], w[idx], pos[idx]
        feas, infeas, y_sep, lo, hi, p_hi, p_lo, _lam_lo, have_lo, s_und, calls = _outer(
            a, B, n_, mu_, P_, opening, w_, pos_, bracket_tol, max_calls
        )
        infeasible[idx[infeas]] = True
        y_out[idx[infeas]] = y_sep[infeas]
        f = np.nonzero(feas)[0]
        if f.size:
            a_f, B_f, n_f, mu_f, P_f, pos_f = a[f], B[f], n_[f], mu_[f], P_[f], pos_[f]
            p0 = np.where(have_lo[f][:, None], p_lo[f], p_hi[f])
            # active set: the contacts whose opening demand at the start is within a few
            # bracket widths of the largest one
            from forcedist.general import cone_angles, opening_demands

            F0 = a_f + np.einsum("nkdm,nm->nkd", B_f, p0)
            sig = opening_demands(cone_angles(n_f, F0), mu_f, P_f, opening)
            Fmag = np.linalg.norm(F0, axis=-1)
            zero_f = Fmag < 1e-2 * np.max(Fmag, axis=-1, keepdims=True)
            sig = np.where(np.isfinite(sig) & ~zero_f, sig, -np.inf)
            top = np.max(sig, axis=-1, keepdims=True)
            width = np.where(np.isfinite(hi[f]), hi[f] - lo[f], 1.0)[:, None]
            active = sig >= top - np.maximum(20.0 * width, 1e-5 * np.abs(top))
            active = np.where(np.any(active, axis=-1, keepdims=True), active, ~zero_f)
            s0 = np.where(np.isfinite(hi[f]), 0.5 * (lo[f] + hi[f]), lo[f])
            s0 = np.where(np.isfinite(s_und[f]), s_und[f], s0)
            lt = _multiplier_estimate(a_f, B_f, n_f, mu_f, P_f, opening, p0, s0, active)
            p, _s, lam, nu, active, zero_f, _sat, conv = _polish(
                a_f, B_f, n_f, mu_f, P_f, opening, p0.copy(), s0.copy(), lt, active, zero_f
            )
            F = a_f + np.einsum("nkdm,nm->nkd", B_f, p)
            F = np.where(zero_f[..., None], 0.0, F)  # exactly unloaded (equilibrium to round-off)
            y, U, L = _certify(F, lam, nu, zero_f, n_f, mu_f, P_f, opening, pos_f)
            good = (
                conv
                & np.isfinite(U)
                & (cert_tol >= U - L)
                & np.all(lam >= -1e-12, axis=-1)
                & np.all(np.isfinite(F), axis=(1, 2))
            )
            gi = idx[f[good]]
            certified[gi] = True
            s_out[gi] = U[good]
            upper[gi] = U[good]
            lower[gi] = L[good]
            forces[gi] = F[good]
            lam_out[gi] = np.maximum(lam[good], 0.0)
            y_out[gi] = y[good]
    log.debug(
        "exact_k: %d of %d stances certified optimal, %d infeasible (%d phase-one calls)",
        int(np.sum(certified)),
        Nst,
        int(np.sum(infeasible)),
        calls,
    )
    return ExactKResult(
        certified, infeasible, zero, s_out, forces, lam_out, y_out, upper, lower, calls
    )


def solve_exact_k(problem: ContactProblem, opening: str = "angle") -> ForceDistribution | None:
    """One stance of k >= 4 contacts by :func:`solve_k_batch`; ``None`` where not certified.

    The problem is centred and scaled (positions by the contact spread L about their centre c,
    forces by the load scale), solved, and mapped back: forces times the load, the dual wrench
    ``y = (y'_F + c x y'_M / L, y'_M / L) / load``. The certificate is re-checked in the original
    units with :func:`forcedist.general.upper_bound` / :func:`~forcedist.general.lower_bound`
    (``"kkt"``: dual wrench, cone multipliers, upper, lower; infeasible: ``"separating_wrench"``).
    """
    from forcedist.batch import _dual_to_original

    opening = check_opening(opening)
    k = problem.num_contacts
    if k < 4 or np.any(problem.mu <= 0) or np.any(np.isfinite(problem.max_forces)):
        return None
    if problem.load_scale <= 0:
        return None
    pos, F, M, centre, length, load = _scaled(problem)
    res = solve_k_batch(
        pos, problem.normals[None], problem.mu[None], problem.priorities[None], F, M, opening
    )
    mu = problem.mu
    if res.infeasible[0] or (res.certified[0] and not res.zero[0]):
        y = _dual_to_original(res.dual_wrench, centre[None], np.array([length]), np.array([load]))[
            0
        ]
    if res.infeasible[0]:
        if lower_bound(problem, y, None, opening) != np.inf:
            return None
        extras = {
            "solver": "exact_k",
            "certificate": {
                "kind": "separating_wrench",
                "dual_wrench": y.tolist(),
                "cap_multipliers": [0.0] * k,
                "verified": True,
            },
        }
        return ForceDistribution(False, "exact", opening, None, mu.copy(), None, None, True, extras)
    if not res.certified[0]:
        return None
    if res.zero[0]:
        forces = res.forces[0] * load
        extras = {"solver": "exact_k", "certificate": {"kind": "zero", "upper": 0.0, "lower": 0.0}}
        mu_star = intermediate_mu(mu, problem.priorities, 0.0, opening)
        margins = margins_from_mu_star(mu, mu_star)
        return ForceDistribution(
            True, "exact", opening, 0.0, mu_star, forces, margins, True, extras
        )
    return _kkt_result(problem, opening, res.forces[0] * load, res.lam[0], y, "exact_k")


def _scaled(problem: ContactProblem):
    """One stance centred and scaled by :func:`forcedist.batch._units` (as
    :func:`forcedist.batch.solve_batch` does): positions (1, k, 3), force and moment about the
    centre c (1, 3), and c (3,), the spread and the load scale (floats)."""
    from forcedist.batch import _units

    pos, F, M, _w, centre, length, load = _units(
        problem.positions[None], problem.force[None], problem.moment[None]
    )
    return pos, F, M, centre[0], float(length[0]), float(load[0])


def _kkt_result(problem, opening, forces, lam, y, solver, extra=None):
    """A ``"kkt"`` :class:`~forcedist.result.ForceDistribution` of ``problem`` (units of the
    inputs), re-checked there: U(f) by :func:`forcedist.general.upper_bound`, the non-strict
    Farkas bound L(y) by :func:`~forcedist.general.lower_bound`, U - L <= 1e-9; None
    otherwise."""
    s_star = upper_bound(problem, forces, opening)
    lb = lower_bound(problem, y, None, opening, strict=False)
    if not s_star - lb <= 1e-9:
        return None
    certificate = {
        "kind": "kkt",
        "dual_wrench": y.tolist(),
        "cone_multipliers": lam.tolist(),
        "upper": s_star,
        "lower": lb,
    }
    mu = problem.mu
    mu_star = intermediate_mu(mu, problem.priorities, s_star, opening)
    margins = margins_from_mu_star(mu, mu_star)
    extras = {"solver": solver, "certificate": certificate, **(extra or {})}
    return ForceDistribution(True, "exact", opening, s_star, mu_star, forces, margins, True, extras)


def polish_general(
    problem: ContactProblem, result: ForceDistribution, opening: str = "angle"
) -> ForceDistribution | None:
    """The KKT polish (module docstring, step 2) started from the general conic path's answer.

    :func:`forcedist.general.solve_general` brackets s* to ~1e-8 (the conic solver's
    tolerance); its forces and opening scale are an excellent start for the minimum-norm KKT
    Newton: p0 = B^T (f - a) (B has orthonormal columns), s0 = its s*, the active set the
    contacts whose opening demand is within 1e-6 of the largest, the unloaded set the forces
    below 1e-6 of the largest, the multipliers by least squares on the active set. Returns the
    polished optimum with the ``"kkt"`` certificate (U(f) - L(y) <= 1e-9, re-checked in the units
    of the inputs; ``extras["general_bracket"]`` keeps the bracket it started from), or None
    (not k >= 4 with every mu_i > 0 and no force limit, an unbounded or infeasible ``result``,
    or the polish did not certify: keep ``result``).
    """
    from forcedist.batch import _dual_to_original, nullspace_parametrisation
    from forcedist.general import cone_angles, opening_demands

    opening = check_opening(opening)
    k = problem.num_contacts
    if (
        k < 4
        or not result.feasible
        or not result.bounded
        or result.forces is None
        or np.any(problem.mu <= 0)
        or np.any(np.isfinite(problem.max_forces))
        or problem.load_scale <= 0
    ):
        return None
    pos, F_s, M_s, centre, length, load = _scaled(problem)
    n = problem.normals[None]
    mu = problem.mu[None]
    P = problem.priorities[None]
    with np.errstate(all="ignore"):
        a, B = nullspace_parametrisation(pos, F_s, M_s)
        F0 = (np.asarray(result.forces, dtype=float) / load)[None]
        p0 = np.einsum("nkdm,nkd->nm", B, F0 - a)
        s0 = np.array([float(result.opening_scale)])
        Fmag = np.linalg.norm(F0, axis=-1)
        zero = Fmag < 1e-6 * np.max(Fmag, axis=-1, keepdims=True)
        sig = opening_demands(cone_angles(n, F0), mu, P, opening)
        sig = np.where(np.isfinite(sig) & ~zero, sig, -np.inf)
        top = np.max(sig, axis=-1, keepdims=True)
        active = sig >= top - 1e-6 * np.maximum(1.0, np.abs(top))
        lam0 = _multiplier_estimate(a, B, n, mu, P, opening, p0, s0, active)
        p, _s, lam, nu, active, zero, _sat, conv = _polish(
            a, B, n, mu, P, opening, p0.copy(), s0.copy(), lam0, active, zero
        )
        F = a + np.einsum("nkdm,nm->nkd", B, p)
        F = np.where(zero[..., None], 0.0, F)
        ys, U, L = _certify(F, lam, nu, zero, n, mu, P, opening, pos)
    if not (
        conv[0]
        and np.isfinite(U[0])
        and U[0] - L[0] <= 1e-9
        and np.all(lam >= -1e-12)
        and np.all(np.isfinite(F))
    ):
        return None
    y = _dual_to_original(ys, centre[None], np.array([length]), np.array([load]))[0]
    cert = result.extras.get("certificate", {})
    extra = {"general_bracket": [cert.get("lower"), cert.get("upper")]}
    return _kkt_result(
        problem, opening, F[0] * load, np.maximum(lam[0], 0.0), y, "general+kkt", extra
    )


COARSE_BRACKET = 1e-7  # the conic bisection's bracket before the polish (bisect_and_polish)


def bisect_and_polish(
    problem: ContactProblem, opening: str = "angle"
) -> tuple[ForceDistribution, bool]:
    """One k >= 4 stance without cables or force limits: the conic bisection of
    :func:`forcedist.general.solve_general` to a bracket of ``COARSE_BRACKET`` (1e-7), then
    :func:`polish_general` from its answer (s* to 1e-9 with the ``"kkt"`` certificate). Where
    the polish does not certify, the bisection runs again to its full tolerance (~1e-8, the
    conic solver's) and is polished once more. Returns ``(result, certified)``; ``certified``
    False: ``result`` is the general path's bracket answer.

    The bracket of 1e-7 instead of the full 1e-11 saves about a third of the conic solves and
    the polish certifies the same stances from it (27 of 30 random 4-contact stances, 30 of 30
    four-foot stances of the incline scenario, s* the same to 1e-14). From a bracket of 1e-4
    the polish misjudged the active set of every incline stance (demands within 1e-6 of the
    largest) and failed after ~50 ms. The verdict does not depend on the bracket
    (infeasibility and s* = 0 are decided before any bisection).
    """
    from forcedist.general import solve_general

    coarse = solve_general(problem, opening, tol=COARSE_BRACKET)
    polished = polish_general(problem, coarse, opening)
    if polished is not None:
        return polished, True
    if not coarse.feasible:
        return coarse, False
    result = solve_general(problem, opening)
    polished = polish_general(problem, result, opening)
    return (polished, True) if polished is not None else (result, False)
