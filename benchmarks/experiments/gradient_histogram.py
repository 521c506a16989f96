"""The histogram behind the gradient relabelling threshold: the slope under the cup of held and
failed picks, from a dataset's SGPA shards (rotation 0, so each attempt counts once).

    .venv/bin/python benchmarks/experiments/gradient_histogram.py DATASET [--out docs/figures/gradient_histogram.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pyarrow.dataset as pads

from suction_data.dataset import read_manifest


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--out", type=Path, default=Path("docs/figures/gradient_histogram.png"))
    args = parser.parse_args()
    threshold = read_manifest(args.dataset)["build_config"]["gradient_threshold_deg"]
    t = pads.dataset(args.dataset / "sgpa", format="parquet").to_table(
        columns=["gradient_deg", "label_original", "rotation", "sim_outcome"], filter=pads.field("rotation") == 0
    )
    g = t.column("gradient_deg").to_numpy()
    held = t.column("label_original").to_numpy() == 1
    bins = np.arange(0, 92, 2.5).tolist()  # the same edges; hist is typed for a sequence, not an array
    fig, ax = plt.subplots(figsize=(7, 3.6), dpi=110)
    ax.hist(g[~held], bins=bins, alpha=0.6, label=f"failed ({(~held).sum()})", color="tab:red")
    ax.hist(g[held], bins=bins, alpha=0.7, label=f"held ({held.sum()})", color="tab:green")
    ax.axvline(threshold, color="k", ls="--", lw=1, label=f"threshold {threshold:g} deg")
    ax.set_xlabel("slope under the cup, 95th percentile (degrees)")
    ax.set_ylabel("attempts")
    ax.set_title("Gradient measure of held and failed picks")
    ax.legend()
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out)
    print(f"{len(g)} attempts, {held.sum()} held; figure: {args.out}\n")
    print("| threshold (deg) | held above (relabelled) | failed above | success rate at or below |")
    print("|---|---|---|---|")
    for thr in (15, 20, 25, 30, 35, 40, 50, 60):
        above = g > thr
        rate = held[~above].mean() if (~above).any() else float("nan")
        print(f"| {thr} | {held[above].sum()} ({held[above].mean() if above.any() else 0:.0%} of those above) | "
              f"{(~held)[above].sum()} | {rate:.1%} |")  # fmt: skip


if __name__ == "__main__":
    main()
