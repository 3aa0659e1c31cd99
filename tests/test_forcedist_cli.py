"""``stanceplan example`` and ``stanceplan solve`` (in-process and one subprocess run)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from forcedist import cli as forcedist_cli
from forcedist.paper_example import paper_problem
from planner.cli import main

CONTRACT_KEYS = {"feasible", "forces", "margins", "mu_star", "method", "opening"}


@pytest.fixture()
def problem_file(tmp_path):
    path = tmp_path / "problem.json"
    data = paper_problem().to_dict()
    for contact in data["contacts"]:
        contact.pop("name", None)
    path.write_text(json.dumps(data))
    return path


def test_example_prints_the_table_and_writes_figures(tmp_path, capsys):
    out = tmp_path / "figs"
    assert main(["example", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Eq. (25)" in text and "Eq. (5)" in text and "1.901" in text
    assert "all 65 paper values reproduced" in text
    for name in ("fig2_force_space_graph", "fig6_solution_volume", "fig9_first_intersection"):
        assert (out / f"{name}.png").stat().st_size > 1000
        assert (out / f"{name}.svg").stat().st_size > 1000


def test_solve_prints_the_contract(problem_file, capsys):
    argv = ["solve", str(problem_file), "--method", "incremental"]
    argv += ["--opening", "friction", "--step", "0.1"]
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result) >= CONTRACT_KEYS
    assert result["method"] == "incremental" and result["opening"] == "friction"
    np.testing.assert_allclose(result["mu_star"], [0.12, 0.192, 0.09], atol=1e-9)
    forces = np.array(result["forces"])
    assert forces.shape == (3, 3)
    assert np.abs(paper_problem().residual(forces)).max() < 1e-9


def test_exact_is_the_default_method(problem_file, capsys):
    assert main(["solve", str(problem_file)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["method"] == "exact" and result["opening"] == "angle"
    assert result["opening_scale"] is not None and result["bounded"] is True
    assert np.abs(paper_problem().residual(np.array(result["forces"]))).max() < 1e-9


def test_method_registry_dispatch(problem_file, capsys, monkeypatch):
    calls = []

    def fake(problem, args):
        calls.append(args.method)
        return forcedist_cli.METHODS["incremental"](problem, args)

    monkeypatch.setitem(forcedist_cli.METHODS, "fake", fake)
    assert main(["solve", str(problem_file), "--method", "fake", "--step", "0.05"]) == 0
    assert calls == ["fake"]
    assert json.loads(capsys.readouterr().out)["feasible"] is True


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("{not json", "invalid JSON"),
        ('{"contacts": []}', "missing key 'wrench'"),
        (
            '{"contacts": [{"position": [0,0], "normal": [0,0,1], "mu": 0.2}, '
            '{"position": [1,0,0], "normal": [0,0,1], "mu": 0.2}], '
            '"wrench": {"force": [0,0,-1], "moment": [0,0,0]}}',
            "position",
        ),
        (
            '{"contacts": [{"position": [0,0,0], "normal": [0,0,1], "mu": -1}, '
            '{"position": [1,0,0], "normal": [0,0,1], "mu": 0.2}], '
            '"wrench": {"force": [0,0,-1], "moment": [0,0,0]}}',
            "mu must be >= 0",
        ),
        ("[1, 2]", "JSON object"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, content, needle):
    _exits_2_with_one_line(tmp_path, capsys, content, needle)


def _exits_2_with_one_line(tmp_path, capsys, content: str | None, needle: str, path=None) -> str:
    """``solve`` of ``content`` (or of the file ``path``): exit 2, nothing on stdout, one stderr
    line with ``needle``."""
    if path is None:
        path = tmp_path / "bad.json"
        path.write_text(content)
    assert main(["solve", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], captured.err
    assert "Traceback" not in captured.err
    return lines[0]


def test_unreadable_file_and_bad_values(tmp_path, problem_file, capsys):
    assert main(["solve", str(tmp_path / "missing.json")]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert main(["solve", str(problem_file), "--step", "-1"]) == 2
    assert "--step" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["solve", str(problem_file), "--opening", "sideways"])
    assert info.value.code == 2


def test_collinear_contacts_exit_2(tmp_path, capsys):
    data = {
        "contacts": [{"position": [i, 0, 0], "normal": [0, 0, 1], "mu": 0.5} for i in range(3)],
        "wrench": {"force": [0, 0, -1], "moment": [0, 0, 0]},
    }
    path = tmp_path / "line.json"
    path.write_text(json.dumps(data))
    assert main(["solve", str(path)]) == 2
    assert "collinear" in capsys.readouterr().err


def test_subprocess_solve(problem_file, tmp_path):
    run = _planner("solve", str(problem_file), "--step", "0.05")
    assert run.returncode == 0, run.stderr
    assert set(json.loads(run.stdout)) >= CONTRACT_KEYS
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    run = _planner("solve", str(bad))
    assert run.returncode == 2 and "invalid JSON" in run.stderr and "Traceback" not in run.stderr


def _planner(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """``python -m planner ARGS`` in a child process (text output captured)."""
    return subprocess.run(
        [sys.executable, "-m", "planner", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


# -- issue 12: the edges of solve and solve --batch ---------------------------------------------


def _good() -> dict:
    data = paper_problem().to_dict()
    for contact in data["contacts"]:
        contact.pop("name", None)
    return data


def _edge_cases() -> list[tuple[str, str, str]]:
    """(id, problem text, the message's needle) for every bad input of issue 12."""
    cases = []

    def case(name, needle, change=None, text=None):
        if text is None:
            data = _good()
            change(data)
            text = json.dumps(data)
        cases.append((name, text, needle))

    def set_in(path, value):
        def change(data):
            obj = data
            for key in path[:-1]:
                obj = obj[key]
            obj[path[-1]] = value

        return change

    case(
        "mu-string",
        "contacts[0].mu must be a JSON number, got the string '0.2'",
        set_in(["contacts", 0, "mu"], "0.2"),
    )
    case(
        "position-bool",
        "contacts[1].position[2] must be a JSON number, got true",
        set_in(["contacts", 1, "position", 2], True),
    )
    case(
        "normal-string",
        "contacts[2].normal[0] must be a JSON number",
        set_in(["contacts", 2, "normal", 0], "1"),
    )
    case(
        "priority-bool",
        "contacts[0].priority must be a JSON number, got false",
        set_in(["contacts", 0, "priority"], False),
    )
    case(
        "max-force-string",
        "contacts[1].max_force must be a JSON number",
        set_in(["contacts", 1, "max_force"], "10"),
    )
    case(
        "wrench-string",
        "wrench.moment[1] must be a JSON number",
        set_in(["wrench", "moment", 1], "0"),
    )
    case(
        "unknown-top",
        "the problem has unknown key(s) ['units']; allowed: ['contacts', 'wrench']",
        set_in(["units"], "N"),
    )
    case(
        "unknown-wrench",
        "'wrench' has unknown key(s) ['torque']; allowed: ['force', 'moment']",
        set_in(["wrench", "torque"], [0, 0, 0]),
    )
    case(
        "unknown-contact",
        "contacts[2] has unknown key(s) ['friction']; allowed: [",
        set_in(["contacts", 2, "friction"], 0.5),
    )
    case(
        "int-400-digits",
        "contacts[0].mu is an integer of about 400 digits, beyond the "
        "allowed magnitude: |value| <= 1e+100",
        set_in(["contacts", 0, "mu"], 10**399),
    )
    case(
        "priority-1e300",
        "contacts[1].priority = 1e+300 is beyond the allowed magnitude",
        set_in(["contacts", 1, "priority"], 1e300),
    )
    case(
        "position-1e308",
        "contacts[0].position[0] = 1e+308 is beyond the allowed magnitude",
        set_in(["contacts", 0, "position", 0], 1e308),
    )
    case(
        "too-many-contacts",
        "'contacts' has 10001 item(s); a problem needs 2 to 10000 contacts",
        lambda d: d.__setitem__("contacts", (d["contacts"] * 3334)[:10001]),
    )
    case(
        "one-contact",
        "'contacts' has 1 item(s); a problem needs 2 to 10000",
        lambda d: d.__setitem__("contacts", d["contacts"][:1]),
    )
    case(
        "force-limits-string",
        "contacts[1].force_limits.bound[0] must be a JSON number, got the string '3'",
        set_in(["contacts", 1, "force_limits"], {"matrix": [[0, 0, 1]], "bound": ["3"]}),
    )
    case(
        "force-limits-unknown",
        "contacts[0].force_limits has unknown key(s) ['scale']; allowed: ['bound', 'matrix']",
        set_in(["contacts", 0, "force_limits"], {"matrix": [], "bound": [], "scale": 2}),
    )
    case(
        "nested-100k",
        "invalid JSON: arrays or objects nested too deeply",
        text='{"contacts": ' + "[" * 100_000 + "]" * 100_000 + ', "wrench": {}}',
    )
    case("nan-token", "NaN is not a JSON number", text=json.dumps(_good()).replace("0.1", "NaN", 1))
    case(
        "literal-1e400",
        "must be a finite number, got inf",
        text=json.dumps(_good()).replace('"mu": 0.1', '"mu": 1e400', 1),
    )
    return cases


EDGE_CASES = _edge_cases()


def test_edge_cases_are_all_different_inputs():
    assert len({text for _, text, _ in EDGE_CASES}) == len(EDGE_CASES)
    assert len(EDGE_CASES) >= 17


@pytest.mark.parametrize(
    ("text", "needle"), [c[1:] for c in EDGE_CASES], ids=[c[0] for c in EDGE_CASES]
)
def test_edge_single_solve_exits_2_with_one_named_line(tmp_path, capsys, text, needle):
    assert "coincide" not in _exits_2_with_one_line(tmp_path, capsys, text, needle)


def test_edge_batch_gives_each_bad_line_its_error(tmp_path, capsys):
    good = json.dumps(_good())
    texts = [good]
    for _, text, _ in EDGE_CASES:
        texts += [text, good]
    path = tmp_path / "edges.jsonl"
    path.write_text("\n".join(texts) + "\n")
    assert main(["--progress", "off", "solve", "--batch", str(path)]) == 1
    captured = capsys.readouterr()
    assert captured.err == ""
    out = [_strict_loads(line) for line in captured.out.splitlines()]
    assert [row["line"] for row in out] == list(range(1, len(texts) + 1))
    for i, (_, _, needle) in enumerate(EDGE_CASES):
        bad, after = out[2 * i + 1], out[2 * i + 2]
        assert needle in bad["error"], (needle, bad)
        assert after["feasible"] is True and "error" not in after


def _strict_loads(line: str):
    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(line, parse_constant=refuse)


def test_huge_normal_gives_the_right_answer(tmp_path, capsys):
    """A normal is a direction: (0, 0, 1e300) solves like (0, 0, 1) (no overflow)."""
    data = _good()
    unit = json.loads(json.dumps(data))
    n = np.array(data["contacts"][1]["normal"], dtype=float)
    data["contacts"][1]["normal"] = (n / np.linalg.norm(n) * 1e300).tolist()
    results = []
    for i, problem in enumerate((unit, data)):
        path = tmp_path / f"p{i}.json"
        path.write_text(json.dumps(problem))
        assert main(["solve", str(path)]) == 0
        results.append(json.loads(capsys.readouterr().out))
    assert results[0]["feasible"] and results[1]["feasible"]
    assert results[1]["opening_scale"] == pytest.approx(results[0]["opening_scale"], abs=1e-12)
    np.testing.assert_allclose(results[1]["forces"], results[0]["forces"], atol=1e-10)


def _fake_result(problem, args):
    from forcedist.result import ForceDistribution

    k = problem.num_contacts
    return ForceDistribution(
        True,
        "fake",
        "angle",
        math.inf,
        np.full(k, np.nan),
        np.zeros((k, 3)),
        np.zeros(k),
        False,
        {"certificate": {"upper": math.inf, "lower": -math.inf, "y": np.array([np.nan, 1.0])}},
    )


def test_output_is_strict_json_null_for_non_finite(problem_file, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(forcedist_cli.METHODS, "fake", _fake_result)
    assert main(["solve", str(problem_file), "--method", "fake"]) == 0
    text = capsys.readouterr().out
    assert "Infinity" not in text and "NaN" not in text
    result = _strict_loads(text)
    assert result["opening_scale"] is None and result["mu_star"] == [None] * 3
    assert result["certificate"] == {"upper": None, "lower": None, "y": [None, 1.0]}
    batch = tmp_path / "b.jsonl"
    batch.write_text(problem_file.read_text().replace("\n", " ") + "\n")
    assert main(["solve", "--batch", str(batch), "--method", "fake"]) == 0
    row = _strict_loads(capsys.readouterr().out)
    assert row.pop("line") == 1 and row == result


@pytest.mark.parametrize(
    ("error", "needle"),
    [
        (MemoryError(), "out of memory while solving a problem of 3 contacts"),
        (RuntimeError("kaput"), "internal error: RuntimeError: kaput"),
    ],
)
def test_solver_failure_is_one_line(problem_file, tmp_path, capsys, monkeypatch, error, needle):
    def broken(problem, args):
        raise error

    monkeypatch.setitem(forcedist_cli.METHODS, "broken", broken)
    assert main(["solve", str(problem_file), "--method", "broken"]) == 1
    captured = capsys.readouterr()
    assert captured.out == "" and len(captured.err.strip().splitlines()) == 1
    assert needle in captured.err
    batch = tmp_path / "b.jsonl"
    line = problem_file.read_text().replace("\n", " ")
    batch.write_text(f"{line}\n\n{line}\n")
    assert main(["solve", "--batch", str(batch), "--method", "broken"]) == 1
    out = [_strict_loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [row["line"] for row in out] == [1, 2, 3]
    assert needle.replace(" a problem of 3 contacts", " (3 contacts)") in out[0]["error"]
    assert out[1]["error"].startswith("blank line")


def test_batch_exit_codes_and_stdin(tmp_path, capsys, monkeypatch):
    good = json.dumps(_good())
    path = tmp_path / "ok.jsonl"
    path.write_text(f"{good}\n{good}")  # no final newline
    assert main(["solve", "--batch", str(path)]) == 0
    out = [_strict_loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [row["line"] for row in out] == [1, 2] and all(row["feasible"] for row in out)
    assert main(["solve", "--batch", str(tmp_path / "missing.jsonl")]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert main(["solve", str(path), "--batch", str(path)]) == 2
    capsys.readouterr()

    class Stdin:
        buffer = __import__("io").BytesIO(f"{good}\nnot json\n".encode())

    monkeypatch.setattr(sys, "stdin", Stdin)
    assert main(["solve", "--batch", "-"]) == 1
    out = [_strict_loads(x) for x in capsys.readouterr().out.splitlines()]
    assert out[0]["feasible"] is True and "invalid JSON" in out[1]["error"]


def test_solve_reads_one_problem_from_stdin(problem_file, capsys, monkeypatch):
    """``stanceplan solve -``: the problem from stdin gives exactly the file's answer; bad
    JSON on stdin is exit 2 naming stdin's content."""
    import io

    assert main(["solve", str(problem_file)]) == 0
    from_file = json.loads(capsys.readouterr().out)

    class Stdin:
        buffer = io.BytesIO(problem_file.read_bytes())

    monkeypatch.setattr(sys, "stdin", Stdin)
    assert main(["solve", "-"]) == 0
    assert json.loads(capsys.readouterr().out) == from_file
    assert from_file["feasible"] and len(from_file["forces"]) == 3

    class Broken:
        buffer = io.BytesIO(b'{"contacts": [')

    monkeypatch.setattr(sys, "stdin", Broken)
    assert main(["solve", "-"]) == 2
    err = capsys.readouterr().err
    assert "invalid JSON" in err and len(err.strip().splitlines()) == 1


def test_help_documents_exit_codes(capsys):
    with pytest.raises(SystemExit):
        main(["solve", "--help"])
    text = capsys.readouterr().out
    assert "exit status:" in text and "solve --batch FILE" in text and "10000 contacts" in text


def test_batch_streams_through_a_pipe(tmp_path):
    """Output arrives while the input is still open: the first chunk (4,096 lines, here blank
    ones, each an error object) is answered before the rest of the input is written."""
    run = subprocess.Popen(
        [sys.executable, "-m", "planner", "solve", "--batch", "-"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        run.stdin.write(b"\n" * 5000)
        run.stdin.flush()
        first = run.stdout.readline()  # blocks until the first chunk is written
        assert json.loads(first) == {
            "error": "blank line (one JSON problem per line expected)",
            "line": 1,
        }
        run.stdin.write((json.dumps(_good()) + "\n").encode())
        run.stdin.close()
        rest = run.stdout.read().decode().splitlines()
        assert run.wait(timeout=120) == 1
    finally:
        run.kill()
    assert len(rest) == 5000
    last = json.loads(rest[-1])
    assert last["line"] == 5001 and last["feasible"] is True


@pytest.mark.slow
def test_thousand_contacts_is_one_line_or_an_answer(tmp_path):
    rng = np.random.default_rng(0)
    ang = rng.uniform(0, 2 * np.pi, 1000)
    data = {
        "contacts": [
            {"position": [float(np.cos(a)), float(np.sin(a)), 0.0], "normal": [0, 0, 1], "mu": 0.5}
            for a in ang
        ],
        "wrench": {"force": [0.0, 0.0, -10.0], "moment": [0.1, -0.2, 0.0]},
    }
    path = tmp_path / "k1000.json"
    path.write_text(json.dumps(data))
    run = _planner("solve", str(path), timeout=600)
    assert "Traceback" not in run.stderr
    if run.returncode == 0:
        result = _strict_loads(run.stdout)
        residual = np.array(result["forces"]).sum(axis=0) + np.array([0.0, 0.0, -10.0])
        assert np.abs(residual).max() < 1e-6
    else:
        assert run.returncode == 1 and len(run.stderr.strip().splitlines()) == 1, run.stderr


def test_problem_file_bom_size_and_encoding(tmp_path, capsys, monkeypatch):
    path = tmp_path / "bom.json"
    path.write_bytes(b"\xef\xbb\xbf" + json.dumps(_good()).encode())
    assert main(["solve", str(path)]) == 0
    assert _strict_loads(capsys.readouterr().out)["feasible"] is True
    path.write_bytes(json.dumps(_good()).encode().replace(b'"mu"', b'"\xe9mu"', 1))
    _exits_2_with_one_line(tmp_path, capsys, None, "is not UTF-8 text", path=path)
    monkeypatch.setattr(forcedist_cli, "MAX_PROBLEM_BYTES", 100)
    path.write_text(json.dumps(_good()))
    line = _exits_2_with_one_line(tmp_path, capsys, None, "is larger than", path=path)
    assert "10,000 contacts" in line


def test_single_solve_from_stdin(capsys, monkeypatch):
    import io

    class Stdin:
        buffer = io.BytesIO(json.dumps(_good()).encode())

    monkeypatch.setattr(sys, "stdin", Stdin)
    assert main(["solve", "-"]) == 0
    assert _strict_loads(capsys.readouterr().out)["feasible"] is True
    Stdin.buffer = io.BytesIO(b'{"contacts": [}')
    assert main(["solve", "-"]) == 2
    assert (
        capsys.readouterr().err.strip().startswith("stanceplan solve: error: stdin: invalid JSON")
    )


def test_batch_groups_four_contact_lines_and_keeps_the_contract(tmp_path, capsys):
    """``solve --batch`` on a chunk of 14 four-contact lines (hard family) with a bad line and
    two three-contact lines among them: every line answered in order; the four-contact lines
    vectorised as one group (the -v summary's count) and each answer solve_exact's (verdict,
    "certified", certificate kind, s* to 1e-7)."""
    import re

    from forcedist.exact import solve_exact
    from forcedist.problem import ContactProblem

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from stance_families import hard

    s = hard(14, 4, seed=61)
    texts = [
        json.dumps(
            {
                "contacts": [
                    {
                        "position": s.positions[j, i].tolist(),
                        "normal": s.normals[j, i].tolist(),
                        "mu": float(s.mu[j, i]),
                        "priority": float(s.priorities[j, i]),
                    }
                    for i in range(4)
                ],
                "wrench": {"force": s.force[j].tolist(), "moment": s.moment[j].tolist()},
            }
        )
        for j in range(14)
    ]
    texts[3:3] = [json.dumps(_good()), '{"contacts": 4}', json.dumps(_good())]
    path = tmp_path / "mixed.jsonl"
    path.write_text("\n".join(texts) + "\n")
    assert main(["-v", "--progress", "off", "solve", "--batch", str(path)]) == 1
    captured = capsys.readouterr()
    out = [_strict_loads(line) for line in captured.out.splitlines()]
    assert [row["line"] for row in out] == list(range(1, len(texts) + 1))
    assert "error" in out[4] and all("error" not in row for j, row in enumerate(out) if j != 4)
    summary = re.search(r"(\d+) lines \((\d+) errors, (\d+) vectorised\)", captured.err)
    assert summary is not None and summary.group(1) == str(len(texts)) and summary.group(2) == "1"
    assert int(summary.group(3)) >= 12  # most of the 14 four-contact lines in one group call
    for text, row in zip(texts, out, strict=True):
        if "error" in row:
            continue
        single = solve_exact(ContactProblem.from_dict(json.loads(text))).to_dict()
        assert row["feasible"] == single["feasible"] and row["certified"] == single["certified"]
        assert row["certificate"]["kind"] == single["certificate"]["kind"]
        if single["feasible"]:
            s_star = single["opening_scale"]
            assert abs(row["opening_scale"] - s_star) <= 1e-7 * max(1.0, s_star)
