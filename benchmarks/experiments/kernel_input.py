"""Where the learned detector (no rule) chooses its point: the kernel E over the binary map of good
points (the paper's), over their probabilities (``detector.kernel_input = "probability"``), the most
probable point (``kernel = "point"``) or the deepest point of the good area (``"distance"``), judged
by the simulator's truth on the sealed benchmark's development scenes.

    .venv/bin/python benchmarks/experiments/kernel_input.py RUN [RUN ...] --frames-dir DIR --out FILE
        [--frames 10] [--cameras d435-overhead ...] [--objects seen unseen warehouse]
        [--picks N --picks-dir DIR]

Each finished ``suction learn`` RUN's last SGPA-Net, over the whole bin (``full-coverage``) with
the ``learned`` row's rules (the bin's floor and walls), on ``--frames`` truth frames a run, camera
and object set of the benchmark's ``dev`` scenes (``seeds.benchmark_dev_seed``), kept in
``DIR/RUN/CAMERA/OBJECTS`` (``pick_spread.py``'s ``DIR/frames`` holds the same ones: given it,
nothing is played again). Per variant: the share of frames whose chosen point passes the checks,
with its interval over runs and frames. With ``--picks N``, the ``learned`` row (two-step, the
run's FRE-Net) also makes N picks a run, camera and object set on the same development scenes with
the kernel E over each input (``PICK_VARIANTS``), kept in ``DIR/RUN/CAMERA/OBJECTS/VARIANT`` (rerun:
read back): success pooled over runs, with Wilson's interval over picks and the benchmark's
bootstrap over runs and arrangements, whichever is wider. Writes ``FILE`` (JSON, with the CPU
model) and prints Markdown.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from machine import cpu_model

from sim_collect.camera import DEFAULT_CAMERA, NOISY_CAMERA
from suction_data.atomic import write_atomic
from suction_loop.benchmark import ROWS, TrainedRun, pooled_interval, row_policy, suite
from suction_loop.evaluate import PolicyResult, evaluate_policy
from suction_loop.learn import loop_cup
from suction_loop.points import FP32, score_frame, truth_frames
from suction_loop.points import summarise as points_summary
from suction_loop.seeds import benchmark_dev_seed
from suction_train.detector import TwoStepDetector

#: (kernel, kernel_input) by the name printed.
VARIANTS = {"E": ("symmetric", "good"), "E-probability": ("symmetric", "probability"), "point": ("point", "good"),
            "distance": ("distance", "good")}  # fmt: skip
#: The variants played in picks: the kernel E over either input (the point kernel is the same over both).
PICK_VARIANTS = ("E", "E-probability")


def play_picks(t: TrainedRun, variant: str, camera: str, objects: str, n: int, out: Path) -> PolicyResult:
    """``n`` picks of the ``learned`` row with ``variant``'s kernel on the run's dev scenes (kept in ``out``)."""
    done = out / "result.json"
    if done.is_file():
        return PolicyResult.from_json(json.loads(done.read_text()))
    s, learned = suite("demo"), ROWS["learned"]
    kern, on = VARIANTS[variant]
    row = replace(learned, detector=lambda c: replace(learned.detector(c), kernel=kern, kernel_input=on))  # type: ignore[misc]
    result = evaluate_policy(row_policy(row, t), row.policy, objects=objects, picks=n, seed=t.seed, out=out / "episodes",
                             cup=loop_cup(t.config), camera=camera, scenes=benchmark_dev_seed(t.seed),
                             rearrange_every=s.rearrange_every)  # fmt: skip
    write_atomic(done, (json.dumps(result.to_json(), indent=1, sort_keys=True) + "\n").encode())
    return result


def picks_line(results: list[PolicyResult], rng: np.random.Generator) -> dict:
    """Pooled success of one variant and cell over runs, with the benchmark's interval."""
    held, n = sum(r.successes for r in results), sum(r.picks for r in results)
    return {"picks": n, "held": held, "success": held / n if n else None,
            "ci95": list(pooled_interval([r.scenes for r in results], held, n, rng)) if n else None,
            "best_guesses": sum(r.best_guesses or 0 for r in results),
            "no_object": sum(r.outcomes.get("no_object", 0) for r in results)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--frames-dir", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--frames", type=int, default=10)
    parser.add_argument("--cameras", nargs="+", default=[DEFAULT_CAMERA, NOISY_CAMERA])
    parser.add_argument("--objects", nargs="+", default=["seen", "unseen", "warehouse"])
    parser.add_argument("--picks", type=int, default=0)
    parser.add_argument("--picks-dir", type=Path)
    args = parser.parse_args()
    if args.picks and args.picks_dir is None:
        parser.error("--picks needs --picks-dir")
    s = suite("demo")
    per: dict[tuple[str, str, str], list[list[dict]]] = {}
    played: dict[tuple[str, str, str], list[PolicyResult]] = {}
    for run in args.runs:
        t = TrainedRun.load(run)
        base = ROWS["learned"].detector(t.config.detector)  # type: ignore[misc]
        for camera in args.cameras:
            for objects in args.objects:
                frames = truth_frames(args.frames_dir / run.name / camera / objects, objects=objects, camera=camera,
                                      scenes=benchmark_dev_seed(t.seed), frames=args.frames, cup=loop_cup(t.config),
                                      rearrange_every=s.rearrange_every)  # fmt: skip
                for name, (kern, on) in VARIANTS.items():
                    det = TwoStepDetector.from_runs(None, t.networks / "sgpa", replace(base, kernel=kern, kernel_input=on),
                                                    mode="full-coverage", runtime=FP32,
                                                    cup_diameter_mm=loop_cup(t.config).diameter_mm)  # fmt: skip
                    per.setdefault((name, camera, objects), []).append([score_frame(det, f) for f in frames])
                print(f"{run.name} {camera} {objects} scored", flush=True)
                for name in PICK_VARIANTS if args.picks else ():
                    folder = args.picks_dir / run.name / camera / objects / name
                    played.setdefault((name, camera, objects), []).append(
                        play_picks(t, name, camera, objects, args.picks, folder)
                    )
                    print(f"{run.name} {camera} {objects} {name}: picks played", flush=True)
    rng = np.random.default_rng(0)
    lines = [
        {"variant": n, "camera": c, "objects": o, **points_summary(r, rng)} for (n, c, o), r in per.items()
    ]
    pick_lines = [
        {"variant": n, "camera": c, "objects": o, **picks_line(r, rng)} for (n, c, o), r in played.items()
    ]
    doc = {"cpu": cpu_model(), "runs": [str(r) for r in args.runs], "frames": args.frames, "lines": lines,
           "picks": args.picks, "pick_lines": pick_lines}  # fmt: skip
    write_atomic(args.out, (json.dumps(doc, indent=1, sort_keys=True) + "\n").encode())
    print(f"\n{doc['cpu']}; {len(args.runs)} runs, {args.frames} truth frames a run, camera and object set\n")
    print("| camera | objects | " + " | ".join(f"{n}: chosen passes (95 % CI)" for n in VARIANTS) + " |")
    print("|---|---|" + "---|" * len(VARIANTS))
    for camera in args.cameras:
        for objects in args.objects:
            cells = []
            for n in VARIANTS:
                x = next(
                    line
                    for line in lines
                    if (line["variant"], line["camera"], line["objects"]) == (n, camera, objects)
                )
                lo, hi = x["chosen_ci95"] or (float("nan"), float("nan"))
                cells.append(f"{x['chosen']:.1%} ({lo:.0%}-{hi:.0%})")
            print(f"| {camera} | {objects} | " + " | ".join(cells) + " |")

    if pick_lines:
        print(
            f"\n`learned` picks, {args.picks} a run and cell (pooled over runs; 95 % interval: the wider of the"
        )
        print("bootstrap over runs and arrangements and Wilson's)\n")
        print("| camera | objects | variant | picks | success (95 % CI) | best guesses | no object |")
        print("|---|---|---|---|---|---|---|")
        for x in pick_lines:
            lo, hi = x["ci95"]
            print(
                f"| {x['camera']} | {x['objects']} | {x['variant']} | {x['picks']} | {x['success']:.1%} "
                f"({lo:.0%}-{hi:.0%}) | {x['best_guesses']} | {x['no_object']} |"
            )


if __name__ == "__main__":
    main()
