"""One stance in scaled units and contact frames, and the way back (forcedist.scaled_stance).

Oracles: the definitions in matrix form with numpy (the wrench map T = [[I, 0], [-[c]x / L,
I / L]], A_i = [I; [r_i]x], the rotations R_i), the numpy certificates of forcedist.bounds
(upper_bound, lower_bound: the same tests, other arithmetic) and
forcedist.exact.verify_certificate for the assembled results. Stances: the benchmark families
(benchmarks/stance_families.py) of 3 .. 8 contacts, with cables, ``max_force`` caps and linear
limits (tests/test_force_limits.py's torque-like rows). Tolerances: 1e-12 relative for the
unit maps (a few float operations), 1e-12 absolute in s for the bounds (angles of O(1)).
"""

from __future__ import annotations

import itertools
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from _conic_oracle import with_arrays

from forcedist.bounds import lower_bound, upper_bound
from forcedist.exact import solve_exact, verify_certificate
from forcedist.interior import SQUEEZE_CAP
from forcedist.interior_scalar import solve_interior_scalar
from forcedist.problem import ContactProblem
from forcedist.scaled_stance import (
    balances,
    certified_optimum,
    limit_multipliers_in_problem_units,
    lower_bound_scalar,
    scale_stance,
    separating_result,
    upper_bound_scalar,
    wrench_in_problem_units,
    wrench_in_scaled_units,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from stance_families import hard, problems, standard
from test_force_limits import _limited


def _skew(r):
    x, y, z = r
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _T(scaling):
    """The wrench map of the scaled units: w' = T w / load."""
    T = np.eye(6)
    T[3:, :3] = -_skew(scaling.centre) / scaling.length
    T[3:, 3:] /= scaling.length
    return T


def _rotations(st):
    return [np.column_stack(cols) for cols in st.R]


def _stances():
    """Stances of every kind the kernels take: families, cables, caps, linear limits."""
    out = []
    for k in (3, 4, 5, 6, 8):
        out += problems(standard(2, k, 1100 + k)) + problems(hard(2, k, 1200 + k))
    rng = np.random.default_rng(1300)
    for p in problems(standard(3, 5, 1301)):
        mu = p.mu.copy()
        mu[rng.choice(5, 2, replace=False)] = 0.0
        out.append(with_arrays(p, mu=mu))
    for p in problems(standard(2, 4, 1302)):
        caps = [None, 3.0 * p.load_scale, None, 0.1 * p.load_scale]  # the last one binds
        out.append(
            ContactProblem.from_arrays(
                p.positions, p.normals, p.mu, p.force, p.moment, p.priorities, max_forces=caps
            )
        )
    for k, fraction in ((3, 0.85), (4, 0.5), (5, 0.5)):
        out.append(_limited(rng, k, fraction))
    return out


STANCES = _stances()


@pytest.mark.parametrize("index", range(len(STANCES)))
def test_the_scaled_stance_is_the_stance_in_other_units(index):
    problem = STANCES[index]
    st, scaling = scale_stance(problem, angle=True)
    k = problem.num_contacts
    pos = problem.positions
    c = pos.mean(axis=0)
    length = float(np.max(np.linalg.norm(pos - c, axis=1)))
    M_c = problem.moment - np.cross(c, problem.force)
    load = float(np.linalg.norm(problem.force) + np.linalg.norm(M_c) / length)
    assert np.allclose(scaling.centre, c, rtol=0, atol=1e-15 * max(1.0, np.max(np.abs(c))))
    assert math.isclose(scaling.length, length, rel_tol=1e-14)
    assert math.isclose(scaling.load, load, rel_tol=1e-14)
    T = _T(scaling)
    assert np.allclose(st.w, T @ problem.wrench / load, rtol=0, atol=1e-14)
    rng = np.random.default_rng(1400 + index)
    F = rng.standard_normal((k, 3)) * load
    u = []
    for i, R in enumerate(_rotations(st)):
        n = problem.normals[i]
        assert np.allclose(R.T @ R, np.eye(3), rtol=0, atol=1e-15)
        assert np.allclose(R[:, 0], n, rtol=0, atol=0)  # the normal itself, first
        assert np.allclose(np.cross(R[:, 1], R[:, 2]), n, rtol=0, atol=1e-15)  # e1 x e2 = n
        r = (pos[i] - c) / length
        B = np.vstack([R, _skew(r) @ R])
        assert np.allclose(st.B[i], B, rtol=0, atol=1e-15)
        assert list(st.Bf[i]) == np.asarray(st.B[i]).ravel().tolist()
        u.append(R.T @ F[i] / load)
    # sum B_i u_i + w' = T (sum A_i F_i + w) / load for any forces
    scaled = np.sum([np.asarray(st.B[i]) @ u[i] for i in range(k)], axis=0) + np.asarray(st.w)
    assert np.allclose(scaled, T @ problem.residual(F) / load, rtol=0, atol=1e-13 * k)
    # the friction data and the search range
    assert st.k == k and st.angle is True and scale_stance(problem, False).stance.angle is False
    assert np.allclose(st.phi, np.arctan(problem.mu), rtol=1e-15, atol=0)
    assert st.mu == problem.mu.tolist()
    assert problem.priorities.tolist() == st.P and st.fr == (problem.mu > 0).tolist()
    friction = problem.priorities[problem.mu > 0]
    assert st.t_max == (float(friction.max()) if friction.size else 1.0)
    # the limit rows, padded, and the squeeze cap row last: G_i u_i - b_i in load units
    user = [int(cc.max_force is not None) + cc.num_limits for cc in problem.contacts]
    assert scaling.user_rows == user and st.m == max(user) + 1
    G, b = problem.limit_rows()
    for i in range(k):
        Gi, bi = np.asarray(st.G[i]), np.asarray(st.b[i])
        assert Gi.shape == (st.m, 3) and bi.shape == (st.m,)
        assert np.allclose(Gi[:-1] @ u[i] - bi[:-1], (G[i] @ F[i] - b[i]) / load, atol=1e-12)
        assert Gi[-1].tolist() == [1.0, 0.0, 0.0] and bi[-1] == SQUEEZE_CAP
        assert np.allclose(st.rho[i][:-1], np.linalg.norm(Gi[:-1], axis=1), atol=1e-15)
        assert st.rho[i][-1] == 0.0


@pytest.mark.parametrize("index", range(0, len(STANCES), 3))
def test_a_dual_wrench_keeps_its_work_and_its_directions(index):
    problem = STANCES[index]
    st, scaling = scale_stance(problem, angle=True)
    rng = np.random.default_rng(1500 + index)
    y_s = rng.standard_normal(6)
    y = np.array(wrench_in_problem_units(y_s.tolist(), scaling))
    T = _T(scaling)
    assert np.allclose(y, T.T @ y_s / scaling.load, rtol=1e-12, atol=0)
    w = rng.standard_normal(6)
    assert math.isclose(y @ w, y_s @ (T @ w / scaling.load), rel_tol=1e-12, abs_tol=1e-14)
    c, length = np.asarray(scaling.centre), scaling.length
    for i, r in enumerate(problem.positions):
        v = y[:3] + np.cross(y[3:], r)  # A_i^T y in the problem's frame
        r_s = (r - c) / length
        v_s = y_s[:3] + np.cross(y_s[3:], r_s)
        assert np.allclose(v, v_s / scaling.load, rtol=0, atol=1e-12 * np.linalg.norm(v_s))
        # and in the contact frame, B_i^T y' (what the kernels use)
        R = _rotations(st)[i]
        assert np.allclose(R.T @ v_s, np.asarray(st.B[i]).T @ y_s, atol=1e-12)
    # and back to the scaled units: y' up to a positive factor, of unit length
    again = np.array(wrench_in_scaled_units(y.tolist(), scaling))
    assert math.isclose(np.linalg.norm(again), 1.0, rel_tol=1e-15)
    assert np.allclose(again, y_s / np.linalg.norm(y_s), rtol=0, atol=1e-12)


def test_balances_is_the_equilibrium_test():
    checked = 0
    for problem in STANCES:
        result = solve_exact(problem)
        if not result.feasible:
            continue
        forces = result.forces.tolist()
        assert balances(problem, forces) == bool(
            np.max(np.abs(problem.residual(result.forces))) <= 1e-10 * problem.load_scale
        )
        if balances(problem, forces):
            checked += 1
            off = [row[:] for row in forces]
            off[-1][2] += 2.01e-10 * problem.load_scale  # just beyond the tolerance
            assert not balances(problem, off)
    assert checked >= 10


def test_separating_result_keeps_the_certificate():
    found = 0
    for problem in STANCES:
        result = solve_exact(problem)
        cert = result.extras["certificate"]
        if result.feasible or cert["kind"] != "separating_wrench":
            continue
        found += 1
        k = problem.num_contacts
        caps = list(cert.get("cap_multipliers") or [0.0] * k)
        limits = list(cert.get("limit_multipliers") or [None] * k)
        got = separating_result(problem, cert["dual_wrench"], caps, limits, "angle", "x")
        assert not got.feasible and got.opening_scale is None and got.forces is None
        assert got.extras["kernel"] == "x" and got.extras["certified"] is True
        assert got.extras["certificate"]["dual_wrench"] == cert["dual_wrench"]
        assert verify_certificate(problem, got)
        assert np.array_equal(got.mu_star, problem.mu)
    assert found >= 2


def _cone_forces(rng, problem, inside, edge=None):
    """Forces at angles 0.05 .. 0.95 phi_i from n_i (``inside``) or 1.05 .. 1.5 phi_i;
    ``edge`` a fixed fraction of phi_i instead (``inside`` then only for cables: along n)."""
    out = []
    for cc in problem.contacts:
        n = cc.normal
        t = np.cross(n, rng.standard_normal(3))
        t /= np.linalg.norm(t)
        phi = math.atan(cc.mu)
        if phi == 0.0:
            theta = 0.0 if inside else 0.1
        else:
            low, high = (0.05, 0.95) if inside else (1.05, 1.5)
            if edge is not None:
                low = high = edge
            theta = phi * rng.uniform(low, high)
        out.append(rng.uniform(0.1, 5.0) * (math.cos(theta) * n + math.sin(theta) * t))
    return np.array(out)


VARIANTS = (
    (True, None),
    (False, None),
    (True, 1.0 - 1e-6),
    (False, 1.0 + 1e-6),
    (True, 1.0 + 1e-10),
    (True, 1e-5),
)


@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_the_upper_bound_is_the_numpy_one(opening):
    rng = np.random.default_rng(1600)
    finite = 0
    for problem in STANCES:
        # inside, outside, 1e-6 either side of the real cone, within its round-off tolerance
        # (1e-10 outside: sigma = P_i, saturated) and tiny angles (1e-5 phi)
        for inside, edge in VARIANTS:
            F = _cone_forces(rng, problem, inside, edge)
            ref = upper_bound(problem, F, opening)
            got = upper_bound_scalar(problem, F.tolist(), opening)
            if math.isinf(ref):
                assert got == ref
            else:
                finite += 1
                assert abs(got - ref) <= 1e-12 * max(1.0, ref)
        # a force along its normal opens nothing
        along = problem.normals * rng.uniform(0.1, 5.0, (problem.num_contacts, 1))
        assert upper_bound_scalar(problem, along.tolist(), opening) == 0.0
    assert finite >= 4 * len(STANCES)


def _margin(problem, y, caps, limits):
    """y . w - sum z_i max_force_i - sum zeta_i . b_i (the sign the strict test reads)."""
    work = 0.0
    for cc, z, zeta in zip(problem.contacts, caps, limits, strict=True):
        work += z * cc.max_force if z > 0 else 0.0
        work += 0.0 if zeta is None else float(np.dot(zeta, cc.limit_bounds))
    return float(y @ problem.wrench) - work


def _size(problem, y):
    return float(np.linalg.norm(y) * np.linalg.norm(problem.wrench))


@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_the_lower_bound_is_the_numpy_one(opening):
    """On the solvers' own certificates (kkt: L = s*; separating: +inf; with cap and limit
    multipliers) and on perturbed and random wrenches (mostly -inf), strict and not."""
    rng = np.random.default_rng(1700)
    kinds = set()
    binding_caps = binding_limits = 0
    for problem in STANCES:
        result = solve_exact(problem, opening)
        cert = result.extras["certificate"]
        y0 = np.asarray(cert.get("dual_wrench", rng.standard_normal(6)), dtype=float)
        k = problem.num_contacts
        caps = list(cert.get("cap_multipliers") or [0.0] * k)
        limits = list(cert.get("limit_multipliers") or [None] * k)
        binding_caps += int(max(caps) > 0)
        binding_limits += int(any(z is not None and max(z) > 0 for z in limits))
        wrenches = (y0, y0 + 1e-3 * np.linalg.norm(y0) * rng.standard_normal(6), -y0, 0 * y0)
        # the multipliers as found, doubled (more work: y . w - work < 0) and halved
        for times in (1.0, 2.0, 0.5):
            z = [times * a for a in caps]
            zeta = [None if a is None else [times * b for b in a] for a in limits]
            for y, strict in itertools.product(wrenches, (True, False)):
                margin = _margin(problem, y, z, zeta)
                if strict and abs(margin) <= 1e-12 * _size(problem, y) and np.any(y):
                    continue  # y . w - work = 0 to round-off (a KKT wrench): a coin flip
                ref = lower_bound(problem, y, z, opening, strict, zeta)
                got = lower_bound_scalar(problem, y.tolist(), z, zeta, opening, strict)
                if math.isinf(ref):
                    assert got == ref, (cert["kind"], strict, times)
                else:
                    assert abs(got - ref) <= 1e-12 * max(1.0, ref), (cert["kind"], strict)
                kinds.add((cert["kind"], "finite" if math.isfinite(got) else str(got)))
    assert ("kkt", "finite") in kinds and ("separating_wrench", "inf") in kinds
    assert any(kind[1] == "-inf" for kind in kinds)
    assert binding_caps >= 1 and binding_limits >= 1


def _to_scaled(problem, st, scaling, result):
    """A problem-unit result as the kernels' scaled (u, y', lambda, zeta')."""
    load = scaling.load
    u = [(R.T @ f / load).tolist() for R, f in zip(_rotations(st), result.forces, strict=True)]
    cert = result.extras["certificate"]
    y_s = load * np.linalg.solve(_T(scaling).T, np.asarray(cert["dual_wrench"]))
    zeta = [[0.0] * st.m for _ in range(st.k)]
    for i, cc in enumerate(problem.contacts):
        j = 0
        if cc.max_force is not None:
            zeta[i][0] = cert["cap_multipliers"][i] * load
            j = 1
        if cc.limit_matrix is not None:
            for a, z in enumerate(cert["limit_multipliers"][i]):
                zeta[i][j + a] = z * load
    return u, y_s.tolist(), list(cert["cone_multipliers"]), zeta


def _kkt_results():
    out = []
    for problem in STANCES:
        result = solve_interior_scalar(problem)
        result = solve_exact(problem) if result is None else result
        if result.feasible and result.extras["certificate"]["kind"] == "kkt":
            out.append((problem, result))
    return out


KKT = _kkt_results()


def test_certified_optimum_rebuilds_a_checked_kkt_result():
    assert len(KKT) >= 10 and any(p.has_limits for p, _ in KKT)
    assert any(bool(np.any(p.mu == 0)) for p, _ in KKT)
    for problem, result in KKT:
        st, scaling = scale_stance(problem, angle=True)
        u, y_s, _lam, zeta = _to_scaled(problem, st, scaling, result)
        lam = [0.125 * (i + 1) for i in range(problem.num_contacts)]  # passed through, unchecked
        got = certified_optimum(problem, st, scaling, u, y_s, lam, zeta, "angle", kernel="x")
        assert got is not None
        assert got.extras["kernel"] == "x" and got.extras["solver"] == "interior"
        assert got.extras["certified"] is True and got.extras["certificate"]["kind"] == "kkt"
        assert verify_certificate(problem, got)
        s = result.opening_scale
        assert abs(got.opening_scale - s) <= 1e-12 * max(1.0, s)
        assert np.allclose(got.forces, result.forces, rtol=0, atol=1e-12 * problem.load_scale)
        cert = got.extras["certificate"]
        assert np.allclose(cert["dual_wrench"], result.extras["certificate"]["dual_wrench"])
        assert cert["cone_multipliers"] == lam
        assert cert["lower"] >= cert["upper"] - 5e-8 * max(1.0, s)


def test_certified_optimum_refuses_what_does_not_check():
    refused = {"equilibrium": 0, "dual": 0}
    for problem, result in KKT:
        st, scaling = scale_stance(problem, angle=True)
        u, y_s, lam, zeta = _to_scaled(problem, st, scaling, result)
        # a force off balance by 1e-8 of the load
        bad = [row[:] for row in u]
        bad[0][0] += 1e-8
        assert certified_optimum(problem, st, scaling, bad, y_s, lam, zeta, "angle", "x") is None
        refused["equilibrium"] += 1
        # a dual wrench that proves less than s* (forces unchanged)
        if result.opening_scale > 1e-3:
            y_bad = (np.asarray(y_s) + 0.3 * np.linalg.norm(y_s) * np.eye(6)[3]).tolist()
            got = certified_optimum(problem, st, scaling, u, y_bad, lam, zeta, "angle", "x")
            assert got is None
            refused["dual"] += 1
    assert refused["equilibrium"] >= 10 and refused["dual"] >= 5


def test_certified_optimum_refuses_forces_outside_the_limits():
    """The optimum without limits of a stance whose limits bind: balanced, a valid certificate
    of the relaxation, but outside the limits."""
    refused = 0
    for problem in STANCES:
        if not problem.has_limits:
            continue
        free_problem = problem.without_limits()
        free = solve_interior_scalar(free_problem)
        free = solve_exact(free_problem) if free is None else free
        if not free.feasible or free.extras["certificate"]["kind"] != "kkt":
            continue
        if problem.limit_violation(free.forces) <= 1e-6 * problem.load_scale:
            continue
        st, scaling = scale_stance(free_problem, angle=True)
        u, y_s, lam, zeta = _to_scaled(free_problem, st, scaling, free)
        ok = certified_optimum(free_problem, st, scaling, u, y_s, lam, zeta, "angle", "x")
        assert ok is not None  # the relaxation's own answer checks
        st, scaling = scale_stance(problem, angle=True)
        zeta = [[0.0] * st.m for _ in range(st.k)]
        assert certified_optimum(problem, st, scaling, u, y_s, lam, zeta, "angle", "x") is None
        refused += 1
    assert refused >= 1


def test_the_zero_certificate():
    # four level feet, the weight inside them: the normal forces alone hold it (s* = 0)
    pos = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
    nrm = [[0.0, 0.0, 1.0]] * 4
    problem = ContactProblem.from_arrays(pos, nrm, [0.5] * 4, [0.0, 0.0, -8.0], [0.0] * 3)
    st, scaling = scale_stance(problem, angle=True)
    u = [[2.0 / scaling.load, 0.0, 0.0] for _ in range(4)]
    got = certified_optimum(problem, st, scaling, u, None, None, None, "angle", "x", zero=True)
    assert got is not None and got.opening_scale == 0.0 and got.feasible
    assert got.extras["certificate"] == {"kind": "zero", "upper": 0.0, "lower": 0.0}
    assert got.extras["kernel"] == "x" and verify_certificate(problem, got)
    assert np.allclose(got.forces, [[0.0, 0.0, 2.0]] * 4, rtol=0, atol=1e-14)
    # a tangential component (still in balance: along e1 = y on the feet at y = +-1) opens a
    # cone: not the zero answer
    assert st.R[1][1] == [0.0, 1.0, 0.0] and st.R[3][1] == [0.0, 1.0, 0.0]
    u[1][1] += 0.1
    u[3][1] -= 0.1
    F = [[scaling.load * a for a in (0.0, ui[1], ui[0])] for ui in u]
    assert np.max(np.abs(problem.residual(F))) <= 1e-14
    got = certified_optimum(problem, st, scaling, u, None, None, None, "angle", "x", zero=True)
    assert got is None


def test_limit_multipliers_drop_padding_clip_negatives_and_scale_back():
    G = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    problem = ContactProblem.from_arrays(
        [[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        [[0.0, 0.0, 1.0]] * 3,
        [0.5, 0.5, 0.5],
        [0.0, 0.0, -10.0],
        [0.0, 0.0, 0.0],
        max_forces=[20.0, None, None],
        limit_matrices=[G, None, G[:1]],
        limit_bounds=[np.array([5.0, 5.0]), None, np.array([4.0])],
    )
    _st, scaling = scale_stance(problem, angle=True)
    assert scaling.user_rows == [3, 0, 1]
    # scaled rows: (cap, limit 0, limit 1) / padding ... / the squeeze cap last
    zeta = [[2.0, -1.0, 4.0, 9.0], [7.0, 7.0, 7.0, 7.0], [3.0, 8.0, 8.0, 8.0]]
    caps, limits = limit_multipliers_in_problem_units(problem, zeta, scaling)
    load = scaling.load
    assert caps == [2.0 / load, 0.0, 0.0]
    assert limits[1] is None
    assert np.allclose(limits[0], [0.0, 4.0 / load], rtol=1e-15, atol=0)
    assert np.allclose(limits[2], [3.0 / load], rtol=1e-15, atol=0)


def _pulled_up(mu=1.0, priority=2.0):
    """Three level feet (normals +z) and a load pulling the robot up: no contact can hold it;
    y = (y_F, 0) with y_F tilted from +z has y . w > 0 and v_i = y_F at every contact."""
    pos = [[1.0, 0.0, 0.0], [-0.5, 0.8, 0.0], [-0.5, -0.8, 0.0]]
    return ContactProblem.from_arrays(
        pos, [[0.0, 0.0, 1.0]] * 3, [mu] * 3, [0.0, 0.0, 5.0], [0.0] * 3, [priority] * 3
    )


@pytest.mark.parametrize("opening", ["angle", "friction"])
def test_the_lower_bound_at_the_edges_of_the_dual_cones(opening):
    problem = _pulled_up()
    phi, P = math.atan(1.0), 2.0

    def bound(room, strict=True):
        beta = 0.5 * math.pi - room  # angle of v = y_F from the normal
        y = [math.sin(beta), 0.0, math.cos(beta), 0.0, 0.0, 0.0]
        got = lower_bound_scalar(problem, y, [0.0] * 3, [None] * 3, opening, strict)
        ref = lower_bound(problem, np.array(y), None, opening, strict)
        assert got == ref or abs(got - ref) <= 1e-12, (room, got, ref)
        return got

    # just inside the real dual cone by 1e-4: a separating wrench
    assert bound(phi * (1.0 + 1e-4)) == math.inf
    # 1e-4 short of it: the opening at which the dual cones still hold it
    room = phi * (1.0 - 1e-4)
    want = P * room / phi if opening == "angle" else P * math.tan(room) / 1.0
    assert math.isclose(bound(room), want, rel_tol=1e-12)
    assert math.isclose(bound(room, strict=False), want, rel_tol=1e-12)
    # the zero wrench proves nothing strictly
    assert lower_bound_scalar(problem, [0.0] * 6, [0.0] * 3, [None] * 3, opening, True) == -math.inf


def test_degenerate_stances_keep_unit_scales():
    """A zero load keeps load = 1; contacts at one point keep length = 1; no friction contact
    (all cables) keeps t_max = 1."""
    problem = _pulled_up()
    zero_load = with_arrays(problem, force=np.zeros(3))
    assert scale_stance(zero_load, True).scaling.load == 1.0
    one_point = with_arrays(problem, positions=np.ones((3, 3)))
    assert scale_stance(one_point, True).scaling.length == 1.0
    cables = with_arrays(problem, mu=np.zeros(3))
    st = scale_stance(cables, True).stance
    assert st.t_max == 1.0 and st.fr == [False] * 3 and st.phi == [0.0] * 3
    assert scale_stance(problem, True).stance.t_max == 2.0  # the largest friction priority
