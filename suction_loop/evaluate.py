"""Test picks in fresh scenes (``suction evaluate``): success with a Wilson interval, region
omission from simulation ground truth, detection time per stage, picks per hour.

The test picks are recorded as episodes like any other (open them in Foxglove); the numbers are
computed back from those files, so what is reported is what was recorded.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from sim_collect import CollectConfig, CupConfig, SealParams, collect
from sim_collect.backend import Backend
from sim_collect.camera import DEFAULT_CAMERA
from sim_collect.catalog import CATALOGS
from sim_collect.policies import AvoidRepeats, Policy, make_policy
from suction_data.dataset.point_rules import OBSTACLE_PIXELS, RING_NOISE_SIGMAS
from suction_data.episode import read_episode
from suction_data.episode.records import Frame, PickAction
from suction_data.geometry import GRID_SIZE, PixelBox
from suction_loop.config import POLICY_NAMES
from suction_loop.files import DECISIONS, RESULTS, read_json, write_json
from suction_loop.seeds import dev_seed
from suction_loop.settings_file import DetectorSettings
from suction_train.checkpoint import model_runs
from suction_train.detector import TwoStepDetector
from suction_train.detector_config import DetectorConfig, RuntimeConfig
from suction_train.errors import TrainError
from suction_train.selection import CENTRING

#: A fixed clock for evaluation episodes, so that the same seed gives the same files.
EVAL_CREATED = "2026-01-01T00:00:00+00:00"

#: The policies that need an FRE-Net.
FRE_POLICIES = ("two-step", "first-region")


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


class _Timed:
    """Times each decision and keeps the detector's per-stage timings, in ``record`` too: a resumed
    evaluation keeps its episodes without deciding them again, and their times with them. (The
    decisions of an episode cut by a kill, then made again, count twice: real times either way.)"""

    def __init__(self, policy: Policy, record: Path, resume: bool) -> None:
        self.policy, self.record = policy, record
        self.name = getattr(policy, "name", "policy")
        self.seconds: list[float] = []
        self.stages: list[dict[str, float]] = []
        if resume and record.is_file():
            saved = read_json(record, DECISIONS)
            self.seconds, self.stages = list(saved["seconds"]), list(saved["stages"])

    def start_episode(self, first_pick: int) -> None:
        start = getattr(self.policy, "start_episode", None)
        if start is not None:
            start(first_pick)

    def __call__(self, frame: Frame, roi: PixelBox, rng: np.random.Generator) -> PickAction | None:
        t0 = time.perf_counter()
        action = self.policy(frame, roi, rng)
        self.seconds.append(time.perf_counter() - t0)
        inner = getattr(self.policy, "policy", self.policy)
        det = getattr(inner, "last", None)
        if det is not None:
            self.stages.append(dict(det.timings))
        write_json(self.record, DECISIONS, {"seconds": self.seconds, "stages": self.stages})
        return action


@dataclass
class PolicyResult:
    policy: str
    objects: str
    picks: int
    successes: int
    success_rate: float | None
    ci95: tuple[float, float]
    #: Share of region-choosing picks whose region holds no object (simulation ground truth).
    omission_rate: float | None
    decision_ms: dict[str, dict[str, float]] = field(default_factory=dict)
    picks_per_hour: float | None = None
    outcomes: dict[str, int] = field(default_factory=dict)
    episodes: str = ""
    #: Picks a detector made as a best guess (no point anywhere looked good), and how many of
    #: them held; None where the result predates these fields.
    best_guesses: int | None = None
    best_guess_successes: int | None = None
    #: Bin arrangements the picks used: a policy that declines to pick (``--no-best-guess``)
    #: ends an arrangement early, and the next pick sees a fresh one.
    arrangements: int | None = None
    #: Failed picks per object touched (simulation ground truth; "none" where the cup touched no
    #: object); None where the result predates this field.
    failed_objects: dict[str, int] | None = None
    #: The scenes' seed (``suction evaluate --seeds``); None where the result predates this field.
    seed: int | None = None
    #: The camera preset that saw the scenes; None where the result predates this field.
    camera: str | None = None
    #: [held, picks] per arrangement, in order; empty where the result predates this field.
    scenes: list[list[int]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> PolicyResult:
        """Inverse of ``to_json`` (extra keys, such as a stage's ``seconds``, are ignored)."""
        names = set(cls.__dataclass_fields__)
        kept = {k: v for k, v in data.items() if k in names}
        kept["ci95"] = tuple(kept["ci95"])
        return cls(**kept)


def ms_quantiles(values: list[float]) -> dict[str, float]:
    """Median and 95th percentile, in milliseconds, of times in seconds (empty: none)."""
    arr = np.asarray(values) * 1e3
    return {"median": float(np.median(arr)), "p95": float(np.percentile(arr, 95))} if len(arr) else {}


def make_eval_policy(
    name: str,
    sgpa_run: Path | None = None,
    fre_run: Path | None = None,
    config: DetectorConfig = DetectorConfig(),
    *,
    runtime: RuntimeConfig = RuntimeConfig(),
    cup_diameter_mm: float | None = None,
) -> Policy:
    """A policy by name (``POLICY_NAMES``); learned ones are built from run folders with the
    detector settings ``config``, judging for the cup that picks, and never repeat a failed spot
    in a scene that did not move."""
    if name in ("random", "heuristic"):
        return make_policy(name)
    if name not in POLICY_NAMES:
        raise TrainError(f"unknown policy {name!r}; known: {', '.join(POLICY_NAMES)}")
    uses_fre = name in FRE_POLICIES
    missing = [t for t, run in (("SGPA", sgpa_run), ("FRE", fre_run if uses_fre else "")) if run is None]
    if missing or sgpa_run is None:
        raise TrainError(
            f"policy {name} needs --model runs: an SGPA run (and an FRE run for {' and '.join(FRE_POLICIES)}); "
            f"no {' or '.join(missing)} run was given"
        )
    if name == "first-region":
        config = replace(config, region_fallback=False)
    det = TwoStepDetector.from_runs(fre_run if uses_fre else None, sgpa_run, config,
                                    mode="two-step" if uses_fre else name, runtime=runtime,
                                    cup_diameter_mm=cup_diameter_mm)  # fmt: skip
    return AvoidRepeats(det)


_RECORDED_AS = {"surface-centre-in-region": "surface-centre", "surface-centre": "surface-centre-past-edge"}


def policy_identity(policy: Policy, name: str) -> str:
    """What decides a test's picks: the policy's name and, for a detector, its models (by file
    hash), whether it picks a best guess, and how it selects the point."""
    inner = getattr(policy, "policy", policy)  # AvoidRepeats wraps the detector
    parts = [name]
    model_id = getattr(inner, "model_id", None)
    if model_id:
        parts.append(str(model_id))
    if getattr(inner, "best_guess", True) is False:
        parts.append("no-best-guess")
    selection = getattr(inner, "selection", "kernel")
    if selection != "kernel":
        # Before learn.toml version 5, "surface-centre" stayed inside the region and was recorded
        # under that name: such folders keep matching, and the new rule gets a new name. Over the
        # whole bin there is no region edge, and the two are the same.
        recorded = _RECORDED_AS.get(selection, selection)
        if name == "full-coverage" and selection in CENTRING:
            recorded = "surface-centre"
        parts.append(f"selection={recorded}")
    kernel_name = getattr(inner, "kernel_name", "symmetric")
    if kernel_name not in ("symmetric", "printed"):
        # The two kernels there were before the kernel was recorded stay unnamed, so their folders
        # keep matching (the paper's printed E comes with its own no-fallback policy).
        parts.append(f"kernel={kernel_name}")
    if getattr(inner, "on_probability", False):
        parts.append("kernel_input=probability")
    grid = getattr(inner, "grid", GRID_SIZE)
    if grid != GRID_SIZE:
        parts.append(f"grid={grid}")
    top_regions = getattr(inner, "top_regions", 1)
    if name in FRE_POLICIES and top_regions != 1:
        parts.append(f"top_regions={top_regions}")
    if getattr(inner, "region_fallback", True) is False:
        if name not in ("one-random-region", "first-region"):
            parts.append("no-fallback")  # the one-region policies' names say so already
        # Named since a one-region policy passes over regions where a pick failed in the same scene.
        parts.append("untried-regions")
    covered = getattr(inner, "max_covered_edge", None)
    if covered is not None:
        parts.append(f"max_covered_edge={covered:g}")
    rules = getattr(inner, "rules", None)
    if rules is not None and rules.max_slope_deg != 60.0:
        # 60 degrees was the rule before it was recorded, so such folders keep matching.
        parts.append("max_slope=none" if rules.max_slope_deg is None else f"max_slope={rules.max_slope_deg:g}")
    if rules is not None and rules.floor_z is None:
        parts.append("floor=none")
    if rules is not None and rules.bin_walls_m is not None:
        parts.append("walls=" + ",".join(f"{x:g}" for x in rules.bin_walls_m))
    note = getattr(inner, "identity_note", None)
    if note:
        parts.append(str(note))
    if rules is not None and rules.max_planarity_mm is not None:
        parts.append(f"max_planarity={rules.max_planarity_mm:g}")
    if rules is not None and rules.max_ring_gap_mm is not None:
        # The noise allowance names the rule's form, as the pixel count does the clearance rule's.
        pits = "+pits" if rules.ring_pits else ""
        parts.append(f"max_ring_gap={rules.max_ring_gap_mm:g}-{RING_NOISE_SIGMAS:g}sd{pits}")
    if rules is not None and rules.max_obstacle_mm is not None:
        # The pixel count names the rule's form, so folders picked under the earlier one (the
        # single highest pixel) are not resumed as this one's.
        parts.append(f"max_obstacle={rules.max_obstacle_mm:g}x{OBSTACLE_PIXELS}px")
    return " ".join(parts)


def evaluate_policy(
    policy: Policy,
    name: str,
    *,
    objects: str,
    picks: int,
    seed: int,
    out: Path,
    cup: CupConfig | None = None,
    camera: str = DEFAULT_CAMERA,
    scenes: int | None = None,
    rearrange_every: int = 50,
) -> PolicyResult:
    """Run ``picks`` test picks with ``policy`` in the development scenes of ``seed``
    (``seeds.dev_seed``; ``scenes``: another collection seed, as the sealed benchmark's) with the
    simulated ``cup`` (the default cup when None), seen by ``camera``; the episodes go to
    ``out``, a new arrangement every ``rearrange_every`` picks (or when the bin is empty).
    Rerunning continues a cut evaluation."""
    resume = (out / "collection.json").exists()
    timed = _Timed(policy, out / "decisions.json", resume)
    # The policy's identity is part of what a resumed evaluation must match, so that episodes of
    # one model are never counted as another's.
    config = CollectConfig(out=out, picks=picks, objects=objects, seed=dev_seed(seed) if scenes is None else scenes,
                           policy=policy_identity(policy, name), created=EVAL_CREATED,
                           cup=cup or CupConfig(), camera=camera, rearrange_every=rearrange_every,
                           resume=resume)  # fmt: skip
    collect(config, policy=timed)
    successes, attempts, omitted, with_region, sim_seconds = 0, 0, 0, 0, 0.0
    guesses, guess_successes = 0, 0
    outcomes: Counter[str] = Counter()
    failed: Counter[str] = Counter()
    paths = sorted(out.glob("*.mcap"))
    for path in paths:
        episode = read_episode(path)
        prev = None
        for a in episode.attempts:
            attempts += 1
            successes += a.vacuum.held
            if "best_guess" in a.action.scores:
                guesses += 1
                guess_successes += a.vacuum.held
            if a.sim is not None:
                outcomes[a.sim.outcome] += 1
                if not a.vacuum.held:
                    failed[a.sim.object_name or "none"] += 1
                if a.action.region_index is not None and "region_object_pixels" in a.sim.values:
                    with_region += 1
                    omitted += a.sim.values["region_object_pixels"] == 0
            start = a.frame.stamp_ns if prev is None else prev
            sim_seconds += (a.vacuum.stamp_ns - start) / 1e9
            prev = a.vacuum.stamp_ns
    decide = sum(timed.seconds) / max(len(timed.seconds), 1)
    per_pick = sim_seconds / max(attempts, 1) + decide
    decision = {"decide": ms_quantiles(timed.seconds)}
    for stage in ("fre", "sgpa", "select", "total"):
        values = [s[stage] for s in timed.stages if stage in s]
        if values:
            decision[stage] = ms_quantiles(values)
    return PolicyResult(
        policy=name,
        objects=objects,
        picks=attempts,
        successes=successes,
        success_rate=successes / attempts if attempts else None,
        ci95=wilson(successes, attempts),
        omission_rate=omitted / with_region if with_region else None,
        decision_ms=decision,
        picks_per_hour=3600 / per_pick if per_pick > 0 else None,
        outcomes=dict(outcomes.most_common()),
        episodes=str(out),
        best_guesses=guesses,
        best_guess_successes=guess_successes,
        arrangements=len(paths),
        failed_objects=dict(failed.most_common()),
        seed=seed,
        camera=camera,
        scenes=[_scene_counts(p) for p in paths],
    )


def _scene_counts(path: Path) -> list[int]:
    """[held, picks] of one arrangement: the unit a clustered interval resamples."""
    attempts = read_episode(path).attempts
    return [sum(a.vacuum.held for a in attempts), len(attempts)]


def _names(results: list[PolicyResult]) -> list[str]:
    """Each row's policy, with its seed where the rows have several (else rows look alike)."""
    several = len({r.seed for r in results}) > 1
    return [f"{r.policy} (seed {r.seed})" if several and r.seed is not None else r.policy for r in results]


def _seen_as(r: PolicyResult) -> str:
    """The objects, and the camera where it is not the default one."""
    return r.objects if r.camera in (None, DEFAULT_CAMERA) else f"{r.objects}, {r.camera}"


def results_markdown(results: list[PolicyResult]) -> str:
    lines = [
        "| policy | objects | picks | success | 95 % CI | region omission | best guesses (held) | decision ms (median / p95) | picks/hour |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in zip(_names(results), results, strict=True):
        rate = "n/a" if r.success_rate is None else f"{r.success_rate:.1%}"
        om = "-" if r.omission_rate is None else f"{r.omission_rate:.1%}"
        d = r.decision_ms.get("decide", {})
        dm = f"{d['median']:.0f} / {d['p95']:.0f}" if d else "-"
        pph = "-" if r.picks_per_hour is None else f"{r.picks_per_hour:.0f}"
        bg = "-" if r.best_guesses is None else f"{r.best_guesses} ({r.best_guess_successes})"
        lines.append(
            f"| {name} | {_seen_as(r)} | {r.picks} | {rate} | {r.ci95[0]:.1%} - {r.ci95[1]:.1%} | {om} | {bg} | {dm} | {pph} |"
        )
    return "\n".join(lines)


def failures_markdown(results: list[PolicyResult], top: int = 3) -> str:
    """Why picks failed, per policy: the simulator's outcome of every failed pick
    (``docs/suction-model.md``) and the objects that failed most."""
    lines = ["| policy | objects | failed | by outcome | most failed objects |", "|---|---|---|---|---|"]

    def most_first(counts: dict[str, int]) -> list[tuple[str, int]]:
        # Sorted here: a result read back from JSON written with sorted keys is in name order.
        return sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))

    for name, r in zip(_names(results), results, strict=True):
        by = ", ".join(f"{k} {v}" for k, v in most_first(r.outcomes) if k != "held") or "-"
        worst = "-" if not r.failed_objects else ", ".join(
            f"{k} {v}" for k, v in most_first(r.failed_objects)[:top])  # fmt: skip
        lines.append(f"| {name} | {r.objects} | {r.picks - r.successes} of {r.picks} | {by} | {worst} |")
    return "\n".join(lines)


