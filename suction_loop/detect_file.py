"""``suction detect``: the detector on one frame from disk, from any camera, with an overlay."""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from suction_data.episode.records import CameraIntrinsics, Pose
from suction_data.errors import ConfigError
from suction_data.geometry import PixelBox, grid_points
from suction_train.checkpoint import model_runs
from suction_train.detector import Detection, TwoStepDetector
from suction_train.detector_config import DetectorConfig, RuntimeConfig


@dataclass(frozen=True)
class Calibration:
    """What ``--calib`` says beside the intrinsics: the bin's region of interest, and where given
    the camera's pose in the bin frame, the floor's height in that frame, and the cup's diameter."""

    roi: PixelBox
    extrinsics: Pose | None = None
    floor_z: float = 0.0
    cup_diameter_mm: float | None = None


def read_frame(
    rgb_path: Path, depth_path: Path, calib_path: Path
) -> tuple[np.ndarray, np.ndarray, CameraIntrinsics, Calibration]:
    """Colour, depth (metres, NaN unknown), intrinsics, and the rest of the calibration."""
    bgr = cv2.imread(str(rgb_path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ConfigError(f"{rgb_path} is not an image OpenCV can read")
    rgb = np.ascontiguousarray(bgr[..., ::-1])
    if depth_path.suffix == ".npy":
        depth = _npy_metres(depth_path)
    else:
        raw = cv2.imread(str(depth_path), cv2.IMREAD_UNCHANGED)
        if raw is None or raw.dtype != np.uint16 or raw.ndim != 2:
            raise ConfigError(
                f"{depth_path}: depth must be a 16-bit single-channel PNG in millimetres, or .npy metres"
            )
        depth = raw.astype(np.float32) / 1000.0
    depth[~(depth > 0)] = np.nan
    if depth.shape != rgb.shape[:2]:
        raise ConfigError(
            f"depth is {depth.shape[1]}x{depth.shape[0]} but the colour image is {rgb.shape[1]}x{rgb.shape[0]}"
        )
    try:
        c = json.loads(calib_path.read_text())
        k = CameraIntrinsics(
            rgb.shape[1], rgb.shape[0], float(c["fx"]), float(c["fy"]), float(c["cx"]), float(c["cy"])
        )
        roi = PixelBox(*(int(x) for x in c["roi"]))
        pose = c.get("extrinsics")
        extrinsics = None
        if pose is not None:
            extrinsics = Pose(tuple(float(x) for x in pose["translation"]),  # type: ignore[arg-type]
                              tuple(float(x) for x in pose["rotation"]))  # type: ignore[arg-type]  # fmt: skip
        floor_z = float(c.get("floor_z", 0.0))
        cup = c.get("cup_diameter_mm")
        cup = None if cup is None else float(cup)
    except (json.JSONDecodeError, KeyError, TypeError, ValueError, ConfigError) as exc:
        raise ConfigError(
            f"{calib_path}: needs JSON with fx, fy, cx, cy and roi [u0, v0, u1, v1], optionally "
            f'"extrinsics": {{"translation": [x, y, z], "rotation": [qx, qy, qz, qw]}}, "floor_z" and '
            f'"cup_diameter_mm" ({exc})'
        ) from None
    if not roi.inside(k.width, k.height):
        raise ConfigError(f"roi {roi} lies outside the {k.width}x{k.height} image")
    if cup is not None and not 0 < cup <= 200:
        raise ConfigError(f"{calib_path}: cup_diameter_mm {cup:g} is not a suction cup's diameter (0-200 mm)")
    return rgb, depth, k, Calibration(roi, extrinsics, floor_z, cup)


def _npy_metres(path: Path) -> np.ndarray:
    try:
        depth = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise ConfigError(f"{path}: not a .npy array numpy can read without pickles ({exc})") from None
    if isinstance(depth, np.lib.npyio.NpzFile):
        depth.close()
        raise ConfigError(f"{path}: an .npz archive, not one .npy array")
    if not isinstance(depth, np.ndarray) or depth.ndim != 2:
        raise ConfigError(f"{path}: depth must be one 2-D array (height x width)")
    if not np.issubdtype(depth.dtype, np.floating):
        # Integer depth is almost always a camera's millimetres; read as metres it would pass silently.
        raise ConfigError(
            f"{path}: .npy depth must be float metres, got {depth.dtype}; "
            "save millimetres as a 16-bit PNG, or divide by 1000 first"
        )
    return depth.astype(np.float32)


def overlay(rgb: np.ndarray, det: Detection) -> np.ndarray:
    """Regions (the chosen one thick), the SGPA map of the tried regions (green good, red bad, grey
    ruled out by the slope or floor rule), and the chosen point."""
    img = np.ascontiguousarray(rgb[..., ::-1]).copy()
    for i, r in enumerate(det.regions):
        cv2.rectangle(img, (r.u0, r.v0), (r.u1 - 1, r.v1 - 1), (200, 200, 200), 1)
        if np.isfinite(det.fre_scores[i]):
            cv2.putText(
                img,
                f"{det.fre_scores[i]:.2f}",
                (r.u0 + 3, r.v0 + 12),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.35,
                (255, 255, 255),
                1,
            )
    for index, prob in det.sgpa_maps.items():
        if index < 0:
            continue
        blocked = det.blocked_maps.get(index, np.zeros(prob.shape, bool)).reshape(-1)
        for (u, v), p, ruled_out in zip(
            grid_points(det.regions[index]), prob.reshape(-1), blocked, strict=True
        ):
            # Grey: ruled out by geometry (too steep, or bare floor) before the network's say.
            colour = (128, 128, 128) if ruled_out else (0, int(255 * p), int(255 * (1 - p)))
            cv2.circle(img, (int(u), int(v)), 1, colour, -1)
    if det.region is not None:
        r = det.region
        cv2.rectangle(img, (r.u0, r.v0), (r.u1 - 1, r.v1 - 1), (0, 255, 255), 2)
    if det.pixel is not None:
        cv2.circle(img, det.pixel, 7, (0, 255, 0), 2)
    return img


OVERLAY_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm")


def detect_file(
    rgb_path: Path,
    depth_path: Path,
    calib_path: Path,
    models: list[Path],
    out: Path,
    config: DetectorConfig = DetectorConfig(),
    runtime: RuntimeConfig = RuntimeConfig(),
) -> tuple[Detection, TwoStepDetector]:
    """Detect on one frame from disk with the detector settings ``config``; the calibration's
    floor and cup replace the rules' own where it gives them. Returns the detection and the
    detector that made it."""
    runs = model_runs(models)
    if set(runs) != {"sgpa", "fre"}:
        raise ConfigError("--model needs an FRE run and an SGPA run")
    # Checked before the networks run, not after.
    if out.suffix.lower() not in OVERLAY_SUFFIXES:
        raise ConfigError(f"--out {out}: the overlay is an image, name it {', '.join(OVERLAY_SUFFIXES)}")
    if out.is_dir() or (out.parent.exists() and not out.parent.is_dir()):
        raise ConfigError(f"--out {out}: not a file path that can be written")
    rgb, depth, k, cal = read_frame(rgb_path, depth_path, calib_path)
    config = replace(config, rules=replace(config.rules, floor_z=cal.floor_z))
    detector = TwoStepDetector.from_runs(runs["fre"], runs["sgpa"], config, runtime=runtime,
                                         cup_diameter_mm=cal.cup_diameter_mm)  # fmt: skip
    det = detector.detect(rgb, depth, k, cal.roi, extrinsics=cal.extrinsics)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), overlay(rgb, det)):
        raise ConfigError(f"--out {out}: OpenCV could not write the overlay there")
    return det, detector


__all__ = ["Calibration", "detect_file", "overlay", "read_frame"]
