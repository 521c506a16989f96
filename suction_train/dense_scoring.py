"""SGPA-Net's P(good) at given points of an image: each point's patch, or, for a fully
convolutional SGPA-Net (``DenseSGPANet``), one pass over a window for the points that lie on
one lattice of its stride, which gives each point what its patch would. The detector and the FRE
labeller both score this way."""

from __future__ import annotations

import numpy as np

from suction_data.dataset.fre import patches_at
from suction_data.dataset.normalize import DEPTH_INPUTS, patch_input, rgb_input
from suction_train.errors import TrainError
from suction_train.inference import InferenceNet
from suction_train.models import DENSE_PATCH

#: A lattice's window is scored in one pass only where that costs at most this share of its
#: points' patches (in pixels seen): sparse points are cheaper as patches.
DENSE_BREAK_EVEN = 0.5


def dense_windows(
    points: np.ndarray, stride: int, window: int = DENSE_PATCH
) -> list[tuple[np.ndarray, tuple[int, int], tuple[int, int]]]:
    """The windows a fully convolutional network of ``window`` (``models.dense_window``) scores
    ``points`` (N, 2) of (u, v) in: for each lattice of ``stride`` (points alike modulo it) where
    one pass is cheaper than the patches, (the points' indices, the (v, u) of its first point, its
    (rows, cols) of points)."""
    out = []
    phase = (points[:, 1] % stride) * stride + points[:, 0] % stride
    for key in np.unique(phase):
        index = np.flatnonzero(phase == key)
        at = points[index]
        u0, v0 = int(at[:, 0].min()), int(at[:, 1].min())
        shape = (int(at[:, 1].max() - v0) // stride + 1, int(at[:, 0].max() - u0) // stride + 1)
        seen = (stride * (shape[0] - 1) + window) * (stride * (shape[1] - 1) + window)
        if seen <= DENSE_BREAK_EVEN * len(index) * window**2:
            out.append((index, (v0, u0), shape))
    return out



def score_at(
    net: InferenceNet,
    rgb: np.ndarray,
    depth_m: np.ndarray,
    points: np.ndarray,
    *,
    patch: int,
    stride: int | None,
    depth_input: str,
    window: int = DENSE_PATCH,
) -> np.ndarray:
    """P(good) (N,) at ``points`` (N, 2) of (u, v) of an (H, W, 3) RGB and (H, W) depth image in
    which every point's ``patch`` lies whole (pad it first). ``stride``: the network's step
    between outputs where it is fully convolutional (``ModelSpec.stride``), else None; ``window``:
    then the side of what one output sees (``models.dense_window``)."""
    if stride is not None and patch < window:
        raise TrainError(
            f"this SGPA-Net sees {window} px patches, and these are {patch} px: build the dataset with "
            f"--set patch_size={window}"
        )
    out = np.empty(len(points), np.float32)
    by_patch = np.ones(len(points), bool)
    if stride is not None:
        half = window // 2
        for index, (v0, u0), shape in dense_windows(points, stride, window):
            rows = slice(v0 - half, v0 - half + stride * (shape[0] - 1) + window)
            cols = slice(u0 - half, u0 - half + stride * (shape[1] - 1) + window)
            x_depth = DEPTH_INPUTS[depth_input](depth_m[None, rows, cols])
            prob = net.map(rgb_input(rgb[None, rows, cols]), x_depth)[0]
            at = points[index]
            out[index] = prob[(at[:, 1] - v0) // stride, (at[:, 0] - u0) // stride]
            by_patch[index] = False
    if by_patch.any():
        p_rgb, p_depth = patches_at(rgb, depth_m, points[by_patch], patch)
        out[by_patch] = net(*patch_input(p_rgb, p_depth, depth_input))
    return out


__all__ = ["DENSE_BREAK_EVEN", "dense_windows", "score_at"]
