"""``stanceplan solve --batch`` streaming (forcedist.jsonl): one output line per input line, in
order, strict JSON, vectorised groups equal to single solves, constant memory (issue 12)."""

from __future__ import annotations

import io
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from forcedist.errors import StanceplanError
from forcedist.exact import solve_exact, verify_certificate
from forcedist.jsonl import (
    MIN_INTERIOR_GROUP,
    exact_rows,
    interior_rows,
    read_chunks,
    solve_stream,
)
from forcedist.paper_example import paper_problem
from forcedist.problem import ContactProblem
from forcedist.problem_format import parse_problem
from forcedist.result import ForceDistribution

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from stance_families import hard, standard


def _strict(line: str):
    """json.loads that refuses the non-standard tokens NaN, Infinity, -Infinity."""

    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(line, parse_constant=refuse)


def _stances(n: int, k: int, seed: int) -> list[dict]:
    """Random stances of the hard kind (issue 12): normals tilted up to 1.2 rad, mu 0.15-0.9,
    priorities 1-3, loads near the support polygon (about half infeasible)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        ang = np.linspace(0, 2 * np.pi, k, endpoint=False) + rng.uniform(-0.3, 0.3, k)
        rad = rng.uniform(0.6, 1.2, k)
        pos = np.stack([rad * np.cos(ang), rad * np.sin(ang), -0.6 + 0.15 * rng.normal(size=k)], 1)
        tilt, az = rng.uniform(0, 1.2, k), rng.uniform(0, 2 * np.pi, k)
        nrm = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], 1)
        mu = rng.uniform(0.15, 0.9, k)
        P = rng.choice([1.0, 2.0, 3.0], k)
        W = rng.uniform(5, 20)
        j = rng.integers(k)
        edge = pos[j, :2] + rng.uniform() * (pos[(j + 1) % k, :2] - pos[j, :2])
        centre = pos[:, :2].mean(0)
        com = np.array([*(centre + rng.uniform(0, 0.8) * (edge - centre)), 0.0])
        force = np.array([*(0.1 * W * rng.normal(size=2)), -W])
        out.append(
            {
                "contacts": [
                    {
                        "position": pos[i].tolist(),
                        "normal": nrm[i].tolist(),
                        "mu": float(mu[i]),
                        "priority": float(P[i]),
                    }
                    for i in range(k)
                ],
                "wrench": {"force": force.tolist(), "moment": np.cross(com, force).tolist()},
            }
        )
    return out


def _single(data: dict) -> dict:
    """What ``stanceplan solve`` prints for ``data`` (the exact method), as parsed JSON."""
    return json.loads(json.dumps(solve_exact(ContactProblem.from_dict(data)).to_dict()))


def _solve_one(record):
    return solve_exact(ContactProblem.from_record(record)).to_dict()


def _run(lines: list[bytes], group=exact_rows, **kwargs) -> list[dict]:
    sink = io.StringIO()
    summary = solve_stream(io.BytesIO(b"".join(lines)), sink, _solve_one, group, **kwargs)
    out = [_strict(line) for line in sink.getvalue().splitlines()]
    assert summary.lines == len(out)
    return out


def _result_of(row: dict) -> ForceDistribution:
    """The ForceDistribution of an output row (for verify_certificate)."""
    return ForceDistribution(
        row["feasible"],
        row["method"],
        row["opening"],
        row["opening_scale"],
        np.array(row["mu_star"]),
        None if row["forces"] is None else np.array(row["forces"]),
        None if row["margins"] is None else np.array(row["margins"]),
        row["bounded"],
        {"certificate": row["certificate"]},
    )


def _line(data) -> bytes:
    return (json.dumps(data) + "\n").encode()


def _assert_same(batch: dict, single: dict, where: str, tol: float = 1e-9) -> None:
    """Same keys and values: numbers to ``tol`` relative (absolute below magnitude 1)."""
    if isinstance(single, dict):
        assert isinstance(batch, dict) and set(batch) == set(single), (where, batch, single)
        for key in single:
            _assert_same(batch[key], single[key], f"{where}.{key}", tol)
    elif isinstance(single, list):
        assert isinstance(batch, list) and len(batch) == len(single), where
        for i, (b, s) in enumerate(zip(batch, single, strict=True)):
            _assert_same(b, s, f"{where}[{i}]", tol)
    elif isinstance(single, float) and not isinstance(batch, bool):
        assert isinstance(batch, (int, float)), (where, batch)
        assert math.isclose(batch, single, rel_tol=tol, abs_tol=tol), (where, batch, single)
    else:
        assert batch == single, (where, batch, single)


def _assert_same_row(row: dict, single: dict, where: str, tol: float = 1e-9) -> None:
    """:func:`_assert_same` on two answers to one line; a separating wrench is not unique (the
    scalar kernel of ``solve_exact`` and the vectorised one of the rows may find different
    ones), so for infeasible lines only the certificate's kind is compared (each must verify)."""
    row, single = dict(row), dict(single)
    if not single["feasible"]:
        row_cert, single_cert = row.pop("certificate"), single.pop("certificate")
        assert row_cert["kind"] == single_cert["kind"] == "separating_wrench", where
    _assert_same(row, single, where, tol)


