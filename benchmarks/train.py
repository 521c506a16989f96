"""Training throughput: per-model samples/s (fp32 against bf16 + channels-last), loader samples/s,
and the wall time of the `cpu` preset on 16,000 SGPA samples (1,000 attempts x 16 rotations).

    .venv/bin/python benchmarks/train.py [--dataset DIR] [--steps 12] [--skip-full]

Without --dataset, builds one from 1,000 synthetic attempts (not timed). On a CUDA machine it also
times one epoch of the `paper` preset (VGG-16).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import torch

from suction_data.dataset import BuildConfig, build_dataset, read_manifest
from suction_data.dataset.point_rules import PointRules
from suction_data.synthetic import write_synthetic_episode
from suction_train.config import preset
from suction_train.data import ShardStream
from suction_train.models import create_model
from suction_train.train import train

#: The build as measured before the point rules were one ``PointRules``: FRE labels under the
#: relabelling's 60-degree slope rule and the floor rule, the other rules off.
BUILD = BuildConfig(fre_rules=PointRules.off(max_slope_deg=60.0, floor_z=0.0))


class FlatnessScorer:
    id = "bench-flatness"

    def __call__(self, rgb: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        c = depth_m[:, 10:22, 10:22]
        return (np.nanmax(c, axis=(1, 2)) - np.nanmin(c, axis=(1, 2)) < 0.004).astype(np.float32)


def make_dataset(tmp: Path) -> Path:
    eps = [write_synthetic_episode(tmp / "eps" / f"ep-{i:03d}.mcap", 50, seed=i) for i in range(20)]
    root = tmp / "ds"
    build_dataset(eps, root, BUILD, scorer=FlatnessScorer())
    return root


def loader_rate(root: Path, kind: str, batch: int, size: int) -> tuple[float, float]:
    stream = ShardStream(root, kind, "train", batch, input_size=size)
    rates = []
    for _ in range(3):  # first pass decodes from Parquet, later ones hit the row-group cache
        t0, n = time.perf_counter(), 0
        for _, _, target in stream:
            n += len(target)
        rates.append(n / (time.perf_counter() - t0))
    return rates[0], statistics.median(rates[1:])


def step_rate(name: str, bf16: bool, batch: int, steps: int) -> float:
    """Training steps per second on random input of the model's size (speed does not depend on
    the pixels), as samples per second."""
    torch.manual_seed(0)
    model = create_model(name)
    s = model.spec.input_size
    fmt = torch.channels_last if bf16 else torch.contiguous_format
    model = model.to(memory_format=fmt)
    opt = torch.optim.SGD(model.parameters(), lr=1e-3, momentum=0.9)
    loss_fn = torch.nn.CrossEntropyLoss() if model.spec.task == "sgpa" else torch.nn.BCEWithLogitsLoss()
    rgb = torch.randn(batch, 3, s, s).contiguous(memory_format=fmt)
    depth = torch.randn(batch, 1, s, s).contiguous(memory_format=fmt)
    target = torch.randint(0, 2, (batch,)) if model.spec.task == "sgpa" else torch.rand(batch)
    times = []
    for i in range(steps + 3):
        t0 = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else nullcontext():
            out = model(rgb, depth)
        loss = loss_fn(out.float(), target)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i >= 3:
            times.append(time.perf_counter() - t0)
    return batch / statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path)
    parser.add_argument("--steps", type=int, default=12)
    parser.add_argument("--skip-full", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.dataset or make_dataset(Path(tmp))
        counts = read_manifest(root)["counts"]["per_split"]
        print(f"dataset: {counts['train']['sgpa_rows']} train SGPA rows, {counts['train']['fre_frames']} train FRE frames; "
              f"{torch.get_num_threads()} threads\n")  # fmt: skip
        print("| what | fp32 samples/s | bf16 + channels-last samples/s | speed-up |")
        print("|---|---|---|---|")
        rates: dict[str, float] = {}
        for name, batch in (("sgpa-compact", 128), ("sgpa-vgg16", 64), ("fre-compact", 64), ("fre-vgg16", 16)):
            size = create_model(name).spec.input_size
            fp32 = step_rate(name, False, batch, args.steps)
            bf16 = step_rate(name, True, batch, args.steps)
            rates[name] = max(fp32, bf16)
            print(f"| train step {name} (batch {batch}, {size} px) | {fp32:.0f} | {bf16:.0f} | {bf16 / fp32:.1f}x |")
        print("\n| loader | first pass samples/s | cached samples/s | x fastest training rate |")
        print("|---|---|---|---|")
        labelled = read_manifest(root).get("fre_label_model") is not None
        for kind, batch, size, model in (("sgpa", 128, 32, "sgpa-compact"), ("fre", 64, 50, "fre-compact")):
            if kind == "fre" and not labelled:
                print("| fre | (dataset has no FRE labels) | | |")
                continue
            cold, warm = loader_rate(root, kind, batch, size)
            print(f"| {kind} ({size} px) | {cold:.0f} | {warm:.0f} | {cold / rates[model]:.0f}x / {warm / rates[model]:.0f}x |")
        if not args.skip_full:
            config = preset("cpu", "sgpa")
            t0 = time.perf_counter()
            result = train(root, Path(tmp) / "run-cpu", config, preset="cpu")
            wall = time.perf_counter() - t0
            assert result.best is not None  # a finished run keeps one of its epochs
            print(f"\n`cpu` preset, SGPA-Net: {config.epochs} epochs on {counts['train']['sgpa_rows']} samples in "
                  f"{wall:.0f} s ({wall / 60:.1f} min); best val accuracy {result.best['val_accuracy']:.3f} "
                  f"(epoch {result.best['epoch']}, chance {1 - result.best['val_positive_fraction']:.3f})")  # fmt: skip
        if torch.cuda.is_available():
            config = preset("paper", "sgpa", epochs=1)
            t0 = time.perf_counter()
            train(root, Path(tmp) / "run-paper", config, preset="paper")
            print(f"\n`paper` preset on {torch.cuda.get_device_name()}: one SGPA epoch in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
