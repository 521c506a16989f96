"""From a depth pixel to a 3-D pick: the point and the surface normal, in the camera frame.

Shared by the detector (``suction_train``) and the simulated collector, so both turn a pixel into a
pick the same way.
"""

from __future__ import annotations

import cv2
import numpy as np

from suction_data.episode.records import CameraIntrinsics


def pick_point(
    depth_m: np.ndarray, k: CameraIntrinsics, u: int, v: int, half: int = 2
) -> tuple[float, float, float] | None:
    """The pixel's 3-D point; its depth is the median of the known readings within ``half`` px
    (a single missing or noisy reading does not lose the pick). None if all are missing."""
    win = depth_m[max(v - half, 0) : v + half + 1, max(u - half, 0) : u + half + 1]
    known = win[np.isfinite(win) & (win > 0)]
    if known.size == 0:
        return None
    return k.deproject(u, v, float(np.median(known)))


def without_depth(depth_m: np.ndarray, points: np.ndarray, half: int = 2) -> np.ndarray:
    """(N,) True at the ``(u, v)`` points where ``pick_point`` (same ``half``) has no reading to use:
    a hole in a real camera's depth (black, shiny or transparent surfaces), where no pick can be
    placed whatever a network thinks of the image."""
    d = np.arange(-half, half + 1)
    h, w = depth_m.shape
    pts = np.asarray(points, dtype=np.intp)
    # Clipping repeats border pixels instead of dropping them: the same set of pixels pick_point reads.
    vv = np.clip(pts[:, 1, None, None] + d[None, :, None], 0, h - 1)
    uu = np.clip(pts[:, 0, None, None] + d[None, None, :], 0, w - 1)
    win = depth_m[vv, uu]
    return ~(np.isfinite(win) & (win > 0)).any(axis=(1, 2))


def surface_normal(
    depth_m: np.ndarray, k: CameraIntrinsics, u: int, v: int, half: int = 3, band_m: float = 0.005
) -> tuple[float, float, float]:
    """Unit surface normal at a pixel, pointing towards the camera: a plane fitted to the
    neighbours within ``half`` px whose depth lies within ``band_m`` of the pixel's, so that an
    object across an edge does not bend it. Straight at the camera when too few are known."""
    v0, u0 = max(v - half, 0), max(u - half, 0)
    win = depth_m[v0 : v + half + 1, u0 : u + half + 1]
    centre = depth_m[v, u]
    if not np.isfinite(centre):
        known = win[np.isfinite(win)]
        if known.size == 0:
            return (0.0, 0.0, -1.0)
        centre = float(np.median(known))
    vv, uu = np.mgrid[v0 : v0 + win.shape[0], u0 : u0 + win.shape[1]]
    keep = np.isfinite(win) & (np.abs(win - centre) < band_m)
    if keep.sum() < 4:
        return (0.0, 0.0, -1.0)
    zz = win[keep]
    pts = np.stack([(uu[keep] - k.cx) * zz / k.fx, (vv[keep] - k.cy) * zz / k.fy, zz], axis=1)
    _, _, vt = np.linalg.svd(pts - pts.mean(axis=0))
    n = vt[2] if vt[2][2] < 0 else -vt[2]
    return (float(n[0]), float(n[1]), float(n[2]))


def smooth_surface(depth_m: np.ndarray, u: int, v: int, step_m: float) -> np.ndarray | None:
    """The smooth surface through pixel (u, v): the (H, W) bool mask of pixels joined to it by
    4-connected depth steps under ``step_m`` (neighbour to neighbour, so a tilted face spanning
    centimetres is one surface), found by flood fill; missing depth joins nothing. None when the
    pixel is outside the image or has no depth."""
    h, w = depth_m.shape
    if not (0 <= u < w and 0 <= v < h) or not np.isfinite(depth_m[v, u]):
        return None
    d = np.where(np.isfinite(depth_m), depth_m, -1e3).astype(np.float32)  # far below any step
    mask = np.zeros((h + 2, w + 2), np.uint8)
    cv2.floodFill(d, mask, (int(u), int(v)), 0.0, step_m, step_m, 4 | cv2.FLOODFILL_MASK_ONLY | (1 << 8))
    return mask[1:-1, 1:-1] > 0
