"""``suction benchmark``: the sealed benchmark. A named, versioned suite fixes the object sets,
the cameras, the picks per row and the rows; its ``test`` split plays scenes that nothing else in
the toolkit plays (``seeds.suite_seed``), its ``dev`` split scenes for choosing defaults.

Every row of one run plays the same scenes: the scenes of a run's training seed, so that each
seed of a method has test scenes of its own. The rows separate what learning adds from what the
hand-written geometric rules add:

- ``paper``: the paper's method as printed: FRE-Net's first region, the kernel E as printed, no
  geometric rule;
- ``learned``: the two networks without hand-written rules (two-step with region fallback,
  kernel E; only the bin's known floor and walls are ruled out);
- ``default``: the run's own detector (today's defaults, unless the run set others);
- ``rules-only``: the run's rules with SGPA-Net's score replaced by a constant, over the whole
  bin: what the rules do without the networks;
- ``full-coverage``, ``random-regions``, ``one-random-region``: SGPA-Net with the run's rules,
  without FRE-Net's choice; ``heuristic`` and ``random``: no network.

Success intervals resample the unit that makes picks alike: arrangements within a run, and runs
(a bootstrap over runs, then over each run's arrangements), widened to Wilson's interval of the
pooled picks where that is wider (a few arrangements alike can shrink a bootstrap to a point).
"""

from __future__ import annotations

import json
import statistics
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from sim_collect.backend import Backend
from sim_collect.camera import DEFAULT_CAMERA, NOISY_CAMERA
from sim_collect.policies import AvoidRepeats, Policy, make_policy
from suction_data.atomic import write_atomic
from suction_data.errors import ConfigError
from suction_data.settings import from_table
from suction_loop.config import PAPER_DETECTOR, LearnConfig, from_toml
from suction_loop.evaluate import PolicyResult, evaluate_policy, policy_identity, wilson
from suction_loop.files import BENCHMARK, CURVE, read_json, write_json
from suction_loop.learn import last_trained_round, loop_cup
from suction_loop.points import FP32, learned_detector, score_frame, truth_frames
from suction_loop.points import summarise as points_summary
from suction_loop.points import table as points_table
from suction_loop.seeds import suite_seed
from suction_train.detector import RulesOnlyDetector, TwoStepDetector
from suction_train.detector_config import DetectorConfig
from suction_train.errors import TrainError

#: Bootstrap resamples of a success interval, and their seed (the intervals are reproducible).
RESAMPLES = 4000
INTERVAL_SEED = 0


@dataclass(frozen=True)
class Row:
    """One row: the policy that picks (``evaluate``'s name, which decides the detector's mode),
    and how its detector config follows from the run's (None: no detector)."""

    name: str
    policy: str
    detector: Callable[[DetectorConfig], DetectorConfig] | None = None
    rules_only: bool = False
    what: str = ""


def _paper(_: DetectorConfig) -> DetectorConfig:
    return from_table(DetectorConfig, PAPER_DETECTOR, "the paper's detector")


def _learned(config: DetectorConfig) -> DetectorConfig:
    # The grid (25 for the dense network's stride) and the kernel are how the run reads its
    # SGPA-Net's map, not rules about the scene.
    return replace(learned_detector(), grid=config.grid, kernel=config.kernel)


def _own(config: DetectorConfig) -> DetectorConfig:
    return config


ROWS: dict[str, Row] = {r.name: r for r in (
    Row("paper", "first-region", _paper, what="FRE-Net's first region, kernel E as printed, no geometric rule"),
    Row("learned", "two-step", _learned,
        what="both networks, region fallback, the run's grid and kernel; only the bin's floor and walls ruled out"),
    Row("default", "two-step", _own, what="the run's own detector: networks and geometric rules"),
    Row("rules-only", "full-coverage", _own, rules_only=True, what="the run's rules, SGPA-Net replaced by a constant"),
    Row("full-coverage", "full-coverage", _own, what="SGPA-Net over the whole bin, with the rules"),
    Row("random-regions", "random-region", _own, what="SGPA-Net in random regions in turn, with the rules"),
    Row("one-random-region", "one-random-region", _own, what="SGPA-Net in one random region, with the rules"),
    Row("heuristic", "heuristic", what="the highest flat patch, no network"),
    Row("random", "random", what="a random object pixel"),
)}  # fmt: skip


