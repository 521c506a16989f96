"""Cutting patches around a point, and the 16 rotations of the paper (section III.C)."""

from __future__ import annotations

import cv2
import numpy as np


def crop_centred(image: np.ndarray, u: int, v: int, side: int, fill: float = 0) -> np.ndarray:
    """The ``side x side`` window whose centre pixel (index ``side // 2``) is ``(u, v)``.

    Parts outside the image are filled with ``fill`` (0 = no depth reading).
    """
    h, w = image.shape[:2]
    half = side // 2
    u0, v0 = u - half, v - half
    out = np.full((side, side, *image.shape[2:]), fill, dtype=image.dtype)
    su0, sv0 = max(u0, 0), max(v0, 0)
    su1, sv1 = min(u0 + side, w), min(v0 + side, h)
    if su1 > su0 and sv1 > sv0:
        out[sv0 - v0 : sv1 - v0, su0 - u0 : su1 - u0] = image[sv0:sv1, su0:su1]
    return out


def fits(width: int, height: int, u: int, v: int, side: int) -> bool:
    """Whether the centred window lies wholly inside the image."""
    half = side // 2
    return u - half >= 0 and v - half >= 0 and u - half + side <= width and v - half + side <= height


def rotation_angles(count: int) -> np.ndarray:
    """``count`` angles evenly spread over a full turn, in degrees, starting at 0."""
    return np.arange(count) * (360.0 / count)


def rotate_patches(crop: np.ndarray, angles_deg: np.ndarray, patch: int, *, nearest: bool) -> np.ndarray:
    """Rotate a larger crop about its centre pixel by each angle and cut the centre patch.

    Angles are counter-clockwise as the image is displayed (rows down). The crop must be large
    enough that the rotated patch's corners stay inside it (``BuildConfig.rotated_crop``), so no
    patch has blank corners. Depth uses nearest-neighbour sampling so that every stored depth is
    one the camera measured (no invented values across an edge, no blending with missing pixels).
    """
    side = crop.shape[0]
    if patch * 2**0.5 > side:
        raise ValueError(f"crop of {side} px is too small to rotate a {patch} px patch")
    centre = (side // 2, side // 2)
    lo = side // 2 - patch // 2
    flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    out = np.empty((len(angles_deg), patch, patch, *crop.shape[2:]), dtype=crop.dtype)
    for i, angle in enumerate(angles_deg):
        if angle == 0:
            out[i] = crop[lo : lo + patch, lo : lo + patch]
            continue
        m = cv2.getRotationMatrix2D(centre, float(angle), 1.0)
        rotated = cv2.warpAffine(crop, m, (side, side), flags=flags, borderMode=cv2.BORDER_REPLICATE)
        out[i] = rotated[lo : lo + patch, lo : lo + patch]
    return out
