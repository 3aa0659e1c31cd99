"""The fast engine: the paper's parametrisation, derivatives, KKT certification."""

from __future__ import annotations

import numpy as np

from forcedist.component_frame import component_frame
from forcedist.exact3 import (
    _angles,
    component_parametrisation,
    interior_point,
    minimax_newton,
    phase_one,
)
from forcedist.general import cone_angles, lower_bound, solve_general
from forcedist.problem import ContactProblem

PAPER = ContactProblem.from_arrays(
    [[4.0, 4.0, -3.9], [-4.0, 4.1, -4.0], [0.0, -4.0, -4.1]],
    [[-0.577, -0.577, 0.577], [0.667, -0.333, 0.667], [0.0, 0.707, 0.707]],
    [0.2, 0.32, 0.15],
    [0.0, 0.1, -8.0],
    [2.0, 0.1, 0.0],
)


def test_vectorised_component_frame_matches_the_paper_frame():
    frame = component_frame(PAPER)
    a, B = component_parametrisation(PAPER.positions[None], PAPER.force[None], PAPER.moment[None])
    assert np.allclose(a[0], frame.offsets, atol=1e-12)
    assert np.allclose(B[0], frame.jacobians, atol=1e-12)
    # each B_i has exactly two nonzero columns (Section 3.2)
    assert [int(np.sum(np.linalg.norm(B[0, i], axis=0) > 0)) for i in range(3)] == [2, 2, 2]
    # Eq. (5): delta components 1.901, 1.876, 4.223
    assert np.allclose(frame.delta, [1.901, 1.876, 4.223], atol=2e-3)


def test_angle_derivatives_by_finite_differences():
    rng = np.random.default_rng(3)
    a = rng.standard_normal((1, 3, 3))
    B = rng.standard_normal((1, 3, 3, 3))
    n = rng.standard_normal((1, 3, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    a += 2 * n
    p = 0.3 * rng.standard_normal((1, 3))
    _, _th, gp, Hp, _ = _angles(a, B, n, p)
    eps = 1e-6
    for j in range(3):
        dp = np.zeros((1, 3))
        dp[0, j] = eps
        _, thp, gpp, _, _ = _angles(a, B, n, p + dp)
        _, thm, gpm, _, _ = _angles(a, B, n, p - dp)
        assert np.allclose((thp - thm) / (2 * eps), gp[..., j], atol=1e-8)
        assert np.allclose((gpp - gpm) / (2 * eps), Hp[..., j], atol=1e-7)


def test_interior_point_then_newton_certifies_the_paper_example():
    scale = PAPER.load_scale
    a, B = component_parametrisation(
        PAPER.positions[None], PAPER.force[None] / scale, PAPER.moment[None] / scale
    )
    n, mu, P = PAPER.normals[None], PAPER.mu[None], PAPER.priorities[None]
    p, s, lo, _lr, conv, _ = interior_point(a, B, n, mu, P, "angle")
    assert conv[0]
    active = lo > 1e-7 * lo.max()
    res = minimax_newton(a, B, n, mu, P, "angle", start=(p, s, lo, active, np.zeros_like(active)))
    assert res.certified[0] and res.kkt_residual[0] <= 1e-9
    # KKT: stationarity sum lambda_i grad theta_i = 0 with lambda > 0, all cones active at s*
    _, th, gp, _, _ = _angles(a, B, n, res.p)
    assert np.allclose(np.einsum("nk,nkm->nm", res.lam, gp), 0.0, atol=1e-9)
    assert np.all(res.lam > 0)
    assert np.allclose(th[0], np.arctan(mu[0]) * res.s[0] / P[0], atol=1e-12)


def _scaled(problem):
    """Scaled arrays of one problem as forcedist.batch prepares them (centre, spread, load)."""
    pos = problem.positions
    centre = pos.mean(axis=0)
    length = float(np.max(np.linalg.norm(pos - centre, axis=1)))
    M = problem.moment - np.cross(centre, problem.force)
    load = float(np.linalg.norm(problem.force) + np.linalg.norm(M) / length)
    ps = ((pos - centre) / length)[None]
    Fs, Ms = problem.force[None] / load, M[None] / (load * length)
    a, B = component_parametrisation(ps, Fs, Ms)
    return a, B, ps, np.concatenate([Fs, Ms], axis=-1), centre, length, load


def test_phase_one_feasible_point_is_strictly_inside_the_real_cones():
    a, B, ps, w, *_ = _scaled(PAPER)
    one = phase_one(a, B, PAPER.normals[None], PAPER.mu[None], w, ps)
    assert one.feasible[0] and not one.infeasible[0]
    F = a[0] + B[0] @ one.p[0]
    theta = cone_angles(PAPER.normals, F)
    assert np.all(theta < np.arctan(PAPER.mu))


def test_phase_one_separating_wrench_proves_infeasibility():
    problem = ContactProblem.from_arrays(
        PAPER.positions, PAPER.normals, [0.05, 0.05, 0.05], PAPER.force, PAPER.moment
    )
    a, B, ps, w, centre, length, load = _scaled(problem)
    one = phase_one(a, B, problem.normals[None], problem.mu[None], w, ps)
    assert one.infeasible[0] and not one.feasible[0]
    # back to the problem's units: y = T^T y' / load (see forcedist.general._Scaled)
    yF, yM = one.y[0, :3], one.y[0, 3:]
    y = np.concatenate([yF + np.cross(centre, yM) / length, yM / length]) / load
    # the independent closed-form Farkas test of forcedist.general: L(y) = +inf
    assert lower_bound(problem, y) == np.inf
    assert y @ problem.wrench > 0
    for c in problem.contacts:
        v = y[:3] + np.cross(y[3:], c.position)
        vn = v @ c.normal
        assert np.linalg.norm(v - vn * c.normal) * c.mu < vn


def test_phase_one_verdict_matches_the_conic_path_on_random_stances():
    rng = np.random.default_rng(11)
    decided = 0
    for _ in range(25):
        pos = rng.uniform(-1, 1, (3, 3)) * [1, 1, 0.2]
        nrm = np.array([0, 0, 1.0]) + 0.5 * rng.standard_normal((3, 3))
        problem = ContactProblem.from_arrays(
            pos,
            nrm,
            rng.uniform(0.2, 0.9, 3),
            [*(3 * rng.standard_normal(2)), -10.0],
            3 * rng.standard_normal(3),
        )
        a, B, ps, w, *_ = _scaled(problem)
        one = phase_one(a, B, problem.normals[None], problem.mu[None], w, ps)
        reference = solve_general(problem).feasible
        # never a wrong verdict; an undecided stance goes to the conic path
        assert not (one.feasible[0] and not reference)
        assert not (one.infeasible[0] and reference)
        decided += bool(one.feasible[0] or one.infeasible[0])
    assert decided >= 22
