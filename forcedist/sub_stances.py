"""Stances of a few friction contacts (4 .. :data:`MAX_CONTACTS`, no cables, no force limits)
decided by one of their three-contact sub-stances, many stances at once:
:func:`solve_sub_stances`.

The certificates are those of :mod:`forcedist.dual_scalar` (read its module docstring), here
vectorised over the stances. For a dual wrench y (6,) with y . w >= 0 the Farkas bound over
ALL k contacts (:func:`forcedist.bounds.farkas_limits`)

    L(y) = min_i tau_i(y),   tau_i(y) = P_i room_i(y) / phi_i   (angle, Eq. 15)
                                     or P_i tan(room_i(y)) / mu_i  (friction)

is a lower bound on s*, and forces f in equilibrium give the upper bound U(f) = max_i
sigma_i(F_i) (:func:`forcedist.bounds.opening_demands`). A three-contact sub-stance S solved
exactly (:func:`forcedist.exact_vector.solve_vector`, the k = 3 batch kernel) gives forces on
its contacts (the others unloaded: equilibrium holds for the whole stance) and its KKT
multiplier y_S; where ``L(y_S) >= U(f) - 5e-8 max(1, U(f))`` over all k contacts the forces are
optimal, s* = U(f), with the ``"kkt"`` certificate (y_S, the sub-stance's cone multipliers,
zeros elsewhere). An infeasible sub-stance's separating wrench that passes the strict test over
all k contacts (y . w > 0, every A_i^T y in the dual of the real cone i: L = +inf) proves the
stance infeasible. Where no sub-stance proves it, the optimum of smallest s*_S among the
sub-stances solved starts Newton's method on the square system of :mod:`forcedist.dual_scalar`'s
step 2 with the working set W of four contacts: that sub-stance S plus the contact whose dual
cone y_S violates most (k = 4: every contact); unknowns (y, t, N_i for i in W),
F_i = N_i d_i(y),

    sum_{i in W} N_i A_i d_i(y) + w = 0,   room_i(y) = rho_i(t) (i in W),   |y| = 1

(scaled units, :func:`_system`); its forces (the others unloaded), multipliers
lambda_i = N_i |v_i| and y pass the same checks over all k contacts. Everything else is left
``UNDECIDED`` for the caller's interior point kernel.

Which sub-stances: ranked per stance by the minimum-norm equilibrium forces (the forces
f = -A^+ w of least sum_i |F_i|^2, :func:`min_norm_loads`): the contacts that carry most of
that load first (:func:`sub_stance_order`, the order of
:func:`forcedist.dual_scalar._sub_stance_order` vectorised). Round r solves the r-th ranked
sub-stance of every stance still undecided after round r - 1, in one call.

Checks, in the units of the inputs, per stance (the tests of
:func:`forcedist.exact.verify_certificate`, tighter; as :mod:`forcedist.dual_scalar`'s):
equilibrium residual <= 1e-10 of the load scale |F_O| + |M_O| / L, U(f) finite, every
lambda_i >= 0, the non-strict Farkas bound (y . w >= -1e-9 |y| |w|, L(y) >= U(f) - 5e-8
max(1, U(f))); infeasible: the strict separating test.
"""

from __future__ import annotations

from itertools import combinations
from typing import NamedTuple

import numpy as np

from forcedist.bounds import cone_angles, farkas_limits, opening_demands
from forcedist.errors import ShapeError
from forcedist.exact_vector import INFEASIBLE, OPTIMAL, UNDECIDED, solve_vector
from forcedist.units import dual_to_original, scale_stances

__all__ = [
    "MAX_CONTACTS",
    "MIN_CONTACTS",
    "MIN_STANCES",
    "ROUNDS",
    "SubStanceSolution",
    "min_norm_loads",
    "solve_sub_stances",
    "spans_plane",
    "sub_stance_order",
]

