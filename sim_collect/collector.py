"""The collection loop: a cell makes pick attempts chosen by a policy; every attempt is recorded.

``run_episode`` is the loop (frame, policy, pick, vacuum, write) over any robot cell
(``sim_collect.robot.Cell``): the pybullet bin (``SimCell``, here), a replay of recorded episodes
(``sim_collect.replay``, in ``sim_collect.playback``), or a lab's own robot (``collect_cell``, ``docs/real-robot.md``).

One episode is one bin arrangement: the bin is (re)filled, then picked at most
``rearrange_every`` times or until it is empty. Episode ``k`` of a collection draws everything
(arrangement, policy choices, depth noise) from ``SeedSequence(seed, spawn_key=(k,))``, and
the simulation clock (not the wall clock) stamps its messages, so the same configuration gives
bit-identical files. ``created`` (default: now) is the only wall-clock input; pass it to
reproduce a collection byte for byte.

A collection is planned in waves that do not depend on the workers: the first wave is the
episodes ``0, 1, ...`` whose budgets (``rearrange_every`` each, the last one the rest) add up to
the picks; an episode may end early (an emptied bin, a policy that sees nothing), and the next wave
plans the shortfall as episodes of its own, numbered on. Within a wave worker ``w`` of ``W`` (a
simulator process, or a Ray task) plays the episodes ``w, w + W, ...``. An episode depends only on
its index, its budget and the seed, so a collection's files are the same with any number of
workers and on either backend. (Collections of format 1.0 were planned per worker, episodes
``w, w + W, ...`` until the worker's share was made; they resume as they were planned.)

``collection.json`` in the output folder records the configuration. With ``resume`` the
collector keeps every finished episode and collects again, deterministically the same, any
episode that was cut short: a kill or Ctrl-C loses at most the attempt in progress. A cell that
cannot repeat an episode (a real bin) keeps a cut episode as it is and goes on with the next.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import queue
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import cast

import numpy as np

from sim_collect import seal
from sim_collect.backend import Backend
from sim_collect.camera import DEFAULT_CAMERA, CameraPreset, RenderedFrame, camera_preset, observe
from sim_collect.catalog import Catalog, catalog_fingerprint, load_catalog
from sim_collect.cup import CupConfig, PickResult, attempt_pick
from sim_collect.errors import SimulationError
from sim_collect.policies import Policy, make_policy
from sim_collect.probe import ProbeConfig, draw_pixels, probe_pixels, probe_rng
from sim_collect.remote import Remote
from sim_collect.robot import (
    HELD,
    LOOP_KEYS,
    Cell,
    EpisodeInfo,
    PickReport,
    PickTarget,
    RobotError,
    check_cell,
    outcome_of,
)
from sim_collect.scene import BinScene, SceneConfig, connect
from suction_data._version import __version__
from suction_data.episode.reader import read_episode
from suction_data.episode.records import (
    Attempt,
    DepthImage,
    DepthUnit,
    EpisodeMeta,
    Frame,
    PickAction,
    Probes,
    SimGroundTruth,
    VacuumReading,
)
from suction_data.episode.writer import EpisodeWriter
from suction_data.errors import ConfigError, SuctionError
from suction_data.geometry import PixelBox, region_candidates

COLLECTION_FILE = "collection.json"
COLLECTION_FORMAT = "suction-collection"
COLLECTION_VERSION = "1.1"
#: How a collection's episodes are planned: "waves" (format 1.1, the same episodes with any number
#: of workers) or "strided" (format 1.0: each worker's share of the picks, its own episodes).
PLANS = ("waves", "strided")
EPISODE_PATTERN = "episode-{:05d}.mcap"
#: Beside an episode its policy ended before the planned attempts (it returned None: nothing
#: pickable, or a detector declining): a resume then counts the episode as finished.
ENDED_SUFFIX = ".ended.json"
ENDED_FORMAT = "suction-episode-ended"
#: Configuration keys that must match for ``resume`` to continue a collection.
_RESUME_KEYS = ("picks", "objects", "seed", "policy", "camera", "rearrange_every", "scene", "cup",
                "robot", "depth_unit", "probes")  # fmt: skip
#: Keys that collections made before they were compared lack in ``collection.json``: read from
#: the collection's first episode instead (None: not compared).
_UNRECORDED = ("robot", "depth_unit", "catalog_sha256")


@dataclass(frozen=True)
class CollectConfig:
    """Everything a collection depends on."""

    out: Path
    picks: int
    objects: str = "seen"
    seed: int = 0
    workers: int = 1
    policy: str = "random"
    camera: str = DEFAULT_CAMERA
    rearrange_every: int = 50
    scene: SceneConfig = field(default_factory=SceneConfig)
    cup: CupConfig = field(default_factory=CupConfig)
    #: Probes of each frame (simulation's labels at many pixels, ``sim_collect.probe``); none by default.
    probes: ProbeConfig = field(default_factory=ProbeConfig)
    #: ISO 8601 time of the collection (episode headers, and the base of message stamps).
    #: None: now. Fix it to reproduce files byte for byte.
    created: str | None = None
    resume: bool = False
    gui: bool = False
    robot: str = "pybullet-floating-cup"
    depth_unit: str = "mm"
    cache_dir: Path | None = None
    #: fsync after every attempt (under 1 ms), so an attempt survives a power cut too.
    fsync: bool = True
    #: Where the workers run: local processes, or Ray tasks (``ray_backend``); the episodes are
    #: the same either way, so a collection may be resumed on the other.
    backend: Backend = field(default_factory=Backend)
    #: A filesystem URL (``s3://bucket/probes``, ``file:///shared/probes``) that every finished
    #: file is committed to (``sim_collect.remote``); ``out`` is then this machine's staging folder.
    remote: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "out", Path(self.out))
        if self.picks < 1:
            raise ConfigError(f"picks must be at least 1, got {self.picks}")
        if not 1 <= self.workers <= 64:
            raise ConfigError(f"workers must be 1..64, got {self.workers}")
        if self.workers > self.picks:
            raise ConfigError(f"workers ({self.workers}) must not exceed picks ({self.picks})")
        if self.rearrange_every < 1:
            raise ConfigError(f"rearrange_every must be at least 1, got {self.rearrange_every}")
        if self.gui and self.workers > 1:
            raise ConfigError("the GUI shows one simulator; use workers=1 with gui")
        if self.remote is not None:
            Remote(self.remote)  # a URL, or an error now
        if self.gui and self.backend.remote:
            raise ConfigError("the GUI shows a local simulator; use backend local with gui")
        if self.depth_unit not in ("mm", "m"):
            raise ConfigError(f"depth_unit must be 'mm' or 'm', got {self.depth_unit!r}")
        if self.created is not None:
            _parse_created(self.created)
        if self.policy == "probe-oracle" and not self.probes.points:
            raise ConfigError("the probe-oracle policy picks among the frame's probes: give probe points (--probe-points N)")

    def identity(self) -> dict:
        """The JSON-able configuration that ``resume`` compares."""
        data = {k: getattr(self, k) for k in _RESUME_KEYS}
        data["scene"] = asdict(self.scene)
        data["cup"] = asdict(self.cup)
        data["probes"] = asdict(self.probes)
        if (fingerprint := catalog_fingerprint(self.objects)) is not None:
            data["catalog_sha256"] = fingerprint
        return json.loads(json.dumps(data, default=str))


def _parse_created(text: str) -> int:
    try:
        when = datetime.fromisoformat(text)
    except ValueError:
        raise ConfigError(
            f"created must be an ISO 8601 time like 2026-01-01T00:00:00+00:00, got {text!r}"
        ) from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return int(when.timestamp()) * 1_000_000_000 + when.microsecond * 1000


@dataclass(frozen=True)
class LoopConfig:
    """What the loop needs besides the cell and the policy (``collect_cell``)."""

    out: Path
    picks: int
    rearrange_every: int = 50
    seed: int = 0
    #: ISO 8601 time of the collection, in every header. None: now.
    created: str | None = None
    resume: bool = False
    fsync: bool = True
    #: Each episode's budget, where the cell's episodes are known beforehand (a replay of
    #: recordings): they are the whole plan, one wave. None: planned from the picks.
    budgets: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "out", Path(self.out))
        if self.picks < 1:
            raise ConfigError(f"picks must be at least 1, got {self.picks}")
        if self.rearrange_every < 1:
            raise ConfigError(f"rearrange_every must be at least 1, got {self.rearrange_every}")
        if self.created is not None:
            _parse_created(self.created)
        if self.budgets is not None and (not self.budgets or min(self.budgets) < 0):
            raise ConfigError(f"budgets must be one count of attempts per episode, got {self.budgets}")


@dataclass(frozen=True)
class Progress:
    """Sent after every attempt: totals over all workers."""

    picks: int
    total: int
    successes: int
    elapsed_s: float
    #: Picks the arm did not make (a replay asked for a pick it did not record).
    unanswered: int = 0

    @property
    def success_rate(self) -> float | None:
        return self.successes / self.picks if self.picks else None

    @property
    def picks_per_s(self) -> float:
        return self.picks / self.elapsed_s if self.elapsed_s > 0 else 0.0


@dataclass
class CollectResult:
    """What a collection made (counting episodes kept from before a resume)."""

    out: Path
    picks: int = 0
    successes: int = 0
    episodes: list[Path] = field(default_factory=list)
    outcomes: Counter = field(default_factory=Counter)
    elapsed_s: float = 0.0
    resumed_picks: int = 0
    #: Picks the policy chose that the arm did not make, so that were not recorded.
    unanswered: int = 0
    #: Ray tasks run again after their worker died (each resumed from its last finished episode).
    retried: int = 0

    @property
    def success_rate(self) -> float | None:
        return self.successes / self.picks if self.picks else None


ProgressCallback = Callable[[Progress], None]
Report = Callable[[str, object], None]


def episode_rng(seed: int, episode: int) -> np.random.Generator:
    """The generator of episode ``episode`` of a collection seeded ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(episode,)))


