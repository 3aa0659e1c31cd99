"""Tethers (scenarios/tether.py) and the ``[[tethers]]`` scenario table.

Oracles: Pinocchio's forward kinematics of the attachment frame (the attachment point of any
base pose), the definition of the cable direction (unit, toward the anchor), and the file's
own numbers. The stance-level tether checks (forces along the cable, the slope that stands only
with its rope) are in tests/test_stance.py and tests/test_hexapod.py.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

import robots
from scenarios.errors import InvalidValueError, TetherError
from scenarios.scenario import parse_scenario
from scenarios.tether import BASE_FRAME, Tether, make_tether

RNG = np.random.default_rng(14)


@pytest.fixture(scope="module")
def go1():
    return robots.load_robot("go1")


@pytest.fixture(scope="module")
def solo():
    return robots.load_robot("solo12")


def _random_pose() -> robots.BasePose:
    quat = RNG.normal(size=4)
    return robots.BasePose(RNG.uniform(-1.0, 1.0, 3), quat / np.linalg.norm(quat))


@pytest.mark.parametrize("frame", ["camera_chin", "trunk", None])
def test_attachment_follows_the_frame_with_pinocchio(go1, frame):
    """a(base pose) = oMf(frame) * offset for the base pose and any leg joints (the frame is on
    the base body), to 1e-12 m; camera_chin has a rotated, translated placement."""
    offset = np.array([0.03, -0.02, 0.05])
    tether = make_tether(go1, "rope", (2.0, 0.0, 3.0), 30.0, frame, offset)
    assert tether.frame == (BASE_FRAME if frame is None else frame)
    data = go1.model.createData()
    fid = go1.model.getFrameId(tether.frame)
    for _ in range(5):
        pose = _random_pose()
        q = go1.q_with(pose)
        q[7:] += RNG.uniform(-0.3, 0.3, q.size - 7)  # the legs do not move a base-body point
        pin.framesForwardKinematics(go1.model, data, q)
        expected = data.oMf[fid].act(offset)
        np.testing.assert_allclose(tether.attachment_in_world(pose), expected, atol=1e-12)


def test_cable_points_from_the_attachment_to_the_anchor(solo):
    anchor = np.array([1.5, 0.2, 1.2])
    tether = make_tether(solo, "rope", anchor, 25.0, offset_in_frame=(0.0, 0.0, 0.04))
    pose = robots.BasePose.from_xyz_rpy((0.1, 0.0, 0.25), (0.0, -0.3, 0.1))
    cable = tether.cable(pose)
    a = pose.position + pose.rotation @ np.array([0.0, 0.0, 0.04])
    np.testing.assert_allclose(cable.attachment_in_world, a, atol=1e-14)
    assert cable.length == pytest.approx(np.linalg.norm(anchor - a), rel=1e-14)
    assert np.linalg.norm(cable.direction_in_world) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(a + cable.length * cable.direction_in_world, anchor, atol=1e-12)
    assert not tether.too_long(cable.length)
    short = make_tether(solo, "short", anchor, 25.0, max_length=0.5 * cable.length)
    assert short.too_long(short.cable(pose).length)


def test_bad_tethers_are_named_errors(solo):
    with pytest.raises(TetherError, match=r"has no frame .harness.*root_joint, base_link"):
        make_tether(solo, "rope", (1, 0, 1), 20.0, "harness")
    with pytest.raises(TetherError, match="moves with joint 'FL_KFE'"):
        make_tether(solo, "rope", (1, 0, 1), 20.0, "FL_LOWER_LEG")
    with pytest.raises(TetherError, match="is a leg of solo12"):
        make_tether(solo, "LH", (1, 0, 1), 20.0)
    for tension in (0.0, -3.0, math.inf, math.nan, True, "20"):
        with pytest.raises(TetherError, match="max_tension"):
            make_tether(solo, "rope", (1, 0, 1), tension)
    with pytest.raises(TetherError, match="max_length"):
        make_tether(solo, "rope", (1, 0, 1), 20.0, max_length=0.0)
    with pytest.raises(TetherError, match="anchor must be finite"):
        make_tether(solo, "rope", (1, math.inf, 1), 20.0)
    with pytest.raises(TetherError, match="non-empty"):
        Tether("", (0, 0, 1), (0, 0, 0), 10.0)
    at_anchor = make_tether(solo, "rope", (0.0, 0.0, 0.3), 20.0)
    with pytest.raises(TetherError, match="at its anchor"):
        at_anchor.cable(robots.BasePose.from_xyz_rpy((0.0, 0.0, 0.3)))


def _tethered_file(**tether) -> dict:
    return {
        "robot": {"name": "solo12"},
        "surfaces": [{"name": "ground", "type": "plane", "mu": 0.8, "size": [2.0, 2.0]}],
        "tethers": [tether],
        "start": {"position": [0.0, 0.0], "footholds": "auto"},
        "goal": {"position": [0.3, 0.0, 0.232], "tolerance": 0.05},
    }


def test_tethers_table_loads_with_its_numbers():
    scenario = parse_scenario(
        _tethered_file(
            name="belay",
            anchor=[1.0, 0.0, 2.0],
            frame="base_link",
            offset=[0.0, 0.0, 0.05],
            max_tension=18.0,
            max_length=3.0,
        )
    )
    (tether,) = scenario.tethers
    assert tether.name == "belay" and tether.frame == "base_link"
    np.testing.assert_array_equal(tether.anchor_in_world, [1.0, 0.0, 2.0])
    np.testing.assert_array_equal(tether.offset_in_frame, [0.0, 0.0, 0.05])
    assert tether.max_tension == 18.0 and tether.max_length == 3.0
    summary = scenario.to_dict()["tethers"]
    assert summary == [tether.to_dict()] and summary[0]["max_tension"] == 18.0
    # defaults: name tether<i>, the base frame, no offset, no length limit
    plain = parse_scenario(_tethered_file(anchor=[1.0, 0.0, 2.0], max_tension=5.0)).tethers[0]
    assert (plain.name, plain.frame, plain.max_length) == ("tether0", BASE_FRAME, None)
    np.testing.assert_array_equal(plain.attachment_in_base, [0.0, 0.0, 0.0])
    # a scenario without the table has none
    untethered = _tethered_file(anchor=[1.0, 0.0, 2.0], max_tension=5.0)
    del untethered["tethers"]
    assert parse_scenario(untethered).tethers == ()


def test_robot_override_rebuilds_the_tethers_for_the_new_robot():
    """``--robot``: the tether is rebuilt on the new robot's frames (the base frame exists on
    every robot; a frame the new robot lacks is an error naming its base-body frames)."""
    data = _tethered_file(anchor=[1.0, 0.0, 2.0], max_tension=50.0)
    assert parse_scenario(data, robot="go1").tethers[0].frame == BASE_FRAME
    data["tethers"][0]["frame"] = "base_link"
    with pytest.raises(InvalidValueError, match="robot go1 has no frame 'base_link'"):
        parse_scenario(data, robot="go1")


def test_tethers_must_be_an_array_of_tables():
    data = _tethered_file(anchor=[1.0, 0.0, 2.0], max_tension=5.0)
    data["tethers"] = {"anchor": [1.0, 0.0, 2.0]}
    with pytest.raises(Exception, match=r"tethers: must be an array of tables \(\[\[tethers\]\]\)"):
        parse_scenario(data)
    data["tethers"] = [{"anchor": [1.0, 0.0, 2.0], "max_tension": 5.0, "colour": "red"}]
    with pytest.raises(Exception, match="unknown key 'colour' in \\[tethers\\[0\\]\\]"):
        parse_scenario(data)
