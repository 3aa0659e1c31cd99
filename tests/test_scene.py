"""The meshcat scene of a plan: what is drawn, the animation, the self-contained page."""

from __future__ import annotations

import base64
import re
from dataclasses import replace

import numpy as np
import pytest
import umsgpack
from _plan_helpers import standing_plan

from planner.scene import MARGIN_BINS, _select_frames, margin_color, write_plan_html
from robots import load_robot

GROUND = ("ground", np.array([[-1, -1, 0], [2, -1, 0], [2, 1, 0], [-1, 1, 0]], float),
          np.array([[0, 1, 2], [0, 2, 3]]))  # fmt: skip


def _commands(html: str) -> list[dict]:
    blobs = re.findall(r'^"([A-Za-z0-9+/=]+)"', html, flags=re.M)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    plan = standing_plan(n_states=5)
    path = tmp_path_factory.mktemp("scene") / "plan.html"
    written = write_plan_html(
        plan, path, model=load_robot("solo12").model, terrain_meshes=[GROUND], terrain_mu=[0.8]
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


def test_scene_objects_and_animation(page):
    plan, _, html = page
    commands = _commands(html)
    objects = {c["path"] for c in commands if c["type"] == "set_object"}
    assert "/meshcat/terrain/ground/<object>" not in objects  # objects live on the node path
    assert "/meshcat/terrain/ground" in objects
    assert "/meshcat/robot/base/body" in objects
    assert sum(p.startswith("/meshcat/robot/") for p in objects) >= 1 + 4 * 3 * 2
    assert {f"/meshcat/cones/{leg}_0" for leg in ("LF", "RF", "LH", "RH")} <= objects
    assert {f"/meshcat/forces/LF/m{b}/shaft" for b in range(MARGIN_BINS)} <= objects
    (animation,) = [c for c in commands if c["type"] == "set_animation"]
    clips = {a["path"]: a["clip"] for a in animation["animations"]}
    base = clips["/meshcat/robot/base"]
    position = next(t for t in base["tracks"] if t["name"] == ".position")
    xs = [k["value"][0] for k in position["keys"]]
    assert np.allclose(xs, [s.base_position[0] for s in plan.states])
    # force arrows: length |F| * scale, margin 1 -> the greenest bin visible
    scale = next(t for t in clips["/meshcat/forces/LF"]["tracks"] if t["name"] == ".scale")
    weight = load_robot("solo12").mass * 9.81
    expected = 0.6 * np.linalg.norm(plan.states[0].forces[0]) / weight
    assert scale["keys"][0]["value"][1] == pytest.approx(expected, rel=1e-6)
    top = clips[f"/meshcat/forces/LF/m{MARGIN_BINS - 1}"]["tracks"][0]
    assert top["name"] == ".visible" and top["keys"][0]["value"] is True


def test_margin_colours_go_red_to_green():
    assert margin_color(0.0) >> 16 > (margin_color(0.0) >> 8) & 0xFF
    assert (margin_color(1.0) >> 8) & 0xFF > margin_color(1.0) >> 16


def test_frame_subsampling_keeps_contact_changes():
    plan = standing_plan(n_states=3)
    states = [replace(s, phase="support") for s in plan.states] * 100  # 300, contacts fixed
    long = replace(plan, states=tuple(states))
    keep = _select_frames(long, 40)
    assert keep[0] == 0 and keep[-1] == 299 and len(keep) <= 40
