"""tools/mutate.py: the mutants it makes, the reviewed-equivalent registry, the report's rates.

The tool is a script (``tools/`` is not a package), loaded here from its file. Nothing below runs
a mutation run (that copies the repository and runs tests: minutes); the mutants, the registry
matching and the report are pure functions of their inputs, checked against hand counts.
"""

from __future__ import annotations

import importlib.util
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _load_tool():
    spec = importlib.util.spec_from_file_location("_stanceplan_mutate", ROOT / "tools/mutate.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve their module by name
    spec.loader.exec_module(module)
    return module


mutate = _load_tool()

SOURCE = '''"""A module."""


def clamp(x, limit):
    """Docstring: never mutated."""
    if x <= 0:
        raise ValueError(f"bad {x}")
    y = (x *
         2)
    if limit <= 0:
        return y
    return min(y, limit)
'''


def _changes(found):
    return [(m.operator, m.original, m.replacement) for m in found]


def test_mutants_of_a_small_module_are_the_documented_operators():
    found = mutate.mutants(SOURCE, "pkg/mod.py")
    # by hand: each `if` test negated (`<=` is not a negating comparison, so no other operator
    # yields `not test`), each `<=` -> `<` and its literal 0 -> 1, the raise deleted, `*` -> `/`
    # (its text spans two lines) and 2 -> 3, `min` -> `max`. Never mutated: the docstrings and
    # the f-string error message.
    assert sorted(_changes(found)) == sorted(
        [
            ("condition", "x <= 0", "not (x <= 0)"),
            ("compare", "x <= 0", "(x < 0)"),
            ("number", "0", "1"),
            ("statement", 'raise ValueError(f"bad {x}")', "pass"),
            ("binop", "x *\n         2", "(x / 2)"),
            ("number", "2", "3"),
            ("condition", "limit <= 0", "not (limit <= 0)"),
            ("compare", "limit <= 0", "(limit < 0)"),
            ("number", "0", "1"),
            ("call", "min", "max"),
        ]
    )
    assert [m.index for m in found] == list(range(len(found)))
    for m in found:  # each changes exactly its own span, and compiles
        mutated = m.apply(SOURCE)
        assert mutated[: m.start] == SOURCE[: m.start]
        assert mutated[m.start + len(m.replacement) :] == SOURCE[m.end :]
        compile(mutated, "pkg/mod.py", "exec")


def _entry(**kw):
    base = {"path": "pkg/mod.py", "reason": "a reason"}
    return mutate.Equivalent(**{**base, **kw})


def test_an_equivalent_entry_is_matched_by_its_text_and_line():
    found = mutate.mutants(SOURCE, "pkg/mod.py")
    # the same change `<=` -> `<` occurs on two lines: `line` tells them apart
    entry = _entry(original="limit <= 0", replacement="(limit < 0)")
    matched = mutate.match_equivalents(found, SOURCE, "pkg/mod.py", [entry])
    (index,) = matched
    assert found[index].lineno == 10 and matched[index] is entry
    # a mutant spanning two lines: whitespace runs count as one space, in the text and the line
    binop = _entry(original="x * 2", replacement="(x / 2)", line="y = (x * 2)")
    matched = mutate.match_equivalents(found, SOURCE, "pkg/mod.py", [binop])
    assert [(found[i].lineno, found[i].end_lineno) for i in matched] == [(8, 9)]
    # entries of another module are ignored
    other = _entry(path="pkg/other.py", original="nothing", replacement="(here)")
    assert mutate.match_equivalents(found, SOURCE, "pkg/mod.py", [other]) == {}


TWINS = """
def first(x):
    return x + 1


class Twin:
    def second(self, x):
        return x + 1
"""


def test_equal_lines_in_two_functions_are_told_apart_by_function():
    found = mutate.mutants(TWINS, "pkg/twins.py")
    change = {"path": "pkg/twins.py", "original": "x + 1", "replacement": "(x - 1)"}
    with pytest.raises(SystemExit, match="matches 2 mutants"):
        mutate.match_equivalents(found, TWINS, "pkg/twins.py", [_entry(**change)])
    for function, lineno in (("first", 3), ("second", 8)):
        entry = _entry(function=function, **change)
        (index,) = mutate.match_equivalents(found, TWINS, "pkg/twins.py", [entry])
        assert found[index].lineno == lineno
    with pytest.raises(SystemExit, match="matches 0 mutants"):
        entry = _entry(function="Twin", **change)  # a class is not a def
        mutate.match_equivalents(found, TWINS, "pkg/twins.py", [entry])


def test_a_stale_or_ambiguous_equivalent_entry_stops_the_run():
    found = mutate.mutants(SOURCE, "pkg/mod.py")
    with pytest.raises(SystemExit, match=r"matches 2 mutants.*add a `line`"):
        mutate.match_equivalents(
            found, SOURCE, "pkg/mod.py", [_entry(original="0", replacement="1")]
        )
    with pytest.raises(SystemExit, match=r"matches 0 mutants.*module changed"):
        mutate.match_equivalents(
            found, SOURCE, "pkg/mod.py", [_entry(original="x < 0", replacement="(x <= 0)")]
        )
    # the line text must be the mutant's own line
    with pytest.raises(SystemExit, match="matches 0 mutants"):
        mutate.match_equivalents(
            found,
            SOURCE,
            "pkg/mod.py",
            [_entry(original="x <= 0", replacement="(x < 0)", line="limit")],
        )
    twice = _entry(original="x * 2", replacement="(x / 2)")
    with pytest.raises(SystemExit, match="name the same mutant"):
        mutate.match_equivalents(found, SOURCE, "pkg/mod.py", [twice, twice])


def test_an_equivalent_entry_needs_its_keys_and_a_reason():
    good = {"path": "a.py", "original": "x", "replacement": "y", "reason": "because"}
    assert mutate.equivalent_entries({"equivalent": [good]}) == [
        mutate.Equivalent("a.py", "x", "y", "because")
    ]
    with pytest.raises(SystemExit, match=r"missing \['reason'\]"):
        mutate.equivalent_entries({"equivalent": [{**good, "reason": ""}]})
    with pytest.raises(SystemExit, match=r"unknown keys \['why'\]"):
        mutate.equivalent_entries({"equivalent": [{**good, "why": "x"}]})


def _outcome(index, status, equivalent="", path="pkg/mod.py", killer=""):
    m = mutate.Mutant(path, index, "compare", index + 1, index + 1, 0, 1, "a < b", "(a <= b)")
    return mutate.Outcome(m, status, tests=3, killer=killer, equivalent=equivalent)


def test_the_report_gives_the_raw_and_the_net_survival_rate():
    outcomes = [_outcome(i, "killed") for i in range(6)]
    outcomes += [
        _outcome(6, "timeout"),
        _outcome(7, "survived"),  # not reviewed: a missing test
        _outcome(8, "survived", equivalent="never equal"),
        _outcome(9, "not covered", equivalent="dead branch"),
        _outcome(10, "error: no tests ran"),  # left out of both rates
        _outcome(11, "killed", equivalent="a wrong entry", killer="tests/t.py::test_x"),
    ]
    r = mutate.rates(outcomes)
    # counted: 12 - 1 error = 11; alive: 7, 8, 9; reviewed among them: 8, 9
    assert r == mutate.Rates(counted=11, alive=3, equivalent=2, raw=3 / 11, net=1 / 11)
    text = mutate.report(outcomes)
    row = next(line for line in text.splitlines() if line.startswith("| pkg/mod.py"))
    assert row == "| pkg/mod.py | 11 | 7 | 1 | 2 | 1 | 2 | 27.3% | 9.1% |"
    unexplained = text.split("surviving mutants (not reviewed")[1].split("\n\n")[0]
    assert "#7 " in unexplained and "#8 " not in unexplained and "#9 " not in unexplained
    reviewed = text.split("reviewed equivalent mutants")[1].split("\n\n")[0]
    assert "why: never equal" in reviewed and "why: dead branch" in reviewed
    wrong = text.split("listed as equivalent but KILLED")[1]
    assert "#11 " in wrong and "tests/t.py::test_x" in wrong


def test_the_report_sums_packages_over_their_files():
    outcomes = [
        _outcome(0, "survived", equivalent="r", path="planner/a.py"),
        _outcome(1, "killed", path="planner/a.py"),
        _outcome(0, "survived", path="planner/b.py"),
        _outcome(1, "killed", path="planner/b.py"),
    ]
    text = mutate.report(outcomes)
    assert "| planner | 4 | 2 | 1 | 50.0% | 25.0% |" in text
    assert mutate.rates([]) == mutate.Rates(0, 0, 0, 0.0, 0.0)


def _pyproject_mutate_config():
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    return data["tool"]["stanceplan"]["mutate"]


def test_every_reviewed_equivalent_and_break_in_pyproject_matches_the_code():
    """A module edit that moves an entry's text makes the tool stop; the suite says so first:
    every entry matches exactly one mutant of its module (matched against the mutants without
    the compile check, a superset: stricter about ambiguity, and fast), every break's text
    occurs once."""
    config = _pyproject_mutate_config()
    entries = mutate.equivalent_entries(config)
    for path in sorted({e.path for e in entries}):
        source = (ROOT / path).read_text()
        found = mutate.mutants(source, path, check_compiles=False)
        matched = mutate.match_equivalents(found, source, path, entries)
        assert len(matched) == sum(e.path == path for e in entries)
    for path in sorted({b["path"] for b in config.get("breaks", [])}):
        source = (ROOT / path).read_text()
        assert len(mutate.breaks(source, path, config)) == sum(
            b["path"] == path for b in config["breaks"]
        )


def test_list_marks_the_reviewed_equivalents(capsys):
    config = _pyproject_mutate_config()
    path = "robots/torques.py"  # the smallest module with entries
    entries = [e for e in config.get("equivalent", []) if e["path"] == path]
    assert mutate.main([path, "--list"]) == 0
    out = capsys.readouterr().out
    assert out.count("[reviewed equivalent]") == len(entries) > 0
    assert f"{len(entries)} reviewed equivalent" in out


def test_without_the_compile_check_the_same_mutants_when_all_compile():
    for source, path in ((SOURCE, "pkg/mod.py"), (TWINS, "pkg/twins.py")):
        checked = mutate.mutants(source, path)
        assert checked and mutate.mutants(source, path, check_compiles=False) == checked


def test_killers_of_the_same_function_run_first_and_no_test_is_left_out():
    selected = ["a.py::t1", "a.py::t2", "b.py::t3", "b.py::t4"]
    kills = {"b.py::t4": 3, "a.py::t2": 1, "c.py::gone": 5}  # a killer not covering it: ignored
    ordered = mutate.order_by_killers(selected, kills)
    assert ordered == ["b.py::t4", "a.py::t2", "a.py::t1", "b.py::t3"]
    assert sorted(ordered) == sorted(selected)
    assert mutate.order_by_killers(selected, {}) == selected  # no history: the file order


def test_the_killer_history_counts_kills_per_function():
    source = "def f(x):\n    return x + 1\n\n\ndef g(x):\n    return x - 1\n"
    rows = [
        {"status": "killed", "killer": "t.py::a", "lineno": 2, "extra": {}},  # old row: by line
        {"status": "killed", "killer": "t.py::a", "lineno": 99, "extra": {"function": "f"}},
        {"status": "killed", "killer": "t.py::b", "lineno": 6},
        {"status": "survived", "killer": "", "lineno": 6, "extra": {"function": "g"}},
        {"status": "killed", "killer": "", "lineno": 6},  # a kill without a test id
    ]
    assert mutate.killer_history(rows, source) == {"f": {"t.py::a": 2}, "g": {"t.py::b": 1}}


def test_the_first_failing_test_id_is_kept_whole(tmp_path):
    class Report:
        def __init__(self, nodeid, failed):
            self.nodeid, self.failed = nodeid, failed

    out = tmp_path / "m.killer"
    plugin = mutate._FirstFailure(out)
    plugin.pytest_runtest_logreport(Report("t.py::ok[one]", False))
    assert not out.exists()
    plugin.pytest_runtest_logreport(Report("t.py::test_x[six feet]", True))  # an id with a space
    plugin.pytest_collectreport(Report("u.py", True))
    assert out.read_text() == "t.py::test_x[six feet]"
    log = tmp_path / "m.log"
    log.write_text("FAILED t.py::test_x[six - AssertionError\n")
    assert mutate._first_failure(log) == "t.py::test_x[six feet]"
    out.unlink()
    assert mutate._first_failure(log) == "t.py::test_x[six"  # the summary line, cut


def test_a_logging_statement_is_never_deleted():
    source = (
        "import logging\n"
        "logger = logging.getLogger(__name__)\n\n\n"
        "def f(x):\n"
        '    logger.warning("x %s", x)\n'
        "    g(x)\n"
        "    return x\n"
    )
    found = mutate.mutants(source, "pkg/log.py")
    assert [(m.operator, m.original) for m in found] == [("statement", "g(x)")]


def test_the_modules_own_test_file_runs_first_then_the_cheapest():
    m = mutate.Mutant("pkg/mod.py", 0, "compare", 3, 3, 0, 1, "a < b", "(a <= b)")
    target = "/copy/pkg/mod.py"
    cov = {
        "lines": {
            "tests/test_mod.py::slow": [[target, 3]],
            "tests/test_cheap.py::a": [[target, 3]],
            "tests/test_dear.py::b": [[target, 3]],
            "tests/test_cheap.py::elsewhere": [[target, 9]],
        },
        "durations": {
            "tests/test_mod.py::slow": 9.0,
            "tests/test_dear.py::b": 5.0,
            "tests/test_cheap.py::a": 1.0,
            "tests/test_cheap.py::elsewhere": 0.1,
        },
    }
    assert mutate._select(m, target, cov, []) == [
        "tests/test_mod.py::slow",
        "tests/test_cheap.py::a",
        "tests/test_dear.py::b",
    ]
