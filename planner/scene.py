"""The meshcat scene of a plan: terrain, robot, friction cones, contact forces, animation.

Scene tree (meshcat paths under ``/meshcat``)::

    terrain/<surface>            triangle mesh of each terrain surface (grey, darker = less mu)
    robot/base                   node of the free-flyer joint, animated with the base pose oMi[1]
    robot/<joint>                one node per joint carrying visual geometry, animated with oMi(q)
        visual/<geometry>        each URDF visual geometry object (``robot.visual_model``), static
                                 at its placement in the joint frame, so its world pose is
                                 oMg = oMi[parentJoint] * placement (pin.updateGeometryPlacements);
                                 meshes simplified (below), boxes/spheres/cylinders as primitives
    cones/<leg>_<n>              friction cone of each foothold the plan uses: apex at the contact
                                 point, axis the normal, half-angle atan(mu) (Eq. 12); visible
                                 while the foot stands on it
    forces/<leg>                 contact force arrow of the leg: from the contact point along
                                 F_i, length proportional to |F_i| (the robot's weight m g is
                                 as long as its longest leg at the start), animated
        m<b>                     the arrow in colour bin b of the margin N_i (red: N = 0, green:
                                 N = 1); only the bin of the current margin is visible
    tethers/<leg>                the cable of a tether contact (``kind == "tether"``): from its
        t<b>                     attachment point to its anchor, coloured by 1 - tension / max
                                 tension (bins as the arrows), animated while it holds
    unloaded/<leg>               white disc on the contact of a foot that stands but carries no
                                 load (|F_i| < UNLOADED_FRACTION m g: no arrow, its direction
                                 is undefined), animated

Robot meshes (:mod:`planner.robot_meshes`): each distinct mesh file is loaded once, simplified
to at most ``MESH_FACE_LIMIT`` faces, all the robot's objects together within
``ROBOT_FACE_BUDGET`` faces (~0.3 MB of the page); a catalog robot's simplified parts are cached
per robot and URDF checksum (:mod:`planner.mesh_cache`). When the visual geometry cannot be
loaded (missing file, unsupported format or shape), a warning is logged and the robot is drawn
from its kinematic model instead: ``robot/base/body`` (box between the hips),
``robot/<joint>/link`` + ``joint`` (a capsule to the child joint / foot frame),
``robot/<joint>/foot`` (sphere).
The animation (meshcat.animation) has one key frame per kept state (at most ``max_frames``;
every change of contacts is kept).

Static page: :func:`write_plan_html` records the meshcat commands in-process (the same scene tree
and command encoding meshcat's server uses for ``static_html()``) and writes a single HTML file
with three.js (meshcat's ``main.min.js``) inlined: nothing is loaded from the network.
Live: :func:`serve_plan` starts meshcat's server and returns the visualizer and its URL.
"""

from __future__ import annotations

import base64
import contextlib
import io
import logging
import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin
import umsgpack

with warnings.catch_warnings():  # meshcat's server module imports a deprecated pyzmq ioloop
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
    import meshcat.geometry as mg
    import meshcat.transformations as mtf
    from meshcat.animation import Animation
    from meshcat.commands import SetAnimation
    from meshcat.servers.tree import SceneTree, find_node, walk

from forcedist.errors import StanceplanError
from planner.errors import PlannerError, RobotMeshError, SceneError
from planner.mesh_cache import cached_visual_parts
from planner.output_files import atomic_write_bytes
from planner.plan import Plan
from planner.robot_meshes import (
    MESH_FACE_LIMIT,
    ROBOT_FACE_BUDGET,
    VisualPart,
    robot_visual_parts,
    simplify_mesh,
)
from planner.scene_camera import CameraView, fit_distance, frame_points
from planner.scene_page import frame_readouts, page_html, plan_title

__all__ = [
    "MARGIN_BINS",
    "MESH_FACE_LIMIT",
    "ROBOT_FACE_BUDGET",
    "UNLOADED_FRACTION",
    "PlanScene",
    "RobotMeshError",
    "SceneFile",
    "ServedPlan",
    "StaticWindow",
    "VisualPart",
    "draw_plan",
    "margin_color",
    "robot_visual_parts",
    "serve_plan",
    "simplify_mesh",
    "static_html",
    "stop_server",
    "write_plan_html",
]

logger = logging.getLogger(__name__)

MARGIN_BINS = 6
_FPS = 20  # animation key frames per second (the page script sets the pace)
UNLOADED_FRACTION = 1e-3  # a contact force below this fraction of the weight: "unloaded"
_VIEWER_JS = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
_COMMANDS = ("set_transform", "set_object", "delete", "set_property", "set_animation")


@dataclass(frozen=True)
class SceneFile:
    """A written ``plan.html``: path, size (bytes) and number of animation frames."""

    path: Path
    size_bytes: int
    frames: int


@dataclass(frozen=True)
class PlanScene:
    """What :func:`draw_plan` drew: object paths and the animated state indices.

    ``robot_drawing`` is ``"meshes"`` (the URDF visual geometry) or ``"capsules"`` (the
    fallback from the kinematic model); ``robot_mesh_faces`` the triangles of the robot's
    meshes in the scene (0 for capsules); ``camera`` the default view; ``weight`` m g (N) of
    the robot, drawn as an arrow of ``weight_length`` (m: the distance from the base to its
    farthest contact at the start, to 1 cm); ``unloaded_below`` (N) the force under which a
    contact is drawn unloaded.
    """

    robot_paths: tuple[str, ...]
    terrain_paths: tuple[str, ...]
    cone_paths: tuple[str, ...]
    force_paths: tuple[str, ...]
    frame_states: tuple[int, ...]
    robot_drawing: str = "capsules"
    robot_mesh_faces: int = 0
    camera: CameraView | None = None
    weight: float = 0.0
    weight_length: float = 0.0
    unloaded_below: float = 0.0


