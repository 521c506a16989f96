"""What is in an episode, at a glance (``suction episode info``)."""

from __future__ import annotations

import hashlib
import os
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from suction_data.episode.reader import EpisodeReader
from suction_data.episode.records import Attempt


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
    #: Probed pixels over all frames (simulation's labels without a pick), and those that passed.
    probes: int = 0
    probes_passed: int = 0

    @property
    def success_rate(self) -> float | None:
        return self.successes / self.attempts if self.attempts else None

    def to_json(self) -> dict[str, Any]:
        return {**asdict(self), "success_rate": self.success_rate}


def attempt_count(path: str | os.PathLike[str]) -> int:
    """Complete attempts in an episode without decoding its images: from the MCAP summary's
    message count on the vacuum channel (one per attempt) when the file was closed properly,
    else by reading it."""
    from mcap.reader import make_reader

    from suction_data.episode.format import TOPIC_VACUUM

    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        if summary is not None and summary.statistics is not None:
            ids = [c.id for c in summary.channels.values() if c.topic == TOPIC_VACUUM]
            if ids:
                return int(summary.statistics.channel_message_counts.get(ids[0], 0))
    except Exception:  # a cut or damaged file has no usable summary: read it instead
        pass
    with EpisodeReader(path) as reader:
        return sum(1 for _ in reader)


def frame_digest(attempt: Attempt) -> bytes:
    """The sha256 of an attempt's frame as seen: its colour image and its depth."""
    h = hashlib.sha256(np.ascontiguousarray(attempt.frame.rgb).tobytes())
    h.update(np.ascontiguousarray(attempt.frame.depth.data).tobytes())
    return h.digest()


def distinct_frames(path: str | os.PathLike[str]) -> int:
    """The attempts of an episode whose frame is not a byte-for-byte repeat of the frame before
    it (the FRE frames ``BuildConfig.fre_skip_repeats`` keeps); decodes every frame."""
    n, previous = 0, None
    with EpisodeReader(path) as reader:
        for attempt in reader:
            digest = frame_digest(attempt)
            n += digest != previous
            previous = digest
    return n


def summarize(path: str | os.PathLike[str]) -> EpisodeSummary:
    """Read an episode once and count what it holds; a cut-short file is summarised as read."""
    counts: Counter[str] = Counter()
    outcomes: Counter[str] = Counter()
    successes = probes = passed = 0
    first = last = None
    with EpisodeReader(path) as reader:
        for attempt in reader:
            counts[attempt.action.policy] += 1
            if attempt.probes is not None:
                probes += len(attempt.probes)
                passed += int(attempt.probes.passed.sum())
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
        probes=probes,
        probes_passed=passed,
    )
