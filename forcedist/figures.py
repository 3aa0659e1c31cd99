"""Figures of the solution space: the force space graph (Figs. 2, 3, 7-10) and the solution volume
(Fig. 6).

Built on :class:`matplotlib.figure.Figure` with the Agg canvas (no pyplot, no global state). The
artists carry ``gid`` values so that tests and tools can find them:

- ``"conic-E_C1"``, ``"conic-E_C2"``, ``"conic-E_C3"``: the physical region of each conic
  (filled polygon), ``"conic-E_Ci-boundary"`` its outline;
- ``"solution-P1"``, ``"solution-P2"``, ``"solution-P3"``: the points of a solution;
- ``"sweep-interval"``: the interval of Eq. (20) on the F_C1a axes (Fig. 7);
- ``"sweep-line-E_C1"``, ``"sweep-line-E_C2"``: the sweep value F_C1a = t in the E_C1 and E_C2
  panels, ``"parallelogram"``: its (F_C2b, F_C3g) rectangle in the E_C3 panel (Figs. 8, 9);
- ``"solution-volume"`` (3-D scatter of points inside all three conics) and
  ``"solution-point"`` in :func:`solution_volume`.

Panels: E_C1 in (F_C3g, F_C1a), E_C2 in (F_C1a, F_C2b), E_C3 in (F_C2b, F_C3g) (x, y).

Notation: by default the paper's (contacts C1, C2, C3, no unit). ``names=("LF", "RF", "RH")``
writes the contacts' names instead (E*_LF, F_LF,alpha ...) and ``unit="N"`` adds the force unit
to every axis and value; the ``gid`` values stay the paper's.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon, Rectangle

from forcedist.component_frame import CONIC_VARIABLES
from forcedist.conics import Conic, Interval
from forcedist.errors import ShapeError
from forcedist.result import ForceDistribution
from forcedist.solution_space import SolutionSpace

__all__ = ["SavedFigure", "force_space_graph", "save_figure", "solution_volume"]

_COLORS = ("tab:blue", "tab:orange", "tab:green")
_GREEK = {"F_C1a": (0, r"\alpha"), "F_C2b": (1, r"\beta"), "F_C3g": (2, r"\gamma")}


class _Notation(NamedTuple):
    """How contacts and forces are written: the paper's C1..C3, or names and a unit."""

    names: tuple[str, str, str] | None = None
    unit: str | None = None

    def contact(self, i: int) -> str:
        """Math-text subscript of contact i (0-based): ``C1`` or ``\\mathrm{LF}``."""
        if self.names is None:
            return f"C{i + 1}"
        return r"\mathrm{" + str(self.names[i]).replace("_", r"\_") + "}"

    def param(self, var: str, with_unit: bool = True) -> str:
        """``$F_{C1\\alpha}$`` or ``$F_{\\mathrm{LF},\\alpha}$ (N)`` for a parameter name."""
        i, greek = _GREEK[var]
        sep = "" if self.names is None else ","
        text = f"$F_{{{self.contact(i)}{sep}{greek}}}$"
        return f"{text} ({self.unit})" if with_unit and self.unit else text

    def value(self, x: float) -> str:
        return f"{x:.3f}" + (f" {self.unit}" if self.unit else "")

    def conic(self, i: int, star: bool) -> str:
        return f"E^*_{{{self.contact(i)}}}" if star else f"E_{{{self.contact(i)}}}"


def _notation(names, unit) -> _Notation:
    if names is not None:
        names = tuple(str(n) for n in names)
        if len(names) != 3:
            raise ShapeError(f"names must name the 3 contacts, got {len(names)}: {names}")
    return _Notation(names, unit)


def _parameters(solution) -> np.ndarray | None:
    """p = (F_C1a, F_C2b, F_C3g) of a solution given as p or as a ForceDistribution."""
    if solution is None:
        return None
    if isinstance(solution, ForceDistribution):
        if not solution.feasible or "parameters" not in solution.extras:
            return None
        return np.asarray(solution.extras["parameters"], dtype=float)
    p = np.asarray(solution, dtype=float)
    if p.shape != (3,):
        raise ShapeError(f"a solution is p of shape (3,) or a ForceDistribution, got {p.shape}")
    return p


def _parameter_projections(space: SolutionSpace, j: int) -> list[Interval]:
    """Projections on parameter p[j] of the two conics that involve it (clipped to the force
    bound): E_Ci's projection on its x axis where ``CONIC_VARIABLES[i][0] == j``, on y where
    ``CONIC_VARIABLES[i][1] == j``."""
    intervals = []
    for i, (jx, jy) in enumerate(CONIC_VARIABLES):
        if jx == j:
            intervals.append(space.conics[i].projection(0, space.force_bound))
        if jy == j:
            intervals.append(space.conics[i].projection(1, space.force_bound))
    return intervals