def worker_budget(picks: int, workers: int, worker: int) -> int:
    """Worker ``worker``'s share of the picks in a collection planned per worker (format 1.0)."""
    return picks // workers + (1 if worker < picks % workers else 0)


#: One planned episode: its index, its budget of attempts, and the picks planned before it.
Planned = tuple[int, int, int]


def plan_wave(picks: int, rearrange_every: int, first_episode: int, picks_before: int) -> list[Planned]:
    """The episodes of a wave that makes ``picks`` more picks: numbered from ``first_episode``,
    ``rearrange_every`` attempts each and the last one the rest."""
    full, rest = divmod(picks, rearrange_every)
    return _numbered([rearrange_every] * full + ([rest] if rest else []), first_episode, picks_before)


def _numbered(budgets: Sequence[int], first_episode: int, picks_before: int) -> list[Planned]:
    """Episodes of these budgets, numbered from ``first_episode``, with the picks planned before each."""
    before = picks_before + np.cumsum([0, *budgets[:-1]])
    return [(first_episode + i, b, int(p)) for i, (b, p) in enumerate(zip(budgets, before, strict=True))]


@dataclass(frozen=True)
class Share:
    """One worker's part of a wave: its planned episodes (a collection planned in waves), or, in one
    planned per worker (format 1.0), the worker whose strided share it is."""

    worker: int
    episodes: tuple[Planned, ...] = ()


