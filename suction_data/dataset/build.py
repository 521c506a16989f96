"""Episodes to a dataset folder: SGPA patches (relabelled, 16x rotated) and FRE frames.

Each source episode becomes its own shards (one per sample kind and split), named by the
episode's hash. That makes the build incremental for free (a new episode adds files and touches
nothing else), makes ``--workers`` give the same bytes as one worker, and makes an incremental
build equal a full one. Row groups of a fixed size are the unit that loaders split across ranks
and workers.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import shutil
import warnings
from collections import Counter
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, fields, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from suction_data._version import __version__
from suction_data.atomic import staged_folder
from suction_data.dataset.card import write_card
from suction_data.dataset.config import BuildConfig
from suction_data.dataset.format import (
    MANIFEST,
    SCHEMAS,
    SHARD_TEMPLATE,
    DatasetError,
    parquet_metadata,
)
from suction_data.dataset.fre import (
    PROBE_TRUTH,
    TRUTH_LABELS,
    FrameCrop,
    PatchScorer,
    cut_frame,
    probe_labels,
    score_regions,
)
from suction_data.dataset.manifest import read_manifest, sha256_file, write_atomic, write_manifest
from suction_data.dataset.normalize import depth_to_metres
from suction_data.dataset.patches import crop_centred, fits, rotate_patches, rotation_angles
from suction_data.dataset.point_rules import Pinhole, PointRules
from suction_data.dataset.relabel import gradient_measure, relabel
from suction_data.dataset.stats import complete, empty_counts
from suction_data.dataset.versions import check_writable
from suction_data.episode import Attempt, EpisodeMeta, EpisodeReader
from suction_data.episode.records import utc_now
from suction_data.episode.summary import frame_digest
from suction_data.errors import SuctionError, TruncatedEpisodeWarning
from suction_data.geometry import PixelBox, region_candidates
from suction_data.settings import apply_sets

Progress = Callable[[int, int, str], None]
#: Runs ``fn(*job)`` for every job somewhere (a cluster's tasks) and returns the results in order.
Mapper = Callable[[Callable[..., Any], list[tuple[Any, ...]]], list[Any]]

#: What a stopped first build left in its folder before first builds were staged: such a folder
#: holds only this toolkit's files, so a rerun may clear it.
BUILDING_MARKER = ".build-in-progress"


def sweep_unlisted(root: Path, manifest: dict[str, Any] | None) -> None:
    """Remove the shard files under ``root`` that ``manifest`` does not list (all of them for
    None): what a build stopped by an error or a kill left behind (shards of episodes it never
    recorded, FRE shards it labelled but never switched to, shards it no longer names) and the
    temporary files of atomic writes."""
    listed = {s["path"] for e in (manifest or {}).get("episodes", []) for s in e["shards"]}
    for kind in SCHEMAS:
        for f in (root / kind).glob("*/*"):
            if (
                f.is_file()
                and f.name.endswith((".parquet", ".tmp"))
                and f.relative_to(root).as_posix() not in listed
            ):
                f.unlink()


def labelled_shard_path(episode_sha: str, split: str, model_id: str, rule: str) -> str:
    """Where the FRE shard of an episode and split goes once labelled by a model under a rule: a
    name of its own, so that the shard the manifest lists stays as it is until the manifest that
    lists the labelled one is written."""
    tag = hashlib.sha256(f"{model_id}|{rule}".encode()).hexdigest()[:8]
    return SHARD_TEMPLATE.format(kind="fre", split=split, episode=f"{episode_sha[:16]}.{tag}")


def split_of(key: str, seed: int, val_fraction: float) -> str:
    """Train or val for a key (an episode hash, or hash and attempt), by a seeded hash.

    A key's split never depends on which other episodes exist, so adding episodes never moves
    one across the split (the loop adds 100 picks at a time and keeps validating on the same
    data); the achieved fraction is recorded in the manifest.
    """
    h = hashlib.sha256(f"{seed}:{key}".encode()).digest()
    return "val" if int.from_bytes(h[:8], "big") / 2**64 < val_fraction else "train"


def stored_depth(attempt: Attempt, unit: str) -> np.ndarray:
    """The frame's depth in the dataset's unit; exact when the units agree."""
    depth = attempt.frame.depth
    if depth.unit.value == unit:
        # Metres may mark a missing reading NaN; the dataset marks it 0, whatever the unit.
        return np.nan_to_num(depth.data, nan=0.0) if unit == "m" else depth.data
    metres = depth.metres()
    if unit == "mm":
        return np.rint(np.nan_to_num(metres, nan=0.0) * 1000).clip(0, 65535).astype(np.uint16)
    return np.nan_to_num(metres, nan=0.0).astype(np.float32)


def _provenance(meta: EpisodeMeta, sha: str) -> dict[str, Any]:
    return {
        "episode_sha256": sha,
        "source": meta.source,
        "lab": meta.lab,
        "robot": meta.robot,
        "camera": meta.camera,
        "cup_diameter_mm": float(meta.cup.diameter_mm),
        "object_set": meta.object_set,
        "recorded": meta.created,
    }


def write_shard(
    root: Path, rel: str, kind: str, columns: dict[str, list], cfg: BuildConfig
) -> dict[str, Any]:
    """Write one Parquet shard atomically; returns its manifest entry."""
    return write_table(root, rel, kind, pa.Table.from_pydict(columns, schema=SCHEMAS[kind]), cfg)


def write_table(root: Path, rel: str, kind: str, table: pa.Table, cfg: BuildConfig) -> dict[str, Any]:
    """``write_shard`` for rows already in a table of the kind's schema, or of an older minor's
    (the columns it added are filled in as that minor meant them: rows of a shard without
    ``label_source`` are picks)."""
    if kind == "sgpa" and "label_source" not in table.column_names:
        table = table.append_column("label_source", pa.array(["pick"] * table.num_rows, pa.string()))
    schema = SCHEMAS[kind].with_metadata(
        parquet_metadata(kind, cfg.digest, cfg.patch_size, cfg.depth_unit, cfg.grid_size)
    )
    table = table.cast(schema)
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd", row_group_size=cfg.row_group_rows)
    data = sink.getvalue().to_pybytes()
    write_atomic(root / rel, data)
    return {
        "path": rel,
        "kind": kind,
        "rows": table.num_rows,
        "sha256": hashlib.sha256(data).hexdigest(),
        "bytes": len(data),
    }


@dataclass
class _Columns:
    sgpa: dict[str, dict[str, list]] = field(default_factory=dict)
    fre: dict[str, dict[str, list]] = field(default_factory=dict)

    def add(self, kind: str, split: str, row: dict[str, Any]) -> None:
        table = getattr(self, kind).setdefault(split, {name: [] for name in SCHEMAS[kind].names})
        for name, value in row.items():
            table[name].append(value)


def process_episode(path: str, sha: str, cfg_json: dict[str, Any], root: str, strict: bool) -> dict[str, Any]:
    """Build the shards of one episode; returns its manifest entry (a worker-process entry point)."""
    cfg = BuildConfig.from_json(cfg_json)
    out = Path(root)
    entry: dict[str, Any] = {
        "name": Path(path).name,
        "sha256": sha,
        "build_config_digest": cfg.digest,
        "attempts": 0,
        "border_skipped": 0,
        "counts": {},
        "shards": [],
        "complete": False,
        "problem": None,
        "calibration": None,
    }
    angles = rotation_angles(cfg.rotations)
    side, half = cfg.rotated_crop, cfg.rotated_crop // 2
    lo = half - cfg.patch_size // 2
    cols = _Columns()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TruncatedEpisodeWarning)
            reader = EpisodeReader(path, strict=strict)
            with reader:
                meta = reader.meta
                entry.update(_provenance(meta, sha))
                entry.pop("episode_sha256")
                entry["header_sha256"] = header_digest(meta)
                regions = _regions(meta, cfg, entry)
                calibrations = set()
                in_split: Counter[str] = Counter()
                if cfg.fre_skip_repeats:
                    entry["fre_repeats"] = 0
                previous: bytes | None = None
                for attempt in reader:
                    entry["attempts"] += 1
                    calibrations.add(_calibration_key(attempt))
                    repeat = False
                    if cfg.fre_skip_repeats:
                        digest = frame_digest(attempt)
                        repeat, previous = digest == previous, digest
                    _add_attempt(attempt, meta, sha, cfg, cols, entry, angles, side, lo, regions, in_split, repeat)
                entry["calibration"] = _calibration(calibrations, entry)
                entry["complete"] = reader.report.complete
                entry["problem"] = reader.report.problem
    except SuctionError as exc:
        if strict or (entry["attempts"] == 0 and "source" not in entry):
            if strict:
                raise
            entry["problem"] = str(exc)
            entry["skipped"] = True
            return entry
        entry["problem"] = str(exc)
    for kind in ("sgpa", "fre"):
        for split, columns in sorted(getattr(cols, kind).items()):
            rel = SHARD_TEMPLATE.format(kind=kind, split=split, episode=sha[:16])
            shard = write_shard(out, rel, kind, columns, cfg)
            shard.update(split=split, episode_sha256=sha)
            if kind == "fre" and cfg.fre_label in TRUTH_LABELS:
                shard.update(label_model=PROBE_TRUTH, label_rule=cfg.fre_label_rule)
            entry["shards"].append(shard)
    return entry


def _calibration_key(attempt: Attempt) -> tuple[float, ...]:
    k, pose = attempt.frame.intrinsics, attempt.frame.extrinsics
    # Rounded (to a micrometre or a millionth of a pixel), so that a calibration re-read each
    # frame with float noise still counts as one camera.
    return tuple(round(x, 6) for x in (k.fx, k.fy, k.cx, k.cy, *pose.matrix.reshape(-1).tolist()))


def _calibration(keys: set[tuple[float, ...]], entry: dict[str, Any]) -> dict[str, Any] | None:
    """The camera the episode's frames share (FRE labelling's geometric rules need it), or None
    (with a note) when it moved: FRE frames are cut at one fixed bin ROI, which assumes a fixed
    camera."""
    if len(keys) != 1:
        if keys:
            note = "the camera calibration changes within the episode: its FRE labels use no point rules"
            entry["fre_note"] = f"{entry['fre_note']}; {note}" if entry.get("fre_note") else note
        return None
    fx, fy, cx, cy, *m = next(iter(keys))
    return {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "extrinsics": [m[i : i + 4] for i in range(0, 16, 4)]}


def point_rules_for(config: BuildConfig, entry: dict[str, Any]) -> Callable[..., np.ndarray] | None:
    """The detector's geometric rules for the FRE frames of one manifest episode entry, as
    ``score_regions``'s ``rule_out``; None when the config turns them off or the episode's entry
    has no calibration (built by format 1.1, or a moving camera)."""
    cal = entry.get("calibration")
    if config.fre_rules is None or cal is None:
        return None
    cup = entry.get("cup_diameter_mm")
    rules = replace(config.fre_rules, cup_diameter_mm=float(cup)) if cup else config.fre_rules
    camera = Pinhole(cal["fx"], cal["fy"], cal["cx"], cal["cy"])
    extrinsics = np.asarray(cal["extrinsics"], np.float64)

    def rule_out(depth_m: np.ndarray, points: np.ndarray, origin: tuple[int, int]) -> np.ndarray:
        return rules.blocked(depth_m, camera.shifted(*origin), extrinsics, points)

    return rule_out


def _regions(meta: EpisodeMeta, cfg: BuildConfig, entry: dict[str, Any]) -> list[PixelBox] | None:
    """The episode's FRE regions, or None (with a note) when its bin region cannot hold them."""
    if meta.bin_roi is None:
        entry["fre_note"] = "no bin_roi in the episode metadata: no FRE frames"
        return None
    try:
        return region_candidates(
            meta.bin_roi, rows=cfg.region_rows, cols=cfg.region_cols, size=cfg.region_size
        )
    except SuctionError as exc:
        entry["fre_note"] = f"no FRE frames: {exc}"
        return None


