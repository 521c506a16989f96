"""How often a run's two-step final picks came from FRE-Net's first region, and how often those
held, against the picks the detector took from a later region (its fallback).

    .venv/bin/python benchmarks/experiments/fre_first_region.py RUN [RUN ...] [--round R] [--objects seen unseen]

Each recorded frame of ``RUN/final/OBJECTS/two-step`` is scored again by round R's FRE-Net (the
last trained round by default, the networks the final test used); a pick whose region is not
FRE-Net's highest-scoring one came from the fallback (between exactly tied regions, which the
detector orders at random, the first counts as FRE-Net's). Prints Markdown, one row per run and side.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from suction_data.episode import read_episode
from suction_data.geometry import region_candidates
from suction_loop.learn import last_trained_round
from suction_train.detector import TwoStepDetector


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--round", type=int, help="the last trained round by default")
    parser.add_argument("--objects", nargs="+", default=["seen", "unseen"], choices=["seen", "unseen"])
    args = parser.parse_args()
    print("| run | objects | picks | FRE-Net's first region (held) | a later region (held) |")
    print("|---|---|---|---|---|")
    for run in args.runs:
        rd = last_trained_round(run) if args.round is None else run / "rounds" / f"r{args.round:02d}"
        det = TwoStepDetector.from_runs(rd / "fre", rd / "sgpa")
        for side in args.objects:
            counts = {"first": [0, 0], "later": [0, 0]}
            for path in sorted((run / "final" / side / "two-step").glob("*.mcap")):
                episode = read_episode(path)
                if episode.meta.bin_roi is None:
                    raise SystemExit(f"{path} records no bin region (bin_roi): not a final-test episode")
                regions = region_candidates(episode.meta.bin_roi)
                for a in episode.attempts:
                    top = int(np.argmax(det.score_regions(a.frame.rgb, a.frame.depth.metres(), regions)))
                    key = "first" if a.action.region_index == top else "later"
                    counts[key][0] += 1
                    counts[key][1] += int(a.vacuum.held)
            n = counts["first"][0] + counts["later"][0]
            print(f"| {run} | {side} | {n} | {counts['first'][0]} ({counts['first'][1]}) | "
                  f"{counts['later'][0]} ({counts['later'][1]}) |")  # fmt: skip


if __name__ == "__main__":
    main()
