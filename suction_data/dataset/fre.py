"""FRE region labels (paper III.C) from the current SGPA-Net's scores of a region's 17 x 17
candidate points: the probability at its best point (the default), the kernel-weighted
probability of its best area, or the paper's fraction of points called good.

The scorer is any callable that scores 32 x 32 RGB-D patches, so this module knows nothing of
torch; ``suction_train`` passes a trained SGPA-Net wrapped as one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from suction_data.geometry import KERNEL_E, PixelBox, grid_points

#: What a region's FRE label measures. ``good-fraction`` (the paper): the share of its points the
#: scorer calls good. ``best-point``: the scorer's probability at its best point. ``kernel-area``:
#: the best value of the probability map convolved with the kernel E (normalised to 1), which is
#: high only where a point and its neighbours are all likely to hold. It is a soft form of how the
#: detector chooses a point in the region (the kernel over the map of good points, P > 0.5): a
#: lone confident point, which saturates ``best-point`` in most regions, is worth a tenth of a
#: confident face, and a face of points at 0.45 is worth 0.45 though the detector takes none.
#: ``best-logit``: ``best-point`` on the logit scale, ``(clip(logit p, -L, L) + L) / 2L`` with
#: ``L = BEST_LOGIT_RANGE``. Best-point labels put about half a frame's regions within 0.05 of its
#: best (docs/benchmarks.md), so FRE-Net has nothing to rank them by; on this scale 0.95 and
#: 0.999 lie 0.25 apart. The order of the regions is best-point's.
FRE_LABELS = ("good-fraction", "best-point", "kernel-area", "best-logit", "probe-fraction")
#: The labels that come from a frame's probes (``probe_labels``) when the dataset is built, not
#: from a model's scores: no scorer labels them, and a frame without probes gives no FRE sample.
TRUTH_LABELS = ("probe-fraction",)
#: The labels an SGPA-Net's scores give (``region_labels``).
SCORED_LABELS = tuple(x for x in FRE_LABELS if x not in TRUTH_LABELS)
#: The ``label_model`` of frames labelled by their probes.
PROBE_TRUTH = "probe-truth"
#: ``best-logit``'s logits beyond +-8 (p above 0.99966) count as 8: float32 probabilities of 1 have
#: no finite logit, and SGPA-Net's confidence beyond that says little more about a pick.
BEST_LOGIT_RANGE = 8.0


class PatchScorer(Protocol):
    """Scores patches: ``(N, P, P, 3)`` uint8 RGB and ``(N, P, P)`` float32 metres (NaN = no
    reading) to ``(N,)`` probabilities that the cup holds there. ``id`` names the model (a hash)
    and is recorded in the dataset manifest."""

    id: str

    def __call__(self, rgb: np.ndarray, depth_m: np.ndarray) -> np.ndarray: ...


@runtime_checkable
class PointScorer(PatchScorer, Protocol):
    """A scorer that is given the crop and its points instead of their patches (a fully
    convolutional SGPA-Net scores a window once for many points): ``(N,)`` probabilities at
    ``points`` (N, 2) of (u, v) of an (H, W, 3) RGB and (H, W) metres crop in which each point's
    ``patch`` lies whole."""

    def at_points(self, rgb: np.ndarray, depth_m: np.ndarray, points: np.ndarray, patch: int) -> np.ndarray: ...


@dataclass(frozen=True)
class FrameCrop:
    """The bin's region of interest plus a margin of half a patch, cut from one frame, so that
    every candidate point's patch can be cut again later without the episode."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) raw stored depth (uint16 mm or float32 m)
    origin: tuple[int, int]  # image (u, v) of the crop's pixel (0, 0)
    roi: PixelBox  # in image coordinates


def cut_frame(rgb: np.ndarray, depth_raw: np.ndarray, roi: PixelBox, patch: int) -> FrameCrop:
    """Cut the ROI with a margin of ``patch // 2``; parts outside the image are zero."""
    m = patch // 2
    u0, v0 = roi.u0 - m, roi.v0 - m
    w, h = roi.width + 2 * m, roi.height + 2 * m
    out_rgb = np.zeros((h, w, 3), np.uint8)
    out_depth = np.zeros((h, w), depth_raw.dtype)
    H, W = depth_raw.shape
    su0, sv0, su1, sv1 = max(u0, 0), max(v0, 0), min(u0 + w, W), min(v0 + h, H)
    out_rgb[sv0 - v0 : sv1 - v0, su0 - u0 : su1 - u0] = rgb[sv0:sv1, su0:su1]
    out_depth[sv0 - v0 : sv1 - v0, su0 - u0 : su1 - u0] = depth_raw[sv0:sv1, su0:su1]
    return FrameCrop(out_rgb, out_depth, (u0, v0), roi)


def patches_at(
    rgb: np.ndarray, depth_m: np.ndarray, points_uv: np.ndarray, patch: int
) -> tuple[np.ndarray, np.ndarray]:
    """Patches centred (at index ``patch // 2``) on each (u, v), without a Python loop.

    All windows must lie inside the image (the crop's margin guarantees it for region points).
    """
    lo = patch // 2
    us, vs = points_uv[:, 0] - lo, points_uv[:, 1] - lo
    if (
        (us < 0).any()
        or (vs < 0).any()
        or (us + patch > rgb.shape[1]).any()
        or (vs + patch > rgb.shape[0]).any()
    ):
        raise ValueError("a patch window falls outside the image")
    rgb_win = sliding_window_view(rgb, (patch, patch, 3))[:, :, 0]
    depth_win = sliding_window_view(depth_m, (patch, patch))
    return np.ascontiguousarray(rgb_win[vs, us]), np.ascontiguousarray(depth_win[vs, us])


