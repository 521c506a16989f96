"""Does a pick's label, spread to the points beside it on the same surface, teach SGPA-Net more
from the same picks? Scored against the simulator's truth and in picks, on development scenes.

    .venv/bin/python benchmarks/experiments/pick_spread.py RUN [RUN ...] --out DIR
        [--variants none spread3w0.25] [--frames 10] [--picks 20] [--cameras d435-overhead ...]

For each finished ``suction learn`` RUN, and each variant ``none`` or ``spreadRwW`` (radius R px,
weight W), with ``sN`` after it for the training seed moved by N, every step kept in ``DIR`` and skipped when rerun:

1. ``RUN/VARIANT/dataset``: ``suction build-dataset`` of every episode the run collected, as the
   run's own build splits them (by attempt, the same hash: the same validation picks), with
   ``--spread-radius R`` (FRE frames thinned: SGPA-Net is what is measured);
2. ``RUN/VARIANT/networks/sgpa``: SGPA-Net trained as the run's last round trained it
   (``round_train_config``: preset, epochs, class weights, augmentation, kept epoch) on that dataset,
   with ``spread_weight = W``; ``none`` is the same training without spread rows, so that the gap
   between it and the run's own network (``run``) shows what retraining alone moves;
3. the point-level score (``suction_loop.points``: AUC, chosen point, precision@10 against the
   simulator's checks at every point) of the ``learned`` row (no rule) and the ``default`` row (the
   run's rules) on ``--frames`` truth frames of the sealed benchmark's ``dev`` scenes for the run
   (``seeds.benchmark_dev_seed(seed)``; shared by every variant), per camera and object set;
4. ``--picks`` picks of the ``learned`` row there (the two-step detector with the run's FRE-Net).

Prints Markdown and writes ``DIR/pick-spread.json`` with the CPU model.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from machine import cpu_model

from sim_collect.camera import DEFAULT_CAMERA, NOISY_CAMERA
from suction_data.atomic import write_atomic
from suction_loop.benchmark import ROWS, TrainedRun, point_detector, row_policy, suite
from suction_loop.config import from_toml
from suction_loop.evaluate import PolicyResult, evaluate_policy
from suction_loop.learn import last_trained_round, loop_cup, round_train_config
from suction_loop.points import score_frame, truth_frames
from suction_loop.points import summarise as points_summary
from suction_loop.seeds import benchmark_dev_seed
from suction_train.train import train

SUITE = "demo"
POINT_ROWS = ("learned", "default")
VARIANT = re.compile(r"(none|spread(\d+)w([0-9.]+))(?:s(\d+))?")


def parse_variant(name: str) -> tuple[str, int, float, int]:
    """(the variant without its seed, radius, weight, training seed offset) of ``none`` or
    ``spreadRwW``, either with ``sN``."""
    m = VARIANT.fullmatch(name)
    if m is None:
        raise SystemExit(f"variant {name!r}: 'none' or 'spreadRwW' (spread3w0.25), then 'sN' for another seed")
    data, radius, weight, seed = m.groups()
    return data, int(radius or 0), float(weight or 1.0), int(seed or 0)


def build(run: Path, out: Path, radius: int) -> Path:
    if not (out / "manifest.json").is_file():
        episodes = sorted(str(p) for p in (run / "rounds").glob("r*/collect/*.mcap"))
        spread = ["--spread-radius", str(radius)] if radius else []
        subprocess.run([str(Path(sys.executable).parent / "suction"), "build-dataset", *episodes, "--out", str(out),
                        "--split-by", "attempt", "--fre-every", "1000", *spread], check=True)  # fmt: skip
    return out


def retrain(run: Path, dataset: Path, weight: float, seed: int, out: Path) -> float:
    """SGPA-Net as the run's last round trained it, on ``dataset``, its training seed moved by
    ``seed``; the seconds it took (0: done before)."""
    done = out / "result.json"
    if done.is_file():
        return 0.0
    config = from_toml(run / "learn.toml")
    r = int(last_trained_round(run).name[1:])
    cfg = round_train_config(config, run, r, "sgpa")
    cfg = replace(cfg, spread_weight=weight, seed=cfg.seed + seed)
    t0 = time.perf_counter()
    train(dataset, out, cfg, preset=config.sgpa.preset)
    seconds = time.perf_counter() - t0
    done.write_text(json.dumps({"seconds": seconds, "spread_weight": weight, "seed": cfg.seed}))
    return seconds


def networks(run: Path, folder: Path | None) -> TrainedRun:
    """The run as the benchmark plays it: its last round's networks, or (``folder``) the SGPA-Net
    trained in ``folder/sgpa`` beside a copy of the round's FRE-Net."""
    own = last_trained_round(run)
    if folder is not None and not (folder / "fre").exists():
        shutil.copytree(own / "fre", folder / "fre", ignore=shutil.ignore_patterns("last.*"))
    return TrainedRun(run, from_toml(run / "learn.toml"), own if folder is None else folder)


