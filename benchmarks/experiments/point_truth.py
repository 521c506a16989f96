"""How well does SGPA-Net rank the points of a bin? Scored against the simulator's own answer at
every point, not against a handful of picks.

    .venv/bin/python benchmarks/experiments/point_truth.py frames --out DIR [--frames 100] [--objects seen]
    .venv/bin/python benchmarks/experiments/point_truth.py score DIR --model NAME=SGPA_RUN [...] [--max-slope 40 --max-planarity 1.0]

``frames`` plays test scenes (the final tests' seeds, ``seeds.dev_seed(FINAL_SEED)``) and on
each frame runs the simulator's seal and static wrench checks (``sim_collect.cup.static_check``,
what a pick runs before its lift) at every point of the full-coverage grid: the two-step grid's
spacing (100 / 17 px) over the whole bin, 1,728 points. The bin is emptied by picking, each
time, a random point that the checks pass, so the frames depend on no network and every model
scored later sees the same ones. Each frame, with its truth, goes to ``DIR/frame-NNNN.npz``.

``score`` ranks each frame's points by each model (points the detector's geometric rules rule out
are never candidates, as in the detector) and reports, per model, averaged over frames:

- *chosen*: the share of frames where the point the detector would pick first (SGPA-Net over the
  whole bin, then the kernel E, or the surface centre) passes the checks;
- *top-1* / *precision@10*: the same for the most probable point, and the share of passing points
  among the ten most probable;
- *AUC*: how well SGPA-Net's probability separates passing from failing points in one frame (0.5:
  no better than chance), over frames that have both;
- the failures of the chosen points, by the check that fails.

It also reports the floor and the ceiling on the same frames: the share of candidate points that
pass (a random candidate), and the share of frames where any candidate passes; and what the rules
take away (passing points they rule out). The lift is not simulated, so the rare ``dropped`` picks
count as passes. Prints Markdown and writes
``DIR/scores-slopeN.json`` (N: ``--max-slope``, the slope rule's threshold). ``score``'s defaults,
60 degrees and the curvature and clearance rules off, are the detector's of when the benchmark was
written (so that the commands in docs/benchmarks.md repeat their figures); pass ``--max-slope 40
--max-planarity 1.0 --max-obstacle 10`` for today's detector. ``detect``'s defaults are today's
detector's; its figures from before the clearance rule repeat with ``--max-obstacle 0``.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np

from sim_collect import seal
from sim_collect.camera import camera_preset
from sim_collect.catalog import load_catalog
from sim_collect.collector import CollectConfig, SimCell, episode_rng
from sim_collect.cup import static_check
from sim_collect.robot import PickTarget
from sim_collect.scene import BinScene, connect
from suction_data.dataset.fre import SCORED_LABELS, region_labels
from suction_data.dataset.point_rules import PointRules
from suction_data.episode.records import CameraIntrinsics, PickAction, Pose
from suction_data.geometry import GRID_SIZE, PixelBox, grid_points, region_candidates
from suction_data.surface import pick_point
from suction_loop.evaluate import wilson
from suction_loop.learn import FINAL_SEED
from suction_loop.points import auc
from suction_loop.seeds import dev_seed
from suction_train.detector import TwoStepDetector, full_coverage_points
from suction_train.detector_config import DetectorConfig, RuntimeConfig
from suction_train.selection import SELECTIONS

#: Outcome codes in the frame files: the index into ``seal.OUTCOMES``; -1 where depth is missing.
NO_DEPTH = -1
PASS = seal.OUTCOMES.index(seal.HELD)
#: Over the whole bin there is no region edge, so the two centring selections are one.
WHOLE_BIN = ("kernel", "surface-centre")


def _frame_truth(scene: BinScene, cell: SimCell, frame, points: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    """(N,) outcome code of the static checks at each point, as a pick there would meet them."""
    depth, k, m = frame.depth.metres(), frame.intrinsics, frame.extrinsics.matrix
    codes = np.full(len(points), NO_DEPTH, np.int8)
    for i, (u, v) in enumerate(points):
        point = pick_point(depth, k, int(u), int(v), half=1)
        if point is None:
            continue
        world = m @ np.array([*point, 1.0])
        codes[i] = seal.OUTCOMES.index(static_check(scene, (world[0], world[1]), cell.config.cup).outcome)
    return codes


def make_frames(out: Path, frames: int, objects: str, seed: int, picks_per_arrangement: int) -> None:
    out.mkdir(parents=True, exist_ok=True)
    config = CollectConfig(out=out, picks=frames, objects=objects, seed=dev_seed(FINAL_SEED + seed))
    camera = camera_preset(config.camera)
    catalog = load_catalog(config.objects, cache_dir=config.cache_dir)
    client = connect()
    scene = BinScene(client, config.scene, catalog, camera)
    cell = SimCell(scene, config, base_ns=0)
    pick_rng = np.random.default_rng(seed)
    n, episode, t0 = 0, 0, time.perf_counter()
    while n < frames:
        rng = episode_rng(config.seed, episode)
        info = cell.begin_episode(episode, rng)
        roi = info.bin_roi
        assert roi is not None
        episode += 1
        for _ in range(picks_per_arrangement):
            if n >= frames or cell.bin_empty():
                break
            frame = cell.capture()
            points, shape = full_coverage_points(roi)
            # The two-step detector's points (each region's 17 x 17 grid) do not fall on the
            # full-coverage grid, so they get their own truth.
            region_points = np.concatenate([grid_points(r) for r in region_candidates(roi)])
            truth = _frame_truth(scene, cell, frame, np.concatenate([points, region_points]))
            codes, region_codes = truth[: len(points)], truth[len(points) :]
            k = frame.intrinsics
            np.savez_compressed(
                out / f"frame-{n:04d}.npz", rgb=frame.rgb, depth_m=frame.depth.metres().astype(np.float32),
                k=np.array([k.width, k.height, k.fx, k.fy, k.cx, k.cy]),
                translation=np.array(frame.extrinsics.translation), rotation=np.array(frame.extrinsics.rotation),
                roi=np.array([roi.u0, roi.v0, roi.u1, roi.v1]), points=points, shape=np.array(shape),
                codes=codes, region_points=region_points, region_codes=region_codes, episode=episode - 1,
            )  # fmt: skip
            n += 1
            good = np.flatnonzero(codes == PASS)
            print(f"frame {n}/{frames}: {len(good)} of {len(points)} points pass "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)  # fmt: skip
            if not len(good):
                break
            u, v = (int(x) for x in points[pick_rng.choice(good)])
            point = pick_point(frame.depth.metres(), frame.intrinsics, u, v, half=1)
            assert point is not None
            action = PickAction(pixel=(u, v), point=point, normal=(0.0, 0.0, -1.0), policy="oracle")
            cell.pick(PickTarget.from_action(frame, action))


def _load(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {name: z[name] for name in z.files}


def _camera(f: dict) -> tuple[CameraIntrinsics, Pose, PixelBox]:
    w, h, fx, fy, cx, cy = f["k"]
    k = CameraIntrinsics(int(w), int(h), float(fx), float(fy), float(cx), float(cy))
    tx, ty, tz = (float(x) for x in f["translation"])
    qx, qy, qz, qw = (float(x) for x in f["rotation"])
    pose = Pose((tx, ty, tz), (qx, qy, qz, qw))
    return k, pose, PixelBox(*(int(x) for x in f["roi"]))


#: The networks run in fp32 here, so that scores do not depend on the hardware's bf16.
FP32 = RuntimeConfig(precision="fp32")


def _detector_config(
    max_slope_deg: float | None,
    max_planarity_mm: float | None,
    max_obstacle_mm: float | None,
    **settings: object,
) -> DetectorConfig:
    """The detector's settings with these three rules (the others the detector's defaults) and
    ``settings`` (``DetectorConfig`` fields)."""
    rules = replace(PointRules(), max_slope_deg=max_slope_deg, max_planarity_mm=max_planarity_mm,
                    max_obstacle_mm=max_obstacle_mm)  # fmt: skip
    return replace(DetectorConfig(rules=rules), **settings)  # type: ignore[arg-type]


def score_frames(
    folder: Path,
    models: dict[str, Path],
    max_slope_deg: float | None = 60.0,
    max_planarity_mm: float | None = None,
    max_obstacle_mm: float | None = None,
) -> dict:
    paths = sorted(folder.glob("frame-*.npz"))
    if not paths:
        raise SystemExit(f"{folder} holds no frame-*.npz; run the frames step first")
    frames = [_load(p) for p in paths]
    config = _detector_config(max_slope_deg, max_planarity_mm, max_obstacle_mm)
    rules = TwoStepDetector.from_runs(
        None, next(iter(models.values())), config, mode="full-coverage", runtime=FP32
    )
    floor = {"frames": len(frames), "candidates": 0, "passing": 0, "frames_with_pass": 0,
             "passing_anywhere": 0, "passing_ruled_out": 0}  # fmt: skip
    random_pass: list[float] = []  # per frame with a candidate, the share of its candidates that pass
    allowed_of = []
    for f in frames:
        k, pose, _ = _camera(f)
        blocked = rules.blocked(f["depth_m"], k, pose, f["points"])
        allowed = ~blocked & (f["codes"] != NO_DEPTH)
        allowed_of.append(allowed)
        passing = f["codes"] == PASS
        floor["candidates"] += int(allowed.sum())
        floor["passing"] += int((passing & allowed).sum())
        floor["frames_with_pass"] += int((passing & allowed).any())
        floor["passing_anywhere"] += int(passing.sum())
        floor["passing_ruled_out"] += int((passing & blocked).sum())
        if allowed.any():  # the models are scored on the same frames: those with a candidate
            random_pass.append(float(passing[allowed].mean()))
    results: dict = {"floor": {**floor, "random": float(np.mean(random_pass))}, "models": []}
    for name, run in models.items():
        det = TwoStepDetector.from_runs(None, run, config, mode="full-coverage", runtime=FP32)
        rows: dict = {s: [] for s in WHOLE_BIN}
        fails: dict = {s: Counter() for s in WHOLE_BIN}
        top1, p10, aucs, seconds = [], [], [], 0.0
        by_outcome: dict = {}
        for f, allowed in zip(frames, allowed_of, strict=True):
            passing = f["codes"] == PASS
            t0 = time.perf_counter()
            prob = det.score_allowed(f["rgb"], f["depth_m"], f["points"], ~allowed)
            seconds += time.perf_counter() - t0
            cand = np.flatnonzero(allowed)
            if not len(cand):
                continue
            ranked = cand[np.argsort(-prob[cand], kind="stable")]
            for code in np.unique(f["codes"][cand]):
                at = prob[cand][f["codes"][cand] == code]
                by_outcome.setdefault(seal.OUTCOMES[code], []).extend(at.tolist())
            top1.append(bool(passing[ranked[0]]))
            p10.append(float(passing[ranked[:10]].mean()))
            frame_auc = auc(prob[cand], passing[cand])
            if frame_auc is not None:
                aucs.append(frame_auc)
            for s in WHOLE_BIN:
                det.selection = s
                prob_map = prob.reshape(tuple(f["shape"]))
                _, choice, _ = det._choose(prob_map, f["points"], (), ~allowed, f["depth_m"])
                # As the detector's policy: with no good point, the most probable candidate.
                i = ranked[0] if choice is None else choice[0] * int(f["shape"][1]) + choice[1]
                rows[s].append(bool(passing[i]))
                if not passing[i]:
                    fails[s][seal.OUTCOMES[f["codes"][i]] if f["codes"][i] >= 0 else "no_depth"] += 1
        det.selection = "kernel"
        for s in WHOLE_BIN:
            hits = rows[s]
            results["models"].append({
                "model": name, "run": str(run), "selection": s, "frames": len(hits),
                "chosen": float(np.mean(hits)), "chosen_ci95": wilson(sum(hits), len(hits)),
                "top1": float(np.mean(top1)), "precision_at_10": float(np.mean(p10)),
                "auc": float(np.mean(aucs)) if aucs else None, "auc_frames": len(aucs),
                "failures": dict(fails[s].most_common()), "scoring_s_per_frame": seconds / len(frames),
                "p_by_outcome": {o: {"points": len(v), "mean_p": float(np.mean(v)),
                                     "share_good": float(np.mean(np.asarray(v) > 0.5))}
                                 for o, v in sorted(by_outcome.items(), key=lambda kv: -len(kv[1]))},
            })  # fmt: skip
    return results


def _truth_at(f: dict) -> dict[tuple[int, int], int]:
    """Outcome code by pixel over both recorded grids (full coverage and the regions')."""
    if "region_codes" not in f:
        raise SystemExit("these frames hold no truth at the regions' points; record them again with this "
                         "version of the frames step")  # fmt: skip
    pts = np.concatenate([f["points"], f["region_points"]])
    codes = np.concatenate([f["codes"], f["region_codes"]])
    return {(int(u), int(v)): int(c) for (u, v), c in zip(pts, codes, strict=True)}


def detect_frames(
    folder: Path,
    sgpa: Path,
    fre: Path | None,
    modes: list[str],
    selections: list[str],
    max_slope_deg: float | None = 40.0,
    tries: int = 3,
    exact_labels: tuple[str, ...] = (),
    max_planarity_mm: float | None = None,
    top_regions: tuple[int, ...] = (1,),
    max_obstacle_mm: float | None = 10.0,
) -> list[dict]:
    """The detector itself (``TwoStepDetector.detect``, then its best guess as a policy makes) on
    each frame, scored by the recorded truth. A failed pick leaves the frame as it was (the lift is
    not simulated, and a failed seal moves nothing), so the next try is the same frame with the
    failed pixels excluded, as the loop's ``AvoidRepeats`` does, up to ``tries`` picks.

    ``exact_labels`` adds two-step detectors whose regions are ranked not by FRE-Net but by the
    FRE label itself, computed exactly from SGPA-Net on all 12 regions (mode
    ``exact-LABEL``): what FRE-Net would do if it imitated that label perfectly. ``top_regions``:
    the two-step detector once per K (``DetectorConfig.top_regions``; mode ``two-step-topK``
    for K > 1)."""
    frames = [_load(p) for p in sorted(folder.glob("frame-*.npz"))]
    truths = [_truth_at(f) for f in frames]
    rows: list[dict] = []
    maps: dict[int, dict] = {}  # SGPA-Net's maps of every region, per frame, for the exact labels
    variants = [(m, k) for m in modes for k in (top_regions if m == "two-step" else (1,))]
    runs = [*variants, *((f"exact-{label}", 1) for label in exact_labels)]
    for (mode, top), selection in ((v, s) for v in runs for s in selections):
        if mode == "full-coverage" and selection == "surface-centre-in-region":
            continue  # over the whole bin there is no region edge: the same as surface-centre
        exact = mode.removeprefix("exact-") if mode.startswith("exact-") else None
        config = _detector_config(max_slope_deg, max_planarity_mm, max_obstacle_mm, selection=selection,
                                  top_regions=top)  # fmt: skip
        det = TwoStepDetector.from_runs(
            fre if mode == "two-step" or exact else None, sgpa, config,
            mode="two-step" if exact else mode, runtime=FP32,
        )  # fmt: skip
        if top > 1:
            mode = f"two-step-top{top}"
        first, within, attempts, successes, moved = [], [], 0, 0, 0
        fails: Counter = Counter()
        t0 = time.perf_counter()
        for n, (f, truth) in enumerate(zip(frames, truths, strict=True)):
            k, pose, roi = _camera(f)
            rng = np.random.default_rng(n)
            exclude: list[tuple[int, int]] = []
            outcome = []
            if exact is not None:
                labels = _exact_labels(det, f, k, pose, roi, exact, maps.setdefault(n, {}))
                det.score_regions = lambda *_, labels=labels: labels  # type: ignore[method-assign]
            for _ in range(tries):
                d = det.detect(f["rgb"], f["depth_m"], k, roi, tuple(exclude), rng, pose)
                if d.empty and not det._best_guess(d, f["depth_m"], k, tuple(exclude)):
                    break
                assert d.pixel is not None
                code = truth[d.pixel]
                moved += "past_edge" in d.scores
                attempts += 1
                outcome.append(code == PASS)
                if code == PASS:
                    successes += 1
                    break
                fails[seal.OUTCOMES[code] if code >= 0 else "no_depth"] += 1
                exclude.append(d.pixel)
            first.append(bool(outcome and outcome[0]))
            within.append(any(outcome))
        rows.append({
            "mode": mode, "selection": selection, "frames": len(frames), "tries": tries,
            "first": float(np.mean(first)), "first_ci95": wilson(sum(first), len(first)),
            "within_tries": float(np.mean(within)), "attempts": attempts,
            "per_attempt": successes / max(attempts, 1),
            "per_attempt_ci95": wilson(successes, attempts), "past_edge_picks": moved,
            "failures": dict(fails.most_common()), "seconds": time.perf_counter() - t0,
        })  # fmt: skip
        print(_detect_row(rows[-1]), flush=True)
    return rows


def _exact_labels(
    det: TwoStepDetector, f: dict, k: CameraIntrinsics, pose: Pose, roi: PixelBox, label: str, cache: dict
) -> np.ndarray:
    """(12,) the FRE label of each region from SGPA-Net's scores, as the dataset build computes
    it (points the rules rule out count as 0); ``cache`` keeps the frame's maps between labels."""
    if not cache:
        scores, allowed = [], []
        for region in region_candidates(roi):
            points = grid_points(region)
            blocked = det.blocked(f["depth_m"], k, pose, points)
            scores.append(det.score_allowed(f["rgb"], f["depth_m"], points, blocked))
            allowed.append(~blocked)
        shape = (len(scores), GRID_SIZE, GRID_SIZE)
        cache.update(scores=np.stack(scores).reshape(shape), allowed=np.stack(allowed).reshape(shape))
    labels, _ = region_labels(cache["scores"], cache["allowed"], det.good_threshold, label)
    return labels


def _detect_row(r: dict) -> str:
    lo, hi = r["first_ci95"]
    fails = ", ".join(f"{k} {v}" for k, v in r["failures"].items())
    return (f"| {r['mode']} | {r['selection']} | {r['first']:.1%} ({lo:.1%}-{hi:.1%}) | "
            f"{r['per_attempt']:.1%} ({r['attempts']}) | {r['within_tries']:.1%} | {r['past_edge_picks']} | "
            f"{fails} | {r['seconds'] / r['frames']:.2f} |")  # fmt: skip


DETECT_HEADER = (
    "| mode | selection | first pick passes (95 % CI) | passes per pick (picks) | passes within tries "
    "| picks past the region's edge | failures | s/frame |\n|---|---|---|---|---|---|---|---|"
)


def markdown(results: dict) -> str:
    fl = results["floor"]
    lines = [
        f"{fl['frames']} frames; candidates (points the rules allow, with depth): {fl['candidates']}, "
        f"of which {fl['passing']} pass ({fl['passing'] / max(fl['candidates'], 1):.1%}); a random "
        f"candidate passes in {fl['random']:.1%} of frames on average; {fl['frames_with_pass']} frames "
        f"({fl['frames_with_pass'] / fl['frames']:.1%}) have a passing candidate. Of all "
        f"{fl['passing_anywhere']} passing grid points the rules rule out {fl['passing_ruled_out']} "
        f"({fl['passing_ruled_out'] / max(fl['passing_anywhere'], 1):.1%}).",
        "",
        "| model | selection | chosen passes (95 % CI) | top-1 | precision@10 | AUC | chosen fails by | s/frame |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results["models"]:
        lo, hi = r["chosen_ci95"]
        auc = "" if r["auc"] is None else f"{r['auc']:.3f}"
        fails = ", ".join(f"{k} {v}" for k, v in r["failures"].items())
        lines.append(f"| {r['model']} | {r['selection']} | {r['chosen']:.1%} ({lo:.1%}-{hi:.1%}) | "
                     f"{r['top1']:.1%} | {r['precision_at_10']:.1%} | {auc} | {fails} | "
                     f"{r['scoring_s_per_frame']:.2f} |")  # fmt: skip
    lines += [
        "",
        "SGPA-Net on the candidates, by the check's outcome: points, mean P(good), share above 0.5",
        "",
        "| model | " + " | ".join(seal.OUTCOMES[:-1]) + " |",
        "|---|" + "---|" * (len(seal.OUTCOMES) - 1),
    ]
    for r in results["models"]:
        if r["selection"] != "kernel":
            continue
        cells = []
        for o in seal.OUTCOMES[:-1]:
            b = r["p_by_outcome"].get(o)
            cells.append("" if b is None else f"{b['points']}: {b['mean_p']:.2f} / {b['share_good']:.0%}")
        lines.append(f"| {r['model']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="step", required=True)
    fr = sub.add_parser("frames", help="play test scenes and record the truth at every grid point")
    fr.add_argument("--out", type=Path, required=True)
    fr.add_argument("--frames", type=int, default=100)
    fr.add_argument("--objects", default="seen")
    fr.add_argument("--seed", type=int, default=0)
    fr.add_argument("--picks-per-arrangement", type=int, default=25)
    sc = sub.add_parser("score", help="rank the recorded frames' points by SGPA-Nets")
    sc.add_argument("folder", type=Path)
    sc.add_argument("--model", action="append", required=True, help="NAME=SGPA_RUN_FOLDER")
    sc.add_argument("--max-slope", type=float, default=60.0,
                    help="the slope rule, degrees (60, the default here; the detector's: 40)")  # fmt: skip
    sc.add_argument("--max-planarity", type=float, default=0.0,
                    help="the curvature rule, mm (0, the default here: off; the detector's: 1.0)")
    sc.add_argument("--max-obstacle", type=float, default=0.0,
                    help="the clearance rule, mm (0, the default here: off; the detector's: 10)")  # fmt: skip
    dt = sub.add_parser("detect", help="run the detector on the recorded frames, with retries")
    dt.add_argument("folder", type=Path)
    dt.add_argument("--sgpa", type=Path, required=True, help="SGPA-Net run folder")
    dt.add_argument("--fre", type=Path, help="FRE-Net run folder (for the two-step mode)")
    dt.add_argument("--modes", nargs="+", default=["two-step", "random-region", "full-coverage"])
    dt.add_argument("--selections", nargs="+", default=list(SELECTIONS))
    dt.add_argument("--max-slope", type=float, default=40.0, help="the detector's slope rule, degrees")
    dt.add_argument("--tries", type=int, default=3)
    dt.add_argument(
        "--max-planarity", type=float, default=1.0, help="the detector's curvature rule, mm (0: off)"
    )
    dt.add_argument("--max-obstacle", type=float, default=10.0, help="the detector's clearance rule, mm (0: off)")
    dt.add_argument("--name", default="", help="a label for the JSON file")
    dt.add_argument("--top-regions", type=int, nargs="+", default=[1],
                    help="the two-step detector's regions searched, once per value")  # fmt: skip
    dt.add_argument("--exact-labels", nargs="*", default=[], choices=SCORED_LABELS,
                    help="also rank regions by these FRE labels computed exactly by SGPA-Net")  # fmt: skip
    args = ap.parse_args()
    if args.step == "detect":
        modes = [m for m in args.modes if m != "two-step" or args.fre is not None]
        print(DETECT_HEADER)
        rows = detect_frames(args.folder, args.sgpa, args.fre, modes, args.selections, args.max_slope,
                             args.tries, tuple(args.exact_labels), args.max_planarity or None,
                             tuple(args.top_regions), args.max_obstacle or None)  # fmt: skip
        doc = {"sgpa": str(args.sgpa), "fre": str(args.fre), "max_slope_deg": args.max_slope,
               "max_planarity_mm": args.max_planarity or None, "max_obstacle_mm": args.max_obstacle or None,
               "rows": rows}  # fmt: skip
        planar = f"-planar{args.max_planarity:g}" if args.max_planarity else ""
        planar += f"-obstacle{args.max_obstacle:g}" if args.max_obstacle else ""
        name = f"detect-{args.name + '-' if args.name else ''}slope{args.max_slope:g}{planar}.json"
        (args.folder / name).write_text(json.dumps(doc, indent=2) + "\n")
        return
    if args.step == "frames":
        make_frames(args.out, args.frames, args.objects, args.seed, args.picks_per_arrangement)
        return
    models = dict(m.split("=", 1) for m in args.model)
    results = score_frames(args.folder, {k: Path(v) for k, v in models.items()}, args.max_slope,
                           args.max_planarity or None, args.max_obstacle or None)  # fmt: skip
    results["max_slope_deg"] = args.max_slope
    results["max_obstacle_mm"] = args.max_obstacle or None
    planar = f"-planar{args.max_planarity:g}" if args.max_planarity else ""
    planar += f"-obstacle{args.max_obstacle:g}" if args.max_obstacle else ""
    (args.folder / f"scores-slope{args.max_slope:g}{planar}.json").write_text(
        json.dumps(results, indent=2) + "\n"
    )
    print(markdown(results))


if __name__ == "__main__":
    main()
