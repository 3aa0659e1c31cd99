"""Showing the progress of long steps: a rich bar in a terminal, lines on stderr elsewhere.

Library code reports through :mod:`forcedist.progress` (``progress_task``, ``track``: log records
of the ``"stanceplan.progress"`` logger, standard library only, usable from every package); this
module renders them. ``stanceplan`` wraps every command in :func:`progress_display`:

- ``"bar"`` (default when stderr is a terminal): one rich progress bar per step with its real
  total, percentage, rate and elapsed time; a finished step stays on screen at 100 % with its
  time, a step that stopped early stays where it stopped.
- ``"lines"`` (default otherwise: CI logs, pipes, files): a line on stderr when a step has run
  for a second, then one every ``interval`` seconds (also when the step itself reports nothing
  new, so a long silent computation still shows it is alive) and one when it completes (a step
  that stops early gets none: the error or interrupt line that follows says why)::

      stanceplan: planning flat: 40% (0.12/0.30 m), 52 expansions, 3.1 m/s, 12 s

- ``"off"``: nothing.

The mode can be chosen with the ``STANCEPLAN_PROGRESS`` environment variable (``bar``,
``lines``, ``off``) or ``stanceplan --progress MODE``; the ``lines`` timing with
``STANCEPLAN_PROGRESS_INTERVAL`` (s between lines, 5) and ``STANCEPLAN_PROGRESS_DELAY`` (s before
a step's first line, 1; 0 prints every step as it starts).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, TextIO

from forcedist.progress import (
    LOGGER_NAME,
    ProgressTask,
    ProgressUpdate,
    progress_task,
    track,
)
from planner.errors import PlannerError

__all__ = [
    "MODES",
    "ProgressDisplay",
    "ProgressTask",
    "ProgressUpdate",
    "format_update",
    "progress_display",
    "progress_task",
    "resolve_mode",
    "track",
]

#: Display modes of :func:`progress_display`.
MODES = ("auto", "bar", "lines", "off")

#: Environment variable that sets the default mode.
ENV_VAR = "STANCEPLAN_PROGRESS"
#: Environment variables of the ``lines`` mode: seconds between lines, and before the first.
INTERVAL_ENV = "STANCEPLAN_PROGRESS_INTERVAL"
DELAY_ENV = "STANCEPLAN_PROGRESS_DELAY"


def _seconds(name: str, value: float | None, default: float, strict: bool) -> float:
    """``value``, else the environment variable ``name``, else ``default``; checked."""
    source = "interval" if name == INTERVAL_ENV else "delay"
    if value is None:
        text = os.environ.get(name, "").strip()
        if not text:
            return default
        source = name
        try:
            value = float(text)
        except ValueError:
            raise PlannerError(f"{name} must be a number of seconds, got {text!r}") from None
    ok = math.isfinite(value) and (value > 0 if strict else value >= 0)
    if not ok:
        raise PlannerError(f"{source} must be {'>' if strict else '>='} 0 s, got {value!r}")
    return float(value)


def resolve_mode(mode: str | None, stream: TextIO) -> str:
    """The concrete mode (``bar``, ``lines`` or ``off``) of ``mode`` on ``stream``.

    ``None`` reads :data:`ENV_VAR` (default ``auto``); ``auto`` is ``bar`` when ``stream`` is a
    terminal, else ``lines``.

    Raises:
        PlannerError: ``mode`` (or the environment variable) is not one of :data:`MODES`.
    """
    source = "--progress"
    if mode is None:
        mode = os.environ.get(ENV_VAR, "auto").strip().lower() or "auto"
        source = ENV_VAR
    if mode not in MODES:
        raise PlannerError(f"{source} must be one of {', '.join(MODES)}, got {mode!r}")
    if mode == "auto":
        try:
            return "bar" if stream.isatty() else "lines"
        except (AttributeError, ValueError):  # closed or file-like without isatty
            return "lines"
    return mode


def _number(value: float) -> str:
    if abs(value - round(value)) < 1e-9 and abs(value) < 1e15:
        return f"{round(value):,}"
    return f"{value:.3g}" if abs(value) < 1 else f"{value:,.2f}".rstrip("0").rstrip(".")


def _rate(update: ProgressUpdate) -> str:
    rate = update.rate
    if rate is None or not update.show_rate or not update.unit or update.completed <= 0:
        return ""
    return f"{rate:.3g} {update.unit}/s" if rate < 100 else f"{rate:,.0f} {update.unit}/s"


def format_update(update: ProgressUpdate) -> str:
    """One line of ``update``: description, percentage and amount, detail, rate, elapsed."""
    parts = []
    unit = f" {update.unit}" if update.unit else ""
    fraction = update.fraction
    if fraction is not None:
        parts.append(
            f"{100 * fraction:.0f}% ({_number(update.completed)}/{_number(update.total)}{unit})"
        )
    elif update.completed > 0 or update.unit:
        parts.append(f"{_number(update.completed)}{unit}")
    if update.detail:
        parts.append(update.detail)
    if not update.finished:
        rate = _rate(update)
        if rate:
            parts.append(rate)
    if update.finished:
        parts.append(("done in " if update.ok else "stopped after ") + f"{update.elapsed:.1f} s")
    else:
        parts.append(f"{update.elapsed:.0f} s")
    return f"{update.description}: {', '.join(parts)}"


@dataclass
class _LineState:
    update: ProgressUpdate
    received: float  # monotonic time of the update
    announced: bool = False
    last_line: float = 0.0


class _LineSink:
    """Lines on a stream: after ``delay`` s of a step, every ``interval`` s, and at its end."""

    def __init__(self, stream: TextIO, prefix: str, interval: float, delay: float) -> None:
        self.stream = stream
        self.prefix = prefix
        self.interval = interval
        self.delay = delay
        self.tasks: dict[int, _LineState] = {}
        self.lock = threading.Lock()
        self.stop_event = threading.Event()
        self.thread = threading.Thread(target=self._beat, name="stanceplan-progress", daemon=True)
        self.thread.start()

    def _write(self, text: str) -> None:
        try:
            self.stream.write(f"{self.prefix}{text}\n")
            self.stream.flush()
        except (OSError, ValueError):  # closed or broken stderr: progress is not worth a crash
            pass

    def _current(self, state: _LineState, now: float) -> ProgressUpdate:
        """The state's update with its elapsed time advanced to ``now`` (a silent step)."""
        u = state.update
        return dataclasses.replace(u, elapsed=u.elapsed + (now - state.received))

    def update(self, update: ProgressUpdate) -> None:
        now = time.monotonic()
        with self.lock:
            state = self.tasks.get(update.task_id)
            if state is None:
                state = self.tasks[update.task_id] = _LineState(update, now)
            state.update, state.received = update, now
            if update.finished:
                del self.tasks[update.task_id]
                # a step that stopped early is followed by the error or interrupt line that
                # says why: no line of its own (one line per failure on stderr)
                if update.ok and (state.announced or update.elapsed >= self.delay):
                    self._write(format_update(update))
                return
            self._line_if_due(state, update, now)

    def _line_if_due(self, state: _LineState, update: ProgressUpdate, now: float) -> None:
        """A line for a running step once it has run ``delay`` s, then every ``interval`` s."""
        if state.announced:
            due = now - state.last_line >= self.interval
        else:
            due = update.elapsed >= self.delay
        if due:
            state.announced, state.last_line = True, now
            self._write(format_update(update))

    def _beat(self) -> None:
        while not self.stop_event.wait(min(0.25, self.interval)):
            now = time.monotonic()
            with self.lock:
                for state in self.tasks.values():
                    self._line_if_due(state, self._current(state, now), now)

    def close(self) -> None:
        self.stop_event.set()
        self.thread.join(timeout=1.0)


