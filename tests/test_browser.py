"""plan.html in headless Chromium: the robot and terrain meshes exist, the picture is not blank.

The robot is found by its visual meshes' names (``robot/<joint>/visual/<geometry>``, each a
three.js mesh with the simplified URDF mesh's vertices).

Fails (does not skip) when Chromium or Playwright is missing: CI installs both.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from _plan_helpers import standing_plan

from planner.scene import write_plan_html
from robots import load_robot

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]  # fmt: skip
GROUND = ("ground", np.array([[-1, -1, 0], [2, -1, 0], [2, 1, 0], [-1, 1, 0]], float),
          np.array([[0, 1, 2], [0, 2, 3]]))  # fmt: skip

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


def load_page(html_path: Path, width: int = 640, height: int = 480):
    """Open ``html_path`` from disk in headless Chromium: (mesh counts, screenshot RGB array)."""
    from PIL import Image
    from playwright.sync_api import sync_playwright

    assert Path(CHROMIUM).exists(), f"Chromium is required at {CHROMIUM} (apt-get install chromium)"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(html_path.resolve().as_uri())
            page.wait_for_function("window.stanceplanReady === true", timeout=30000)
            page.wait_for_timeout(1000)
            counts = page.evaluate(MESHES_JS)
            png = page.screenshot()
        finally:
            browser.close()
    assert not errors, errors
    return counts, np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)


def check_robot_meshes(counts: dict, robot_name: str = "solo12") -> None:
    """Every visual geometry of the robot is a mesh in the page, with realistic vertex counts."""
    names = {o.name for o in load_robot(robot_name).visual_model.geometryObjects}
    visual = counts["visual"]
    assert set(visual) == names
    assert counts["robot"] == len(names)
    assert min(visual.values()) > 100  # simplified meshes, still real shapes (not boxes)
    assert visual["base_link_0"] > 500 and sum(visual.values()) > 3000


@pytest.mark.browser
def test_plan_html_renders_robot_and_terrain(tmp_path):
    plan = standing_plan(n_states=4)
    html = write_plan_html(
        plan, tmp_path / "plan.html", model=load_robot("solo12").model,
        terrain_meshes=[GROUND], terrain_mu=[0.8],
    )  # fmt: skip
    counts, image = load_page(html.path)
    assert counts["terrain"] == 1
    check_robot_meshes(counts)
    assert counts["cones"] == 4 and counts["forces"] > 0
    # not blank: the picture has structure (variance well above a flat page's)
    assert image.std(axis=(0, 1)).max() > 10.0
    assert len(np.unique(image.reshape(-1, 3)[::7], axis=0)) > 50


@pytest.mark.browser
def test_planned_flat_walk_renders(tmp_path):
    from planner.search import plan_scenario
    from scenarios import load_scenario

    scenario = load_scenario("flat")
    result = plan_scenario(scenario)
    assert result.success
    html = write_plan_html(result.plan, tmp_path / "plan.html")
    assert html.size_bytes < 3_000_000
    counts, image = load_page(html.path)
    assert counts["terrain"] == len(scenario.terrain.surfaces)
    check_robot_meshes(counts)
    assert counts["cones"] >= 4 + result.plan.summary["steps"]  # start footholds + new ones
    assert image.std(axis=(0, 1)).max() > 10.0
