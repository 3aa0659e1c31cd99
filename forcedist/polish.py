"""The exact optimum from a near-optimal one: Newton on the KKT system, any k, every feature.

The problem (Section 4.1 with exact opening, :mod:`forcedist.general`)::

    min s   s.t.   sum_i A_i F_i + w = 0,   theta_i(F_i) <= tau_i(s)   (friction contacts),
                   F_i = alpha_i n_i, alpha_i >= 0   (mu_i = 0: cables, frictionless supports),
                   G_i F_i <= b_i   (linear force limits; ``max_force`` is the row n_i^T)

with A_i = [I; [r_i]x], theta_i the angle of F_i from n_i (Eq. 13) and tau_i(s) the opening of
Eq. (15) with saturation (tau_i = phi_i once s >= P_i). Lagrangian
``s + y . (A f + w) + sum_i lambda_i (theta_i - tau_i(s)) + sum_ij zeta_ij (G_ij F_i - b_ij)``.
On a guessed active set (cones with theta_i = tau_i(s), limit rows with G_ij F_i = b_ij,
unloaded contacts with F_i = 0) the KKT conditions are the square system

* equilibrium ``sum_i A_i F_i + w = 0`` (6);
* a loaded contact with friction: ``A_i^T y + sum_j zeta_ij G_ij + lambda_i grad theta_i = 0``
  (3; lambda_i = 0 off the active cones), with ``theta_i(F_i) = tau_i(s)`` when its cone is
  active;
* a loaded cable: ``E_i^T F_i = 0`` (no tangential force, E_i a tangent basis) and
  ``n_i . (A_i^T y + sum_j zeta_ij G_ij) = 0`` (the tangential multiplier is free);
* an unloaded contact: ``F_i = 0`` (its dual vector is free here and checked after);
* an active limit row: ``G_ij F_i = b_ij``;
* ``sum_i lambda_i tau_i'(s) = 1`` (stationarity in s),

in the unknowns (f, s, y, lambda, zeta). Newton's method with the least-squares (minimum-norm)
step solves it from the near-optimal start; a non-unique optimum (four feet on a plane) only
makes the Jacobian rank deficient. Active-set rounds: a negative multiplier leaves, a violated
cone or row enters, a force that vanishes becomes unloaded and an unloaded contact whose dual
vector leaves its dual cone is loaded again.

The result is certified by the closed-form bounds of :mod:`forcedist.general` in the units of
the problem: U(f) = max_i sigma_i(F_i) on forces in exact equilibrium inside every limit, and the
non-strict Farkas bound L(y, z, zeta) of the multipliers (the ``"kkt"`` certificate of
:func:`forcedist.exact.verify_certificate`), accepted when ``U - L <= 1e-9 max(1, U)``.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from forcedist.bounds import (
    cone_angles,
    lower_bound,
    opening_demands,
    tangent_bases,
    upper_bound,
)
from forcedist.general import solve_general
from forcedist.opening import check_opening, intermediate_mu, margins_from_mu_star
from forcedist.problem import ContactProblem
from forcedist.result import ForceDistribution

__all__ = ["polish_general_answer", "polish_kkt", "solve_general_polished"]

log = logging.getLogger(__name__)


def _cross(r: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def _theta_derivatives(F: np.ndarray, n: np.ndarray):
    """theta (angle of F from n), its gradient (3,) and Hessian (3, 3); F off the axis."""
    N = float(F @ n)
    Ft = F - N * n
    rho = float(np.linalg.norm(Ft))
    r2 = rho * rho + N * N
    t = Ft / rho
    grad = (N * t - rho * n) / r2
    P = np.eye(3) - np.outer(n, n)
    tt = np.outer(t, t)
    H = (N / rho) * (P - tt) / r2
    H += (rho * rho - N * N) * (np.outer(t, n) + np.outer(n, t)) / (r2 * r2)
    H -= 2.0 * N * rho * (tt - np.outer(n, n)) / (r2 * r2)
    return math.atan2(rho, N), grad, H


def _tau(s: float, mu: np.ndarray, P: np.ndarray, opening: str):
    """tau_i(s), tau_i'(s), tau_i''(s) with saturation (derivatives 0 once s >= P_i)."""
    frac = np.minimum(s / P, 1.0)
    if opening == "angle":
        tau = np.arctan(mu) * frac
        d1 = np.arctan(mu) / P
        d2 = np.zeros_like(mu)
    else:
        x = mu * frac
        tau = np.arctan(x)
        d1 = (mu / P) / (1.0 + x * x)
        d2 = -2.0 * (mu / P) ** 2 * x / (1.0 + x * x) ** 2
    sat = s >= P
    return tau, np.where(sat, 0.0, d1), np.where(sat, 0.0, d2)


