"""Terrain primitives: planes, boxes, inclines, stairs, stepping stones, heightfields, mesh files.

Every function returns one :class:`scenarios.terrain.Surface` whose triangles are wound
counter-clockwise seen from outside, so face normals are the outward normals (from the terrain
into free space). World frame, z up, metres, angles in radians.

Orientations are roll-pitch-yaw ``rpy = (r, p, y)`` with ``R = Rz(y) Ry(p) Rx(r)`` (the same as
Pinocchio's ``rpyToMatrix``); a primitive's local frame is rotated by ``R`` about its reference
point and then translated to it.

Solids resting on the ground (boxes, stones, stairs, the incline's wedge) have no bottom face by
default: it would be buried in the ground and offer useless downward-facing footholds. Pass
``bottom=True`` to :func:`box` for a floating block whose underside is a real (overhang) surface.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from scenarios.errors import MeshLoadError, PrimitiveError
from scenarios.terrain import Surface

__all__ = [
    "box",
    "check_mesh_file",
    "heightfield",
    "incline",
    "load_heightmap_image",
    "mesh_file",
    "plane",
    "rpy_matrix",
    "stairs",
    "stepping_stones",
]


# -- helpers -------------------------------------------------------------------------------------


def rpy_matrix(rpy: Sequence[float]) -> np.ndarray:
    """Rotation matrix ``R = Rz(yaw) Ry(pitch) Rx(roll)`` of ``rpy = (roll, pitch, yaw)``, rad."""
    r, p, y = (float(a) for a in _vector(rpy, 3, "rpy"))
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return Rz @ Ry @ Rx


def _vector(value: Any, n: int, name: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise PrimitiveError(f"{name} must be {n} numbers, got {value!r}") from e
    if array.shape != (n,):
        raise PrimitiveError(f"{name} must be {n} numbers, got shape {array.shape}: {value!r}")
    if not np.all(np.isfinite(array)):
        raise PrimitiveError(f"{name} must be finite, got {array.tolist()}")
    return array


def _finite(value: Any, name: str) -> float:
    if isinstance(value, bool):
        raise PrimitiveError(f"{name} must be a number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError) as e:
        raise PrimitiveError(f"{name} must be a number, got {value!r}") from e
    if not math.isfinite(number):
        raise PrimitiveError(f"{name} must be finite, got {number}")
    return number


def _positive(value: Any, name: str, allow_zero: bool = False) -> float:
    number = _finite(value, name)
    if number < 0.0 or (number == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise PrimitiveError(f"{name} must be finite and {bound}, got {number}")
    return number


def _quads_to_mesh(quads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4, 3) quads, corners counter-clockwise seen from outside -> vertices, faces."""
    quads = np.asarray(quads, dtype=float).reshape(-1, 4, 3)
    vertices = quads.reshape(-1, 3)
    base = 4 * np.arange(len(quads))[:, None]
    faces = np.vstack([base + np.array([0, 1, 2]), base + np.array([0, 2, 3])])
    return vertices, faces


