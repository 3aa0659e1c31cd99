"""The catalog of legged robots, loaded by name: example-robot-data's and stanceplan's own.

example-robot-data 6 ships URDF/SRDF files under ``<prefix>/share/example-robot-data/robots/`` and
has no Python loader.  The share folder is found through the installed distribution's file list
(``importlib.metadata``), never a hard-coded site-packages path.  Mesh URIs in these URDFs are
``package://example-robot-data/robots/...`` (and ``package://b1_description/...`` in b1), so the
package dirs are the parent of the share folder and its ``robots/`` folder.  Robots whose entry has
``source = "stanceplan"`` ship with this package (``robots/data/``, found with
:mod:`importlib.resources`); their geometry is URDF primitives, so they need no package dirs.

Per robot (legs in the entry's order: LF, RF, LH, RH for the quadrupeds, LF, RF, LM, RM, LH, RH
for the hexapod; the leg joints are derived from the kinematic chain):

========  =========================================  ===============  =======================
name      URDF (SRDF)                                foot radius (m)  source of the radius
========  =========================================  ===============  =======================
solo12    solo_description/robots/solo12.urdf        0.016            foot mesh half-extent
anymal_b  anymal_b_simple_description/robots/...     0.031            collision sphere
anymal_c  anymal_c_simple_description/urdf/...       0.030            collision sphere
hyq       hyq_description/robots/hyq_no_sensors      0.02175          collision sphere
go1       go1_description/urdf/go1.urdf              0.020            collision sphere
go2       go2_description/urdf/go2.urdf              0.023            foot mesh, lowest point
a1        a1_description/urdf/a1.urdf                0.020            collision sphere
b1        b1_description/urdf/b1.urdf                0.040            collision sphere
laikago   laikago_description/urdf/laikago.urdf      0.0265           collision sphere
hexapod   robots/data/hexapod/hexapod.urdf           0.010            collision sphere
========  =========================================  ===============  =======================

hexapod is stanceplan's own six-legged robot: the PhantomX AX hexapod's body and legs with
Dynamixel XM430-W350 servos (effort 4.1 N m, velocity 4.817 rad/s per joint); the URDF header
cites the source of every dimension, mass and limit (``robots/data/hexapod/make_urdf.py`` writes
it).

Standing configurations are the SRDF reference configuration ``standing`` except for laikago (no
SRDF), which stands on the hand-chosen leg joints (hip, thigh, calf) = (0, 0.67, -1.3) rad, inside
its limits.  On anymal_b (anymal_c) the URDF foot frame ``XX_FOOT`` lies 0.02325 m (0.0225 m)
below the centre of the foot collision sphere (along the foot frame z), so a frame
``XX_FOOT_sphere_center`` is added at the centre and used as the foot frame.  The radii and
sphere centres are checked against the collision geometry in ``tests/test_catalog.py``.

Actuator limits. The planner keeps every joint torque within ``|tau_j| <= tau_max_j`` inside the
force distribution, so tau_max must be the real actuator's, not a URDF placeholder. Per robot
(chain order hip abduction, hip flexion, knee; the same for every leg), the URDF effort limit, the
value the catalog uses and where it comes from:

========  ====================  ====================  =============================================
name      URDF effort (N m)     used (N m)            source of the value used
========  ====================  ====================  =============================================
solo12    1000, 1000, 1000      2.7, 2.7, 2.7         Grimminger et al., "An Open Torque-Controlled
                                                      Modular Robot Architecture for Legged
                                                      Locomotion Research", IEEE RA-L 5(2), 2020:
                                                      motor torque constant 0.025 N m/A x 12 A
                                                      peak current x 9:1 belt transmission; the
                                                      URDF's 1000 N m is a placeholder
anymal_b  80, 80, 80            40, 40, 40            Hutter et al., "ANYmal - a highly mobile and
                                                      dynamic quadrupedal robot", IROS 2016:
                                                      ANYdrive peak torque 40 N m; the value of the
                                                      ANYmal B ("anymal_boxy") model in jet-leg,
                                                      the code of Orsolino et al., T-RO 2020
anymal_c  80, 80, 80            80, 80, 80            jet-leg's ANYmal C ("anymal_coyote") model,
                                                      Orsolino et al., T-RO 2020: 80 N m per joint
                                                      (the URDF agrees)
hyq       150, 150, 150         150, 150, 150         jet-leg's HyQ model, Orsolino et al., T-RO
                                                      2020: 150 N m per joint (the URDF agrees)
a1        33.5, 33.5, 33.5      33.5, 33.5, 33.5      Unitree A1 specification, maximum joint
                                                      torque 33.5 N m (the URDF, from Unitree's
                                                      unitree_ros, agrees)
go1       23.7, 23.7, 35.55     23.7, 23.7, 35.55     Unitree Go1 specification: 23.7 N m at the
                                                      hip joints, 35.55 N m at the knee (x1.5
                                                      knee reduction); the URDF agrees
go2       23.7, 23.7, 45.43     23.7, 23.7, 45.43     Unitree Go2 specification: knee about 45 N m,
                                                      hip joints 23.7 N m; the URDF agrees
b1        91.0, 93.3, 140       91.0, 93.3, 140       Unitree's own URDF (unitree_ros); not checked
                                                      against a published data sheet
laikago   20, 55, 55            20, 55, 55            Unitree's own URDF (unitree_ros); not checked
                                                      against a published data sheet
hexapod   4.1 per joint         4.1 per joint         Dynamixel XM430-W350 stall torque at 12 V (the
                                                      URDF's header cites the data sheet)
========  ====================  ====================  =============================================

A user sets other limits with ``load_robot(name, actuator_limits={"*_KFE": 2.0})`` (joint names
or shell patterns over them, N m; :func:`robots.robot.resolve_effort_limits`), with
``load_urdf(..., effort_limits=...)`` for their own URDF, or in a scenario file
(``[robot] actuator_limits = { "*_KFE" = 2.0 }``).
"""

