"""plan.html in headless Chromium: what a reviewer sees, read from the page's three.js scene.

- the robot and terrain meshes exist, the picture is not blank, and once the page is ready
  (``window.stanceplanReady``, no fixed wait) the readout shows state 0 of the plan (each
  contact's own |F_i| and N_i) and the key the margin colours and the symbols;
- for every shipped scenario (plans shared per session, ``shipped_plan`` in conftest): at several
  states the robot is in view (the screen box of its projected mesh vertices lies in the window
  and is not tiny), the visible friction cones are exactly the state's contacts, and the readout
  (step, phase, state, margins) matches plan.json at that state;
- the page waits for its ready signal (no fixed wait), starts playing only after it, and shows
  the title, the colour key and the controls.

Screenshots go to ``$STANCEPLAN_SCREENSHOTS`` when set (else the test's tmp folder).
Fails (does not skip) when Chromium or Playwright is missing: CI installs both.
"""

from __future__ import annotations

import io
import math
import os
from pathlib import Path

import numpy as np
import pytest
from _plan_helpers import standing_plan

from planner.plan import read_plan, write_plan
from planner.scene import MARGIN_BINS, margin_color, write_plan_html
from robots import load_robot
from scenarios import list_scenarios

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]  # fmt: skip
GROUND = ("ground", np.array([[-1, -1, 0], [2, -1, 0], [2, 1, 0], [-1, 1, 0]], float),
          np.array([[0, 1, 2], [0, 2, 3]]))  # fmt: skip
VIEWPORT = {"width": 1280, "height": 800}

MESHES_JS = """() => {
  const found = {robot: 0, terrain: 0, cones: 0, forces: 0};
  viewer.scene.traverse(o => {
    if (!o.isMesh) return;
    for (let p = o.parent; p; p = p.parent) {
      if (p.name in found && p.parent && p.parent.name === 'meshcat') { found[p.name] += 1; break; }
    }
  });
  const visual = {};
  viewer.scene.traverse(o => {
    if (!o.isMesh || !o.parent || !o.parent.parent || o.parent.parent.name !== 'visual') return;
    const position = o.geometry && o.geometry.attributes && o.geometry.attributes.position;
    visual[o.parent.name] = position ? position.count : 0;
  });
  found.visual = visual;
  return found;
}"""

# The robot's screen box: every vertex of its meshes projected with the page's camera (NDC,
# x right, y up, [-1, 1] is the window); plus the visible cones (node names) and the readout.
VIEW_JS = """() => {
  const THREE = MeshCat.THREE;
  viewer.scene.updateMatrixWorld(true);
  const camera = viewer.camera;
  camera.updateMatrixWorld(true);
  camera.updateProjectionMatrix();
  const robot = viewer.scene_tree.find(['meshcat', 'robot']).object;
  const v = new THREE.Vector3();
  let box = [Infinity, Infinity, -Infinity, -Infinity], count = 0, behind = 0;
  robot.traverseVisible(o => {
    if (!o.isMesh) return;
    const pos = o.geometry.attributes.position;
    for (let i = 0; i < pos.count; i += 3) {
      v.fromBufferAttribute(pos, i).applyMatrix4(o.matrixWorld);
      const ahead = v.clone().applyMatrix4(camera.matrixWorldInverse).z < 0;
      v.project(camera);
      if (!ahead) { behind += 1; continue; }
      box = [Math.min(box[0], v.x), Math.min(box[1], v.y), Math.max(box[2], v.x),
             Math.max(box[3], v.y)];
      count += 1;
    }
  });
  const cones = [];
  const coneNode = viewer.scene_tree.find(['meshcat', 'cones']);
  for (const [name, node] of Object.entries(coneNode.children)) {
    let visible = true;
    for (let p = node.object; p; p = p.parent) visible = visible && p.visible;
    if (visible) cones.push(name);
  }
  const text = id => document.getElementById(id).textContent;
  return {
    box: box, count: count, behind: behind, cones: cones,
    step: parseInt(document.getElementById('sp-step').dataset.step, 10),
    step_text: text('sp-step'),
    phase: document.getElementById('sp-phase').dataset.phase,
    phase_text: text('sp-phase'),
    state: parseInt(document.getElementById('sp-state').dataset.state, 10),
    min_margin: text('sp-min-margin'), com_margin: text('sp-com-margin'),
    torque_ratio: text('sp-torque-ratio'),
    contacts: Array.from(document.querySelectorAll('#sp-contacts tr[data-leg]'))
      .map(r => r.dataset.leg),
    contact_cells: Array.from(document.querySelectorAll('#sp-contacts tr[data-leg]'))
      .map(r => Array.from(r.cells).map(c => c.textContent)),
    heading: text('sp-heading'), sub: text('sp-sub'),
    playing: stanceplan.isPlaying(),
  };
}"""