def test_batch_rows_equal_single_solves():
    """Vectorised rows (k = 3, one solve_vector call) equal solve_exact's JSON to 1e-9."""
    stances = _stances(120, 3, seed=11)
    stances.append(paper_problem().to_dict())
    out = _run([_line(d) for d in stances])
    feasible = 0
    for n, (data, row) in enumerate(zip(stances, out, strict=True), start=1):
        assert row.pop("line") == n
        single = _single(data)
        loads = float(np.linalg.norm(data["wrench"]["force"]))
        if not single["feasible"]:
            # a separating wrench is not unique: the scalar kernel (single) and the vectorised
            # one (rows) may find different ones; each must prove infeasibility (checked below)
            row_cert, single_cert = row.pop("certificate"), single.pop("certificate")
            assert row_cert["kind"] == single_cert["kind"] == "separating_wrench"
            _assert_same(row, single, f"line {n}", tol=1e-9 * max(1.0, loads))
            row["certificate"] = row_cert
        else:
            _assert_same(row, single, f"line {n}", tol=1e-9 * max(1.0, loads))
        feasible += row["feasible"]
        # the row is a certified answer on its own
        assert verify_certificate(ContactProblem.from_dict(data), _result_of(row)), n
    assert 20 <= feasible <= 100  # both verdicts are exercised


def test_lines_left_to_the_single_path_are_single_solves():
    """Cables, force limits, k = 2 and k = 4 lines take solve_exact itself: identical output."""
    base = _stances(3, 3, seed=2)
    cable = json.loads(json.dumps(base[0]))
    cable["contacts"][0]["mu"] = 0.0
    capped = json.loads(json.dumps(base[1]))
    capped["contacts"][1]["max_force"] = 7.5
    limited = json.loads(json.dumps(base[2]))
    limited["contacts"][0]["force_limits"] = {"matrix": [[0.0, 0.0, 1.0]], "bound": [2.0]}
    two = {
        "contacts": [
            {"position": [0, 0, 0], "normal": [0, 0, 1], "mu": 0.5},
            {"position": [1, 0, 0], "normal": [0, 0, 1], "mu": 0.5},
        ],
        "wrench": {"force": [0, 0, -2], "moment": [0, 1, 0]},
    }
    four = _stances(2, 4, seed=5)
    stances = [cable, capped, limited, two, *four]
    out = _run([_line(d) for d in [*stances, base[2]]])
    for n, (data, row) in enumerate(zip(stances, out[:-1], strict=True), start=1):
        assert row.pop("line") == n
        assert row == _single(data), n
    # the one vectorised line among them (to 1e-9)
    assert out[-1].pop("line") == len(stances) + 1
    _assert_same_row(out[-1], _single(base[2]), "last line")


