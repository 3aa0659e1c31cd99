"""The meshcat scene of a plan: terrain, robot, friction cones, contact forces, animation.

Scene tree (meshcat paths under ``/meshcat``)::

    terrain/<surface>            triangle mesh of each terrain surface (grey, darker = less mu)
    robot/base                   box between the hips, animated with the base pose
    robot/<joint>                one node per leg joint, animated with oMi(q) of the joint;
        link                     capsule (cylinder + sphere) from the joint to its child joint /
                                 foot frame, static in the joint frame (simplified robot meshes)
    cones/<leg>_<n>              friction cone of each foothold the plan uses: apex at the contact
                                 point, axis the normal, half-angle atan(mu) (Eq. 12); visible
                                 while the foot stands on it
    forces/<leg>                 contact force arrow of the leg: from the contact point along
                                 F_i, length proportional to |F_i|, animated
        m<b>                     the arrow in colour bin b of the margin N_i (red: N = 0, green:
                                 N = 1); only the bin of the current margin is visible

The robot is drawn from its Pinocchio model alone (joint placements and foot frames), so the page
stays small whatever the robot's visual meshes weigh. The animation (meshcat.animation) has one
key frame per kept state (at most ``max_frames``; every change of contacts is kept).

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
    from meshcat.servers.tree import SceneTree, find_node, walk

from planner.errors import PlannerError
from planner.plan import Plan

__all__ = [
    "MARGIN_BINS",
    "PlanScene",
    "SceneFile",
    "ServedPlan",
    "StaticWindow",
    "draw_plan",
    "margin_color",
    "serve_plan",
    "static_html",
    "stop_server",
    "write_plan_html",
]

logger = logging.getLogger(__name__)

MARGIN_BINS = 6
_VIEWER_JS = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
_COMMANDS = ("set_transform", "set_object", "delete", "set_property", "set_animation")


class SceneError(PlannerError):
    """The scene cannot be built or served (meshcat viewer files missing, server failure)."""


@dataclass(frozen=True)
class SceneFile:
    """A written ``plan.html``: path, size (bytes) and number of animation frames."""

    path: Path
    size_bytes: int
    frames: int


@dataclass(frozen=True)
class PlanScene:
    """What :func:`draw_plan` drew: object paths and the animated state indices."""

    robot_paths: tuple[str, ...]
    terrain_paths: tuple[str, ...]
    cone_paths: tuple[str, ...]
    force_paths: tuple[str, ...]
    frame_states: tuple[int, ...]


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
        packed = umsgpack.packb(data)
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
        return static_html(commands)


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
    d = d / np.linalg.norm(d)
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


def draw_plan(
    vis: meshcat.Visualizer,
    plan: Plan,
    model: pin.Model,
    terrain_meshes: Sequence[tuple[str, np.ndarray, np.ndarray]] = (),
    terrain_mu: Sequence[float] | None = None,
    max_frames: int = 240,
    fps: int = 20,
    play: bool = True,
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
    # robot: base box + one capsule per leg link
    frames = sorted(
        {c.frame: c.leg for s in plan.states for c in s.contacts}.items(), key=lambda kv: kv[1]
    )
    foot_frames = [f for f, _ in frames]
    leg_of_frame = dict(frames)
    chains = _leg_joints(model, foot_frames)
    q0 = plan.states[0].q
    pin.framesForwardKinematics(model, data, q0)
    base_inv = data.oMi[1].inverse()
    hips = np.array([(base_inv * data.oMi[ch[0]]).translation for ch in chains.values() if ch])
    if hips.size:
        size = np.maximum(hips.max(axis=0) - hips.min(axis=0), 0.04)
        size = size + np.array([0.06, 0.06, 0.0])
        size[2] = max(0.06, 0.35 * min(size[0], size[1]))
        centre = (hips.max(axis=0) + hips.min(axis=0)) / 2
    else:
        size, centre = np.array([0.3, 0.2, 0.08]), np.zeros(3)
    vis["robot/base/body"].set_object(mg.Box(size.tolist()), mg.MeshLambertMaterial(color=0x3A6EA5))
    vis["robot/base/body"].set_transform(mtf.translation_matrix(centre))
    robot_paths = ["robot/base"]
    link_radius = max(0.012, 0.08 * float(np.min(size[:2])))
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
    # friction cones, one per distinct foothold
    footholds: dict[tuple, tuple[str, str]] = {}
    cone_height = 0.08
    for s in plan.states:
        for c in s.contacts:
            key = _foothold_key(c)
            if key in footholds:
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
    # force arrows per leg, one coloured child per margin bin
    legs = sorted({c.leg for s in plan.states for c in s.contacts})
    weight = float(pin.computeTotalMass(model)) * 9.81
    force_scale = 0.6 / max(weight, 1e-9)  # an arrow of 0.6 m is the robot's weight
    for leg in legs:
        for b in range(MARGIN_BINS):
            color = margin_color((b + 0.5) / MARGIN_BINS)
            _arrow_geometry(vis[f"forces/{leg}/m{b}"], color, 0.6 * link_radius)
    # animation
    keep = _select_frames(plan, max_frames)
    anim = Animation(default_framerate=fps)
    cone_visible: dict[str, bool | None] = {p: None for p, _ in footholds.values()}
    bin_visible: dict[tuple[str, int], bool | None] = {
        (leg, b): None for leg in legs for b in range(MARGIN_BINS)
    }
    for frame_index, state_index in enumerate(keep):
        state = plan.states[state_index]
        pin.framesForwardKinematics(model, data, state.q)
        with anim.at_frame(vis, frame_index) as fr:
            for path, j in joint_nodes:
                fr[path].set_transform(np.array(data.oMi[j].homogeneous))
            in_contact = {footholds[_foothold_key(c)][0] for c in state.contacts}
            for path in cone_visible:
                visible = path in in_contact
                if cone_visible[path] != visible:
                    fr[path].set_property("visible", "boolean", visible)
                    cone_visible[path] = visible
            for leg, (T, scale, current_bin) in _arrows(state, legs, force_scale).items():
                fr[f"forces/{leg}"].set_transform(T)
                fr[f"forces/{leg}"].set_property("scale", "vector3", scale)
                for b in range(MARGIN_BINS):
                    visible = b == current_bin
                    if bin_visible[(leg, b)] != visible:
                        fr[f"forces/{leg}/m{b}"].set_property("visible", "boolean", visible)
                        bin_visible[(leg, b)] = visible
    # the first frame as the static pose (shown before / without the animation)
    pin.framesForwardKinematics(model, data, q0)
    for path, j in joint_nodes:
        vis[path].set_transform(np.array(data.oMi[j].homogeneous))
    first = plan.states[0]
    for leg, (T, scale, current_bin) in _arrows(first, legs, force_scale).items():
        vis[f"forces/{leg}"].set_transform(T @ np.diag([*scale, 1.0]))
        for b in range(MARGIN_BINS):
            vis[f"forces/{leg}/m{b}"].set_property("visible", b == current_bin)
    standing = {footholds[_foothold_key(c)][0] for c in first.contacts}
    for path in cone_visible:
        vis[path].set_property("visible", path in standing)
    _set_camera(vis, plan)
    vis.set_animation(anim, play=play, repetitions=1)
    return PlanScene(
        robot_paths=tuple(robot_paths),
        terrain_paths=tuple(terrain_paths),
        cone_paths=tuple(p for p, _ in footholds.values()),
        force_paths=tuple(f"forces/{leg}" for leg in legs),
        frame_states=tuple(keep),
    )


def _foothold_key(contact) -> tuple:
    """A contact's foothold identity: its leg and its position rounded to 1 um."""
    return (contact.leg, *np.round(contact.position, 6).tolist())


