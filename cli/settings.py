"""The options every settings-driven command declares once: ``--config FILE`` and ``--set``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

ConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "--config",
        help="A TOML file of settings, one table per concern (a run's learn.toml works); --set applies over it.",
        exists=True,
        dir_okay=False,
    ),
]
SetOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="Override one setting: section.key=value (repeatable; 'none' turns an optional rule off). "
        "docs/config.md lists every key.",
    ),
]
CameraOpt = Annotated[
    str | None,
    typer.Option(
        "--camera",
        help="Camera preset of the scenes (collect.camera): d435-overhead (perfect depth, the default) or "
        "d435-overhead-noisy (D435-like depth noise and edge holes).",
    ),
]
