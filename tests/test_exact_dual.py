"""forcedist.exact_dual: support points (brute force), derivatives (finite differences), and
agreement with the existing certified solver (solve_batch with the dual path disabled).

Tolerances: support values 1e-6 relative to brute force on 400k boundary samples; derivatives
1e-5 relative to central differences; s* agreement 1e-8 with the oracle (whose own bracket is
~1e-8, see the module's benchmarks) and a certified bracket U(f) - L(y) <= 1e-10 on every stance
the dual path answers; equilibrium residual <= 1e-9 x load.
"""

from __future__ import annotations

import numpy as np
import pytest
from _stances import random_stances as _random_stances

from forcedist.batch import solve_batch
from forcedist.exact import solve_exact, verify_certificate
from forcedist.exact3 import component_parametrisation
from forcedist.exact_dual import plane_frame, solve_dual, support_points
from forcedist.general import lower_bound, upper_bound
from forcedist.problem import ContactProblem

PAPER = dict(
    positions=[[4.0, 4.0, -3.9], [-4.0, 4.1, -4.0], [0.0, -4.0, -4.1]],
    normals=[[-0.577, -0.577, 0.577], [0.667, -0.333, 0.667], [0.0, 0.707, 0.707]],
    mu=[0.2, 0.32, 0.15],
    force=[0.0, 0.1, -8.0],
    moment=[2.0, 0.1, 0.0],
)


def section(alpha, tau, d=1.0, samples=400_000):
    """Plane e = z, P = [x y]; cone axis n tilted by alpha from e about y; boundary samples g."""
    n = np.array([np.sin(alpha), 0.0, np.cos(alpha)])
    t1 = np.array([np.cos(alpha), 0.0, -np.sin(alpha)])
    t2 = np.array([0.0, 1.0, 0.0])
    psi = np.linspace(0, 2 * np.pi, samples, endpoint=False)
    ray = np.cos(tau) * n + np.sin(tau) * (np.cos(psi)[:, None] * t1 + np.sin(psi)[:, None] * t2)
    ez = ray[:, 2]
    keep = ez > 1e-9
    g = (d / ez[keep])[:, None] * ray[keep, :2]
    return n, g


def support(n, tau, d, v, derivatives=False):
    n_p = np.broadcast_to(n[:2], v.shape).copy()
    b = np.full(v.shape[:-1], n[2])
    return support_points(
        v,
        n_p,
        b,
        np.full(v.shape[:-1], d),
        np.full(v.shape[:-1], 1 / np.sin(tau) ** 2),
        derivatives,
    )


@pytest.mark.parametrize(
    "alpha,tau,kind",
    [(0.3, 0.4, "ellipse"), (np.pi / 2 - 0.4, 0.4, "parabola"), (1.2, 0.5, "hyperbola")],
)
def test_support_points_match_brute_force(alpha, tau, kind):
    d = 1.3
    n, g = section(alpha, tau, d)
    rng = np.random.default_rng(0)
    ang = rng.uniform(0, 2 * np.pi, 64)
    v = np.stack([np.cos(ang), np.sin(ang)], -1)
    sp = support(n, tau, d, v)
    brute = (g @ v.T).max(axis=0)
    if kind == "ellipse":
        assert np.all(sp.valid)
    else:
        assert np.any(~sp.valid) and np.any(sp.valid)
    for j in range(len(v)):
        if sp.valid[j]:
            assert abs(sp.h[j] - brute[j]) <= 1e-6 * max(1.0, abs(brute[j]))
            assert abs(v[j] @ sp.g[j] - sp.h[j]) <= 1e-12 * max(1.0, abs(sp.h[j]))
            # the support point is on the cone boundary at angle tau, with d as e-component
            F = np.array([sp.g[j, 0], sp.g[j, 1], d])
            assert abs(np.arccos(F @ n / np.linalg.norm(F)) - tau) <= 1e-10
            assert sp.lam[j] > 0
        else:
            assert sp.h[j] == np.inf
            assert brute[j] > 100.0  # the sampled branch runs off in this direction (h = O(1))


