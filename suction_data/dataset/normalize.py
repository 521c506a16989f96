"""Network input normalisation, the one copy shared by the loader and the detector.

Patches are stored as the camera saw them (RGB uint8, depth in a stated unit). What the networks
see is derived here:

- RGB: scaled to [0, 1] and standardised with the ImageNet mean and deviation, which is what
  VGG-16's pretrained weights expect (and harmless for random initialisation).
- Depth: *relative to the local surface*: the patch's median depth minus each pixel's depth,
  divided by ``DEPTH_SCALE_M`` and clipped to [-1, 1]; so a surface nearer the camera than the
  patch's middle is positive, the absolute distance to the camera (which differs between rigs)
  drops out, and a 5 cm step spans the full range. Missing readings become 0 (the median).
  The paper feeds depth as (depth, depth, depth); the model repeats this one channel three times.
"""

from __future__ import annotations

import numpy as np

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
DEPTH_SCALE_M = 0.05


def rgb_input(rgb: np.ndarray) -> np.ndarray:
    """(N, H, W, 3) uint8 RGB to (N, 3, H, W) float32, ImageNet-standardised."""
    x = rgb.astype(np.float32) * np.float32(1 / 255)
    x = (x - IMAGENET_MEAN) / IMAGENET_STD
    return np.ascontiguousarray(x.transpose(0, 3, 1, 2))


def depth_input(depth_m: np.ndarray) -> np.ndarray:
    """(N, H, W) depth in metres (NaN or 0 = missing) to (N, 1, H, W) float32 in [-1, 1]."""
    d = np.asarray(depth_m, dtype=np.float32)
    d = np.where(d > 0, d, np.nan)
    n = d.shape[0]
    flat = d.reshape(n, -1)
    known = np.isfinite(flat).any(axis=1)
    ref = np.zeros(n, np.float32)
    if known.any():
        ref[known] = np.nanmedian(flat[known], axis=1)
    rel = (ref[:, None, None] - d) / np.float32(DEPTH_SCALE_M)
    rel = np.clip(np.nan_to_num(rel, nan=0.0), -1.0, 1.0)
    return rel[:, None].astype(np.float32)


def depth_to_metres(raw: np.ndarray, unit: str) -> np.ndarray:
    """Stored depth (uint16 mm or float32 m, 0 = missing) to float32 metres with NaN missing."""
    if unit == "mm":
        out = raw.astype(np.float32) * np.float32(1e-3)
    elif unit == "m":
        out = raw.astype(np.float32, copy=True)
    else:
        raise ValueError(f"unknown depth unit {unit!r}")
    out[~(out > 0)] = np.nan
    return out