# -- the loop, over any cell ----------------------------------------------------------------------


@dataclass(frozen=True)
class _Plan:
    out: Path
    picks: int
    rearrange_every: int
    seed: int
    created: str
    policy_name: str
    resume: bool = False
    fsync: bool = True
    workers: int = 1
    layout: str = "waves"
    budgets: tuple[int, ...] | None = None
    remote: Remote | None = None


def _episode_meta(info: EpisodeInfo, plan: _Plan, k: int, planned: int) -> EpisodeMeta:
    extra = {"episode_index": str(k), "planned_attempts": str(planned), "policy": plan.policy_name,
             "collector": "sim_collect"}  # fmt: skip
    extra.update({key: value for key, value in info.extra.items() if key not in LOOP_KEYS})
    return EpisodeMeta(
        source=info.source, robot=info.robot, camera=info.camera, object_set=info.object_set, cup=info.cup,
        bin_roi=info.bin_roi, seed=info.seed, lab=info.lab, operator=info.operator, created=plan.created,
        extra=extra,
    )  # fmt: skip


def run_episode(
    cell: Cell, policy: Policy, plan: _Plan, k: int, budget: int, path: Path, report: Report
) -> tuple[int, bool] | None:
    """Episode ``k``: the cell readies the bin, then up to ``budget`` attempts go into ``path``.
    Returns the attempts written and whether the policy ended the episode, or None (and writes
    nothing) when the cell has no episode ``k``."""
    rng = episode_rng(plan.seed, k)
    info = cell.begin_episode(k, rng)
    if info is None:
        return None
    if (cell.truth is None) == (info.source == "sim"):
        raise RobotError(
            f"episode {k}: a simulated episode needs the cell's ground truth and a real one must not "
            f"have it (source {info.source!r}, truth {'absent' if cell.truth is None else 'present'})"
        )
    planned = budget if info.max_attempts is None else min(budget, info.max_attempts)
    with EpisodeWriter(
        path, _episode_meta(info, plan, k, planned), overwrite=True, fsync=plan.fsync
    ) as writer:
        for _ in range(planned):
            if cell.bin_empty():
                break
            frame = cell.camera.capture()
            intr = frame.intrinsics
            roi = info.bin_roi or PixelBox(0, 0, intr.width, intr.height)
            probe = getattr(cell.truth, "probe", None)
            probes = None if probe is None else probe(frame, roi)
            if getattr(policy, "uses_probes", False):
                action = policy(frame, roi, rng, probes=probes)  # type: ignore[call-arg]
            else:
                action = policy(frame, roi, rng)
            if action is None:
                return writer.attempts_written, True
            u, v = action.pixel
            if not (0 <= u < intr.width and 0 <= v < intr.height):
                raise RobotError(f"policy {plan.policy_name!r} chose pixel {action.pixel} outside the image")
            decided = max(cell.now_ns(), frame.stamp_ns)
            done = cell.arm.pick(PickTarget.from_action(frame, action))
            if done is None:
                report("unanswered", action.pixel)
                continue
            reading = cell.vacuum.read()
            # The recorded point is where the cup went down, which the arm knows best.
            action = replace(action, point=done.point, stamp_ns=decided)
            truth = None if cell.truth is None else cell.truth.observe(action, reading)
            writer.write(Attempt(writer.next_index, frame, action, reading, truth, probes))
            report("attempt", outcome_of(reading, truth))
            cell.arm.place(reading.held)
        return writer.attempts_written, False


def _ended_marker(path: Path) -> Path:
    return path.with_name(path.stem + ENDED_SUFFIX)


def episode_finished(path: Path) -> int | None:
    """Attempts in a finished episode file, or None when it is missing or was cut short. Finished:
    the planned attempts, an emptied bin, or an end its policy chose (recorded beside it)."""
    if not path.exists():
        return None
    try:
        ep = read_episode(path, strict=True)
    except SuctionError:
        return None
    planned = int(ep.meta.extra.get("planned_attempts", "-1"))
    n = len(ep.attempts)
    if n == planned:
        return n
    if n and ep.attempts[-1].sim is not None and ep.attempts[-1].sim.values.get("objects_remaining") == 0:
        return n
    try:
        ended = json.loads(_ended_marker(path).read_text())
    except (OSError, ValueError):
        return None
    # A record of another format, or a newer major version, is not understood: collect again.
    understood = (
        isinstance(ended, dict)
        and ended.get("format") == ENDED_FORMAT
        and str(ended.get("version")).startswith("1.")
    )
    return n if understood and ended.get("attempts") == n else None