#: The contact counts :func:`solve_sub_stances` takes.
MIN_CONTACTS = 4
MAX_CONTACTS = 6
#: Ranked sub-stances tried per stance by :func:`forcedist.batch.solve_batch`, by contact count
#: (0: the stage is skipped). Measured (the stage and the interior kernel on what it leaves timed
#: apart on the same stances, min of 4, CPU s, single-threaded BLAS, load 1.6-1.8;
#: benchmarks/stance_families.py seed 100 + k): k = 4, N = 2000, rounds 1 / 2 / 3 / 4 (with the
#: Newton) decide 55 / 79 / 82 / 83% (hard) and 56 / 82 / 88 / 88% (standard) of the stances,
#: the batch 1.04 / 1.18 / 1.23-1.32 / 1.19x (hard) and 1.22 / 1.64 / 1.85 / 2.07x (standard)
#: as fast as without the stage; k = 5 (N = 1000) 0.86-0.91x and k = 6 (N = 500, without the
#: Newton) 0.71-0.95x for 1 to 3 rounds: the interior kernel's time falls far less than its
#: share of stances (its last steps, with few stances left, cost the same), so the ~40 us a round
#: costs each stance pays off only where most stances leave.
ROUNDS = {4: 3, 5: 0, 6: 0}
#: Fewest stances :func:`forcedist.batch.solve_batch` gives this stage (fewer: straight to the
#: interior point kernel). Its numpy calls cost ~30-45 ms whatever the number of stances, and
#: the interior kernel's ~50 ms floor remains unless every stance is decided; measured on the
#: hard family, k = 4 (stage + interior on the rest against interior on all, CPU, load
#: 1.7-1.9): N = 12 / 50 / 200 / 300 / 500 / 700 / 1000: 0.72 / 0.66 / 0.85 / 0.93 / 0.92-0.98
#: / 1.14 / 1.58x (the standard family: 1.03 / 1.15 / 1.38 / - / 1.50 / - / 1.77x).
MIN_STANCES = 600
#: Tolerance of the Farkas bound against U(f), relative to max(1, U(f)) (as forcedist.dual_scalar).
BOUND_TOL = 5e-8
#: Equilibrium residual allowed, relative to the load scale (as forcedist.dual_scalar).
RESIDUAL_TOL = 1e-10
#: The Newton on four active contacts: its iterations, backtracking halvings, residual tolerance
#: and the residual below which a step that no longer decreases it counts as converged (scaled
#: units; as forcedist.dual_scalar).
NEWTON_ITER = 12
LINE_SEARCH = 4
NEWTON_TOL = 1e-13
ROUND_OFF = 1e-11


class SubStanceSolution(NamedTuple):
    """Output of :func:`solve_sub_stances` (arrays over N stances of k contacts; units of the
    inputs).

    Attributes:
        status: (N,) int, :data:`~forcedist.exact_vector.OPTIMAL` (KKT certificate checked over
            all contacts), :data:`~forcedist.exact_vector.INFEASIBLE` (a separating wrench
            checked over all contacts) or :data:`~forcedist.exact_vector.UNDECIDED` (the other
            fields NaN).
        opening_scale: (N,) s* = U(f).
        forces: (N, k, 3) contact forces, in equilibrium, zero off the sub-stance.
        cone_multipliers: (N, k) lambda_i >= 0 (0 off the sub-stance).
        dual_wrench: (N, 6) the KKT multiplier y at an optimum, the separating wrench where
            infeasible.
        lower: (N,) the non-strict Farkas bound L(y) over all k contacts at an optimum.
        sub_stance: (N, 3) the contacts of the sub-stance that decided (-1: none, or the
            Newton with every contact active).
    """

    status: np.ndarray
    opening_scale: np.ndarray
    forces: np.ndarray
    cone_multipliers: np.ndarray
    dual_wrench: np.ndarray
    lower: np.ndarray
    sub_stance: np.ndarray