def _screenshot_dir(tmp_path: Path) -> Path:
    folder = Path(os.environ.get("STANCEPLAN_SCREENSHOTS") or tmp_path)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    assert Path(CHROMIUM).exists(), f"Chromium is required at {CHROMIUM} (apt-get install chromium)"
    with sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            yield chromium
        finally:
            chromium.close()


def open_page(browser, html_path: Path, viewport=VIEWPORT):
    """A page on ``html_path`` once its ready signal is set; page errors are collected."""
    page = browser.new_page(viewport=viewport)
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(html_path.resolve().as_uri())
    page.wait_for_function("window.stanceplanReady === true", timeout=60000)
    return page, errors


def _image(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)


def check_robot_meshes(counts: dict, robot_name: str = "solo12") -> None:
    """Every visual geometry of the robot is a mesh in the page, with realistic vertex counts."""
    names = {o.name for o in load_robot(robot_name).visual_model.geometryObjects}
    visual = counts["visual"]
    assert set(visual) == names
    assert counts["robot"] == len(names)
    assert min(visual.values()) > 100  # simplified meshes, still real shapes (not boxes)
    assert visual["base_link_0"] > 500 and sum(visual.values()) > 3000


@pytest.mark.browser
def test_plan_html_renders_robot_and_terrain(tmp_path, browser):
    from dataclasses import replace

    plan = standing_plan(n_states=4)
    # the page shows the plan's numbers as written: give each contact its own |F_i| and N_i so
    # that a readout row showing another contact's numbers is seen
    first = plan.states[0]
    first = replace(
        first,
        forces=first.forces * np.array([0.5, 1.0, 1.5, 2.0])[:, None],
        margins=np.array([0.2, 0.4, 0.6, 0.8]),
    )
    plan = replace(plan, states=(first, *plan.states[1:]))
    html = write_plan_html(
        plan, tmp_path / "plan.html", model=load_robot("solo12").model,
        terrain_meshes=[GROUND], terrain_mu=[0.8],
    )  # fmt: skip
    page, errors = open_page(browser, html.path, viewport={"width": 640, "height": 480})
    counts = page.evaluate(MESHES_JS)
    seen = page.evaluate(VIEW_JS)
    legend = page.evaluate(
        """() => ({
          bins: Array.from(document.querySelectorAll('#sp-bins span'))
            .map(s => getComputedStyle(s).backgroundColor),
          text: document.getElementById('sp-legend').innerText,
          tether_key: getComputedStyle(document.getElementById('sp-tether-key')).display,
        })"""
    )
    image = _image(page.screenshot())
    page.close()
    assert not errors, errors
    # once ready, the readout shows state 0 of plan.json and the key shows the margin colours
    state = plan.states[0]
    assert seen["state"] == 0 and seen["phase"] == state.phase
    assert seen["contacts"] == list(state.legs)
    for j, cells in enumerate(seen["contact_cells"]):
        force = float(np.linalg.norm(state.forces[j]))
        assert _read_number(cells[1]) == pytest.approx(force, abs=0.051), j
        assert _read_number(cells[2]) == pytest.approx(state.margins[j], abs=5e-4), j
    assert _read_number(seen["min_margin"]) == pytest.approx(state.min_margin, abs=5e-4)
    expected_bins = [margin_color((b + 0.5) / MARGIN_BINS) for b in range(MARGIN_BINS)]
    assert legend["bins"] == [f"rgb({c >> 16}, {(c >> 8) & 255}, {c & 255})" for c in expected_bins]
    for words in ("contact force", "friction cone", "unloaded"):
        assert words in legend["text"], words
    assert legend["tether_key"] == "none"  # no tethers in this plan
    assert counts["terrain"] == 1
    check_robot_meshes(counts)
    assert counts["cones"] == 4 and counts["forces"] > 0
    # not blank: the picture has structure (variance well above a flat page's)
    assert image.std(axis=(0, 1)).max() > 10.0
    assert len(np.unique(image.reshape(-1, 3)[::7], axis=0)) > 50