def test_support_derivatives_match_finite_differences():
    rng = np.random.default_rng(1)
    for alpha, tau in ((0.3, 0.4), (1.2, 0.5), (0.8, 0.3)):
        n = np.array([np.sin(alpha), 0.0, np.cos(alpha)])
        checked = 0
        for _ in range(20):
            a = rng.uniform(0, 2 * np.pi)
            v = np.array([[np.cos(a), np.sin(a)]]) * rng.uniform(0.5, 2)
            sp = support(n, tau, 0.9, v, derivatives=True)
            if not sp.valid[0]:
                continue
            eps = 1e-6
            for k in range(2):
                dv = np.zeros_like(v)
                dv[0, k] = eps
                fd = (support(n, tau, 0.9, v + dv).g - support(n, tau, 0.9, v - dv).g) / (2 * eps)
                assert np.allclose(sp.hess[0, :, k], fd[0], rtol=1e-5, atol=1e-6)
            c = 1 / np.sin(tau) ** 2
            n_p, b, d = n[None, :2], np.array([n[2]]), np.array([0.9])
            gp = support_points(v, n_p, b, d, np.array([c * (1 + 1e-7)])).g
            gm = support_points(v, n_p, b, d, np.array([c * (1 - 1e-7)])).g
            assert np.allclose(sp.dg_dc[0], (gp - gm)[0] / (2e-7 * c), rtol=1e-5, atol=1e-6)
            checked += 1
        assert checked >= 5


def random_stances(N, seed):
    return _random_stances(
        N,
        3,
        seed,
        jitter=0.4,
        radius=(0.5, 1.3),
        z_sigma=0.2,
        max_tilt=0.6,
        mu=(0.3, 1.0),
        priorities=(0.5, 1.0, 2.0, 3.0),
        weight=(1.0, 30.0),
        lateral=0.2,
    )


def test_plane_frame_fixed_normal_components_and_target():
    pos, nrm, mu, force, moment, P = random_stances(50, 2)
    fr = plane_frame(pos, nrm, force, moment)
    a, _B = component_parametrisation(pos, force, moment)
    # Eq. (5): the e-components are fixed, the same as the paper's F_Cid (up to orientation)
    assert np.allclose(fr.d, np.einsum("nkd,nd->nk", a, fr.e_delta), atol=1e-12)
    # any g with sum L_i g_i = T gives forces in equilibrium
    rng = np.random.default_rng(3)
    for i in range(50):
        g = rng.standard_normal((3, 2))
        rho = fr.rho[i]
        Lg = np.array(
            [g[:, 0].sum(), g[:, 1].sum(), np.sum(rho[:, 0] * g[:, 1] - rho[:, 1] * g[:, 0])]
        )
        g[0, :] += (fr.target[i] - Lg)[:2]  # fix the force sum with g_1
        Lg = np.array([np.sum(rho[:, 0] * g[:, 1] - rho[:, 1] * g[:, 0])])
        # fix the moment with g_2, g_3 along the edge normal (keeps the force sum)
        edge = rho[2] - rho[1]
        perp = np.array([-edge[1], edge[0]])
        x = (fr.target[i, 2] - Lg[0]) / (edge[0] * perp[1] - edge[1] * perp[0])
        g[2] += x * perp
        g[1] -= x * perp
        F = fr.d[i][:, None] * fr.e_delta[i] + g @ fr.basis[i].T
        problem = ContactProblem.from_arrays(pos[i], nrm[i], mu[i], force[i], moment[i], P[i])
        assert np.max(np.abs(problem.residual(F))) <= 1e-12 * (1 + problem.load_scale)


