"""Gradient relabelling (paper, section III.C): a held sample on a steep or broken surface is
relabelled negative, because a real cup's seal there is unreliable and the network converges
faster without such ambiguous positives. The original label is always kept beside the new one.
"""

from __future__ import annotations

import cv2
import numpy as np


def slope_degrees(depth_m: np.ndarray, focal_px: float) -> np.ndarray:
    """Per-pixel surface slope in degrees from a depth patch in metres (NaN where unknown).

    The Sobel derivative of depth (metres per pixel) is divided by the pixel's footprint on the
    surface (depth / focal length), giving a metric slope whose arctangent is the tilt from the
    image plane: 0 for a face square to the camera, near 90 across a step edge.
    """
    valid = np.isfinite(depth_m) & (depth_m > 0)
    filled = np.where(valid, depth_m, 0).astype(np.float32)
    gx = cv2.Sobel(filled, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(filled, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    # A pixel whose 3x3 neighbourhood touches a missing reading has no gradient.
    whole = cv2.erode(
        valid.astype(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=1
    ).astype(bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.hypot(gx, gy) * focal_px / filled
    out = np.degrees(np.arctan(slope))
    out[~whole] = np.nan
    return out


def disc_mask(side: int, radius: float) -> np.ndarray:
    """Boolean disc of ``radius`` px around the centre pixel (index ``side // 2``)."""
    yy, xx = np.mgrid[:side, :side] - side // 2
    return (xx * xx + yy * yy) <= radius * radius


def gradient_measure(
    depth_m: np.ndarray, focal_px: float, radius_px: float, percentile: float
) -> tuple[float, float]:
    """(measure in degrees, fraction of valid readings) over the disc under the cup.

    The measure is the given percentile of the slope inside the disc; a disc with fewer than half
    of its slopes known measures 90 degrees (nothing to seal on that we can see).
    """
    slope = slope_degrees(depth_m, focal_px)
    values = slope[disc_mask(depth_m.shape[0], radius_px)]
    known = np.isfinite(values)
    fraction = float(known.mean())
    if fraction < 0.5:
        return 90.0, fraction
    return float(np.percentile(values[known], percentile)), fraction


def relabel(held: bool, measure_deg: float, threshold_deg: float) -> tuple[bool, bool]:
    """(label, relabelled): only positives change, and only when the surface is too steep."""
    if held and measure_deg > threshold_deg:
        return False, True
    return held, False
