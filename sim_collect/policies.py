"""Exploration policies: given the frame and the bin's region, choose where the cup goes down.

A policy is any callable ``(frame, roi, rng) -> PickAction | None`` (None: the bin looks
empty). The learned two-step detector plugs in the same way, from ``suction_train``, without
``sim_collect`` importing torch. The collector trusts the returned pixel and recomputes the 3-D
point from the depth and the calibration.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from suction_data.episode.records import Frame, PickAction
from suction_data.errors import ConfigError
from suction_data.geometry import PixelBox
from suction_data.surface import surface_normal


@runtime_checkable
class Policy(Protocol):
    """Chooses a pick in a frame; ``None`` means the bin looks empty."""

    def __call__(self, frame: Frame, roi: PixelBox, rng: np.random.Generator) -> PickAction | None: ...


def world_points(frame: Frame) -> np.ndarray:
    """``(H, W, 3)`` world coordinates of every depth pixel (NaN where depth is missing)."""
    k = frame.intrinsics
    z = frame.depth.metres()
    vv, uu = np.mgrid[0 : k.height, 0 : k.width].astype(np.float32)
    pc = np.stack([(uu - k.cx) * z / k.fx, (vv - k.cy) * z / k.fy, z], axis=-1)
    m = frame.extrinsics.matrix.astype(np.float32)
    return pc @ m[:3, :3].T + m[:3, 3]


class RandomPolicy:
    """Uniform among the bin's object pixels, found from depth alone.

    An object pixel lies inside the region, has a depth reading, stands at least
    ``min_height_m`` above the floor, and is not on a near-vertical surface (the bin's inner
    walls, seen from above, would otherwise pass as objects). The floor height is ``floor_z``
    (world frame) when the cell is calibrated, else the lowest reading in the region.
    """

    name = "random"

    def __init__(self, *, floor_z: float | None = 0.0, min_height_m: float = 0.01,
                 max_slope_deg: float = 75.0) -> None:  # fmt: skip
        if min_height_m < 0 or not 0 < max_slope_deg <= 90:
            raise ConfigError(f"random policy: min_height_m >= 0 and 0 < max_slope_deg <= 90, got "
                              f"{min_height_m}, {max_slope_deg}")  # fmt: skip
        self.floor_z = floor_z
        self.min_height_m = min_height_m
        self.max_slope = float(np.tan(np.radians(max_slope_deg)))

    def candidates(self, frame: Frame, roi: PixelBox) -> np.ndarray:
        """``(N, 2)`` (u, v) of the object pixels, row-major."""
        xyz = world_points(frame)[roi.v0 : roi.v1, roi.u0 : roi.u1]
        height = xyz[..., 2]
        valid = np.isfinite(height)
        if not valid.any():
            return np.zeros((0, 2), dtype=np.int64)
        floor = self.floor_z if self.floor_z is not None else float(np.nanmin(height))
        with np.errstate(invalid="ignore"):
            mask = valid & (height > floor + self.min_height_m)
            # Slope of the surface: how fast height changes per metre of horizontal travel.
            gz_v, gz_u = np.gradient(height)
            gx = np.gradient(xyz[..., 0], axis=1)
            gy = np.gradient(xyz[..., 1], axis=0)
            slope = np.hypot(gz_u / np.where(gx == 0, np.nan, gx), gz_v / np.where(gy == 0, np.nan, gy))
            # NaN slope: no horizontal extent at all, i.e. a vertical face.
            mask &= slope <= self.max_slope
        # One pixel off every boundary: what survives is an object's surface, not a silhouette
        # edge or the corner where two bin walls meet.
        mask = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        vs, us = np.nonzero(mask)
        return np.stack([us + roi.u0, vs + roi.v0], axis=1)

    def __call__(self, frame: Frame, roi: PixelBox, rng: np.random.Generator) -> PickAction | None:
        cand = self.candidates(frame, roi)
        if len(cand) == 0:
            return None
        u, v = (int(x) for x in cand[int(rng.integers(len(cand)))])
        z = float(frame.depth.metres()[v, u])
        return PickAction(pixel=(u, v), point=frame.intrinsics.deproject(u, v, z),
                          normal=surface_normal(frame.depth.metres(), frame.intrinsics, u, v), policy=self.name)  # fmt: skip


POLICIES: dict[str, Callable[[], Policy]] = {"random": RandomPolicy}


def make_policy(name: str) -> Policy:
    """A registered policy by name (``random``)."""
    try:
        return POLICIES[name]()
    except KeyError:
        raise ConfigError(f"unknown policy {name!r}; known: {', '.join(POLICIES)}") from None
