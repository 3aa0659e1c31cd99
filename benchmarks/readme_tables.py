"""Copy the tables of one benchmark run into the README, between markers.

The README's numbers come from one run of ``python benchmarks/run_all.py --save`` on one
machine: it stores each benchmark's output in ``benchmarks/results/<name>.txt`` and the machine
in ``benchmarks/results/machine.json`` (committed next to this script). This script replaces the
content of every marked block of README.md:

    <!-- bench:NAME:K -->
    (the K-th markdown table, 1-based, of benchmarks/results/NAME.txt)
    <!-- /bench -->

    <!-- bench:NAME:all -->
    (the whole output of benchmarks/results/NAME.txt, in a ```text fence: for benchmarks that
    print fixed-width tables)
    <!-- /bench -->

    <!-- bench:NAME:code:K -->
    (the K-th fenced block of benchmarks/results/NAME.txt, fences included: a command's output
    as bench_commands.py prints it)
    <!-- /bench -->

    <!-- bench:machine -->
    (one line naming the machine, the date and the command)
    <!-- /bench -->

``NAME`` is the benchmark's name (``bench_NAME.py``); a markdown table is a run of lines that
start with ``|``. ``--check`` changes nothing and exits 1 when a block differs from the stored
output (``tests/test_readme_tables.py`` runs the same check), when a table whose header names a
time unit sits outside every block, or when a fenced block outside every block shows a duration
or a rate (``12.3 s``, ``5 ms``, ``4,000 stances/s``): a timing that did not come from the run.
A fence or table that must show one all the same (an illustration of a format, an earlier run
whose date and load the text gives) is preceded by a line ``<!-- not measured: WHY -->``.

Usage: ``python benchmarks/readme_tables.py [--check] [--readme PATH] [--results DIR]``
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
README = HERE.parent / "README.md"
RESULTS = HERE / "results"

_BEGIN = re.compile(r"^<!-- bench:(?P<key>[A-Za-z0-9_.-]+(?::(?:\d+|all|code:\d+))?) -->\s*$")
_END = "<!-- /bench -->"
#: a table header naming a time unit or a rate: its numbers are timings
_TIMING_HEADER = re.compile(r"\b(s|ms|us|µs|seconds?|time)\b|/s\b", re.IGNORECASE)
#: a duration or a rate written out in a fenced block
_TIMING_TEXT = re.compile(r"\b\d[\d,]*(?:\.\d+)?\s?(?:s|ms|us|µs)\b|\d\s?\w+/s\b")
_EXEMPT = re.compile(r"^<!-- not measured: .+ -->\s*$")


class ReadmeTableError(ValueError):
    """A marker names a missing result file or table, or the markers are malformed."""


@dataclass(frozen=True)
class Block:
    """A marked block: its key (``NAME:K`` or ``machine``) and its line span (content only)."""

    key: str
    first: int  # first content line (after the begin marker)
    end: int  # index of the end marker


def tables(text: str) -> list[str]:
    """The markdown tables of ``text``: maximal runs of lines starting with ``|`` (outside
    fenced blocks)."""
    found, current = [], []
    fenced = False
    for line in text.splitlines():
        if line.startswith("```"):
            fenced = not fenced
        if line.startswith("|") and not fenced:
            current.append(line.rstrip())
        elif current:
            found.append("\n".join(current))
            current = []
    if current:
        found.append("\n".join(current))
    return found


def fences(text: str) -> list[str]:
    """The fenced blocks of ``text`` (from a line opening with three backquotes to the next
    such line), fences included."""
    found, current = [], None
    for line in text.splitlines():
        if line.startswith("```"):
            if current is None:
                current = [line.rstrip()]
            else:
                current.append(line.rstrip())
                found.append("\n".join(current))
                current = None
        elif current is not None:
            current.append(line.rstrip())
    return found


def blocks(lines: list[str]) -> list[Block]:
    """The marked blocks of the README's lines."""
    out = []
    open_key, first = None, 0
    for i, line in enumerate(lines):
        match = _BEGIN.match(line)
        if match:
            if open_key is not None:
                raise ReadmeTableError(f"line {i + 1}: bench block {open_key!r} is not closed")
            open_key, first = match.group("key"), i + 1
        elif line.strip() == _END:
            if open_key is None:
                raise ReadmeTableError(f"line {i + 1}: {_END} without a begin marker")
            out.append(Block(open_key, first, i))
            open_key = None
    if open_key is not None:
        raise ReadmeTableError(f"bench block {open_key!r} is not closed")
    return out


