"""The exact solver against an independent conic oracle (cvxpy + Clarabel, test-only).

The oracle knows nothing of the project's solvers: for an opening scale s it builds the cones
mu*_i = tan(phi_i min(1, s / P_i)) (angle opening) itself and asks cvxpy whether forces in
equilibrium exist inside them (local-frame variables g_i = (t1, t2, N), SOC(mu*_i N, t)). The
problem is compiled once per number of contacts (cvxpy Parameters). By monotonicity of
feasibility in s, "feasible at s* + d and infeasible at s* - d" (the sign of the largest uniform
cone slack t*, normal forces bounded by 100 x load) proves |s* - s_oracle| <= d;
d = 1e-6 (relative to max(1, s*)). Infeasible stances: the oracle must be infeasible at the real
cones. 510 random stances of 3, 4 and 6 contacts, mixed priorities, tilted normals.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from forcedist.exact import solve_exact
from forcedist.problem import ContactProblem

DELTA = 1e-6


class Oracle:
    """Feasibility of the intermediate cones, compiled once for k contacts."""

    def __init__(self, k: int) -> None:
        self.k = k
        self.G = cp.Parameter((6, 3 * k))
        self.w = cp.Parameter(6)
        self.c = cp.Parameter(k, nonneg=True)
        g = cp.Variable(3 * k)
        self.t = cp.Variable()
        # the largest uniform slack t of the cone constraints (normal forces bounded, so that the
        # problem always has an optimum): feasible iff t* >= 0
        cons = [self.G @ g + self.w == 0, self.t <= 1.0]
        for i in range(k):
            cons.append(cp.SOC(self.c[i] * g[3 * i + 2] - self.t, g[3 * i : 3 * i + 2]))
            cons.append(g[3 * i + 2] <= 100.0)
        self.problem = cp.Problem(cp.Maximize(self.t), cons)

    def load(self, positions, normals, force, moment) -> None:
        centre = positions.mean(axis=0)
        length = float(np.max(np.linalg.norm(positions - centre, axis=1)))
        r = (positions - centre) / length
        M = moment - np.cross(centre, force)
        scale = np.linalg.norm(force) + np.linalg.norm(M) / length
        G = np.zeros((6, 3 * self.k))
        for i in range(self.k):
            n = normals[i] / np.linalg.norm(normals[i])
            helper = np.eye(3)[np.argmin(np.abs(n))]
            e1 = np.cross(n, helper)
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(n, e1)
            R = np.column_stack([e1, e2, n])
            cross = np.array(
                [[0, -r[i, 2], r[i, 1]], [r[i, 2], 0, -r[i, 0]], [-r[i, 1], r[i, 0], 0]]
            )
            G[:3, 3 * i : 3 * i + 3] = R
            G[3:, 3 * i : 3 * i + 3] = cross @ R
        self.G.value = G
        self.w.value = np.concatenate([force, M / length]) / scale

    def feasible(self, tan_open) -> bool:
        self.c.value = np.asarray(tan_open, dtype=float)
        self.problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
        status = self.problem.status
        assert status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE), f"oracle status {status}"
        return float(self.t.value) >= 0.0


def _tan_open(mu, priorities, s):
    return np.tan(np.arctan(mu) * np.clip(s / priorities, 0.0, 1.0))


def random_stance(rng, k):
    base = np.linspace(0, 2 * np.pi, k, endpoint=False)
    ang = base + rng.uniform(-0.3, 0.3, k) + rng.uniform(0, 2 * np.pi)
    rad = rng.uniform(0.6, 1.2, k)
    pos = np.stack([rad * np.cos(ang), rad * np.sin(ang), -0.6 + 0.15 * rng.standard_normal(k)], -1)
    tilt = rng.uniform(0, 0.6, k)
    az = rng.uniform(0, 2 * np.pi, k)
    nrm = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], -1)
    mu = rng.uniform(0.4, 1.0, k)
    P = rng.choice([0.5, 1.0, 1.0, 2.0, 3.0], k)
    W = rng.uniform(5, 20)
    force = np.array([*(0.15 * W * rng.standard_normal(2)), -W])
    com = np.array([*(0.25 * rng.standard_normal(2)), 0.0])
    moment = np.cross(com, force) + 0.05 * W * rng.standard_normal(3)
    return ContactProblem.from_arrays(pos, nrm, mu, force, moment, P)


@pytest.mark.slow
@pytest.mark.parametrize(("k", "count"), [(3, 250), (4, 160), (6, 100)])
def test_agrees_with_cvxpy(k, count):
    rng = np.random.default_rng(1000 + k)
    oracle = Oracle(k)
    verdicts = {"feasible": 0, "infeasible": 0}
    for _ in range(count):
        problem = random_stance(rng, k)
        result = solve_exact(problem, "angle")
        oracle.load(problem.positions, problem.normals, problem.force, problem.moment)
        mu, P = problem.mu, problem.priorities
        if not result.feasible:
            assert not oracle.feasible(mu), "oracle finds a solution the solver missed"
            verdicts["infeasible"] += 1
            continue
        verdicts["feasible"] += 1
        s = result.opening_scale
        d = DELTA * max(1.0, s)
        assert oracle.feasible(_tan_open(mu, P, s + d)), f"oracle infeasible just above s*={s}"
        if s - d > 0:
            assert not oracle.feasible(_tan_open(mu, P, s - d)), f"oracle feasible below s*={s}"
        # the returned forces balance the load and lie in their intermediate cones at s*
        forces = result.forces
        assert np.max(np.abs(problem.residual(forces))) <= 1e-9 * problem.load_scale
        n = problem.normals
        normal = np.sum(forces * n, axis=1)
        tangential = np.linalg.norm(forces - normal[:, None] * n, axis=1)
        assert np.all(
            tangential <= _tan_open(mu, P, s) * normal * (1 + 1e-9) + 1e-12 * problem.load_scale
        )
    assert verdicts["feasible"] >= count // 3 and verdicts["infeasible"] >= 1


def _capped(rng, k):
    """A random stance, feasible without caps, whose first contact is capped at 90 % of the
    normal force the uncapped optimum puts on it (the cap binds, or makes the stance
    infeasible), the others at twice theirs (slack)."""
    while True:
        free = random_stance(rng, k)
        result = solve_exact(free, "angle")
        if result.feasible:
            break
    normal = np.sum(result.forces * free.normals, axis=1)
    caps = np.where(np.arange(k) == 0, 0.9, 2.0) * np.maximum(normal, 1e-3 * free.load_scale)
    return ContactProblem.from_arrays(
        free.positions, free.normals, free.mu, free.force, free.moment, free.priorities, caps
    )


def _cable(rng, k):
    """A random stance whose last contact is a cable (mu = 0: a pull along its direction)."""
    p = random_stance(rng, k)
    mu = p.mu.copy()
    mu[-1] = 0.0
    return ContactProblem.from_arrays(p.positions, p.normals, mu, p.force, p.moment, p.priorities)


@pytest.mark.parametrize("k", [3, 4])
@pytest.mark.parametrize("variant", ["friction opening", "max_force caps", "cable"])
def test_caps_cables_and_friction_opening_agree_with_cvxpy(variant, k):
    """solve_exact against the independent oracle of ``tests/_conic_oracle.py`` (cvxpy +
    Clarabel bisection to 1e-9 with its own frames, cones, caps n_i . F_i <= cap_i and cables as
    rays) beyond the angle opening: the friction opening (mu*_i = mu_i min(1, s / P_i)),
    binding normal-force caps, and a cable. Same verdict; s* within 1e-6 (relative to
    max(1, s*)); the answer certified (verify_certificate), balanced to 1e-9 of the load and
    inside its caps."""
    from _conic_oracle import oracle_s_star

    from forcedist.exact import verify_certificate

    rng = np.random.default_rng(
        {"friction opening": 10, "max_force caps": 20, "cable": 30}[variant] + k
    )
    opening = "friction" if variant == "friction opening" else "angle"
    make = {"friction opening": random_stance, "max_force caps": _capped, "cable": _cable}[variant]
    feasible = capped_above_free = 0
    for case in range(8):
        problem = make(rng, k)
        result = solve_exact(problem, opening)
        oracle = oracle_s_star(problem, opening, tol=1e-9)
        where = (variant, k, case)
        assert result.feasible == (oracle is not None), (*where, result.opening_scale, oracle)
        assert verify_certificate(problem, result), (*where, result.extras.get("certificate"))
        if oracle is None:
            continue
        feasible += 1
        s = result.opening_scale
        assert abs(s - oracle) <= 1e-6 * max(1.0, s), (*where, s, oracle)
        forces = result.forces
        assert np.max(np.abs(problem.residual(forces))) <= 1e-9 * problem.load_scale, where
        normal = np.sum(forces * problem.normals, axis=1)
        caps = np.array([np.inf if c is None else c for c in problem.max_forces], dtype=float)
        assert np.all(normal <= caps * (1 + 1e-9) + 1e-12 * problem.load_scale), where
        if variant == "max_force caps":
            free = ContactProblem.from_arrays(
                problem.positions, problem.normals, problem.mu, problem.force, problem.moment,
                problem.priorities,
            )  # fmt: skip
            capped_above_free += s > solve_exact(free, opening).opening_scale + 1e-6
    assert feasible >= 3, where  # enough feasible stances (else the test proves little)
    if variant == "max_force caps":
        assert capped_above_free >= 2  # the caps bind: they change the optimum
