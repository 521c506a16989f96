"""A depth noise model like an Intel RealSense D435's, for sim-to-real work.

Active stereo has three kinds of error that matter for suction (the sensor's datasheet and
Intel's depth-quality white paper describe them; the numbers below are typical, not measured):

- depth noise that grows with the square of distance: ``sigma_z = z^2 * subpixel / (f * baseline)``;
- missing pixels along depth discontinuities (one camera sees what the other cannot), on steep
  surfaces (the texture is foreshortened), and on dark surfaces (little returned IR light);
- a sprinkling of isolated dropouts.

Missing pixels are NaN in metres (0 once stored as millimetres), as a real camera reports them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from suction_data.errors import ConfigError


@dataclass(frozen=True)
class DepthNoise:
    """Parameters of the D435-like depth noise; every probability is per pixel."""

    #: Stereo baseline of the D435, metres.
    baseline_m: float = 0.050
    #: RMS subpixel disparity error; 0.08 is Intel's figure for a well-textured scene.
    subpixel: float = 0.08
    #: A jump in depth larger than this between neighbours is an edge.
    edge_jump_m: float = 0.008
    #: Pixels within this many pixels of an edge may be missing...
    edge_width_px: int = 2
    #: ...each with this probability.
    edge_dropout: float = 0.6
    #: Surfaces seen more obliquely than this (angle between surface normal and view ray) drop out.
    steep_angle_deg: float = 72.0
    steep_dropout: float = 0.7
    #: Pixels whose RGB mean is below this are dark and drop out with ``dark_dropout``.
    dark_level: int = 35
    dark_dropout: float = 0.5
    #: Isolated dropouts anywhere.
    speckle_dropout: float = 0.002

    def __post_init__(self) -> None:
        for name in ("edge_dropout", "steep_dropout", "dark_dropout", "speckle_dropout"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"depth noise {name} must be a probability in [0, 1], got {value}")
        if not (self.baseline_m > 0 and self.subpixel >= 0 and self.edge_jump_m > 0):
            raise ConfigError(f"depth noise baseline, subpixel and edge_jump must be positive, got {self}")
        if not 0 < self.steep_angle_deg <= 90 or self.edge_width_px < 0:
            raise ConfigError(f"depth noise steep_angle_deg must be in (0, 90], got {self.steep_angle_deg}")


def apply_depth_noise(
    depth_m: np.ndarray, rgb: np.ndarray, fx: float, params: DepthNoise, rng: np.random.Generator
) -> np.ndarray:
    """A noisy copy of a clean depth image (float32 metres, NaN = missing)."""
    z = depth_m.astype(np.float32, copy=True)
    h, w = z.shape
    sigma = z * z * np.float32(params.subpixel / (fx * params.baseline_m))
    z += sigma * rng.standard_normal((h, w), dtype=np.float32)

    drop = rng.random((h, w), dtype=np.float32) < params.speckle_dropout
    # Edges: large depth jumps between 4-neighbours, widened by a few pixels.
    jump = np.zeros((h, w), bool)
    dz_u = np.abs(np.diff(depth_m, axis=1)) > params.edge_jump_m
    dz_v = np.abs(np.diff(depth_m, axis=0)) > params.edge_jump_m
    jump[:, 1:] |= dz_u
    jump[:, :-1] |= dz_u
    jump[1:, :] |= dz_v
    jump[:-1, :] |= dz_v
    if params.edge_width_px > 0:
        import cv2

        k = 2 * params.edge_width_px + 1
        jump = cv2.dilate(jump.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
    drop |= jump & (rng.random((h, w), dtype=np.float32) < params.edge_dropout)
    # Steep surfaces: the depth gradient gives the surface slope against the view ray.
    gv, gu = np.gradient(depth_m)
    slope = np.hypot(gu, gv) * fx / np.maximum(depth_m, 1e-6)
    steep = slope > np.tan(np.radians(params.steep_angle_deg))
    drop |= steep & (rng.random((h, w), dtype=np.float32) < params.steep_dropout)
    dark = rgb.mean(axis=2) < params.dark_level
    drop |= dark & (rng.random((h, w), dtype=np.float32) < params.dark_dropout)
    z[drop] = np.nan
    return z
