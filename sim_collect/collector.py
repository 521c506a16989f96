"""The collection loop: arrange a bin, let a policy pick, record every attempt as an episode.

One episode is one bin arrangement: the bin is (re)filled, then picked at most
``rearrange_every`` times or until it is empty. Episode ``k`` of a collection draws everything
(arrangement, policy choices, depth noise) from ``SeedSequence(seed, spawn_key=(k,))``, and
the simulation clock (not the wall clock) stamps its messages, so the same configuration gives
bit-identical files. ``created`` (default: now) is the only wall-clock input; pass it to
reproduce a collection byte for byte.

Workers run separate simulator processes. Worker ``w`` of ``W`` collects episodes
``w, w + W, w + 2W, ...`` until it has made its share of the picks, so a collection depends on
the seed *and* the number of workers.

``collection.json`` in the output folder records the configuration. With ``resume`` the
collector keeps every finished episode and collects again, deterministically the same, any
episode that was cut short: a kill or Ctrl-C loses at most the attempt in progress.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import queue
import time
import traceback
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from sim_collect import seal
from sim_collect.camera import CameraPreset, RenderedFrame, camera_preset, observe
from sim_collect.catalog import Catalog, load_catalog
from sim_collect.cup import CupConfig, attempt_pick
from sim_collect.errors import SimulationError
from sim_collect.policies import Policy, make_policy
from sim_collect.scene import BinScene, SceneConfig, connect
from suction_data._version import __version__
from suction_data.episode.reader import read_episode
from suction_data.episode.records import (
    Attempt,
    DepthImage,
    DepthUnit,
    EpisodeMeta,
    Frame,
    SimGroundTruth,
    VacuumReading,
)
from suction_data.episode.writer import EpisodeWriter
from suction_data.errors import ConfigError, SuctionError
from suction_data.geometry import region_candidates
from suction_data.surface import pick_point

COLLECTION_FILE = "collection.json"
COLLECTION_FORMAT = "suction-collection"
COLLECTION_VERSION = "1.0"
EPISODE_PATTERN = "episode-{:05d}.mcap"
#: Configuration keys that must match for ``resume`` to continue a collection.
_RESUME_KEYS = ("picks", "objects", "seed", "workers", "policy", "camera", "rearrange_every", "scene", "cup")


@dataclass(frozen=True)
class CollectConfig:
    """Everything a collection depends on."""

    out: Path
    picks: int
    objects: str = "seen"
    seed: int = 0
    workers: int = 1
    policy: str = "random"
    camera: str = "d435-overhead"
    rearrange_every: int = 50
    scene: SceneConfig = field(default_factory=SceneConfig)
    cup: CupConfig = field(default_factory=CupConfig)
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
        if self.depth_unit not in ("mm", "m"):
            raise ConfigError(f"depth_unit must be 'mm' or 'm', got {self.depth_unit!r}")
        if self.created is not None:
            _parse_created(self.created)

    def identity(self) -> dict:
        """The JSON-able configuration that ``resume`` compares."""
        data = {k: getattr(self, k) for k in _RESUME_KEYS}
        data["scene"] = asdict(self.scene)
        data["cup"] = asdict(self.cup)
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
class Progress:
    """Sent after every attempt: totals over all workers."""

    picks: int
    total: int
    successes: int
    elapsed_s: float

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

    @property
    def success_rate(self) -> float | None:
        return self.successes / self.picks if self.picks else None


ProgressCallback = Callable[[Progress], None]


def episode_rng(seed: int, episode: int) -> np.random.Generator:
    """The generator of episode ``episode`` of a collection seeded ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(episode,)))


def worker_budget(picks: int, workers: int, worker: int) -> int:
    """Worker ``worker``'s share of the picks."""
    return picks // workers + (1 if worker < picks % workers else 0)


# -- one episode ------------------------------------------------------------------------------


@dataclass
class _Context:
    config: CollectConfig
    catalog: Catalog
    camera: CameraPreset
    created: str
    base_ns: int
    policy: Policy
    policy_name: str


def _episode_meta(ctx: _Context, scene: BinScene, k: int, budget: int) -> EpisodeMeta:
    import pybullet as p

    cfg = ctx.config
    return EpisodeMeta(
        source="sim", robot=cfg.robot, camera=ctx.camera.name, object_set=ctx.catalog.name,
        cup=cfg.cup.record(), bin_roi=scene.roi, seed=cfg.seed, created=ctx.created,
        extra={
            "episode_index": str(k), "planned_attempts": str(budget),
            "objects_placed": str(len(scene.objects)), "policy": ctx.policy_name,
            "simulator": f"pybullet {p.getAPIVersion()}", "collector": "sim_collect",
            "seal_params": json.dumps(asdict(cfg.cup.seal), sort_keys=True),
            "depth_noise": "off" if ctx.camera.depth_noise is None else json.dumps(asdict(ctx.camera.depth_noise)),
            "attribution": ctx.catalog.attribution,
        },
    )  # fmt: skip


