"""Scenario files: every shipped scenario loads and its start stance stands; every broken file in
tests/scenario_files gets the error its first line promises; users' own files (mesh, URDF) load.

"Stands" is checked from first principles: forward kinematics of the start q puts every contact
point (foot centre - r n) on a terrain surface, the leg joints are within their limits, and the
exact solver's forces balance the body wrench (Pinocchio CoM) inside the friction cones with the
margins it claims (Eq. 24), all positive.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import robots
import scenarios.errors as errors
from forcedist.exact import solve_exact
from forcedist.opening import margins_from_mu_star
from scenarios import list_scenarios, load_scenario
from scenarios.primitives import box, plane
from scenarios.scenario import (
    SHIPPED_SCENARIOS,
    Foothold,
    RobotSpec,
    SettleError,
    min_margin,
    parse_scenario,
    scenario_path,
    settle_on_terrain,
    solve_margin,
    stance_problem,
    start_force_distribution,
    start_stance_problem,
)
from scenarios.terrain import Terrain

FILES = Path(__file__).parent / "scenario_files"
BROKEN = sorted(FILES.glob("*.toml"))


def test_shipped_scenarios_are_package_data():
    assert list_scenarios() == SHIPPED_SCENARIOS
    assert list_scenarios()[0] == "flat"
    for name in SHIPPED_SCENARIOS:
        path = scenario_path(name)
        assert path.is_file() and path.parent.name == "data" and path.suffix == ".toml"


@pytest.mark.parametrize("name", SHIPPED_SCENARIOS)
def test_shipped_scenario_start_stance_stands(name):
    scenario = load_scenario(name)
    robot = scenario.robot
    start = scenario.start
    assert scenario.name == name and scenario.robot_name == robot.name
    assert scenario.description
    legs = robot.leg_names
    assert list(start.footholds) == list(legs)
    np.testing.assert_allclose(start.q[:7], start.base_pose.q7, atol=1e-12)
    # feet on surfaces: FK contact points (centre - r n) on the terrain, within 1e-3 m
    normals = np.array([start.footholds[leg].normal for leg in legs])
    contacts = robots.contact_points_in_world(robot, start.q, normals)
    claimed = np.array([start.footholds[leg].position for leg in legs])
    np.testing.assert_allclose(contacts, claimed, atol=1e-6)
    closest = scenario.terrain.closest_points(contacts)
    assert np.all(closest.distance <= 1e-3)
    for i, leg in enumerate(legs):
        f = start.footholds[leg]
        assert scenario.terrain.names[closest.surface_index[i]] == f.surface
        assert f.mu == scenario.terrain.surface(f.surface).mu
        np.testing.assert_allclose(f.normal, closest.normal[i], atol=1e-9)
    # within reach: joints within limits (IK succeeded) and re-solved IK agrees
    assert robot.within_limits(start.q)
    for leg in legs:
        f = start.footholds[leg]
        ik = robots.solve_leg_ik(robot, leg, start.base_pose, f.position, f.normal)
        assert ik.success, (name, leg, ik.reason)
    # static equilibrium with a positive exact margin
    problem = start_stance_problem(scenario)
    result = solve_exact(problem, opening="angle")
    assert scenario.settings.opening == "angle" and result.method == "exact"
    assert result.feasible and result.bounded
    wrench = robots.body_wrench(robot, start.q, scenario.payload)
    np.testing.assert_allclose(problem.force, wrench.force_in_world, atol=1e-12)
    origin = start.base_pose.position
    # contacts: the feet in leg order, then one cable per tether (API.md D.3)
    n_feet = len(legs)
    assert len(problem.contacts) == n_feet + len(scenario.tethers)
    np.testing.assert_allclose(problem.positions[:n_feet], claimed - origin, atol=1e-12)
    if scenario.tethers:
        pin.framesForwardKinematics(robot.model, robot.data, start.q)
    for j, tether in enumerate(scenario.tethers):
        # the cable: attachment a = (Pinocchio placement of its frame) * offset, unit normal
        # toward the anchor, no friction, capped at the largest tension
        frame = robot.data.oMf[robot.model.getFrameId(tether.frame)]
        attachment = np.asarray(frame.act(np.asarray(tether.offset_in_frame)))
        direction = (tether.anchor_in_world - attachment) / np.linalg.norm(
            tether.anchor_in_world - attachment
        )
        np.testing.assert_allclose(problem.positions[n_feet + j], attachment - origin, atol=1e-12)
        np.testing.assert_allclose(problem.normals[n_feet + j], direction, atol=1e-12)
        assert problem.mu[n_feet + j] == 0.0
        assert problem.contacts[n_feet + j].max_force == tether.max_tension
    gravity = robot.mass * robots.GRAVITY
    payload = (
        np.zeros(3) if scenario.payload is None else np.asarray(scenario.payload.force_in_world)
    )
    np.testing.assert_allclose(problem.force, gravity + payload, atol=1e-9)
    forces = result.forces
    scale = np.linalg.norm(problem.force)
    residual = problem.residual(forces)
    assert np.linalg.norm(residual[:3]) <= 1e-6 * scale
    assert np.linalg.norm(residual[3:]) <= 1e-6 * scale
    magnitude = np.linalg.norm(forces, axis=1)
    loaded = magnitude > 1e-9 * scale  # a zero force is inside every cone
    cos = np.einsum("ij,ij->i", forces[loaded], problem.normals[loaded]) / magnitude[loaded]
    theta = np.arccos(np.clip(cos, -1.0, 1.0))
    claimed_phi = np.arctan(problem.mu) * (1.0 - result.margins)  # Eq. 24: phi* = (1 - N) phi
    assert np.all(theta <= claimed_phi[loaded] + 1e-6)
    np.testing.assert_allclose(
        margins_from_mu_star(problem.mu, result.mu_star), result.margins, atol=1e-9
    )
    # each cable pulls along itself toward its anchor with 0 <= T <= T_max (a ray, no friction)
    for j, tether in enumerate(scenario.tethers):
        force = forces[n_feet + j]
        tension = float(force @ problem.normals[n_feet + j])
        assert -1e-9 * scale <= tension <= tether.max_tension * (1.0 + 1e-9)
        np.testing.assert_allclose(force, tension * problem.normals[n_feet + j], atol=1e-6 * scale)
    # the margin (Eq. 24) is over the feet; a cable has no cone and forcedist gives it 0
    foot_margins = result.margins[:n_feet]
    assert np.min(foot_margins) > 0.0
    assert np.min(foot_margins) >= scenario.settings.margin_threshold
    # torques within the robot's real actuator limits for these forces (at the contact points,
    # where the problem's limit rows put them; the solver's tolerance 1e-6 relative)
    torques = robots.joint_torques(
        robot,
        start.q,
        dict(zip(legs, forces[:n_feet], strict=True)),
        dict(zip(legs, problem.normals[:n_feet], strict=True)),
    )
    assert np.all(np.abs(torques.tau) <= torques.effort_limits * (1.0 + 1e-6))
    # the goal is modest (stairs: over three steps onto the landing, 1.2 m) and not reached yet;
    # tolerances are at most 2 cm
    travel = np.linalg.norm(scenario.goal.position - origin)
    assert scenario.goal.tolerance <= 0.02
    assert scenario.goal.tolerance < travel <= 1.25
    assert not scenario.goal.reached(origin)
    json.dumps(scenario.to_dict())


def test_incline_margin_is_below_one_and_analytic():
    scenario = load_scenario("incline")
    ramp = scenario.terrain.surface("ramp")
    for f in scenario.start.footholds.values():
        assert f.surface == "ramp" and f.mu == ramp.mu == pytest.approx(0.65)
        np.testing.assert_allclose(
            f.normal, [-math.sin(math.radians(22)), 0.0, math.cos(math.radians(22))], atol=1e-9
        )
        assert f.position[2] == pytest.approx(f.position[0] * math.tan(math.radians(22)))
    result = start_force_distribution(scenario)
    # parallel normals, vertical load: the best is every force vertical, 22 deg off its normal
    expected = 1.0 - math.radians(22.0) / math.atan(0.65)
    assert np.min(result.margins) == pytest.approx(expected, abs=1e-6)
    assert 0.2 < expected < 0.5


def test_chimney_stance_presses_on_the_walls():
    """No normal-force cap: the squeeze is bounded by the real actuator limits inside the force
    distribution, so the optimal forces press as hard as the joints allow (a limit binds)."""
    scenario = load_scenario("chimney")
    assert scenario.settings.max_normal_force is None
    problem = start_stance_problem(scenario)
    result = start_force_distribution(scenario)
    assert result.feasible and result.bounded
    legs = scenario.robot.leg_names
    for i, leg in enumerate(legs):
        f = scenario.start.footholds[leg]
        assert abs(f.normal[2]) < 1e-12 and abs(abs(f.normal[1]) - 1.0) < 1e-12
        force = result.forces[i]
        assert force @ f.normal > abs(force[2])  # mostly horizontal, pressing on the wall
    assert np.sum(result.forces[:, 2]) == pytest.approx(scenario.robot.mass * 9.81, rel=1e-9)
    torques = robots.joint_torques(
        scenario.robot,
        scenario.start.q,
        dict(zip(legs, result.forces, strict=True)),
        dict(zip(legs, problem.normals, strict=True)),
    )
    limits = torques.effort_limits
    assert np.all(np.abs(torques.tau) <= limits * (1 + 1e-6))
    assert np.max(np.abs(torques.tau) / limits) == pytest.approx(1.0, abs=1e-6)  # it binds


def test_auto_start_settles_on_the_terrain():
    scenario = load_scenario("stairs")
    start = settle_on_terrain(scenario.robot, scenario.terrain, [0.35, 0.0])
    heights = {leg: f.position[2] for leg, f in start.footholds.items()}
    # front feet (x ~ 0.545) on the second tread (0.5 .. 0.7, z = 0.10), hind feet on the ground
    assert heights["LF"] == pytest.approx(0.10) and heights["RF"] == pytest.approx(0.10)
    assert heights["LH"] == pytest.approx(0.0) and heights["RH"] == pytest.approx(0.0)
    assert start.base_pose.position[2] == pytest.approx(scenario.robot.standing_height + 0.05)
    np.testing.assert_allclose(start.base_pose.position[:2], [0.35, 0.0])


def test_a_leg_that_cannot_reach_the_terrain_while_settling_is_named_with_its_residual(tmp_path):
    """A 0.5 m block under solo12's LF foot (standing height 0.232 m): the settled base is level
    at z = mean_i(h_i) + standing height = 0.125 m + 0.232 m (every foot centre ends r above its
    own tread on average: ``mean_i(c_z - h_i - r) = 0``), where the legs on the ground cannot
    stretch 0.125 m further. The SettleError names the first leg the stance IK fails on and its
    residual, recomputed here by solve_stance_ik at that hand-computed base pose; the "auto"
    start turns it into a StartStanceError keyed by that leg's start foothold."""
    robot = load_scenario("flat").robot
    level = robots.BasePose.from_xyz_rpy([0.0, 0.0, robot.standing_height], [0.0, 0.0, 0.0])
    feet = robots.foot_positions_in_world(robot, robot.q_with(level))
    lf = feet[robot.leg_names.index("LF")]
    block = 0.5
    heights = np.array([block if leg == "LF" else 0.0 for leg in robot.leg_names])
    base = robots.BasePose.from_xyz_rpy(
        [0.0, 0.0, float(np.mean(heights)) + robot.standing_height], [0.0, 0.0, 0.0]
    )
    expected = robots.solve_stance_ik(
        robot,
        base,
        {
            leg: ([feet[i, 0], feet[i, 1], heights[i]], [0.0, 0.0, 1.0])
            for i, leg in enumerate(robot.leg_names)
        },
    )
    assert not expected.success
    leg = expected.failed_leg
    residual = expected.legs[leg].residual
    assert residual > 1e-3  # a real miss, not a tolerance effect
    text = f"(residual {residual:.3g} m)"

    terrain = Terrain(
        (
            plane("ground", 0.8, size=(2.0, 2.0)),
            box("block", 0.8, size=(0.1, 0.1, block), center=(lf[0], lf[1], block / 2)),
        )
    )
    with pytest.raises(SettleError) as info:
        settle_on_terrain(robot, terrain, [0.0, 0.0])
    error = info.value
    assert error.leg == leg and error.reached_terrain
    assert str(error).startswith(f"leg {leg} cannot reach the terrain below it at ")
    assert str(error).endswith(text)
    i = robot.leg_names.index(leg)
    assert str([round(float(v), 4) for v in (feet[i, 0], feet[i, 1], heights[i])]) in str(error)

    path = _user_file(
        tmp_path,
        '[[surfaces]]\nname = "ground"\ntype = "plane"\nmu = 0.8\nsize = [2.0, 2.0]\n\n'
        f'[[surfaces]]\nname = "block"\ntype = "box"\nmu = 0.8\nsize = [0.1, 0.1, {block}]\n'
        f"center = [{float(lf[0])!r}, {float(lf[1])!r}, {block / 2!r}]\n",
    )
    with pytest.raises(errors.StartStanceError) as info:
        load_scenario(path)
    assert info.value.key == f"start.footholds.{leg}"
    assert "auto start: leg" in str(info.value) and str(info.value).endswith(text)