@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_agrees_with_existing_solver_on_random_stances(opening):
    pos, nrm, mu, force, moment, P = random_stances(400, 7 if opening == "angle" else 8)
    with_dual = solve_batch(pos, nrm, mu, force, moment, P, opening=opening)
    oracle = solve_batch(pos, nrm, mu, force, moment, P, opening=opening, use_dual=False)
    assert not np.any(oracle.via_dual)
    assert np.array_equal(with_dual.feasible, oracle.feasible)
    f = oracle.feasible
    ds = with_dual.opening_scale - oracle.opening_scale
    # the oracle's fast path is exact to ~1e-9; its Clarabel fallback brackets s* to ~1e-7
    exact = f & (oracle.method == "newton")
    assert np.max(np.abs(ds[exact])) <= 1e-8
    bisect = f & (oracle.method == "general")
    assert np.all(np.abs(ds[bisect]) <= 1e-6)
    assert np.all(ds[bisect & with_dual.via_dual] <= 1e-9)  # the dual answer is certified
    used = np.nonzero(with_dual.via_dual & with_dual.feasible)[0]
    assert used.size >= 0.9 * np.sum(f & (with_dual.method != "zero"))
    n_inactive = n_saturated = 0
    for i in used:
        problem = ContactProblem.from_arrays(pos[i], nrm[i], mu[i], force[i], moment[i], P[i])
        F = with_dual.forces[i]
        s = with_dual.opening_scale[i]
        assert np.max(np.abs(problem.residual(F))) <= 1e-9 * problem.load_scale
        assert abs(upper_bound(problem, F, opening) - s) <= 1e-12 * max(1.0, s)
        # active cones on their intermediate cone at s* (saturated: the real cone), at most
        # one inactive contact strictly inside it
        lam = with_dual.cone_multipliers[i]
        assert np.all(lam >= 0) and np.sum(lam == 0) <= 1
        mu_star = with_dual.mu_star[i]
        Nn = np.sum(F * problem.normals, axis=1)
        tang = np.linalg.norm(F - Nn[:, None] * problem.normals, axis=1)
        on = lam > 0
        assert np.allclose(tang[on], mu_star[on] * Nn[on], rtol=1e-9)
        assert np.all(tang[~on] < mu_star[~on] * Nn[~on])
        n_inactive += int(np.any(~on))
        n_saturated += int(np.any(s >= problem.priorities))
        # the dual wrench proves s* >= L(y) = s* (bracket to round-off)
        y = with_dual.dual_wrench[i]
        assert lower_bound(problem, y, None, opening, strict=False) >= s - 1e-10 * max(1.0, s)
    assert n_inactive >= 30 and n_saturated >= 30


def test_dual_wrench_is_the_kkt_multiplier():
    pos, nrm, mu, force, moment, P = random_stances(150, 11)
    sol = solve_dual(pos, nrm, mu, P, force, moment, "angle")  # unscaled units work too
    assert np.sum(sol.certified) >= 15
    for i in np.nonzero(sol.certified)[0]:
        y = sol.dual_wrench[i]
        F = sol.forces[i]
        v = y[:3] + np.cross(y[3:], pos[i])  # A_i^T y
        N = np.sum(F * nrm[i], axis=1)
        t = F - N[:, None] * nrm[i]
        rho = np.linalg.norm(t, axis=1)
        grad = (N[:, None] * t / rho[:, None] - rho[:, None] * nrm[i]) / (rho**2 + N**2)[:, None]
        lam = sol.lam[i]
        assert np.allclose(v, -lam[:, None] * grad, atol=1e-9 * np.abs(v).max())
        tau_prime = np.where(sol.s[i] >= P[i], 0.0, np.arctan(mu[i]) / P[i])  # saturated: 0
        assert abs(np.sum(lam * tau_prime) - 1.0) <= 1e-12
        w = np.concatenate([force[i], moment[i]])
        assert abs(y @ w) <= 1e-9 * np.linalg.norm(y) * np.linalg.norm(w)
        assert abs(sol.lower[i] - sol.s[i]) <= 1e-10 * max(1.0, sol.s[i])


@pytest.mark.parametrize("opening", ["friction", "angle"])
def test_paper_example(opening):
    problem = ContactProblem.from_arrays(**PAPER)
    batch = solve_batch(
        problem.positions[None],
        problem.normals[None],
        problem.mu[None],
        problem.force[None],
        problem.moment[None],
        opening=opening,
    )
    assert batch.via_dual[0]
    result = solve_exact(problem, opening)
    assert abs(result.opening_scale - batch.opening_scale[0]) <= 1e-12
    assert verify_certificate(problem, result, tol=1e-10)
    assert result.extras["certificate"]["kind"] == "kkt"
    oracle = solve_batch(
        problem.positions[None],
        problem.normals[None],
        problem.mu[None],
        problem.force[None],
        problem.moment[None],
        opening=opening,
        use_dual=False,
    )
    assert abs(oracle.opening_scale[0] - result.opening_scale) <= 1e-9
    if opening == "friction":
        assert abs(result.opening_scale - 0.595540) <= 5e-7


