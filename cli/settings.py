"""The options several commands declare once: ``--config FILE``, ``--set``, ``--camera`` and the
simulation's ``--backend``."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    from sim_collect.backend import Backend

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
BackendOpt = Annotated[
    str,
    typer.Option(
        "--backend",
        help="Where the simulation runs: local (this machine's processes) or ray (Ray tasks; the same "
        "results; pip install 'suction-toolkit[ray]', docs/scale.md).",
    ),
]
RayAddressOpt = Annotated[
    str | None,
    typer.Option(
        "--ray-address",
        help="The Ray cluster to run on ('auto': the one this machine belongs to); default: a local instance.",
    ),
]


def backend_of(kind: str, address: str | None) -> Backend:
    """The ``--backend`` and ``--ray-address`` options as one ``Backend``."""
    from sim_collect.backend import Backend

    return Backend(kind, address)
