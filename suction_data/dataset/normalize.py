"""Network input normalisation, the one copy shared by the loader and the detector.

Patches are stored as the camera saw them (RGB uint8, depth in a stated unit). What the networks
see is derived here:

- RGB: scaled to [0, 1] and standardised with the ImageNet mean and deviation, which is what
  VGG-16's pretrained weights expect (and harmless for random initialisation).
- Depth: *relative to the local surface*: the median depth of the patch's central half (for a
  32 px patch, about the cup's footprint) minus each pixel's depth,
  divided by ``DEPTH_SCALE_M`` and clipped to [-1, 1]; so a surface nearer the camera than the
  patch's middle is positive, the absolute distance to the camera (which differs between rigs)
  drops out, and a 5 cm step spans the full range. Missing readings become 0 (the median).
  The paper feeds depth as (depth, depth, depth); the model repeats this one channel three times.
- Depth as slopes (``depth_gradient_input``, the fully convolutional SGPA-Net's): how much nearer
  the camera the next pixel to the right and the next one down are, divided by
  ``GRADIENT_SCALE_M`` and clipped to [-1, 1], 0 where either reading is missing; and a third
  channel that is 1 where the pixel's own reading is missing. Each value depends on two
  neighbouring pixels only, not on the rest of the patch, so a patch's input is the same cut from
  a frame's input as computed on its own (the median above is not).
"""

from __future__ import annotations

import numpy as np

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
DEPTH_SCALE_M = 0.05
#: A step of this much between neighbouring pixels is the slope input's full range: at a metre a
#: pixel spans about 1.6 mm, so a 45 degree face is about 0.3 and an edge saturates.
GRADIENT_SCALE_M = 0.005


# Standardising a uint8 is a table look-up: (256 values x 3 channels), laid out channel-first.
_RGB_TABLE = (
    (np.arange(256, dtype=np.float32)[None, :] / 255 - IMAGENET_MEAN[:, None]) / IMAGENET_STD[:, None]
).astype(np.float32)


def rgb_input(rgb: np.ndarray) -> np.ndarray:
    """(N, H, W, 3) uint8 RGB to (N, 3, H, W) float32, ImageNet-standardised."""
    planes = np.moveaxis(rgb, -1, 1)  # (N, 3, H, W) view
    return np.stack([_RGB_TABLE[c][planes[:, c]] for c in range(3)], axis=1)


def depth_input(depth_m: np.ndarray) -> np.ndarray:
    """(N, H, W) depth in metres (NaN or 0 = missing) to (N, 1, H, W) float32 in [-1, 1]."""
    d = np.asarray(depth_m, dtype=np.float32)
    d = np.where(d > 0, d, np.nan)
    n, h, w = d.shape
    # The reference surface: the median of the central half of the patch (for a 32 px patch, the
    # cup's footprint), which is also four times cheaper than the whole patch's.
    flat = d[:, h // 4 : h - h // 4, w // 4 : w - w // 4].reshape(n, -1)
    known = np.isfinite(flat).any(axis=1)
    ref = np.zeros(n, np.float32)
    if known.any():
        ref[known] = np.nanmedian(flat[known], axis=1)
    rel = (ref[:, None, None] - d) / np.float32(DEPTH_SCALE_M)
    rel = np.clip(np.nan_to_num(rel, nan=0.0), -1.0, 1.0)
    return rel[:, None].astype(np.float32)


def depth_gradient_input(depth_m: np.ndarray) -> np.ndarray:
    """(N, H, W) depth in metres (NaN or 0 = missing) to (N, 3, H, W) float32: the slope to the
    right, the slope down (both in [-1, 1], 0 in the last column and row) and the missing mask."""
    d = np.asarray(depth_m, dtype=np.float32)
    missing = ~(d > 0)
    n, h, w = d.shape
    out = np.zeros((n, 3, h, w), np.float32)
    scale = np.float32(1 / GRADIENT_SCALE_M)
    with np.errstate(invalid="ignore"):
        # Nearer the camera is positive, as in ``depth_input``.
        du = (d[:, :, :-1] - d[:, :, 1:]) * scale
        dv = (d[:, :-1, :] - d[:, 1:, :]) * scale
    du[missing[:, :, :-1] | missing[:, :, 1:]] = 0
    dv[missing[:, :-1, :] | missing[:, 1:, :]] = 0
    out[:, 0, :, :-1] = np.clip(du, -1, 1)
    out[:, 1, :-1, :] = np.clip(dv, -1, 1)
    out[:, 2] = missing
    return out


#: Depth inputs by name (``ModelSpec.depth_input``), and the channels of each.
DEPTH_INPUTS = {"relative": depth_input, "gradient": depth_gradient_input}
DEPTH_CHANNELS = {"relative": 1, "gradient": 3}


def patch_input(rgb: np.ndarray, depth_m: np.ndarray, depth_kind: str = "relative") -> tuple[np.ndarray, np.ndarray]:
    """SGPA-Net's input from (N, S, S, 3) RGB patches and (N, S, S) depth in metres."""
    return rgb_input(rgb), DEPTH_INPUTS[depth_kind](depth_m)


def region_input(rgb: np.ndarray, depth_m: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """FRE-Net input from (N, S, S, 3) RGB regions and (N, S, S) depth: normalised at full
    resolution (depth relative to the region's median), then area-resized to ``size``."""
    x_rgb, x_depth = rgb_input(rgb), depth_input(depth_m)
    if rgb.shape[1] == size:
        return x_rgb, x_depth
    import cv2

    def resize(x: np.ndarray) -> np.ndarray:
        n, c, h, w = x.shape
        if h % size == 0 and w % size == 0:  # area resize by a whole factor is a block mean
            f = h // size
            return np.ascontiguousarray(x.reshape(n, c, size, f, size, f).mean(axis=(3, 5)))
        planes = x.reshape(n * c, h, w).transpose(1, 2, 0)
        out = np.empty((size, size, n * c), np.float32)
        for i in range(0, n * c, 4):  # OpenCV area-resizes at most 4 channels at once
            chunk = cv2.resize(
                np.ascontiguousarray(planes[..., i : i + 4]), (size, size), interpolation=cv2.INTER_AREA
            )
            out[..., i : i + 4] = chunk.reshape(size, size, -1)
        return np.ascontiguousarray(out.transpose(2, 0, 1).reshape(n, c, size, size))

    return resize(x_rgb), resize(x_depth)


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
