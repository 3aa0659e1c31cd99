"""Progress reports (forcedist.progress) and their display (planner.progress)."""

from __future__ import annotations

import io
import logging
import math
import time

import pytest

from forcedist.progress import LOGGER_NAME, ProgressUpdate, progress_task, track
from planner.errors import PlannerError
from planner.progress import format_update, progress_display, resolve_mode


class _Collect(logging.Handler):
    def __init__(self) -> None:
        super().__init__(level=logging.INFO)
        self.updates: list[ProgressUpdate] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.updates.append(record.progress)


@pytest.fixture
def collected():
    logger = logging.getLogger(LOGGER_NAME)
    handler = _Collect()
    saved = logger.level, logger.propagate
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    logger.propagate = False
    yield handler.updates
    logger.removeHandler(handler)
    logger.setLevel(saved[0])
    logger.propagate = saved[1]


def test_task_reports_each_change_and_finishes_at_the_total(collected):
    with progress_task("solving stances", total=10, unit="stances") as task:
        task.advance(3)
        task.update(7, detail="swing LF")
    assert [u.completed for u in collected] == [0, 3, 7, 10]
    assert all(u.task_id == collected[0].task_id for u in collected)
    last = collected[-1]
    assert last.finished and last.ok and last.fraction == 1.0
    assert last.detail == "swing LF" and last.unit == "stances"
    assert [u.finished for u in collected] == [False, False, False, True]


def test_a_step_that_raises_finishes_not_ok_where_it_stopped(collected):
    with pytest.raises(RuntimeError), progress_task("planning", total=4) as task:
        task.advance(1)
        raise RuntimeError("boom")
    last = collected[-1]
    assert last.finished and not last.ok and last.completed == 1 and last.fraction == 0.25


def test_two_steps_with_one_description_are_two_tasks(collected):
    progress_task("x").finish()
    progress_task("x").finish()
    assert len({u.task_id for u in collected}) == 2


def test_track_counts_items_and_an_abandoned_loop_is_not_ok(collected):
    assert list(track(["a", "b", "c"], "figures", unit="figures")) == ["a", "b", "c"]
    assert collected[-1].finished and collected[-1].ok and collected[-1].total == 3
    collected.clear()
    for item in track(range(5), "early exit"):
        if item == 1:
            break
    # the generator is closed when dropped: the step ends where it stopped
    import gc

    gc.collect()
    assert collected[-1].finished and not collected[-1].ok and collected[-1].completed == 1


def test_bad_amounts_never_break_the_computation(collected):
    task = progress_task("odd", total=math.nan)
    task.update(-3)
    task.advance(math.inf)
    task.update(total=-1)
    task.finish()
    assert collected[0].total is None
    assert all(math.isfinite(u.completed) and u.completed >= 0 for u in collected)


def test_nothing_is_built_when_nobody_listens(monkeypatch):
    logger = logging.getLogger(LOGGER_NAME)
    monkeypatch.setattr(logger, "level", logging.WARNING)
    built = []
    monkeypatch.setattr("forcedist.progress.ProgressUpdate", lambda *a, **k: built.append(1))
    with progress_task("quiet", total=3) as task:
        task.advance()
    assert built == []


def test_format_update_says_what_how_far_and_how_long():
    u = ProgressUpdate(1, "solving stances", 54000, 108000, "stances", "swing RF", 2.0)
    line = format_update(u)
    assert line.startswith("solving stances: 50% (54,000/108,000 stances), swing RF, ")
    assert "27,000 stances/s" in line and line.endswith("2 s")
    done = ProgressUpdate(1, "planning flat", 0.3, 0.3, "m", "", 6.5, True, True, False)
    assert format_update(done) == "planning flat: 100% (0.3/0.3 m), done in 6.5 s"
    stopped = ProgressUpdate(1, "planning", 0.1, 0.4, "m", "", 2.0, True, False, False)
    assert format_update(stopped).endswith("25% (0.1/0.4 m), stopped after 2.0 s")