def _descent_xy(
    frame: Frame, u: int, v: int, fallback: tuple[float, float, float]
) -> tuple[np.ndarray, tuple]:
    """World xy under the chosen pixel, from the depth around it and the calibration."""
    point = pick_point(frame.depth.metres(), frame.intrinsics, u, v, half=1) or fallback
    world = frame.extrinsics.matrix @ np.array([*point, 1.0])
    return world[:3], tuple(float(x) for x in point)


def _region_object_pixels(scene: BinScene, clean: RenderedFrame, index: int) -> float:
    """Pixels of the region (as the detector draws regions) that show an object, not the bin."""
    regions = region_candidates(scene.roi)
    if not 0 <= index < len(regions):
        return 0.0
    r = regions[index]
    ids = clean.body_ids[r.v0 : r.v1, r.u0 : r.u1]
    return float(np.isin(ids, list(scene.objects)).sum())


def run_episode(
    ctx: _Context, scene: BinScene, k: int, budget: int, path: Path, on_attempt: Callable[[str], None]
) -> int:
    """Arrange the bin, pick up to ``budget`` times into the episode file; returns attempts made."""
    cfg = ctx.config
    rng = episode_rng(cfg.seed, k)
    scene.arrange(rng)
    meta = _episode_meta(ctx, scene, k, budget)
    unit = DepthUnit(cfg.depth_unit)
    intr = ctx.camera.intrinsics
    motion_ns = round(cfg.cup.approach_s * 1e9)
    extra_ns = 0
    clean = None
    with EpisodeWriter(path, meta, overwrite=True, fsync=cfg.fsync) as writer:
        for i in range(budget):
            if not scene.objects:
                break
            if clean is None:
                clean = scene.render()
            t_frame = ctx.base_ns + scene.sim_time_ns + extra_ns
            depth = observe(clean, ctx.camera, rng)
            frame = Frame(clean.rgb, DepthImage.from_metres(depth, unit), intr, scene.camera_pose, t_frame)
            action = ctx.policy(frame, scene.roi, rng)
            if action is None:
                break
            u, v = action.pixel
            if not (0 <= u < intr.width and 0 <= v < intr.height):
                raise SimulationError(
                    f"policy {ctx.policy_name!r} chose pixel {action.pixel} outside the image"
                )
            world, point = _descent_xy(frame, u, v, action.point)
            extra_ns += motion_ns
            result = attempt_pick(scene, (float(world[0]), float(world[1])), cfg.cup)
            t_done = ctx.base_ns + scene.sim_time_ns + extra_ns
            values = dict(result.values)
            values.update(pick_x_m=float(world[0]), pick_y_m=float(world[1]), pick_z_m=float(world[2]),
                          objects_remaining=float(len(scene.objects)))  # fmt: skip
            if action.region_index is not None:
                # Ground truth for the region's omission rate: object pixels in the chosen region.
                values["region_object_pixels"] = _region_object_pixels(scene, clean, action.region_index)
            writer.write(Attempt(
                index=i, frame=frame,
                action=replace(action, point=point, stamp_ns=t_frame + 1),
                vacuum=VacuumReading(result.held, result.pressure_kpa, stamp_ns=t_done),
                sim=SimGroundTruth(result.outcome, result.object_index, result.object_name, values, t_done),
            ))  # fmt: skip
            on_attempt(result.outcome)
            if result.outcome in (seal.HELD, seal.DROPPED):
                clean = None  # the scene moved
        return writer.attempts_written


def episode_finished(path: Path) -> int | None:
    """Attempts in a finished episode file, or None when it is missing or was cut short."""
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
    return None


# -- a worker ----------------------------------------------------------------------------------


def _worker(ctx: _Context, worker: int, report: Callable[[str, object], None]) -> None:
    cfg = ctx.config
    remaining = worker_budget(cfg.picks, cfg.workers, worker)
    client = connect(cfg.gui)
    try:
        scene = BinScene(client, cfg.scene, ctx.catalog, ctx.camera)
        k = worker
        while remaining > 0:
            budget = min(cfg.rearrange_every, remaining)
            path = cfg.out / EPISODE_PATTERN.format(k)
            done = episode_finished(path) if cfg.resume else None
            if done is not None:
                report("kept", (path, done))
            else:
                tmp = path.with_suffix(".mcap.partial") if path.exists() else path
                done = run_episode(ctx, scene, k, budget, tmp, lambda outcome: report("attempt", outcome))
                if tmp != path:
                    os.replace(tmp, path)
                report("episode", (path, done))
            if done == 0:
                # An empty arrangement (every object bounced out, or the policy sees nothing):
                # count it so that a broken setup cannot loop forever.
                done = 1
            remaining -= done
            k += cfg.workers
    finally:
        import pybullet as p

        p.disconnect(physicsClientId=client)


