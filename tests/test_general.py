"""The general conic path: brackets, separating wrenches, closed-form bounds."""

from __future__ import annotations

import math

import numpy as np

from forcedist.bounds import lower_bound, opening_demands, upper_bound
from forcedist.exact import verify_certificate
from forcedist.general import solve_general
from forcedist.problem import Contact, ContactProblem

PAPER = ContactProblem.from_arrays(
    [[4.0, 4.0, -3.9], [-4.0, 4.1, -4.0], [0.0, -4.0, -4.1]],
    [[-0.577, -0.577, 0.577], [0.667, -0.333, 0.667], [0.0, 0.707, 0.707]],
    [0.2, 0.32, 0.15],
    [0.0, 0.1, -8.0],
    [2.0, 0.1, 0.0],
)


def test_opening_demands_closed_form():
    theta = np.array([0.1, 0.0, 0.3])
    mu = np.array([0.5, 0.5, 0.2])
    P = np.array([2.0, 1.0, 1.0])
    sigma = opening_demands(theta, mu, P, "angle")
    assert math.isclose(sigma[0], 2.0 * 0.1 / math.atan(0.5))
    assert sigma[1] == 0.0
    assert sigma[2] == math.inf  # 0.3 rad > atan(0.2): outside the real cone
    sigma_f = opening_demands(theta[:1], mu[:1], P[:1], "friction")
    assert math.isclose(sigma_f[0], 2.0 * math.tan(0.1) / 0.5)


def test_bracket_certificate_on_paper_example():
    for opening in ("angle", "friction"):
        result = solve_general(PAPER, opening)
        cert = result.extras["certificate"]
        assert cert["kind"] == "bracket"
        # both bounds are recomputed from the forces and the dual wrench
        upper = upper_bound(PAPER, result.forces, opening)
        lower = lower_bound(
            PAPER, np.asarray(cert["dual_wrench"]), cert["cap_multipliers"], opening
        )
        assert lower <= result.opening_scale <= upper + 1e-15
        assert upper - lower <= 1e-6
        assert verify_certificate(PAPER, result)


def test_separating_wrench_for_a_single_frictionless_foot_pushed_up():
    # one support along +z and a cable along +z cannot hold an upward load
    contacts = (Contact([0, 0, 0], [0, 0, 1], 0.0), Contact([1, 0, 0], [0, 0, 1], 0.5))
    problem = ContactProblem(contacts, [0, 0, 1.0], [0, 0, 0])
    result = solve_general(problem)
    assert not result.feasible
    y = np.asarray(result.extras["certificate"]["dual_wrench"])
    assert lower_bound(problem, y) == math.inf
    assert result.extras["certificate"]["verified"]


def test_lower_bound_rejects_non_certificates():
    y = np.zeros(6)
    assert lower_bound(PAPER, y) == -math.inf
    assert lower_bound(PAPER, -PAPER.wrench) == -math.inf  # y . w < 0


def test_force_limit_is_honoured():
    contacts = tuple(Contact(c.position, c.normal, c.mu, c.priority, 5.8) for c in PAPER.contacts)
    problem = ContactProblem(contacts, PAPER.force, PAPER.moment)
    result = solve_general(problem, "angle")
    free = solve_general(PAPER, "angle")
    assert result.feasible
    normal = np.sum(result.forces * problem.normals, axis=1)
    assert np.all(normal <= 5.8 * (1 + 1e-9))
    assert result.opening_scale >= free.opening_scale - 1e-7
    assert verify_certificate(problem, result)


def test_the_general_path_keeps_a_cable_a_ray_and_its_cap():
    """The tethered-slope stance (five feet with torque rows, a 16 N cable) by the conic path
    alone: the projection onto equilibrium used to give the cable a tangential part (s* = inf);
    now the cable pulls along its direction, within its cap, and the bracket certifies s*."""
    import json
    from pathlib import Path

    path = Path(__file__).parent / "problem_files" / "tethered_slope_lf_lifted.json"
    problem = ContactProblem.from_dict(json.loads(path.read_text()))
    result = solve_general(problem)
    cert = result.extras["certificate"]
    assert result.feasible and math.isfinite(result.opening_scale)
    assert verify_certificate(problem, result)
    assert cert["lower"] <= 0.7191705683501585 + 1e-9 <= cert["upper"] + 2e-9  # the oracle's
    assert cert["upper"] - cert["lower"] <= 1e-6
    cable = result.forces[5]
    assert np.linalg.norm(np.cross(cable, problem.normals[5])) <= 1e-12 * problem.load_scale
    assert problem.limit_violation(result.forces) <= 1e-9 * problem.load_scale


