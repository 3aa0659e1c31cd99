"""solve_batch: the same answers as one stance at a time, shapes, bad input; the sub-stance
stage (forcedist.sub_stances) against forcedist.exact.solve_exact one stance at a time and the
batch without the stage, every answer re-checked by the closed-form bounds."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from _stances import random_stances

from forcedist import sub_stances
from forcedist.batch import solve_batch, solve_problems
from forcedist.bounds import cone_angles, lower_bound, opening_demands
from forcedist.errors import FrictionError, ShapeError
from forcedist.exact import solve_exact
from forcedist.general import solve_general
from forcedist.problem import ContactProblem
from forcedist.sub_stances import MIN_STANCES, ROUNDS

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from stance_families import hard, problems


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


# -- the sub-stance stage (4 .. 6 friction contacts) --------------------------------------------


@pytest.fixture
def small_batches_take_the_stage(monkeypatch):
    """The stage on batches smaller than MIN_STANCES (these tests' batches are small)."""
    monkeypatch.setattr(sub_stances, "MIN_STANCES", 1)


def _check_answers(batch, probs, opening):
    """Every stance of ``batch`` against the closed-form bounds in the problem's units:
    certified; feasible: forces balanced to 1e-9 of the load, each inside its cone at s*
    (U(f) <= s* + 1e-9 max(1, s*)), then s* = 0 for the ``"zero"`` stage, else lambda_i >= 0
    and the non-strict Farkas bound L(y) >= s* - 1e-7 max(1, s*); infeasible: a separating
    wrench (L = +inf)."""
    for i in range(len(probs)):
        problem = probs[i]
        assert batch.certified[i]
        if not batch.feasible[i]:
            assert lower_bound(problem, batch.dual_wrench[i], opening=opening) == np.inf
            continue
        s = batch.opening_scale[i]
        forces = batch.forces[i]
        assert np.max(np.abs(problem.residual(forces))) <= 1e-9 * problem.load_scale
        sigma = opening_demands(
            cone_angles(problem.normals, forces), problem.mu, problem.priorities, opening
        )
        assert np.max(sigma) <= s + 1e-9 * max(1.0, s)
        if batch.method[i] == "zero":
            assert s == 0.0  # forces along the normals (no dual wrench needed)
            continue
        assert np.all(batch.cone_multipliers[i] >= 0.0)
        low = lower_bound(problem, batch.dual_wrench[i], opening=opening, strict=False)
        assert low >= s - 1e-7 * max(1.0, s)


@pytest.mark.parametrize("k", [4, 5, 6])
@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_sub_stance_stage_matches_solve_exact_and_the_batch_without_it(
    k, opening, monkeypatch, small_batches_take_the_stage
):
    """Random hard stances (benchmarks/stance_families.py, fixed seeds): the batch with the
    sub-stance stage, the batch without it and solve_exact one stance at a time give the same
    verdicts and s* to 1e-7 (relative to max(1, s*)); every answer is certified by the
    closed-form bounds; the stage proves some stances (optima and infeasible ones) and leaves
    others to the interior point kernel. (k = 5, 6: the stage forced on for two rounds;
    solve_batch skips it there by default, forcedist.sub_stances.ROUNDS.)"""
    if ROUNDS[k] == 0:
        monkeypatch.setitem(ROUNDS, k, 2)
    N = 60
    st = hard(N, k, seed=300 + k)
    args = (st.positions, st.normals, st.mu, st.force, st.moment, st.priorities)
    on = solve_batch(*args, opening=opening)
    off = solve_batch(*args, opening=opening, use_sub_stances=False)
    probs = problems(st)
    taken = on.method == "sub_stance"
    assert np.sum(taken & on.feasible) > 0 and np.sum(taken & ~on.feasible) > 0
    assert np.sum(~taken & np.isin(on.method, ("interior", "general"))) > 0
    assert not np.any(off.method == "sub_stance")
    assert np.array_equal(on.feasible, off.feasible)
    both = on.feasible
    ds = np.abs(on.opening_scale[both] - off.opening_scale[both])
    assert np.all(ds <= 1e-7 * np.maximum(1.0, off.opening_scale[both]))
    for i, problem in enumerate(probs):
        single = solve_exact(problem, opening=opening)
        assert single.feasible == on.feasible[i], i
        if single.feasible:
            assert abs(single.opening_scale - on.opening_scale[i]) <= 1e-7 * max(
                1.0, single.opening_scale
            )
    _check_answers(on, probs, opening)
    # optima of a sub-stance (three contacts loaded) and of the Newton with every contact
    # active (k = 4)
    loaded = np.sum(np.any(on.forces != 0.0, axis=-1), axis=-1)
    assert np.any(taken & on.feasible & (loaded == 3))
    assert np.any(taken & on.feasible & (loaded == k)) or k > 4


def test_sub_stance_stage_runs_where_it_was_measured_faster(small_batches_take_the_stage):
    """By default the stage runs at the contact counts of ROUNDS with rounds > 0 only (k = 4);
    the module's own range (4 .. 6) is wider."""
    assert {k for k, r in ROUNDS.items() if r > 0} == {4}
    for k in (5, 6):
        st = hard(30, k, seed=600 + k)
        batch = solve_batch(st.positions, st.normals, st.mu, st.force, st.moment, st.priorities)
        assert not np.any(batch.method == "sub_stance")


def test_sub_stance_stage_never_takes_cables_or_force_limits(small_batches_take_the_stage):
    """Stances with a cable (mu = 0), a max_force (binding or not) or linear limits go the
    other paths, the same stances without them still take the stage; all answers as
    solve_exact's."""
    N, k = 40, 4
    st = hard(N, k, seed=404)
    mu = st.mu.copy()
    mu[0:10, 1] = 0.0
    caps = np.full((N, k), np.inf)
    caps[10:20] = 1e3  # never binding
    caps[20:30, 2] = 2.0  # binding for some
    args = (st.positions, st.normals, mu, st.force, st.moment, st.priorities)
    batch = solve_batch(*args, max_force=caps)
    assert not np.any(batch.method[:30] == "sub_stance")
    assert np.any(batch.method[30:] == "sub_stance")
    for i in range(N):
        problem = ContactProblem.from_arrays(
            st.positions[i],
            st.normals[i],
            mu[i],
            st.force[i],
            st.moment[i],
            st.priorities[i],
            [None if not np.isfinite(c) else c for c in caps[i]],
        )
        single = solve_exact(problem)
        assert single.feasible == batch.feasible[i], i
        if single.feasible:
            assert abs(single.opening_scale - batch.opening_scale[i]) <= 1e-7 * max(
                1.0, single.opening_scale
            )
    G = np.zeros((N, k, 1, 3))
    b = np.ones((N, k, 1))
    G[:, 0, 0] = st.normals[:, 0]
    b[:, 0, 0] = 1e3  # a linear limit row that never binds
    limited = solve_batch(
        st.positions,
        st.normals,
        st.mu,
        st.force,
        st.moment,
        st.priorities,
        limit_matrices=G,
        limit_bounds=b,
    )
    assert not np.any(limited.method == "sub_stance")
    free = solve_batch(st.positions, st.normals, st.mu, st.force, st.moment, st.priorities)
    assert np.any(free.method == "sub_stance")
    assert np.array_equal(limited.feasible, free.feasible)


def test_sub_stance_stage_in_rescaled_units_and_its_mask(small_batches_take_the_stage):
    """Loads of 1e7 N and priorities of 1e-3 (solved in units where both are O(1)) give the
    stage's answers scaled exactly; a per-stance mask keeps the stage off the masked stances;
    a mask of the wrong shape is a ShapeError."""
    N, k = 30, 4
    st = hard(N, k, seed=808)
    base = solve_batch(st.positions, st.normals, st.mu, st.force, st.moment, st.priorities)
    big = solve_batch(
        st.positions, st.normals, st.mu, 1e7 * st.force, 1e7 * st.moment, 1e-3 * st.priorities
    )
    assert np.any(big.method == "sub_stance")
    assert np.array_equal(big.method, base.method)
    assert np.array_equal(big.feasible, base.feasible)
    f = base.feasible
    assert np.allclose(big.opening_scale[f], 1e-3 * base.opening_scale[f], rtol=1e-9, atol=0)
    assert np.allclose(big.forces[f], 1e7 * base.forces[f], rtol=1e-8, atol=1e-6)
    mask = np.zeros(N, dtype=bool)
    mask[::2] = True
    masked = solve_batch(
        st.positions, st.normals, st.mu, st.force, st.moment, st.priorities, use_sub_stances=mask
    )
    assert np.any(masked.method[mask] == "sub_stance")
    assert not np.any(masked.method[~mask] == "sub_stance")
    assert np.array_equal(masked.feasible, base.feasible)
    with pytest.raises(ShapeError, match="use_sub_stances"):
        solve_batch(st.positions, st.normals, st.mu, st.force, st.moment, use_sub_stances=mask[:-1])


def test_sub_stance_stage_takes_batches_of_at_least_min_stances():
    """MIN_STANCES eligible stances take the stage, one fewer go straight to the interior
    kernel (its fixed cost would outweigh what it saves); the answers are the same."""
    st = hard(MIN_STANCES, 4, seed=909)
    args = (st.positions, st.normals, st.mu, st.force, st.moment, st.priorities)
    full = solve_batch(*args)
    assert np.mean(full.method == "sub_stance") > 0.5
    fewer = solve_batch(*(a[1:] for a in args))
    assert not np.any(fewer.method == "sub_stance")
    assert np.array_equal(fewer.feasible, full.feasible[1:])
    both = fewer.feasible
    ds = np.abs(fewer.opening_scale[both] - full.opening_scale[1:][both])
    assert np.all(ds <= 1e-7 * np.maximum(1.0, full.opening_scale[1:][both]))