class _State:
    """The active set: which cones are active, which contacts unloaded, which rows active."""

    def __init__(self, k: int, rows: list[np.ndarray]):
        self.cone = np.zeros(k, dtype=bool)
        self.zero = np.zeros(k, dtype=bool)
        self.rows = [np.zeros(len(r), dtype=bool) for r in rows]


def polish_kkt(
    problem: ContactProblem,
    forces: Any,
    opening: str = "angle",
    max_iter: int = 30,
    rounds: int = 6,
) -> dict[str, Any] | None:
    """The exact optimum near ``forces`` (k, 3): ``{"forces", "opening_scale",
    "certificate"}`` (problem units, ``"kkt"`` certificate with cone, cap and limit
    multipliers), or None where Newton does not converge to a certified KKT point (module
    docstring).

    ``forces`` should be in equilibrium inside the real cones and the limits, near the optimum
    (the general conic path's answer, or a fast kernel's that missed the limits).
    """
    opening = check_opening(opening)
    with np.errstate(all="ignore"):  # rejected Newton trials overflow harmlessly
        return _polish(problem, forces, opening, max_iter, rounds)


def _polish(problem, forces, opening, max_iter, rounds):
    k = problem.num_contacts
    F0 = np.asarray(forces, dtype=float).reshape(k, 3)
    if not np.all(np.isfinite(F0)):
        return None
    # units: positions about their centre over the spread, forces over the load scale
    positions = problem.positions
    centre = positions.mean(axis=0)
    length = float(np.max(np.linalg.norm(positions - centre, axis=1)))
    length = length if length > 0 else 1.0
    load = problem.load_scale
    if not load > 0:
        return None
    r = (positions - centre) / length
    n = problem.normals
    E1, E2 = tangent_bases(n)
    mu = problem.mu
    P = problem.priorities
    w = np.concatenate(
        [problem.force / load, (problem.moment - np.cross(centre, problem.force)) / (load * length)]
    )
    G_rows: list[np.ndarray] = []
    b_rows: list[np.ndarray] = []
    for c in problem.contacts:
        G = np.zeros((0, 3))
        b = np.zeros(0)
        if c.max_force is not None:
            G = np.vstack([G, c.normal[None]])
            b = np.append(b, c.max_force / load)
        if c.limit_matrix is not None:
            G = np.vstack([G, c.limit_matrix])
            b = np.append(b, c.limit_bounds / load)
        G_rows.append(G)
        b_rows.append(b)
    F = F0 / load
    friction = mu > 0
    s = upper_bound(problem, F0, opening)
    if not math.isfinite(s) or s <= 0.0:
        return None
    st = _State(k, b_rows)
    mag = np.linalg.norm(F, axis=-1)
    st.zero = mag <= 1e-6 * max(float(np.max(mag)), 1e-300)
    sigma = opening_demands(cone_angles(n, F), mu, P, opening)
    theta = cone_angles(n, F)
    phi = np.arctan(mu)
    st.cone = (
        friction
        & ~st.zero
        & ((sigma >= s - 1e-6 * max(1.0, s)) | ((s > P) & (theta >= phi * (1 - 1e-6))))
    )
    for i in range(k):
        if len(b_rows[i]):
            st.rows[i] = G_rows[i] @ F[i] >= b_rows[i] - 1e-6 * (1.0 + np.abs(b_rows[i]))
    y = np.zeros(6)
    lam = np.zeros(k)
    zeta = [np.zeros(len(b)) for b in b_rows]
    y, lam, zeta = _multipliers(r, n, mu, P, opening, F, s, st, G_rows)
    for _round in range(rounds):
        F, s, y, lam, zeta, ok = _newton(
            r, n, E1, E2, mu, P, opening, w, G_rows, b_rows, F, s, y, lam, zeta, st, max_iter
        )
        if not ok:
            log.debug("polish_kkt: Newton did not converge (round %d)", _round)
            return None
        if not _update(r, n, mu, P, opening, F, s, y, lam, zeta, st, G_rows, b_rows):
            break
    else:
        return None
    # back to the problem's units and the certificate
    forces_out = np.where(st.zero[:, None], 0.0, F) * load
    yF, yM = y[:3], y[3:]
    y_out = np.concatenate([yF + np.cross(centre, yM) / length, yM / length]) / load
    caps = np.zeros(k)
    limits: list[list[float] | None] = []
    for i, c in enumerate(problem.contacts):
        z_i = np.maximum(zeta[i], 0.0) / load
        j = 0
        if c.max_force is not None:
            caps[i] = z_i[0]
            j = 1
        limits.append(None if c.limit_matrix is None else z_i[j:].tolist())
    upper = upper_bound(problem, forces_out, opening)
    lower = lower_bound(problem, y_out, caps, opening, strict=False, limit_multipliers=limits)
    if not (math.isfinite(upper) and upper - lower <= 1e-9 * max(1.0, upper)):
        log.debug("polish_kkt: bracket [%r, %r] not certified", lower, upper)
        return None
    residual = float(np.max(np.abs(problem.residual(forces_out))))
    if residual > 1e-10 * load or problem.limit_violation(forces_out) > 1e-9 * load:
        return None
    return {
        "forces": forces_out,
        "opening_scale": upper,
        "certificate": {
            "kind": "kkt",
            "dual_wrench": y_out.tolist(),
            "cone_multipliers": np.maximum(lam, 0.0).tolist(),
            "cap_multipliers": caps.tolist(),
            "limit_multipliers": limits,
            "upper": upper,
            "lower": lower,
        },
    }