from __future__ import annotations

import importlib.metadata
import importlib.resources
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from robots.errors import ModelFileNotFoundError, UnknownRobotError, UnsupportedModelError
from robots.robot import Robot, load_urdf, with_effort_limits

__all__ = [
    "CATALOG",
    "CatalogEntry",
    "example_robot_data_dir",
    "list_robots",
    "load_robot",
    "package_data_dir",
]


@dataclass(frozen=True)
class CatalogEntry:
    """Where one catalog robot's files are and what its feet are.

    Paths are relative to ``<share>/example-robot-data/robots`` (``source =
    "example-robot-data"``) or to this package's ``robots/data`` folder (``source =
    "stanceplan"``).  ``foot_frames`` maps leg name -> URDF foot frame in leg order, any number
    of legs.  ``actuator_limits``: torque limits (N m) per leg joint in chain order, the same for
    every leg, replacing the URDF effort limits (``None``: keep the URDF's); ``actuator_source``:
    where they come from (module docstring table).
    """

    urdf: str
    srdf: str | None
    foot_frames: dict[str, str]
    foot_radius: float
    foot_center_offset: tuple[float, float, float] | None = None
    standing_q_leg: tuple[float, ...] | None = None
    description: str = ""
    source: str = "example-robot-data"
    actuator_limits: tuple[float, ...] | None = None
    actuator_source: str = "URDF effort limits"


def _quad(lf: str, rf: str, lh: str, rh: str) -> dict[str, str]:
    return {"LF": lf, "RF": rf, "LH": lh, "RH": rh}


_UNITREE = _quad("FL_foot", "FR_foot", "RL_foot", "RR_foot")
_ANYMAL = _quad("LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT")
_HEXAPOD_LEGS = ("LF", "RF", "LM", "RM", "LH", "RH")

CATALOG: dict[str, CatalogEntry] = {
    "a1": CatalogEntry(
        "a1_description/urdf/a1.urdf",
        "a1_description/srdf/a1.srdf",
        _UNITREE,
        0.02,
        description="Unitree A1",
    ),
    "anymal_b": CatalogEntry(
        "anymal_b_simple_description/robots/anymal.urdf",
        "anymal_b_simple_description/srdf/anymal.srdf",
        _ANYMAL,
        0.031,
        foot_center_offset=(0.0, 0.0, 0.02325),
        description="ANYbotics ANYmal B (simple description)",
        actuator_limits=(40.0, 40.0, 40.0),
        actuator_source="ANYdrive peak torque (Hutter et al., IROS 2016)",
    ),
    "anymal_c": CatalogEntry(
        "anymal_c_simple_description/urdf/anymal.urdf",
        "anymal_c_simple_description/srdf/anymal.srdf",
        _ANYMAL,
        0.03,
        foot_center_offset=(0.0, 0.0, 0.0225),
        description="ANYbotics ANYmal C (simple description)",
    ),
    "b1": CatalogEntry(
        "b1_description/urdf/b1.urdf",
        "b1_description/srdf/b1.srdf",
        _UNITREE,
        0.04,
        description="Unitree B1",
    ),
    "go1": CatalogEntry(
        "go1_description/urdf/go1.urdf",
        "go1_description/srdf/go1.srdf",
        _UNITREE,
        0.02,
        description="Unitree Go1",
    ),
    "go2": CatalogEntry(
        "go2_description/urdf/go2.urdf",
        "go2_description/srdf/go2.srdf",
        _UNITREE,
        0.023,
        description="Unitree Go2",
    ),
    "hexapod": CatalogEntry(
        "hexapod/hexapod.urdf",
        "hexapod/hexapod.srdf",
        {leg: f"{leg}_foot" for leg in _HEXAPOD_LEGS},
        0.010,
        description="PhantomX-class hexapod, Dynamixel XM430-W350 servos (stanceplan's own URDF)",
        source="stanceplan",
    ),
    "hyq": CatalogEntry(
        "hyq_description/robots/hyq_no_sensors.urdf",
        "hyq_description/srdf/hyq.srdf",
        _quad("lf_foot", "rf_foot", "lh_foot", "rh_foot"),
        0.02175,
        description="IIT HyQ",
    ),
    "laikago": CatalogEntry(
        "laikago_description/urdf/laikago.urdf",
        None,
        _UNITREE,
        0.0265,
        standing_q_leg=(0.0, 0.67, -1.3),
        description="Unitree Laikago (no SRDF)",
    ),
    "solo12": CatalogEntry(
        "solo_description/robots/solo12.urdf",
        "solo_description/srdf/solo.srdf",
        _quad("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"),
        0.016,
        description="ODRI Solo-12",
        actuator_limits=(2.7, 2.7, 2.7),
        actuator_source="0.025 N m/A x 12 A x gear 9 (Grimminger et al., RA-L 2020)",
    ),
}