def _kept(path: Path, cell: Cell) -> int | None:
    """On resume: the attempts of an episode to keep, or None to collect it (again)."""
    if cell.repeatable:
        return episode_finished(path)
    if not path.exists():
        return None
    # A real bin cannot be put back as it was: a cut episode's complete attempts are kept.
    try:
        episode = read_episode(path)
    except SuctionError:
        return None
    # A file cut before its first attempt holds nothing to keep: the episode is collected again,
    # so no pick is lost. A finished file without attempts (the bin was empty, or the policy
    # ended it) is kept.
    if not episode.attempts and not episode.report.complete and not _ended_marker(path).exists():
        return None
    return len(episode.attempts)


def _play(cell: Cell, policy: Policy, plan: _Plan, k: int, budget: int, first_pick: int, report: Report) -> int | None:
    """Episode ``k`` with up to ``budget`` attempts, kept when a resumed collection finished it;
    returns its attempts, or None when the cell has no episode ``k``. Its report carries the
    episode's outcomes, so the collection adds up its episodes, not its (retried) events. With a
    remote folder, a resume fetches the episode from it when this machine lacks it, and a finished
    episode is committed to it."""
    path = plan.out / EPISODE_PATTERN.format(k)
    marker = _ended_marker(path)
    remote = plan.remote
    if remote is not None and plan.resume and not path.exists() and remote.fetch(path.name, path):
        remote.fetch(marker.name, marker)
    done = _kept(path, cell) if plan.resume else None
    if done is not None:
        if remote is not None and not remote.has(path.name):
            _commit(remote, path, marker)  # finished here, then cut before its commit
        report("kept", (path, done, dict(_outcomes(path))))
        return done
    start = getattr(policy, "start_episode", None)
    if start is not None:
        start(first_pick)
    marker.unlink(missing_ok=True)
    # Written under a temporary name and renamed when finished, so that a worker lost
    # mid-episode leaves no file that looks whole; a real bin's cut episode is kept as it
    # is (it cannot be collected again), so it is written in place.
    tmp = path.with_suffix(".mcap.partial") if path.exists() or cell.repeatable else path
    outcomes: Counter[str] = Counter()

    def tally(kind: str, data: object) -> None:
        if kind == "attempt":
            outcomes[str(data)] += 1
        report(kind, data)

    outcome = run_episode(cell, policy, plan, k, budget, tmp, tally)
    if outcome is None:
        return None
    done, ended = outcome
    if tmp != path:
        os.replace(tmp, path)
    if ended:
        body = {"format": ENDED_FORMAT, "version": "1.0", "attempts": done}
        marker.with_suffix(".tmp").write_text(json.dumps(body) + "\n")
        os.replace(marker.with_suffix(".tmp"), marker)
    if remote is not None:
        _commit(remote, path, marker)
    report("episode", (path, done, dict(outcomes)))
    return done


def _commit(remote: Remote, path: Path, marker: Path) -> None:
    # The episode first: a marker without its episode is never read, an episode without its
    # marker is at worst collected again, the same.
    remote.commit(path)
    if marker.exists():
        remote.commit(marker)


def play_share(cell: Cell, policy: Policy, plan: _Plan, share: Share, report: Report) -> None:
    """A worker's part of a wave, on ``cell``; reports "exhausted" when the cell has no more
    episodes (a replay of recorded ones)."""
    if plan.layout == "strided":
        _play_strided(cell, policy, plan, share.worker, report)
        return
    for k, budget, first_pick in share.episodes:
        if _play(cell, policy, plan, k, budget, first_pick, report) is None:
            report("exhausted", k)
            return


def _play_strided(cell: Cell, policy: Policy, plan: _Plan, worker: int, report: Report) -> None:
    """Worker ``worker``'s share of a collection planned per worker (format 1.0): episodes
    ``worker``, ``worker + workers``, ... until its share of the picks is made."""
    remaining = worker_budget(plan.picks, plan.workers, worker)
    share = remaining
    k = worker
    while remaining > 0:
        done = _play(cell, policy, plan, k, min(plan.rearrange_every, remaining), share - remaining, report)
        if done is None:
            return
        # An empty arrangement (every object bounced out, or the policy sees nothing): counted,
        # so that a broken setup cannot loop forever.
        remaining -= max(done, 1)
        k += plan.workers


def run_plan(plan: _Plan, run_wave: Callable[[list[Share], Report], None], report: Report) -> None:
    """Run a collection wave after wave (``run_wave`` plays a wave's shares side by side) until
    its picks are made or the cell runs out of episodes."""
    if plan.layout == "strided":
        run_wave([Share(w) for w in range(plan.workers)], report)
        return
    made = first = 0
    while made < plan.picks:
        if plan.budgets is not None:
            wave = _numbered(plan.budgets, 0, 0)
        else:
            wave = plan_wave(plan.picks - made, plan.rearrange_every, first, made)
        done, exhausted = _run_wave(plan, wave, run_wave, report)
        if exhausted:
            return
        # An empty arrangement (every object bounced out, or the policy sees nothing) counts as
        # one pick, so that a broken setup cannot loop forever.
        made += sum(max(done.get(plan.out / EPISODE_PATTERN.format(k), 0), 1) for k, _, _ in wave)
        first += len(wave)
        if plan.budgets is not None:
            return