def _add_attempt(
    attempt: Attempt,
    meta: EpisodeMeta,
    sha: str,
    cfg: BuildConfig,
    cols: _Columns,
    entry: dict[str, Any],
    angles: np.ndarray,
    side: int,
    lo: int,
    regions: list[PixelBox] | None,
    in_split: Counter[str],
    repeat: bool = False,
) -> None:
    """``in_split``: the episode's attempts so far in each split, a ``repeat`` of the previous
    frame left out; FRE frames take every ``fre_frame_every``-th of them, so that with a split by
    attempt the validation split keeps its share of frames (every Nth attempt of the episode may
    fall in training only)."""
    frame = attempt.frame
    k = frame.intrinsics
    key = sha if cfg.split_by == "episode" else f"{sha}:{attempt.index}"
    split = "val" if sha in cfg.val_episodes else split_of(key, cfg.split_seed, cfg.val_fraction)
    counts = entry["counts"].setdefault(split, empty_counts())
    raw = stored_depth(attempt, cfg.depth_unit)
    base = {**_provenance(meta, sha), "attempt": attempt.index, "split": split}
    # Held-out episodes give every frame: few arrangements already, they are what validation has.
    every = 1 if sha in cfg.val_episodes else cfg.fre_frame_every
    framed = False
    if repeat:
        entry["fre_repeats"] += 1
    else:
        nth, in_split[split] = in_split[split], in_split[split] + 1
        framed = nth % every == 0
    truth = None
    if regions is not None and framed and cfg.fre_label in TRUTH_LABELS:
        if attempt.probes is not None:
            truth = probe_labels(regions, attempt.probes.pixels, attempt.probes.outcomes)
        if truth is None:
            # A frame without probes, or with a region none fell in, has no label to give.
            framed = False
            entry["fre_without_probes"] = entry.get("fre_without_probes", 0) + 1
    if regions is not None and meta.bin_roi is not None and framed:
        crop = cut_frame(frame.rgb, raw, meta.bin_roi, cfg.patch_size)
        cols.add(
            "fre",
            split,
            {
                **base,
                "roi": list(meta.bin_roi.as_tuple()),
                "crop_u0": crop.origin[0],
                "crop_v0": crop.origin[1],
                "crop_width": crop.rgb.shape[1],
                "crop_height": crop.rgb.shape[0],
                "rgb": crop.rgb.tobytes(),
                "depth": crop.depth.astype(_dtype(cfg.depth_unit)).tobytes(),
                "regions": [list(r.as_tuple()) for r in regions],
                "labels": None if truth is None else truth.tolist(),
                "good_maps": None,
                "score_maps": None,
                "label_model": None if truth is None else PROBE_TRUTH,
            },
        )
        counts["fre_frames"] += 1
    if attempt.probes is not None:
        _add_probes(attempt, raw, meta, cfg, counts, cols, base, split, angles, side, lo)
    if sha in cfg.probes_only:
        entry["picks_left_out"] = entry.get("picks_left_out", 0) + 1
        return
    u, v = attempt.action.pixel
    if not fits(k.width, k.height, u, v, side):
        entry["border_skipped"] += 1
        return
    held = bool(attempt.vacuum.held)
    counts["attempts"] += 1
    counts["held"] += held
    sim_outcome = attempt.sim.outcome if attempt.sim is not None else None
    # The pick's point, then (training only: validation scores against what was measured) the
    # points its reading spreads to, each patch relabelled by its own slope.
    spread = spread_points(raw, u, v, cfg, k.width, k.height, side) if split == "train" else []
    for (pu, pv), source in [((u, v), "pick"), *((p, "spread") for p in spread)]:
        rows, measure = _patch_rows(frame, raw, pu, pv, meta, cfg, angles, side, lo)
        label, relabelled = relabel(held, measure, cfg.gradient_threshold_deg)
        if source == "pick":
            counts["positive"] += label
            counts["relabelled"] += relabelled
        else:
            counts["spread_points"] += 1
            counts["spread_positive"] += label
        counts["sgpa_rows"] += len(angles)
        for row in rows:
            cols.add("sgpa", split, {**base, **row, "label": int(label), "label_original": int(held),
                                     "relabelled": relabelled, "policy": attempt.action.policy,
                                     "sim_outcome": sim_outcome, "label_source": source})  # fmt: skip