def test_alignment_with_blank_bad_crashing_and_non_utf8_lines():
    good = _stances(6, 3, seed=3)
    bad_value = json.loads(json.dumps(good[0]))
    bad_value["contacts"][1]["mu"] = "0.4"
    collinear = {
        "contacts": [{"position": [i, 0, 0], "normal": [0, 0, 1], "mu": 0.5} for i in range(3)],
        "wrench": {"force": [0, 0, -1], "moment": [0, 0, 0]},
    }
    crash = json.loads(json.dumps(good[1]))
    crash["contacts"][0]["name"] = "crash-me"
    lines = [
        _line(good[0]),
        b"\n",
        b"   \t \r\n",
        b'{"contacts": [1, 2\n',
        _line(bad_value),
        b'{"contacts": [], "wrench": {"force": [0, 0, -1], "moment": [0, 0, 0]}} \xff\xfe\n',
        _line(collinear),
        _line(crash),
        _line(good[2]),
        b"[1, 2, 3]\n",
        _line(good[3]).rstrip(b"\n"),  # the last line has no newline
    ]

    def solve_one(record):
        if record.names[0] == "crash-me":
            raise RuntimeError("boom on this line")
        return _solve_one(record)

    def group(records):
        if any(r.names[0] == "crash-me" for r in records):
            raise ZeroDivisionError("the vectorised group failed")
        return exact_rows(records)

    sink = io.StringIO()
    summary = solve_stream(io.BytesIO(b"".join(lines)), sink, solve_one, group, chunk_lines=4)
    out = [_strict(line) for line in sink.getvalue().splitlines()]
    assert [row["line"] for row in out] == list(range(1, len(lines) + 1))
    errors = {row["line"]: row["error"] for row in out if "error" in row}
    assert set(errors) == {2, 3, 4, 5, 6, 7, 8, 10}
    assert summary.errors == 8 and summary.lines == 11
    assert errors[2].startswith("blank line") and errors[3].startswith("blank line")
    assert "invalid JSON" in errors[4]
    assert "contacts[1].mu must be a JSON number, got the string '0.4'" in errors[5]
    assert "not UTF-8" in errors[6] and "0xff" in errors[6]
    assert "collinear" in errors[7]
    assert errors[8] == "internal error: RuntimeError: boom on this line"
    assert "a problem must be a JSON object, got an array of 3" in errors[10]
    # the crash's group fell back to single solves: its neighbours are answered all the same
    for n, data in ((1, good[0]), (9, good[2]), (11, good[3])):
        row = dict(out[n - 1])
        row.pop("line")
        _assert_same_row(row, _single(data), f"line {n}")


def test_error_messages_equal_the_single_solves():
    """A bad line's error object carries the message ``stanceplan solve`` prints for it."""
    good = _stances(1, 3, seed=4)[0]
    bad = []
    for key, value in (("mu", -0.2), ("priority", 0.0), ("max_force", -1.0), ("normal", [0, 0, 0])):
        data = json.loads(json.dumps(good))
        data["contacts"][2][key] = value
        bad.append(data)
    out = _run([_line(d) for d in bad])
    for data, row in zip(bad, out, strict=True):
        with pytest.raises(StanceplanError) as info:
            solve_exact(ContactProblem.from_dict(data))
        assert row["error"] == str(info.value)


def test_overlong_line_bom_and_crlf():
    good = _stances(2, 3, seed=6)
    lines = [
        b"\xef\xbb\xbf" + _line(good[0]).replace(b"\n", b"\r\n"),
        b"[" + b" " * 5000 + b"]\n",
        _line(good[1]).replace(b"\n", b"\r\n"),
    ]
    out = _run(lines, max_line_bytes=4096)
    assert [row["line"] for row in out] == [1, 2, 3]
    assert "error" not in out[0] and "error" not in out[2]
    assert out[1]["error"].startswith("line too long") and "4096 bytes" in out[1]["error"]


def test_reader_is_lazy_and_output_is_flushed_per_chunk():
    """The mechanism of constant memory: a chunk of output is written (and flushed) before the
    next chunk of input is read, and no more than one chunk is held."""
    line = _line(paper_problem().to_dict())
    total = 1000
    chunk = 64

    class Source(io.RawIOBase):
        """An endless-looking input that counts the lines handed out."""

        def __init__(self):
            self.given = 0

        def readable(self):
            return True

        def readline(self, size=-1):
            if self.given == total:
                return b""
            self.given += 1
            return line

    class Sink(io.StringIO):
        def __init__(self, source):
            super().__init__()
            self.source = source
            self.read_at_flush: list[int] = []
            self.lines_at_flush: list[int] = []

        def flush(self):
            self.read_at_flush.append(self.source.given)
            self.lines_at_flush.append(self.getvalue().count("\n"))

    source = Source()
    sink = Sink(source)
    summary = solve_stream(source, sink, _solve_one, exact_rows, chunk_lines=chunk)
    assert summary.lines == total and summary.errors == 0
    flushes = len(sink.read_at_flush)
    assert flushes == math.ceil(total / chunk)
    # at each flush, the reader is exactly one chunk ahead of nothing: it has read only the
    # lines whose results were just written
    assert sink.read_at_flush == sink.lines_at_flush
    assert sink.lines_at_flush == [min(total, chunk * (i + 1)) for i in range(flushes)]


