"""forcedist.exact_scalar: the plain-float 3-contact kernel against the numpy paths.

Oracle: :func:`forcedist.batch.solve_batch` (phase one + interior point + KKT Newton, and the
numpy dual path) on the same stances, and the closed-form certificate check
:func:`forcedist.exact.verify_certificate`. Tolerances: s* within 1e-9, forces within 1e-7 of
the largest force, margins within 1e-9, equilibrium residual <= 1e-9 x load scale, the
certificate's bracket U(f) - L(y) <= 1e-10.
"""

from __future__ import annotations

import numpy as np
import pytest
from _stances import random_stances as _random_stances

from forcedist.batch import solve_batch
from forcedist.bounds import lower_bound, upper_bound
from forcedist.component_frame import component_frame
from forcedist.errors import DegenerateContactsError
from forcedist.exact import solve_exact, verify_certificate
from forcedist.exact_scalar import solve_exact_scalar
from forcedist.general import solve_general
from forcedist.problem import ContactProblem

PAPER = dict(
    positions=[[4.0, 4.0, -3.9], [-4.0, 4.1, -4.0], [0.0, -4.0, -4.1]],
    normals=[[-0.577, -0.577, 0.577], [0.667, -0.333, 0.667], [0.0, 0.707, 0.707]],
    mu=[0.2, 0.32, 0.15],
    force=[0.0, 0.1, -8.0],
    moment=[2.0, 0.1, 0.0],
)


def random_stances(N, seed):
    """Three feet around the origin, tilted normals (up to 0.5 rad), mixed priorities, and a
    rigid motion per stance, so that the frame is not always the world's."""
    return _random_stances(
        N, 3, seed, jitter=0.35, max_tilt=0.5, weight=(1.0, 30.0), com_sigma=0.2, offset=3.0
    )


@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_agrees_with_solve_batch_on_random_stances(opening):
    N = 320
    pos, nrm, mu, force, moment, P = random_stances(N, 21 if opening == "angle" else 22)
    batch = solve_batch(pos, nrm, mu, force, moment, P, opening=opening)
    certified = 0
    for i in range(N):
        problem = ContactProblem.from_arrays(pos[i], nrm[i], mu[i], force[i], moment[i], P[i])
        result = solve_exact_scalar(problem, opening)
        if result is None:
            continue
        certified += 1
        assert result.feasible == batch.feasible[i]
        if not result.feasible:  # the closed-form empty-section exit (own test below)
            assert verify_certificate(problem, result)
            continue
        s = result.opening_scale
        assert abs(s - batch.opening_scale[i]) <= 1e-9 * max(1.0, s)
        F = result.forces
        scale = np.max(np.abs(batch.forces[i]))
        assert np.max(np.abs(F - batch.forces[i])) <= 1e-7 * scale
        assert np.max(np.abs(result.margins - batch.margins[i])) <= 1e-9
        assert np.max(np.abs(result.mu_star - batch.mu_star[i])) <= 1e-9
        # mathematics: equilibrium, on the intermediate cones at s*, a tight certificate
        assert np.max(np.abs(problem.residual(F))) <= 1e-9 * problem.load_scale
        assert abs(upper_bound(problem, F, opening) - s) <= 1e-12 * max(1.0, s)
        Nn = np.sum(F * problem.normals, axis=1)
        tang = np.linalg.norm(F - Nn[:, None] * problem.normals, axis=1)
        cert = result.extras["certificate"]
        on = np.asarray(cert["cone_multipliers"]) > 0  # active: on the cone at s*
        assert np.allclose(tang[on], (result.mu_star * Nn)[on], rtol=1e-9)
        assert np.all(tang[~on] < (result.mu_star * Nn)[~on])
        assert cert["kind"] == "kkt" and cert["upper"] == s
        y = np.asarray(cert["dual_wrench"])
        lb = lower_bound(problem, y, None, opening, strict=False)
        assert abs(lb - cert["lower"]) <= 1e-12 * max(1.0, s)
        assert lb >= s - 1e-10 * max(1.0, s)
        assert np.sum(~on) <= 1
        assert verify_certificate(problem, result, tol=1e-10)
    # three active cones, saturated cones, one inactive contact: most feasible stances
    assert certified >= 0.6 * N


