"""Terrain-wide foothold maps: the region, the per-base reduction against the maps built one by
one, the analytic margins of flat ground and of the incline's ramp, Dask chunks, the heat map."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from distributed import Client
from PIL import Image

from planner import cli
from planner.errors import FootholdMapError
from planner.foothold_map import build_foothold_map
from planner.stance import StanceEvaluator
from planner.terrain_map import (
    TERRAIN_MAP_FORMAT,
    MapOptions,
    build_terrain_map,
    read_bases,
    region_grid,
    render_terrain_heatmap,
)
from robots import BasePose
from scenarios import load_scenario, settle_on_terrain

# light maps: few candidates per leg, no collision re-check
LIGHT = MapOptions(radius=0.06, max_candidates=5, n_best=2, check_collisions=False)


def test_region_grid_order_and_bounds():
    xy, shape = region_grid(0.0, -0.1, 0.3, 0.1, 0.1)
    assert shape == (3, 4)
    assert xy.shape == (12, 2)
    np.testing.assert_allclose(xy[:4], [[0.0, -0.1], [0.1, -0.1], [0.2, -0.1], [0.3, -0.1]])
    np.testing.assert_allclose(xy[4], [0.0, 0.0], atol=1e-15)  # y outer, x inner
    assert region_grid(1.0, 2.0, 1.0, 2.0, 0.5)[1] == (1, 1)
    for bad in [(0, 0, -1, 1, 0.1), (0, 0, 1, 1, 0.0), (0, 0, math.nan, 1, 0.1)]:
        with pytest.raises(FootholdMapError):
            region_grid(*bad)
    with pytest.raises(FootholdMapError, match="too large"):
        region_grid(0, 0, 100, 100, 0.01)


def test_read_bases(tmp_path):
    path = tmp_path / "b.json"
    path.write_text("[[0.1, 0.2], [0.3, -0.4]]")
    np.testing.assert_array_equal(read_bases(path), [[0.1, 0.2], [0.3, -0.4]])
    cases = [("[[1, 2, 3]]", "list of \\[x, y\\]"), ("{", "cannot read"), ("[]", "non-empty")]
    for text, message in cases:
        path.write_text(text)
        with pytest.raises(FootholdMapError, match=message):
            read_bases(path)


def test_each_base_is_the_foothold_map_built_one_by_one():
    """Flat ground, mu 0.8: at every settled base the best reachable margin is 1 (a stance
    whose CoM is inside its support triangle carries the weight with vertical forces, on the
    cone axes, Eq. 24 gives N = 1); off the terrain nothing is settled."""
    bases = np.array([[0.0, 0.0], [0.1, 0.05], [5.0, 0.0]])
    tmap = build_terrain_map("flat", bases, options=LIGHT, chunk_size=2)
    assert tmap.chunks == 2 and tmap.workers == 1
    assert [b.xy for b in tmap.bases] == [tuple(b) for b in bases]
    off = tmap.bases[2]
    assert off.position is None and off.best_margin is None and off.evaluated == 0
    assert off.reason.startswith("not settled: no terrain below the foot")
    scenario = load_scenario("flat")
    evaluator = StanceEvaluator.from_scenario(scenario)
    merged: dict[tuple, float | None] = {}
    for xy, score in zip(bases[:2], tmap.bases[:2], strict=True):
        settled = settle_on_terrain(scenario.robot, scenario.terrain, xy)
        np.testing.assert_allclose(score.position, settled.base_pose.position, atol=1e-12)
        direct = build_foothold_map(
            evaluator,
            BasePose(settled.base_pose.position, settled.base_pose.quaternion),
            spacing=scenario.settings.foothold_spacing,
            radius=LIGHT.radius,
            max_candidates=LIGHT.max_candidates,
            n_best=LIGHT.n_best,
            verify_best=False,
        )
        assert score.evaluated == direct.evaluated == 4 * 5**3
        per_leg = {
            m.swing_leg: float(np.max(np.where(m.standable, m.min_margin, -np.inf)))
            for m in direct.maps
        }
        assert score.per_swing == pytest.approx(per_leg, abs=0)
        assert score.best_margin == max(per_leg.values()) == pytest.approx(1.0, abs=1e-9)
        assert score.worst_leg_margin == min(per_leg.values())
        assert score.best == tuple(b.to_dict() for b in direct.best)
        for c in direct.to_dict()["candidates"]:
            key = (c["leg"], *np.round(c["position"], 6))
            old = merged.get(key)
            new = c["best_margin"]
            merged[key] = new if old is None else (old if new is None else max(old, new))
    # merged candidates: the best over the maps each appears in
    got = {(c["leg"], *np.round(c["position"], 6)): c["best_margin"] for c in tmap.candidates}
    assert got == merged
    assert sum(c["maps"] for c in tmap.candidates) == 2 * 4 * 5
    assert tmap.evaluated == 2 * 4 * 5**3


def test_incline_margin_is_the_analytic_ramp_margin():
    """On the incline's ramp (22 degrees, mu 0.65) the best forces are vertical, 22 degrees off
    every normal: N = 1 - 22 deg / atan(0.65) for every standable stance on the ramp."""
    scenario = load_scenario("incline")
    ramp = next(s for s in scenario.terrain.surfaces if s.mu == 0.65)
    assert ramp.mu == 0.65
    tmap = build_terrain_map(
        "incline", np.array([[0.6, 0.0]]), options=MapOptions(radius=0.05, max_candidates=4,
        swing_legs=("LF",), check_collisions=False),
    )  # fmt: skip
    expected = 1.0 - math.radians(22.0) / math.atan(0.65)
    (base,) = tmap.bases
    assert base.best_margin == pytest.approx(expected, abs=1e-6)
    assert set(base.per_swing) == {"LF"}


def test_dask_chunks_give_the_same_map(dask_cluster, tmp_path):
    bases, shape = region_grid(0.0, -0.05, 0.1, 0.05, 0.1)
    local = build_terrain_map("flat", bases, options=LIGHT, grid_shape=shape)
    with Client(dask_cluster) as client:
        seen = []
        remote = build_terrain_map(
            "flat", bases, options=LIGHT, grid_shape=shape, client=client, chunk_size=1,
            progress=lambda done, total: seen.append((done, total)),
        )  # fmt: skip
    assert remote.chunks == 4 and remote.workers == 2
    assert seen[-1] == (4, 4) and len(seen) == 4

    def strip(d):
        d = dict(d)
        for k in ("seconds", "stances_per_second", "chunks", "workers"):
            d.pop(k)
        for b in d["bases"]:
            b.pop("seconds")
        return d

    assert strip(remote.to_dict()) == strip(local.to_dict())
    assert remote.to_dict()["format"] == TERRAIN_MAP_FORMAT
    # the heat map: each grid cell is drawn in its margin's colour (read back from the PNG)
    scenario = load_scenario("flat")
    image = render_terrain_heatmap(remote, scenario.terrain, tmp_path / "heatmap.png")
    png = np.asarray(Image.open(image.path).convert("RGBA"), dtype=float) / 255.0
    assert png.shape[:2] == (image.height, image.width)
    for (col, row), color in zip(image.base_pixels, image.base_colors, strict=True):
        drawn = png[round(row), round(col)]
        # cells are drawn at alpha 0.9 over the terrain's grey
        assert np.allclose(drawn[:3], color[:3], atol=0.12), (drawn, color)


def test_score_region_command(dask_cluster, tmp_path, capsys):
    out = tmp_path / "region"
    args = [
        "score", "flat", "--region", "0,0,0.1,0", "--step", "0.1", "--max-candidates", "4",
        "--radius", "0.05", "--no-collisions", "--swing", "LF", "--out", str(out),
        "--scheduler", dask_cluster.scheduler_address, "--chunk", "1",
    ]  # fmt: skip
    assert cli.main(args) == 0
    printed = capsys.readouterr().out
    assert "flat: 2 base positions, 128 stances" in printed
    data = json.loads((out / "footholds.json").read_text())
    assert data["format"] == TERRAIN_MAP_FORMAT and data["grid_shape"] == [1, 2]
    assert [b["best_margin"] for b in data["bases"]] == pytest.approx([1.0, 1.0], abs=1e-9)
    assert (out / "heatmap.png").stat().st_size > 0
    assert cli.main(["score", "flat", "--region", "0,0,1"]) == 2
    assert "--region must be XMIN,YMIN,XMAX,YMAX" in capsys.readouterr().err


def test_best_com_margin_is_the_distance_to_the_support_triangle_on_flat_ground():
    """Flat ground, mu 0.8, gravity only: the feasible CoM region of a 3-contact stance is the
    vertical prism over its support triangle (the light Solo-12's torque limits do not bind), so
    the CoM margin of each best stance is the horizontal distance from the CoM to the nearest
    edge. The CoM comes from the stance's own wrench: M_W = c x (0, 0, -W) gives
    c_x = M_y / W, c_y = -M_x / W."""
    options = MapOptions(radius=0.06, max_candidates=4, n_best=3, check_collisions=True)
    (base,) = build_terrain_map("flat", np.array([[0.0, 0.0]]), options=options).bases
    assert base.best, "no best stance"
    distances = []
    for entry in base.best:
        force, moment = np.array(entry["wrench"]["force"]), np.array(entry["wrench"]["moment"])
        weight = -force[2]
        com = np.array([moment[1] / weight, -moment[0] / weight])
        feet = np.array([c["position"][:2] for c in entry["contacts"]])
        edges = []
        for i in range(3):
            a, b = feet[i], feet[(i + 1) % 3]
            t = np.clip(np.dot(com - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
            edges.append(np.linalg.norm(com - (a + t * (b - a))))
        distances.append(min(edges))
    assert base.best_com_margin == pytest.approx(max(distances), abs=2e-4)  # certified to 1e-4 m
