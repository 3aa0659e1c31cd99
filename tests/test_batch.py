"""solve_batch: the same answers as one stance at a time, shapes, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from _stances import random_stances

from forcedist.batch import solve_batch, solve_problems
from forcedist.errors import FrictionError, ShapeError
from forcedist.exact import solve_exact
from forcedist.general import solve_general
from forcedist.problem import ContactProblem


def stances(N, k, seed):
    return random_stances(
        N, k, seed, max_tilt=0.5, priorities=(0.5, 1.0, 2.0), com_sigma=0.2, moment_noise=None
    )


@pytest.mark.parametrize("k", [3, 4])
def test_batch_matches_single_stances(k):
    pos, nrm, mu, force, moment, P = stances(40, k, seed=k)
    batch = solve_batch(pos, nrm, mu, force, moment, P)
    assert batch.forces.shape == (40, k, 3) and batch.margins.shape == (40, k)
    for i in range(0, 40, 4):
        problem = ContactProblem.from_arrays(pos[i], nrm[i], mu[i], force[i], moment[i], P[i])
        reference = solve_general(problem)
        assert batch.feasible[i] == reference.feasible
        if reference.feasible:
            assert abs(batch.opening_scale[i] - reference.opening_scale) <= 1e-6
            assert np.max(np.abs(problem.residual(batch.forces[i]))) <= 1e-9 * problem.load_scale
    assert np.all(np.isnan(batch.forces[~batch.feasible]))


def test_solve_problems_and_single_entry_agree():
    pos, nrm, mu, force, moment, P = stances(6, 3, seed=9)
    problems = [
        ContactProblem.from_arrays(pos[i], nrm[i], mu[i], force[i], moment[i], P[i])
        for i in range(6)
    ]
    batch = solve_problems(problems)
    for i, problem in enumerate(problems):
        single = solve_exact(problem)
        assert single.feasible == batch.feasible[i]
        if single.feasible:
            assert abs(single.opening_scale - batch.opening_scale[i]) <= 1e-9


def test_bad_input_raises_named_errors():
    pos, nrm, mu, force, moment, _P = stances(2, 3, seed=2)
    with pytest.raises(ShapeError):
        solve_batch(pos[:, :2], nrm, mu, force, moment)
    bad_mu = mu.copy()
    bad_mu[1, 2] = -0.1
    with pytest.raises(FrictionError, match=r"-0\.1"):
        solve_batch(pos, nrm, bad_mu, force, moment)


def test_cli_batch_keeps_going_past_bad_lines(tmp_path, capsys):
    import json

    from planner.cli import main

    good = {
        "contacts": [
            {"position": [4, 4, -3.9], "normal": [-0.577, -0.577, 0.577], "mu": 0.2},
            {"position": [-4, 4.1, -4], "normal": [0.667, -0.333, 0.667], "mu": 0.32},
            {"position": [0, -4, -4.1], "normal": [0, 0.707, 0.707], "mu": 0.15, "max_force": 100},
        ],
        "wrench": {"force": [0, 0.1, -8], "moment": [2, 0.1, 0]},
    }
    cable = {
        "contacts": [
            {"position": [0, 0.4, -0.3], "normal": [1, 0, 0], "mu": 0.8},
            {"position": [0, -0.4, -0.3], "normal": [1, 0, 0], "mu": 0.8},
            {"position": [0, 0, 0.5], "normal": [-0.4, 0, 1], "mu": 0},
        ],
        "wrench": {"force": [0, 0, -10], "moment": [0, 2.5, 0]},
    }
    path = tmp_path / "problems.jsonl"
    path.write_text(
        "\n".join([json.dumps(good), "{not json", json.dumps({"contacts": []}), json.dumps(cable)])
        + "\n"
    )
    status = main(["solve", "--batch", str(path)])
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert status == 1 and len(lines) == 4
    assert lines[0]["feasible"] and lines[0]["method"] == "exact" and lines[0]["bounded"] is True
    assert lines[0]["opening_scale"] > 0
    assert lines[1]["line"] == 2 and "JSON" in lines[1]["error"]
    assert lines[2]["line"] == 3 and "wrench" in lines[2]["error"]
    assert lines[3]["feasible"] and lines[3]["margins"][2] == 0.0


def test_fallbacks_are_rare_and_infeasibility_is_certified_on_the_fast_path():
    """A fixed random set of 400 three-contact stances: every infeasible stance is decided by
    phase one's separating wrench (checked against the closed-form Farkas test), and at most
    1% of the stances fall back to the conic path."""
    from forcedist.bounds import lower_bound

    pos, nrm, mu, force, moment, P = stances(400, 3, seed=21)
    batch = solve_batch(pos, nrm, mu, force, moment, P)
    assert batch.fallbacks <= 4
    infeasible = np.nonzero(~batch.feasible & np.isin(batch.method, ("newton", "interior")))[0]
    assert infeasible.size >= 10
    for i in infeasible[:10]:
        problem = ContactProblem.from_arrays(pos[i], nrm[i], mu[i], force[i], moment[i], P[i])
        assert lower_bound(problem, batch.dual_wrench[i]) == np.inf


@pytest.mark.parametrize("k", [3, 4])
@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_margin_at_least_matches_exact_min_margin(k, opening):
    """One feasibility test at s_T decides min_i N_i(s*) >= T exactly like the full solve
    (mixed priorities, saturated cones included: P = 0.5 cones saturate whenever s* >= 0.5)."""
    from forcedist.batch import margin_at_least

    pos, nrm, mu, force, moment, P = stances(160, k, seed=20 + k)
    b = solve_batch(pos, nrm, mu, force, moment, P, opening=opening)
    mins = np.where(b.feasible, np.min(b.margins, axis=-1), -np.inf)
    assert np.any(b.feasible & (np.min(b.margins, axis=-1) == 0.0)) or opening == "friction"
    for T in (0.0, 0.05, 0.2, 0.4, 0.7):
        verdict = margin_at_least(pos, nrm, mu, force, moment, T, P, opening=opening)
        near = np.abs(mins - T) <= 1e-7
        assert np.all((verdict == (mins >= T)) | near), T
    assert not np.any(margin_at_least(pos, nrm, mu, force, moment, 1.5, P, opening=opening))


def test_margin_at_least_mu_zero_and_single_problem():
    """mu = 0 contacts are excluded from the min (solve_batch path) and has_margin agrees."""
    from forcedist.batch import margin_at_least
    from forcedist.exact import has_margin

    pos, nrm, mu, force, moment, P = stances(12, 4, seed=5)
    mu = mu.copy()
    mu[:, 0] = 0.0
    b = solve_batch(pos, nrm, mu, force, moment, P)
    mins = np.where(b.feasible, np.min(np.where(mu > 0, b.margins, np.inf), axis=-1), -np.inf)
    verdict = margin_at_least(pos, nrm, mu, force, moment, 0.1, P)
    assert np.all((verdict == (mins >= 0.1)) | (np.abs(mins - 0.1) <= 1e-7))
    pos, nrm, mu, force, moment, P = stances(10, 3, seed=6)
    for i in range(10):
        problem = ContactProblem.from_arrays(pos[i], nrm[i], mu[i], force[i], moment[i], P[i])
        ref = solve_exact(problem)
        m = min(ref.margins) if ref.feasible else -1.0
        if abs(m - 0.2) > 1e-7:
            assert has_margin(problem, 0.2) == (m >= 0.2)