def test_same_result_structure_as_the_numpy_path():
    rng_stances = random_stances(60, 5)
    compared = 0
    for i in range(60):
        args = [a[i] for a in rng_stances]
        problem = ContactProblem.from_arrays(*args[:5], args[5])
        result = solve_exact_scalar(problem, "angle")
        if result is None or not result.feasible:  # infeasible: test_infeasible_exit_...
            continue
        reference = solve_exact(problem, "angle", fast=True)
        assert reference.extras["solver"] == "newton"
        assert set(result.to_dict()) == set(reference.to_dict())
        assert result.extras.keys() == reference.extras.keys()
        assert result.extras["certificate"].keys() == {
            "kind",
            "dual_wrench",
            "cone_multipliers",
            "upper",
            "lower",
        }
        assert isinstance(result.forces, np.ndarray) and result.forces.shape == (3, 3)
        # the component form of Section 3.2, as component_frame computes it
        frame = component_frame(problem)
        expected = frame.components(frame.parameters_from_forces(result.forces)).to_dict()
        got = result.extras["components"]
        assert list(got) == list(expected)
        load = problem.load_scale
        assert max(abs(got[k] - expected[k]) for k in got) <= 1e-9 * load
        compared += 1
    assert compared >= 10


@pytest.mark.parametrize(
    "opening,s_star,margin", [("friction", 0.595540, None), ("angle", 0.603544, 1 - 0.603544)]
)
def test_paper_example(opening, s_star, margin):
    problem = ContactProblem.from_arrays(**PAPER)
    result = solve_exact_scalar(problem, opening)
    assert result is not None
    assert abs(result.opening_scale - s_star) <= 5e-7
    assert verify_certificate(problem, result, tol=1e-10)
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
    if margin is not None:  # Eq. (15) with equal priorities: equal margins 1 - s*
        assert np.allclose(result.margins, margin, atol=5e-7)
    # solve_exact answers it through the kernel (same numbers)
    direct = solve_exact(problem, opening)
    assert direct.opening_scale == result.opening_scale
    assert np.array_equal(direct.forces, result.forces)


def test_infeasible_without_an_empty_section_and_what_it_leaves():
    # infeasible with every d_i > 0 (cones too narrow for the load): not the closed-form exit,
    # but a one-inactive direction separates (the inactive root's bisection finds f(max P) < 0)
    narrow = dict(PAPER, mu=[0.02, 0.03, 0.02])
    problem = ContactProblem.from_arrays(**narrow)
    result = solve_exact_scalar(problem)
    assert result is not None and not result.feasible
    assert result.extras["certificate"]["kind"] == "separating_wrench"
    assert verify_certificate(problem, result)
    assert not solve_general(problem).feasible  # the independent conic path agrees
    # cable (mu = 0) and force limits are not the kernel's
    cable = ContactProblem.from_arrays(**dict(PAPER, mu=[0.2, 0.0, 0.15]))
    assert solve_exact_scalar(cable) is None
    capped = ContactProblem.from_arrays(**PAPER, max_forces=[10.0, 10.0, 10.0])
    assert solve_exact_scalar(capped) is None


