"""Mutation testing: break one line at a time in a copy of the repository, see if the tests notice.

    python tools/mutate.py planner/verify.py                    # every mutant of one module
    python tools/mutate.py planner/*.py --sample 30 --seed 0    # an estimate for a package
    python tools/mutate.py robots/torques.py --list             # the mutants, nothing run
    python tools/mutate.py --breaks                             # the hand-written breaks

How it works (one module at a time; run it at low priority on a shared machine, ``--nice 10``):

1. The repository's files (``git ls-files``, tracked and untracked-not-ignored) are copied to a
   work folder (``--workdir``, default a new temporary folder); nothing in the checkout is
   touched.
2. **Mutants** come from the module's syntax tree (:func:`mutants`): comparison operators
   (``<`` / ``<=``, ``==`` / ``!=``, ``is`` / ``is not``, ``in`` / ``not in``), arithmetic
   (``+`` / ``-``, ``*`` / ``/``, ``//``, ``%``, ``**``), augmented assignments, ``and`` /
   ``or``, dropped ``not`` and unary minus, negated ``if`` / ``while`` / conditional-expression
   tests, numbers (``n -> n + 1``, ``0.0 -> 1.0``, ``x -> x + 1``), ``True`` / ``False``,
   strings compared with ``==`` / ``in``, ``min`` / ``max``-like calls swapped, ``abs(x) -> x``,
   deleted call statements and ``raise`` statements (``pass``), ``continue`` / ``break``.
   Never mutated: docstrings, annotations, decorators, f-strings and error messages, logging
   calls, ``__all__``. Each mutant replaces the source text of one node, so the rest of the file
   is byte-identical.
3. **Coverage** (one run of the module's tests with a line tracer, :class:`TracePlugin`): which
   tests execute which lines of the module and how long each test takes.
4. Each mutant is written into the copy and the tests that execute its lines run (pytest
   ``-x``: first the tests that killed earlier mutants of the same function, in this run and in
   the ``--prior`` reports, most kills first; then the others, the module's own test file
   ``tests/test_<stem>.py`` first and the other files fastest first) in a forked child of a
   process that has already imported the heavy third-party libraries (NumPy, Pinocchio,
   trimesh, OMPL, matplotlib, ...), with ``PYTHONPATH`` = the copy so command-line subprocesses
   run the mutant too. A mutant is
   *killed* when a test fails (or errors, or the run exceeds 3x the tests' baseline time + 60 s:
   *timeout*), *survived* when they all pass, *not covered* when no test executes its lines
   (a survivor that was not run). A mutant on a line executed only at import time (module
   constants, class bodies, defaults) runs every test of the module's set. The order only
   makes killed mutants cheaper (the first failure stops the run, and a mutant's killer
   usually kills its neighbours in the same function); it never leaves a covering test out, so
   a survivor has passed every test that executes its lines.

**Hand-written breaks** (``--breaks``): wrong answers a reviewer would try that no operator
produces (a marker drawn at another candidate's position, a check skipped for 3-contact states,
the loosest joint limit used for every joint), kept in ``pyproject.toml`` as
``[[tool.stanceplan.mutate.breaks]]`` tables (``name``, ``path``, ``old``: a text found exactly
once in the module, ``new``: its replacement) and run like mutants; each must be killed. A break
whose text no longer occurs once stops the run with its name (the module changed: update it).

The tests of a module are ``[tool.stanceplan.mutate.tests]`` in ``pyproject.toml`` (module path
-> test files); a module not listed there gets ``tests/test_<stem>.py`` plus every test file that
names its dotted module path. ``[tool.stanceplan.mutate] marker`` (default ``"not slow and not
browser"``) selects the tests. The report (``--report FILE``, JSON) lists every mutant with its
outcome and, for killed ones, the first failing test; the terminal shows the survival rate per
file and per package, then each survivor with its line and change.

The survival rate is ``(survived + not covered) / (killed + timeout + survived + not covered)``
(mutants that do not compile are left out). A surviving mutant is either a missing test or an
*equivalent* mutant (one that changes no observable behaviour, e.g. ``<`` -> ``<=`` on a value
that is never equal).

**Reviewed equivalent mutants** are kept in ``pyproject.toml`` as
``[[tool.stanceplan.mutate.equivalent]]`` tables, matched by text (not by mutant number, which
shifts when the module is edited):

- ``path``: the module, e.g. ``"planner/verify.py"``;
- ``original``, ``replacement``: the mutated source text and its replacement exactly as
  ``--list`` prints them (whitespace runs count as one space), e.g. ``"na <= 0"`` and
  ``"(na < 0)"``;
- ``line`` (optional, needed when the same change occurs more than once in the module): a text
  found in the mutant's source line(s), e.g. ``"if na <= 0:"``;
- ``function`` (optional, for equal lines in different functions): the name of the innermost
  ``def`` enclosing the mutant, e.g. ``"contact_statics"``;
- ``reason``: why no observable behaviour changes (the proof a reviewer checks).

Each entry must match exactly one mutant of its module: one that matches none (the code changed)
or several (add or sharpen ``line``) stops the run before anything is copied, naming the entry.
The report gives two rates per file and package: the *raw* survival rate above, and the rate
*net* of reviewed equivalents, ``(survived + not covered - equivalent) / counted`` where
``equivalent`` counts the surviving or not-covered mutants that match an entry; then it lists the
unexplained survivors, each reviewed equivalent with its reason, and any entry whose mutant was
*killed* (the entry is wrong: a test sees the change; remove it). ``--list`` marks the
reviewed equivalents. Hand-written breaks are never equivalent.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import NamedTuple

import pytest

ROOT = Path(__file__).resolve().parent.parent
TRACE_TARGETS_ENV = "STANCEPLAN_MUTATE_TRACE"
TRACE_OUT_ENV = "STANCEPLAN_MUTATE_TRACE_OUT"
COLLECT = "<import>"

# --------------------------------------------------------------------------------------------
# mutants


@dataclass(frozen=True)
class Mutant:
    """One change of one node: ``source[start:end]`` (character offsets) becomes ``replacement``.

    Attributes:
        path: the module, relative to the repository root.
        index: position in the module's mutant list (stable for a given source).
        operator: what kind of change (``"compare"``, ``"binop"``, ...).
        lineno, end_lineno: the lines the replaced text spans (1-based).
        start, end: character offsets of the replaced text in the source.
        original: the replaced text.
        replacement: the new text.
    """

    path: str
    index: int
    operator: str
    lineno: int
    end_lineno: int
    start: int
    end: int
    original: str
    replacement: str
    name: str = ""

    def apply(self, source: str) -> str:
        return source[: self.start] + self.replacement + source[self.end :]

    def describe(self) -> str:
        if self.name:
            return f"{self.path}:{self.lineno} [{self.operator}] {self.name}"
        before = " ".join(self.original.split())
        after = " ".join(self.replacement.split())
        if len(before) > 70:
            before = before[:67] + "..."
        if len(after) > 70:
            after = after[:67] + "..."
        return f"{self.path}:{self.lineno} [{self.operator}] {before}  ->  {after}"


_COMPARE_SWAP = {
    ast.Lt: ast.LtE,
    ast.LtE: ast.Lt,
    ast.Gt: ast.GtE,
    ast.GtE: ast.Gt,
    ast.Eq: ast.NotEq,
    ast.NotEq: ast.Eq,
    ast.Is: ast.IsNot,
    ast.IsNot: ast.Is,
    ast.In: ast.NotIn,
    ast.NotIn: ast.In,
}
_BINOP_SWAP = {
    ast.Add: ast.Sub,
    ast.Sub: ast.Add,
    ast.Mult: ast.Div,
    ast.Div: ast.Mult,
    ast.FloorDiv: ast.Div,
    ast.Mod: ast.Mult,
    ast.Pow: ast.Mult,
}
_CALL_SWAP = {
    "min": "max",
    "max": "min",
    "any": "all",
    "all": "any",
    "argmin": "argmax",
    "argmax": "argmin",
    "minimum": "maximum",
    "maximum": "minimum",
    "nanmin": "nanmax",
    "nanmax": "nanmin",
    "amin": "amax",
    "amax": "amin",
    "floor": "ceil",
    "ceil": "floor",
}
_LOGGING_NAMES = {"logger", "logging", "log", "_logger", "warnings"}


class _Offsets:
    """Character offsets of (line, UTF-8 byte column) positions in a source text."""

    def __init__(self, source: str) -> None:
        self.lines = source.splitlines(keepends=True)
        self.starts = [0]
        for line in self.lines:
            self.starts.append(self.starts[-1] + len(line))

    def __call__(self, lineno: int, col: int) -> int:
        line = self.lines[lineno - 1]
        return self.starts[lineno - 1] + len(line.encode("utf-8")[:col].decode("utf-8"))


def _parents(tree: ast.AST) -> dict[ast.AST, ast.AST]:
    return {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}


def _skipped_subtrees(tree: ast.AST) -> set[ast.AST]:
    """Nodes never mutated, with everything below them (see the module docstring)."""
    skip: list[ast.AST] = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            skip.extend(node.decorator_list)
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if node.returns is not None:
                    skip.append(node.returns)
                for a in (*node.args.posonlyargs, *node.args.args, *node.args.kwonlyargs):
                    if a.annotation is not None:
                        skip.append(a.annotation)
                for a in (node.args.vararg, node.args.kwarg):
                    if a is not None and a.annotation is not None:
                        skip.append(a.annotation)
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                skip.append(body[0])  # docstring
        elif isinstance(node, ast.Module):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                skip.append(body[0])
        elif isinstance(node, ast.AnnAssign):
            skip.append(node.annotation)
        elif isinstance(node, ast.JoinedStr):
            skip.append(node)
        elif isinstance(node, (ast.Raise, ast.Assert)):
            if isinstance(node, ast.Raise) and node.exc is not None:
                skip.append(node.exc)
            if isinstance(node, ast.Assert):
                skip.append(node)
        elif _never_mutated(node):
            skip.append(node)
    out: set[ast.AST] = set()
    for root in skip:
        out.update(ast.walk(root))
    return out


def _never_mutated(node: ast.AST) -> bool:
    """Logging calls (and the statements that are one), ``__all__``, imports, ``if
    TYPE_CHECKING:`` blocks."""
    if isinstance(node, ast.Call):
        return _is_logging_call(node)
    if isinstance(node, ast.Expr) and isinstance(node.value, ast.Call):
        return _is_logging_call(node.value)  # deleting it changes only the log
    if isinstance(node, ast.Assign):
        return any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets)
    if isinstance(node, ast.If):
        return _is_type_checking(node.test)
    return isinstance(node, (ast.Import, ast.ImportFrom))


def _is_type_checking(test: ast.AST) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _is_logging_call(call: ast.Call) -> bool:
    func = call.func
    while isinstance(func, ast.Attribute):
        if isinstance(func.value, ast.Name) and func.value.id in _LOGGING_NAMES:
            return True
        func = func.value
    return isinstance(func, ast.Name) and func.id in {"print"}


_NEGATING = (ast.Eq, ast.NotEq, ast.Is, ast.IsNot, ast.In, ast.NotIn)


def _negated_elsewhere(test: ast.AST) -> bool:
    """Whether another operator already yields ``not test`` (a one-operator ``==``, ``is``,
    ``in`` comparison is swapped, a ``not`` is dropped): no second, equivalent mutant."""
    if isinstance(test, ast.UnaryOp) and isinstance(test.op, ast.Not):
        return True
    return (
        isinstance(test, ast.Compare) and len(test.ops) == 1 and isinstance(test.ops[0], _NEGATING)
    )


def _paren(text: str) -> str:
    return f"({text})"


def _number_mutation(value: int | float) -> int | float | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return value + 1
    if isinstance(value, float):
        if value != value or value in (float("inf"), float("-inf")):
            return None
        return 1.0 if value == 0.0 else value + 1.0
    return None


def mutants(source: str, path: str, *, check_compiles: bool = True) -> list[Mutant]:
    """Every mutant of ``source`` (module docstring, step 2), in source order; with
    ``check_compiles=False`` the ones that would not compile are kept (a superset, numbered
    differently: for text matching only, ~10x faster)."""
    tree = ast.parse(source)
    parents = _parents(tree)
    skip = _skipped_subtrees(tree)
    offset = _Offsets(source)
    lines = source.splitlines()
    found: list[tuple[str, ast.AST, str]] = []

    def node_text(node: ast.AST) -> str:
        return source[
            offset(node.lineno, node.col_offset) : offset(node.end_lineno, node.end_col_offset)
        ]

    def add(operator: str, node: ast.AST, replacement: str) -> None:
        found.append((operator, node, replacement))

    for node in ast.walk(tree):
        if node in skip or not hasattr(node, "lineno"):
            continue
        if "pragma: no mutate" in lines[node.lineno - 1]:
            continue
        if isinstance(node, ast.Compare):
            for i, op in enumerate(node.ops):
                new = _COMPARE_SWAP.get(type(op))
                if new is None:
                    continue
                ops = list(node.ops)
                ops[i] = new()
                clone = ast.Compare(node.left, ops, node.comparators)
                add("compare", node, _paren(ast.unparse(clone)))
            for operand in (node.left, *node.comparators):
                if isinstance(operand, ast.Constant) and isinstance(operand.value, str):
                    add("string", operand, repr("XX" + operand.value + "XX"))
        elif isinstance(node, ast.BinOp):
            new = _BINOP_SWAP.get(type(node.op))
            if new is not None:
                clone = ast.BinOp(node.left, new(), node.right)
                add("binop", node, _paren(ast.unparse(clone)))
        elif isinstance(node, ast.AugAssign):
            new = _BINOP_SWAP.get(type(node.op))
            if new is not None:
                clone = ast.AugAssign(node.target, new(), node.value)
                add("augassign", node, ast.unparse(clone))
        elif isinstance(node, ast.BoolOp):
            new_op = ast.Or() if isinstance(node.op, ast.And) else ast.And()
            add("boolop", node, _paren(ast.unparse(ast.BoolOp(new_op, node.values))))
        elif isinstance(node, ast.UnaryOp):
            if isinstance(node.op, (ast.Not, ast.USub)):
                add("unary", node, _paren(node_text(node.operand)))
        elif isinstance(node, (ast.If, ast.While, ast.IfExp)):
            if not _negated_elsewhere(node.test):
                add("condition", node.test, f"not {_paren(node_text(node.test))}")
        elif isinstance(node, ast.Constant):
            parent = parents.get(node)
            if isinstance(node.value, bool):
                add("constant", node, repr(not node.value))
            elif isinstance(node.value, (int, float)):
                if isinstance(parent, ast.UnaryOp) and isinstance(parent.op, ast.USub):
                    pass  # -x: the literal x is still mutated, as x + 1
                new_value = _number_mutation(node.value)
                if new_value is not None:
                    add("number", node, repr(new_value))
        elif isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
            if name in _CALL_SWAP:
                swapped = _CALL_SWAP[name]
                if isinstance(func, ast.Attribute):
                    text = node_text(func.value) + "." + swapped
                else:
                    text = swapped
                found.append(("call", func, text))
            elif name == "abs" and isinstance(func, ast.Name) and len(node.args) == 1:
                add("call", node, _paren(node_text(node.args[0])))
        elif isinstance(node, ast.Raise) or (
            isinstance(node, ast.Expr) and isinstance(node.value, ast.Call)
        ):
            add("statement", node, "pass")
        elif isinstance(node, ast.Continue):
            add("statement", node, "break")
        elif isinstance(node, ast.Break):
            add("statement", node, "continue")

    out: list[Mutant] = []
    seen: set[tuple[int, int, str]] = set()
    for operator, node, replacement in sorted(
        found, key=lambda t: (t[1].lineno, t[1].col_offset, t[0], t[2])
    ):
        start = offset(node.lineno, node.col_offset)
        end = offset(node.end_lineno, node.end_col_offset)
        original = source[start:end]
        key = (start, end, replacement)
        if key in seen or replacement == original or _paren(original) == replacement:
            continue
        seen.add(key)
        mutant = Mutant(
            path, len(out), operator, node.lineno, node.end_lineno, start, end, original,
            replacement,
        )  # fmt: skip
        if check_compiles:
            try:
                compile(mutant.apply(source), path, "exec")
            except SyntaxError:
                continue
        out.append(mutant)
    return [Mutant(**{**asdict(m), "index": i}) for i, m in enumerate(out)]


def breaks(source: str, path: str, config: dict) -> list[Mutant]:
    """The hand-written breaks of ``path`` (``[[tool.stanceplan.mutate.breaks]]``: ``name``,
    ``path``, ``old`` = a text found exactly once in the module, ``new`` = its replacement),
    as mutants of operator ``"break"``. A break whose ``old`` text is missing or not unique
    raises ``SystemExit`` naming it (the module changed: update the break)."""
    out = []
    for entry in config.get("breaks", []):
        if entry.get("path") != path:
            continue
        old, new, name = entry["old"], entry["new"], entry["name"]
        count = source.count(old)
        if count != 1:
            raise SystemExit(
                f"mutate: break {name!r}: its old text occurs {count} times in {path} "
                "(must be exactly once; update the break in pyproject.toml)"
            )
        start = source.index(old)
        end = start + len(old)
        lineno = source.count("\n", 0, start) + 1
        end_lineno = source.count("\n", 0, end) + 1
        compile(source[:start] + new + source[end:], path, "exec")
        out.append(Mutant(path, len(out), "break", lineno, end_lineno, start, end, old, new, name))
    return out


@dataclass(frozen=True)
class Equivalent:
    """A reviewed equivalent mutant (``[[tool.stanceplan.mutate.equivalent]]``, module docstring).

    Attributes:
        path: the module, relative to the repository root.
        original: the mutated source text, as ``--list`` prints it.
        replacement: its replacement, as ``--list`` prints it.
        reason: why the change is not observable.
        line: a text of the mutant's source line(s), to tell equal changes apart ("" = any).
        function: the innermost ``def`` enclosing the mutant ("" = any).
    """

    path: str
    original: str
    replacement: str
    reason: str
    line: str = ""
    function: str = ""

    def describe(self) -> str:
        where = f" (line with {self.line!r})" if self.line else ""
        where += f" (in {self.function})" if self.function else ""
        return f"{self.path}: {self.original!r} -> {self.replacement!r}{where}"


def _squash(text: str) -> str:
    return " ".join(text.split())


def equivalent_entries(config: dict) -> list[Equivalent]:
    """The ``[[tool.stanceplan.mutate.equivalent]]`` tables; an entry without ``path``,
    ``original``, ``replacement`` and a non-empty ``reason``, or with an unknown key, raises
    ``SystemExit`` naming it."""
    out = []
    allowed = {"path", "original", "replacement", "reason", "line", "function"}
    for number, entry in enumerate(config.get("equivalent", []), start=1):
        missing = [k for k in ("path", "original", "replacement", "reason") if not entry.get(k)]
        unknown = sorted(set(entry) - allowed)
        if missing or unknown:
            raise SystemExit(
                f"mutate: equivalent entry {number} ({entry.get('path', '?')}: "
                f"{entry.get('original', '?')!r}): missing {missing}, unknown keys {unknown} "
                f"(allowed: {sorted(allowed)}; update pyproject.toml)"
            )
        out.append(Equivalent(**{k: str(v) for k, v in entry.items()}))
    return out


def _enclosing_functions(source: str) -> dict[int, str]:
    """Line -> name of the innermost ``def`` whose body spans it."""
    out: dict[int, tuple[int, str]] = {}  # line -> (depth, name)
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            depth = node.col_offset
            for line in range(node.lineno, (node.end_lineno or node.lineno) + 1):
                if line not in out or out[line][0] < depth:
                    out[line] = (depth, node.name)
    return {line: name for line, (_, name) in out.items()}


def match_equivalents(
    found: list[Mutant], source: str, path: str, entries: list[Equivalent]
) -> dict[int, Equivalent]:
    """Mutant index -> its reviewed entry, for the entries of ``path``; ``found`` must be every
    mutant of the module (not a sample), so that a stale entry is noticed. An entry matching no
    mutant or more than one raises ``SystemExit`` naming it (module docstring)."""
    lines = source.splitlines()
    functions = _enclosing_functions(source)
    out: dict[int, Equivalent] = {}
    for entry in entries:
        if entry.path != path:
            continue
        hits = [
            m
            for m in found
            if _squash(m.original) == _squash(entry.original)
            and _squash(m.replacement) == _squash(entry.replacement)
            and _squash(entry.line) in _squash(" ".join(lines[m.lineno - 1 : m.end_lineno]))
            and (not entry.function or functions.get(m.lineno) == entry.function)
        ]
        if len(hits) != 1:
            where = ", ".join(f"#{m.index} line {m.lineno}" for m in hits)
            hint = (
                "the module changed: update or remove the entry"
                if not hits
                else f"{where}: add a `line` text that only one of them has"
            )
            raise SystemExit(
                f"mutate: equivalent entry {entry.describe()} matches {len(hits)} mutants "
                f"({hint}; pyproject.toml)"
            )
        if hits[0].index in out:
            raise SystemExit(
                f"mutate: equivalent entries {out[hits[0].index].describe()} and "
                f"{entry.describe()} name the same mutant #{hits[0].index}"
            )
        out[hits[0].index] = entry
    return out


# --------------------------------------------------------------------------------------------
# coverage: a pytest plugin (loaded with ``-p mutate`` in the coverage run)


class TracePlugin:
    """Records, per test, the lines of the target files it executes (setup, call, teardown)
    and its duration; lines executed outside any test (imports, collection) go to
    ``"<import>"``."""

    def __init__(self, targets: set[str], out: str) -> None:
        self.targets = targets
        self.out = out
        self.current = COLLECT
        self.lines: dict[str, set[tuple[str, int]]] = {COLLECT: set()}
        self.durations: dict[str, float] = {}
        self.outcomes: dict[str, str] = {}
        import threading

        threading.settrace(self._global)
        sys.settrace(self._global)

    def _global(self, frame, event, arg):
        if frame.f_code.co_filename in self.targets:
            self.lines.setdefault(self.current, set()).add(
                (frame.f_code.co_filename, frame.f_lineno)
            )
            return self._local
        return None

    def _local(self, frame, event, arg):
        if event == "line":
            self.lines.setdefault(self.current, set()).add(
                (frame.f_code.co_filename, frame.f_lineno)
            )
        return self._local

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(self, item, nextitem):
        self.current = item.nodeid
        started = time.perf_counter()
        sys.settrace(self._global)
        yield
        self.durations[item.nodeid] = time.perf_counter() - started
        self.current = COLLECT

    def pytest_runtest_logreport(self, report):
        if report.failed:
            self.outcomes[report.nodeid] = "failed"
        else:
            self.outcomes.setdefault(report.nodeid, report.outcome)

    def pytest_sessionfinish(self, session, exitstatus):
        sys.settrace(None)
        data = {
            "lines": {k: sorted(v) for k, v in self.lines.items()},
            "durations": self.durations,
            "outcomes": self.outcomes,
        }
        Path(self.out).write_text(json.dumps(data))


def pytest_configure(config):
    """Pytest entry point when this file is loaded as a plugin (``-p mutate``)."""
    targets = os.environ.get(TRACE_TARGETS_ENV)
    if targets:
        plugin = TracePlugin(set(targets.split(os.pathsep)), os.environ[TRACE_OUT_ENV])
        config.pluginmanager.register(plugin, "stanceplan-mutate-trace")


# --------------------------------------------------------------------------------------------
# configuration, work folder


def _config() -> dict:
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    return data.get("tool", {}).get("stanceplan", {}).get("mutate", {})


def tests_for(path: str, config: dict) -> list[str]:
    """The test files of a module (module docstring)."""
    listed = config.get("tests", {}).get(path)
    if listed:
        return list(listed)
    dotted = path.removesuffix(".py").replace("/", ".")
    stem = Path(path).stem
    out = []
    for test in sorted((ROOT / "tests").glob("test_*.py")):
        text = test.read_text()
        if test.name == f"test_{stem}.py" or re.search(rf"\b{re.escape(dotted)}\b", text):
            out.append(f"tests/{test.name}")
    return out


def copy_repository(workdir: Path) -> None:
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard", "-z"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    ).stdout.split(b"\0")
    for raw in files:
        if not raw:
            continue
        rel = raw.decode()
        src = ROOT / rel
        if not src.is_file():
            continue
        dst = workdir / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst)


def _environment(workdir: Path) -> dict[str, str]:
    env = dict(os.environ)
    path = [str(workdir), str(workdir / "tools")]
    if env.get("PYTHONPATH"):
        path.append(env["PYTHONPATH"])
    env.update(
        PYTHONPATH=os.pathsep.join(path),
        PYTHONDONTWRITEBYTECODE="1",
        OPENBLAS_NUM_THREADS="1",
        OMP_NUM_THREADS="1",
        MKL_NUM_THREADS="1",
        MPLBACKEND="Agg",
    )
    return env


# --------------------------------------------------------------------------------------------
# running


@dataclass
class Outcome:
    mutant: Mutant
    status: str  # killed | timeout | survived | not covered
    tests: int = 0
    seconds: float = 0.0
    killer: str = ""
    extra: dict = field(default_factory=dict)
    equivalent: str = ""  # the reason of its reviewed-equivalent entry, if it has one


def coverage(
    workdir: Path, targets: list[str], tests: list[str], marker: str, deselect: list[str]
) -> dict:
    """One traced run of ``tests`` (module docstring, step 3); ``deselect``: test ids left
    out (a test already failing on the unmutated code, say)."""
    out = workdir / ".mutate-coverage.json"
    env = _environment(workdir)
    env[TRACE_TARGETS_ENV] = os.pathsep.join(str(workdir / t) for t in targets)
    env[TRACE_OUT_ENV] = str(out)
    # -n 0: in this process (the tracing plugin sees every test; pyproject's addopts ask xdist)
    cmd = [sys.executable, "-m", "pytest", "-q", "-n", "0", "-p", "mutate"]
    cmd += ["-p", "no:cacheprovider", "-m", marker, *(f"--deselect={d}" for d in deselect), *tests]
    run = subprocess.run(cmd, cwd=workdir, env=env, capture_output=True, text=True)
    if run.returncode not in (0, 1) or not out.exists():
        sys.stderr.write(run.stdout[-4000:] + run.stderr[-4000:])
        raise SystemExit(f"mutate: the coverage run failed (exit {run.returncode})")
    data = json.loads(out.read_text())
    failed = [k for k, v in data["outcomes"].items() if v == "failed"]
    if failed:
        sys.stderr.write(run.stdout[-4000:])
        raise SystemExit(f"mutate: the unmutated tests fail ({failed[:5]}); fix them first")
    return data


def _preimport() -> None:
    """Import the heavy third-party libraries once, so each forked child starts fast."""
    for name in (
        "numpy",
        "scipy.optimize",
        "scipy.spatial",
        "pinocchio",
        "trimesh",
        "matplotlib",
        "matplotlib.pyplot",
        "ompl",
        "meshcat",
        "clarabel",
        "cvxpy",
        "hypothesis",
        "rich",
        "PIL.Image",
        "pytest",
    ):
        with contextlib.suppress(Exception):  # an optional speed-up only
            __import__(name)


class _FirstFailure:
    """Pytest plugin of a mutant's child: writes the node id of the first failing test (or
    collector) to ``out``, exactly (the summary line cuts ids with spaces)."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.seen = False

    def _record(self, report) -> None:
        if report.failed and not self.seen:
            self.seen = True
            self.out.write_text(report.nodeid)

    def pytest_runtest_logreport(self, report):
        self._record(report)

    def pytest_collectreport(self, report):
        self._record(report)