def _view(interval: Interval, center: float, half_width: float) -> tuple[float, float]:
    """A finite view range: the interval if bounded and not empty, else around ``center``."""
    if not interval.empty and not interval.clipped and interval.bounded:
        pad = 0.08 * max(interval.width, 1e-9 * half_width)
        return interval.lower - pad, interval.upper + pad
    return center - half_width, center + half_width


def conic_outline(conic: Conic, xlim, ylim, samples: int = 241) -> np.ndarray | None:
    """A closed polygon (m, 2) of the conic's physical region inside the box xlim x ylim
    (sections along y, cosine-spaced towards the ends of the projection), or None if empty."""
    projection = conic.projection(1).intersect(Interval(ylim[0], ylim[1]))
    if projection.empty:
        return None
    theta = np.linspace(0.0, math.pi, samples)
    y = projection.lower + 0.5 * (1.0 - np.cos(theta)) * (projection.upper - projection.lower)
    start, end = conic.section(1, y, tol=1e-9, lower=xlim[0], upper=xlim[1])
    ok = start <= end
    if not ok.any():
        return None
    y, start, end = y[ok], start[ok], end[ok]
    xs = np.concatenate([start, end[::-1]])
    ys = np.concatenate([y, y[::-1]])
    return np.column_stack([xs, ys])


def _draw_conic(ax, conic: Conic, index: int, xlim, ylim, label: str) -> None:
    outline = conic_outline(conic, xlim, ylim)
    color = _COLORS[index]
    gid = f"conic-{conic.name}"
    if outline is None:
        # an empty region still gets a (legend) artist so that the panel names its conic
        ax.plot([], [], color=color, label=f"{label} (empty)", gid=gid)
        return
    ax.add_patch(Polygon(outline, closed=True, alpha=0.25, color=color, label=label, gid=gid))
    closed = np.vstack([outline, outline[:1]])
    ax.plot(closed[:, 0], closed[:, 1], color=color, lw=1.5, gid=f"{gid}-boundary")


