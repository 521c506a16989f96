"""Benchmark of ``suction collect``: picks per second for 1 and 2 workers with the random policy,
and the success rate of random picking (the floor that learning must rise above).

    .venv/bin/python benchmarks/collect.py [--repeats 3] [--picks 100] [--rate-picks 600]

Prints a Markdown table; the numbers in docs/benchmarks.md come from this script.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time
from pathlib import Path

from machine import cpu_model

from sim_collect.catalog import load_catalog
from sim_collect.collector import CollectConfig, collect
from suction_loop.evaluate import wilson

CREATED = "2026-01-01T00:00:00+00:00"


def run(picks: int, workers: int, seed: int, objects: str) -> tuple[float, int, int, dict]:
    with tempfile.TemporaryDirectory() as tmp:
        config = CollectConfig(out=Path(tmp) / "run", picks=picks, objects=objects, seed=seed, workers=workers,
                               created=CREATED)  # fmt: skip
        start = time.perf_counter()
        result = collect(config)
        elapsed = time.perf_counter() - start
    return result.picks / elapsed, result.picks, result.successes, dict(result.outcomes)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--picks", type=int, default=100, help="picks per worker per speed run")
    ap.add_argument("--rate-picks", type=int, default=600, help="picks for each success-rate estimate")
    ap.add_argument("--objects", default="seen")
    args = ap.parse_args()
    for name in (args.objects, "unseen", "primitives"):
        load_catalog(name)  # first-use mesh processing is not part of the timing

    print(f"machine: {cpu_model()}, python {platform.python_version()}")
    print(f"\n| workers | picks/s (median of {args.repeats}) | picks/s per worker | runs |")
    print("|---|---|---|---|")
    for workers in (1, 2):
        speeds = [run(args.picks * workers, workers, 100 + r, args.objects)[0] for r in range(args.repeats)]
        med = statistics.median(speeds)
        print(f"| {workers} | {med:.2f} | {med / workers:.2f} | {', '.join(f'{s:.2f}' for s in speeds)} |")

    print("\n| objects | picks | success rate | 95 % CI (Wilson) | outcomes |")
    print("|---|---|---|---|---|")
    for objects in (args.objects, "unseen", "primitives"):
        n_picks = args.rate_picks if objects == args.objects else args.rate_picks // 2
        _, n, s, outcomes = run(n_picks, 1, 7, objects)
        lo, hi = wilson(s, n)
        ranked = ", ".join(f"{k} {v / n:.0%}" for k, v in sorted(outcomes.items(), key=lambda kv: -kv[1]))
        print(f"| {objects} | {n} | {s / n:.1%} | {lo:.1%} - {hi:.1%} | {ranked} |")


if __name__ == "__main__":
    main()