def solve_sub_stances(
    positions,
    normals,
    mu,
    priorities,
    force,
    moment,
    opening: str = "angle",
    rounds: int | None = None,
) -> SubStanceSolution:
    """The stances that one of their first ``rounds`` ranked three-contact sub-stances decides
    (module docstring).

    Args:
        positions: (N, k, 3) contact points; normals: (N, k, 3) unit normals; mu (N, k), every
            mu_i > 0; priorities (N, k) > 0; force, moment: (N, 3), the external wrench about
            the origin, not zero. :data:`MIN_CONTACTS` <= k <= :data:`MAX_CONTACTS`. Inputs
            must already be validated (:func:`forcedist.batch.solve_batch`).
        opening: ``"angle"`` (Eq. 15) or ``"friction"``.
        rounds: ranked sub-stances tried per stance (default :data:`ROUNDS` of k, at least 1).

    Returns:
        :class:`SubStanceSolution`; ``UNDECIDED`` stances must be solved another way.
    """
    positions = np.asarray(positions, dtype=float)
    normals = np.asarray(normals, dtype=float)
    mu = np.asarray(mu, dtype=float)
    P = np.asarray(priorities, dtype=float)
    force = np.asarray(force, dtype=float)
    moment = np.asarray(moment, dtype=float)
    Nst, k, _ = positions.shape
    if not MIN_CONTACTS <= k <= MAX_CONTACTS:
        raise ShapeError(
            f"solve_sub_stances takes {MIN_CONTACTS}..{MAX_CONTACTS} contacts, got {k}"
        )
    rounds = max(ROUNDS[k], 1) if rounds is None else int(rounds)
    status = np.full(Nst, UNDECIDED, dtype=np.int8)
    s_out = np.full(Nst, np.nan)
    forces = np.full((Nst, k, 3), np.nan)
    lam_out = np.full((Nst, k), np.nan)
    y_out = np.full((Nst, 6), np.nan)
    lower_out = np.full(Nst, np.nan)
    tri_out = np.full((Nst, 3), -1)
    if Nst == 0 or rounds <= 0:
        return SubStanceSolution(status, s_out, forces, lam_out, y_out, lower_out, tri_out)
    triples = np.array(list(combinations(range(k), 3)))
    st = _stances(positions, normals, mu, P, force, moment)
    start_s = np.full(Nst, np.inf)
    start_y = np.full((Nst, 6), np.nan)
    start_N = np.zeros((Nst, k))
    start_tri = np.zeros((Nst, 3), dtype=int)
    out = (status, s_out, forces, lam_out, y_out, lower_out)
    with np.errstate(all="ignore"):
        order = sub_stance_order(positions, force, moment)[:, :rounds]
        todo = np.arange(Nst)
        for r in range(min(rounds, order.shape[1])):
            if todo.size == 0:
                break
            tri = triples[order[todo, r]]  # (M, 3)
            rows = todo[:, None]
            pos3 = positions[rows, tri]
            ok3 = spans_plane(pos3)
            sub, tri, pos3 = todo[ok3], tri[ok3], pos3[ok3]
            rows = sub[:, None]
            vs = solve_vector(
                pos3,
                normals[rows, tri],
                mu[rows, tri],
                P[rows, tri],
                force[sub],
                moment[sub],
                opening,
            )
            # optima of the sub-stance: its forces (the others unloaded) and its y, checked
            # over all k contacts
            opt = vs.status == OPTIMAL
            g, tg = sub[opt], tri[opt]
            F = np.zeros((g.size, k, 3))
            F[np.arange(g.size)[:, None], tg] = vs.forces[opt]
            lam = np.zeros((g.size, k))
            lam[np.arange(g.size)[:, None], tg] = vs.cone_multipliers[opt]
            y = vs.dual_wrench[opt]
            good = _accept_optima(st, g, F, lam, y, opening, out)
            tri_out[g[good]] = tg[good]
            # the others: the smallest s*_S so far starts the Newton with every contact active
            bad = ~good & (vs.opening_scale[opt] < start_s[g])
            gb = g[bad]
            start_s[gb] = vs.opening_scale[opt][bad]
            start_y[gb] = y[bad]
            start_N[gb] = np.linalg.norm(F[bad], axis=-1)
            start_tri[gb] = tg[bad]
            # infeasible sub-stances: the separating wrench, strict test over all k contacts
            inf = vs.status == INFEASIBLE
            g, tg = sub[inf], tri[inf]
            y = vs.dual_wrench[inf]
            margin = np.sum(y * st.wrench[g], axis=-1)
            low = farkas_limits(y, positions[g], normals[g], mu[g], P[g], opening)
            good = (margin > 0.0) & (low == np.inf)
            d = g[good]
            status[d] = INFEASIBLE
            y_out[d] = y[good]
            tri_out[d] = tg[good]
            todo = todo[status[todo] == UNDECIDED]
        # every contact active: Newton on dual_scalar's square system from the best start
        g = np.nonzero((status == UNDECIDED) & np.isfinite(start_s))[0]
        if g.size:
            W = _working_sets(st, g, start_y[g], start_s[g], start_tri[g], opening)
            F, lam, y = _grow(st, g, W, start_y[g], start_s[g], start_N[g], opening)
            _accept_optima(st, g, F, lam, y, opening, out)
    return SubStanceSolution(status, s_out, forces, lam_out, y_out, lower_out, tri_out)