def test_scaled_and_moved_problem_gives_the_same_opening():
    pos, nrm, mu, force, moment, P = random_stances(150, 13)
    base = solve_dual(pos, nrm, mu, P, force, moment, "angle")
    R = np.linalg.qr(np.random.default_rng(4).standard_normal((3, 3)))[0]
    t = np.array([0.3, -2.0, 1.0])
    pos2 = pos @ R.T + t
    force2 = 7.0 * force @ R.T
    moment2 = 7.0 * moment @ R.T + np.cross(t, force2)
    moved = solve_dual(pos2, nrm @ R.T, mu, P, force2, moment2, "angle")
    both = base.certified & moved.certified
    assert np.sum(both) >= 0.8 * np.sum(base.certified) and np.sum(both) >= 10
    assert np.allclose(base.s[both], moved.s[both], atol=1e-10)
    assert np.allclose(7.0 * base.forces[both] @ R.T, moved.forces[both], atol=1e-8 * 7 * 30)


def infeasible_result(problem, y, opening):
    """The ForceDistribution of an infeasible verdict, as forcedist.exact builds it."""
    from forcedist.result import ForceDistribution

    extras = {
        "solver": "newton",
        "certificate": {
            "kind": "separating_wrench",
            "dual_wrench": list(map(float, y)),
            "cap_multipliers": [0.0] * problem.num_contacts,
        },
    }
    return ForceDistribution(
        False, "exact", opening, None, problem.mu.copy(), None, None, True, extras
    )


@pytest.mark.parametrize("opening,seed", [("angle", 21), ("friction", 22)])
def test_infeasible_verdicts_agree_and_certificates_verify(opening, seed):
    """Same feasibility as the old path on every stance; every infeasible verdict of the dual
    path carries a separating wrench that verify_certificate accepts (L(y) = +inf): y . w > 0
    and A_i^T y inside the dual of every real cone."""
    pos, nrm, mu, force, moment, P = random_stances(400, seed)
    with_dual = solve_batch(pos, nrm, mu, force, moment, P, opening=opening)
    oracle = solve_batch(pos, nrm, mu, force, moment, P, opening=opening, use_dual=False)
    assert np.array_equal(with_dual.feasible, oracle.feasible)
    infeasible = ~oracle.feasible
    assert np.sum(infeasible) >= 100
    dual_no = with_dual.via_dual & ~with_dual.feasible
    # the dual path decides (nearly) every infeasible stance itself
    assert np.sum(dual_no) >= 0.97 * np.sum(infeasible)
    sol = solve_dual(pos, nrm, mu, P, force, moment, opening)
    assert not np.any(sol.infeasible & sol.certified)
    assert np.array_equal(sol.infeasible, dual_no)
    # some separations come from the ascent (every section non-empty), not the closed form
    fr = plane_frame(pos, nrm / np.linalg.norm(nrm, axis=-1, keepdims=True), force, moment)
    assert np.sum(dual_no & np.all(fr.d > 0, axis=-1)) >= 1
    assert np.sum(dual_no & np.any(fr.d < 0, axis=-1)) >= 50
    for i in np.nonzero(dual_no)[0]:
        problem = ContactProblem.from_arrays(pos[i], nrm[i], mu[i], force[i], moment[i], P[i])
        y = with_dual.dual_wrench[i]
        assert y @ problem.wrench > 0
        assert lower_bound(problem, y, None, opening) == np.inf
        assert verify_certificate(problem, infeasible_result(problem, y, opening))
        assert with_dual.certified[i] and with_dual.method[i] == "newton"