def _multipliers(r, n, mu, P, opening, F, s, st, G_rows):
    """Least-squares start of (y, lambda, zeta) on the active set (stationarity of the loaded
    contacts and sum lambda tau' = 1), multipliers clipped at 0."""
    k = len(mu)
    _tau_s, d1, _d2 = _tau(s, mu, P, opening)
    cols = 6 + k + sum(len(g) for g in G_rows)
    eqs = []
    rhs = []
    for i in range(k):
        if st.zero[i]:
            continue
        Av = np.hstack([np.eye(3), -_cross(r[i])])
        block = np.zeros((3, cols))
        block[:, :6] = Av
        if st.cone[i]:
            block[:, 6 + i] = _theta_derivatives(F[i], n[i])[1]
        off = 6 + k + sum(len(g) for g in G_rows[:i])
        for j in np.nonzero(st.rows[i])[0]:
            block[:, off + j] = G_rows[i][j]
        if mu[i] == 0.0:
            block = n[i][None] @ block
        eqs.append(block)
        rhs.append(np.zeros(block.shape[0]))
    norm = np.zeros((1, cols))
    norm[0, 6 : 6 + k] = np.where(st.cone, d1, 0.0)
    eqs.append(10.0 * norm)
    rhs.append(np.array([10.0]))
    x = np.linalg.lstsq(np.vstack(eqs), np.concatenate(rhs), rcond=None)[0]
    y = x[:6]
    lam = np.where(st.cone, np.maximum(x[6 : 6 + k], 0.0), 0.0)
    zeta = []
    off = 6 + k
    for i in range(k):
        m = len(G_rows[i])
        zeta.append(np.where(st.rows[i], np.maximum(x[off : off + m], 0.0), 0.0))
        off += m
    return y, lam, zeta


