"""How long the `suction` command takes to start (`import cli.main` in a fresh interpreter, which
is what every command, `--help` included, pays before it does anything).

    .venv/bin/python benchmarks/cli_start.py [--runs 5] [--tree OTHER_CHECKOUT ...]

Prints the median and range of wall seconds per tree (this checkout first), so that a baseline
checkout measured in the same run gives the ratio. The trees take turns, run by run, so that a load
that changes during the run (a training beside it) weighs on each alike.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def start_seconds(tree: Path) -> float:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import cli.main"], cwd=tree, env=env, check=True)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--tree", type=Path, nargs="*", default=[], help="other checkouts to compare")
    args = parser.parse_args()
    trees = [ROOT, *(t.resolve() for t in args.tree)]
    times: list[list[float]] = [[] for _ in trees]
    for _ in range(args.runs):
        for tree, t in zip(trees, times, strict=True):
            t.append(start_seconds(tree))
    base = statistics.median(times[0])
    print("| tree | median s | min-max s | median / this checkout's |\n|---|---|---|---|")
    for tree, t in zip(trees, times, strict=True):
        print(
            f"| {tree} | {statistics.median(t):.2f} | {min(t):.2f}-{max(t):.2f} | {statistics.median(t) / base:.2f} |"
        )


if __name__ == "__main__":
    main()