def score_regions(
    crop: FrameCrop,
    depth_m: np.ndarray,
    regions: list[PixelBox],
    scorer: PatchScorer,
    *,
    grid: int,
    patch: int,
    good_threshold: float,
    rule_out: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    label: str = "best-point",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(labels (R,), good maps (R, grid, grid) uint8, score maps (R, grid, grid) float32).

    The patches of all ``R * grid * grid`` points go to the scorer in one call, except those
    ``rule_out(depth_m, points)`` (points in the crop's pixels) marks as not good whatever the
    score: the detector's geometric rules. Score maps hold the scorer's own numbers, and NaN at
    ruled-out points, which are not scored. ``label``: one of ``FRE_LABELS``.
    """
    ou, ov = crop.origin
    points = np.concatenate([grid_points(r, grid) for r in regions]) - np.array([ou, ov])
    allowed = np.ones(len(points), bool) if rule_out is None else ~rule_out(depth_m, points)
    # Every label counts a ruled-out point as 0 whatever its score, so it is not scored: in a
    # cluttered bin that is about three points in four, and scoring is the cost of labelling.
    scores = np.full(len(points), np.nan, np.float32)
    if allowed.any() and isinstance(scorer, PointScorer):
        scores[allowed] = np.asarray(scorer.at_points(crop.rgb, depth_m, points[allowed], patch), dtype=np.float32)
    elif allowed.any():
        rgb_p, depth_p = patches_at(crop.rgb, depth_m, points[allowed], patch)
        scores[allowed] = np.asarray(scorer(rgb_p, depth_p), dtype=np.float32)
    shape = (len(regions), grid, grid)
    labels, good = region_labels(scores.reshape(shape), allowed.reshape(shape), good_threshold, label)
    return labels, good, scores.reshape(shape)


def probe_labels(regions: list[PixelBox], pixels: np.ndarray, outcomes: tuple[str, ...]) -> np.ndarray | None:
    """The ``probe-fraction`` label of each region (R,) float32: the share of the frame's probes
    inside it (``pixels`` (N, 2) u, v) whose verdict is ``held``, the simulator's truth where a
    model's labels are its guesses. Probes are drawn three in four on objects
    (``sim_collect.probe.ProbeConfig.on_objects``), so the share is of pixels so drawn, not of a
    grid's points. None when a region holds no probe: its label would be unknown, not 0."""
    pixels = np.asarray(pixels).reshape(-1, 2)
    held = np.asarray([o == "held" for o in outcomes], bool)
    labels = np.empty(len(regions), np.float32)
    for i, r in enumerate(regions):
        inside = (pixels[:, 0] >= r.u0) & (pixels[:, 0] < r.u1) & (pixels[:, 1] >= r.v0) & (pixels[:, 1] < r.v1)
        if not inside.any():
            return None
        labels[i] = held[inside].mean()
    return labels


def region_labels(
    scores: np.ndarray, allowed: np.ndarray, good_threshold: float, label: str
) -> tuple[np.ndarray, np.ndarray]:
    """(labels (R,) float32, good maps (R, grid, grid) uint8) from score maps (R, grid, grid) and
    where points are allowed: ``label`` is one of ``FRE_LABELS``."""
    good = ((scores > good_threshold) & allowed).astype(np.uint8)
    if label == "good-fraction":
        labels = good.reshape(len(scores), -1).mean(axis=1)
    elif label == "best-point":
        labels = np.where(allowed, scores, 0.0).reshape(len(scores), -1).max(axis=1)
    elif label == "kernel-area":
        labels = kernel_area(np.where(allowed, scores, 0.0))
    elif label == "best-logit":
        best = np.where(allowed, scores, 0.0).reshape(len(scores), -1).max(axis=1).astype(np.float64)
        with np.errstate(divide="ignore"):
            logit = np.log(best) - np.log1p(-best)
        labels = (np.clip(logit, -BEST_LOGIT_RANGE, BEST_LOGIT_RANGE) + BEST_LOGIT_RANGE) / (2 * BEST_LOGIT_RANGE)
    else:
        what = "comes from probes, not scores" if label in TRUTH_LABELS else "is an unknown FRE label"
        raise ValueError(f"{label!r} {what}; the labels of scores: {', '.join(SCORED_LABELS)}")
    return labels.astype(np.float32), good


def kernel_area(prob: np.ndarray, e: np.ndarray = KERNEL_E) -> np.ndarray:
    """(R,) the maximum over each (grid, grid) map of ``prob`` (R, grid, grid) convolved with the
    kernel ``e`` divided by its sum; points outside the map count as 0, as in the detector."""
    k = e.shape[0] // 2
    padded = np.pad(prob.astype(np.float32), ((0, 0), (k, k), (k, k)))
    windows = sliding_window_view(padded, e.shape, axis=(1, 2))  # (R, grid, grid, 5, 5)
    # Windows correlate; the flipped kernel makes it a convolution, as in the detector.
    conv = np.einsum("rijkl,kl->rij", windows, e[::-1, ::-1]) / float(e.sum())
    return conv.reshape(len(prob), -1).max(axis=1)