class StaticWindow:
    """An in-process stand-in for meshcat's ``ViewerWindow`` that records the scene.

    It keeps the scene tree exactly as meshcat's ZMQ server does (``meshcat.servers.tree``) and
    :meth:`get_scene` returns the same self-contained HTML as ``Visualizer.static_html()``, without
    starting a server process or opening a port.
    """

    def __init__(self) -> None:
        self.tree = SceneTree()
        self.server_proc = None
        self.web_url = None

    def send(self, command) -> None:
        data = command.lower()
        cmd = data["type"]
        if cmd not in _COMMANDS:
            raise SceneError(f"unsupported meshcat command {cmd!r}")
        path = [p for p in data["path"].split("/") if p]
        # single-precision floats (meshcat's own arrays are float32 already): the animation's
        # key values take 5 bytes instead of 9; 1e-7 relative is far below a pixel
        packed = umsgpack.packb(data, force_float_precision="single")
        node = find_node(self.tree, path)
        if cmd == "set_transform":
            node.transform = packed
        elif cmd == "set_object":
            node.object = packed
            node.properties = []
        elif cmd == "set_property":
            node.properties.append(packed)
        elif cmd == "set_animation":
            node.animation = packed
        elif cmd == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree = SceneTree()

    def get_scene(self) -> str:
        return static_html(self.command_blobs())

    def command_blobs(self) -> list[bytes]:
        """The recorded commands (msgpack) in replay order: per node, object, properties,
        transform, animation, nodes in the order they were created."""
        commands = []
        for node in walk(self.tree):
            blobs = []
            if node.object is not None:
                blobs.append(node.object)
            blobs.extend(node.properties)
            if node.transform is not None:
                blobs.append(node.transform)
            if node.animation is not None:
                blobs.append(node.animation)
            commands.extend(blobs)
        return commands


def static_html(command_blobs: Iterable[bytes]) -> str:
    """A self-contained meshcat page replaying msgpack ``command_blobs`` (three.js inlined).

    The commands are applied in order, synchronously (each decoded from base64 and passed to
    ``viewer.handle_command_bytearray``), so objects exist before their properties and animation.
    """
    try:
        viewer_js = _VIEWER_JS.read_text(encoding="utf-8")
    except OSError as e:
        raise SceneError(f"meshcat viewer script not found at {_VIEWER_JS}: {e}") from e
    encoded = ",\n".join(f'"{base64.b64encode(b).decode("ascii")}"' for b in command_blobs)
    return f"""<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>stanceplan plan</title>
<style>body {{ margin: 0; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{viewer_js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var stanceplanCommands = [
{encoded}
];
for (const text of stanceplanCommands) {{
  const bytes = Uint8Array.from(atob(text), c => c.charCodeAt(0));
  viewer.handle_command_bytearray(bytes);
}}
window.stanceplanReady = true;
</script>
</body>
</html>
"""


def margin_color(margin: float) -> int:
    """RGB colour (0xRRGGBB) of a margin N in [0, 1]: red (0) -> yellow (0.5) -> green (1)."""
    t = min(max(float(margin), 0.0), 1.0)
    red = 1.0 if t < 0.5 else 2.0 * (1.0 - t)
    green = 2.0 * t if t < 0.5 else 1.0
    return (round(220 * red) << 16) | (round(200 * green) << 8) | 40


def _margin_bin(margin: float) -> int:
    return min(MARGIN_BINS - 1, max(0, int(float(margin) * MARGIN_BINS)))


def _rotation_y_to(direction: np.ndarray) -> np.ndarray:
    """A rotation matrix taking +y (meshcat cylinders' axis) to the unit ``direction``."""
    d = np.asarray(direction, dtype=float)
    length = float(np.linalg.norm(d))
    if not math.isfinite(length) or length <= 1e-12:
        raise SceneError(f"cannot point a scene object along {d.tolist()} (zero or not finite)")
    d = d / length
    y = np.array([0.0, 1.0, 0.0])
    axis = np.cross(y, d)
    s, c = float(np.linalg.norm(axis)), float(np.dot(y, d))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    return pin.AngleAxis(math.atan2(s, c), axis / s).matrix()


