"""forcedist.sub_stances: stances of 4 .. 6 friction contacts decided by a three-contact
sub-stance, against forcedist.exact.solve_exact one stance at a time (verdict, s* to 1e-7
relative to max(1, s*)); every decided stance re-checked by the closed-form bounds of
forcedist.bounds in the problem's units (forces balanced to 1e-9 of the load and inside their
cones at s*, the non-strict Farkas bound of the dual wrench within 1e-7, or a separating
wrench); the ranking against the least-squares solution of the equilibrium equations and the
plain-float order of forcedist.dual_scalar."""

from __future__ import annotations

import sys
from itertools import combinations
from pathlib import Path

import numpy as np
import pytest

from forcedist.bounds import cone_angles, lower_bound, opening_demands
from forcedist.dual_scalar import _sub_stance_order
from forcedist.errors import ShapeError
from forcedist.exact import solve_exact
from forcedist.exact_vector import INFEASIBLE, OPTIMAL, UNDECIDED
from forcedist.sub_stances import min_norm_loads, solve_sub_stances, sub_stance_order

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from stance_families import hard, problems, standard


def _unit(normals):
    return normals / np.linalg.norm(normals, axis=-1, keepdims=True)


@pytest.mark.parametrize("family", [hard, standard])
@pytest.mark.parametrize("k", [4, 5, 6])
@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_decided_stances_match_solve_exact_and_are_certified(family, k, opening):
    N = 50
    st = family(N, k, seed=500 + k)
    sol = solve_sub_stances(
        st.positions, _unit(st.normals), st.mu, st.priorities, st.force, st.moment, opening, 3
    )
    opt, inf = sol.status == OPTIMAL, sol.status == INFEASIBLE
    assert np.any(opt) and np.any(sol.status == UNDECIDED)
    # (some optima with four contacts loaded, by the Newton)
    assert np.any(opt & (sol.sub_stance[:, 0] < 0))
    assert np.any(inf) or family is standard
    assert np.all(np.isnan(sol.opening_scale[~opt]))
    for i, problem in enumerate(problems(st)):
        if sol.status[i] == UNDECIDED:
            assert np.all(sol.sub_stance[i] == -1)
            continue
        single = solve_exact(problem, opening=opening)
        assert single.feasible == opt[i], i
        y = sol.dual_wrench[i]
        if not opt[i]:
            assert lower_bound(problem, y, opening=opening) == np.inf
            continue
        s = sol.opening_scale[i]
        assert abs(single.opening_scale - s) <= 1e-7 * max(1.0, s)
        forces = sol.forces[i]
        assert np.max(np.abs(problem.residual(forces))) <= 1e-9 * problem.load_scale
        sigma = opening_demands(
            cone_angles(problem.normals, forces), problem.mu, problem.priorities, opening
        )
        assert abs(np.max(sigma) - s) <= 1e-9 * max(1.0, s)
        assert lower_bound(problem, y, opening=opening, strict=False) >= s - 1e-7 * max(1.0, s)
        assert np.all(sol.cone_multipliers[i] >= 0.0)
        if sol.sub_stance[i, 0] >= 0:
            # a sub-stance's optimum: the forces and multipliers live on it only
            off = np.setdiff1d(np.arange(k), sol.sub_stance[i])
            assert np.all(forces[off] == 0.0) and np.all(sol.cone_multipliers[i, off] == 0.0)


def test_more_rounds_decide_a_superset_with_the_same_answers():
    st = hard(200, 4, seed=7)
    args = (st.positions, _unit(st.normals), st.mu, st.priorities, st.force, st.moment)
    one = solve_sub_stances(*args, rounds=1)
    two = solve_sub_stances(*args, rounds=2)
    decided = one.status != UNDECIDED
    assert np.array_equal(one.status[decided], two.status[decided])
    assert np.sum(two.status != UNDECIDED) > np.sum(decided)
    s1, s2 = one.opening_scale[decided], two.opening_scale[decided]
    assert np.array_equal(np.isnan(s1), np.isnan(s2))
    assert np.nanmax(np.abs(s1 - s2) / np.maximum(1.0, s2)) <= 1e-7
    none = solve_sub_stances(*args, rounds=0)
    assert np.all(none.status == UNDECIDED)


def test_min_norm_loads_are_the_least_squares_equilibrium_forces():
    """|F_i| of f = argmin |f| subject to A f + w = 0 (numpy.linalg.lstsq on the 6 x 3k
    equilibrium matrix) to 1e-9 of the load; NaN for collinear contacts."""
    st = hard(20, 5, seed=3)
    loads = min_norm_loads(st.positions, st.force, st.moment)
    for i, problem in enumerate(problems(st)):
        f = np.linalg.lstsq(problem.equilibrium_matrix(), -problem.wrench, rcond=None)[0]
        ref = np.linalg.norm(f.reshape(-1, 3), axis=-1)
        assert np.max(np.abs(loads[i] - ref)) <= 1e-9 * problem.load_scale
    line = np.zeros((1, 4, 3))
    line[0, :, 0] = [0.0, 1.0, 2.0, 3.0]
    assert np.all(np.isnan(min_norm_loads(line, np.array([[0, 0, -1.0]]), np.zeros((1, 3)))))


@pytest.mark.parametrize("k", [4, 6])
def test_order_is_dual_scalars(k):
    st = hard(30, k, seed=11 + k)
    order = sub_stance_order(st.positions, st.force, st.moment)
    triples = list(combinations(range(k), 3))
    for i in range(30):
        ref = _sub_stance_order(
            st.positions[i].tolist(), st.force[i].tolist(), st.moment[i].tolist()
        )
        assert [triples[j] for j in order[i]] == ref


def test_contact_counts_outside_the_stage_raise():
    st = hard(2, 3, seed=1)
    with pytest.raises(ShapeError, match="3"):
        solve_sub_stances(st.positions, st.normals, st.mu, st.priorities, st.force, st.moment)
