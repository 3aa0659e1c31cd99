"""One stance of a few contacts in scaled units and contact frames, in plain Python floats, and
the way back: certified results in the problem's frame and units. Shared by the single-stance
kernels :mod:`forcedist.interior_scalar` and :mod:`forcedist.dual_scalar`.

Scaled units (:func:`scale_stance`). With c the mean contact position,
``length = max_i |r_i - c|`` and ``load = |F_O| + |M_c| / length`` (M_c = M_O - c x F_O; both 1
where they would be 0), a position r becomes (r - c) / length, a force F becomes F / load and
the load wrench w = (F_O, M_O) becomes (F_O / load, M_c / (load length)). Every force is in its
contact frame (n_i, e1_i, e2_i), e1 x e2 = n (e1 = n x h / |n x h|, h the world axis least
aligned with n): u_i = (N_i, T_i1, T_i2) = R_i^T F_i, B_i = A_i R_i (6 x 3) with
A_i = [I; [r_i]x] in scaled positions. Forces are the environment's on the robot
(n_i . F_i >= 0). Limit rows G_i F_i <= b_i (``max_force`` as the row n_i^T, then linear
limits) become G_i R_i u_i <= b_i / load, and every contact gets one more row, the squeeze cap
N_i <= :data:`forcedist.interior.SQUEEZE_CAP` (the interior point kernels' bound on an unbounded
squeeze).

The way back (problem units): a dual wrench y' of the scaled units is y = T^T y' / load
(:func:`wrench_in_problem_units`, T the scaling of the wrench above), forces F_i = load R_i u_i,
and the closed-form certificates of :mod:`forcedist.bounds` in plain floats with tighter
tolerances: U(f) = max_i sigma_i(F_i) (:func:`upper_bound_scalar`) and the Farkas bound
L(y, z, zeta) (:func:`lower_bound_scalar`). :func:`certified_optimum` assembles a checked
``"kkt"`` (or ``"zero"``) :class:`~forcedist.result.ForceDistribution` from them
(:func:`balances`, :func:`kkt_result`), :func:`separating_result` the infeasible answer of a
checked separating wrench; :func:`wrench_in_scaled_units` maps a dual wrench the other way
(a three-contact sub-stance's, as a Newton start). The numpy
forms for many stances at once: :func:`forcedist.units.scale_stances`,
:func:`forcedist.units.dual_to_original`, :mod:`forcedist.bounds`.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from forcedist.interior import SQUEEZE_CAP
from forcedist.opening import intermediate_mu, margins_from_mu_star
from forcedist.problem import ContactProblem
from forcedist.result import ForceDistribution

__all__ = [
    "ScaledSetup",
    "ScaledStance",
    "Scaling",
    "balances",
    "certified_optimum",
    "kkt_result",
    "limit_multipliers_in_problem_units",
    "lower_bound_scalar",
    "scale_stance",
    "separating_result",
    "upper_bound_scalar",
    "wrench_in_problem_units",
    "wrench_in_scaled_units",
]

_INF = math.inf
_HALF_PI = 0.5 * math.pi


class ScaledStance(NamedTuple):
    """One stance in scaled units and contact frames (module docstring); symbols as there."""

    k: int
    m: int  # rows per contact (user rows padded, then the squeeze cap row)
    B: list  # B[i][r] = (B_i)_{r, :} (6 rows of 3)
    Bf: list  # B[i] flat, row-major (18,)
    R: list  # R[i] = (n, e1, e2), the columns of R_i
    G: list  # G[i][j] = row j of contact i in its frame (3,)
    b: list  # b[i][j]
    rho: list  # rho[i][j] = |G_ij| (0 for the cap row)
    w: list  # w' (6,), the load wrench in scaled units
    phi: list  # phi_i = atan(mu_i), rad
    mu: list  # mu_i
    P: list  # priorities P_i
    fr: list  # friction contact (mu > 0)
    t_max: float  # the largest P_i of a friction contact (1 if none): s* <= t_max if feasible
    angle: bool  # the "angle" opening (Eq. 15), else "friction"


class Scaling(NamedTuple):
    """The scaling of one stance (module docstring), in the problem's frame and units."""

    centre: tuple  # c = mean contact position (3,), problem length unit
    length: float  # max_i |r_i - c|, problem length unit (1 where all contacts coincide)
    load: float  # |F_O| + |M_c| / length, problem force unit (1 for a zero load)
    user_rows: list  # limit rows per contact (``max_force`` + linear limits), before padding


class ScaledSetup(NamedTuple):
    """What :func:`scale_stance` returns."""

    stance: ScaledStance
    scaling: Scaling


