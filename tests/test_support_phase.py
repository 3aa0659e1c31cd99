"""OMPL support-phase planning on analytic validity functions (geometry as the oracle)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from planner.support_phase import (
    PhaseSettings,
    SupportPhaseError,
    densify,
    plan_support_phase,
)

LOWER = np.array([-1.0, -1.0, 0.1, -1.0])
UPPER = np.array([1.0, 1.0, 0.4, 1.0])
START = np.array([-0.6, 0.0, 0.25, 0.0])
GOAL = np.array([0.6, 0.0, 0.25, 0.3])


def wall(x: np.ndarray) -> bool:
    """A wall |x| < 0.1 for y < 0.4 (the base must go around it, through y >= 0.4)."""
    return not (abs(x[0]) < 0.1 and x[1] < 0.4)


def test_direct_motion_when_free():
    calls = []

    def free(x):
        calls.append(x)
        return True

    path = plan_support_phase(START, GOAL, free, LOWER, UPPER)
    assert path.success and path.planner == "direct"
    steps = np.linalg.norm(np.diff(path.states[:, :3], axis=0), axis=1)
    assert steps.max() <= 0.02 + 1e-12
    assert np.abs(np.diff(path.states[:, 3])).max() <= 0.05 + 1e-12
    assert np.allclose(path.states[0], START) and np.allclose(path.states[-1], GOAL)


def test_around_a_wall_every_dense_state_valid_and_deterministic():
    a = plan_support_phase(START, GOAL, wall, LOWER, UPPER, seed=3)
    b = plan_support_phase(START, GOAL, wall, LOWER, UPPER, seed=3)
    assert a.success and a.planner == "RRTConnect"
    assert all(wall(x) for x in a.states)
    assert np.max(a.states[:, 1]) >= 0.4  # it went around
    steps = np.linalg.norm(np.diff(a.states[:, :3], axis=0), axis=1)
    assert steps.max() <= 0.02 + 1e-12
    assert np.array_equal(a.states, b.states)  # same seed, same path


def test_margin_objective_prefers_high_margin():
    # two ways around an obstacle block |x| < 0.1, |y| < 0.3: margin is low for y > 0
    def valid(x):
        return not (abs(x[0]) < 0.1 and abs(x[1]) < 0.3)

    def margin(x):
        return 0.05 if x[1] > 0 else 0.9

    settings = PhaseSettings(optimize_iterations=1500, margin_weight=1.0)
    path = plan_support_phase(START, GOAL, valid, LOWER, UPPER, margin=margin, seed=1,
                              settings=settings)  # fmt: skip
    assert path.success and path.cost is not None
    assert all(valid(x) for x in path.states)
    middle = path.states[np.abs(path.states[:, 0]) < 0.1]
    assert np.all(middle[:, 1] < 0)  # it passed on the high-margin side


def test_failures_are_results():
    blocked = plan_support_phase(START, GOAL, lambda x: abs(x[0]) > 0.1, LOWER, UPPER,
                                 settings=PhaseSettings(max_polls=300, time_limit=2.0))  # fmt: skip
    assert not blocked.success and "no path" in blocked.reason
    bad_start = plan_support_phase(START, GOAL, lambda x: x[0] > -0.5, LOWER, UPPER)
    assert not bad_start.success and "start" in bad_start.reason


def test_errors_in_the_validity_function_propagate():
    def broken(x):
        raise ZeroDivisionError("boom")

    with pytest.raises(ZeroDivisionError):
        plan_support_phase(START, GOAL, broken, LOWER, UPPER)


def test_bad_input():
    with pytest.raises(SupportPhaseError, match="same size"):
        plan_support_phase(START[:3], GOAL, wall, LOWER, UPPER)
    with pytest.raises(SupportPhaseError, match="outside the bounds"):
        plan_support_phase(START + 5, GOAL, wall, LOWER, UPPER)


def test_densify_bounds_steps():
    dense = densify(np.array([[0, 0, 0, 0], [0.1, 0, 0, 0.3]]), 0.02, 0.05)
    assert len(dense) == 7  # the angle (0.3 / 0.05 = 6 steps) dominates
    assert np.allclose(dense[-1], [0.1, 0, 0, 0.3])


def test_no_ompl_output_and_no_leak_warnings_at_exit():
    code = textwrap.dedent(
        """
        import numpy as np
        from planner.support_phase import plan_support_phase, PhaseSettings
        wall = lambda x: not (abs(x[0]) < 0.1 and x[1] < 0.4)
        lo, hi = np.array([-1, -1, 0.1, -1.0]), np.array([1, 1, 0.4, 1.0])
        p = plan_support_phase([-0.6, 0, 0.25, 0], [0.6, 0, 0.25, 0], wall, lo, hi,
                               margin=lambda x: 0.5,
                               settings=PhaseSettings(optimize_iterations=200))
        assert p.success
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "leaked" not in out.stderr and "nanobind" not in out.stderr, out.stderr
    assert out.stdout == "" and "Info" not in out.stderr and "Warning" not in out.stderr