def machine_line(results: Path) -> str:
    """The sentence naming the machine of ``results/machine.json`` and, per benchmark, when it
    ran, on which commit and the load average around it (``run_all.py --save`` records)."""
    path = results / "machine.json"
    try:
        m = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ReadmeTableError(f"cannot read {path}: {e}") from e
    memory = f", {m['memory_gb']} GB" if m.get("memory_gb") else ""
    runs = m.get("runs") or {}
    if runs:
        dates = sorted({str(r["started_utc"])[:10] for r in runs.values()})
        commits = sorted({str(r["commit"]) for r in runs.values()})
        per = "; ".join(
            f"{name}{f' ({a})' if (a := r.get('arguments')) else ''} {r['started_utc'][11:]} UTC, "
            f"load {r['load_before']:g} -> {r['load_after']:g}"
            for name, r in sorted(runs.items(), key=lambda item: item[1]["started_utc"])
        )
        when = (
            f"on {', '.join(dates)} (commit {', '.join(commits)}); each benchmark's start and "
            f"the 1-minute load average before -> after it: {per}. The machine is shared: a "
            "load above the 2 cores means other people's jobs were running, and wall times "
            "are inflated by about load / cores"
        )
    else:  # a record of the first format
        when = (
            f"on {m['date']} (load average {m['load_average_at_start']} at the start; the "
            "machine was shared)"
        )
    return (
        f"Measured on {m['cpu']} ({m['cores']} cores{memory}), {m['os']}, Python {m['python']}, "
        f"{when}; by `python benchmarks/run_all.py --save`, the tables copied by "
        "`python benchmarks/readme_tables.py`."
    )


def content(key: str, results: Path) -> str:
    """What the block ``key`` must contain."""
    if key == "machine":
        return machine_line(results)
    name, _, index = key.partition(":")
    path = results / f"{name}.txt"
    try:
        text = path.read_text()
    except OSError as e:
        raise ReadmeTableError(f"block {key!r}: no stored output {path} ({e.strerror})") from e
    if index == "all":
        return "```text\n" + text.rstrip("\n") + "\n```"
    if index.startswith("code:"):
        found = fences(text)
        k = int(index.removeprefix("code:"))
        if not 1 <= k <= len(found):
            raise ReadmeTableError(
                f"block {key!r}: {path} has {len(found)} fenced blocks, not block {k}"
            )
        return found[k - 1]
    found = tables(text)
    k = int(index or 1)
    if not 1 <= k <= len(found):
        raise ReadmeTableError(f"block {key!r}: {path} has {len(found)} tables, not table {k}")
    return found[k - 1]


def update(text: str, results: Path) -> str:
    """``text`` (a README) with every block's content replaced from ``results``."""
    lines = text.splitlines()
    out, last = [], 0
    for block in blocks(lines):
        out += lines[last : block.first]
        out += content(block.key, results).splitlines()
        last = block.end
    out += lines[last:]
    return "\n".join(out) + ("\n" if text.endswith("\n") else "")


def problems(text: str, results: Path) -> list[str]:
    """Differences between ``text``'s blocks and ``results``, and timing tables outside blocks."""
    lines = text.splitlines()
    found = []
    marked = set()
    for block in blocks(lines):
        marked.update(range(block.first, block.end))
        want = content(block.key, results).splitlines()
        have = lines[block.first : block.end]
        if have != want:
            for i, (a, b) in enumerate(zip(have, want, strict=False)):
                if a != b:
                    found.append(
                        f"README line {block.first + i + 1} (block {block.key}): {a!r} != stored "
                        f"{b!r}"
                    )
                    break
            else:
                found.append(f"block {block.key}: {len(have)} lines, stored output has {len(want)}")
    fence_start = None
    for i, line in enumerate(lines):
        if line.startswith("```"):
            if fence_start is None:
                fence_start = i
            else:
                exempt = fence_start > 0 and _EXEMPT.match(lines[fence_start - 1])
                if fence_start not in marked and not exempt:
                    for j in range(fence_start + 1, i):
                        match = _TIMING_TEXT.search(lines[j])
                        if match:
                            found.append(
                                f"README line {j + 1}: a timing ({match.group(0)!r}) in a "
                                "fenced block outside every bench block"
                            )
                            break
                fence_start = None
            continue
        if fence_start is not None:
            continue
        starts_table = line.startswith("|") and (i == 0 or not lines[i - 1].startswith("|"))
        exempt = i > 0 and _EXEMPT.match(lines[i - 1])
        if starts_table and i not in marked and not exempt and _TIMING_HEADER.search(line):
            found.append(f"README line {i + 1}: a timing table outside every bench block: {line}")
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="readme_tables.py", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--check", action="store_true", help="change nothing; exit 1 on a difference"
    )
    parser.add_argument("--readme", type=Path, default=README, help="the README (README.md)")
    parser.add_argument("--results", type=Path, default=RESULTS, help="stored outputs")
    args = parser.parse_args(argv)
    text = args.readme.read_text()
    try:
        if args.check:
            found = problems(text, args.results)
            for line in found:
                print(line, file=sys.stderr)
            return 1 if found else 0
        new = update(text, args.results)
    except ReadmeTableError as e:
        print(f"readme_tables.py: error: {e}", file=sys.stderr)
        return 2
    if new != text:
        args.readme.write_text(new)
        print(f"updated {args.readme} from {args.results}")
    else:
        print(f"{args.readme} is up to date")
    return 0


if __name__ == "__main__":
    sys.exit(main())
