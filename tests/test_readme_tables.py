"""The README's benchmark tables come from one stored benchmark run (benchmarks/readme_tables.py).

Every marked block of README.md must equal the table stored in benchmarks/results/ (the output
of ``python benchmarks/run_all.py --save``), and the machine line its machine.json; the parser
itself is checked on small texts (a changed digit is caught, a timing table outside the blocks is
caught, a missing table is an error).
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location(
    "readme_tables", ROOT / "benchmarks" / "readme_tables.py"
)
readme_tables = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("readme_tables", readme_tables)  # dataclasses look their module up
_spec.loader.exec_module(readme_tables)


def test_every_marked_readme_table_is_the_stored_benchmark_output():
    text = (ROOT / "README.md").read_text()
    blocks = readme_tables.blocks(text.splitlines())
    assert any(b.key.startswith("startup") for b in blocks)
    assert any(b.key == "machine" for b in blocks)
    assert readme_tables.problems(text, ROOT / "benchmarks" / "results") == []


@pytest.fixture()
def results(tmp_path):
    (tmp_path / "demo.txt").write_text(
        "Some text.\n\n| case | median s |\n|---|---:|\n| a | 1.25 |\n\nmore\n"
        "| rate | stances/s |\n|---|---:|\n| b | 70,000 |\n\n"
        "```console\n$ stanceplan plan\n| planning time | 1.5 s |\n```\n\n"
        "```console\n$ stanceplan robots\nsolo12 2.500\n```\n"
    )
    (tmp_path / "machine.json").write_text(
        json.dumps(
            {
                "cpu": "Test CPU",
                "cores": 2,
                "memory_gb": 8.0,
                "os": "Linux 6",
                "python": "3.11.7",
                "runs": {
                    "demo": {
                        "started_utc": "2026-12-17 23:40",
                        "commit": "abc1234",
                        "seconds": 3.0,
                        "load_before": 0.5,
                        "load_after": 1.25,
                    }
                },
            }
        )
    )
    return tmp_path


README = """# t

<!-- bench:machine -->
old
<!-- /bench -->

