"""Where the CLI prints: results to stdout, progress, warnings and errors to stderr."""

from __future__ import annotations

import time

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    Task,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
)
from rich.text import Text

out = Console(highlight=False, soft_wrap=True)
err = Console(stderr=True, highlight=False, soft_wrap=True)


def format_left(seconds: float | None) -> str:
    """``about 1 h 05 min left``; empty when there is no estimate yet."""
    if seconds is None:
        return ""
    minutes = max(round(seconds / 60), 1)
    return (
        f"about {minutes // 60} h {minutes % 60:02d} min left"
        if minutes >= 60
        else f"about {minutes} min left"
    )


class TimeLeftColumn(ProgressColumn):
    """Counts down from the estimate in the task's ``left_s`` field, made at ``left_at``
    (``time.monotonic()``): the loop's estimates come as stages start, minutes apart."""

    def render(self, task: Task) -> Text:
        left_s = task.fields.get("left_s")
        if left_s is not None:
            left_s = max(left_s - (time.monotonic() - task.fields.get("left_at", 0.0)), 0.0)
        return Text(format_left(left_s), style="progress.remaining")


class PlainProgress(Progress):
    """The same progress for a stderr that is not a terminal (CI logs, ``nohup``): a bar cannot be
    redrawn there, so every ``every`` seconds a task that moved prints one plain line (stage,
    done/total, rate, time left) instead of staying silent until the end."""

    def __init__(self, *columns: ProgressColumn | str, every: float = 30.0, **kw: object) -> None:
        super().__init__(*columns, **kw)  # type: ignore[arg-type]
        self.every = every
        self._last = time.monotonic()

    def update(self, task_id: TaskID, **kw: object) -> None:  # type: ignore[override]
        super().update(task_id, **kw)  # type: ignore[arg-type]
        self._report(task_id)

    def advance(self, task_id: TaskID, advance: float = 1) -> None:
        super().advance(task_id, advance)
        self._report(task_id)

    def _report(self, task_id: TaskID) -> None:
        now = time.monotonic()
        if now - self._last < self.every:
            return
        self._last = now
        self.console.print(plain_line(self._tasks[task_id]), markup=False, highlight=False)


def plain_line(task: Task) -> str:
    """``r02.sgpa: 130/200 (65 %), 1.3/s, about 1 min left, success 52%``."""
    parts = [f"{task.description}: {task.completed:g}" + (f"/{task.total:g}" if task.total else "")]
    if task.total:
        parts[0] += f" ({task.completed / task.total:.0%})"
    if task.speed:
        parts.append(f"{task.speed:.3g}/s")
    left = task.fields.get("left_s")
    if left is None and task.time_remaining is not None:
        left = task.time_remaining
    if left is not None:
        parts.append(format_left(left))
    parts += [str(v) for k, v in task.fields.items() if isinstance(v, str) and v and k != "left_s"]
    return ", ".join(parts)


def progress(*extra: ProgressColumn, every: float = 30.0) -> Progress:
    """A progress bar on stderr, so that stdout stays clean for ``--json``; plain lines every
    ``every`` seconds where stderr is not a terminal (``PlainProgress``)."""
    if not err.is_terminal:
        return PlainProgress(
            TextColumn("[bold]{task.description}"), MofNCompleteColumn(), *extra, console=err, every=every
        )
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        *extra,
        TimeElapsedColumn(),
        console=err,
        transient=False,
    )
