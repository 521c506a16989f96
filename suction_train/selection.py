"""Choosing the point in a region (paper III.C, "Test"): the binary map of good points from
SGPA-Net is convolved with the kernel E, and the highest value wins, which prefers the most
centred good point of a good area over an isolated one at its edge.

The kernel as printed in the paper is not symmetric: its last row reads 0.1 0.5 0.8 0.3 0.1 where
its first reads 0.1 0.3 0.5 0.3 0.1. That looks like a typo, so the symmetric kernel is the
default and the printed one is kept as an option (``kernel="printed"``).
"""

from __future__ import annotations

import cv2
import numpy as np

from suction_data.geometry import KERNEL_E
from suction_data.surface import smooth_surface
from suction_train.errors import TrainError

#: The FRE label ``kernel-area`` scores regions with the same kernel, so it lives in suction_data.
KERNEL_SYMMETRIC = KERNEL_E
KERNEL_PRINTED = KERNEL_SYMMETRIC.copy()
KERNEL_PRINTED[4] = [0.1, 0.5, 0.8, 0.3, 0.1]
KERNELS = {"symmetric": KERNEL_SYMMETRIC, "printed": KERNEL_PRINTED}


def kernel(name: str) -> np.ndarray:
    try:
        return KERNELS[name]
    except KeyError:
        raise TrainError(f"unknown selection kernel {name!r}; known: {', '.join(KERNELS)}") from None


def selection_map(good: np.ndarray, e: np.ndarray = KERNEL_SYMMETRIC) -> np.ndarray:
    """The good map (1 = good) convolved with E; points outside the map count as not good.

    Only good points may win, so the map is masked to them.
    """
    flipped = cv2.flip(e, -1)  # filter2D correlates; flipping makes it a true convolution
    conv = cv2.filter2D(good.astype(np.float32), -1, flipped, borderType=cv2.BORDER_CONSTANT)
    return np.where(good > 0, conv, 0.0).astype(np.float32)


def select_point(
    good: np.ndarray, prob: np.ndarray, e: np.ndarray = KERNEL_SYMMETRIC
) -> tuple[int, int] | None:
    """(row, col) of the chosen point, or None when no point is good. Ties in the convolved map go
    to the higher SGPA probability, then to the first in row-major order."""
    if not good.any():
        return None
    scores = selection_map(good, e)
    best = scores.max()
    tied = np.argwhere(np.isclose(scores, best) & (good > 0))
    row, col = max(tied, key=lambda rc: (prob[rc[0], rc[1]], -rc[0], -rc[1]))
    return int(row), int(col)


#: ``select_point`` alone (the paper), or then moved to the centre of the chosen point's surface.
SELECTIONS = ("kernel", "surface-centre")


def surface_centre(
    depth_m: np.ndarray,
    chosen_uv: tuple[int, int],
    candidates_uv: np.ndarray,
    *,
    step_m: float = 0.004,
    max_area_px: int = 20_000,
) -> int | None:
    """Index of the candidate nearest the centroid of the smooth surface the chosen point lies
    on, among the candidates on that surface; None (keep the choice) when the surface is not found
    or is larger than ``max_area_px`` (it has leaked into neighbours: no centre to aim at).

    Why: a cup holding a heavy object off its centre of mass fails on torque, and a 32 px patch
    cannot see where an object's centre is; the centre of the face the network chose is the best
    guess for the point above it that depth alone gives."""
    surface = smooth_surface(depth_m, int(chosen_uv[0]), int(chosen_uv[1]), step_m)
    if surface is None or surface.sum() > max_area_px:
        return None
    vs, us = np.nonzero(surface)
    cu, cv = us.mean(), vs.mean()
    on = surface[candidates_uv[:, 1], candidates_uv[:, 0]]
    if not on.any():
        return None
    idx = np.flatnonzero(on)
    d = np.hypot(candidates_uv[idx, 0] - cu, candidates_uv[idx, 1] - cv)
    return int(idx[int(np.argmin(d))])