def _triangles_to_mesh(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    triangles = np.asarray(triangles, dtype=float).reshape(-1, 3, 3)
    return triangles.reshape(-1, 3), np.arange(3 * len(triangles)).reshape(-1, 3)


def _make(name: str, mu: float, vertices, faces, rotation=None, translation=None) -> Surface:
    vertices = np.asarray(vertices, dtype=float)
    if rotation is not None:
        vertices = vertices @ np.asarray(rotation, dtype=float).T
    if translation is not None:
        vertices = vertices + np.asarray(translation, dtype=float)
    mesh = trimesh.Trimesh(vertices, np.asarray(faces, dtype=np.int64), process=True)
    return Surface(name, mesh, mu)


def _box_quads(lo: np.ndarray, hi: np.ndarray, bottom: bool) -> list[np.ndarray]:
    """Quads of the axis-aligned box [lo, hi], outward winding."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    quads = [
        [[x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]],  # top +z
        [[x1, y0, z0], [x1, y1, z0], [x1, y1, z1], [x1, y0, z1]],  # +x
        [[x0, y0, z0], [x0, y0, z1], [x0, y1, z1], [x0, y1, z0]],  # -x
        [[x0, y1, z0], [x0, y1, z1], [x1, y1, z1], [x1, y1, z0]],  # +y
        [[x0, y0, z0], [x1, y0, z0], [x1, y0, z1], [x0, y0, z1]],  # -y
    ]
    if bottom:
        quads.append([[x0, y0, z0], [x0, y1, z0], [x1, y1, z0], [x1, y0, z0]])  # -z
    return [np.array(q, dtype=float) for q in quads]


# -- primitives ----------------------------------------------------------------------------------


def plane(
    name: str,
    mu: float,
    *,
    size: Sequence[float],
    center: Sequence[float] = (0.0, 0.0, 0.0),
    rpy: Sequence[float] = (0.0, 0.0, 0.0),
    holes: Sequence[Sequence[float]] = (),
) -> Surface:
    """A flat rectangle of ``size = (lx, ly)`` centred on ``center``, normal ``R e_z``.

    ``holes`` are axis-aligned rectangles ``(xmin, ymin, xmax, ymax)`` in the plane's local frame
    (relative to ``center``) cut out of it, e.g. to fill them with patches of other friction. The
    rectangle is split on the grid of all hole edges and the cells outside every hole are kept,
    so the patches tile it exactly with no overlap.
    """
    lx, ly = (_positive(v, f"plane {name!r} size") for v in _vector(size, 2, "size"))
    center = _vector(center, 3, "center")
    R = rpy_matrix(rpy)
    xs = {-lx / 2, lx / 2}
    ys = {-ly / 2, ly / 2}
    hole_boxes = []
    for k, hole in enumerate(holes):
        h = _vector(hole, 4, f"plane {name!r} holes[{k}]")
        if not (h[0] < h[2] and h[1] < h[3]):
            raise PrimitiveError(
                f"plane {name!r} holes[{k}] must be (xmin, ymin, xmax, ymax) with min < max, "
                f"got {h.tolist()}"
            )
        if h[0] < -lx / 2 or h[2] > lx / 2 or h[1] < -ly / 2 or h[3] > ly / 2:
            raise PrimitiveError(
                f"plane {name!r} holes[{k}] {h.tolist()} must lie inside the plane "
                f"[{-lx / 2}, {lx / 2}] x [{-ly / 2}, {ly / 2}]"
            )
        hole_boxes.append(h)
        xs.update((h[0], h[2]))
        ys.update((h[1], h[3]))
    xs_sorted = sorted(xs)
    ys_sorted = sorted(ys)
    quads = []
    for x0, x1 in itertools.pairwise(xs_sorted):
        for y0, y1 in itertools.pairwise(ys_sorted):
            cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
            if any(h[0] < cx < h[2] and h[1] < cy < h[3] for h in hole_boxes):
                continue
            quads.append([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
    if not quads:
        raise PrimitiveError(f"plane {name!r}: its holes cover the whole plane")
    vertices, faces = _quads_to_mesh(np.array(quads))
    return _make(name, mu, vertices, faces, R, center)


def box(
    name: str,
    mu: float,
    *,
    size: Sequence[float],
    center: Sequence[float] = (0.0, 0.0, 0.0),
    rpy: Sequence[float] = (0.0, 0.0, 0.0),
    bottom: bool = False,
) -> Surface:
    """A box of ``size = (lx, ly, lz)`` centred on ``center``, rotated by ``rpy``.

    Five faces (top and four sides) unless ``bottom``; a wall is a thin tall box, its large
    side faces having normals ``+-R e_y`` (or ``+-R e_x``).
    """
    dims = np.array([_positive(v, f"box {name!r} size") for v in _vector(size, 3, "size")])
    quads = _box_quads(-dims / 2, dims / 2, bool(bottom))
    vertices, faces = _quads_to_mesh(np.array(quads))
    return _make(name, mu, vertices, faces, rpy_matrix(rpy), _vector(center, 3, "center"))


def incline(
    name: str,
    mu: float,
    *,
    angle: float,
    length: float,
    width: float,
    start: Sequence[float] = (0.0, 0.0, 0.0),
    yaw: float = 0.0,
    sides: bool = True,
) -> Surface:
    """A ramp rising at ``angle`` (rad) along its local +x, from its lower edge at ``start``.

    Local frame: the lower edge is the segment x = 0, z = 0, |y| <= width / 2 centred on
    ``start``; the slope covers 0 <= x <= ``length`` (horizontal run) and reaches height
    ``length * tan(angle)``. Its outward normal is ``(-sin a, 0, cos a)`` rotated by ``yaw``;
    height above ``start`` at local x is ``x tan a``. With ``sides`` the wedge under the slope
    gets its two triangular sides and its vertical back face.
    """
    angle = _finite(angle, f"incline {name!r} angle")
    if not 0.0 < angle < math.pi / 2:
        raise PrimitiveError(
            f"incline {name!r} angle must be in (0, 90) degrees (turn a descending ramp with "
            f"yaw), got {math.degrees(angle)} degrees"
        )
    length = _positive(length, f"incline {name!r} length")
    width = _positive(width, f"incline {name!r} width")
    start = _vector(start, 3, "start")
    h = length * math.tan(angle)
    w = width / 2
    quads = [np.array([[0, -w, 0], [length, -w, h], [length, w, h], [0, w, 0]], dtype=float)]
    triangles = []
    if sides:
        quads.append(np.array([[length, -w, 0], [length, w, 0], [length, w, h], [length, -w, h]]))
        triangles.append([[0, -w, 0], [length, -w, 0], [length, -w, h]])
        triangles.append([[0, w, 0], [length, w, h], [length, w, 0]])
    vq, fq = _quads_to_mesh(np.array(quads))
    if triangles:
        vt, ft = _triangles_to_mesh(np.array(triangles, dtype=float))
        vertices = np.vstack([vq, vt])
        faces = np.vstack([fq, ft + len(vq)])
    else:
        vertices, faces = vq, fq
    return _make(name, mu, vertices, faces, rpy_matrix((0.0, 0.0, yaw)), start)


def stairs(
    name: str,
    mu: float,
    *,
    steps: int,
    rise: float,
    run: float,
    width: float,
    start: Sequence[float] = (0.0, 0.0, 0.0),
    yaw: float = 0.0,
    top_length: float | None = None,
) -> Surface:
    """A straight staircase climbing along its local +x from ``start``.

    Local frame: the first riser stands at x = 0 (centred on ``start`` in y, from z = 0). Step
    k = 1..steps has its tread at height ``k * rise`` over ``(k - 1) run <= x <= k run`` (the last
    tread, the landing, is ``top_length`` long, default ``run``). Faces: treads (normal +z),
    risers (normal -x), the two sides (+-y) and the back face (+x).
    """
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise PrimitiveError(f"stairs {name!r} steps must be an integer >= 1, got {steps!r}")
    rise = _positive(rise, f"stairs {name!r} rise")
    run = _positive(run, f"stairs {name!r} run")
    width = _positive(width, f"stairs {name!r} width")
    top = run if top_length is None else _positive(top_length, f"stairs {name!r} top_length")
    start = _vector(start, 3, "start")
    w = width / 2
    edges = [k * run for k in range(steps)] + [(steps - 1) * run + top]
    quads = []
    for k in range(1, steps + 1):
        x0, x1 = edges[k - 1], edges[k]
        z0, z1 = (k - 1) * rise, k * rise
        quads.append([[x0, -w, z0], [x0, -w, z1], [x0, w, z1], [x0, w, z0]])  # riser, -x
        quads.append([[x0, -w, z1], [x1, -w, z1], [x1, w, z1], [x0, w, z1]])  # tread, +z
        quads.append([[x0, -w, 0.0], [x1, -w, 0.0], [x1, -w, z1], [x0, -w, z1]])  # side -y
        quads.append([[x0, w, 0.0], [x0, w, z1], [x1, w, z1], [x1, w, 0.0]])  # side +y
    x_end, z_end = edges[-1], steps * rise
    quads.append([[x_end, -w, 0.0], [x_end, w, 0.0], [x_end, w, z_end], [x_end, -w, z_end]])
    vertices, faces = _quads_to_mesh(np.array(quads, dtype=float))
    return _make(name, mu, vertices, faces, rpy_matrix((0.0, 0.0, yaw)), start)


def stepping_stones(
    name: str,
    mu: float,
    *,
    centers: Sequence[Sequence[float]],
    size: Sequence[float],
    height: float | Sequence[float],
    bottom_z: float = 0.0,
    yaw: float = 0.0,
) -> Surface:
    """Square-topped stones: boxes of footprint ``size = (sx, sy)`` around each ``(x, y)`` centre.

    Stone i spans z from ``bottom_z`` to its top ``height[i]`` (a number applies to all); all are
    rotated by ``yaw`` about their own centre. One surface holds all stones (one mu).
    """
    try:
        c = np.asarray(centers, dtype=float)
    except (TypeError, ValueError) as e:
        raise PrimitiveError(f"stepping_stones {name!r} centers must be (x, y) pairs") from e
    if c.ndim != 2 or c.shape[1] != 2 or len(c) == 0 or not np.all(np.isfinite(c)):
        raise PrimitiveError(
            f"stepping_stones {name!r} centers must be a non-empty list of (x, y) pairs, "
            f"got shape {c.shape}"
        )
    sx, sy = (_positive(v, f"stepping_stones {name!r} size") for v in _vector(size, 2, "size"))
    if np.ndim(height) == 0:
        tops = np.full(len(c), _finite(height, f"stepping_stones {name!r} height"))
    else:
        tops = _vector(height, len(c), f"stepping_stones {name!r} height (one per stone)")
    bottom = _finite(bottom_z, f"stepping_stones {name!r} bottom_z")
    R = rpy_matrix((0.0, 0.0, yaw))
    quads = []
    for i, (x, y) in enumerate(c):
        top = float(tops[i])
        if top <= bottom:
            raise PrimitiveError(
                f"stepping_stones {name!r} stone {i}: top {top} must be above bottom {bottom}"
            )
        local = _box_quads(
            np.array([-sx / 2, -sy / 2, bottom]), np.array([sx / 2, sy / 2, top]), False
        )
        for q in local:
            quads.append(q @ R.T + np.array([x, y, 0.0]))
    vertices, faces = _quads_to_mesh(np.array(quads))
    return _make(name, mu, vertices, faces)


def load_heightmap_image(path: str | Path) -> np.ndarray:
    """Grey levels of an image scaled to [0, 1], row 0 = the image's *bottom* row (y = ymin).

    8-bit images are divided by 255, 16-bit ones by 65535; colour images are converted to
    luminance (Pillow's ``"L"``). Rows are flipped so that the image seen on screen is the
    terrain seen from above with x to the right and y up.
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise MeshLoadError(f"heightfield image {str(path)!r} not found")
    try:
        with Image.open(path) as image:
            if image.mode in ("I;16", "I;16B", "I;16L", "I"):
                values = np.asarray(image, dtype=float) / 65535.0
            else:
                values = np.asarray(image.convert("L"), dtype=float) / 255.0
    except (OSError, UnidentifiedImageError) as e:
        raise MeshLoadError(f"cannot read heightfield image {str(path)!r}: {e}") from e
    return np.ascontiguousarray(np.clip(values, 0.0, 1.0)[::-1])


def heightfield(
    name: str,
    mu: float,
    *,
    heights: Any,
    size: Sequence[float],
    origin: Sequence[float] = (0.0, 0.0, 0.0),
    height_scale: float = 1.0,
) -> Surface:
    """A height map surface z = origin_z + height_scale * h(x, y), piecewise linear on triangles.

    ``heights`` is an (H, W) array (H, W >= 2) or the path of a grey-scale image (then
    h in [0, 1], see :func:`load_heightmap_image`). Grid vertex (i, j) is at
    ``x = x0 + j lx / (W - 1)``, ``y = y0 + i ly / (H - 1)`` with ``(x0, y0, z0) = origin`` the
    corner and ``(lx, ly) = size``. Each cell [j, j+1] x [i, i+1] is split along its diagonal
    (i, j)-(i+1, j+1): for local cell coordinates u, v in [0, 1],

    - u >= v: ``h = h00 + u (h10 - h00) + v (h11 - h10)``  (triangle 00, 10, 11)
    - u <  v: ``h = h00 + v (h01 - h00) + u (h11 - h01)``  (triangle 00, 11, 01)

    with ``h10 = h[i, j+1]``, ``h01 = h[i+1, j]``. Normals point up (+z side).
    """
    if isinstance(heights, (str, Path)):
        values = load_heightmap_image(heights)
    else:
        try:
            values = np.asarray(heights, dtype=float)
        except (TypeError, ValueError) as e:
            raise PrimitiveError(f"heightfield {name!r} heights must be numbers") from e
    if values.ndim != 2 or values.shape[0] < 2 or values.shape[1] < 2:
        raise PrimitiveError(
            f"heightfield {name!r} heights must be a 2-D array of at least 2 x 2, "
            f"got shape {values.shape}"
        )
    if not np.all(np.isfinite(values)):
        raise PrimitiveError(f"heightfield {name!r} heights must be finite")
    lx, ly = (_positive(v, f"heightfield {name!r} size") for v in _vector(size, 2, "size"))
    origin = _vector(origin, 3, "origin")
    scale = _finite(height_scale, f"heightfield {name!r} height_scale")
    rows, cols = values.shape
    xs = origin[0] + np.linspace(0.0, lx, cols)
    ys = origin[1] + np.linspace(0.0, ly, rows)
    X, Y = np.meshgrid(xs, ys)  # (rows, cols)
    Z = origin[2] + scale * values
    vertices = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    idx = np.arange(rows * cols).reshape(rows, cols)
    v00 = idx[:-1, :-1].ravel()
    v10 = idx[:-1, 1:].ravel()
    v11 = idx[1:, 1:].ravel()
    v01 = idx[1:, :-1].ravel()
    faces = np.vstack([np.column_stack([v00, v10, v11]), np.column_stack([v00, v11, v01])])
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    return Surface(name, mesh, mu)


def _format(path: Path) -> str:
    return path.suffix.lstrip(".").upper() or "mesh"


def check_mesh_file(path: str | Path) -> None:
    """Check that ``path`` looks like the mesh its suffix says, before trimesh reads it.

    STL: binary (an 80-byte header, a little-endian uint32 triangle count n, then 50 bytes per
    triangle: exactly 84 + 50 n bytes) or ASCII (text starting with ``solid`` that lists
    ``facet`` s); PLY: starts with ``ply``; OBJ: text with ``v`` and ``f`` lines. Other suffixes
    are left to trimesh.

    Raises:
        MeshLoadError: the file is empty, or is not what its suffix says (the message says what
            was expected), or cannot be read.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        with path.open("rb") as f:
            head = f.read(4096)
    except OSError as e:
        raise MeshLoadError(f"cannot read mesh file {str(path)!r}: {e.strerror or e}") from e
    name = repr(str(path))
    if size == 0:
        raise MeshLoadError(f"mesh file {name} is empty")
    suffix = path.suffix.lower()
    if suffix == ".stl":
        if size >= 84:
            n = int.from_bytes(head[80:84], "little")
            if size == 84 + 50 * n and n > 0:
                return  # binary STL
        if head.lstrip().lower().startswith(b"solid") and b"facet" in _text_of(path):
            return  # ASCII STL
        count = int.from_bytes(head[80:84], "little") if size >= 84 else None
        binary = (
            f"a binary STL has 84 + 50 n bytes, this one has {size} bytes and its header says "
            f"n = {count}"
            if count is not None
            else f"a binary STL has at least 84 bytes, this one has {size}"
        )
        raise MeshLoadError(
            f"mesh file {name} is not an STL file: {binary}; an ASCII STL is text starting "
            "with 'solid' that lists 'facet's"
        )
    if suffix == ".ply" and not head.startswith(b"ply"):
        raise MeshLoadError(f"mesh file {name} is not a PLY file (it does not start with 'ply')")
    if suffix == ".obj":
        text = _text_of(path)
        lines = [line.strip() for line in text.splitlines()]
        if not any(line.startswith(b"v ") for line in lines) or not any(
            line.startswith(b"f ") for line in lines
        ):
            raise MeshLoadError(
                f"mesh file {name} is not an OBJ file (no vertex 'v' and face 'f' lines)"
            )


def _text_of(path: Path, limit: int = 1 << 20) -> bytes:
    """The first ``limit`` bytes of a file (for text format checks)."""
    with path.open("rb") as f:
        return f.read(limit)


def mesh_file(
    name: str,
    mu: float,
    *,
    path: str | Path,
    scale: float | Sequence[float] = 1.0,
    position: Sequence[float] = (0.0, 0.0, 0.0),
    rpy: Sequence[float] = (0.0, 0.0, 0.0),
    flip_normals: bool = False,
) -> Surface:
    """A surface loaded from an OBJ, STL or PLY file (any format trimesh reads).

    Vertices map to ``R (scale * v) + position``. Scenes are merged into one mesh. The file's
    winding defines the outward normals; ``flip_normals`` reverses it.
    """
    path = Path(path)
    if not path.is_file():
        raise MeshLoadError(f"mesh file {str(path)!r} not found")
    check_mesh_file(path)
    try:
        loaded = trimesh.load(str(path), force="mesh", process=True)
    except ImportError as e:  # trimesh guessing a text encoding with a module it lacks
        raise MeshLoadError(
            f"cannot read mesh file {str(path)!r}: not a {_format(path)} file trimesh can read"
        ) from e
    except Exception as e:  # trimesh raises many kinds of errors for bad files
        raise MeshLoadError(
            f"cannot read mesh file {str(path)!r}: not a valid {_format(path)} file ({e})"
        ) from e
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshLoadError(
            f"mesh file {str(path)!r} has no triangles (is it a valid {_format(path)} file?)"
        )
    try:
        scale_vec = np.broadcast_to(np.asarray(scale, dtype=float), (3,)).copy()
    except (TypeError, ValueError) as e:
        raise PrimitiveError(f"mesh {name!r} scale must be 1 or 3 numbers, got {scale!r}") from e
    if not np.all(np.isfinite(scale_vec)) or np.any(scale_vec == 0.0):
        raise PrimitiveError(f"mesh {name!r} scale must be finite and non-zero, got {scale!r}")
    vertices = np.asarray(loaded.vertices, dtype=float) * scale_vec
    faces = np.asarray(loaded.faces, dtype=np.int64)
    if flip_normals ^ bool(np.prod(np.sign(scale_vec)) < 0):  # a mirror flips the winding
        faces = faces[:, ::-1]
    return _make(name, mu, vertices, faces, rpy_matrix(rpy), _vector(position, 3, "position"))
