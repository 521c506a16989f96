"""Pixel geometry shared by the dataset builder, the detector and the collector.

The paper's numbers: 32 x 32 px patches around a candidate point; 100 x 100 px regions, each with
17 x 17 = 289 candidate points; 12 regions drawn by a sliding window over a bin of about
200 x 300 px. Everything that needs those numbers takes them from here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from suction_data.errors import ConfigError

PATCH_SIZE = 32
REGION_SIZE = 100
GRID_SIZE = 17
REGION_ROWS = 3
REGION_COLS = 4
#: How far (px) a policy keeps from a pick that failed in a scene that did not move: about a
#: patch's half-width, so the next try sees a different surface, not the same one shifted.
EXCLUDE_RADIUS_PX = 12
#: The paper's kernel E over a region's grid of points (III.C, "Test"), made symmetric: the
#: detector convolves its map of good points with it to take the most centred point of a good
#: area, and the FRE label ``kernel-area`` scores a region the same way.
KERNEL_E = np.array(
    [
        [0.1, 0.3, 0.5, 0.3, 0.1],
        [0.3, 0.5, 0.8, 0.5, 0.3],
        [0.5, 0.8, 1.0, 0.8, 0.5],
        [0.3, 0.5, 0.8, 0.5, 0.3],
        [0.1, 0.3, 0.5, 0.3, 0.1],
    ],
    dtype=np.float32,
)
KERNEL_E.flags.writeable = False


@dataclass(frozen=True)
class PixelBox:
    """A half-open pixel rectangle ``[u0, u1) x [v0, v1)``: u is the column, v the row."""

    u0: int
    v0: int
    u1: int
    v1: int

    def __post_init__(self) -> None:
        if not (self.u1 > self.u0 and self.v1 > self.v0):
            raise ConfigError(f"empty pixel box {self}")

    @property
    def width(self) -> int:
        return self.u1 - self.u0

    @property
    def height(self) -> int:
        return self.v1 - self.v0

    def contains(self, u: float, v: float) -> bool:
        return self.u0 <= u < self.u1 and self.v0 <= v < self.v1

    def inside(self, width: int, height: int) -> bool:
        """Whether the box lies within an image of the given size."""
        return self.u0 >= 0 and self.v0 >= 0 and self.u1 <= width and self.v1 <= height

    def as_tuple(self) -> tuple[int, int, int, int]:
        return (self.u0, self.v0, self.u1, self.v1)

    @classmethod
    def parse(cls, text: str) -> PixelBox:
        """Parse ``"u0,v0,u1,v1"``."""
        try:
            u0, v0, u1, v1 = (int(x) for x in text.split(","))
        except ValueError:
            raise ConfigError(f"pixel box must be 'u0,v0,u1,v1', got {text!r}") from None
        return cls(u0, v0, u1, v1)

    def __str__(self) -> str:
        return ",".join(str(x) for x in self.as_tuple())


def region_candidates(
    roi: PixelBox, *, rows: int = REGION_ROWS, cols: int = REGION_COLS, size: int = REGION_SIZE
) -> list[PixelBox]:
    """``rows x cols`` square regions of ``size`` px sliding over the bin, row-major.

    The windows are spread evenly so that the first and last touch the bin's edges; a bin
    smaller than one window in either direction is an error.
    """
    if roi.width < size or roi.height < size:
        raise ConfigError(f"bin region {roi.width}x{roi.height} px is smaller than one {size} px region")
    us = np.rint(np.linspace(roi.u0, roi.u1 - size, cols)).astype(int) if cols > 1 else [roi.u0]
    vs = np.rint(np.linspace(roi.v0, roi.v1 - size, rows)).astype(int) if rows > 1 else [roi.v0]
    return [PixelBox(int(u), int(v), int(u) + size, int(v) + size) for v in vs for u in us]


def grid_offsets(size: int = REGION_SIZE, grid: int = GRID_SIZE) -> np.ndarray:
    """Offsets of the candidate points inside a region: cell centres of a grid x grid split."""
    return np.floor((np.arange(grid) + 0.5) * size / grid).astype(int)


def grid_points(region: PixelBox, grid: int = GRID_SIZE) -> np.ndarray:
    """The ``grid * grid`` candidate points of a region as an ``(N, 2)`` int array of (u, v),
    row-major (so ``reshape(grid, grid)`` of per-point values gives the map)."""
    if region.width != region.height:
        raise ConfigError(f"regions are square; got {region.width}x{region.height}")
    off = grid_offsets(region.width, grid)
    vv, uu = np.meshgrid(region.v0 + off, region.u0 + off, indexing="ij")
    return np.stack([uu.ravel(), vv.ravel()], axis=1)
