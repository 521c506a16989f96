"""What is in an episode, at a glance (``suction episode info``)."""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from suction_data.episode.reader import EpisodeReader


@dataclass
class EpisodeSummary:
    path: str
    format_version: str
    toolkit_version: str
    source: str
    robot: str
    camera: str
    object_set: str
    cup_diameter_mm: float
    cup_vacuum_kpa: float
    seed: int | None
    lab: str
    operator: str
    created: str
    size_bytes: int
    attempts: int
    successes: int
    duration_s: float
    complete: bool
    problem: str | None
    channels: dict[str, int] = field(default_factory=dict)
    policies: dict[str, int] = field(default_factory=dict)
    outcomes: dict[str, int] = field(default_factory=dict)

    @property
    def success_rate(self) -> float | None:
        return self.successes / self.attempts if self.attempts else None

    def to_json(self) -> dict[str, Any]:
        return {**asdict(self), "success_rate": self.success_rate}


def summarize(path: str | os.PathLike[str]) -> EpisodeSummary:
    """Read an episode once and count what it holds; a cut-short file is summarised as read."""
    counts: Counter[str] = Counter()
    outcomes: Counter[str] = Counter()
    successes = 0
    first = last = None
    with EpisodeReader(path) as reader:
        for attempt in reader:
            counts[attempt.action.policy] += 1
            successes += attempt.vacuum.held
            if attempt.sim is not None:
                outcomes[attempt.sim.outcome] += 1
            first = attempt.frame.stamp_ns if first is None else first
            last = max(attempt.vacuum.stamp_ns, attempt.frame.stamp_ns)
        meta, report = reader.meta, reader.report
        channels = dict(sorted(reader.channel_counts.items()))
    return EpisodeSummary(
        path=str(path),
        format_version=meta.format_version,
        toolkit_version=meta.toolkit_version,
        source=meta.source,
        robot=meta.robot,
        camera=meta.camera,
        object_set=meta.object_set,
        cup_diameter_mm=meta.cup.diameter_mm,
        cup_vacuum_kpa=meta.cup.vacuum_kpa,
        seed=meta.seed,
        lab=meta.lab,
        operator=meta.operator,
        created=meta.created,
        size_bytes=Path(path).stat().st_size,
        attempts=report.attempts,
        successes=successes,
        duration_s=0.0 if first is None or last is None else (last - first) / 1e9,
        complete=report.complete,
        problem=report.problem,
        channels=channels,
        policies=dict(counts.most_common()),
        outcomes=dict(outcomes.most_common()),
    )
