"""Terrain-wide foothold maps: the foothold map of every base position of a region, on Dask.

The region is a grid of base positions (:func:`region_grid`: x from ``xmin`` to ``xmax`` and y
from ``ymin`` to ``ymax`` in steps of ``step``, world frame, m) or a list of them. Each base
position (x, y) is *settled* onto the terrain (:func:`scenarios.settle_on_terrain`: the robot's
standing configuration with the base orientation ``rpy_deg`` — default the scenario's start
orientation — dropped until its feet touch the terrain below them); the settled base pose is the
base pose of that position's foothold map (:func:`planner.foothold_map.build_foothold_map`:
every combination of one reachable candidate foothold per support leg, for each swing leg in
turn, solved in one batch). A position where settling fails (no terrain below a foot, a foot it
cannot reach) has no map and says why.

Per base position b, with S_L(b) the standable stances (force solution and torques within
limits) of swing leg L and N(s) = min_i N_i the margin against slip of stance s (Eq. 24):

    best(b)      = max_L max_{s in S_L(b)} N(s)     the best margin reachable from b
    worst_leg(b) = min_L max_{s in S_L(b)} N(s)     the margin kept whichever leg lifts next

(``None`` when no stance stands). The merged footholds file holds every base with its best
stances and every candidate foothold of every map, merged by leg and position (to 1e-6 m):
its ``best_margin`` is the best over all the maps it is a candidate of.

Work: consecutive base positions are grouped into chunks of ``chunk_size``, each chunk one Dask
task (:func:`score_chunk`: load the scenario once, then map each base), so that the scenario
and robot load once per task, not once per base. Without a client the chunks run here, in
order (same results).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from planner.errors import FootholdMapError

__all__ = [
    "TERRAIN_MAP_FORMAT",
    "BaseScore",
    "MapOptions",
    "TerrainHeatmap",
    "TerrainMap",
    "build_terrain_map",
    "read_bases",
    "region_grid",
    "render_terrain_heatmap",
    "score_chunk",
]

TERRAIN_MAP_FORMAT = "stanceplan-terrain-map/1"


@dataclass(frozen=True)
class MapOptions:
    """The foothold-map settings of every base (:func:`build_foothold_map` arguments).

    Attributes:
        swing_legs: legs lifted in turn (``None``: every leg).
        spacing: candidate grid spacing (m, ``None``: the scenario's ``foothold_spacing``).
        radius: candidates within this distance of the nominal foothold (m).
        max_candidates: at most this many candidates per leg (the nearest kept).
        n_best: best stances kept per base.
        check_collisions: re-evaluate the best stances fully (collision check included).
        rpy_deg: base roll, pitch, yaw (degrees, R = Rz Ry Rx as in scenario files) of every
            settled base (``None``: the scenario's start orientation, e.g. pitched up a ramp).
        time_budget: seconds for solving the stances of one base's map (``None``: no limit);
            past it the map keeps a uniform sample (``BaseScore.stances_total`` > ``evaluated``).
    """

    swing_legs: tuple[str, ...] | None = None
    spacing: float | None = None
    radius: float = 0.12
    max_candidates: int = 30
    n_best: int = 3
    check_collisions: bool = True
    rpy_deg: tuple[float, float, float] | None = None
    time_budget: float | None = None


@dataclass(frozen=True)
class BaseScore:
    """The foothold map of one base position, reduced to what the terrain map keeps.

    Attributes:
        xy: the requested base position (x, y), world frame (m).
        position, quaternion: the settled base pose (``None`` when settling failed).
        reason: why there is no map (settling failed), else ``None``.
        best_margin: best(b) of the module docstring (``None``: nothing stands).
        worst_leg_margin: worst_leg(b) (``None``: some swing leg has no standable stance).
        per_swing: swing leg -> its best margin (``None``: none stands).
        evaluated: stances solved; stances_total: stances of the candidates (more than
            ``evaluated`` when the time budget kept a sample); seconds: wall time of the map.
        candidates: ``[{"leg", "position", "normal", "mu", "best_margin"}]`` of this map.
        best: the best stances (``BestStance.to_dict()``), best first.
    """

    xy: tuple[float, float]
    position: tuple[float, ...] | None
    quaternion: tuple[float, ...] | None
    reason: str | None
    best_margin: float | None
    worst_leg_margin: float | None
    per_swing: Mapping[str, float | None]
    evaluated: int
    seconds: float
    candidates: tuple[Mapping[str, Any], ...] = ()
    best: tuple[Mapping[str, Any], ...] = ()
    stances_total: int = 0
    best_com_margin: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "xy": list(self.xy),
            "position": None if self.position is None else list(self.position),
            "quaternion": None if self.quaternion is None else list(self.quaternion),
            "reason": self.reason,
            "best_margin": self.best_margin,
            "worst_leg_margin": self.worst_leg_margin,
            "best_com_margin": self.best_com_margin,
            "per_swing": dict(self.per_swing),
            "evaluated": self.evaluated,
            "stances_total": self.stances_total,
            "seconds": self.seconds,
            "best": list(self.best),
        }


@dataclass(frozen=True)
class TerrainMap:
    """The terrain-wide map (module docstring).

    Attributes:
        scenario, robot: what was mapped.
        bases: one :class:`BaseScore` per requested base position, in order.
        grid_shape: (ny, nx) when the bases are a :func:`region_grid` (row-major, y outer),
            else ``None``.
        candidates: the merged candidates (leg, position, normal, mu, best_margin, maps: the
            number of maps the candidate appears in).
        evaluated: stances solved over all bases; seconds: wall time of the whole map.
        chunks: Dask tasks (chunks of bases); workers: workers of the cluster (1 without).
        options: the map settings.
    """

    scenario: str
    robot: str
    bases: tuple[BaseScore, ...]
    grid_shape: tuple[int, int] | None
    candidates: tuple[Mapping[str, Any], ...]
    evaluated: int
    seconds: float
    chunks: int
    workers: int
    options: MapOptions

    @property
    def stances_per_second(self) -> float:
        return self.evaluated / self.seconds if self.seconds > 0 else math.inf

    def best_margins(self) -> np.ndarray:
        """(B,) best(b) per base, nan where nothing stands or settling failed."""
        return np.array([np.nan if b.best_margin is None else b.best_margin for b in self.bases])

    def to_dict(self) -> dict[str, Any]:
        """The merged footholds file: ``{"format", "scenario", "robot", "grid_shape",
        "options", "evaluated", "seconds", "stances_per_second", "chunks", "workers",
        "bases": [...], "candidates": [...]}`` (world frame, m)."""
        o = self.options
        return {
            "format": TERRAIN_MAP_FORMAT,
            "scenario": self.scenario,
            "robot": self.robot,
            "grid_shape": None if self.grid_shape is None else list(self.grid_shape),
            "options": {
                "swing_legs": None if o.swing_legs is None else list(o.swing_legs),
                "spacing": o.spacing,
                "radius": o.radius,
                "max_candidates": o.max_candidates,
                "n_best": o.n_best,
                "check_collisions": o.check_collisions,
                "rpy_deg": None if o.rpy_deg is None else list(o.rpy_deg),
                "time_budget": o.time_budget,
            },
            "evaluated": self.evaluated,
            "seconds": self.seconds,
            "stances_per_second": self.stances_per_second,
            "chunks": self.chunks,
            "workers": self.workers,
            "bases": [b.to_dict() for b in self.bases],
            "candidates": [dict(c) for c in self.candidates],
        }


# -- the region ---------------------------------------------------------------------------------


def region_grid(
    xmin: float, ymin: float, xmax: float, ymax: float, step: float
) -> tuple[np.ndarray, tuple[int, int]]:
    """Base positions of a grid over ``[xmin, xmax] x [ymin, ymax]`` with pitch ``step`` (m).

    Returns ``(xy, (ny, nx))``: xy is (ny * nx, 2), row-major with y outer, x_j = xmin + j step
    for j = 0 .. floor((xmax - xmin) / step + 1e-9) (the same along y).
    """
    values = (xmin, ymin, xmax, ymax, step)
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
        raise FootholdMapError(f"region bounds and step must be finite numbers, got {values}")
    if step <= 0 or xmax < xmin or ymax < ymin:
        raise FootholdMapError(
            f"region needs xmin <= xmax, ymin <= ymax and step > 0, got x {xmin}..{xmax}, "
            f"y {ymin}..{ymax}, step {step}"
        )
    nx = math.floor((xmax - xmin) / step + 1e-9) + 1
    ny = math.floor((ymax - ymin) / step + 1e-9) + 1
    if nx * ny > 100_000:
        raise FootholdMapError(f"region of {nx} x {ny} base positions is too large (100,000 max)")
    xs = xmin + step * np.arange(nx)
    ys = ymin + step * np.arange(ny)
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx.ravel(), gy.ravel()], axis=1), (ny, nx)


def read_bases(path: str | Path) -> np.ndarray:
    """Base positions from a JSON file: ``[[x, y], ...]`` (world frame, m)."""
    import json

    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise FootholdMapError(f"cannot read base positions from {path}: {e}") from e
    try:
        xy = np.array(data, dtype=float)
    except (TypeError, ValueError) as e:
        raise FootholdMapError(f"{path}: base positions must be [[x, y], ...] numbers") from e
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) == 0 or not np.all(np.isfinite(xy)):
        raise FootholdMapError(
            f"{path}: base positions must be a non-empty list of [x, y] finite numbers, "
            f"got shape {xy.shape}"
        )
    return xy


# -- the task -----------------------------------------------------------------------------------


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _score_base(scenario: Any, evaluator: Any, xy: np.ndarray, options: MapOptions) -> BaseScore:
    import robots
    from planner.foothold_map import build_foothold_map
    from scenarios import settle_on_terrain
    from scenarios.errors import ScenarioError

    start = time.perf_counter()
    key = (float(xy[0]), float(xy[1]))
    if options.rpy_deg is None:
        import pinocchio as pin

        rpy = pin.rpy.matrixToRpy(np.asarray(scenario.start.base_pose.rotation, dtype=float))
    else:
        rpy = np.radians(np.asarray(options.rpy_deg, dtype=float))
    try:
        settled = settle_on_terrain(scenario.robot, scenario.terrain, xy, tuple(rpy))
    except ScenarioError as e:
        return BaseScore(key, None, None, f"not settled: {e}", None, None, {}, 0, 0.0)
    pose = robots.BasePose(
        np.asarray(settled.base_pose.position, dtype=float),
        np.asarray(settled.base_pose.quaternion, dtype=float),
    )
    spacing = options.spacing or float(scenario.settings.foothold_spacing)
    fmap = build_foothold_map(
        evaluator,
        pose,
        options.swing_legs,
        spacing=spacing,
        radius=options.radius,
        max_candidates=options.max_candidates,
        n_best=options.n_best,
        verify_best=options.check_collisions,
        time_budget=options.time_budget,
    )
    per_swing: dict[str, float | None] = {}
    for smap in fmap.maps:
        values = np.where(smap.standable, smap.min_margin, -np.inf)
        per_swing[smap.swing_leg] = _finite(float(values.max())) if len(values) else None
    found = [v for v in per_swing.values() if v is not None]
    com = [
        float(b.evaluation.com_margin)
        for b in fmap.best
        if b.evaluation is not None
        and getattr(b.evaluation, "com_margin", None) is not None
        and math.isfinite(b.evaluation.com_margin)
    ]
    data = fmap.to_dict()
    return BaseScore(
        xy=key,
        position=tuple(float(v) for v in pose.position),
        quaternion=tuple(float(v) for v in pose.quaternion),
        reason=None,
        best_margin=max(found) if found else None,
        worst_leg_margin=min(found) if found and len(found) == len(per_swing) else None,
        per_swing=per_swing,
        evaluated=int(fmap.evaluated),
        seconds=time.perf_counter() - start,
        candidates=tuple(data["candidates"]),
        best=tuple(data["best"]),
        stances_total=int(getattr(fmap, "stances_total", fmap.evaluated)),
        best_com_margin=max(com) if com else None,
    )


def score_chunk(
    scenario_ref: str, robot: str | None, bases: np.ndarray, options: MapOptions
) -> list[BaseScore]:
    """The :class:`BaseScore` of each base position of ``bases`` (one Dask task): the scenario
    (shipped name or path, for ``robot``) is loaded once for the chunk."""
    from planner.stance import StanceEvaluator
    from scenarios import load_scenario

    scenario = load_scenario(scenario_ref, robot=robot)
    evaluator = StanceEvaluator.from_scenario(scenario)
    return [_score_base(scenario, evaluator, np.asarray(xy), options) for xy in bases]


def _merge_candidates(bases: Sequence[BaseScore]) -> tuple[dict[str, Any], ...]:
    merged: dict[tuple, dict[str, Any]] = {}
    for b in bases:
        for c in b.candidates:
            key = (c["leg"], *np.round(np.asarray(c["position"], dtype=float), 6).tolist())
            entry = merged.get(key)
            margin = c.get("best_margin")
            if entry is None:
                merged[key] = {**c, "maps": 1}
                continue
            entry["maps"] += 1
            if margin is not None and (
                entry["best_margin"] is None or margin > entry["best_margin"]
            ):
                entry["best_margin"] = margin  # the best over the maps it is a candidate of
    return tuple(merged[k] for k in sorted(merged, key=lambda k: (k[0], k[1:])))


def build_terrain_map(
    scenario_ref: str,
    bases: np.ndarray,
    *,
    robot: str | None = None,
    options: MapOptions | None = None,
    grid_shape: tuple[int, int] | None = None,
    client: Any = None,
    chunk_size: int = 4,
    progress: Callable[[int, int], None] | None = None,
) -> TerrainMap:
    """The terrain-wide map of ``bases`` ((B, 2) base positions x, y; module docstring).

    Args:
        scenario_ref: shipped scenario name or TOML path (what every task loads).
        bases: the base positions, e.g. from :func:`region_grid` or :func:`read_bases`.
        robot: a catalog robot replacing the scenario's.
        options: the foothold-map settings (:class:`MapOptions`).
        grid_shape: (ny, nx) when ``bases`` is a grid (for the heat map image).
        client: a ``distributed.Client``; ``None`` runs the chunks here, in order.
        chunk_size: base positions per task.
        progress: ``progress(bases_done, bases_total)`` after each chunk (the map also
            reports as a :func:`forcedist.progress.progress_task` step).
    """
    from forcedist.progress import progress_task
    from scenarios import load_scenario

    options = options or MapOptions()
    bases = np.asarray(bases, dtype=float).reshape(-1, 2)
    if len(bases) == 0:
        raise FootholdMapError("a terrain map needs at least one base position")
    if chunk_size < 1:
        raise FootholdMapError(f"chunk_size must be >= 1, got {chunk_size}")
    scenario = load_scenario(scenario_ref, robot=robot)  # bad input fails here, before any task
    if options.swing_legs is not None:
        for leg in options.swing_legs:
            if leg not in scenario.leg_names:
                raise FootholdMapError(
                    f"unknown swing leg {leg!r}; legs: {', '.join(scenario.leg_names)}"
                )
    start = time.perf_counter()
    chunks = [bases[i : i + chunk_size] for i in range(0, len(bases), chunk_size)]
    results: list[list[BaseScore] | None] = [None] * len(chunks)
    workers = 1 if client is None else max(1, len(client.scheduler_info().get("workers", {})))
    with progress_task(f"terrain map {scenario.name}", total=len(bases), unit="bases") as step:

        def done(i: int, chunk: list[BaseScore]) -> None:
            results[i] = chunk
            n = sum(len(c) for c in results if c is not None)
            step.update(n, detail=f"{sum(b.evaluated for c in results if c for b in c)} stances")
            if progress is not None:
                progress(n, len(bases))

        if client is None:
            for i, chunk in enumerate(chunks):
                done(i, score_chunk(scenario_ref, robot, chunk, options))
        else:
            from distributed import as_completed

            futures = {
                client.submit(score_chunk, scenario_ref, robot, chunk, options, pure=False): i
                for i, chunk in enumerate(chunks)
            }
            try:
                for future in as_completed(list(futures)):
                    done(futures.pop(future), future.result())
                    future.release()
            finally:
                if futures:
                    client.cancel(list(futures))
    scores = tuple(b for chunk in results for b in (chunk or ()))
    return TerrainMap(
        scenario=scenario.name,
        robot=scenario.robot_name,
        bases=scores,
        grid_shape=grid_shape,
        candidates=_merge_candidates(scores),
        evaluated=sum(b.evaluated for b in scores),
        seconds=time.perf_counter() - start,
        chunks=len(chunks),
        workers=workers,
        options=options,
    )


# -- the heat map --------------------------------------------------------------------------------


class TerrainHeatmap(NamedTuple):
    """Where :func:`render_terrain_heatmap` drew each base.

    Attributes:
        path: the PNG written; width, height: its size (pixels).
        base_pixels: (B, 2) pixel (column, row) of each base's marker or cell centre (row 0 at
            the top), in the left panel (best margin).
        base_colors: (B, 4) RGBA drawn for each base in that panel (0..1); a base without a
            standable stance is drawn in :data:`NO_STANCE_COLOR`.
    """

    path: Path
    width: int
    height: int
    base_pixels: np.ndarray
    base_colors: np.ndarray


NO_STANCE_COLOR = (0.85, 0.2, 0.2, 1.0)


def render_terrain_heatmap(
    tmap: TerrainMap, terrain: Any, path: str | Path, title: str | None = None, dpi: int = 100
) -> TerrainHeatmap:
    """A top view of the terrain with, at each base position, best(b) (left panel) and
    worst_leg(b) (right panel) on ``viridis`` over [0, 1]; grid bases as cells, listed bases as
    discs; red where nothing stands or the base cannot be settled."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import Normalize

    path = Path(path)
    cmap, norm = plt.get_cmap("viridis"), Normalize(0.0, 1.0)
    xy = np.array([b.xy for b in tmap.bases])
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    pad = max(0.15, 0.1 * float(np.max(hi - lo)))
    lo, hi = lo - pad, hi + pad
    aspect = float((hi[1] - lo[1]) / (hi[0] - lo[0]))
    panel = 4.6
    fig, axes = plt.subplots(
        1,
        2,
        figsize=(2 * panel + 1.6, min(max(panel * aspect + 1.4, 2.8), 9.0)),
        dpi=dpi,
        squeeze=True,
        layout="constrained",
    )
    colors_out = np.zeros((len(tmap.bases), 4))
    for index, (ax, name, label) in enumerate(
        zip(
            axes,
            ("best_margin", "worst_leg_margin"),
            ("best margin reachable", "margin whichever leg lifts"),
            strict=True,
        )
    ):
        for _, vertices, faces in terrain.meshes():  # terrain from above, higher = darker
            v = np.asarray(vertices, dtype=float)
            f = np.asarray(faces, dtype=int)
            up = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])[:, 2] > 1e-12
            z = v[f[up]][:, :, 2].mean(axis=1)
            order = np.argsort(z, kind="stable")  # painter's order: higher faces on top
            shade = 0.93 - 0.25 * np.clip(z[order], 0.0, 1.0)
            ax.add_collection(
                PolyCollection(
                    v[f[up][order]][:, :, :2],
                    facecolors=np.repeat(shade[:, None], 3, axis=1),
                    edgecolors="none",
                    zorder=0,
                )
            )
        values = np.array([np.nan if (v := getattr(b, name)) is None else v for b in tmap.bases])
        colors = np.array([cmap(norm(v)) if np.isfinite(v) else NO_STANCE_COLOR for v in values])
        if index == 0:
            colors_out = colors
        if tmap.grid_shape is not None:
            ny, nx = tmap.grid_shape
            step_x = (xy[1, 0] - xy[0, 0]) if nx > 1 else 2 * pad
            step_y = (xy[nx, 1] - xy[0, 1]) if ny > 1 else 2 * pad
            for (x, y), c in zip(xy, colors, strict=True):
                ax.add_patch(
                    plt.Rectangle(
                        (x - step_x / 2, y - step_y / 2), step_x, step_y, fc=c, ec="none",
                        alpha=0.9, zorder=2,
                    )
                )  # fmt: skip
        else:
            ax.scatter(xy[:, 0], xy[:, 1], c=colors, s=90, zorder=2, edgecolors="none")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(label, fontsize=10)
    fig.colorbar(
        plt.cm.ScalarMappable(norm=norm, cmap=cmap),
        ax=axes,
        label="margin against slip (Eq. 24)",
        shrink=0.9,
    )
    fig.suptitle(
        title
        or f"{tmap.scenario} ({tmap.robot}): {len(tmap.bases)} base positions "
        "(red: no standable stance, or the base cannot stand there)"
    )
    fig.canvas.draw()
    width, height = fig.canvas.get_width_height()
    pixels = axes[0].transData.transform(xy)
    pixels[:, 1] = height - pixels[:, 1]
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return TerrainHeatmap(path, width, height, pixels, colors_out)