#: Directions of the points a pick's label is spread to: eight about a circle.
SPREAD_DIRECTIONS = np.stack([np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)], axis=1)


def spread_points(
    raw: np.ndarray, u: int, v: int, cfg: BuildConfig, width: int, height: int, side: int
) -> list[tuple[int, int]]:
    """The pixels ``cfg.spread_radius_px`` from the pick at (u, v) that take its label: those with a
    depth reading within ``cfg.spread_max_step_mm`` of the pick's, whose patch fits in the image;
    none where the pick itself has no reading (there is no surface to follow)."""
    if cfg.spread_radius_px == 0:
        return []
    offsets = np.rint(SPREAD_DIRECTIONS * cfg.spread_radius_px).astype(int).tolist()
    near = [(u + du, v + dv) for du, dv in offsets if fits(width, height, u + du, v + dv, side)]
    z = depth_to_metres(np.array([raw[v, u], *(raw[sv, su] for su, sv in near)]), cfg.depth_unit) * 1000.0
    if not np.isfinite(z[0]):
        return []
    return [p for p, zs in zip(near, z[1:], strict=True) if np.isfinite(zs) and abs(zs - z[0]) <= cfg.spread_max_step_mm]


def _patch_rows(
    frame: Any, raw: np.ndarray, u: int, v: int, meta: EpisodeMeta, cfg: BuildConfig, angles: np.ndarray,
    side: int, lo: int,
) -> tuple[list[dict[str, Any]], float]:
    """The rotated patches at (u, v) as row fields (without labels), and the gradient measure
    there (the pick's relabelling reads it; a probe records it)."""
    k = frame.intrinsics
    crop_rgb = crop_centred(frame.rgb, u, v, side)
    crop_depth = crop_centred(raw, u, v, side)
    centre_m = depth_to_metres(crop_depth[lo : lo + cfg.patch_size, lo : lo + cfg.patch_size], cfg.depth_unit)
    focal = (k.fx + k.fy) / 2
    measure, valid = gradient_measure(
        centre_m, focal, cup_radius_px(cfg, meta, centre_m, focal), cfg.gradient_percentile
    )
    rgb_rot = rotate_patches(crop_rgb, angles, cfg.patch_size, nearest=False)
    depth_rot = rotate_patches(
        crop_depth.astype(_dtype(cfg.depth_unit)), angles, cfg.patch_size, nearest=True
    )
    rows = [
        {"rotation": r, "angle_deg": float(angle), "u": u, "v": v, "rgb": rgb_rot[r].tobytes(),
         "depth": depth_rot[r].tobytes(), "gradient_deg": measure, "depth_valid_fraction": valid}
        for r, angle in enumerate(angles)
    ]  # fmt: skip
    return rows, measure


