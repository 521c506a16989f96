"""How probe-trained SGPA-Nets pick with the learned detector (no hand-written rule): the patch
network (``sgpa-compact``) against the fully convolutional one (``sgpa-dense``), one FRE-Net for
both, on development scenes only, clean and noisy depth. Every stage is the CLI a user would run.

    .venv/bin/python benchmarks/experiments/learned_picks.py --probes DIR --out DIR [--picks 50]
        [--seeds 0 1] [--best-guess true false] [--cameras d435-overhead d435-overhead-noisy]
        [--rows compact-g17 dense-g25 dense-g17] [--precision auto|fp32|bf16] [--kernels symmetric point]
        [--good-threshold 0.5] [--kernel-inputs good probability]

``--probes`` is the folder of ``probe_pretraining.py --model sgpa-compact --model sgpa-dense``
(its ``collect/``, ``sgpa/`` and ``sgpa-sgpa-dense/``), and for the ``wide-g25`` row a
``sgpa-sgpa-dense-wide/`` SGPA run beside them (``suction train sgpa`` on the same probes built with
``--set patch_size=64``), and for ``context-g25`` a ``sgpa-sgpa-dense-context/`` one
(``context_sgpa.py``). Steps, each kept in ``--out`` and skipped when rerun:

1. ``dataset/``: ``suction build-dataset`` of the probe collection, its FRE regions labelled by
   the dense SGPA-Net, counting every point (``--no-point-rules``: the learned detector has none);
2. ``fre/``: ``suction train fre`` with the ``cpu`` preset;
3. ``eval/CAMERA/OBJECTS/ROW[-no-guess]/``: ``suction evaluate`` of the two-step detector with
   the learned detector's settings (``points.learned_detector``: only the bin's floor and walls
   ruled out, kernel E), ``compact-g17`` (the patch network, the paper's 17 x 17 points),
   ``dense-g25`` (the dense network at its stride, 25 x 25), ``dense-g17`` and ``wide-g25`` (the
   dense network with a 64 px window, ``sgpa-dense-wide``) and ``context-g25`` (the dense network
   with a context branch over the whole bin, ``sgpa-dense-context``); with the best guess (a pick at the most
   probable point when none is good) and, for ``--best-guess false``, without it (the detector
   declines, and the bin is rearranged); for each of ``--kernels`` (``symmetric``, the kernel E,
   by default; ``point``: the most probable good point, row suffix ``-kpoint``; ``distance``);
   and for each of ``--kernel-inputs`` (``good``, the binary map, by default; ``probability``:
   the kernel over SGPA-Net's probabilities at the good points, row suffix ``-wprob``).

``--precision``: the detector's (``runtime.precision``; ``auto`` is bf16 on a CPU with bf16
matrix instructions). An evaluation folder does not record it: give each precision its own
``--out``.

Writes ``OUT/picks.json`` and prints Markdown: success pooled over the seeds (Wilson 95 %
interval over picks: the seeds' scenes are independent, picks within a scene are not, so the
interval is narrower than it should be), best guesses, declined arrangements, picks that touched
no object, and the decision time of every pick pooled (median and 95th percentile), with the CPU
model.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from machine import cpu_model

from suction_loop.config import learn_preset, to_toml
from suction_loop.evaluate import wilson
from suction_loop.points import learned_detector
from suction_train.selection import KERNEL_INPUTS, KERNELS

CAMERAS = ("d435-overhead", "d435-overhead-noisy")
OBJECTS = ("seen", "unseen")
#: Row: (the probe folder's SGPA run, the detector's grid).
ROWS = {"compact-g17": ("sgpa", 17), "dense-g25": ("sgpa-sgpa-dense", 25), "dense-g17": ("sgpa-sgpa-dense", 17),
        "wide-g25": ("sgpa-sgpa-dense-wide", 25), "context-g25": ("sgpa-sgpa-dense-context", 25)}  # fmt: skip


def suction(*args: str) -> None:
    subprocess.run([str(Path(sys.executable).parent / "suction"), *args], check=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--probes", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--picks", type=int, default=50)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--precision", default="auto", choices=["auto", "fp32", "bf16"])
    ap.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS))
    ap.add_argument("--cameras", nargs="+", default=list(CAMERAS), choices=list(CAMERAS))
    ap.add_argument("--best-guess", nargs="+", default=["true"], choices=["true", "false"])
    ap.add_argument("--kernels", nargs="+", default=["symmetric"], choices=list(KERNELS))
    ap.add_argument("--kernel-inputs", nargs="+", default=["good"], choices=list(KERNEL_INPUTS))
    ap.add_argument(
        "--good-threshold",
        type=float,
        default=0.5,
        help="the detector's good_threshold (rows and files suffixed -tVALUE where not 0.5)",
    )
    args = ap.parse_args()
    probes, out = args.probes, args.out
    out.mkdir(parents=True, exist_ok=True)
    if not (out / "dataset" / "manifest.json").is_file():
        suction("build-dataset", str(probes / "collect"), "--out", str(out / "dataset"),
                "--sgpa-model", str(probes / "sgpa-sgpa-dense"), "--no-point-rules", "--set", "rotations=1",
                "--workers", "2")  # fmt: skip
    if not (out / "fre" / "model.safetensors").is_file():
        suction("train", "fre", str(out / "dataset"), "--out", str(out / "fre"), "--preset", "cpu")
    rows = []
    for camera in args.cameras:
        for objects in OBJECTS:
            for row in args.rows:
                sgpa, grid = ROWS[row]
                for guess, kern, given in ((g, k, i) for g in args.best_guess for k in args.kernels
                                           for i in args.kernel_inputs):  # fmt: skip
                    t = "" if args.good_threshold == 0.5 else f"-t{args.good_threshold:g}"
                    w = "" if given == "good" else "-wprob"
                    name = (row + ("" if kern == "symmetric" else f"-k{kern}") + w
                            + ("" if guess == "true" else "-no-guess") + t)  # fmt: skip
                    config = out / (f"learned-grid{grid}-guess-{guess}" + ("" if kern == "symmetric" else f"-{kern}")
                                    + w + t + ".toml")  # fmt: skip
                    learned = replace(learned_detector(), grid=grid, best_guess=guess == "true", kernel=kern,
                                      good_threshold=args.good_threshold, kernel_input=given)  # fmt: skip
                    config.write_text(to_toml(replace(learn_preset("cpu"), detector=learned)))
                    folder = out / "eval" / camera / objects / name
                    if not (folder / "results.json").is_file():
                        seeds = [x for s in args.seeds for x in ("--seeds", str(s))]
                        suction("evaluate", "--model", str(probes / sgpa), "--model", str(out / "fre"),
                                "--policy", "two-step", "--objects", objects, "--picks", str(args.picks), *seeds,
                                "--camera", camera, "--config", str(config), "--out", str(folder),
                                "--set", f"runtime.precision={args.precision}")  # fmt: skip
                    rows.append(summarise(folder, name, camera, objects))
    doc = {"cpu": cpu_model(), "args": {k: str(v) for k, v in vars(args).items()}, "rows": rows}
    (out / "picks.json").write_text(json.dumps(doc, indent=1) + "\n")
    print(f"{doc['cpu']}; {args.picks} picks per seed, dev seeds {args.seeds}\n")
    print("| row | camera | objects | picks | success (95 % CI) | best guesses (held) | declined | no object | "
          "decision ms (median / p95) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        lo, hi = r["ci95"]
        print(f"| {r['row']} | {r['camera']} | {r['objects']} | {r['picks']} | {r['success']:.1%} ({lo:.1%} - {hi:.1%}) | "
              f"{r['best_guesses']} ({r['best_guess_held']}) | {r['declined']} | {r['no_object']} | "
              f"{r['decision_ms'][0]:.0f} / {r['decision_ms'][1]:.0f} |")  # fmt: skip


def summarise(folder: Path, row: str, camera: str, objects: str) -> dict:
    results = json.loads((folder / "results.json").read_text())["results"]
    picks = sum(r["picks"] for r in results)
    held = sum(r["successes"] for r in results)
    seconds = []
    for r in results:
        seconds += json.loads((Path(r["episodes"]) / "decisions.json").read_text())["seconds"]
    ms = np.asarray(seconds) * 1e3
    return {
        "row": row, "camera": camera, "objects": objects, "picks": picks, "held": held,
        "success": held / picks if picks else float("nan"), "ci95": list(wilson(held, picks)),
        "best_guesses": sum(r["best_guesses"] for r in results),
        "best_guess_held": sum(r["best_guess_successes"] for r in results),
        # Arrangements the detector ended before their picks were made (it saw nothing good).
        "declined": sum(len(list(Path(r["episodes"]).glob("*.ended.json"))) for r in results),
        "no_object": sum(r["outcomes"].get("no_object", 0) for r in results),
        "decision_ms": [statistics.median(ms), float(np.percentile(ms, 95))],
        "per_seed": [{k: r[k] for k in ("seed", "picks", "successes", "best_guesses", "arrangements")} for r in results],
    }  # fmt: skip


if __name__ == "__main__":
    main()
