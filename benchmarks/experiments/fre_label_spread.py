"""How much FRE-Net's labels tell the regions of a frame apart: per frame, how many of the 12
regions lie within ``--within`` of the frame's best label, from a `suction learn` run's FRE data.

    .venv/bin/python benchmarks/experiments/fre_label_spread.py RUN [RUN ...] [--round N] [--within 0.05]

A label that marks half the regions as about as good as the best leaves FRE-Net nothing to rank
by among them, and the two-step detector then picks a random good region. Reads round N's
``fre-data`` (default: the run's last trained round); prints Markdown.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pyarrow.dataset as pads

from suction_data.dataset import read_manifest
from suction_loop.learn import last_trained_round


def frame_labels(fre_data: Path) -> np.ndarray:
    """(frames, regions) labels of both splits."""
    table = pads.dataset(fre_data / "fre", format="parquet").to_table(columns=["labels"])
    return np.array([np.ravel(x) for x in table.column("labels").to_pylist()], dtype=np.float64)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--round", type=int, help="default: the run's last trained round")
    parser.add_argument("--within", type=float, default=0.05)
    args = parser.parse_args()
    print(
        f"| run | round | label | frames | median label | regions within {args.within:g} of the frame's best "
        "(mean of 12) | regions below 0.05 |\n|---|---|---|---|---|---|---|"
    )
    for run in args.runs:
        rd = run / "rounds" / f"r{args.round:02d}" if args.round else last_trained_round(run)
        labels = frame_labels(rd / "fre-data")
        near = (labels >= labels.max(axis=1, keepdims=True) - args.within).sum(axis=1)
        kind = read_manifest(rd / "fre-data")["build_config"]["fre_label"]
        print(
            f"| {run.name} | {rd.name} | {kind} | {len(labels)} | {np.median(labels):.2f} | {near.mean():.1f} "
            f"| {np.mean(labels < 0.05):.0%} |"
        )


if __name__ == "__main__":
    main()
