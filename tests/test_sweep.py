"""Sweeps on a real Dask cluster (2 worker processes): rows equal the plans run one by one, a
worker killed mid-sweep loses no row, --resume computes only the missing points, a baseline with
a regression makes the command fail and names it.

The grid is kept light: the cheapest scenario (flat, Solo-12, ~20 s of CPU a plan on main
4392b80) with two seeds and two settings variants, and a broken scenario file whose points are
error rows.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from distributed import Client, get_task_stream

from planner import cli
from planner.plan import read_plan
from planner.search import plan_scenario
from planner.sweep import RESULTS_FILE, SweepRow, read_results, run_point, run_sweep
from planner.sweep_spec import load_sweep_spec
from planner.verify import verify_plan
from scenarios import load_scenario
from scenarios.errors import ScenarioFileError
from scenarios.scenario import scenario_path

BROKEN = Path(__file__).parent / "scenario_files" / "negative_mu.toml"
STRICT = 0.3  # margin_threshold of the "strict" variant (flat's own is 0.1)


def _sweep_file(folder: Path) -> Path:
    shutil.copy(BROKEN, folder / "broken.toml")
    path = folder / "small.toml"
    path.write_text(
        f"""
name = "small"
[grid]
scenarios = ["flat", "broken.toml"]
robots = ["solo12"]
seeds = [0, 1]
[planner]
time_limit = 900
[[settings]]
name = "default"
[[settings]]
name = "strict"
margin_threshold = {STRICT}
[output]
html = false
[tolerances]
min_margin = 0.01
"""
    )
    return path


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("sweep")


@pytest.fixture(scope="module")
def spec(folder):
    return load_sweep_spec(_sweep_file(folder))


@pytest.fixture(scope="module")
def client(dask_cluster):
    with Client(dask_cluster) as c:
        yield c


@pytest.fixture(scope="module")
def reference(spec, client, folder):
    """The sweep run once, with plan.html (the other runs compare with it)."""
    return run_sweep(spec, folder / "reference", client, html=True)


def _wait_idle(client, timeout=600.0):
    """Until no task is processing (a cancelled task may still run to its end)."""
    deadline = time.monotonic() + timeout
    while any(client.processing().values()):
        assert time.monotonic() < deadline, "the cluster did not become idle"
        time.sleep(0.2)


def _point_key(spec, task_key: str) -> str:
    """The grid point key of a sweep task's Dask key (``stanceplan-sweep-<run>-<slug>``)."""
    (key,) = [p.key for p in spec.points() if task_key.endswith(p.slug.replace("/", "-"))]
    return key


def _same(a: SweepRow, b: SweepRow) -> bool:
    x, y = a.comparable(), b.comparable()
    x.pop("plan_html"), y.pop("plan_html")
    return x == y