_SHARE_MARKER = ("share", "example-robot-data", "robots")
_lock = threading.Lock()
_cache: dict[str, Robot] = {}
_share_dir: Path | None = None


def example_robot_data_dir() -> Path:
    """The ``share/example-robot-data`` folder of the installed example-robot-data (has robots/).

    Found from the distribution's file list through :mod:`importlib.metadata`.
    """
    global _share_dir
    if _share_dir is not None:
        return _share_dir
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as e:
        raise ModelFileNotFoundError("example-robot-data is not installed") from e
    for file in dist.files or ():
        parts = PurePosixPath(str(file)).parts
        for i in range(len(parts) - 3):
            if parts[i : i + 3] == _SHARE_MARKER:
                located = Path(str(dist.locate_file(file)))
                root = located.parents[len(parts) - i - 3]
                if (root / "robots").is_dir():
                    _share_dir = root
                    return root
    raise ModelFileNotFoundError(
        "cannot find share/example-robot-data/robots in the files of example-robot-data"
    )


def package_data_dir() -> Path:
    """The ``robots/data`` folder of this package (the robots with ``source = "stanceplan"``)."""
    return Path(str(importlib.resources.files("robots") / "data"))


def _files(entry: CatalogEntry) -> tuple[Path, Path | None, list[Path]]:
    """(URDF path, SRDF path or None, package dirs) of a catalog entry."""
    if entry.source == "stanceplan":
        root = package_data_dir()
        package_dirs = [root]
    elif entry.source == "example-robot-data":
        share = example_robot_data_dir()
        root = share / "robots"
        package_dirs = [share.parent, root]
    else:
        raise ModelFileNotFoundError(
            f"catalog source {entry.source!r} is not one of 'example-robot-data', 'stanceplan'"
        )
    return root / entry.urdf, (root / entry.srdf if entry.srdf else None), package_dirs


def list_robots() -> tuple[str, ...]:
    """Names of the catalog robots, sorted."""
    return tuple(sorted(CATALOG))


def load_robot(name: str, actuator_limits: Mapping[str, float] | None = None) -> Robot:
    """The catalog robot ``name`` (kinematics-only Pinocchio model), cached per process.

    Its joint torque limits are the catalog's (module docstring table); ``actuator_limits``
    (joint name or shell pattern -> N m, :func:`robots.robot.resolve_effort_limits`) overrides
    them, e.g. ``{"*_KFE": 2.0}``; such a robot is cached per distinct override.

    Raises:
        UnknownRobotError: ``name`` is not in the catalog (the message lists the names).
        ActuatorLimitError: ``actuator_limits`` is malformed or names no leg joint.
    """
    try:
        entry = CATALOG[name]
    except (KeyError, TypeError) as e:
        raise UnknownRobotError(
            f"unknown robot {name!r}; available: {', '.join(list_robots())}"
        ) from e
    with _lock:
        robot = _cache.get(name)
        if robot is None:
            urdf, srdf, package_dirs = _files(entry)
            standing = (
                dict.fromkeys(entry.foot_frames, entry.standing_q_leg)
                if entry.standing_q_leg is not None
                else None
            )
            offsets = (
                dict.fromkeys(entry.foot_frames, entry.foot_center_offset)
                if entry.foot_center_offset is not None
                else None
            )
            robot = load_urdf(
                urdf,
                entry.foot_frames,
                srdf_path=srdf,
                package_dirs=package_dirs,
                foot_radius=entry.foot_radius,
                name=name,
                standing_q_legs=standing,
                foot_center_offsets=offsets,
            )
            if entry.actuator_limits is not None:
                robot = with_effort_limits(robot, _chain_limits(robot, entry.actuator_limits))
            _cache[name] = robot
        if not actuator_limits:
            return robot
        key = f"{name}|{sorted((str(k), repr(v)) for k, v in dict(actuator_limits).items())}"
        custom = _cache.get(key)
        if custom is None:
            custom = _cache[key] = with_effort_limits(robot, actuator_limits)
    return custom


def _chain_limits(robot: Robot, per_chain: tuple[float, ...]) -> dict[str, float]:
    """Joint name -> limit for a catalog entry's per-chain-position limits (every leg)."""
    out = {}
    for leg in robot.legs:
        if len(per_chain) != leg.n_joints:
            raise UnsupportedModelError(
                f"{robot.name}: {len(per_chain)} actuator limits for the {leg.n_joints} joints "
                f"of leg {leg.name}"
            )
        out.update(zip(leg.joint_names, per_chain, strict=True))
    return out