def _homogeneous(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = translation
    return T


def _leg_joints(model: pin.Model, foot_frames: Sequence[str]) -> dict[str, list[int]]:
    """For each foot frame, its chain of joint ids below the free flyer (hip first)."""
    chains: dict[str, list[int]] = {}
    for frame in foot_frames:
        if not model.existFrame(frame):
            raise SceneError(f"robot model has no frame {frame!r}")
        j = int(model.frames[model.getFrameId(frame)].parentJoint)
        chain = []
        while j > 1:
            chain.append(j)
            j = int(model.parents[j])
        chains[frame] = chain[::-1]
    return chains


def _segment(vis, start: np.ndarray, end: np.ndarray, radius: float, color: int) -> None:
    """A cylinder from ``start`` to ``end`` (in the node frame) and a sphere at ``end``."""
    vector = np.asarray(end, dtype=float) - np.asarray(start, dtype=float)
    length = float(np.linalg.norm(vector))
    material = mg.MeshLambertMaterial(color=color)
    if length > 1e-6:
        vis["link"].set_object(mg.Cylinder(length, radius), material)
        vis["link"].set_transform(_homogeneous(_rotation_y_to(vector), start + vector / 2))
    vis["joint"].set_object(mg.Sphere(radius * 1.15), material)


def _arrow_geometry(vis, color: int, radius: float) -> None:
    """A unit-length arrow along +y from the node origin: shaft (``radius``) then head."""
    material = mg.MeshLambertMaterial(color=color)
    vis["shaft"].set_object(mg.Cylinder(0.8, radius), material)
    vis["shaft"].set_transform(mtf.translation_matrix([0.0, 0.4, 0.0]))
    vis["head"].set_object(mg.Cylinder(0.2, radiusTop=0.0, radiusBottom=2.2 * radius), material)
    vis["head"].set_transform(mtf.translation_matrix([0.0, 0.9, 0.0]))


def _select_frames(plan: Plan, max_frames: int) -> list[int]:
    n = len(plan.states)
    if n <= max_frames:
        return list(range(n))
    stride = math.ceil(n / max(max_frames // 2, 1))
    keep = []
    for i, s in enumerate(plan.states):
        change = i > 0 and (
            s.legs != plan.states[i - 1].legs or s.phase != plan.states[i - 1].phase
        )
        nxt = i + 1 < n and plan.states[i + 1].legs != s.legs
        if i % stride == 0 or change or nxt or i == n - 1:
            keep.append(i)
    return keep


_Y_TO_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])  # Rx(+90 deg)


def _meshcat_part(part: VisualPart):
    """(meshcat geometry, transform of the geometry in the part's frame) of a visual part."""
    if part.shape == "mesh":
        return mg.TriangularMeshGeometry(part.vertices, part.faces), np.eye(4)
    if part.shape == "box":
        return mg.Box(list(part.dims)), np.eye(4)
    if part.shape == "sphere":
        return mg.Sphere(part.dims[0]), np.eye(4)
    if part.shape == "ellipsoid":
        return mg.Ellipsoid(list(part.dims)), np.eye(4)
    if part.shape == "cylinder":  # coal's cylinder axis is z, meshcat's (three.js) is y
        return mg.Cylinder(part.dims[0], part.dims[1]), _Y_TO_Z
    raise RobotMeshError(f"{part.name}: unknown part shape {part.shape!r}")


def _joint_node(model: pin.Model, j: int) -> str:
    """The scene node of joint ``j``: ``robot/base`` for the free flyer (joint 1)."""
    if j == 0:
        return "robot/universe"
    return "robot/base" if j == 1 else f"robot/{_clean(model.names[j])}"


def _draw_robot_meshes(vis, model: pin.Model, parts: Sequence[VisualPart]):
    """Each part under its parent joint's node: ``robot/<joint>/visual/<part>``.

    Returns (animated joint nodes ``[(path, joint id)]``, robot node paths). The joint nodes
    get ``oMi`` per frame, the parts their static ``placement_in_joint`` below it, so the
    world pose of a part is ``oMi[parent_joint] * placement`` (``pin.updateGeometryPlacements``).
    """
    joints = sorted({1} | {p.parent_joint for p in parts})
    joint_nodes = [(_joint_node(model, j), j) for j in joints if j > 0]
    robot_paths = [path for path, _ in joint_nodes]
    for part in parts:
        geometry, local = _meshcat_part(part)
        transparent = part.opacity < 1.0
        material = mg.MeshLambertMaterial(
            color=part.color, opacity=part.opacity, transparent=transparent
        )
        path = f"{_joint_node(model, part.parent_joint)}/visual/{_clean(part.name)}"
        vis[path].set_object(geometry, material)
        vis[path].set_transform(part.placement_in_joint @ local)
        robot_paths.append(path)
    return joint_nodes, robot_paths


def _part_corners(parts: Sequence[VisualPart]) -> list[tuple[int, np.ndarray]]:
    """Per mesh part: (parent joint, the 8 corners (8, 3) of its vertices' bounding box in the
    joint frame), so the camera frames the robot's outline, not only its joints."""
    out = []
    for part in parts:
        if part.shape != "mesh" or not len(part.vertices):
            continue
        lo, hi = part.vertices.min(axis=0), part.vertices.max(axis=0)
        box = np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]]
                        for i in (0, 1) for j in (0, 1) for k in (0, 1)])  # fmt: skip
        T = part.placement_in_joint
        out.append((part.parent_joint, box @ T[:3, :3].T + T[:3, 3]))
    return out


def _transform(placement: pin.SE3, points: np.ndarray) -> np.ndarray:
    """``points`` (n, 3) of a joint frame in the world: R p + t."""
    return points @ np.asarray(placement.rotation).T + np.asarray(placement.translation)