def _arrows(state, legs: Sequence[str], force_scale: float) -> dict:
    """Per leg: (rigid transform of the arrow node, its scale (1, length, 1), margin bin or -1).

    The arrow starts at the contact point and points along F_i (the force of the ground on the
    robot), its length ``|F_i| * force_scale``; a swinging leg's arrow is shrunk to nothing.
    """
    by_leg = {c.leg: i for i, c in enumerate(state.contacts)}
    out = {}
    for leg in legs:
        i = by_leg.get(leg)
        if i is None:
            out[leg] = (np.eye(4), [1e-4, 1e-4, 1e-4], -1)
            continue
        f = state.forces[i]
        length = max(float(np.linalg.norm(f)) * force_scale, 1e-4)
        T = _homogeneous(_rotation_y_to(f), state.contacts[i].position)
        out[leg] = (T, [1.0, length, 1.0], _margin_bin(state.margins[i]))
    return out


def _set_camera(vis, plan: Plan) -> None:
    bases = np.array([s.base_position for s in plan.states])
    centre = (bases.min(axis=0) + bases.max(axis=0)) / 2
    extent = float(np.linalg.norm(bases.max(axis=0) - bases.min(axis=0)))
    distance = 1.2 + 0.9 * extent
    vis["/Cameras/default"].set_transform(mtf.translation_matrix(centre))
    # meshcat's camera node is y-up ("rotated"); this position is (x, z, -y) of the offset
    offset = np.array([-0.55, -0.75, 0.55]) * distance
    vis["/Cameras/default/rotated/<object>"].set_property(
        "position", [float(offset[0]), float(offset[2]), float(-offset[1])]
    )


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
) -> SceneFile:
    """Write the self-contained ``plan.html`` of ``plan`` (module docstring) and return it.

    ``model`` defaults to ``robots.load_robot(plan.robot).model``, the terrain to the plan's
    scenario terrain (``scenarios.load_scenario(plan.scenario)``).
    """
    if model is None:
        model = _model_of(plan)
    if terrain_meshes is None:
        terrain_meshes, terrain_mu = _scenario_terrain(plan)
    window = StaticWindow()
    vis = meshcat.Visualizer(window=window)
    scene = draw_plan(vis, plan, model, terrain_meshes, terrain_mu, max_frames=max_frames)
    html = window.get_scene()
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(html, encoding="utf-8")
    except OSError as e:
        raise SceneError(f"cannot write {path}: {e}") from e
    return SceneFile(path=path, size_bytes=path.stat().st_size, frames=len(scene.frame_states))


class ServedPlan(NamedTuple):
    """A plan drawn in a live meshcat server: the ``visualizer`` and the page ``url``."""

    visualizer: meshcat.Visualizer
    url: str


def serve_plan(
    plan: Plan,
    model: pin.Model | None = None,
    terrain_meshes: Sequence[tuple[str, np.ndarray, np.ndarray]] | None = None,
    terrain_mu: Sequence[float] | None = None,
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
        draw_plan(vis, plan, model, terrain_meshes, terrain_mu)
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
