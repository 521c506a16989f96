"""The self-supervised loop (paper, Figure 4): greedy-policy sampling, and every round of picks:
add the new episodes to the dataset, train SGPA-Net, label FRE regions with it, train FRE-Net,
test greedily in scenes never trained on; then the final tests and the baselines.

Every stage records its completion in ``state.json`` after its outputs are written, and every
stage can be rerun on partial outputs (the collector resumes a cut collection, the dataset build
is incremental, the trainers resume), so a killed ``suction learn`` rerun with the same command
continues from the last completed stage, losing at most the attempt in progress.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

from sim_collect import CollectConfig, CupConfig, SealParams, collect
from sim_collect.backend import Backend
from sim_collect.catalog import check_catalog_name
from sim_collect.policies import AvoidRepeats, RandomPolicy
from sim_collect.probe import ProbeConfig
from suction_data.dataset import BuildConfig, build_dataset
from suction_data.dataset.fre import TRUTH_LABELS
from suction_data.dataset.manifest import sha256_file, write_atomic
from suction_data.episode import read_episode
from suction_data.episode.summary import attempt_count, distinct_frames
from suction_data.settings import to_table
from suction_loop.config import LearnConfig, differences, from_toml, to_toml
from suction_loop.evaluate import PolicyResult, evaluate_policy, make_eval_policy, write_results
from suction_loop.files import STATE, SUMMARY, read_json, write_json
from suction_loop.policies import MixedPolicy
from suction_loop.report import write_report
from suction_loop.schedule import greedy_probability
from suction_loop.time_left import time_left
from suction_train.config import TrainConfig, preset
from suction_train.detector import TwoStepDetector
from suction_train.errors import TrainError
from suction_train.models import Task
from suction_train.scorer import SGPAScorer
from suction_train.train import train

#: progress(stage, info): a stage starts ("r03.sgpa", with ``left_s``, the run's estimated seconds
#: left, or None before a round has finished) or a pick is made ("pick").
Progress = Callable[[str, dict[str, Any]], None]

FINAL_SEED = 10_000


class _State:
    """``state.json``: completed stages and their results, written atomically."""

    def __init__(self, path: Path, config: LearnConfig) -> None:
        self.path, self.config = path, config
        self.data: dict[str, Any] = read_json(path, STATE) if path.exists() else {"done": {}}

    def done(self, stage: str) -> bool:
        return stage in self.data["done"]

    def get(self, stage: str) -> Any:
        return self.data["done"][stage]

    def finish(self, stage: str, result: Any) -> Any:
        self.data["done"][stage] = result
        self.data.get("partial", {}).pop(stage, None)
        self.save()
        return result

    def save(self) -> None:
        write_json(self.path, STATE, self.data)


def _stage(state: _State, name: str, fn: Callable[[], Any], progress: Progress | None) -> Any:
    if state.done(name):
        return state.get(name)
    if progress:
        progress(name, {"left_s": time_left(state.config, state.data["done"], starting=name)})
    # A stage resumed after a kill reports the time of all its runs, not of the last alone; a run
    # ended by SIGKILL or a power cut cannot record its time, and is counted as unmeasured.
    partials = state.data.setdefault("partial", {})
    partial = partials.setdefault(name, {"seconds": 0.0, "runs": 0, "unmeasured": 0})
    partial["runs"] += 1
    partial["unmeasured"] += 1
    state.save()
    t0 = time.perf_counter()
    try:
        result = fn()
    except BaseException:
        partial["seconds"] += time.perf_counter() - t0
        partial["unmeasured"] -= 1
        state.save()
        raise
    partial["seconds"] += time.perf_counter() - t0
    partial["unmeasured"] -= 1
    if isinstance(result, dict):
        result["seconds"] = partial["seconds"]
        if partial["runs"] > 1:
            result["runs"] = partial["runs"]
            result["unmeasured_runs"] = partial["unmeasured"]
    return state.finish(name, result)


def _fresh(folder: Path) -> Path:
    """A folder for a stage that cannot continue partial output: emptied first."""
    if folder.exists():
        shutil.rmtree(folder)
    return folder


def _episodes(folder: Path) -> list[Path]:
    return sorted(folder.glob("*.mcap"))


def _picks_summary(folder: Path) -> dict[str, Any]:
    picks = successes = greedy = greedy_held = 0
    for path in _episodes(folder):
        for a in read_episode(path).attempts:
            picks += 1
            successes += a.vacuum.held
            if a.action.policy == "greedy":
                greedy += 1
                greedy_held += a.vacuum.held
    return {"picks": picks, "successes": successes, "greedy_picks": greedy, "greedy_successes": greedy_held}


def last_trained_round(run: Path) -> Path:
    """The folder of the run's last round with an FRE-Net: the networks of its final test."""
    done = [int(p.name[1:]) for p in (Path(run) / "rounds").iterdir() if (p / "fre").exists()]
    if not done:
        raise TrainError(f"{run} has no trained round yet")
    return Path(run) / "rounds" / f"r{max(done):02d}"


