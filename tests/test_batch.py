"""solve_batch: the same answers as one stance at a time, shapes, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from forcedist.batch import nullspace_parametrisation, solve_batch, solve_problems
from forcedist.errors import FrictionError, ShapeError
from forcedist.exact import solve_exact
from forcedist.general import solve_general
from forcedist.problem import ContactProblem


def stances(N, k, seed):
    rng = np.random.default_rng(seed)
    base = np.linspace(0, 2 * np.pi, k, endpoint=False)
    ang = base + rng.uniform(-0.3, 0.3, (N, k)) + rng.uniform(0, 2 * np.pi, (N, 1))
    rad = rng.uniform(0.6, 1.2, (N, k))
    pos = np.stack([rad * np.cos(ang), rad * np.sin(ang), -0.6 + 0.15 * rng.standard_normal((N, k))], -1)
    tilt = rng.uniform(0, 0.5, (N, k))
    az = rng.uniform(0, 2 * np.pi, (N, k))
    nrm = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], -1)
    mu = rng.uniform(0.4, 1.0, (N, k))
    P = rng.choice([0.5, 1.0, 2.0], (N, k))
    W = rng.uniform(5, 20, N)
    force = np.concatenate([0.15 * W[:, None] * rng.standard_normal((N, 2)), -W[:, None]], 1)
    moment = np.cross(np.concatenate([0.2 * rng.standard_normal((N, 2)), np.zeros((N, 1))], 1), force)
    return pos, nrm, mu, force, moment, P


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
    problems = [ContactProblem.from_arrays(pos[i], nrm[i], mu[i], force[i], moment[i], P[i]) for i in range(6)]
    batch = solve_problems(problems)
    for i, problem in enumerate(problems):
        single = solve_exact(problem)
        assert single.feasible == batch.feasible[i]
        if single.feasible:
            assert abs(single.opening_scale - batch.opening_scale[i]) <= 1e-9


def test_nullspace_parametrisation_balances_any_p():
    pos, nrm, mu, force, moment, P = stances(3, 5, seed=1)
    a, B = nullspace_parametrisation(pos, force, moment)
    p = np.random.default_rng(0).standard_normal((3, B.shape[-1]))
    F = a + np.einsum("nkdm,nm->nkd", B, p)
    for i in range(3):
        problem = ContactProblem.from_arrays(pos[i], nrm[i], mu[i], force[i], moment[i])
        assert np.max(np.abs(problem.residual(F[i]))) <= 1e-9 * problem.load_scale


def test_bad_input_raises_named_errors():
    pos, nrm, mu, force, moment, P = stances(2, 3, seed=2)
    with pytest.raises(ShapeError):
        solve_batch(pos[:, :2], nrm, mu, force, moment)
    bad_mu = mu.copy()
    bad_mu[1, 2] = -0.1
    with pytest.raises(FrictionError, match="-0.1"):
        solve_batch(pos, nrm, bad_mu, force, moment)