def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def scale_stance(problem: ContactProblem, angle: bool) -> ScaledSetup:
    """The stance in scaled units and contact frames and its scaling (module docstring).

    Args:
        problem: the stance (cables, ``max_force`` and linear limits included).
        angle: True for the ``"angle"`` opening (Eq. 15), False for ``"friction"``.

    Returns:
        ``(stance, scaling)``: ``stance.m`` = m' + 1 rows per contact, m' the most user rows
        of any contact (:meth:`~forcedist.problem.ContactProblem.limit_rows`: fewer rows padded
        with 0 . u <= 1 / load) and the squeeze cap row last; ``stance.t_max`` the largest
        priority of a friction contact (1 if none); ``scaling.user_rows`` the limit rows per contact
        (their count before padding).
    """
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
    Bf = [tuple(a for row in Bi for a in row) for Bi in B]
    st = ScaledStance(k, len(G[0]), B, Bf, Rs, G, b, rho, w, phi, mu, P, fr, t_max, angle)
    return ScaledSetup(st, Scaling((cx, cy, cz), length, load, user))


def wrench_in_problem_units(y, scaling: Scaling) -> list:
    """A dual wrench y' (6,) of the scaled units back to the problem's frame and units:
    y_F = (y'_F + c x y'_M / length) / load, y_M = y'_M / (length load): y = T^T y' / load for
    w' = T w / load, so y . w = y' . w' for every wrench and v_i = A_i^T y = v'_i / load at every
    contact (the same directions: the Farkas bound of y is that of y')."""
    (cx, cy, cz), length, load, _user_rows = scaling
    yF, yM = y[:3], y[3:]
    cross = [cy * yM[2] - cz * yM[1], cz * yM[0] - cx * yM[2], cx * yM[1] - cy * yM[0]]
    return [(yF[a] + cross[a] / length) / load for a in range(3)] + [
        yM[a] / (length * load) for a in range(3)
    ]


def wrench_in_scaled_units(y, scaling: Scaling) -> list:
    """A dual wrench y (6,) of the problem's units in the scaled units, of unit length: the
    inverse of :func:`wrench_in_problem_units` up to a positive factor,
    y' = (y_F - c x y_M, length y_M) / |(y_F - c x y_M, length y_M)|."""
    (cx, cy, cz), length, _load, _user_rows = scaling
    y_s = [
        y[0] - (cy * y[5] - cz * y[4]),
        y[1] - (cz * y[3] - cx * y[5]),
        y[2] - (cx * y[4] - cy * y[3]),
    ] + [a * length for a in y[3:]]
    size = math.sqrt(sum(c * c for c in y_s))
    return [c / size for c in y_s]


def limit_multipliers_in_problem_units(problem: ContactProblem, zeta, scaling: Scaling) -> tuple:
    """Scaled multipliers zeta of the user rows (k lists of at least m' values; the squeeze cap
    and padding rows dropped, negatives clipped to 0) as the certificate's (cap_multipliers,
    limit_multipliers) of :meth:`~forcedist.problem.ContactProblem.split_limit_multipliers`, in
    the problem's units (each divided by ``scaling.load``)."""
    load, rows = scaling.load, scaling.user_rows
    k = problem.num_contacts
    arr = np.zeros((k, max(1, max(rows))))
    for i in range(k):
        for j in range(rows[i]):
            arr[i, j] = max(zeta[i][j], 0.0) / load
    return problem.split_limit_multipliers(arr)


def lower_bound_scalar(
    problem: ContactProblem, y, caps, limits, opening: str, strict: bool
) -> float:
    """L(y, z, zeta) of :func:`forcedist.bounds.lower_bound` in plain floats, problem frame and
    units: v_i = A_i^T y + z_i n_i + G_i^T zeta_i must leave every cone room
    room_i = pi/2 - angle(v_i, n_i) >= 0, and L = min_i P_i room_i / phi_i (``"angle"``,
    Eq. 15) or P_i tan(room_i) / mu_i (``"friction"``) over the cones room_i < phi_i (+inf if
    none: a separating wrench). -inf where y . w - sum z_i max_force_i - sum zeta_i . b_i fails
    (``strict``: > 0; else >= -1e-9 of its size) or a v_i leaves its half-space by more than
    1e-15 rad. ``caps`` (k,) and ``limits`` (k lists or None) as in the certificate."""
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


