"""Collision checks: standing poses are free with the SRDF pairs removed; terrain contacts."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from robots import CollisionChecker, ConfigurationSizeError, list_robots, load_robot
from robots.collisions import terrain_mesh

GROUND = (
    "ground",
    np.array([[-5, -5, 0], [5, -5, 0], [5, 5, 0], [-5, 5, 0.0]]),
    np.array([[0, 1, 2], [0, 2, 3]]),
)


@pytest.mark.parametrize("name", list_robots())
def test_standing_pose_is_collision_free(name):
    robot = load_robot(name)
    checker = CollisionChecker(robot, [GROUND])
    report = checker.check(robot.q_standing, contact_legs=robot.leg_names)
    assert not report.in_collision, report.pairs
    # sinking the base by 40 % of its height puts shanks/knees into the ground
    q = robot.q_standing.copy()
    q[2] -= 0.4 * robot.standing_height
    sunk = checker.check(q, contact_legs=robot.leg_names)
    assert sunk.in_collision
    assert all("terrain:ground" in pair for pair in sunk.pairs)


def test_srdf_pairs_are_needed():
    """Without removing the SRDF's disabled pairs some standing poses self-collide."""
    colliding = []
    for name in list_robots():
        robot = load_robot(name)
        if robot.srdf_path is None:
            continue
        gm = pin.GeometryModel()
        for obj in robot.collision_model.geometryObjects:
            gm.addGeometryObject(pin.GeometryObject(obj))
        gm.addAllCollisionPairs()
        gd = gm.createData()
        data = robot.model.createData()
        if pin.computeCollisions(robot.model, data, gm, gd, robot.q_standing, True):
            colliding.append(name)
    assert colliding, "expected at least one robot in self collision without the SRDF"


def test_contact_foot_excluded_from_terrain_pairs():
    robot = load_robot("go1")
    q = robot.q_standing.copy()
    q[2] -= 0.005  # feet 5 mm into the ground
    checker = CollisionChecker(robot, [GROUND])
    free = checker.check(q, contact_legs=robot.leg_names)
    assert not free.in_collision
    swing = checker.check(q, contact_legs=("LF", "RF", "LH"))
    assert swing.in_collision
    assert {a for a, _ in swing.pairs} == set(robot.foot_geometry_names("RH"))


def test_self_collision_detected():
    robot = load_robot("solo12")
    checker = CollisionChecker(robot)
    q = robot.q_standing.copy()
    lf, rf = robot.leg("LF"), robot.leg("RF")
    q[lf.q_indices[0]] = -1.2  # front legs abducted towards each other
    q[rf.q_indices[0]] = 1.2
    report = checker.check(q)
    assert report.in_collision
    assert not checker.check(robot.q_standing).in_collision


def test_bad_terrain_mesh():
    robot = load_robot("a1")
    with pytest.raises(ConfigurationSizeError):
        CollisionChecker(robot, [("bad", np.zeros((3, 2)), np.array([[0, 1, 2]]))])
    with pytest.raises(ConfigurationSizeError):
        CollisionChecker(robot, [("bad", np.zeros((3, 3)), np.array([[0, 1, 5]]))])


def test_terrain_mesh_shares_vertices():
    """The BVH holds exactly the given vertices and triangles (no duplicated corners)."""
    vertices, faces = GROUND[1], GROUND[2]
    mesh = terrain_mesh(vertices, faces)
    assert (mesh.num_vertices, mesh.num_tris) == (len(vertices), len(faces))
    np.testing.assert_array_equal(np.asarray(mesh.vertices()), vertices)
    for k, face in enumerate(faces):
        triangle = mesh.tri_indices(k)
        assert [triangle[0], triangle[1], triangle[2]] == face.tolist()