def _add_probes(
    attempt: Attempt, raw: np.ndarray, meta: EpisodeMeta, cfg: BuildConfig, counts: dict[str, int],
    cols: _Columns, base: dict[str, Any], split: str, angles: np.ndarray, side: int, lo: int,
) -> None:
    """SGPA rows from the frame's probes: the same patches and rotations as a pick's, labelled by
    the checks' verdict (no gradient relabelling: the verdict already judged the surface), marked
    ``label_source = probe`` and counted apart from the picks. Probes too near the image's border
    for a patch are left out, as picks are (collections probe inside the bin, away from it)."""
    assert attempt.probes is not None
    frame, k = attempt.frame, attempt.frame.intrinsics
    for (u, v), outcome in zip(attempt.probes.pixels.tolist(), attempt.probes.outcomes, strict=True):
        if not fits(k.width, k.height, u, v, side):
            continue
        passed = int(outcome == "held")
        rows, _ = _patch_rows(frame, raw, u, v, meta, cfg, angles, side, lo)
        counts["probe_points"] += 1
        counts["probe_passing"] += passed
        counts["sgpa_rows"] += len(angles)
        for row in rows:
            cols.add("sgpa", split, {**base, **row, "label": passed, "label_original": passed, "relabelled": False,
                                     "policy": "probe", "sim_outcome": outcome, "label_source": "probe"})  # fmt: skip


