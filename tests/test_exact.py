"""solve_exact: the paper's example, hard cases, invariance, certificates (mathematics as oracle).

Tolerances: equilibrium residual <= 1e-9 x load scale; cone membership at s* to 1e-9 relative;
s* agreement between paths <= 1e-6 (the general path's bracket) and <= 1e-9 where both are
certified by the fast path.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from forcedist.component_frame import component_frame
from forcedist.conics import ConicKind, contact_conics
from forcedist.exact import solve_exact, verify_certificate
from forcedist.general import solve_general
from forcedist.problem import Contact, ContactProblem
from forcedist.result import ForceDistribution

PAPER = dict(
    positions=[[4.0, 4.0, -3.9], [-4.0, 4.1, -4.0], [0.0, -4.0, -4.1]],
    normals=[[-0.577, -0.577, 0.577], [0.667, -0.333, 0.667], [0.0, 0.707, 0.707]],
    mu=[0.2, 0.32, 0.15],
    force=[0.0, 0.1, -8.0],
    moment=[2.0, 0.1, 0.0],
)


def paper(priorities=None, mu=None, scale=1.0):
    d = dict(PAPER)
    return ContactProblem.from_arrays(
        d["positions"],
        d["normals"],
        d["mu"] if mu is None else mu,
        np.array(d["force"]) * scale,
        np.array(d["moment"]) * scale,
        priorities,
    )


def check_solution(problem, result, tol=1e-9):
    """Equilibrium to round-off and every force inside its intermediate cone at s*."""
    assert result.feasible
    forces = np.asarray(result.forces)
    load = problem.load_scale
    assert np.max(np.abs(problem.residual(forces))) <= 1e-9 * max(load, 1e-300)
    n = problem.normals
    normal = np.sum(forces * n, axis=1)
    tangential = np.linalg.norm(forces - normal[:, None] * n, axis=1)
    mu_star = np.asarray(result.mu_star)
    assert np.all(normal >= -1e-12 * load)
    assert np.all(tangential <= mu_star * normal * (1 + tol) + 1e-12 * load)
    assert verify_certificate(problem, result)


@pytest.mark.parametrize("opening", ["friction", "angle"])
def test_paper_example_improves_on_incremental_margins(opening):
    problem = paper()
    result = solve_exact(problem, opening)
    check_solution(problem, result)
    paper_margins = np.array([0.395, 0.388, 0.397])
    if opening == "friction":
        # the same criterion as the paper's example, opened exactly: every margin is better
        assert np.all(result.margins > paper_margins)
        assert result.opening_scale < 0.6  # the paper's first grid value k = 0.6
    else:
        # Eq. (15) as written: equal margins (priorities 1:1:1), above the paper's smallest
        assert np.allclose(result.margins, result.margins[0], atol=1e-9)
        assert result.margins.min() > paper_margins.min()
    general = solve_general(problem, opening)
    assert abs(general.opening_scale - result.opening_scale) <= 1e-7


def test_fast_path_certificate_is_tight():
    problem = paper()
    result = solve_exact(problem, "angle")
    assert result.extras["solver"] == "newton"
    cert = result.extras["certificate"]
    assert cert["kind"] == "kkt"
    # KKT: L(y) = U(f) = s*, y . w = 0, A_i^T y = -lambda_i grad theta_i
    assert abs(cert["lower"] - result.opening_scale) <= 1e-9
    y = np.asarray(cert["dual_wrench"])
    assert abs(y @ problem.wrench) <= 1e-9 * np.linalg.norm(y) * np.linalg.norm(problem.wrench)
    assert np.all(np.asarray(cert["cone_multipliers"]) > 0)


@pytest.mark.filterwarnings("error::RuntimeWarning")  # a huge Clarabel certificate
def test_saturated_cone_has_margin_exactly_zero():
    problem = paper(priorities=[0.2, 1.0, 1.0])  # C1 opens five times faster: it saturates
    result = solve_exact(problem, "angle")
    check_solution(problem, result)
    assert result.opening_scale > 0.2
    assert result.margins[0] == 0.0
    assert np.all(result.margins[1:] > 0)
    general = solve_general(problem, "angle")
    assert abs(general.opening_scale - result.opening_scale) <= 1e-6


def test_all_cones_saturated_without_solution_has_separating_wrench():
    problem = paper(mu=[0.05, 0.05, 0.05])
    result = solve_exact(problem, "angle")
    assert not result.feasible and result.forces is None
    cert = result.extras["certificate"]
    assert cert["kind"] == "separating_wrench"
    assert result.extras["solver"] == "newton"  # decided by the fast path's phase one
    assert verify_certificate(problem, result)
    y = np.asarray(cert["dual_wrench"])
    # direct check: A_i^T y in the dual cone of every real cone, y . w > 0
    assert y @ problem.wrench > 0
    for c in problem.contacts:
        v = y[:3] + np.cross(y[3:], c.position)
        vn = v @ c.normal
        vt = np.linalg.norm(v - vn * c.normal)
        assert vt * c.mu <= vn * (1 + 1e-9)


def test_zero_load():
    problem = ContactProblem.from_arrays(
        PAPER["positions"], PAPER["normals"], PAPER["mu"], [0, 0, 0], [0, 0, 0]
    )
    result = solve_exact(problem)
    assert result.feasible and result.opening_scale == 0.0
    assert np.all(result.forces == 0.0)
    assert np.all(result.margins == 1.0)


def test_flat_ground_vertical_load_is_exactly_zero():
    positions = [[1, 0, 0], [-0.5, 0.8, 0], [-0.5, -0.8, 0], [0.1, 0.1, 0]]
    normals = [[0, 0, 1]] * 4
    for k in (3, 4):
        problem = ContactProblem.from_arrays(
            positions[:k], normals[:k], [0.5] * k, [0, 0, -10], [0.5, -0.3, 0]
        )
        result = solve_exact(problem)
        check_solution(problem, result)
        assert result.opening_scale == 0.0 and result.extras["solver"] == "zero"
        assert np.all(result.margins == 1.0)


@pytest.mark.parametrize("scale", [1e-6, 1e6])
def test_very_small_and_very_large_loads(scale):
    base = solve_exact(paper(), "angle")
    problem = paper(scale=scale)
    result = solve_exact(problem, "angle")
    check_solution(problem, result)
    assert abs(result.opening_scale - base.opening_scale) <= 1e-9
    assert np.allclose(result.forces, scale * base.forces, rtol=1e-7, atol=1e-12 * scale)


def test_invariance_rigid_motion_and_permutation():
    problem = paper(priorities=[3.0, 1.0, 2.0])
    base = solve_exact(problem, "angle")
    angle = 0.7
    R = np.array(
        [[math.cos(angle), -math.sin(angle), 0], [math.sin(angle), math.cos(angle), 0], [0, 0, 1]]
    )
    R = R @ np.array(
        [[1, 0, 0], [0, math.cos(0.3), -math.sin(0.3)], [0, math.sin(0.3), math.cos(0.3)]]
    )
    moved = solve_exact(problem.transformed(R, [1.0, -2.0, 0.5]), "angle")
    assert abs(moved.opening_scale - base.opening_scale) <= 1e-9
    assert np.allclose(moved.forces, base.forces @ R.T, atol=1e-7)
    order = [2, 0, 1]
    permuted = solve_exact(problem.permuted(order), "angle")
    assert abs(permuted.opening_scale - base.opening_scale) <= 1e-9
    assert np.allclose(permuted.forces, base.forces[order], atol=1e-7)
    assert np.allclose(permuted.margins, base.margins[order], atol=1e-9)


def test_nearly_collinear_feet():
    positions = [[-1.0, 0.0, 0.0], [0.0, 1e-3, 0.0], [1.0, 0.0, 0.0]]
    normals = [[0.1, 0, 1], [0, 0.05, 1], [-0.1, 0, 1]]
    problem = ContactProblem.from_arrays(
        positions, normals, [0.8, 0.8, 0.8], [0, 0, -10], [0, 0, 0.05]
    )
    result = solve_exact(problem, "angle")
    check_solution(problem, result)
    general = solve_general(problem, "angle")
    assert general.feasible
    assert abs(general.opening_scale - result.opening_scale) <= 1e-6


def _tilted_contact_problem(tilt, mu):
    """A flat triangle; contact 1's normal tilted by ``tilt`` from the contact-plane normal."""
    positions = [[1.0, 0.0, 0.0], [-0.5, 0.9, 0.0], [-0.5, -0.9, 0.0]]
    normals = [[-math.sin(tilt), 0.0, math.cos(tilt)], [0, 0, 1], [0, 0, 1]]
    return ContactProblem.from_arrays(
        positions, normals, [mu, 0.6, 0.6], [1.0, 0.5, -10.0], [0.5, 0.5, 0.0]
    )