def table_ii(results: list[PolicyResult]) -> str:
    """The paper's Table II analogue: region detection time and omission rate."""
    rows = {
        "two-step": "FRE-Net (two-step)",
        "first-region": "FRE-Net's first region only",
        "full-coverage": "Fully covered SGPA-Net",
        "one-random-region": "One random region",
        "random-region": "Random regions in turn",
    }
    lines = ["| region detection | time per detection (median) | omission rate |", "|---|---|---|"]
    for key, label in rows.items():
        for r in results:
            if r.policy == key:
                t = r.decision_ms.get("total", r.decision_ms.get("decide", {}))
                om = "≈ 0 (no region)" if key == "full-coverage" else (
                    "-" if r.omission_rate is None else f"{r.omission_rate:.1%}")  # fmt: skip
                lines.append(
                    f"| {label} ({r.objects}) | {t.get('median', float('nan')) / 1e3:.3f} s | {om} |"
                )
    return "\n".join(lines)


def episodes_folder(out: Path, policy: str, objects: str, seed: int, camera: str = DEFAULT_CAMERA) -> Path:
    """One evaluation's episodes folder inside ``out``. A catalog folder is named by its last part
    and a digest of its full path: its path would nest the folder, and two folders of one name
    must not share episodes. An evaluation begun before this naming (``POLICY-OBJECTS-SEED`` with
    the catalog as given) continues in its folder. Another camera than the default adds its name."""
    if camera != DEFAULT_CAMERA:
        return episodes_folder(out, f"{policy}-{camera}", objects, seed)
    if objects in CATALOGS:
        return out / f"{policy}-{objects}-{seed}"
    legacy = out / f"{policy}-{objects}-{seed}"
    if (legacy / "collection.json").exists():
        return legacy
    path = Path(objects).expanduser().resolve()
    return out / f"{policy}-{path.name or 'objects'}-{hashlib.sha1(str(path).encode()).hexdigest()[:8]}-{seed}"