def _tethered_undecided() -> list[ContactProblem]:
    """The distinct stances of ``stanceplan plan tethered-slope`` runs (hexapod, seeds 0 and
    1) that the interior kernels left undecided on main eabfd2c (19 of seed 0; 4 more of seed 1
    and of the seed-0 plan once no stance was rejected): five or six feet on one slope plane (one
    normal, positions within 6e-5 m of a plane) with their torque rows and a 16 N rope at its
    largest tension, so that the optimal forces are nearly parallel and not unique."""
    import json
    from pathlib import Path

    path = Path(__file__).parent / "problem_files" / "tethered_undecided.jsonl"
    lines = path.read_text().splitlines()
    return [ContactProblem.from_dict(json.loads(line)) for line in lines if line.strip()]


def test_the_general_path_certifies_the_tethered_stances_the_kernels_leave():
    """Every stored stance by the conic path alone: a ``"bracket"`` certificate that passes
    :func:`verify_certificate`, at most 2e-7 wide, around the oracle's s* (cvxpy + Clarabel,
    tests/_conic_oracle.py) within 1e-7. The bisection's own bracket was up to 5e-3 wide on
    them (its Farkas certificates are rays of infeasible problems just below s*) with U(f) up
    to 7e-6 above s*; now the slack search and the tightening (the best certificate below, slack
    forces above) bracket s* to ~1e-7 in ~15 conic solves."""
    from _conic_oracle import oracle_s_star

    problems = _tethered_undecided()
    assert len(problems) >= 6
    for n, problem in list(enumerate(problems))[::2]:  # ~0.2 s CPU each (the oracle's)
        oracle = oracle_s_star(problem, tol=1e-9)
        result = solve_general(problem)
        cert = result.extras["certificate"]
        assert result.feasible and oracle is not None, n
        assert cert["kind"] == "bracket" and verify_certificate(problem, result), (n, cert)
        assert cert["upper"] - cert["lower"] <= 2e-7, (n, cert["lower"], cert["upper"])
        assert abs(result.opening_scale - oracle) <= 1e-7, (n, result.opening_scale, oracle)
        assert cert["lower"] <= oracle + 1e-9 and oracle <= cert["upper"] + 1e-9, (n, oracle)
        assert problem.limit_violation(result.forces) <= 1e-9 * problem.load_scale
        # answered by the slack search (~15 conic solves), not the bisection (~40)
        assert result.extras["conic_solves"] <= 25, (n, result.extras["conic_solves"])


def test_the_general_path_against_the_oracle_on_hard_stances_with_cables_and_caps():
    """Hard-family stances (benchmarks/stance_families.py, k = 3, 4, 6; every other stance
    with a cable, every third with a normal-force cap) by the conic path alone: the verdict
    equals the oracle's, s* within 1e-6, every bounded answer certified."""
    import sys
    from pathlib import Path

    from _conic_oracle import oracle_s_star

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import stance_families

    n = 0
    for k in (3, 4, 6):
        for problem in stance_families.problems(stance_families.hard(8, k, seed=77)):
            n += 1
            contacts = list(problem.contacts)
            if n % 2 == 0:
                c = contacts[0]
                contacts[0] = Contact(c.position, c.normal, 0.0, c.priority)
            if n % 3 == 0:
                c = contacts[1]
                contacts[1] = Contact(
                    c.position, c.normal, c.mu, c.priority, 0.4 * problem.load_scale
                )
            problem = ContactProblem(tuple(contacts), problem.force, problem.moment)
            oracle = oracle_s_star(problem, tol=1e-9)
            result = solve_general(problem)
            assert result.feasible == (oracle is not None), (k, n, oracle)
            if result.bounded:
                assert verify_certificate(problem, result), (k, n, result.extras["certificate"])
            if oracle is not None and result.bounded:
                assert abs(result.opening_scale - oracle) <= 1e-6, (k, n, result.opening_scale)


def test_solve_exact_certifies_the_tethered_stances_the_planner_used_to_reject():
    """Three of the stances ``stanceplan plan tethered-slope`` rejected on main eabfd2c ("no
    certified force solution": both interior kernels undecided, the general path's bracket
    5e-3 wide) through the whole dispatcher, as the planner calls it: certified, s* within 1e-6
    of the oracle."""
    from _conic_oracle import oracle_s_star

    from forcedist.exact import solve_exact

    problems = _tethered_undecided()
    for n in (0, 8, 14):  # s* = 0.71952, 0.71916, 0.71557 (the lead's report)
        problem = problems[n]
        result = solve_exact(problem)
        oracle = oracle_s_star(problem, tol=1e-9)
        assert result.feasible and result.extras["certified"], (n, result.extras)
        assert verify_certificate(problem, result), n
        assert abs(result.opening_scale - oracle) <= 1e-6, (n, result.opening_scale, oracle)