def _run_wave(
    plan: _Plan, wave: list[Planned], run_wave: Callable[[list[Share], Report], None], report: Report
) -> tuple[dict[Path, int], bool]:
    """One wave's episodes dealt to the workers; returns each episode's attempts and whether the
    cell ran out of episodes."""
    done: dict[Path, int] = {}
    exhausted = False

    def track(kind: str, data: object) -> None:
        nonlocal exhausted
        if kind == "exhausted":
            exhausted = True
            return
        if kind in ("kept", "episode"):
            path, n, _ = cast(tuple[Path, int, dict], data)
            done[path] = n  # a retried Ray task reports its kept episodes again
        report(kind, data)

    run_wave([Share(w, tuple(wave[w :: plan.workers])) for w in range(min(plan.workers, len(wave)))], track)
    return done, exhausted


def run_cell(cell: Cell, policy: Policy, plan: _Plan, report: Report) -> None:
    """A whole collection on one cell, in this process."""

    def wave(shares: list[Share], track: Report) -> None:
        for share in shares:
            play_share(cell, policy, plan, share, track)

    run_plan(plan, wave, report)


# -- the simulator as a cell ------------------------------------------------------------------------


def _region_object_pixels(roi: PixelBox, clean: RenderedFrame, objects: list[int], index: int) -> float:
    """Pixels of the region (as the detector draws regions) that show an object, not the bin, in
    the frame the policy saw (``objects``: the bodies in the bin then, the picked one included)."""
    regions = region_candidates(roi)
    if not 0 <= index < len(regions):
        return 0.0
    r = regions[index]
    ids = clean.body_ids[r.v0 : r.v1, r.u0 : r.u1]
    return float(np.isin(ids, objects).sum())


class SimCell:
    """The pybullet bin as a robot cell: the overhead camera, the floating cup, the seal model's
    vacuum sensor and the simulator's ground truth.

    One scene plays every part and they share its state (the render, the last pick), so this
    one object is the camera, the arm, the vacuum sensor and the truth. Its clock is the
    simulation's, plus the moves the simulation skips (``CupConfig.approach_s``) and ``base_ns``.
    """

    repeatable = True

    def __init__(self, scene: BinScene, config: CollectConfig, *, base_ns: int) -> None:
        self.scene = scene
        self.config = config
        self.camera = self.arm = self.vacuum = self.truth = self
        self._base_ns = base_ns
        self._unit = DepthUnit(config.depth_unit)
        self._motion_ns = round(config.cup.approach_s * 1e9)
        self._extra_ns = 0
        self._rng: np.random.Generator | None = None
        self._probe_rng: np.random.Generator | None = None
        # A failed seal leaves the scene as it was: the next frame reuses the render.
        self._render: RenderedFrame | None = None
        self._seen: RenderedFrame | None = None
        self._seen_objects: list[int] = []
        self._target: PickTarget | None = None
        self._result: PickResult | None = None

    def _clock(self) -> int:
        return self._base_ns + self.scene.sim_time_ns + self._extra_ns

    def begin_episode(self, index: int, rng: np.random.Generator) -> EpisodeInfo:
        import pybullet as p

        scene, cfg = self.scene, self.config
        scene.arrange(rng)
        # The camera's depth noise draws from the episode's generator, between the policy's draws.
        self._rng, self._extra_ns, self._render = rng, 0, None
        self._probe_rng = probe_rng(cfg.seed, index)
        noise = scene.camera.depth_noise
        return EpisodeInfo(
            source="sim", robot=cfg.robot, camera=scene.camera.name, object_set=scene.catalog.name,
            cup=cfg.cup.record(), bin_roi=scene.roi, seed=cfg.seed,
            extra={
                "objects_placed": str(len(scene.objects)), "simulator": f"pybullet {p.getAPIVersion()}",
                "seal_params": json.dumps(asdict(cfg.cup.seal), sort_keys=True),
                "depth_noise": "off" if noise is None else json.dumps(asdict(noise)),
                "attribution": scene.catalog.attribution,
            },
        )  # fmt: skip

    def bin_empty(self) -> bool:
        return not self.scene.objects

    def now_ns(self) -> int:
        # A decision takes no simulated time; one nanosecond after the frame keeps the action
        # after the frame it was made on.
        return self._clock() + 1

    def capture(self) -> Frame:
        if self._render is None:
            self._render = self.scene.render()
        self._seen = self._render
        # Counted now: a held pick takes its object out of the scene before ``observe``.
        self._seen_objects = list(self.scene.objects)
        assert self._rng is not None, "begin_episode first"
        preset = self.scene.camera
        depth = observe(self._render, preset, self._rng)
        return Frame(self._render.rgb, DepthImage.from_metres(depth, self._unit), preset.intrinsics,
                     self.scene.camera_pose, self._clock())  # fmt: skip

    def probe(self, frame: Frame, roi: PixelBox) -> Probes | None:
        """The configured probes of the frame just captured (None when the collection has none)."""
        cfg = self.config.probes
        if not cfg.points:
            return None
        assert self._probe_rng is not None, "begin_episode first"
        pixels = draw_pixels(frame, roi, cfg.points, cfg.on_objects, self._probe_rng)
        return probe_pixels(self.scene, self.config.cup, frame, pixels)

    def pick(self, target: PickTarget) -> PickReport:
        self._extra_ns += self._motion_ns
        self._target = target
        self._result = attempt_pick(self.scene, target.world_point[:2], self.config.cup)
        if self._result.outcome in (seal.HELD, seal.DROPPED):
            self._render = None  # the scene moved
        return PickReport(target.point)

    def place(self, held: bool) -> None:
        """Nothing to do: ``attempt_pick`` took a held object out of the scene."""

    def read(self) -> VacuumReading:
        assert self._result is not None, "pick first"
        return VacuumReading(self._result.held, self._result.pressure_kpa, stamp_ns=self._clock())

    def observe(self, action: PickAction, reading: VacuumReading) -> SimGroundTruth:
        r, target, scene = self._result, self._target, self.scene
        assert r is not None and target is not None and self._seen is not None, "pick first"
        values = dict(r.values)
        x, y, z = target.world_point
        values.update(pick_x_m=x, pick_y_m=y, pick_z_m=z, objects_remaining=float(len(scene.objects)))
        if action.region_index is not None:
            # Ground truth for the region's omission rate: object pixels in the chosen region.
            values["region_object_pixels"] = _region_object_pixels(
                scene.roi, self._seen, self._seen_objects, action.region_index
            )
        return SimGroundTruth(r.outcome, r.object_index, r.object_name, values, self._clock())


