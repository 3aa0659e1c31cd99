"""The heat map PNG (planner.heatmap): the candidates are really drawn, in their colours.

The PNG is read back and the pixel where each candidate projects must carry the colour of its
value (viridis on the range fitted to the data) or the grey of a candidate no standable stance
uses. The values are checked against a brute-force maximum over the map's stances: the best
margin N (Eq. 24) when margins differ (rough), else the best load share (incline, where every
standable stance has the same margin).
"""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest
from matplotlib.colors import Normalize
from PIL import Image

from planner.foothold_map import build_foothold_map
from planner.heatmap import NO_STANCE_COLOR, panel_title, render_heatmap, view_basis
from planner.stance import StanceEvaluator
from scenarios import load_scenario


def _map(name: str, max_candidates: int):
    scenario = load_scenario(name)
    evaluator = StanceEvaluator.from_scenario(scenario)
    fmap = build_foothold_map(
        evaluator,
        scenario.start.base_pose,
        ["RH"],
        spacing=float(scenario.settings.foothold_spacing),
        max_candidates=max_candidates,
        n_best=1,
    )
    return scenario, fmap


@pytest.fixture(scope="module")
def incline_map():
    return _map("incline", 16)


@pytest.fixture(scope="module")
def rough_map():
    return _map("rough", 10)


def _brute_force(fmap, leg, kind):
    """Per candidate of ``leg``: the max over standable stances using it of the min margin, or
    of min_i n_i.F_i / sum_j n_j.F_j (loops, not the map's vectorised code)."""
    smap = fmap.maps[0]
    j = smap.support_legs.index(leg)
    best = np.full(len(fmap.candidates[leg]), -np.inf)
    for row in range(len(smap)):
        if not smap.standable[row]:
            continue
        if kind == "margin":
            value = float(np.min(smap.margins[row]))
        else:
            loads = [
                float(
                    smap.forces_in_world[row, i] @ fmap.candidates[s].normals[smap.combos[row, i]]
                )
                for i, s in enumerate(smap.support_legs)
            ]
            value = min(loads) / sum(loads)
        c = smap.combos[row, j]
        best[c] = max(best[c], value)
    return best


@pytest.mark.parametrize(("fixture", "kind"), [("rough_map", "margin"), ("incline_map", "share")])
def test_png_shows_candidates_in_their_colours(fixture, kind, request, tmp_path):
    scenario, fmap = request.getfixturevalue(fixture)
    image = render_heatmap(fmap, scenario.terrain, tmp_path / "heatmap.png", robot=scenario.robot)
    rgb = np.asarray(Image.open(image.path).convert("RGB"), dtype=float) / 255.0
    assert rgb.shape == (image.height, image.width, 3)
    norm = Normalize(image.vmin, image.vmax)
    finite = np.concatenate([v[np.isfinite(v)] for v in image.candidate_values.values()])
    # the colour range is fitted to the data
    assert image.vmin == pytest.approx(finite.min()) and image.vmax == pytest.approx(finite.max())
    assert finite.max() - finite.min() > 1e-3
    assert f"{finite.min():.3f} (dark) to {finite.max():.3f} (yellow)" in image.scale_text
    checked = matched = 0
    for leg, pixels in image.candidate_pixels.items():
        values = image.candidate_values[leg]
        np.testing.assert_allclose(values, _brute_force(fmap, leg, kind), atol=1e-12)
        colors = image.candidate_colors[leg]
        assert pixels.shape == (len(fmap.candidates[leg]), 2)
        for (col, row), color, value in zip(pixels, colors, values, strict=True):
            c, r = round(col), round(row)
            assert 0 <= c < image.width and 0 <= r < image.height
            if np.isfinite(value):
                expected = np.array(matplotlib.colormaps["viridis"](norm(value))[:3])
            else:
                expected = np.array(NO_STANCE_COLOR[:3])
            np.testing.assert_allclose(color[:3], expected, atol=1e-9)
            checked += 1
            if np.max(np.abs(rgb[r, c] - expected)) < 0.06:
                matched += 1
    # the best stance's polygon/stars and the leg names may cover a few candidates
    assert checked >= 12
    assert matched >= 0.8 * checked, (matched, checked)
    if kind == "share":
        assert "load share" in image.value_label and "every standable candidate" in image.scale_text
    else:
        assert image.value_label.startswith("best margin against slip N")


