"""Sweeps: every point of a grid (:mod:`planner.sweep_spec`) planned as one Dask task.

Task (:func:`run_point`, on a worker): load the scenario for the point's robot with its planner
overrides, plan (:func:`planner.search.plan_scenario` with the point's seed and search
overrides), write ``plan.json`` to a scratch folder and re-verify it from the file alone
(:func:`planner.verify.verify_plan`), draw ``plan.html`` (optional) and return a
:class:`SweepRow` with the file contents. A task that raises returns an error row instead (the
exception's class and message); nothing a task does depends on an earlier attempt, so a task the
scheduler runs again (its worker died) returns the same row.

Engine (:func:`run_sweep`, on the client): submits the points that have no row yet and, as each
future completes (``distributed.as_completed``), writes the point's files atomically under
``DIR/points/<scenario>/<robot>/<settings>/seed-<n>/`` (temporary file + ``os.replace``) and then
appends its row to ``DIR/results.jsonl`` (one JSON object a line, flushed and fsynced): a row in
the file means its files are complete. An interrupted sweep resumes from that file
(``resume=True``): the rows there are kept and only the missing points are computed. A worker
that dies mid-task (its process killed, out of memory) has its task rerun elsewhere by the
scheduler; a task that kills every worker it lands on is given up by the scheduler
(``KilledWorker``, after ``distributed.scheduler.allowed-failures`` attempts) and recorded as an
error row.

Folder layout::

    DIR/sweep.json         the sweep (spec, grid fingerprint); a resume must match it
    DIR/results.jsonl      one row per grid point, in completion order
    DIR/points/.../plan.json, plan.html
    DIR/report.html        (planner.report)

Rows (keys are added, never renamed): ``key``, ``scenario``, ``robot`` (as the grid names it),
``robot_name`` (the robot planned), ``seed``, ``settings`` (variant name), ``overrides``,
``status`` (``"success"``: plan found and verified; ``"failure"``: no plan within the limits, or
the plan failed verification; ``"error"``: the task raised), ``success``, ``seconds`` (planning
time), ``task_seconds``, ``steps``, ``states``, ``stances``, ``min_margin`` (Eq. 24, min over all
states and contacts), ``min_com_margin`` (m, where the plan has it), ``max_torque_ratio``
(recomputed by verification), ``distance_to_goal`` (m), ``plan_found``, ``verified``,
``failure_reason``, ``error_type``, ``plan_json``, ``plan_html`` (paths relative to DIR),
``worker``, ``finished_at`` (UTC ISO time).
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import json
import logging
import math
import os
import tempfile
import time
import tomllib
import traceback
import uuid
import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NamedTuple

from forcedist.errors import StanceplanError
from planner.errors import SweepError
from planner.sweep_spec import SCENARIO_ROBOT, GridPoint, SweepSpec, search_settings_from

__all__ = [
    "META_FILE",
    "RESULTS_FILE",
    "ROW_FORMAT",
    "SWEEP_FORMAT",
    "TIMING_FIELDS",
    "PointOutcome",
    "SweepCluster",
    "SweepProgress",
    "SweepRow",
    "SweepRun",
    "load_point_scenario",
    "read_results",
    "run_point",
    "run_sweep",
    "sweep_cluster",
    "validate_overrides",
]

logger = logging.getLogger(__name__)

SWEEP_FORMAT = "stanceplan-sweep/1"
ROW_FORMAT = "stanceplan-sweep-row/1"
RESULTS_FILE = "results.jsonl"
META_FILE = "sweep.json"
#: Row fields that differ between two runs of the same point (wall time, where it ran).
TIMING_FIELDS: tuple[str, ...] = ("seconds", "task_seconds", "worker", "finished_at")


@dataclass(frozen=True)
class SweepRow:
    """The result of one grid point (module docstring for the fields)."""

    key: str
    scenario: str
    robot: str
    seed: int
    settings: str
    status: str
    success: bool
    robot_name: str | None = None
    overrides: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    seconds: float | None = None
    task_seconds: float | None = None
    steps: int | None = None
    states: int | None = None
    stances: int | None = None
    min_margin: float | None = None
    min_com_margin: float | None = None
    max_torque_ratio: float | None = None
    distance_to_goal: float | None = None
    plan_found: bool = False
    verified: bool = False
    failure_reason: str | None = None
    error_type: str | None = None
    plan_json: str | None = None
    plan_html: str | None = None
    worker: str | None = None
    finished_at: str | None = None

    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["overrides"] = dict(self.overrides)
        data["format"] = ROW_FORMAT
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SweepRow:
        """A row from its JSON object; unknown keys (added by later versions) are ignored."""
        names = {f.name for f in dataclasses.fields(cls)}
        missing = [
            k for k in ("key", "scenario", "robot", "seed", "settings", "status") if k not in data
        ]
        if missing:
            raise SweepError(f"sweep row is missing {missing}: {dict(data)!r:.200}")
        values = {k: v for k, v in data.items() if k in names}
        values.setdefault("success", values["status"] == "success")
        return cls(**values)

    def comparable(self) -> dict[str, Any]:
        """The row without :data:`TIMING_FIELDS` (what two runs of a point must agree on)."""
        data = self.to_dict()
        for name in TIMING_FIELDS:
            data.pop(name, None)
        return data


class PointOutcome(NamedTuple):
    """What a task returns: its row and the contents of its files (``None``: not written)."""

    row: SweepRow
    plan_json: str | None
    plan_html: bytes | None


class SweepProgress(NamedTuple):
    """Progress of a sweep: rows done (of ``total``), computed now, kept from an earlier run,
    failures and errors among the rows done, the last row, elapsed seconds."""

    done: int
    total: int
    computed: int
    reused: int
    failures: int
    errors: int
    last: SweepRow | None
    elapsed: float


@dataclass(frozen=True)
class SweepRun:
    """The outcome of :func:`run_sweep`.

    Attributes:
        spec: the sweep.
        out_dir: its folder; results_path: ``out_dir / results.jsonl``.
        rows: one row per grid point, grid order.
        computed: points computed by this call; reused: rows kept from an earlier run.
        seconds: wall time of this call.
    """

    spec: SweepSpec
    out_dir: Path
    results_path: Path
    rows: tuple[SweepRow, ...]
    computed: int
    reused: int
    seconds: float


# -- the task ----------------------------------------------------------------------------------


def load_point_scenario(point: GridPoint) -> Any:
    """The point's scenario for its robot, its ``[planner]`` overrides replacing the file's own
    values (validated by :func:`scenarios.scenario.parse_scenario`, as if written in the file)."""
    from scenarios.errors import ScenarioFileError, TomlSyntaxError
    from scenarios.scenario import parse_scenario, scenario_path

    path = scenario_path(point.scenario_ref)
    try:
        data = tomllib.loads(path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioFileError(path, "", f"cannot read the file: {e}") from e
    except tomllib.TOMLDecodeError as e:
        raise TomlSyntaxError(path, "", f"invalid TOML: {e}") from e
    if point.settings.planner:
        planner = dict(data.get("planner", {}))
        planner.update(point.settings.planner)
        data["planner"] = planner
    robot = None if point.robot == SCENARIO_ROBOT else point.robot
    return parse_scenario(data, path=path, robot=robot)


def validate_overrides(spec: SweepSpec) -> None:
    """Check each settings variant's ``[planner]`` overrides by loading the grid's first
    scenario with them, so that a bad value is an error before any task runs.

    Raises:
        SweepSpecError: naming the variant and the key (the scenario parser's message).
    """
    from planner.errors import SweepSpecError
    from scenarios.errors import ScenarioFileError

    first = spec.points()[0]
    where = "<sweep>" if spec.path is None else str(spec.path)
    for variant in spec.settings:
        if not variant.planner:
            continue
        try:
            load_point_scenario(dataclasses.replace(first, settings=variant))
        except ScenarioFileError as e:
            if e.key.startswith("planner"):
                raise SweepSpecError(
                    f"{where}: settings {variant.name!r}: {e.key}: {e.detail}"
                ) from e
        except StanceplanError:  # the point's own failure (unreachable start, ...): a row
            pass


def _plan_metric(data: Mapping[str, Any], key: str, state_key: str) -> float | None:
    """``summary[key]``, else the min over the states' ``state_key`` (None when absent)."""
    value = data.get("summary", {}).get(key)
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
        return float(value)
    values = [
        float(s[state_key])
        for s in data.get("states", [])
        if isinstance(s.get(state_key), (int, float)) and math.isfinite(s[state_key])
    ]
    return min(values) if values else None


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"local:{os.getpid()}"


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def run_point(point: GridPoint, html: bool = True) -> PointOutcome:
    """Plan, verify from plan.json and (optionally) draw one grid point; never raises for the
    point's own failures (module docstring).

    The row's ``plan_json``/``plan_html`` are the paths :func:`run_sweep` writes the returned
    contents to (relative to the sweep folder).
    """
    start = time.perf_counter()
    base = {
        "key": point.key,
        "scenario": point.scenario,
        "robot": point.robot,
        "seed": point.seed,
        "settings": point.settings.name,
        "overrides": {**point.settings.planner, **point.settings.search},
    }
    try:
        return _run_point(point, html, base, start)
    except Exception as e:  # the point's error row; the sweep goes on
        if isinstance(e, StanceplanError):
            reason = str(e)
        else:
            frame = traceback.extract_tb(e.__traceback__)[-1]
            reason = f"{e} (at {Path(frame.filename).name}:{frame.lineno})"
            logger.exception("sweep point %s raised", point.key)
        row = SweepRow(
            **base,
            status="error",
            success=False,
            failure_reason=reason or type(e).__name__,
            error_type=type(e).__name__,
            task_seconds=time.perf_counter() - start,
            worker=_worker_address(),
            finished_at=_now(),
        )
        return PointOutcome(row, None, None)


def _run_point(point: GridPoint, html: bool, base: dict, start: float) -> PointOutcome:
    from planner.plan import write_plan
    from planner.search import plan_scenario
    from planner.verify import verify_plan

    scenario = load_point_scenario(point)
    overrides = search_settings_from(point.settings.search)
    result = plan_scenario(scenario, seed=point.seed, **overrides)
    plan = result.plan
    html_bytes = None
    with tempfile.TemporaryDirectory(prefix="stanceplan-sweep-") as tmp:
        plan_path = write_plan(plan, Path(tmp) / "plan.json")
        check = verify_plan(
            plan_path,
            model=scenario.robot.model,
            require_goal=result.success,
            terrain=scenario.terrain,
        )
        plan_text = plan_path.read_text(encoding="utf-8")
        if html and plan.states:
            from planner.scene import write_plan_html

            page = write_plan_html(
                plan,
                Path(tmp) / "plan.html",
                model=scenario.robot.model,
                terrain_meshes=scenario.terrain.meshes(),
                terrain_mu=[s.mu for s in scenario.terrain.surfaces],
            )
            html_bytes = page.path.read_bytes()
    data = json.loads(plan_text)
    success = bool(result.success and check.ok)
    if success:
        reason = None
    elif not check.ok:
        reason = f"self-check failed: {check.failures[0]}"
    else:
        reason = result.message
    torque = check.worst.get("torque_ratio")
    folder = f"points/{point.slug}"
    row = SweepRow(
        **base,
        robot_name=scenario.robot_name,
        status="success" if success else "failure",
        success=success,
        seconds=float(result.seconds),
        steps=int(plan.summary.get("steps", 0)),
        states=len(plan.states),
        stances=int(result.stances),
        min_margin=float(plan.min_margin) if plan.states else None,
        min_com_margin=_plan_metric(data, "min_com_margin", "com_margin"),
        max_torque_ratio=float(torque) if torque is not None and math.isfinite(torque) else None,
        distance_to_goal=float(result.distance_to_goal)
        if math.isfinite(result.distance_to_goal)
        else None,
        plan_found=bool(result.success),
        verified=bool(check.ok),
        failure_reason=reason,
        plan_json=f"{folder}/plan.json",
        plan_html=f"{folder}/plan.html" if html_bytes is not None else None,
        task_seconds=time.perf_counter() - start,
        worker=_worker_address(),
        finished_at=_now(),
    )
    return PointOutcome(row, plan_text, html_bytes)


# -- results file ------------------------------------------------------------------------------


def read_results(path: str | Path) -> dict[str, SweepRow]:
    """The rows of a results file (or of the ``results.jsonl`` in a sweep folder), by key.

    A line that is not a complete JSON row (a sweep killed while writing it) is skipped with a
    warning, so that its point is computed again; when a key appears twice the later row wins.
    """
    path = Path(path)
    if path.is_dir():
        path = path / RESULTS_FILE
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as e:
        raise SweepError(f"cannot read sweep results {path}: {e}") from e
    rows: dict[str, SweepRow] = {}
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            row = SweepRow.from_dict(json.loads(line))
        except (json.JSONDecodeError, TypeError, SweepError) as e:
            logger.warning("%s:%d: skipped an incomplete row (%s)", path, number, e)
            continue
        rows[row.key] = row
    return rows


def _write_atomic(path: Path, data: bytes) -> None:
    """``data`` to ``path`` atomically (temporary file + fsync + rename), folders created."""
    from planner.output_files import atomic_write_bytes

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, data)


