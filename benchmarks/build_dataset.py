"""Dataset build throughput: SGPA samples (with the 16 rotations) and FRE frames per second.

    .venv/bin/python benchmarks/build_dataset.py [--attempts 1000] [--per-episode 50] [--repeats 3]

Builds from synthetic 640x480 episodes (written once, not timed). Times the build without a
scorer (SGPA patches, relabelling, rotations, FRE frame crops, Parquet) for 1 and 2 workers, then
FRE labelling of every frame with a numpy scorer (so the figure is the labelling machinery's own
cost, 3,468 patches a frame; a network's inference time comes on top, see the training benchmark).
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from suction_data.dataset import BuildConfig, build_dataset, label_fre_shards, read_manifest
from suction_data.dataset.point_rules import PointRules
from suction_data.synthetic import write_synthetic_episode

#: The build as measured before the point rules were one ``PointRules``: FRE labels under the
#: relabelling's 60-degree slope rule and the floor rule, the other rules off.
BUILD = BuildConfig(fre_rules=PointRules.off(max_slope_deg=60.0, floor_z=0.0))


class FlatnessScorer:
    """Good where the centre of the patch is flat: a cheap stand-in for SGPA-Net."""

    id = "bench-flatness"

    def __call__(self, rgb: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        c = depth_m[:, 10:22, 10:22]
        return (np.nanmax(c, axis=(1, 2)) - np.nanmin(c, axis=(1, 2)) < 0.004).astype(np.float32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--attempts", type=int, default=1000)
    parser.add_argument("--per-episode", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        n_eps = args.attempts // args.per_episode
        eps = [write_synthetic_episode(tmp_path / "eps" / f"ep-{i:03d}.mcap", args.per_episode, seed=i) for i in range(n_eps)]
        attempts = n_eps * args.per_episode
        print(f"{attempts} attempts in {n_eps} episodes of 640x480 RGB-D; medians of {args.repeats} runs\n")
        print("| stage | workers | seconds | rate |")
        print("|---|---|---|---|")
        for workers in (1, 2):
            times = []
            for r in range(args.repeats):
                out = tmp_path / f"ds-{workers}-{r}"
                t0 = time.perf_counter()
                build_dataset(eps, out, BUILD, workers=workers)
                times.append(time.perf_counter() - t0)
            rows = read_manifest(out)["counts"]
            sgpa = sum(s["sgpa_rows"] for s in rows["per_split"].values())
            t = statistics.median(times)
            print(f"| build (SGPA x16 + FRE crops) | {workers} | {t:.1f} | {attempts / t:.0f} attempts/s = {sgpa / t:.0f} SGPA samples/s |")
        fre_times = []
        for _ in range(args.repeats):
            out = tmp_path / "ds-1-0"
            manifest = read_manifest(out)
            for shard in (s for e in manifest["episodes"] for s in e["shards"]):
                shard.pop("label_model", None)
            t0 = time.perf_counter()
            frames = label_fre_shards(out, manifest, FlatnessScorer(), BUILD)
            fre_times.append(time.perf_counter() - t0)
        t = statistics.median(fre_times)
        print(f"| FRE labelling, numpy scorer | 1 | {t:.1f} | {frames / t:.1f} frames/s ({frames * 3468 / t:.0f} patches/s) |")
        shutil.rmtree(tmp_path / "eps")


if __name__ == "__main__":
    main()