def _catalog_parts(plan: Plan, model: pin.Model) -> tuple[VisualPart, ...]:
    """The visual parts of the plan's catalog robot (:mod:`planner.mesh_cache`), if its joints
    are ``model``'s (same names in the same order)."""
    from robots import load_robot

    try:
        robot = load_robot(plan.robot)
        if list(robot.model.names) != list(model.names):
            raise RobotMeshError(
                f"the catalog robot {plan.robot!r} has other joints than the model drawn"
            )
        return cached_visual_parts(robot).parts
    except StanceplanError as e:
        if isinstance(e, RobotMeshError):
            raise
        raise RobotMeshError(f"no visual model for {plan.robot!r}: {e}") from e


def _body_box(model: pin.Model, data: pin.Data, chains: dict[str, list[int]]):
    """Size (3,) and centre (3,) in the base frame of a box spanning the hips (oMi computed)."""
    base_inv = data.oMi[1].inverse()
    hips = np.array([(base_inv * data.oMi[ch[0]]).translation for ch in chains.values() if ch])
    if not hips.size:
        return np.array([0.3, 0.2, 0.08]), np.zeros(3)
    size = np.maximum(hips.max(axis=0) - hips.min(axis=0), 0.04)
    size = size + np.array([0.06, 0.06, 0.0])
    size[2] = max(0.06, 0.35 * min(size[0], size[1]))
    return size, (hips.max(axis=0) + hips.min(axis=0)) / 2


def _draw_robot_capsules(vis, plan, model, chains, leg_of_frame, size, centre, link_radius):
    """The fallback robot from the kinematic model: base box, a capsule per link, foot spheres.

    Nodes ``robot/base/body``, ``robot/<joint>/link`` and ``/joint``, ``robot/<joint>/foot``.
    Returns (animated joint nodes ``[(path, joint id)]``, robot node paths).
    """
    vis["robot/base/body"].set_object(mg.Box(size.tolist()), mg.MeshLambertMaterial(color=0x3A6EA5))
    vis["robot/base/body"].set_transform(mtf.translation_matrix(centre))
    robot_paths = ["robot/base"]
    joint_nodes: list[tuple[str, int]] = [("robot/base", 1)]
    for frame, chain in chains.items():
        for a, j in enumerate(chain):
            path = f"robot/{_clean(model.names[j])}"
            if a + 1 < len(chain):
                end = np.array(model.jointPlacements[chain[a + 1]].translation)
                radius = link_radius
            else:
                end = np.array(model.frames[model.getFrameId(frame)].placement.translation)
                radius = 0.8 * link_radius
            _segment(vis[path], np.zeros(3), end, radius, 0x2E2E38 if a else 0x4A4A58)
            joint_nodes.append((path, j))
            robot_paths.append(path)
        leg = leg_of_frame[frame]
        foot_r = max(plan.foot_radius.get(leg, 0.02), 0.01)
        fpath = f"robot/{_clean(model.names[chain[-1]])}/foot" if chain else f"robot/foot_{leg}"
        foot_T = np.array(model.frames[model.getFrameId(frame)].placement.homogeneous)
        vis[fpath].set_object(mg.Sphere(foot_r), mg.MeshLambertMaterial(color=0xD08020))
        vis[fpath].set_transform(foot_T)
    return joint_nodes, robot_paths


