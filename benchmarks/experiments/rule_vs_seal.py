"""The curvature rules' measures of the lip's gap against the simulator's own, at recorded picks.

    .venv/bin/python benchmarks/experiments/rule_vs_seal.py "RUN/**/*.mcap" [--policy random] [--thresholds 0.8 1.0 1.2 1.5]

For every simulated pick of the episodes the glob finds (recursively) whose seal got as far as
measuring the ring (``planarity_m`` in its ground truth), and whose policy is ``--policy`` (the
action's ``policy``: ``random`` for a loop's exploration picks, which no rule chose; ``greedy``
for its detector's), it computes both curvature measures at the picked pixel from the recorded
depth: the quadric's predicted gap (``PointRules.lip_gap_m``) and the gap on the lip's circle
itself, less the depth's noise (``PointRules.ring_gap_m``). Prints Markdown, for each measure:
its median by band of the simulator's measure, and at each threshold the share of points the seal
fails on planarity (over 1.5 mm) that it catches and of the others it rules out; then the same for
the two together: either over its limit (the detector's default: quadric over 1.0 mm or circle
over 1.5 mm), and the circle with the quadric at each threshold. The circle is read twice: with
each sample's median alone, and with its third-deepest pixel as well (``PointRules.ring_pits``,
the detector's default; "circle with pits").
"""

from __future__ import annotations

import argparse
import glob

import numpy as np

from suction_data.dataset.point_rules import Pinhole, PointRules
from suction_data.episode import read_episode

SEAL_TOLERANCE_MM = 1.5  # SealParams.planarity_tol_m, the simulated cup's
#: The detector's defaults (``DetectorConfig().rules``): the quadric's limit and the circle's.
DEFAULT_QUADRIC_MM, DEFAULT_RING_MM = 1.0, 1.5


def picks(pattern: str, policy: str, cup_mm: float) -> dict[str, np.ndarray]:
    """The quadric's and the circle's measures and the simulator's planarity, mm, one per pick (a
    measure is NaN where the depth does not allow it: the rule then leaves the point alone)."""
    rules = PointRules.off(max_slope_deg=60.0, floor_z=0.0, cup_diameter_mm=cup_mm)
    pits = PointRules.off(max_slope_deg=60.0, floor_z=0.0, cup_diameter_mm=cup_mm, ring_pits=True)
    rows: dict[str, list[float]] = {"quadric": [], "ring": [], "pits": [], "seal": []}
    for path in sorted(glob.glob(pattern, recursive=True)):
        for a in read_episode(path).attempts:
            truth = a.sim
            if truth is None or "planarity_m" not in truth.values or a.action.policy != policy:
                continue
            k, depth = a.frame.intrinsics, a.frame.depth.metres()
            camera, pixel = Pinhole(k.fx, k.fy, k.cx, k.cy), np.array([a.action.pixel])
            rows["quadric"].append(rules.lip_gap_m(depth, camera, pixel)[0] * 1000)
            rows["ring"].append(rules.ring_gap_m(depth, camera, pixel)[0] * 1000)
            rows["pits"].append(pits.ring_gap_m(depth, camera, pixel)[0] * 1000)
            rows["seal"].append(truth.values["planarity_m"] * 1000)
    return {key: np.array(values) for key, values in rows.items()}


def _catch_table(label: str, ruled: dict[str, np.ndarray], bad: np.ndarray) -> None:
    print(f"\n| {label} | caught of {bad.sum()} failing on planarity | ruled out of {(~bad).sum()} others |")
    print("|---|---|---|")
    for name, out in ruled.items():
        print(f"| {name} | {out[bad].mean():.1%} | {out[~bad].mean():.1%} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("episodes", help="a glob of episode files, ** for any depth (quote it)")
    ap.add_argument("--policy", default="random")
    ap.add_argument("--cup-mm", type=float, default=20.0)
    ap.add_argument("--thresholds", type=float, nargs="+", default=[0.8, 1.0, 1.2, 1.5])
    args = ap.parse_args()
    got = picks(args.episodes, args.policy, args.cup_mm)
    meas = got["seal"]
    if not len(meas):
        raise SystemExit(f"no {args.policy} picks with a measured ring in {args.episodes}")
    bad = meas > SEAL_TOLERANCE_MM
    print(f"{len(meas)} {args.policy} picks")
    measures = (("quadric", "the quadric's prediction", "lip_gap_m"), ("ring", "the lip's circle, less noise", "ring_gap_m"),
                ("pits", "the lip's circle with pits, less noise", "ring_gap_m, ring_pits"))  # fmt: skip
    for name, label, function in measures:
        pred = got[name]
        known = np.isfinite(pred)
        print(f"\n**{label}** (`{function}`): correlation with the "
              f"simulator's {np.corrcoef(pred[known], meas[known])[0, 1]:.2f}; no measure at {(~known).sum()} "
              "picks, which the rule leaves alone\n")  # fmt: skip
        print("| simulator's planarity | picks | measure, median | 10th / 90th percentile |")
        print("|---|---|---|---|")
        for lo, hi in ((0, 0.5), (0.5, 1), (1, 1.5), (1.5, 2), (2, 3), (3, np.inf)):
            band = (meas >= lo) & (meas < hi) & known
            if band.any():
                p10, p50, p90 = np.percentile(pred[band], [10, 50, 90])
                print(f"| {lo:g}-{hi:g} mm | {band.sum()} | {p50:.2f} mm | {p10:.2f} / {p90:.2f} mm |")
        _catch_table("threshold", {f"{t:g} mm": pred > t for t in args.thresholds}, bad)
    ring = got["ring"] > DEFAULT_RING_MM
    both = {f"quadric over {DEFAULT_QUADRIC_MM:g} mm": got["quadric"] > DEFAULT_QUADRIC_MM,
            f"circle over {DEFAULT_RING_MM:g} mm": ring}  # fmt: skip
    for t in sorted({DEFAULT_QUADRIC_MM, *args.thresholds}):
        both[f"quadric over {t:g} mm or circle over {DEFAULT_RING_MM:g} mm"] = (got["quadric"] > t) | ring
    pitted = got["pits"] > DEFAULT_RING_MM
    both[f"circle with pits over {DEFAULT_RING_MM:g} mm"] = pitted
    for t in sorted({DEFAULT_QUADRIC_MM, *args.thresholds}):
        with_pits = f"quadric over {t:g} mm or circle with pits over {DEFAULT_RING_MM:g} mm"
        both[with_pits] = (got["quadric"] > t) | pitted
    _catch_table(f"the two together (the detector's default: quadric {DEFAULT_QUADRIC_MM:g}, circle with pits "
                 f"{DEFAULT_RING_MM:g} mm)", both, bad)  # fmt: skip


if __name__ == "__main__":
    main()
