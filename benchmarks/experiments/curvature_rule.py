"""How well does the curvature rule (``PointRules.lip_gap_m``) find the points where the simulator's
seal fails on planarity? Scored on frames recorded by ``benchmarks/experiments/point_truth.py frames``.

    .venv/bin/python benchmarks/experiments/curvature_rule.py FRAMES [FRAMES ...] [--thresholds 1.0 1.5 2.0]

For every grid point whose truth is ``held`` or ``not_planar`` it computes the lip's predicted gap
from the recorded (noisy) depth and reports, per folder: the AUC of the gap against the truth
(the share of pairs where a ``not_planar`` point's gap exceeds a holding one's), and, at each
threshold, the share of ``not_planar`` points the rule catches and of holding points it loses;
and the rule's time per frame (1,728 points).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from sim_collect import seal
from suction_data.dataset.point_rules import Pinhole, PointRules

HELD, NOT_PLANAR = seal.OUTCOMES.index(seal.HELD), seal.OUTCOMES.index(seal.NOT_PLANAR)


def _auc(bad: np.ndarray, good: np.ndarray) -> float:
    """P(a not_planar point's gap exceeds a holding point's), ties counting one half."""
    good = np.sort(good)
    below = np.searchsorted(good, bad, side="left")
    tied = np.searchsorted(good, bad, side="right") - below
    return float((below.sum() + 0.5 * tied.sum()) / (len(bad) * len(good)))


def score(folder: Path, thresholds: list[float]) -> str:
    rules = PointRules.off(max_slope_deg=60.0, floor_z=0.0, max_planarity_mm=1.5)
    good, bad, seconds, frames = [], [], 0.0, 0
    for path in sorted(folder.glob("frame-*.npz")):
        with np.load(path, allow_pickle=False) as f:
            _, _, fx, fy, cx, cy = f["k"]
            t0 = time.perf_counter()
            gap = rules.lip_gap_m(f["depth_m"], Pinhole(fx, fy, cx, cy), f["points"])
            seconds += time.perf_counter() - t0
            good.append(gap[f["codes"] == HELD])
            bad.append(gap[f["codes"] == NOT_PLANAR])
            frames += 1
    if not frames:
        raise SystemExit(f"{folder} holds no frame-*.npz")
    g, b = np.concatenate(good), np.concatenate(bad)
    unknown = np.isnan(g).mean(), np.isnan(b).mean()
    g, b = g[np.isfinite(g)], b[np.isfinite(b)]
    lines = [f"{folder}: {frames} frames, {len(g)} holding and {len(b)} not_planar points with a gap "
             f"(unknown: {unknown[0]:.2%} / {unknown[1]:.2%}); AUC {_auc(b, g):.3f}; median gap "
             f"{np.median(g) * 1e3:.2f} / {np.median(b) * 1e3:.2f} mm; {seconds / frames * 1e3:.0f} ms a frame",
             "", "| threshold | not_planar caught | holding lost |", "|---|---|---|"]  # fmt: skip
    for t in thresholds:
        lines.append(f"| {t:g} mm | {np.mean(b > t / 1e3):.1%} | {np.mean(g > t / 1e3):.1%} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", type=Path, nargs="+")
    ap.add_argument("--thresholds", type=float, nargs="+", default=[1.0, 1.5, 2.0])
    args = ap.parse_args()
    for folder in args.folders:
        print(score(folder, args.thresholds), "\n", flush=True)


if __name__ == "__main__":
    main()
