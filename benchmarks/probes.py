"""Probe labelling speed: labelled points per second on one worker, batched (``static_checks``,
the collector's way) against one point at a time (``static_check``, the way before), in one run.

    .venv/bin/python benchmarks/probes.py [--frames 8] [--points 500] [--objects seen] [--out FILE]

Frames come from a fresh arrangement per frame (the ``dev`` scenes of seed 0, a full bin each);
each frame's pixels are drawn as a collection draws them (``probe.draw_pixels``). Per frame, both
ways label the same pixels (the outcomes are checked equal) and are timed; the figure is the median
over frames of points per second, and the ratio of the medians. The rendered surface's first
synchronisation of an arrangement is included (a collection pays it once per arrangement). Prints
Markdown and, with ``--out``, writes the figures as JSON beside the CPU model.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
from machine import cpu_model

from sim_collect.camera import camera_preset
from sim_collect.catalog import load_catalog
from sim_collect.collector import CollectConfig, SimCell, episode_rng
from sim_collect.cup import static_check
from sim_collect.probe import draw_pixels, probe_pixels
from sim_collect.scene import BinScene, connect
from suction_data.surface import pick_point
from suction_loop.seeds import dev_seed


def _one_at_a_time(scene: BinScene, cell: SimCell, frame, pixels: np.ndarray) -> list[str]:  # type: ignore[no-untyped-def]
    depth, k, m = frame.depth.metres(), frame.intrinsics, frame.extrinsics.matrix
    outcomes = []
    for u, v in pixels:
        point = pick_point(depth, k, int(u), int(v), half=1)
        if point is None:
            continue
        world = m @ np.array([*point, 1.0])
        outcomes.append(static_check(scene, (world[0], world[1]), cell.config.cup).outcome)
    return outcomes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--points", type=int, default=500)
    ap.add_argument("--objects", default="seen")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    config = CollectConfig(out=Path("unused"), picks=1, objects=args.objects, seed=dev_seed(0))
    scene = BinScene(connect(), config.scene, load_catalog(config.objects), camera_preset(config.camera))
    cell = SimCell(scene, config, base_ns=0)
    rng = np.random.default_rng(0)
    rows = []
    for f in range(args.frames):
        info = cell.begin_episode(f, episode_rng(config.seed, f))
        assert info.bin_roi is not None
        frame = cell.capture()
        pixels = draw_pixels(frame, info.bin_roi, args.points, 0.75, rng)
        t0 = time.perf_counter()
        probes = probe_pixels(scene, config.cup, frame, pixels)
        t1 = time.perf_counter()
        # The same arrangement again, so that both ways pay the surface's first synchronisation.
        cell.begin_episode(f, episode_rng(config.seed, f))
        frame = cell.capture()
        t2 = time.perf_counter()
        one_by_one = _one_at_a_time(scene, cell, frame, pixels)
        t3 = time.perf_counter()
        if list(probes.outcomes) != one_by_one:
            raise SystemExit(f"frame {f}: the batched and the single-point checks disagree")
        rows.append({"points": len(probes), "passed": int(probes.passed.sum()),
                     "batched_per_s": len(probes) / (t1 - t0), "single_per_s": len(one_by_one) / (t3 - t2)})  # fmt: skip
    batched = statistics.median(r["batched_per_s"] for r in rows)
    single = statistics.median(r["single_per_s"] for r in rows)
    doc = {"cpu": cpu_model(), "frames": args.frames, "points_per_frame": args.points, "objects": args.objects,
           "median_points_per_s": {"batched": batched, "one_at_a_time": single}, "ratio": batched / single,
           "passed_share": sum(r["passed"] for r in rows) / sum(r["points"] for r in rows), "frames_detail": rows}  # fmt: skip
    print(f"{doc['cpu']}; {args.frames} frames of {args.points} probes ({args.objects}), one worker\n")
    print("| way | labelled points per second (median over frames) |\n|---|---|")
    print(f"| batched (`static_checks`) | {batched:,.0f} |\n| one at a time (`static_check`) | {single:,.0f} |")
    print(f"\nratio {batched / single:.2f}x; {doc['passed_share']:.1%} of the probed points pass")
    if args.out:
        args.out.write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
