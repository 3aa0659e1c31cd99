"""The free body: base orientation and position that follow the support feet.

A real quadruped on a ramp or on stairs pitches its body with the terrain under its feet and keeps
its centre of mass over the support; the planner does the same for every stance it creates.
Everything here is plain geometry on the feet's contact points (world frame, metres, radians).

**Support frame** of a set of feet with contact points p_i (k >= 3): origin the centroid
``c = mean_i p_i``; z axis the unit normal n of the least-squares plane through the points (the
singular vector of the centred points with the smallest singular value), oriented to the side of
``up`` (``n . up > 0``); x axis the heading ``h`` (the body's current x axis) projected onto the
plane, ``x = (h - (h . n) n) / |...|``; ``y = n x x``. With fewer than three points, or points on a
line, n = up. When the contacts' surfaces oppose each other (|mean_i n_i| < 1/2, e.g. feet pressing
outward on the two walls of a chimney) the plane of the feet is no terrain slope and n is the
start's support normal (the body keeps its start attitude).

**Body orientation** (:meth:`BodyModel.orientation`): the body's z axis is

    n_a = (sin((1 - a) t) e_z + sin(a t) n) / sin t,     cos t = n . e_z,

the spherical interpolation from the world vertical e_z to the support normal n by the alignment
``a`` in [0, 1] (1: parallel to the plane of the feet, 0: level), and its x axis the heading
projected onto the plane normal to n_a. On the 22 degree ramp with a = 1 the body is pitched 22
degrees nose up; on stairs it pitches with the line of the treads under its feet.

**Body position** (:meth:`BodyModel.position`): the start stance fixes, in its own support frame
(c_0, R_0, n_0), the base offset ``d_0 = p_base - c_0``, split as ``d_0 = a_0 + t_0 e_z`` with
``a_0`` in the plane (``a_0 . n_0 = 0``): ``t_0 = (d_0 . n_0) / (n_0 . e_z)``. Then
``h = d_0 . n_0`` is the body's height above the plane of its feet and ``o = R_0^T a_0`` its
in-plane offset from the centroid (e.g. go1's base is 3 cm behind its feet's centroid). For a new
support frame (c, R, n) the base goes to

    p = c + R o + h u,      u = n + k (e_z / (n . e_z) - n),

with ``u . n = 1`` (height h above the plane of the feet in every case) and k = 1 on floors and
ramps (n . e_z >= 0.7: the base directly *above* the point it is above on flat ground, so that
the centre of mass stays over the support instead of sliding downhill by h tan(slope)), k
falling linearly to 0 at n . e_z = 0.3 (walls: the base at height h along the wall's normal).
The search may scale k down (``over_support``) where the legs do not reach: the in-plane shift
``h (e_z / (n . e_z) - n)`` is h tan(slope), 0.22 m for anymal_c (h = 0.54 m) on 22 degrees.
A start settled with a tilted body has no placement worth keeping in its offset (its feet
were projected straight down from a rotated standing pose): there ``o`` is the robot's offset
when it stands level on flat ground (:func:`standing_offset`).

**Nominal footholds** (:meth:`BodyModel.nominal_feet`): the start's foot pattern, carried by a
support frame: ``c + R (R_0^T (p_i0 - c_0))``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from planner.errors import SearchSettingsError

__all__ = [
    "BodyModel",
    "SupportFrame",
    "aligned_axes",
    "rotation_to_quaternion",
    "standing_offset",
    "support_normal",
]

E_Z = np.array([0.0, 0.0, 1.0])


def support_normal(points: Any, up: Any = E_Z) -> np.ndarray:
    """Unit normal of the least-squares plane through ``points`` (k, 3), on the side of ``up``;
    ``up`` (normalised) for fewer than 3 points or points on a line."""
    up = np.asarray(up, dtype=float)
    up = up / np.linalg.norm(up)
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(points) < 3:
        return up.copy()
    centred = points - points.mean(axis=0)
    _, singular, vt = np.linalg.svd(centred)
    if singular[0] <= 1e-12 or singular[1] <= 1e-9 * singular[0]:
        return up.copy()
    n = vt[2] / np.linalg.norm(vt[2])
    return -n if float(n @ up) < 0.0 else n


def aligned_axes(normal: Any, heading: Any, fallback: Any = (0.0, 1.0, 0.0)) -> np.ndarray:
    """Rotation matrix whose z axis is ``normal`` and whose x axis is ``heading`` projected onto
    the plane normal to it (``fallback`` when the heading is along the normal)."""
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    for h in (np.asarray(heading, dtype=float), np.asarray(fallback, dtype=float), E_Z):
        x = h - float(h @ n) * n
        length = float(np.linalg.norm(x))
        if length > 1e-6:
            x = x / length
            break
    else:  # pragma: no cover - E_Z and (0, 1, 0) cannot both be along n
        x = np.array([1.0, 0.0, 0.0])
    # n x x, written out (np.cross costs ~20 us on two 3-vectors; the same products)
    y = np.array([n[1] * x[2] - n[2] * x[1], n[2] * x[0] - n[0] * x[2], n[0] * x[1] - n[1] * x[0]])
    return np.column_stack([x, y, n])


def rotation_to_quaternion(rotation: Any) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix, w >= 0 (Shepperd's method)."""
    R = np.asarray(rotation, dtype=float)
    trace = float(np.trace(R))
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4, (R[1, 0] - R[0, 1]) / s]
    q = np.array(q, dtype=float)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0.0 else q


