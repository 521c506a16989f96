"""Which SGPA-Net epoch ranks points best, and does the validation split know? Each epoch of one
training is scored against the simulator's truth (``benchmarks/experiments/point_truth.py`` frames), beside
the validation metrics the trainer keeps its "best" checkpoint by.

    .venv/bin/python benchmarks/experiments/sgpa_epochs.py DATASET FRAMES --out DIR [--epochs 8]
        [--preset cpu] [--set key=value ...]

``--set`` overrides a field of the preset (``lr=3e-4``, ``weight_decay=1e-4``,
``balance_classes=true``); the run goes to ``DIR/run`` and each epoch's weights to
``DIR/epoch-NN`` (a run folder ``point_truth.py score`` reads). Prints one Markdown row per
epoch and writes ``DIR/epochs.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from point_truth import score_frames

from suction_train import checkpoint as ck
from suction_train.config import preset
from suction_train.train import train


def _value(text: str) -> object:
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset", type=Path)
    ap.add_argument("frames", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    overrides = {k: _value(v) for k, v in (s.split("=", 1) for s in args.set)}
    config = preset(args.preset, "sgpa", epochs=args.epochs, **overrides)
    run = args.out / "run"
    rows = []
    for epoch in range(1, args.epochs + 1):
        snap = args.out / f"epoch-{epoch:02d}"
        if not (snap / ck.WEIGHTS).exists():
            result = train(args.dataset, run, config, preset=args.preset, stop_after=1)
            if result.epochs_done != epoch:  # a snapshot lost after its epoch trained
                raise SystemExit(f"{run} has trained {result.epochs_done} epochs, not {epoch}: start afresh")
            assert result.model is not None  # train always hands back the model it ran
            tmp = snap.with_name(snap.name + ".tmp")
            shutil.rmtree(tmp, ignore_errors=True)
            tmp.mkdir(parents=True)
            shutil.copy(run / ck.CONFIG, tmp / ck.CONFIG)
            ck.save_weights(
                tmp / ck.WEIGHTS,
                result.model,
                {"model": config.model, "epoch": str(epoch), "format": ck.RUN_FORMAT},
            )
            tmp.rename(snap)
        record = [json.loads(x) for x in (run / ck.METRICS).read_text().splitlines()][epoch - 1]
        truth = score_frames(args.frames, {snap.name: snap})
        kernel = next(m for m in truth["models"] if m["selection"] == "kernel")
        centre = next(m for m in truth["models"] if m["selection"] == "surface-centre")
        rows.append({"epoch": epoch, "val_loss": record["val_loss"], "val_ap": record["val_average_precision"],
                     "best": record["best"], "train_loss": record["train_loss"], "auc": kernel["auc"],
                     "top1": kernel["top1"], "p10": kernel["precision_at_10"], "chosen_kernel": kernel["chosen"],
                     "chosen_centre": centre["chosen"]})  # fmt: skip
        r = rows[-1]
        print(f"| {epoch} | {r['train_loss']:.3f} | {r['val_loss']:.3f} | {r['val_ap']:.3f}{' *' if r['best'] else ''} | "
              f"{r['auc']:.3f} | {r['top1']:.1%} | {r['p10']:.1%} | {r['chosen_kernel']:.1%} | "
              f"{r['chosen_centre']:.1%} |", flush=True)  # fmt: skip
    (args.out / "epochs.json").write_text(
        json.dumps({"config": config.to_json(), "epochs": rows}, indent=2) + "\n"
    )


if __name__ == "__main__":
    main()
