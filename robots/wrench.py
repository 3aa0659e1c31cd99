"""The body wrench the feet must carry: gravity on the whole-body CoM plus an optional payload.

forcedist takes the external wrench (F_O, M_O) about the origin O of the frame the contact
positions are given in (paper Eqs. 1-4; equilibrium ``sum F_i + F_O = 0``,
``sum r_i x F_i + M_O = 0``).  Here O is the base frame origin o_b and the coordinates are the
world's, so contact positions must be given as ``r_i = c_i - o_b`` (world axes):

    F_O = m g + F_payload
    M_O = (c - o_b) x (m g) + M_payload

with m the total mass and c the whole-body centre of mass (Pinocchio ``computeTotalMass`` /
``centerOfMass``), g = (0, 0, -9.81) m/s^2, and the payload wrench already about o_b.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from robots.errors import ConfigurationSizeError
from robots.robot import GRAVITY, BasePose, Robot

__all__ = [
    "BodyWrench",
    "Payload",
    "body_wrench",
    "body_wrench_from_statics",
]


def _vec3(value: Any, name: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as e:
        raise ConfigurationSizeError(f"{name} must be 3 numbers, got {value!r}") from e
    if array.shape != (3,) or not np.all(np.isfinite(array)):
        raise ConfigurationSizeError(f"{name} must be 3 finite numbers, got {value!r}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class Payload:
    """An extra wrench on the body: force (N) and moment about the base origin (N m), world axes."""

    force_in_world: Any = (0.0, 0.0, 0.0)
    moment_about_base_in_world: Any = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "force_in_world", _vec3(self.force_in_world, "payload force"))
        object.__setattr__(
            self,
            "moment_about_base_in_world",
            _vec3(self.moment_about_base_in_world, "payload moment"),
        )

    @classmethod
    def force_at(cls, force_in_world: Any, point_in_world: Any, base_position: Any) -> Payload:
        """A force applied at a point: moment ``(p - o_b) x F`` about the base origin."""
        force = _vec3(force_in_world, "payload force")
        lever = _vec3(point_in_world, "payload point") - _vec3(base_position, "base position")
        return cls(force, np.cross(lever, force))

    @classmethod
    def point_mass(cls, mass: float, point_in_world: Any, base_position: Any) -> Payload:
        """The weight of a point mass (kg) carried at a point: ``F = mass g`` at the point."""
        return cls.force_at(float(mass) * GRAVITY, point_in_world, base_position)


@dataclass(frozen=True, eq=False)
class BodyWrench:
    """External wrench on the body about the base origin, world axes: exactly (F_O, M_O).

    Attributes:
        force_in_world: F_O (N) = m g + payload force.
        moment_about_base_in_world: M_O (N m) = (c - o_b) x m g + payload moment.
        com_in_world: whole-body CoM c (m).
        mass: total mass m (kg).
        base_position_in_world: o_b, the point the moment is taken about.
    """

    force_in_world: np.ndarray
    moment_about_base_in_world: np.ndarray
    com_in_world: np.ndarray
    mass: float
    base_position_in_world: np.ndarray

    @property
    def wrench(self) -> np.ndarray:
        """(F_O, M_O) stacked, (6,)."""
        return np.concatenate([self.force_in_world, self.moment_about_base_in_world])


def _assemble(
    mass: float, com: np.ndarray, base: np.ndarray, payload: Payload | None
) -> BodyWrench:
    force = mass * GRAVITY
    moment = np.cross(com - base, force)
    if payload is not None:
        if not isinstance(payload, Payload):
            raise ConfigurationSizeError(f"payload must be a Payload, got {type(payload).__name__}")
        force = force + payload.force_in_world
        moment = moment + payload.moment_about_base_in_world
    return BodyWrench(
        force, moment, np.array(com, dtype=float), float(mass), np.array(base, dtype=float)
    )


def body_wrench(robot: Robot, q: Any, payload: Payload | None = None) -> BodyWrench:
    """Gravity on the whole-body CoM (+ payload) as (F_O, M_O) about the base origin (world)."""
    q = robot.check_q(q)
    com = np.array(pin.centerOfMass(robot.model, robot.data, q, False))
    return _assemble(robot.mass, com, q[:3].copy(), payload)


def body_wrench_from_statics(
    robot: Robot,
    base_pose: BasePose,
    leg_statics: Mapping[str, Any],
    payload: Payload | None = None,
) -> BodyWrench:
    """The body wrench assembled from per-leg statics (no Pinocchio call).

    ``c = (m_t c_t + sum_legs m_l c_l) / m`` with the trunk (everything not below a leg joint)
    mass and CoM from :func:`robots.torques.trunk_statics` and one
    :class:`robots.torques.LegStatics` per leg.  Equals :func:`body_wrench` for the configuration
    with these leg joints.
    """
    from robots.torques import trunk_statics

    trunk = trunk_statics(robot, base_pose)
    missing = [name for name in robot.leg_names if name not in leg_statics]
    if missing:
        raise ConfigurationSizeError(f"leg_statics is missing legs {missing} of {robot.name}")
    moment = trunk.mass * trunk.com_in_world
    for name in robot.leg_names:
        st = leg_statics[name]
        moment = moment + st.mass * st.com_in_world
    com = moment / robot.mass
    return _assemble(robot.mass, com, np.array(base_pose.position), payload)