class _RowWriter:
    """Appends rows to the results file, one flushed and fsynced line each."""

    def __init__(self, path: Path) -> None:
        self.file = path.open("a", encoding="utf-8")

    def append(self, row: SweepRow) -> None:
        self.file.write(json.dumps(row.to_dict(), allow_nan=False) + "\n")
        self.file.flush()
        os.fsync(self.file.fileno())

    def close(self) -> None:
        self.file.close()


def _prepare(spec: SweepSpec, out: Path, resume: bool) -> dict[str, SweepRow]:
    """Check the folder against the spec and return the rows to keep."""
    results, meta_path = out / RESULTS_FILE, out / META_FILE
    fingerprint = spec.fingerprint()
    kept: dict[str, SweepRow] = {}
    has_results = results.is_file() and results.stat().st_size > 0
    if has_results and not resume:
        raise SweepError(
            f"{results} already holds results: pass --resume to complete that sweep, or choose "
            "another --out"
        )
    if resume and meta_path.is_file():
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as e:
            raise SweepError(f"cannot read {meta_path}: {e}") from e
        if meta.get("fingerprint") != fingerprint:
            raise SweepError(
                f"{out} holds a sweep of another grid (sweep {meta.get('name')!r}); the sweep "
                "file changed since: resume it unchanged, or choose another --out"
            )
    if resume and has_results:
        keys = {p.key for p in spec.points()}
        kept = {k: r for k, r in read_results(results).items() if k in keys}
        # rewrite without incomplete lines, so that appended rows start on a line of their own
        text = "".join(json.dumps(r.to_dict(), allow_nan=False) + "\n" for r in kept.values())
        _write_atomic(results, text.encode("utf-8"))
    meta = {
        "format": SWEEP_FORMAT,
        "name": spec.name,
        "fingerprint": fingerprint,
        "spec": spec.to_dict(),
        "updated": _now(),
    }
    _write_atomic(meta_path, (json.dumps(meta, indent=1) + "\n").encode("utf-8"))
    return kept


