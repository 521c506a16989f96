"""How well does SGPA-Net rank the points of a bin? Scored against the simulator's own answer at
every point, not against a handful of picks.

    .venv/bin/python benchmarks/point_truth.py frames --out DIR [--frames 100] [--objects seen]
    .venv/bin/python benchmarks/point_truth.py score DIR --model NAME=SGPA_RUN [...] [--max-slope 60]

``frames`` plays test scenes (the final tests' seeds, ``TEST_SEED_OFFSET + FINAL_SEED``) and on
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
``DIR/scores-slopeN.json`` (N: ``--max-slope``, the slope rule's threshold; 60 degrees as in the
detector).
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path

import numpy as np

from sim_collect import seal
from sim_collect.camera import camera_preset
from sim_collect.catalog import load_catalog
from sim_collect.collector import CollectConfig, SimCell, episode_rng
from sim_collect.cup import static_check
from sim_collect.robot import PickTarget
from sim_collect.scene import BinScene, connect
from suction_data.episode.records import CameraIntrinsics, PickAction, Pose
from suction_data.geometry import PixelBox
from suction_data.surface import pick_point
from suction_loop.evaluate import TEST_SEED_OFFSET, wilson
from suction_loop.learn import FINAL_SEED
from suction_train.detector import TwoStepDetector, full_coverage_points
from suction_train.selection import SELECTIONS

#: Outcome codes in the frame files: the index into ``seal.OUTCOMES``; -1 where depth is missing.
NO_DEPTH = -1
PASS = seal.OUTCOMES.index(seal.HELD)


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
    config = CollectConfig(out=out, picks=frames, objects=objects, seed=TEST_SEED_OFFSET + FINAL_SEED + seed)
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
            codes = _frame_truth(scene, cell, frame, points)
            k = frame.intrinsics
            np.savez_compressed(
                out / f"frame-{n:04d}.npz", rgb=frame.rgb, depth_m=frame.depth.metres().astype(np.float32),
                k=np.array([k.width, k.height, k.fx, k.fy, k.cx, k.cy]),
                translation=np.array(frame.extrinsics.translation), rotation=np.array(frame.extrinsics.rotation),
                roi=np.array([roi.u0, roi.v0, roi.u1, roi.v1]), points=points, shape=np.array(shape),
                codes=codes, episode=episode - 1,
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
    pose = Pose(tuple(float(x) for x in f["translation"]), tuple(float(x) for x in f["rotation"]))
    return k, pose, PixelBox(*(int(x) for x in f["roi"]))


def _auc(score: np.ndarray, label: np.ndarray) -> float | None:
    """P(a passing point scores above a failing one), ties counting one half (a saturated
    network ties many points at 1.0)."""
    pos, neg = score[label], np.sort(score[~label])
    if not len(pos) or not len(neg):
        return None
    below = np.searchsorted(neg, pos, side="left")
    tied = np.searchsorted(neg, pos, side="right") - below
    return float((below.sum() + 0.5 * tied.sum()) / (len(pos) * len(neg)))


def score_frames(folder: Path, models: dict[str, Path], max_slope_deg: float | None = 60.0) -> dict:
    paths = sorted(folder.glob("frame-*.npz"))
    if not paths:
        raise SystemExit(f"{folder} holds no frame-*.npz; run the frames step first")
    frames = [_load(p) for p in paths]
    rules = TwoStepDetector.from_runs(
        None, next(iter(models.values())), mode="full-coverage", max_slope_deg=max_slope_deg, precision="fp32"
    )
    floor = {"frames": len(frames), "candidates": 0, "passing": 0, "frames_with_pass": 0,
             "passing_anywhere": 0, "passing_ruled_out": 0, "random": []}  # fmt: skip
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
            floor["random"].append(float(passing[allowed].mean()))
    results: dict = {"floor": {**floor, "random": float(np.mean(floor["random"]))}, "models": []}
    for name, run in models.items():
        det = TwoStepDetector.from_runs(
            None, run, mode="full-coverage", max_slope_deg=max_slope_deg, precision="fp32"
        )
        rows: dict = {s: [] for s in SELECTIONS}
        fails: dict = {s: Counter() for s in SELECTIONS}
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
            auc = _auc(prob[cand], passing[cand])
            if auc is not None:
                aucs.append(auc)
            for s in SELECTIONS:
                det.selection = s
                prob_map = prob.reshape(tuple(f["shape"]))
                _, choice = det._choose(prob_map, f["points"], (), ~allowed, f["depth_m"])
                # As the detector's policy: with no good point, the most probable candidate.
                i = ranked[0] if choice is None else choice[0] * int(f["shape"][1]) + choice[1]
                rows[s].append(bool(passing[i]))
                if not passing[i]:
                    fails[s][seal.OUTCOMES[f["codes"][i]] if f["codes"][i] >= 0 else "no_depth"] += 1
        det.selection = "kernel"
        for s in SELECTIONS:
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
    sc.add_argument("--max-slope", type=float, default=60.0, help="the detector's slope rule, degrees")
    args = ap.parse_args()
    if args.step == "frames":
        make_frames(args.out, args.frames, args.objects, args.seed, args.picks_per_arrangement)
        return
    models = dict(m.split("=", 1) for m in args.model)
    results = score_frames(args.folder, {k: Path(v) for k, v in models.items()}, args.max_slope)
    results["max_slope_deg"] = args.max_slope
    (args.folder / f"scores-slope{args.max_slope:g}.json").write_text(json.dumps(results, indent=2) + "\n")
    print(markdown(results))


if __name__ == "__main__":
    main()
