"""The point-level score: how well a detector's SGPA-Net ranks the points of a bin, judged against
the simulator's own answer at every point of the bin rather than against a handful of picks.

A truth frame is a frame of a benchmark's scenes with a probe (``sim_collect.probe``: the seal and
static wrench checks a pick runs before its lift) at every point of the full-coverage grid, the
two-step grid's spacing over the whole bin. Between frames the bin is thinned by picking a point
whose probe passed, drawn at random, so that the frames depend on no network and every detector
scored later sees the same ones; a new arrangement comes every ``rearrange_every`` frames, or when
no probe passes. Scored per frame, over the candidates (points with depth that the detector's rules
allow):

- ``auc``: P(a passing candidate scores above a failing one), ties counting one half; frames with
  both kinds only;
- ``chosen``: the point the detector picks first (its own selection over the whole bin, or its
  most probable candidate when it finds no good point) passes;
- ``top1`` and ``precision_at_10``: the most probable candidate passes, and the share of passing
  candidates among the ten most probable;
- ``random``: the share of candidates that pass (a random candidate's chance: the floor).

A frame whose rules allow no candidate counts as ``declined``: its chosen point fails. One number per
frame; the intervals resample runs, then the frames of each (the clustered bootstrap of the pick
rows), widened to Wilson's where a share is concerned.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim_collect.backend import Backend
from sim_collect.camera import camera_preset
from sim_collect.catalog import load_catalog
from sim_collect.collector import CollectConfig, SimCell, episode_rng
from sim_collect.cup import CupConfig
from sim_collect.probe import ProbeOracle, probe_pixels, probe_rng
from sim_collect.robot import PickTarget
from sim_collect.scene import BinScene, SceneConfig, connect, disconnect
from suction_data.atomic import write_atomic
from suction_data.dataset.point_rules import PointRules
from suction_data.episode.records import CameraIntrinsics, Pose
from suction_data.geometry import PixelBox
from suction_train.detector import TwoStepDetector, full_coverage_points
from suction_train.detector_config import DetectorConfig, RuntimeConfig
from suction_train.errors import TrainError

FRAMES_FORMAT = "suction-truth-frames"
FRAMES_VERSION = 1
#: The metrics of one frame, in the order tables show them.
METRICS = ("auc", "chosen", "top1", "precision_at_10", "random")


@dataclass(frozen=True)
class TruthFrame:
    """A frame, the full-coverage grid's points, and the probes' verdict at each."""

    rgb: np.ndarray
    depth_m: np.ndarray
    intrinsics: CameraIntrinsics
    pose: Pose
    roi: PixelBox
    points: np.ndarray
    #: (N,) the point has a probe (depth around it), and the probe passed.
    probed: np.ndarray
    passed: np.ndarray

    def save(self, path: Path) -> None:
        k, p = self.intrinsics, self.pose
        with open(path.with_suffix(".tmp"), "wb") as f:
            np.savez_compressed(
                f, rgb=self.rgb, depth_m=self.depth_m.astype(np.float32), points=self.points,
                probed=self.probed, passed=self.passed, roi=np.array(self.roi.as_tuple()),
                k=np.array([k.width, k.height, k.fx, k.fy, k.cx, k.cy]),
                pose=np.array([*p.translation, *p.rotation]),
            )  # fmt: skip
        path.with_suffix(".tmp").replace(path)

    @classmethod
    def load(cls, path: Path) -> TruthFrame:
        with np.load(path, allow_pickle=False) as z:
            w, h, fx, fy, cx, cy = (float(x) for x in z["k"])
            tx, ty, tz, qx, qy, qz, qw = (float(x) for x in z["pose"])
            return cls(
                z["rgb"], z["depth_m"], CameraIntrinsics(int(w), int(h), fx, fy, cx, cy),
                Pose((tx, ty, tz), (qx, qy, qz, qw)), PixelBox(*(int(x) for x in z["roi"])), z["points"],
                z["probed"].astype(bool), z["passed"].astype(bool),
            )  # fmt: skip


def truth_frames(
    folder: Path,
    *,
    objects: str,
    camera: str,
    scenes: int,
    frames: int,
    cup: CupConfig,
    rearrange_every: int,
) -> list[TruthFrame]:
    """``frames`` truth frames of the scenes seeded ``scenes`` in ``folder`` (played once, then read
    back: a rerun resumes after the last frame written, and a folder made with other settings is
    refused)."""
    folder.mkdir(parents=True, exist_ok=True)
    identity = {"format": FRAMES_FORMAT, "version": FRAMES_VERSION, "objects": objects, "camera": camera,
                "scenes": scenes, "rearrange_every": rearrange_every, "cup": asdict(cup.record())}  # fmt: skip
    stamp = folder / "frames.json"
    if stamp.is_file() and json.loads(stamp.read_text()) != identity:
        raise TrainError(f"{folder} holds truth frames of other scenes or settings; use another --out")
    write_atomic(stamp, (json.dumps(identity, sort_keys=True) + "\n").encode())
    paths = [folder / f"frame-{i:04d}.npz" for i in range(frames)]
    if not all(p.is_file() for p in paths):
        _play(paths, objects=objects, camera=camera, scenes=scenes, cup=cup, rearrange_every=rearrange_every)
    return [TruthFrame.load(p) for p in paths]


def _play(paths: list[Path], *, objects: str, camera: str, scenes: int, cup: CupConfig, rearrange_every: int) -> None:
    # The frames are played from the first each time, so that a frame written before a kill and
    # the frames after it come from one deterministic run; those on disk are not written again.
    config = CollectConfig(out=paths[0].parent, picks=len(paths), objects=objects, seed=scenes, camera=camera,
                           cup=cup, rearrange_every=rearrange_every)  # fmt: skip
    client = connect()
    scene = BinScene(client, config.scene, load_catalog(objects), camera_preset(camera))
    try:
        cell, oracle = SimCell(scene, config, base_ns=0), ProbeOracle()
        n, episode = 0, 0
        while n < len(paths):
            info = cell.begin_episode(episode, episode_rng(scenes, episode))
            rng = probe_rng(scenes, episode)
            episode += 1
            assert info.bin_roi is not None
            for _ in range(rearrange_every):
                if n >= len(paths) or cell.bin_empty():
                    break
                frame = cell.capture()
                points, _ = full_coverage_points(info.bin_roi)
                probes = probe_pixels(scene, cup, frame, points)
                at = {(int(u), int(v)): ok for (u, v), ok in zip(probes.pixels.tolist(), probes.passed, strict=True)}
                keys = [(int(u), int(v)) for u, v in points]
                if not paths[n].is_file():
                    TruthFrame(
                        frame.rgb, frame.depth.metres(), frame.intrinsics, frame.extrinsics, info.bin_roi, points,
                        np.array([p in at for p in keys]), np.array([at.get(p, False) for p in keys]),
                    ).save(paths[n])  # fmt: skip
                n += 1
                action = oracle(frame, info.bin_roi, rng, probes=probes)
                if action is None:
                    break
                cell.pick(PickTarget.from_action(frame, action))
    finally:
        scene.close()
        disconnect(client)


def auc(score: np.ndarray, label: np.ndarray) -> float | None:
    """P(a positive scores above a negative), ties counting one half; None without both."""
    pos, neg = score[label], np.sort(score[~label])
    if not len(pos) or not len(neg):
        return None
    below = np.searchsorted(neg, pos, side="left")
    tied = np.searchsorted(neg, pos, side="right") - below
    return float((below.sum() + 0.5 * tied.sum()) / (len(pos) * len(neg)))


def score_frame(detector: TwoStepDetector, f: TruthFrame) -> dict[str, Any]:
    """The metrics of one frame (``METRICS``; None where a frame cannot say) for a detector's
    SGPA-Net, rules and selection over the whole bin."""
    cand = ~detector.blocked(f.depth_m, f.intrinsics, f.pose, f.points) & f.probed
    if not cand.any():
        return {"declined": True, "chosen": False, "auc": None, "top1": None, "precision_at_10": None,
                "random": None, "candidates": 0}  # fmt: skip
    detector.frame(f.rgb, f.depth_m, f.roi)
    prob = detector.score_allowed(f.rgb, f.depth_m, f.points, ~cand)
    idx = np.flatnonzero(cand)
    ranked = idx[np.argsort(-prob[idx], kind="stable")]
    shape = (len(np.unique(f.points[:, 1])), len(np.unique(f.points[:, 0])))
    pixel = detector.select(prob.reshape(shape), f.points, ~cand, f.depth_m)
    # As the detector's policy does: with no good point, its most probable candidate.
    chosen = int(np.flatnonzero((f.points == pixel).all(axis=1))[0]) if pixel is not None else int(ranked[0])
    return {
        "declined": False,
        "chosen": bool(chosen >= 0 and f.passed[chosen]),
        "auc": auc(prob[idx], f.passed[idx]),
        "top1": bool(f.passed[ranked[0]]),
        "precision_at_10": float(f.passed[ranked[:10]].mean()),
        "random": float(f.passed[idx].mean()),
        "candidates": len(idx),
    }


def summarise(per_run: list[list[dict[str, Any]]], rng: np.random.Generator, resamples: int = 4000) -> dict[str, Any]:
    """Each metric's mean over every frame of every run, and a 95 % interval by a bootstrap over
    runs and then their frames."""
    out: dict[str, Any] = {"frames": sum(len(r) for r in per_run),
                           "declined": sum(f["declined"] for r in per_run for f in r)}  # fmt: skip
    for name in METRICS:
        groups = [np.array([float(f[name]) for f in r if f[name] is not None]) for r in per_run]
        groups = [g for g in groups if len(g)]
        if not groups:
            out[name], out[f"{name}_ci95"] = None, None
            continue
        means = np.empty(resamples)
        for b in range(resamples):
            drawn = [groups[i] for i in rng.integers(len(groups), size=len(groups))]
            means[b] = np.concatenate([g[rng.integers(len(g), size=len(g))] for g in drawn]).mean()
        lo, hi = np.percentile(means, [2.5, 97.5])
        out[name] = float(np.concatenate(groups).mean())
        out[f"{name}_ci95"] = (float(lo), float(hi))
    return out


def table(lines: list[dict[str, Any]]) -> list[str]:
    """Markdown rows of point-level summaries (``row``, ``objects`` and the metrics)."""
    out = ["| row | objects | frames | AUC (95 % CI) | chosen passes (95 % CI) | top-1 | precision@10 | "
           "random candidate | declined |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip

    def cell(x: dict[str, Any], name: str, percent: bool) -> str:
        if x[name] is None:
            return "-"
        lo, hi = x[f"{name}_ci95"]
        return f"{x[name]:.1%} ({lo:.1%} - {hi:.1%})" if percent else f"{x[name]:.3f} ({lo:.3f} - {hi:.3f})"

    for x in lines:
        top1 = "-" if x["top1"] is None else f"{x['top1']:.1%}"
        p10 = "-" if x["precision_at_10"] is None else f"{x['precision_at_10']:.1%}"
        rand = "-" if x["random"] is None else f"{x['random']:.1%}"
        out.append(f"| {x['row']} | {x['objects']} | {x['frames']} | {cell(x, 'auc', False)} | "
                   f"{cell(x, 'chosen', True)} | {top1} | {p10} | {rand} | {x['declined']} |")  # fmt: skip
    return out


#: The networks run in fp32 here, so that the score does not depend on the CPU's bf16.
FP32 = RuntimeConfig(precision="fp32")
#: New arrangements of ``suction evaluate``'s truth frames every this many frames.
EVALUATE_REARRANGE = 10


def learned_detector() -> DetectorConfig:
    """The networks without hand-written rules: only the bin's known floor and walls (the
    simulated bin's, ``SceneConfig.bin_size_m``) are ruled out."""
    lx, ly, _ = (s / 2 for s in SceneConfig().bin_size_m)
    rules = PointRules.off(floor_z=0.0, bin_walls_m=(-lx, -ly, lx, ly))
    return DetectorConfig(rules=rules, selection="kernel", max_covered_edge=None)


