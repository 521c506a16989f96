"""How good is each FRE label as a way to choose the region, with FRE-Net's imitation of it taken
out: regions ranked by the label itself, computed by the run's last SGPA-Net on all 12 regions
of the frame (what FRE-Net is trained to predict), against the run's own two-step, random region
and SGPA-Net over the whole bin, on a finished run's final-test scenes.

    .venv/bin/python benchmarks/experiments/regions.py RUN [RUN ...] --out DIR [--picks N]
        [--labels kernel-area best-point good-fraction] [--objects seen unseen]

Every variant uses the run's last SGPA-Net, its point selection and label rules, and the scenes
of its final test (seed ``FINAL_SEED``, ``final_picks`` picks unless ``--picks``), so the region
ranking is the only difference; the run's own rows come from its final test. Ties between regions
(best-point labels saturate at 1) are broken at random, not by region order. For
each labelled frame the script also records how FRE-Net ranks the same regions: the label of
FRE-Net's first region against the best region's and the mean (a random region's), in the
label's own units. Reruns resume: finished evaluations are read back from DIR. Prints Markdown.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from collections import Counter
from pathlib import Path

import numpy as np

from sim_collect.policies import AvoidRepeats
from suction_data.dataset.fre import SCORED_LABELS, region_labels
from suction_data.dataset.manifest import write_atomic
from suction_data.dataset.relabel import slope_degrees
from suction_data.episode.records import CameraIntrinsics, Pose
from suction_data.geometry import GRID_SIZE, grid_points
from suction_loop.config import from_toml
from suction_loop.evaluate import PolicyResult, evaluate_policy, wilson
from suction_loop.files import STATE, read_json
from suction_loop.learn import FINAL_SEED, last_trained_round, loop_cup
from suction_train.checkpoint import load_run
from suction_train.detector import TwoStepDetector
from suction_train.detector_config import DetectorConfig


class LabelRanked(TwoStepDetector):
    """The two-step detector with its regions ranked by an FRE label computed by SGPA-Net on the
    frame, instead of FRE-Net's prediction of it; FRE-Net's own scores are kept for comparison."""

    def __init__(self, fre, sgpa, label: str, point_rules: bool, config: DetectorConfig = DetectorConfig(), **kw) -> None:  # type: ignore[no-untyped-def]
        super().__init__(fre, sgpa, config, **kw)
        self.label, self.point_rules = label, point_rules
        self.ties = np.random.default_rng(0)
        self.frames: list[tuple[float, float, float]] = []  # (FRE-Net's first, best, mean) label
        self._camera: tuple[CameraIntrinsics, Pose | None] | None = None

    def detect(self, rgb, depth_m, k, roi, exclude=(), rng=None, extrinsics=None):  # type: ignore[no-untyped-def]
        self._camera = (k, extrinsics)
        return super().detect(rgb, depth_m, k, roi, exclude, rng, extrinsics)

    def score_regions(self, rgb: np.ndarray, depth_m: np.ndarray, regions) -> np.ndarray:  # type: ignore[no-untyped-def]
        assert self._camera is not None  # detect sets it before it ranks regions
        k, extrinsics = self._camera
        slope = slope_degrees(depth_m, (k.fx + k.fy) / 2) if self.rules.max_slope_deg is not None else None
        points = np.concatenate([grid_points(r) for r in regions])
        blocked = (
            self.blocked(depth_m, k, extrinsics, points, slope)
            if self.point_rules
            else np.zeros(len(points), bool)
        )
        scores = self.score_allowed(rgb, depth_m, points, blocked).reshape(len(regions), GRID_SIZE, GRID_SIZE)
        allowed = ~blocked.reshape(scores.shape)
        labels, _ = region_labels(scores, allowed, self.good_threshold, self.label)
        fre_first = int(np.argmax(super().score_regions(rgb, depth_m, regions)))
        self.frames.append((float(labels[fre_first]), float(labels.max()), float(labels.mean())))
        return labels + self.ties.uniform(0, 1e-6, len(labels)).astype(np.float32)


def final_networks(run: Path) -> Path:
    return last_trained_round(run)


def evaluate(run: Path, out: Path, label: str, side: str, picks: int | None) -> tuple[PolicyResult, dict]:
    config = from_toml(run / "learn.toml")
    picks = picks or config.loop.final_picks
    objects = config.collect.objects if side == "seen" else config.collect.unseen_objects
    rd = final_networks(run)
    (fre, _), (sgpa, sgpa_cfg) = load_run(rd / "fre"), load_run(rd / "sgpa")
    key = {"run": str(run.resolve()), "label": label, "picks": picks, "sgpa": sgpa_cfg["model_id"]}
    # Named by the run's full path: two runs called seed-0 in different folders are two runs.
    folder = out / hashlib.sha256(key["run"].encode()).hexdigest()[:12] / f"ranked-{label}" / side
    done = folder / "result.json"
    if done.exists():
        saved = json.loads(done.read_text())
        if saved["key"] != key:
            raise SystemExit(f"{done} was measured for {saved['key']}, not {key}: use another --out")
        return PolicyResult.from_json(saved["result"]), saved["fre_net"]
    model_id = f"ranked-{label}:sgpa:{sgpa_cfg['model_id']}"
    cup = loop_cup(config)
    det = LabelRanked(fre, sgpa, label, config.fre.point_rules, config.detector, model_id=model_id,
                      cup_diameter_mm=cup.diameter_mm)  # fmt: skip
    result = evaluate_policy(AvoidRepeats(det), "two-step", objects=objects, picks=picks, seed=FINAL_SEED,
                             out=folder / "episodes", cup=cup)  # fmt: skip
    f = np.array(det.frames) if det.frames else np.zeros((0, 3))
    if len(f) < result.picks:
        print(f"note: {run} {label} {side}: resumed, FRE-Net's ranking is over the last {len(f)} frames")
    fre_net = {"frames": len(f), "first": f[:, 0].mean() if len(f) else None,
               "best": f[:, 1].mean() if len(f) else None, "mean": f[:, 2].mean() if len(f) else None,
               "first_is_best": float((f[:, 0] >= f[:, 1] - 1e-6).mean()) if len(f) else None}  # fmt: skip
    text = json.dumps({"key": key, "result": result.to_json(), "fre_net": fre_net}, indent=1, sort_keys=True)
    write_atomic(done, text.encode())
    return result, fre_net


def own(run: Path, policy: str, side: str) -> PolicyResult | None:
    r = read_json(run / "state.json", STATE)["done"].get(f"final.{side}.{policy}")
    return PolicyResult.from_json(r) if r else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--picks", type=int, help="the run's loop.final_picks otherwise")
    parser.add_argument("--labels", nargs="+", choices=SCORED_LABELS, default=list(SCORED_LABELS))
    parser.add_argument("--objects", nargs="+", choices=("seen", "unseen"), default=["seen"])
    args = parser.parse_args()
    pooled: dict[tuple[str, str], list] = {}
    print(
        "| run (FRE label) | region choice | objects | success (95 % CI) | failures | FRE-Net's first / best / mean label |"
    )
    print("|---|---|---|---|---|---|")
    for run in args.runs:
        config = from_toml(run / "learn.toml")
        for side in args.objects:
            rows: list[tuple[str, PolicyResult, str]] = []
            for policy in ("two-step", "random-region", "full-coverage"):
                r = own(run, policy, side)
                if r is not None:
                    name = f"{policy} (FRE-Net)" if policy == "two-step" else policy
                    rows.append((name, r, ""))
            for label in args.labels:
                r, f = evaluate(run, args.out, label, side, args.picks)
                fre = f"{f['first']:.3f} / {f['best']:.3f} / {f['mean']:.3f}" if f["frames"] else ""
                rows.append((f"SGPA-Net's {label} label", r, fre))
            for name, r, fre in rows:
                lo, hi = wilson(r.successes, r.picks)
                fails = Counter({k: n for k, n in r.outcomes.items() if k != "held"})
                failures = ", ".join(f"{k} {n}" for k, n in fails.most_common(3))
                print(
                    f"| {run} ({config.fre.label}) | {name} | {side} | {r.successes / r.picks:.1%} ({lo:.1%} - {hi:.1%}) | {failures} | {fre} |"
                )
                acc = pooled.setdefault((name.split(" (")[0], side), [0, 0])
                acc[0], acc[1] = acc[0] + r.successes, acc[1] + r.picks
    if len(args.runs) > 1:
        print("\n| pooled | objects | success (95 % CI) |\n|---|---|---|")
        for (name, side), (k, n) in pooled.items():
            lo, hi = wilson(k, n)
            print(f"| {name} | {side} | {k / n:.1%} ({k}/{n}, {lo:.1%} - {hi:.1%}) |")


if __name__ == "__main__":
    main()
