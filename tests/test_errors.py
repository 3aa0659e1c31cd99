"""Named errors that no other test module raises: each from one bad input, as its class (and the
package's base class and StanceplanError), with a message naming the bad value.

(The scenario-file errors are raised by tests/scenario_files/*.toml in test_scenario.py, the
parsing errors of ``stanceplan solve`` input in test_problem.py.)
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from forcedist import Contact, ContactProblem
from forcedist.batch import solve_batch
from forcedist.errors import ForcedistError, ForceLimitError, StanceplanError
from planner.errors import PlannerError, SweepError
from planner.sweep import SweepRow, read_results
from robots import load_robot, load_urdf
from robots.catalog import CATALOG, example_robot_data_dir
from robots.errors import JointLimitError, RobotError, UnsupportedModelError

UP = (0.0, 0.0, 1.0)


def _raises(cls, base, match, call):
    with pytest.raises(cls, match=match) as info:
        call()
    assert isinstance(info.value, base) and isinstance(info.value, StanceplanError)
    return info.value


@pytest.mark.parametrize("cap", [0.0, -5.0])
def test_force_limit_error_single_and_batch(cap):
    _raises(
        ForceLimitError,
        ForcedistError,
        rf"max_force must be > 0, got {cap}",
        lambda: Contact([0.0, 0.0, 0.0], UP, 0.5, max_force=cap),
    )
    with pytest.raises(ForceLimitError):
        ContactProblem.from_arrays(
            [[1, 0, 0], [0, 1, 0], [-1, -1, 0]], [UP] * 3, [0.5] * 3, [0, 0, -10], [0, 0, 0],
            max_forces=[None, cap, None],
        )  # fmt: skip
    positions = np.array([[[1.0, 0, 0], [0, 1.0, 0], [-1.0, -1.0, 0]]] * 2)
    caps = np.full((2, 3), 20.0)
    caps[1, 2] = cap
    error = _raises(
        ForceLimitError,
        ForcedistError,
        "max_force must be > 0",
        lambda: solve_batch(
            positions, np.tile(UP, (2, 3, 1)), np.full((2, 3), 0.5),
            np.tile([0.0, 0.0, -10.0], (2, 1)), np.zeros((2, 3)), max_force=caps,
        ),
    )  # fmt: skip
    assert "stance 1 contact 2" in str(error)


def _solo12_files():
    share = example_robot_data_dir()
    return share / "robots" / CATALOG["solo12"].urdf


SOLO12_FEET = {"LF": "FL_FOOT", "RF": "FR_FOOT", "LH": "HL_FOOT", "RH": "HR_FOOT"}


def test_joint_limit_error_for_a_standing_pose_outside_the_limits():
    urdf = _solo12_files()
    robot = load_robot("solo12")
    upper = robot.leg("LF").upper_limits
    bad = {leg: robot.q_standing[robot.leg(leg).q_indices] for leg in SOLO12_FEET}
    bad["RF"] = upper + np.array([0.0, 0.0, 1.0])  # knee 1 rad beyond its upper limit
    error = _raises(
        JointLimitError,
        RobotError,
        "standing joints of leg RF",
        lambda: load_urdf(urdf, SOLO12_FEET, standing_q_legs=bad),
    )
    assert "outside the limits" in str(error)


_URDF = """<?xml version="1.0"?>
<robot name="slider">
  <link name="base"><inertial><mass value="2.0"/><origin xyz="0 0 0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="thigh"><inertial><mass value="0.2"/><origin xyz="0 0 -0.1"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
  <link name="shin"><inertial><mass value="0.1"/><origin xyz="0 0 -0.1"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
  <joint name="hip" type="revolute"><parent link="base"/><child link="thigh"/>
    <origin xyz="0.2 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="5" velocity="10"/></joint>
  <joint name="knee" type="{knee}"><parent link="thigh"/><child link="shin"/>
    <origin xyz="0 0 -0.2"/><axis xyz="0 0 1"/>
    <limit lower="-0.1" upper="0.1" effort="5" velocity="10"/></joint>
  <link name="foot"/>
  <joint name="ankle" type="fixed"><parent link="shin"/><child link="foot"/>
    <origin xyz="0 0 -0.2"/></joint>