def _worker_process(ctx: _Context, worker: int, events: mp.Queue) -> None:
    try:
        _worker(ctx, worker, lambda kind, data: events.put((worker, kind, data)))
        events.put((worker, "done", None))
    except KeyboardInterrupt:
        events.put((worker, "interrupted", None))
    except SuctionError as exc:
        events.put((worker, "error", str(exc)))
    except BaseException:
        events.put((worker, "crash", traceback.format_exc()))


# -- the collection -----------------------------------------------------------------------------


def _prepare_out(config: CollectConfig) -> dict:
    """Check the output folder and write (or, resuming, check) ``collection.json``."""
    out = config.out
    manifest_path = out / COLLECTION_FILE
    if config.resume:
        if not manifest_path.exists():
            raise ConfigError(f"--resume: {out} holds no {COLLECTION_FILE}; nothing to resume")
        try:
            manifest = json.loads(manifest_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(f"--resume: cannot read {manifest_path}: {exc}") from None
        stored, now = manifest.get("config", {}), config.identity()
        for key in _RESUME_KEYS:
            if stored.get(key) != now[key]:
                raise ConfigError(
                    f"--resume: {out} was collected with {key}={json.dumps(stored.get(key))}, "
                    f"not {json.dumps(now[key])}; resume with the same options"
                )
        return manifest
    if out.exists() and (manifest_path.exists() or any(out.glob("*.mcap"))):
        raise ConfigError(
            f"{out} already holds a collection; pass --resume to continue it, or choose another --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    created = config.created or datetime.now(UTC).isoformat(timespec="seconds")
    manifest = {
        "format": COLLECTION_FORMAT, "format_version": COLLECTION_VERSION, "toolkit_version": __version__,
        "created": created, "config": config.identity(),
    }  # fmt: skip
    tmp = manifest_path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, manifest_path)
    return manifest


def collect(
    config: CollectConfig, *, policy: Policy | None = None, progress: ProgressCallback | None = None
) -> CollectResult:
    """Run a collection; returns what was made. Bad options, catalogs or cameras fail before
    any simulation starts. ``policy`` replaces the named one (with several workers it must be
    picklable, as it is sent to each worker process)."""
    camera = camera_preset(config.camera)
    BinScene(-1, config.scene, _placeholder_catalog(), camera)  # checks the camera sees the bin
    chosen = policy if policy is not None else make_policy(config.policy)
    catalog = load_catalog(config.objects, cache_dir=config.cache_dir)
    manifest = _prepare_out(config)
    created = config.created if config.created and not config.resume else manifest["created"]
    ctx = _Context(config, catalog, camera, created, _parse_created(created), chosen,
                   getattr(chosen, "name", config.policy))  # fmt: skip
    result = CollectResult(config.out)
    start = time.perf_counter()

    def handle(kind: str, data: object) -> None:
        if kind == "attempt":
            result.picks += 1
            result.successes += int(data == seal.HELD)
            result.outcomes[str(data)] += 1
        elif kind in ("kept", "episode"):
            path, n = data  # type: ignore[misc]
            result.episodes.append(path)
            if kind == "kept":
                result.picks += n
                result.resumed_picks += n
                outcomes = _outcomes(path)
                result.successes += outcomes[seal.HELD]
                result.outcomes.update(outcomes)
        if progress is not None and kind in ("attempt", "kept"):
            progress(Progress(result.picks, config.picks, result.successes, time.perf_counter() - start))

    if config.workers == 1:
        _worker(ctx, 0, handle)
    else:
        _run_workers(ctx, handle)
    result.elapsed_s = time.perf_counter() - start
    result.episodes.sort()
    return result


def _run_workers(ctx: _Context, handle: Callable[[str, object], None]) -> None:
    spawn = mp.get_context("spawn")
    events: mp.Queue = spawn.Queue()
    procs = [spawn.Process(target=_worker_process, args=(ctx, w, events), daemon=True)
             for w in range(ctx.config.workers)]  # fmt: skip
    for proc in procs:
        proc.start()
    running = set(range(len(procs)))
    try:
        while running:
            try:
                worker, kind, data = events.get(timeout=1.0)
            except queue.Empty:
                for w in list(running):
                    if not procs[w].is_alive() and procs[w].exitcode not in (0, None):
                        raise SimulationError(
                            f"collector worker {w} died (exit code {procs[w].exitcode})"
                        ) from None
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
    finally:
        for proc in procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
                proc.join()


def _outcomes(path: Path) -> Counter:
    return Counter(a.sim.outcome for a in read_episode(path).attempts if a.sim is not None)


def _placeholder_catalog() -> Catalog:
    from sim_collect.catalog import primitives_catalog

    return primitives_catalog()


__all__ = [
    "CollectConfig",
    "CollectResult",
    "Progress",
    "collect",
    "episode_finished",
    "episode_rng",
    "run_episode",
    "worker_budget",
]
