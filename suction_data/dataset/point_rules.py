"""Geometric rules that rule a candidate suction point out before any network has its say.

Two rules, shared by the detector (which never chooses a ruled-out point) and the FRE labeller
(which does not count one as good or as a region's best, so that a region's label is made only of
points the detector could take there):

- **steep**: the dataset's gradient relabelling measure (the 95th percentile of the surface slope
  within the cup's footprint) exceeds the relabelling threshold. Such a point is a negative by the
  training target's own definition.
- **floor**: the point lies less than a margin above the bin floor. Depth relative to the patch,
  which is what SGPA-Net sees, cannot tell a bare floor from a flat top; the camera's pose can.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from suction_data.dataset.relabel import disc_mask, slope_degrees
from suction_data.errors import ConfigError
from suction_data.geometry import PATCH_SIZE


@dataclass(frozen=True)
class Pinhole:
    """What the rules need of a camera: focal lengths and principal point in the pixel
    coordinates of the depth image they are given (shift ``cx, cy`` for a crop)."""

    fx: float
    fy: float
    cx: float
    cy: float

    def shifted(self, du: int, dv: int) -> Pinhole:
        """The same camera for a crop whose pixel (0, 0) is the image's (du, dv)."""
        return Pinhole(self.fx, self.fy, self.cx - du, self.cy - dv)


@dataclass(frozen=True)
class PointRules:
    """The two rules' settings; None turns a rule off."""

    #: The relabelling threshold (``BuildConfig.gradient_threshold_deg``).
    max_slope_deg: float | None = 60.0
    cup_diameter_mm: float = 20.0
    #: The floor's height in the bin frame (the episode format puts it at z = 0 in simulation).
    floor_z: float | None = 0.0
    floor_margin_m: float = 0.01
    percentile: float = 95.0

    def __post_init__(self) -> None:
        if self.max_slope_deg is not None and not 0 < self.max_slope_deg < 90:
            raise ConfigError(f"max_slope_deg must be in (0, 90), got {self.max_slope_deg}")
        if self.floor_margin_m < 0:
            raise ConfigError(f"floor_margin_m must be >= 0, got {self.floor_margin_m}")
        if self.cup_diameter_mm <= 0:
            raise ConfigError(f"cup_diameter_mm must be positive, got {self.cup_diameter_mm}")

    def steep(
        self, depth_m: np.ndarray, camera: Pinhole, points: np.ndarray, slope: np.ndarray | None = None
    ) -> np.ndarray:
        """(N,) True where the slope measure under the cup exceeds ``max_slope_deg`` (or fewer
        than half of its slopes are known). ``points``: (N, 2) of (u, v) inside ``depth_m``;
        ``slope``: the image's ``slope_degrees`` map, when already computed."""
        if self.max_slope_deg is None or not len(points):
            return np.zeros(len(points), bool)
        focal = (camera.fx + camera.fy) / 2
        at = depth_m[points[:, 1], points[:, 0]]
        z = float(np.nanmedian(at)) if np.isfinite(at).any() else 1.0
        # One footprint for all points (the median depth): the bin is shallow against its distance.
        r = int(np.clip(round(self.cup_diameter_mm / 2000 * focal / max(z, 1e-3)), 2, PATCH_SIZE // 2))
        side = 2 * r + 1
        slope = slope_degrees(depth_m, focal) if slope is None else slope
        padded = np.pad(slope, r, constant_values=np.nan)
        values = sliding_window_view(padded, (side, side))[points[:, 1], points[:, 0]][:, disc_mask(side, r)]
        enough = np.isfinite(values).mean(axis=1) >= 0.5
        measure = np.full(len(points), 90.0)
        if enough.any():
            measure[enough] = row_nanpercentile(values[enough], self.percentile)
        return measure > self.max_slope_deg

    def on_floor(
        self, depth_m: np.ndarray, camera: Pinhole, extrinsics: np.ndarray | None, points: np.ndarray
    ) -> np.ndarray:
        """(N,) True where the point lies less than ``floor_margin_m`` above ``floor_z``.
        ``extrinsics``: the camera's 4 x 4 pose in the bin frame; without it (or with ``floor_z``
        None) nothing is on the floor. A point without depth is left to the network."""
        if self.floor_z is None or extrinsics is None or not len(points):
            return np.zeros(len(points), bool)
        u, v = points[:, 0].astype(np.float64), points[:, 1].astype(np.float64)
        z = depth_m[points[:, 1], points[:, 0]].astype(np.float64)
        xyz = np.stack([(u - camera.cx) * z / camera.fx, (v - camera.cy) * z / camera.fy, z], axis=1)
        m = np.asarray(extrinsics, np.float64)
        height = xyz @ m[2, :3] + m[2, 3]
        with np.errstate(invalid="ignore"):
            return height < self.floor_z + self.floor_margin_m

    def blocked(
        self,
        depth_m: np.ndarray,
        camera: Pinhole,
        extrinsics: np.ndarray | None,
        points: np.ndarray,
        slope: np.ndarray | None = None,
    ) -> np.ndarray:
        """(N,) True where either rule rules the point out."""
        return self.steep(depth_m, camera, points, slope) | self.on_floor(depth_m, camera, extrinsics, points)


def row_nanpercentile(values: np.ndarray, q: float) -> np.ndarray:
    """``np.nanpercentile(values, q, axis=1)`` (linear interpolation) for rows with at least one
    known value, by one sort: numpy's version loops over rows in Python, which for an FRE frame's
    3,468 points took a fifth of a second."""
    ordered = np.sort(values, axis=1)  # NaN sorts last
    known = np.isfinite(values).sum(axis=1)
    pos = (known - 1) * (q / 100.0)
    lo = np.floor(pos).astype(np.intp)
    hi = np.minimum(lo + 1, known - 1)
    rows = np.arange(len(values))
    a, b = ordered[rows, lo], ordered[rows, hi]
    return a + (b - a) * (pos - lo)


__all__ = ["Pinhole", "PointRules", "row_nanpercentile"]