</robot>
"""


def test_unsupported_model_errors(tmp_path):
    """A prismatic leg joint (the IK handles revolute chains only) and a foot frame on the
    base itself (no leg joint between the free flyer and the foot)."""
    urdf = tmp_path / "slider.urdf"
    urdf.write_text(_URDF.format(knee="prismatic"))
    robot = load_urdf(urdf, {"LF": "foot"}, foot_radius=0.01)
    from robots.ik import leg_chain

    _raises(
        UnsupportedModelError,
        RobotError,
        "leg LF of slider: only revolute leg joints are supported",
        lambda: leg_chain(robot, robot.leg("LF")),
    )
    urdf.write_text(_URDF.format(knee="revolute"))
    _raises(
        UnsupportedModelError,
        RobotError,
        "foot frame 'base' of leg LF is not below the free-flyer root joint",
        lambda: load_urdf(urdf, {"LF": "base"}, foot_radius=0.01),
    )


def test_sweep_errors(tmp_path):
    _raises(
        SweepError,
        PlannerError,
        r"sweep row is missing \['seed', 'status'\]",
        lambda: SweepRow.from_dict({"key": "k", "scenario": "flat", "robot": "solo12",
                                    "settings": {}}),
    )  # fmt: skip
    missing = tmp_path / "nowhere" / "results.jsonl"
    _raises(SweepError, PlannerError, "cannot read sweep results", lambda: read_results(missing))
    # an incomplete row (a sweep killed while writing) is skipped, not an error
    good = {"key": "a", "scenario": "flat", "robot": "solo12", "seed": 0, "settings": {},
            "status": "success"}  # fmt: skip
    path = tmp_path / "results.jsonl"
    path.write_text(json.dumps(good) + '\n{"key": "b", "scen')
    assert list(read_results(path)) == ["a"]


@pytest.mark.parametrize(
    ("limits", "match"),
    [
        ([("FL_KFE", 2.0)], "must be a mapping"),
        ({"FL_KFE": "strong"}, r"'FL_KFE' must be a number of N m, got 'strong'"),
        ({"FL_KFE": True}, r"'FL_KFE' must be a number of N m, got True"),
        ({"*_KFE": 0.0}, r"'\*_KFE' must be > 0 N m, got 0.0"),
        ({"FL_KFE": float("nan")}, r"'FL_KFE' must be > 0 N m, got nan"),
        ({"*_ELBOW": 3.0}, r"'\*_ELBOW' matches no leg joint of solo12; joints: FL_HAA"),
    ],
)
def test_actuator_limit_error(limits, match):
    from robots.errors import ActuatorLimitError

    _raises(
        ActuatorLimitError, RobotError, match, lambda: load_robot("solo12", actuator_limits=limits)
    )


def test_settle_error_names_the_leg_without_terrain_below():
    """settle_on_terrain over the edge of the flat scenario's ground: the first leg whose foot has
    no terrain below is named, and ``reached_terrain`` is False."""
    from scenarios import load_scenario, settle_on_terrain
    from scenarios.errors import ScenarioError
    from scenarios.scenario import SettleError

    scenario = load_scenario("flat")
    far = [float(scenario.terrain.bounds[1, 0]) + 5.0, 0.0]  # 5 m beyond the ground's edge
    error = _raises(
        SettleError, ScenarioError, "no terrain below the foot of leg",
        lambda: settle_on_terrain(scenario.robot, scenario.terrain, far),
    )  # fmt: skip
    assert error.leg in scenario.robot.leg_names and not error.reached_terrain
    assert f"leg {error.leg}" in str(error)
