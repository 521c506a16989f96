"""Decision time as an evaluation records it: a trained run's two-step detector (its own detector
settings, its last round's networks) playing picks in the simulator on development scenes, per
precision and camera. Unlike ``detect.py`` (untrained networks, synthetic frames, one region
searched), a trained detector searches further regions when the first holds no good point, and
the time of each decision is what ``suction evaluate`` records (``decisions.json``).

    .venv/bin/python benchmarks/decision_time.py RUN --out DIR [--picks 50] [--seeds 3 4]
        [--precisions fp32 bf16] [--cameras d435-overhead d435-overhead-noisy] [--objects seen]

Each cell is ``suction evaluate --config RUN/learn.toml --set runtime.precision=P --camera C`` into
``DIR/P-C`` (rerun: the evaluations resume). The decisions of all seeds are pooled: median and
95th percentile of the whole decision and of each stage, and the success (which should not depend
on the precision). Run it with nothing else on the machine and ``OMP_NUM_THREADS`` set as the
detector will run; the CPU model and the thread count are written beside the figures in
``DIR/decision-time.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from machine import cpu_model

from suction_loop.benchmark import TrainedRun
from suction_loop.evaluate import evaluate_policies, ms_quantiles
from suction_loop.files import DECISIONS, read_json
from suction_loop.settings_file import detector_settings

STAGES = ("decide", "fre", "sgpa", "select")


def cell(run: TrainedRun, precision: str, camera: str, args: argparse.Namespace) -> dict:
    out = args.out / f"{precision}-{camera}"
    settings = detector_settings(run.path / "learn.toml", [f"runtime.precision={precision}", f"collect.camera={camera}",
                                                           f"collect.objects={args.objects}"])  # fmt: skip
    results = evaluate_policies([run.networks / "sgpa", run.networks / "fre"], ["two-step"], objects=args.objects,
                                picks=args.picks, seeds=args.seeds, out=out, settings=settings)  # fmt: skip
    seconds: list[float] = []
    stages: list[dict[str, float]] = []
    for record in sorted(out.glob("*/decisions.json")):
        saved = read_json(record, DECISIONS)
        seconds += saved["seconds"]
        stages += saved["stages"]
    ms = {"decide": ms_quantiles(seconds)}
    for stage in STAGES[1:]:
        ms[stage] = ms_quantiles([s[stage] for s in stages if stage in s])
    held = sum(r.successes for r in results)
    picks = sum(r.picks for r in results)
    return {
        "precision": precision, "camera": camera, "decisions": len(seconds), "picks": picks, "held": held,
        "ms": {k: v for k, v in ms.items() if v},
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--picks", type=int, default=50)
    ap.add_argument("--seeds", type=int, nargs="+", default=[3, 4])
    ap.add_argument("--precisions", nargs="+", default=["fp32", "bf16"])
    ap.add_argument("--cameras", nargs="+", default=["d435-overhead", "d435-overhead-noisy"])
    ap.add_argument("--objects", default="seen")
    args = ap.parse_args()
    run = TrainedRun.load(args.run)
    cells = [cell(run, p, c, args) for c in args.cameras for p in args.precisions]
    threads = os.environ.get("OMP_NUM_THREADS", "unset")
    doc = {"cpu": cpu_model(), "omp_threads": threads, "run": str(args.run), "networks": str(run.networks),
           "args": {k: str(v) for k, v in vars(args).items()}, "cells": cells}  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "decision-time.json").write_text(json.dumps(doc, indent=1) + "\n")
    print(f"{doc['cpu']}; OMP_NUM_THREADS={threads}; {run.networks}; {args.objects} objects, dev seeds {args.seeds}\n")
    print("| camera | precision | decisions | held / picks | decision ms (median / p95) | FRE ms | SGPA ms | select ms |")
    print("|---|---|---|---|---|---|---|---|")
    for c in cells:
        stages = " | ".join(_cell_text(c["ms"], k) for k in STAGES)
        print(f"| {c['camera']} | {c['precision']} | {c['decisions']} | {c['held']} / {c['picks']} | {stages} |")


def _cell_text(ms: dict[str, dict[str, float]], stage: str) -> str:
    return f"{ms[stage]['median']:.1f} / {ms[stage]['p95']:.1f}" if stage in ms else "-"


if __name__ == "__main__":
    main()
