"""The closed-form certificates of an opening scale s: upper bounds from forces, lower bounds
from dual wrenches (the conic Farkas lemma), for one problem and vectorised over stances.

With the opening of cone i at scale s (Eq. 15 with saturation, :mod:`forcedist.opening`) and the
opening demand of a force, sigma_i(F) = P_i theta_i / phi_i (angle) or P_i tan(theta_i) / mu_i
(friction), theta_i the angle of F from n_i (Eq. 13):

* forces f in equilibrium prove ``s* <= U(f) = max_i sigma_i(F_i)`` (+inf if a force leaves
  its real cone; a cable, mu_i = 0, only admits forces along n_i): :func:`upper_bound`;
* a dual wrench y (6,), cap multipliers z_i >= 0 and limit multipliers zeta_i >= 0 (one per row
  of G_i F_i <= b_i) prove ``s* >= L(y, z, zeta)``: if ``v_i = A_i^T y + z_i n_i + G_i^T zeta_i``
  lies in the dual cone K_i(s)^* of every cone (half-angle pi/2 - phi*_i(s) about n_i; the
  half-space n_i . v >= 0 for a ray) and ``y . w > sum_i z_i max_force_i + sum_i zeta_i . b_i``,
  no solution exists at s (any solution would give
  ``0 <= sum v_i . F_i = -y . w + sum z_i n_i . F_i + sum zeta_i . G_i F_i < 0``), with
  ``A_i^T y = y_F + y_M x r_i`` (``A_i = [I; [r_i]x]``): :func:`lower_bound`; L = +inf is a
  separating wrench (no solution in the real cones). ``strict=False`` accepts y . w = 0 (the
  KKT multiplier at an optimum).
"""

from __future__ import annotations

import math

import numpy as np

from forcedist.problem import ContactProblem

__all__ = [
    "cone_angles",
    "dual_wrench_per_contact",
    "farkas_limits",
    "lower_bound",
    "opening_demands",
    "tangent_bases",
    "upper_bound",
]


