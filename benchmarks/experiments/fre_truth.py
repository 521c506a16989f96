"""FRE-Net's label and loss, scored by the simulator's truth on frames it never trained on: does
FRE-Net rank regions better when it learns from probes (``fre_label = "probe-fraction"``) than from
an SGPA-Net's guesses (``best-point``), and with a ranking loss (``fre_loss = "rank"``) than with
cross-entropy (``bce``)?

    .venv/bin/python benchmarks/experiments/fre_truth.py --train COLLECT --sgpa RUN --out DIR
        [--eval NAME=COLLECT ...] [--labels best-point probe-fraction] [--losses bce rank]
        [--seeds 0 1] [--epochs N]

``--train`` and each ``--eval`` are probe-only collections (``suction collect --probe-only
--probe-points K``; a few hundred probes a frame, so that every region holds some). Steps, each kept
in DIR and skipped when rerun, every one the CLI a user would run:

1. ``train-LABEL/``: ``suction build-dataset`` of ``--train`` with each FRE label: ``best-point`` by
   ``--sgpa`` over every point (``--no-point-rules``: the learned detector has no rule),
   ``probe-fraction`` by the frames' own probes; the split (by episode, the builder's default) is
   the same in both, so the validation frames show bin arrangements training never saw;
2. ``eval-NAME/``: each ``--eval`` collection built with ``probe-fraction`` labels (its truth);
3. ``fre-LABEL-LOSS-sSEED/``: ``suction train fre`` with the ``cpu`` preset, ``--loss`` and ``--seed``.

Each FRE-Net then ranks the 12 regions of the training collection's validation frames (``val``)
and of every frame of each ``--eval`` set. A region's truth is its probe-fraction (the share of
its probes that held) and it *holds* when any of its probes held. Printed per set and variant
(means over training seeds, each seed's in brackets): the truth of FRE-Net's first region, of a
random region (the frame's mean) and of the best; the share of frames whose first region holds
against a random region's; and the gain, the first region's holding share minus a random
region's, in points (the goal of the issue: at least 15). Writes ``DIR/fre-truth.json`` with the
CPU model.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from machine import cpu_model

from suction_train.checkpoint import load_run
from suction_train.data import ShardStream, row_groups

LABELS = ("best-point", "probe-fraction")
LOSSES = ("bce", "rank")


def suction(*args: str) -> None:
    subprocess.run([str(Path(sys.executable).parent / "suction"), *args], check=True)


def build(collect: Path, out: Path, label: str, sgpa: Path | None) -> Path:
    if not (out / "manifest.json").is_file():
        labelled = ["--sgpa-model", str(sgpa), "--no-point-rules"] if label != "probe-fraction" else []
        suction("build-dataset", str(collect), "--out", str(out), "--fre-label", label, *labelled,
                "--set", "rotations=1", "--workers", "2")  # fmt: skip
    return out


def ranked(fre: Path, truth: Path, splits: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(frames, 12) FRE-Net's logits and the truth of the regions of ``truth``'s frames in ``splits``."""
    net, _ = load_run(fre)
    net.eval()
    scores, labels, per = [], [], 12
    for split in splits:
        if not row_groups(truth, "fre", split):
            continue
        stream = ShardStream(truth, "fre", split, 240, input_size=net.spec.input_size, shuffle=False, frames=True)
        with torch.no_grad():
            for rgb, depth, target in stream:
                scores.append(net(rgb, depth).float().numpy())
                labels.append(target.numpy())
        per = stream.regions_per_frame
    if not scores:
        raise SystemExit(f"{truth} has no FRE frames in {', '.join(splits)}")
    return np.concatenate(scores).reshape(-1, per), np.concatenate(labels).reshape(-1, per)


def measures(scores: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    first = scores.argmax(axis=1)
    rows = np.arange(len(truth))
    holds = truth > 0
    return {
        "frames": len(truth),
        "first_truth": float(truth[rows, first].mean()),
        "random_truth": float(truth.mean()),
        "best_truth": float(truth.max(axis=1).mean()),
        "first_holds": float(holds[rows, first].mean()),
        "random_holds": float(holds.mean()),
        "best_holds": float(holds.any(axis=1).mean()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", type=Path, required=True)
    ap.add_argument("--sgpa", type=Path, required=True, help="the SGPA run whose scores give best-point labels")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--eval", nargs="*", default=[], metavar="NAME=COLLECT")
    ap.add_argument("--labels", nargs="+", default=list(LABELS), choices=LABELS)
    ap.add_argument("--losses", nargs="+", default=list(LOSSES), choices=LOSSES)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--epochs", type=int, help="the cpu preset's by default")
    args = ap.parse_args()
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    data = {label: build(args.train, out / f"train-{label}", label, args.sgpa) for label in args.labels}
    truth_of_train = build(args.train, out / "train-probe-fraction", "probe-fraction", None)
    sets: dict[str, tuple[Path, tuple[str, ...]]] = {"val": (truth_of_train, ("val",))}
    for spec in args.eval:
        name, _, collect = spec.partition("=")
        sets[name] = (build(Path(collect), out / f"eval-{name}", "probe-fraction", None), ("train", "val"))
    rows = []
    for label in args.labels:
        for loss in args.losses:
            runs = []
            for seed in args.seeds:
                run = out / f"fre-{label}-{loss}-s{seed}"
                if not (run / "model.safetensors").is_file():
                    extra = ["--epochs", str(args.epochs)] if args.epochs else []
                    suction("train", "fre", str(data[label]), "--out", str(run), "--preset", "cpu", "--loss", loss,
                            "--seed", str(seed), *extra)  # fmt: skip
                runs.append(run)
            for name, (truth, splits) in sets.items():
                per_seed = [measures(*ranked(run, truth, splits)) for run in runs]
                rows.append({"set": name, "label": label, "loss": loss, "seeds": args.seeds, "per_seed": per_seed,
                             **{k: float(np.mean([m[k] for m in per_seed])) for k in per_seed[0]}})  # fmt: skip
    doc = {"cpu": cpu_model(), "args": {k: str(v) for k, v in vars(args).items()}, "rows": rows}
    (out / "fre-truth.json").write_text(json.dumps(doc, indent=1) + "\n")
    print(f"{doc['cpu']}; training seeds {args.seeds}\n")
    print("| set | frames | FRE label | loss | first region's truth (per seed) | random | best | "
          "first region holds (per seed) | random | best | gain, points |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        truths = ", ".join(f"{m['first_truth']:.3f}" for m in r["per_seed"])
        holds = ", ".join(f"{m['first_holds']:.1%}" for m in r["per_seed"])
        print(f"| {r['set']} | {r['frames']:.0f} | {r['label']} | {r['loss']} | {r['first_truth']:.3f} ({truths}) | "
              f"{r['random_truth']:.3f} | {r['best_truth']:.3f} | {r['first_holds']:.1%} ({holds}) | "
              f"{r['random_holds']:.1%} | {r['best_holds']:.1%} | {100 * (r['first_holds'] - r['random_holds']):+.1f} |")


if __name__ == "__main__":
    main()