def test_legend_names_every_marker_and_the_lifted_leg(incline_map, tmp_path):
    scenario, fmap = incline_map
    image = render_heatmap(fmap, scenario.terrain, tmp_path / "h.png", robot=scenario.robot)
    labels = "\n".join(image.legend_labels)
    best = fmap.best[0]
    for text in (
        "candidate foothold",
        "no standable stance",
        "base origin",
        f"best stance: feet {', '.join(best.legs)}",
        "lifted foot of the best stance (RH)",
    ):
        assert text in labels, labels
    assert image.panel_titles == ("ramp, seen from above",)
    # without the robot the lifted leg is still named
    plain = render_heatmap(fmap, scenario.terrain, tmp_path / "p.png")
    assert any(label.endswith("RH lifted") for label in plain.legend_labels)


def test_panel_titles_in_words():
    assert panel_title([0, -1, 0], ["left_wall", "left_wall"]) == "left wall, facing -y (right)"
    assert panel_title([0, 0, 1], ["ground", "ramp"]) == "ground, ramp, seen from above"
    assert panel_title([1, 0, 0], ["stones"]) == "stones, facing +x (forward)"
    assert panel_title([0.6, 0.0, 0.8], []).startswith("terrain, facing (+0.60")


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


@pytest.mark.parametrize("fixture", ["rough_map", "incline_map"])
def test_markers_sit_on_their_candidates_in_data_coordinates(fixture, request, tmp_path):
    """The figure itself (captured as it is saved): in the top view every candidate of every
    leg is drawn exactly at its world (x, y) -- a disc in the colour of its own value, or a grey
    cross when no standable stance uses it -- and nothing else is drawn in those colours; the
    reported pixel of each candidate is where the axes put its (x, y)."""
    from matplotlib.collections import PathCollection
    from matplotlib.figure import Figure
    from matplotlib.markers import MarkerStyle

    scenario, fmap = request.getfixturevalue(fixture)
    figures = []
    save = Figure.savefig

    def capture(self, *args, **kwargs):
        figures.append(self)
        return save(self, *args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Figure, "savefig", capture)
        image = render_heatmap(fmap, scenario.terrain, tmp_path / "h.png", robot=scenario.robot)
    (fig,) = figures
    assert len(image.view_axes) == 1 and np.allclose(image.view_axes[0], [0, 0, 1])
    ax = fig.axes[0]
    norm = Normalize(image.vmin, image.vmax)
    # candidates are the scatter layers of size 70 (discs, marker "o") and 40 (crosses, marker
    # "x"); the stars, the base cross, the CoM dot and the lifted-foot triangle differ in size
    # or marker
    discs, crosses = {}, {}
    marker_paths = {
        name: MarkerStyle(name).get_path().transformed(MarkerStyle(name).get_transform())
        for name in ("o", "x")
    }
    for coll in ax.collections:
        if not isinstance(coll, PathCollection) or len(coll.get_sizes()) != 1:
            continue
        size = float(coll.get_sizes()[0])
        name = {70.0: "o", 40.0: "x"}.get(size)
        if name is None or not np.array_equal(coll.get_paths()[0].vertices,
                                               marker_paths[name].vertices):  # fmt: skip
            continue
        layer = {70.0: discs, 40.0: crosses}[size]
        if layer is None:
            continue
        colours = coll.get_facecolors()
        for k, xy in enumerate(np.asarray(coll.get_offsets(), dtype=float)):
            key = (round(float(xy[0]), 9), round(float(xy[1]), 9))
            layer.setdefault(key, []).append(np.asarray(colours[k % len(colours)][:3]))
    height = image.height
    n_candidates = 0
    for leg, candidates in fmap.candidates.items():
        values = image.candidate_values[leg]
        for position, value, pixel in zip(
            candidates.positions, values, image.candidate_pixels[leg], strict=True
        ):
            n_candidates += 1
            key = (round(float(position[0]), 9), round(float(position[1]), 9))
            if np.isfinite(value):
                expected = np.array(matplotlib.colormaps["viridis"](norm(value))[:3])
                drawn = discs.get(key, [])
            else:
                expected = np.array(NO_STANCE_COLOR[:3])
                drawn = crosses.get(key, [])
            assert any(np.allclose(c, expected, atol=1e-9) for c in drawn), (leg, position)
            col, row = ax.transData.transform(position[:2])
            np.testing.assert_allclose(pixel, [col, height - row], atol=1e-6)
    # as many markers as candidates: none drawn anywhere else
    all_values = np.concatenate([v for v in image.candidate_values.values()])
    n_standable = int(np.sum(np.isfinite(all_values)))
    assert sum(len(c) for c in discs.values()) == n_standable
    assert sum(len(c) for c in crosses.values()) == n_candidates - n_standable