def test_rows_equal_the_same_plans_run_one_by_one(spec, reference, tmp_path, planned):
    """Each row equals the plan of its point run one by one, without the sweep: the default
    variant is ``stanceplan plan flat --seed S`` (the suite's shared ``planned("flat", S)``: the
    sweep's time_limit 900 s and the scenario's 600 s are backstops neither run reaches, and a
    plan does not depend on them, tests/test_search.py), the strict variant the scenario file
    with its margin_threshold overridden, planned here."""
    rows = {r.key: r for r in reference.rows}
    assert [r.key for r in reference.rows] == [p.key for p in spec.points()]
    assert read_results(reference.results_path) == rows  # the file holds exactly these rows
    assert reference.computed == 8 and reference.reused == 0
    for point in spec.points():
        row = rows[point.key]
        assert row.worker.startswith("tcp://")  # ran on a Dask worker
        if point.scenario == "broken.toml":
            # the task raised: its error row carries the scenario parser's message
            with pytest.raises(ScenarioFileError) as info:
                load_scenario(point.scenario_ref)
            assert row.status == "error" and not row.success
            assert row.error_type == type(info.value).__name__ == "NegativeFrictionError"
            assert row.failure_reason == str(info.value)
            assert "surfaces[1].mu" in row.failure_reason
            continue
        # one by one, without the sweep: the override written into a copy of the scenario file
        if point.settings.name == "strict":
            text = scenario_path("flat").read_text()
            text = text.replace("margin_threshold = 0.1", f"margin_threshold = {STRICT}")
            assert f"margin_threshold = {STRICT}" in text
            own = tmp_path / f"flat-{point.settings.name}.toml"
            own.write_text(text)
            direct = plan_scenario(load_scenario(own, robot="solo12"), seed=point.seed)
        else:
            assert point.settings.name == "default"
            direct = planned("flat", point.seed).result
        assert row.success == direct.success is True
        assert row.status == "success" and row.verified and row.plan_found
        assert row.steps == direct.plan.summary["steps"]
        assert row.states == len(direct.plan.states)
        assert row.stances == direct.stances
        assert row.min_margin == pytest.approx(direct.plan.min_margin, abs=1e-9)
        assert row.min_margin >= (STRICT if point.settings.name == "strict" else 0.1)
        assert row.distance_to_goal == pytest.approx(direct.distance_to_goal, abs=1e-9)
        # the plan written under DIR is the same plan, state by state, and verifies from file
        swept = read_plan(reference.out_dir / row.plan_json)
        assert swept.margin_threshold == direct.plan.margin_threshold
        assert len(swept.states) == len(direct.plan.states)
        for a, b in zip(swept.states, direct.plan.states, strict=True):
            assert a.legs == b.legs and a.phase == b.phase
            np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-9)
            np.testing.assert_allclose(a.forces, b.forces, rtol=0, atol=1e-7)
            np.testing.assert_allclose(a.margins, b.margins, rtol=0, atol=1e-9)
        assert verify_plan(reference.out_dir / row.plan_json).ok
        page = (reference.out_dir / row.plan_html).read_text()
        assert page.startswith("<!DOCTYPE html>") and "<script" in page


@pytest.mark.slow
def test_a_worker_killed_mid_sweep_loses_no_row(spec, reference, client, folder):
    """SIGKILL the process of a worker while it runs a task: the scheduler reruns the task on
    another worker (the nanny restarts the killed one) and every row arrives, equal to the
    reference run's."""
    _wait_idle(client)
    kills: list[tuple[str, str]] = []  # (worker address, key of the task it was running)
    raced: list[str] = []

    def running(dask_worker):
        return [str(ts.key) for ts in dask_worker.state.executing]

    def kill_one(progress) -> None:
        row = progress.last
        if kills and row is not None and (row.worker, row.key) == kills[-1]:
            raced.append(row.key)  # it finished before the signal landed: try again
        if progress.computed < 1 or len(kills) > len(raced) or len(kills) >= 3:
            return
        busy = {a: keys for a, keys in client.run(running).items() if keys}
        if not busy:
            return
        address, keys = next(iter(busy.items()))
        pid = client.run(os.getpid, workers=[address])[address]
        os.kill(pid, signal.SIGKILL)
        kills.append((address, _point_key(spec, keys[0])))

    run = run_sweep(spec, folder / "killed", client, progress=kill_one)
    assert kills, "no worker was running a task when the first row came in"
    rows = {r.key: r for r in run.rows}
    assert len(rows) == len(spec.points())
    lines = (folder / "killed" / RESULTS_FILE).read_text().splitlines()
    assert sorted(json.loads(line)["key"] for line in lines) == sorted(rows)
    for ref in reference.rows:
        assert _same(rows[ref.key], ref), ref.key
    # at least one killed task was rerun by another worker process
    rerun = [(address, key) for address, key in kills if rows[key].worker != address]
    assert rerun, f"every kill raced its task's end: {kills}"
    deadline = time.monotonic() + 60
    while len(client.scheduler_info()["workers"]) < 2:  # the nanny brought the worker back
        assert time.monotonic() < deadline
        time.sleep(0.2)