def fre_frame_plan(run: Path, r: int, config: LearnConfig) -> tuple[list[Path], list[Path], int]:
    """Round ``r``'s FRE frames as (episodes to train on, episodes to validate on, N): every Nth
    attempt of the training episodes (``BuildConfig.fre_frame_every``) and every attempt of the
    validation ones.

    ``fre_frames = "recent"``: the newest episodes (``recent_episodes``), N = 1. ``"spread"``:
    every episode so far, newest first, with the smallest N that keeps their frames within
    ``fre_max_frames`` (one frame per episode at least, so more episodes than that exceed it).
    With ``fre_val = "episode"``, one episode shows other bin arrangements than the training
    ones: the newest one older than those, or where there is none, the oldest of them (when
    there are two or more); with "spread", the oldest episode. None: the validation split is
    then cut by attempt. With ``fre.repeats = "skip"`` an episode's frames are those that do not
    repeat the frame before them, which is what its build then keeps."""
    count = distinct_frames if config.fre.repeats == "skip" else attempt_count
    if config.fre.frames == "recent":
        train, every = recent_episodes(run, r, config.fre.max_frames, count), 1
    else:
        counts = {p: count(p) for p in recent_episodes(run, r, None)}
        train = [p for p, n in counts.items() if n > 0] or list(counts)[:1]
    held: list[Path] = []
    if config.fre.val == "episode":
        older = [p for rr in range(r, 0, -1) for p in reversed(_episodes(run / "rounds" / f"r{rr:02d}" / "collect"))
                 if p not in train and attempt_count(p) > 0]  # fmt: skip
        if older:
            held = older[:1]
        elif len(train) > 1:
            train, held = train[:-1], train[-1:]
    if config.fre.frames == "spread":
        every = _stride([counts[p] for p in train], config.fre.max_frames)
    return train, held, every