class _Stances(NamedTuple):
    """The stances of :func:`solve_sub_stances`: inputs (problem units), the load scale
    |F_O| + |M_O| / L of the certificate's residual test, and the units of
    :func:`forcedist.units.scale_stances` (scaled positions and wrench, centre, spread, load)."""

    positions: np.ndarray
    normals: np.ndarray
    mu: np.ndarray
    P: np.ndarray
    wrench: np.ndarray
    load_scale: np.ndarray
    pos_s: np.ndarray
    w_s: np.ndarray
    centre: np.ndarray
    length: np.ndarray
    load: np.ndarray


def _stances(positions, normals, mu, P, force, moment) -> _Stances:
    pos_s, _F, _M, w_s, centre, length, load = scale_stances(positions, force, moment)
    spread = np.max(np.linalg.norm(positions - centre[:, None, :], axis=-1), axis=-1)
    load_scale = np.linalg.norm(force, axis=-1) + np.linalg.norm(moment, axis=-1) / np.maximum(
        spread, 1e-12
    )
    wrench = np.concatenate([force, moment], axis=-1)
    return _Stances(positions, normals, mu, P, wrench, load_scale, pos_s, w_s, centre, length, load)


def _accept_optima(st: _Stances, rows, F, lam, y, opening, out) -> np.ndarray:
    """The ``"kkt"`` certificate of forces F (M, k, 3), multipliers lam (M, k) and dual wrench
    y (M, 6) of the stances ``rows``, checked in the problem's units (module docstring); the
    certified ones recorded in ``out`` = (status, s*, forces, lambda, y, L) as OPTIMAL with
    s* = U(f). Returns their mask (M,)."""
    pos, nrm, mu, P, wrench = (a[rows] for a in (st.positions, st.normals, st.mu, st.P, st.wrench))
    res = np.concatenate([F.sum(axis=1), np.cross(pos, F).sum(axis=1)], axis=-1) + wrench
    up = np.max(opening_demands(cone_angles(nrm, F), mu, P, opening), axis=-1)
    low = farkas_limits(y, pos, nrm, mu, P, opening)
    margin = np.sum(y * wrench, axis=-1)
    size = np.linalg.norm(y, axis=-1) * np.linalg.norm(wrench, axis=-1)
    low = np.where(margin >= -1e-9 * size, low, -np.inf)
    ok = (
        (np.max(np.abs(res), axis=-1) <= RESIDUAL_TOL * st.load_scale[rows])
        & np.isfinite(up)
        & (low >= up - BOUND_TOL * np.maximum(1.0, up))
        & np.all(lam >= 0.0, axis=-1)
    )
    d = rows[ok]
    for arr, value in zip(out, (OPTIMAL, up[ok], F[ok], lam[ok], y[ok], low[ok]), strict=True):
        arr[d] = value
    return ok


# -- every contact active: the square system of forcedist.dual_scalar, vectorised ---------------


def _rho(t, phi, mu, P, angle):
    """The opening angles rho_i(t) (Eq. 15 with saturation) and d rho_i / dt, (M, k)."""
    tt = t[:, None]
    free = tt < P
    frac = np.minimum(tt / P, 1.0)
    if angle:
        return phi * frac, np.where(free, phi / P, 0.0)
    c = mu * frac
    return np.arctan(c), np.where(free, (mu / P) / (1.0 + c * c), 0.0)


