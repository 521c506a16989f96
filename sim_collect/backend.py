"""Where the simulation stages run: here, or as Ray tasks on a cluster (``ray_backend``).

A stage's results never depend on where it ran: a collection's episodes, an evaluation's rows, a
benchmark's truth frames and a dataset's shards are the same bytes on either backend, so the
backend is an option of the command, not a setting of the run it makes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from suction_data.errors import ConfigError

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class Backend:
    """``kind``: "local" (this machine's processes) or "ray" (one Ray task of one CPU per job);
    ``address``: the Ray cluster's ("auto": the one this machine belongs to), or None for a Ray
    instance started for the command."""

    kind: str = "local"
    address: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in BACKENDS:
            raise ConfigError(f"backend must be one of {', '.join(BACKENDS)}, got {self.kind!r}")
        if self.address is not None and self.kind != "ray":
            raise ConfigError(f"a Ray address ({self.address}) needs the ray backend (--backend ray)")

    @property
    def remote(self) -> bool:
        return self.kind == "ray"

    def map(
        self,
        fn: Callable[..., Any],
        jobs: Sequence[tuple[Any, ...]],
        *,
        announce: Callable[[tuple[Any, ...]], None] | None = None,
    ) -> list[Any]:
        """``[fn(*job) for job in jobs]``: one after another here (``announce`` is told of each as
        it starts), side by side as Ray tasks on the ray backend. ``fn`` must be a function of an
        installed module and safe to run again (a retried task): the toolkit's stages resume."""
        if not jobs:
            return []
        if self.remote:
            from sim_collect.ray_backend import map_tasks

            return map_tasks(fn, list(jobs), self.address)
        results = []
        for job in jobs:
            if announce is not None:
                announce(job)
            results.append(fn(*job))
        return results


__all__ = ["BACKENDS", "Backend"]