@dataclass(frozen=True)
class _SimSetup:
    """What a simulator worker process needs to build its cell."""

    config: CollectConfig
    catalog: Catalog
    camera: CameraPreset
    base_ns: int


@contextmanager
def _sim_cell(setup: _SimSetup) -> Iterator[SimCell]:
    """A simulator of its own and the bin in it, closed when done."""
    import pybullet as p

    client = connect(setup.config.gui)
    scene = None
    try:
        scene = BinScene(client, setup.config.scene, setup.catalog, setup.camera)
        yield SimCell(scene, setup.config, base_ns=setup.base_ns)
    finally:
        if scene is not None:
            scene.close()
        p.disconnect(physicsClientId=client)


def _sim_worker(setup: _SimSetup, plan: _Plan, policy: Policy, share: Share, report: Report) -> None:
    with _sim_cell(setup) as cell:
        play_share(cell, policy, plan, share, report)


def _in_process(setup: _SimSetup, plan: _Plan, policy: Policy, report: Report) -> None:
    """One worker: every wave in this process, on one simulator."""
    with _sim_cell(setup) as cell:
        run_cell(cell, policy, plan, report)


def _worker_process(setup: _SimSetup, plan: _Plan, policy: Policy, share: Share, events: mp.Queue) -> None:
    w = share.worker
    try:
        _sim_worker(setup, plan, policy, share, lambda kind, data: events.put((w, kind, data)))
        events.put((w, "done", None))
    except KeyboardInterrupt:
        events.put((w, "interrupted", None))
    except SuctionError as exc:
        events.put((w, "error", str(exc)))
    except BaseException:
        events.put((w, "crash", traceback.format_exc()))


# -- the collection -----------------------------------------------------------------------------


def _recorded_in_episodes(out: Path) -> dict:
    """The robot name and depth unit of a collection's first readable episode with an attempt
    (for a ``collection.json`` from before they were compared); empty if none."""
    for path in sorted(out.glob("episode-*.mcap")):
        try:
            episode = read_episode(path)
        except SuctionError:
            continue
        if episode.attempts:
            return {"robot": episode.meta.robot, "depth_unit": episode.attempts[0].frame.depth.unit.value}
    return {}


def plan_of(manifest: dict) -> str:
    """How a collection's episodes are planned (``PLANS``): format 1.0 planned them per worker."""
    return str(manifest.get("plan", "strided" if manifest.get("format_version") == "1.0" else "waves"))


def _prepare_out(
    out: Path, identity: dict, *, resume: bool, created: str | None, workers: int = 1, remote: Remote | None = None
) -> dict:
    """Check the output folder and write (or, resuming, check) ``collection.json``. A collection
    planned per worker (format 1.0) resumes only with the workers it was made with. With a
    ``remote`` folder, ``out`` is the staging folder: the remote one's manifest is fetched into it
    to resume, and a new manifest is committed to it."""
    if remote is not None:
        _prepare_remote(out, remote, resume=resume)
        manifest = _prepare_out(out, identity, resume=resume, created=created, workers=workers)
        if not remote.has(COLLECTION_FILE):
            remote.commit(out / COLLECTION_FILE)
        return manifest
    manifest_path = out / COLLECTION_FILE
    if resume and not manifest_path.exists() and not (out.is_dir() and any(out.glob("*.mcap"))):
        resume = False  # stopped before it wrote anything: resuming it is starting it
    if resume:
        if not manifest_path.exists():
            raise ConfigError(f"cannot resume: {out} holds no {COLLECTION_FILE}; nothing to resume")
        try:
            manifest = json.loads(manifest_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(f"cannot resume: cannot read {manifest_path}: {exc}") from None
        stored = manifest.get("config", {})
        if any(key not in stored for key in _UNRECORDED):
            stored = {**_recorded_in_episodes(out), **stored}
        stored.setdefault("probes", asdict(ProbeConfig()))  # collected before probes existed: none
        stored_seal = stored.get("cup", {}).get("seal")
        if isinstance(stored_seal, dict) and "surface" not in stored_seal:
            # Collected before the option: the lip's rays hit the collision shapes then.
            stored = {**stored, "cup": {**stored["cup"], "seal": {**stored_seal, "surface": "collision"}}}
        was, now = (c.get("cup", {}).get("seal", {}).get("surface") for c in (stored, identity))
        if was is not None and was != now:
            raise ConfigError(
                f"cannot resume: in {out} the lip was probed on the {was} surface (SealParams.surface), "
                f"not the {now} one, and the two seal models' outcomes must not mix; continue it with "
                f"that surface (suction collect --seal-surface {was}), or write to another folder"
            )
        version = str(manifest.get("format_version", "1.0"))
        if version.split(".")[0] != COLLECTION_VERSION.split(".")[0]:
            raise ConfigError(f"cannot resume: {manifest_path} is collection format {version}, which this toolkit "
                              f"(format {COLLECTION_VERSION}) cannot continue; upgrade the toolkit")  # fmt: skip
        if plan_of(manifest) not in PLANS:
            raise ConfigError(f"cannot resume: {manifest_path} plans its episodes as {plan_of(manifest)!r}, "
                              f"which this toolkit does not know (one of {', '.join(PLANS)})")  # fmt: skip
        if plan_of(manifest) == "strided" and stored.get("workers", 1) != workers:
            raise ConfigError(
                f"cannot resume: {out} was collected by toolkit {manifest.get('toolkit_version', '?')} with "
                f"{stored.get('workers', 1)} workers, whose episodes depended on them; rerun with "
                f"--workers {stored.get('workers', 1)} (or collect to another folder)"
            )
        for key, now in identity.items():
            if key not in stored and key in _UNRECORDED:
                continue
            if key == "catalog_sha256" and stored.get(key) != now:
                raise ConfigError(
                    f"cannot resume: the files of the object catalog {identity.get('objects')} changed "
                    f"since {out} was collected; restore them, or write to another folder"
                )
            if stored.get(key) != now:
                raise ConfigError(
                    # No option named: collect, replay and evaluate all come here, and only the
                    # first two have a resume switch.
                    f"cannot resume: {out} was collected with {key}={json.dumps(stored.get(key))}, "
                    f"not {json.dumps(now)}; rerun with the options it was made with, or write to another folder"
                )
        return manifest
    if out.exists() and (manifest_path.exists() or any(out.glob("*.mcap"))):
        raise ConfigError(
            f"{out} already holds a collection; pass --resume to continue it, or choose another --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    manifest = {
        "format": COLLECTION_FORMAT, "format_version": COLLECTION_VERSION, "toolkit_version": __version__,
        "plan": "waves", "created": created or datetime.now(UTC).isoformat(timespec="seconds"), "config": identity,
    }  # fmt: skip
    tmp = manifest_path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, manifest_path)
    return manifest


