"""Random stance families shared by the benchmarks (forcedist solvers, the ``solve`` CLI).

Two families, each ``family(N, k, seed) -> Stances`` (arrays over N stances of k contacts, the
problem frame of each stance, loads in N and N m):

- :func:`standard`: the family of the earlier benchmark tables. Feet on a ring (radius 0.6-1.2
  m) 0.6 m below the body, normals tilted up to 0.4 rad, mu 0.4-1.0, priorities from
  {0.5, 1, 1, 2, 3}, a gravity load of 5-20 N with a lateral force (15% of the weight) and a
  moment (CoM within ~0.25 m of the centre, plus 5% noise). About 20% of its 3-contact stances
  have no solution.
- :func:`hard`: what a foothold map on rough terrain really contains. Feet on a ring (radius
  0.5-1.2 m) on uneven ground (heights +-0.3 m), normals tilted up to 1.2 rad (steep slopes,
  walls) in any direction, mu 0.15-0.9, priorities from {1, 2, 3}, a gravity load of 5-20 N with
  a lateral force of up to 30% of the weight, whose line of action passes near the support
  polygon: the CoM is put at a random point of the polygon's boundary scaled from its centre by
  0.3 .. 1.2 + 0.04 max(k - 4, 0) (more feet hold more), so that roughly half of the stances
  have no solution.

Both are deterministic in ``seed`` (numpy's default generator).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from forcedist.problem import ContactProblem

__all__ = ["FAMILIES", "Stances", "hard", "problems", "standard"]


class Stances(NamedTuple):
    """N stances of k contacts: positions (N, k, 3) m, normals (N, k, 3) unit, mu (N, k),
    force and moment (N, 3) about each stance's origin (N, N m), priorities (N, k)."""

    positions: np.ndarray
    normals: np.ndarray
    mu: np.ndarray
    force: np.ndarray
    moment: np.ndarray
    priorities: np.ndarray

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    def take(self, indices) -> Stances:
        """The stances at ``indices``."""
        return Stances(*(a[indices] for a in self))


def _normals(rng, N, k, max_tilt, power=1.0):
    tilt = max_tilt * rng.uniform(0.0, 1.0, (N, k)) ** power
    az = rng.uniform(0.0, 2.0 * np.pi, (N, k))
    return np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], -1)


def standard(N: int, k: int, seed: int = 0) -> Stances:
    """The standard (earlier benchmark) family, see the module docstring."""
    rng = np.random.default_rng(seed)
    base = np.linspace(0, 2 * np.pi, k, endpoint=False)
    ang = base + rng.uniform(-0.3, 0.3, (N, k)) + rng.uniform(0, 2 * np.pi, (N, 1))
    rad = rng.uniform(0.6, 1.2, (N, k))
    pos = np.stack(
        [rad * np.cos(ang), rad * np.sin(ang), -0.6 + 0.15 * rng.standard_normal((N, k))], -1
    )
    nrm = _normals(rng, N, k, 0.4)
    mu = rng.uniform(0.4, 1.0, (N, k))
    P = rng.choice([0.5, 1.0, 1.0, 2.0, 3.0], (N, k)).astype(float)
    W = rng.uniform(5, 20, N)
    force = np.concatenate([0.15 * W[:, None] * rng.standard_normal((N, 2)), -W[:, None]], 1)
    com = np.concatenate([0.25 * rng.standard_normal((N, 2)), np.zeros((N, 1))], 1)
    moment = np.cross(com, force) + 0.05 * W[:, None] * rng.standard_normal((N, 3))
    return Stances(pos, nrm, mu, force, moment, P)


def hard(N: int, k: int, seed: int = 0) -> Stances:
    """The hard family, see the module docstring."""
    rng = np.random.default_rng(seed)
    base = np.linspace(0, 2 * np.pi, k, endpoint=False)
    spread = min(0.3, np.pi / k)
    ang = base + rng.uniform(-spread, spread, (N, k)) + rng.uniform(0, 2 * np.pi, (N, 1))
    rad = rng.uniform(0.5, 1.2, (N, k))
    height = -0.6 + rng.uniform(-0.3, 0.3, (N, k))
    pos = np.stack([rad * np.cos(ang), rad * np.sin(ang), height], -1)
    nrm = _normals(rng, N, k, 1.2, 1.5)
    mu = rng.uniform(0.15, 0.9, (N, k))
    P = rng.choice([1.0, 2.0, 3.0], (N, k))
    W = rng.uniform(5, 20, N)
    lateral = rng.uniform(0.0, 0.2, N)
    heading = rng.uniform(0, 2 * np.pi, N)
    force = np.stack([lateral * W * np.cos(heading), lateral * W * np.sin(heading), -W], -1)
    # the CoM on the support polygon's boundary (an edge between consecutive feet on the
    # ring), scaled about the centre of the feet by 0.5 .. 1.3
    edge = rng.integers(0, k, N)
    a = pos[np.arange(N), edge, :2]
    b = pos[np.arange(N), (edge + 1) % k, :2]
    point = a + rng.uniform(0, 1, (N, 1)) * (b - a)
    centre = pos[..., :2].mean(axis=1)
    # more feet hold more: the CoM may go further out so that about half stay infeasible
    reach = 1.2 + 0.04 * max(k - 4, 0)
    com_xy = centre + rng.uniform(0.3, reach, (N, 1)) * (point - centre)
    com = np.concatenate([com_xy, rng.uniform(-0.1, 0.3, (N, 1))], 1)
    moment = np.cross(com, force) + 0.02 * W[:, None] * rng.standard_normal((N, 3))
    return Stances(pos, nrm, mu, force, moment, P)


FAMILIES = {"standard": standard, "hard": hard}


def problems(stances: Stances, indices=None) -> list[ContactProblem]:
    """The stances as :class:`~forcedist.problem.ContactProblem` objects."""
    idx = range(len(stances)) if indices is None else indices
    return [
        ContactProblem.from_arrays(
            stances.positions[i],
            stances.normals[i],
            stances.mu[i],
            stances.force[i],
            stances.moment[i],
            stances.priorities[i],
        )
        for i in idx
    ]