def _states_to_check(plan) -> list[int]:
    """Start, the first lift / swing / place, the state of the smallest margin, the middle
    and the last state."""
    phases = [s.phase for s in plan.states]
    weakest = int(np.argmin([s.min_margin for s in plan.states]))
    picks = [0, len(phases) // 2, len(phases) - 1, weakest]
    for phase in ("lift", "swing", "place"):
        if phase in phases:
            picks.append(phases.index(phase))
    return sorted(set(picks))


def _expected_text(value, digits: int) -> float | None:
    return None if value is None or not math.isfinite(value) else round(float(value), digits)


def _read_number(text: str) -> float | None:
    if text.strip() == "\u2014":
        return None
    return float(text.split()[0])


def _json_state_value(raw_state: dict, key: str) -> float | None:
    value = raw_state.get(key)
    return None if value is None else float(value)


@pytest.mark.slow  # plans every shipped scenario (once per session, shared)
@pytest.mark.browser
@pytest.mark.parametrize("name", list_scenarios())
def test_shipped_scenario_page_frames_the_robot_and_reads_out_plan_json(
    name, shipped_plan, browser, tmp_path
):
    import json

    result = shipped_plan(name)
    assert result.plan.states, f"{name}: no states to draw ({result.message})"
    plan_path = write_plan(result.plan, tmp_path / "plan.json")
    plan = read_plan(plan_path)
    raw = json.loads(plan_path.read_text())
    html = write_plan_html(plan, tmp_path / "plan.html")
    page, errors = open_page(browser, html.path)
    try:
        first = page.evaluate(VIEW_JS)
        assert first["playing"], "the page plays once it is ready"
        assert name in first["heading"] and plan.robot in first["heading"]
        assert ("plan found" if plan.summary.get("success") else "no plan") in first["heading"]
        assert f"{plan.summary.get('steps', 0)} steps, {len(plan.states)} states" in first["sub"]
        # long plans are drawn with a subset of their states (planner.scene max_frames): a
        # state that is not drawn shows the last drawn state before it
        drawn = page.evaluate("stanceplan.frames.map((f) => f.state)")
        assert drawn[0] == 0 and drawn[-1] == len(plan.states) - 1 and drawn == sorted(drawn)
        for want in _states_to_check(plan):
            k = max(s for s in drawn if s <= want)
            page.evaluate(f"stanceplan.showState({want})")
            seen = page.evaluate(VIEW_JS)
            state, raw_state = plan.states[k], raw["states"][k]
            where = f"{name} state {k} ({state.phase})"
            assert not seen["playing"], where  # seeking pauses
            # the robot is in view: its screen box inside the window, and not a speck
            x0, y0, x1, y1 = seen["box"]
            assert seen["count"] > 100 and seen["behind"] == 0, where
            assert -1.02 <= x0 < x1 <= 1.02 and -1.02 <= y0 < y1 <= 1.02, (where, seen["box"])
            assert (x1 - x0) * (y1 - y0) / 4.0 > 0.08, (where, seen["box"])  # > 8 % of the area
            # the cones drawn are exactly the state's footholds
            assert sorted(c.split("_")[0] for c in seen["cones"]) == sorted(state.legs), where
            # the readout is plan.json's state
            assert seen["state"] == k, where
            assert seen["phase"] == raw_state["phase"], where
            assert seen["step"] == sum(s["phase"] == "lift" for s in raw["states"][: k + 1])
            assert seen["contacts"] == [c["leg"] for c in raw_state["contacts"]], where
            # each contact's row: its own |F_i| (N, 1 decimal) and N_i (3 decimals)
            for j, cells in enumerate(seen["contact_cells"]):
                force = float(np.linalg.norm(raw_state["forces"][j]))
                assert _read_number(cells[1]) == pytest.approx(force, abs=0.051), (where, j)
                margin_j = raw_state["margins"][j]
                assert _read_number(cells[2]) == pytest.approx(margin_j, abs=5e-4), (where, j)
            margin = _read_number(seen["min_margin"])
            assert margin == pytest.approx(min(raw_state["margins"]), abs=5e-4), where
            for key, digits in (("com_margin", 3), ("torque_ratio", 3)):
                expected = _json_state_value(raw_state, key)
                got = _read_number(seen[key])
                if expected is None:
                    assert got is None, (where, key, seen[key])
                else:
                    assert got == pytest.approx(expected, abs=0.6 * 10.0**-digits), (where, key)
            if k in (0, len(plan.states) - 1):
                shot = _screenshot_dir(tmp_path) / f"{name}-{plan.robot}-state{k}.png"
                page.screenshot(path=str(shot))
        image = _image(page.screenshot())
    finally:
        page.close()
    assert not errors, errors
    assert image.std(axis=(0, 1)).max() > 10.0


@pytest.mark.browser
def test_planned_flat_walk_renders(shipped_plan, browser, tmp_path):
    result = shipped_plan("flat")
    assert result.success
    html = write_plan_html(result.plan, tmp_path / "plan.html")
    assert html.size_bytes < 3_000_000
    page, errors = open_page(browser, html.path)
    try:
        counts = page.evaluate(MESHES_JS)
        controls = page.evaluate(
            """() => ['sp-play', 'sp-scrub', 'sp-speed', 'sp-legend', 'sp-title'].map(id => {
                 const r = document.getElementById(id).getBoundingClientRect();
                 return [id, r.width > 0 && r.height > 0 && r.bottom <= innerHeight];
               })"""
        )
        # play / pause and the scrub slider work from the page's own controls
        page.click("#sp-play")  # pauses the autoplay
        assert not page.evaluate("stanceplan.isPlaying()")
        page.fill("#sp-scrub", "5")
        page.dispatch_event("#sp-scrub", "input")
        assert page.evaluate("stanceplan.frame()") == 5
        page.click("#sp-play")
        assert page.evaluate("stanceplan.isPlaying()")
    finally:
        page.close()
    assert not errors, errors
    assert all(visible for _, visible in controls), controls
    from scenarios import load_scenario

    assert counts["terrain"] == len(load_scenario("flat").terrain.surfaces)
    check_robot_meshes(counts)
    assert counts["cones"] >= 4 + result.plan.summary["steps"]  # start footholds + new ones


def _long_walk(n_states: int = 61, step: float = 0.04):
    """The standing robot carried rigidly along +x (base, q and contacts shifted together), a
    2.4 m walk: long enough that the camera must follow the robot."""
    from dataclasses import replace

    base = standing_plan(n_states=1)
    s0 = base.states[0]
    states = []
    for k in range(n_states):
        shift = np.array([step * k, 0.0, 0.0])
        q = s0.q.copy()
        q[:3] += shift
        contacts = tuple(replace(c, position=c.position + shift) for c in s0.contacts)
        states.append(replace(s0, base_position=s0.base_position + shift, q=q, contacts=contacts,
                              phase="start" if k == 0 else "support"))  # fmt: skip
    goal = states[-1].base_position
    return replace(base, states=tuple(states), goal_position=goal)


@pytest.mark.browser
def test_the_camera_follows_a_long_walk(browser, tmp_path):
    plan = _long_walk()
    ground = ("ground", np.array([[-1, -1, 0], [4, -1, 0], [4, 1, 0], [-1, 1, 0]], float),
              np.array([[0, 1, 2], [0, 2, 3]]))  # fmt: skip
    html = write_plan_html(
        plan, tmp_path / "plan.html", model=load_robot("solo12").model, terrain_meshes=[ground]
    )
    page, errors = open_page(browser, html.path)
    try:
        assert page.evaluate("stanceplan.info.camera.following")
        boxes = []
        for k in (0, 20, 40, 60, 30):  # forward and back again
            page.evaluate(f"stanceplan.showState({k})")
            seen = page.evaluate(VIEW_JS)
            x0, y0, x1, y1 = seen["box"]
            assert -1.02 <= x0 < x1 <= 1.02 and -1.02 <= y0 < y1 <= 1.02, (k, seen["box"])
            boxes.append((x1 - x0) * (y1 - y0) / 4.0)
        page.screenshot(path=str(_screenshot_dir(tmp_path) / "long-walk-state30.png"))
    finally:
        page.close()
    assert not errors, errors
    # the robot keeps its size on the screen while it walks 2.4 m (the camera moves along)
    assert min(boxes) > 0.08 and max(boxes) / min(boxes) < 1.5, boxes
