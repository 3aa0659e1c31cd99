"""The force component frame of a three-contact problem (Section 3.2, Eqs. 5-8).

For contact points C1, C2, C3 at r1, r2, r3 (problem frame) the unit component vectors are::

    e_alpha = unit(r2 - r1)                    (edge C1 -> C2)
    e_beta  = unit(r3 - r2)                    (edge C2 -> C3)
    e_gamma = unit(r1 - r3)                    (edge C3 -> C1)
    e_delta = unit((r2 - r1) x (r3 - r1))      (normal of the contact plane)

and each contact force is resolved in the (non-orthogonal) basis of the two edges through its
contact point plus e_delta::

    F_C1 = F_C1a e_alpha + F_C1g e_gamma + F_C1d e_delta
    F_C2 = F_C2a e_alpha + F_C2b e_beta  + F_C2d e_delta
    F_C3 = F_C3b e_beta  + F_C3g e_gamma + F_C3d e_delta

Equilibrium (``sum F_Ci + F_O = 0``, ``sum r_Ci x F_Ci + M_O = 0``, the convention of
:mod:`forcedist.problem`) then splits as follows.

* Eq. (5), the delta components: the moment about the edge line C1C2 involves only F_C3d (every
  other component acts on a line meeting that edge), and likewise for the other two edges::

      F_C3d = -e_alpha . M_1 / (e_alpha . ((r3 - r1) x e_delta))
      F_C1d = -e_beta  . M_2 / (e_beta  . ((r1 - r2) x e_delta))
      F_C2d = -e_gamma . M_3 / (e_gamma . ((r2 - r3) x e_delta))

  with M_j = M_O - r_j x F_O the external moment about contact point C_j.

* Eqs. (6)-(8), the edge sums S_alpha = F_C1a + F_C2a, S_beta = F_C2b + F_C3b,
  S_gamma = F_C3g + F_C1g: the moment about the e_delta axis through C1 involves only the beta
  components (both act on the line C2C3), and so on::

      S_beta  = -e_delta . M_1 / (e_delta . ((r2 - r1) x e_beta))
      S_gamma = -e_delta . M_2 / (e_delta . ((r3 - r2) x e_gamma))
      S_alpha = -e_delta . M_3 / (e_delta . ((r1 - r3) x e_alpha))

  The remaining in-plane force balance then holds identically.

The three free parameters are the internal "squeeze" components along the edges::

    p = (F_C1a, F_C2b, F_C3g)

and every contact force is affine in p: ``F_Ci = a_i + B_i p`` (Cartesian, problem frame) with::

    a_1 = S_gamma e_gamma + F_C1d e_delta     B_1 = [ e_alpha,  0,       -e_gamma ]
    a_2 = S_alpha e_alpha + F_C2d e_delta     B_2 = [-e_alpha,  e_beta,   0       ]
    a_3 = S_beta  e_beta  + F_C3d e_delta     B_3 = [ 0,       -e_beta,   e_gamma ]

(columns of B_i multiply F_C1a, F_C2b, F_C3g). Any p gives forces in exact equilibrium; the
friction cones restrict p to the solution space (:mod:`forcedist.solution_space`).

The force space graph (Figs. 2, 3, 7-10) shows each contact's cone as a conic in the two free
parameters its force depends on, with the points::

    P1 = (F_C3g, F_C1a)   in the plane of E_C1
    P2 = (F_C1a, F_C2b)   in the plane of E_C2
    P3 = (F_C2b, F_C3g)   in the plane of E_C3
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from forcedist.problem import ContactProblem

__all__ = [
    "CONIC_VARIABLES",
    "PARAMETER_NAMES",
    "ComponentFrame",
    "EdgeVectors",
    "ForceComponents",
    "GraphPoints",
    "component_frame",
]

#: Names of the three free parameters p = (p[0], p[1], p[2]).
PARAMETER_NAMES: tuple[str, str, str] = ("F_C1a", "F_C2b", "F_C3g")

#: For contact i, the indices (x, y) into p of the conic E_Ci's variables:
#: E_C1(F_C3g, F_C1a), E_C2(F_C1a, F_C2b), E_C3(F_C2b, F_C3g).
CONIC_VARIABLES: tuple[tuple[int, int], ...] = ((2, 0), (0, 1), (1, 2))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


class ForceComponents(NamedTuple):
    """The nine force components of a three-contact solution (component frame, Section 3.2).

    ``F_Cia`` multiplies e_alpha, ``F_Cib`` e_beta, ``F_Cig`` e_gamma, ``F_Cid`` e_delta.
    Each field is a float, or an array when several parameter points were mapped at once.
    """

    F_C1a: float
    F_C1g: float
    F_C1d: float
    F_C2a: float
    F_C2b: float
    F_C2d: float
    F_C3b: float
    F_C3g: float
    F_C3d: float

    def to_dict(self) -> dict[str, float]:
        """The components as a JSON-ready mapping of floats (scalars only)."""
        return {k: float(v) for k, v in self._asdict().items()}


class EdgeVectors(NamedTuple):
    """The Cartesian directions (problem frame) of a conic's variables.

    Contact i's force is ``F_Ci = a_i + u x + v y`` with
    ``(x, y) = (p[CONIC_VARIABLES[i][0]], p[CONIC_VARIABLES[i][1]])``.
    """

    u: np.ndarray
    v: np.ndarray


class GraphPoints(NamedTuple):
    """The force space graph points of a parameter point p (Fig. 3).

    Attributes:
        P1: (F_C3g, F_C1a), the point in the plane of E_C1.
        P2: (F_C1a, F_C2b), the point in the plane of E_C2.
        P3: (F_C2b, F_C3g), the point in the plane of E_C3.
    """

    P1: np.ndarray
    P2: np.ndarray
    P3: np.ndarray


@dataclass(frozen=True)
class ComponentFrame:
    """The component frame and affine parametrisation F_Ci = a_i + B_i p of a 3-contact problem.

    Build with :func:`component_frame` (or :meth:`from_problem`). All vectors are in the problem
    frame; p = (F_C1a, F_C2b, F_C3g).

    Attributes:
        e_alpha, e_beta, e_gamma, e_delta: unit component vectors, shape (3,).
        positions: contact points r_i, shape (3, 3).
        normals: unit surface normals n_i, shape (3, 3).
        delta: (F_C1d, F_C2d, F_C3d) of Eq. (5), shape (3,).
        edge_sums: (S_alpha, S_beta, S_gamma) of Eqs. (7), (8), (6), shape (3,).
        offsets: a_i, shape (3, 3) (row i is a_i).
        jacobians: B_i, shape (3, 3, 3): ``jacobians[i]`` is B_i, column j multiplies p[j];
            each B_i has one zero column (contact i's force does not depend on that parameter).
    """

    e_alpha: np.ndarray
    e_beta: np.ndarray
    e_gamma: np.ndarray
    e_delta: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    delta: np.ndarray
    edge_sums: np.ndarray
    offsets: np.ndarray
    jacobians: np.ndarray

    @classmethod
    def from_problem(cls, problem: ContactProblem) -> ComponentFrame:
        """The frame of ``problem`` (exactly 3 non-collinear contacts, else an error).

        Raises:
            ShapeError: the problem does not have exactly 3 contacts.
            DegenerateContactsError: the contact points are coincident or collinear.
        """
        problem.require_contact_plane()
        r1, r2, r3 = problem.positions
        F_O = problem.force
        M_O = problem.moment
        e_a = _unit(r2 - r1)
        e_b = _unit(r3 - r2)
        e_g = _unit(r1 - r3)
        e_d = _unit(np.cross(r2 - r1, r3 - r1))
        # external moment about each contact point: M_j = M_O - r_j x F_O
        M1 = M_O - np.cross(r1, F_O)
        M2 = M_O - np.cross(r2, F_O)
        M3 = M_O - np.cross(r3, F_O)
        # Eq. (5): moments about the edge lines
        F3d = -(e_a @ M1) / (e_a @ np.cross(r3 - r1, e_d))
        F1d = -(e_b @ M2) / (e_b @ np.cross(r1 - r2, e_d))
        F2d = -(e_g @ M3) / (e_g @ np.cross(r2 - r3, e_d))
        # Eqs. (6)-(8): moments about the e_delta axes through the contact points
        S_b = -(e_d @ M1) / (e_d @ np.cross(r2 - r1, e_b))
        S_g = -(e_d @ M2) / (e_d @ np.cross(r3 - r2, e_g))
        S_a = -(e_d @ M3) / (e_d @ np.cross(r1 - r3, e_a))
        zero = np.zeros(3)
        offsets = np.array([S_g * e_g + F1d * e_d, S_a * e_a + F2d * e_d, S_b * e_b + F3d * e_d])
        jacobians = np.array(
            [
                np.column_stack([e_a, zero, -e_g]),
                np.column_stack([-e_a, e_b, zero]),
                np.column_stack([zero, -e_b, e_g]),
            ]
        )
        arrays = dict(
            e_alpha=e_a,
            e_beta=e_b,
            e_gamma=e_g,
            e_delta=e_d,
            positions=problem.positions,
            normals=problem.normals,
            delta=np.array([F1d, F2d, F3d]),
            edge_sums=np.array([S_a, S_b, S_g]),
            offsets=offsets,
            jacobians=jacobians,
        )
        for value in arrays.values():
            value.setflags(write=False)
        return cls(**arrays)

    # -- named scalars --------------------------------------------------------------------------

    @property
    def S_alpha(self) -> float:
        """S_alpha = F_C1a + F_C2a (Eq. 7)."""
        return float(self.edge_sums[0])

    @property
    def S_beta(self) -> float:
        """S_beta = F_C2b + F_C3b (Eq. 8)."""
        return float(self.edge_sums[1])

    @property
    def S_gamma(self) -> float:
        """S_gamma = F_C3g + F_C1g (Eq. 6)."""
        return float(self.edge_sums[2])

    def edge_vectors(self, contact: int) -> EdgeVectors:
        """(u, v): the Cartesian directions of conic E_C(contact+1)'s variables (x, y).

        F_Ci = a_i + u x + v y with (x, y) = (p[CONIC_VARIABLES[i][0]], p[CONIC_VARIABLES[i][1]]).
        """
        jx, jy = CONIC_VARIABLES[contact]
        B = self.jacobians[contact]
        return EdgeVectors(B[:, jx].copy(), B[:, jy].copy())

    # -- maps of p ------------------------------------------------------------------------------

    def forces(self, p) -> np.ndarray:
        """Cartesian contact forces F_Ci = a_i + B_i p, problem frame.

        ``p`` has shape (..., 3); the result has shape (..., 3, 3) (contact, xyz). Every p gives
        forces in exact equilibrium with the load.
        """
        p = np.asarray(p, dtype=float)
        return self.offsets + np.einsum("ikj,...j->...ik", self.jacobians, p)

    def components(self, p) -> ForceComponents:
        """The nine components (Section 3.2) of the solution with free parameters p (shape (3,)
        or (..., 3))."""
        p = np.asarray(p, dtype=float)
        F1a, F2b, F3g = p[..., 0], p[..., 1], p[..., 2]
        S_a, S_b, S_g = self.edge_sums
        F1d, F2d, F3d = (np.broadcast_to(d, F1a.shape) for d in self.delta)
        values = (F1a, S_g - F3g, F1d, S_a - F1a, F2b, F2d, S_b - F2b, F3g, F3d)
        if p.ndim == 1:
            return ForceComponents(*(float(v) for v in values))
        return ForceComponents(*(np.array(v) for v in values))

    def graph_points(self, p) -> GraphPoints:
        """The force space graph points P1 = (F_C3g, F_C1a), P2 = (F_C1a, F_C2b),
        P3 = (F_C2b, F_C3g) of p (shape (..., 3) -> each point (..., 2))."""
        p = np.asarray(p, dtype=float)
        return GraphPoints(*(p[..., [jx, jy]] for jx, jy in CONIC_VARIABLES))

    def parameters_from_forces(self, forces) -> np.ndarray:
        """p = (F_C1a, F_C2b, F_C3g) of equilibrium forces (3, 3) (inverse of :meth:`forces`).

        Each force is resolved in its own basis (Section 3.2); only meaningful for forces that
        balance the load (otherwise ``forces(p)`` differs from ``forces``).
        """
        forces = np.asarray(forces, dtype=float).reshape(3, 3)
        basis1 = np.column_stack([self.e_alpha, self.e_gamma, self.e_delta])
        basis2 = np.column_stack([self.e_alpha, self.e_beta, self.e_delta])
        basis3 = np.column_stack([self.e_beta, self.e_gamma, self.e_delta])
        c1 = np.linalg.solve(basis1, forces[0])
        c2 = np.linalg.solve(basis2, forces[1])
        c3 = np.linalg.solve(basis3, forces[2])
        return np.array([c1[0], c2[1], c3[1]])


def component_frame(problem: ContactProblem) -> ComponentFrame:
    """The component frame and parametrisation of a 3-contact ``problem`` (Eqs. 5-8).

    Raises :class:`~forcedist.errors.ShapeError` unless there are exactly 3 contacts and
    :class:`~forcedist.errors.DegenerateContactsError` for coincident or collinear points.
    """
    return ComponentFrame.from_problem(problem)