def _system(r, n, E1, E2, mu, P, opening, w, G_rows, b_rows, F, s, y, lam, zeta, st, jac=True):
    """Residual R and (optionally) Jacobian J of the KKT system on the active set; unknowns
    x = (f (3k), s, y (6), lambda (active cones), zeta (active rows))."""
    k = len(mu)
    cones = np.nonzero(st.cone)[0]
    row_idx = [(i, j) for i in range(k) for j in np.nonzero(st.rows[i])[0]]
    nl, nz = len(cones), len(row_idx)
    nx = 3 * k + 7 + nl + nz
    o_s, o_y, o_l, o_z = 3 * k, 3 * k + 1, 3 * k + 7, 3 * k + 7 + nl
    lam_col = {int(i): o_l + c for c, i in enumerate(cones)}
    zeta_col = {(int(i), int(j)): o_z + c for c, (i, j) in enumerate(row_idx)}
    tau, d1, d2 = _tau(s, mu, P, opening)
    R: list[float] = []
    J: list[np.ndarray] = []

    def row(value: float) -> np.ndarray:
        R.append(value)
        out = np.zeros(nx)
        J.append(out)
        return out

    # equilibrium
    eq = w.copy()
    for i in range(k):
        eq[:3] += F[i]
        eq[3:] += np.cross(r[i], F[i])
    for a in range(6):
        jr = row(float(eq[a]))
        for i in range(k):
            Ai = np.vstack([np.eye(3), _cross(r[i])])
            jr[3 * i : 3 * i + 3] = Ai[a]
    for i in range(k):
        fi = slice(3 * i, 3 * i + 3)
        if st.zero[i]:
            for a in range(3):
                jr = row(float(F[i][a]))
                jr[3 * i + a] = 1.0
            continue
        AtT = np.hstack([np.eye(3), -_cross(r[i])])  # A_i^T (3 x 6)
        stat = AtT @ y
        active_rows = np.nonzero(st.rows[i])[0]
        for j in active_rows:
            stat = stat + zeta[i][j] * G_rows[i][j]
        if mu[i] == 0.0:
            jr = row(float(n[i] @ stat))
            jr[o_y : o_y + 6] = n[i] @ AtT
            for j in active_rows:
                jr[zeta_col[(i, int(j))]] = float(n[i] @ G_rows[i][j])
            for e in (E1[i], E2[i]):
                jr = row(float(e @ F[i]))
                jr[fi] = e
        else:
            if st.cone[i]:
                th, g, H = _theta_derivatives(F[i], n[i])
                stat = stat + lam[i] * g
            for a in range(3):
                jr = row(float(stat[a]))
                jr[o_y : o_y + 6] = AtT[a]
                for j in active_rows:
                    jr[zeta_col[(i, int(j))]] = G_rows[i][j][a]
                if st.cone[i]:
                    jr[fi] = lam[i] * H[a]
                    jr[lam_col[i]] = g[a]
            if st.cone[i]:
                jr = row(th - float(tau[i]))
                jr[fi] = g
                jr[o_s] = -float(d1[i])
        for j in active_rows:
            jr = row(float(G_rows[i][j] @ F[i] - b_rows[i][j]))
            jr[fi] = G_rows[i][j]
    jr = row(float(np.sum(lam[cones] * d1[cones])) - 1.0)
    jr[o_s] = float(np.sum(lam[cones] * d2[cones]))
    for i in cones:
        jr[lam_col[int(i)]] = float(d1[i])
    Rv = np.array(R)
    if not jac:
        return Rv, None, (cones, row_idx, o_s, o_y, o_l, o_z)
    return Rv, np.array(J), (cones, row_idx, o_s, o_y, o_l, o_z)


def _newton(r, n, E1, E2, mu, P, opening, w, G_rows, b_rows, F, s, y, lam, zeta, st, max_iter):
    """Damped Newton with least-squares steps on :func:`_system`; returns the new point and
    whether |R| <= 1e-13."""
    k = len(mu)
    args = (r, n, E1, E2, mu, P, opening, w, G_rows, b_rows)

    def unpack(x, layout):
        cones, row_idx, o_s, o_y, o_l, o_z = layout
        Fn = x[: 3 * k].reshape(k, 3)
        sn = float(x[o_s])
        yn = x[o_y : o_y + 6]
        ln = np.zeros(k)
        ln[cones] = x[o_l : o_l + len(cones)]
        zn = [np.zeros(len(b)) for b in b_rows]
        for c, (i, j) in enumerate(row_idx):
            zn[i][j] = x[o_z + c]
        return Fn, sn, yn, ln, zn

    def pack(F, s, y, lam, zeta, layout):
        cones, row_idx, _o_s, _o_y, _o_l, _o_z = layout
        return np.concatenate(
            [
                F.reshape(-1),
                [s],
                y,
                lam[cones],
                np.array([zeta[i][j] for i, j in row_idx]),
            ]
        )

    with np.errstate(all="ignore"):
        R, J, layout = _system(*args, F, s, y, lam, zeta, st)
        x = pack(F, s, y, lam, zeta, layout)
        err = float(np.max(np.abs(R))) if R.size else 0.0
        for _it in range(max_iter):
            if err <= 1e-13:
                return (*unpack(x, layout), True)
            if not np.all(np.isfinite(J)):
                break
            step = np.linalg.lstsq(J, -R, rcond=1e-13)[0]
            merit = float(R @ R)
            alpha = 1.0
            for _ls in range(20):
                xt = x + alpha * step
                Ft, stt, yt, lt, zt = unpack(xt, layout)
                cone_ok = all(
                    np.linalg.norm(Ft[i] - (Ft[i] @ n[i]) * n[i]) > 0
                    for i in np.nonzero(st.cone)[0]
                )
                if cone_ok and stt > 0:
                    Rt, _J, _l = _system(*args, Ft, stt, yt, lt, zt, st, jac=False)
                    mt = float(Rt @ Rt)
                    if np.isfinite(mt) and mt <= (1.0 - 1e-4 * alpha) * merit:
                        break
                alpha *= 0.5
            else:
                break
            x = xt
            F, s, y, lam, zeta = Ft, stt, yt, lt, zt
            R, J, layout = _system(*args, F, s, y, lam, zeta, st)
            err = float(np.max(np.abs(R)))
        ok = err <= 1e-13
    return F, s, y, lam, zeta, ok