@dataclass(frozen=True)
class Suite:
    """What a benchmark plays. Changing any of it is a new ``version``: results of two versions
    are never compared or resumed into one folder."""

    name: str
    version: int
    objects: tuple[str, ...]
    cameras: tuple[str, ...]
    #: Test picks per row, object set, camera and run.
    picks: int
    #: Picks per bin arrangement (the bin is also refilled when it is empty).
    rearrange_every: int
    rows: tuple[str, ...] = tuple(ROWS)
    #: Truth frames per object set, camera and run for the point-level score (``points.py``; 0: none).
    point_frames: int = 0

    def __post_init__(self) -> None:
        if unknown := set(self.rows) - set(ROWS):
            raise ConfigError(f"suite {self.name}: unknown rows {', '.join(sorted(unknown))}")


ALL_OBJECTS = ("seen", "unseen", "warehouse")
SUITES: dict[str, Suite] = {s.name: s for s in (
    Suite("smoke", 3, ("primitives",), (DEFAULT_CAMERA,), picks=4, rearrange_every=2,
          rows=("default", "rules-only", "learned", "heuristic"), point_frames=2),
    # Version 2 added the point-level score; the pick rows play what version 1 played. Version 3:
    # the learned row rules out the bin's walls besides its floor.
    Suite("demo", 3, ALL_OBJECTS, (DEFAULT_CAMERA, NOISY_CAMERA), picks=20, rearrange_every=5, point_frames=10),
    Suite("standard", 3, ALL_OBJECTS, (DEFAULT_CAMERA, NOISY_CAMERA), picks=150, rearrange_every=10,
          point_frames=50),
)}  # fmt: skip
SPLITS = ("dev", "test")


def suite(name: str) -> Suite:
    try:
        return SUITES[name]
    except KeyError:
        raise ConfigError(f"unknown benchmark suite {name!r}; known: {', '.join(SUITES)}") from None


@dataclass(frozen=True)
class TrainedRun:
    """A ``suction learn`` run as the benchmark plays it: its last round's networks, its seed (which
    picks its test scenes), its cup and the camera it was trained with."""

    path: Path
    config: LearnConfig
    networks: Path

    @classmethod
    def load(cls, path: Path) -> TrainedRun:
        toml = path / "learn.toml"
        if not toml.is_file():
            raise TrainError(f"{path} is not a suction learn run (no learn.toml)")
        return cls(path, from_toml(toml), last_trained_round(path))

    @property
    def seed(self) -> int:
        return self.config.loop.seed


def row_policy(row: Row, run: TrainedRun) -> Policy:
    if row.detector is None:
        return make_policy(row.policy)
    config = row.detector(run.config.detector)
    if row.policy == "first-region":
        config = replace(config, region_fallback=False)
    uses_fre = row.policy in ("two-step", "first-region")
    kind = RulesOnlyDetector if row.rules_only else TwoStepDetector
    det = kind.from_runs(run.networks / "fre" if uses_fre else None, run.networks / "sgpa", config,
                         mode="two-step" if uses_fre else row.policy,
                         cup_diameter_mm=loop_cup(run.config).diameter_mm)  # fmt: skip
    return AvoidRepeats(det)