def test_read_chunks_bounds_lines_and_bytes():
    data = b"".join(b"x" * 99 + b"\n" for _ in range(50))
    chunks = list(read_chunks(io.BytesIO(data), chunk_lines=20, chunk_bytes=10**6))
    assert [len(c) for c in chunks] == [20, 20, 10]
    chunks = list(read_chunks(io.BytesIO(data), chunk_lines=1000, chunk_bytes=1000))
    assert [len(c) for c in chunks] == [10] * 5


def test_group_sizes_follow_contact_counts():
    """One group solver call per (chunk, k): the mixed-k chunk is split by k, in order."""
    stances = _stances(5, 3, seed=7) + _stances(2, 4, seed=8) + _stances(3, 3, seed=9)
    calls: list[tuple[int, int]] = []

    def group(records):
        calls.append((records[0].num_contacts, len(records)))
        assert len({r.num_contacts for r in records}) == 1
        return exact_rows(records)

    sink = io.StringIO()
    lines = b"".join(_line(d) for d in stances)
    summary = solve_stream(io.BytesIO(lines), sink, _solve_one, group, chunk_lines=6)
    assert sorted(calls) == sorted([(3, 5), (4, 1), (4, 1), (3, 3)])
    assert summary.grouped == 8  # the 4-contact lines are left to solve_exact
    out = [_strict(line) for line in sink.getvalue().splitlines()]
    assert [row["line"] for row in out] == list(range(1, 11))


def test_exact_rows_leaves_what_it_cannot_certify():
    records = [parse_problem(d) for d in _stances(4, 3, seed=10)]
    near_collinear = parse_problem(
        {
            "contacts": [
                {"position": [0, 0, 0], "normal": [0, 0, 1], "mu": 0.5},
                {"position": [1, 0, 0], "normal": [0, 0, 1], "mu": 0.5},
                {"position": [2, 1e-11, 0], "normal": [0, 0, 1], "mu": 0.5},
            ],
            "wrench": {"force": [0, 0, -1], "moment": [0, 0, 0]},
        }
    )
    rows = exact_rows([*records, near_collinear])
    assert rows[-1] is None
    assert all(row is not None for row in rows[:-1])


def _odd_lines(stances: list[dict]) -> tuple[dict, dict, dict]:
    """Copies of the first three stances with a load of 1e35 times theirs (solve_exact rescales
    it), a zero load, and priorities spanning 10 x PRIORITY_RATIO_MAX (a PriorityError)."""
    from forcedist.units import PRIORITY_RATIO_MAX

    huge = json.loads(json.dumps(stances[0]))
    huge["wrench"] = {key: [1e35 * x for x in v] for key, v in huge["wrench"].items()}
    zero = json.loads(json.dumps(stances[1]))
    zero["wrench"] = {"force": [0.0, 0.0, 0.0], "moment": [0.0, 0.0, 0.0]}
    spread = json.loads(json.dumps(stances[2]))
    spread["contacts"][0]["priority"] = 1.0
    spread["contacts"][1]["priority"] = 10.0 * PRIORITY_RATIO_MAX
    return huge, zero, spread


def test_rows_leave_rescaled_zero_load_and_priority_error_lines_to_the_single_path():
    """Lines solve_exact would rescale (a load of 1e35 N), a zero load and priorities spanning
    more than PRIORITY_RATIO_MAX are not vectorised (None: the single-line path answers them,
    the last one with its PriorityError on that line only), and they do not stop the group:
    the other lines of the same call are vectorised."""

    stances = _stances(6, 3, seed=12)
    huge, zero, spread = _odd_lines(stances)
    records = [parse_problem(d) for d in (huge, zero, spread, *stances[3:])]
    rows = exact_rows(records)
    assert rows[:3] == [None, None, None]
    assert all(row is not None for row in rows[3:])
    out = _run([_line(d) for d in (huge, zero, spread, *stances[3:])])
    assert "error" not in out[0] and "error" not in out[1]
    assert out[0]["certified"] and out[1]["opening_scale"] == 0.0
    assert "priorities span a ratio" in out[2]["error"]
    for data, row in zip(stances[3:], out[3:], strict=True):
        row.pop("line")
        _assert_same_row(row, _single(data), "other line")