def _system(r, n, phi, mu, P, w, y, t, N, angle, jacobian=True):
    """Residual R (M, 7 + k) and Jacobian J (M, 7 + k, 7 + k) in (y, t, N) of::

        sum_i N_i A_i d_i(y) + w = 0          (6 rows)
        room_i(y) - rho_i(t) = 0              (k rows)
        (|y|^2 - 1) / 2 = 0

    (scaled units, world axes), v_i = A_i^T y = y_F + y_M x r_i, room_i = atan2(v_n, |v_t|), the
    unit ray d_i = (|v_t| n_i - v_n t_i) / |v| of cone i orthogonal to v_i (t_i = v_t / |v_t|),
    d d_i / d v = e d^T / |v| - (v_n / (|v| |v_t|)) p p^T (e = -v / |v|, p = n x t_i) and
    d room_i / d v = d_i / |v|."""
    v = y[:, None, :3] + np.cross(y[:, None, 3:], r)
    vn = np.sum(v * n, axis=-1)
    vt = v - vn[..., None] * n
    q = np.linalg.norm(vt, axis=-1)
    rr = np.sqrt(vn * vn + q * q)
    th = vt / q[..., None]
    d = (q[..., None] * n - vn[..., None] * th) / rr[..., None]
    rho, drho = _rho(t, phi, mu, P, angle)
    Ad = np.concatenate([d, np.cross(r, d)], axis=-1)  # A_i d_i, (M, k, 6)
    R = np.concatenate(
        [
            np.sum(N[..., None] * Ad, axis=1) + w,
            np.arctan2(vn, q) - rho,
            0.5 * (np.sum(y * y, axis=-1) - 1.0)[:, None],
        ],
        axis=-1,
    )
    if not jacobian:
        return R, None
    M, k = N.shape
    p = np.cross(n, th)
    Jd = (-v / rr[..., None])[..., :, None] * d[..., None, :] / rr[..., None, None]
    Jd -= (vn / (rr * q))[..., None, None] * (p[..., :, None] * p[..., None, :])
    A = np.zeros((M, k, 6, 3))
    A[..., :3, :] = np.eye(3)
    A[..., 3, 1], A[..., 3, 2] = -r[..., 2], r[..., 1]
    A[..., 4, 0], A[..., 4, 2] = r[..., 2], -r[..., 0]
    A[..., 5, 0], A[..., 5, 1] = -r[..., 1], r[..., 0]
    J = np.zeros((M, 7 + k, 7 + k))
    AJ = np.einsum("nkab,nkbc->nkac", A, Jd * N[..., None, None])
    J[:, :6, :6] = np.einsum("nkac,nkdc->nad", AJ, A)
    J[:, :6, 7:] = np.swapaxes(Ad, 1, 2)
    J[:, 6 : 6 + k, :6] = Ad / rr[..., None]
    J[:, 6 : 6 + k, 6] = -drho
    J[:, 6 + k, :6] = y
    return R, J


def _working_sets(st: _Stances, rows, y0, t0, tri, opening) -> np.ndarray:
    """(M, 4) the working set of :func:`_grow` per stance: the start's sub-stance ``tri`` plus
    the contact whose dual cone its wrench y0 violates most, room_j(y0) - rho_j(s*_S) smallest
    (every contact at k = 4)."""
    k = st.mu.shape[1]
    if k == 4:
        return np.broadcast_to(np.arange(4), (rows.size, 4))
    v = y0[:, None, :3] + np.cross(y0[:, None, 3:], st.positions[rows])
    nrm = st.normals[rows]
    vn = np.sum(v * nrm, axis=-1)
    room = np.arctan2(vn, np.linalg.norm(v - vn[..., None] * nrm, axis=-1))
    mu, P = st.mu[rows], st.P[rows]
    gap = room - _rho(t0, np.arctan(mu), mu, P, opening == "angle")[0]
    np.put_along_axis(gap, tri, np.inf, axis=-1)
    worst = np.argmin(gap, axis=-1)
    return np.sort(np.concatenate([tri, worst[:, None]], axis=-1), axis=-1)


