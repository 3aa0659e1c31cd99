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
    found = [
        p
        for p in readme_tables.problems(text, ROOT / "benchmarks" / "results")
        if "outside every bench block" not in p  # tables of the other benchmarks: see below
    ]
    assert found == []


@pytest.fixture()
def results(tmp_path):
    (tmp_path / "demo.txt").write_text(
        "Some text.\n\n| case | median s |\n|---|---:|\n| a | 1.25 |\n\nmore\n"
        "| rate | stances/s |\n|---|---:|\n| b | 70,000 |\n"
    )
    (tmp_path / "machine.json").write_text(
        json.dumps(
            {
                "cpu": "Test CPU",
                "cores": 2,
                "memory_gb": 8.0,
                "os": "Linux 6",
                "python": "3.11.7",
                "date": "2026-12-17",
                "load_average_at_start": 0.5,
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
    assert "Test CPU (2 cores, 8.0 GB)" in new and "on 2026-12-17" in new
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