def _run_child(workdir: Path, args: list[str], log: Path, timeout: float) -> tuple[str, float]:
    """Fork; the child runs ``pytest.main(args)`` in ``workdir``; (status, seconds). The first
    failing test's id goes to ``log`` with the suffix ``.killer``."""
    started = time.perf_counter()
    killer = log.with_suffix(".killer")
    killer.unlink(missing_ok=True)
    pid = os.fork()
    if pid == 0:  # child
        code = 3
        try:
            os.setpgid(0, 0)
            fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(fd, 1)
            os.dup2(fd, 2)
            code = int(pytest.main(args, plugins=[_FirstFailure(killer)]))
        finally:
            os._exit(code)
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.perf_counter() - started > timeout:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return "timeout", time.perf_counter() - started
        time.sleep(0.05)
    seconds = time.perf_counter() - started
    code = os.waitstatus_to_exitcode(status)
    if code == 0:
        return "survived", seconds
    if code == 5:
        return "error: no tests ran", seconds
    return "killed", seconds


def _select(mutant: Mutant, target: str, cov: dict, all_tests: list[str]) -> list[str]:
    """Test ids executing the mutant's lines, file by file: the module's own test file
    (``tests/test_<stem>.py``, where most of its mutants die) first, then cheapest file first."""
    lines = set(range(mutant.lineno, mutant.end_lineno + 1))
    hit = [
        test
        for test, covered in cov["lines"].items()
        if test != COLLECT and any(f == target and ln in lines for f, ln in covered)
    ]
    if not hit and any(
        f == target and ln in lines for f, ln in cov["lines"].get(COLLECT, [])
    ):  # import-time line: every test of the set
        hit = [t for t in cov["durations"]]
    order = {t: i for i, t in enumerate(cov["durations"])}
    by_file: dict[str, list[str]] = {}
    for test in sorted(hit, key=lambda t: order.get(t, 0)):
        by_file.setdefault(test.split("::")[0], []).append(test)
    own = f"tests/test_{Path(mutant.path).stem}.py"
    files = sorted(
        by_file,
        key=lambda f: (f != own, sum(cov["durations"].get(t, 0) for t in by_file[f])),
    )
    return [t for f in files for t in by_file[f]]