def _grow(st: _Stances, rows, W, y0, t0, N0, opening):
    """Newton (:func:`_newton`) on :func:`_system` of the stances ``rows`` with the contacts
    W (M, 4) active, from a sub-stance's optimum (dual wrench y0 (problem units), s*_S,
    |F_i| (M, k), 0 off the sub-stance). (Dropping a contact whose N_j < 0 and solving for the
    other three from there, as forcedist.dual_scalar does, decided 34 more of 2,000 hard
    stances after one round and cost more than it saved.) Returns forces F_i = N_i d_i (M, k,
    3, zero off the working set), multipliers lambda_i = N_i |v_i| normalised by
    sum_i lambda_i rho_i'(t) = 1 (-1 where some N_i < 0), and y, in the problem's units (forces
    NaN where Newton did not converge), for :func:`_accept_optima`."""
    angle = opening == "angle"
    M, k = N0.shape
    c, length, load = st.centre[rows], st.length[rows], st.load[rows]
    # the start in scaled units (the inverse of forcedist.units.dual_to_original up to scale)
    y = np.concatenate([y0[:, :3] - np.cross(c, y0[:, 3:]), y0[:, 3:] * length[:, None]], -1)
    y /= np.linalg.norm(y, axis=-1, keepdims=True)
    t = t0.copy()
    N = np.take_along_axis(N0, W, axis=1) / load[:, None]
    geo = _working_geometry(st, rows, W)
    conv = _newton(geo, y, t, N, angle)
    F, lam = _forces(geo, y, t, N, conv, load, angle)
    F_all = np.zeros((M, k, 3))
    np.put_along_axis(F_all, W[..., None], F, axis=1)
    lam_all = np.zeros((M, k))
    np.put_along_axis(lam_all, W, lam, axis=1)
    return F_all, lam_all, dual_to_original(y, c, length, load)


class _Working(NamedTuple):
    """The working set's contacts of :func:`_grow` (scaled units, (M, a, ...)), the wrench and
    the largest opening scale max_i P_i (over all contacts)."""

    r: np.ndarray
    n: np.ndarray
    phi: np.ndarray
    mu: np.ndarray
    P: np.ndarray
    w: np.ndarray
    t_max: np.ndarray

    def take(self, idx) -> _Working:
        return _Working(*(a[idx] for a in self))


def _working_geometry(st: _Stances, rows, W) -> _Working:
    r, n, mu, P = (
        np.take_along_axis(a[rows], W[..., None] if a.ndim == 3 else W, axis=1)
        for a in (st.pos_s, st.normals, st.mu, st.P)
    )
    return _Working(r, n, np.arctan(mu), mu, P, st.w_s[rows], np.max(st.P[rows], axis=-1))


def _newton(geo: _Working, y, t, N, angle) -> np.ndarray:
    """:data:`NEWTON_ITER` Newton steps on :func:`_system` (backtracking on max |R|, y
    renormalised, 0 < t <= t_max), updating y, t, N in place; returns converged (M,)."""
    M = t.size
    conv = np.zeros(M, dtype=bool)
    dead = np.zeros(M, dtype=bool)
    for _it in range(NEWTON_ITER):
        act = np.nonzero(~conv & ~dead)[0]
        if act.size == 0:
            break
        g = geo.take(act)
        R, J = _system(*g[:6], y[act], t[act], N[act], angle)
        res = np.max(np.abs(R), axis=-1)
        conv[act[res <= NEWTON_TOL]] = True
        bad = ~(np.all(np.isfinite(J), axis=(1, 2)) & np.isfinite(res))
        dead[act[bad]] = True
        go = ~bad & (res > NEWTON_TOL)
        act, R, J, res = act[go], R[go], J[go], res[go]
        if act.size == 0:
            break
        singular = np.abs(np.linalg.det(J)) <= 1e-300
        J[singular] = np.eye(J.shape[-1])
        dx = np.linalg.solve(J, -R[..., None])[..., 0]
        dx[singular] = np.nan
        alpha = np.ones(act.size)
        todo = np.arange(act.size)
        for _half in range(LINE_SEARCH):
            if todo.size == 0:
                break
            a, ai = alpha[todo], act[todo]
            yn = y[ai] + a[:, None] * dx[todo, :6]
            yn /= np.linalg.norm(yn, axis=-1, keepdims=True)
            tn = t[ai] + a * dx[todo, 6]
            Nn = N[ai] + a[:, None] * dx[todo, 7:]
            g = geo.take(ai)
            rn = np.max(np.abs(_system(*g[:6], yn, tn, Nn, angle, False)[0]), axis=-1)
            acc = (tn > 0) & (tn <= g.t_max) & (rn <= (1.0 - 1e-4 * a) * res[todo])
            gi = ai[acc]
            y[gi], t[gi], N[gi] = yn[acc], tn[acc], Nn[acc]
            todo = todo[~acc]
            alpha[todo] *= 0.5
        # no decrease: at round-off (the certificate decides) or stuck
        stuck = act[todo]
        conv[stuck[res[todo] <= ROUND_OFF]] = True
        dead[stuck[res[todo] > ROUND_OFF]] = True
    return conv