def tangent_bases(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangent vectors (e1, e2) per unit normal, shape (..., 3) each, e1 x e2 = n."""
    normals = np.asarray(normals, dtype=float)
    helper = np.zeros_like(normals)
    axis = np.argmin(np.abs(normals), axis=-1)
    np.put_along_axis(helper, axis[..., None], 1.0, axis=-1)
    e1 = np.cross(normals, helper)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(normals, e1)
    return e1, e2


def cone_angles(normals, forces) -> np.ndarray:
    """theta_i = angle between F_i and n_i (Eq. 13), radians, shape (..., k); 0 for F_i = 0."""
    normals = np.asarray(normals, dtype=float)
    forces = np.asarray(forces, dtype=float)
    normal = np.sum(forces * normals, axis=-1)
    tangential = np.linalg.norm(forces - normal[..., None] * normals, axis=-1)
    return np.arctan2(tangential, normal)


def opening_demands(theta, mu, priorities, opening: str = "angle") -> np.ndarray:
    """sigma_i: the smallest opening scale whose cone i contains a force at angle theta_i.

    ``P_i theta_i / phi_i`` (angle) or ``P_i tan(theta_i) / mu_i`` (friction); +inf when
    theta_i > phi_i (outside the real cone) and, for mu_i = 0, 0 when theta_i = 0 else +inf.
    Angles within 1e-12 rad of the real cone count as inside (round-off).
    """
    theta = np.asarray(theta, dtype=float)
    mu = np.asarray(mu, dtype=float)
    priorities = np.asarray(priorities, dtype=float)
    phi = np.arctan(mu)
    with np.errstate(divide="ignore", invalid="ignore"):
        if opening == "angle":
            sigma = priorities * theta / phi
        else:
            sigma = priorities * np.tan(np.minimum(theta, np.pi / 2)) / mu
    tol = 1e-12
    # round-off: angles within 1e-9 (relative) of the real cone count as on it
    inside = theta <= phi * (1.0 + 1e-9) + tol
    sigma = np.where(inside, np.minimum(sigma, np.where(phi > 0, priorities, 0.0)), np.inf)
    sigma = np.where((phi == 0) & (theta <= tol), 0.0, sigma)
    return np.where(theta <= tol, 0.0, sigma)


def upper_bound(problem: ContactProblem, forces, opening: str = "angle") -> float:
    """U(f) = max_i sigma_i(F_i): s* <= U(f) for forces f in equilibrium (+inf if f leaves a
    real cone). The equilibrium itself is not checked here (see ``problem.residual``)."""
    theta = cone_angles(problem.normals, np.asarray(forces, dtype=float).reshape(-1, 3))
    sigma = opening_demands(theta, problem.mu, problem.priorities, opening)
    return float(np.max(sigma)) if sigma.size else 0.0


def dual_wrench_per_contact(positions, y) -> np.ndarray:
    """A_i^T y = y_F + y_M x r_i for every contact (A_i = [I; [r_i]x]), shape (..., k, 3)."""
    positions = np.asarray(positions, dtype=float)
    y = np.asarray(y, dtype=float)
    yF = y[..., None, :3]
    yM = y[..., None, 3:]
    return yF + np.cross(yM, positions)


def lower_bound(
    problem: ContactProblem,
    y,
    cap_multipliers=None,
    opening: str = "angle",
    strict: bool = True,
    limit_multipliers=None,
) -> float:
    """L(y, z, zeta): the largest s such that (y, z, zeta) proves infeasibility at every s' < s.

    Conditions (Farkas, see the module docstring): ``v_i = A_i^T y + z_i n_i + G_i^T zeta_i``
    in the dual cone K_i(s')^* (half-angle pi/2 - phi*_i(s') about n_i; the half-space
    n_i . v >= 0 for mu_i = 0), z_i >= 0 (the ``max_force`` row), zeta_i >= 0 (the rows of the
    contact's linear limits G_i F_i <= b_i, ``limit_multipliers``: one list of m_i values per
    contact, None for a contact without limits) and
    ``y . w - sum z_i max_force_i - sum zeta_i . b_i > 0``. Returns -inf when y certifies
    nothing, +inf when it certifies infeasibility of the real cones (a separating wrench).

    ``strict=False`` accepts ``y . w = 0`` (to round-off): the KKT multiplier at an optimum has
    y . w = 0 and L(y) = s*; it then proves s* >= L(y) unless some solution leaves every contact
    with v_i != 0 unloaded (F_i = 0), see :func:`forcedist.exact.verify_certificate`.
    """
    y = np.asarray(y, dtype=float)
    k = problem.num_contacts
    z = np.zeros(k) if cap_multipliers is None else np.asarray(cap_multipliers, dtype=float)
    if np.any(z < 0):
        return -math.inf
    caps = problem.max_forces
    if z.shape != (k,) or np.any((z > 0) & ~np.isfinite(caps)):
        return -math.inf
    limit_push, limit_work = _limit_terms(problem, limit_multipliers)
    if limit_push is None:
        return -math.inf
    margin = float(
        y @ problem.wrench
        - np.sum(np.where(z > 0, z * np.where(np.isfinite(caps), caps, 0), 0))
        - limit_work
    )
    if strict and not margin > 0.0:
        return -math.inf
    size = float(np.linalg.norm(y) * np.linalg.norm(problem.wrench))
    size += float(np.sum(np.where(z > 0, z * np.where(np.isfinite(caps), caps, 0), 0)))
    size += _limit_size(problem, limit_multipliers)
    if not strict and margin < -1e-9 * size:
        return -math.inf
    normals = problem.normals
    v = dual_wrench_per_contact(problem.positions, y) + z[:, None] * normals + limit_push
    vn = np.sum(v * normals, axis=-1)
    vt = np.linalg.norm(v - vn[:, None] * normals, axis=-1)
    beta = np.arctan2(vt, vn)  # angle of v from n
    scale = np.linalg.norm(v, axis=-1)
    tol = 1e-14
    limits = np.empty(k)
    mu = problem.mu
    priorities = problem.priorities
    phi = np.arctan(mu)
    for i in range(k):
        if scale[i] <= tol * max(1.0, float(np.linalg.norm(y))):
            limits[i] = math.inf  # v_i = 0 lies in every dual cone
            continue
        room = math.pi / 2 - beta[i]  # dual cone needs phi*_i <= room
        if room < -1e-15:
            limits[i] = -math.inf
        elif phi[i] == 0.0:
            limits[i] = math.inf
        elif room >= phi[i] * (1.0 - 1e-12):
            limits[i] = math.inf  # in the real cone's dual (to round-off): no opening helps
        elif opening == "angle":
            limits[i] = priorities[i] * max(room, 0.0) / phi[i]
        else:
            limits[i] = priorities[i] * math.tan(max(room, 0.0)) / mu[i]
    return float(np.min(limits))


def _limit_terms(problem: ContactProblem, limit_multipliers) -> tuple[np.ndarray | None, float]:
    """(G_i^T zeta_i per contact (k, 3), sum_i zeta_i . b_i) of limit multipliers; (None, 0)
    when they are malformed or negative (they then certify nothing)."""
    k = problem.num_contacts
    push = np.zeros((k, 3))
    if limit_multipliers is None:
        return push, 0.0
    if len(limit_multipliers) != k:
        return None, 0.0
    work = 0.0
    for i, (contact, zeta) in enumerate(zip(problem.contacts, limit_multipliers, strict=True)):
        if zeta is None:
            continue
        zeta = np.asarray(zeta, dtype=float)
        if zeta.size == 0:
            continue
        if contact.limit_matrix is None or zeta.shape != (contact.num_limits,):
            return None, 0.0
        if not np.all(np.isfinite(zeta)) or np.any(zeta < 0):
            return None, 0.0
        push[i] = contact.limit_matrix.T @ zeta
        work += float(zeta @ contact.limit_bounds)
    return push, work


def _limit_size(problem: ContactProblem, limit_multipliers) -> float:
    """sum_i |zeta_i| |b_i| (the scale of the limit work term, for round-off tolerances)."""
    if limit_multipliers is None:
        return 0.0
    total = 0.0
    for contact, zeta in zip(problem.contacts, limit_multipliers, strict=True):
        if zeta is not None and contact.limit_bounds is not None and np.size(zeta):
            total += float(np.linalg.norm(zeta) * np.linalg.norm(contact.limit_bounds))
    return total


# -- the conic subproblems ---------------------------------------------------------------------


def farkas_limits(y, positions, normals, mu, priorities, opening: str = "angle") -> np.ndarray:
    """Vectorised L(y) without the y . w condition (z = zeta = 0): (N,) the largest s with every
    v_i = A_i^T y in K_i(s)^* (+inf where v_i = 0 or inside the real dual cone, -inf where v_i
    leaves the half-space n_i . v >= 0); arrays y (N, 6), positions and normals (N, k, 3), mu
    and priorities (N, k). Combine with the sign of y . w (strict or not) for :func:`lower_bound`.
    """
    y = np.asarray(y, dtype=float)
    pos = np.asarray(positions, dtype=float)
    n = np.asarray(normals, dtype=float)
    mu = np.asarray(mu, dtype=float)
    P = np.asarray(priorities, dtype=float)
    v = y[:, None, :3] + np.cross(y[:, None, 3:], pos)
    vn = np.sum(v * n, axis=-1)
    vnorm = np.linalg.norm(v, axis=-1)
    room = np.pi / 2 - np.arctan2(np.linalg.norm(v - vn[..., None] * n, axis=-1), vn)
    phi = np.arctan(mu)
    with np.errstate(divide="ignore", invalid="ignore"):
        lim = (
            P * np.maximum(room, 0) / phi
            if opening == "angle"
            else P * np.tan(np.maximum(room, 0)) / mu
        )
    lim = np.where(room >= phi * (1.0 - 1e-12), np.inf, lim)
    lim = np.where(room < -1e-15, -np.inf, lim)
    ny = np.maximum(np.linalg.norm(y, axis=-1, keepdims=True), 1.0)
    lim = np.where(vnorm <= 1e-14 * ny, np.inf, lim)
    return np.min(lim, axis=-1)