def force_space_graph(
    space: SolutionSpace,
    solution=None,
    sweep_value: float | None = None,
    show_interval: bool = False,
    title: str | None = None,
    reference: SolutionSpace | None = None,
    names=None,
    unit: str | None = None,
) -> Figure:
    """The force space graph of ``space`` in three panels (Figs. 2, 3, 7-10).

    Args:
        space: the solution space (its mu* conics are drawn, labelled E*_Ci when mu* differs
            from the real mu).
        solution: p = (F_C1a, F_C2b, F_C3g) or a :class:`ForceDistribution` from the
            incremental solver; its points P1, P2, P3 are marked (Figs. 3, 10).
        sweep_value: a value t of F_C1a: the line F_C1a = t in the E_C1 and E_C2 panels and the
            (F_C2b, F_C3g) rectangle in the E_C3 panel (Figs. 8, 9).
        show_interval: mark the sweep interval of Eq. (20) on both F_C1a axes (Fig. 7).
        title: the figure title.
        reference: another space (e.g. the real cones) drawn as dashed outlines for context.
        names: the three contacts' names (e.g. leg names) instead of C1, C2, C3.
        unit: the force unit written on the axes and values (e.g. ``"N"``).

    Returns:
        a :class:`matplotlib.figure.Figure` (Agg canvas) with three axes.
    """
    note = _notation(names, unit)
    fig = Figure(figsize=(13.5, 4.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    p = _parameters(solution)
    star = not np.allclose(space.mu_star, space.problem.mu)
    points = space.graph_points(p) if p is not None else None
    # view ranges per parameter, from the projections of the two conics that involve it
    half = max(space.scale, 1e-12)
    views = []
    for j in range(3):
        intervals = _parameter_projections(space, j)
        hull = Interval(
            min(iv.lower for iv in intervals if not iv.empty)
            if any(not iv.empty for iv in intervals)
            else math.inf,
            max(iv.upper for iv in intervals if not iv.empty)
            if any(not iv.empty for iv in intervals)
            else -math.inf,
            any(iv.clipped for iv in intervals),
        )
        center = float(p[j]) if p is not None else 0.0
        views.append(_view(hull, center, half))
    for i, ax in enumerate(axes):
        jx, jy = CONIC_VARIABLES[i]
        conic = space.conics[i]
        xlim, ylim = views[jx], views[jy]
        tex = note.conic(i, star)
        label = f"${tex}$  ($\\mu{'^*' if star else ''}$ = {conic.mu:.3f})"
        if reference is not None:
            outline = conic_outline(reference.conics[i], xlim, ylim)
            if outline is not None:
                closed = np.vstack([outline, outline[:1]])
                ax.plot(
                    closed[:, 0],
                    closed[:, 1],
                    ls="--",
                    lw=1.0,
                    color="0.5",
                    label=f"${note.conic(i, False)}$ (real cone)",
                    gid=f"reference-E_C{i + 1}",
                )
        _draw_conic(ax, conic, i, xlim, ylim, label)
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_xlabel(note.param(conic.variables[0]))
        ax.set_ylabel(note.param(conic.variables[1]))
        if note.names is None:
            name = f"E*_C{i + 1}" if star else f"E_C{i + 1}"
            ax.set_title(f"{name}({conic.variables[0]}, {conic.variables[1]})")
        else:
            cone = "optimal cone" if star else "real cone"
            ax.set_title(f"{note.names[i]}: {cone} ${tex}$")
        ax.grid(True, alpha=0.3)
        if points is not None:
            P = points[i]
            ax.plot(
                [P[0]],
                [P[1]],
                marker="o",
                color="crimson",
                ms=7,
                ls="none",
                label=(f"$P_{i + 1}$" if note.names is None else f"$P_{{{note.contact(i)}}}$")
                + f" = ({P[0]:.3f}, {P[1]:.3f})"
                + (f" {note.unit}" if note.unit else ""),
                gid=f"solution-P{i + 1}",
            )
    e1_ax, e2_ax, e3_ax = axes
    if show_interval:
        interval = space.sweep_interval()
        if not interval.empty:
            for ax, vertical in ((e1_ax, True), (e2_ax, False)):
                if vertical:  # F_C1a is the y axis of E_C1
                    x0 = ax.get_xlim()[0]
                    ax.plot(
                        [x0, x0],
                        [interval.lower, interval.upper],
                        lw=5,
                        color="purple",
                        label=f"Eq. (20): [{interval.lower:.3f}, {note.value(interval.upper)}]",
                        gid="sweep-interval",
                        solid_capstyle="butt",
                    )
                else:
                    y0 = ax.get_ylim()[0]
                    ax.plot(
                        [interval.lower, interval.upper],
                        [y0, y0],
                        lw=5,
                        color="purple",
                        label=f"Eq. (20): [{interval.lower:.3f}, {note.value(interval.upper)}]",
                        gid="sweep-interval",
                        solid_capstyle="butt",
                    )
    if sweep_value is not None:
        t = float(sweep_value)
        e1_ax.axhline(
            t,
            color="k",
            lw=1.0,
            ls=":",
            label=f"{note.param('F_C1a', False)} = {note.value(t)}",
            gid="sweep-line-E_C1",
        )
        e2_ax.axvline(
            t,
            color="k",
            lw=1.0,
            ls=":",
            label=f"{note.param('F_C1a', False)} = {note.value(t)}",
            gid="sweep-line-E_C2",
        )
        rect = space.rectangle(t)
        if not rect.empty:
            b, g = rect.F_C2b, rect.F_C3g
            hit = space.intersect_rectangle(t)
            e3_ax.add_patch(
                Rectangle(
                    (b.lower, g.lower),
                    b.width,
                    g.width,
                    fill=False,
                    lw=1.8,
                    edgecolor="crimson" if hit.nonempty else "k",
                    label=f"({note.param('F_C2b', False)}, {note.param('F_C3g', False)}) range, "
                    f"{'intersects' if hit.nonempty else 'no solution'}",
                    gid="parallelogram",
                )
            )
            if hit.nonempty:
                e3_ax.plot(
                    [hit.first[0]],
                    [hit.first[1]],
                    marker="x",
                    color="k",
                    ms=8,
                    ls="none",
                    label="first intersection",
                    gid="first-intersection",
                )
    for ax in axes:
        ax.legend(loc="best", fontsize=7)
    if title:
        fig.suptitle(title)
    return fig


def solution_volume(
    space: SolutionSpace,
    solution=None,
    resolution: int = 36,
    title: str | None = None,
    names=None,
    unit: str | None = None,
) -> Figure:
    """The solution volume (Fig. 6): points p inside all three conics, in 3-D.

    The box is the hull of the conics' projections on each parameter axis (cut by the force
    bound); it is sampled on a ``resolution``^3 grid and the points of the solution space are
    scattered. Each conic is also drawn on the box wall perpendicular to the parameter it does
    not involve (the projection of its cylinder). ``names`` and ``unit`` as in
    :func:`force_space_graph`.
    """
    note = _notation(names, unit)
    fig = Figure(figsize=(7.5, 6.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    p = _parameters(solution)
    ranges = []
    for j in range(3):
        intervals = _parameter_projections(space, j)
        common = intervals[0].intersect(intervals[1])
        if not common.empty and not common.clipped:  # show the whole conics around it
            hull = Interval(min(iv.lower for iv in intervals), max(iv.upper for iv in intervals))
            common = hull if hull.bounded and not any(iv.clipped for iv in intervals) else common
        if common.empty or common.clipped:
            center = float(p[j]) if p is not None else 0.0
            common = Interval(center - space.scale, center + space.scale)
        ranges.append((common.lower, common.upper))
    grids = [np.linspace(lo, hi, resolution) for lo, hi in ranges]
    mesh = np.stack(np.meshgrid(*grids, indexing="ij"), axis=-1).reshape(-1, 3)
    inside = mesh[space.contains(mesh, tol=0.0)]
    ax.scatter(
        inside[:, 0],
        inside[:, 1],
        inside[:, 2],
        s=4,
        alpha=0.35,
        color="tab:purple",
        label=f"solution volume ({inside.shape[0]} grid points)",
        gid="solution-volume",
    )
    for i, (jx, jy) in enumerate(CONIC_VARIABLES):
        conic = space.conics[i]
        outline = conic_outline(conic, ranges[jx], ranges[jy], samples=121)
        if outline is None:
            continue
        other = 3 - jx - jy
        wall = np.full(outline.shape[0], ranges[other][0])
        coords = [None, None, None]
        coords[jx], coords[jy], coords[other] = outline[:, 0], outline[:, 1], wall
        ax.plot(
            *coords,
            color=_COLORS[i],
            lw=1.2,
            label=f"${note.conic(i, False)}$ on the wall",
            gid=f"conic-{conic.name}",
        )
    if p is not None:
        ax.scatter(
            [p[0]], [p[1]], [p[2]], s=40, color="crimson", label="solution", gid="solution-point"
        )
        _draw_criterion(ax, solution)
    ax.set_xlim(*ranges[0])
    ax.set_ylim(*ranges[1])
    ax.set_zlim(*ranges[2])
    ax.set_xlabel(note.param("F_C1a"))
    ax.set_ylabel(note.param("F_C2b"))
    ax.set_zlabel(note.param("F_C3g"))
    ax.legend(loc="upper left", fontsize=7)
    if title:
        ax.set_title(title)
    return fig


def _draw_criterion(ax, solution) -> None:
    """Overlay of a Section 5 result (:mod:`forcedist.criteria`): the inscribed sphere as a
    wireframe (gid ``"criterion-sphere"``) or the box edges (gid ``"criterion-box"``)."""
    if not isinstance(solution, ForceDistribution):
        return
    extras = solution.extras
    if solution.method == "sphere" and "radius" in extras:
        c, r = np.asarray(extras["centre"], dtype=float), float(extras["radius"])
        u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 25), np.linspace(0, np.pi, 13))
        ax.plot_wireframe(
            c[0] + r * np.cos(u) * np.sin(v),
            c[1] + r * np.sin(u) * np.sin(v),
            c[2] + r * np.cos(v),
            color="crimson",
            lw=0.4,
            alpha=0.6,
            label=f"inscribed sphere (r = {r:.3g})",
            gid="criterion-sphere",
        )
        return
    if solution.method != "box":
        return
    if "vertices" in extras:
        vertices = np.asarray(extras["vertices"], dtype=float)
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        label = "largest inscribed box"
    elif "lower" in extras:
        lo, hi = np.asarray(extras["lower"], float), np.asarray(extras["upper"], float)
        label = "bounding box"
    else:
        return
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)])
    for a in range(8):
        for b in range(a + 1, 8):
            if np.sum(corners[a] != corners[b]) == 1:
                ends = lo + (hi - lo) * corners[[a, b]]
                ax.plot(*ends.T, color="crimson", lw=0.8, gid="criterion-box", label=label)
                label = None


class SavedFigure(NamedTuple):
    """The two files :func:`save_figure` wrote."""

    png: Path
    svg: Path


def save_figure(fig: Figure, path) -> SavedFigure:
    """Write ``fig`` as PNG and SVG at ``path`` (suffix replaced); returns both paths."""
    base = Path(path)
    if base.suffix.lower() in (".png", ".svg"):
        base = base.with_suffix("")
    base.parent.mkdir(parents=True, exist_ok=True)
    png, svg = base.with_suffix(".png"), base.with_suffix(".svg")
    fig.savefig(png, dpi=110)
    fig.savefig(svg)
    return SavedFigure(png, svg)
