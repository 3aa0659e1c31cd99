"""``stanceplan robots``: list the robot catalog or show one robot.

    stanceplan robots                 table: name, mass, feet, standing height
    stanceplan robots --json          JSON list of {name, mass, feet, legs, standing_height, ...}
    stanceplan robots show NAME       legs, joints in chain order, limits, foot radius, standing q
    stanceplan robots show NAME --json

An unknown name exits with status 2 and a message listing the available names.

Pinocchio is imported when the command runs, not when the parser is built (``stanceplan --help``
stays fast).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

__all__ = ["register", "robot_details", "robot_summary"]


def robot_summary(robot: Any) -> dict[str, Any]:
    """The catalog row of a robot (a :class:`robots.Robot`; JSON-ready)."""
    from robots.catalog import CATALOG

    return {
        "name": robot.name,
        "mass": robot.mass,
        "feet": list(robot.foot_frames),
        "urdf_feet": [leg.urdf_foot_frame for leg in robot.legs],
        "legs": list(robot.leg_names),
        "standing_height": robot.standing_height,
        "foot_radius": robot.legs[0].foot_radius,
        "description": CATALOG[robot.name].description if robot.name in CATALOG else "",
    }


def robot_details(robot: Any) -> dict[str, Any]:
    """Everything ``robots show`` prints (JSON-ready)."""
    out = robot_summary(robot)
    out.update(
        {
            "urdf": str(robot.urdf_path),
            "srdf": str(robot.srdf_path) if robot.srdf_path else None,
            "nq": robot.nq,
            "nv": robot.nv,
            "q_standing": robot.q_standing.tolist(),
            "legs": [
                {
                    "name": leg.name,
                    "foot_frame": leg.foot_frame,
                    "urdf_foot_frame": leg.urdf_foot_frame,
                    "foot_radius": leg.foot_radius,
                    "joints": [
                        {
                            "name": joint,
                            "q_index": int(leg.q_indices[k]),
                            "lower": float(leg.lower_limits[k]),
                            "upper": float(leg.upper_limits[k]),
                            "effort": float(leg.effort_limits[k]),
                            "standing": float(robot.q_standing[leg.q_indices[k]]),
                        }
                        for k, joint in enumerate(leg.joint_names)
                    ],
                }
                for leg in robot.legs
            ],
        }
    )
    return out


def _list(args: argparse.Namespace) -> int:
    from forcedist.progress import track
    from robots.catalog import list_robots, load_robot

    names = list(list_robots())
    rows = [robot_summary(load_robot(name)) for name in track(names, "loading robots", unit="")]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'name':<10} {'mass (kg)':>10} {'standing height (m)':>20}  feet")
    for row in rows:
        print(
            f"{row['name']:<10} {row['mass']:>10.3f} {row['standing_height']:>20.4f}  "
            f"{', '.join(row['feet'])}"
        )
    return 0


def _show(args: argparse.Namespace) -> int:
    from robots.catalog import load_robot

    robot = load_robot(args.name)  # UnknownRobotError -> exit 2 with the available names
    details = robot_details(robot)
    if args.json:
        print(json.dumps(details, indent=2))
        return 0
    print(f"{robot.name}: {details['description']}")
    print(f"  URDF: {details['urdf']}")
    print(f"  SRDF: {details['srdf'] or '-'}")
    print(f"  mass {robot.mass:.3f} kg, nq {robot.nq}, nv {robot.nv}")
    print(f"  standing height {robot.standing_height:.4f} m")
    print(f"  standing base q[:7] = {[round(x, 6) for x in robot.q_standing[:7].tolist()]}")
    for leg in details["legs"]:
        print(f"  leg {leg['name']}: foot frame {leg['foot_frame']}, radius {leg['foot_radius']} m")
        for j in leg["joints"]:
            print(
                f"    {j['name']:<18} q[{j['q_index']:>2}]  limits [{j['lower']:+.3f}, "
                f"{j['upper']:+.3f}] rad  effort {j['effort']:.2f} N m  standing "
                f"{j['standing']:+.4f}"
            )
    return 0


def register(subparsers: Any) -> None:
    """Add ``robots`` (and ``robots show NAME``) to the ``stanceplan`` command line."""
    parser = subparsers.add_parser(
        "robots", help="list the legged robots of the catalog, or show one"
    )
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.set_defaults(func=_list)
    sub = parser.add_subparsers(dest="robots_command", metavar="{show}")
    show = sub.add_parser("show", help="details of one robot: legs, joints, limits, standing q")
    show.add_argument("name", help="robot name (as listed by 'stanceplan robots')")
    show.add_argument("--json", action="store_true", help="print JSON")
    show.set_defaults(func=_show)
