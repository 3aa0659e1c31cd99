"""The example system of Hong & Cipra (2006), Eqs. (1)-(4), and every value the paper prints.

The problem (body frame, any consistent units)::

    r_C1 = (4.0, 4.0, -3.9)     n_1 = (-0.577, -0.577, 0.577)   mu_1 = 0.2       (Eqs. 1-3)
    r_C2 = (-4.0, 4.1, -4.0)    n_2 = (0.667, -0.333, 0.667)    mu_2 = 0.32
    r_C3 = (0.0, -4.0, -4.1)    n_3 = (0.000, 0.707, 0.707)     mu_3 = 0.15
    F_O = (0.0, 0.1, -8.0)      M_O = (2.0, 0.1, 0.0)                            (Eq. 4)

(the normals are normalised). The paper's example opens the cones in friction coefficient with
step 0.1 and priorities 1:1:1 (see the spec NOTES): :data:`PAPER_OPENING`, :data:`PAPER_STEP`.

:data:`PAPER_VALUES` holds every printed number of Eqs. (5)-(11) and (16)-(25) with the
tolerance our recomputation must meet; :func:`compare_with_paper` computes ours beside them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from forcedist.component_frame import component_frame
from forcedist.conics import contact_conics
from forcedist.incremental import solve_incremental
from forcedist.problem import ContactProblem
from forcedist.result import ForceDistribution
from forcedist.solution_space import SolutionSpace

__all__ = [
    "PAPER_MU_STAR",
    "PAPER_OPENING",
    "PAPER_STEP",
    "PAPER_VALUES",
    "Comparison",
    "PaperValue",
    "compare_with_paper",
    "paper_problem",
    "paper_solution",
]

PAPER_OPENING = "friction"
PAPER_STEP = 0.1

#: mu* of Eq. (16), used for Eqs. (17)-(20).
PAPER_MU_STAR = np.array([0.120, 0.192, 0.090])

#: The paper's sweep values of Fig. 8 (no solution) and Fig. 9 (first intersection).
FIG8_SWEEP_VALUE = 0.907
FIG9_SWEEP_VALUE = 1.211


def paper_problem() -> ContactProblem:
    """The example system of Eqs. (1)-(4), priorities 1:1:1, contacts named C1, C2, C3."""
    return ContactProblem.from_arrays(
        positions=[[4.0, 4.0, -3.9], [-4.0, 4.1, -4.0], [0.0, -4.0, -4.1]],
        normals=[[-0.577, -0.577, 0.577], [0.667, -0.333, 0.667], [0.0, 0.707, 0.707]],
        mu=[0.2, 0.32, 0.15],
        force=[0.0, 0.1, -8.0],
        moment=[2.0, 0.1, 0.0],
        priorities=[1.0, 1.0, 1.0],
        names=["C1", "C2", "C3"],
    )


def paper_solution(problem: ContactProblem | None = None) -> ForceDistribution:
    """The paper's incremental solution: friction opening, step 0.1 (Eqs. 16, 21-25)."""
    return solve_incremental(problem or paper_problem(), opening=PAPER_OPENING, step=PAPER_STEP)


class PaperValue(NamedTuple):
    """One printed number of the paper.

    Attributes:
        equation: where it is printed, e.g. "Eq. (5)".
        name: what it is, e.g. "F_C1d" or "E_C1 x^2".
        value: the printed value.
        tolerance: the largest accepted |ours - paper|.
    """

    equation: str
    name: str
    value: float
    tolerance: float


class Comparison(NamedTuple):
    """A paper value beside ours."""

    equation: str
    name: str
    paper: float
    ours: float
    difference: float
    tolerance: float

    @property
    def ok(self) -> bool:
        """|ours - paper| <= tolerance."""
        return abs(self.difference) <= self.tolerance


_TERMS = ("x^2", "y^2", "xy", "x", "y", "1")


def _conic_rows(equation: str, name: str, coefficients) -> list[PaperValue]:
    return [
        PaperValue(equation, f"{name} {term}", value, 0.002)
        for term, value in zip(_TERMS, coefficients, strict=True)
    ]


