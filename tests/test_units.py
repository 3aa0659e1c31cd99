"""Loads and priorities over many decades (forcedist.units) and the certified verdict of every
result (forcedist.exact: extras["certified"], extras["uncertified_reason"]).

Oracle: the mathematics of the units. s* does not depend on the unit of force and scales with
the priorities (every P_i times p: s* times p, margins unchanged), so a stance scaled by 1e-200 ..
1e300 must give the same s* (to 1e-9 relative), forces scaled alike, and a certificate that
:func:`forcedist.exact.verify_certificate` accepts in the scaled units; priorities spanning more
than PRIORITY_RATIO_MAX raise a PriorityError naming the allowed range.
"""

from __future__ import annotations

import numpy as np
import pytest

from forcedist.batch import solve_batch
from forcedist.errors import PriorityError
from forcedist.exact import solve_exact, verify_certificate
from forcedist.paper_example import paper_problem
from forcedist.problem import Contact, ContactProblem
from forcedist.units import PRIORITY_RATIO_MAX, normalised


def _with_priorities(problem, P):
    return ContactProblem.from_arrays(
        problem.positions, problem.normals, problem.mu, problem.force, problem.moment, P
    )


@pytest.mark.parametrize("load", [1e-300, 1e-160, 1e-30, 1e30, 1e150, 1e300])
def test_loads_over_many_decades(load):
    base = paper_problem()
    ref = solve_exact(base)
    problem = base.scaled_load(load)
    result = solve_exact(problem)
    assert result.feasible and result.extras["certified"]
    assert result.opening_scale == pytest.approx(ref.opening_scale, rel=1e-9)
    np.testing.assert_allclose(result.forces / load, ref.forces, rtol=1e-7, atol=1e-9)
    assert verify_certificate(problem, result)
    batch = solve_batch(
        problem.positions[None],
        problem.normals[None],
        problem.mu[None],
        problem.force[None],
        problem.moment[None],
    )
    assert batch.certified[0] and batch.opening_scale[0] == pytest.approx(ref.opening_scale)


@pytest.mark.parametrize("scale", [1e-200, 1e-40, 1e40, 1e154, 1e300])
def test_uniform_priorities_over_many_decades(scale):
    base = paper_problem()
    ref = solve_exact(base)
    problem = _with_priorities(base, [scale] * 3)
    result = solve_exact(problem)
    assert result.extras["certified"] and verify_certificate(problem, result)
    assert result.opening_scale / scale == pytest.approx(ref.opening_scale, rel=1e-9)
    np.testing.assert_allclose(result.margins, ref.margins, atol=1e-9)


@pytest.mark.parametrize("ratio", [1e2, 1e4, 1e6])
def test_priority_ratios_up_to_the_limit_are_solved(ratio):
    from _conic_oracle import oracle_s_star

    problem = _with_priorities(paper_problem(), [ratio, 1.0, 1.0])
    result = solve_exact(problem)
    assert result.extras["certified"] and verify_certificate(problem, result)
    assert abs(result.opening_scale - oracle_s_star(problem, tol=1e-11)) <= 1e-7


def test_priority_ratio_beyond_the_limit_is_a_named_error():
    problem = _with_priorities(paper_problem(), [PRIORITY_RATIO_MAX * 100, 1.0, 1.0])
    with pytest.raises(PriorityError, match=r"at most 1e\+06"):
        solve_exact(problem)
    with pytest.raises(PriorityError, match="stance 0"):
        solve_batch(
            problem.positions[None],
            problem.normals[None],
            problem.mu[None],
            problem.force[None],
            problem.moment[None],
            problem.priorities[None],
        )


def test_normalised_is_exact_powers_of_two_and_identity_when_not_needed():
    base = paper_problem()
    assert normalised(base)[0] is base
    scaled, load, prio = normalised(_with_priorities(base.scaled_load(1e200), [1e-100] * 3))
    assert np.log2(load) == round(np.log2(load)) and np.log2(prio) == round(np.log2(prio))
    assert 0.1 <= np.max(np.abs(scaled.force)) <= 100.0
    assert scaled.priorities.max() == pytest.approx(1.0, rel=0.5)


def test_every_result_states_whether_its_certificate_holds():
    # a chimney without force limits: the optimum lies at infinite squeeze, an estimate
    contacts = (
        Contact([-1.0, 0, 0], [1, 0, 0], 0.5),
        Contact([1.0, 0, 0], [-1, 0, 0], 0.5),
    )
    chimney = ContactProblem(contacts, [0, 0, -10.0], [0, 0, 0])
    result = solve_exact(chimney)
    assert result.extras["certified"] is False
    assert "infinite squeeze" in result.extras["uncertified_reason"]
    assert result.to_dict()["certified"] is False
    # and an ordinary stance says it is certified
    ok = solve_exact(paper_problem())
    assert ok.extras["certified"] is True and "uncertified_reason" not in ok.extras
