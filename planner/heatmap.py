"""Heat map PNG of a foothold map: candidates coloured by their best margin.

The candidates are grouped by surface orientation (normals within 30 degrees of each other) and
each group gets one panel, viewed along its mean outward normal d: straight from above (d = z)
when the mean normal is within 45 degrees of vertical, else from the wall's normal (the view of a
climber facing a wall). Screen axes: v = the world z (or y for the top view) projected onto the
image plane, u = v x d, so that (u, v, d) is right-handed and d points at the viewer. Panel
titles say what is seen in words: the surfaces' names and where they face ("left wall, facing
-y (right)", "ground, seen from above").

Drawn in each panel: the terrain faces that face the viewer (n . d > 0.2), grey, lighter the
more directly they face the viewer and the nearer they are to it (bumps seen from above show as
light tops; painter's order by depth); every candidate as a disc
coloured by its value, grey crosses for candidates no standable stance uses; each leg's name
beside its candidates; the best stance's support polygon (red) with its support feet (red
stars); in panels seen from above, the best stance's centre of mass (red dot) and the circle of
its CoM margin around it (dashed: how far the CoM can move before the stance has no force
solution, :mod:`planner.com_margin`); the lifted foot of the best stance (white triangle, when
the robot is given); the base origin (black +). A legend names every marker.

Colour: the best margin against slip N (Eq. 24) of the stances using the candidate, on viridis
fitted to the data, ``[min, max]`` of the standable candidates (the scale is written on the
colour bar and returned as :attr:`HeatmapImage.scale_text`). When every standable candidate has
the same margin (level ground needs no friction: N = 1 everywhere) the margin carries no
information, and the colour is the value that then ranks the stances: the largest share of the
load the least-loaded support foot carries, ``max over stances of min_i n_i.F_i / sum_j
n_j.F_j`` (:func:`planner.foothold_map.load_share`, 1/3 at the triangle's centroid, 0 on the
tipping edge); the title says so.

:func:`render_heatmap` returns the pixel position and drawn colour of every candidate, so a test
can read the PNG back and check the candidates are really there.
"""

from __future__ import annotations

import io
import logging
import math
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from planner.errors import PlannerError
from planner.output_files import atomic_write_bytes

__all__ = ["HeatmapImage", "ViewBasis", "panel_title", "render_heatmap", "view_basis"]

logger = logging.getLogger(__name__)

_GROUP_ANGLE = math.radians(30.0)
_TOP_VIEW_ANGLE = math.radians(45.0)
_MAX_PANELS = 4
_MIN_PANEL_SHARE = 0.1
NO_STANCE_COLOR = (0.55, 0.55, 0.55, 1.0)
_UNIFORM = 1e-6  # values closer than this are one value
_UNIFORM_SPAN = 0.02  # colour bar span around a single value


@dataclass(frozen=True)
class HeatmapImage:
    """Where the heat map drew what.

    Attributes:
        path: the PNG written.
        width, height: image size in pixels.
        vmin, vmax: the colour scale is ``Normalize(vmin, vmax)`` on ``viridis`` (fitted to
            the standable candidates' values).
        candidate_pixels: leg -> (R, 2) pixel (column, row) of each candidate's centre, row 0 at
            the top of the PNG.
        candidate_colors: leg -> (R, 4) RGBA colour drawn for each candidate (in 0..1).
        candidate_panels: leg -> (R,) index of the panel the candidate is drawn in.
        view_axes: (P, 3) view direction d of each panel (pointing at the viewer).
        candidate_values: leg -> (R,) the value each candidate is coloured by (-inf: no
            standable stance uses it).
        value_label: what the colour shows (the best margin, or the load share when every
            margin is the same: module docstring).
        scale_text: one line: what the colour shows and its range (the CLI prints it).
        panel_titles: the title of each panel, in words.
        legend_labels: the legend's entries.
    """

    path: Path
    width: int
    height: int
    vmin: float
    vmax: float
    candidate_pixels: dict[str, np.ndarray]
    candidate_colors: dict[str, np.ndarray]
    candidate_panels: dict[str, np.ndarray]
    view_axes: np.ndarray
    candidate_values: dict[str, np.ndarray] | None = None
    value_label: str = ""
    scale_text: str = ""
    panel_titles: tuple[str, ...] = ()
    legend_labels: tuple[str, ...] = ()