def cup_radius_px(cfg: BuildConfig, meta: EpisodeMeta, depth_m: np.ndarray, focal_px: float) -> float:
    """The disc the gradient is measured in: the configured radius, or the cup's footprint at the
    depth of the pick (its radius over the depth, times the focal length)."""
    if cfg.gradient_radius_px is not None:
        return float(cfg.gradient_radius_px)
    c = depth_m.shape[0] // 2
    centre = depth_m[c - 2 : c + 3, c - 2 : c + 3]
    known = centre[np.isfinite(centre)]
    z = (
        float(np.median(known))
        if known.size
        else float(np.nanmedian(depth_m))
        if np.isfinite(depth_m).any()
        else 1.0
    )
    radius = meta.cup.diameter_mm / 2000 * focal_px / max(z, 1e-3)
    return float(np.clip(radius, 2.0, cfg.patch_size // 2))


def _dtype(unit: str) -> np.dtype:
    return np.dtype("<u2") if unit == "mm" else np.dtype("<f4")


@dataclass
class BuildReport:
    root: Path
    added: list[str]
    skipped: list[str]
    already_present: list[str]
    problems: list[str]
    manifest: dict[str, Any]
    fre_relabelled_frames: int = 0
    #: Episodes that replaced an entry built from an earlier, truncated copy of the same recording.
    replaced: list[str] = field(default_factory=list)
    #: Episodes left out as cut copies of recordings the dataset holds (or this build read) longer.
    superseded: list[str] = field(default_factory=list)

    def summary(self, scorer_id: str | None = None) -> str:
        """One line: what the build added and what the dataset now holds."""
        c = self.manifest["counts"]
        return (
            f"{self.root}: added {len(self.added)} episodes ({len(self.already_present)} already present, "
            f"{len(self.skipped)} unreadable"
            + (f", {len(self.replaced)} replacing their truncated copies" if self.replaced else "")
            + (f", {len(self.superseded)} cut copies of episodes held whole left out" if self.superseded else "")
            + f"); {c['episodes']} episodes, {c['attempts_used']} attempts, "
            + (f"{probes} probed points, " if (probes := sum(s["probe_points"] for s in c["per_split"].values())) else "")
            + (f"{spread} points labelled by a pick beside them, "
               if (spread := sum(s.get("spread_points", 0) for s in c["per_split"].values())) else "")
            + f"{sum(s['sgpa_rows'] for s in c['per_split'].values())} SGPA rows"
            + (f"; {self.fre_relabelled_frames} FRE frames labelled by {scorer_id}" if scorer_id else "")
            + (f"; {repeats} FRE frames left out as repeats of the one before"
               if (repeats := sum(e.get("fre_repeats", 0) for e in self.manifest["episodes"])) else "")
            + (f"; {unprobed} FRE frames left out for want of a probe in every region"
               if (unprobed := sum(e.get("fre_without_probes", 0) for e in self.manifest["episodes"])) else "")
            + (f"; the picks of {dropped} attempts left out (probes only)"
               if (dropped := sum(e.get("picks_left_out", 0) for e in self.manifest["episodes"])) else "")
            + (f"; {c['per_split']['train']['fre_frames'] + c['per_split']['val']['fre_frames']} FRE frames labelled "
               "by their probes" if self.manifest["build_config"].get("fre_label") in TRUTH_LABELS else "")
        )


def resolve_build_config(
    root: Path, options: dict[str, Any], point_rules: bool | None, sets: Sequence[str]
) -> BuildConfig | None:
    """The build config that options (None: not given), ``--point-rules`` and ``--set``
    assignments ask for, over the existing dataset's own config (or the defaults for a new one);
    None when nothing is asked, so that an existing dataset keeps its config. Options apply over
    the existing config so that only one that differs from it is refused."""
    if all(v is None for v in options.values()) and point_rules is None and not sets:
        return None
    base = BuildConfig.from_json(read_manifest(root)["build_config"]) if (root / MANIFEST).exists() else BuildConfig()
    config = replace(base, **{k: v for k, v in options.items() if v is not None})
    if point_rules is not None and (config.fre_rules is None) == point_rules:
        config = replace(config, fre_rules=PointRules() if point_rules else None)
    return apply_sets(config, sets)


def build_dataset(
    episodes: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    config: BuildConfig | None = None,
    *,
    scorer: PatchScorer | None = None,
    workers: int = 1,
    strict: bool = False,
    license: str = "cc-by-4.0",
    progress: Progress | None = None,
    mapper: Mapper | None = None,
) -> BuildReport:
    """Build a dataset from episodes, or add new episodes to an existing one.

    Without ``config``, an existing dataset's own config is used (else the defaults). Episodes
    already in the dataset (same sha256) are not processed again. A truncated episode is
    used up to its last complete attempt; an unreadable one is reported and skipped; with
    ``strict`` either is an error. With a ``scorer``, FRE regions are labelled; frames labelled
    by another model are labelled again, so the labels always come from one model.

    The episodes are processed ``workers`` at a time in this machine's processes, or by
    ``mapper`` (``mapper(process_episode, jobs)`` returns their results in order; the simulation's
    Ray backend passes its own, ``sim_collect.backend.Backend.map``): the shards are the same bytes
    however they were processed, each episode's named by its content.
    """
    root = Path(out)
    if workers < 1:
        raise DatasetError(f"workers must be at least 1, got {workers}")
    if root.exists() and not root.is_dir():
        raise DatasetError(f"{root} is a file, not a dataset folder; choose another --out")
    if (root / MANIFEST).exists():
        manifest = read_manifest(root)
        check_writable(manifest, str(root / MANIFEST))
        old = BuildConfig.from_json(manifest["build_config"])
        config = config or old
        if old != config:
            differ = ", ".join(
                f"{f.name}={getattr(old, f.name)!r}, not {getattr(config, f.name)!r}"
                for f in fields(BuildConfig)
                if getattr(old, f.name) != getattr(config, f.name)
            )
            raise DatasetError(
                f"{root} was built with another build config ({differ}); leave those options out to "
                "add to it, or build into a new folder"
            )
        on_disk = copy.deepcopy(manifest)  # what the folder holds, to go back to if this build fails
        sweep_unlisted(root, on_disk)
    elif root.exists() and any(root.iterdir()) and not (root / BUILDING_MARKER).exists():
        raise DatasetError(f"{root} exists, is not empty and holds no {MANIFEST}; choose another folder")
    else:
        # A first build fills a hidden sibling folder that becomes ``root`` only once its manifest
        # is written: stopped in any way, it leaves ``root`` as it was (a marker is what an older
        # toolkit's stopped first build left in it).
        if (root / BUILDING_MARKER).exists():
            shutil.rmtree(root)
        with staged_folder(root, DatasetError) as tmp:
            report = _build(tmp, _new_manifest(), episodes, config or BuildConfig(), strict, workers, scorer,
                            license, progress, mapper, shown=root)  # fmt: skip
            sweep_unlisted(tmp, report.manifest)  # the shards of cut copies it superseded
        report.root = root
        return report
    try:
        report = _build(root, manifest, episodes, config, strict, workers, scorer, license, progress, mapper)
    except BaseException:
        # An error, Ctrl-C or a worker's crash: the folder goes back to what its manifest says.
        sweep_unlisted(root, on_disk)
        raise
    sweep_unlisted(root, report.manifest)  # the shards the new manifest no longer names
    return report


def _new_manifest() -> dict[str, Any]:
    return {"episodes": [], "skipped": [], "fre_label_model": None, "created": utc_now(), "lineage": []}


def _build(
    root: Path,
    manifest: dict[str, Any],
    episodes: Sequence[str | os.PathLike[str]],
    config: BuildConfig,
    strict: bool,
    workers: int,
    scorer: PatchScorer | None,
    license: str,
    progress: Progress | None,
    mapper: Mapper | None = None,
    shown: Path | None = None,
) -> BuildReport:
    shown = shown or root  # the folder as the user named it, for messages

    known = {e["sha256"] for e in manifest["episodes"]} | {e["sha256"] for e in manifest["skipped"]}
    todo: list[tuple[str, str]] = []
    present: list[str] = []
    dangling: list[str] = []
    for path in episodes:
        p = Path(path)
        if p.is_symlink() and not p.exists():
            warnings.warn(f"skipping {p}: a symlink to {os.readlink(p)}, which does not exist", stacklevel=2)
            dangling.append(str(p))
            continue
        if not p.is_file():
            raise DatasetError(f"episode {p} does not exist or is not a file")
        sha = sha256_file(p)
        if sha in known:
            present.append(str(p))
            continue
        known.add(sha)
        todo.append((str(p), sha))

    entries: list[dict[str, Any]] = []
    args = [(path, sha, config.to_json(), str(root), strict) for path, sha in todo]
    if mapper is not None:
        entries = list(mapper(process_episode, args))
        if len(entries) != len(args):
            raise DatasetError(f"the build's mapper returned {len(entries)} results for {len(args)} episodes")
        if progress:
            for i, a in enumerate(args):
                progress(i + 1, len(args), Path(a[0]).name)
    elif workers == 1 or len(args) <= 1:
        for i, a in enumerate(args):
            entries.append(process_episode(*a))
            if progress:
                progress(i + 1, len(args), Path(a[0]).name)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(process_episode, *a) for a in args]
            for i, fut in enumerate(futures):
                entries.append(fut.result())
                if progress:
                    progress(i + 1, len(args), Path(args[i][0]).name)

    problems = [f"{e['name']}: {e['problem']}" for e in entries if e["problem"]]
    problems += [f"{p}: a dangling symlink" for p in dangling]
    if not todo and not present and not manifest["episodes"]:
        raise DatasetError(
            f"no episode to build into {shown}: "
            + (f"every input is a dangling symlink ({dangling[0]})" if dangling else "no episode file was given")
        )
    if entries and not present and all(e.get("skipped") for e in entries):
        # Written, this would be a dataset (or a lineage step) of nothing, which exits as if the
        # build had worked; the files are not remembered, so a fixed copy builds next time.
        raise DatasetError(
            f"none of the {len(entries)} episode(s) could be read, nothing was built into {shown}: {problems[0]}"
            + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else "")
        )
    replaced: list[str] = []
    dropped: list[str] = []
    batch: dict[int, str] = {}  # this build's entries, by id, to their paths
    for (path, _), e in zip(todo, entries, strict=True):
        if e.get("skipped"):
            manifest["skipped"].append(e)
            continue
        # A cut copy and the whole copy of one recording, in either order or in one batch: the
        # longer one stays (the shards the manifest stops naming are swept once it is written).
        other = same_recording(manifest["episodes"], e)
        if other is not None and (other["attempts"], other["complete"]) >= (e["attempts"], e["complete"]):
            dropped.append(path)
            continue
        if other is not None:
            manifest["episodes"].remove(other)
            if id(other) in batch:
                dropped.append(batch[id(other)])  # a cut copy given in the same build
                if batch[id(other)] in replaced:  # which had replaced an entry: this one does now
                    replaced[replaced.index(batch[id(other)])] = path
            else:
                replaced.append(path)
        manifest["episodes"].append(e)
        batch[id(e)] = path
    manifest["episodes"].sort(key=lambda e: e["sha256"])
    manifest["skipped"].sort(key=lambda e: e["sha256"])

    relabelled = 0
    if scorer is not None:
        relabelled = label_fre_shards(root, manifest, scorer, config)
    added = [p for (p, _), e in zip(todo, entries, strict=True) if not e.get("skipped") and p not in dropped]
    skipped = [p for (p, _), e in zip(todo, entries, strict=True) if e.get("skipped")]
    if added or relabelled or not manifest.get("lineage"):
        manifest.setdefault("lineage", []).append(
            {
                "op": "build",
                "time": utc_now(),
                "toolkit_version": __version__,
                "episodes_added": len(added),
                **({"episodes_replaced": len(replaced)} if replaced else {}),
                "fre_frames_labelled": relabelled,
                "fre_label_model": scorer.id if scorer is not None else None,
            }
        )
    if not any(e["shards"] for e in manifest["episodes"]):
        raise DatasetError(
            f"no usable attempt in the {len(todo)} episode(s) given, nothing was built into {shown}"
            + (f": {problems[0]}" if problems else " (every attempt was cut off by the image border)")
        )
    _finish(root, manifest, config, license)
    skipped += dangling
    return BuildReport(root, added, skipped, present, problems, manifest, relabelled, replaced, dropped)


