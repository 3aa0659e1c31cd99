"""The fast engine: the paper's parametrisation, derivatives, KKT certification."""

from __future__ import annotations

import numpy as np

from forcedist.component_frame import component_frame
from forcedist.exact3 import _angles, component_parametrisation, interior_point, minimax_newton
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