@pytest.mark.parametrize(
    ("tilt", "mu", "kind"),
    [
        (math.radians(70), 1.0, ConicKind.HYPERBOLA),
        (math.radians(60), math.tan(math.radians(30)), ConicKind.PARABOLA),
    ],
)
def test_hyperbolic_and_parabolic_conics(tilt, mu, kind):
    problem = _tilted_contact_problem(tilt, mu)
    conics = contact_conics(component_frame(problem), problem.mu)
    assert conics[0].kind == kind
    result = solve_exact(problem, "angle")
    check_solution(problem, result)
    general = solve_general(problem, "angle")
    assert general.feasible
    assert abs(general.opening_scale - result.opening_scale) <= 1e-6


def _climber_with_cable(max_force=None):
    """Two feet on a vertical wall (normal +x) and a cable pulling up along its direction."""
    contacts = (
        Contact([0.0, 0.4, -0.3], [1, 0, 0], 0.8, 1.0, max_force),
        Contact([0.0, -0.4, -0.3], [1, 0, 0], 0.8, 2.0, max_force),
        Contact([0.0, 0.0, 0.5], [-0.4, 0.0, 1.0], 0.0),  # cable: mu = 0, fixed direction
    )
    return ContactProblem(contacts, [0, 0, -10.0], np.cross([0.25, 0.0, 0.0], [0, 0, -10.0]))