def test_degenerate_contacts_raise_like_the_problem_check():
    collinear = dict(PAPER, positions=[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    problem = ContactProblem.from_arrays(**collinear)
    with pytest.raises(DegenerateContactsError):
        solve_exact_scalar(problem)
    with pytest.raises(DegenerateContactsError):
        solve_exact(problem)


def test_invariant_under_rigid_motion_and_load_scale():
    problem = ContactProblem.from_arrays(**PAPER)
    base = solve_exact_scalar(problem, "angle")
    R = np.linalg.qr(np.random.default_rng(3).standard_normal((3, 3)))[0]
    moved = problem.transformed(R, [10.0, -5.0, 2.0]).scaled_load(1e4)
    other = solve_exact_scalar(moved, "angle")
    assert other is not None
    assert abs(other.opening_scale - base.opening_scale) <= 1e-12
    assert np.allclose(other.forces, 1e4 * base.forces @ R.T, rtol=0, atol=1e-9 * 1e4 * 8)


@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_saturated_and_inactive_cases_agree_with_solve_batch(opening):
    N = 240
    pos, nrm, mu, force, moment, P = random_stances(N, 31 if opening == "angle" else 32)
    batch = solve_batch(pos, nrm, mu, force, moment, P, opening=opening, use_dual=False)
    seen = {"saturated": 0, "inactive": 0}
    for i in range(N):
        problem = ContactProblem.from_arrays(pos[i], nrm[i], mu[i], force[i], moment[i], P[i])
        result = solve_exact_scalar(problem, opening)
        if result is None:
            continue
        if not result.feasible:
            assert not batch.feasible[i]
            continue
        s = result.opening_scale
        lam = np.asarray(result.extras["certificate"]["cone_multipliers"])
        sat = s >= P[i]
        if not (np.any(sat) or np.any(lam == 0)):
            continue
        assert batch.feasible[i]
        if batch.method[i] in ("newton", "interior"):
            assert abs(s - batch.opening_scale[i]) <= 1e-9 * max(1.0, s)
        else:  # the Clarabel bisection's answer is an upper bound to its tolerance
            assert s <= batch.opening_scale[i] + 1e-9 * max(1.0, s)
        assert verify_certificate(problem, result, tol=1e-10)
        F = result.forces
        assert np.max(np.abs(problem.residual(F))) <= 1e-9 * problem.load_scale
        assert abs(upper_bound(problem, F, opening) - s) <= 1e-12 * max(1.0, s)
        # saturated cones: margin exactly 0, force inside the real cone (to round-off)
        assert np.all(result.margins[sat] == 0.0)
        assert np.all(result.margins[~sat] > 0.0)
        Nn = np.sum(F * problem.normals, axis=1)
        tang = np.linalg.norm(F - Nn[:, None] * problem.normals, axis=1)
        assert np.all(tang <= problem.mu * Nn * (1 + 1e-9))
        seen["saturated"] += int(np.any(sat))
        if np.any(lam == 0):
            # one inactive contact: exactly one zero multiplier, its force strictly inside
            # its intermediate cone at s*; the others on theirs
            assert np.sum(lam == 0) == 1
            j = int(np.argmin(lam))
            assert tang[j] < result.mu_star[j] * Nn[j] * (1 - 1e-9)
            seen["inactive"] += 1
        cert = result.extras["certificate"]
        lb = lower_bound(problem, np.asarray(cert["dual_wrench"]), None, opening, strict=False)
        assert lb >= s - 1e-10 * max(1.0, s)
    assert seen["saturated"] >= 10 and seen["inactive"] >= 20


@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_normals_near_the_contact_plane(opening):
    # one foot on a wall: its normal almost in the plane of the feet (b_i = n_i . e down to
    # 1e-5), so its section is unbounded in many directions and the least-squares start can
    # leave the domain of its support function (the kernel then starts from the sections'
    # outward normals). Every answer agrees with the independent path, and the kernel answers
    # most feasible stances itself (2 of 35 were left to the numpy path when this was written)
    rng = np.random.default_rng(41 if opening == "angle" else 42)
    feasible = answered = compared = 0
    for _ in range(120):
        pos = np.array([[0.5, 0.0, 0.0], [-0.3, 0.45, 0.0], [-0.3, -0.45, 0.0]])
        pos += 0.05 * rng.standard_normal((3, 3))
        tilt = rng.uniform(0.0, 0.4, 3)
        tilt[0] = 0.5 * np.pi - 10.0 ** rng.uniform(-5.0, -1.0)
        az = rng.uniform(0.0, 2.0 * np.pi, 3)
        nrm = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], 1)
        mu = rng.uniform(0.5, 1.2, 3)
        P = rng.choice([0.5, 1.0, 2.0], 3)
        force = np.array([*(0.2 * rng.standard_normal(2)), -10.0])
        moment = np.cross(0.05 * rng.standard_normal(3), force)
        problem = ContactProblem.from_arrays(pos, nrm, mu, force, moment, P)
        batch = solve_batch(
            pos[None],
            nrm[None],
            mu[None],
            force[None],
            moment[None],
            P[None],
            opening=opening,
            use_dual=False,
        )
        feasible += int(batch.feasible[0])
        result = solve_exact_scalar(problem, opening)
        if result is None:
            continue
        assert result.feasible == bool(batch.feasible[0])
        assert verify_certificate(problem, result, tol=1e-10)
        answered += int(result.feasible)
        if result.feasible and batch.method[0] in ("newton", "interior"):
            s = result.opening_scale
            assert abs(s - batch.opening_scale[0]) <= 1e-9 * max(1.0, s)
            compared += 1
    assert feasible >= 30
    assert answered >= 0.85 * feasible and compared >= 20