def _lost_row(point: GridPoint, error: BaseException) -> SweepRow:
    """The error row of a point whose future failed outside the task (worker deaths beyond the
    scheduler's allowed failures, a lost connection)."""
    return SweepRow(
        key=point.key,
        scenario=point.scenario,
        robot=point.robot,
        seed=point.seed,
        settings=point.settings.name,
        overrides={**point.settings.planner, **point.settings.search},
        status="error",
        success=False,
        failure_reason=f"task lost: {type(error).__name__}: {error}",
        error_type=type(error).__name__,
        finished_at=_now(),
    )


def run_sweep(
    spec: SweepSpec,
    out_dir: str | Path,
    client: Any,
    *,
    resume: bool = False,
    html: bool | None = None,
    progress: Callable[[SweepProgress], None] | None = None,
) -> SweepRun:
    """Run every grid point of ``spec`` that has no row yet on the Dask ``client``.

    Args:
        spec: the sweep.
        out_dir: the sweep folder (created).
        client: a ``distributed.Client``.
        resume: keep the rows already in ``out_dir/results.jsonl`` (the folder must hold a
            sweep of the same grid) and compute only the missing points; without it a folder
            with results is an error (nothing is overwritten).
        html: write plan.html per point (default: the sweep file's ``output.html``).
        progress: called after each row with a :class:`SweepProgress` (the sweep also reports
            as a :func:`forcedist.progress.progress_task` step, which ``stanceplan`` renders).

    Returns:
        :class:`SweepRun` with every row in grid order. An exception (``KeyboardInterrupt``
        included) cancels the outstanding tasks and propagates; the rows written so far stay.
    """
    from distributed import as_completed

    from forcedist.progress import progress_task

    start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    kept = _prepare(spec, out, resume)
    draw = spec.html if html is None else bool(html)
    points = spec.points()
    todo = [p for p in points if p.key not in kept]
    rows: dict[str, SweepRow] = dict(kept)
    failures = sum(1 for r in kept.values() if r.status == "failure")
    errors = sum(1 for r in kept.values() if r.status == "error")
    computed = 0
    if progress is not None:
        progress(SweepProgress(len(rows), len(points), 0, len(kept), failures, errors, None, 0.0))
    run = uuid.uuid4().hex[:8]
    futures: dict[Any, GridPoint] = {}
    writer = _RowWriter(out / RESULTS_FILE)
    with progress_task(f"sweep {spec.name}", total=len(points), unit="points") as step:
        step.update(len(rows), detail=f"{len(kept)} kept from an earlier run" if kept else "")
        try:
            for p in todo:
                key = f"stanceplan-sweep-{run}-{p.slug.replace('/', '-')}"
                futures[client.submit(run_point, p, draw, key=key, pure=False)] = p
            for future in as_completed(list(futures)):
                point = futures.pop(future)
                try:
                    outcome = future.result()
                except Exception as e:  # KilledWorker, CancelledError, lost connection
                    outcome = PointOutcome(_lost_row(point, e), None, None)
                future.release()
                row = outcome.row
                if outcome.plan_json is not None and row.plan_json:
                    _write_atomic(out / row.plan_json, outcome.plan_json.encode("utf-8"))
                if outcome.plan_html is not None and row.plan_html:
                    _write_atomic(out / row.plan_html, outcome.plan_html)
                writer.append(row)
                rows[row.key] = row
                computed += 1
                failures += row.status == "failure"
                errors += row.status == "error"
                step.update(len(rows), detail=f"{failures} failed, {errors} errors")
                if progress is not None:
                    elapsed = time.perf_counter() - start
                    progress(
                        SweepProgress(
                            len(rows), len(points), computed, len(kept), failures, errors, row,
                            elapsed,
                        )
                    )  # fmt: skip
        finally:
            writer.close()
            if futures:
                client.cancel(list(futures))
    return SweepRun(
        spec=spec,
        out_dir=out,
        results_path=out / RESULTS_FILE,
        rows=tuple(rows[p.key] for p in points),
        computed=computed,
        reused=len(kept),
        seconds=time.perf_counter() - start,
    )


