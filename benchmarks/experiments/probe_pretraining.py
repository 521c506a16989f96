"""Does SGPA-Net trained on probes rank a bin's points better than one trained on picks? Scored by
the point-level score (``suction_loop/points.py``) on development scenes, never test ones.

    .venv/bin/python benchmarks/experiments/probe_pretraining.py --out DIR [--frames 300]
        [--probe-points 48] [--rotations 4] [--epochs 6] [--truth-frames 20] [--compare NAME=SGPA_RUN ...]
        [--model sgpa-compact --model sgpa-dense] [--camera d435-overhead-noisy]
        [--augment colour+depth-noise] [--truth-camera d435-overhead-noisy] [--kernel point]

Steps, each kept in ``DIR`` and skipped when rerun:

1. ``collect/``: probe-only collection on training seeds (``--policy probe-oracle``): every frame
   probed at ``--probe-points`` pixels, each pick at a pixel whose probe passed, from a full bin of
   seen objects down to its last object;
2. ``dataset/``: built with ``--rotations`` rotations (16 rows per probed point would make a
   dataset this machine cannot train on in minutes);
3. ``sgpa/``: the ``cpu`` training preset's SGPA-Net on the probe rows alone, colour jitter on;
   each other ``--model`` the same way in ``sgpa-MODEL/`` (row ``probes MODEL``);
4. ``truth/``: truth frames of development scenes (``seeds.dev_seed``), seen and unseen objects;
5. the point-level score of the probe-trained SGPA-Net and of every ``--compare`` run, with the
   detector's rules (``default``) and without (``learned``: only the bin's floor and walls ruled
   out; ``--kernel K`` adds the learned detector with the selection kernel K, ``learned K``).

``--camera``: the camera of the probe collection and, unless ``--truth-camera`` names another
(its frames then in ``truth-CAMERA/``), of the truth frames (``d435-overhead``, perfect depth, by
default). ``--augment``: the SGPA-Nets' training augmentation (``colour``, the loop's default).

Writes ``DIR/scores.json`` (``scores-CAMERA.json`` for another truth camera) and prints Markdown, with the CPU model.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from machine import cpu_model

from sim_collect.collector import CollectConfig, collect
from sim_collect.cup import CupConfig
from sim_collect.probe import ProbeConfig
from suction_data.dataset import BuildConfig, build_dataset
from suction_loop.points import learned_detector, score_frame, summarise, table, truth_frames
from suction_loop.seeds import dev_seed
from suction_train.config import AUGMENTS, preset
from suction_train.detector import TwoStepDetector
from suction_train.detector_config import DetectorConfig, RuntimeConfig
from suction_train.selection import KERNELS
from suction_train.train import train

#: Training seeds of the probe collection (any seed below the dev range is a training seed).
COLLECT_SEED = 31
#: The development scenes the models are scored on.
DEV_SCENES = 7
CONFIGS = {
    "learned": learned_detector(),
    "default": DetectorConfig(),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--probe-points", type=int, default=48)
    ap.add_argument("--rotations", type=int, default=4)
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--truth-frames", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--compare", action="append", default=[], help="NAME=SGPA_RUN_FOLDER")
    ap.add_argument("--camera", default="d435-overhead")
    ap.add_argument("--model", action="append", default=[], help="SGPA models to train (default: sgpa-compact)")
    ap.add_argument("--augment", default="colour", choices=AUGMENTS)
    ap.add_argument("--truth-camera", default=None)
    ap.add_argument("--kernel", action="append", default=[], choices=list(KERNELS),
                    help="further learned rows with this selection kernel (row 'learned KERNEL')")
    args = ap.parse_args()
    configs = {**CONFIGS, **{f"learned {k}": replace(CONFIGS["learned"], kernel=k) for k in args.kernel}}
    truth_camera = args.truth_camera or args.camera
    truth_dir = args.out / ("truth" if truth_camera == args.camera else f"truth-{truth_camera}")
    trained = args.model or ["sgpa-compact"]
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    result = collect(CollectConfig(out=out / "collect", picks=args.frames, objects="seen", seed=COLLECT_SEED,
                                   workers=args.workers, policy="probe-oracle", rearrange_every=25, camera=args.camera,
                                   probes=ProbeConfig(points=args.probe_points), created="2026-01-01T00:00:00+00:00",
                                   resume=(out / "collect").exists()))  # fmt: skip
    timings["collect_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    if not (out / "dataset" / "manifest.json").is_file():
        build_dataset(result.episodes, out / "dataset", BuildConfig(rotations=args.rotations, val_fraction=0.2))
    timings["build_s"] = time.perf_counter() - t0
    models: dict[str, Path] = {}
    for model in trained:
        t0 = time.perf_counter()
        config = replace(preset("cpu", "sgpa", epochs=args.epochs, augment=args.augment, keep="best", model=model),
                         pick_weight=0.0, precision="fp32")  # fmt: skip
        # The cpu preset's own model keeps the folder and row name it had before there was a choice.
        own = model == preset("cpu", "sgpa").model
        name, folder = ("probes", "sgpa") if own else (f"probes {model}", f"sgpa-{model}")
        train(out / "dataset", out / folder, config, preset="cpu")
        timings[f"train_s {model}"] = time.perf_counter() - t0
        models[name] = out / folder
    models.update({k: Path(v) for k, v in (c.split("=", 1) for c in args.compare)})
    rows, lines = [], []
    for objects in ("seen", "unseen"):
        frames = truth_frames(truth_dir / objects, objects=objects, camera=truth_camera,
                              scenes=dev_seed(DEV_SCENES), frames=args.truth_frames, cup=CupConfig(),
                              rearrange_every=5)  # fmt: skip
        for name, run in models.items():
            for rules, det_config in configs.items():
                det = TwoStepDetector.from_runs(None, run, det_config, mode="full-coverage",
                                                runtime=RuntimeConfig(precision="fp32"))  # fmt: skip
                scored = [score_frame(det, f) for f in frames]
                line = {"row": f"{name} ({rules})", "objects": objects, "model": name, "rules": rules,
                        **summarise([scored], np.random.default_rng(0))}  # fmt: skip
                rows.append({**line, "per_frame": scored})
                lines.append(line)
    manifest = json.loads((out / "dataset" / "manifest.json").read_text())
    doc = {"cpu": cpu_model(), "args": {k: str(v) for k, v in vars(args).items()}, "timings": timings,
           "dataset_counts": manifest["counts"]["per_split"], "rows": rows}  # fmt: skip
    scores = "scores.json" if truth_camera == args.camera else f"scores-{truth_camera}.json"
    (out / scores).write_text(json.dumps(doc, indent=1) + "\n")
    print(f"{doc['cpu']}; {args.frames} probe-only frames x {args.probe_points} probes, {args.rotations} rotations; "
          f"{args.truth_frames} truth frames of dev scenes per object set; probes on {args.camera}, truth on "
          f"{truth_camera}; augment {args.augment}\n")  # fmt: skip
    print("\n".join(table(lines)))
    print(f"\ntimings: {json.dumps({k: round(v) for k, v in timings.items()})}")


if __name__ == "__main__":
    main()
