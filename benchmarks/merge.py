"""Merging datasets: samples per second, bytes written, and the time against a plain copy of the
same shard files (the floor a merge that is bound by the disk, not by Python, approaches).

    .venv/bin/python benchmarks/merge.py [--labs 3] [--episodes 40] [--attempts 25] [--repeats 5]

Builds LABS datasets of synthetic episodes once (in --work, reused when present), then, REPEATS
times each, in alternation: merges them into a new folder; copies the same shard files with
``shutil.copyfile`` (the kernel's copy, no hashing), with and without an fsync per file (the merge
fsyncs each shard, so that a completed merge survives a crash), and with fsync from 8 threads as
the merge copies. Prints Markdown with medians.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import statistics
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from suction_data.dataset import BuildConfig, build_dataset, read_manifest
from suction_data.dataset.share import merge_datasets
from suction_data.episode import EpisodeWriter
from suction_data.synthetic import synthetic_attempts, synthetic_meta


def make_lab(root: Path, lab: int, episodes: int, attempts: int) -> Path:
    ds = root / f"lab-{lab}"
    if (ds / "manifest.json").exists():
        return ds
    files = []
    for e in range(episodes):
        seed = lab * 10_000 + e
        path = root / "episodes" / f"lab{lab}-{e:04d}.mcap"
        path.parent.mkdir(parents=True, exist_ok=True)
        header = dataclasses.replace(synthetic_meta(seed), lab=f"lab-{lab}")
        with EpisodeWriter(path, header, overwrite=True) as writer:
            for attempt in synthetic_attempts(np.random.default_rng(seed), attempts):
                writer.write(attempt)
        files.append(path)
    build_dataset(files, ds, BuildConfig(), workers=os.cpu_count() or 1)
    return ds


def plain_copy(labs: list[Path], out: Path, fsync: bool, threads: int = 1) -> None:
    def one(job: tuple[Path, str]) -> None:
        lab, rel = job
        dst = out / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(lab / rel, dst)
        if fsync:
            fd = os.open(dst, os.O_RDONLY)
            os.fsync(fd)
            os.close(fd)

    jobs = [(lab, s["path"]) for lab in labs for s in read_manifest(lab)["shards"]]
    with ThreadPoolExecutor(threads) as pool:
        list(pool.map(one, jobs))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--labs", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--attempts", type=int, default=25)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--work", type=Path, default=Path("runs/bench-merge"))
    args = parser.parse_args()
    labs = [make_lab(args.work, lab, args.episodes, args.attempts) for lab in range(args.labs)]
    manifests = [read_manifest(lab) for lab in labs]
    size = sum(s["bytes"] for m in manifests for s in m["shards"])
    samples = sum(s["rows"] for m in manifests for s in m["shards"])
    shards = sum(len(m["shards"]) for m in manifests)
    times: dict[str, list[float]] = {"merge": [], "copy": [], "copy+fsync": [], "copy+fsync 8 threads": []}
    for r in range(args.repeats):
        for name in times:
            out = args.work / f"out-{name}-{r}"
            shutil.rmtree(out, ignore_errors=True)
            t0 = time.perf_counter()
            if name == "merge":
                merge_datasets(labs, out)
            else:
                plain_copy(labs, out, fsync="fsync" in name, threads=8 if "threads" in name else 1)
            times[name].append(time.perf_counter() - t0)
            shutil.rmtree(out)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(
        f"{args.labs} datasets, {shards} shards, {samples} samples "
        f"(SGPA rows + FRE frames), {size / 1e6:.0f} MB; medians of {args.repeats}\n"
    )
    print("| operation | seconds | MB/s | samples/s | x plain copy | x copy+fsync |")
    print("|---|---|---|---|---|---|")
    for name, t in med.items():
        print(
            f"| {name} | {t:.2f} | {size / 1e6 / t:.0f} | {samples / t:,.0f} | "
            f"{t / med['copy']:.2f} | {t / med['copy+fsync']:.2f} |"
        )


if __name__ == "__main__":
    main()