def order_by_killers(selected: list[str], kills: dict[str, int]) -> list[str]:
    """``selected`` reordered: the tests with kills (test id -> number of mutants it killed)
    first, most kills first, then the rest; ties keep their order in ``selected``. The same
    tests, only their order changes (module docstring, step 4)."""
    position = {t: i for i, t in enumerate(selected)}
    return sorted(selected, key=lambda t: (-kills.get(t, 0), position[t]))


def killer_history(rows: list[dict], source: str) -> dict[str, dict[str, int]]:
    """Function name -> test id -> kills, from report rows (``--report`` JSON of earlier runs
    of the module): each killed row's ``killer``, under its ``function`` (rows of reports
    without it: the innermost ``def`` at its line in ``source``; only an order hint)."""
    functions = _enclosing_functions(source)
    out: dict[str, dict[str, int]] = {}
    for row in rows:
        if row.get("status") != "killed" or not row.get("killer"):
            continue
        function = row.get("extra", {}).get("function") or functions.get(row.get("lineno"), "")
        tests = out.setdefault(function, {})
        tests[row["killer"]] = tests.get(row["killer"], 0) + 1
    return out


def _first_failure(log: Path) -> str:
    killer = log.with_suffix(".killer")
    if killer.exists():
        return killer.read_text()
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return ""
    found = re.search(r"^(FAILED|ERROR) (\S+)", text, re.MULTILINE)
    return found.group(2) if found else ""