def test_cable_contact():
    problem = _climber_with_cable()
    result = solve_exact(problem, "angle")
    check_solution(problem, result, tol=1e-7)
    cable = result.forces[2]
    n = problem.contacts[2].normal
    assert np.linalg.norm(cable - (cable @ n) * n) <= 1e-9 * problem.load_scale
    assert cable @ n > 0 and result.margins[2] == 0.0
    assert result.to_dict()["opening_scale"] == result.opening_scale


def test_chimney_unbounded_squeeze_and_force_limit():
    W, mu, U = 10.0, 0.5, 40.0

    def chimney(max_force):
        contacts = (
            Contact([-1.0, 0, 0], [1, 0, 0], mu, 1.0, max_force),
            Contact([1.0, 0, 0], [-1, 0, 0], mu, 1.0, max_force),
        )
        return ContactProblem(contacts, [0, 0, -W], [0, 0, 0])

    free = solve_exact(chimney(None), "angle")
    assert free.feasible and not free.bounded
    assert free.opening_scale <= 1e-3  # the infimum is 0 (forces of any size)
    assert free.extras["squeeze"]["gap_to_infimum"] >= 0
    assert np.max(np.abs(chimney(None).residual(free.forces))) <= 1e-9 * W
    limited = solve_exact(chimney(U), "angle")
    check_solution(chimney(U), limited, tol=1e-7)
    assert limited.bounded
    expected = math.atan(W / 2 / U) / math.atan(mu)  # t = W/2 per wall at the force limit
    assert abs(limited.opening_scale - expected) <= 1e-6


