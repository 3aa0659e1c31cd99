"""Figures: the force space graph draws the three conics and the solution (artists inspected)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.patches import Polygon, Rectangle

from forcedist.figures import force_space_graph, save_figure, solution_volume
from forcedist.paper_example import paper_problem, paper_solution
from forcedist.solution_space import SolutionSpace


@pytest.fixture(scope="module")
def solved():
    problem = paper_problem()
    solution = paper_solution(problem)
    return SolutionSpace(problem, solution.mu_star), SolutionSpace(problem), solution


def _by_gid(fig: Figure) -> dict[str, list]:
    found: dict[str, list] = {}
    for artist in fig.findobj():
        gid = artist.get_gid()
        if gid:
            found.setdefault(gid, []).append(artist)
    return found


def test_force_space_graph_draws_conics_and_solution(solved):
    star, _, solution = solved
    fig = force_space_graph(star, solution)
    assert isinstance(fig, Figure) and len(fig.axes) == 3
    artists = _by_gid(fig)
    points = star.graph_points(np.asarray(solution.extras["parameters"]))
    for i, ax in enumerate(fig.axes):
        conic = star.conics[i]
        (region,) = artists[f"conic-E_C{i + 1}"]
        assert isinstance(region, Polygon) and region.axes is ax
        outline = region.get_xy()
        # the drawn outline is the conic's boundary: E vanishes on it
        assert np.abs(conic.evaluate(outline[:, 0], outline[:, 1])).max() < 1e-6
        assert outline.shape[0] > 100
        # the outline spans the conic's projections
        proj = conic.projection(0)
        assert outline[:, 0].min() == pytest.approx(proj.lower, abs=1e-3)
        assert outline[:, 0].max() == pytest.approx(proj.upper, abs=1e-3)
        (marker,) = artists[f"solution-P{i + 1}"]
        assert marker.axes is ax
        np.testing.assert_allclose(np.ravel(marker.get_xydata()), points[i])
        # P_i lies in its conic region (Fig. 3a)
        assert conic.contains(*points[i], tol=1e-9)


def test_parallelogram_and_interval(solved):
    star, real, solution = solved
    t = solution.extras["sweep_value"]
    fig = force_space_graph(star, sweep_value=t, show_interval=True, reference=real)
    artists = _by_gid(fig)
    (rect,) = artists["parallelogram"]
    assert isinstance(rect, Rectangle)
    r = star.rectangle(t)
    assert rect.get_x() == pytest.approx(r.F_C2b.lower)
    assert rect.get_y() == pytest.approx(r.F_C3g.lower)
    assert rect.get_width() == pytest.approx(r.F_C2b.width)
    assert "first-intersection" in artists
    assert len(artists["sweep-interval"]) == 2
    assert {"sweep-line-E_C1", "sweep-line-E_C2", "reference-E_C1"} <= set(artists)
    # Fig. 8: no intersection, no first-intersection marker
    fig8 = force_space_graph(star, sweep_value=0.907)
    assert "first-intersection" not in _by_gid(fig8)


def test_solution_volume_and_files(solved, tmp_path):
    _, real, solution = solved
    fig = solution_volume(real, solution, resolution=16)
    artists = _by_gid(fig)
    (cloud,) = artists["solution-volume"]
    # every scattered point p is a solution: its forces lie in the real friction cones
    points = np.column_stack([np.asarray(c, dtype=float) for c in cloud._offsets3d])
    assert len(points) > 10
    forces = real.frame.forces(points)  # (M, 3, 3)
    normals = real.problem.normals
    along = np.einsum("mij,ij->mi", forces, normals)
    across = np.linalg.norm(forces - along[..., None] * normals, axis=2)
    assert np.all(along >= 0.0)
    assert np.all(across <= real.problem.mu * along + 1e-9)
    # and the optimum is among the points' hull (it is a solution too)
    p_opt = np.asarray(solution.extras["parameters"], dtype=float)
    assert np.all(p_opt >= points.min(axis=0) - 1e-9) and np.all(p_opt <= points.max(axis=0) + 1e-9)
    assert "solution-point" in artists
    assert {"conic-E_C1", "conic-E_C2", "conic-E_C3"} <= set(artists)
    png, svg = save_figure(fig, tmp_path / "sub" / "volume")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in svg.read_bytes()[:500]


def test_no_pyplot_state():
    """Drawing the figures never imports pyplot (no global figure state), checked in a fresh
    interpreter so that other tests' imports do not hide it."""
    code = (
        "import sys\n"
        "from forcedist.figures import force_space_graph, solution_volume\n"
        "from forcedist.paper_example import paper_problem\n"
        "from forcedist.solution_space import SolutionSpace\n"
        "space = SolutionSpace(paper_problem())\n"
        "force_space_graph(space)\n"
        "solution_volume(space, resolution=6)\n"
        "print('matplotlib.pyplot' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr


def test_contact_names_and_force_unit_replace_the_paper_notation():
    """``names`` and ``unit``: leg names on every panel, axis and legend, "(N)" on the axes;
    without them the paper's C1..C3 notation is kept (titles E_Ci(x, y))."""
    from forcedist.figures import force_space_graph, solution_volume
    from forcedist.paper_example import paper_problem, paper_solution
    from forcedist.solution_space import SolutionSpace

    problem = paper_problem()
    solution = paper_solution(problem)
    space = SolutionSpace(problem, solution.mu_star)
    named = force_space_graph(
        space, solution, show_interval=True, names=("LF", "RF", "RH"), unit="N"
    )
    for ax, leg in zip(named.axes, ("LF", "RF", "RH"), strict=True):
        assert ax.get_title().startswith(f"{leg}: optimal cone")
        assert ax.get_xlabel().endswith("(N)") and ax.get_ylabel().endswith("(N)")
        labels = " ".join(t.get_text() for t in ax.get_legend().get_texts())
        assert rf"\mathrm{{{leg}}}" in labels and "C1" not in labels
    assert r"F_{\mathrm{LF},\alpha}" in named.axes[0].get_ylabel()
    volume = solution_volume(SolutionSpace(problem), solution, names=("LF", "RF", "RH"), unit="N")
    (ax3,) = volume.axes
    assert ax3.get_zlabel() == r"$F_{\mathrm{RH},\gamma}$ (N)"
    paper = force_space_graph(space, solution)
    assert paper.axes[0].get_title() == "E*_C1(F_C3g, F_C1a)"
    assert paper.axes[0].get_xlabel() == r"$F_{C3\gamma}$"