def _prepare_remote(out: Path, remote: Remote, *, resume: bool) -> None:
    """Ready the staging folder ``out`` of a collection at ``remote``: refuse to start a new one
    over another's files; to resume, fetch the remote folder's manifest."""
    names = remote.names()
    held = COLLECTION_FILE in names or any(n.endswith(".mcap") for n in names)
    staged = out.is_dir() and (any(out.glob("*.mcap")) or (out / COLLECTION_FILE).exists())
    if not resume:
        if held:
            raise ConfigError(f"{remote.url} already holds a collection; pass --resume to continue it, or choose another --out")
        if staged:
            raise ConfigError(f"the staging folder {out} holds another collection's files; empty it, or pass another --stage-dir")
    elif COLLECTION_FILE in names:
        remote.fetch(COLLECTION_FILE, out / COLLECTION_FILE)


def _gather(plan: _Plan, progress: ProgressCallback | None, run: Callable[[Report], None]) -> CollectResult:
    """Run a collection (``run`` gets the event sink) and add up what it made: its episodes, each
    counted once as it was first reported (a retried Ray task reports its own episodes again, as
    kept, and the cut one's attempts twice, which only the progress shows)."""
    result = CollectResult(plan.out)
    episodes: dict[Path, tuple[int, dict[str, int], bool]] = {}
    live = Counter[str]()
    start = time.perf_counter()

    def handle(kind: str, data: object) -> None:
        if kind == "attempt":
            live["picks"] += 1
            live["successes"] += int(data == HELD)
        elif kind == "unanswered":
            result.unanswered += 1
        elif kind in ("kept", "episode"):
            path, n, outcomes = cast(tuple[Path, int, dict[str, int]], data)
            if kind == "kept" and path not in episodes:
                live["picks"] += n
                live["successes"] += outcomes.get(HELD, 0)
            episodes.setdefault(path, (n, outcomes, kind == "kept"))
        if progress is not None and kind in ("attempt", "kept", "unanswered"):
            progress(Progress(live["picks"], plan.picks, live["successes"], time.perf_counter() - start,
                              result.unanswered))  # fmt: skip

    run(handle)
    result.elapsed_s = time.perf_counter() - start
    for path in sorted(episodes):
        n, outcomes, kept = episodes[path]
        result.episodes.append(path)
        result.picks += n
        result.resumed_picks += n if kept else 0
        result.successes += outcomes.get(HELD, 0)
        result.outcomes.update(outcomes)
    return result


def collect(
    config: CollectConfig, *, policy: Policy | None = None, progress: ProgressCallback | None = None
) -> CollectResult:
    """Run a collection in the simulator; returns what was made. Bad options, catalogs or cameras
    fail before any simulation starts. ``policy`` replaces the named one (with several workers it
    must be picklable, as it is sent to each worker process)."""
    camera = camera_preset(config.camera)
    BinScene(-1, config.scene, _placeholder_catalog(), camera)  # checks the camera sees the bin
    chosen = policy if policy is not None else make_policy(config.policy)
    catalog = load_catalog(config.objects, cache_dir=config.cache_dir)
    remote = Remote(config.remote) if config.remote is not None else None
    manifest = _prepare_out(config.out, config.identity(), resume=config.resume, created=config.created,
                            workers=config.workers, remote=remote)  # fmt: skip
    created = config.created if config.created and not config.resume else manifest["created"]
    plan = _Plan(config.out, config.picks, config.rearrange_every, config.seed, created,
                 getattr(chosen, "name", config.policy), config.resume, config.fsync, config.workers,
                 plan_of(manifest), remote=remote)  # fmt: skip
    setup = _SimSetup(config, catalog, camera, _parse_created(created))
    if config.backend.remote:
        return _collect_on_ray(config, setup, plan, chosen, progress)
    if config.workers == 1:
        return _gather(plan, progress, lambda handle: _in_process(setup, plan, chosen, handle))
    return _gather(plan, progress, lambda handle: run_plan(
        plan, lambda shares, track: _run_workers(setup, plan, chosen, shares, track), handle))


