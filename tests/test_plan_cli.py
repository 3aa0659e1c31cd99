"""`stanceplan plan` and `stanceplan view` end to end (subprocesses, as a user runs them)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from planner.plan import read_plan
from planner.verify import verify_plan

ROOT = Path(__file__).resolve().parents[1]
FLAT = ROOT / "scenarios" / "data" / "flat.toml"


def stanceplan(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    # the checkout under test, whatever is installed (a worktree, or a clean clone in CI)
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    env = dict(os.environ, COLUMNS="120", PYTHONPATH=path)
    return subprocess.run(
        [sys.executable, "-m", "planner", *args],
        cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env,
    )  # fmt: skip


def _message_lines(stderr: str) -> list[str]:
    """stderr without the progress lines ("stanceplan: <step>: ..." outside a terminal)."""
    return [line for line in stderr.splitlines() if not line.startswith("stanceplan: ")]


def test_plan_without_arguments_plans_flat_into_stanceplan_out(tmp_path):
    out = stanceplan("plan", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    plan_path = tmp_path / "stanceplan-out" / "plan.json"
    html = tmp_path / "stanceplan-out" / "plan.html"
    assert plan_path.is_file() and html.is_file()
    for word in ("plan found", "states", "min margin", "planning time", "self-check"):
        assert word in out.stdout
    plan = read_plan(plan_path)
    assert plan.scenario == "flat" and plan.summary["success"]
    assert verify_plan(plan_path).ok
    # no OMPL chatter, no nanobind leak report at exit
    assert "leaked" not in out.stderr and "nanobind" not in out.stderr
    assert "Info:" not in out.stderr and "Warning:" not in out.stderr
    # outside a terminal, progress lines on stderr: the planning step ends at 100 %
    progress = [line for line in out.stderr.splitlines() if line.startswith("stanceplan: ")]
    assert progress, out.stderr
    assert any(
        re.match(r"stanceplan: planning flat: 100% \(.* m\), .*done in \d+\.\d s$", line)
        for line in progress
    ), progress
    assert not list((tmp_path / "stanceplan-out").glob(".*"))  # no temporary file left


def test_plan_options_robot_seed_no_html_quiet_verbose(tmp_path):
    """``-v plan flat --robot go1 --seed 1 --no-html --quiet``: go1's plan (its nq, its feet
    on the terrain, re-verified from the file with go1's model), seed 1 written, no plan.html,
    nothing on stdout, INFO log lines on stderr."""
    from robots import load_robot
    from scenarios import load_scenario

    args = ("--robot", "go1", "--seed", "1", "--no-html", "--quiet", "--out", "out")
    out = stanceplan("-v", "plan", "flat", *args, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout == ""
    assert "INFO scenarios.scenario: loaded scenario flat (go1" in out.stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["plan.json"]
    plan_path = tmp_path / "out" / "plan.json"
    plan = read_plan(plan_path)
    assert (plan.robot, plan.seed, plan.scenario) == ("go1", 1, "flat")
    robot = load_robot("go1")
    assert {len(s.q) for s in plan.states} == {robot.model.nq}
    assert {c.frame for s in plan.states for c in s.contacts} == {
        leg.foot_frame for leg in robot.legs
    }
    report = verify_plan(plan_path, terrain=load_scenario("flat", robot="go1").terrain)
    assert report.ok, report.failures[:3]
    # -v alone makes the difference: the same failing command with and without it
    for verbose in (True, False):
        run = stanceplan(*(["-v"] if verbose else []), "plan", "nowhere", "--quiet", cwd=tmp_path)
        assert run.returncode == 2 and "unknown scenario 'nowhere'" in run.stderr
        assert ("INFO stanceplan.progress: loading scenario nowhere" in run.stderr) == verbose


def test_unreachable_goal_exits_1_with_how_far_it_got(tmp_path):
    out = stanceplan(
        "plan", "flat", "--goal-displacement", "0.3,0,0.4", "--max-expansions", "6",
        "--out", "o", cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 1, out.stdout + out.stderr
    assert "no plan" in out.stderr and "from the goal" in out.stderr
    assert "6 expansions done (budget)" in out.stderr and "the best stance" in out.stderr
    assert "partial plan saved to" in out.stderr
    partial = read_plan(tmp_path / "o" / "plan.json")
    assert not partial.summary["success"]
    assert partial.summary["failure"]["stage"] == "budget"
    assert partial.summary["distance_to_goal"] > 0.05
    assert verify_plan(partial, require_goal=False).ok


def test_infeasible_start_says_why_on_stderr(tmp_path):
    """The incline's start margin is 0.334; with a threshold of 0.5 the start is infeasible and
    stderr's first line names the failing check (not only "the plan has no states")."""
    text = (FLAT.parent / "incline.toml").read_text()
    text = re.sub(r"margin_threshold = [0-9.]+", "margin_threshold = 0.5", text)
    scenario = tmp_path / "strict.toml"
    scenario.write_text(text)
    out = stanceplan("plan", str(scenario), "--out", "o", "--no-html", cwd=tmp_path)
    assert out.returncode == 1, out.stdout + out.stderr
    lines = _message_lines(out.stderr)
    assert lines[0].startswith("stanceplan plan: no plan: start stance infeasible: margin 0.334")
    # no states: nothing to self-check, and no "self-check failed" line about it
    assert not any("self-check" in line for line in lines), lines
    assert "- (no states)" in out.stdout
    assert read_plan(tmp_path / "o" / "plan.json").summary["failure"]["stage"] == "start"


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("--max-expansions", "0", "must be an integer >= 1, got 0"),
        ("--max-evaluations", "2.5", "must be an integer, got '2.5'"),
        ("--time-limit", "-1", "must be > 0, got -1"),
        ("--goal-displacement", "1,2", "must be three finite numbers DX,DY,DZ (m), got '1,2'"),
        ("--goal-tolerance", "0", "must be > 0, got 0"),
    ],
)
def test_bad_budget_or_goal_option_is_exit_2(tmp_path, option, value, message):
    out = stanceplan("plan", option, value, cwd=tmp_path)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and message in out.stderr and option in out.stderr


