"""How long the `suction` command takes to start (`import cli.main` in a fresh interpreter, which
is what every command, `--help` included, pays before it does anything).

    .venv/bin/python benchmarks/cli_start.py [--runs 5] [--tree OTHER_CHECKOUT ...]

Prints the median and range of wall seconds per tree (this checkout first), so that a baseline
checkout measured in the same run gives the ratio.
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


def start_seconds(tree: Path, runs: int) -> list[float]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import cli.main"], cwd=tree, env=env, check=True)
        times.append(time.perf_counter() - t0)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--tree", type=Path, nargs="*", default=[], help="other checkouts to compare")
    args = parser.parse_args()
    print("| tree | median s | min-max s |\n|---|---|---|")
    for tree in [ROOT, *args.tree]:
        t = start_seconds(tree.resolve(), args.runs)
        print(f"| {tree} | {statistics.median(t):.2f} | {min(t):.2f}-{max(t):.2f} |")


if __name__ == "__main__":
    main()
