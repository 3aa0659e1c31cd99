"""The s* = 0 test (forcedist.zero_opening): the plain-float screen never excludes a stance the
vectorised test accepts, excludes what is provably outside, and leaves the rest undecided.

Oracle: numpy's least squares (the load's distance to the span of the normal wrenches, in the
scaled units of forcedist.units.scale_stances) and the vectorised test itself."""

from __future__ import annotations

import numpy as np
import pytest

from forcedist.exact import _zero_opening, solve_exact
from forcedist.problem import Contact, ContactProblem
from forcedist.units import scale_stances
from forcedist.zero_opening import EXCLUDED_DISTANCE, normal_only_excluded, normal_only_solution


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _normal_wrenches(positions, normals):
    """(6, k) columns (n_i, p_i x n_i) in scaled units, and the scaled load of (F, M)."""
    pos_s, *_ = scale_stances(positions[None], np.zeros((1, 3)), np.zeros((1, 3)))
    return np.concatenate([normals, np.cross(pos_s[0], normals)], axis=-1).T


def _scaled_load(positions, force, moment):
    *_, w_s, _c, _l, _lam = scale_stances(positions[None], force[None], moment[None])
    return w_s[0]


def _load_of(positions, normals, w_scaled):
    """(F, M) about the origin whose scaled load is ``w_scaled`` (load factor 1)."""
    centre = positions.mean(axis=0)
    length = np.max(np.linalg.norm(positions - centre, axis=-1))
    force = w_scaled[:3]
    moment = w_scaled[3:] * length + np.cross(centre, force)
    return force, moment


def _excluded(positions, normals, force, moment) -> bool:
    return normal_only_excluded(
        positions.tolist(), normals.tolist(), force.tolist(), moment.tolist()
    )


def _accepted(positions, normals, force, moment) -> bool:
    pos_s, _F, _M, w_s, *_ = scale_stances(positions[None], force[None], moment[None])
    ok, _lam = normal_only_solution(pos_s, normals[None], w_s)
    return bool(ok[0])


def _random_stance(rng, k, offset, size, tilt):
    positions = offset + size * rng.normal(size=(k, 3))
    normals = np.array([_unit([*(tilt * rng.normal(size=2)), 1.0]) for _ in range(k)])
    return positions, normals


@pytest.mark.parametrize("k", [2, 3, 4, 5])
def test_generic_loads_are_excluded_and_never_accepted(k):
    """Random stances (tilted normals, a random load, positions far from the origin and at
    several scales): the screen excludes nearly all of them (k < 6 normal wrenches cannot span
    R^6), and every one it excludes the vectorised test rejects."""
    rng = np.random.default_rng(100 + k)
    excluded = 0
    trials = 200
    for trial in range(trials):
        offset = rng.normal(size=3) * [1.0, 1e3, 1e-3][trial % 3]
        size = [1.0, 1e-3, 1e3][trial % 3]
        positions, normals = _random_stance(rng, k, offset, size, tilt=0.5)
        force, moment = rng.normal(size=3) * 10, rng.normal(size=3) * 10 * size
        if _excluded(positions, normals, force, moment):
            excluded += 1
            assert not _accepted(positions, normals, force, moment)
    assert excluded >= 0.95 * trials


@pytest.mark.parametrize("k", [2, 3, 4, 5])
def test_loads_carried_along_the_normals_are_never_excluded(k):
    """-w = sum lambda_i g_i with lambda >= 0 (s* = 0 by construction): never excluded, and the
    vectorised test accepts it."""
    rng = np.random.default_rng(200 + k)
    for _ in range(100):
        positions, normals = _random_stance(rng, k, rng.normal(size=3) * 5, 1.0, tilt=0.5)
        lam = rng.uniform(0.1, 2.0, size=k)
        w = -_normal_wrenches(positions, normals) @ lam
        force, moment = _load_of(positions, normals, w)
        assert not _excluded(positions, normals, force, moment)
        assert _accepted(positions, normals, force, moment)