def read_results(out: Path) -> list[PolicyResult]:
    """The results an evaluation folder (``suction evaluate --out``, a run's ``final/``) holds."""
    path = out / "results.json"
    doc = read_json(path, RESULTS)
    try:
        return [PolicyResult.from_json(r) for r in doc["results"]]
    except (TypeError, KeyError, AttributeError) as exc:
        raise TrainError(f"{path} is not a results file ({exc}); move it away or use another --out") from None


def with_saved_results(results: list[PolicyResult], out: Path) -> list[PolicyResult]:
    """``results`` after those already in ``out/results.json`` that they do not replace (another
    policy, object set or seed, whose episodes are still there): evaluating policies one command at
    a time into one folder keeps every policy's summary. Results of the same episodes folder are
    replaced, as a rerun of them should."""
    if not (out / "results.json").is_file():
        return results
    saved = read_results(out)
    # By the episodes folder's name inside ``out``: the same folder may have been named by another
    # path (relative, absolute) or from another working directory.
    new = {Path(r.episodes).name for r in results}
    kept = [r for r in saved if Path(r.episodes).name not in new and (out / Path(r.episodes).name).is_dir()]
    return kept + results


def evaluate_policies(
    models: list[Path],
    policies: list[str],
    *,
    objects: str,
    picks: int,
    seeds: list[int],
    out: Path,
    settings: DetectorSettings = DetectorSettings(),
    announce: Callable[[str], None] | None = None,
    point_frames: int = 0,
    backend: Backend = Backend(),
) -> list[PolicyResult]:
    """``suction evaluate``: each policy in the scenes of each seed, with the detector, runtime and
    seal settings of ``settings``; the results of earlier evaluations into ``out`` are kept beside
    these (``with_saved_results``), and all are written to ``out``'s results files. With
    ``point_frames``, also the SGPA run's point-level score on that many truth frames of each seed's
    scenes (``points.evaluate_points``), in ``points.json`` and the results page. On the ray
    ``backend`` each policy and seed is a Ray task (``evaluate_row``), all side by side."""
    runs = model_runs(models)
    cup = CupConfig(seal=SealParams(surface=settings.collect.seal_surface))
    for name in policies:  # an unknown policy, or one without its runs, fails before any pick
        make_eval_policy(name, runs.get("sgpa"), runs.get("fre"), settings.detector, runtime=settings.runtime,
                         cup_diameter_mm=cup.diameter_mm)  # fmt: skip
    jobs = [(name, runs.get("sgpa"), runs.get("fre"), objects, picks, seed,
             episodes_folder(out, name, objects, seed, settings.collect.camera), settings)
            for name in policies for seed in seeds]  # fmt: skip
    if not jobs:
        raise TrainError("nothing to evaluate")
    if announce and backend.remote:
        announce(f"{len(jobs)} evaluations as Ray tasks")

    def starting(job: tuple[Any, ...]) -> None:
        if announce:
            announce(f"evaluating {job[0]} on {objects}, seed {job[5]}")

    results = [PolicyResult.from_json(r) for r in backend.map(evaluate_row, jobs, announce=starting)]
    made = results
    results = with_saved_results(results, out)
    write_results(results, out, f"Evaluation on {', '.join(sorted({r.objects for r in results}))}")
    if point_frames:
        if "sgpa" not in runs:
            raise TrainError("the point-level score (--point-frames) judges an SGPA run: give one with --model")
        from suction_loop.points import evaluate_points, table

        if announce:
            announce(f"point-level score on {point_frames} truth frames per seed")
        lines = evaluate_points(runs["sgpa"], settings.detector, objects=objects, camera=settings.collect.camera,
                                scenes={s: dev_seed(s) for s in seeds}, frames=point_frames, cup=cup, out=out,
                                backend=backend)  # fmt: skip
        with open(out / "results.md", "a") as f:
            f.write("\n## Point-level score\n\nSGPA-Net's map over the whole bin against the simulator's checks at "
                    f"every grid point, {point_frames} truth frames per seed (docs/evaluate.md).\n\n"
                    + "\n".join(table(lines)) + "\n")  # fmt: skip
    if empty := [f"{r.policy} (seed {r.seed})" for r in made if r.picks == 0]:
        raise NoPicksError(
            f"{', '.join(empty)} made no pick of the {picks} asked: the policy declined every scene "
            f"(a detector whose rules rule out every point reports each bin empty); see {out / 'results.md'}"
        )
    return results