def test_empty_section_and_hyperbolic_section_decided():
    """d_i < 0 with e inside the dual of cone i: the plane F . e = d_i misses the cone (empty
    section, closed-form certificate with u = 0); d_i < 0 with a hyperbolic section: the
    support function of the branch (upper root) and the ascent decide it."""
    base = dict(
        positions=[[1.0, 0.0, 0.0], [-0.5, 0.8, 0.0], [-0.5, -0.8, 0.0]],
        normals=[[0.0, 0.0, 1.0]] * 3,
        mu=[0.5, 0.5, 0.5],
    )
    # weight far outside the support triangle: contact 1 would have to pull (d_1 < 0)
    problem = ContactProblem.from_arrays(
        **base, force=[0.0, 0.0, -10.0], moment=np.cross([-3.0, 0.0, 0.0], [0.0, 0.0, -10.0])
    )
    args = [a[None] for a in (problem.positions, problem.normals, problem.mu)]
    sol = solve_dual(*args, problem.priorities[None], problem.force[None], problem.moment[None])
    assert sol.infeasible[0]
    assert verify_certificate(problem, infeasible_result(problem, sol.dual_wrench[0], "angle"))
    fr = plane_frame(*args[:2], problem.force[None], problem.moment[None])
    assert fr.d[0, 0] < 0
    # hyperbolic section: contact 1 tilted by more than 90 deg - phi from the plane normal
    tilt = np.pi / 2 - np.arctan(0.5) + 0.3
    n1 = [np.sin(tilt), 0.0, np.cos(tilt)]
    problem = ContactProblem.from_arrays(
        positions=base["positions"],
        normals=[n1, [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]],
        mu=base["mu"],
        force=[0.0, 0.0, -10.0],
        moment=np.cross([-3.0, 0.0, 0.0], [0.0, 0.0, -10.0]),
    )
    args = [a[None] for a in (problem.positions, problem.normals, problem.mu)]
    fr = plane_frame(*args[:2], problem.force[None], problem.moment[None])
    assert fr.d[0, 0] < 0
    sol = solve_dual(*args, problem.priorities[None], problem.force[None], problem.moment[None])
    oracle = solve_batch(*args, problem.force[None], problem.moment[None], use_dual=False)
    assert not oracle.feasible[0] and sol.infeasible[0]
    assert verify_certificate(problem, infeasible_result(problem, sol.dual_wrench[0], "angle"))


def test_support_points_of_a_hyperbola_branch_below_the_apex():
    """d < 0: the plane F . e = d cuts the cone in one hyperbola branch (tilt > pi/2 - tau);
    support values and gradients against brute force on the branch's boundary samples, the
    Hessian against central differences."""
    alpha, tau, d = 1.3, 0.5, -0.7
    n = np.array([np.sin(alpha), 0.0, np.cos(alpha)])
    t1 = np.array([np.cos(alpha), 0.0, -np.sin(alpha)])
    t2 = np.array([0.0, 1.0, 0.0])
    psi = np.linspace(0, 2 * np.pi, 400_000, endpoint=False)
    ray = np.cos(tau) * n + np.sin(tau) * (np.cos(psi)[:, None] * t1 + np.sin(psi)[:, None] * t2)
    keep = ray[:, 2] < -1e-9
    g = (d / ray[keep, 2])[:, None] * ray[keep, :2]
    ang = np.random.default_rng(3).uniform(0, 2 * np.pi, 64)
    v = np.stack([np.cos(ang), np.sin(ang)], -1)
    sp = support(n, tau, d, v, derivatives=True)
    assert np.any(sp.valid) and np.any(~sp.valid)
    brute = (g @ v.T).max(axis=0)
    for j in np.nonzero(sp.valid)[0]:
        assert abs(sp.h[j] - brute[j]) <= 1e-6 * max(1.0, abs(brute[j]))
        F = np.array([sp.g[j, 0], sp.g[j, 1], d])
        assert abs(np.arccos(F @ n / np.linalg.norm(F)) - tau) <= 1e-10
        assert sp.lam[j] > 0
        eps = 1e-6
        for k in range(2):
            dv = np.zeros((1, 2))
            dv[0, k] = eps
            fd = support(n, tau, d, v[j : j + 1] + dv).g - support(n, tau, d, v[j : j + 1] - dv).g
            assert np.allclose(sp.hess[j, :, k], fd[0] / (2 * eps), rtol=1e-5, atol=1e-6)
        # h is the support function: gradient = g
        fdh = [
            (support(n, tau, d, v[j : j + 1] + e).h - support(n, tau, d, v[j : j + 1] - e).h)[0]
            / 2e-7
            for e in (np.array([[1e-7, 0.0]]), np.array([[0.0, 1e-7]]))
        ]
        assert np.allclose(fdh, sp.g[j], rtol=1e-5, atol=1e-6)
        c = 1 / np.sin(tau) ** 2
        n_p, b, dd = n[None, :2], np.array([n[2]]), np.array([d])
        gp = support_points(v[j : j + 1], n_p, b, dd, np.array([c * (1 + 1e-7)])).g
        gm = support_points(v[j : j + 1], n_p, b, dd, np.array([c * (1 - 1e-7)])).g
        assert np.allclose(sp.dg_dc[j], (gp - gm)[0] / (2e-7 * c), rtol=1e-5, atol=1e-6)
    for j in np.nonzero(~sp.valid)[0]:
        assert brute[j] > 100.0