@pytest.mark.parametrize(
    "distance, excluded",
    [(1e-4, True), (3 * EXCLUDED_DISTANCE, True), (EXCLUDED_DISTANCE / 3, False), (1e-9, False)],
)
def test_threshold_is_the_relative_distance_to_the_span(distance, excluded):
    """A load at a chosen relative distance from the span (the least-squares oracle gives the
    orthogonal direction): excluded exactly when the distance exceeds EXCLUDED_DISTANCE."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        positions, normals = _random_stance(rng, 4, rng.normal(size=3), 0.4, tilt=0.4)
        G = _normal_wrenches(positions, normals)
        inside = -G @ rng.uniform(0.5, 1.5, size=4)
        u = rng.normal(size=6)
        u -= G @ np.linalg.lstsq(G, u, rcond=None)[0]
        u /= np.linalg.norm(u)
        # |inside + t u| = |w| and t = distance |w| (u orthogonal to inside)
        t = distance * np.linalg.norm(inside) / np.sqrt(1 - distance**2)
        w = inside + t * u
        residual = w - G @ np.linalg.lstsq(G, w, rcond=None)[0]
        assert np.linalg.norm(residual) / np.linalg.norm(w) == pytest.approx(distance, rel=1e-6)
        force, moment = _load_of(positions, normals, w)
        assert _excluded(positions, normals, force, moment) is excluded


def test_parallel_normals_and_degenerate_stances_are_undecided():
    """Level stances (parallel normals: dependent normal wrenches), a zero load and coincident
    contacts are left to the test (False), whatever the load."""
    rng = np.random.default_rng(3)
    up = np.tile([0.0, 0.0, 1.0], (4, 1))
    positions = rng.normal(size=(4, 3)) * [1.0, 1.0, 0.0]
    for _ in range(20):
        force, moment = rng.normal(size=3), rng.normal(size=3)
        assert not _excluded(positions, up, force, moment)
    normals = np.array([_unit(v) for v in rng.normal(size=(3, 3)) + np.array([0.0, 0.0, 3.0])])
    assert not _excluded(positions[:3], normals, np.zeros(3), np.zeros(3))
    assert not _excluded(np.zeros((3, 3)), normals, np.ones(3), np.ones(3))


def test_zero_opening_answers_are_unchanged_by_the_screen(monkeypatch):
    """_zero_opening with and without the screen: the same verdict and forces on random four-
    and five-contact stances, half of them carried along their normals by construction."""
    import forcedist.zero_opening as zo

    rng = np.random.default_rng(11)
    problems = []
    for trial in range(80):
        k = 4 + trial % 2
        positions, normals = _random_stance(rng, k, rng.normal(size=3), 1.0, tilt=0.4)
        if trial % 4 < 2:
            w = -_normal_wrenches(positions, normals) @ rng.uniform(0.1, 2.0, size=k)
        else:
            w = rng.normal(size=6)
        force, moment = _load_of(positions, normals, w)
        contacts = [Contact(p, n, 0.5) for p, n in zip(positions, normals, strict=True)]
        problems.append(ContactProblem(contacts, force, moment))
    screened = [_zero_opening(p, "angle") for p in problems]
    monkeypatch.setattr(zo, "normal_only_excluded", lambda *args: False)
    plain = [_zero_opening(p, "angle") for p in problems]
    assert sum(r is not None for r in plain) >= 30
    for a, b in zip(screened, plain, strict=True):
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_array_equal(a.forces, b.forces)


def test_screened_stance_still_solves_exactly():
    """A generic four-contact stance the screen excludes still gets its certified optimum."""
    rng = np.random.default_rng(5)
    positions, normals = _random_stance(rng, 4, np.zeros(3), 1.0, tilt=0.3)
    positions[:, 2] = 0.0
    force, moment = np.array([0.5, -0.3, -10.0]), np.array([0.2, 0.1, 0.0])
    assert _excluded(positions, normals, force, moment)
    contacts = [Contact(p, n, 0.8) for p, n in zip(positions, normals, strict=True)]
    result = solve_exact(ContactProblem(contacts, force, moment))
    assert result.feasible and result.extras["certified"]
    assert result.opening_scale > 0.0


@pytest.mark.parametrize("factor", [1e-9, 1e-3, 1e3, 1e9])
def test_the_screen_does_not_depend_on_the_load_units(factor):
    """The screen's verdict is that of the load times any positive factor (relative distance):
    small and large loads are excluded as the unit load is."""
    rng = np.random.default_rng(13)
    for _ in range(30):
        positions, normals = _random_stance(rng, 4, rng.normal(size=3), 1.0, tilt=0.5)
        force, moment = rng.normal(size=3), rng.normal(size=3)
        verdict = _excluded(positions, normals, force, moment)
        assert _excluded(positions, normals, factor * force, factor * moment) is verdict
        if verdict:
            assert not _accepted(positions, normals, factor * force, factor * moment)


def test_a_contact_at_the_centroid_is_screened_too():
    """A contact at the centroid of the others (p_i = 0: its normal wrench is (n_i, 0), of norm
    1 exactly) with a generic load: excluded, and the vectorised test rejects it."""
    rng = np.random.default_rng(17)
    square = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
    positions = np.vstack([square, np.zeros(3)]) + np.array([0.3, -0.2, 1.0])
    excluded = 0
    for _ in range(20):
        normals = np.array([_unit([*(0.4 * rng.normal(size=2)), 1.0]) for _ in range(5)])
        force, moment = rng.normal(size=3), rng.normal(size=3)
        if _excluded(positions, normals, force, moment):
            excluded += 1
            assert not _accepted(positions, normals, force, moment)
    assert excluded == 20


def test_positions_and_normals_of_different_lengths_are_refused():
    """One normal per position: a shorter list of normals is a programming error (ValueError),
    not a silently shorter stance."""
    positions = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.2]]
    normals = [[0.0, 0.0, 1.0]] * 3
    with pytest.raises(ValueError):
        normal_only_excluded(positions, normals, [0.0, 0.0, -1.0], [0.1, 0.2, 0.0])


def test_six_or_more_contacts_are_undecided():
    """Six normal wrenches generically span R^6 (every load is in their span): the screen leaves
    k >= 6 to the vectorised test, whatever the load."""
    rng = np.random.default_rng(19)
    for k in (6, 8):
        positions, normals = _random_stance(rng, k, np.zeros(3), 1.0, tilt=0.5)
        assert not _excluded(positions, normals, rng.normal(size=3), rng.normal(size=3))