class ViewBasis(NamedTuple):
    """Screen axes of a panel (world frame, unit vectors): ``u`` right, ``v`` up, ``d`` towards
    the viewer; ``u = v x d``, so (u, v, d) is right-handed."""

    u: np.ndarray
    v: np.ndarray
    d: np.ndarray


def view_basis(d: np.ndarray) -> ViewBasis:
    """Screen basis (u, v, d) for the view direction d (unit, pointing at the viewer).

    v is the world z projected onto the image plane (world y for a top view), u = v x d.
    """
    d = np.asarray(d, dtype=float)
    d = d / np.linalg.norm(d)
    up = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    if d[2] < -0.9:  # seen from below: keep a right-handed screen
        up = np.array([0.0, -1.0, 0.0])
    v = up - (up @ d) * d
    v /= np.linalg.norm(v)
    u = np.cross(v, d)
    return ViewBasis(u, v, d)


def _panel_axes(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Group unit normals (M, 3) by orientation: (panel index (M,), view axis per panel (P, 3));
    every normal goes to the panel whose axis is nearest."""
    groups: list[np.ndarray] = []
    members: list[list[int]] = []
    for i, n in enumerate(normals):
        for g, axis in enumerate(groups):
            if float(n @ axis) >= math.cos(_GROUP_ANGLE):
                members[g].append(i)
                break
        else:
            groups.append(n.copy())
            members.append([i])
    order = sorted(range(len(groups)), key=lambda g: -len(members[g]))
    # a panel for a group of at least _MIN_PANEL_SHARE of the candidates (the largest group
    # always): a few candidates on the sides of stepping stones join the nearest panel
    big = [g for g in order if len(members[g]) >= _MIN_PANEL_SHARE * len(normals)]
    kept = (big or order[:1])[:_MAX_PANELS]
    axes = []
    for g in kept:
        mean = normals[members[g]].mean(axis=0)
        mean /= max(np.linalg.norm(mean), 1e-12)
        if math.acos(min(1.0, max(-1.0, mean[2]))) <= _TOP_VIEW_ANGLE:
            mean = np.array([0.0, 0.0, 1.0])
        axes.append(mean)
    axes_array = np.array(axes)
    index = np.argmax(normals @ axes_array.T, axis=1) if len(normals) else np.zeros(0, int)
    return index, axes_array


def _best_load_share(foothold_map: Any, leg: str) -> np.ndarray:
    """Per candidate of ``leg``: the largest load share of any standable stance using it."""
    from planner.foothold_map import load_share

    best = np.full(len(foothold_map.candidates[leg]), -np.inf)
    for smap in foothold_map.maps:
        if leg not in smap.support_legs or len(smap) == 0:
            continue
        share = np.where(smap.standable, load_share(smap, foothold_map.candidates), -np.inf)
        np.maximum.at(best, smap.combos[:, smap.support_legs.index(leg)], share)
    return best


def _colour_values(foothold_map: Any, legs: list[str]) -> tuple[np.ndarray, str, str]:
    """(values per candidate, colour bar label, note) -- see the module docstring."""
    margins = np.concatenate([foothold_map.best_margin[leg] for leg in legs])
    finite = np.isfinite(margins)
    label = "best margin against slip N (Eq. 24)"
    if not np.any(finite) or float(np.ptp(margins[finite])) > _UNIFORM:
        return margins, label, ""
    value = float(margins[finite][0])
    shares = np.concatenate([_best_load_share(foothold_map, leg) for leg in legs])
    shares = np.where(finite, shares, -np.inf)
    ok = np.isfinite(shares)
    if np.any(ok) and float(np.ptp(shares[ok])) > _UNIFORM:
        return (
            shares,
            "load share of the least-loaded foot (best stance)",
            f"margin N = {value:.3f} at every standable candidate; colour: the load share "
            "that ranks them (1/3 centred, 0 tipping)",
        )
    return margins, label, f"margin N = {value:.3f} at every standable candidate"


def _facing(d: np.ndarray) -> str:
    """Where a panel's surfaces face, in words (world axes; the robot walks along +x)."""
    if d[2] > 0.99:
        return "seen from above"
    words = {
        (0, 1): "facing +x (forward)",
        (0, -1): "facing -x (back)",
        (1, 1): "facing +y (left)",
        (1, -1): "facing -y (right)",
        (2, -1): "facing down",
    }
    i = int(np.argmax(np.abs(d)))
    if abs(d[i]) > 0.9:
        return words.get((i, 1 if d[i] > 0 else -1), "facing up")
    return "facing (" + ", ".join(f"{x:+.2f}" for x in d) + ")"


def panel_title(d: np.ndarray, surfaces: Sequence[str]) -> str:
    """``"left wall, facing -y (right)"``: the surfaces seen in a panel and where they face."""
    names = ", ".join(dict.fromkeys(name.replace("_", " ") for name in surfaces)) or "terrain"
    return f"{names}, {_facing(np.asarray(d, dtype=float))}"


def render_heatmap(
    foothold_map: Any,
    terrain: Any,
    path: str | Path,
    title: str | None = None,
    dpi: int = 100,
    panel_size: tuple[float, float] = (6.0, 5.5),
    robot: Any = None,
) -> HeatmapImage:
    """Write the heat map of ``foothold_map`` over ``terrain`` to the PNG ``path``.

    ``robot`` (a :class:`robots.Robot`, optional) places the best stance's lifted foot.
    """
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    path = Path(path)
    legs = [leg for leg, c in foothold_map.candidates.items() if len(c)]
    if not legs:
        raise PlannerError("the foothold map has no candidate footholds to draw")
    positions = np.concatenate([foothold_map.candidates[leg].positions for leg in legs])
    normals = np.concatenate([foothold_map.candidates[leg].normals for leg in legs])
    surfaces = [name for leg in legs for name in foothold_map.candidates[leg].surfaces]
    values, value_label, note = _colour_values(foothold_map, legs)
    owner = np.concatenate(
        [np.full(len(foothold_map.candidates[leg]), i) for i, leg in enumerate(legs)]
    )
    panel_of, axes = _panel_axes(normals)
    finite = np.isfinite(values)
    if np.any(finite):
        vmin, vmax = float(np.min(values[finite])), float(np.max(values[finite]))
    else:
        vmin, vmax = 0.0, 1.0
    if vmax - vmin <= _UNIFORM:  # one value: a colour bar around it
        vmin, vmax = vmin - 0.5 * _UNIFORM_SPAN, vmax + 0.5 * _UNIFORM_SPAN
    norm = Normalize(vmin, vmax)
    cmap = matplotlib.colormaps["viridis"]
    colors = np.array(
        [cmap(norm(m)) if math.isfinite(m) else NO_STANCE_COLOR for m in values], dtype=float
    )
    best = foothold_map.best[0] if foothold_map.best else None
    base = np.asarray(foothold_map.base_pose.position, dtype=float)
    lifted = _lifted_foot(robot, best)

    n_panels = len(axes)
    width_in = max(panel_size[0] * n_panels + 1.4, 10.0)  # room for the legend and the note
    fig = Figure(figsize=(width_in, panel_size[1] + 1.6), dpi=dpi)
    FigureCanvasAgg(fig)  # no pyplot: no global figure state, nothing to close
    grid = fig.add_gridspec(
        1, n_panels + 1, width_ratios=[1.0] * n_panels + [0.05], bottom=0.24, top=0.86
    )
    pixel_uv: list[tuple[Any, np.ndarray]] = []
    titles = []
    for p, d in enumerate(axes):
        ax = fig.add_subplot(grid[0, p])
        u, v, d = view_basis(d)
        members = np.flatnonzero(panel_of == p)
        uv = np.stack([positions[members] @ u, positions[members] @ v], axis=1)
        extra = [uv]
        if best is not None:
            extra.append(np.stack([best.positions @ u, best.positions @ v], axis=1))
        extra.append(np.array([[base @ u, base @ v]]))
        pts = np.concatenate(extra)
        lo = pts.min(axis=0) - 0.15
        hi = pts.max(axis=0) + 0.15
        _draw_terrain(ax, terrain, u, v, d, lo, hi, PolyCollection)
        standable = members[np.isfinite(values[members])]
        blocked = members[~np.isfinite(values[members])]
        if blocked.size:
            ax.scatter(
                positions[blocked] @ u,
                positions[blocked] @ v,
                marker="x",
                s=40,
                c=[NO_STANCE_COLOR],
                linewidths=1.5,
                zorder=3,
            )
        if standable.size:
            ax.scatter(
                positions[standable] @ u,
                positions[standable] @ v,
                s=70,
                c=colors[standable],
                edgecolors="none",
                zorder=4,
            )
        centre = np.array([base @ u, base @ v])
        for i, leg in enumerate(legs):  # the leg's name beside its candidates, away from the base
            mine = members[owner[members] == i]
            if mine.size == 0:
                continue
            xy = np.stack([positions[mine] @ u, positions[mine] @ v], axis=1)
            mid = xy.mean(axis=0)
            away = mid - centre
            away = away / max(float(np.linalg.norm(away)), 1e-9)
            reach = float(np.max(np.linalg.norm(xy - mid, axis=1)))
            ax.annotate(
                leg,
                mid + away * (reach + 0.025),
                ha="center",
                va="center",
                fontsize=10,
                fontweight="bold",
                color="black",
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8},
                zorder=8,
            )
        if best is not None:
            bu, bv = best.positions @ u, best.positions @ v
            # the support polygon goes under the candidates (they stay readable), its feet on top
            ax.fill(bu, bv, facecolor="none", edgecolor="red", linewidth=1.5, zorder=2)
            ax.scatter(bu, bv, marker="*", s=110, c="red", edgecolors="white", zorder=6)
            ring = _com_ring(best, d)
            if ring is not None:  # how far the CoM may move horizontally (panels seen from above)
                ax.plot(ring @ u, ring @ v, color="red", linestyle="--", linewidth=1.0, zorder=5)
                centre = best.evaluation.com_in_world
                ax.scatter([centre @ u], [centre @ v], marker=".", s=40, c="red", zorder=6)
        if lifted is not None and p == _panel_of_leg(panel_of, owner, legs, best.swing_leg):
            ax.scatter(
                [lifted @ u], [lifted @ v], marker="v", s=90, c="white", edgecolors="red",
                linewidths=1.5, zorder=7,
            )  # fmt: skip
        ax.scatter([base @ u], [base @ v], marker="+", s=140, c="black", zorder=6)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(_axis_label(u))
        ax.set_ylabel(_axis_label(v))
        titles.append(panel_title(d, [surfaces[i] for i in members]))
        ax.set_title(titles[-1], fontsize=10)
        pixel_uv.append((ax, members))
    cax = fig.add_subplot(grid[0, n_panels])
    bar = fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), cax=cax)
    bar.set_label(value_label)
    if np.any(finite):
        lo_v, hi_v = float(np.min(values[finite])), float(np.max(values[finite]))
        ticks = [lo_v] if hi_v - lo_v <= _UNIFORM else list(np.linspace(lo_v, hi_v, 5))
        bar.set_ticks(ticks)
        bar.set_ticklabels([f"{t:.3f}" for t in ticks])
        scale_text = f"{value_label}: {lo_v:.3f} (dark) to {hi_v:.3f} (yellow)"
    else:
        scale_text = f"{value_label}: no standable candidate"
    if note:
        scale_text += f" ({note})"
    sampled = getattr(foothold_map, "stances_total", 0) > foothold_map.evaluated
    handles, labels = _legend(best, lifted is not None, Line2D, sampled)
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=9, frameon=False)
    swing = foothold_map.swing_leg or "each leg in turn"
    heading = title or f"{foothold_map.robot_name}: {foothold_map.evaluated} stances, swing {swing}"
    if sampled:
        heading += f" (a sample of {foothold_map.stances_total:,})"
    wrapped = textwrap.fill(note, width=int(11 * width_in)) if note else ""
    fig.suptitle(heading + (f"\n{wrapped}" if wrapped else ""), fontsize=11)
    buffer = io.BytesIO()
    fig.savefig(buffer, dpi=dpi, format="png")  # draws the figure: the transforms below hold
    width, height = fig.canvas.get_width_height()
    pixels = np.zeros((len(positions), 2))
    for p, (ax, members) in enumerate(pixel_uv):
        u, v, _ = view_basis(axes[p])
        xy = ax.transData.transform(
            np.stack([positions[members] @ u, positions[members] @ v], axis=1)
        )
        pixels[members, 0] = xy[:, 0]
        pixels[members, 1] = height - xy[:, 1]
    atomic_write_bytes(path, buffer.getvalue())
    logger.info("heat map written to %s", path)
    per_leg = {leg: owner == i for i, leg in enumerate(legs)}
    return HeatmapImage(
        path=path,
        width=int(width),
        height=int(height),
        vmin=float(norm.vmin),
        vmax=float(norm.vmax),
        candidate_pixels={leg: pixels[mask] for leg, mask in per_leg.items()},
        candidate_colors={leg: colors[mask] for leg, mask in per_leg.items()},
        candidate_panels={leg: panel_of[mask] for leg, mask in per_leg.items()},
        view_axes=axes,
        candidate_values={leg: values[mask] for leg, mask in per_leg.items()},
        value_label=value_label,
        scale_text=scale_text,
        panel_titles=tuple(titles),
        legend_labels=tuple(labels),
    )