class SupportFrame(NamedTuple):
    """The support frame of a set of feet (module docstring): centroid c (3,), unit plane normal
    n (3,) and rotation R (3, 3) whose columns are its x, y, z axes in the world."""

    centroid: np.ndarray
    normal: np.ndarray
    rotation: np.ndarray

    @classmethod
    def of(
        cls,
        points: Any,
        heading: Any,
        up: Any = E_Z,
        normals: Any = None,
        opposed_normal: Any = None,
    ) -> SupportFrame:
        """The frame of contact points (k, 3) for a body heading (3,) (its x axis).

        ``normals`` (k, 3), the contacts' surface normals, and ``opposed_normal``: when the
        surfaces oppose each other (|mean of the normals| < 1/2: feet pressing outward on two
        walls, as in a chimney) the plane of the feet says nothing about the terrain's slope and
        the frame's normal is ``opposed_normal`` (the start's) instead.
        """
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        n = support_normal(points, up)
        if normals is not None and opposed_normal is not None:
            mean = np.asarray(normals, dtype=float).reshape(-1, 3).mean(axis=0)
            if float(np.linalg.norm(mean)) < 0.5:
                n = np.asarray(opposed_normal, dtype=float)
                n = n / np.linalg.norm(n)
        return cls(points.mean(axis=0), n, aligned_axes(n, heading))