def draw_plan(
    vis: meshcat.Visualizer,
    plan: Plan,
    model: pin.Model,
    terrain_meshes: Sequence[tuple[str, np.ndarray, np.ndarray]] = (),
    terrain_mu: Sequence[float] | None = None,
    max_frames: int = 240,
    fps: int = 20,
    play: bool = True,
    visual_model: pin.GeometryModel | None = None,
    meshes: bool = True,
) -> PlanScene:
    """Draw ``plan`` over the terrain in ``vis`` and set its animation.

    Args:
        vis: a meshcat visualizer (live, or on a :class:`StaticWindow`).
        plan: the plan.
        model: the robot's Pinocchio model (free-flyer root).
        terrain_meshes: ``(name, vertices (V, 3), faces (F, 3))`` per surface, world frame.
        terrain_mu: friction coefficient per surface (shade: darker = more slippery).
        max_frames: most animation key frames (states are subsampled, contact changes kept).
        fps: key frames per second.
        play: start the animation on load.
        visual_model: the robot's visual geometry (built on ``model``); default: the visual
            model of the catalog robot ``plan.robot`` when its joints are ``model``'s.
        meshes: draw the visual meshes (simplified, :func:`robot_visual_parts`); when False,
            or when they cannot be loaded (logged warning), the robot is drawn as capsules.
    """
    if not plan.states:
        raise SceneError("the plan has no states to draw")
    data = model.createData()
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    # terrain
    terrain_paths = []
    for i, (name, vertices, faces) in enumerate(terrain_meshes):
        mu = None if terrain_mu is None else float(terrain_mu[i])
        shade = 0.55 if mu is None else 0.35 + 0.4 * min(mu, 1.0)
        grey = round(255 * shade)
        color = (grey << 16) | (grey << 8) | min(255, grey + 12)
        path = f"terrain/{_clean(name)}"
        vis[path].set_object(
            mg.TriangularMeshGeometry(np.asarray(vertices), np.asarray(faces)),
            mg.MeshLambertMaterial(color=color),
        )
        terrain_paths.append(path)
    # robot: its visual meshes (simplified), or capsules from the kinematic model
    frames = sorted(
        {c.frame: c.leg for s in plan.states for c in s.contacts if not _is_tether(c)}.items(),
        key=lambda kv: kv[1],
    )
    chains = _leg_joints(model, [f for f, _ in frames])
    q0 = plan.states[0].q
    pin.framesForwardKinematics(model, data, q0)
    size, centre = _body_box(model, data, chains)
    link_radius = max(0.012, 0.08 * float(np.min(size[:2])))
    drawing, mesh_faces = "capsules", 0
    joint_nodes: list[tuple[str, int]] = []
    robot_paths: list[str] = []
    hull_points: list[tuple[int, np.ndarray]] = []  # (joint, corners (8, 3) in its frame)
    if meshes:
        try:
            if visual_model is not None:
                parts = robot_visual_parts(visual_model, model)
            else:
                parts = _catalog_parts(plan, model)
        except RobotMeshError as e:
            logger.warning("%s: drawing the robot as capsules: %s", plan.robot, e)
        else:
            joint_nodes, robot_paths = _draw_robot_meshes(vis, model, parts)
            hull_points = _part_corners(parts)
            drawing = "meshes"
            mesh_faces = sum(len(p.faces) for p in parts)
    if drawing == "capsules":
        joint_nodes, robot_paths = _draw_robot_capsules(
            vis, plan, model, chains, dict(frames), size, centre, link_radius
        )
    # friction cones, one per distinct foothold
    footholds: dict[tuple, tuple[str, str]] = {}
    cone_height = 0.08
    for s in plan.states:
        for c in s.contacts:
            key = _foothold_key(c)
            if key in footholds or _is_tether(c):
                continue
            path = f"cones/{c.leg}_{len([k for k in footholds if k[0] == c.leg])}"
            footholds[key] = (path, c.leg)
            radius = cone_height * max(c.mu, 0.02)
            vis[path].set_object(
                mg.Cylinder(cone_height, radiusTop=radius, radiusBottom=0.0),
                mg.MeshLambertMaterial(color=0x40A0FF, opacity=0.35, transparent=True),
            )
            R = _rotation_y_to(c.normal)
            vis[path].set_transform(_homogeneous(R, c.position + c.normal * cone_height / 2))
    # force arrows per leg, one coloured child per margin bin; a disc marks an unloaded foot
    legs = sorted({c.leg for s in plan.states for c in s.contacts})
    weight = float(pin.computeTotalMass(model)) * 9.81
    first = plan.states[0]
    reach = max(
        (float(np.linalg.norm(c.position - first.base_position)) for c in first.contacts),
        default=0.3,
    )
    weight_length = round(max(reach, 0.05), 2)  # the robot's weight: an arrow as long as a leg
    force_scale = weight_length / max(weight, 1e-9)
    unloaded_below = UNLOADED_FRACTION * weight
    disc_radius = 2.0 * max(max(plan.foot_radius.values(), default=0.02), 0.01)
    for leg in legs:
        for b in range(MARGIN_BINS):
            color = margin_color((b + 0.5) / MARGIN_BINS)
            _arrow_geometry(vis[f"forces/{leg}/m{b}"], color, 0.6 * link_radius)
        vis[f"unloaded/{leg}"].set_object(
            mg.Cylinder(0.15 * disc_radius, disc_radius),
            mg.MeshLambertMaterial(color=0xF4F4F4, opacity=0.85, transparent=True),
        )
    tethers = sorted({c.leg for s in plan.states for c in s.contacts if _is_tether(c)})
    for leg in tethers:
        for b in range(MARGIN_BINS):  # coloured by 1 - tension / max tension: red at the limit
            material = mg.MeshLambertMaterial(color=margin_color((b + 0.5) / MARGIN_BINS))
            vis[f"tethers/{leg}/t{b}"].set_object(mg.Cylinder(1.0, 0.25 * link_radius), material)
            vis[f"tethers/{leg}/t{b}"].set_transform(mtf.translation_matrix([0.0, 0.5, 0.0]))
    # animation
    keep = _select_frames(plan, max_frames)
    anim = Animation(default_framerate=fps)
    cone_visible: dict[str, bool | None] = {p: None for p, _ in footholds.values()}
    shown: dict[str, bool | None] = {
        f"forces/{leg}/m{b}": None for leg in legs for b in range(MARGIN_BINS)
    }
    shown.update({f"unloaded/{leg}": None for leg in legs})
    shown.update({f"tethers/{leg}/t{b}": None for leg in tethers for b in range(MARGIN_BINS)})

    def show(fr, path: str, visible: bool) -> None:
        if shown[path] != visible:
            fr[path].set_property("visible", "boolean", visible)
            shown[path] = visible

    foot_ids = [model.getFrameId(f) for f, _ in frames]
    last_arrow: dict[str, _Arrow] = {}
    framed: list[np.ndarray] = []  # per kept state: the robot's points for the camera
    for frame_index, state_index in enumerate(keep):
        state = plan.states[state_index]
        pin.framesForwardKinematics(model, data, state.q)
        framed.append(
            np.vstack(
                [
                    np.array([data.oMi[j].translation for j in range(1, model.njoints)]),
                    np.array([data.oMf[f].translation for f in foot_ids]).reshape(-1, 3),
                    np.array([c.position for c in state.contacts]).reshape(-1, 3),
                    *[_transform(data.oMi[j], corners) for j, corners in hull_points],
                    np.array(  # arrow tips
                        [c.position + force_scale * np.asarray(f) for c, f in
                         zip(state.contacts, state.forces, strict=True)]
                    ).reshape(-1, 3),
                ]
            )
        )  # fmt: skip
        with anim.at_frame(vis, frame_index) as fr:
            for path, j in joint_nodes:
                fr[path].set_transform(np.array(data.oMi[j].homogeneous))
            in_contact = {
                footholds[_foothold_key(c)][0] for c in state.contacts if not _is_tether(c)
            }
            for path in cone_visible:
                visible = path in in_contact
                if cone_visible[path] != visible:
                    fr[path].set_property("visible", "boolean", visible)
                    cone_visible[path] = visible
            for leg, arrow in _arrows(state, legs, force_scale, unloaded_below).items():
                # keys only while the arrow / disc shows, and on the first frame it hides the
                # last shown pose again, so it never slides while visible
                was = last_arrow.get(leg)
                if arrow.margin_bin >= 0 or frame_index == 0:
                    fr[f"forces/{leg}"].set_transform(arrow.transform)
                    fr[f"forces/{leg}"].set_property("scale", "vector3", arrow.scale)
                elif was is not None and was.margin_bin >= 0:
                    fr[f"forces/{leg}"].set_transform(was.transform)
                    fr[f"forces/{leg}"].set_property("scale", "vector3", was.scale)
                for b in range(MARGIN_BINS):
                    show(fr, f"forces/{leg}/m{b}", b == arrow.margin_bin)
                if arrow.unloaded_disc is not None:
                    fr[f"unloaded/{leg}"].set_transform(arrow.unloaded_disc)
                elif was is not None and was.unloaded_disc is not None:
                    fr[f"unloaded/{leg}"].set_transform(was.unloaded_disc)
                show(fr, f"unloaded/{leg}", arrow.unloaded_disc is not None)
                last_arrow[leg] = arrow
            for leg, (T, scale, b) in _cables(state, tethers).items():
                if b >= 0:
                    fr[f"tethers/{leg}"].set_transform(T)
                    fr[f"tethers/{leg}"].set_property("scale", "vector3", scale)
                for k in range(MARGIN_BINS):
                    show(fr, f"tethers/{leg}/t{k}", k == b)
    # the first frame as the static pose (shown before / without the animation)
    pin.framesForwardKinematics(model, data, q0)
    for path, j in joint_nodes:
        vis[path].set_transform(np.array(data.oMi[j].homogeneous))
    first = plan.states[0]
    for leg, arrow in _arrows(first, legs, force_scale, unloaded_below).items():
        vis[f"forces/{leg}"].set_transform(arrow.transform @ np.diag([*arrow.scale, 1.0]))
        for b in range(MARGIN_BINS):
            vis[f"forces/{leg}/m{b}"].set_property("visible", b == arrow.margin_bin)
        if arrow.unloaded_disc is not None:
            vis[f"unloaded/{leg}"].set_transform(arrow.unloaded_disc)
        vis[f"unloaded/{leg}"].set_property("visible", arrow.unloaded_disc is not None)
    for leg, (T, scale, b) in _cables(first, tethers).items():
        if b >= 0:
            vis[f"tethers/{leg}"].set_transform(T @ np.diag([*scale, 1.0]))
        for k in range(MARGIN_BINS):
            vis[f"tethers/{leg}/t{k}"].set_property("visible", k == b)
    standing = {footholds[_foothold_key(c)][0] for c in first.contacts if not _is_tether(c)}
    for path in cone_visible:
        vis[path].set_property("visible", path in standing)
    camera = _set_camera(vis, plan, framed, terrain_meshes)
    vis.window.send(_AnimationLast(anim, play=play, repetitions=1))
    return PlanScene(
        robot_paths=tuple(robot_paths),
        terrain_paths=tuple(terrain_paths),
        cone_paths=tuple(p for p, _ in footholds.values()),
        force_paths=tuple(f"forces/{leg}" for leg in legs),
        frame_states=tuple(keep),
        robot_drawing=drawing,
        robot_mesh_faces=mesh_faces,
        camera=camera,
        weight=weight,
        weight_length=weight_length,
        unloaded_below=unloaded_below,
    )