class _BarSink:
    """rich progress bars on a terminal stream, one per step, created at the first update."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.progress: Any = None
        self.rows: dict[int, Any] = {}
        self.lock = threading.Lock()

    def _start(self) -> Any:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            Progress,
            SpinnerColumn,
            TaskProgressColumn,
            TextColumn,
            TimeElapsedColumn,
        )
        from rich.table import Column

        try:
            stdout_tty = sys.stdout.isatty()
        except (AttributeError, ValueError):
            stdout_tty = False
        # narrow terminals keep the bar, the percentage and the time; the detail is cut first
        progress = Progress(
            SpinnerColumn(finished_text="[green]✓"),
            TextColumn(
                "{task.description}",
                table_column=Column(no_wrap=True, overflow="ellipsis", max_width=40),
            ),
            BarColumn(bar_width=20, table_column=Column(min_width=20, no_wrap=True)),
            TaskProgressColumn(table_column=Column(min_width=4, no_wrap=True)),
            TimeElapsedColumn(table_column=Column(min_width=7, no_wrap=True)),
            TextColumn("{task.fields[amount]}", table_column=Column(no_wrap=True)),
            TextColumn(
                "{task.fields[extra]}",
                table_column=Column(no_wrap=True, overflow="ellipsis", ratio=1),
            ),
            expand=True,
            console=Console(file=self.stream),
            # print() on a terminal stdout goes above the bars; a piped stdout stays untouched
            redirect_stdout=stdout_tty,
            redirect_stderr=True,
        )
        progress.start()
        return progress

    def update(self, update: ProgressUpdate) -> None:
        with self.lock:
            if self.progress is None:
                self.progress = self._start()
            unit = f" {update.unit}" if update.unit else ""
            total, completed = update.total, update.completed
            if update.finished and update.ok and not total:  # open-ended step done: a full bar
                total = completed = 1.0
                amount = f"{_number(update.completed)}{unit}" if update.completed else ""
            elif total is None:
                amount = f"{_number(update.completed)}{unit}" if update.completed or unit else ""
            else:
                amount = f"{_number(update.completed)}/{_number(total)}{unit}"
            extra = ", ".join(
                p for p in (update.detail, "" if update.finished else _rate(update)) if p
            )
            row = self.rows.get(update.task_id)
            if row is None:
                row = self.rows[update.task_id] = self.progress.add_task(
                    update.description, total=total, amount=amount, extra=extra
                )
            self.progress.update(
                row,
                description=update.description
                if update.ok
                else f"[yellow]{update.description} (stopped)",
                completed=completed,
                total=total,
                amount=amount,
                extra=extra,
            )
            if update.finished:
                self.progress.stop_task(row)

    def close(self) -> None:
        with self.lock:
            if self.progress is not None:
                self.progress.stop()
                self.progress = None


class _Handler(logging.Handler):
    def __init__(self, sink: Any) -> None:
        super().__init__(level=logging.INFO)
        self.sink = sink

    def emit(self, record: logging.LogRecord) -> None:
        update = getattr(record, "progress", None)
        if isinstance(update, ProgressUpdate):
            try:
                self.sink.update(update)
            except Exception:  # a display glitch never stops the computation
                self.handleError(record)


class ProgressDisplay:
    """The active display of :func:`progress_display`: ``mode`` is ``bar``, ``lines`` or
    ``off``; :meth:`close` ends it (bars stop, the heartbeat thread ends)."""

    def __init__(self, mode: str, sink: Any) -> None:
        self.mode = mode
        self._sink = sink

    def close(self) -> None:
        if self._sink is not None:
            self._sink.close()
            self._sink = None


@contextlib.contextmanager
def progress_display(
    mode: str | None = None,
    stream: TextIO | None = None,
    *,
    interval: float | None = None,
    delay: float | None = None,
    prefix: str = "stanceplan: ",
) -> Iterator[ProgressDisplay]:
    """Render every progress report made inside the block (module docstring).

    Args:
        mode: ``auto``, ``bar``, ``lines``, ``off`` or None (:func:`resolve_mode`).
        stream: where to draw (default ``sys.stderr``).
        interval: seconds between two lines of a running step (``lines`` mode; default
            :data:`INTERVAL_ENV` or 5 s).
        delay: a step gets its first line once it has run this long (``lines`` mode; default
            :data:`DELAY_ENV` or 1 s); shorter steps print nothing (0: every step at its start).
        prefix: text in front of every line (``lines`` mode).

    Raises:
        PlannerError: an unknown mode, or ``interval``/``delay`` not > 0 / >= 0 (also when
            they come from the environment).
    """
    stream = sys.stderr if stream is None else stream
    mode = resolve_mode(mode, stream)
    interval = _seconds(INTERVAL_ENV, interval, 5.0, strict=True)
    delay = _seconds(DELAY_ENV, delay, 1.0, strict=False)
    logger = logging.getLogger(LOGGER_NAME)
    if mode == "off":
        display = ProgressDisplay(mode, None)
        yield display
        return
    sink: Any = _BarSink(stream) if mode == "bar" else _LineSink(stream, prefix, interval, delay)
    handler = _Handler(sink)
    saved = (logger.level, logger.propagate)
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    logger.propagate = False
    display = ProgressDisplay(mode, sink)
    try:
        yield display
    finally:
        logger.removeHandler(handler)
        logger.setLevel(saved[0])
        logger.propagate = saved[1]
        display.close()
