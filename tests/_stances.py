"""Random contact stances for the solver tests (fixed seeds; the same draws in the same order).

Feet on a ring below the body (k contacts at evenly spaced angles with jitter), normals tilted
from +z up to ``max_tilt`` rad, friction and priorities drawn per contact, and a gravity-like load
of weight W with a lateral part, its moment from a CoM offset (plus optional noise), optionally
moved by a rigid translation per stance. ``benchmarks/bench_forcedist.py`` uses the defaults.
"""

from __future__ import annotations

import numpy as np


def random_stances(
    N,
    k,
    seed,
    *,
    jitter=0.3,
    radius=(0.6, 1.2),
    z_sigma=0.15,
    max_tilt=0.4,
    mu=(0.4, 1.0),
    priorities=(0.5, 1.0, 1.0, 2.0, 3.0),
    weight=(5.0, 20.0),
    lateral=0.15,
    com_sigma=0.25,
    moment_noise=0.05,
    offset=None,
):
    """``(positions (N,k,3), normals, mu (N,k), force (N,3), moment (N,3), priorities (N,k))``.

    ``moment_noise=None`` draws no moment noise; ``offset`` (a half-width) adds a random rigid
    translation per stance, with the moment moved so that the problem is the same.
    """
    rng = np.random.default_rng(seed)
    base = np.linspace(0, 2 * np.pi, k, endpoint=False)
    ang = base + rng.uniform(-jitter, jitter, (N, k)) + rng.uniform(0, 2 * np.pi, (N, 1))
    rad = rng.uniform(*radius, (N, k))
    pos = np.stack(
        [rad * np.cos(ang), rad * np.sin(ang), -0.6 + z_sigma * rng.standard_normal((N, k))], -1
    )
    tilt = rng.uniform(0, max_tilt, (N, k))
    az = rng.uniform(0, 2 * np.pi, (N, k))
    nrm = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], -1)
    mu_ = rng.uniform(*mu, (N, k))
    P = rng.choice(list(priorities), (N, k)).astype(float)
    W = rng.uniform(*weight, N)
    force = np.concatenate([lateral * W[:, None] * rng.standard_normal((N, 2)), -W[:, None]], 1)
    com = np.concatenate([com_sigma * rng.standard_normal((N, 2)), np.zeros((N, 1))], 1)
    moment = np.cross(com, force)
    if moment_noise is not None:
        moment = moment + moment_noise * W[:, None] * rng.standard_normal((N, 3))
    if offset is not None:
        shift = rng.uniform(-offset, offset, (N, 3))
        pos = pos + shift[:, None, :]
        moment = moment + np.cross(shift, force)
    return pos, nrm, mu_, force, moment, P