class _AnimationLast(SetAnimation):
    """meshcat's ``set_animation`` stored on the node ``/stanceplan-animation`` instead of the root.

    A server (live or :class:`StaticWindow`) replays its tree in walk order, each node's object,
    properties, transform, then animation. meshcat stores the animation on the root, so a browser
    that connects gets the animation *first*: it starts playing while the objects and their static
    properties still arrive, and a static ``visible`` that arrives after a short clip has ended
    wins over the clip's last key (three.js re-applies a track only when its value changes) --
    in a live ``view`` the first lifted foot's cone stayed visible with no foot on it. The
    viewer ignores the command's path, so storing it on a node created after every other one
    replays it last.
    """

    def lower(self):
        data = super().lower()
        data["path"] = "/stanceplan-animation"
        return data


def _is_tether(contact) -> bool:
    """A tether contact (issue 14: ``kind == "tether"``, with ``anchor`` and ``max_tension``)."""
    return getattr(contact, "kind", "foot") == "tether"


def _cables(state, tethers: Sequence[str]) -> dict:
    """Per tether: (transform, scale, tension bin) of its cable in ``state``.

    The cable runs from the attachment point p (the contact's position) to the anchor a: the
    node sits at p with +y along a - p and scale (1, |a - p|, 1); its colour bin is that of
    1 - |F| / max_tension (green: slack, red: at the limit); bin -1 (hidden) when the tether is
    not a contact of the state or has no anchor.
    """
    by_leg = {c.leg: (c, f) for c, f in zip(state.contacts, state.forces, strict=True)}
    out = {}
    for leg in tethers:
        contact, force = by_leg.get(leg, (None, None))
        anchor = None if contact is None else getattr(contact, "anchor", None)
        if anchor is None:
            out[leg] = (np.eye(4), [1e-4, 1e-4, 1e-4], -1)
            continue
        cable = np.asarray(anchor, dtype=float) - contact.position
        length = float(np.linalg.norm(cable))
        if length < 1e-9:
            out[leg] = (np.eye(4), [1e-4, 1e-4, 1e-4], -1)
            continue
        limit = float(getattr(contact, "max_tension", 0.0) or 0.0)
        ratio = float(np.linalg.norm(force)) / limit if limit > 0 else 0.0
        T = _homogeneous(_rotation_y_to(cable), contact.position)
        out[leg] = (T, [1.0, length, 1.0], _margin_bin(1.0 - min(ratio, 1.0)))
    return out


