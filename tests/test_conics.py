"""Conic sections of the friction cones: coefficients, classification, sections, projections."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from forcedist.component_frame import component_frame
from forcedist.conics import Conic, ConicKind, Interval, contact_conics, quadratic_interval
from forcedist.errors import ParameterError
from forcedist.paper_example import paper_problem


def _cone(n, mu, a=(0.0, 0.0, 1.0), u=(1.0, 0.0, 0.0), v=(0.0, 1.0, 0.0)):
    n = np.asarray(n, float) / np.linalg.norm(n)
    return Conic.from_cone(a, u, v, n, mu, ("x", "y"), "E", 1.0)


def _inside_cone(F, n, mu):
    n = np.asarray(n, float) / np.linalg.norm(n)
    normal = F @ n
    tangential = np.linalg.norm(F - np.outer(normal, n), axis=-1)
    return (normal >= 0) & (tangential <= mu * normal)


def test_coefficients_are_the_quadratic_form():
    rng = np.random.default_rng(0)
    frame = component_frame(paper_problem())
    mu = np.array([0.2, 0.32, 0.15])
    for i, conic in enumerate(contact_conics(frame, mu)):
        u, v = frame.edge_vectors(i)
        n = frame.normals[i]
        Q = np.eye(3) - (1 + mu[i] ** 2) * np.outer(n, n)
        for x, y in rng.normal(size=(20, 2)) * 3:
            F = frame.offsets[i] + u * x + v * y
            assert conic.evaluate(x, y) == pytest.approx(F @ Q @ F, abs=1e-12)
            assert conic.normal_force(x, y) == pytest.approx(F @ n, abs=1e-12)


def test_paper_conics_are_ellipses_with_physical_centres():
    for conic in contact_conics(component_frame(paper_problem()), [0.2, 0.32, 0.15]):
        assert conic.kind is ConicKind.ELLIPSE
        c = conic.center()
        assert conic.contains(*c)


@pytest.mark.parametrize(
    ("normal", "mu", "kind"),
    [
        ([0, 0, 1], 0.5, ConicKind.ELLIPSE),  # plane z = 1 perpendicular to the axis
        ([1, 0, 1], 1.0, ConicKind.PARABOLA),  # axis at 45 deg, half-angle 45 deg
        ([1, 0, 0.3], 0.5, ConicKind.HYPERBOLA),  # steeply tilted normal
        ([0, 0, 1], 0.0, ConicKind.DEGENERATE),  # mu = 0: a ray, the conic is a point
    ],
)
def test_classification(normal, mu, kind):
    assert _cone(normal, mu).kind is kind


def test_plane_through_apex_is_degenerate():
    conic = _cone([0, 0, 1], 0.5, a=(0.0, 0.0, 0.0))
    assert conic.kind is ConicKind.DEGENERATE


@pytest.mark.parametrize(
    ("normal", "mu"),
    [
        ([0, 0, 1], 0.5),
        ([1, 0, 1], 1.0),
        ([1, 0, 0.3], 0.5),
        ([1, 0.2, 0.6], 0.7),
        ([0, 0, -1], 0.5),
        ([1, 1, 0.05], 0.05),
    ],
)
def test_membership_matches_the_cone_and_projection_matches_sampling(normal, mu):
    conic = _cone(normal, mu)
    grid = np.linspace(-6, 6, 241)
    X, Y = np.meshgrid(grid, grid, indexing="ij")
    F = np.stack([X, Y, np.ones_like(X)], axis=-1)
    expected = _inside_cone(F.reshape(-1, 3), normal, mu).reshape(X.shape)
    unit = np.asarray(normal, float) / np.linalg.norm(normal)
    nf = F @ unit
    slack = np.abs(np.linalg.norm(F - nf[..., None] * unit, axis=-1) - mu * np.abs(nf))
    clear = slack > 1e-9  # leave out grid points on the cone surface (round-off decides them)
    np.testing.assert_array_equal(conic.contains(X, Y, tol=0.0)[clear], expected[clear])
    for axis, values in ((0, X), (1, Y)):
        proj = conic.projection(axis)
        if not expected.any():  # the region is empty or outside the sampled window
            if not proj.empty:
                probe = proj.lower + 1.0 if np.isfinite(proj.lower) else proj.upper - 1.0
                s, e = conic.section(axis, probe)
                assert s <= e and (abs(s) > 6 or abs(e) > 6 or abs(probe) > 6)
            continue
        lo, hi = values[expected].min(), values[expected].max()
        step = grid[1] - grid[0]
        # sampled extent lies inside the exact projection, and reaches it within a grid step
        assert proj.lower <= lo + 1e-12 and hi <= proj.upper + 1e-12
        for end, sampled, sign in ((proj.lower, lo, -1.0), (proj.upper, hi, 1.0)):
            if np.isfinite(end):
                assert abs(sampled - end) <= step + 1e-9
            else:  # unbounded: the section far out on that side is non-empty
                s, e = conic.section(axis, sign * 1e4)
                assert s <= e


def test_hyperbola_projection_is_unbounded_and_honours_the_bound():
    conic = _cone([1, 0, 0.3], 0.5)
    proj = conic.projection(0)
    assert not proj.bounded
    clipped = conic.projection(0, bound=50.0)
    assert clipped.bounded and clipped.clipped
    assert clipped.upper == 50.0 or clipped.lower == -50.0
    assert not conic.projection(0, bound=None).clipped


def test_wrong_nappe_is_empty():
    # the plane z = 1 cuts the nappe n . F < 0 of a cone about -z: no physical point
    conic = _cone([0, 0, -1], 0.5)
    assert conic.kind is ConicKind.ELLIPSE
    assert conic.is_empty()
    assert not conic.contains(0.0, 0.0)


def test_section_is_the_exact_slice():
    conic = _cone([0.3, -0.2, 1.0], 0.6)
    for y in np.linspace(-2, 2, 9):
        s, e = conic.section(1, y)
        xs = np.linspace(-8, 8, 4001)
        inside = xs[conic.contains(xs, y, tol=0.0)]
        if inside.size == 0:
            assert s > e
            continue
        assert s <= inside.min() + 1e-9 and inside.max() <= e + 1e-9
        assert inside.min() - s < 0.005 and e - inside.max() < 0.005
        assert abs(conic.evaluate(s, y)) < 1e-9 and abs(conic.evaluate(e, y)) < 1e-9


@settings(max_examples=150, derandomize=True, deadline=None)
@given(
    st.floats(-3, 3),
    st.floats(-3, 3),
    st.floats(-3, 3),
    st.floats(-2, 2),
    st.floats(-2, 2),
    st.sampled_from([0.0, 1.0]),
)
def test_quadratic_interval_against_sampling(c2, c1, c0, l1, l0, zero_c2):
    c2 = c2 * zero_c2
    lo, hi = -5.0, 5.0
    start, end = quadratic_interval(c2, c1, c0, l1, l0, lo, hi)
    t = np.linspace(lo, hi, 2001)
    ok = (c2 * t * t + c1 * t + c0 <= 0) & (l1 * t + l0 >= 0)
    if not ok.any():
        # the set may be non-empty between samples only in a sliver narrower than a step
        assert start > end or end - start < 0.01
        return
    assert start <= t[ok].min() + 1e-9 and t[ok].max() <= end + 1e-9
    if c2 >= 0:  # convex sublevel set: one interval, exactly the samples' hull
        assert np.all(ok[(t >= start) & (t <= end)][1:-1])


def test_interval_helpers():
    a = Interval(0.0, 2.0)
    assert a.intersect(Interval(1.0, 3.0)) == Interval(1.0, 2.0)
    assert a.intersect(Interval(3.0, 4.0)).empty
    assert Interval(-np.inf, 5.0).clip(2.0) == Interval(-2.0, 2.0, True)
    assert a.width == 2.0 and a.bounded and a.contains(2.0)


def test_bad_mu_and_axis():
    with pytest.raises(ParameterError):
        _cone([0, 0, 1], -0.1)
    with pytest.raises(ParameterError):
        _cone([0, 0, 1], 0.5).projection(2)