def test_bad_scenario_is_exit_2(tmp_path):
    out = stanceplan("plan", "no-such-scenario", cwd=tmp_path)
    assert out.returncode == 2
    assert _message_lines(out.stderr) == [out.stderr.splitlines()[-1]]
    assert "no-such-scenario" in out.stderr and "Traceback" not in out.stderr


@pytest.fixture(scope="module")
def flat_plan(shipped_plan, tmp_path_factory) -> Path:
    from planner.plan import write_plan

    return write_plan(shipped_plan("flat").plan, tmp_path_factory.mktemp("view") / "plan.json")


def test_view_serves_the_scene_and_stops(flat_plan, tmp_path):
    out = stanceplan("view", str(flat_plan), "--duration", "1", cwd=tmp_path, timeout=120)
    assert out.returncode == 0, out.stderr
    match = re.search(r"http://127\.0\.0\.1:\d+/static/", out.stdout)
    assert match, out.stdout


def test_view_stops_on_ctrl_c_with_status_0(flat_plan, tmp_path):
    """For ``view`` Ctrl-C is the normal way to stop the server: exit 0, no traceback (the
    interrupt watchdog of the other commands stands down)."""
    import signal
    import time

    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    proc = subprocess.Popen(
        [sys.executable, "-m", "planner", "view", str(flat_plan)],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=dict(os.environ, PYTHONPATH=path),
    )  # fmt: skip
    try:
        line = proc.stdout.readline()
        assert "http://127.0.0.1:" in line, line + proc.stderr.read()
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "interrupted" not in err, err
    assert "stopping the server" in err


def test_view_bad_file_is_exit_2(tmp_path):
    bad = tmp_path / "plan.json"
    bad.write_text("{}")
    out = stanceplan("view", str(bad), "--no-block", cwd=tmp_path)
    assert out.returncode == 2 and "missing key" in out.stderr