def run_module(
    path: str,
    workdir: Path,
    config: dict,
    args: argparse.Namespace,
) -> Iterator[Outcome]:
    source = (workdir / path).read_text()
    found = breaks(source, path, config) if args.breaks else mutants(source, path)
    reviewed = (
        {} if args.breaks else match_equivalents(found, source, path, equivalent_entries(config))
    )
    if args.sample and len(found) > args.sample:
        rng = random.Random(f"{args.seed}:{path}")
        found = sorted(rng.sample(found, args.sample), key=lambda m: m.index)
    if args.only:
        wanted = {int(i) for i in args.only.split(",")}
        found = [m for m in found if m.index in wanted]
    tests = args.tests or tests_for(path, config)
    marker = args.marker or config.get("marker", "not slow and not browser")
    print(f"== {path}: {len(found)} mutants; tests: {' '.join(tests)}", flush=True)
    if not found:
        return
    if not tests:
        for m in found:
            yield Outcome(m, "not covered", equivalent=_reason(reviewed, m))
        return
    started = time.perf_counter()
    cov = coverage(workdir, [path], tests, marker, args.deselect or [])
    target = str(workdir / path)
    baseline = sum(cov["durations"].values())
    print(
        f"   coverage run: {len(cov['durations'])} tests, {baseline:.0f} s of tests, "
        f"{time.perf_counter() - started:.0f} s",
        flush=True,
    )
    logs = workdir / ".mutate-logs"
    logs.mkdir(exist_ok=True)
    results = workdir / ".mutate-results.json"
    results.unlink(missing_ok=True)
    server = os.fork()
    if server == 0:  # the module's server: project modules that cannot see the mutant imported
        code = 1
        try:
            _preimport_project(workdir, path)
            history = killer_history(_prior_rows(args.prior or [], path), source)
            served = _serve(path, source, found, workdir, target, cov, tests, logs, history)
            rows = [asdict(o) for o in served]
            results.write_text(json.dumps(rows))
            code = 0
        finally:
            (workdir / path).write_text(source)
            print(flush=True)
            os._exit(code)
    _, status = os.waitpid(server, 0)
    (workdir / path).write_text(source)
    if os.waitstatus_to_exitcode(status) != 0 or not results.exists():
        raise SystemExit(f"mutate: the mutation run of {path} failed")
    for row in json.loads(results.read_text()):
        mutant = Mutant(**row.pop("mutant"))
        row["equivalent"] = _reason(reviewed, mutant)
        yield Outcome(mutant, **row)


