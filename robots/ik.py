"""Leg inverse kinematics: joint angles that put a foot on a foothold.

For a base pose and a foothold (contact point ``c`` and unit surface normal ``n``, world frame),
the foot sphere centre must be at ``p* = c + r n``.  The target is expressed in the base frame,
``w = R_b^T (p* - o_b)``, and the leg's joints are solved from the leg chain extracted from the
Pinocchio model (joint placements, joint axes, foot frame placement):

    p(q) = M_1 Rot(a_1, q_1) M_2 Rot(a_2, q_2) ... M_n Rot(a_n, q_n) f

with ``M_i = (R_i, t_i)`` the placement of joint i in its parent, ``a_i`` its axis and ``f`` the
foot frame origin in the last joint frame.

*Analytic solver* (3 revolute joints whose last two axes are parallel: every catalog leg, HAA
then HFE and KFE).  With ``u = R_2 a_2`` (hip-flexion axis in the hip frame) the component of the
foot along ``u`` is independent of q2, q3: ``u . (Rot(a_1, q_1)^T w_1 - t_2) = d`` with
``d = a_2 . t_3 + s a_3 . f`` (``s = +-1``: R_3 a_3 = s a_2) and ``w_1 = R_1^T (w - t_1)``.  By
Rodrigues this is ``A cos q1 + B sin q1 = e - C`` (two roots).  The distance from the q2 axis fixes
q3 through ``|z|^2 = |t_3|^2 + |f|^2 + 2 (A_3 cos q3 + B_3 sin q3 + C_3)`` (two roots), and q2 is
the signed angle about a_2 that turns ``y(q3)`` onto ``z`` in the plane normal to a_2.  Of the up to
four solutions the ones within the joint limits (angles shifted by 2 pi k where that brings them
inside) are kept and the one closest to the reference (``q_leg_init``, default the standing
joints) is returned.  Every returned solution is checked by forward kinematics.

*Numeric solver* (any other chain): projected Levenberg-Marquardt on the same chain
(``dq = (J^T J + lambda I)^-1 J^T e``, joints clamped to the limits after each step) from several
seeds.  It also refines unreachable targets so the reported residual is the distance from the
target to the closest foot position found within the limits.

A target is *reachable* when the foot centre reaches it within ``tol`` (default 1e-9 m) with all
joints within their limits; otherwise the result has ``success = False`` and ``residual`` (m),
the distance between the target and the foot centre of the returned (clamped) joints.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin

from robots.errors import ConfigurationSizeError, UnsupportedModelError
from robots.robot import BasePose, Leg, Robot

__all__ = [
    "FootInBase",
    "LegChain",
    "LegIK",
    "LegIKBatch",
    "StanceIK",
    "leg_chain",
    "solve_leg_ik",
    "solve_leg_ik_batch",
    "solve_stance_ik",
]

_TWO_PI = 2.0 * math.pi
DEFAULT_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class LegIK:
    """Result of one leg's IK.

    Attributes:
        success: the foot centre reaches the target within tolerance with joints within limits.
        q_leg: leg joints (chain order); on failure the best joints found within the limits.
        foot_position_in_world: foot centre for ``q_leg`` (world).
        residual: |foot centre - target| (m).
        reason: ``None`` on success, else why the target is unreachable.
    """

    success: bool
    q_leg: np.ndarray
    foot_position_in_world: np.ndarray
    residual: float
    reason: str | None = None


@dataclass(frozen=True, eq=False)
class LegIKBatch:
    """IK of one leg for M targets: ``success`` (M,), ``q_leg`` (M, n_joints), ``residual`` (M,)."""

    success: np.ndarray
    q_leg: np.ndarray
    residual: np.ndarray
    foot_position_in_world: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class StanceIK:
    """Whole-stance IK: the configuration ``q`` (nq,) and the per-leg results.

    ``success`` is True when every leg in the footholds reached its target; ``failed_leg`` is
    the first leg (leg order) that did not.
    """

    success: bool
    q: np.ndarray
    legs: dict[str, LegIK]
    failed_leg: str | None


# -- leg chain geometry ---------------------------------------------------------------------------


class FootInBase(NamedTuple):
    """Foot centre ``position_in_base`` (..., 3) and its Jacobian ``d p / d q`` (..., 3, n) in the
    base frame (``None`` when not asked for)."""

    position_in_base: np.ndarray
    jacobian_in_base: np.ndarray | None


@dataclass(frozen=True, eq=False)
class LegChain:
    """A leg's serial chain extracted from the Pinocchio model (base frame).

    Attributes:
        rotations: (n, 3, 3) joint placement rotations R_i (parent joint -> joint i).
        translations: (n, 3) joint placement translations t_i (in the parent joint frame).
        axes: (n, 3) joint axes a_i in their own joint frame (revolute joints).
        foot: (3,) foot frame origin in the last joint frame.
        lower, upper: joint limits (n,).
        analytic: True when the analytic 3R solver applies (3 joints, a_2 || a_3).
        sign: s with R_3 a_3 = s a_2 (analytic chains).
    """

    rotations: np.ndarray
    translations: np.ndarray
    axes: np.ndarray
    foot: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    analytic: bool
    sign: float

    def forward(self, q: np.ndarray) -> np.ndarray:
        """Foot centre in the base frame for joints q (..., n) -> (..., 3)."""
        return self.forward_with_jacobian(q, jacobian=False)[0]

    def forward_with_jacobian(self, q: np.ndarray, jacobian: bool = True) -> FootInBase:
        """Foot centre (..., 3) and its Jacobian d p / d q (..., 3, n) in the base frame.

        Column i is ``a_i^base x (p - o_i)`` for revolute joint i (origin o_i, axis a_i^base).
        """
        q = np.asarray(q, dtype=float)
        batch = q.shape[:-1]
        n = self.axes.shape[0]
        R = np.broadcast_to(np.eye(3), (*batch, 3, 3)).copy()
        o = np.zeros((*batch, 3))
        origins, axes_b = [], []
        for i in range(n):
            o = o + R @ self.translations[i]
            R = R @ self.rotations[i]
            axis = R @ self.axes[i]
            origins.append(o)
            axes_b.append(axis)
            R = R @ _rotation_matrices(self.axes[i], q[..., i])
        p = o + R @ self.foot
        if not jacobian:
            return FootInBase(p, None)
        J = np.stack([_cross(axes_b[i], p - origins[i]) for i in range(n)], axis=-1)
        return FootInBase(p, J)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (faster than np.cross for small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _rotation_matrices(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues rotation matrices (..., 3, 3) about a unit axis."""
    c = np.cos(angle)[..., None, None]
    s = np.sin(angle)[..., None, None]
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _rotate(axis: np.ndarray, angle: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rot(axis, angle) v for v (..., 3), angle (...): Rodrigues' formula."""
    c = np.cos(angle)[..., None]
    s = np.sin(angle)[..., None]
    return v * c + _cross(axis, v) * s + axis * (v @ axis)[..., None] * (1.0 - c)


def leg_chain(robot: Robot, leg: str | Leg) -> LegChain:
    """The leg's chain geometry (cached on the robot), extracted from the Pinocchio model."""
    leg = robot.leg(leg)
    cached = robot._chains.get(leg.name)
    if cached is not None:
        return cached
    model = robot.model
    data = model.createData()
    q0 = robot.q_standing.copy()
    q0[:7] = (0, 0, 0, 0, 0, 0, 1)
    pin.computeJointJacobians(model, data, q0)
    rotations, translations, axes = [], [], []
    revolute = True
    for j, iv in zip(leg.joint_ids, leg.v_indices, strict=True):
        placement = model.jointPlacements[j]
        rotations.append(np.array(placement.rotation))
        translations.append(np.array(placement.translation))
        S = pin.getJointJacobian(model, data, j, pin.ReferenceFrame.LOCAL)[:, iv]
        if np.linalg.norm(S[:3]) > 1e-12 or abs(np.linalg.norm(S[3:]) - 1.0) > 1e-9:
            revolute = False
        axes.append(S[3:] / max(np.linalg.norm(S[3:]), 1e-300))
    if not revolute:
        raise UnsupportedModelError(
            f"leg {leg.name} of {robot.name}: only revolute leg joints are supported"
        )
    frame = model.frames[leg.foot_frame_id]
    foot = np.array(frame.placement.translation)
    rotations_a = np.array(rotations)
    axes_a = np.array(axes)
    analytic, sign = False, 1.0
    if len(axes) == 3:
        a3_in_2 = rotations_a[2] @ axes_a[2]
        dot = float(a3_in_2 @ axes_a[1])
        if abs(abs(dot) - 1.0) < 1e-9:
            analytic, sign = True, math.copysign(1.0, dot)
    chain = LegChain(
        rotations=rotations_a,
        translations=np.array(translations),
        axes=axes_a,
        foot=foot,
        lower=np.array(leg.lower_limits, dtype=float),
        upper=np.array(leg.upper_limits, dtype=float),
        analytic=analytic,
        sign=sign,
    )
    robot._chains[leg.name] = chain
    return chain


# -- solvers ---------------------------------------------------------------------------------------


def _wrap_into_limits(theta: np.ndarray, ref: np.ndarray, lower: np.ndarray, upper: np.ndarray):
    """Shift each angle by 2 pi k to the value within [lower, upper] closest to ref.

    Returns (angles, inside); where no shift lands inside, the shift closest to ref clamped.
    """
    k0 = np.round((ref - theta) / _TWO_PI)
    best = None
    best_cost = None
    inside_any = np.zeros(theta.shape, dtype=bool)
    for dk in (-1.0, 0.0, 1.0):
        cand = theta + (k0 + dk) * _TWO_PI
        inside = (cand >= lower - 1e-12) & (cand <= upper + 1e-12)
        cost = np.where(inside, np.abs(cand - ref), np.inf)
        if best is None:
            best, best_cost = cand, cost
        else:
            take = cost < best_cost
            best = np.where(take, cand, best)
            best_cost = np.where(take, cost, best_cost)
        inside_any |= inside
    fallback = np.clip(theta + k0 * _TWO_PI, lower, upper)
    return np.where(inside_any, np.clip(best, lower, upper), fallback), inside_any


def _analytic(chain: LegChain, w: np.ndarray):
    """All analytic candidates for targets w (M, 3): q (M, 4, 3), valid (M, 4)."""
    (R1, R2, R3), (t1, t2, t3) = chain.rotations, chain.translations
    a1, a2, a3 = chain.axes
    f = chain.foot
    M = w.shape[0]
    w1 = (w - t1) @ R1  # R1^T (w - t1)
    u = R2 @ a2
    d = float(a2 @ t3 + chain.sign * (a3 @ f))
    a1u = float(a1 @ u)
    w1a = w1 @ a1
    A = w1 @ u - a1u * w1a
    B = w1 @ _cross(a1, u)
    C = a1u * w1a
    rhs = d + float(u @ t2) - C
    rad = np.hypot(A, B)
    c1 = rhs / np.maximum(rad, 1e-300)
    ok1 = np.abs(c1) <= 1.0 + 1e-12
    phi = np.arctan2(B, A)
    delta = np.arccos(np.clip(c1, -1.0, 1.0))
    h = t3 @ R3  # R3^T t3
    a3h, a3f = float(a3 @ h), float(a3 @ f)
    A3 = float(h @ f) - a3h * a3f
    B3 = float(h @ _cross(a3, f))
    C3 = a3h * a3f
    rad3 = math.hypot(A3, B3)
    phi3 = math.atan2(B3, A3)
    base3 = float(t3 @ t3 + f @ f)
    qs = np.empty((M, 4, 3))
    valid = np.empty((M, 4), dtype=bool)
    for i, sgn1 in enumerate((1.0, -1.0)):
        q1 = phi + sgn1 * delta
        x1 = _rotate(a1, -q1, w1)
        z = (x1 - t2) @ R2
        c3 = ((z * z).sum(axis=1) - base3) / 2.0 - C3
        c3 = c3 / max(rad3, 1e-300)
        ok3 = np.abs(c3) <= 1.0 + 1e-12
        delta3 = np.arccos(np.clip(c3, -1.0, 1.0))
        z_perp = z - np.outer(z @ a2, a2)
        for k, sgn3 in enumerate((1.0, -1.0)):
            q3 = phi3 + sgn3 * delta3
            y = t3 + _rotate(a3, q3, np.broadcast_to(f, (M, 3))) @ R3.T
            y_perp = y - np.outer(y @ a2, a2)
            q2 = np.arctan2(_cross(y_perp, z_perp) @ a2, (y_perp * z_perp).sum(axis=1))
            col = 2 * i + k
            qs[:, col, 0], qs[:, col, 1], qs[:, col, 2] = q1, q2, q3
            valid[:, col] = ok1 & ok3
    return qs, valid


def _lm(chain: LegChain, w: np.ndarray, q: np.ndarray, iterations: int = 30, damping: float = 1e-6):
    """Projected Levenberg-Marquardt, vectorised over targets: w (M, 3), q (M, n) -> q (M, n)."""
    n = q.shape[1]
    eye = np.eye(n)
    lam = np.full(q.shape[0], damping)
    p, J = chain.forward_with_jacobian(q)
    err = w - p
    cost = (err * err).sum(axis=1)
    for _ in range(iterations):
        JT = np.swapaxes(J, -1, -2)
        H = JT @ J + lam[:, None, None] * eye
        g = (JT @ err[..., None])[..., 0]
        dq = np.linalg.solve(H, g[..., None])[..., 0]
        q_new = np.clip(q + dq, chain.lower, chain.upper)
        if np.all(np.abs(q_new - q) < 1e-10):  # converged (or stuck at the limits)
            break
        p_new, J_new = chain.forward_with_jacobian(q_new)
        err_new = w - p_new
        cost_new = (err_new * err_new).sum(axis=1)
        better = cost_new < cost
        tiny = cost - cost_new <= 1e-10 * cost + 1e-28
        stalled = np.all(np.where(better, tiny, lam > 1e7))
        q = np.where(better[:, None], q_new, q)
        J = np.where(better[:, None, None], J_new, J)
        err = np.where(better[:, None], err_new, err)
        cost = np.where(better, cost_new, cost)
        lam = np.where(better, lam * 0.3, lam * 10.0)
        if np.all(cost < 1e-24) or stalled:
            break
    return q


def _solve_in_base(
    chain: LegChain, w: np.ndarray, ref: np.ndarray, tol: float, refine: bool = True
):
    """Solve targets w (M, 3) (base frame) -> q (M, n), success (M,), residual (M,), p (M, 3)."""
    M = w.shape[0]
    n = chain.axes.shape[0]
    lower, upper = chain.lower, chain.upper
    if chain.analytic:
        qs, valid = _analytic(chain, w)
        qw, inside = _wrap_into_limits(qs, ref, lower, upper)
        feasible = valid & inside.all(axis=2)
        p = chain.forward(qw)
        res = np.linalg.norm(p - w[:, None, :], axis=2)
        feasible &= res <= tol
        dist = np.where(feasible, np.abs(qw - ref).sum(axis=2), np.inf)
        dist_fallback = res + 1e3 * (~valid)  # best effort when nothing is feasible
        pick = np.where(feasible.any(axis=1), dist.argmin(axis=1), dist_fallback.argmin(axis=1))
        q = qw[np.arange(M), pick]
        success = feasible[np.arange(M), pick]
    else:
        seeds = [np.broadcast_to(np.clip(ref, lower, upper), (M, n))]
        mid = np.where(np.isfinite(lower + upper), 0.5 * (lower + upper), 0.0)
        seeds.append(np.broadcast_to(np.clip(mid, lower, upper), (M, n)))
        rng = np.random.default_rng(0)
        span_lo = np.maximum(lower, ref - math.pi)
        span_hi = np.minimum(upper, ref + math.pi)
        seeds += [np.broadcast_to(rng.uniform(span_lo, span_hi), (M, n)) for _ in range(4)]
        q = None
        best_res = np.full(M, np.inf)
        for seed in seeds:
            todo = best_res > tol
            if not np.any(todo):
                break
            q_try = _lm(chain, w[todo], np.array(seed[todo]))
            res_try = np.linalg.norm(chain.forward(q_try) - w[todo], axis=1)
            if q is None:
                q = np.array(seed, dtype=float)
            idx = np.flatnonzero(todo)
            take = res_try < best_res[idx]
            q[idx[take]] = q_try[take]
            best_res[idx[take]] = res_try[take]
        success = best_res <= tol
    # unreachable targets: refine the best effort so the residual is the closest approach
    fail = ~success
    if refine and np.any(fail):
        q_f = _lm(chain, w[fail], q[fail], iterations=25, damping=1e-4)
        q[fail] = q_f
    p = chain.forward(q)
    residual = np.linalg.norm(p - w, axis=1)
    success = success | (residual <= tol)
    return q, success, residual, p


# -- scalar fast path (one target, analytic chains) ------------------------------------------------


def _t(v: np.ndarray) -> tuple:
    return tuple(float(x) for x in v)


def _mv(R: tuple, v: tuple) -> tuple:
    return (
        R[0][0] * v[0] + R[0][1] * v[1] + R[0][2] * v[2],
        R[1][0] * v[0] + R[1][1] * v[1] + R[1][2] * v[2],
        R[2][0] * v[0] + R[2][1] * v[1] + R[2][2] * v[2],
    )


def _mtv(R: tuple, v: tuple) -> tuple:
    return (
        R[0][0] * v[0] + R[1][0] * v[1] + R[2][0] * v[2],
        R[0][1] * v[0] + R[1][1] * v[1] + R[2][1] * v[2],
        R[0][2] * v[0] + R[1][2] * v[1] + R[2][2] * v[2],
    )


def _rot1(a: tuple, angle: float, v: tuple) -> tuple:
    c, s = math.cos(angle), math.sin(angle)
    av = (a[0] * v[0] + a[1] * v[1] + a[2] * v[2]) * (1.0 - c)
    return (
        v[0] * c + (a[1] * v[2] - a[2] * v[1]) * s + a[0] * av,
        v[1] * c + (a[2] * v[0] - a[0] * v[2]) * s + a[1] * av,
        v[2] * c + (a[0] * v[1] - a[1] * v[0]) * s + a[2] * av,
    )


def _wrap1(theta: float, ref: float, lo: float, hi: float) -> float | None:
    k0 = round((ref - theta) / _TWO_PI)
    best, cost = None, math.inf
    for k in (k0 - 1, k0, k0 + 1):
        cand = theta + k * _TWO_PI
        if lo - 1e-12 <= cand <= hi + 1e-12 and abs(cand - ref) < cost:
            best, cost = min(max(cand, lo), hi), abs(cand - ref)
    return best


class _Scalar:
    """Constants of the analytic 3R solution as Python floats (one-target fast path)."""

    def __init__(self, chain: LegChain) -> None:
        (R1, R2, R3), (t1, t2, t3) = chain.rotations, chain.translations
        a1, a2, a3 = chain.axes
        f = chain.foot
        u = R2 @ a2
        self.R1, self.R2, self.R3 = (tuple(_t(r) for r in R) for R in (R1, R2, R3))
        self.t1, self.t2, self.t3 = _t(t1), _t(t2), _t(t3)
        self.a1, self.a2, self.a3, self.f, self.u = _t(a1), _t(a2), _t(a3), _t(f), _t(u)
        self.a1xu = _t(_cross(a1, u))
        self.a1u = float(a1 @ u)
        self.e0 = float(a2 @ t3 + chain.sign * (a3 @ f)) + float(u @ t2)
        h = t3 @ R3
        a3h, a3f = float(a3 @ h), float(a3 @ f)
        A3, B3 = float(h @ f) - a3h * a3f, float(h @ _cross(a3, f))
        self.C3 = a3h * a3f
        self.rad3 = max(math.hypot(A3, B3), 1e-300)
        self.phi3 = math.atan2(B3, A3)
        self.base3 = float(t3 @ t3 + f @ f)
        self.lower, self.upper = _t(chain.lower), _t(chain.upper)

    def forward(self, q: tuple) -> tuple:
        y = _mv(self.R3, _rot1(self.a3, q[2], self.f))
        y = (y[0] + self.t3[0], y[1] + self.t3[1], y[2] + self.t3[2])
        y = _mv(self.R2, _rot1(self.a2, q[1], y))
        y = (y[0] + self.t2[0], y[1] + self.t2[1], y[2] + self.t2[2])
        y = _mv(self.R1, _rot1(self.a1, q[0], y))
        return (y[0] + self.t1[0], y[1] + self.t1[1], y[2] + self.t1[2])

    def solve(self, w: tuple, ref: tuple, tol: float) -> tuple | None:
        """The in-limit solution closest to ref (L1), or None when there is none."""
        d = (w[0] - self.t1[0], w[1] - self.t1[1], w[2] - self.t1[2])
        w1 = _mtv(self.R1, d)
        a1, a2, u, xu = self.a1, self.a2, self.u, self.a1xu
        w1a = w1[0] * a1[0] + w1[1] * a1[1] + w1[2] * a1[2]
        A = w1[0] * u[0] + w1[1] * u[1] + w1[2] * u[2] - self.a1u * w1a
        B = w1[0] * xu[0] + w1[1] * xu[1] + w1[2] * xu[2]
        rad = math.hypot(A, B)
        if rad < 1e-300:
            return None
        c1 = (self.e0 - self.a1u * w1a) / rad
        if abs(c1) > 1.0 + 1e-12:
            return None
        phi = math.atan2(B, A)
        delta = math.acos(min(1.0, max(-1.0, c1)))
        lo, hi = self.lower, self.upper
        best, best_cost = None, math.inf
        for q1_raw in (phi + delta, phi - delta):
            q1 = _wrap1(q1_raw, ref[0], lo[0], hi[0])
            if q1 is None:
                continue
            x1 = _rot1(a1, -q1, w1)
            z = _mtv(self.R2, (x1[0] - self.t2[0], x1[1] - self.t2[1], x1[2] - self.t2[2]))
            c3 = (
                (z[0] * z[0] + z[1] * z[1] + z[2] * z[2] - self.base3) / 2.0 - self.C3
            ) / self.rad3
            if abs(c3) > 1.0 + 1e-12:
                continue
            delta3 = math.acos(min(1.0, max(-1.0, c3)))
            za = z[0] * a2[0] + z[1] * a2[1] + z[2] * a2[2]
            zp = (z[0] - za * a2[0], z[1] - za * a2[1], z[2] - za * a2[2])
            for q3_raw in (self.phi3 + delta3, self.phi3 - delta3):
                q3 = _wrap1(q3_raw, ref[2], lo[2], hi[2])
                if q3 is None:
                    continue
                y = _mv(self.R3, _rot1(self.a3, q3, self.f))
                y = (y[0] + self.t3[0], y[1] + self.t3[1], y[2] + self.t3[2])
                ya = y[0] * a2[0] + y[1] * a2[1] + y[2] * a2[2]
                yp = (y[0] - ya * a2[0], y[1] - ya * a2[1], y[2] - ya * a2[2])
                cx = (
                    yp[1] * zp[2] - yp[2] * zp[1],
                    yp[2] * zp[0] - yp[0] * zp[2],
                    yp[0] * zp[1] - yp[1] * zp[0],
                )
                q2_raw = math.atan2(
                    cx[0] * a2[0] + cx[1] * a2[1] + cx[2] * a2[2],
                    yp[0] * zp[0] + yp[1] * zp[1] + yp[2] * zp[2],
                )
                q2 = _wrap1(q2_raw, ref[1], lo[1], hi[1])
                if q2 is None:
                    continue
                cost = abs(q1 - ref[0]) + abs(q2 - ref[1]) + abs(q3 - ref[2])
                if cost >= best_cost:
                    continue
                p = self.forward((q1, q2, q3))
                if math.dist(p, w) <= tol:
                    best, best_cost = (q1, q2, q3), cost
        return best


def _scalar_solver(robot: Robot, leg: Leg) -> _Scalar | None:
    key = ("scalar", leg.name)
    solver = robot._chains.get(key)
    if solver is None:
        chain = leg_chain(robot, leg)
        if not chain.analytic:
            return None
        solver = robot._chains[key] = _Scalar(chain)
    return solver


def _targets_in_base(leg: Leg, base_pose: BasePose, points: Any, normals: Any) -> np.ndarray:
    """Foot-centre targets ``p* = c + r n`` of contact points and normals (M, 3) (world), in the
    base frame: ``w = R_b^T (p* - o_b)``."""
    try:
        points = np.asarray(points, dtype=float)
        normals = np.asarray(normals, dtype=float)
    except (TypeError, ValueError) as e:
        raise ConfigurationSizeError(f"contact points and normals must be numeric: {e}") from e
    if points.ndim != 2 or points.shape[1] != 3 or normals.shape != points.shape:
        raise ConfigurationSizeError(
            f"contact points and normals must both have shape (M, 3), got {points.shape} and "
            f"{normals.shape}"
        )
    if not (np.all(np.isfinite(points)) and np.all(np.isfinite(normals))):
        raise ConfigurationSizeError("contact points and normals must be finite")
    lengths = np.linalg.norm(normals, axis=1)
    if np.any(lengths < 1e-12):
        raise ConfigurationSizeError("a surface normal has zero length")
    targets_world = points + leg.foot_radius * normals / lengths[:, None]
    return base_pose.to_base(targets_world)


def _reference(robot: Robot, leg: Leg, q_leg_init: Any) -> np.ndarray:
    if q_leg_init is None:
        return np.array(robot.q_standing[leg.q_indices], dtype=float)
    try:
        ref = np.asarray(q_leg_init, dtype=float).reshape(-1)
    except (TypeError, ValueError) as e:
        raise ConfigurationSizeError(f"q_leg_init must be {leg.n_joints} numbers") from e
    if ref.shape != (leg.n_joints,) or not np.all(np.isfinite(ref)):
        raise ConfigurationSizeError(
            f"q_leg_init of leg {leg.name} must have {leg.n_joints} finite entries, got {ref.size}"
        )
    return ref


def solve_leg_ik_batch(
    robot: Robot,
    leg: str | Leg,
    base_pose: BasePose,
    contact_points_in_world: Any,
    normals_in_world: Any,
    q_leg_init: Any = None,
    tol: float = DEFAULT_TOL,
    refine: bool = True,
) -> LegIKBatch:
    """IK of one leg for M footholds (contact points and normals (M, 3), world) from one base pose.

    Vectorised over the targets (analytic solver for the catalog legs).  ``q_leg_init`` is the
    reference the closest solution is chosen to (default: standing joints).  ``refine=False``
    skips the Levenberg-Marquardt refinement of unreachable targets (faster; their residual is
    then that of the clamped analytic solution, an upper bound of the closest approach).
    """
    leg = robot.leg(leg)
    chain = leg_chain(robot, leg)
    w = _targets_in_base(leg, base_pose, contact_points_in_world, normals_in_world)
    ref = _reference(robot, leg, q_leg_init)
    q, success, residual, p = _solve_in_base(chain, w, ref, tol, refine)
    return LegIKBatch(
        success=success, q_leg=q, residual=residual, foot_position_in_world=base_pose.to_world(p)
    )


def solve_leg_ik(
    robot: Robot,
    leg: str | Leg,
    base_pose: BasePose,
    contact_point_in_world: Any,
    normal_in_world: Any,
    q_leg_init: Any = None,
    tol: float = DEFAULT_TOL,
    refine: bool = True,
) -> LegIK:
    """Leg joints that put the foot sphere on the contact point with this surface normal.

    Target foot centre ``p* = c + r n`` (world).  Returns :class:`LegIK`; an unreachable target
    (out of the workspace or only reachable outside the joint limits) gives ``success = False``
    with the residual of the closest foot position found and a reason.
    """
    leg = robot.leg(leg)
    point = np.asarray(contact_point_in_world, dtype=float).reshape(1, -1)
    normal = np.asarray(normal_in_world, dtype=float).reshape(1, -1)
    solver = _scalar_solver(robot, leg)
    if solver is not None:  # fast path: analytic solution in Python floats
        w = _targets_in_base(leg, base_pose, point, normal)[0]
        ref = _reference(robot, leg, q_leg_init)
        q = solver.solve(_t(w), _t(ref), tol)
        if q is not None:
            p_base = np.array(solver.forward(q))
            residual = float(np.linalg.norm(p_base - w))
            return LegIK(True, np.array(q), base_pose.to_world(p_base), residual, None)
    batch = solve_leg_ik_batch(robot, leg, base_pose, point, normal, q_leg_init, tol, refine)
    success = bool(batch.success[0])
    residual = float(batch.residual[0])
    reason = None
    if not success:
        reason = (
            f"leg {leg.name}: target out of reach within the joint limits "
            f"(closest foot centre {residual:.4g} m away)"
        )
    return LegIK(
        success=success,
        q_leg=batch.q_leg[0],
        foot_position_in_world=batch.foot_position_in_world[0],
        residual=residual,
        reason=reason,
    )


def solve_stance_ik(
    robot: Robot,
    base_pose: BasePose,
    footholds: Mapping[str, tuple[Any, Any]],
    q_init: Any = None,
    tol: float = DEFAULT_TOL,
) -> StanceIK:
    """Whole-stance IK: base pose + footholds (leg -> (contact point, normal), world) -> q.

    Legs not in ``footholds`` keep their joints from ``q_init`` (default ``q_standing``); each
    solved leg chooses the solution closest to its joints in ``q_init``.
    """
    unknown = set(footholds) - set(robot.leg_names)
    if unknown:
        robot.leg(sorted(unknown)[0])  # raises UnknownLegError listing the legs
    q = robot.q_with(base_pose, q_init)
    results: dict[str, LegIK] = {}
    failed = None
    for leg in robot.legs:
        if leg.name not in footholds:
            continue
        point, normal = footholds[leg.name]
        result = solve_leg_ik(robot, leg, base_pose, point, normal, q[leg.q_indices], tol)
        results[leg.name] = result
        q[leg.q_indices] = result.q_leg
        if not result.success and failed is None:
            failed = leg.name
    return StanceIK(success=failed is None, q=q, legs=results, failed_leg=failed)
