"""The curvature rule's predicted lip gap against the simulator's own measure, at recorded picks.

    .venv/bin/python benchmarks/rule_vs_seal.py "RUN/**/*.mcap" [--policy random] [--thresholds 0.8 1.0 1.2 1.5]

For every simulated pick of the episodes the glob finds (recursively) whose seal got as far as
measuring the ring (``planarity_m`` in its ground truth), and whose policy is ``--policy`` (the
action's ``policy``: ``random`` for a loop's exploration picks, which no rule chose; ``greedy``
for its detector's), it computes ``PointRules.lip_gap_m`` at the picked pixel from the recorded
depth. Prints Markdown: the prediction's median by band of the simulator's measure, and at each
threshold the share of points the seal fails on planarity (over 1.5 mm) that the rule catches
and of the others it rules out.
"""

from __future__ import annotations

import argparse
import glob

import numpy as np

from suction_data.dataset.point_rules import Pinhole, PointRules
from suction_data.episode import read_episode

SEAL_TOLERANCE_MM = 1.5  # SealParams.planarity_tol_m, the simulated cup's


def picks(pattern: str, policy: str, cup_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """(the rule's predicted gap, the simulator's planarity), mm, one per pick."""
    rules = PointRules(cup_diameter_mm=cup_mm)
    predicted, measured = [], []
    for path in sorted(glob.glob(pattern, recursive=True)):
        for a in read_episode(path).attempts:
            truth = a.sim
            if truth is None or "planarity_m" not in truth.values or a.action.policy != policy:
                continue
            k = a.frame.intrinsics
            gap = rules.lip_gap_m(
                a.frame.depth.metres(), Pinhole(k.fx, k.fy, k.cx, k.cy), np.array([a.action.pixel])
            )
            predicted.append(gap[0] * 1000)
            measured.append(truth.values["planarity_m"] * 1000)
    pred, meas = np.array(predicted), np.array(measured)
    ok = np.isfinite(pred)
    return pred[ok], meas[ok]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("episodes", help="a glob of episode files, ** for any depth (quote it)")
    ap.add_argument("--policy", default="random")
    ap.add_argument("--cup-mm", type=float, default=20.0)
    ap.add_argument("--thresholds", type=float, nargs="+", default=[0.8, 1.0, 1.2, 1.5])
    args = ap.parse_args()
    pred, meas = picks(args.episodes, args.policy, args.cup_mm)
    if not len(pred):
        raise SystemExit(f"no {args.policy} picks with a measured ring in {args.episodes}")
    print(f"{len(pred)} {args.policy} picks; correlation {np.corrcoef(pred, meas)[0, 1]:.2f}\n")
    print("| simulator's planarity | picks | rule's prediction, median | 10th / 90th percentile |")
    print("|---|---|---|---|")
    for lo, hi in ((0, 0.5), (0.5, 1), (1, 1.5), (1.5, 2), (2, 3), (3, np.inf)):
        band = (meas >= lo) & (meas < hi)
        if band.any():
            p10, p50, p90 = np.percentile(pred[band], [10, 50, 90])
            print(f"| {lo:g}-{hi:g} mm | {band.sum()} | {p50:.2f} mm | {p10:.2f} / {p90:.2f} mm |")
    bad = meas > SEAL_TOLERANCE_MM
    print(
        f"\n| threshold | caught of {bad.sum()} failing on planarity | ruled out of {(~bad).sum()} others |"
    )
    print("|---|---|---|")
    for t in args.thresholds:
        print(f"| {t:g} mm | {(pred[bad] > t).mean():.1%} | {(pred[~bad] > t).mean():.1%} |")


if __name__ == "__main__":
    main()
