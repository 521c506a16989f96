"""Detection latency per stage: the two-step detector against fully covered SGPA, on CPU (and on
CUDA where there is one), for VGG-16 and the compact trunk.

    .venv/bin/python benchmarks/detect.py [--frames 20] [--trunks compact vgg16 dense]
        [--precisions fp32 "bf16 autocast" "bf16 one batch" bf16 "bf16 compiled"] [--rules default learned]

``dense`` is the compact FRE-Net with the fully convolutional SGPA-Net (``sgpa-dense``) at its own
spacing, ``detector.grid = 25``: 625 points a region, each region one pass; its full coverage is
the bin at that spacing too. The other trunks score the paper's 289 points a region as patches.
``--rules``: ``default``, the detector's geometric rules (they run before SGPA-Net, and their time
is in its stage), or ``learned``, the networks alone (only the bin's floor and walls ruled out, kernel E: the
sealed benchmark's ``learned`` row); each is a row.

Models are randomly initialised (latency does not depend on the weights); the SGPA threshold is
set so that the first region always has a good point, which is the common case of a trained
detector (a fallback costs one more SGPA batch). Frames are synthetic 640 x 480 RGB-D. "bf16" is the detector as shipped (bf16 weights);
"bf16 autocast" is the earlier way (fp32 weights under autocast), measured in the same run;
"bf16 compiled" adds ``torch.compile`` with frozen weights (``--compile``; compiled in warm-up).
"bf16 one batch" is the shipped detector with each stage's patches in one batch instead of chunks
of ``max_batch`` (128 on the CPU); "bf16 autocast" runs one batch too, as it did before chunks.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time
from dataclasses import replace

import numpy as np
import torch
from machine import cpu_model

from suction_data.geometry import PixelBox
from suction_data.synthetic import BIN_BOX, INTRINSICS, synthetic_scene
from suction_loop.points import learned_detector
from suction_train.detector import TwoStepDetector, full_coverage_points
from suction_train.detector_config import DetectorConfig, RuntimeConfig
from suction_train.inference import InferenceNet
from suction_train.models import create_model
from suction_train.selection import select_point


class AutocastNet(InferenceNet):
    """The detector's networks as they ran before bf16 weights: fp32 weights under autocast (the
    baseline that the shipped ``InferenceNet`` is measured against)."""

    # An InferenceNet only so that it can stand in the detector's slots: it replaces the whole
    # call, so the base's set-up (folded, converted weights) is deliberately not run.
    def __init__(self, net) -> None:
        self.rt, self.fmt = net.rt, net.fmt
        self.model = net.model.float()

    def __call__(self, x_rgb: np.ndarray, x_depth: np.ndarray) -> np.ndarray:
        with torch.no_grad(), torch.autocast(self.rt.device.type, dtype=torch.bfloat16):
            r = torch.from_numpy(x_rgb).to(self.rt.device, memory_format=self.fmt)
            d = torch.from_numpy(x_depth).to(self.rt.device, memory_format=self.fmt)
            out = self.model.probability(r, d).float()
        if self.rt.device.type == "cuda":
            torch.cuda.synchronize()
        return out.cpu().numpy()


#: The detector's configurations a row can run: the rules as shipped (with the kernel E alone, as
#: the rows before ``--rules`` measured), or none of them.
RULES = {"default": lambda: DetectorConfig(selection="kernel"), "learned": learned_detector}
PRECISIONS = ("fp32", "bf16 autocast", "bf16 one batch", "bf16", "bf16 compiled")


def p(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--trunks", nargs="+", default=["compact", "vgg16"], choices=["compact", "vgg16", "dense"])
    parser.add_argument("--precisions", nargs="+", default=list(PRECISIONS))
    parser.add_argument("--rules", nargs="+", default=["default"], choices=list(RULES))
    args = parser.parse_args()
    unknown = set(args.precisions) - set(PRECISIONS)
    if unknown:
        parser.error(f"unknown precisions {sorted(unknown)}; known: {', '.join(PRECISIONS)}")
    rng = np.random.default_rng(0)
    frames = [synthetic_scene(rng)[:2] for _ in range(4)]
    roi = PixelBox(*BIN_BOX)
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    print(f"{cpu_model()}; {args.frames} frames; bin {roi.width}x{roi.height} px; two-step = 12 regions "
          "+ one region's points\n")  # fmt: skip
    print("| device | trunk | rules | precision | points (region / full) | FRE ms | SGPA ms | select ms | "
          "two-step total ms (median / p95) | full coverage ms (median) | speed-up |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for device, trunk, rules, precision in itertools.product(devices, args.trunks, args.rules, args.precisions):
        if device == "cuda" and precision == "fp32":
            continue
        runtime = RuntimeConfig(device=device, precision=precision.split()[0],
                                compile=precision.endswith("compiled"),
                                max_batch=1 << 30 if precision == "bf16 one batch" else None)  # fmt: skip
        grid = 25 if trunk == "dense" else 17
        pts, shape = full_coverage_points(roi, grid)
        fre = create_model("fre-compact" if trunk == "dense" else f"fre-{trunk}")
        config = replace(RULES[rules](), grid=grid)
        det = TwoStepDetector(fre, create_model(f"sgpa-{trunk}"), config, runtime=runtime)
        # Every point good (``DetectorConfig`` checks that a threshold is in (0, 1); the
        # detector reads its own attribute).
        det.good_threshold = -1.0
        if precision == "bf16 autocast":
            det.fre, det.sgpa = AutocastNet(det.fre), AutocastNet(det.sgpa)
        for rgb, depth in frames[:2]:  # warm-up: oneDNN and cuDNN pick their kernels
            det.detect(rgb, depth, INTRINSICS, roi)
            det.score_points(rgb, depth, pts)
        stages: dict[str, list[float]] = {"fre": [], "sgpa": [], "select": [], "total": []}
        full: list[float] = []
        for i in range(args.frames):
            rgb, depth = frames[i % len(frames)]
            d = det.detect(rgb, depth, INTRINSICS, roi)
            for k in stages:
                stages[k].append(d.timings[k])
            t0 = time.perf_counter()
            # Full coverage as the detector's own mode runs it: ruled-out points not scored.
            blocked = det.blocked(depth, INTRINSICS, None, pts)
            prob = det.score_allowed(rgb, depth, pts, blocked).reshape(shape)
            select_point((prob > 0.5).astype(np.uint8), prob)
            full.append(time.perf_counter() - t0)
        two = statistics.median(stages["total"])
        print(f"| {device} | {trunk} | {rules} | {precision} | {grid * grid} / {len(pts)} | "
              f"{p(stages['fre'], 50):.1f} | {p(stages['sgpa'], 50):.1f} | "
              f"{p(stages['select'], 50):.2f} | {two * 1e3:.1f} / {p(stages['total'], 95):.1f} | "
              f"{statistics.median(full) * 1e3:.1f} | {statistics.median(full) / two:.1f}x |")  # fmt: skip


if __name__ == "__main__":
    main()
