"""Exact margin against slip for any k >= 2 contacts: conic bisection with certificates.

The problem (Section 4.1 with the cones opened exactly instead of on a grid)
-------------------------------------------------------------------------
With opening scale s >= 0 every cone i is opened to the intermediate half-angle (Eq. 15 with
saturation, :mod:`forcedist.opening`)::

    angle    opening:  phi*_i(s) = phi_i min(1, s / P_i)
    friction opening:  mu*_i(s)  = mu_i  min(1, s / P_i),   phi*_i = atan(mu*_i)

and s* is the smallest s for which forces F_i exist with ``sum F_i + F_O = 0``,
``sum r_i x F_i + M_O = 0`` and ``theta_i(F_i) <= phi*_i(s)`` (theta_i the angle between F_i and
n_i, Eq. 13). Equivalently, with the *opening demand* of a force::

    sigma_i(F) = P_i theta_i / phi_i            (angle)
    sigma_i(F) = P_i tan(theta_i) / mu_i        (friction)

s* = min over equilibrium forces inside the real cones (theta_i <= phi_i) of max_i sigma_i(F_i):
``theta_i <= phi_i min(1, s/P_i)``  <=>  ``theta_i <= phi_i`` and ``sigma_i <= s``. A cone with
sigma_i = P_i <= s* is saturated (margin 0, Eq. 24). A contact with mu_i = 0 (a cable, tether or
frictionless support) only admits F_i = lambda_i n_i, lambda_i >= 0, and takes no part in the
opening. A normal-force limit adds ``n_i . F_i <= max_force_i``, linear force limits (e.g. joint
torques) ``G_i F_i <= b_i``; both are linear rows of the conic subproblems.

For fixed s the feasible set is the intersection of an affine space with second-order cones, so
feasibility is monotone in s. s* is located by Newton's method on the largest uniform cone slack
t*(s) (an SOCP, continuous and non-decreasing in s, t*(s*) = 0), else by bisection over SOCP
feasibility problems (``min sum_i n_i . F_i`` over the feasible set, i.e. the least squeeze),
all solved by Clarabel.

Certificates (both are exact, closed-form checks, see :mod:`forcedist.bounds`)
-------------------------------------------------------------------------------------------
* An equilibrium solution f proves ``s* <= U(f) = max_i sigma_i(F_i)`` (if theta_i <= phi_i).
* A dual wrench y (6,), cap multipliers z_i >= 0 and limit multipliers zeta_i >= 0 (one per
  limit row) prove ``s* >= L(y, z, zeta)``: by the conic Farkas lemma, if
  ``v_i = A_i^T y + z_i n_i + G_i^T zeta_i`` lies in the dual cone K_i(s)^* of every
  (intermediate) cone and ``y . w > sum_i z_i max_force_i + sum_i zeta_i . b_i`` then no
  solution exists at s (any solution would give
  ``0 <= sum v_i . F_i = -y . w + sum z_i n_i . F_i + sum zeta_i . G_i F_i < 0``). Here
  ``A_i^T y = (y_F + r_i x ... )`` is the wrench y seen by contact i: ``A_i^T y = y_F - r_i x y_M``
  (``A_i = [I; [r_i]x]``), and ``K_i(s)^*`` is the cone of half-angle pi/2 - phi*_i(s) about n_i
  (the half-space n_i . v >= 0 for a ray). L(y, z) is the largest s for which all these hold.
  With s* < infinity the pair (f at s_hi, y at s_lo) brackets s* to the bisection tolerance; when
  the real cones admit no solution, y is a *separating wrench*: L(y, z) = +inf.

The bisection's certificates below s* are rays of infeasible feasibility problems, and its
least-squeeze forces may leave spared contacts at ~1e-8 of the load, which the projection onto
exact equilibrium turns: on near-degenerate stances (coplanar feet with one normal and a cable at
its largest tension) the bracket was up to 5e-3 wide. Where it is wider than
:data:`TIGHT_BRACKET`, conic solves just above and below the verdicts' crossing tighten it: the
largest uniform cone slack (forces strictly inside the cones) and the best Farkas certificate, a
solved SOCP (:func:`_dual_at`). The bisection itself runs only where a faster search does not
certify: Newton's method on the largest uniform cone slack t*(s) (continuous, non-decreasing,
t*(s*) = 0; its slope from the solve's dual by the envelope theorem) locates s* in ~8 solves
(:func:`_locate`).

Unbounded squeeze (the paper's remark under Eq. 20)
-------------------------------------------------
Opposing contacts admit internal forces of any size, and the infimum of s may only be approached
as they grow. Without force limits the problem is solved with an artificial normal-force cap
M = 1e3 x (load scale); if a cap is active, again with 1e6 x (load scale). If the caps are inactive
the optimum is attained (a KKT point of the capped problem with inactive caps is one of the
original problem and, the problem being quasi-convex, a global optimum): ``bounded = True``.
Otherwise the optimum lies at infinity: ``bounded = False``, ``opening_scale`` is the infimum
estimated from the two capped optima by the 1/M law s(M) = s_inf + c / M (exact for the two-wall
chimney), and the returned forces are the finite solution at the smaller cap; ``extras["squeeze"]``
states the cap and how far its opening scale lies above the infimum.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from forcedist.bounds import lower_bound, tangent_bases, upper_bound
from forcedist.errors import ForcedistError, ParameterError
from forcedist.opening import check_opening, intermediate_mu, margins_from_mu_star
from forcedist.problem import ContactProblem
from forcedist.result import ForceDistribution

__all__ = [
    "SolverFailureError",
    "forces_at",
    "reselect_within_limits",
    "solve_general",
]

log = logging.getLogger(__name__)

#: The conic subproblems tighten every limit row and normal-force cap by this (relative, scaled
#: units), so that their forces satisfy the real limits after the projection onto exact
#: equilibrium (whose corrections reach ~1e-9 of the load where a cable's tension is at its cap).
LIMIT_MARGIN = 1e-10

#: Artificial normal-force caps (multiples of the load scale) used to detect unbounded squeeze.
SQUEEZE_CAPS: tuple[float, float] = (1e3, 1e6)

#: :func:`_locate` stops at this width of the bracket of the slack's crossing (relative to
#: max(1, s)), or after :data:`MAX_LOCATE` conic solves.
LOCATE_WIDTH = 2e-8
MAX_LOCATE = 30

#: The total normal force the slack forces of :func:`_tighten` may use, as multiples of the
#: least squeeze at the same opening (tried in turn).
SLACK_SQUEEZE = (1.5, 4.0)

#: :func:`_dual_at` keeps every dual vector this far inside its dual cone (n_i . v_i exceeds
#: c_i |E_i^T v_i| by it, with sum_i n_i . v_i = 1), so that the solver's round-off cannot put
#: one outside (a Farkas certificate must hold exactly; it costs ~1e-9 of L).
DUAL_INSET = 1e-9

#: The bracket [L, U] of s* (relative to max(1, s*)) that :func:`_tighten` aims at (brackets
#: ~1e-7 wide; :func:`forcedist.exact.verify_certificate` accepts 1e-6 for a ``"bracket"``).
TIGHT_BRACKET = 2e-7


class SolverFailureError(ForcedistError, RuntimeError):
    """The conic solver failed on a subproblem (wraps the third-party status)."""


@dataclass(frozen=True)
class _Scaled:
    """The problem in well-conditioned units: positions (r - c) / L, forces / lam.

    A wrench w maps to w' = T w / lam with T = [[I, 0], [-[c]x / L, I / L]], a dual wrench y' back
    to y = T^T y' / lam, cap multipliers z' to z = z' / lam (limit multipliers likewise).
    ``limits``: per contact (G_i, b_i / lam) or None.
    """

    positions: np.ndarray
    normals: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    mu: np.ndarray
    priorities: np.ndarray
    caps: np.ndarray  # scaled, inf = none
    wrench: np.ndarray
    centre: np.ndarray
    length: float
    load: float
    limits: tuple = ()

    @classmethod
    def of(cls, problem: ContactProblem) -> _Scaled:
        positions = problem.positions
        centre = positions.mean(axis=0)
        length = float(np.max(np.linalg.norm(positions - centre, axis=1)))
        length = length if length > 0 else 1.0
        load = problem.load_scale
        load = load if load > 0 else 1.0
        F = problem.force
        M = problem.moment - np.cross(centre, F)
        wrench = np.concatenate([F / load, M / (load * length)])
        e1, e2 = tangent_bases(problem.normals)
        return cls(
            (positions - centre) / length,
            problem.normals,
            e1,
            e2,
            problem.mu,
            problem.priorities,
            problem.max_forces / load,
            wrench,
            centre,
            length,
            load,
            tuple(
                None if c.limit_matrix is None else (c.limit_matrix, c.limit_bounds / load)
                for c in problem.contacts
            ),
        )

    def limit_rows(self) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """(contact, G_i, b_i) of every contact with linear limits (scaled bounds)."""
        return [(i, lim[0], lim[1]) for i, lim in enumerate(self.limits) if lim is not None]

    def dual_to_original(self, y_scaled: np.ndarray) -> np.ndarray:
        c = self.centre
        L = self.length
        yF, yM = y_scaled[:3], y_scaled[3:]
        # T^T y' = (yF - [c]x^T yM / L, yM / L) ; [c]x^T yM = -c x yM
        return np.concatenate([yF + np.cross(c, yM) / L, yM / L]) / self.load


@dataclass(frozen=True)
class _Solve:
    status: str  # "feasible", "infeasible", "failed"
    forces: np.ndarray | None  # scaled units (k, 3)
    y: np.ndarray | None  # scaled dual wrench (6,) (infeasibility certificate or equality dual)
    z: np.ndarray | None  # scaled cap multipliers (k,)
    zeta: tuple | None = None  # scaled limit multipliers, per contact (m_i,) or None
    slack: float = math.nan  # the largest uniform cone slack t* (:func:`_slack_at` only)
    # d t* / d c_i: the first dual component of contact i's cone times its normal force
    # (the envelope theorem; :func:`_slack_at` only, 0 for rays)
    sensitivity: np.ndarray | None = None


def _clarabel():
    try:
        import clarabel
        import scipy.sparse as sparse
    except ImportError as e:  # pragma: no cover - declared dependencies
        raise SolverFailureError(f"the general path needs clarabel and scipy: {e}") from e
    return clarabel, sparse


def _settings(clarabel, tight: bool = True):
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = 200
    if tight:
        for name in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_infeas_abs", "tol_infeas_rel"):
            setattr(settings, name, 1e-11)
        settings.tol_ktratio = 1e-9
    return settings


def _solve_linear_socp(q: np.ndarray, rows: list, rhs: list, cones: list):
    """Clarabel's solution of min q.x s.t. rhs - A x in cones (A: the stacked ``rows``; no
    quadratic term), default settings; a Clarabel failure is a :class:`SolverFailureError`."""
    clarabel, sparse = _clarabel()
    n = q.shape[0]
    try:
        solver = clarabel.DefaultSolver(
            sparse.csc_matrix((n, n)),
            q,
            sparse.csc_matrix(np.vstack(rows)),
            np.concatenate(rhs),
            cones,
            _settings(clarabel),
        )
        return solver.solve()
    except Exception as e:  # clarabel raises plain exceptions on bad data
        raise SolverFailureError(f"clarabel failed: {e}") from e


def _slack_at(
    data: _Scaled,
    tan_open: np.ndarray,
    caps: np.ndarray,
    total: float | None = None,
    slack_on: np.ndarray | None = None,
) -> _Solve:
    """Verdict by the largest uniform cone slack t (always solvable): ``max t`` subject to
    equilibrium, ``(c_i n.F_i - t, e1.F_i, e2.F_i) in SOC``, ``n.F_i <= min(cap_i, 1e3)``,
    ``t <= 1`` and, with ``total``, ``sum_i n_i . F_i <= total`` (a larger squeeze buys more
    slack wherever the normals oppose: the bound keeps the forces near the least squeeze).
    ``slack_on`` (k,) bool: only these cones take the slack (the others: c_i n.F_i >= |E^T F_i|).
    Feasible when t* >= 0 (only the verdict and the forces are used)."""
    clarabel, _ = _clarabel()
    k = data.positions.shape[0]
    n = 3 * k + 1
    A_eq = np.zeros((6, n))
    for i in range(k):
        A_eq[:3, 3 * i : 3 * i + 3] = np.eye(3)
        r = data.positions[i]
        A_eq[3:, 3 * i : 3 * i + 3] = [[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]]
    rows, rhs = [A_eq], [-data.wrench]
    rays = [i for i in range(k) if tan_open[i] == 0.0]
    for i in rays:
        block = np.zeros((2, n))
        block[0, 3 * i : 3 * i + 3] = data.e1[i]
        block[1, 3 * i : 3 * i + 3] = data.e2[i]
        rows.append(block)
        rhs.append(np.zeros(2))
    cones = [clarabel.ZeroConeT(6 + 2 * len(rays))]
    nonneg = 0
    for i in range(k):
        block = np.zeros((2, n))
        block[0, 3 * i : 3 * i + 3] = data.normals[i]  # n.F <= cap
        block[1, 3 * i : 3 * i + 3] = -data.normals[i]  # n.F >= 0
        rows.append(block)
        rhs.append(np.array([min(caps[i], 1e3), 0.0]))
        nonneg += 2
    for i, G, b in data.limit_rows():  # G_i F_i <= b_i
        block = np.zeros((G.shape[0], n))
        block[:, 3 * i : 3 * i + 3] = G
        rows.append(block)
        rhs.append(b)
        nonneg += G.shape[0]
    block = np.zeros((1, n))
    block[0, -1] = 1.0  # t <= 1
    rows.append(block)
    rhs.append(np.ones(1))
    if total is not None:
        block = np.zeros((1, n))
        block[0, :-1] = data.normals.reshape(-1)  # sum_i n_i . F_i <= total
        rows.append(block)
        rhs.append(np.array([total]))
        nonneg += 1
    cones.append(clarabel.NonnegativeConeT(nonneg + 1))
    soc_rows = sum(r.shape[0] for r in rows)
    for i in range(k):
        if tan_open[i] == 0.0:
            continue
        block = np.zeros((3, n))
        block[0, 3 * i : 3 * i + 3] = -tan_open[i] * data.normals[i]
        block[0, -1] = 1.0 if slack_on is None or slack_on[i] else 0.0
        block[1, 3 * i : 3 * i + 3] = -data.e1[i]
        block[2, 3 * i : 3 * i + 3] = -data.e2[i]
        rows.append(block)
        rhs.append(np.zeros(3))
        cones.append(clarabel.SecondOrderConeT(3))
    q = np.zeros(n)
    q[-1] = -1.0
    solution = _solve_linear_socp(q, rows, rhs, cones)
    x = np.asarray(solution.x)
    if str(solution.status) not in ("Solved", "AlmostSolved") or not np.all(np.isfinite(x)):
        return _Solve("failed", None, None, None)
    t = float(x[-1])
    forces = x[:-1].reshape(k, 3)
    z = np.asarray(solution.z)
    sensitivity = np.zeros(k)
    row = soc_rows
    for i in range(k):
        if tan_open[i] == 0.0:
            continue
        sensitivity[i] = max(float(z[row]), 0.0) * float(forces[i] @ data.normals[i])
        row += 3
    if t >= 0.0:
        return _Solve("feasible", forces, None, None, slack=t, sensitivity=sensitivity)
    return _Solve("infeasible_uncertified", None, None, None, slack=t, sensitivity=sensitivity)


def _dual_at(data: _Scaled, tan_open: np.ndarray, caps: np.ndarray) -> _Solve:
    """The best Farkas certificate of infeasibility at intermediate friction coefficients
    ``tan_open`` (k,) (0 = a ray), with normal-force caps (scaled, inf = none): the SOCP

        max  y . w - sum_i z_i cap_i - sum_i zeta_i . b_i
        s.t. v_i = A_i^T y + z_i n_i + G_i^T zeta_i in K_i^* (c_i |E_i^T v_i| <= n_i . v_i - d;
             a ray: n_i . v_i >= d),  z, zeta >= 0,  sum_i n_i . v_i = 1

    (A_i^T y = y_F - r_i x y_M; d = :data:`DUAL_INSET`; the last row only bounds the
    homogeneous problem). An optimum with a positive value is a solved (not an asymptotic)
    infeasibility certificate: unlike the ray of an infeasible feasibility problem, it stays
    accurate as the opening approaches s* from below (the value tends to 0+). Status
    ``"infeasible"`` with (y, z, zeta) when the value is positive, ``"feasible"`` (no
    certificate at this opening: s* is not above it) otherwise, ``"failed"`` when the solver
    gives no answer."""
    clarabel, _ = _clarabel()
    k = data.positions.shape[0]
    capped = [i for i in range(k) if np.isfinite(caps[i])]
    limited = data.limit_rows()
    n = 6 + len(capped) + sum(G.shape[0] for _i, G, _b in limited)
    # V[i] (3, n): v_i as a linear map of x = (y, z of the capped contacts, zeta of the rows)
    V = np.zeros((k, 3, n))
    for i in range(k):
        r = data.positions[i]
        V[i, :, :3] = np.eye(3)
        V[i, :, 3:6] = -np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    col = 6
    for i in capped:
        V[i, :, col] = data.normals[i]
        col += 1
    bounds_of_rows = []
    for i, G, b in limited:
        V[i, :, col : col + G.shape[0]] = G.T
        bounds_of_rows.append(b)
        col += G.shape[0]
    q = np.concatenate([-data.wrench, caps[capped], *bounds_of_rows])
    normal_part = np.einsum("ij,ijn->in", data.normals, V)  # n_i . v_i, (k, n)
    rows = [normal_part.sum(axis=0)[None]]
    rhs = [np.ones(1)]
    cones = [clarabel.ZeroConeT(1)]
    rays = [i for i in range(k) if tan_open[i] == 0.0]
    nonneg = n - 6 + len(rays)
    if nonneg:
        block = np.zeros((n - 6, n))
        block[:, 6:] = -np.eye(n - 6)
        rows += [block, -normal_part[rays]]
        rhs += [np.zeros(n - 6), np.full(len(rays), -DUAL_INSET)]
        cones.append(clarabel.NonnegativeConeT(nonneg))
    for i in range(k):
        if tan_open[i] == 0.0:
            continue
        block = np.vstack(
            [normal_part[i], tan_open[i] * (data.e1[i] @ V[i]), tan_open[i] * (data.e2[i] @ V[i])]
        )
        rows.append(-block)
        rhs.append(np.array([-DUAL_INSET, 0.0, 0.0]))
        cones.append(clarabel.SecondOrderConeT(3))
    solution = _solve_linear_socp(q, rows, rhs, cones)
    x = np.asarray(solution.x)
    if str(solution.status) not in ("Solved", "AlmostSolved") or not np.all(np.isfinite(x)):
        return _Solve("failed", None, None, None)
    if not float(q @ x) < 0.0:
        return _Solve("feasible", None, None, None)
    z = np.zeros(k)
    z[capped] = np.maximum(x[6 : 6 + len(capped)], 0.0)
    zeta: list[np.ndarray | None] = [None] * k
    col = 6 + len(capped)
    for i, G, _b in limited:
        zeta[i] = np.maximum(x[col : col + G.shape[0]], 0.0)
        col += G.shape[0]
    return _Solve("infeasible", None, x[:6].copy(), z, tuple(zeta))


def _solve_at(data: _Scaled, tan_open: np.ndarray, caps: np.ndarray) -> _Solve:
    """Feasibility at intermediate friction coefficients ``tan_open`` (k,) (0 = a ray), with
    normal-force caps (scaled, inf = none): ``min sum n_i . F_i`` over the feasible set."""
    clarabel, sparse = _clarabel()
    k = data.positions.shape[0]
    n = 3 * k
    rows: list[np.ndarray] = []
    rhs: list[np.ndarray] = []
    cones = []
    # equilibrium: sum F_i = -F', sum r_i x F_i = -M'
    A_eq = np.zeros((6, n))
    for i in range(k):
        A_eq[:3, 3 * i : 3 * i + 3] = np.eye(3)
        r = data.positions[i]
        A_eq[3:, 3 * i : 3 * i + 3] = [[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]]
    rows.append(A_eq)
    rhs.append(-data.wrench)
    n_zero = 6
    rays = [i for i in range(k) if tan_open[i] == 0.0]
    for i in rays:  # tangential components vanish
        block = np.zeros((2, n))
        block[0, 3 * i : 3 * i + 3] = data.e1[i]
        block[1, 3 * i : 3 * i + 3] = data.e2[i]
        rows.append(block)
        rhs.append(np.zeros(2))
        n_zero += 2
    cones.append(clarabel.ZeroConeT(n_zero))
    n_nonneg = 0
    for i in rays:  # n . F >= 0  ->  slack = n . F = -(-n) . F
        block = np.zeros((1, n))
        block[0, 3 * i : 3 * i + 3] = -data.normals[i]
        rows.append(block)
        rhs.append(np.zeros(1))
        n_nonneg += 1
    capped = [i for i in range(k) if np.isfinite(caps[i])]
    for i in capped:  # cap - n . F >= 0
        block = np.zeros((1, n))
        block[0, 3 * i : 3 * i + 3] = data.normals[i]
        rows.append(block)
        rhs.append(np.array([caps[i]]))
        n_nonneg += 1
    limited = data.limit_rows()
    for i, G, b in limited:  # b_i - G_i F_i >= 0, slightly conservative (as the cones are)
        block = np.zeros((G.shape[0], n))
        block[:, 3 * i : 3 * i + 3] = G
        rows.append(block)
        rhs.append(b - LIMIT_MARGIN * (1.0 + np.abs(b)))
        n_nonneg += G.shape[0]
    if n_nonneg:
        cones.append(clarabel.NonnegativeConeT(n_nonneg))
    socs = [i for i in range(k) if tan_open[i] > 0.0]
    for i in socs:  # (c n.F, e1.F, e2.F) in SOC
        block = np.zeros((3, n))
        block[0, 3 * i : 3 * i + 3] = -tan_open[i] * data.normals[i]
        block[1, 3 * i : 3 * i + 3] = -data.e1[i]
        block[2, 3 * i : 3 * i + 3] = -data.e2[i]
        rows.append(block)
        rhs.append(np.zeros(3))
        cones.append(clarabel.SecondOrderConeT(3))
    A = sparse.csc_matrix(np.vstack(rows))
    b = np.concatenate(rhs)
    q = data.normals.reshape(-1).copy()
    P = sparse.csc_matrix((n, n))
    status = "NotRun"
    for tight in (True, False):  # default tolerances if the tight ones stall
        try:
            solver = clarabel.DefaultSolver(P, q, A, b, cones, _settings(clarabel, tight))
            solution = solver.solve()
        except Exception as e:  # clarabel raises plain exceptions on bad data
            raise SolverFailureError(f"clarabel failed: {e}") from e
        status = str(solution.status)
        if status in ("Solved", "AlmostSolved", "PrimalInfeasible", "AlmostPrimalInfeasible"):
            break
    z_all = np.asarray(solution.z)
    z_caps = np.zeros(k)
    offset = n_zero + len(rays)
    for j, i in enumerate(capped):
        z_caps[i] = z_all[offset + j]
    offset += len(capped)
    zeta: list[np.ndarray | None] = [None] * k
    for i, G, _b in limited:
        zeta[i] = z_all[offset : offset + G.shape[0]].copy()
        offset += G.shape[0]
    y = z_all[:6].copy()
    if status in ("Solved", "AlmostSolved"):
        return _Solve("feasible", np.asarray(solution.x).reshape(k, 3), y, z_caps, tuple(zeta))
    # an infeasibility certificate may be huge (Clarabel scales it freely): divide by its
    # largest entry first, so that the 2-norms below cannot overflow
    peak = max(
        float(np.max(np.abs(y))),
        float(np.max(np.abs(z_caps), initial=0.0)),
        *(float(np.max(np.abs(zi), initial=0.0)) for zi in zeta if zi is not None),
    )
    if peak > 0 and np.isfinite(peak):
        y, z_caps = y / peak, z_caps / peak
        zeta = [None if zi is None else zi / peak for zi in zeta]
    norm = float(np.linalg.norm(y)) + float(np.linalg.norm(z_caps))
    norm += sum(float(np.linalg.norm(zi)) for zi in zeta if zi is not None)
    if norm > 0 and np.isfinite(norm):
        y, z_caps = y / norm, z_caps / norm
        zeta = [None if zi is None else zi / norm for zi in zeta]
    zeta_t = tuple(None if zi is None else np.maximum(zi, 0.0) for zi in zeta)
    if status in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
        # certificate z: A^T z = 0, b^T z < 0, z in K*; with b = -w on the equilibrium rows the
        # dual wrench is y = z_eq and y . w' - sum z_cap cap' - sum zeta . b' = -b^T z > 0.
        return _Solve("infeasible", None, y, np.maximum(z_caps, 0.0), zeta_t)
    log.debug("clarabel status %s at tan_open=%s", status, tan_open)
    verdict = _slack_at(data, tan_open, caps)
    if verdict.status != "failed":
        return verdict
    x = np.asarray(solution.x)
    forces = x.reshape(k, 3) if x.size == n and np.all(np.isfinite(x)) else None
    return _Solve("failed", forces, y, np.maximum(z_caps, 0.0), zeta_t)


def _project_equilibrium(
    data: _Scaled, forces: np.ndarray, caps: np.ndarray | None = None
) -> np.ndarray:
    """The nearest forces (least squares) in exact equilibrium with the scaled wrench.

    A ray contact (mu_i = 0: cable, frictionless support) stays a ray: its force is first put
    on its normal (F_i = max(n_i . F_i, 0) n_i) and corrected along n_i only, so that the
    correction cannot give it a tangential part (which would put it outside its cone, U = inf).
    Limits the solver's forces meet with equality or exceed (normal-force caps ``caps`` and the
    linear rows, within 1e-9 of their bound) are kept: the correction c satisfies
    g . c = max(g . F - b, 0) on them, so a cable at its largest tension is not pushed past it.
    Where these rows and equilibrium cannot all hold, equilibrium alone.
    """
    k = forces.shape[0]
    A = np.zeros((6, 3 * k))
    for i in range(k):
        A[:3, 3 * i : 3 * i + 3] = np.eye(3)
        r = data.positions[i]
        A[3:, 3 * i : 3 * i + 3] = [[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]]
    # contacts the solver left (numerically) unloaded are set to exactly zero, so that the
    # correction cannot give them a random direction
    forces = np.array(forces, dtype=float)
    ray = data.mu == 0.0
    along = np.maximum(np.sum(forces * data.normals, axis=1), 0.0)
    forces[ray] = along[ray, None] * data.normals[ray]
    tiny = np.linalg.norm(forces, axis=1) <= 1e-8
    forces[tiny] = 0.0
    # the free directions of the correction: three per loaded friction contact, n_i per ray
    basis = np.zeros((3 * k, 3 * k))
    for i in range(k):
        basis[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = (
            np.outer(data.normals[i], data.normals[i]) if ray[i] else np.eye(3)
        )
    columns = np.repeat(~tiny, 3)
    f = forces.reshape(-1)
    residual = A @ f + data.wrench
    # the limit rows at or past their bound: (row over all 3k components, required g . c)
    held: list[tuple[np.ndarray, float]] = []
    limits = [
        (i, data.normals[i][None], np.array([c]))
        for i, c in enumerate(data.caps if caps is None else caps)
        if np.isfinite(c)
    ]
    for i, G, b in limits + data.limit_rows():
        if tiny[i]:
            continue
        value = G @ forces[i]
        for j in np.nonzero(value >= b - 1e-9 * (1.0 + np.abs(b)))[0]:
            row = np.zeros(3 * k)
            row[3 * i : 3 * i + 3] = G[j]
            held.append((row, max(float(value[j] - b[j]), 0.0)))
    Bc = basis[np.ix_(columns, columns)]
    correction = np.zeros_like(f)
    if held:
        H = np.array([h[0] for h in held])[:, columns] @ Bc
        M = np.vstack([A[:, columns] @ Bc, H])
        rhs = np.concatenate([residual, [h[1] for h in held]])
        x = np.linalg.lstsq(M, rhs, rcond=None)[0]
        correction[columns] = Bc @ x
        if np.max(np.abs(A @ (f - correction) + data.wrench)) <= 1e-12 * (
            1.0 + np.max(np.abs(data.wrench))
        ):
            return (f - correction).reshape(k, 3)
    correction[columns] = Bc @ np.linalg.lstsq(A[:, columns] @ Bc, residual, rcond=None)[0]
    return (f - correction).reshape(k, 3)


# -- the driver ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Bisection:
    feasible: bool
    upper: float  # U(f) of the best solution (inf if infeasible)
    lower: float  # certified lower bound (L(y)), may be -inf when nothing certified
    lower_tested: float  # largest s the solver called infeasible
    forces: np.ndarray | None  # scaled
    y: np.ndarray | None  # scaled dual wrench of the best lower bound
    z: np.ndarray | None
    solves: int
    zeta: tuple | None = None  # scaled limit multipliers of the best lower bound
    upper_tested: float = math.inf  # smallest s the solver called feasible


def _bisect(
    problem: ContactProblem,
    data: _Scaled,
    caps: np.ndarray,
    opening: str,
    tol: float,
    quick: bool = False,
) -> _Bisection:
    """s* by bisection over the verdicts of :func:`_solve_at` (``quick``: first by
    :func:`_locate`, which returns a certified bracket in ~10 solves where it can)."""
    mu = data.mu
    priorities = data.priorities
    friction = mu > 0
    s_max = float(np.max(priorities[friction])) if np.any(friction) else 0.0
    scaled_problem = _scaled_problem(problem, data, caps)
    solves = 0

    def tan_open(s: float) -> np.ndarray:
        # slightly conservative cones, so that solutions the solver accepts lie inside the
        # exact cones after projection (the verdict moves by O(1e-9) in s)
        return intermediate_mu(mu, priorities, s, opening) * (1.0 - 1e-8)

    def feasible_upper(forces: np.ndarray) -> tuple[np.ndarray, float]:
        f = _project_equilibrium(data, forces, caps)
        return f, upper_bound(scaled_problem, f, opening)

    # s = 0: every cone a ray (an LP)
    result = _solve_at(data, np.zeros_like(mu), caps)
    solves += 1
    if result.status == "feasible":
        # s* = 0: forces along the normals. Projected as rays (corrections along n_i only),
        # so that U(f) = 0 exactly and not the ~1e-10 of tangential round-off (which left the
        # answer without a certificate); the plain projection where that leaves a cone
        f = _project_equilibrium(
            dataclasses.replace(data, mu=np.zeros_like(mu)), result.forces, caps
        )
        if upper_bound(scaled_problem, f, opening) != 0.0:
            f, _ = feasible_upper(result.forces)
        return _Bisection(True, 0.0, 0.0, 0.0, f, None, None, solves)
    best: _Solve | None = None
    lower = -math.inf

    def bound(res: _Solve) -> float:
        return lower_bound(scaled_problem, res.y, res.z, opening, limit_multipliers=res.zeta)

    lower_tested = 0.0
    if result.status == "infeasible":
        lower = max(lower, bound(result))
        best = result
    if s_max == 0.0:  # only rays: the LP decided
        return _Bisection(False, math.inf, lower, 0.0, None, *_yz(best), solves, _zeta(best))
    result = _solve_at(data, tan_open(s_max), caps)
    solves += 1
    if result.status != "feasible":
        if result.status == "infeasible":
            lb = bound(result)
            if lb > lower:
                lower, best = lb, result
        return _Bisection(False, math.inf, lower, s_max, None, *_yz(best), solves, _zeta(best))
    f_best, upper = feasible_upper(result.forces)
    upper = min(upper, s_max) if math.isfinite(upper) else s_max
    if quick:
        found, used = _locate(problem, data, caps, opening, upper, f_best)
        solves += used
        if found is not None:
            return dataclasses.replace(found, solves=solves)
    lo = 0.0
    hi = upper
    best_u = upper
    while hi - lo > tol and solves < 120:
        s = 0.5 * (lo + hi)
        result = _solve_at(data, tan_open(s), caps)
        solves += 1
        if result.status == "feasible":
            f, u = feasible_upper(result.forces)
            if u < best_u:
                f_best, best_u = f, u
            hi = min(s, u)  # trust the verdict; U(f) may exceed s by the solver tolerance
            if not math.isfinite(u):
                log.debug("solution at s=%g leaves a real cone after projection", s)
        elif result.status == "infeasible_uncertified":
            lo = s
            lower_tested = s
        elif result.status == "infeasible":
            lo = s
            lower_tested = s
            lb = bound(result)
            if lb > lower:
                lower, best = lb, result
            if lo < lb < hi:
                lo = lb
        else:  # no verdict: use whatever rigorous bound the iterate gives, else stop
            moved = False
            if result.forces is not None:
                f, u = feasible_upper(result.forces)
                if u < hi:
                    hi, moved = u, True
                    if u < best_u:
                        f_best, best_u = f, u
            if result.y is not None:
                lb = bound(result)
                if lb > lower:
                    lower, best = lb, result
                if lo < lb < hi:
                    lo, moved = lb, True
            if not moved:
                break
    upper = upper_bound(scaled_problem, f_best, opening)
    return _Bisection(True, upper, lower, lower_tested, f_best, *_yz(best), solves, _zeta(best), hi)


def _locate(
    problem: ContactProblem,
    data: _Scaled,
    caps: np.ndarray,
    opening: str,
    upper: float,
    forces: np.ndarray,
) -> tuple[_Bisection | None, int]:
    """s* located by Newton's method (its slope by the envelope theorem from the solve's
    dual; a bisection step where Newton leaves the bracket or |t*| did not halve over two
    steps; a probe just past the root where Newton lands within half the target width) on
    the largest uniform cone slack t*(s) of :func:`_slack_at` (non-decreasing in s,
    t*(s*) = 0) between a small s with t* < 0 and
    ``upper`` (U(f) of ``forces``, a solution at the real cones), until the crossing is
    bracketed to :data:`LOCATE_WIDTH` x max(1, s), then certified by :func:`_tighten`:
    about 10-15 conic solves instead of the bisection's ~40. Returns (the run, the solves
    used); the run is None where the located bracket does not certify within
    2 x :data:`TIGHT_BRACKET` (a solver failure, a slack without a clean crossing): the
    bisection then decides."""
    solves = 0

    def slack(s: float) -> _Solve:
        nonlocal solves
        solves += 1
        # the exact cones (the bisection's verdicts narrow them by 1e-8, which moves the
        # crossing by up to ~4e-7 where saturated cones are active): the forces of a slack
        # t* > 0 lie inside them anyway
        return _slack_at(data, intermediate_mu(data.mu, data.priorities, s, opening), caps)

    b = upper
    at_b = slack(b)
    if at_b.status == "failed" or not at_b.slack >= 0.0:
        return None, solves
    # the lower end: at s = 0 every cone is a ray and t* is not defined (the LP said "no");
    # 1 % of the upper end, lowered while the slack is still >= 0 there (a small s*)
    a = 0.01 * b
    for _ in range(3):
        at_a = slack(a)
        if at_a.status == "failed":
            return None, solves
        if at_a.slack < 0.0:
            break
        b, at_b = a, at_a
        a *= 0.01
    else:
        return None, solves
    last = at_a if -at_a.slack < at_b.slack else at_b
    last_s = a if last is at_a else b
    residuals = [math.inf, math.inf]  # |t*| of the solves Newton started from
    while b - a > LOCATE_WIDTH * max(1.0, b) and solves < MAX_LOCATE:
        # Newton on t*(s) = 0 from the last solve, d t*/ds = sum_i (d t*/d c_i) c_i'(s)
        # (the envelope theorem); a bisection step where it leaves the bracket or |t*| did
        # not halve over the last two steps
        slope = float(last.sensitivity @ _tan_derivative(data, last_s, opening))
        s = last_s - last.slack / slope if slope > 0.0 else math.nan
        probe = 0.5 * LOCATE_WIDTH * max(1.0, b)
        if math.isfinite(s) and b - probe <= s < b:
            s = b - probe  # the root just below b: one solve closes the bracket
        elif math.isfinite(s) and a < s <= a + probe:
            s = a + probe
        if not a < s < b or abs(last.slack) > 0.5 * residuals[-2]:
            s = 0.5 * (a + b)
        residuals.append(abs(last.slack))
        got = slack(s)
        if got.status == "failed":
            return None, solves
        if got.slack >= 0.0:
            b = s
        else:
            a = s
        last, last_s = got, s
    if b - a > LOCATE_WIDTH * max(1.0, b):
        return None, solves
    run = _Bisection(True, upper, -math.inf, a, forces, None, None, 0, None, b)
    run = _tighten(problem, data, caps, opening, run)
    solves += run.solves
    if not run.upper - run.lower <= 2.0 * TIGHT_BRACKET * max(1.0, run.upper):
        return None, solves
    return run, solves


def _tan_derivative(data: _Scaled, s: float, opening: str) -> np.ndarray:
    """d c_i / d s of the intermediate friction coefficients c_i(s) (Eq. 15 with saturation):
    ``(1 + c_i^2) phi_i / P_i`` (angle) or ``mu_i / P_i`` (friction) below P_i, else 0."""
    mu, P = data.mu, data.priorities
    below = s < P
    if opening == "angle":
        c = intermediate_mu(mu, P, s, opening)
        d = (1.0 + c * c) * np.arctan(mu) / P
    else:
        d = mu / P
    return np.where(below & (mu > 0), d, 0.0)


def _tighten(
    problem: ContactProblem, data: _Scaled, caps: np.ndarray, opening: str, run: _Bisection
) -> _Bisection:
    """The bracket [L(y), U(f)] of a run narrowed to about :data:`TIGHT_BRACKET` where it is
    wider, by conic solves on each side of the verdicts' crossing s_v (``run.upper_tested``,
    the smallest opening found feasible), at s_v + j eps (j = 0, 1, 2, 4) and s_v - j eps
    (j = 1, 2, 4) until one succeeds (eps = :data:`TIGHT_BRACKET` / 4 x max(1, s_v)):

    * above: the least squeeze S there (:func:`_solve_at`), then the largest uniform cone
      slack with the total normal force at most c S (:func:`_slack_at`, c in
      :data:`SLACK_SQUEEZE`; more squeeze buys more slack wherever the normals oppose, and
      near s* a thin optimal set may need more than the least), first on the cones the least
      squeeze loads only (the others may stay unloaded, as the KKT polish of
      :func:`forcedist.polish.solve_general_polished` needs to see them: it certified 4-6 of
      the 19 stored stances from these forces, 2 from slack on every cone): forces strictly
      inside, so that U(f) <= s_v + j eps survives the projection onto exact equilibrium
      (least-squeeze forces leave the contacts that a non-unique optimum can spare at
      1e-10 .. 1e-7 of the load, whose directions the projection then turns: U(f) up to
      7e-6 above s* on the stances of tests/problem_files/tethered_undecided.jsonl);
    * below: the best Farkas certificate (:func:`_dual_at`): L(y) >= s_v - j eps (the
      certificates of the bisection are rays of infeasible problems, ~1e-3 loose at openings
      just below s* on near-degenerate stances: coplanar feet with one normal and a cable at
      its largest tension).

    The better of old and new bounds is kept."""
    friction = data.mu > 0
    s_max = float(np.max(data.priorities[friction])) if np.any(friction) else 0.0
    centre = run.upper_tested if math.isfinite(run.upper_tested) else run.upper
    unit = max(1.0, centre)
    if (
        not (run.feasible and math.isfinite(centre))
        or run.upper - run.lower <= TIGHT_BRACKET * unit
    ):
        return run
    scaled_problem = _scaled_problem(problem, data, caps)
    eps = 0.25 * TIGHT_BRACKET * unit
    upper, forces = run.upper, run.forces
    lower, y, z, zeta = run.lower, run.y, run.z, run.zeta
    solves = run.solves
    for step in (0.0, 1.0, 2.0, 4.0):
        s_hi = min(centre + step * eps, s_max)
        if s_hi >= upper:
            break
        tan_hi = intermediate_mu(data.mu, data.priorities, s_hi, opening)
        least = _solve_at(data, tan_hi, caps)
        solves += 1
        if least.status != "feasible":
            continue
        normal = np.sum(least.forces * data.normals, axis=1)
        least_squeeze = float(np.sum(normal))
        # the slack on the cones the least squeeze loads: the others may stay unloaded, as a
        # KKT polish from these forces (forcedist.polish) needs to see them
        loaded = normal > 1e-6 * max(float(np.max(normal)), 1e-300)
        for factor, on in ((SLACK_SQUEEZE[0], loaded), *((c, None) for c in SLACK_SQUEEZE)):
            verdict = _slack_at(data, tan_hi, caps, factor * least_squeeze + 1e-9, on)
            solves += 1
            if verdict.status != "feasible":
                continue
            f = _project_equilibrium(data, verdict.forces, caps)
            u = upper_bound(scaled_problem, f, opening)
            if u < upper and problem.limit_violation(f * data.load) <= 1e-10 * data.load:
                upper, forces = u, f
            if upper <= s_hi + 0.5 * eps:
                break
        if upper <= s_hi + 0.5 * eps:
            break  # else the slack was too small to survive the projection: open further
    for step in (1.0, 2.0, 4.0):
        s_lo = centre - step * eps
        if s_lo <= lower or s_lo <= 0.0:
            break
        tan_lo = intermediate_mu(data.mu, data.priorities, s_lo, opening) * (1.0 + 1e-9)
        cert = _dual_at(data, tan_lo, caps)
        solves += 1
        if cert.status == "infeasible":
            lb = lower_bound(scaled_problem, cert.y, cert.z, opening, limit_multipliers=cert.zeta)
            if lb > lower:
                lower, y, z, zeta = lb, cert.y, cert.z, cert.zeta
            break
    if solves > run.solves:
        log.debug(
            "general: bracket [%.12g, %.12g] tightened to [%.12g, %.12g] by %d solves",
            run.lower,
            run.upper,
            lower,
            upper,
            solves - run.solves,
        )
    return _Bisection(
        True, upper, lower, run.lower_tested, forces, y, z, solves, zeta, run.upper_tested
    )


def _yz(res: _Solve | None) -> tuple[np.ndarray | None, np.ndarray | None]:
    return (None, None) if res is None else (res.y, res.z)


def _zeta(res: _Solve | None) -> tuple | None:
    return None if res is None else res.zeta


def _scaled_problem(problem: ContactProblem, data: _Scaled, caps: np.ndarray) -> ContactProblem:
    contacts = []
    from forcedist.problem import Contact

    for i, c in enumerate(problem.contacts):
        cap = caps[i]
        limit = data.limits[i] if data.limits else None
        contacts.append(
            Contact(
                data.positions[i],
                c.normal,
                c.mu,
                c.priority,
                None if not np.isfinite(cap) else cap,
                c.name,
                None if limit is None else limit[0],
                None if limit is None else limit[1],
            )
        )
    return ContactProblem(tuple(contacts), data.wrench[:3], data.wrench[3:])


def solve_general(
    problem: ContactProblem,
    opening: str = "angle",
    tol: float = 1e-11,
    detect_squeeze: bool = True,
) -> ForceDistribution:
    """Exact s* for any k >= 2 contacts by SOCP feasibility (Clarabel): the largest uniform
    cone slack located by Newton's method and the bracket certified by a slack solution above and
    the best Farkas certificate below (:func:`_locate`, ~15 conic solves, brackets ~1e-7 wide),
    else bisection over the verdicts (~40 solves) and the same tightening.

    Args:
        problem: the contacts (mu = 0 for cables; ``max_force`` and linear force limits
            honoured) and the load.
        opening: ``"angle"`` (Eq. 15) or ``"friction"``.
        tol: the bisection (where it runs) stops when the verdicts bracket s* narrower than
            ``tol * max(1, max P_i)``.
        detect_squeeze: use artificial force caps to detect an optimum at infinity (see module).

    Returns:
        :class:`ForceDistribution` with ``method="exact"``, ``opening_scale = U(f)`` of the
        returned forces, and ``extras["certificate"]``: ``{"kind": "bracket", "upper", "lower",
        "dual_wrench", "cap_multipliers", "limit_multipliers"}`` (feasible) or
        ``{"kind": "separating_wrench", "dual_wrench", "cap_multipliers", "limit_multipliers"}``
        (infeasible), in the problem's units and frame (``limit_multipliers``: per contact the
        multipliers zeta_i >= 0 of its limit rows, None without limits).
    """
    opening = check_opening(opening)
    if tol <= 0:
        raise ParameterError(f"tol must be > 0, got {tol}")
    data = _Scaled.of(problem)
    tol_s = tol * max(1.0, float(np.max(problem.priorities)))
    user_caps = data.caps
    squeeze: dict[str, Any] | None = None
    bounded = True
    run = first = _bisect(problem, data, user_caps, opening, tol_s, quick=True)
    solves = run.solves
    if detect_squeeze and run.feasible and not _caps_free(data, run.forces, SQUEEZE_CAPS[0]):
        # the least-squeeze solution is large: compare with capped problems (artificial
        # caps on top of the user's limits)
        capped1 = _bisect(problem, data, np.minimum(user_caps, SQUEEZE_CAPS[0]), opening, tol_s)
        capped2 = _bisect(problem, data, np.minimum(user_caps, SQUEEZE_CAPS[1]), opening, tol_s)
        solves += capped1.solves + capped2.solves
        s1, s2 = capped1.upper, capped2.upper
        if capped2.feasible and _caps_free(data, capped2.forces, SQUEEZE_CAPS[1], slack=0.5):
            run = capped2  # attained, just with large forces
        elif capped1.feasible and capped2.feasible:
            ratio = SQUEEZE_CAPS[1] / SQUEEZE_CAPS[0]
            s_inf = max(
                s2 - (s1 - s2) / (ratio - 1.0),
                0.0,
                run.lower if math.isfinite(run.lower) else 0.0,
            )
            s_inf = min(s_inf, s2)
            bounded = False
            squeeze = {
                "force_cap": SQUEEZE_CAPS[0] * data.load,
                "opening_scale_at_cap": s1,
                "gap_to_infimum": s1 - s_inf,
                "opening_scale_at_cap_1e6": s2,
            }
            run = _Bisection(
                True,
                s_inf,
                run.lower,
                run.lower_tested,
                capped1.forces,
                run.y,
                run.z,
                solves,
                run.zeta,
            )
    if bounded and run.feasible and not math.isnan(run.upper) and run is first:
        run = _tighten(problem, data, user_caps, opening, run)
        solves += run.solves - first.solves
    return _result(problem, data, run, opening, bounded, squeeze, solves)


def forces_at(problem: ContactProblem, s: float, opening: str = "angle") -> np.ndarray | None:
    """Forces (k, 3) in exact equilibrium inside every cone opened to scale ``s`` and inside
    every limit (``max_force``, linear limits), of least squeeze (``min sum_i n_i . F_i``, one
    conic solve), or None when the solver finds none. Problem units and frame; the forces may
    leave a cone or limit by round-off (~1e-10 of the load): check them."""
    opening = check_opening(opening)
    data = _Scaled.of(problem)
    tan_open = intermediate_mu(data.mu, data.priorities, float(s), opening)
    result = _solve_at(data, tan_open, data.caps)
    if result.status != "feasible" or result.forces is None:
        return None
    forces = _project_equilibrium(data, result.forces) * data.load
    return forces if np.all(np.isfinite(forces)) else None


def reselect_within_limits(
    problem: ContactProblem, s_free: float, opening: str = "angle"
) -> tuple[np.ndarray, float] | None:
    """Optimal forces inside the limits when the relaxation's optimum s*_free (without
    ``max_force`` and linear limits) is not unique: the least-squeeze forces of
    :func:`forces_at` at s*_free (+1e-8 relative), accepted when they satisfy every limit (to
    1e-9 of the load scale) and U(f) <= s*_free + 5e-8 max(1, s*_free). Returns (forces, U(f))
    or None (the limits bind: s* > s*_free)."""
    reach = 0.0 if s_free == 0.0 else s_free + 1e-8 * max(1.0, s_free)
    forces = forces_at(problem, reach, opening)
    if forces is None or problem.limit_violation(forces) > 1e-9 * problem.load_scale:
        return None
    upper = upper_bound(problem, forces, opening)
    if not upper <= s_free + 5e-8 * max(1.0, s_free):
        return None
    return forces, upper


def _caps_free(data: _Scaled, forces: np.ndarray | None, cap: float, slack: float = 0.1) -> bool:
    if forces is None:
        return True
    normal = np.sum(forces * data.normals, axis=1)
    return bool(np.all(normal < slack * cap))


def _result(
    problem: ContactProblem,
    data: _Scaled,
    run: _Bisection,
    opening: str,
    bounded: bool,
    squeeze: dict[str, Any] | None,
    solves: int,
) -> ForceDistribution:
    mu = problem.mu
    extras: dict[str, Any] = {"solver": "general", "conic_solves": solves}
    if run.y is not None:
        y = data.dual_to_original(run.y)
        z = (run.z if run.z is not None else np.zeros(len(mu))) / data.load
        zeta = (
            None
            if run.zeta is None
            else [None if zi is None else zi / data.load for zi in run.zeta]
        )
    else:
        y, z, zeta = None, None, None
    zeta_json = None if zeta is None else [None if zi is None else zi.tolist() for zi in zeta]
    if not run.feasible:
        lb = (
            lower_bound(problem, y, z, opening, limit_multipliers=zeta)
            if y is not None
            else -math.inf
        )
        extras["certificate"] = {
            "kind": "separating_wrench",
            "dual_wrench": None if y is None else y.tolist(),
            "cap_multipliers": None if z is None else z.tolist(),
            "limit_multipliers": zeta_json,
            "verified": bool(lb == math.inf),
        }
        return ForceDistribution(False, "exact", opening, None, mu.copy(), None, None, True, extras)
    forces = run.forces * data.load
    s_star = float(run.upper)
    if bounded:
        s_star = upper_bound(problem, forces, opening)
    mu_star = intermediate_mu(mu, problem.priorities, s_star, opening)
    margins = margins_from_mu_star(mu, mu_star)
    lb = (
        lower_bound(problem, y, z, opening, limit_multipliers=zeta)
        if y is not None
        else (0.0 if s_star == 0 else -math.inf)
    )
    extras["certificate"] = {
        "kind": "bracket",
        "upper": upper_bound(problem, forces, opening),
        "lower": lb if math.isfinite(lb) else (0.0 if s_star == 0.0 else None),
        "dual_wrench": None if y is None else y.tolist(),
        "cap_multipliers": None if z is None else z.tolist(),
        "limit_multipliers": zeta_json,
    }
    if squeeze is not None:
        extras["squeeze"] = squeeze
    return ForceDistribution(
        True, "exact", opening, s_star, mu_star, forces, margins, bounded, extras
    )