def _foothold_key(contact) -> tuple:
    """A contact's foothold identity: its leg and its position rounded to 1 um."""
    return (contact.leg, *np.round(contact.position, 6).tolist())


def _arrows(state, legs: Sequence[str], force_scale: float, unloaded_below: float) -> dict:
    """Per leg: :class:`_Arrow` (arrow transform and scale, margin bin, unloaded marker).

    The arrow starts at the contact point and points along F_i (the force of the ground on the
    robot), its length ``|F_i| * force_scale``. A swinging leg's arrow is shrunk to nothing and
    hidden (bin -1). A foot in contact with ``|F_i| < unloaded_below`` (N) carries no load: its
    direction is undefined (F_i may be exactly 0), so no arrow is drawn and its unloaded marker
    (a disc on the contact) is shown instead.
    """
    by_leg = {c.leg: i for i, c in enumerate(state.contacts)}
    out = {}
    for leg in legs:
        i = by_leg.get(leg)
        if i is None:
            out[leg] = _Arrow(np.eye(4), [1e-4, 1e-4, 1e-4], -1, None)
            continue
        contact = state.contacts[i]
        f = np.asarray(state.forces[i], dtype=float)
        magnitude = float(np.linalg.norm(f))
        disc = _homogeneous(_rotation_y_to(contact.normal), contact.position)
        if not magnitude >= unloaded_below:  # a slack tether gets no disc
            disc = None if _is_tether(contact) else disc
            out[leg] = _Arrow(_homogeneous(np.eye(3), contact.position), [1e-4] * 3, -1, disc)
            continue
        length = max(magnitude * force_scale, 1e-4)
        T = _homogeneous(_rotation_y_to(f), contact.position)
        out[leg] = _Arrow(T, [1.0, length, 1.0], _margin_bin(state.margins[i]), None)
    return out


class _Arrow(NamedTuple):
    """A leg's force drawing in one state: arrow node transform and scale, visible margin bin
    (-1: none), and the transform of the unloaded-foot disc (``None``: hidden)."""

    transform: np.ndarray
    scale: list
    margin_bin: int
    unloaded_disc: np.ndarray | None


def _set_camera(vis, plan: Plan, framed, terrain_meshes) -> CameraView:
    """The default camera (:func:`planner.scene_camera.frame_points`) in meshcat's scene.

    meshcat's orbit controls always look at the origin of the three.js world (their target,
    ``(0, 0, 0)`` in the camera rig ``/Cameras/default/rotated``, is passed to three.js'
    world-space ``lookAt``), so the rig stays at the origin and the whole scene ``/meshcat`` is
    moved by ``-t`` to put the view's target t there. The camera is then at ``D d``, given in
    the rig's y-up frame as ``(x, z, -y)``. The page script refits D (and pans) for the
    window and moves the camera along ``targets`` when it follows the robot.
    """
    start, goal = plan.states[0].base_position, plan.goal_position
    view = frame_points(framed, terrain_meshes, heading=(goal - start)[:2], motion=goal - start)
    origin, distance = view.targets[0], view.distance
    if view.following:  # a live view cannot follow: it frames the whole plan
        everything = np.vstack(framed)
        origin = (everything.min(axis=0) + everything.max(axis=0)) / 2
        distance = fit_distance(everything - origin, view.direction, view.fov_deg, view.aspect,
                                view.margin)  # fmt: skip
    view = view._replace(origin=origin)
    vis["/meshcat"].set_transform(mtf.translation_matrix(-origin))
    vis["/Cameras/default"].set_transform(np.eye(4))
    offset = distance * view.direction
    camera = vis["/Cameras/default/rotated/<object>"]
    camera.set_property("position", [float(offset[0]), float(offset[2]), float(-offset[1])])
    camera.set_property("fov", float(view.fov_deg))
    return view


def _clean(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in str(name)) or "unnamed"


def _scenario_terrain(plan: Plan):
    """Terrain meshes and mu of the plan's scenario (loaded by name or path)."""
    from scenarios import load_scenario

    scenario = load_scenario(plan.scenario)
    meshes = scenario.terrain.meshes()
    mu = [float(s.mu) for s in scenario.terrain.surfaces]
    return meshes, mu


def _model_of(plan: Plan) -> pin.Model:
    from robots import load_robot

    return load_robot(plan.robot).model