def test_lines_mode_prints_after_the_delay_every_interval_and_at_the_end():
    stream = io.StringIO()
    with progress_display("lines", stream, interval=0.2, delay=0.1, prefix="sp: "):
        progress_task("quick").finish()  # shorter than the delay: no line
        task = progress_task("slow step", total=4, unit="items")
        task.advance()
        deadline = time.monotonic() + 10.0
        # a step that reports nothing new still gets lines (the heartbeat)
        while stream.getvalue().count("slow step") < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        task.finish()
    lines = stream.getvalue().splitlines()
    assert not any("quick" in line for line in lines)
    assert len(lines) >= 3, lines
    assert all(line.startswith("sp: slow step: ") for line in lines)
    assert "25% (1/4 items)" in lines[0]
    assert lines[-1].startswith("sp: slow step: 100% (4/4 items), done in ")


def test_bar_mode_ends_with_the_full_bar():
    stream = io.StringIO()
    with progress_display("bar", stream):
        with progress_task("rendering figures", total=6, unit="figures") as task:
            task.advance(6)
        progress_task("writing plan.html").finish()
    text = stream.getvalue()
    assert "rendering figures" in text and "100%" in text and "6/6 figures" in text
    assert "writing plan.html" in text


def test_off_mode_and_no_display_leave_the_logger_as_it_was():
    logger = logging.getLogger(LOGGER_NAME)
    before = (logger.level, logger.propagate, list(logger.handlers))
    stream = io.StringIO()
    with progress_display("off", stream):
        progress_task("x", total=1).finish()
    with progress_display("lines", stream, delay=0.0):
        progress_task("y", total=1).finish()
    assert (logger.level, logger.propagate, list(logger.handlers)) == before
    assert "x" not in stream.getvalue() and "y: 100%" in stream.getvalue()


def test_resolve_mode(monkeypatch):
    stream = io.StringIO()  # not a terminal
    monkeypatch.delenv("STANCEPLAN_PROGRESS", raising=False)
    assert resolve_mode(None, stream) == "lines"
    assert resolve_mode("auto", stream) == "lines"
    assert resolve_mode("bar", stream) == "bar"
    monkeypatch.setenv("STANCEPLAN_PROGRESS", "off")
    assert resolve_mode(None, stream) == "off"
    monkeypatch.setenv("STANCEPLAN_PROGRESS", "loud")
    with pytest.raises(PlannerError, match="STANCEPLAN_PROGRESS must be one of"):
        resolve_mode(None, stream)
    with pytest.raises(PlannerError, match="--progress must be one of"):
        resolve_mode("fancy", stream)


def test_lines_timing_from_the_environment(monkeypatch):
    stream = io.StringIO()
    monkeypatch.setenv("STANCEPLAN_PROGRESS_DELAY", "0")
    with progress_display("lines", stream):
        progress_task("instant step", total=2).finish()
    assert stream.getvalue().splitlines() == [
        "stanceplan: instant step: 0% (0/2), 0 s",
        stream.getvalue().splitlines()[1],
    ]
    assert stream.getvalue().splitlines()[1].startswith("stanceplan: instant step: 100% (2/2)")
    for name, value, message in (
        ("STANCEPLAN_PROGRESS_DELAY", "soon", "STANCEPLAN_PROGRESS_DELAY must be a number"),
        ("STANCEPLAN_PROGRESS_DELAY", "-1", "STANCEPLAN_PROGRESS_DELAY must be >= 0 s"),
        ("STANCEPLAN_PROGRESS_INTERVAL", "0", "STANCEPLAN_PROGRESS_INTERVAL must be > 0 s"),
        ("STANCEPLAN_PROGRESS_INTERVAL", "nan", "STANCEPLAN_PROGRESS_INTERVAL must be > 0 s"),
    ):
        monkeypatch.setenv(name, value)
        with pytest.raises(PlannerError, match=message), progress_display("lines", stream):
            pass
        monkeypatch.delenv(name)
