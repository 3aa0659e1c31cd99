"""Foothold candidates: even, area-proportional, deterministic grids on floors, walls and ramps;
occluded spots dropped; reachability decided by IK (FK of the returned joints as the oracle)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import robots
from scenarios import load_scenario, primitives
from scenarios.errors import TerrainError
from scenarios.footholds import leg_reach, reachable_footholds, sample_footholds
from scenarios.terrain import Terrain


def test_grid_density_is_area_proportional():
    spacing = 0.05
    ground = primitives.plane("ground", 0.8, size=(2.0, 1.0))
    wall = primitives.box("wall", 1.0, size=(1.0, 0.1, 0.5), center=(0.0, 2.0, 0.25))
    ramp = primitives.incline(
        "ramp", 0.6, angle=math.radians(30), length=1.0, width=1.0, start=(3, 0, 0), sides=False
    )
    terrain = Terrain((ground, wall, ramp))
    fs = sample_footholds(terrain, spacing)
    counts = np.bincount(fs.surface_index, minlength=3)
    assert counts[0] == pytest.approx(2.0 * 1.0 / spacing**2)  # 40 x 20 cell centres exactly
    assert counts[1] == pytest.approx(wall.area / spacing**2)  # 5 faces, aligned with the grid
    assert counts[2] == pytest.approx(ramp.area / spacing**2, rel=0.05)
    # candidates lie on their surfaces with the surface normal and mu
    closest = terrain.closest_points(fs.position)
    np.testing.assert_allclose(closest.distance, 0.0, atol=1e-9)
    np.testing.assert_allclose(np.einsum("ij,ij->i", closest.normal, fs.normal), 1.0, atol=1e-9)
    np.testing.assert_allclose(fs.mu, terrain.mu[fs.surface_index])
    # the wall's sides are sampled too: horizontal normals are there
    wall_normals = fs.normal[fs.surface_index == 1]
    assert np.sum(np.abs(wall_normals[:, 1]) > 0.99) == pytest.approx(2 * 1.0 * 0.5 / spacing**2)
    # the ground grid is even: nearest-neighbour distance equals the spacing everywhere
    pts = fs.position[fs.surface_index == 0]
    d = np.linalg.norm(pts[:, None, :2] - pts[None, :, :2], axis=2)
    np.fill_diagonal(d, np.inf)
    np.testing.assert_allclose(d.min(axis=1), spacing, atol=1e-9)


def test_surfaces_without_footholds_are_not_sampled():
    """``foothold = False`` (a climbing wall's face): an obstacle, never a candidate, unless the
    caller names it; the holds on it are sampled as before."""
    from dataclasses import replace

    wall = replace(
        primitives.box("wall", 0.3, size=(0.1, 1.0, 1.0), center=(-0.05, 0.0, 0.5)), foothold=False
    )
    hold = primitives.box("hold", 0.8, size=(0.03, 0.06, 0.03), center=(0.015, 0.0, 0.5))
    terrain = Terrain((wall, hold))
    np.testing.assert_array_equal(terrain.foothold, [False, True])
    fs = sample_footholds(terrain, 0.01)
    assert len(fs) > 0 and set(fs.surface_index.tolist()) == {1}
    named = sample_footholds(terrain, 0.01, surfaces=["wall"])
    assert len(named) > 0 and set(named.surface_index.tolist()) == {0}
    with pytest.raises(TerrainError, match="foothold must be True or False"):
        replace(hold, foothold="no")


def test_sampling_is_deterministic_and_region_limited():
    scenario = load_scenario("rough")
    a = sample_footholds(scenario.terrain, 0.04)
    b = sample_footholds(scenario.terrain, 0.04)
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.surface_index, b.surface_index)
    region = np.array([[-0.3, -0.2, -1.0], [0.4, 0.3, 1.0]])
    c = sample_footholds(scenario.terrain, 0.04, region=region)
    assert 0 < len(c) < len(a)
    assert np.all((c.position >= region[0]) & (c.position <= region[1]))
    inside = np.all((a.position >= region[0]) & (a.position <= region[1]), axis=1)
    assert len(c) == np.sum(inside)  # the region is a filter of the full grid, nothing lost
    # heightfield: about one candidate per spacing^2 of (slightly larger than flat) area
    assert len(a) == pytest.approx(scenario.terrain.surfaces[0].area / 0.04**2, rel=0.05)


def test_occluded_and_cramped_spots_are_dropped():
    ground = primitives.plane("ground", 0.8, size=(1.0, 1.0))
    stone = primitives.box("stone", 0.8, size=(0.2, 0.2, 0.1), center=(0.0, 0.0, 0.05))
    roof = primitives.box("roof", 0.8, size=(0.2, 1.0, 0.02), center=(0.4, 0.0, 0.03), bottom=True)
    terrain = Terrain((ground, stone, roof))
    fs = sample_footholds(terrain, 0.02)
    g = fs.position[fs.surface_index == 0]
    assert not np.any((np.abs(g[:, 0]) < 0.1) & (np.abs(g[:, 1]) < 0.1))  # inside the stone
    under_roof = (np.abs(g[:, 0] - 0.4) < 0.1) & (np.abs(g[:, 1]) < 0.5)
    assert np.any(under_roof)  # 2 cm of room: kept with no clearance asked
    tight = sample_footholds(terrain, 0.02, clearance=0.03)
    g = tight.position[tight.surface_index == 0]
    assert not np.any((np.abs(g[:, 0] - 0.4) < 0.1) & (np.abs(g[:, 1]) < 0.5))
    only_stone = sample_footholds(terrain, 0.02, surfaces=["stone"])
    assert set(only_stone.surface_index.tolist()) == {1}


def test_sampling_errors():
    terrain = Terrain((primitives.plane("g", 0.5, size=(1, 1)),))
    with pytest.raises(TerrainError, match="spacing"):
        sample_footholds(terrain, 0.0)
    with pytest.raises(TerrainError, match="region"):
        sample_footholds(terrain, 0.1, region=[[1, 1, 1], [0, 0, 0]])
    with pytest.raises(TerrainError, match="no surface"):
        sample_footholds(terrain, 0.1, surfaces=["nope"])


@pytest.mark.parametrize("name", ["flat", "chimney"])
def test_reachable_footholds_agree_with_ik_and_fk(name):
    scenario = load_scenario(name)
    robot = scenario.robot
    pose = scenario.start.base_pose
    fs = sample_footholds(scenario.terrain, 0.03)
    for leg_name in robot.leg_names:
        leg = robot.leg(leg_name)
        reach = reachable_footholds(robot, leg_name, pose, fs)
        assert len(reach) > 10
        # the start foothold's neighbourhood is reachable
        start = scenario.start.footholds[leg_name].position
        nearest = np.min(np.linalg.norm(fs.position[reach.indices] - start, axis=1))
        assert nearest < 0.03
        # FK of the returned joints puts the contact point on the candidate
        for k in range(0, len(reach), max(1, len(reach) // 15)):
            i = reach.indices[k]
            q = robot.q_with(pose, None, **{leg_name: reach.q_leg[k]})
            centre = robots.foot_positions_in_world(robot, q)[robot.leg_names.index(leg_name)]
            contact = centre - leg.foot_radius * fs.normal[i]
            np.testing.assert_allclose(contact, fs.position[i], atol=1e-6)
            assert np.all(reach.q_leg[k] >= leg.lower_limits - 1e-9)
            assert np.all(reach.q_leg[k] <= leg.upper_limits + 1e-9)
        # the sphere pre-filter loses nothing: IK on every candidate gives the same set
        full = robots.solve_leg_ik_batch(robot, leg_name, pose, fs.position, fs.normal)
        np.testing.assert_array_equal(np.nonzero(full.success)[0], reach.indices)


def test_leg_reach_bounds_the_workspace():
    robot = robots.load_robot("solo12")
    hip, reach = leg_reach(robot, "LF")
    np.testing.assert_allclose(hip, [0.1946, 0.0875, 0.0], atol=1e-9)
    rng = np.random.default_rng(6)
    leg = robot.leg("LF")
    for q_leg in rng.uniform(
        leg.lower_limits.clip(-3.2), leg.upper_limits.clip(None, 3.2), (50, 3)
    ):
        q = robot.q_with(robots.BasePose(np.zeros(3)), None, LF=q_leg)
        foot = robots.foot_positions_in_world(robot, q)[0]
        assert np.linalg.norm(foot - hip) + leg.foot_radius <= reach + 1e-9