def evaluate_row(
    name: str,
    sgpa: Path | None,
    fre: Path | None,
    objects: str,
    picks: int,
    seed: int,
    out: Path,
    settings: DetectorSettings,
) -> dict[str, Any]:
    """One policy in one seed's scenes, as ``evaluate_policies`` runs it (the unit a backend runs):
    the policy is built where it picks, from its run folders."""
    cup = CupConfig(seal=SealParams(surface=settings.collect.seal_surface))
    policy = make_eval_policy(name, sgpa, fre, settings.detector, runtime=settings.runtime,
                              cup_diameter_mm=cup.diameter_mm)  # fmt: skip
    return evaluate_policy(policy, name, objects=objects, picks=picks, seed=seed, out=out, cup=cup,
                           camera=settings.collect.camera).to_json()  # fmt: skip


class NoPicksError(TrainError):
    """An evaluation ran but a policy made no pick at all: it has no success rate to report."""


def write_results(results: list[PolicyResult], out: Path, title: str = "Evaluation") -> None:
    """results.json, results.md and a bar chart PNG comparing policies (as the paper's Figure 13)."""
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "results.json", RESULTS, {"results": [r.to_json() for r in results]})
    md = f"# {title}\n\n{results_markdown(results)}\n\n## Why picks failed\n\n{failures_markdown(results)}\n"
    md += f"\n## Region detection (Table II analogue)\n\n{table_ii(results)}\n"
    md += "\n![success by policy](success.png)\n"
    (out / "results.md").write_text(md)
    bar_chart(results, out / "success.png", title)


def bar_chart(results: list[PolicyResult], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [f"{name}\n({r.objects})" for name, r in zip(_names(results), results, strict=True)]
    rates = [100 * (r.success_rate or 0) for r in results]
    err = [
        [100 * ((r.success_rate or 0) - r.ci95[0]) for r in results],
        [100 * (r.ci95[1] - (r.success_rate or 0)) for r in results],
    ]
    fig, ax = plt.subplots(figsize=(max(5, 1.3 * len(results)), 3.6), dpi=110)
    # Numbered positions: bars with equal labels would otherwise share one.
    x = list(range(len(results)))
    ax.bar(
        x,
        rates,
        yerr=err,
        capsize=4,
        color=["tab:green" if r.policy == "two-step" else "tab:gray" for r in results],
    )
    ax.set_xticks(x, labels)
    ax.set_ylabel("suction success (%)")
    ax.set_ylim(0, 100)
    ax.set_title(title)
    for i, v in enumerate(rates):
        ax.text(i, v + 2, f"{v:.0f}%", ha="center", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