def write_plan_html(
    plan: Plan,
    path: str | Path,
    model: pin.Model | None = None,
    terrain_meshes: Sequence[tuple[str, np.ndarray, np.ndarray]] | None = None,
    terrain_mu: Sequence[float] | None = None,
    max_frames: int = 240,
    visual_model: pin.GeometryModel | None = None,
    meshes: bool = True,
) -> SceneFile:
    """Write the self-contained ``plan.html`` of ``plan`` (module docstring) and return it.

    ``model`` defaults to ``robots.load_robot(plan.robot).model``, the terrain to the plan's
    scenario terrain (``scenarios.load_scenario(plan.scenario)``); ``visual_model`` and
    ``meshes`` as in :func:`draw_plan`.
    """
    if model is None:
        model = _model_of(plan)
    if terrain_meshes is None:
        terrain_meshes, terrain_mu = _scenario_terrain(plan)
    window = StaticWindow()
    vis = meshcat.Visualizer(window=window)
    scene = draw_plan(
        vis,
        plan,
        model,
        terrain_meshes,
        terrain_mu,
        max_frames=max_frames,
        fps=_FPS,
        play=False,  # the page script plays it once the page has loaded
        visual_model=visual_model,
        meshes=meshes,
    )
    info = {
        "title": plan_title(plan),
        "fps": _FPS,
        "autoplay": True,
        "frames": frame_readouts(plan, scene.frame_states, scene.unloaded_below),
        "camera": _camera_info(scene.camera),
        "legend": {
            "bins": [f"#{margin_color((b + 0.5) / MARGIN_BINS):06x}" for b in range(MARGIN_BINS)],
            "force_scale": f"length {scene.weight_length:.2f} m = the robot's weight "
            f"({scene.weight:.1f} N)",
            "tethers": any(
                getattr(c, "kind", "foot") == "tether" for s in plan.states for c in s.contacts
            ),
        },
    }
    try:
        viewer_js = _VIEWER_JS.read_text(encoding="utf-8")
    except OSError as e:
        raise SceneError(f"meshcat viewer script not found at {_VIEWER_JS}: {e}") from e
    encoded = [base64.b64encode(b).decode("ascii") for b in window.command_blobs()]
    data = page_html(viewer_js, encoded, info).encode("utf-8")
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, data)  # the previous page stays intact when this fails
    except (OSError, PlannerError) as e:  # OutputError is both
        raise SceneError(f"cannot write {path}: {e}") from e
    return SceneFile(path=path, size_bytes=len(data), frames=len(scene.frame_states))


def _camera_info(view: CameraView) -> dict:
    """The view for the page script: direction, fov, margin and the framed offsets' convex hull
    (the fitted distance over the hull's vertices equals that over all points)."""
    offsets = np.asarray(view.offsets, dtype=float)
    try:
        from scipy.spatial import ConvexHull

        offsets = offsets[ConvexHull(offsets).vertices]
    except Exception:  # scipy's QhullError (flat or too few points): keep every point
        pass
    return {
        "direction": [float(x) for x in view.direction],
        "fov": float(view.fov_deg),
        "margin": float(view.margin),
        "following": bool(view.following),
        "targets": np.round(view.targets - view.origin, 4).tolist() if view.following else None,
        "offsets": np.round(offsets, 4).tolist(),
    }


class ServedPlan(NamedTuple):
    """A plan drawn in a live meshcat server: the ``visualizer`` and the page ``url``."""

    visualizer: meshcat.Visualizer
    url: str


def serve_plan(
    plan: Plan,
    model: pin.Model | None = None,
    terrain_meshes: Sequence[tuple[str, np.ndarray, np.ndarray]] | None = None,
    terrain_mu: Sequence[float] | None = None,
    visual_model: pin.GeometryModel | None = None,
    meshes: bool = True,
) -> ServedPlan:
    """Start meshcat's server, draw ``plan`` in it and return ``(visualizer, url)``.

    The caller stops the server with :func:`stop_server` (a Visualizer has no ``close()``).
    """
    if model is None:
        model = _model_of(plan)
    if terrain_meshes is None:
        terrain_meshes, terrain_mu = _scenario_terrain(plan)
    quiet = io.StringIO()
    try:
        with contextlib.redirect_stdout(quiet):  # meshcat prints its URL on stdout
            vis = meshcat.Visualizer()
    except Exception as e:  # meshcat raises RuntimeError / zmq errors when the server fails
        raise SceneError(f"cannot start the meshcat server: {e}") from e
    try:
        draw_plan(
            vis, plan, model, terrain_meshes, terrain_mu, visual_model=visual_model, meshes=meshes
        )
    except BaseException:
        stop_server(vis)
        raise
    return ServedPlan(vis, vis.url())


def stop_server(vis: meshcat.Visualizer) -> None:
    """Terminate the meshcat server process started by ``meshcat.Visualizer()``."""
    proc = getattr(vis.window, "server_proc", None)
    if proc is None:
        return
    with contextlib.suppress(ProcessLookupError):
        proc.terminate()
    try:
        proc.wait(timeout=5)
    except Exception:  # subprocess.TimeoutExpired: kill it
        with contextlib.suppress(ProcessLookupError):
            proc.kill()
        proc.wait(timeout=5)
    for stream in (proc.stdout, proc.stderr):
        if stream is not None:
            stream.close()
