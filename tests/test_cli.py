"""The ``stanceplan`` command line as a whole (planner.cli): start-up imports, option checks,
broken pipes, Ctrl-C at several moments, and the exit statuses the README documents.

Subprocess tests run the checkout under test (PYTHONPATH = the repository root), as a user would.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from forcedist.paper_example import paper_problem
from planner.cli import main

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("trimesh", "pinocchio", "ompl", "meshcat", "matplotlib", "scipy", "coal")


def _env(**extra: str) -> dict[str, str]:
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    env = dict(os.environ, PYTHONPATH=path, COLUMNS="120", STANCEPLAN_PROGRESS="lines")
    env.update(extra)
    return env


def _message_lines(stderr: str) -> list[str]:
    """stderr without the progress lines ("stanceplan: <step>: ..." outside a terminal)."""
    return [line for line in stderr.splitlines() if not line.startswith("stanceplan: ")]


@pytest.fixture()
def problem_file(tmp_path):
    """The paper's problem as a solve input (contacts keep their names C1..C3)."""
    (tmp_path / "paper.json").write_text(json.dumps(paper_problem().to_dict()))
    return tmp_path / "paper.json"


# -- start-up: what the parser, --help and solve import ---------------------------------------


@pytest.mark.parametrize(
    "argv",
    [["--help"], ["solve", "{problem}"], ["plan", "--help"], ["scenarios", "--help"]],
    ids=["help", "solve", "plan-help", "scenarios-help"],
)
def test_light_commands_do_not_import_heavy_modules(argv, problem_file):
    code = (
        "import sys\n"
        "from planner.cli import main\n"
        "try:\n"
        f"    status = main({[a.format(problem=problem_file) for a in argv]!r})\n"
        "except SystemExit as e:\n"
        "    status = e.code\n"
        f"heavy = sorted(m for m in {HEAVY!r} if m in sys.modules)\n"
        "print('HEAVY', heavy, 'STATUS', status, file=sys.stderr)\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=_env()
    )
    last = run.stderr.strip().splitlines()[-1]
    assert last == "HEAVY [] STATUS 0", run.stderr


def test_importing_the_cli_module_imports_only_the_standard_library():
    code = (
        "import sys\nbefore = set(sys.modules)\nimport planner.cli\n"
        "new = sorted({m.split('.')[0] for m in set(sys.modules) - before})\nprint(new)\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=_env()
    )
    assert run.returncode == 0, run.stderr
    new = set(eval(run.stdout))  # a printed list of module names
    assert "numpy" not in new and new.isdisjoint(HEAVY), new
    assert new <= {"planner"} | set(sys.stdlib_module_names), new - set(sys.stdlib_module_names)