def _forces(geo: _Working, y, t, N, conv, load, angle):
    """Forces F_i = N_i d_i(y) (problem units, NaN where not converged) and multipliers
    lambda_i = N_i |v_i| / sum_j N_j |v_j| rho_j'(t) (-1 where some N_i < -1e-12) of the
    working set."""
    r, n = geo.r, geo.n
    v = y[:, None, :3] + np.cross(y[:, None, 3:], r)
    vn = np.sum(v * n, axis=-1)
    vt = v - vn[..., None] * n
    q = np.linalg.norm(vt, axis=-1)
    rr = np.linalg.norm(v, axis=-1)
    d = (q[..., None] * n - vn[..., None] * vt / q[..., None]) / rr[..., None]
    F = (np.maximum(N, 0.0) * load[:, None])[..., None] * d
    lam = np.maximum(N, 0.0) * rr
    total = np.sum(lam * _rho(t, geo.phi, geo.mu, geo.P, angle)[1], axis=-1)
    lam = np.where(total[:, None] > 0, lam / np.where(total > 0, total, 1.0)[:, None], lam)
    lam = np.where(np.all(N >= -1e-12, axis=-1)[:, None], lam, -1.0)
    F[~conv] = np.nan
    return F, lam


def spans_plane(pos3) -> np.ndarray:
    """(M,) bool: the three contact points (M, 3, 3) span a plane, |(r2 - r1) x (r3 - r1)| >
    1e-12 l^2 with l the longest side (the test of :func:`forcedist.batch.solve_batch`'s
    validation of three-contact stances)."""
    r1, r2, r3 = pos3[:, 0], pos3[:, 1], pos3[:, 2]
    longest = np.max(np.linalg.norm(np.stack([r2 - r1, r3 - r2, r1 - r3], 1), axis=-1), axis=-1)
    area2 = np.linalg.norm(np.cross(r2 - r1, r3 - r1), axis=-1)
    return area2 > 1e-12 * np.maximum(longest, 1e-300) ** 2


def min_norm_loads(positions, force, moment) -> np.ndarray:
    """(N, k) |F_i| of the minimum-norm equilibrium forces (the least-squares solution of
    sum_i F_i = -F_O, sum_i r_i x F_i = -M_O, no cones): the vectorised
    :func:`forcedist.dual_scalar._min_norm_loads`, NaN for collinear contacts.

    About the centroid c (r_i' = r_i - c, M' = M_O - c x F_O) the normal matrix
    sum_i A_i A_i^T of A_i = [I; [r_i']x] is block diagonal, diag(k I, Q) with
    Q = sum_i (|r_i'|^2 I - r_i' r_i'^T), so F_i = -F_O / k + r_i' x (Q^{-1} M')."""
    k = positions.shape[1]
    c = positions.mean(axis=1)
    rel = positions - c[:, None, :]
    rr = np.sum(rel * rel, axis=(1, 2))
    Q = rr[:, None, None] * np.eye(3) - np.einsum("nka,nkb->nab", rel, rel)
    m = moment - np.cross(c, force)
    trace = np.trace(Q, axis1=1, axis2=2)
    regular = np.abs(np.linalg.det(Q)) > 1e-9 * trace**3
    Q[~regular] = np.eye(3)
    y = np.linalg.solve(Q, m[..., None])[..., 0]
    F = -force[:, None, :] / k + np.cross(rel, y[:, None, :])
    loads = np.linalg.norm(F, axis=-1)
    loads[~regular] = np.nan
    return loads


def sub_stance_order(positions, force, moment) -> np.ndarray:
    """(N, C(k, 3)) indices into the k-choose-3 sub-stances (lexicographic order of
    :func:`itertools.combinations`), the likeliest to prove the stance first: by decreasing sum
    of :func:`min_norm_loads` over the sub-stance's contacts, else (collinear contacts, a
    non-finite load) lexicographic; ties keep the lexicographic order (the order of
    :func:`forcedist.dual_scalar._sub_stance_order`)."""
    k = positions.shape[1]
    load = min_norm_loads(positions, force, moment)
    triples = np.array(list(combinations(range(k), 3)))
    score = load[:, triples].sum(axis=-1)  # (N, C)
    score[~np.all(np.isfinite(score), axis=-1)] = 0.0
    return np.argsort(-score, axis=-1, kind="stable")
