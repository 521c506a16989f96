"""How well FRE-Nets rank regions in scenes they were never trained on: the exact FRE label of
every region of every frame of a finished run's final tests, against the region each FRE-Net
ranks first. No picks: the same frames for every FRE-Net, so the ranking is the only difference.

    .venv/bin/python benchmarks/experiments/fre_transfer.py RUN --out DIR [--fre FRE_RUN ...]
        [--objects seen unseen] [--frames N] [--round R --frames-from tests]

FRE_RUN: FRE-Net run folders (`suction train fre`, or `benchmarks/experiments/fre_labels.py`'s variants),
or several joined by `+` to average their scores (an ensemble); the run's own last FRE-Net
without ``--fre``.

The exact labels are those FRE-Net is trained to predict (the run's `fre.label` and point rules),
computed by the run's last SGPA-Net (round R's with --round) on all 12 regions with the
detector's rules, once per frame and cached in DIR. The frames are the run's final two-step test
episodes (scenes of seed FINAL_SEED, never trained on), or with `--frames-from tests` the round
tests' episodes of every round so far (their scenes are never trained on either), which a run
still in progress already has. For each FRE-Net: the mean label of its first region, of the best
region and of all regions (a random region), its gain (first - mean) / (best - mean), and how
often its first three regions hold the best one; then each FRE-Net's first-region label against
the first FRE-Net's on the same frames, with a 95 % bootstrap interval. Prints Markdown.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TypedDict

import numpy as np
from regions import LabelRanked

from suction_data.dataset.manifest import write_atomic
from suction_data.episode import read_episode
from suction_data.geometry import region_candidates
from suction_loop.config import from_toml
from suction_loop.learn import last_trained_round, loop_cup
from suction_train.checkpoint import load_run
from suction_train.detector import TwoStepDetector


def test_frames(run: Path, side: str, limit: int | None, source: str = "final") -> list:
    """(rgb, depth in metres, intrinsics, extrinsics, regions) of the run's final two-step test,
    or of its round tests (seen objects only)."""
    frames = []
    paths = (
        sorted((run / "final" / side / "two-step").glob("*.mcap"))
        if source == "final"
        else sorted((run / "rounds").glob("r*/test/*.mcap"))
    )
    for path in paths:
        episode = read_episode(path)
        if episode.meta.bin_roi is None:  # the loop's episodes always carry one
            raise SystemExit(f"{path}: no bin_roi in its metadata, so its regions are unknown")
        regions = region_candidates(episode.meta.bin_roi)
        for a in episode.attempts:
            f = a.frame
            frames.append((f.rgb, f.depth.metres(), f.intrinsics, f.extrinsics, regions))
    return frames[:limit]


def exact_labels(run: Path, rd: Path, out: Path, name: str, frames: list) -> np.ndarray:
    """(frames, 12) labels by round ``rd``'s SGPA-Net, computed once and cached in ``out`` (JSON)."""
    cache = out / f"labels-{name}-{rd.name}-{len(frames)}.json"
    if cache.exists():
        return np.asarray(json.loads(cache.read_text())["labels"], np.float32)
    config = from_toml(run / "learn.toml")
    (fre, _), (sgpa, _) = load_run(rd / "fre"), load_run(rd / "sgpa")
    labeller = LabelRanked(fre, sgpa, config.fre.label, config.fre.point_rules, config.detector,
                           cup_diameter_mm=loop_cup(config).diameter_mm)  # fmt: skip
    labels = []
    for rgb, depth, k, extrinsics, regions in frames:
        labeller._camera = (k, extrinsics)
        noisy = labeller.score_regions(rgb, depth, regions)  # with a tie-break below 1e-6
        labels.append(np.round(noisy, 5).tolist())
    write_atomic(cache, json.dumps({"run": str(run), "labels": labels}).encode())
    return np.asarray(labels, np.float32)


class Ranking(TypedDict):
    frames: int
    first: float
    best: float
    mean: float
    gain: float
    top3_holds_best: float
    per_frame: np.ndarray


def ranking(fre_run: Path, sgpa_run: Path, run: Path, frames: list, labels: np.ndarray) -> Ranking:
    """``fre_run``: one FRE-Net run folder, or several joined by ``+``, whose scores are averaged
    (an ensemble)."""
    config = from_toml(run / "learn.toml")
    cup_mm = loop_cup(config).diameter_mm
    dets = [
        TwoStepDetector.from_runs(Path(f), sgpa_run, config.detector, cup_diameter_mm=cup_mm)
        for f in str(fre_run).split("+")
    ]
    first, top3 = [], []
    for (rgb, depth, _k, _e, regions), lab in zip(frames, labels, strict=True):
        scores = np.mean([d.score_regions(rgb, depth, regions) for d in dets], axis=0)
        order = np.argsort(-scores, kind="stable")
        first.append(lab[order[0]])
        top3.append(lab[order[:3]].max() >= lab.max() - 1e-4)
    best, mean = labels.max(axis=1).mean(), labels.mean(axis=1).mean()
    f = float(np.mean(first))
    return {"frames": len(frames), "first": f, "best": float(best), "mean": float(mean),
            "gain": (f - mean) / (best - mean) if best > mean else float("nan"),
            "top3_holds_best": float(np.mean(top3)), "per_frame": np.asarray(first)}  # fmt: skip


def paired_ci(
    a: np.ndarray, b: np.ndarray, rng: np.random.Generator, n: int = 10_000
) -> tuple[float, float, float]:
    """Mean of ``b - a`` over the same frames, with a 95 % bootstrap interval over frames."""
    d = b - a
    means = d[rng.integers(0, len(d), (n, len(d)))].mean(axis=1)
    return float(d.mean()), float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--fre", type=Path, nargs="+", help="FRE-Net run folders (default: the run's own)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--objects", nargs="+", choices=("seen", "unseen"), default=["seen", "unseen"])
    parser.add_argument("--frames", type=int, help="at most this many frames per side")
    parser.add_argument("--round", type=int, help="the networks of this round (default: the last trained)")
    parser.add_argument("--frames-from", choices=("final", "tests"), default="final")
    args = parser.parse_args()
    rd = args.run / "rounds" / f"r{args.round:02d}" if args.round else last_trained_round(args.run)
    sgpa_run = rd / "sgpa"
    fre_runs = args.fre or [rd / "fre"]
    sides = args.objects if args.frames_from == "final" else ["seen"]
    print("| FRE-Net | objects | frames | first / best / mean label | gain | first three hold the best |")
    print("|---|---|---|---|---|---|")
    for side in sides:
        frames = test_frames(args.run, side, args.frames, args.frames_from)
        labels = exact_labels(args.run, rd, args.out, f"{args.frames_from}-{side}", frames)
        results = []
        for fre_run in fre_runs:
            r = ranking(fre_run, sgpa_run, args.run, frames, labels)
            results.append(r)
            print(
                f"| {fre_run} | {side} | {r['frames']} | {r['first']:.3f} / {r['best']:.3f} / {r['mean']:.3f} "
                f"| {r['gain']:.0%} | {r['top3_holds_best']:.0%} |",
                flush=True,
            )
        for fre_run, r in zip(fre_runs[1:], results[1:], strict=True):
            d, lo, hi = paired_ci(results[0]["per_frame"], r["per_frame"], np.random.default_rng(0))
            print(
                f"\n{fre_run} against {fre_runs[0]} ({side}): first-region label {d:+.3f} (95 % CI {lo:+.3f} to {hi:+.3f})"
            )


if __name__ == "__main__":
    main()