# two hard stances whose optimum saturates a cone (s* > P_i of a contact): the vectorised fast
# path (then solve_batch's) has returned them "certified" with a dual wrench whose Farkas bound
# is only P_i < s*
SATURATED = [
    '{"contacts": [{"position": [-1.1018344598617, -0.2588498249996325, -0.7760517010081998], '
    '"normal": [-0.3131949647818889, -0.8775503088397038, 0.36306248703303406], "mu": '
    '0.5971311913453354, "priority": 3.0}, {"position": [0.4874507891267253, -0.5782852565093068, '
    '-0.6802783764344743], "normal": [-0.6359764741274699, 0.2586057555712145, 0.7270880191158652]'
    ', "mu": 0.6939838479745671, "priority": 1.0}, {"position": [0.19219080207784656, '
    '1.1230670282753128, -0.8279846099487085], "normal": [-0.11035298973960489, '
    '0.08002694946419969, 0.9906653849887888], "mu": 0.7810333593801815, "priority": 2.0}], '
    '"wrench": {"force": [-0.16714405291684042, -1.2564113445362244, -16.901806314118463], '
    '"moment": [-12.947988743297415, 6.033555539467413, -1.1453552432248357]}}',
    '{"contacts": [{"position": [0.39245990640119816, 0.8764598757807713, -0.5920470523450796], '
    '"normal": [-0.5415600566844545, 0.0756389501677495, 0.83725232410633], "mu": '
    '0.7282146068213855, "priority": 2.0}, {"position": [-0.9296663594284672, -0.131377227124978, '
    '-0.3573339712098578], "normal": [0.06363998098699455, 0.09138599964103203, '
    '0.9937799313175851], "mu": 0.7701261094928057, "priority": 3.0}, {"position": '
    '[0.6619394632184761, -0.6451852938687422, -0.5804451076503345], "normal": '
    '[-0.37266886901940394, -0.8417134333209934, 0.39068710015917335], "mu": 0.7733786444862977, '
    '"priority": 1.0}], "wrench": {"force": [-0.4073238941432448, -0.0705360629796449, '
    '-11.88756597684624], "moment": [-4.227327973579806, -3.067715923939435, '
    "0.22919929285293997]}}",
]


def test_rows_pass_their_own_certificate_check():
    """A vectorised row is given only if it passes verify_certificate; else the line is solved
    by solve_exact (whose answer these are: saturated optima, s* > min P_i)."""
    records = [parse_problem(json.loads(text)) for text in SATURATED]
    for record, row in zip(records, exact_rows(records), strict=True):
        problem = ContactProblem.from_record(record)
        single = solve_exact(problem)
        assert single.opening_scale > min(problem.priorities)  # saturated
        if row is not None:
            assert verify_certificate(problem, _result_of(row))
    out = _run([text.encode() + b"\n" for text in SATURATED])
    for text, row in zip(SATURATED, out, strict=True):
        row.pop("line")
        _assert_same_row(row, _single(json.loads(text)), "saturated")
        assert verify_certificate(ContactProblem.from_dict(json.loads(text)), _result_of(row))


# -- k >= 4: one vectorised interior call per (chunk, k) -------------------------------------------


def _family_lines(family, n: int, k: int, seed: int) -> list[dict]:
    """n stances of ``family`` (benchmarks/stance_families.py) as JSON problems, with the edges
    of issue 12 mixed in by line index j: j % 5 == 1 a cable (mu = 0 on contact 1), j % 5 == 2
    a ``max_force`` on contact 2 of a third of the weight (binds on many stances), j % 5 == 3
    priorities over four decades (0.01 and 100 on contacts 1, 2), j % 7 == 6 a linear force
    limit (contact 3: its x component at most 0.5 N)."""
    s = family(n, k, seed=seed)
    out = []
    for j in range(n):
        contacts = [
            {
                "position": s.positions[j, i].tolist(),
                "normal": s.normals[j, i].tolist(),
                "mu": float(s.mu[j, i]),
                "priority": float(s.priorities[j, i]),
            }
            for i in range(k)
        ]
        weight = float(np.linalg.norm(s.force[j]))
        if j % 5 == 1:
            contacts[0]["mu"] = 0.0
        elif j % 5 == 2:
            contacts[1]["max_force"] = weight / 3
        elif j % 5 == 3:
            contacts[0]["priority"], contacts[1]["priority"] = 0.01, 100.0
        if j % 7 == 6:
            contacts[2]["force_limits"] = {"matrix": [[1.0, 0.0, 0.0]], "bound": [0.5]}
        out.append(
            {
                "contacts": contacts,
                "wrench": {"force": s.force[j].tolist(), "moment": s.moment[j].tolist()},
            }
        )
    return out