def header_digest(meta: EpisodeMeta) -> str:
    """The sha256 of an episode's whole header (its MCAP metadata record, canonical JSON): the
    seed, the episode's index in its collection, the policy (with its model ids), the time and
    the rest. Two files with the same header and name are copies of one recording."""
    return hashlib.sha256(json.dumps(meta.to_record(), sort_keys=True).encode()).hexdigest()


def same_recording(episodes: list[dict[str, Any]], new: dict[str, Any]) -> dict[str, Any] | None:
    """The entry of ``episodes`` that another copy of ``new``'s recording made, where one of the
    two is cut short, if any: a simulated collection cut by a kill is read up to its last whole
    attempt, and ``collect --resume`` then records the same episode again, whole (a real cell's
    cut episode is kept as it is, so this never happens there). Its bytes (and sha256) change, so
    without this a dataset would hold the first attempts twice, possibly on both sides of the
    split. The caller keeps the copy with more attempts. Entries built before the header digest
    was recorded never match."""
    for old in episodes:
        if (
            (not old["complete"] or not new["complete"])
            and old.get("header_sha256") is not None
            and (old["name"], old["header_sha256"]) == (new["name"], new.get("header_sha256"))
        ):
            return old
    return None


def _finish(root: Path, manifest: dict[str, Any], config: BuildConfig, license: str) -> None:
    manifest["build_config"] = config.to_json()
    manifest["build_config_digest"] = config.digest
    manifest["toolkit_version"] = __version__
    manifest["updated"] = utc_now()
    manifest["license"] = manifest.get("license", license)
    complete(manifest)
    write_card(root, manifest)
    write_manifest(root, manifest)