def test_a_feasible_answer_never_has_an_infinite_opening_scale(monkeypatch):
    """A defect that returns feasible with s* = inf (as the tethered slope once did) is caught:
    the general path solves again, and when it too has no finite answer, a named error."""
    import forcedist.exact as exact
    from forcedist.general import SolverFailureError
    from forcedist.paper_example import paper_problem

    problem = paper_problem()
    good = solve_exact(problem)
    broken = ForceDistribution(
        True, "exact", "angle", math.inf, good.mu_star, good.forces, good.margins, True, {}
    )
    monkeypatch.setattr(exact, "_solve", lambda *_a: broken)
    result = solve_exact(problem)  # re-solved by the general path
    assert result.feasible and math.isfinite(result.opening_scale)
    assert abs(result.opening_scale - good.opening_scale) <= 1e-7
    assert result.extras["certified"] is True
    monkeypatch.setattr(exact, "solve_general", lambda *_a, **_k: broken)
    with pytest.raises(SolverFailureError, match="no solver found forces inside the cones"):
        solve_exact(problem)


def _equilibrium_null_space(problem):
    """Columns spanning {dF : sum dF_i = 0, sum r_i x dF_i = 0} (3k - 6 of them)."""
    k = problem.num_contacts
    base = problem.residual(np.zeros((k, 3)))
    A = np.column_stack(
        [problem.residual(np.eye(3 * k)[j].reshape(k, 3)) - base for j in range(3 * k)]
    )
    _, sv, vt = np.linalg.svd(A)
    return vt[int(np.sum(sv > 1e-12 * sv[0])) :].T


@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_verify_certificate_rejects_broken_certificates(opening):
    """Each part of a certificate is checked (verify_certificate's docstring): breaking any one
    of them -- the forces' equilibrium, U(f) = s*, the cone and cap multipliers' signs, the dual
    wrench -- makes the answer False."""
    from dataclasses import replace

    from forcedist.bounds import upper_bound

    problem = paper()
    good = solve_exact(problem, opening)
    cert = good.extras["certificate"]
    assert cert["kind"] == "kkt" and verify_certificate(problem, good)
    y = np.asarray(cert["dual_wrench"], dtype=float)
    lam = np.asarray(cert["cone_multipliers"], dtype=float)
    assert np.all(lam >= 0) and np.any(lam > 0)

    def with_cert(**changes):
        return replace(good, extras={**good.extras, "certificate": {**cert, **changes}})

    # forces moved inside the equilibrium set: still balanced and in the real cones, but
    # suboptimal; claimed at their own U(f') > s*, the dual bound L(y) = s* refutes the claim
    null = _equilibrium_null_space(problem)
    assert null.shape == (9, 3)  # 3k - 6 internal force directions
    s_star = good.opening_scale
    tries = [(j, step) for j in range(3) for step in (1e-2, -1e-2, 3e-2, -3e-2)]
    for j, step in tries:
        moved = good.forces + step * problem.load_scale * null[:, j].reshape(3, 3)
        worse = upper_bound(problem, moved, opening)
        if s_star + 1e-4 < worse < 1.0:
            break
    else:  # pragma: no cover - the paper example has such a direction
        pytest.fail("no suboptimal equilibrium forces found")
    assert np.max(np.abs(problem.residual(moved))) <= 1e-9 * problem.load_scale
    broken = {
        "no certificate": replace(
            good, extras={k: v for k, v in good.extras.items() if k != "certificate"}
        ),
        "forces off equilibrium": replace(good, forces=good.forces * (1 + 1e-6)),
        "s* claimed below U(f)": replace(good, opening_scale=s_star - 1e-4),
        "s* claimed above U(f)": replace(good, opening_scale=s_star + 1e-4),
        "suboptimal forces at their own U(f)": replace(good, forces=moved, opening_scale=worse),
        "a negative cone multiplier": with_cert(cone_multipliers=[-1e-3, *lam[1:]]),
        "a negative cap multiplier": with_cert(cap_multipliers=[-1.0, 0.0, 0.0]),
        "the dual wrench reversed": with_cert(dual_wrench=-y),
        "the dual wrench of the mirrored load": with_cert(dual_wrench=y * [1, -1, 1, -1, 1, -1]),
    }
    for name, result in broken.items():
        assert not verify_certificate(problem, result), name


