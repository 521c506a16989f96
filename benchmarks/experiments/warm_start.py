"""SGPA-Net from scratch against a warm start, on a `suction learn` run's own data: what the loop's
``sgpa.warm_epochs`` would have trained in round R, next to what the run trained.

    .venv/bin/python benchmarks/experiments/warm_start.py RUN --round R --out DIR [--epochs 1 2]

For each N in ``--epochs`` this rebuilds the dataset of rounds 1..R (the same episodes, build and
split as the loop's, checked against the round's own training), starts from round R-1's SGPA-Net,
and trains N epochs with the run's SGPA settings into ``DIR/warm-N``, timing it. The run's own
round-R SGPA-Net is the from-scratch row. Score them all against the simulator at every point:

    .venv/bin/python benchmarks/experiments/point_truth.py score FRAMES --model scratch=RUN/rounds/rR/sgpa \\
        --model warm-1=DIR/warm-1 --model warm-2=DIR/warm-2 --max-slope 40 --max-planarity 1.5

Reruns resume: a finished training is read back. Prints Markdown.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

from suction_data.dataset import build_dataset, read_manifest
from suction_loop.config import from_toml
from suction_loop.learn import build_config, round_train_config
from suction_train.train import train


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--round", type=int, required=True, dest="round_", metavar="R")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--epochs", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    run, r = args.run, args.round_
    if r < 2:
        parser.error("--round must be 2 or later: round 1 has no previous SGPA-Net")
    config = from_toml(run / "learn.toml")
    scratch = run / "rounds" / f"r{r:02d}" / "sgpa"
    own = json.loads((scratch / "config.json").read_text())
    data = args.out / f"dataset-r{r:02d}"
    if not (data / "manifest.json").exists():
        eps = sorted(
            p for rr in range(1, r + 1) for p in (run / "rounds" / f"r{rr:02d}" / "collect").glob("*.mcap")
        )
        build_dataset(eps, data, build_config(config))
    counts = read_manifest(data)["counts"]
    if counts != own["dataset"]["counts"]:
        raise SystemExit(f"rebuilt dataset {counts} is not round {r}'s {own['dataset']['counts']}")
    seconds = {"scratch": sum(json.loads(x)["epoch_seconds"] for x in (scratch / "metrics.jsonl").open())}
    epochs = {"scratch": own["train"]["epochs"]}
    for n in args.epochs:
        folder = args.out / f"warm-{n}"
        sgpa_config = round_train_config(
            replace(config, sgpa=replace(config.sgpa, warm_epochs=n)), run, r, "sgpa"
        )
        t0 = time.perf_counter()
        train(data, folder, sgpa_config, preset=config.sgpa.preset)
        lines = [json.loads(x) for x in (folder / "metrics.jsonl").open()]
        seconds[f"warm-{n}"] = sum(x["epoch_seconds"] for x in lines)
        epochs[f"warm-{n}"] = n
        print(f"warm-{n}: {time.perf_counter() - t0:.0f} s in this call", flush=True)
    print()
    print(
        f"Round {r} of {run}: {counts['attempts_used']} picks, {sum(s['sgpa_rows'] for s in counts['per_split'].values())} rows"
    )
    print()
    print("| SGPA-Net | epochs | training seconds (sum of epochs) |")
    print("|---|---|---|")
    for name, s in seconds.items():
        print(f"| {name} | {epochs[name]} | {s:.0f} |")


if __name__ == "__main__":
    main()