def evaluate_points(
    sgpa: Path,
    detector: DetectorConfig,
    *,
    objects: str,
    camera: str,
    scenes: dict[int, int],
    frames: int,
    cup: CupConfig,
    out: Path,
    backend: Backend = Backend(),
) -> list[dict[str, Any]]:
    """``suction evaluate --point-frames N``: the SGPA run's point-level score with the detector's
    rules (``with rules``) and without (``learned``), on ``frames`` truth frames of each seed's
    scenes (``scenes``: seed to collection seed); frames are kept under ``out/points`` (rerun:
    read back; on the ray ``backend`` each seed's frames are played by a Ray task, then read
    back). Writes ``out/points.json`` and returns its summary lines."""
    jobs = [(str(out / "points" / camera / objects / f"seed-{seed}"), objects, camera, s, frames, cup, EVALUATE_REARRANGE)
            for seed, s in scenes.items()]  # fmt: skip
    if backend.remote:
        backend.map(play_truth_frames, jobs)
    per_seed = {seed: truth_frames(Path(job[0]), objects=objects, camera=camera, scenes=job[3], frames=frames,
                                   cup=cup, rearrange_every=EVALUATE_REARRANGE)
                for seed, job in zip(scenes, jobs, strict=True)}  # fmt: skip
    lines = []
    for row, config in (("learned", learned_detector()), ("with rules", detector)):
        det = TwoStepDetector.from_runs(None, sgpa, config, mode="full-coverage", runtime=FP32,
                                        cup_diameter_mm=cup.diameter_mm)  # fmt: skip
        scored = [[score_frame(det, f) for f in fs] for fs in per_seed.values()]
        lines.append({"row": row, "objects": objects, "camera": camera, "sgpa": str(sgpa),
                      **summarise(scored, np.random.default_rng(0))})  # fmt: skip
    write_atomic(out / "points.json", (json.dumps({"frames_per_seed": frames, "seeds": list(scenes), "rows": lines},
                                                  indent=1, sort_keys=True) + "\n").encode())  # fmt: skip
    return lines


def play_truth_frames(
    folder: str, objects: str, camera: str, scenes: int, frames: int, cup: CupConfig, rearrange_every: int
) -> int:
    """``truth_frames`` as a backend's unit: the frames are kept in ``folder``; returns how many."""
    return len(truth_frames(Path(folder), objects=objects, camera=camera, scenes=scenes, frames=frames, cup=cup,
                            rearrange_every=rearrange_every))  # fmt: skip


__all__ = ["METRICS", "TruthFrame", "auc", "evaluate_points", "learned_detector", "play_truth_frames", "score_frame",
           "summarise", "table", "truth_frames"]
