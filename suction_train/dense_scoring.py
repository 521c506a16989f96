"""SGPA-Net's P(good) at given points of an image: each point's patch, or, for a fully
convolutional SGPA-Net (``DenseSGPANet``), one pass over a window for the points that lie on
one lattice of its stride, which gives each point what its patch would. The detector and the FRE
labeller both score this way. A context SGPA-Net (``ContextSGPANet``) scores a box of the frame
instead (``FrameScores``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from suction_data.dataset.fre import patches_at
from suction_data.dataset.normalize import DEPTH_INPUTS, patch_input, rgb_input
from suction_data.geometry import PixelBox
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


#: How far beyond the points asked for a context SGPA-Net's box reaches: about what its context
#: branch spans to either side, so that the bin's walls are in it for the points beside them.
CONTEXT_MARGIN = 64


def frame_box(points: np.ndarray, margin: int = CONTEXT_MARGIN) -> tuple[int, int, int, int]:
    """The box (u0, v0, u1, v1) a context SGPA-Net scores for ``points`` (N, 2) of (u, v): theirs
    and ``margin`` px about it, so that it trains and scores on the same view of a bin (its ROI's
    points and the margin)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    return int(lo[0]) - margin, int(lo[1]) - margin, int(hi[0]) + margin + 1, int(hi[1]) + margin + 1


def bin_box(roi: PixelBox, margin: int = CONTEXT_MARGIN) -> tuple[int, int, int, int]:
    """The box a context SGPA-Net trains and scores a bin's frame on: ``frame_box`` of the ROI."""
    return frame_box(np.array([[roi.u0, roi.v0], [roi.u1 - 1, roi.v1 - 1]]), margin)


def crop_frame(rgb: np.ndarray, depth_m: np.ndarray, box: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The (h, w, 3) RGB and (h, w) depth of ``box`` in an image, black and NaN beyond it."""
    u0, v0, u1, v1 = box
    h, w = depth_m.shape
    pad = max(0, -u0, -v0, u1 - w, v1 - h)
    if pad:
        rgb = np.pad(rgb, ((pad, pad), (pad, pad), (0, 0)))
        depth_m = np.pad(depth_m, ((pad, pad), (pad, pad)), constant_values=np.nan)
    return rgb[v0 + pad : v1 + pad, u0 + pad : u1 + pad], depth_m[v0 + pad : v1 + pad, u0 + pad : u1 + pad]


def map_coordinates(points: np.ndarray, box: tuple[int, int, int, int], window: int, stride: int) -> np.ndarray:
    """(N, 2) fractional (row, col) of ``points`` (u, v) in the output of a fully convolutional
    network run over ``box``: output (i, j) is the window centred at pixel (u0 + W/2 + stride j,
    v0 + W/2 + stride i)."""
    return np.stack([(points[:, 1] - box[1] - window // 2) / stride, (points[:, 0] - box[0] - window // 2) / stride], 1)


def bilinear(values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """``values`` (h, w) read at fractional (row, col) ``at`` (N, 2), clamped to its edge."""
    h, w = values.shape
    r = np.clip(at[:, 0], 0, h - 1)
    c = np.clip(at[:, 1], 0, w - 1)
    r0, c0 = np.minimum(r.astype(np.int64), max(h - 2, 0)), np.minimum(c.astype(np.int64), max(w - 2, 0))
    r1, c1 = np.minimum(r0 + 1, h - 1), np.minimum(c0 + 1, w - 1)
    fr, fc = (r - r0).astype(np.float32), (c - c0).astype(np.float32)
    top = values[r0, c0] * (1 - fc) + values[r0, c1] * fc
    bottom = values[r1, c0] * (1 - fc) + values[r1, c1] * fc
    return (top * (1 - fr) + bottom * fr).astype(np.float32)


@dataclass(frozen=True)
class FrameScores:
    """A context SGPA-Net's P(good) over a box of one frame, read at any of its pixels between
    the network's outputs (bilinear, as it trains). Keeps the frame's arrays, so that a detector
    reuses it for every region of the same frame and no other."""

    rgb: np.ndarray
    depth_m: np.ndarray
    box: tuple[int, int, int, int]
    prob: np.ndarray
    window: int
    stride: int

    @classmethod
    def of(cls, net: InferenceNet, rgb: np.ndarray, depth_m: np.ndarray, box: tuple[int, int, int, int], *,
           depth_input: str, window: int, stride: int) -> FrameScores:  # fmt: skip
        c_rgb, c_depth = crop_frame(rgb, depth_m, box)
        prob = net.map(rgb_input(c_rgb[None]), DEPTH_INPUTS[depth_input](c_depth[None]))[0]
        return cls(rgb, depth_m, box, prob, window, stride)

    def covers(self, rgb: np.ndarray, depth_m: np.ndarray, points: np.ndarray) -> bool:
        u0, v0, u1, v1 = self.box
        half = self.window // 2
        return (
            rgb is self.rgb
            and depth_m is self.depth_m
            and bool((points[:, 0] >= u0 + half).all() and (points[:, 0] < u1 - half).all())
            and bool((points[:, 1] >= v0 + half).all() and (points[:, 1] < v1 - half).all())
        )

    def at(self, points: np.ndarray) -> np.ndarray:
        return bilinear(self.prob, map_coordinates(points, self.box, self.window, self.stride))


__all__ = ["CONTEXT_MARGIN", "DENSE_BREAK_EVEN", "FrameScores", "bilinear", "bin_box", "crop_frame", "dense_windows",
           "frame_box", "map_coordinates", "score_at"]