def _prior_rows(reports: list[Path], path: str) -> list[dict]:
    """The rows of module ``path`` in earlier ``--report`` files."""
    rows = []
    for report_file in reports:
        rows += [r for r in json.loads(Path(report_file).read_text()) if r.get("path") == path]
    return rows


def _reason(reviewed: dict[int, Equivalent], mutant: Mutant) -> str:
    entry = reviewed.get(mutant.index)
    return entry.reason if entry is not None else ""


def _serve(path, source, found, workdir, target, cov, tests, logs, history) -> Iterator[Outcome]:
    file = workdir / path
    functions = _enclosing_functions(source)
    for m in found:
        function = functions.get(m.lineno, "")
        kills = history.setdefault(function, {})
        selected = order_by_killers(_select(m, target, cov, tests), kills)
        if not selected:
            outcome = Outcome(m, "not covered")
        else:
            file.write_text(m.apply(source))
            budget = sum(cov["durations"].get(t, 1.0) for t in selected)
            log = logs / f"{Path(path).stem}-{m.index}.log"
            status, seconds = _run_child(
                workdir,
                ["-x", "-q", "-n", "0", "-p", "no:cacheprovider", *selected],
                log,
                timeout=3.0 * budget + 60.0,
            )
            outcome = Outcome(m, status, len(selected), seconds, extra={"function": function})
            if status == "killed":
                outcome.killer = _first_failure(log)
                if outcome.killer:
                    kills[outcome.killer] = kills.get(outcome.killer, 0) + 1
            file.write_text(source)
        mark = {"killed": ".", "timeout": "T", "survived": "S", "not covered": "n"}
        print(mark.get(outcome.status, "E"), end="", flush=True)
        yield outcome