def play(
    runs: list[Path],
    suite_name: str,
    split: str,
    out: Path,
    *,
    announce: Callable[[str], None] | None = None,
    backend: Backend = Backend(),
) -> dict[str, Any]:
    """Play the suite's rows for each run into ``out`` (rerun: it resumes), then write
    ``benchmark.json``, ``benchmark.md`` and ``success.png``; returns the JSON document. On the
    ray ``backend`` the rows, then the point-level units, run side by side as Ray tasks (each
    row's episodes and scores are those it makes locally: it depends on nothing but its run and
    scenes)."""
    if split not in SPLITS:
        raise ConfigError(f"unknown split {split!r}; one of {', '.join(SPLITS)}")
    s = suite(suite_name)
    trained = [TrainedRun.load(Path(p)) for p in runs]
    if not trained:
        raise TrainError("give at least one suction learn run")
    names = [t.path.name for t in trained]
    if len(set(names)) < len(names):
        raise TrainError(f"two runs share a folder name ({', '.join(names)}): their results would mix")
    _check_suite(out, s, split)
    jobs = [(row_name, str(t.path), camera, objects, split, s.name, str(out / t.path.name / camera / objects / row_name))
            for t in trained for camera in s.cameras for objects in s.objects for row_name in s.rows]  # fmt: skip
    if announce and backend.remote:
        announce(f"{len(jobs)} rows as Ray tasks")

    def starting(job: tuple[Any, ...]) -> None:
        if announce:
            announce(f"{Path(job[1]).name}: {job[0]} on {job[3]}, {job[2]}")

    results = backend.map(play_row, jobs, announce=starting)
    points = play_points(trained, s, split, out, announce=announce, backend=backend)
    doc = {
        "suite": asdict(s),
        "split": split,
        "runs": [_run_record(t) for t in trained],
        "results": results,
        "summary": summarise(results),
        "points": points,
        "points_summary": summarise_points(points),
    }
    write_json(out / "benchmark.json", BENCHMARK, doc)
    (out / "benchmark.md").write_text(markdown(doc))
    figure(doc, out / "success.png")
    return doc


#: The rows the point-level score judges: SGPA-Net without the rules, with them, and the rules
#: alone (whose constant score ranks nothing: its AUC is 0.5 by construction, its chosen point is
#: what the rules' selection takes).
POINT_ROWS = ("learned", "default", "rules-only")


def point_detector(row: Row, run: TrainedRun) -> TwoStepDetector:
    """The row's detector over the whole bin (``full-coverage``): the point-level score judges
    SGPA-Net's map and the selection on it, not FRE-Net's choice of region."""
    assert row.detector is not None
    kind = RulesOnlyDetector if row.rules_only else TwoStepDetector
    return kind.from_runs(None, run.networks / "sgpa", row.detector(run.config.detector), mode="full-coverage",
                          runtime=FP32, cup_diameter_mm=loop_cup(run.config).diameter_mm)  # fmt: skip


def play_points(
    trained: list[TrainedRun],
    s: Suite,
    split: str,
    out: Path,
    *,
    announce: Callable[[str], None] | None = None,
    backend: Backend = Backend(),
) -> list[dict[str, Any]]:
    """The point-level score of ``POINT_ROWS`` on each run's truth frames (``points.py``), per
    camera and object set (``score_points``, the unit a backend runs); frames and scores are kept
    under ``out/points`` (rerun: resumes)."""
    if not s.point_frames:
        return []
    jobs = [(str(t.path), camera, objects, split, s.name, str(out / "points" / t.path.name / camera / objects))
            for t in trained for camera in s.cameras for objects in s.objects]  # fmt: skip

    def starting(job: tuple[Any, ...]) -> None:
        if announce:
            announce(f"{Path(job[0]).name}: point-level truth on {job[2]}, {job[1]}")

    return [line for lines in backend.map(score_points, jobs, announce=starting) for line in lines]


def score_points(run: str, camera: str, objects: str, split: str, suite_name: str, folder: str) -> list[dict[str, Any]]:
    """``POINT_ROWS`` of one run on one object set and camera: its truth frames (played, or read
    back from ``folder``) and each row's score of every frame, kept in ``folder/scores.json``."""
    s, t, root = suite(suite_name), TrainedRun.load(Path(run)), Path(folder)
    scores_path = root / "scores.json"
    done = json.loads(scores_path.read_text()) if scores_path.is_file() else {}
    if not all(r in done for r in POINT_ROWS):
        frames = truth_frames(root / "frames", objects=objects, camera=camera, scenes=suite_seed(split, t.seed),
                              frames=s.point_frames, cup=loop_cup(t.config), rearrange_every=s.rearrange_every)  # fmt: skip
        for row_name in POINT_ROWS:
            det = point_detector(ROWS[row_name], t)
            done[row_name] = {"run": t.path.name, "row": row_name, "camera": camera, "objects": objects,
                              "frames": [score_frame(det, f) for f in frames]}  # fmt: skip
        write_atomic(scores_path, (json.dumps(done, indent=1, sort_keys=True) + "\n").encode())
    return [done[r] for r in POINT_ROWS]