@pytest.mark.slow
def test_resume_after_an_interrupt_computes_only_the_missing_points(
    spec, reference, client, folder
):
    out = folder / "resumed"

    def interrupt_after_three(progress) -> None:
        if progress.computed == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, out, client, progress=interrupt_after_three)
    first = read_results(out)
    assert len(first) == 3
    first_lines = (out / RESULTS_FILE).read_text()
    # a sweep killed while writing a row leaves half a line; it is dropped on resume
    with (out / RESULTS_FILE).open("a") as f:
        f.write('{"key": "flat|solo12|strict|1", "scen')
    _wait_idle(client)
    # without --resume nothing is overwritten
    with pytest.raises(Exception, match="pass --resume"):
        run_sweep(spec, out, client)
    with get_task_stream(client) as stream:
        run = run_sweep(spec, out, client, resume=True)
    executed = [t["key"] for t in stream.data]
    missing = [p for p in spec.points() if p.key not in first]
    assert len(executed) == len(missing) == len(spec.points()) - 3
    assert sorted(_point_key(spec, k) for k in executed) == sorted(p.key for p in missing)
    assert run.computed == len(missing) and run.reused == 3
    assert (out / RESULTS_FILE).read_text().startswith(first_lines)  # kept rows untouched
    assert read_results(out) == {r.key: r for r in run.rows}
    for ref in reference.rows:
        assert _same({r.key: r for r in run.rows}[ref.key], ref)
    # resuming a complete sweep runs nothing
    with get_task_stream(client) as stream:
        again = run_sweep(spec, out, client, resume=True)
    assert stream.data == [] and again.computed == 0 and again.rows == run.rows


def test_baseline_with_a_regression_fails_the_command_and_names_it(
    spec, reference, dask_cluster, folder, capsys
):
    out = folder / "cli"
    shutil.copytree(reference.out_dir, out)
    address = dask_cluster.scheduler_address
    args = ["sweep", str(spec.path), "--out", str(out), "--scheduler", address, "--resume"]
    # the same results as baseline: no regression, exit 0
    assert cli.main([*args, "--baseline", str(reference.results_path)]) == 0
    assert "no regression" in capsys.readouterr().out
    # inject: an error point that "used to succeed", a margin that "used to be higher"
    rows = read_results(reference.results_path)
    broken, flat = "broken.toml|solo12|default|0", "flat|solo12|strict|1"
    lines = []
    for key, row in rows.items():
        data = row.to_dict()
        if key == broken:
            data.update(status="success", success=True, failure_reason=None)
        if key == flat:
            data["min_margin"] = row.min_margin + 0.2
        lines.append(json.dumps(data))
    baseline = folder / "baseline.jsonl"
    baseline.write_text("\n".join(lines) + "\n")
    assert cli.main([*args, "--baseline", str(baseline)]) == 1
    captured = capsys.readouterr()
    assert "2 regressions" in captured.err
    assert f"{broken}: success -> error" in captured.err
    assert f"{flat}: min_margin" in captured.err and "allowed 0.01" in captured.err
    report = (out / "report.html").read_text()
    assert broken in report and flat in report and "2 regressions" in report
    # a resume with another grid is refused (exit 2, one line)
    other = folder / "other.toml"
    other.write_text(spec.path.read_text().replace("seeds = [0, 1]", "seeds = [0, 1, 2]"))
    assert (
        cli.main(["sweep", str(other), "--out", str(out), "--scheduler", address, "--resume"]) == 2
    )
    assert "sweep of another grid" in capsys.readouterr().err


def test_a_task_that_raises_returns_its_error_row(spec, monkeypatch):
    """Not only scenario errors: any exception in the task is an error row (in-process)."""
    import planner.search

    def boom(*args, **kwargs):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(planner.search, "plan_scenario", boom)
    outcome = run_point(spec.points()[0], html=False)
    assert outcome.plan_json is None and outcome.plan_html is None
    row = outcome.row
    assert (row.status, row.error_type, row.success) == ("error", "RuntimeError", False)
    assert row.failure_reason.startswith("solver exploded (at test_sweep.py:")
