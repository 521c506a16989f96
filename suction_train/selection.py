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
#: "point": no neighbourhood at all, so the most probable good point wins (the ties' rule).
KERNEL_POINT = np.ones((1, 1), np.float32)


class DistanceKernel:
    """Not a kernel but the same preference at every scale: a good point scores its distance, in
    grid steps, to the nearest point that is not good (outside the map counts as not good), so the
    deepest point of a good area wins however large the area. E spans 5 x 5 points (25 px at the
    paper's grid); the face of a box spans 100 px or more, and a point E finds central on it can
    sit far from the object's centre of mass, where the weight's moment breaks the seal."""


KERNEL_DISTANCE = DistanceKernel()
Kernel = np.ndarray | DistanceKernel
KERNELS: dict[str, Kernel] = {"symmetric": KERNEL_SYMMETRIC, "printed": KERNEL_PRINTED, "point": KERNEL_POINT,
                              "distance": KERNEL_DISTANCE}  # fmt: skip


def kernel(name: str) -> Kernel:
    try:
        return KERNELS[name]
    except KeyError:
        raise TrainError(f"unknown selection kernel {name!r}; known: {', '.join(KERNELS)}") from None


#: What the kernel is convolved with: the binary map of good points (the paper's), or SGPA-Net's
#: probability at the good points (0 elsewhere), so that of two good areas the surer one wins.
KERNEL_INPUTS = ("good", "probability")


def selection_map(good: np.ndarray, e: Kernel = KERNEL_SYMMETRIC, prob: np.ndarray | None = None) -> np.ndarray:
    """The good map (1 = good) convolved with E, or with ``prob`` the probabilities of the good
    points (the distance kernel has no weights); points outside the map count as not good.

    Only good points may win, so the map is masked to them.
    """
    if isinstance(e, DistanceKernel):
        padded = np.pad((good > 0).astype(np.uint8), 1)
        depth = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
        return np.where(good > 0, depth, 0.0).astype(np.float32)
    weights = good if prob is None else np.where(good > 0, prob, 0.0)
    flipped = cv2.flip(e, -1)  # filter2D correlates; flipping makes it a true convolution
    conv = cv2.filter2D(weights.astype(np.float32), -1, flipped, borderType=cv2.BORDER_CONSTANT)
    return np.where(good > 0, conv, 0.0).astype(np.float32)


def select_point(
    good: np.ndarray, prob: np.ndarray, e: Kernel = KERNEL_SYMMETRIC, on_probability: bool = False
) -> tuple[int, int] | None:
    """(row, col) of the chosen point, or None when no point is good. ``on_probability``: the
    kernel weighs the good points by their probability (``KERNEL_INPUTS``; the distance kernel
    has no weights). Ties in the convolved map go (for the distance kernel, first to the tied
    point nearest their mean) to the higher SGPA probability, then to the first in row-major order."""
    if not good.any():
        return None
    scores = selection_map(good, e, prob if on_probability else None)
    best = scores.max()
    tied = np.argwhere(np.isclose(scores, best) & (good > 0))
    if isinstance(e, DistanceKernel) and len(tied) > 1:
        # The deepest points of a long face form a ridge along its middle: take the ridge's middle.
        off = np.hypot(*(tied - tied.mean(axis=0)).T)
        tied = tied[np.isclose(off, off.min())]
    row, col = max(tied, key=lambda rc: (prob[rc[0], rc[1]], -rc[0], -rc[1]))
    return int(row), int(col)


#: ``select_point`` alone (the paper); then moved to the centre of the chosen point's smooth surface,
#: looking past the region's edge for it (the default); or the same kept inside the region (the
#: learn.toml version 4's "surface-centre"). Over the whole bin
#: (full coverage) the last two are the same.
SELECTIONS = ("kernel", "surface-centre", "surface-centre-in-region")

#: The selections that move the point to its surface's centre.
CENTRING = ("surface-centre", "surface-centre-in-region")


def surface_extent(
    depth_m: np.ndarray, uv: tuple[int, int], *, step_m: float = 0.004, max_area_px: int = 20_000
) -> tuple[np.ndarray, tuple[float, float]] | None:
    """(mask, centroid (u, v)) of the smooth surface through ``uv``; None when it is not found or
    is larger than ``max_area_px`` (it has leaked into neighbours: no centre to aim at)."""
    surface = smooth_surface(depth_m, int(uv[0]), int(uv[1]), step_m)
    if surface is None or surface.sum() > max_area_px:
        return None
    vs, us = np.nonzero(surface)
    return surface, (float(us.mean()), float(vs.mean()))


def nearest_on_surface(
    surface: np.ndarray, centroid: tuple[float, float], candidates_uv: np.ndarray
) -> int | None:
    """Index of the candidate on ``surface`` nearest ``centroid``; None when none lies on it."""
    on = surface[candidates_uv[:, 1], candidates_uv[:, 0]]
    if not on.any():
        return None
    idx = np.flatnonzero(on)
    d = np.hypot(candidates_uv[idx, 0] - centroid[0], candidates_uv[idx, 1] - centroid[1])
    return int(idx[int(np.argmin(d))])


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
    or is too large (``surface_extent``).

    Why: a cup holding a heavy object off its centre of mass fails on torque, and a 32 px patch
    cannot see where an object's centre is; the centre of the face the network chose is the best
    guess for the point above it that depth alone gives."""
    found = surface_extent(depth_m, chosen_uv, step_m=step_m, max_area_px=max_area_px)
    return None if found is None else nearest_on_surface(*found, candidates_uv)


def covered_edge(
    depth_m: np.ndarray, surface: np.ndarray, *, ring_px: int = 3, rise_m: float = 0.005
) -> float:
    """Share of the outline of ``surface`` (the pixels within ``ring_px`` outside it that have
    depth) where something stands more than ``rise_m`` above the surface next to it; 0 for an
    outline without depth.

    Why: a face that ends where the depth drops away is the top of its object; one that ends under
    a neighbour runs on beneath it. There the centre of what is seen is not the object's (a sugar
    box under a block failed on ``torque`` with a lever arm of 50-70 mm, picked at its seen face's
    centre), and what lies on it rides along or is dragged off (``dropped``)."""
    # Everything below reads pixels within 2 * ring_px + 1 of the surface: work on that box, not
    # the frame (the detector reads this once or more per pick).
    vs, us = np.nonzero(surface)
    if not len(vs):
        return 0.0
    pad = 2 * ring_px + 1
    v0, u0 = max(int(vs.min()) - pad, 0), max(int(us.min()) - pad, 0)
    box = np.s_[v0 : int(vs.max()) + pad + 1, u0 : int(us.max()) + pad + 1]
    surface, depth_m = surface[box], depth_m[box]
    mask = surface.astype(np.uint8)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * ring_px + 1, 2 * ring_px + 1))
    ring = (cv2.dilate(mask, disc) > 0) & ~surface.astype(bool)
    ring &= np.isfinite(depth_m)
    if not ring.any():
        return 0.0
    # The surface's depth next to each outline pixel: its mean over a window a little wider than
    # the ring, counting surface pixels only.
    side = 2 * ring_px + 3
    on = np.where(surface, np.nan_to_num(depth_m), 0).astype(np.float32)
    total = cv2.boxFilter(on, -1, (side, side), normalize=False, borderType=cv2.BORDER_CONSTANT)
    count = cv2.boxFilter(
        mask.astype(np.float32), -1, (side, side), normalize=False, borderType=cv2.BORDER_CONSTANT
    )
    beside = total[ring] / np.maximum(count[ring], 1)
    return float(np.mean(depth_m[ring] < beside - rise_m))