def summarise_points(points: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One line per camera, object set and row, pooled over the runs."""
    rng = np.random.default_rng(INTERVAL_SEED)
    out = []
    for camera, objects, row in dict.fromkeys((p["camera"], p["objects"], p["row"]) for p in points):
        per_run = [p["frames"] for p in points if (p["camera"], p["objects"], p["row"]) == (camera, objects, row)]
        line = points_summary(per_run, rng, RESAMPLES)
        chosen = [f["chosen"] for r in per_run for f in r]
        # A share over frames: never narrower than Wilson's interval of the pooled frames.
        if line["chosen_ci95"] is not None:
            w = wilson(sum(chosen), len(chosen))
            line["chosen_ci95"] = (min(line["chosen_ci95"][0], w[0]), max(line["chosen_ci95"][1], w[1]))
        out.append({"camera": camera, "objects": objects, "row": row, "runs": len(per_run), **line})
    return out


def play_row(row_name: str, run: str, camera: str, objects: str, split: str, suite_name: str, folder: str) -> dict[str, Any]:
    """One row of one run on one object set and camera (the unit a backend runs), as
    ``benchmark.json`` records it."""
    s, t, row = suite(suite_name), TrainedRun.load(Path(run)), ROWS[row_name]
    policy = row_policy(row, t)
    r = evaluate_policy(policy, row.policy, objects=objects, picks=s.picks, seed=t.seed, out=Path(folder),
                        cup=loop_cup(t.config), camera=camera, scenes=suite_seed(split, t.seed),
                        rearrange_every=s.rearrange_every)  # fmt: skip
    return {"run": t.path.name, "row": row_name, "trained_camera": t.config.collect.camera,
            "identity": policy_identity(policy, row.policy), **r.to_json()}  # fmt: skip


def _run_record(t: TrainedRun) -> dict[str, Any]:
    return {"name": t.path.name, "path": str(t.path), "seed": t.seed, "preset": t.config.loop.preset,
            "trained_camera": t.config.collect.camera, "networks": str(t.networks),
            "trained_rules": t.config.detector.hand_written_rules(), "beyond_picks": t.config.beyond_picks()}  # fmt: skip


def _check_suite(out: Path, s: Suite, split: str) -> None:
    """A folder holds one suite version and one split: resuming into it with another would mix
    scenes or picks that are not the same benchmark."""
    path = out / "benchmark.json"
    if not path.is_file():
        return
    old = read_json(path, BENCHMARK)
    if (old["suite"]["name"], old["suite"]["version"], old["split"]) != (s.name, s.version, split):
        raise TrainError(
            f"{out} holds suite {old['suite']['name']} v{old['suite']['version']} ({old['split']}), "
            f"not {s.name} v{s.version} ({split}); use another --out"
        )


def clustered_interval(groups: list[list[list[int]]], rng: np.random.Generator) -> tuple[float, float]:
    """95 % interval of the pooled success rate, by a bootstrap over runs and, within each run
    drawn, over its arrangements. ``groups``: per run, [held, picks] per arrangement."""
    kept = [np.asarray(g, dtype=np.int64) for g in ([s for s in g if s[1] > 0] for g in groups) if g]
    if not kept:
        return (0.0, 1.0)
    rates = np.empty(RESAMPLES)
    for b in range(RESAMPLES):
        held = picks = 0
        for k in rng.integers(len(kept), size=len(kept)):
            g = kept[k]
            drawn = g[rng.integers(len(g), size=len(g))]
            held += int(drawn[:, 0].sum())
            picks += int(drawn[:, 1].sum())
        rates[b] = held / picks
    lo, hi = np.percentile(rates, [2.5, 97.5])
    return (float(lo), float(hi))


def pooled_interval(groups: list[list[list[int]]], held: int, picks: int, rng: np.random.Generator) -> tuple[float, float]:
    """The wider of the clustered bootstrap and Wilson's interval: with a handful of
    arrangements alike, the bootstrap alone can shrink to a point."""
    lo, hi = clustered_interval(groups, rng)
    w_lo, w_hi = wilson(held, picks)
    return (min(lo, w_lo), max(hi, w_hi))


def summarise(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One line per camera, object set and row, pooled over the runs."""
    rng = np.random.default_rng(INTERVAL_SEED)
    keys = list(dict.fromkeys((r["camera"], r["objects"], r["row"]) for r in results))
    out = []
    for camera, objects, row in keys:
        rs = [PolicyResult.from_json(r) for r in results if (r["camera"], r["objects"], r["row"]) == (camera, objects, row)]
        picks = sum(r.picks for r in rs)
        held = sum(r.successes for r in rs)
        with_region = [r for r in rs if r.omission_rate is not None]
        outcomes: Counter[str] = Counter()
        for r in rs:
            outcomes.update(r.outcomes)
        decide = [r.decision_ms["decide"]["median"] for r in rs if r.decision_ms.get("decide")]
        pph = [r.picks_per_hour for r in rs if r.picks_per_hour]
        out.append({
            "camera": camera, "objects": objects, "row": row, "runs": len(rs), "picks": picks, "successes": held,
            "success_rate": held / picks if picks else None,
            "ci95": pooled_interval([r.scenes for r in rs], held, picks, rng) if picks else None,
            "omission_rate": statistics.mean(r.omission_rate or 0.0 for r in with_region) if with_region else None,
            "failures": {k: v for k, v in outcomes.most_common() if k != "held"},
            "decision_ms_median": statistics.median(decide) if decide else None,
            "picks_per_hour": statistics.mean(pph) if pph else None,
        })  # fmt: skip
    return out


def markdown(doc: dict[str, Any]) -> str:
    s = doc["suite"]
    lines = [f"# Benchmark: suite {s['name']} v{s['version']}, {doc['split']} scenes", "", *summary_tables(doc)]
    return "\n".join([*lines, "", "![success by row](success.png)", ""])


def _beyond(run: dict[str, Any]) -> str:
    """A run's description of what it learned from beside its own picks (records before loop
    files 1.6 do not say)."""
    used = run.get("beyond_picks")
    return f"; learned from more than its picks: {', '.join(used)}" if used else ""


def summary_tables(doc: dict[str, Any], level: int = 2) -> list[str]:
    """The benchmark's tables (one per camera) and its row legend, as Markdown lines."""
    s, runs = doc["suite"], doc["runs"]
    trained = sorted({r["trained_camera"] for r in runs})
    lines = [
        f"Suite {s['name']} v{s['version']}, {doc['split']} scenes. {len(runs)} run(s): "
        + ", ".join(f"{r['name']} (preset {r['preset']}, seed {r['seed']}{_beyond(r)})" for r in runs)
        + f"; trained on {', '.join(trained)}. {s['picks']} picks per row, object set, camera and run, "
        f"a new arrangement every {s['rearrange_every']} picks. 95 % intervals: bootstrap over runs and "
        "their arrangements, or Wilson's where wider.",
    ]
    for camera in s["cameras"]:
        lines += ["", f"{'#' * level} Tested on {camera}" + (" (trained on it)" if trained == [camera] else ""), ""]
        lines += ["| row | objects | picks | success | 95 % CI | region omission | failures | decision ms | picks/hour |",
                  "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
        for line in doc["summary"]:
            if line["camera"] != camera:
                continue
            if line["picks"] == 0:
                lines.append(f"| {line['row']} | {line['objects']} | 0 | no pick made | - | - | - | - | - |")
                continue
            lo, hi = line["ci95"]
            om = "-" if line["omission_rate"] is None else f"{line['omission_rate']:.1%}"
            # Sorted here: a summary read back from JSON written with sorted keys is in name order.
            worst = sorted(line["failures"].items(), key=lambda kv: (-kv[1], kv[0]))[:3]
            fails = ", ".join(f"{k} {v}" for k, v in worst) or "-"
            dm = "-" if line["decision_ms_median"] is None else f"{line['decision_ms_median']:.0f}"
            pph = "-" if line["picks_per_hour"] is None else f"{line['picks_per_hour']:.0f}"
            lines.append(f"| {line['row']} | {line['objects']} | {line['picks']} | {line['success_rate']:.1%} | "
                         f"{lo:.1%} - {hi:.1%} | {om} | {fails} | {dm} | {pph} |")  # fmt: skip
    lines += ["", "Rows:", ""] + [f"- `{name}`: {ROWS[name].what}" for name in s["rows"]]
    points = doc.get("points_summary") or []
    for camera in s["cameras"]:
        mine = [x for x in points if x["camera"] == camera]
        if mine:
            lines += ["", f"{'#' * level} Point-level score on {camera}", "",
                      f"SGPA-Net's map over the whole bin against the simulator's checks at every grid point, "
                      f"{s['point_frames']} frames per object set and run (`docs/benchmark.md`).", "",
                      *points_table(mine)]  # fmt: skip
    return lines


def figure(doc: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = doc["suite"]
    panels = [(c, o) for c in s["cameras"] for o in s["objects"]]
    fig, axes = plt.subplots(len(s["cameras"]), len(s["objects"]), figsize=(3.2 * len(s["objects"]), 2.8 * len(s["cameras"])),
                             dpi=110, squeeze=False)  # fmt: skip
    for ax, (camera, objects) in zip(axes.flat, panels, strict=True):
        lines = [x for x in doc["summary"] if (x["camera"], x["objects"]) == (camera, objects)]
        rates = [100 * (x["success_rate"] or 0) for x in lines]
        err = [[100 * ((x["success_rate"] or 0) - (x["ci95"] or (0, 0))[0]) for x in lines],
               [100 * ((x["ci95"] or (0, 0))[1] - (x["success_rate"] or 0)) for x in lines]]  # fmt: skip
        colours = ["tab:green" if x["row"] in ("learned", "paper") else "tab:blue" if x["row"] == "default" else "tab:gray"
                   for x in lines]  # fmt: skip
        ax.bar(range(len(lines)), rates, yerr=err, capsize=2, color=colours)
        for i, x in enumerate(lines):
            if x["picks"] == 0:  # not a success rate of 0: no rate at all
                ax.text(i, 3, "no pick made", rotation=90, ha="center", va="bottom", fontsize=6)
        ax.set_xticks(range(len(lines)), [x["row"] for x in lines], rotation=60, ha="right", fontsize=7)
        ax.set_ylim(0, 100)
        ax.set_title(f"{objects}, {camera}", fontsize=8)
    axes[0][0].set_ylabel("success (%)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


#: The rows of the learning curve: what the networks carry, and what the toolkit's detector does.
CURVE_ROWS = ("learned", "default")


def learning_curve(
    runs: list[Path],
    suite_name: str,
    out: Path,
    *,
    announce: Callable[[str], None] | None = None,
    backend: Backend = Backend(),
) -> dict[str, Any]:
    """Each trained round's networks of each run, as the ``learned`` and ``default`` rows, on the
    same development scenes (the suite's first object set, the camera the run trained with): the
    paper's Figure 10 with intervals, across the runs' seeds. Into ``out/curve``; rerun resumes.
    On the ray ``backend`` every round's rows run side by side as Ray tasks."""
    s = suite(suite_name)
    trained = [TrainedRun.load(Path(p)) for p in runs]
    jobs = [(str(t.path), r, row_name, s.name, str(out / "curve" / t.path.name / f"r{r:02d}" / row_name))
            for t in trained
            for r in sorted(int(p.name[1:]) for p in (t.path / "rounds").iterdir() if (p / "fre").exists())
            for row_name in CURVE_ROWS]  # fmt: skip

    def starting(job: tuple[Any, ...]) -> None:
        if announce:
            announce(f"{Path(job[0]).name}: round {job[1]}, {job[2]}")

    results: list[dict[str, Any]] = backend.map(play_curve_row, jobs, announce=starting)
    rng = np.random.default_rng(INTERVAL_SEED)
    summary = []
    for r, row in dict.fromkeys((x["round"], x["row"]) for x in results):
        rs = [x for x in results if (x["round"], x["row"]) == (r, row)]
        picks, held = sum(x["picks"] for x in rs), sum(x["successes"] for x in rs)
        summary.append({"round": r, "row": row, "runs": len(rs), "training_picks": rs[0]["training_picks"],
                        "picks": picks, "successes": held, "success_rate": held / picks if picks else None,
                        "ci95": pooled_interval([x["scenes"] for x in rs], held, picks, rng) if picks else None})  # fmt: skip
    doc = {"suite": asdict(s), "objects": s.objects[0], "runs": [_run_record(t) for t in trained],
           "results": results, "summary": summary}  # fmt: skip
    (out / "curve").mkdir(parents=True, exist_ok=True)
    write_json(out / "curve" / "curve.json", CURVE, doc)
    (out / "curve" / "curve.md").write_text("\n".join(curve_table(doc)) + "\n")
    curve_figure(doc, out / "curve" / "curve.png")
    return doc


def play_curve_row(run: str, r: int, row_name: str, suite_name: str, folder: str) -> dict[str, Any]:
    """Round ``r``'s networks of one run as one row of the learning curve (the unit a backend runs)."""
    s, t = suite(suite_name), TrainedRun.load(Path(run))
    at = replace(t, networks=t.path / "rounds" / f"r{r:02d}")
    policy = row_policy(ROWS[row_name], at)
    res = evaluate_policy(policy, ROWS[row_name].policy, objects=s.objects[0], picks=s.picks, seed=t.seed,
                          out=Path(folder), cup=loop_cup(t.config), camera=t.config.collect.camera,
                          scenes=suite_seed("dev", t.seed), rearrange_every=s.rearrange_every)  # fmt: skip
    return {"run": t.path.name, "round": r, "row": row_name, "training_picks": r * t.config.loop.round_picks,
            **res.to_json()}  # fmt: skip


def curve_table(doc: dict[str, Any]) -> list[str]:
    lines = [f"Learning curve: each round's networks on the same development scenes ({doc['objects']}, "
             f"{doc['suite']['picks']} picks a run), {len(doc['runs'])} run(s).", "",
             "| round | training picks | row | picks | success | 95 % CI |", "|---|---|---|---|---|---|"]  # fmt: skip
    for x in doc["summary"]:
        rate = "no pick made" if x["success_rate"] is None else f"{x['success_rate']:.1%}"
        ci = "-" if x["ci95"] is None else f"{x['ci95'][0]:.1%} - {x['ci95'][1]:.1%}"
        lines.append(f"| {x['round']} | {x['training_picks']} | {x['row']} | {x['picks']} | {rate} | {ci} |")
    return lines


def curve_figure(doc: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.5, 3.2), dpi=110)
    for row, colour in zip(CURVE_ROWS, ("tab:green", "tab:blue"), strict=True):
        xs = [x for x in doc["summary"] if x["row"] == row and x["picks"]]
        if not xs:
            continue
        picks = [x["training_picks"] for x in xs]
        rate = [100 * x["success_rate"] for x in xs]
        err = [[100 * (x["success_rate"] - x["ci95"][0]) for x in xs], [100 * (x["ci95"][1] - x["success_rate"]) for x in xs]]
        ax.errorbar(picks, rate, yerr=err, marker="o", capsize=3, color=colour, label=row)
    ax.set_xlabel("training picks")
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def read_benchmark(out: Path) -> dict[str, Any]:
    return read_json(out / "benchmark.json", BENCHMARK)


__all__ = [
    "CURVE_ROWS",
    "ROWS",
    "SUITES",
    "Row",
    "Suite",
    "TrainedRun",
    "clustered_interval",
    "learning_curve",
    "play",
    "pooled_interval",
    "read_benchmark",
    "summarise",
    "summary_tables",
]