PACKAGES = ("forcedist", "robots", "scenarios", "planner")


def _module_imports(path: Path, name: str) -> set[str]:
    """Project modules ``name`` imports at module level (its function-level imports run in the
    child, from the mutated file)."""
    tree = ast.parse(path.read_text())
    out = set()
    package = name.rpartition(".")[0] if path.name != "__init__.py" else name
    for node in tree.body:
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([base] if base else []))
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)
    return {m for m in out if m.split(".")[0] in PACKAGES}


def _preimport_project(workdir: Path, target: str) -> None:
    """Import every project module that does not import the mutated one (directly or through
    another, at module level), so that each mutant's child only imports the rest."""
    modules = {}
    for package in PACKAGES:
        for file in sorted((workdir / package).rglob("*.py")):
            rel = file.relative_to(workdir).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = file
    graph = {name: _module_imports(file, name) for name, file in modules.items()}
    target_name = target.removesuffix(".py").replace("/", ".").removesuffix(".__init__")
    tainted = {target_name}
    changed = True
    while changed:
        changed = False
        for name, imports in graph.items():
            if name not in tainted and imports & tainted:
                tainted.add(name)
                changed = True
    for name in sorted(modules):
        if name in tainted or name.endswith("__main__") or name.split(".")[-1] == "cli":
            continue
        with contextlib.suppress(Exception):
            __import__(name)
    leaked = tainted & set(sys.modules)
    for name in leaked:  # imported lazily by a safe module: drop it, the child re-imports it
        del sys.modules[name]