@pytest.mark.filterwarnings("error::RuntimeWarning")  # a huge Clarabel certificate
def test_saturated_paper_example():
    # contact 1 opens fastest (P = 0.2) and reaches its real cone before s*
    problem = ContactProblem.from_arrays(**PAPER, priorities=[0.2, 1.0, 1.0])
    result = solve_exact_scalar(problem)
    assert result is not None and result.opening_scale > 0.2
    assert result.margins[0] == 0.0 and np.all(result.margins[1:] > 0)
    assert verify_certificate(problem, result, tol=1e-10)
    oracle = solve_exact(problem, fast=False)
    assert abs(result.opening_scale - oracle.opening_scale) <= 1e-6
    assert result.opening_scale <= oracle.opening_scale + 1e-12


def test_zero_opening_scale():
    # forces along the normals balance the load: s* = 0 exactly, no opening needed
    problem = ContactProblem.from_arrays(**PAPER)
    lam = np.array([2.0, 3.0, 4.5])
    F = lam[:, None] * problem.normals
    wrench_F = -F.sum(axis=0)
    wrench_M = -np.cross(problem.positions, F).sum(axis=0)
    zero = ContactProblem.from_arrays(**dict(PAPER, force=wrench_F, moment=wrench_M))
    result = solve_exact_scalar(zero)
    assert result is not None
    assert result.opening_scale == 0.0
    assert result.extras["solver"] == "zero" and result.extras["certificate"]["kind"] == "zero"
    assert np.allclose(result.forces, F, rtol=0, atol=1e-12 * np.max(np.abs(F)))
    assert np.all(result.margins == 1.0)
    assert verify_certificate(zero, result)
    # the component form of Section 3.2 of these forces, as component_frame computes it
    frame = component_frame(zero)
    expected = frame.components(frame.parameters_from_forces(result.forces)).to_dict()
    got = result.extras["components"]
    assert list(got) == list(expected)
    assert max(abs(got[k] - expected[k]) for k in got) <= 1e-9 * zero.load_scale
    batch = solve_batch(
        zero.positions[None],
        zero.normals[None],
        zero.mu[None],
        zero.force[None],
        zero.moment[None],
        use_dual=False,
    )
    assert batch.method[0] == "zero" and batch.opening_scale[0] == 0.0
    # the same result as the vectorised kernel's (solve --batch's row of this stance)
    reference = _vectorised_row(zero, "angle")
    assert set(result.to_dict()) == set(reference) - {"line"}
    assert result.extras["certificate"] == reference["certificate"]
    assert np.allclose(result.forces, reference["forces"], rtol=0, atol=1e-12 * np.max(np.abs(F)))
    assert np.array_equal(result.margins, reference["margins"])
    # a slightly perturbed load needs an opening: not the zero case
    off = ContactProblem.from_arrays(
        **dict(PAPER, force=wrench_F + np.array([0.05, 0.0, 0.0]), moment=wrench_M)
    )
    other = solve_exact_scalar(off)
    assert other is None or other.opening_scale > 0.0
    # a negative magnitude: not the zero case either
    neg = ContactProblem.from_arrays(
        **dict(
            PAPER,
            force=wrench_F + 2 * 2.0 * problem.normals[0],
            moment=wrench_M + 2 * 2.0 * np.cross(problem.positions[0], problem.normals[0]),
        )
    )
    other = solve_exact_scalar(neg)
    assert other is None or not other.feasible or other.opening_scale > 0.0
    if other is not None and not other.feasible:  # contact 1 would have to pull
        assert verify_certificate(neg, other)


def test_zero_load():
    zero = ContactProblem.from_arrays(**dict(PAPER, force=[0, 0, 0], moment=[0, 0, 0]))
    result = solve_exact_scalar(zero)
    assert result is not None and result.opening_scale == 0.0
    assert np.all(result.forces == 0.0)
    assert all(value == 0.0 for value in result.extras["components"].values())
    assert verify_certificate(zero, result)
    assert solve_exact(zero).opening_scale == 0.0


