"""Batched SGPA-Net inference as FRE labelling runs it: patches per second, the network as shipped
(batch norms folded into convolutions) against the same network unfolded, in
the same run, for the compact trunk (the ``cpu`` preset) and VGG-16.

    .venv/bin/python benchmarks/inference.py [--batch 2048] [--repeats 7]

Weights are random with trained-looking batch-norm statistics (speed does not depend on them);
inputs are random normalised patches. Prints a Markdown table of medians.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from suction_train.inference import InferenceNet
from suction_train.models import create_model
from suction_train.train import runtime


def unfolded(net: InferenceNet, model: torch.nn.Module) -> InferenceNet:
    """The same InferenceNet with the model as trained (batch norms and layer order kept)."""
    net.model = model.eval().to(net.rt.device, dtype=net.dtype, memory_format=net.fmt)
    net._run = net.model.probability
    return net


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=2048)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--precision", default="auto")
    args = parser.parse_args()
    rt = runtime(args.precision)
    rng = np.random.default_rng(0)
    x_rgb = rng.normal(size=(args.batch, 3, 32, 32)).astype(np.float32)
    x_depth = rng.normal(size=(args.batch, 1, 32, 32)).astype(np.float32)
    print(f"{rt.device.type}, {'bf16' if rt.bf16 else 'fp32'}, batch {args.batch}, median of {args.repeats}")
    print()
    print("| trunk | as trained: patches/s | folded (shipped): patches/s | time ratio |")
    print("|---|---|---|---|")
    for name in ("sgpa-compact", "sgpa-vgg16"):
        torch.manual_seed(0)
        model = create_model(name)
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.5, 0.5)
                m.running_var.uniform_(0.5, 2.0)
        nets = {"folded": InferenceNet(model, rt), "as trained": unfolded(InferenceNet(model, rt), model)}
        times: dict[str, list[float]] = {k: [] for k in nets}
        for net in nets.values():
            net(x_rgb[:64], x_depth[:64])  # warm-up
        for _ in range(args.repeats):  # interleaved, so that drift on a shared machine hits both
            for k, net in nets.items():
                t = time.perf_counter()
                net(x_rgb, x_depth)
                times[k].append(time.perf_counter() - t)
        med = {k: statistics.median(v) for k, v in times.items()}
        print(
            f"| {name.split('-')[1]} | {args.batch / med['as trained']:,.0f} | {args.batch / med['folded']:,.0f} "
            f"| {med['folded'] / med['as trained']:.2f}x |"
        )


if __name__ == "__main__":
    main()