def _update(r, n, mu, P, opening, F, s, y, lam, zeta, st, G_rows, b_rows) -> bool:
    """Change the active set where the KKT point violates a sign or an inactive constraint;
    returns whether anything changed (the point is then not optimal)."""
    k = len(mu)
    tau, _d1, _d2 = _tau(s, mu, P, opening)
    changed = False
    neg = [(lam[i], "cone", i, -1) for i in range(k) if st.cone[i] and lam[i] < -1e-12]
    for i in range(k):
        for j in np.nonzero(st.rows[i])[0]:
            if zeta[i][j] < -1e-12:
                neg.append((zeta[i][j], "row", i, int(j)))
    if neg:
        _v, kind, i, j = min(neg)
        if kind == "cone":
            st.cone[i] = False
            lam[i] = 0.0
        else:
            st.rows[i][j] = False
            zeta[i][j] = 0.0
        changed = True
    theta = cone_angles(n, F)
    mag = np.linalg.norm(F, axis=-1)
    big = max(float(np.max(mag)), 1e-300)
    for i in range(k):
        if st.zero[i]:
            # the unloaded contact's dual vector must lie in its (intermediate) dual cone
            v = (
                y[:3]
                + np.cross(y[3:], r[i])
                + sum(zeta[i][j] * G_rows[i][j] for j in np.nonzero(st.rows[i])[0])
            )
            vn = float(v @ n[i])
            vt = float(np.linalg.norm(v - vn * n[i]))
            if np.linalg.norm(v) > 1e-12 and math.atan2(vt, vn) > math.pi / 2 - tau[i] + 1e-12:
                st.zero[i] = False
                changed = True
            continue
        if mu[i] > 0 and not st.cone[i] and theta[i] > tau[i] + 1e-12:
            st.cone[i] = True
            lam[i] = 1e-3
            changed = True
        if mu[i] == 0.0 and float(F[i] @ n[i]) < -1e-12:
            st.zero[i] = True
            changed = True
        if mag[i] < 1e-9 * big and not st.zero[i]:
            st.zero[i] = True
            st.cone[i] = False
            changed = True
        if len(b_rows[i]):
            over = (G_rows[i] @ F[i] > b_rows[i] + 1e-12 * (1 + np.abs(b_rows[i]))) & ~st.rows[i]
            if np.any(over):
                st.rows[i] |= over
                changed = True
    return changed


def solve_general_polished(problem: ContactProblem, opening: str = "angle", **kwargs):
    """:func:`forcedist.general.solve_general`, then :func:`polish_kkt` from its answer where it
    is feasible and bounded: s* to 1e-9 with a ``"kkt"`` certificate (``extras["solver"] =
    "general+kkt"``, ``extras["general_bracket"]`` the bracket it started from); otherwise the
    general path's own answer. ``kwargs`` go to ``solve_general``."""

    return polish_general_answer(problem, solve_general(problem, opening, **kwargs), opening)


def polish_general_answer(
    problem: ContactProblem, result: ForceDistribution, opening: str = "angle"
) -> ForceDistribution:
    """:func:`solve_general_polished`'s second half: :func:`polish_kkt` from the general path's
    answer ``result`` where it is feasible, bounded and s* > 0 (``"general+kkt"``), else
    ``result`` itself."""
    if not (result.feasible and result.bounded) or result.opening_scale == 0.0:
        return result
    polished = polish_kkt(problem, result.forces, opening)
    if polished is None:
        return result
    cert = result.extras.get("certificate", {})
    s_star = polished["opening_scale"]
    mu = problem.mu
    mu_star = intermediate_mu(mu, problem.priorities, s_star, opening)
    extras = {
        **result.extras,
        "solver": "general+kkt",
        "certificate": polished["certificate"],
        "general_bracket": [cert.get("lower"), cert.get("upper")],
    }
    return ForceDistribution(
        True,
        "exact",
        opening,
        s_star,
        mu_star,
        polished["forces"],
        margins_from_mu_star(mu, mu_star),
        True,
        extras,
    )