def test_robot_override_rebuilds_the_start():
    scenario = load_scenario("flat", robot="go1")
    assert scenario.robot_name == "go1" and scenario.robot.name == "go1"
    assert scenario.start.base_pose.position[2] == pytest.approx(scenario.robot.standing_height)


def _expectation(path: Path) -> tuple[str, str, str]:
    first = path.read_text().splitlines()[0]
    match = re.fullmatch(r"# expect: (\w+) \| ([^|]*) \| (.+)", first)
    assert match, f"{path.name}: first line must be '# expect: Error | key | message'"
    return match.group(1), match.group(2).strip(), match.group(3).strip()


def test_there_is_a_broken_file_per_validation_rule():
    kinds = {_expectation(p)[0] for p in BROKEN}
    for kind in (
        "UnknownKeyError",
        "WrongTypeError",
        "NegativeFrictionError",
        "MeshFileNotFoundError",
        "EmptyTerrainFileError",
        "FootNotOnSurfaceError",
    ):
        assert kind in kinds


@pytest.mark.parametrize("path", BROKEN, ids=[p.stem for p in BROKEN])
def test_broken_file_gets_its_promised_message(path):
    kind, key, message = _expectation(path)
    with pytest.raises(errors.ScenarioFileError) as info:
        load_scenario(path)
    error = info.value
    assert type(error).__name__ == kind
    assert isinstance(error, getattr(errors, kind))
    assert error.key == key
    assert error.path == path
    text = str(error)
    assert text.startswith(f"{path}: {key}: " if key else f"{path}: ")
    assert message in text


def test_empty_terrain_file_error_is_also_an_empty_terrain_error():
    with pytest.raises(errors.EmptyTerrainError):
        load_scenario(FILES / "empty_terrain.toml")


def test_unknown_scenario_name():
    with pytest.raises(errors.UnknownScenarioError, match="flat, incline"):
        load_scenario("no-such-scenario")


def _user_file(tmp_path: Path, surfaces: str, robot: str = '[robot]\nname = "solo12"\n') -> Path:
    text = f"""{robot}
{surfaces}
[start]
position = [0.0, 0.0]
footholds = "auto"

[goal]
position = [0.2, 0.0, 0.3]
tolerance = 0.05
"""
    path = tmp_path / "mine.toml"
    path.write_text(text)
    return path


def test_user_file_with_a_mesh_relative_to_it(tmp_path):
    import trimesh

    (tmp_path / "meshes").mkdir()
    slab = trimesh.creation.box(extents=(2.0, 2.0, 0.1))
    slab.apply_translation((0.0, 0.0, 0.05))
    slab.export(tmp_path / "meshes" / "slab.stl")
    path = _user_file(
        tmp_path,
        '[[surfaces]]\nname = "slab"\ntype = "mesh"\nmu = 0.7\npath = "meshes/slab.stl"\n',
    )
    scenario = load_scenario(str(path))
    assert scenario.name == "mine"
    for f in scenario.start.footholds.values():
        assert f.surface == "slab" and f.mu == 0.7
        assert f.position[2] == pytest.approx(0.1)
        np.testing.assert_allclose(f.normal, [0, 0, 1], atol=1e-9)
    assert scenario.start.base_pose.position[2] == pytest.approx(
        0.1 + scenario.robot.standing_height
    )


def test_user_file_with_a_urdf_robot(tmp_path):
    share = robots.catalog.example_robot_data_dir() / "robots" / "solo_description"
    urdf = tmp_path / "solo.urdf"
    shutil.copy(share / "robots" / "solo12.urdf", urdf)
    robot_table = (
        '[robot]\nurdf = "solo.urdf"\nname = "my_solo"\nfoot_radius = 0.016\n'
        'foot_frames = { LF = "FL_FOOT", RF = "FR_FOOT", LH = "HL_FOOT", RH = "HR_FOOT" }\n'
    )
    path = _user_file(
        tmp_path,
        '[[surfaces]]\nname = "g"\ntype = "plane"\nmu = 0.5\nsize = [2.0, 2.0]\n',
        robot_table,
    )
    scenario = load_scenario(path)
    assert scenario.robot_name == "my_solo" and scenario.robot_spec.urdf == urdf
    assert scenario.robot.leg_names == ("LF", "RF", "LH", "RH")
    assert start_force_distribution(scenario).feasible


def test_parse_from_mapping_and_payload_and_settings():
    data = {
        "robot": {"name": "solo12"},
        "surfaces": [{"type": "plane", "mu": 0.6, "size": [2.0, 2.0]}],
        "start": {"position": [0.0, 0.0], "footholds": "auto"},
        "goal": {"position": [0.3, 0.0, 0.23], "tolerance": 0.05},
        "planner": {"priorities": {"LH": 2.0}, "seed": 7, "max_normal_force": 50.0},
        "payload": {"force": [0.0, 0.0, -10.0]},
    }
    scenario = parse_scenario(data)
    assert scenario.terrain.names == ("plane0",)
    assert scenario.settings.priorities == {"LF": 1.0, "RF": 1.0, "LH": 2.0, "RH": 1.0}
    assert scenario.settings.seed == 7
    problem = start_stance_problem(scenario)
    np.testing.assert_allclose(problem.priorities, [1.0, 1.0, 2.0, 1.0])
    assert np.all(problem.max_forces <= 50.0)
    np.testing.assert_allclose(
        problem.force, scenario.robot.mass * robots.GRAVITY + [0.0, 0.0, -10.0], atol=1e-9
    )
    # the moment is about the base origin: (c - o) x (m g) + payload moment (zero here)
    wrench = robots.body_wrench(scenario.robot, scenario.start.q)
    c = wrench.com_in_world - scenario.start.base_pose.position
    np.testing.assert_allclose(
        problem.moment, np.cross(c, scenario.robot.mass * robots.GRAVITY), atol=1e-9
    )


@pytest.mark.parametrize("name", SHIPPED_SCENARIOS)
def test_every_leg_can_be_lifted_from_the_start(name):
    """Plannable by one-foot-at-a-time steps: for each leg there is a nearby base shift (toward
    the centroid of the other feet) whose stance on the other feet (and the scenario's tethers)
    is reachable and in equilibrium with an exact margin above the scenario's threshold."""
    scenario = load_scenario(name)
    start = scenario.start
    legs = scenario.robot.leg_names
    feet = np.array([start.footholds[leg].position for leg in legs])
    for k, lifted in enumerate(legs):
        support = {leg: f for leg, f in start.footholds.items() if leg != lifted}
        towards = np.delete(feet, k, axis=0).mean(axis=0) - feet.mean(axis=0)
        best = -1.0
        for shift in (towards * [1, 1, 0], towards * [1, 0, 0], towards * [1.5, 0, 0]):
            pose = robots.BasePose(start.base_pose.position + shift, start.base_pose.quaternion)
            ik = robots.solve_stance_ik(
                scenario.robot,
                pose,
                {leg: (f.position, f.normal) for leg, f in support.items()},
                q_init=start.q,
            )
            if not ik.success:
                continue
            problem = stance_problem(
                scenario.robot, pose, ik.q, support, scenario.settings, tethers=scenario.tethers
            )
            result = solve_margin(problem, scenario.settings.opening)
            if result.feasible:
                # Eq. 24 over the feet: a tether's cable (mu 0) has no cone, forcedist gives it 0
                best = max(best, float(np.min(result.margins[: len(support)])))
        assert best >= scenario.settings.margin_threshold, (name, lifted, best)


