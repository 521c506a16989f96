"""Where FRE-Net starts and which frames it learns from, scored on scenes it never saw: how often
the region it ranks first holds a point the detector may take.

    .venv/bin/python benchmarks/experiments/fre_start.py RUN [RUN ...] --out DIR [--round R]
        [--frames recent spread] [--init scratch sgpa] [--loss bce rank] [--seeds 0 1 2]
        [--objects seen unseen]

For each run, FRE-Net is trained again on round R's frames (the last trained round by default),
chosen as the loop's ``fre.frames`` would choose them (the run's own FRE data for its own
``fre.frames``, the other labelled by the round's SGPA-Net in DIR: ``fre_frames.py``'s variants), from random
weights or from the round's SGPA-Net (``fre.init``; ``suction_train.checkpoint.sgpa_to_fre``),
with FRE-Net's loss (``TrainConfig.fre_loss``; the run's own by default), with each training seed
and the run's other settings (training seed 0 in the run's own frames, start and loss is the run's
own FRE-Net). Each FRE-Net then ranks the 12 regions of
every frame of the run's final two-step test (seed ``FINAL_SEED``'s scenes, never trained on),
whose exact labels (the run's label and the detector's point rules, by the round's SGPA-Net) are
computed once and cached in DIR as ``fre_transfer.py`` does. A region *holds a point* when its
label is above the detector's good threshold (for best-point labels: SGPA-Net calls a point the
rules allow good). Printed per run, side and variant: that share for FRE-Net's first region (a
mean over training seeds, each seed's in brackets), for a random region, and for the best; and of
the first regions that hold none, the share where the rules allow no point at all. Then the
variants pooled over runs. Reruns resume: trained FRE-Nets are read back from DIR. Prints Markdown.
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np
from fre_frames import trained, variant_data
from fre_transfer import exact_labels, test_frames

from suction_loop.config import from_toml
from suction_loop.learn import build_config, last_trained_round, loop_cup
from suction_train.detector import TwoStepDetector


def first_regions(fre: Path, sgpa: Path, run: Path, frames: list) -> np.ndarray:
    """(frames,) index of the region ``fre`` ranks first in each frame."""
    config = from_toml(run / "learn.toml")
    det = TwoStepDetector.from_runs(fre, sgpa, config.detector, cup_diameter_mm=loop_cup(config).diameter_mm)
    return np.array(
        [int(np.argmax(det.score_regions(rgb, depth, regions))) for rgb, depth, _k, _e, regions in frames]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--round", type=int, help="the last trained round by default")
    parser.add_argument("--frames", nargs="+", choices=("recent", "spread"), default=["recent", "spread"])
    parser.add_argument("--init", nargs="+", choices=("scratch", "sgpa"), default=["scratch", "sgpa"])
    parser.add_argument("--loss", nargs="+", choices=("bce", "mse", "rank"), help="the run's own by default")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--objects", nargs="+", choices=("seen", "unseen"), default=["seen", "unseen"])
    args = parser.parse_args()
    pooled: dict[tuple[str, str, str], list[float]] = {}
    print("| run | objects | frames | FRE-Net's frames, start | first region holds a point (per seed) "
          "| random region | best region | first-region misses with no point allowed |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for run in args.runs:
        rd = last_trained_round(run) if args.round is None else run / "rounds" / f"r{args.round:02d}"
        r = int(rd.name[1:])
        config = from_toml(run / "learn.toml")
        good_threshold = build_config(config).fre_good_threshold
        cache = args.out / run.name
        cache.mkdir(parents=True, exist_ok=True)
        sides = {}
        for side in args.objects:
            frames = test_frames(run, side, None)
            sides[side] = (frames, exact_labels(run, rd, cache, f"final-{side}", frames))
        for choice in args.frames:
            data = variant_data(run, r, choice, cache)[0]
            for init, loss in itertools.product(args.init, args.loss or [None]):
                nets = [trained(run, r, choice, data, cache, s, init, loss) for s in args.seeds]
                for side, (frames, labels) in sides.items():
                    holds = labels > good_threshold
                    rows = np.arange(len(frames))
                    per_seed, misses, empty = [], 0, 0
                    for fre in nets:
                        first = first_regions(fre, rd / "sgpa", run, frames)
                        per_seed.append(float(holds[rows, first].mean()))
                        miss = ~holds[rows, first]
                        misses += int(miss.sum())
                        empty += int((labels[rows, first][miss] <= 1e-6).sum())
                    mean = float(np.mean(per_seed))
                    start = init if loss is None else f"{init}, {loss}"
                    pooled.setdefault((side, choice, start), []).append(mean)
                    seeds = ", ".join(f"{v:.1%}" for v in per_seed)
                    print(f"| {run.name if run.name.startswith('seed') else run} | {side} | {len(frames)} | "
                          f"{choice}, {start} | {mean:.1%} ({seeds}) | {holds.mean():.1%} | "
                          f"{holds.any(axis=1).mean():.1%} | {empty}/{misses} |", flush=True)  # fmt: skip
    print(
        "\n| objects | FRE-Net's frames, start | first region holds a point, mean over runs |\n|---|---|---|"
    )
    for (side, choice, init), values in pooled.items():
        print(f"| {side} | {choice}, {init} | {np.mean(values):.1%} ({len(values)} runs) |")


if __name__ == "__main__":
    main()
