"""Batched SGPA-Net inference as FRE labelling runs it: patches per second, the network as shipped
(batch norms folded into convolutions) against the same network unfolded, in
the same run, for the compact trunk (the ``cpu`` preset) and VGG-16; then the folded network
with each call of ``--batch`` patches split into chunks of ``--max-batch`` (``InferenceNet``'s
``max_batch``).

    .venv/bin/python benchmarks/inference.py [--batch 2048] [--repeats 7] [--max-batch 2048 512 256 128 64]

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
from suction_train.models import TwoStreamNet, create_model
from suction_train.train import Runtime, runtime


def unfolded(net: InferenceNet, model: TwoStreamNet) -> InferenceNet:
    """The same InferenceNet with the model as trained (batch norms and layer order kept)."""
    # Two calls, as InferenceNet makes them: torch's stubs take ``memory_format`` only on its own.
    net.model = model.eval().to(net.rt.device, dtype=net.dtype).to(memory_format=net.fmt)
    net._run = net.model.probability
    return net


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=2048)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--precision", default="auto")
    parser.add_argument("--max-batch", type=int, nargs="+", default=[2048, 512, 256, 128, 64])
    args = parser.parse_args()
    rt = runtime(args.precision)
    rng = np.random.default_rng(0)
    x_rgb = rng.normal(size=(args.batch, 3, 32, 32)).astype(np.float32)
    x_depth = rng.normal(size=(args.batch, 1, 32, 32)).astype(np.float32)
    print(f"{rt.device.type}, {'bf16' if rt.bf16 else 'fp32'}, batch {args.batch}, median of {args.repeats}")
    print()
    print(f"| trunk | as trained, one batch of {args.batch}: patches/s | folded: patches/s | time ratio |")
    print("|---|---|---|---|")
    chunked: dict[str, dict[int, float]] = {}
    for name in ("sgpa-compact", "sgpa-vgg16"):
        torch.manual_seed(0)
        model = create_model(name)
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                assert m.running_mean is not None and m.running_var is not None  # tracked by default
                m.running_mean.uniform_(-0.5, 0.5)
                m.running_var.uniform_(0.5, 2.0)
        whole = args.batch
        nets = {"folded": InferenceNet(model, rt, max_batch=whole),
                "as trained": unfolded(InferenceNet(model, rt, max_batch=whole), model)}  # fmt: skip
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
        chunked[name] = _chunked(model, rt, x_rgb, x_depth, args.max_batch, args.repeats)
    print()
    print(f"Folded, a call of {args.batch} patches in chunks (time ratio against the first column):")
    print()
    print("| trunk | " + " | ".join(f"max_batch {b}: patches/s" for b in args.max_batch) + " | ratio at the best |")
    print("|---|" + "---|" * (len(args.max_batch) + 1))
    for name, by_size in chunked.items():
        best = min(by_size.values())
        cells = " | ".join(f"{args.batch / by_size[b]:,.0f}" for b in args.max_batch)
        print(f"| {name.split('-')[1]} | {cells} | {best / by_size[args.max_batch[0]]:.2f}x |")


def _chunked(
    model: TwoStreamNet, rt: Runtime, x_rgb: np.ndarray, x_depth: np.ndarray, sizes: list[int], repeats: int
) -> dict[int, float]:
    """Median seconds of one call per chunk size, interleaved."""
    nets = {b: InferenceNet(model, rt, max_batch=b) for b in sizes}
    for net in nets.values():
        net(x_rgb[:256], x_depth[:256])
    times: dict[int, list[float]] = {b: [] for b in sizes}
    for _ in range(repeats):
        for b, net in nets.items():
            t = time.perf_counter()
            net(x_rgb, x_depth)
            times[b].append(time.perf_counter() - t)
    return {b: statistics.median(v) for b, v in times.items()}


if __name__ == "__main__":
    main()