def _vectorised_row(problem, opening):
    """The vectorised kernel's answer for ``problem`` as ``solve --batch`` gives it
    (:func:`forcedist.jsonl.exact_rows`; the result object of solve_exact, to_dict())."""
    from forcedist.jsonl import exact_rows
    from forcedist.problem_format import parse_problem

    row = exact_rows([parse_problem(problem.to_dict())], opening)[0]
    assert row is not None
    return row


def _infeasible_stances(N, seed):
    """random_stances with the load pushed off the support: many d_i < 0 (a foot would have to
    pull), some infeasible with every d_i > 0 (narrow cones), some feasible."""
    pos, nrm, mu, force, moment, P = random_stances(N, seed)
    rng = np.random.default_rng(seed + 100)
    shift = rng.uniform(-1.5, 1.5, (N, 3)) * np.array([1.0, 1.0, 0.0])
    moment = moment + np.cross(shift, force)
    mu = mu * rng.choice([1.0, 1.0, 0.3], (N, 1))
    return pos, nrm, mu, force, moment, P


@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_infeasible_exit_agrees_with_solve_batch(opening):
    # the closed-form empty-section exit: same verdict as solve_batch on every stance it
    # answers, a separating wrench that verify_certificate (general.lower_bound = +inf) accepts,
    # the result structure of the vectorised kernel's (solve --batch's row), and y . w > 0
    # recomputed here
    N = 320
    pos, nrm, mu, force, moment, P = _infeasible_stances(N, 41 if opening == "angle" else 42)
    batch = solve_batch(pos, nrm, mu, force, moment, P, opening=opening)
    exits = 0
    for i in range(N):
        problem = ContactProblem.from_arrays(pos[i], nrm[i], mu[i], force[i], moment[i], P[i])
        result = solve_exact_scalar(problem, opening)
        if result is None:
            continue
        assert result.feasible == batch.feasible[i]
        if result.feasible:
            continue
        exits += 1
        cert = result.extras["certificate"]
        y = np.asarray(cert["dual_wrench"])
        assert verify_certificate(problem, result)
        assert lower_bound(problem, y, None, opening) == np.inf
        assert float(y @ problem.wrench) > 0.0
        # Farkas by hand: v_i = y_F + y_M x r_i in the dual of every real cone
        v = y[:3] + np.cross(y[3:], problem.positions)
        vn = np.sum(v * problem.normals, axis=1)
        vt = np.linalg.norm(v - vn[:, None] * problem.normals, axis=1)
        small = np.linalg.norm(v, axis=1) <= 1e-14 * max(1.0, np.linalg.norm(y))
        assert np.all(small | (vt <= vn / problem.mu + 1e-12 * np.linalg.norm(v, axis=1)))
        reference = _vectorised_row(problem, opening)
        assert not reference["feasible"]
        assert set(result.to_dict()) == set(reference)
        assert cert.keys() == reference["certificate"].keys()
        assert cert["kind"] == "separating_wrench" and cert["cap_multipliers"] == [0.0] * 3
        assert np.array_equal(result.mu_star, problem.mu)
        assert result.opening_scale is None and result.forces is None
        # solve_exact answers it through the kernel
        direct = solve_exact(problem, opening)
        assert not direct.feasible and direct.extras == result.extras
    assert exits >= 60


def test_infeasible_exit_invariant_under_rigid_motion_and_load_scale():
    # a foot that would have to pull: the load far outside the support
    problem = ContactProblem.from_arrays(**dict(PAPER, moment=[40.0, -30.0, 0.0]))
    result = solve_exact_scalar(problem)
    assert result is not None and not result.feasible
    assert verify_certificate(problem, result)
    R = np.linalg.qr(np.random.default_rng(7).standard_normal((3, 3)))[0]
    for scale in (1e-6, 1e6):
        moved = problem.transformed(R, [30.0, -5.0, 2.0]).scaled_load(scale)
        other = solve_exact_scalar(moved)
        assert other is not None and not other.feasible
        assert verify_certificate(moved, other)


def _hard_tail() -> list[ContactProblem]:
    """The 40 hard-family three-contact stances (stance_families.hard(10000, 3, seed=1)) that
    the vectorised path of main 68fd07d left to the slow paths: most have a plane below the
    apex of one cone (d_i < 0, a hyperbola branch) and saturated cones (s* > P_i)."""
    import json
    from pathlib import Path

    path = Path(__file__).parent / "problem_files" / "hard3_tail.jsonl"
    return [ContactProblem.from_dict(json.loads(line)) for line in path.read_text().splitlines()]


