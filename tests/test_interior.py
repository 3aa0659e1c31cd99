"""The conic interior point kernel (forcedist.interior) against an independent conic oracle.

Oracle: ``tests/_conic_oracle.py`` (``oracle_s_star``: cvxpy + Clarabel bisection, its own frames,
cones and rows). For random 4-, 6-, 8- and 20-contact stances of the standard and the hard family
(benchmarks/stance_families.py), with cables, linear limits, saturated cones and priorities over
three decades: the verdict must equal the oracle's and s* agree to 1e-6 (relative to max(1, s*));
every answer re-certified in the problem's units by forcedist.exact.verify_certificate (optimal:
forces in exact equilibrium inside their cones at s* and inside every limit, the dual bound
within 1e-6; infeasible: a separating wrench). The issue's two-cable stance and the paper's
example with mu_1 = 0 must be exact to 1e-7.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from _conic_oracle import oracle_s_star

from forcedist import interior
from forcedist.exact import solve_exact, solve_interior_one, verify_certificate
from forcedist.interior import INFEASIBLE, OPTIMAL, UNDECIDED, ZERO, solve_interior
from forcedist.paper_example import paper_problem
from forcedist.problem import ContactProblem

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from stance_families import hard, problems, standard

TOL = 1e-6

CABLE_CASE = json.loads(
    '{"contacts":[{"position":[2.29,3.18,1.06],"normal":[-0.22,0.49,0.84],"mu":0.0},'
    '{"position":[-2.57,-0.72,1.6],"normal":[0.0,-0.38,0.92],"mu":0.0},'
    '{"position":[0.45,-2.52,-4.05],"normal":[0.36,0.46,0.81],"mu":0.83},'
    '{"position":[1.46,-3.76,-4.4],"normal":[0.45,-0.21,0.87],"mu":0.83,"priority":3.0},'
    '{"position":[2.81,-3.6,-4.04],"normal":[0.19,0.47,0.86],"mu":0.45},'
    '{"position":[2.16,-0.03,-4.12],"normal":[0.0,0.0,1.0],"mu":0.59,"priority":3.0}],'
    '"wrench":{"force":[-0.53,-0.27,-7.48],"moment":[15.03,7.06,-1.26]}}'
)


def _check(problem, result, opening="angle"):
    """The result against the oracle; returns whether it was feasible."""
    oracle = oracle_s_star(problem, opening)
    assert result.feasible == (oracle is not None), (oracle, result.extras.get("certificate"))
    assert verify_certificate(problem, result), result.extras["certificate"]
    if oracle is not None:
        s = result.opening_scale
        assert abs(s - oracle) <= TOL * max(1.0, s), (s, oracle)
    return oracle is not None


def _batch(problems_):
    arr = lambda f: np.array([f(p) for p in problems_])  # noqa: E731
    return solve_interior(
        arr(lambda p: p.positions),
        arr(lambda p: p.normals),
        arr(lambda p: p.mu),
        arr(lambda p: p.priorities),
        arr(lambda p: p.force),
        arr(lambda p: p.moment),
    )


@pytest.mark.parametrize(
    ("family", "k", "count"),
    [(standard, 4, 10), (hard, 4, 12), (standard, 6, 8), (hard, 6, 8), (hard, 8, 6)],
)
def test_kernel_agrees_with_the_oracle(family, k, count):
    stances = family(count, k, 40 + k)
    batch = _batch(problems(stances))
    decided = 0
    for i, problem in enumerate(problems(stances)):
        if batch.status[i] == UNDECIDED:
            continue
        decided += 1
        oracle = oracle_s_star(problem)
        assert (batch.status[i] in (OPTIMAL, ZERO)) == (oracle is not None), i
        if oracle is not None:
            assert abs(batch.opening_scale[i] - oracle) <= TOL * max(1.0, oracle), i
            assert batch.lower[i] <= oracle + 1e-9 and batch.opening_scale[i] >= oracle - 1e-9
    assert decided >= 0.7 * count  # what it leaves goes to the general path (test below)
    for problem in problems(stances)[:4]:  # and the single-stance dispatcher, every stance
        _check(problem, solve_exact(problem))


@pytest.mark.slow
def test_twenty_contacts():
    for problem in problems(hard(3, 20, 7)) + problems(standard(2, 20, 8)):
        _check(problem, solve_exact(problem))


def test_cables_at_every_k():
    rng = np.random.default_rng(3)
    found = 0
    for k, cables in ((4, 1), (6, 2), (8, 3)):
        for problem in problems(standard(6, k, 60 + k)):
            mu = problem.mu.copy()
            mu[rng.choice(k, cables, replace=False)] = 0.0
            q = ContactProblem.from_arrays(
                problem.positions,
                problem.normals,
                mu,
                problem.force,
                problem.moment,
                problem.priorities,
            )
            found += _check(q, solve_exact(q))
    assert found >= 4


def test_the_two_cable_stance_of_the_issue_is_exact():
    problem = ContactProblem.from_dict(CABLE_CASE)
    result = solve_exact(problem)
    oracle = oracle_s_star(problem, tol=1e-11)
    assert result.feasible and result.bounded
    assert abs(result.opening_scale - oracle) <= 1e-7  # was Infinity before the kernel
    assert abs(result.opening_scale - 0.7522) <= 1e-4
    assert verify_certificate(problem, result)
    cert = result.extras["certificate"]
    assert cert["upper"] - cert["lower"] <= 1e-9


@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_the_paper_example_with_a_cable_is_exact(opening):
    base = paper_problem()
    problem = ContactProblem.from_arrays(
        base.positions, base.normals, [0.0, 0.32, 0.15], base.force, base.moment
    )
    result = solve_exact(problem, opening=opening)
    oracle = oracle_s_star(problem, opening, tol=1e-11)
    assert abs(result.opening_scale - oracle) <= 1e-7
    assert verify_certificate(problem, result)


def test_saturated_cones_and_priorities_over_decades():
    rng = np.random.default_rng(9)
    saturated = 0
    for problem in problems(hard(10, 4, 90)):
        P = rng.choice([1e-2, 1.0, 10.0, 1e2], problem.num_contacts)
        q = ContactProblem.from_arrays(
            problem.positions, problem.normals, problem.mu, problem.force, problem.moment, P
        )
        result = solve_exact(q)
        if _check(q, result):
            saturated += int(np.any(result.margins[q.mu > 0] == 0.0))
    assert saturated >= 1


def test_limits_are_handled_by_the_kernel():
    from test_force_limits import _limited

    rng = np.random.default_rng(17)
    by_kernel = 0
    for case in range(8):
        problem = _limited(rng, 4 + 2 * (case % 2), (0.5, 0.85, 0.95, 3.0)[case % 4])
        result = solve_interior_one(problem)
        if result is None:
            continue
        by_kernel += 1
        _check(problem, result)
    assert by_kernel >= 6


def test_infeasible_stances_get_a_separating_wrench():
    stances = hard(30, 4, 5)
    batch = _batch(problems(stances))
    infeasible = np.nonzero(batch.status == INFEASIBLE)[0]
    assert infeasible.size >= 5
    for i in infeasible[:5]:
        problem = problems(stances, [i])[0]
        assert oracle_s_star(problem) is None
        assert np.isinf(batch.lower[i])
        result = solve_interior_one(problem)
        assert result is not None and not result.feasible and verify_certificate(problem, result)


def _separates(stances, i, y) -> bool:
    """y = (y_F, y_M) proves stance i infeasible (conic Farkas lemma, problem units): y . w > 0
    and every v_j = y_F + y_M x r_j in the dual of the real cone, mu_j |v_T| <= v_N (then
    sum_j v_j . F_j = -y . w < 0 contradicts v_j . F_j >= 0 for forces inside their cones)."""
    r, n, mu = stances.positions[i], stances.normals[i], stances.mu[i]
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    v = y[:3] + np.cross(y[3:], r)
    vn = np.sum(v * n, axis=-1)
    vt = np.linalg.norm(v - vn[:, None] * n, axis=-1)
    margin = y[:3] @ stances.force[i] + y[3:] @ stances.moment[i]
    return bool(margin > 0 and np.all(mu * vt <= vn))


def test_infeasible_stances_on_a_dual_cone_edge_are_certified_by_the_kernel(monkeypatch):
    """About 1 in 200 infeasible hard stances has its separating wrench on the edge of a
    contact's dual cone: the first solve at t_max (sharp stop) gives a dual just outside it
    (Farkas bound L ~ P_j (1 - 1e-4) instead of +inf), and these stances went to the general
    conic path. The retry with the cones widened by WIDEN_SEPARATE decides them in the kernel;
    without it (WIDEN_SEPARATE = 1) they are left undecided. Every separating wrench is checked
    here by the Farkas inequalities, the edge stances also by the conic oracle."""
    stances = hard(1000, 4, 11)
    unit = stances.normals / np.linalg.norm(stances.normals, axis=-1, keepdims=True)
    args = (stances.positions, unit, stances.mu, stances.priorities, stances.force)
    sol = solve_interior(*args, stances.moment)
    for i in np.nonzero(sol.status == INFEASIBLE)[0]:
        assert _separates(stances, i, sol.dual_wrench[i]), i
    monkeypatch.setattr(interior, "WIDEN_SEPARATE", 1.0)
    plain = solve_interior(*args, stances.moment)
    edge = np.nonzero((plain.status == UNDECIDED) & (sol.status == INFEASIBLE))[0]
    assert edge.size >= 3
    for i in edge[:3]:
        assert oracle_s_star(problems(stances, [i])[0]) is None, i
    # (the widened retry changes nothing else)
    same = plain.status != UNDECIDED
    assert np.array_equal(plain.status[same], sol.status[same])


def test_separating_wrenches_with_an_unused_contact_are_repaired(monkeypatch):
    """An infeasible stance whose separating wrench does not use one contact (v_j = B_j^T y ~
    1e-11 at the IPM's dual, pointing anywhere: Farkas bound finite, e.g. 1.92 for t_max = 2)
    went through 16 more solves to the general path. _repair_wrench moves y by the least-norm
    d that puts such v_j on its cone's axis; the repaired wrench passes the Farkas
    inequalities. Without the repair (identity) these stances stay undecided."""
    picked = [standard(1500, 4, 31).take([556, 1037]), standard(1500, 4, 32).take([729, 771])]
    stances = type(picked[0])(*(np.concatenate(a) for a in zip(*picked, strict=True)))
    unit = stances.normals / np.linalg.norm(stances.normals, axis=-1, keepdims=True)
    args = (stances.positions, unit, stances.mu, stances.priorities, stances.force)
    sol = solve_interior(*args, stances.moment)
    assert np.all(sol.status == INFEASIBLE)
    for i in range(len(stances)):
        assert _separates(stances, i, sol.dual_wrench[i]), i
    assert oracle_s_star(problems(stances, [0])[0]) is None
    monkeypatch.setattr(interior, "_repair_wrench", lambda g, y, zeta: y)
    assert np.all(solve_interior(*args, stances.moment).status == UNDECIDED)


@pytest.mark.parametrize(
    ("k", "picks"),
    [(20, [(40, 22, 35), (40, 23, 13)]), (16, [(60, 34, 55)])],
)
def test_many_contact_stances_with_zero_opening_are_decided_by_the_kernel(k, picks):
    """Many feet whose normal forces alone carry the load (s* = 0), which the batch's
    least-squares test (forcedist.zero_opening, minimum norm) misses with a 10- to
    14-dimensional null space, and whose interior search does not settle: the phase one at
    t_max runs to the squeeze cap (internal forces without bound) and does not converge
    (k = 20), or the search's bracket stays open away from 0 (k = 16). The kernel's rays-only
    solve, tried on every stance still undecided, decides them (they went to the general path,
    which answered s* ~ 1e-10 to 2e-9 uncertified). Oracle: the forces are along the normals,
    nonnegative and in equilibrium, so the opening 0 is feasible and s* = 0."""
    from forcedist.units import scale_stances
    from forcedist.zero_opening import normal_only_solution

    picked = [hard(n, k, seed).take([i]) for n, seed, i in picks]
    stances = type(picked[0])(*(np.concatenate(a) for a in zip(*picked, strict=True)))
    unit = stances.normals / np.linalg.norm(stances.normals, axis=-1, keepdims=True)
    sol = solve_interior(
        stances.positions, unit, stances.mu, stances.priorities, stances.force, stances.moment
    )
    pos_s, _f, _m, w_s, *_ = scale_stances(stances.positions, stances.force, stances.moment)
    assert not np.any(normal_only_solution(pos_s, unit, w_s)[0])
    assert np.all(sol.status == ZERO) and np.all(sol.opening_scale == 0.0)
    for i in range(len(stances)):
        F = sol.forces[i]
        along = np.sum(F * unit[i], axis=-1)
        load = np.linalg.norm(stances.force[i]) + np.linalg.norm(stances.moment[i])
        assert np.max(np.linalg.norm(F - along[:, None] * unit[i], axis=-1)) <= 1e-12 * load
        assert np.min(along) >= -1e-12 * load
        residual = np.concatenate(
            [F.sum(axis=0) + stances.force[i], np.cross(stances.positions[i], F).sum(axis=0)]
        )
        residual[3:] += stances.moment[i]
        assert np.max(np.abs(residual)) <= 1e-9 * load


@pytest.mark.parametrize("gufunc", [True, False])
def test_safe_solve_answers_nan_only_for_singular_blocks(monkeypatch, gufunc):
    """A stack with exactly singular blocks (np.linalg.solve raises for the whole stack): the
    other blocks get their own solution, the singular ones NaN, by numpy's solve gufunc and by
    the fallback without it."""
    if not gufunc:
        monkeypatch.setattr(interior, "_STACKED_SOLVE", None)
    rng = np.random.default_rng(23)
    A = rng.standard_normal((7, 5, 5)) + 5.0 * np.eye(5)
    A[2, :, 1] = 0.0  # a zero column
    A[5, 3] = 0.0  # a zero row
    b = rng.standard_normal((7, 5))
    x = interior._safe_solve(A, b)
    for i in range(7):
        if i in (2, 5):
            assert np.all(np.isnan(x[i])), i
        else:
            assert np.array_equal(x[i], np.linalg.solve(A[i], b[i])), i
            assert np.max(np.abs(A[i] @ x[i] - b[i])) <= 1e-12 * np.max(np.abs(b[i])) + 1e-12


@pytest.mark.parametrize(
    ("family", "k", "count"), [(hard, 4, 60), (standard, 6, 30), (hard, 20, 8)]
)
def test_a_stance_gets_the_same_bits_alone_and_in_a_batch(family, k, count):
    """Each stance's arithmetic is its own (the stances of a batch are stepped together, each
    at its own stage of its own search): solved alone, in a smaller batch in another order or in
    the whole batch, a stance gets the same status, iterations and s* to the last bit. Cables
    and limit rows included (the limited kernel runs the same steps with more rows)."""
    stances = family(count, k, 70 + k)
    mu = stances.mu.copy()
    mu[::5, 0] = 0.0  # a cable in every fifth stance
    G = np.zeros((count, k, 2, 3))
    G[..., 0, :] = stances.normals  # max_force: n . F <= 12 N on every contact
    b = np.ones((count, k, 2))
    b[..., 0] = 12.0

    def solve(idx, limited):
        return solve_interior(
            stances.positions[idx],
            stances.normals[idx],
            mu[idx],
            stances.priorities[idx],
            stances.force[idx],
            stances.moment[idx],
            limit_matrices=G[idx] if limited else None,
            limit_bounds=b[idx] if limited else None,
        )

    for limited in (False, True):
        whole = solve(np.arange(count), limited)
        parts = [np.array([count - 1]), np.arange(count - 2, 0, -3), np.array([0, 1])]
        for idx in parts:
            part = solve(idx, limited)
            assert np.array_equal(part.status, whole.status[idx]), (limited, idx)
            assert np.array_equal(part.iterations, whole.iterations[idx]), (limited, idx)
            assert np.array_equal(part.opening_scale, whole.opening_scale[idx], equal_nan=True)
            assert np.array_equal(part.forces, whole.forces[idx], equal_nan=True)


def _tethered_slope() -> ContactProblem:
    """The tethered-slope stance with the front-left foot lifted (planner, issue 14): five
    hexapod feet, mu 0.7, six torque-limit rows each, and the tether as a cable (mu = 0,
    max_force 16 N)."""
    path = Path(__file__).parent / "problem_files" / "tethered_slope_lf_lifted.json"
    return ContactProblem.from_dict(json.loads(path.read_text()))


def test_the_tethered_slope_stance_is_certified_and_finite():
    # was feasible with s* = inf and an uncertified bracket [0.71917, inf] (the polish took two
    # nearly unloaded feet for loaded ones; the general path's projection gave the cable a
    # tangential part)
    problem = _tethered_slope()
    oracle = oracle_s_star(problem, tol=1e-10)
    for result in (solve_exact(problem), solve_interior_one(problem)):
        assert result is not None and result.feasible and result.bounded
        assert result.extras["certified"] is True
        assert verify_certificate(problem, result)
        assert abs(result.opening_scale - oracle) <= 1e-7, (result.opening_scale, oracle)
        assert problem.limit_violation(result.forces) <= 1e-9 * problem.load_scale
        cable = result.forces[5]
        assert np.linalg.norm(np.cross(cable, problem.normals[5])) <= 1e-9 * problem.load_scale
    assert solve_exact(problem).extras["solver"] == "interior"


def _tethered_stance(rng, k: int) -> ContactProblem:
    """A random tethered climb (what the planner's tethered scenarios ask): k feet on a plane
    tilted 15-70 deg about a horizontal axis (normals perturbed, mu 0.4-0.9), the weight
    10-30 N at a CoM near the origin above the feet, each foot with torque-like rows
    +-J_i F <= tau_max +- g (J_i ~ 0.1 m random, tau_max 1-6 N m, g ~ 0.3 N m), and 1-2 cables
    (mu = 0) from near the CoM up the slope with a tension cap of 0.2-1.5 x the weight."""
    alpha = rng.uniform(np.radians(15), np.radians(70))
    axis = rng.standard_normal(3)
    axis[2] = 0.0
    axis /= np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(alpha) * K + (1 - np.cos(alpha)) * K @ K  # Rodrigues
    if rng.random() < 0.5:
        angle = np.sort(rng.uniform(0, 2 * np.pi, k))
    else:
        angle = np.linspace(0, 2 * np.pi, k, endpoint=False) + rng.normal(0, 0.2, k)
    radius = rng.uniform(0.15, 0.3, k)
    local = np.stack(
        [radius * np.cos(angle), radius * np.sin(angle), rng.normal(0, 0.01, k) - 0.12], -1
    )
    normals = np.tile(R[:, 2], (k, 1)) + rng.normal(0, 0.05, (k, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    positions, normals, mu = list(local @ R.T), list(normals), list(rng.uniform(0.4, 0.9, k))
    weight = rng.uniform(10, 30)
    force = np.array([0.0, 0.0, -weight])
    moment = np.cross(rng.normal(0, 0.03, 3), force)
    caps: list = [None] * k
    for _cable in range(int(rng.integers(1, 3))):
        d = R @ np.array([rng.uniform(0.3, 1), rng.normal(0, 0.4), rng.uniform(0.1, 0.6)])
        d /= np.linalg.norm(d)
        d[2] = abs(d[2])
        positions.append(rng.normal(0, 0.05, 3))
        normals.append(d)
        mu.append(0.0)
        caps.append(weight * rng.uniform(0.2, 1.5))
    mats: list = [None] * len(mu)
    bounds: list = [None] * len(mu)
    for i in range(k):
        J = rng.standard_normal((3, 3)) * 0.1
        g = rng.normal(0, 0.3, 3)
        tau = rng.uniform(1.0, 6.0)
        mats[i], bounds[i] = np.vstack([J, -J]), np.concatenate([tau + g, tau - g])
    return ContactProblem.from_arrays(
        np.array(positions),
        np.array(normals),
        np.array(mu),
        force,
        moment,
        np.ones(len(mu)),
        max_forces=caps,
        limit_matrices=mats,
        limit_bounds=bounds,
    )


def test_tethered_stances_are_finite_and_certified():
    """Property (fixed seed, 90 random tethered climbs, k = 4-6 feet + 1-2 capped cables + torque
    rows): every answer is certified, every feasible one has a finite s* and finite forces
    inside the limits with the cables along their directions; the first feasible ones against
    the oracle. (Before the fix, stance 88 of this seed came back uncertified from the general
    path.)"""
    rng = np.random.default_rng(2)
    feasible = 0
    for case in range(90):
        problem = _tethered_stance(rng, (4, 5, 6)[case % 3])
        result = solve_exact(problem)
        assert result.extras["certified"] is True, (case, result.extras.get("uncertified_reason"))
        assert verify_certificate(problem, result), case
        if not result.feasible:
            continue
        feasible += 1
        assert np.isfinite(result.opening_scale) and np.all(np.isfinite(result.forces))
        assert problem.limit_violation(result.forces) <= 1e-9 * problem.load_scale
        cables = problem.mu == 0.0
        sideways = np.cross(result.forces[cables], problem.normals[cables])
        assert np.max(np.abs(sideways)) <= 1e-9 * problem.load_scale
        if feasible <= 6:
            _check(problem, result)
    assert feasible >= 20


@pytest.mark.parametrize(
    "name",
    ["chimney_lift_torque_rows", "incline_four_feet_torque_rows", "tethered_slope_lf_lifted"],
)
def test_planner_stances_with_torque_rows_are_decided_by_the_kernel(name):
    """Stances the planner evaluated (chimney: three feet on two walls, the squeeze bounded only
    by the XM430/solo torque rows, s* ~ 0.99 near saturation; incline: four feet whose optimum
    is not unique; tethered slope) are decided by the interior kernel with a checked
    certificate (they went to the general conic path, 1-3 s each), and agree with the oracle."""
    path = Path(__file__).parent / "problem_files" / f"{name}.json"
    problem = ContactProblem.from_dict(json.loads(path.read_text()))
    result = solve_exact(problem)
    assert result.extras["solver"] == "interior" and result.extras["certified"] is True
    _check(problem, result)