PAPER_VALUES: tuple[PaperValue, ...] = (
    PaperValue("Eq. (5)", "F_C1d", 1.901, 0.002),
    PaperValue("Eq. (5)", "F_C2d", 1.876, 0.002),
    PaperValue("Eq. (5)", "F_C3d", 4.223, 0.002),
    PaperValue("Eq. (6)", "S_gamma", 0.088, 0.002),
    PaperValue("Eq. (7)", "S_alpha", -0.048, 0.002),
    PaperValue("Eq. (8)", "S_beta", 0.033, 0.002),
    *_conic_rows("Eq. (9)", "E_C1", (0.397, 0.671, -0.019, -1.863, -1.323, 2.443)),
    *_conic_rows("Eq. (10)", "E_C2", (0.492, 0.621, 0.029, -1.818, -1.610, 1.719)),
    *_conic_rows("Eq. (11)", "E_C3", (0.579, 0.571, 0.357, -3.883, -3.895, 9.184)),
    PaperValue("Eq. (16)", "mu*_C1", 0.120, 0.001),
    PaperValue("Eq. (16)", "mu*_C2", 0.192, 0.001),
    PaperValue("Eq. (16)", "mu*_C3", 0.090, 0.001),
    *_conic_rows("Eq. (17)", "E*_C1", (0.412, 0.679, 0.003, -1.821, -1.292, 2.472)),
    *_conic_rows("Eq. (18)", "E*_C2", (0.522, 0.643, 0.081, -1.705, -1.512, 1.827)),
    *_conic_rows("Eq. (19)", "E*_C3", (0.585, 0.577, 0.369, -3.829, -3.840, 9.306)),
    PaperValue("Eq. (20)", "(F_C1a)*_max", 1.419, 0.002),
    PaperValue("Eq. (20)", "(F_C1a)*_min", 0.779, 0.002),
    PaperValue("Eq. (21)", "F_C1a", 1.211, 0.02),
    PaperValue("Eq. (21)", "F_C2b", 1.721, 0.02),
    PaperValue("Eq. (21)", "F_C3g", 2.678, 0.02),
    PaperValue("Eq. (22)", "F_C2a", -1.259, 0.02),
    PaperValue("Eq. (22)", "F_C3b", -1.688, 0.02),
    PaperValue("Eq. (22)", "F_C1g", -2.590, 0.02),
    PaperValue("Eq. (23)", "F_C1 x", -2.393, 0.02),
    PaperValue("Eq. (23)", "F_C1 y", -2.336, 0.02),
    PaperValue("Eq. (23)", "F_C1 z", 1.827, 0.02),
    PaperValue("Eq. (23)", "F_C2 x", 1.997, 0.02),
    PaperValue("Eq. (23)", "F_C2 y", -1.594, 0.02),
    PaperValue("Eq. (23)", "F_C2 z", 1.872, 0.02),
    PaperValue("Eq. (23)", "F_C3 x", 0.396, 0.02),
    PaperValue("Eq. (23)", "F_C3 y", 3.830, 0.02),
    PaperValue("Eq. (23)", "F_C3 z", 4.300, 0.02),
    PaperValue("Eq. (25)", "N_C1", 0.395, 0.005),
    PaperValue("Eq. (25)", "N_C2", 0.388, 0.005),
    PaperValue("Eq. (25)", "N_C3", 0.397, 0.005),
)


def our_values(
    problem: ContactProblem | None = None, solution: ForceDistribution | None = None
) -> dict[tuple[str, str], float]:
    """Our value of every entry of :data:`PAPER_VALUES`, keyed by (equation, name).

    Eqs. (5)-(11) from the real cones, (17)-(20) from the paper's mu* of Eq. (16), and
    (16), (21)-(25) from the incremental solution (:func:`paper_solution` unless given).
    """
    problem = problem or paper_problem()
    solution = solution or paper_solution(problem)
    frame = component_frame(problem)
    ours: dict[tuple[str, str], float] = {}
    for name, value in zip(("F_C1d", "F_C2d", "F_C3d"), frame.delta, strict=True):
        ours[("Eq. (5)", name)] = float(value)
    ours[("Eq. (6)", "S_gamma")] = frame.S_gamma
    ours[("Eq. (7)", "S_alpha")] = frame.S_alpha
    ours[("Eq. (8)", "S_beta")] = frame.S_beta
    scale = problem.load_scale
    for equations, mu, star in (
        (("Eq. (9)", "Eq. (10)", "Eq. (11)"), problem.mu, ""),
        (("Eq. (17)", "Eq. (18)", "Eq. (19)"), PAPER_MU_STAR, "*"),
    ):
        for i, (equation, conic) in enumerate(
            zip(equations, contact_conics(frame, mu, scale), strict=True)
        ):
            for term, value in zip(_TERMS, conic.coefficients, strict=True):
                ours[(equation, f"E{star}_C{i + 1} {term}")] = float(value)
    interval = SolutionSpace(problem, PAPER_MU_STAR, frame=frame).sweep_interval()
    ours[("Eq. (20)", "(F_C1a)*_max")] = interval.upper
    ours[("Eq. (20)", "(F_C1a)*_min")] = interval.lower
    if solution.feasible:
        for i, value in enumerate(solution.mu_star):
            ours[("Eq. (16)", f"mu*_C{i + 1}")] = float(value)
        components = solution.extras["components"]
        for name in ("F_C1a", "F_C2b", "F_C3g"):
            ours[("Eq. (21)", name)] = components[name]
        for name in ("F_C2a", "F_C3b", "F_C1g"):
            ours[("Eq. (22)", name)] = components[name]
        for i in range(3):
            for j, axis in enumerate("xyz"):
                ours[("Eq. (23)", f"F_C{i + 1} {axis}")] = float(solution.forces[i, j])
            ours[("Eq. (25)", f"N_C{i + 1}")] = float(solution.margins[i])
    return ours


def compare_with_paper(
    problem: ContactProblem | None = None, solution: ForceDistribution | None = None
) -> list[Comparison]:
    """Every paper value beside ours (NaN where ours is missing, e.g. no solution)."""
    ours = our_values(problem, solution)
    rows = []
    for value in PAPER_VALUES:
        mine = ours.get((value.equation, value.name), float("nan"))
        rows.append(
            Comparison(
                value.equation, value.name, value.value, mine, mine - value.value, value.tolerance
            )
        )
    return rows
