"""Recorded episodes played back through the collection loop, as a robot cell.

Episode ``k`` of a replay is the ``k``-th recording. The camera returns the recorded frames in
order; the arm and the vacuum sensor answer with what the recording says happened. So the
loop, a policy and everything downstream run on real data without a robot.

What the replay can answer is only the recorded pick:

- ``ReplayPolicy`` chooses exactly what the recording chose, so a replay reproduces its episodes
  attempt for attempt (frame, action, vacuum reading and, for simulated recordings, the ground
  truth): a check of the loop on recorded data, and a way to re-stamp or re-header recordings.
- Any other policy is answered only where it chose a pixel within ``tolerance_px`` of the
  recorded one (default 0: the same pixel): the attempt is written with the policy's pixel,
  choice and scores, the recorded point (where the cup went down) and the recorded outcome.
  Farther picks are *unanswered*: nobody knows how they would have gone, so nothing is
  written, the replay moves on to the next recorded frame, and ``CollectResult.unanswered``
  counts them. A larger tolerance assumes that nearby picks share their outcome.
"""

from __future__ import annotations

import hashlib
import math
import os
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import TracebackType

import numpy as np

from sim_collect.collector import CollectResult, LoopConfig, ProgressCallback, collect_cell
from sim_collect.policies import Policy, make_policy
from sim_collect.robot import EpisodeInfo, PickReport, PickTarget, RobotError
from suction_data.episode.reader import EpisodeReader
from suction_data.episode.records import Attempt, Frame, PickAction, SimGroundTruth, VacuumReading
from suction_data.episode.summary import attempt_count
from suction_data.errors import ConfigError, TruncatedEpisodeWarning
from suction_data.geometry import PixelBox


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


class ReplayCell:
    """Recorded episodes as a cell (see the module docstring). Use it as a context manager: it
    holds the episode being replayed open."""

    repeatable = True

    def __init__(self, episodes: Sequence[str | os.PathLike[str]], *, tolerance_px: float = 0.0) -> None:
        self.paths = [Path(p) for p in episodes]
        if not self.paths:
            raise RobotError("nothing to replay: give at least one episode file")
        if not (math.isfinite(tolerance_px) and tolerance_px >= 0):
            raise ConfigError(f"tolerance_px must be a finite number >= 0, got {tolerance_px}")
        self.tolerance_px = float(tolerance_px)
        # Every header is read now, so that a file that is not an episode fails before anything
        # is written.
        self.metas = []
        for path in self.paths:
            with EpisodeReader(path) as reader:
                self.metas.append(reader.meta)
        with warnings.catch_warnings():
            # A cut-short recording is counted here and warned about once, when it is replayed.
            warnings.simplefilter("ignore", TruncatedEpisodeWarning)
            self.counts = [attempt_count(p) for p in self.paths]
        empty = [p.name for p, n in zip(self.paths, self.counts, strict=True) if n == 0]
        if empty:
            # Replayed, it would be an episode of no attempts that a dataset build skips anyway.
            raise RobotError(
                f"nothing to replay in {', '.join(empty)}: no complete attempt is recorded there"
            )
        self.hashes = [_sha256(p) for p in self.paths]
        self.camera = self.arm = self.vacuum = self
        self.truth: ReplayCell | None = None
        self.current: Attempt | None = None
        self._reader: EpisodeReader | None = None
        self._attempts: Iterator[Attempt] = iter(())
        self._upcoming: Attempt | None = None

    def __enter__(self) -> ReplayCell:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None
        self._attempts, self._upcoming, self.current = iter(()), None, None

    # -- the cell ---------------------------------------------------------------------------------

    def begin_episode(self, index: int, rng: np.random.Generator) -> EpisodeInfo | None:
        self.close()
        if not 0 <= index < len(self.paths):
            return None
        path, meta = self.paths[index], self.metas[index]
        self._reader = EpisodeReader(path)
        self._attempts = iter(self._reader)
        self._upcoming = next(self._attempts, None)
        self.truth = self if meta.source == "sim" else None
        extra = {**meta.extra, "replay_of": path.name, "replay_of_sha256": self.hashes[index],
                 "replay_tolerance_px": repr(self.tolerance_px)}  # fmt: skip
        return EpisodeInfo(
            source=meta.source, robot=meta.robot, camera=meta.camera, object_set=meta.object_set,
            cup=meta.cup, bin_roi=meta.bin_roi, lab=meta.lab, operator=meta.operator, seed=meta.seed,
            extra=extra, max_attempts=self.counts[index],
        )  # fmt: skip

    def bin_empty(self) -> bool:
        return self._upcoming is None

    def now_ns(self) -> int:
        return self._recorded().action.stamp_ns

    def capture(self) -> Frame:
        if self._upcoming is None:
            raise RobotError("replay: the recording has no frame left")
        self.current, self._upcoming = self._upcoming, next(self._attempts, None)
        return self.current.frame

    def pick(self, target: PickTarget) -> PickReport | None:
        recorded = self._recorded().action
        du, dv = target.pixel[0] - recorded.pixel[0], target.pixel[1] - recorded.pixel[1]
        if math.hypot(du, dv) > self.tolerance_px:
            return None
        return PickReport(recorded.point)

    def place(self, held: bool) -> None:
        """Nothing to do: the recording went on by itself."""

    def read(self) -> VacuumReading:
        return self._recorded().vacuum

    def observe(self, action: PickAction, reading: VacuumReading) -> SimGroundTruth:
        truth = self._recorded().sim
        assert truth is not None, "a simulated recording carries ground truth in every attempt"
        return truth

    def _recorded(self) -> Attempt:
        if self.current is None:
            raise RobotError("replay: capture a frame first")
        return self.current


