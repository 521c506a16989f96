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


def progress(*extra: ProgressColumn) -> Progress:
    """A progress bar on stderr, so that stdout stays clean for ``--json``."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        *extra,
        TimeElapsedColumn(),
        console=err,
        transient=False,
    )