def _slerp_axis(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    cos = min(1.0, max(-1.0, float(a @ b)))
    angle = math.acos(cos)
    if angle < 1e-9:
        return b.copy()
    v = (math.sin((1.0 - t) * angle) * a + math.sin(t * angle) * b) / math.sin(angle)
    return v / np.linalg.norm(v)


@dataclass(frozen=True)
class BodyModel:
    """How the body sits on its feet, fixed by the start stance (module docstring).

    Attributes:
        legs: the legs, in the robot's order.
        pattern_in_frame: leg -> foot contact point in the start's support frame (m).
        offset_in_plane: ``o``, the base's in-plane offset from the feet's centroid (3,), in the
            support frame (its z component is 0), m.
        height: ``h``, the base's height above the plane of the feet (m).
        alignment: ``a``, how much of the support plane's tilt the body follows, in [0, 1].
        start_normal: the start's support normal n_0, the frame normal of opposed contacts
            (:meth:`SupportFrame.of`).
    """

    legs: tuple[str, ...]
    pattern_in_frame: Mapping[str, np.ndarray]
    offset_in_plane: np.ndarray
    height: float
    alignment: float = 1.0
    start_normal: np.ndarray = field(default_factory=lambda: E_Z.copy())

    @classmethod
    def from_start(
        cls,
        base_position: Any,
        base_rotation: Any,
        feet_in_world: Mapping[str, Any],
        alignment: float = 1.0,
        normals_in_world: Mapping[str, Any] | None = None,
        offset_in_plane: Any = None,
    ) -> BodyModel:
        """The model of a start stance: base position (3,), rotation (3, 3), contact points and
        (optional) their surface normals. ``offset_in_plane``: the in-plane offset o (x, y in the
        support frame, m) to keep instead of the start's own (:func:`standing_offset` for a
        start that was settled with a tilted body, whose own offset is the settling's artefact,
        module docstring)."""
        if not (0.0 <= float(alignment) <= 1.0):
            raise SearchSettingsError(f"body alignment must be in [0, 1], got {alignment}")
        legs = tuple(feet_in_world)
        points = np.array([np.asarray(feet_in_world[leg], dtype=float) for leg in legs])
        R_base = np.asarray(base_rotation, dtype=float)
        normals = None
        if normals_in_world is not None:
            normals = np.array([np.asarray(normals_in_world[leg], dtype=float) for leg in legs])
        frame = SupportFrame.of(points, R_base[:, 0], R_base[:, 2], normals, R_base[:, 2])
        c, n, R = frame
        d = np.asarray(base_position, dtype=float) - c
        height = float(d @ n)
        k = _vertical_share(n)
        u = n + k * (E_Z / float(n @ E_Z) - n) if k > 0.0 else n
        in_plane = d - height * u
        offset = R.T @ in_plane
        if offset_in_plane is not None:
            given = np.asarray(offset_in_plane, dtype=float).reshape(-1)
            if given.size not in (2, 3) or not np.all(np.isfinite(given)):
                raise SearchSettingsError(
                    f"offset_in_plane must be a finite (x, y) offset in m, got {offset_in_plane!r}"
                )
            offset = np.array([given[0], given[1], 0.0])
        offset[2] = 0.0
        pattern = {leg: R.T @ (points[i] - c) for i, leg in enumerate(legs)}
        return cls(legs, pattern, offset, height, float(alignment), n.copy())

    def frame(
        self,
        feet_in_world: Mapping[str, Any] | Sequence[Any],
        heading: Any,
        up: Any,
        normals: Any = None,
    ) -> SupportFrame:
        """:class:`SupportFrame` of contact points (mapping leg -> point, or a (k, 3) array)
        and their surface normals (k, 3) (opposed contacts: the start's normal)."""
        if isinstance(feet_in_world, Mapping):
            points = np.array([np.asarray(p, dtype=float) for p in feet_in_world.values()])
        else:
            points = np.asarray(feet_in_world, dtype=float)
        return SupportFrame.of(points, heading, up, normals, self.start_normal)

    def orientation(self, frame: SupportFrame, heading: Any) -> np.ndarray:
        """Body rotation (3, 3) on a support frame: z axis n_a, x axis the projected heading."""
        n_a = _slerp_axis(E_Z, frame.normal, self.alignment)
        return aligned_axes(n_a, heading)

    def position(self, frame: SupportFrame, over_support: float = 1.0) -> np.ndarray:
        """Base position (3,) on a support frame: ``c + R o + h u``, with k scaled by
        ``over_support`` in [0, 1] (1: the base straight above its flat-ground point, 0: along
        the plane's normal; a tall robot on a ramp reaches with its hind legs only in between)."""
        c, n, R = frame
        k = _vertical_share(n) * float(over_support)
        u = n + k * (E_Z / float(n @ E_Z) - n) if k > 0.0 else n
        return c + R @ self.offset_in_plane + self.height * u

    def base_to_centroid(self, frame: SupportFrame) -> np.ndarray:
        """``p - c`` for the frame's placement (world, m): where the base is relative to the
        centroid of its feet."""
        return self.position(frame) - frame.centroid

    def nominal_feet(self, frame: SupportFrame) -> dict[str, np.ndarray]:
        """leg -> nominal contact point of the start's foot pattern carried by ``frame``."""
        c, _, R = frame
        return {leg: c + R @ p for leg, p in self.pattern_in_frame.items()}


def standing_offset(base_position: Any, base_rotation: Any, contact_points: Any) -> np.ndarray:
    """In-plane offset o (3,) of a robot standing level on flat ground (support frame = base
    frame, m): ``o = (R^T (p - c))_xy``, z component 0, for the base position p, rotation R and
    the feet's contact points (k, 3) with centroid c.

    A start settled with a tilted body (an "auto" start pitched on a ramp: the standing
    configuration rotated, then its feet projected straight down) has its feet displaced along
    the slope by about H sin(pitch) from under the hips (H the standing height), so its own
    offset puts the base that far downhill of the feet's centroid: 0.14 m for anymal_c
    (H = 0.54 m) pitched 15 degrees, where no hind foot can lift. The search carries this
    offset instead (:meth:`BodyModel.from_start`): the base over its feet as on flat ground.
    """
    R = np.asarray(base_rotation, dtype=float).reshape(3, 3)
    points = np.asarray(contact_points, dtype=float).reshape(-1, 3)
    offset = R.T @ (np.asarray(base_position, dtype=float).reshape(3) - points.mean(axis=0))
    offset[2] = 0.0
    return offset


def _vertical_share(n: np.ndarray) -> float:
    """k of the module docstring: 1 for n . e_z >= 0.7, 0 for n . e_z <= 0.3, linear between."""
    nz = float(n @ E_Z)
    return min(1.0, max(0.0, (nz - 0.3) / 0.4))