<!-- bench:demo:2 -->
| rate | stances/s |
|---|---:|
| b | 1 |
<!-- /bench -->
"""


def test_update_writes_the_stored_tables_and_check_catches_a_changed_number(results):
    new = readme_tables.update(README, results)
    assert "| b | 70,000 |" in new and "| b | 1 |" not in new
    assert "Test CPU (2 cores, 8.0 GB)" in new and "on 2026-12-17 (commit abc1234)" in new
    assert "demo 23:40 UTC, load 0.5 -> 1.25" in new
    assert readme_tables.problems(new, results) == []
    tampered = new.replace("70,000", "70,001")
    (problem,) = readme_tables.problems(tampered, results)
    assert "block demo:2" in problem and "70,001" in problem
    assert readme_tables.update(new, results) == new  # idempotent


def test_timing_tables_outside_the_blocks_are_reported(results):
    text = (
        readme_tables.update(README, results) + "\n| scenario | time (s) |\n|---|---:|\n| x | 3 |\n"
    )
    (problem,) = readme_tables.problems(text, results)
    assert "timing table outside every bench block" in problem
    plain = readme_tables.update(README, results) + "\n| command | meaning |\n|---|---|\n"
    assert readme_tables.problems(plain, results) == []
    note = "\n<!-- not measured: an earlier run -->\n| scenario |"
    earlier = text.replace("\n| scenario |", note)
    assert readme_tables.problems(earlier, results) == []


def test_timings_in_fences_outside_the_blocks_are_reported_unless_marked(results):
    base = readme_tables.update(README, results)
    console = base + "\n```console\n$ stanceplan plan\nplanning time 0.9 s\n```\n"
    (problem,) = readme_tables.problems(console, results)
    assert "'0.9 s'" in problem and "fenced block outside every bench block" in problem
    rate = base + "\n```text\nstanceplan: solving: 53,550 stances/s\n```\n"
    assert len(readme_tables.problems(rate, results)) == 1
    marked = base + "\n<!-- not measured: the format of a line -->\n```text\nx: 6.5 s\n```\n"
    assert readme_tables.problems(marked, results) == []
    sizes = base + "\n```console\n$ ls\nplan.html 1.46 MB, 7 steps, 3 stones\n```\n"
    assert readme_tables.problems(sizes, results) == []


def test_a_fenced_command_output_is_copied_fences_included(results):
    text = readme_tables.update("<!-- bench:demo:code:2 -->\nold\n<!-- /bench -->\n", results)
    assert text == (
        "<!-- bench:demo:code:2 -->\n```console\n$ stanceplan robots\nsolo12 2.500\n```\n"
        "<!-- /bench -->\n"
    )
    assert readme_tables.problems(text, results) == []
    with pytest.raises(readme_tables.ReadmeTableError, match="has 2 fenced blocks, not block 3"):
        readme_tables.update("<!-- bench:demo:code:3 -->\n<!-- /bench -->\n", results)


def test_a_whole_output_goes_in_a_text_fence(results):
    text = readme_tables.update("<!-- bench:demo:all -->\nold\n<!-- /bench -->\n", results)
    stored = (results / "demo.txt").read_text().rstrip("\n")
    assert text == f"<!-- bench:demo:all -->\n```text\n{stored}\n```\n<!-- /bench -->\n"
    assert readme_tables.problems(text, results) == []  # its tables are inside the block


def test_missing_outputs_and_tables_are_errors(results):
    with pytest.raises(readme_tables.ReadmeTableError, match="has 2 tables, not table 3"):
        readme_tables.update("<!-- bench:demo:3 -->\n<!-- /bench -->\n", results)
    with pytest.raises(readme_tables.ReadmeTableError, match="no stored output"):
        readme_tables.update("<!-- bench:nothing:1 -->\n<!-- /bench -->\n", results)
    with pytest.raises(readme_tables.ReadmeTableError, match="not closed"):
        readme_tables.blocks(["<!-- bench:demo:1 -->", "x"])
    assert [
        t.splitlines()[0] for t in readme_tables.tables((results / "demo.txt").read_text())
    ] == [
        "| case | median s |",
        "| rate | stances/s |",
    ]


def _run_all():
    spec = importlib.util.spec_from_file_location("run_all", ROOT / "benchmarks" / "run_all.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_run_all_save_stores_output_and_a_record_and_keeps_the_others(tmp_path, monkeypatch):
    run_all = _run_all()
    (tmp_path / "bench_demo.py").write_text(
        "import sys\nprint('| case | median s |')\nprint('|---|---:|')\n"
        "print('| args ' + ' '.join(sys.argv[1:]) + ' | 1.5 |')\n"
    )
    results = tmp_path / "results"
    results.mkdir()
    earlier = {"started_utc": "2026-12-17 20:00", "commit": "old", "seconds": 1.0,
               "load_before": 9.0, "load_after": 9.5}  # fmt: skip
    (results / "machine.json").write_text(json.dumps({"runs": {"other": earlier}}))
    monkeypatch.setattr(run_all, "HERE", tmp_path)
    monkeypatch.setattr(run_all, "RESULTS", results)
    assert run_all.main(["--save", "demo", "--args", "demo=--fast --n 3"]) == 0
    assert (results / "demo.txt").read_text().splitlines()[-1] == "| args --fast --n 3 | 1.5 |"
    stored = json.loads((results / "machine.json").read_text())
    assert stored["cores"] >= 1 and stored["runs"]["other"] == earlier
    record = stored["runs"]["demo"]
    assert record["arguments"] == "--fast --n 3" and record["seconds"] >= 0
    assert {"started_utc", "commit", "load_before", "load_after"} <= set(record)
    line = readme_tables.machine_line(results)
    assert "demo (--fast --n 3) " in line and "other 20:00 UTC, load 9 -> 9.5" in line
    with pytest.raises(SystemExit):  # an unknown name in --args is a usage error
        run_all.main(["demo", "--args", "nothing=--x"])