def _com_ring(best: Any, d: np.ndarray) -> np.ndarray | None:
    """(64, 3) the horizontal circle of radius ``best.com_margin`` around the best stance's CoM
    (the CoM may move that far before the stance loses its force solution), for a panel seen
    from above (view direction d within 60 degrees of vertical); None otherwise."""
    if best is None or best.com_margin is None or best.evaluation is None:
        return None
    if abs(float(np.asarray(d, dtype=float) @ np.array([0.0, 0.0, 1.0]))) < 0.5:
        return None
    centre = np.asarray(best.evaluation.com_in_world, dtype=float)
    t = np.linspace(0.0, 2.0 * np.pi, 64)
    circle = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=1)
    return centre + float(best.com_margin) * circle


def _lifted_foot(robot: Any, best: Any) -> np.ndarray | None:
    """World position of the best stance's lifted foot (None without a robot or a best)."""
    if robot is None or best is None or best.swing_leg is None:
        return None
    import robots

    feet = robots.foot_positions_in_world(robot, best.q)
    return np.asarray(feet[list(robot.leg_names).index(best.swing_leg)], dtype=float)


def _panel_of_leg(panel_of: np.ndarray, owner: np.ndarray, legs: list[str], leg: str) -> int:
    """The panel most of ``leg``'s candidates are drawn in (the first panel when it has none)."""
    if leg not in legs:
        return 0
    mine = panel_of[owner == legs.index(leg)]
    return int(np.bincount(mine).argmax()) if mine.size else 0