def score(t: TrainedRun, frames_root: Path, camera: str, objects: str, n: int, out: Path) -> dict[str, Any]:
    """Each point row's per-frame scores (kept in ``out``)."""
    path = out / "points.json"
    if path.is_file():
        return json.loads(path.read_text())
    s = suite(SUITE)
    frames = truth_frames(frames_root / t.path.name / camera / objects, objects=objects, camera=camera,
                          scenes=benchmark_dev_seed(t.seed), frames=n, cup=loop_cup(t.config),
                          rearrange_every=s.rearrange_every)  # fmt: skip
    doc = {row: [score_frame(point_detector(ROWS[row], t), f) for f in frames] for row in POINT_ROWS}
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(path, (json.dumps(doc) + "\n").encode())
    return doc


def picks(t: TrainedRun, camera: str, objects: str, n: int, out: Path) -> PolicyResult:
    done = out / "result.json"
    if done.is_file():
        return PolicyResult.from_json(json.loads(done.read_text()))
    s = suite(SUITE)
    row = ROWS["learned"]
    result = evaluate_policy(row_policy(row, t), row.policy, objects=objects, picks=n, seed=t.seed, out=out / "episodes",
                             cup=loop_cup(t.config), camera=camera, scenes=benchmark_dev_seed(t.seed),
                             rearrange_every=s.rearrange_every)  # fmt: skip
    done.write_text(json.dumps(result.to_json(), indent=1, sort_keys=True))
    return result


def pct(x: float | None) -> str:
    return "-" if x is None else f"{x:.1%}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--variants", nargs="+", default=["none", "spread3w0.25"])
    parser.add_argument("--frames", type=int, default=10)
    parser.add_argument("--picks", type=int, default=20)
    parser.add_argument("--cameras", nargs="+", default=[DEFAULT_CAMERA, NOISY_CAMERA])
    parser.add_argument("--objects", nargs="+", default=["seen", "unseen", "warehouse"])
    args = parser.parse_args()
    variants = {v: parse_variant(v) for v in args.variants}
    per: dict[tuple[str, str, str, str], list[list[dict[str, Any]]]] = {}
    held: dict[tuple[str, str, str], list[PolicyResult]] = {}
    trained: dict[str, dict[str, Any]] = {}
    for run in args.runs:
        models: dict[str, Path | None] = {"run": None}
        for name, (data, radius, weight, seed) in variants.items():
            folder = args.out / run.name / name
            # A variant of another training seed trains on its seed-0 variant's dataset.
            dataset = build(run, args.out / run.name / data / "dataset", radius)
            seconds = retrain(run, dataset, weight, seed, folder / "networks" / "sgpa")
            counts = json.loads((dataset / "manifest.json").read_text())["counts"]["per_split"]["train"]
            trained[f"{run.name}/{name}"] = {"seconds": seconds, "train": counts}
            models[name] = folder / "networks"
        for name, nets in models.items():
            t = networks(run, nets)
            for camera in args.cameras:
                for objects in args.objects:
                    where = args.out / run.name / name / camera / objects
                    scores = score(t, args.out / "frames", camera, objects, args.frames, where)
                    for row in POINT_ROWS:
                        per.setdefault((name, camera, objects, row), []).append(scores[row])
                    if args.picks:
                        held.setdefault((name, camera, objects), []).append(picks(t, camera, objects, args.picks, where))
                    print(f"{run.name} {name} {camera} {objects} scored", flush=True)
    rng = np.random.default_rng(0)
    lines = []
    for (name, camera, objects, row), runs in per.items():
        line = {"variant": name, "camera": camera, "objects": objects, "row": row, **points_summary(runs, rng)}
        if row == "learned" and (name, camera, objects) in held:
            results = held[(name, camera, objects)]
            n, k = sum(r.picks for r in results), sum(r.successes for r in results)
            line["picks"], line["held"] = n, k
        lines.append(line)
    doc = {"cpu": cpu_model(), "runs": [str(r) for r in args.runs], "variants": args.variants, "frames": args.frames,
           "picks": args.picks, "trained": trained, "lines": lines}  # fmt: skip
    write_atomic(args.out / "pick-spread.json", (json.dumps(doc, indent=1, sort_keys=True) + "\n").encode())
    print(f"\n{doc['cpu']}; {len(args.runs)} runs, {args.frames} truth frames a run, camera and object set\n")
    print("| variant | camera | objects | row | AUC (95 % CI) | chosen passes | precision@10 | picks held |")
    print("|---|---|---|---|---|---|---|---|")
    for x in lines:
        ci = x.get("auc_ci95") or (float("nan"), float("nan"))
        auc = "-" if x["auc"] is None else f"{x['auc']:.3f} ({ci[0]:.3f}-{ci[1]:.3f})"
        held_s = f"{x['held'] / x['picks']:.1%} ({x['held']}/{x['picks']})" if x.get("picks") else "-"
        print(f"| {x['variant']} | {x['camera']} | {x['objects']} | {x['row']} | {auc} | {pct(x['chosen'])} | "
              f"{pct(x['precision_at_10'])} | {held_s} |")  # fmt: skip


if __name__ == "__main__":
    main()