ALIVE = ("survived", "not covered")


class Rates(NamedTuple):
    """Counts of one group of outcomes (module docstring).

    Attributes:
        counted: mutants that compiled (errors left out).
        alive: survived + not covered.
        equivalent: alive mutants that match a reviewed-equivalent entry.
        raw: ``alive / counted`` (0 for an empty group).
        net: ``(alive - equivalent) / counted``.
    """

    counted: int
    alive: int
    equivalent: int
    raw: float
    net: float


def rates(outcomes: list[Outcome]) -> Rates:
    counted = [o for o in outcomes if not o.status.startswith("error")]
    alive = sum(o.status in ALIVE for o in counted)
    equivalent = sum(o.status in ALIVE and bool(o.equivalent) for o in counted)
    n = len(counted)
    return Rates(
        n, alive, equivalent, alive / n if n else 0.0, (alive - equivalent) / n if n else 0.0
    )


def report(outcomes: list[Outcome]) -> str:
    """The terminal report (module docstring): a table per file (and per package when there are
    several), the unexplained survivors, the reviewed equivalents with their reasons, and the
    entries whose mutant was killed."""
    lines = [
        "",
        "| file | mutants | killed | timeout | survived | not covered | equivalent "
        "| raw survival | net survival |",
    ]
    lines.append("|---|---|---|---|---|---|---|---|---|")
    by_file: dict[str, list[Outcome]] = {}
    for o in outcomes:
        by_file.setdefault(o.mutant.path, []).append(o)
    by_package: dict[str, list[Outcome]] = {}
    for path, group in by_file.items():
        by_package.setdefault(path.split("/")[0], []).extend(group)
        count = {s: sum(o.status == s for o in group) for s in ("killed", "timeout", "survived")}
        r = rates(group)
        lines.append(
            f"| {path} | {r.counted} | {count['killed']} | {count['timeout']} | "
            f"{count['survived']} | {r.alive - count['survived']} | {r.equivalent} | "
            f"{r.raw:.1%} | {r.net:.1%} |"
        )
    if len(by_package) > 1 or len(by_file) > 1:
        lines += [
            "",
            "| package | mutants | surviving | equivalent | raw survival | net survival |",
            "|---|---|---|---|---|---|",
        ]
        for package, group in by_package.items():
            r = rates(group)
            lines.append(
                f"| {package} | {r.counted} | {r.alive} | {r.equivalent} | "
                f"{r.raw:.1%} | {r.net:.1%} |"
            )

    def tag(o: Outcome) -> str:
        return "not covered" if o.status == "not covered" else f"{o.tests} tests"

    survivors = [o for o in outcomes if o.status in ALIVE and not o.equivalent]
    if survivors:
        lines += ["", "surviving mutants (not reviewed: a missing test, or review them):"]
        for o in survivors:
            lines.append(f"  #{o.mutant.index} {o.mutant.describe()}  ({tag(o)})")
    reviewed = [o for o in outcomes if o.status in ALIVE and o.equivalent]
    if reviewed:
        lines += ["", "reviewed equivalent mutants (pyproject.toml):"]
        for o in reviewed:
            lines.append(f"  #{o.mutant.index} {o.mutant.describe()}  ({tag(o)})")
            lines.append(f"      why: {_squash(o.equivalent)}")
    wrong = [o for o in outcomes if o.status in ("killed", "timeout") and o.equivalent]
    if wrong:
        lines += ["", "listed as equivalent but KILLED (the entry is wrong: remove it):"]
        for o in wrong:
            lines.append(f"  #{o.mutant.index} {o.mutant.describe()}  (by {o.killer or o.status})")
    errors = [o for o in outcomes if o.status.startswith("error")]
    for o in errors:
        lines.append(f"  #{o.mutant.index} {o.mutant.describe()}  ({o.status})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python tools/mutate.py",
        description="Mutation testing of stanceplan modules (see the module docstring).",
    )
    parser.add_argument("modules", nargs="*", help="module paths, e.g. planner/verify.py")
    parser.add_argument("--tests", nargs="+", help="test files/ids (default: pyproject config)")
    parser.add_argument("-m", "--marker", help="pytest -m expression for the tests")
    parser.add_argument(
        "--deselect", action="append", metavar="TEST_ID", help="leave this test out (repeatable)"
    )
    parser.add_argument("--sample", type=int, default=0, help="at most N mutants per module")
    parser.add_argument("--seed", type=int, default=0, help="seed of --sample")
    parser.add_argument("--only", help="comma-separated mutant indices to run")
    parser.add_argument("--list", action="store_true", help="list the mutants, run nothing")
    parser.add_argument("--workdir", type=Path, help="copy the repository here (default: tmp)")
    parser.add_argument("--report", type=Path, help="write every outcome to this JSON file")
    parser.add_argument("--nice", type=int, default=10, help="niceness (default 10)")
    parser.add_argument(
        "--prior",
        action="append",
        type=Path,
        metavar="REPORT",
        help="an earlier --report of the module (repeatable): its killers run first (order only)",
    )
    parser.add_argument(
        "--breaks",
        action="store_true",
        help="run the hand-written breaks of pyproject.toml (of the modules given, else all)",
    )
    args = parser.parse_args(argv)
    modules = [str(Path(m)) for m in args.modules]
    if args.breaks and not modules:
        modules = list(dict.fromkeys(b["path"] for b in _config().get("breaks", [])))
    if not modules:
        parser.error("name at least one module (or --breaks)")
    for m in modules:
        if not (ROOT / m).is_file() or not m.endswith(".py"):
            parser.error(f"not a module of the repository: {m}")
    entries = equivalent_entries(_config())
    reviewed_by_module = {}
    for m in modules:  # a stale or ambiguous entry stops the run before anything is copied
        source = (ROOT / m).read_text()
        found = breaks(source, m, _config()) if args.breaks else mutants(source, m)
        reviewed = {} if args.breaks else match_equivalents(found, source, m, entries)
        reviewed_by_module[m] = (found, reviewed)
    if args.list:
        for m in modules:
            found, reviewed = reviewed_by_module[m]
            for mutant in found:
                mark = "  [reviewed equivalent]" if mutant.index in reviewed else ""
                print(f"#{mutant.index} {mutant.describe()}{mark}")
            print(f"{m}: {len(found)} mutants, {len(reviewed)} reviewed equivalent")
        return 0
    if args.nice:
        os.nice(args.nice)
    config = _config()
    args.prior = [p.resolve() for p in args.prior or []]  # before the chdir below
    if args.report:
        args.report = args.report.resolve()
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="stanceplan-mutate-"))
    workdir.mkdir(parents=True, exist_ok=True)
    copy_repository(workdir)
    env = _environment(workdir)
    os.environ.clear()
    os.environ.update(env)
    sys.dont_write_bytecode = True
    os.chdir(workdir)
    sys.path[:0] = [str(workdir), str(workdir / "tools")]
    subprocess.run(  # byte-compile everything except the mutated modules (never stale)
        [sys.executable, "-m", "compileall", "-q", "-x", "|".join(map(re.escape, modules)), "."],
        cwd=workdir,
        env={**env, "PYTHONDONTWRITEBYTECODE": ""},
        capture_output=True,
    )
    for m in modules:
        for pyc in (workdir / m).parent.glob(f"__pycache__/{Path(m).stem}.*.pyc"):
            pyc.unlink()
    _preimport()
    outcomes: list[Outcome] = []
    config = _config()
    started = time.perf_counter()
    try:
        for m in modules:
            outcomes.extend(run_module(m, workdir, config, args))
    finally:
        print(report(outcomes))
        seconds = time.perf_counter() - started
        print(f"\n{len(outcomes)} mutants in {seconds:.0f} s; copy in {workdir}")
        if args.report:
            rows = [{**asdict(o.mutant), **asdict(o)} for o in outcomes]
            for row in rows:
                del row["mutant"]
            args.report.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