def test_hard_tail_hyperbola_branches_and_saturated_cones_agree_with_cvxpy():
    """Hyperbola branches (d_i < 0) with saturated cones: the saturated cone's support
    multiplier is moved into the polar cone on the side where its admissible interval is
    (up for d_i > 0, down for d_i < 0), and an empty section at t (d_i b_i < 0, sin tau_i(t)
    <= |b_i|) means t < s* in the one-inactive root; where Newton does not converge, the
    ascent of tau(u) (exact_scalar._ascent). Oracle: cvxpy + Clarabel bisection
    (tests/_conic_oracle.py) to 1e-8; s* within 1e-6, infeasible verdicts equal; every answer
    balanced, inside its cones and certified by verify_certificate."""
    from _conic_oracle import oracle_s_star

    problems = _hard_tail()
    certified = 0
    for problem in problems:
        result = solve_exact_scalar(problem, "angle")
        if result is None:
            continue
        certified += 1
        assert verify_certificate(problem, result)
        oracle = oracle_s_star(problem, "angle", tol=1e-8)
        if not result.feasible:
            assert oracle is None
            continue
        assert oracle is not None
        s = result.opening_scale
        assert abs(s - oracle) <= 1e-6 * max(1.0, s), (s, oracle)
        assert np.max(np.abs(problem.residual(result.forces))) <= 1e-9 * problem.load_scale
        assert upper_bound(problem, result.forces, "angle") <= s * (1 + 1e-9)
    # main af1a1d7's kernel certified 12 of them (its vectorised kernel decided 1)
    assert certified >= 38


def test_hard_tail_vector_kernel_agrees_with_the_scalar_kernel():
    """The vectorised kernel on the same 40 stances (one call): at least 31 decided (main
    af1a1d7: 1), each with the scalar kernel's verdict and s* (1e-9) where both certify."""
    from forcedist.exact_vector import INFEASIBLE, OPTIMAL, UNDECIDED, ZERO, solve_vector

    problems = _hard_tail()
    arrays = [
        np.array([getattr(p, name) for p in problems])
        for name in ("positions", "normals", "mu", "priorities", "force", "moment")
    ]
    vs = solve_vector(*arrays, "angle")
    assert np.count_nonzero(vs.status != UNDECIDED) >= 31
    for i, problem in enumerate(problems):
        scalar = solve_exact_scalar(problem, "angle")
        if scalar is None or vs.status[i] == UNDECIDED:
            continue
        assert scalar.feasible == (vs.status[i] in (OPTIMAL, ZERO))
        if vs.status[i] == INFEASIBLE:
            continue
        s = scalar.opening_scale
        assert abs(vs.opening_scale[i] - s) <= 1e-9 * max(1.0, s)


def test_hard_family_tail_is_certified_by_the_kernel_itself():
    """Fresh hard-family stances (benchmarks/stance_families.hard, seeds not used to tune):
    the kernel certifies all but <= 0.2% of them (main af1a1d7 declined 0.6%: Newton stalled
    on starts far from s*, kinks of saturating cones and hyperbola-branch domains), and every
    answer passes verify_certificate (balanced, inside its cones, dual bound = s*) with the
    verdict of the vectorised kernel where that one decides."""
    import sys
    from pathlib import Path

    from forcedist.exact_vector import INFEASIBLE, UNDECIDED, solve_vector

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from stance_families import hard

    st = hard(3000, 3, seed=22)
    vs = solve_vector(st.positions, st.normals, st.mu, st.priorities, st.force, st.moment)
    declined = 0
    for i in range(len(st)):
        problem = ContactProblem.from_arrays(
            st.positions[i], st.normals[i], st.mu[i], st.force[i], st.moment[i], st.priorities[i]
        )
        result = solve_exact_scalar(problem, "angle")
        if result is None:
            declined += 1
            continue
        assert verify_certificate(problem, result), i
        if vs.status[i] != UNDECIDED:
            assert result.feasible == (vs.status[i] != INFEASIBLE), i
            if result.feasible:
                s = result.opening_scale
                assert abs(vs.opening_scale[i] - s) <= 1e-9 * max(1.0, s), i
    assert declined <= 6