def _assert_equivalent(row: dict, single: dict, where: str, tol: float = 1e-7) -> bool:
    """``row`` (the vectorised interior kernel's answer) is the answer ``single``
    (``solve_exact``'s, whose first try for 4..12 contacts is the plain-float form of the same
    kernel): the same keys but ``"kernel"`` (that form's tag), the same verdict, solver, limits
    case, "certified" and its reason, the same certificate kind and fields; s*, its bounds and
    mu*, margins to ``tol`` (the certificates' own tolerance, relative to max(1, s*)). Forces,
    dual wrenches and multipliers are not compared (not unique where the optimum is not): the
    caller re-checks the row's certificate against the problem.

    Where the plain-float form declines a stance, ``solve_exact`` goes on to the general conic
    path or the limits' relaxation (not the vectorised kernel at N = 1, slow there: see
    forcedist.exact.solve_interior_one) while the group's vectorised call may certify it: then
    only the answer is compared (verdict, bounded, certified, s*, mu*, margins), the route's
    extras (``solver``, ``limits``, ``conic_solves``, the certificate kind) are not, and the
    route must be one of those later paths. Returns whether the routes differed."""
    row = {key: value for key, value in row.items() if key != "kernel"}
    single = {key: value for key, value in single.items() if key != "kernel"}
    later = single.get("solver") != row.get("solver") or single.get("limits") != row.get("limits")
    if later:
        assert row.get("solver") == "interior", (where, row.get("solver"))
        assert single.get("solver") in ("general", "general+kkt") or single.get("limits") in (
            "inactive",
            "reselected",
            "binding",
            "relaxation infeasible",
        ), (where, single.get("solver"), single.get("limits"))
        for key in ("feasible", "bounded", "certified"):
            assert row.get(key) == single.get(key), (where, key, row.get(key), single.get(key))
        if single["feasible"]:
            s = single["opening_scale"]
            assert abs(row["opening_scale"] - s) <= tol * max(1.0, s), (where, s)
            for key in ("mu_star", "margins"):
                np.testing.assert_allclose(row[key], single[key], atol=1e-6, err_msg=where)
        return True
    assert set(row) == set(single), (where, set(row) ^ set(single))
    for key in ("feasible", "bounded", "certified", "uncertified_reason", "solver", "limits"):
        assert row.get(key) == single.get(key), (where, key, row.get(key), single.get(key))
    cert, cert_single = row["certificate"], single["certificate"]
    assert cert["kind"] == cert_single["kind"] and set(cert) == set(cert_single), where
    if not single["feasible"]:
        assert row["forces"] is row["opening_scale"] is None, where
        return False
    s = single["opening_scale"]
    scale = tol * max(1.0, s)
    assert abs(row["opening_scale"] - s) <= scale, (where, row["opening_scale"], s)
    for key in ("upper", "lower"):
        if key in cert_single:
            assert abs(cert[key] - cert_single[key]) <= scale, (where, key)
    np.testing.assert_allclose(row["mu_star"], single["mu_star"], rtol=0, atol=1e-6, err_msg=where)
    np.testing.assert_allclose(row["margins"], single["margins"], rtol=0, atol=1e-6, err_msg=where)
    return False


def _balanced_in_cones(problem: ContactProblem, row: dict, tol: float = 1e-9) -> None:
    """The row's forces balance the load (to 1e-9 of its scale) and lie inside their real cones
    (|T_i| <= mu_i N_i, to 1e-9 of the load) and under their max_force."""
    F = np.array(row["forces"])
    load = problem.load_scale
    assert np.max(np.abs(problem.residual(F))) <= tol * load
    N = np.einsum("kd,kd->k", F, problem.normals)
    T = np.linalg.norm(F - N[:, None] * problem.normals, axis=-1)
    assert np.all(T - problem.mu * N <= tol * load)
    assert np.all(N - problem.max_forces <= tol * load)


