"""The clearance rule (``PointRules.obstructed``) under depth noise, and its verdicts on recorded
frames, for comparing two versions of the rule.

    .venv/bin/python benchmarks/experiments/clearance_noise.py [--episodes GLOB --save FILE [--compare FILE]]

First, flat faces at 0.90, 1.00 and 1.08 m with the D435-like noise of ``sim_collect.noise``
(sigma = z^2 x 0.08 / (615 x 0.05)), 850 points each: the share the rule at 10 mm rules out.
Then, with ``--episodes``, every third frame of those episodes on a 5 px grid, the points the slope
and floor rules pass: the rule's verdicts are saved to FILE (npz), and with ``--compare`` set
against an earlier save. To measure an older version, run this script with ``PYTHONPATH`` set to a
checkout of it (the script uses only ``PointRules`` and the episode reader).
"""

from __future__ import annotations

import argparse
import glob
from pathlib import Path

import numpy as np

from suction_data.dataset.point_rules import Pinhole, PointRules
from suction_data.episode import read_episode


def noisy_faces(rules: PointRules) -> None:
    camera = Pinhole(615.0, 615.0, 320.0, 240.0)
    rng = np.random.default_rng(0)
    points = np.stack(np.meshgrid(np.arange(120, 520, 12), np.arange(90, 390, 12)), -1).reshape(-1, 2)
    print("| depth | sigma | points | ruled out |\n|---|---|---|---|")
    for z in (0.9, 1.0, 1.08):
        sigma = z * z * 0.08 / (615 * 0.05)
        depth = (z + sigma * rng.standard_normal((480, 640))).astype(np.float32)
        out = rules.obstructed(depth, camera, None, points)
        print(f"| {z:.2f} m | {sigma * 1000:.1f} mm | {len(points)} | {out.mean():.1%} |")


def frame_verdicts(rules: PointRules, pattern: str) -> np.ndarray:
    verdicts = []
    for path in sorted(glob.glob(pattern)):
        for a in read_episode(path).attempts[::3]:
            k, depth = a.frame.intrinsics, a.frame.depth.metres()
            camera = Pinhole(k.fx, k.fy, k.cx, k.cy)
            pose = None if a.frame.extrinsics is None else a.frame.extrinsics.matrix
            vv, uu = np.mgrid[140:340:5, 160:480:5]
            points = np.stack([uu.ravel(), vv.ravel()], 1)
            points = points[
                ~(rules.steep(depth, camera, points, None) | rules.on_floor(depth, camera, pose, points))
            ]
            verdicts.append(rules.obstructed(depth, camera, pose, points))
    if not verdicts:
        raise SystemExit(f"no episodes match {pattern}")
    return np.concatenate(verdicts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", help="a glob of episodes (.mcap), quoted")
    parser.add_argument("--save", type=Path, help="where to write the verdicts (npz)")
    parser.add_argument("--compare", type=Path, help="an earlier --save to compare with")
    args = parser.parse_args()
    rules = PointRules.off(max_slope_deg=60.0, floor_z=0.0, max_obstacle_mm=10.0)
    noisy_faces(rules)
    if args.episodes is None:
        return
    verdicts = frame_verdicts(rules, args.episodes)
    print(f"\n{len(verdicts)} points the slope and floor rules pass; ruled out: {int(verdicts.sum())}")
    if args.save:
        np.savez_compressed(args.save, verdicts=verdicts)
    if args.compare:
        before = np.load(args.compare)["verdicts"]
        if before.shape != verdicts.shape:
            raise SystemExit(f"{args.compare} holds {len(before)} points, not {len(verdicts)}: other frames")
        print(f"ruled out by both {int((before & verdicts).sum())}, only before {int((before & ~verdicts).sum())}, "
              f"only now {int((verdicts & ~before).sum())}")  # fmt: skip


if __name__ == "__main__":
    main()