def decode_fre_frame(
    cols: dict[str, list[Any]], j: int, unit: str
) -> tuple[FrameCrop, np.ndarray, list[PixelBox]]:
    """Row ``j`` of an FRE shard's columns: its crop, the crop's depth in metres (NaN unknown)
    and its region candidates."""
    h, w = cols["crop_height"][j], cols["crop_width"][j]
    raw = np.frombuffer(cols["depth"][j], _dtype(unit)).reshape(h, w)
    rgb = np.frombuffer(cols["rgb"][j], np.uint8).reshape(h, w, 3)
    crop = FrameCrop(rgb, raw, (cols["crop_u0"][j], cols["crop_v0"][j]), PixelBox(*cols["roi"][j]))
    return crop, depth_to_metres(raw, unit), [PixelBox(*r) for r in cols["regions"][j]]


def label_fre_shards(
    root: Path,
    manifest: dict[str, Any],
    scorer: PatchScorer,
    config: BuildConfig,
    progress: Progress | None = None,
) -> int:
    """Label every FRE frame not yet labelled by ``scorer`` under ``config``'s label rule;
    returns the number of frames labelled.

    The labelling settings (good threshold, grid) are ``config``'s for every frame, so that one
    model and one rule label them all; each shard keeps the build config digest of its episode.
    Frames labelled by their probes (``TRUTH_LABELS``) were labelled when they were built: none is
    labelled here.
    """
    if config.fre_label in TRUTH_LABELS:
        return 0
    todo = [
        (e, s)
        for e in manifest["episodes"]
        for s in e["shards"]
        if s["kind"] == "fre"
        and (s.get("label_model"), s.get("label_rule")) != (scorer.id, config.fre_label_rule)
    ]
    configs = manifest.get("build_configs", {})
    frames = 0
    for i, (entry, shard) in enumerate(todo):
        rules = point_rules_for(config, entry)
        digest = entry["build_config_digest"]
        shard_config = config if digest == config.digest else BuildConfig.from_json(configs[digest])
        table = pq.read_table(root / shard["path"])
        cols = table.to_pydict()
        labels, goods, scores = [], [], []
        for j in range(table.num_rows):
            crop, depth_m, regions = decode_fre_frame(cols, j, config.depth_unit)
            lab, good, score = score_regions(
                crop,
                depth_m,
                regions,
                scorer,
                grid=config.grid_size,
                patch=config.patch_size,
                good_threshold=config.fre_good_threshold,
                rule_out=None if rules is None else partial(rules, origin=crop.origin),
                label=config.fre_label,
            )
            labels.append(lab.tolist())
            goods.append(good.tobytes())
            scores.append(score.astype("<f4").tobytes())
        cols.update(
            labels=labels, good_maps=goods, score_maps=scores, label_model=[scorer.id] * table.num_rows
        )
        rel = labelled_shard_path(entry["sha256"], shard["split"], scorer.id, config.fre_label_rule)
        new = write_shard(root, rel, "fre", cols, shard_config)
        shard.update(path=rel, rows=new["rows"], sha256=new["sha256"], bytes=new["bytes"], label_model=scorer.id,
                     label_rule=config.fre_label_rule)  # fmt: skip
        frames += table.num_rows
        if progress:
            progress(i + 1, len(todo), shard["path"])
    return frames