def certified_optimum(
    problem: ContactProblem,
    st: ScaledStance,
    scaling: Scaling,
    u,
    y_s,
    lam,
    zeta,
    opening: str,
    kernel: str,
    zero: bool = False,
) -> ForceDistribution | None:
    """An optimum found in scaled units as a certified result in the problem's units, or None
    where a check fails.

    Forces F_i = load R_i u_i must balance the load to 1e-10 of its scale, keep every limit to
    1e-10 of it and have a finite U(f) = s* (:func:`upper_bound_scalar`); the ``"kkt"``
    certificate's dual wrench y (:func:`wrench_in_problem_units` of ``y_s``), cone multipliers
    ``lam`` (k,) and row multipliers ``zeta`` (scaled, k x m) must give
    L(y, z, zeta) >= s* - 5e-8 max(1, s*) (:func:`lower_bound_scalar`, non-strict): the tests of
    :func:`forcedist.exact.verify_certificate`, tighter. ``zero``: forces along the normals,
    s* = 0 exactly, the ``"zero"`` certificate (``y_s``, ``lam``, ``zeta`` unused).
    ``extras["solver"] = "interior"``, ``extras["kernel"] = kernel``,
    ``extras["certified"] = True``.
    """
    load = scaling.load
    forces = []
    for i in range(st.k):
        n, e1, e2 = st.R[i]
        ui = u[i]
        forces.append([(n[a] * ui[0] + e1[a] * ui[1] + e2[a] * ui[2]) * load for a in range(3)])
    # equilibrium and limits in the problem's units (verify_certificate's tests, tighter)
    if not balances(problem, forces):
        return None
    F = np.array(forces)
    if problem.has_limits and problem.limit_violation(F) > 1e-10 * max(problem.load_scale, 1e-300):
        return None
    s_star = upper_bound_scalar(problem, forces, opening)
    if not math.isfinite(s_star):
        return None
    mu = problem.mu
    if zero:
        if s_star != 0.0:
            return None
        mu_star = intermediate_mu(mu, problem.priorities, 0.0, opening)
        extras = {"solver": "interior", "kernel": kernel, "certified": True}
        extras["certificate"] = {"kind": "zero", "upper": 0.0, "lower": 0.0}
        margins = margins_from_mu_star(mu, mu_star)
        return ForceDistribution(True, "exact", opening, 0.0, mu_star, F, margins, True, extras)
    y = wrench_in_problem_units(y_s, scaling)
    caps, limits = limit_multipliers_in_problem_units(problem, zeta, scaling)
    lower = lower_bound_scalar(problem, y, caps, limits, opening, strict=False)
    if not lower >= s_star - 5e-8 * max(1.0, s_star):
        return None
    return kkt_result(problem, F, y, lam, caps, limits, s_star, lower, opening, kernel)


def balances(problem: ContactProblem, forces) -> bool:
    """Whether ``forces`` (k lists of 3, problem frame and units) balance the load:
    sum_i F_i + F_O and sum_i r_i x F_i + M_O within 1e-10 of the load scale in every component
    (:func:`forcedist.exact.verify_certificate`'s test, tighter)."""
    pos = problem.positions.tolist()
    res = list(problem.wrench.tolist())
    for r, f in zip(pos, forces, strict=True):
        for a in range(3):
            res[a] += f[a]
        res[3] += r[1] * f[2] - r[2] * f[1]
        res[4] += r[2] * f[0] - r[0] * f[2]
        res[5] += r[0] * f[1] - r[1] * f[0]
    return not max(abs(a) for a in res) > 1e-10 * max(problem.load_scale, 1e-300)


def kkt_result(
    problem: ContactProblem,
    forces: np.ndarray,
    y,
    lam,
    caps,
    limits,
    s_star: float,
    lower: float,
    opening: str,
    kernel: str,
) -> ForceDistribution:
    """The optimal answer of checked ``forces`` (k, 3) with s* = U(f) = ``s_star`` and its
    ``"kkt"`` certificate (dual wrench y, cone multipliers ``lam``, cap and limit multipliers,
    ``upper`` = s*, ``lower`` = L(y, z, zeta)), all in the problem's units; mu*_i and margins
    from s* (:func:`forcedist.opening.intermediate_mu`). The caller has checked it:
    ``extras["certified"] = True``."""
    certificate = {
        "kind": "kkt",
        "dual_wrench": y,
        "cone_multipliers": lam,
        "cap_multipliers": caps,
        "limit_multipliers": limits,
        "upper": s_star,
        "lower": lower,
    }
    mu = problem.mu
    mu_star = intermediate_mu(mu, problem.priorities, s_star, opening)
    extras = {"solver": "interior", "kernel": kernel, "certificate": certificate}
    extras["certified"] = True  # the caller's closed-form checks
    margins = margins_from_mu_star(mu, mu_star)
    return ForceDistribution(True, "exact", opening, s_star, mu_star, forces, margins, True, extras)


def separating_result(problem: ContactProblem, y, caps, limits, opening: str, kernel: str):
    """The infeasible answer of a separating wrench y (problem units) with its cap and limit
    multipliers, which the caller has checked by the strict Farkas test (L = +inf,
    :func:`lower_bound_scalar`): ``extras["certified"] = True``."""
    extras: dict[str, Any] = {
        "solver": "interior",
        "kernel": kernel,
        "certificate": {
            "kind": "separating_wrench",
            "dual_wrench": y,
            "cap_multipliers": caps,
            "limit_multipliers": limits,
            "verified": True,
        },
        "certified": True,  # the caller's strict Farkas test
    }
    return ForceDistribution(
        False, "exact", opening, None, problem.mu.copy(), None, None, True, extras
    )


def upper_bound_scalar(problem: ContactProblem, forces, opening: str) -> float:
    """U(f) = max_i sigma_i(F_i) of :func:`forcedist.bounds.upper_bound` in plain floats
    (forces: k lists of 3, problem frame and units): theta_i = angle(F_i, n_i) (Eq. 13),
    sigma_i = min(P_i theta_i / phi_i, P_i) (``"angle"``) or min(P_i tan theta_i / mu_i, P_i)
    (``"friction"``); theta_i <= 1e-12 counts as 0, +inf where theta_i > phi_i (1 + 1e-9) +
    1e-12 (outside the real cone)."""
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
