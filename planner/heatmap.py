"""Heat map PNG of a foothold map: candidates coloured by their best margin.

The candidates are grouped by surface orientation (normals within 30 degrees of each other) and
each group gets one panel, viewed along its mean outward normal d: straight from above (d = z)
when the mean normal is within 45 degrees of vertical, else from the wall's normal (the view of a
climber facing a wall). Screen axes: v = the world z (or y for the top view) projected onto the
image plane, u = v x d, so that (u, v, d) is right-handed and d points at the viewer.

Drawn in each panel: the terrain faces that face the viewer (n . d > 0.2), grey, lighter the
more directly they face the viewer (painter's order by depth); every candidate as a disc
coloured by its best margin (viridis, ``0 .. max``), grey crosses for candidates no standable
stance uses; the best stance's support polygon (red) with its contacts (red stars) and the base
origin (black +).

:func:`render_heatmap` returns the pixel position and drawn colour of every candidate, so a test
can read the PNG back and check the candidates are really there.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from planner.errors import PlannerError

__all__ = ["HeatmapImage", "ViewBasis", "render_heatmap", "view_basis"]

logger = logging.getLogger(__name__)

_GROUP_ANGLE = math.radians(30.0)
_TOP_VIEW_ANGLE = math.radians(45.0)
_MAX_PANELS = 4
NO_STANCE_COLOR = (0.55, 0.55, 0.55, 1.0)


@dataclass(frozen=True)
class HeatmapImage:
    """Where the heat map drew what.

    Attributes:
        path: the PNG written.
        width, height: image size in pixels.
        vmax: the colour scale is ``Normalize(0, vmax)`` on ``viridis``.
        candidate_pixels: leg -> (R, 2) pixel (column, row) of each candidate's centre, row 0 at
            the top of the PNG.
        candidate_colors: leg -> (R, 4) RGBA colour drawn for each candidate (in 0..1).
        candidate_panels: leg -> (R,) index of the panel the candidate is drawn in.
        view_axes: (P, 3) view direction d of each panel (pointing at the viewer).
    """

    path: Path
    width: int
    height: int
    vmax: float
    candidate_pixels: dict[str, np.ndarray]
    candidate_colors: dict[str, np.ndarray]
    candidate_panels: dict[str, np.ndarray]
    view_axes: np.ndarray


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
    """Group unit normals (M, 3) by orientation: (group index (M,), view axis per group (P, 3))."""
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
    kept = order[:_MAX_PANELS]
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


def render_heatmap(
    foothold_map: Any,
    terrain: Any,
    path: str | Path,
    title: str | None = None,
    dpi: int = 100,
    panel_size: tuple[float, float] = (6.0, 5.5),
) -> HeatmapImage:
    """Write the heat map of ``foothold_map`` over ``terrain`` to the PNG ``path``."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    path = Path(path)
    legs = [leg for leg, c in foothold_map.candidates.items() if len(c)]
    if not legs:
        raise PlannerError("the foothold map has no candidate footholds to draw")
    positions = np.concatenate([foothold_map.candidates[leg].positions for leg in legs])
    normals = np.concatenate([foothold_map.candidates[leg].normals for leg in legs])
    margins = np.concatenate([foothold_map.best_margin[leg] for leg in legs])
    owner = np.concatenate(
        [np.full(len(foothold_map.candidates[leg]), i) for i, leg in enumerate(legs)]
    )
    panel_of, axes = _panel_axes(normals)
    finite = np.isfinite(margins)
    vmax = float(np.max(margins[finite])) if np.any(finite) else 1.0
    vmax = max(vmax, 1e-3)
    norm = Normalize(0.0, vmax)
    cmap = matplotlib.colormaps["viridis"]
    colors = np.array(
        [cmap(norm(m)) if math.isfinite(m) else NO_STANCE_COLOR for m in margins], dtype=float
    )
    best = foothold_map.best[0] if foothold_map.best else None
    base = np.asarray(foothold_map.base_pose.position, dtype=float)

    n_panels = len(axes)
    fig = Figure(figsize=(panel_size[0] * n_panels + 1.2, panel_size[1]), dpi=dpi)
    FigureCanvasAgg(fig)  # no pyplot: no global figure state, nothing to close
    grid = fig.add_gridspec(1, n_panels + 1, width_ratios=[1.0] * n_panels + [0.05])
    pixel_uv: list[tuple[Any, np.ndarray]] = []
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
        standable = members[np.isfinite(margins[members])]
        blocked = members[~np.isfinite(margins[members])]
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
        if best is not None:
            bu, bv = best.positions @ u, best.positions @ v
            # the support polygon goes under the candidates (they stay readable), its feet on top
            ax.fill(bu, bv, facecolor="none", edgecolor="red", linewidth=1.5, zorder=2)
            ax.scatter(bu, bv, marker="*", s=90, c="red", edgecolors="none", zorder=6)
            for leg, x, y in zip(best.legs, bu, bv, strict=True):
                ax.annotate(
                    leg,
                    (x, y),
                    textcoords="offset points",
                    xytext=(6, 6),
                    fontsize=8,
                    color="red",
                    zorder=7,
                )
        ax.scatter([base @ u], [base @ v], marker="+", s=120, c="black", zorder=6)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(_axis_label(u))
        ax.set_ylabel(_axis_label(v))
        view = "top view" if d[2] > 0.99 else f"view from normal {np.round(d, 2).tolist()}"
        ax.set_title(view, fontsize=9)
        pixel_uv.append((ax, members))
    cax = fig.add_subplot(grid[0, n_panels])
    fig.colorbar(
        matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), cax=cax, label="best margin N (Eq. 24)"
    )
    swing = foothold_map.swing_leg or "each leg"
    fig.suptitle(
        title or f"{foothold_map.robot_name}: {foothold_map.evaluated} stances, swing {swing}",
        fontsize=11,
    )
    fig.canvas.draw()
    width, height = fig.canvas.get_width_height()
    pixels = np.zeros((len(positions), 2))
    for p, (ax, members) in enumerate(pixel_uv):
        u, v, _ = view_basis(axes[p])
        xy = ax.transData.transform(
            np.stack([positions[members] @ u, positions[members] @ v], axis=1)
        )
        pixels[members, 0] = xy[:, 0]
        pixels[members, 1] = height - xy[:, 1]
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    logger.info("heat map written to %s", path)
    per_leg = {leg: owner == i for i, leg in enumerate(legs)}
    return HeatmapImage(
        path=path,
        width=int(width),
        height=int(height),
        vmax=vmax,
        candidate_pixels={leg: pixels[mask] for leg, mask in per_leg.items()},
        candidate_colors={leg: colors[mask] for leg, mask in per_leg.items()},
        candidate_panels={leg: panel_of[mask] for leg, mask in per_leg.items()},
        view_axes=axes,
    )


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
    shade = (0.62 + 0.3 * facing)[order]  # Lambert-like: faces seen head-on are lightest
    facecolors = np.stack([shade, shade, shade, np.ones_like(shade)], axis=1)
    # edges in the face colour hide the hairline seams between adjacent triangles
    ax.add_collection(
        PolyCollection(
            polys[order], facecolors=facecolors, edgecolors=facecolors, linewidths=0.6, zorder=1
        )
    )