def _collect_on_ray(
    config: CollectConfig, setup: _SimSetup, plan: _Plan, policy: Policy, progress: ProgressCallback | None
) -> CollectResult:
    from sim_collect.ray_backend import run_tasks

    retried = 0

    def wave(shares: list[Share], track: Report) -> None:
        nonlocal retried
        retried += run_tasks(setup, plan, policy, shares, track, config.backend.address)

    def run(handle: Report) -> None:
        run_plan(plan, wave, handle)

    result = _gather(plan, progress, run)
    result.retried = retried
    return result


def policy_name(policy: Policy) -> str:
    """The name a policy goes by in headers: its ``name``, else its function or class name."""
    return str(getattr(policy, "name", None) or getattr(policy, "__name__", None) or type(policy).__name__)


def collect_cell(
    cell: Cell,
    policy: Policy,
    config: LoopConfig,
    *,
    identity: dict | None = None,
    progress: ProgressCallback | None = None,
) -> CollectResult:
    """Run a collection on any robot cell in this process; returns what was made.

    ``identity`` adds JSON-able keys to what ``resume`` compares (``picks``, ``seed``,
    ``rearrange_every`` and the policy's name always are)."""
    check_cell(cell)
    name = policy_name(policy)
    ident = {"picks": config.picks, "seed": config.seed, "rearrange_every": config.rearrange_every,
             "policy": name, **(identity or {})}  # fmt: skip
    ident = json.loads(json.dumps(ident, default=str))
    manifest = _prepare_out(config.out, ident, resume=config.resume, created=config.created)
    created = config.created if config.created and not config.resume else manifest["created"]
    plan = _Plan(config.out, config.picks, config.rearrange_every, config.seed, created, name,
                 config.resume, config.fsync, layout=plan_of(manifest), budgets=config.budgets)  # fmt: skip
    return _gather(plan, progress, lambda handle: run_cell(cell, policy, plan, handle))


def _run_workers(setup: _SimSetup, plan: _Plan, policy: Policy, shares: list[Share], handle: Report) -> None:
    """A wave's shares in worker processes side by side."""
    spawn = mp.get_context("spawn")
    events: mp.Queue = spawn.Queue()
    procs = [spawn.Process(target=_worker_process, args=(setup, plan, policy, share, events), daemon=True)
             for share in shares]  # fmt: skip
    for proc in procs:
        proc.start()
    running = set(range(len(procs)))
    # Workers seen dead with exit code 0 but no "done": one more empty poll lets a message still
    # in the queue arrive; after that the worker left without finishing (os._exit in a policy).
    silent: set[int] = set()
    finished = interrupted = False
    try:
        while running:
            try:
                worker, kind, data = events.get(timeout=1.0)
            except queue.Empty:
                for w in sorted(running):
                    if procs[w].is_alive() or procs[w].exitcode is None:
                        continue
                    if procs[w].exitcode != 0:
                        raise SimulationError(
                            f"collector worker {w} died (exit code {procs[w].exitcode})"
                        ) from None
                    if w in silent:
                        raise SimulationError(
                            f"collector worker {w} exited without finishing its episodes (exit code 0); "
                            "does the policy exit the process?"
                        ) from None
                    silent.add(w)
                continue
            if kind in ("done", "interrupted"):
                running.discard(worker)
                if kind == "interrupted":
                    raise KeyboardInterrupt
            elif kind == "error":
                raise SuctionError(f"worker {worker}: {data}")
            elif kind == "crash":
                raise SimulationError(f"worker {worker} crashed:\n{data}")
            else:
                handle(kind, data)
        finished = True
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        for proc in procs:
            if interrupted:
                proc.join(timeout=5)  # Ctrl-C reached the workers too: let each close its file
            # After a failure the other workers' episodes are not wanted: stop them at once rather
            # than let them collect on (the episode each cuts is collected again on resume).
            if not finished and proc.is_alive():
                proc.terminate()
            proc.join(timeout=10)
            if proc.is_alive():
                proc.kill()
                proc.join()


def _outcomes(path: Path) -> Counter:
    return Counter(outcome_of(a.vacuum, a.sim) for a in read_episode(path).attempts)


def _placeholder_catalog() -> Catalog:
    from sim_collect.catalog import primitives_catalog

    return primitives_catalog()


__all__ = [
    "PLANS",
    "CollectConfig",
    "CollectResult",
    "LoopConfig",
    "Progress",
    "Share",
    "SimCell",
    "collect",
    "collect_cell",
    "episode_finished",
    "episode_rng",
    "plan_of",
    "plan_wave",
    "play_share",
    "policy_name",
    "run_cell",
    "run_episode",
    "run_plan",
    "worker_budget",
]
