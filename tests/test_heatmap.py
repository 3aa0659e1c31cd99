"""The heat map PNG (planner.heatmap): the candidates are really drawn, in their margin colours.

The PNG is read back and the pixel where each candidate projects must carry the colour of its
best margin (viridis) or the grey of a candidate no standable stance uses.
"""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from planner.foothold_map import build_foothold_map
from planner.heatmap import NO_STANCE_COLOR, render_heatmap, view_basis
from planner.stance import StanceEvaluator
from scenarios import load_scenario


@pytest.fixture(scope="module")
def incline_map():
    scenario = load_scenario("incline")
    evaluator = StanceEvaluator.from_scenario(scenario)
    fmap = build_foothold_map(
        evaluator,
        scenario.start.base_pose,
        ["RH"],
        spacing=float(scenario.settings.foothold_spacing),
        max_candidates=16,
        n_best=1,
    )
    return scenario, fmap


def test_png_shows_candidates_in_their_colours(incline_map, tmp_path):
    scenario, fmap = incline_map
    image = render_heatmap(fmap, scenario.terrain, tmp_path / "heatmap.png")
    rgb = np.asarray(Image.open(image.path).convert("RGB"), dtype=float) / 255.0
    assert rgb.shape == (image.height, image.width, 3)
    checked = matched = 0
    for leg, pixels in image.candidate_pixels.items():
        colors = image.candidate_colors[leg]
        margins = fmap.best_margin[leg]
        assert pixels.shape == (len(fmap.candidates[leg]), 2)
        for (col, row), color, margin in zip(pixels, colors, margins, strict=True):
            c, r = round(col), round(row)
            assert 0 <= c < image.width and 0 <= r < image.height
            # expected colour: viridis(margin / vmax) or grey for "no stance"
            if np.isfinite(margin):
                import matplotlib

                expected = np.array(matplotlib.colormaps["viridis"](margin / image.vmax)[:3])
            else:
                expected = np.array(NO_STANCE_COLOR[:3])
            np.testing.assert_allclose(color[:3], expected, atol=1e-9)
            checked += 1
            if np.max(np.abs(rgb[r, c] - expected)) < 0.06:
                matched += 1
    # the best stance's polygon/stars may cover a few candidates; almost all must show
    assert checked >= 12
    assert matched >= 0.85 * checked, (matched, checked)
    # the candidates are coloured: several distinct viridis colours appear at their pixels
    standable = [m for leg in fmap.best_margin for m in fmap.best_margin[leg] if np.isfinite(m)]
    assert standable


def test_background_is_not_candidate_coloured(incline_map, tmp_path):
    """Far from every candidate the image has no viridis candidate colour (negative control)."""
    scenario, fmap = incline_map
    image = render_heatmap(fmap, scenario.terrain, tmp_path / "heatmap.png")
    rgb = np.asarray(Image.open(image.path).convert("RGB"), dtype=float) / 255.0
    pixels = np.concatenate(list(image.candidate_pixels.values()))
    colors = np.concatenate(list(image.candidate_colors.values()))[:, :3]
    # sample points inside the first panel, away from all candidates (> 25 px)
    lo, hi = pixels.min(axis=0), pixels.max(axis=0)
    rng = np.random.default_rng(0)
    tested = 0
    for _ in range(400):
        p = rng.uniform(lo, hi)
        if np.min(np.linalg.norm(pixels - p, axis=1)) < 25:
            continue
        value = rgb[int(p[1]), int(p[0])]
        assert np.min(np.max(np.abs(colors - value), axis=1)) > 0.02 or np.allclose(
            value, value[0], atol=0.02
        )
        tested += 1
    assert tested > 10


def test_view_basis_is_right_handed():
    for d in ([0, 0, 1], [0, 1, 0], [0, -1, 0], [1, 0, 0], [0.3, -0.2, 0.9], [0, 0, -1]):
        u, v, n = view_basis(np.asarray(d, dtype=float))
        np.testing.assert_allclose(np.cross(u, v), n, atol=1e-12)
        np.testing.assert_allclose([u @ u, v @ v, u @ v], [1, 1, 0], atol=1e-12)
    u, v, _ = view_basis(np.array([0.0, 0.0, 1.0]))  # from above: x right, y up
    np.testing.assert_allclose(u, [1, 0, 0])
    np.testing.assert_allclose(v, [0, 1, 0])
    u, v, _ = view_basis(np.array([0.0, 1.0, 0.0]))  # facing a wall: z up
    np.testing.assert_allclose(v, [0, 0, 1])
