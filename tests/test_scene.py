"""The meshcat scene of a plan: what is drawn, the animation, the self-contained page."""

from __future__ import annotations

import base64
import logging
import re
from dataclasses import replace

import coal
import numpy as np
import pinocchio as pin
import pytest
import umsgpack
from _plan_helpers import standing_plan

import planner.scene as scene
from planner.scene import (
    MARGIN_BINS,
    MESH_FACE_LIMIT,
    _select_frames,
    margin_color,
    robot_visual_parts,
    write_plan_html,
)
from robots import load_robot

GROUND = ("ground", np.array([[-1, -1, 0], [2, -1, 0], [2, 1, 0], [-1, 1, 0]], float),
          np.array([[0, 1, 2], [0, 2, 3]]))  # fmt: skip


def _blobs(html: str) -> list[str]:
    return re.findall(r'^"([A-Za-z0-9+/=]+)"', html, flags=re.M)


def _commands(html: str) -> list[dict]:
    return [umsgpack.unpackb(base64.b64decode(b)) for b in _blobs(html)]


def _transforms(commands: list[dict]) -> dict[str, np.ndarray]:
    """Static node transforms (meshcat sends 4x4 matrices column-major)."""
    return {
        c["path"]: np.array(c["matrix"], dtype=float).reshape(4, 4).T
        for c in commands
        if c["type"] == "set_transform"
    }


@pytest.fixture(scope="module")
def solo():
    return load_robot("solo12")


@pytest.fixture(scope="module")
def page(tmp_path_factory, solo):
    plan = standing_plan(n_states=5)
    path = tmp_path_factory.mktemp("scene") / "plan.html"
    written = write_plan_html(
        plan, path, model=solo.model, terrain_meshes=[GROUND], terrain_mu=[0.8]
    )
    return plan, written, path.read_text()


def test_page_is_self_contained(page):
    _, written, html = page
    assert written.size_bytes == len(html.encode())
    assert written.frames == 5
    assert "new MeshCat.Viewer" in html
    # nothing fetched from the network: no http(s) script/link sources
    assert not re.search(r'<(script|link)[^>]+(src|href)="https?:', html)
    assert written.size_bytes < 3_000_000


