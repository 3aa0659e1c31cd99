"""Tethers: cables from a fixed anchor in the world to a point on the robot's body.

A scenario may hold its robot with tethers (``[[tethers]]`` tables; format in the README,
"Scenario files"), as tethered climbing robots do (Dante II, JPL's Axel; reference 15 of Hong &
Cipra: one cable and two feet). A *taut* tether is a contact without friction, forcedist's
cable (``mu = 0``): at its attachment point a (world) it can only pull the robot toward the
anchor b, with a tension T between zero (slack) and its largest tension T_max::

    d = (b - a) / |b - a|,        F_t = T d,        0 <= T <= T_max

so in the force distribution it is ``forcedist.Contact(position=a - o, normal=d, mu=0,
max_force=T_max)``: unilateral along d (``n . F >= 0`` with no tangential part), capped by
``n . F <= max_force``, and it takes no part in the cone opening (Eq. 15; forcedist gives a
contact with mu = 0 the margin 0 by definition and leaves it out of the min, Eq. 24).

The attachment point is fixed on the **base body** (a frame whose parent joint is the root free
flyer: the base link or a frame rigidly attached to it), so a(q) depends on the base pose alone,
``a = o + R p_a`` (p_a the attachment in the base frame), and its force loads no leg joint: its
generalized force ``J_a^T F_t`` has only base rows. A cable on a leg link would put a second
force into that leg's joint torques, coupling two contacts in one torque limit, which the
per-contact force limits of the planner (API.md A) cannot state; such a frame is rejected.

Frames: world z up, metres, newtons.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from scenarios.errors import TetherError

__all__ = [
    "BASE_FRAME",
    "Tether",
    "TetherCable",
    "make_tether",
]

#: The frame a tether attaches to when the file names none: the root joint's frame, i.e. the
#: base frame of every robot (Pinocchio names the free flyer's frame ``"root_joint"``).
BASE_FRAME = "root_joint"

#: A cable shorter than this (m) has no direction: the attachment is at the anchor.
MIN_CABLE_LENGTH = 1e-6


class TetherCable(NamedTuple):
    """A tether's cable for one base pose (world frame).

    Attributes:
        attachment_in_world: the attachment point a (3,), m.
        direction_in_world: unit vector d from a toward the anchor (3,): the direction of the
            cable's pull on the robot.
        length: |b - a|, m.
    """

    attachment_in_world: np.ndarray
    direction_in_world: np.ndarray
    length: float


def _vector3(value: Any, what: str) -> np.ndarray:
    try:
        array = np.array(value, dtype=float).reshape(3)
    except (TypeError, ValueError) as e:
        raise TetherError(f"{what} must be 3 numbers, got {value!r}") from e
    if not np.all(np.isfinite(array)):
        raise TetherError(f"{what} must be finite, got {array.tolist()}")
    array = array + 0.0
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class Tether:
    """A cable from ``anchor_in_world`` to a point fixed on the robot's base body.

    Attributes:
        name: the tether's name (unique in its scenario, not a leg name).
        anchor_in_world: the anchor b (3,), world frame, m.
        attachment_in_base: the attachment point p_a (3,) in the base frame, m (the frame's
            placement applied to ``offset_in_frame``).
        max_tension: the largest tension T_max (N, > 0).
        frame: the robot frame the user attached it to (fixed on the base body).
        offset_in_frame: the attachment point in ``frame`` (3,), m.
        max_length: optional longest cable (m): a base pose with ``|b - a| > max_length`` cannot
            be held (the rope is too short); ``None`` for a winch that pays out any length.
    """

    name: str
    anchor_in_world: np.ndarray
    attachment_in_base: np.ndarray
    max_tension: float
    frame: str = BASE_FRAME
    offset_in_frame: np.ndarray = field(default_factory=lambda: np.zeros(3))
    max_length: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise TetherError(f"a tether name must be a non-empty string, got {self.name!r}")
        object.__setattr__(
            self, "anchor_in_world", _vector3(self.anchor_in_world, f"tether {self.name} anchor")
        )
        object.__setattr__(
            self,
            "attachment_in_base",
            _vector3(self.attachment_in_base, f"tether {self.name} attachment"),
        )
        object.__setattr__(
            self, "offset_in_frame", _vector3(self.offset_in_frame, f"tether {self.name} offset")
        )
        tension = _positive(self.max_tension, f"tether {self.name} max_tension (N)")
        object.__setattr__(self, "max_tension", tension)
        if self.max_length is not None:
            length = _positive(self.max_length, f"tether {self.name} max_length (m)")
            object.__setattr__(self, "max_length", length)

    def attachment_in_world(self, base_pose: Any) -> np.ndarray:
        """The attachment point ``a = o + R p_a`` (3,) for a ``robots.BasePose``."""
        rotation = np.asarray(base_pose.rotation, dtype=float)
        return np.asarray(base_pose.position, dtype=float) + rotation @ self.attachment_in_base

    def cable(self, base_pose: Any) -> TetherCable:
        """The cable for a base pose: attachment a, unit direction d = (b - a) / |b - a|, length.

        Raises :class:`scenarios.errors.TetherError` when a is at the anchor (no direction).
        """
        attachment = self.attachment_in_world(base_pose)
        span = self.anchor_in_world - attachment
        length = float(np.linalg.norm(span))
        if not length > MIN_CABLE_LENGTH:
            raise TetherError(
                f"tether {self.name}: the attachment {attachment.round(6).tolist()} is at its "
                "anchor (the cable has no direction)"
            )
        return TetherCable(attachment, span / length, length)

    def too_long(self, length: float) -> bool:
        """Whether a cable of ``length`` (m) exceeds ``max_length``."""
        return self.max_length is not None and length > self.max_length

    def to_dict(self) -> dict[str, Any]:
        """JSON object (``stanceplan scenarios show --json``)."""
        return {
            "name": self.name,
            "anchor": self.anchor_in_world.tolist(),
            "frame": self.frame,
            "offset": self.offset_in_frame.tolist(),
            "attachment_in_base": self.attachment_in_base.tolist(),
            "max_tension": self.max_tension,
            "max_length": self.max_length,
        }


def _positive(value: Any, what: str) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise TetherError(f"{what} must be a number, got {value!r}")
    number = float(value)
    if not (math.isfinite(number) and number > 0.0):
        raise TetherError(f"{what} must be finite and > 0, got {number}")
    return number


def make_tether(
    robot: Any,
    name: str,
    anchor_in_world: Any,
    max_tension: float,
    frame: str | None = None,
    offset_in_frame: Any = (0.0, 0.0, 0.0),
    max_length: float | None = None,
) -> Tether:
    """A :class:`Tether` of ``robot`` (a ``robots.Robot``) attached at ``offset_in_frame`` in
    ``frame`` (default :data:`BASE_FRAME`, the base frame).

    The frame must exist in ``robot.model`` and be fixed on the base body (its parent joint is
    the root free flyer); the attachment in the base frame is the frame's placement applied to
    the offset, ``p_a = R_f offset + p_f``.

    Raises:
        TetherError: unknown frame (the message lists the base-body frames), a frame on a leg
            link, a bad number, or a name that is a leg's.
    """
    import pinocchio as pin

    if name in tuple(robot.leg_names):
        raise TetherError(
            f"tether name {name!r} is a leg of {robot.name}; tethers need names of their own "
            f"(legs: {', '.join(robot.leg_names)})"
        )
    model = robot.model
    frame = BASE_FRAME if frame is None else str(frame)
    root = 1  # joint 0 is the universe, joint 1 the free flyer of every robots.Robot
    on_base = [f.name for f in model.frames if int(f.parentJoint) == root]
    if not model.existFrame(frame):
        raise TetherError(
            f"robot {robot.name} has no frame {frame!r}; frames on its base body: "
            f"{', '.join(on_base)}"
        )
    placement: pin.SE3 = model.frames[model.getFrameId(frame)].placement
    parent = int(model.frames[model.getFrameId(frame)].parentJoint)
    if parent != root:
        raise TetherError(
            f"tether {name}: frame {frame!r} moves with joint {model.names[parent]!r}; a tether "
            f"attaches to the base body (one of: {', '.join(on_base)}) so that its pull loads no "
            "leg joint"
        )
    offset = _vector3(offset_in_frame, f"tether {name} offset")
    attachment = np.asarray(placement.rotation) @ offset + np.asarray(placement.translation)
    return Tether(
        name=name,
        anchor_in_world=anchor_in_world,
        attachment_in_base=attachment,
        max_tension=max_tension,
        frame=frame,
        offset_in_frame=offset,
        max_length=max_length,
    )
