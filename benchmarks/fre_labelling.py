"""FRE labelling with a trained SGPA-Net on real frames: scoring only the points the geometric
rules allow (what ``score_regions`` does) against scoring all 3,468 points of a frame and
applying the rules afterwards (what it did before dataset format 1.3), in the same run.

    .venv/bin/python benchmarks/fre_labelling.py FRE_DATASET SGPA_RUN [--frames 30] [--repeats 3]

FRE_DATASET is a built dataset with FRE frames and camera calibrations (a `suction learn`
round's ``fre-data``, or any ``suction build-dataset`` output); SGPA_RUN the SGPA training run
that labels them. For a fully convolutional SGPA-Net (``sgpa-dense``) a third row scores the
allowed points as patches, against the windows its scorer uses (``dense_scoring``). Prints a Markdown table of medians over the repeats, the share of points the
rules rule out, and the largest label difference between the two ways (0 unless the network's
float rounding depends on the batch).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import torch

from suction_data.dataset import BuildConfig, read_manifest
from suction_data.dataset.build import decode_fre_frame, point_rules_for
from suction_data.dataset.fre import FrameCrop, region_labels, score_regions
from suction_data.geometry import PixelBox, grid_points
from suction_train.scorer import SGPAScorer

RuleOut = Callable[[np.ndarray, np.ndarray], np.ndarray]
Frame = tuple[FrameCrop, np.ndarray, list[PixelBox], RuleOut | None]


def frames(root: Path, limit: int) -> list[Frame]:
    manifest = read_manifest(root)
    config = BuildConfig.from_json(manifest["build_config"])
    out: list[Frame] = []
    for entry in manifest["episodes"]:
        rules = point_rules_for(config, entry)
        for shard in (s for s in entry["shards"] if s["kind"] == "fre"):
            cols = pq.read_table(root / shard["path"]).to_pydict()
            for j in range(len(cols["roi"])):
                crop, depth_m, regions = decode_fre_frame(cols, j, config.depth_unit)
                rule_out = None if rules is None else partial(rules, origin=crop.origin)
                out.append((crop, depth_m, regions, rule_out))
                if len(out) == limit:
                    return out
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("sgpa", type=Path)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    todo = frames(args.dataset, args.frames)
    if not todo or any(f[3] is None for f in todo):
        raise SystemExit("the dataset needs FRE frames with camera calibrations (format 1.2 or later)")
    scorer = SGPAScorer(args.sgpa)
    kw: dict[str, Any] = dict(grid=17, patch=32, good_threshold=0.5, label="best-point")
    # Which points the rules rule out, and the labels of scoring everything first.
    ruled = []
    for crop, depth, regions, rule_out in todo:
        _, _, s = score_regions(crop, depth, regions, scorer, rule_out=rule_out, **kw)
        ruled.append(np.isnan(s).mean())

    def allowed_only() -> list[np.ndarray]:
        return [score_regions(c, d, r, scorer, rule_out=ro, **kw)[0] for c, d, r, ro in todo]

    def everything() -> list[np.ndarray]:
        labels = []
        for crop, depth, regions, rule_out in todo:
            _, _, scores = score_regions(crop, depth, regions, scorer, **kw)  # no rule_out: all scored
            assert rule_out is not None  # main stops on a frame without rules
            ou, ov = crop.origin
            points = np.concatenate([grid_points(r, 17) for r in regions]) - np.array([ou, ov])
            allowed = ~rule_out(depth, points).reshape(scores.shape)
            labels.append(region_labels(scores, allowed, 0.5, "best-point")[0])
        return labels

    class Patches:
        """The same network given patches only (no ``at_points``)."""

        id = scorer.id

        def __call__(self, rgb: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
            return scorer(rgb, depth_m)

    def as_patches() -> list[np.ndarray]:
        return [score_regions(c, d, r, Patches(), rule_out=ro, **kw)[0] for c, d, r, ro in todo]

    ways: list[tuple[str, Callable[[], list[np.ndarray]]]] = [
        ("all points, rules after (before 1.3)", everything),
        ("allowed points only", allowed_only),
    ]
    if scorer.stride is not None:
        ways[1] = ("allowed points only, in windows", allowed_only)
        ways.append(("allowed points only, as patches", as_patches))
    times: dict[str, list[float]] = {name: [] for name, _ in ways}
    results = {}
    for _ in range(args.repeats):
        for name, fn in ways:
            t0 = time.perf_counter()
            results[name] = fn()
            times[name].append(time.perf_counter() - t0)
    diff = max(float(np.abs(a - b).max()) for labels in zip(*results.values(), strict=True) for a in labels for b in labels)
    base = statistics.median(times["all points, rules after (before 1.3)"])
    print(f"{len(todo)} frames, {args.repeats} repeats, torch threads {torch.get_num_threads()}, "
          f"precision {'bf16' if scorer.rt.bf16 else 'fp32'}; points ruled out: {np.mean(ruled):.1%} "
          f"(frames {min(ruled):.0%} - {max(ruled):.0%}); largest label difference {diff:.2e}\n")  # fmt: skip
    print("| FRE labelling | median s | frames/s | speed-up |\n|---|---|---|---|")
    for name, ts in times.items():
        t = statistics.median(ts)
        print(f"| {name} | {t:.2f} | {len(todo) / t:.2f} | {base / t:.2f}x |")


if __name__ == "__main__":
    main()