# -- the cluster -------------------------------------------------------------------------------


class SweepCluster(NamedTuple):
    """A Dask client and where it runs.

    Attributes:
        client: the ``distributed.Client``.
        scheduler: the scheduler's address.
        dashboard: the dashboard URL, ``None`` when it is not available (``dashboard_note``
            says why).
        workers: number of workers when connected.
        local: the cluster was started here (``distributed.LocalCluster``).
        dashboard_note: why there is no dashboard (bokeh missing), else ``""``.
    """

    client: Any
    scheduler: str
    dashboard: str | None
    workers: int
    local: bool
    dashboard_note: str = ""


@contextlib.contextmanager
def sweep_cluster(
    scheduler: str | None = None,
    workers: int | None = None,
    dashboard_address: str | None = ":8787",
    timeout: float = 20.0,
) -> Iterator[SweepCluster]:
    """A Dask client: on the scheduler at ``scheduler`` (``tcp://host:8786``, the cluster used
    unchanged), else on a ``distributed.LocalCluster`` started here and closed on exit.

    The local cluster has ``workers`` worker processes (default: the cores this process may
    use, ``dask.system.CPU_COUNT``), one thread each (planning is CPU-bound Python), each under
    a nanny that restarts it if it dies. Its dashboard listens on ``dashboard_address``
    (another port when that one is taken; ``None``: no dashboard).
    """
    from distributed import Client, LocalCluster

    has_bokeh = importlib.util.find_spec("bokeh") is not None
    note = "" if has_bokeh else "the Dask dashboard needs bokeh: pip install 'bokeh>=3.1'"
    if scheduler is not None:
        if workers is not None:
            raise SweepError("--workers sizes a local cluster; it cannot be used with --scheduler")
        try:
            client = Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError) as e:
            raise SweepError(f"no Dask scheduler answered at {scheduler}: {e}") from e
        try:
            link = client.dashboard_link if has_bokeh else None
            n = len(client.scheduler_info().get("workers", {}))
            yield SweepCluster(client, scheduler, link, n, False, note)
        finally:
            client.close()
        return
    from dask.system import CPU_COUNT  # os.cpu_count() within the CPU affinity and cgroup quota

    n_workers = CPU_COUNT if workers is None else int(workers)
    if n_workers < 1:
        raise SweepError(f"--workers must be >= 1, got {n_workers}")
    with contextlib.ExitStack() as stack:
        with warnings.catch_warnings():  # a taken port: Dask picks another, the link says which
            warnings.filterwarnings("ignore", message=r"Port \d+ is already in use")
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=n_workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=dashboard_address if has_bokeh else None,
                )
            )
        client = stack.enter_context(Client(cluster))
        link = cluster.dashboard_link if has_bokeh and dashboard_address is not None else None
        yield SweepCluster(client, cluster.scheduler_address, link, n_workers, True, note)