def _stride(counts: list[int], limit: int | None) -> int:
    """The smallest N for which every Nth attempt of episodes of ``counts`` attempts makes at most
    ``limit`` frames, or one frame an episode where that is more."""
    if limit is None or not counts or max(counts) == 0:
        return 1
    every = min(max(1, -(-sum(counts) // limit)), max(counts))
    while every < max(counts) and sum(-(-n // every) for n in counts) > limit:
        every += 1
    return every


def fre_round_data(run: Path, r: int, config: LearnConfig) -> tuple[list[Path], BuildConfig, list[Path]]:
    """What round ``r``'s FRE-data build takes: (episodes, build config, the validation episodes)."""
    train, held, every = fre_frame_plan(run, r, config)
    cfg = build_config(config)
    return train + held, fre_val_config(replace(cfg, fre_frame_every=every), held), held


def recent_episodes(
    run: Path, r: int, max_frames: int | None, count: Callable[[Path], int] = attempt_count
) -> list[Path]:
    """The episodes whose frames round ``r`` labels for FRE-Net: the most recent, newest first,
    up to ``max_frames`` frames, as ``count`` counts an episode's (at least one episode; None:
    all)."""
    eps: list[Path] = []
    frames = 0
    for rr in range(r, 0, -1):
        for path in reversed(_episodes(run / "rounds" / f"r{rr:02d}" / "collect")):
            n = count(path) if max_frames is not None else 0
            if max_frames is not None and frames + n > max_frames and eps:
                return eps  # not just this round's: an older, smaller episode would leave a gap
            eps.append(path)
            frames += n
    return eps


def prepare_run(out: Path, config: LearnConfig) -> LearnConfig:
    """Write the run's ``learn.toml``, or check that a rerun's config is the stored one."""
    stored = out / "learn.toml"
    if stored.exists():
        old = from_toml(stored)
        if old != config:
            diff = differences(old, config)
            raise TrainError(
                f"{out} holds a run with other settings ({', '.join(diff)}); resume with the same options "
                f"(or --config {stored}) or use a new --out"
            )
    else:
        if config.loop.init is not None:
            init_networks(config)  # a missing folder fails before the run folder exists
        if config.loop.replay is not None:
            replay_episodes(config)
        # A misspelt object set fails here, before the folder holds a learn.toml that would refuse
        # the corrected command as "other settings".
        check_catalog_name(config.collect.objects)
        check_catalog_name(config.collect.unseen_objects)
        if config.collect.unseen_objects == config.collect.objects:
            # The final test's unseen half would be the seen half again, reported twice. (Checked
            # for new runs only: a folder made before the check still resumes.)
            raise TrainError(f"collect.unseen_objects must differ from collect.objects ({config.collect.objects!r})")
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(stored, to_toml(config).encode())
    return config


def learn(
    config: LearnConfig,
    out: str | Path,
    *,
    progress: Progress | None = None,
    backend: Backend = Backend(),
    workers: int = 1,
) -> dict[str, Any]:
    """Run (or resume) the loop into ``out`` and write its report; returns the summary that the
    report is made from. The collections run with ``workers`` simulators on ``backend``, and the
    tests there too (on the ray backend as Ray tasks, the final ones side by side); neither changes
    a result, so a run may be resumed with others."""
    run = Path(out)
    config.checked()
    prepare_run(run, config)
    state = _State(run / "state.json", config)
    # Given networks pick the first round's greedy picks; without them the first round explores.
    detector = None if config.loop.init is None else loop_detector(config, init_networks(config))
    picks_done = 0
    rounds: list[dict[str, Any]] = []
    for r in range(1, config.rounds + 1):
        entry, detector = _round(config, run, state, r, picks_done, detector, progress, backend, workers)
        picks_done = entry["picks"]
        rounds.append(entry)
        target = config.loop.target_success
        if target is not None and (entry["test"]["success_rate"] or 0) >= target:
            break
    last = run / "rounds" / f"r{len(rounds):02d}"
    final = _final(config, run, state, last, progress, backend)
    summary = {"config": to_table(config), "rounds": rounds, "final": final}
    write_json(run / "summary.json", SUMMARY, summary)
    write_report(run)
    return summary


def _round(
    config: LearnConfig,
    run: Path,
    state: _State,
    r: int,
    picks_done: int,
    detector: TwoStepDetector | None,
    progress: Progress | None,
    backend: Backend,
    workers: int,
) -> tuple[dict[str, Any], TwoStepDetector]:
    """One round: collect, build, SGPA, FRE labels, FRE, test. Returns its log entry and the
    round's detector."""
    rd = run / "rounds" / f"r{r:02d}"
    dataset = run / "dataset"
    build = build_config(config)
    picks = min(config.loop.round_picks, config.loop.budget - picks_done)
    collect_cfg = config.collect

    # A partial, not a closure: it goes to the worker processes with the policy.
    p = partial(greedy_probability, form=config.loop.schedule)

    def do_collect() -> dict[str, Any]:
        greedy = AvoidRepeats(detector) if detector is not None else None
        policy = MixedPolicy(greedy, RandomPolicy(anywhere=collect_cfg.explore_anywhere), p, start=picks_done)
        folder = rd / "collect"
        cfg = CollectConfig(out=folder, picks=picks, objects=collect_cfg.objects, seed=config.loop.seed * 1000 + r,
                            rearrange_every=collect_cfg.rearrange_every, created=collect_cfg.created,
                            cup=loop_cup(config), camera=collect_cfg.camera,
                            probes=ProbeConfig(points=collect_cfg.probe_points),
                            resume=(folder / "collection.json").exists(), workers=min(workers, picks),
                            backend=backend)  # fmt: skip

        def tick(pr: Any) -> None:
            if progress:
                progress("pick", {"round": r, "done": pr.picks, "total": pr.total, "successes": pr.successes})

        collect(cfg, policy=policy, progress=tick)
        return {**_picks_summary(folder), "greedy_probability_at_start": p(picks_done)}

    def do_build() -> dict[str, Any]:
        replayed = replay_episodes(config) if r == 1 and config.loop.replay is not None else []
        report = build_dataset([*replayed, *_episodes(rd / "collect")], dataset, build,
                               mapper=backend.map if backend.remote else None)  # fmt: skip
        return {"problems": report.problems, "counts": report.manifest["counts"],
                "class_balance": report.manifest["class_balance"]["all"],
                **({"replayed_episodes": len(replayed)} if replayed else {})}  # fmt: skip

    def do_sgpa() -> dict[str, Any]:
        result = train(
            dataset, rd / "sgpa", round_train_config(config, run, r, "sgpa"), preset=config.sgpa.preset
        )
        return {"best": result.best}

    def do_fre_data() -> dict[str, Any]:
        episodes, cfg, held = fre_round_data(run, r, config)
        report = build_dataset(episodes, _fresh(rd / "fre-data"), cfg, scorer=SGPAScorer(rd / "sgpa"))
        per_split = report.manifest["counts"]["per_split"]
        if config.fre.label in TRUTH_LABELS and not per_split["train"]["fre_frames"]:
            raise TrainError(
                f"round {r}: no frame has a probe in each of its regions, so fre.label = {config.fre.label!r} "
                f"gives FRE-Net nothing to learn; raise collect.probe_points (now {config.collect.probe_points})"
            )
        return {
            "frames": sum(s["fre_frames"] for s in per_split.values()),
            "frame_every": cfg.fre_frame_every,
            "val_frames": per_split.get("val", {}).get("fre_frames", 0),
            "val_episodes": [p.relative_to(run).as_posix() for p in held],
            "label_model": report.manifest["fre_label_model"],
        }

    def do_fre() -> dict[str, Any]:
        result = train(
            rd / "fre-data", rd / "fre", round_train_config(config, run, r, "fre"), preset=config.fre.preset
        )
        return {"best": result.best}

    collected = _stage(state, f"r{r:02d}.collect", do_collect, progress)
    built = _stage(state, f"r{r:02d}.build", do_build, progress)
    sgpa = _stage(state, f"r{r:02d}.sgpa", do_sgpa, progress)
    fre_data = _stage(state, f"r{r:02d}.fre-data", do_fre_data, progress)
    fre = _stage(state, f"r{r:02d}.fre", do_fre, progress)
    new_detector = loop_detector(config, rd)

    test = _stage(state, f"r{r:02d}.test", lambda: backend.map(round_test, [(config, str(rd), r)])[0], progress)
    entry = {"round": r, "picks": picks_done + collected["picks"], "collect": collected, "build": built,
             "sgpa": sgpa, "fre_data": fre_data, "fre": fre, "test": test}  # fmt: skip
    return entry, new_detector


def round_test(config: LearnConfig, rd: str, r: int) -> dict[str, Any]:
    """Round ``r``'s test of its networks in ``rd`` (the unit a backend runs)."""
    detector = loop_detector(config, Path(rd))
    return evaluate_policy(AvoidRepeats(detector), "two-step", objects=config.collect.objects,
                           picks=config.loop.test_picks, seed=r, out=Path(rd) / "test", cup=loop_cup(config),
                           camera=config.collect.camera).to_json()  # fmt: skip


def build_config(config: LearnConfig) -> BuildConfig:
    """The build of the run's dataset and of each round's FRE frames. It splits by attempt: a
    round of 100 picks is only two episodes, and every training needs a validation side (the real
    test is the greedy test in unseen scenes). FRE labels count the points the run's detector may
    take (``fre.point_rules``). ``loop.replay_picks = false``: the replayed episodes give their
    probes' rows only."""
    rules = config.detector.rules if config.fre.point_rules else None
    probes_only = () if config.loop.replay_picks else tuple(sha256_file(p) for p in replay_episodes(config))
    return BuildConfig(split_by="attempt", fre_label=config.fre.label, fre_rules=rules,
                       fre_skip_repeats=config.fre.repeats == "skip",
                       spread_radius_px=config.sgpa.spread_radius_px, probes_only=probes_only)  # fmt: skip


def loop_cup(config: LearnConfig) -> CupConfig:
    """The simulated cup of every collection and test of the run."""
    return CupConfig(seal=SealParams(surface=config.collect.seal_surface))


def loop_detector(config: LearnConfig, rd: Path) -> TwoStepDetector:
    """Round ``rd``'s detector, judging for the run's cup."""
    return TwoStepDetector.from_runs(rd / "fre", rd / "sgpa", config.detector,
                                     cup_diameter_mm=loop_cup(config).diameter_mm)  # fmt: skip


def round_train_config(config: LearnConfig, run: Path, r: int, task: Task) -> TrainConfig:
    """Round ``r``'s training of SGPA-Net or FRE-Net (``task``): from scratch, with a warm start
    from round ``r - 1``'s network, or (FRE-Net, ``fre_init = "sgpa"``) from round ``r``'s SGPA-Net."""
    if task == "sgpa":
        t = config.sgpa
        extra = {"balance_classes": t.balance_classes or None, "keep": t.keep, "augment": t.augment,
                 "pick_weight": t.pick_weight, "probe_weight": t.probe_weight, "spread_weight": t.spread_weight,
                 "model": config.sgpa.model}  # fmt: skip
    else:
        t = config.fre  # type: ignore[assignment]
        loss = config.fre.loss
        extra = {"augment": t.augment, "keep": t.keep, **({"fre_loss": loss} if loss else {})}
    name, epochs, warm_epochs = t.preset, t.epochs, t.warm_epochs
    if config.loop.init is not None:
        # Fine-tuning from the start: round 1 from the given networks, each later round from its predecessor.
        before = init_networks(config) if r == 1 else run / "rounds" / f"r{r - 1:02d}"
        return preset(name, task, epochs=warm_epochs or epochs, init_from=str(before / task), **extra)
    warm = warm_epochs is not None and r > 1
    init = str(run / "rounds" / f"r{r - 1:02d}" / task) if warm else None
    if task == "fre" and not warm and config.fre.init == "sgpa":
        init = str(run / "rounds" / f"r{r:02d}" / "sgpa")  # trained earlier in the same round
    return preset(name, task, epochs=warm_epochs if warm else epochs, init_from=init, **extra)


def init_networks(config: LearnConfig) -> Path:
    """The folder of ``loop.init``'s ``sgpa/`` and ``fre/`` runs (a learn run: its last trained round)."""
    assert config.loop.init is not None
    folder = Path(config.loop.init)
    if (folder / "learn.toml").is_file():
        folder = last_trained_round(folder)
    missing = [task for task in ("sgpa", "fre") if not (folder / task / "model.safetensors").is_file()]
    if missing:
        raise TrainError(
            f"loop.init = {config.loop.init}: no {' or '.join(missing)} run in {folder} (give a folder holding "
            "sgpa/ and fre/ run folders, a round of a suction learn run, or a learn run)"
        )
    return folder


def replay_episodes(config: LearnConfig) -> list[Path]:
    """``loop.replay``'s episodes (its ``*.mcap``, in name order)."""
    assert config.loop.replay is not None
    folder = Path(config.loop.replay)
    found = _episodes(folder) if folder.is_dir() else []
    if not found:
        raise TrainError(f"loop.replay = {config.loop.replay}: no episodes (*.mcap) in that folder")
    return found


def fre_val_config(fre_config: BuildConfig, held: list[Path]) -> BuildConfig:
    """``fre_config`` with ``held``'s frames, and only theirs, in the validation split (none held:
    the loop's split by attempt)."""
    if not held:
        return fre_config
    return replace(fre_config, val_fraction=0.0, val_episodes=tuple(sorted(sha256_file(p) for p in held)))


def _final(
    config: LearnConfig, run: Path, state: _State, last: Path, progress: Progress | None, backend: Backend
) -> list[dict[str, Any]]:
    """The final tests of the latest networks on seen and unseen objects, and the baselines on
    the very scenes the networks were tested in (on the ray backend, side by side)."""
    jobs = {f"final.{side}.{name}": (config, str(last), str(run / "final" / side / name), name, objects)
            for side, name, objects in config.final_tests()}  # fmt: skip
    early: dict[str, dict[str, Any]] = {}
    if backend.remote:
        pending = [stage for stage in jobs if not state.done(stage)]
        early = dict(zip(pending, backend.map(final_test, [jobs[s] for s in pending]), strict=True))
    results = [_stage(state, stage, partial(_ran_or_test, early.get(stage), job), progress)
               for stage, job in jobs.items()]  # fmt: skip
    write_results([PolicyResult.from_json(r) for r in results], run / "final", "Final test")
    return results


def _ran_or_test(ran: dict[str, Any] | None, job: tuple[Any, ...]) -> dict[str, Any]:
    return ran if ran is not None else final_test(*job)


def final_test(config: LearnConfig, last: str, out: str, name: str, objects: str) -> dict[str, Any]:
    """One final test: ``name`` with the networks of the round ``last`` (the unit a backend runs)."""
    policy = make_eval_policy(name, Path(last) / "sgpa", Path(last) / "fre", config.detector,
                              cup_diameter_mm=loop_cup(config).diameter_mm)  # fmt: skip
    return evaluate_policy(policy, name, objects=objects, picks=config.loop.final_picks, seed=FINAL_SEED,
                           out=Path(out), cup=loop_cup(config), camera=config.collect.camera).to_json()  # fmt: skip


__all__ = [
    "FINAL_SEED",
    "build_config",
    "final_test",
    "fre_frame_plan",
    "fre_round_data",
    "learn",
    "loop_cup",
    "loop_detector",
    "prepare_run",
    "recent_episodes",
    "round_test",
    "round_train_config",
]