# -- numeric options: checked like the scenario file's numbers (exit 2, named) ---------------


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["plan", "--seed", "-5"], "argument --seed: must be an integer >= 0, got -5"),
        (["plan", "--seed", "1.5"], "argument --seed: must be an integer, got '1.5'"),
        (["plan", "--time-limit", "nan"], "argument --time-limit: must be a finite number"),
        (["plan", "--time-limit", "-1"], "argument --time-limit: must be > 0, got -1"),
        (["plan", "--time-limit", "0"], "argument --time-limit: must be > 0, got 0"),
        (["plan", "--time-limit", "inf"], "argument --time-limit: must be a finite number"),
        (["score", "flat", "--spacing", "0"], "argument --spacing: must be > 0, got 0"),
        (["score", "flat", "--radius", "-0.1"], "argument --radius: must be > 0, got -0.1"),
        (["score", "flat", "--max-candidates", "0"], "argument --max-candidates: must be an"),
        (["score", "flat", "--best", "0"], "argument --best: must be an integer >= 1, got 0"),
        (["score", "flat", "--time-budget", "-3"], "argument --time-budget: must be >= 0"),
        (["explain", "flat", "--map", "m.json", "--entry", "-1"], "argument --entry: must be"),
        (["view", "plan.json", "--duration", "0"], "argument --duration: must be > 0, got 0"),
        (["--progress", "loud", "robots"], "argument --progress: invalid choice: 'loud'"),
    ],
)
def test_bad_numbers_exit_2_naming_the_option(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err


def test_bad_base_and_unusable_output_folder_exit_2(tmp_path, capsys):
    assert main(["score", "flat", "--base", "0,0,nan", "--out", str(tmp_path)]) == 2
    assert "--base must be finite numbers" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    # checked before any planning: exit 2 at once, naming the folder
    assert main(["plan", "flat", "--out", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err
    assert _message_lines(err) == [
        f"stanceplan plan: error: cannot create output folder {blocker / 'sub'}: Not a directory"
    ], err
    assert main(["plan", "flat", "--out", str(tmp_path), "--allow-paths", str(blocker)]) == 2
    assert "--allow-paths" in capsys.readouterr().err


# -- broken pipes ---------------------------------------------------------------------------


@pytest.mark.parametrize("batch", [False, True], ids=["solve", "solve-batch"])
def test_a_closed_stdout_ends_quietly(problem_file, tmp_path, batch):
    if batch:
        line = json.dumps(json.loads(problem_file.read_text()))
        many = tmp_path / "many.jsonl"
        many.write_text((line + "\n") * 200)
        argv = ["solve", "--batch", str(many)]
    else:
        argv = ["solve", str(problem_file)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "planner", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=_env(),
    )
    proc.stdout.close()  # like `| head` that has read all it wants before the first write
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 141, err
    assert err.decode() == ""


# -- Ctrl-C ---------------------------------------------------------------------------------


def _mapped(pid: int, needle: str) -> bool:
    try:
        return needle in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


def _wait_for(predicate, proc, timeout: float = 240.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if proc.poll() is not None:
            pytest.fail(f"the process ended (status {proc.returncode}) before the moment")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("the moment never came")
        time.sleep(0.01)


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc")
@pytest.mark.parametrize(
    "moment",
    ["numpy-import", "trimesh-import", "planning", "writing-html"],
)
def test_ctrl_c_ends_with_130_one_line_and_the_previous_outputs(tmp_path, moment):
    """SIGINT at four moments of ``stanceplan plan``: while the first modules import (numpy,
    imported only inside main()), while trimesh/scipy import, while planning, while plan.html
    is written. Each time: exit 130 within a few seconds, exactly one line besides progress
    lines, no traceback, and the previous plan.json / plan.html untouched."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "plan.json").write_text('{"previous": "plan"}\n')
    (out / "plan.html").write_text("<html>previous</html>\n")
    stderr_path = tmp_path / "stderr.txt"
    with stderr_path.open("w") as stderr:
        proc = subprocess.Popen(
            [sys.executable, "-m", "planner", "plan", "flat", "--out", str(out)],
            stdout=subprocess.DEVNULL,
            stderr=stderr,
            env=_env(STANCEPLAN_PROGRESS_DELAY="0"),  # a line as each step starts
        )
        try:
            if moment == "numpy-import":
                _wait_for(lambda: _mapped(proc.pid, "_multiarray_umath"), proc)
            elif moment == "trimesh-import":
                _wait_for(lambda: _mapped(proc.pid, "site-packages/scipy/"), proc)
            else:
                step = "planning flat" if moment == "planning" else "writing plan.html"
                _wait_for(lambda: f"stanceplan: {step}" in stderr_path.read_text(), proc)
                if moment == "planning":
                    time.sleep(0.5)  # inside the search, not at its first line
            sent = time.monotonic()
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=60)
            seconds = time.monotonic() - sent
        finally:
            if proc.poll() is None:
                proc.kill()
    err = stderr_path.read_text()
    assert proc.returncode == 130, err
    assert seconds < 5.0, seconds  # "within a second" on a quiet machine; this one is shared
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    expected = "stanceplan plan: interrupted; nothing written"
    folder = f", the previous outputs in {out}/ are intact"  # once the folder is checked
    lines = _message_lines(err)
    assert lines == [expected + folder] or (moment == "numpy-import" and lines == [expected]), err
    assert (out / "plan.json").read_text() == '{"previous": "plan"}\n'
    assert (out / "plan.html").read_text() == "<html>previous</html>\n"
    assert sorted(p.name for p in out.iterdir()) == ["plan.html", "plan.json"]