def _legend(best: Any, lifted: bool, Line2D: Any, sampled: bool) -> tuple[list[Any], list[str]]:
    """Handles and labels naming every marker drawn."""
    handles = [
        Line2D([], [], marker="o", ls="", ms=8, mfc="#5ec962", mec="none"),
        Line2D([], [], marker="x", ls="", ms=7, mec=NO_STANCE_COLOR, mew=1.5),
        Line2D([], [], marker="+", ls="", ms=10, mec="black", mew=1.5),
    ]
    labels = [
        "candidate foothold (colour: best stance using it)",
        "candidate no standable stance uses" + (" (of the sample)" if sampled else ""),
        "base origin",
    ]
    if best is not None:
        legs = ", ".join(best.legs)
        handles += [
            Line2D([], [], marker="*", ls="-", color="red", ms=11, mec="white"),
        ]
        labels += [
            f"best stance: feet {legs}, support polygon (margin {best.min_margin:.3f})",
        ]
        if lifted:
            handles.append(Line2D([], [], marker="v", ls="", ms=9, mfc="white", mec="red", mew=1.5))
            labels.append(f"lifted foot of the best stance ({best.swing_leg})")
        elif best.swing_leg is not None:
            labels[-1] += f", {best.swing_leg} lifted"
        if best.com_margin is not None and best.evaluation is not None:
            handles.append(Line2D([], [], marker=".", ls="--", color="red", ms=8, lw=1.0))
            labels.append(
                f"its CoM and CoM margin {best.com_margin * 1000:.1f} mm (seen from above)"
            )
    return handles, labels