@pytest.mark.parametrize(
    ("family", "k", "n", "seed"),
    [
        (hard, 4, 24, 41),
        (hard, 6, 16, 42),
        (hard, 8, 14, 43),
        (standard, 4, 16, 44),
        (standard, 6, 14, 45),
        (standard, 8, 12, 46),
    ],
)
def test_grouped_k_lines_are_the_single_solves(family, k, n, seed):
    """A chunk of k >= 4 lines is answered by interior_rows (one vectorised interior call for
    the unlimited lines, one for the limited ones): every row is solve_exact's answer to its
    line (_assert_equivalent), passes its own certificate check, and its forces balance the
    load inside the cones; cables, max_force, linear limits, priorities over four decades and
    infeasible lines included. Most lines must be vectorised (the test would fail if the group
    path declined everything)."""
    stances = _family_lines(family, n, k, seed)
    records = [parse_problem(d) for d in stances]
    rows = interior_rows(records)
    grouped = [j for j, row in enumerate(rows) if row is not None]
    assert len(grouped) >= 0.75 * n
    out = _run([_line(d) for d in stances])
    verdicts = set()
    routes = 0  # lines whose single solve took a later path than the group's kernel
    for j, (data, row) in enumerate(zip(stances, out, strict=True)):
        assert row.pop("line") == j + 1
        single = _single(data)
        where = f"{family.__name__} k={k} line {j + 1}"
        routes += _assert_equivalent(row, single, where)
        if rows[j] is not None:
            _assert_equivalent(json.loads(json.dumps(rows[j])), single, where)
        problem = ContactProblem.from_dict(data)
        if row.get("certified"):
            assert verify_certificate(problem, _result_of(row)), where
        if row["feasible"]:
            _balanced_in_cones(problem, row)
        verdicts.add(row["feasible"])
    assert True in verdicts and (family is standard or False in verdicts)  # hard: ~half infeasible
    assert routes <= 0.2 * n, routes
    assert any(stances[j]["contacts"][0]["mu"] == 0.0 for j in grouped)
    assert any("max_force" in stances[j]["contacts"][1] for j in grouped)


def test_interior_rows_decline_small_groups_and_odd_lines():
    """Groups below MIN_INTERIOR_GROUP lines, lines solve_exact would rescale (a load of 1e35),
    zero loads, priorities spanning more than PRIORITY_RATIO_MAX and lines ContactProblem
    refuses are left to solve_exact (None); the other lines of the same call are vectorised, and
    through solve_stream every declined line gets solve_exact's answer or its error."""

    stances = _family_lines(hard, MIN_INTERIOR_GROUP + 4, 4, 47)
    assert interior_rows([parse_problem(d) for d in stances[: MIN_INTERIOR_GROUP - 1]]) == [
        None
    ] * (MIN_INTERIOR_GROUP - 1)
    huge, zero, spread = _odd_lines(stances)
    refused = json.loads(json.dumps(stances[3]))
    refused["contacts"][2]["normal"] = [0.0, 0.0, 0.0]
    odd = [huge, zero, spread, refused]
    lines = [*odd, *stances[4:]]
    rows = interior_rows([parse_problem(d) for d in lines])
    assert rows[:4] == [None] * 4
    assert sum(row is not None for row in rows[4:]) >= 0.75 * (len(lines) - 4)
    out = _run([_line(d) for d in lines])
    assert out[0]["certified"] and out[0]["units"]["load_factor"] != 1.0
    assert out[1]["opening_scale"] == 0.0
    assert "priorities span a ratio" in out[2]["error"]
    assert "zero length" in out[3]["error"]
    assert [row.pop("line") for row in out] == list(range(1, len(lines) + 1))
    for j in range(4, len(lines)):
        _assert_equivalent(out[j], _single(lines[j]), f"line {j + 1}")