def test_verify_certificate_rejects_broken_separating_wrenches():
    """An infeasible answer stands only on its separating wrench (L(y) = +inf): a missing,
    zero, reversed or perturbed one, or a negative cap multiplier, is rejected."""
    from dataclasses import replace

    problem = paper(mu=[0.02, 0.02, 0.02])
    bad = solve_exact(problem, "angle")
    assert not bad.feasible
    cert = bad.extras["certificate"]
    y = np.asarray(cert["dual_wrench"], dtype=float)
    assert verify_certificate(problem, bad)

    def with_cert(**changes):
        return replace(bad, extras={**bad.extras, "certificate": {**cert, **changes}})

    rng = np.random.default_rng(5)
    broken = {
        "no certificate": replace(bad, extras={}),
        "no dual wrench": with_cert(dual_wrench=None),
        "a zero wrench": with_cert(dual_wrench=np.zeros(6)),
        "the wrench reversed": with_cert(dual_wrench=-y),
        "a random wrench": with_cert(dual_wrench=rng.standard_normal(6) * np.linalg.norm(y)),
        "a negative cap multiplier": with_cert(cap_multipliers=[-1.0, 0.0, 0.0]),
    }
    for name, result in broken.items():
        assert not verify_certificate(problem, result), name
    # the same wrench does not separate a feasible load (the paper's real mu)
    assert not verify_certificate(paper(), replace(bad, extras=bad.extras))


def _tethered_stances(count: int) -> list[ContactProblem]:
    """The first ``count`` stored tethered stances that the kernels leave to the general path
    (tests/problem_files/tethered_undecided.jsonl, see tests/test_general.py)."""
    import json
    from pathlib import Path

    path = Path(__file__).parent / "problem_files" / "tethered_undecided.jsonl"
    lines = [line for line in path.read_text().splitlines() if line.strip()]
    return [ContactProblem.from_dict(json.loads(line)) for line in lines[:count]]


def test_a_tight_general_bracket_is_the_answer_without_the_polish(monkeypatch):
    """solve_exact on stances the kernels leave (tethered, limits binding): where the general
    path's bracket is at most POLISH_ABOVE wide and certified, the answer is that bracket (no
    KKT polish, which must not run); with POLISH_ABOVE = 0 the polish runs and its s* lies inside
    the bracket (to 1e-9). Both certified by verify_certificate."""
    import forcedist.exact as exact

    problems = _tethered_stances(6)
    calls = []
    real = exact.polish_general_answer

    def no_polish(problem, result, opening):
        calls.append(problem)
        return real(problem, result, opening)

    monkeypatch.setattr(exact, "polish_general_answer", no_polish)
    plain = [solve_exact(p) for p in problems]
    brackets = [r for r in plain if r.extras["certificate"]["kind"] == "bracket"]
    assert len(brackets) >= 3 and not calls
    for problem, r in zip(problems, plain, strict=True):
        assert r.extras["certified"] and verify_certificate(problem, r)
    monkeypatch.setattr(exact, "POLISH_ABOVE", 0.0)
    polished = [solve_exact(p) for p in problems]
    assert len(calls) >= 3
    for problem, a, b in zip(problems, plain, polished, strict=True):
        assert b.extras["certified"] and verify_certificate(problem, b)
        if a.extras["certificate"]["kind"] == "bracket":
            cert = a.extras["certificate"]
            assert cert["lower"] - 1e-9 <= b.opening_scale <= cert["upper"] + 1e-9
            assert cert["upper"] - cert["lower"] <= 1e-6 * max(1.0, a.opening_scale)