def test_robot_is_drawn_from_its_visual_meshes(page, solo):
    _, _, html = page
    commands = _commands(html)
    vm = solo.visual_model
    robot_objects = {
        c["path"]: c for c in commands if c["type"] == "set_object" and "/visual/" in c["path"]
    }
    assert len(robot_objects) == vm.ngeoms == 17
    assert "/meshcat/robot/base/visual/base_link_0" in robot_objects
    assert "/meshcat/robot/FL_KFE/visual/FL_LOWER_LEG_0" in robot_objects
    assert "/meshcat/robot/base/body" not in {c["path"] for c in commands}  # no capsules
    vertex_counts = []
    for c in robot_objects.values():
        (geometry,) = c["object"]["geometries"]
        assert geometry["type"] == "BufferGeometry"
        index = geometry["data"]["index"]
        faces = len(index["array"].data) // 4 // 3  # uint32 (3, F), packed as msgpack Ext
        assert 0 < faces <= MESH_FACE_LIMIT
        position = geometry["data"]["attributes"]["position"]
        vertex_counts.append(len(position["array"].data) // 4 // 3)  # float32 (3, V)
    assert min(vertex_counts) > 100 and sum(vertex_counts) > 3000  # real meshes, not boxes
    # the robot's geometry stays small: <= ~300 KB of the page
    robot_bytes = sum(
        len(b)
        for b, c in zip(_blobs(html), commands, strict=True)
        if c["type"] == "set_object" and c["path"].startswith("/meshcat/robot/")
    )
    assert robot_bytes < 320_000


def test_mesh_placements_match_pinocchio_geometry_placements(page, solo):
    """Static pose of each visual part: T(joint node) @ T(part) == oMg of Pinocchio."""
    plan, _, html = page
    transforms = _transforms(_commands(html))
    model, vm = solo.model, solo.visual_model
    data, gdata = model.createData(), vm.createData()
    pin.forwardKinematics(model, data, plan.states[0].q)
    pin.updateGeometryPlacements(model, data, vm, gdata)
    for i, obj in enumerate(vm.geometryObjects):
        j = int(obj.parentJoint)
        node = "/meshcat/robot/base" if j == 1 else f"/meshcat/robot/{model.names[j]}"
        world = transforms[node] @ transforms[f"{node}/visual/{obj.name}"]
        assert np.allclose(world, gdata.oMg[i].homogeneous, atol=1e-9), obj.name


def test_scene_objects_and_animation(page, solo):
    plan, _, html = page
    commands = _commands(html)
    objects = {c["path"] for c in commands if c["type"] == "set_object"}
    assert "/meshcat/terrain/ground/<object>" not in objects  # objects live on the node path
    assert "/meshcat/terrain/ground" in objects
    assert {f"/meshcat/cones/{leg}_0" for leg in ("LF", "RF", "LH", "RH")} <= objects
    assert {f"/meshcat/forces/LF/m{b}/shaft" for b in range(MARGIN_BINS)} <= objects
    (animation,) = [c for c in commands if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in animation["animations"]}
    base = clips["/meshcat/robot/base"]
    position = next(t for t in base["tracks"] if t["name"] == ".position")
    xs = [k["value"][0] for k in position["keys"]]
    assert np.allclose(xs, [s.base_position[0] for s in plan.states])
    # a knee joint node follows oMi of the knee in every frame
    model, data = solo.model, solo.model.createData()
    knee = next(t for t in clips["/meshcat/robot/FL_KFE"]["tracks"] if t["name"] == ".position")
    for k, s in zip(knee["keys"], plan.states, strict=True):
        pin.forwardKinematics(model, data, s.q)
        assert np.allclose(k["value"], data.oMi[model.getJointId("FL_KFE")].translation, atol=1e-6)
    # force arrows: length |F| * scale, margin 1 -> the greenest bin visible
    scale = next(t for t in clips["/meshcat/forces/LF"]["tracks"] if t["name"] == ".scale")
    weight = solo.mass * 9.81
    s0 = plan.states[0]
    reach = max(np.linalg.norm(c.position - s0.base_position) for c in s0.contacts)
    expected = round(reach, 2) * np.linalg.norm(s0.forces[0]) / weight
    assert scale["keys"][0]["value"][1] == pytest.approx(expected, rel=1e-6)
    top = clips[f"/meshcat/forces/LF/m{MARGIN_BINS - 1}"]["tracks"][0]
    assert top["name"] == ".visible" and top["keys"][0]["value"] is True


def test_capsules_when_meshes_are_off_or_missing(tmp_path, solo, caplog):
    plan = standing_plan(n_states=2)
    off = write_plan_html(
        plan, tmp_path / "off.html", model=solo.model, terrain_meshes=[GROUND], meshes=False
    )
    objects = {c["path"] for c in _commands(off.path.read_text()) if c["type"] == "set_object"}
    assert "/meshcat/robot/base/body" in objects
    assert sum(p.startswith("/meshcat/robot/") for p in objects) >= 1 + 4 * 3 * 2
    assert not any("/visual/" in p for p in objects)
    # a visual model whose mesh file does not exist: warning, capsules
    missing = pin.GeometryModel()
    missing.addGeometryObject(
        pin.GeometryObject("ghost", 1, 0, pin.SE3.Identity(), coal.BVHModelOBBRSS(),
                           "/nonexistent/ghost.stl", np.ones(3), False, np.ones(4))
    )  # fmt: skip
    with caplog.at_level(logging.WARNING, logger="planner.scene"):
        broken = write_plan_html(
            plan, tmp_path / "broken.html", model=solo.model, terrain_meshes=[GROUND],
            visual_model=missing,
        )  # fmt: skip
    assert any("capsules" in r.message and "ghost" in r.message for r in caplog.records)
    objects = {c["path"] for c in _commands(broken.path.read_text()) if c["type"] == "set_object"}
    assert "/meshcat/robot/base/body" in objects and not any("/visual/" in p for p in objects)


def test_primitives_map_to_meshcat_primitives(tmp_path, solo):
    """Box/sphere/cylinder/capsule; three.js cylinders run along y, coal's along z."""
    gm = pin.GeometryModel()
    R = pin.rpy.rpyToMatrix(0.3, -0.2, 0.7)
    placement = pin.SE3(R, np.array([0.01, 0.02, -0.03]))
    color = np.array([0.2, 0.4, 0.6, 1.0])
    shapes = {
        "box": coal.Box(0.1, 0.2, 0.3),
        "ball": coal.Sphere(0.05),
        "can": coal.Cylinder(0.02, 0.1),
        "pill": coal.Capsule(0.02, 0.1),
    }
    for name, shape in shapes.items():
        gm.addGeometryObject(
            pin.GeometryObject(name, 1, 0, placement, shape, "", np.ones(3), True, color)
        )
    parts = {p.name: p for p in robot_visual_parts(gm, solo.model)}
    assert parts["box"].shape == "box" and parts["box"].dims == pytest.approx((0.1, 0.2, 0.3))
    assert parts["ball"].dims == pytest.approx((0.05,))
    assert parts["can"].shape == "cylinder" and parts["can"].dims == pytest.approx((0.1, 0.02))
    pill = parts["pill"]
    assert pill.shape == "mesh" and len(pill.faces) > 50
    # capsule: radius 0.02 around the z axis, z in [-0.07, 0.07]
    assert np.allclose(pill.vertices.min(axis=0), [-0.02, -0.02, -0.07], atol=2e-3)
    assert all(p.color == 0x336699 for p in parts.values())
    html = write_plan_html(
        standing_plan(n_states=1), tmp_path / "p.html", model=solo.model,
        terrain_meshes=[GROUND], visual_model=gm,
    ).path.read_text()  # fmt: skip
    commands = _commands(html)
    transforms = _transforms(commands)
    can = next(c for c in commands if c["path"] == "/meshcat/robot/base/visual/can"
               and c["type"] == "set_object")  # fmt: skip
    assert can["object"]["geometries"][0]["type"] == "CylinderGeometry"
    T = transforms["/meshcat/robot/base/visual/can"]
    assert np.allclose(T[:3, :3] @ [0.0, 1.0, 0.0], R[:, 2], atol=1e-12)  # y -> geometry z
    assert np.allclose(T[:3, 3], placement.translation)


def test_margin_colours_go_red_to_green():
    assert margin_color(0.0) >> 16 > (margin_color(0.0) >> 8) & 0xFF
    assert (margin_color(1.0) >> 8) & 0xFF > margin_color(1.0) >> 16


def test_frame_subsampling_keeps_contact_changes():
    plan = standing_plan(n_states=3)
    states = [replace(s, phase="support") for s in plan.states] * 100  # 300, contacts fixed
    long = replace(plan, states=tuple(states))
    keep = _select_frames(long, 40)
    assert keep[0] == 0 and keep[-1] == 299 and len(keep) <= 40


def _unloaded_plan(leg: str = "LH"):
    """The standing plan with ``leg`` unloaded (F = 0 exactly) in states 1 and 2: the other
    three feet carry the weight with vertical forces (three equations, three unknowns)."""
    from _plan_helpers import vertical_forces

    plan = standing_plan(n_states=4)
    states = list(plan.states)
    for i in (1, 2):
        s = states[i]
        k = s.legs.index(leg)
        others = [j for j in range(len(s.contacts)) if j != k]
        points = np.array([s.contacts[j].position for j in others])
        com = s.base_position + np.cross(s.wrench_force, s.wrench_moment) / float(
            np.dot(s.wrench_force, s.wrench_force)
        )  # a point on the line of action of gravity
        forces = np.zeros((len(s.contacts), 3))
        forces[others] = vertical_forces(points, s.base_position, com, -s.wrench_force[2])
        states[i] = replace(s, forces=forces)
    return replace(plan, states=tuple(states))


def test_unloaded_foot_draws_a_disc_and_no_arrow(tmp_path, solo):
    plan = _unloaded_plan("LH")
    s = plan.states[1]
    k = s.legs.index("LH")
    assert np.array_equal(s.forces[k], np.zeros(3))
    residual = s.forces.sum(axis=0) + s.wrench_force  # the test plan is a real equilibrium
    assert np.abs(residual).max() < 1e-9
    html = write_plan_html(
        plan, tmp_path / "plan.html", model=solo.model, terrain_meshes=[GROUND], terrain_mu=[0.8]
    ).path.read_text()
    commands = _commands(html)
    (animation,) = [c for c in commands if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in animation["animations"]}

    def visible(path: str, frame: int) -> bool:
        (track,) = [t for t in clips[path]["tracks"] if t["name"] == ".visible"]
        keys = [k for k in track["keys"] if k["time"] <= frame]
        return keys[-1]["value"]

    disc = "/meshcat/unloaded/LH"
    assert [visible(disc, f) for f in range(4)] == [False, True, True, False]
    for f in range(4):  # no arrow bin of LH shows while it is unloaded; one does otherwise
        shown = [visible(f"/meshcat/forces/LH/m{b}", f) for b in range(MARGIN_BINS)]
        assert sum(shown) == (0 if f in (1, 2) else 1)
    # the disc lies on the contact point, its axis along the normal
    position = next(t for t in clips[disc]["tracks"] if t["name"] == ".position")
    at1 = next(k for k in position["keys"] if k["time"] == 1)["value"]
    assert np.allclose(at1, s.contacts[k].position, atol=1e-9)
    assert not any(np.isnan(c.get("matrix", [0.0])).any() for c in commands)


def test_animation_is_replayed_after_every_object(page):
    """A replayed tree sends the animation last, so no static property arrives after a clip
    has played (the live ``view`` showed the first lifted foot's cone for the whole plan)."""
    _, _, html = page
    commands = _commands(html)
    assert commands[-1]["type"] == "set_animation"
    assert sum(c["type"] == "set_animation" for c in commands) == 1


def test_failed_write_keeps_the_previous_page(tmp_path, solo, monkeypatch):
    import planner.output_files as output_files

    plan = standing_plan(n_states=2)
    target = tmp_path / "plan.html"
    target.write_text("previous page")

    def disk_full(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(output_files.os, "fsync", disk_full)
    with pytest.raises(scene.SceneError, match="No space left"):
        write_plan_html(plan, target, model=solo.model, terrain_meshes=[GROUND])
    assert target.read_text() == "previous page"
    assert [p.name for p in tmp_path.iterdir()] == ["plan.html"]


def test_tether_contact_draws_its_cable_and_tension(tmp_path, solo):
    """A tether (issue 14: a contact with ``kind = "tether"``, ``anchor``, ``max_tension``) is
    drawn as a cable from its attachment to the anchor, no friction cone; the readout lists its
    tension against its limit."""
    from dataclasses import dataclass, field

    from planner.plan import PlanContact
    from planner.scene_page import frame_readouts

    @dataclass(frozen=True)
    class Tether(PlanContact):
        kind: str = "tether"
        anchor: np.ndarray = field(default_factory=lambda: np.array([1.5, 0.0, 1.0]))
        max_tension: float = 40.0

    plan = standing_plan(n_states=3)
    states = []
    for s in plan.states:
        base = s.base_position
        tether = Tether("T", "base_link", base, (np.array([1.5, 0, 1.0]) - base), 0.0, 1.0)
        pull = 10.0 * tether.normal  # 10 N toward the anchor
        states.append(replace(s, contacts=(*s.contacts, tether),
                              forces=np.vstack([s.forces, pull]),
                              margins=np.append(s.margins, 1.0)))  # fmt: skip
    plan = replace(plan, states=tuple(states))
    written = write_plan_html(
        plan, tmp_path / "plan.html", model=solo.model, terrain_meshes=[GROUND], terrain_mu=[0.8]
    )
    commands = _commands(written.path.read_text())
    objects = {c["path"] for c in commands if c["type"] == "set_object"}
    assert not any(p.startswith("/meshcat/cones/T") for p in objects)  # no cone for a cable
    assert {f"/meshcat/tethers/T/t{b}" for b in range(MARGIN_BINS)} <= objects
    (animation,) = [c for c in commands if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in animation["animations"]}
    scale = next(t for t in clips["/meshcat/tethers/T"]["tracks"] if t["name"] == ".scale")
    for key, s in zip(scale["keys"], plan.states, strict=True):  # cable length = |anchor - p|
        length = np.linalg.norm(np.array([1.5, 0.0, 1.0]) - s.base_position)
        assert key["value"][1] == pytest.approx(length, rel=1e-6)
    # 10 N of 40 N: 1 - 0.25 = 0.75 -> bin 4 of 6 visible
    visible = clips[f"/meshcat/tethers/T/t{int(0.75 * MARGIN_BINS)}"]["tracks"][0]
    assert visible["keys"][0]["value"] is True
    (row,) = [c for c in frame_readouts(plan, [0], 0.01)[0]["contacts"] if c["leg"] == "T"]
    assert row["kind"] == "tether" and row["max_tension"] == 40.0
    assert row["force"] == pytest.approx(10.0)


def test_each_arrow_points_along_its_own_force_in_its_own_margin_colour(tmp_path, solo):
    """Frame 0 of the animation, leg by leg: the arrow node's rotation takes the arrow's axis
    (local +y) to F_i / |F_i| of THAT contact (forces tilted differently per leg), and the one
    visible colour bin is that contact's own margin bin floor(N_i * MARGIN_BINS) (margins
    0.1, 0.3, 0.55, 0.9: four different bins)."""
    from dataclasses import replace

    plan = standing_plan(n_states=3)
    s0 = plan.states[0]
    tilt = np.array([[0.3, 0.0, 0.0], [0.0, 0.4, 0.0], [-0.2, 0.1, 0.0], [0.1, -0.3, 0.0]])
    forces = s0.forces + tilt * np.abs(s0.forces[:, 2:3])
    margins = np.array([0.1, 0.3, 0.55, 0.9])
    plan = replace(plan, states=(replace(s0, forces=forces, margins=margins), *plan.states[1:]))
    html = write_plan_html(
        plan, tmp_path / "plan.html", model=solo.model, terrain_meshes=[GROUND], terrain_mu=[0.8]
    ).path.read_text()
    (animation,) = [c for c in _commands(html) if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in animation["animations"]}

    def at_frame_0(path: str, name: str):
        (track,) = [t for t in clips[path]["tracks"] if t["name"] == name]
        return next(k["value"] for k in track["keys"] if k["time"] == 0)

    bins = []
    for i, c in enumerate(s0.contacts):
        x, y, z, w = at_frame_0(f"/meshcat/forces/{c.leg}", ".quaternion")
        R = pin.Quaternion(w, x, y, z).toRotationMatrix()
        direction = forces[i] / np.linalg.norm(forces[i])
        np.testing.assert_allclose(R @ [0.0, 1.0, 0.0], direction, atol=1e-6, err_msg=c.leg)
        shown = [
            b for b in range(MARGIN_BINS) if at_frame_0(f"/meshcat/forces/{c.leg}/m{b}", ".visible")
        ]
        assert shown == [int(margins[i] * MARGIN_BINS)], c.leg
        bins.append(shown[0])
    assert len(set(bins)) == 4