def _axis_label(axis: np.ndarray) -> str:
    names = "xyz"
    i = int(np.argmax(np.abs(axis)))
    if abs(axis[i]) > 0.99:
        return f"{'-' if axis[i] < 0 else ''}{names[i]} (m)"
    return f"{np.round(axis, 2).tolist()} (m)"


def _draw_terrain(ax, terrain, u, v, d, lo, hi, PolyCollection) -> None:
    """Terrain faces facing the viewer inside the panel, grey shaded by n . d (painter's order:
    nearer faces drawn last)."""
    if terrain is None:
        return
    polygons = []
    depths = []
    facings = []
    for _, vertices, faces in terrain.meshes():
        vertices = np.asarray(vertices, dtype=float)
        faces = np.asarray(faces, dtype=int)
        if faces.size == 0:
            continue
        tri = vertices[faces]  # (F, 3, 3)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(n, axis=1)
        ok = length > 1e-12
        facing = np.zeros(len(faces), dtype=bool)
        facing[ok] = (n[ok] @ d) / length[ok] > 0.2
        tu = tri @ u
        tv = tri @ v
        inside = (
            (tu.max(axis=1) >= lo[0])
            & (tu.min(axis=1) <= hi[0])
            & (tv.max(axis=1) >= lo[1])
            & (tv.min(axis=1) <= hi[1])
        )
        keep = facing & inside
        if not np.any(keep):
            continue
        polygons.append(np.stack([tu[keep], tv[keep]], axis=2))
        depths.append((tri[keep] @ d).mean(axis=1))
        facings.append((n[keep] @ d) / length[keep])
    if not polygons:
        return
    polys = np.concatenate(polygons)
    depth = np.concatenate(depths)
    facing = np.concatenate(facings)
    order = np.argsort(depth, kind="stable")
    span = float(np.ptp(depth)) if depth.size else 0.0
    if span > 1e-3:  # relief: nearer the viewer (higher, for the top view) is lighter
        shade = (0.55 + 0.2 * facing + 0.2 * (depth - depth.min()) / span)[order]
    else:
        shade = (0.62 + 0.3 * facing)[order]  # Lambert-like: faces seen head-on are lightest
    facecolors = np.stack([shade, shade, shade, np.ones_like(shade)], axis=1)
    # edges in the face colour hide the hairline seams between adjacent triangles
    ax.add_collection(
        PolyCollection(
            polys[order], facecolors=facecolors, edgecolors=facecolors, linewidths=0.6, zorder=1
        )
    )