class ReplayPolicy:
    """Chooses what the recording chose, so that the replay reproduces it attempt for attempt."""

    name = "replay"

    def __init__(self, cell: ReplayCell) -> None:
        self.cell = cell

    def __call__(self, frame: Frame, roi: PixelBox, rng: np.random.Generator) -> PickAction | None:
        current = self.cell.current
        if current is None or current.frame is not frame:
            raise RobotError("the replay policy chooses only for frames of its own replay cell")
        return current.action


def replay(
    episodes: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    policy: Policy | str = "replay",
    tolerance_px: float = 0.0,
    seed: int = 0,
    created: str | None = None,
    resume: bool = False,
    fsync: bool = True,
    progress: ProgressCallback | None = None,
) -> CollectResult:
    """Play ``episodes`` back through the collection loop into ``out``, one episode per recording.

    ``policy`` is ``"replay"`` (reproduce the recordings), another registered policy's name, or a
    policy; ``seed`` seeds its choices. Picks farther than ``tolerance_px`` from the recorded
    one are counted in ``unanswered`` and not written."""
    with ReplayCell(episodes, tolerance_px=tolerance_px) as cell:
        if isinstance(policy, str):
            chosen: Policy = ReplayPolicy(cell) if policy == "replay" else make_policy(policy)
        else:
            chosen = policy
        # The loop counts an episode without attempts as one pick, so that one cannot loop forever.
        picks = sum(max(n, 1) for n in cell.counts)
        config = LoopConfig(out=Path(out), picks=picks, rearrange_every=max(*cell.counts, 1), seed=seed,
                            created=created, resume=resume, fsync=fsync, budgets=tuple(cell.counts))  # fmt: skip
        identity = {
            "episodes": [{"name": p.name, "sha256": h} for p, h in zip(cell.paths, cell.hashes, strict=True)],
            "tolerance_px": cell.tolerance_px,
        }
        return collect_cell(cell, chosen, config, identity=identity, progress=progress)


__all__ = ["ReplayCell", "ReplayPolicy", "replay"]