def test_foothold_normalises_and_rejects_bad_normals():
    foothold = Foothold([0.1, 0.2, 0.0], [0.0, 0.0, 2.0], 0.6, "ground")
    np.testing.assert_array_equal(foothold.normal, [0.0, 0.0, 1.0])
    with pytest.raises(errors.FootholdError, match="non-zero normal"):
        Foothold([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.6, "ground")
    with pytest.raises(errors.FootholdError, match="position"):
        Foothold([0.0, 0.0], [0.0, 0.0, 1.0], 0.6, "ground")
    with pytest.raises(errors.FootholdError, match="finite position"):
        Foothold([0.1, math.nan, 0.0], [0.0, 0.0, 1.0], 0.6, "ground")


def test_a_foothold_normal_must_be_longer_than_1e_12():
    """The normal's length must be > 1e-12: exactly 1e-12 (|(0, 0, 1e-12)| is 1e-12 in floats)
    is refused, 2e-12 is normalised to (0, 0, 1)."""
    assert float(np.linalg.norm([0.0, 0.0, 1e-12])) == 1e-12
    with pytest.raises(errors.FootholdError, match="non-zero normal"):
        Foothold([0.0, 0.0, 0.0], [0.0, 0.0, 1e-12], 0.6, "ground")
    tiny = Foothold([0.0, 0.0, 0.0], [0.0, 0.0, 2e-12], 0.6, "ground")
    np.testing.assert_array_equal(tiny.normal, [0.0, 0.0, 1.0])


def test_a_foothold_stores_mu_as_a_python_float():
    """A NumPy float32 friction (e.g. read from an array of surfaces) is stored as the Python
    float 0.5, so the foothold's dict is JSON (json cannot write a float32)."""
    foothold = Foothold([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], np.float32(0.5), "ground")
    assert type(foothold.mu) is float and foothold.mu == 0.5
    assert json.loads(json.dumps(foothold.to_dict()))["mu"] == 0.5


def test_min_margin_is_the_smallest_eq24_margin():
    result = start_force_distribution(load_scenario("flat"))
    assert result.feasible
    expected = margins_from_mu_star(
        np.asarray(start_stance_problem(load_scenario("flat")).mu), result.mu_star
    )
    assert min_margin(result) == pytest.approx(float(np.min(expected)), abs=1e-9)


def test_min_margin_takes_the_smallest_of_unequal_margins_and_skips_cables():
    """The paper's example with priorities 2:1:3 (Eq. 15: the cones open at different rates, so
    the three Eq. (24) margins differ): the min is the smallest one (not the largest, not the
    first); a cable's margin (mu = 0) is left out of the min."""
    from forcedist.paper_example import paper_problem
    from forcedist.problem import ContactProblem

    paper = paper_problem()
    problem = ContactProblem.from_arrays(
        positions=paper.positions,
        normals=paper.normals,
        mu=paper.mu,
        force=paper.force,
        moment=paper.moment,
        priorities=[2.0, 1.0, 3.0],
    )
    result = solve_exact(problem)
    margins = np.asarray(result.margins, dtype=float)
    assert np.ptp(margins) > 1e-3 and np.argmin(margins) == 1  # they differ; the 2nd is least
    assert min_margin(result) == pytest.approx(float(margins.min()), abs=1e-12)
    assert min_margin(result, problem.mu) == pytest.approx(float(margins.min()), abs=1e-12)
    # with the smallest-margin contact declared a cable (mu = 0), the min is over the others
    weakest = int(np.argmin(margins))
    mu = np.array(problem.mu, dtype=float)
    mu[weakest] = 0.0
    others = np.delete(margins, weakest)
    assert min_margin(result, mu) == pytest.approx(float(others.min()), abs=1e-12)


def test_a_frictionless_surface_is_allowed_and_negative_friction_is_not():
    """mu = 0 (ice, a greased plate) is a valid surface: only mu < 0 is refused."""
    data = {
        "robot": {"name": "solo12"},
        "surfaces": [
            {"type": "plane", "mu": 0.6, "size": [2.0, 2.0]},
            {"type": "plane", "mu": 0.0, "size": [0.2, 0.2], "center": [1.5, 0.0, 0.0]},
        ],
        "start": {"position": [0.0, 0.0], "footholds": "auto"},
        "goal": {"position": [0.3, 0.0, 0.23], "tolerance": 0.05},
    }
    scenario = parse_scenario(data)
    assert [surface.mu for surface in scenario.terrain.surfaces] == [0.6, 0.0]
    data["surfaces"][1]["mu"] = -0.1
    with pytest.raises(errors.NegativeFrictionError, match=r"surfaces\[1\]\.mu"):
        parse_scenario(data)


@pytest.mark.parametrize(
    ("surface", "planner", "key", "message"),
    [
        (
            {
                "type": "stepping_stones",
                "mu": 0.6,
                "size": [0.1, 0.1],
                "height": 0.0,
                "centers": [[0.0, 0.0], 0.3],
            },
            {},
            r"surfaces\[0\]\.centers\[1\]",
            "must be a list of numbers, got 0.3",
        ),
        (
            {"type": "plane", "mu": 0.6, "size": [2.0, 2.0]},
            {"priorities": [1.0, 2.0]},
            r"planner\.priorities",
            "must be a table leg -> priority, got list",
        ),
    ],
)
def test_a_matrix_row_and_the_priorities_of_the_wrong_type_are_named(
    surface, planner, key, message
):
    data = {
        "robot": {"name": "solo12"},
        "surfaces": [surface],
        "start": {"position": [0.0, 0.0], "footholds": "auto"},
        "goal": {"position": [0.3, 0.0, 0.23], "tolerance": 0.05},
        "planner": planner,
    }
    with pytest.raises(errors.WrongTypeError, match=key) as info:
        parse_scenario(data)
    assert message in str(info.value)


def test_actuator_limits_of_a_catalog_robot_replace_its_torque_limits():
    """``[robot] actuator_limits`` reaches the loaded model of a catalog robot: the knees get the
    declared limit, the other joints keep the catalog's."""
    data = {
        "robot": {"name": "solo12", "actuator_limits": {"*_KFE": 1.25}},
        "surfaces": [{"type": "plane", "mu": 0.6, "size": [2.0, 2.0]}],
        "start": {"position": [0.0, 0.0], "footholds": "auto"},
        "goal": {"position": [0.3, 0.0, 0.23], "tolerance": 0.05},
    }
    model = parse_scenario(data).robot.model
    catalog = robots.load_robot("solo12").model
    for joint_id in range(1, model.njoints):
        name = model.names[joint_id]
        idx = model.joints[joint_id].idx_v
        nv = model.joints[joint_id].nv
        got = model.effortLimit[idx : idx + nv]
        if name.endswith("_KFE"):
            np.testing.assert_allclose(got, 1.25, rtol=0, atol=1e-12)
        else:
            np.testing.assert_allclose(got, catalog.effortLimit[idx : idx + nv], atol=1e-12)
    knees = [n for n in model.names if n.endswith("_KFE")]
    assert len(knees) == 4


@pytest.mark.parametrize("robot", ["solo12", "go1", "anymal_c"])
def test_goal_displacement_is_relative_to_each_robots_settled_start(robot):
    """flat's goal is 0.3 m ahead of the settled start at the robot's own standing height (the
    absolute goal of solo12, z = 0.232, would make anymal_c, standing at 0.54 m, crouch)."""
    scenario = load_scenario("flat", robot=robot)
    start = np.asarray(scenario.start.base_pose.position)
    np.testing.assert_allclose(scenario.goal.displacement, [0.3, 0.0, 0.0])
    ahead = start + np.array([0.3, 0.0, 0.0])
    np.testing.assert_allclose(scenario.goal.position, ahead, atol=1e-12)
    assert scenario.goal.position[2] == pytest.approx(scenario.robot.standing_height, abs=0.01)
    assert scenario.to_dict()["goal"]["displacement"] == [0.3, 0.0, 0.0]


def test_with_goal_replaces_the_goal_and_checks_it():
    scenario = load_scenario("incline")
    start = np.asarray(scenario.start.base_pose.position)
    far = scenario.with_goal(displacement=[1.2, 0.0, 1.2 * math.tan(math.radians(22))])
    np.testing.assert_allclose(far.goal.position, start + np.array([1.2, 0.0, 0.4848]), atol=1e-4)
    assert far.goal.tolerance == scenario.goal.tolerance and far.terrain is scenario.terrain
    absolute = scenario.with_goal(position=[1.0, 0.0, 0.6], tolerance=0.01)
    np.testing.assert_allclose(absolute.goal.position, [1.0, 0.0, 0.6])
    assert absolute.goal.displacement is None and absolute.goal.tolerance == 0.01
    with pytest.raises(errors.InvalidValueError, match=r"goal\.displacement: must be 3"):
        scenario.with_goal(displacement=[1.0, 2.0])
    with pytest.raises(errors.InvalidValueError) as info:
        scenario.with_goal(position=[1.0, "up", 0.6])
    assert info.value.key == "goal.position"
    assert "must be 3 numbers, got [1.0, 'up', 0.6]" in str(info.value)
    with pytest.raises(errors.InvalidValueError, match="not both"):
        scenario.with_goal(displacement=[1.0, 0, 0], position=[1.0, 0, 0])
    with pytest.raises(errors.InvalidValueError, match=r"goal\.tolerance: must be > 0"):
        scenario.with_goal(tolerance=0.0)


def test_budget_keys_are_read():
    scenario = load_scenario("stairs")
    assert scenario.settings.max_expansions == 600
    assert scenario.settings.max_evaluations == 300_000
    assert scenario.settings.time_limit == 600.0
    planner = scenario.to_dict()["planner"]
    assert planner["max_expansions"] == 600 and planner["max_evaluations"] == 300_000


def test_mixed_friction_ice_blocks_steps():
    """On the ramp an ice foot (mu 0.1) cannot take the slope's shear: with the left front foot
    on ice at the start pose, lifting the right front foot leaves no force solution, while on the
    ramp's own friction (0.65) the same stance stands."""
    from dataclasses import replace

    from planner.stance import Stance, StanceEvaluator

    scenario = load_scenario("mixed-friction")
    ice = {s.name: s.mu for s in scenario.terrain.surfaces if s.name.startswith("ice")}
    assert set(ice.values()) == {0.1} and len(ice) == 3
    evaluator = StanceEvaluator.from_scenario(scenario, check_collisions=False)
    pose = scenario.start.base_pose
    feet = dict(scenario.start.footholds)
    assert all(f.surface == "ramp" for f in feet.values())
    lifted = {"RF": evaluator.lifted_joints("RF", pose)}
    for mu, stands in ((0.65, True), (0.1, False)):
        support = {leg: f for leg, f in feet.items() if leg != "RF"}
        support["LF"] = replace(support["LF"], mu=mu)
        ev = evaluator.evaluate(Stance(pose, support, lifted))
        assert ev.ok is stands, (mu, ev.reason)
        if not stands:
            assert ev.reason.startswith("no force solution")


@pytest.mark.slow
def test_mixed_friction_plan_steps_around_the_ice(planned):
    """The plan never stands on ice: in every state an ice contact (mu 0.1) carries at most 1 % of
    the normal load (a foot may touch down there unloaded and step off again), and the plan's
    footholds come within 6 cm of the patches (they lie in the feet's lanes)."""
    scenario, result = planned("mixed-friction", 0)
    assert result.success, result.message
    patches = [s for s in scenario.terrain.surfaces if s.name.startswith("ice")]
    points = []
    for state in result.plan.states:
        normal = np.einsum("ij,ij->i", state.forces, np.array([c.normal for c in state.contacts]))
        for c, n in zip(state.contacts, normal, strict=True):
            points.append(c.position)
            if c.mu <= 0.1 + 1e-12:
                assert n <= 0.01 * normal.sum(), (c.leg, n, normal.sum())
    nearest = np.min([s.mesh.nearest.on_surface(np.array(points))[1] for s in patches], axis=0)
    assert np.min(nearest) < 0.06


# -- paths a scenario file may name (confined to its folder tree unless allowed) --------------


def _slab(path: Path) -> Path:
    import trimesh

    path.parent.mkdir(parents=True, exist_ok=True)
    slab = trimesh.creation.box(extents=(2.0, 2.0, 0.1))
    slab.apply_translation((0.0, 0.0, 0.05))
    slab.export(path)
    return path


def _mesh_surface(path_text: str) -> str:
    return f'[[surfaces]]\nname = "slab"\ntype = "mesh"\nmu = 0.7\npath = "{path_text}"\n'


def test_paths_outside_the_scenario_folder_are_refused(tmp_path, monkeypatch):
    from scenarios.errors import PathNotAllowedError

    monkeypatch.delenv("STANCEPLAN_ALLOW_PATHS", raising=False)
    home = tmp_path / "scenario"
    home.mkdir()
    outside = _slab(tmp_path / "elsewhere" / "slab.stl")
    for text, resolved in (
        ("../elsewhere/slab.stl", outside),
        (str(outside), outside),
        ("../../../../../../../../etc/passwd", Path("/etc/passwd")),
        ("/etc/passwd", Path("/etc/passwd")),
    ):
        path = _user_file(home, _mesh_surface(text))
        with pytest.raises(PathNotAllowedError) as info:
            load_scenario(path)
        message = str(info.value)
        assert f"surfaces[0].path: mesh file {text!r} resolves to {resolved}" in message
        assert f"outside the scenario's folder {home}" in message and "--allow-paths" in message
    # a symbolic link inside the folder that points outside is refused too
    (home / "link.stl").symlink_to(outside)
    with pytest.raises(PathNotAllowedError, match=r"resolves to .*elsewhere/slab\.stl"):
        load_scenario(_user_file(home, _mesh_surface("link.stl")))
    # a heightfield image is a path like any other
    image = _user_file(
        home,
        '[[surfaces]]\nname = "hf"\ntype = "heightfield"\nmu = 0.7\nsize = [1.0, 1.0]\n'
        'image = "/etc/hostname"\n',
    )
    with pytest.raises(PathNotAllowedError, match=r"surfaces\[0\]\.image: heightfield image"):
        load_scenario(image)


def test_allowed_folders_let_a_scenario_name_files_outside(tmp_path, monkeypatch):
    monkeypatch.delenv("STANCEPLAN_ALLOW_PATHS", raising=False)
    home = tmp_path / "scenario"
    home.mkdir()
    outside = _slab(tmp_path / "shared" / "meshes" / "slab.stl")
    path = _user_file(home, _mesh_surface("../shared/meshes/slab.stl"))
    scenario = load_scenario(path, allow_paths=[tmp_path / "shared"])
    assert scenario.terrain.surfaces[0].name == "slab"
    monkeypatch.setenv("STANCEPLAN_ALLOW_PATHS", str(outside.parent))
    assert load_scenario(path).terrain.surfaces[0].name == "slab"
    # inside the folder tree (subfolders included) needs nothing
    _slab(home / "meshes" / "deep" / "slab.stl")
    monkeypatch.delenv("STANCEPLAN_ALLOW_PATHS")
    assert load_scenario(_user_file(home, _mesh_surface("meshes/deep/slab.stl"))).terrain


def test_the_cli_allow_paths_option(tmp_path, monkeypatch, capsys):
    from planner.cli import main

    monkeypatch.delenv("STANCEPLAN_ALLOW_PATHS", raising=False)
    home = tmp_path / "scenario"
    home.mkdir()
    _slab(tmp_path / "shared" / "slab.stl")
    path = _user_file(home, _mesh_surface("../shared/slab.stl"))
    assert main(["scenarios", "show", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "outside the scenario's folder" in err
    assert main(["scenarios", "show", str(path), "--allow-paths", str(tmp_path / "shared")]) == 0
    assert "slab" in capsys.readouterr().out
    assert "STANCEPLAN_ALLOW_PATHS" not in os.environ  # main restores the environment


def test_candidate_filter_keys_reach_the_search():
    """``[planner] probe_height / edge_clearance / edge_radius / shin_clearance`` (small holds
    need small ones) and the wall's ``max_foothold_tilt_deg / swing_retreat`` are read, written
    back by to_dict, checked, and become the search's settings unless the caller sets another
    value."""
    from planner.search import SearchSettings, _Search

    data = {
        "robot": {"name": "solo12"},
        "surfaces": [{"type": "plane", "mu": 0.6, "size": [2.0, 2.0]}],
        "start": {"position": [0.0, 0.0], "footholds": "auto"},
        "goal": {"position": [0.3, 0.0, 0.23], "tolerance": 0.05},
        "planner": {"edge_radius": 0.005, "edge_clearance": 0.015, "shin_clearance": 0.0},
    }
    scenario = parse_scenario(data)
    s = scenario.settings
    assert (s.edge_radius, s.edge_clearance, s.shin_clearance, s.probe_height) == (
        0.005, 0.015, 0.0, None
    )  # fmt: skip
    planner_dict = scenario.to_dict()["planner"]
    assert planner_dict["edge_radius"] == 0.005 and "probe_height" not in planner_dict
    search = _Search(scenario, SearchSettings())
    defaults = SearchSettings()
    assert (search.s.edge_radius, search.s.edge_clearance, search.s.shin_clearance) == (
        0.005, 0.015, 0.0
    )  # fmt: skip
    assert search.s.probe_height == defaults.probe_height
    assert _Search(scenario, SearchSettings(edge_radius=0.01)).s.edge_radius == 0.01
    data["planner"] = {"edge_radius": -0.01}
    with pytest.raises(errors.ScenarioFileError, match="edge_radius"):
        parse_scenario(data)
    # the wall keys: overhangs excluded, the swing backing off the wall
    data["planner"] = {"max_foothold_tilt_deg": 90.0, "swing_retreat": 0.03}
    scenario = parse_scenario(data)
    assert scenario.to_dict()["planner"]["swing_retreat"] == 0.03
    search = _Search(scenario, SearchSettings())
    assert (search.s.max_foothold_tilt_deg, search.s.swing_retreat) == (90.0, 0.03)
    assert defaults.max_foothold_tilt_deg == 180.0 and defaults.swing_retreat == 0.0
    for key in ("max_foothold_tilt_deg", "swing_retreat"):
        data["planner"] = {key: -1.0}
        with pytest.raises(errors.ScenarioFileError, match=key):
            parse_scenario(data)


def _cvxpy_stands(problem) -> bool:
    """Independent oracle: is there a force per contact inside its friction cone
    ``|F - (n . F) n| <= mu n . F`` that balances the body wrench (sum F + F_O = 0,
    sum r x F + M_O = 0)? cvxpy + Clarabel, no torque rows (a relaxation of the planner's
    problem: infeasible here is infeasible with them)."""
    import cvxpy as cp  # a test dependency: missing fails, never skips

    contacts = problem.contacts
    F = cp.Variable((len(contacts), 3))
    total = np.asarray(problem.force, dtype=float) + cp.sum(F, axis=0)
    moment = np.asarray(problem.moment, dtype=float)
    cons = []
    for i, c in enumerate(contacts):
        r, n = np.asarray(c.position, dtype=float), np.asarray(c.normal, dtype=float)
        cross = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
        moment = moment + cross @ F[i]  # r x F_i
        fn = F[i] @ n
        cons.append(cp.norm(F[i] - fn * n) <= float(c.mu) * fn)
    program = cp.Problem(cp.Minimize(0), [*cons, total == 0, moment == 0])
    program.solve(solver=cp.CLARABEL)
    return program.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)


def _with_friction(problem, factor: float, torque_rows: bool = True):
    """The same stance with every contact's mu multiplied by ``factor`` (and, unless
    ``torque_rows``, without the legs' torque limit rows)."""
    import dataclasses

    contacts = tuple(
        dataclasses.replace(
            c,
            mu=float(c.mu) * factor,
            **({} if torque_rows else {"limit_matrix": None, "limit_bounds": None}),
        )
        for c in problem.contacts
    )
    return dataclasses.replace(problem, contacts=contacts)


def test_wall_holds_start_needs_the_holds_friction():
    """The wall-holds start (the hexapod facing the vertical wall, front and middle feet on hold
    tops, hind feet on hold fronts, all mu 0.8) stands at the declared friction with the real
    XM430 torque rows, and needs that friction: on frictionless holds there is no force solution
    (the centre of mass hangs off the wall: the upper feet must pull toward it by friction), and
    the least friction that holds it (cones alone), found by bisection with forcedist, lies well
    inside (0, 0.8); cvxpy + Clarabel agrees on both sides of it."""
    scenario = load_scenario("wall-holds")
    assert {s.name for s in scenario.terrain.surfaces if not s.foothold} == {"wall"}
    problem = start_stance_problem(scenario)
    assert problem.has_limits
    assert [float(c.mu) for c in problem.contacts] == [0.8] * 6
    declared = solve_exact(problem)
    assert declared.feasible and declared.opening_scale < 0.5  # margins >= 0.5
    assert not solve_exact(_with_friction(problem, 0.0, torque_rows=False)).feasible
    lo, hi = 0.0, 1.0  # friction factor: infeasible at lo, feasible at hi
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        if solve_exact(_with_friction(problem, mid, torque_rows=False)).feasible:
            hi = mid
        else:
            lo = mid
    least_mu = 0.8 * hi
    assert 0.1 < least_mu < 0.4, least_mu
    assert _cvxpy_stands(_with_friction(problem, 1.05 * hi, torque_rows=False))
    assert not _cvxpy_stands(_with_friction(problem, 0.95 * lo, torque_rows=False))


def _flat_data(**sections):
    """A minimal scenario mapping (solo12 on a 2 m plane, auto start), sections replaced."""
    data = {
        "robot": {"name": "solo12"},
        "surfaces": [{"type": "plane", "mu": 0.6, "size": [2.0, 2.0]}],
        "start": {"position": [0.0, 0.0], "footholds": "auto"},
        "goal": {"position": [0.3, 0.0, 0.23], "tolerance": 0.05},
    }
    data.update(sections)
    return data


def test_a_foothold_normal_has_no_negative_zero():
    """A normal made by negating one (-(0, 0, -1) = (-0.0, -0.0, 1)) is stored with +0.0, so
    its printed and JSON forms do not depend on how it was computed."""
    foothold = Foothold([0.0, 0.0, 0.0], -np.array([0.0, 0.0, -2.0]), 0.6, "ground")
    np.testing.assert_array_equal(foothold.normal, [0.0, 0.0, 1.0])
    assert not np.any(np.signbit(foothold.normal))
    assert json.dumps(foothold.normal.tolist()) == "[0.0, 0.0, 1.0]"


def test_the_goal_ball_is_closed():
    """``reached`` is ``|p - goal| <= tolerance``: a base exactly at the tolerance (0.5 m along
    x from the origin, exact in binary) has reached it, one 1e-12 m further has not."""
    from scenarios.scenario import Goal

    goal = Goal(np.zeros(3), 0.5)
    assert goal.reached([0.5, 0.0, 0.0])
    assert not goal.reached([0.5 + 1e-12, 0.0, 0.0])


def test_the_goal_ball_is_around_the_goal_position():
    """|p - goal|, not |p + goal|: a goal at (1, 2, 0.25) with tolerance 0.625 is reached at
    (1.375, 2.5, 0.25) (distance |(0.375, 0.5, 0)| = 0.625, exact in binary) and not at the
    origin (distance 2.25) or at the goal mirrored through it, (-1, -2, -0.25)."""
    from scenarios.scenario import Goal

    goal = Goal(np.array([1.0, 2.0, 0.25]), 0.625)
    assert goal.reached([1.375, 2.5, 0.25]) and goal.reached([1.0, 2.0, 0.25])
    assert not goal.reached([0.0, 0.0, 0.0]) and not goal.reached([-1.0, -2.0, -0.25])


def test_a_name_with_a_slash_is_not_a_shipped_scenario(tmp_path, monkeypatch):
    """Shipped names are file stems in the package's data folder; "../data/flat" (which would
    reach flat.toml from that folder) is neither an existing file nor such a name."""
    monkeypatch.chdir(tmp_path)
    assert scenario_path("flat").name == "flat.toml"
    with pytest.raises(errors.UnknownScenarioError, match=r"'\.\./data/flat'"):
        scenario_path("../data/flat")


def test_an_incline_without_start_and_sides_is_the_primitive_default():
    """An ``incline`` surface that gives neither ``start`` nor ``sides`` is the one of
    ``primitives.incline``'s defaults: lower edge centred on the origin, with its sides; its
    angle is in (0, 89] degrees (0 is a plane, not an incline)."""
    from scenarios import primitives

    incline = {"type": "incline", "mu": 0.7, "angle_deg": 20.0, "length": 1.0, "width": 0.8}
    data = _flat_data(
        surfaces=[{"type": "plane", "mu": 0.6, "size": [2.0, 2.0], "center": [-1.0, 0, 0]}, incline]
    )
    surface = parse_scenario(data).terrain.surfaces[1]
    expected = primitives.incline(
        "x", 0.7, angle=math.radians(20.0), length=1.0, width=0.8, start=(0, 0, 0), sides=True
    )
    np.testing.assert_allclose(surface.mesh.vertices, expected.mesh.vertices, atol=1e-12)
    np.testing.assert_array_equal(surface.mesh.faces, expected.mesh.faces)
    slope_only = primitives.incline(
        "x", 0.7, angle=math.radians(20.0), length=1.0, width=0.8, sides=False
    )
    assert len(slope_only.mesh.faces) < len(expected.mesh.faces)  # sides make a difference
    for angle, message in ((0.0, "must be > 0.0"), (90.0, "must be <= 89.0")):  # 0 < angle <= 89
        data["surfaces"][1]["angle_deg"] = angle
        with pytest.raises(errors.InvalidValueError, match=r"surfaces\[1\]\.angle_deg") as info:
            parse_scenario(data)
        assert message in str(info.value)


def test_actuator_limits_below_one_newton_metre_are_allowed_and_zero_is_not():
    """An actuator limit is any L > 0 (N m): 0.4 N m (a small servo) is a limit, 0 is not."""
    data = _flat_data(robot={"name": "solo12", "actuator_limits": {"*_HAA": 0.4}})
    model = parse_scenario(data).robot.model
    haa = [
        model.joints[j].idx_v for j in range(1, model.njoints) if model.names[j].endswith("_HAA")
    ]
    np.testing.assert_allclose(model.effortLimit[haa], 0.4, rtol=0, atol=1e-12)
    data["robot"]["actuator_limits"] = {"*_HAA": 0.0}
    with pytest.raises(errors.InvalidValueError, match=r"robot\.actuator_limits\.\*_HAA.*> 0"):
        parse_scenario(data)


def test_an_unreachable_explicit_start_foothold_names_the_ik_residual_and_reason():
    """LF's start foothold 0.45 m ahead of its standing position: the StartStanceError (key
    ``start.footholds.LF``) ends with the residual and the reason of solve_stance_ik at that
    base pose and those footholds (recomputed here)."""
    robot = robots.load_robot("solo12")
    z = robot.standing_height
    pose = robots.BasePose.from_xyz_rpy([0.0, 0.0, z], [0.0, 0.0, 0.0])
    feet = robots.foot_positions_in_world(robot, robot.q_with(pose))
    points = {leg: [feet[i, 0], feet[i, 1], 0.0] for i, leg in enumerate(robot.leg_names)}
    points["LF"] = [feet[0, 0] + 0.45, feet[0, 1], 0.0]
    expected = robots.solve_stance_ik(
        robot, pose, {leg: (p, [0.0, 0.0, 1.0]) for leg, p in points.items()}
    )
    assert expected.failed_leg == "LF"
    lf = expected.legs["LF"]
    assert lf.reason and lf.residual > 0.05
    start = {
        "position": [0.0, 0.0, z],
        "footholds": {leg: [float(v) for v in p] for leg, p in points.items()},
    }
    with pytest.raises(errors.StartStanceError) as info:
        parse_scenario(_flat_data(start=start))
    assert info.value.key == "start.footholds.LF"
    assert str(info.value).endswith(f"(residual {lf.residual:.3g} m, {lf.reason})")


def test_terrain_facing_downwards_names_the_leg_above_it():
    """A downward-facing plate 5 cm above the ground under RH only (the last leg): the ray from
    above hits it first, its normal has n_z = -1 <= 1e-6, and the SettleError names RH and
    says it never reached the terrain."""
    robot = robots.load_robot("solo12")
    level = robots.BasePose.from_xyz_rpy([0.0, 0.0, robot.standing_height], [0.0, 0.0, 0.0])
    rh = robots.foot_positions_in_world(robot, robot.q_with(level))[robot.leg_names.index("RH")]
    terrain = Terrain(
        (
            plane("ground", 0.8, size=(2.0, 2.0)),
            plane("ceiling", 0.8, size=(0.1, 0.1), center=(rh[0], rh[1], 0.05), rpy=(np.pi, 0, 0)),
        )
    )
    np.testing.assert_allclose(terrain.surfaces[1].mesh.face_normals[:, 2], -1.0, atol=1e-12)
    with pytest.raises(SettleError, match="the terrain under leg RH faces downwards") as info:
        settle_on_terrain(robot, terrain, [0.0, 0.0])
    assert info.value.leg == "RH" and not info.value.reached_terrain


def test_a_zero_force_cap_is_refused_and_a_zero_com_margin_is_allowed():
    """``max_normal_force`` is a cap > 0 (N; 0 would forbid standing); ``min_com_margin`` is a
    distance >= 0 (m; 0 accepts a CoM on the support polygon's edge)."""
    with pytest.raises(errors.InvalidValueError, match=r"planner\.max_normal_force.*> 0"):
        parse_scenario(_flat_data(planner={"max_normal_force": 0.0}))
    scenario = parse_scenario(_flat_data(planner={"min_com_margin": 0.0}))
    assert scenario.settings.min_com_margin == 0.0
    with pytest.raises(errors.InvalidValueError, match=r"planner\.min_com_margin.*>= 0"):
        parse_scenario(_flat_data(planner={"min_com_margin": -0.01}))


def test_an_empty_tether_name_is_refused():
    tether = {"name": "", "anchor": [0.0, 0.0, 2.0], "max_tension": 10.0}
    with pytest.raises(errors.InvalidValueError, match=r"tethers\[0\]\.name: must not be empty"):
        parse_scenario(_flat_data(tethers=[tether]))


def test_a_leg_without_a_priority_in_the_settings_gets_priority_one():
    """``PlannerSettings.priorities`` may name some legs only (a program building its own
    settings): the others have the paper's default P_i = 1 (Eq. 15)."""
    from scenarios.scenario import PlannerSettings, stance_problem

    scenario = load_scenario("flat")
    start = scenario.start
    problem = stance_problem(
        scenario.robot,
        start.base_pose,
        start.q,
        start.footholds,
        PlannerSettings(priorities={"LH": 3.0}),
    )
    np.testing.assert_array_equal(problem.priorities, [1.0, 1.0, 3.0, 1.0])


def test_min_margin_is_none_for_an_infeasible_verdict_whatever_the_margins():
    """``min_margin`` reads the verdict first: a distribution marked infeasible has no margin
    even if it carries margins, and a feasible one without margins has none either."""
    import dataclasses

    scenario = load_scenario("flat")
    result = start_force_distribution(scenario)
    assert result.feasible and min_margin(result) == pytest.approx(np.min(result.margins))
    assert min_margin(dataclasses.replace(result, feasible=False)) is None
    assert min_margin(dataclasses.replace(result, margins=None)) is None


_INCLINE = {"type": "incline", "mu": 0.6, "angle_deg": 10.0, "length": 1.0, "width": 1.0}
_PLANE = {"type": "plane", "mu": 0.6, "size": [2.0, 2.0]}
_STAIRS = {"type": "stairs", "mu": 0.6, "steps": 2, "rise": 0.1, "run": 0.3, "width": 1.0}


@pytest.mark.parametrize(
    ("change", "kind", "key", "message"),
    [
        ({"surfaces": [3]}, "WrongTypeError", "surfaces[0]", "must be a table, got"),
        ({"surfaces": [{"mu": 0.6}]}, "MissingKeyError", "surfaces[0].type", "missing required"),
        (
            {
                "surfaces": [
                    {"type": "incline", "mu": 0.6, "angle_deg": 10, "length": 1, "width": 0}
                ]
            },
            "InvalidValueError",
            "surfaces[0].width",
            "must be > 0.0, got 0.0",
        ),
        (
            {"surfaces": [dict(_INCLINE, length=0)]},
            "InvalidValueError",
            "surfaces[0].length",
            "must be > 0.0, got 0.0",
        ),
        (
            {"surfaces": [{"type": "heightfield", "mu": 0.6, "size": [1.0, 1.0]}]},
            "MissingKeyError",
            "surfaces[0].heights",
            "exactly one of 'heights'",
        ),
        (
            {"surfaces": [{"type": "plane", "mu": 0.6, "size": [1, 1], "holes": [[0, 0, 2, 2]]}]},
            "InvalidValueError",
            "surfaces[0]",
            "surface 'plane0': plane 'plane0' holes[0]",
        ),
        (
            {"start": {"position": [0, 0, 0.2], "footholds": {"LF": [0.2, 0.15, 0.0]}}},
            "MissingKeyError",
            "start.footholds.RF",
            "every leg needs a start foothold; missing: RF, LH, RH",
        ),
        (
            {"planner": {"priorities": {"LF": 0.0}}},
            "InvalidValueError",
            "planner.priorities.LF",
            "must be > 0.0, got 0.0",
        ),
        (
            {"surfaces": [{"type": "plane", "mu": 0.6, "size": [2, 2], "name": 3}]},
            "WrongTypeError",
            "surfaces[0].name",
            "must be a string, got",
        ),
        (
            {"surfaces": [{"type": "plane", "mu": 0.6, "size": [2, 2], "name": ""}]},
            "InvalidValueError",
            "surfaces[0].name",
            "must not be empty",
        ),
        (
            {
                "surfaces": [
                    {"type": "heightfield", "mu": 0.6, "size": [1, 1], "heights": [[0, 0], [0]]}
                ]
            },
            "InvalidValueError",
            "surfaces[0].heights",
            "rows must all have the same length",
        ),
        (
            {"start": {"position": [0.0, 0.0], "footholds": "standing"}},
            "InvalidValueError",
            "start.footholds",
            'must be "auto" or a table',
        ),
        (
            {"planner": {"max_evaluations": 0}},
            "InvalidValueError",
            "planner.max_evaluations",
            "must be >= 1, got 0",
        ),
        (
            {"tethers": [{"name": "rope", "anchor": [0, 0, 2], "max_tension": 5}] * 2},
            "InvalidValueError",
            "tethers[1].name",
            "tether name 'rope' is used twice",
        ),
        ({"planner": 3}, "WrongTypeError", "planner", "must be a table, got integer 3"),
        (
            {"planner": {"time_limit": math.inf}},
            "InvalidValueError",
            "planner.time_limit",
            "must be finite, got inf",
        ),
        (
            {"robot": {"name": "solo12", "actuator_limits": 2.0}},
            "WrongTypeError",
            "robot.actuator_limits",
            "must be a table joint name or pattern -> N m",
        ),
        (
            {"robot": {"name": "solo12", "foot_radius": 0.01}},
            "InvalidValueError",
            "robot.foot_radius",
            "only allowed with 'urdf' (a user robot)",
        ),
        (
            {"surfaces": {"type": "plane", "mu": 0.6, "size": [2, 2]}},
            "WrongTypeError",
            "surfaces",
            "must be an array of tables ([[surfaces]]), got table",
        ),
        (
            {"surfaces": [dict(_STAIRS, top_length=0.0)]},
            "InvalidValueError",
            "surfaces[0].top_length",
            "must be > 0.0, got 0.0",
        ),
        (
            {"tethers": [{"anchor": [0, 0, 2], "max_tension": 5, "max_length": 0.0}]},
            "InvalidValueError",
            "tethers[0].max_length",
            "must be > 0.0, got 0.0",
        ),
        (
            {"surfaces": [dict(_PLANE, name="a"), dict(_PLANE, name="a")]},
            "InvalidValueError",
            "surfaces[1].name",
            "surface name 'a' is used twice",
        ),
        ({"robot": {}}, "MissingKeyError", "robot.name", "missing required key"),
        (
            {"start": {"position": [0.0, 0.0, 0.2], "footholds": 5}},
            "WrongTypeError",
            "start.footholds",
            'must be "auto" or a table leg -> [x, y, z]; got integer',
        ),
        (
            {"start": {"position": [0.0, 0.0, 0.2], "footholds": {"XX": [0.0, 0.0, 0.0]}}},
            "UnknownKeyError",
            "start.footholds.XX",
            "",
        ),
        ({"goal": {"tolerance": 0.05}}, "MissingKeyError", "goal.position", "give exactly one"),
        ({"tethers": 5}, "WrongTypeError", "tethers", "must be an array of tables"),
        (
            {"surfaces": [dict(_STAIRS, rise=0.0)]},
            "InvalidValueError",
            "surfaces[0].rise",
            "must be > 0.0, got 0.0",
        ),
        (
            {"surfaces": [dict(_STAIRS, run=0.0)]},
            "InvalidValueError",
            "surfaces[0].run",
            "must be > 0.0, got 0.0",
        ),
        (
            {"surfaces": [dict(_STAIRS, width=0.0)]},
            "InvalidValueError",
            "surfaces[0].width",
            "must be > 0.0, got 0.0",
        ),
        (
            {"surfaces": [{"type": "plane", "mu": 0.6, "size": [2, 2], "holes": 5}]},
            "WrongTypeError",
            "surfaces[0].holes",
            "must be a non-empty list of lists of numbers, got 5",
        ),
        (
            {"surfaces": [{"type": "plane", "mu": 0.6, "size": [2, 2], "holes": []}]},
            "WrongTypeError",
            "surfaces[0].holes",
            "must be a non-empty list of lists of numbers, got []",
        ),
        (
            {"surfaces": [{"type": "plane", "mu": 0.6, "size": [2, 2], "holes": [[0, 0, 1]]}]},
            "InvalidValueError",
            "surfaces[0].holes[0]",
            "must have 4 numbers, got 3",
        ),
    ],
    ids=[
        "surface-not-a-table",
        "surface-without-type",
        "incline-width-0",
        "incline-length-0",
        "heightfield-without-heights",
        "plane-hole-outside",
        "start-foothold-missing",
        "priority-0",
        "surface-name-not-a-string",
        "surface-name-empty",
        "heightfield-ragged-rows",
        "start-footholds-unknown-word",
        "max-evaluations-0",
        "tether-name-twice",
        "planner-not-a-table",
        "planner-time-limit-inf",
        "actuator-limits-not-a-table",
        "catalog-robot-with-foot-radius",
        "surfaces-not-an-array",
        "stairs-top-length-0",
        "tether-max-length-0",
        "surface-name-twice",
        "robot-without-name-or-urdf",
        "start-footholds-a-number",
        "start-foothold-of-an-unknown-leg",
        "goal-without-position-or-displacement",
        "tethers-not-an-array",
        "stairs-rise-0",
        "stairs-run-0",
        "stairs-width-0",
        "plane-holes-not-a-list",
        "plane-holes-empty",
        "plane-hole-of-3-numbers",
    ],
)
def test_bad_tables_are_named_errors(change, kind, key, message):
    with pytest.raises(errors.ScenarioFileError) as info:
        parse_scenario(_flat_data(**change))
    assert type(info.value).__name__ == kind
    assert info.value.key == key
    assert message in str(info.value)


def test_a_heightfield_from_a_heights_table():
    """``heights`` (a 2-D list, m) instead of an image: the surface is primitives.heightfield of
    that table, its vertices at exactly the listed heights (placed beside the start's plane)."""
    from scenarios import primitives

    heights = [[0.0, 0.1], [0.2, 0.3], [0.0, 0.05]]
    field = {"type": "heightfield", "mu": 0.6, "size": [1.0, 0.5], "heights": heights}
    field["origin"] = [3.0, 0.0, 0.0]
    plane = {"type": "plane", "mu": 0.6, "size": [2.0, 2.0]}
    surface = parse_scenario(_flat_data(surfaces=[plane, field])).terrain.surfaces[1]
    expected = primitives.heightfield(
        "x", 0.6, heights=np.array(heights), size=[1.0, 0.5], origin=[3.0, 0.0, 0.0]
    )
    np.testing.assert_allclose(surface.mesh.vertices, expected.mesh.vertices, atol=1e-12)
    np.testing.assert_array_equal(surface.mesh.faces, expected.mesh.faces)
    assert sorted(set(np.round(surface.mesh.vertices[:, 2], 12))) == [0.0, 0.05, 0.1, 0.2, 0.3]


def _urdf_robot_file(tmp_path, extra="", frames=None):
    """A user file with solo12's URDF copied next to it and the ``[robot]`` table of a user robot
    (``extra`` lines appended to it)."""
    from robots import catalog

    share = catalog.example_robot_data_dir() / "robots" / "solo_description"
    shutil.copy(share / "robots" / "solo12.urdf", tmp_path / "solo.urdf")
    frames = frames or '{ LF = "FL_FOOT", RF = "FR_FOOT", LH = "HL_FOOT", RH = "HR_FOOT" }'
    table = (
        f'[robot]\nurdf = "solo.urdf"\nname = "my_solo"\nfoot_radius = 0.016\n'
        f"foot_frames = {frames}\n{extra}"
    )
    return _user_file(
        tmp_path, '[[surfaces]]\nname = "g"\ntype = "plane"\nmu = 0.5\nsize = [2.0, 2.0]\n', table
    )


def test_a_user_urdf_robot_takes_its_actuator_limits_and_relative_package_folders(tmp_path):
    """``actuator_limits`` reach a URDF robot's model too (knees 1.25 N m, the rest the URDF's),
    and a relative ``package_dirs`` entry is a folder next to the scenario file."""
    (tmp_path / "pkg").mkdir()
    extra = 'actuator_limits = { "*_KFE" = 1.25 }\npackage_dirs = ["pkg"]\n'
    scenario = load_scenario(_urdf_robot_file(tmp_path, extra))
    assert scenario.robot_spec.package_dirs == (tmp_path / "pkg",)
    assert scenario.robot.package_dirs == (str(tmp_path / "pkg"),)  # where meshes resolve
    model = scenario.robot.model
    urdf = pin.buildModelFromUrdf(str(tmp_path / "solo.urdf"), pin.JointModelFreeFlyer())
    knees = 0
    for j in range(1, model.njoints):
        idx, nv = model.joints[j].idx_v, model.joints[j].nv
        got = model.effortLimit[idx : idx + nv]
        if model.names[j].endswith("_KFE"):
            knees += 1
            np.testing.assert_allclose(got, 1.25, rtol=0, atol=1e-12)
        else:
            np.testing.assert_allclose(got, urdf.effortLimit[idx : idx + nv], atol=1e-12)
    assert knees == 4 and not np.allclose(urdf.effortLimit[6:], 1.25)


def test_urdf_foot_frames_must_be_a_table(tmp_path):
    path = _urdf_robot_file(tmp_path, frames='"FL_FOOT"')
    with pytest.raises(errors.WrongTypeError, match=r"robot\.foot_frames: must be a table leg"):
        load_scenario(path)


def test_a_foot_over_a_hole_has_no_terrain_below_it():
    """A 6 cm hole in the ground under LH: its ray misses, the SettleError names LH (not a leg
    whose ray hit) and says it never reached the terrain."""
    robot = robots.load_robot("solo12")
    level = robots.BasePose.from_xyz_rpy([0.0, 0.0, robot.standing_height], [0.0, 0.0, 0.0])
    lh = robots.foot_positions_in_world(robot, robot.q_with(level))[robot.leg_names.index("LH")]
    hole = (lh[0] - 0.03, lh[1] - 0.03, lh[0] + 0.03, lh[1] + 0.03)
    terrain = Terrain((plane("ground", 0.8, size=(2.0, 2.0), holes=[hole]),))
    with pytest.raises(SettleError, match="no terrain below the foot of leg LH") as info:
        settle_on_terrain(robot, terrain, [0.0, 0.0])
    assert info.value.leg == "LH" and not info.value.reached_terrain


def test_the_goal_of_a_scenario_is_read_only():
    """The frozen Goal's arrays cannot be changed in place (a planner cannot move the goal of a
    shared, cached scenario), for an absolute and for a displacement goal."""
    for goal in (
        {"position": [0.3, 0.0, 0.23], "tolerance": 0.05},
        {"displacement": [0.3, 0, 0], "tolerance": 0.05},
    ):
        scenario = parse_scenario(_flat_data(goal=goal))
        with pytest.raises(ValueError, match="read-only"):
            scenario.goal.position[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        scenario.goal.displacement[0] = 1.0


def test_the_smallest_allowed_values_of_the_planner_and_robot_tables_are_allowed(tmp_path):
    """Bounds that include their end: ``margin_threshold = 0`` (no threshold), ``max_evaluations
    = 1``, a URDF robot's ``foot_radius = 0`` (point feet); an omitted ``foot_radius`` is 0.02 m
    (robots.load_urdf's default)."""
    settings = parse_scenario(
        _flat_data(planner={"margin_threshold": 0.0, "max_evaluations": 1})
    ).settings
    assert settings.margin_threshold == 0.0 and settings.max_evaluations == 1
    path = _urdf_robot_file(tmp_path)
    path.write_text(path.read_text().replace("foot_radius = 0.016", "foot_radius = 0"))
    scenario = load_scenario(path)
    assert scenario.robot_spec.foot_radius == 0.0
    assert [leg.foot_radius for leg in scenario.robot.legs] == [0.0] * 4
    path.write_text(path.read_text().replace("foot_radius = 0\n", ""))
    assert load_scenario(path).robot_spec.foot_radius == 0.02
    assert RobotSpec("my_solo").foot_radius == 0.02  # the API's default is the file's


def test_foothold_arrays_are_read_only():
    foothold = Foothold([0.1, 0.2, 0.0], [0.0, 0.0, 1.0], 0.6, "ground")
    for array in (foothold.position, foothold.normal):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 1.0


def test_a_robot_override_says_that_the_files_actuator_limits_are_not_applied(caplog):
    data = _flat_data(robot={"name": "solo12", "actuator_limits": {"*_KFE": 1.25}})
    with caplog.at_level("WARNING", logger="scenarios.scenario"):
        scenario = parse_scenario(data, robot="go1")
    assert scenario.robot.name == "go1"
    assert "actuator_limits (for solo12) are not applied" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING", logger="scenarios.scenario"):
        parse_scenario(_flat_data(), robot="go1")
    assert "not applied" not in caplog.text


def test_torque_limit_rows_skip_joints_and_legs_without_a_limit(tmp_path):
    """Joints whose URDF effort limit is 0 give no rows (the docstring's "finite positive"
    limits only): LF with none of its three joints limited gets no entry (and the legs after it
    still get theirs), RF without its HAA limit gets the 4 rows of HFE and KFE,
    ``[J_c^T; -J_c^T] f <= [L + g; L - g]`` from its leg statics, LH and RH all 6."""
    from scenarios.scenario import torque_limit_rows

    path = _urdf_robot_file(tmp_path)
    urdf = tmp_path / "solo.urdf"
    text = urdf.read_text()
    for joint in ("FL_HAA", "FL_HFE", "FL_KFE", "FR_HAA"):
        start = text.index(f'<joint name="{joint}"')
        end = text.index("</joint>", start)
        block = re.sub(r'effort="[^"]*"', 'effort="0"', text[start:end])
        text = text[:start] + block + text[end:]
    urdf.write_text(text)
    scenario = load_scenario(path)
    robot, start = scenario.robot, scenario.start
    rows = torque_limit_rows(robot, start.base_pose, start.q, start.footholds)
    assert sorted(rows) == ["LH", "RF", "RH"]
    assert [rows[leg][0].shape for leg in ("RF", "LH", "RH")] == [(4, 3), (6, 3), (6, 3)]
    leg = robot.leg("RF")
    st = robots.leg_statics(robot, leg, start.base_pose, start.q[leg.q_indices])
    J = st.contact_jacobian(start.footholds["RF"].normal)[:, 1:]
    L, g = leg.effort_limits[1:], st.gravity_torque[1:]
    assert np.all(L > 0) and leg.effort_limits[0] == 0.0
    np.testing.assert_allclose(rows["RF"][0], np.vstack([J.T, -J.T]), atol=1e-12)
    np.testing.assert_allclose(rows["RF"][1], np.concatenate([L + g, L - g]), atol=1e-12)


def test_a_file_without_planner_keys_gets_the_documented_defaults():
    """The README's ``[planner]`` reference gives ``time_limit = 600``, ``max_evaluations =
    300000``, ``seed = 0``, ``foothold_spacing = 0.03``, ``step_length = 0.15``, ``base_step =
    0.02`` ("at most `base_step` (2 cm) between consecutive states"), ``opening = "angle"`` and
    "default 1000" node expansions; a file that omits them (no ``[planner]`` at all) is planned
    with exactly these."""
    settings = parse_scenario(_flat_data()).settings
    assert settings.max_expansions == 1000
    assert settings.time_limit == 600.0 and settings.max_evaluations == 300_000
    assert settings.seed == 0 and settings.opening == "angle"
    assert settings.foothold_spacing == 0.03 and settings.step_length == 0.15
    assert settings.base_step == 0.02


def test_with_goal_keeps_what_it_is_not_given_and_needs_something():
    """``with_goal(position=p)`` keeps the file's tolerance, ``with_goal(tolerance=t)`` keeps the
    goal's position and displacement; ``with_goal()`` changes nothing and is an error (key
    ``goal``)."""
    scenario = load_scenario("flat")
    moved = scenario.with_goal(position=[0.5, 0.1, 0.25])
    np.testing.assert_array_equal(moved.goal.position, [0.5, 0.1, 0.25])
    assert moved.goal.tolerance == scenario.goal.tolerance
    looser = scenario.with_goal(tolerance=0.07)
    np.testing.assert_array_equal(looser.goal.position, scenario.goal.position)
    assert looser.goal.tolerance == 0.07
    np.testing.assert_array_equal(looser.goal.displacement, [0.3, 0.0, 0.0])  # flat.toml's
    with pytest.raises(errors.InvalidValueError) as info:
        scenario.with_goal()
    assert info.value.key == "goal"
    assert "give a displacement or a position (exactly one), or a tolerance" in str(info.value)


def test_a_urdf_robot_without_foot_frames_is_a_missing_key(tmp_path):
    path = _urdf_robot_file(tmp_path)
    text = path.read_text()
    frames = [line for line in text.splitlines() if line.startswith("foot_frames")]
    assert len(frames) == 1
    path.write_text(text.replace(frames[0] + "\n", ""))
    with pytest.raises(errors.MissingKeyError) as info:
        load_scenario(path)
    assert info.value.key == "robot.foot_frames"
    assert "a URDF robot needs its foot frames" in str(info.value)


def _beside_a_plane(surface):
    """``surface`` as the second surface of a scenario whose start plane (and start) is at x = -5
    m, clear of it."""
    plane = {"type": "plane", "mu": 0.6, "size": [2.0, 2.0], "center": [-5.0, 0.0, 0.0]}
    data = _flat_data(
        surfaces=[plane, surface],
        start={"position": [-5.0, 0.0], "footholds": "auto"},
        goal={"position": [-4.7, 0.0, 0.23], "tolerance": 0.05},
    )
    return parse_scenario(data).terrain.surfaces[1]


def test_a_heightfield_without_origin_has_its_corner_at_the_world_origin():
    """No ``origin``: (x0, y0, z0) = (0, 0, 0), so grid vertex (i, j) of a 2 x 3 table over
    ``size`` = (1, 0.5) is at x = j lx / (W - 1) = j / 2, y = i ly / (H - 1) = i / 2, z = h[i][j]
    (primitives.heightfield's docstring)."""
    heights = [[0.0, 0.1, 0.2], [0.3, 0.05, 0.0]]
    surface = _beside_a_plane(
        {"type": "heightfield", "mu": 0.6, "size": [1.0, 0.5], "heights": heights}
    )
    expected = {
        (round(j * 0.5, 12), round(i * 0.5, 12), heights[i][j]) for i in range(2) for j in range(3)
    }
    got = {tuple(float(x) for x in np.round(v, 12)) for v in surface.mesh.vertices}
    assert got == expected


def test_stepping_stones_without_bottom_z_stand_on_z_0():
    """No ``bottom_z``: each stone spans z from 0 to its ``height`` (README: "boxes of footprint
    `size` around each centre, tops at `height`"), so a 0.1 x 0.2 stone at (3, 1) of height 0.15
    has the bounds [[2.95, 0.9, 0], [3.05, 1.1, 0.15]] and its top face at z = 0.15."""
    surface = _beside_a_plane(
        {
            "type": "stepping_stones",
            "mu": 0.6,
            "size": [0.1, 0.2],
            "height": 0.15,
            "centers": [[3.0, 1.0]],
        }
    )
    np.testing.assert_allclose(
        surface.mesh.bounds, [[2.95, 0.9, 0.0], [3.05, 1.1, 0.15]], rtol=0, atol=1e-12
    )


def test_torque_limit_rows_keep_limits_below_one_newton_metre():
    """A positive limit below 1 N m is a limit like any other: solo12 with 0.5 N m knees (the
    file's ``actuator_limits``) gets all 6 rows per leg, ``[J_c^T; -J_c^T] f <= [L + g; L - g]``
    from its leg statics, with L = 0.5 for the knee."""
    from scenarios.scenario import torque_limit_rows

    scenario = parse_scenario(
        _flat_data(robot={"name": "solo12", "actuator_limits": {"*_KFE": 0.5}})
    )
    robot, start = scenario.robot, scenario.start
    rows = torque_limit_rows(robot, start.base_pose, start.q, start.footholds)
    assert sorted(rows) == sorted(robot.leg_names)
    for name in robot.leg_names:
        leg = robot.leg(name)
        st = robots.leg_statics(robot, leg, start.base_pose, start.q[leg.q_indices])
        J = st.contact_jacobian(start.footholds[name].normal)
        L, g = np.asarray(leg.effort_limits), st.gravity_torque
        assert L[-1] == 0.5 and np.all(L[:-1] > 1.0)
        np.testing.assert_allclose(rows[name][0], np.vstack([J.T, -J.T]), atol=1e-12)
        np.testing.assert_allclose(rows[name][1], np.concatenate([L + g, L - g]), atol=1e-12)


def test_an_auto_start_with_one_foot_over_a_no_foothold_surface_names_that_leg():
    """Only LF's foot (solo12 standing at the origin: (0.195, 0.169)) is above the box with
    ``foothold = false``; the other three are over the plane, and the start is still refused,
    naming LF and the box."""
    rock = {
        "type": "box",
        "mu": 0.6,
        "size": [0.1, 0.1, 0.02],
        "center": [0.195, 0.169, 0.01],
        "foothold": False,
        "name": "rock",
    }
    plane = {"type": "plane", "mu": 0.6, "size": [2.0, 2.0]}
    with pytest.raises(errors.ScenarioFileError) as info:
        parse_scenario(_flat_data(surfaces=[plane, rock]))
    assert "the terrain under leg LF is surface 'rock', which has foothold = false" in str(
        info.value
    )


def test_an_incline_of_89_degrees_and_stairs_of_one_step_are_allowed():
    """Both ends are included: ``angle_deg`` may be 89 (the largest allowed) and ``steps`` 1 (a
    single riser and tread): each parses, beside the start's plane, with that geometry (the
    incline's length is horizontal, so its top is at 1 m x tan(89 deg) = 57.29 m; the stairs' top
    at one rise)."""
    plane = {"type": "plane", "mu": 0.6, "size": [2.0, 2.0]}
    steep = dict(_INCLINE, angle_deg=89.0, start=[3.0, 0.0, 0.0], sides=False)
    one = dict(_STAIRS, steps=1, start=[6.0, 0.0, 0.0])
    surfaces = parse_scenario(_flat_data(surfaces=[plane, steep, one])).terrain.surfaces
    assert surfaces[1].mesh.bounds[1][2] == pytest.approx(math.tan(math.radians(89.0)), rel=1e-12)
    assert surfaces[2].mesh.bounds[1][2] == pytest.approx(0.1, abs=1e-12)


def test_priority_array_gives_priority_one_to_legs_without_one():
    """README: priorities P_i > 0 (Eq. 15), "default 1": the array for (LF, LH, RF) of settings
    naming only LH = 3 is (1, 3, 1), in the order asked."""
    from scenarios.scenario import PlannerSettings

    array = PlannerSettings(priorities={"LH": 3.0}).priority_array(("LF", "LH", "RF"))
    np.testing.assert_array_equal(array, [1.0, 3.0, 1.0])


def test_a_start_foothold_exactly_at_the_on_surface_tolerance_is_on_the_surface():
    """An explicit start foothold may lie up to ON_SURFACE_TOLERANCE (1 mm) from the terrain,
    that distance included: LF exactly 1 mm above the plane is accepted (the closest-point
    distance is exactly 1e-3 there), the next float above is not on any surface (full run of
    scenario.py's mutants, session 5, #298)."""
    from scenarios.scenario import ON_SURFACE_TOLERANCE

    robot = robots.load_robot("solo12")
    z = robot.standing_height
    pose = robots.BasePose.from_xyz_rpy([0.0, 0.0, z], [0.0, 0.0, 0.0])
    feet = robots.foot_positions_in_world(robot, robot.q_with(pose))
    points = {
        leg: [float(feet[i, 0]), float(feet[i, 1]), 0.0] for i, leg in enumerate(robot.leg_names)
    }
    ground = Terrain((plane("ground", 0.6, size=(2.0, 2.0)),))

    def start(lf_z):
        lifted = {**points, "LF": [points["LF"][0], points["LF"][1], lf_z]}
        return _flat_data(start={"position": [0.0, 0.0, z], "footholds": lifted})

    at = ON_SURFACE_TOLERANCE
    assert ground.closest_points([[points["LF"][0], points["LF"][1], at]]).distance[0] == at
    scenario = parse_scenario(start(at))
    assert scenario.start.footholds["LF"].position[2] == at
    with pytest.raises(errors.FootNotOnSurfaceError) as info:
        parse_scenario(start(float(np.nextafter(at, 1.0))))
    assert info.value.key == "start.footholds.LF"


def test_two_urdf_robots_differing_only_in_their_foot_frames_are_two_robots(tmp_path):
    """The URDF cache is keyed by the foot frames too: the same URDF with LF and RF swapped is
    another robot, not the first one from the cache."""
    first = load_scenario(_urdf_robot_file(tmp_path))
    swapped = tmp_path / "swapped.toml"
    swapped.write_text(
        (tmp_path / "mine.toml")
        .read_text()
        .replace('LF = "FL_FOOT", RF = "FR_FOOT"', 'LF = "FR_FOOT", RF = "FL_FOOT"')
    )
    second = load_scenario(swapped)
    assert first.robot.leg("LF").urdf_foot_frame == "FL_FOOT"
    assert second.robot.leg("LF").urdf_foot_frame == "FR_FOOT"
    assert second.robot.leg("RF").urdf_foot_frame == "FL_FOOT"


def test_an_unreadable_scenario_file_is_a_named_file_error(tmp_path):
    """Bytes that are not UTF-8 give ScenarioFileError "cannot read the file", not a
    traceback."""
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'[robot]\nname = "solo\xe912"\n')
    with pytest.raises(errors.ScenarioFileError, match="cannot read the file"):
        load_scenario(path)


@pytest.mark.parametrize("key", ["displacement", "position"])
def test_a_goal_with_one_non_finite_number_is_refused(key):
    """Every one of the goal's three numbers must be finite (one inf or nan is enough to fail),
    in ``Scenario.with_goal`` and in the file."""
    scenario = parse_scenario(_flat_data())
    for bad in ([0.3, math.inf, 0.0], [math.nan, 0.0, 0.2]):
        with pytest.raises(errors.InvalidValueError, match="must be 3 finite numbers"):
            scenario.with_goal(**{key: bad})
    with pytest.raises(errors.InvalidValueError, match=rf"goal.{key}\[2\]: must be finite"):
        parse_scenario(_flat_data(goal={key: [0.3, 0.0, math.inf], "tolerance": 0.05}))


def test_a_box_has_no_bottom_face_unless_asked_and_stairs_start_at_the_origin():
    """A box surface without ``bottom`` is five faces (10 triangles: top and sides), with
    ``bottom = true`` six (12); stairs without ``start`` climb from the world origin (the first
    riser at x = 0, centred on y = 0, from z = 0)."""
    ground = {"type": "plane", "mu": 0.6, "size": [2.0, 2.0]}
    block = {"type": "box", "mu": 0.7, "size": [0.1, 0.1, 0.1], "center": [0.8, 0.8, 0.05]}
    for extra, faces in (({}, 10), ({"bottom": True}, 12), ({"bottom": False}, 10)):
        terrain = parse_scenario(_flat_data(surfaces=[ground, dict(block, **extra)])).terrain
        mesh = terrain.surfaces[1].mesh
        assert len(mesh.faces) == faces
        down = mesh.face_normals[:, 2] < -0.99
        assert int(down.sum()) == (2 if faces == 12 else 0)
    stairs = dict(_STAIRS)  # no start
    terrain = parse_scenario(
        _flat_data(surfaces=[ground, stairs], start={"position": [-0.6, 0.0], "footholds": "auto"})
    ).terrain
    lo, hi = terrain.surfaces[1].mesh.bounds
    np.testing.assert_allclose(lo, [0.0, -0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(hi, [0.6, 0.5, 0.2], atol=1e-12)


def test_package_dirs_must_be_a_list(tmp_path):
    with pytest.raises(errors.WrongTypeError, match="must be a list of folder paths"):
        load_scenario(_urdf_robot_file(tmp_path, 'package_dirs = "pkg"\n'))


def test_stance_problem_has_the_legs_torque_rows_by_default():
    """``stance_problem`` (and ``start_stance_problem``) include the legs' joint-torque limit
    rows unless ``torque_limits=False``: the default problem is the one with rows."""
    scenario = load_scenario("flat")
    start = scenario.start
    args = (scenario.robot, start.base_pose, start.q, start.footholds, scenario.settings)
    default = stance_problem(*args)
    G, _ = default.limit_rows()
    assert G.shape[1] > 0
    np.testing.assert_array_equal(G, stance_problem(*args, torque_limits=True).limit_rows()[0])
    assert stance_problem(*args, torque_limits=False).limit_rows()[0].shape[1] == 0
    assert start_stance_problem(scenario).limit_rows()[0].shape[1] == G.shape[1]