def test_mixed_chunks_group_each_contact_count_once():
    """A chunk of mixed 3-, 4- and 6-contact lines (interleaved): one group call per (chunk, k),
    the grouped 4-contact lines answered by interior_rows, the output aligned and in order."""
    k3 = _stances(6, 3, seed=48)
    k4 = _family_lines(hard, MIN_INTERIOR_GROUP, 4, 49)
    k6 = _family_lines(hard, 3, 6, 50)
    lines = []
    for j in range(max(len(k3), len(k4))):
        lines += [d[j] for d in (k3, k4, k6) if j < len(d)]
    calls: list[tuple[int, int, int]] = []

    def group(records):
        rows = exact_rows(records)
        calls.append((records[0].num_contacts, len(records), sum(r is not None for r in rows)))
        return rows

    sink = io.StringIO()
    summary = solve_stream(io.BytesIO(b"".join(_line(d) for d in lines)), sink, _solve_one, group)
    out = [_strict(line) for line in sink.getvalue().splitlines()]
    assert [row["line"] for row in out] == list(range(1, len(lines) + 1))
    by_k = {k: (size, done) for k, size, done in calls}
    assert sorted(by_k) == [3, 4, 6] and len(calls) == 3
    assert by_k[4][0] == MIN_INTERIOR_GROUP and by_k[4][1] >= 0.75 * MIN_INTERIOR_GROUP
    assert by_k[6] == (3, 0)  # below MIN_INTERIOR_GROUP: one by one
    assert summary.grouped == sum(done for _, _, done in calls)
    for j, (data, row) in enumerate(zip(lines, out, strict=True)):
        row.pop("line")
        if len(data["contacts"]) == 3:
            _assert_same_row(row, _single(data), f"line {j + 1}")
        else:
            _assert_equivalent(row, _single(data), f"line {j + 1}")


# -- strict JSON: no output line has a non-standard token ---------------------------------------

_extreme = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False, width=64),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300, 1e100, -1e100, 5e-324, 1.7976931348623157e308]),
    st.integers(min_value=-(10**30), max_value=10**30),
)
_moderate = st.floats(-2.0, 2.0)
_vec = st.lists(_moderate, min_size=3, max_size=3)
_contact = st.fixed_dictionaries(
    {
        "position": _vec,
        "normal": st.tuples(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(0.1, 1.0)).map(
            list
        ),
        "mu": st.one_of(st.floats(0.05, 1.5), st.just(0.0)),
    },
    optional={
        "priority": st.sampled_from([1.0, 2.0, 3.0, 1e-3, 1e3]),
        "max_force": st.floats(0.1, 50),
    },
)


@st.composite
def _problem(draw):
    """Mostly ordinary stances (feasible, infeasible, cables, saturated, zero loads), some with
    one or two values replaced by one at the edges of the float range."""
    data = draw(
        st.fixed_dictionaries(
            {
                "contacts": st.lists(_contact, min_size=2, max_size=4),
                "wrench": st.fixed_dictionaries(
                    {"force": _vec, "moment": st.lists(st.floats(-1, 1), min_size=3, max_size=3)}
                ),
            }
        )
    )
    for _ in range(draw(st.sampled_from([0, 0, 0, 1, 2]))):
        value = draw(_extreme)
        if draw(st.booleans()):
            key = draw(st.sampled_from(["force", "moment"]))
            data["wrench"][key][draw(st.integers(0, 2))] = value
        else:
            contact = data["contacts"][draw(st.integers(0, len(data["contacts"]) - 1))]
            key = draw(st.sampled_from(["position", "normal", "mu", "priority"]))
            if key in ("position", "normal"):
                contact[key][draw(st.integers(0, 2))] = value
            else:
                contact[key] = value
    return data


_line_bytes = st.one_of(
    _problem().map(lambda d: json.dumps(d).encode()),
    _problem().map(lambda d: json.dumps(d).encode()),
    _problem().map(lambda d: json.dumps(d).encode()),
    st.text(max_size=40).map(lambda t: t.replace("\n", " ").encode()),
    st.binary(max_size=40).map(lambda b: b.replace(b"\n", b" ")),
    st.sampled_from([b"NaN", b'{"a": Infinity}', b"[" * 5000, b"1e400", b"null", b""]),
)


@settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(st.lists(_line_bytes, min_size=1, max_size=6))
def test_every_output_line_is_strict_json(lines):
    text = b"\n".join(lines) + b"\n"
    sink = io.StringIO()
    summary = solve_stream(io.BytesIO(text), sink, _solve_one, exact_rows)
    out = sink.getvalue().splitlines()
    assert len(out) == len(lines) == summary.lines
    for n, line in enumerate(out, start=1):
        row = _strict(line)
        assert row["line"] == n
        assert ("error" in row) != ("feasible" in row)
