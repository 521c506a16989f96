"""The same collection timed with the code of two or more checkouts, in turn, in one run: a
before-and-after of a change to the collector on one machine.

    .venv/bin/python benchmarks/collect_trees.py --tree old=/tmp/old --tree new=. \
        [--picks 60] [--workers 1,2] [--repeats 3] [--out FILE]

Each checkout's collection runs in a fresh interpreter with that checkout first on
``PYTHONPATH`` (the same virtual environment for all), timed around ``collect`` (imports left
out); the checkouts take turns within each repeat so that a change in the machine's load falls
on all of them. Prints medians and writes JSON beside the CPU model.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from machine import cpu_model

_ONE = r"""
import sys, tempfile, time
from pathlib import Path
from sim_collect.collector import CollectConfig, collect
out = Path(tempfile.mkdtemp()) / "c"
t0 = time.perf_counter()
r = collect(CollectConfig(out=out, picks=int(sys.argv[1]), objects="seen", seed=3, workers=int(sys.argv[2]),
                          rearrange_every=10, created="2026-01-01T00:00:00+00:00"))
print(time.perf_counter() - t0, r.picks)
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tree", action="append", required=True, help="NAME=PATH of a checkout")
    ap.add_argument("--picks", type=int, default=60)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    trees = dict(t.split("=", 1) for t in args.tree)
    seconds: dict[str, list[float]] = {}
    for _ in range(args.repeats):
        for workers in args.workers.split(","):
            for name, tree in trees.items():
                env = {**os.environ, "PYTHONPATH": str(Path(tree).resolve())}
                proc = subprocess.run([sys.executable, "-c", _ONE, str(args.picks), workers], env=env, cwd=tree,
                                      capture_output=True, text=True, check=True)  # fmt: skip
                took, picks = proc.stdout.split()[-2:]
                if int(picks) != args.picks:
                    raise SystemExit(f"{name} made {picks} picks, not {args.picks}")
                seconds.setdefault(f"{name} x{workers}", []).append(float(took))
                print(f"{name} x{workers}: {float(took):.1f} s", flush=True)
    print(f"\n{cpu_model()}; {args.picks} picks, medians of {args.repeats}\n")
    print("| checkout | workers | median s | runs s |\n|---|---|---|---|")
    for key, runs in seconds.items():
        name, workers = key.rsplit(" x", 1)
        print(f"| {name} | {workers} | {statistics.median(runs):.1f} | {', '.join(f'{x:.1f}' for x in runs)} |")
    if args.out:
        doc = {"cpu": cpu_model(), "args": vars(args) | {"out": str(args.out)}, "seconds": seconds}
        args.out.write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
