"""Episode write and read throughput for 640x480 RGB-D attempts.

    .venv/bin/python benchmarks/episode_io.py [--attempts 40] [--repeats 5]

Two kinds of frames: a clean synthetic render (like the simulator's) and the same with sensor-like
noise (like a real camera's, which compresses far less). Prints a Markdown table of medians.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from suction_data.episode import Attempt, DepthImage, EpisodeWriter, Frame, read_episode
from suction_data.synthetic import synthetic_attempts, synthetic_meta


def noisy(attempt: Attempt, rng: np.random.Generator) -> Attempt:
    f = attempt.frame
    rgb = np.clip(f.rgb.astype(np.int16) + rng.integers(-6, 7, f.rgb.shape), 0, 255).astype(np.uint8)
    mm = f.depth.data.astype(np.int32) + rng.integers(-2, 3, f.depth.data.shape)
    mm[rng.random(mm.shape) < 0.02] = 0  # missing readings
    depth = DepthImage(np.clip(mm, 0, 65535).astype(np.uint16), f.depth.unit)
    return replace(attempt, frame=Frame(rgb, depth, f.intrinsics, f.extrinsics, f.stamp_ns))


def measure(attempts: list[Attempt], compression: str, fsync: bool, repeats: int) -> dict[str, float]:
    writes, reads, sizes = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(-1, repeats):  # run -1 warms caches and is not counted
            path = Path(tmp) / f"bench-{r}.mcap"
            t0 = time.perf_counter()
            with EpisodeWriter(path, synthetic_meta(0), compression=compression, fsync=fsync) as w:
                for a in attempts:
                    w.write(a)
            t1 = time.perf_counter()
            episode = read_episode(path)
            t2 = time.perf_counter()
            assert len(episode.attempts) == len(attempts)
            if r < 0:
                continue
            writes.append((t1 - t0) / len(attempts))
            reads.append((t2 - t1) / len(attempts))
            sizes.append(path.stat().st_size / len(attempts))
    return {
        "write_ms": 1e3 * statistics.median(writes),
        "read_ms": 1e3 * statistics.median(reads),
        "kb": statistics.median(sizes) / 1e3,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--attempts", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    clean = list(synthetic_attempts(rng, args.attempts))
    frames = {"clean render": clean, "sensor noise": [noisy(a, rng) for a in clean]}
    raw_kb = (640 * 480 * 3 + 640 * 480 * 2) / 1e3
    print(f"{args.attempts} attempts x {args.repeats} repeats; raw RGB + 16-bit depth = {raw_kb:.0f} kB\n")
    print(
        "| frames | chunk compression | fsync | write ms/attempt | read ms/attempt | "
        "write+read attempts/s | kB/attempt |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, attempts in frames.items():
        for compression, fsync in (("zstd", False), ("zstd", True), ("lz4", False), ("none", False)):
            m = measure(attempts, compression, fsync, args.repeats)
            rate = 1e3 / (m["write_ms"] + m["read_ms"])
            print(
                f"| {name} | {compression} | {'yes' if fsync else 'no'} | {m['write_ms']:.1f} | "
                f"{m['read_ms']:.1f} | {rate:.0f} | {m['kb']:.0f} |"
            )


if __name__ == "__main__":
    main()
