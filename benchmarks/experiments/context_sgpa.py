"""Does a context branch (``sgpa-dense-context``: the dense SGPA-Net's fused map pooled to stride 64
and back) let the network see what a window cannot: how far a large box's face runs on, where the
object's weight pulls the seal? Trained on probe-only frames, scored against the simulator's truth
on development scenes (never test ones).

    .venv/bin/python benchmarks/experiments/context_sgpa.py --collect DIR [--collect DIR ...]
        --init DENSE_RUN --out RUN [--epochs 12] [--frames-per-step 8] [--lr 1e-3]
        [--features DIR] [--truth DIR --truth-frames 12] [--diagnose PROBES_DIR ...]

The dense network it grows from (``--init``, a ``sgpa-dense`` run trained on probes) keeps its
trunks and fusion as they are (frozen): their features are computed once per frame (and kept in
``--features DIR`` for the next run), over the box
the detector scores (``dense_scoring.bin_box``: the bin's ROI and 64 px about it), and only the
context branch and the head train, on every probe of every frame (bilinear between the outputs, as
``FrameScores`` reads them). Every fifth episode (by its index among all the folders' episodes) validates; the rest train.
The network with the lowest validation loss is kept in ``RUN`` (``config.json`` and
``model.safetensors``, which ``suction evaluate --model RUN`` loads).

``--truth DIR``: a ``probe_pretraining.py`` folder's ``truth/`` (seen and unseen development
frames); the point-level score of ``RUN`` and of ``--init`` with the learned detector (floor and
walls only), kernels E and point, goes to ``RUN/scores.json`` and is printed, with the CPU model,
and so does the mean P(good) of each by the probe's outcome on the validation episodes.
``--diagnose DIR``: the same by outcome for every probe of another collection (objects the
networks did not train on, say), in ``RUN/probes-NAME.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from machine import cpu_model

from sim_collect.cup import CupConfig
from suction_data.dataset.normalize import DEPTH_INPUTS, rgb_input
from suction_data.episode import EpisodeReader
from suction_loop.points import learned_detector, score_frame, summarise, table, truth_frames
from suction_loop.seeds import dev_seed
from suction_train import checkpoint as ck
from suction_train.dense_scoring import bin_box, crop_frame, map_coordinates
from suction_train.detector import TwoStepDetector
from suction_train.detector_config import RuntimeConfig
from suction_train.metrics import average_precision
from suction_train.models import DENSE_STRIDE, ContextSGPANet, create_model, dense_window
from suction_train.train import runtime as runtime_for

MODEL = "sgpa-dense-context"
DEV_SCENES = 7  # probe_pretraining.py's


def frames_of(folders: list[Path], model: ContextSGPANet, bf16: bool, cache: Path | None, key: str) -> list[dict]:
    """Every probed frame of the episodes: its local features (bf16) and context cells, its probes'
    map coordinates and verdicts, and its episode's index. ``cache``: a folder that keeps each
    episode's features (``key``: the dense network's id) for the next run."""
    out = []
    window = dense_window(model.spec)
    paths = sorted(p for f in folders for p in f.glob("episode-*.mcap"))
    for e, path in enumerate(paths):
        name = f"{path.parent.parent.name}-{path.parent.name}-{path.stem}-{key}.safetensors"
        stored = None if cache is None else cache / name
        known = load_file(str(stored)) if stored is not None and stored.is_file() else None
        computed: dict[str, torch.Tensor] = {}
        with EpisodeReader(path) as reader:
            roi = reader.meta.bin_roi
            if roi is None:
                raise SystemExit(f"{path} records no bin_roi: its frames have no box to score")
            box = bin_box(roi)
            for i, attempt in enumerate(reader):
                if attempt.probes is None or not len(attempt.probes):
                    continue
                if known is not None:
                    local, cells = known[f"{i}.local"], known[f"{i}.cells"]
                else:
                    rgb, depth = crop_frame(attempt.frame.rgb, attempt.frame.depth.metres(), box)
                    x_depth = torch.from_numpy(DEPTH_INPUTS[model.spec.depth_input](depth[None]))
                    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                        local = model.local(torch.from_numpy(rgb_input(rgb[None])), x_depth)[0].to(torch.bfloat16)
                    cells = model.context_cells(x_depth)[0].float()
                    computed[f"{i}.local"], computed[f"{i}.cells"] = local, cells
                at = map_coordinates(attempt.probes.pixels, box, window, DENSE_STRIDE)
                out.append({"episode": e, "features": local, "cells": cells, "at": torch.from_numpy(at).float(),
                            "passed": torch.tensor([o == "held" for o in attempt.probes.outcomes], dtype=torch.float32)})  # fmt: skip
        if stored is not None and known is None and computed:
            stored.parent.mkdir(parents=True, exist_ok=True)
            save_file(computed, str(stored))
    return out


def is_val(episode: int) -> bool:
    """Whether the episode (its index among all the folders' episodes, sorted) validates."""
    return episode % 5 == 4


def probe_prob(model: ContextSGPANet, feats: torch.Tensor, at: torch.Tensor) -> torch.Tensor:
    """P(good) (N,) at fractional (row, col) ``at`` (N, 2) of one frame's local and context
    features (C, h, w): the head at the four outputs around each point, mixed bilinearly as
    ``dense_scoring.bilinear`` mixes ``score_map``'s, without running the head over the whole map."""
    h, w = feats.shape[-2:]
    r, c = at[:, 0].clamp(0, h - 1), at[:, 1].clamp(0, w - 1)
    r0, c0 = r.long().clamp(max=max(h - 2, 0)), c.long().clamp(max=max(w - 2, 0))
    r1, c1 = (r0 + 1).clamp(max=h - 1), (c0 + 1).clamp(max=w - 1)
    fr, fc = r - r0, c - c0
    rows, cols = torch.cat([r0, r0, r1, r1]), torch.cat([c0, c1, c0, c1])
    gathered = feats[:, rows, cols]  # (C, 4N)
    p = model.head(gathered[None, :, :, None]).float().softmax(dim=1)[0, 1, :, 0].view(4, -1)
    return (p[0] * (1 - fc) + p[1] * fc) * (1 - fr) + (p[2] * (1 - fc) + p[3] * fc) * fr


def run_epoch(model: ContextSGPANet, frames: list[dict], opt: torch.optim.Optimizer | None, per_step: int,
              rng: np.random.Generator, bf16: bool) -> tuple[float, np.ndarray, np.ndarray]:  # fmt: skip
    """One pass (training when ``opt`` is given): mean loss, and every probe's P(good) and label."""
    order = rng.permutation(len(frames)) if opt is not None else np.arange(len(frames))
    model.train(opt is not None)
    losses, probs, labels = [], [], []
    for s in range(0, len(order), per_step):
        batch = [frames[i] for i in order[s : s + per_step]]
        with torch.set_grad_enabled(opt is not None):
            p_all, y_all = [], []
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                # One bin's frames are alike in size: the context branch sees them as one batch.
                same = len({tuple(f["features"].shape) for f in batch}) == 1
                for group in [batch] if same else [[f] for f in batch]:
                    local = torch.stack([f["features"] for f in group]).float()
                    cells = torch.stack([f["cells"] for f in group])
                    feats = torch.cat([local, model.context_map(cells, local.shape[-2:])], dim=1)
                    for f, x in zip(group, feats, strict=True):
                        p_all.append(probe_prob(model, x, f["at"]).float())
                        y_all.append(f["passed"])
            p, y = torch.cat(p_all).clamp(1e-6, 1 - 1e-6), torch.cat(y_all)
            loss = torch.nn.functional.binary_cross_entropy(p, y)
            if opt is not None:
                opt.zero_grad()
                loss.backward()
                opt.step()
        losses.append(float(loss.detach()) * len(y))
        probs.append(p.detach().numpy())
        labels.append(y.numpy())
    n = sum(len(x) for x in labels)
    return sum(losses) / n, np.concatenate(probs), np.concatenate(labels)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--collect", type=Path, action="append", required=True)
    ap.add_argument("--init", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--epochs", type=int, default=12)
    ap.add_argument("--frames-per-step", type=int, default=8)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--precision", default="auto", choices=["auto", "fp32", "bf16"],
                    help="of the features and the training (auto: bf16 on a CPU with bf16 matrix instructions)")
    ap.add_argument("--features", type=Path, default=None, help="a folder that keeps the frames' dense features")
    ap.add_argument("--diagnose", type=Path, action="append", default=[],
                    help="a probe collection whose every probe is scored by outcome (RUN/probes-NAME.json)")
    ap.add_argument("--truth", type=Path, default=None)
    ap.add_argument("--truth-frames", type=int, default=12)
    args = ap.parse_args()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    timings: dict[str, float] = {}
    bf16 = runtime_for(args.precision, "cpu").bf16
    if not (out / ck.WEIGHTS).is_file():
        dense, dense_cfg = ck.load_run(args.init)
        model = create_model(MODEL)
        assert isinstance(model, ContextSGPANet)
        model.load_state_dict(ContextSGPANet.from_dense(dense.state_dict(), model))
        model.eval()
        t0 = time.perf_counter()
        frames = frames_of(args.collect, model, bf16, args.features, dense_cfg["model_id"])
        timings["features_s"] = time.perf_counter() - t0
        train_f = [f for f in frames if not is_val(f["episode"])]
        val_f = [f for f in frames if is_val(f["episode"])]
        for p in [*model.rgb.parameters(), *model.depth.parameters(), *model.fuse.parameters()]:
            p.requires_grad_(False)
        params = [*model.context.parameters(), *model.lift.parameters(), *model.head.parameters()]
        opt = torch.optim.Adam(params, lr=args.lr)
        history, best = [], None
        _, p0, y0 = run_epoch(model, val_f, None, args.frames_per_step, rng, bf16)
        history.append({"epoch": 0, "val_ap": average_precision(p0, y0)})
        t0 = time.perf_counter()
        for epoch in range(1, args.epochs + 1):
            train_loss, _, _ = run_epoch(model, train_f, opt, args.frames_per_step, rng, bf16)
            val_loss, p, y = run_epoch(model, val_f, None, args.frames_per_step, rng, bf16)
            history.append({"epoch": epoch, "train_loss": train_loss, "val_loss": val_loss,
                            "val_ap": average_precision(p, y)})  # fmt: skip
            print(json.dumps(history[-1]), flush=True)
            if best is None or val_loss < best[0]:
                best = (val_loss, {k: v.clone() for k, v in model.state_dict().items()})
        timings["train_s"] = time.perf_counter() - t0
        assert best is not None
        model.load_state_dict(best[1])
        config = {**dense_cfg, "model": {**dense_cfg["model"], "name": MODEL}, "created": dense_cfg["created"],
                  "train": {**dense_cfg["train"], "model": MODEL, "epochs": args.epochs, "lr": args.lr},
                  "context_training": {"init": str(args.init), "init_model_id": dense_cfg["model_id"],
                                       "frozen": ["rgb", "depth", "fuse"], "collect": [str(c) for c in args.collect],
                                       "frames": {"train": len(train_f), "val": len(val_f)},
                                       "probes": {"train": int(sum(len(f["passed"]) for f in train_f)),
                                                  "val": int(sum(len(f["passed"]) for f in val_f))},
                                       "history": history, "timings": timings}}  # fmt: skip
        config.pop("model_id", None)
        config["context_training"]["precision"] = "bf16" if bf16 else "fp32"
        (out / ck.CONFIG).write_text(json.dumps(config, indent=1, sort_keys=True) + "\n")
        ck.save_weights(out / ck.WEIGHTS, model, {"model": MODEL, "format": ck.RUN_FORMAT})
    for folder in args.diagnose:
        found = val_probe_scores([folder], {"context": out, "dense": args.init}, every=True)
        report = {"cpu": cpu_model(), "episodes": str(folder), "probes": found}
        (out / f"probes-{folder.name}.json").write_text(json.dumps(report, indent=1) + "\n")
        print(f"\nProbes of {folder}, mean P(good) by outcome (the detector's scoring):\n")
        print("\n".join(outcome_table(found)))
    if args.truth is None:
        return
    by_outcome = val_probe_scores(args.collect, {"context": out, "dense": args.init})
    rows, lines = [], []
    for objects in ("seen", "unseen"):
        frames_t = truth_frames(args.truth / objects, objects=objects, camera="d435-overhead",
                                scenes=dev_seed(DEV_SCENES), frames=args.truth_frames, cup=CupConfig(),
                                rearrange_every=5)  # fmt: skip
        for name, run in (("context", out), ("dense", args.init)):
            for kern in ("symmetric", "point"):
                det = TwoStepDetector.from_runs(None, run, replace(learned_detector(), kernel=kern), mode="full-coverage",
                                                runtime=RuntimeConfig(precision="fp32"))  # fmt: skip
                scored = [score_frame(det, f) for f in frames_t]
                line = {"row": f"{name} ({'E' if kern == 'symmetric' else kern})", "objects": objects,
                        **summarise([scored], np.random.default_rng(0))}  # fmt: skip
                rows.append({**line, "per_frame": scored})
                lines.append(line)
    doc = {"cpu": cpu_model(), "args": {k: str(v) for k, v in vars(args).items()},
           "training": ck.read_config(out).get("context_training"), "val_probes": by_outcome, "rows": rows}  # fmt: skip
    (out / "scores.json").write_text(json.dumps(doc, indent=1) + "\n")
    print(f"{doc['cpu']}; truth: {args.truth_frames} frames of dev scenes per object set\n")
    print("\n".join(table(lines)))
    print("\nValidation probes, mean P(good) by outcome (the detector's scoring):\n")
    print("\n".join(outcome_table(by_outcome)))


def outcome_table(by_outcome: dict[str, dict]) -> list[str]:
    names = list(by_outcome)
    lines = ["| outcome | probes | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for outcome, n in by_outcome[names[0]]["count"].items():
        lines.append(f"| {outcome} | {n} | " + " | ".join(f"{by_outcome[k]['mean'][outcome]:.3f}" for k in names) + " |")
    lines.append("| AP (held) | | " + " | ".join(f"{by_outcome[k]['ap']:.3f}" for k in names) + " |")
    return lines


def val_probe_scores(folders: list[Path], runs: dict[str, Path], *, every: bool = False) -> dict[str, dict]:
    """Each run's P(good) at the validation episodes' probes (``is_val``; ``every``: all the
    episodes'), through the detector's own scoring (``score_points``): mean by the probe's
    outcome, and the average precision of ``held``."""
    paths = sorted(p for f in folders for p in f.glob("episode-*.mcap"))
    paths = [p for e, p in enumerate(paths) if every or is_val(e)]
    dets = {name: TwoStepDetector.from_runs(None, run, learned_detector(), mode="full-coverage",
                                            runtime=RuntimeConfig(precision="fp32")) for name, run in runs.items()}  # fmt: skip
    probs: dict[str, list[np.ndarray]] = {name: [] for name in runs}
    outcomes: list[str] = []
    for path in paths:
        with EpisodeReader(path) as reader:
            roi = reader.meta.bin_roi
            assert roi is not None
            for attempt in reader:
                if attempt.probes is None or not len(attempt.probes):
                    continue
                rgb, depth = attempt.frame.rgb, attempt.frame.depth.metres()
                for name, det in dets.items():
                    det.frame(rgb, depth, roi)  # the box the detector scores: the bin's, as in training
                    probs[name].append(det.score_points(rgb, depth, attempt.probes.pixels))
                outcomes += list(attempt.probes.outcomes)
    kinds = np.asarray(outcomes)
    out = {}
    for name in runs:
        p = np.concatenate(probs[name])
        out[name] = {"count": {k: int((kinds == k).sum()) for k in sorted(set(outcomes))},
                     "mean": {k: float(p[kinds == k].mean()) for k in sorted(set(outcomes))},
                     "ap": average_precision(p, (kinds == "held").astype(np.float32))}  # fmt: skip
    return out


if __name__ == "__main__":
    main()
