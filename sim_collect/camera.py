"""The overhead RGB-D camera: named presets, rendering with pybullet, and the calibration.

The camera looks straight down at the bin. Its optical frame (x right, y down, z forward) is
the world frame turned half a turn about x, so image columns run along the bin's length
(world x) and rows against world y. pybullet's OpenGL matrices are built from the pinhole
intrinsics exactly (pixel centres at integer coordinates, as OpenCV), so a depth pixel
deprojected with the recorded intrinsics lands on the surface the ray tests see.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from sim_collect.noise import DepthNoise, apply_depth_noise
from suction_data.episode.records import CameraIntrinsics, Pose
from suction_data.errors import ConfigError


@dataclass(frozen=True)
class CameraPreset:
    """A named camera: intrinsics, mounting height above the bin floor, clip planes, noise."""

    name: str
    width: int = 640
    height: int = 480
    fx: float = 615.0
    fy: float = 615.0
    cx: float = 319.5
    cy: float = 239.5
    #: Height of the optical centre above the bin floor (the camera is centred over the bin).
    height_above_floor_m: float = 1.10
    near_m: float = 0.2
    far_m: float = 2.5
    #: None: perfect depth. A ``DepthNoise``: D435-like noise and missing pixels.
    depth_noise: DepthNoise | None = None
    #: Light direction for the TinyRenderer shading (towards the light, world frame).
    light_direction: tuple[float, float, float] = (0.4, -0.3, 1.0)

    def __post_init__(self) -> None:
        if not self.name:
            raise ConfigError("a camera preset needs a name")
        # CameraIntrinsics validates sizes, focal lengths and the principal point.
        self.intrinsics  # noqa: B018
        if not 0 < self.near_m < self.far_m:
            raise ConfigError(
                f"camera clip planes need 0 < near < far, got near={self.near_m}, far={self.far_m}"
            )
        if not self.near_m < self.height_above_floor_m < self.far_m:
            raise ConfigError(
                f"camera {self.name!r}: the bin floor at {self.height_above_floor_m} m lies outside "
                f"the clip range {self.near_m}-{self.far_m} m"
            )

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return CameraIntrinsics(self.width, self.height, self.fx, self.fy, self.cx, self.cy)

    def extrinsics(self, centre_xy: tuple[float, float] = (0.0, 0.0), floor_z: float = 0.0) -> Pose:
        """World <- camera optical frame: above ``centre_xy``, looking down."""
        return Pose(
            translation=(centre_xy[0], centre_xy[1], floor_z + self.height_above_floor_m),
            rotation=(1.0, 0.0, 0.0, 0.0),
        )

    def project(self, points_world: np.ndarray, pose: Pose) -> np.ndarray:
        """Pixel coordinates ``(N, 2)`` (u, v) of world points ``(N, 3)``."""
        inv = np.linalg.inv(pose.matrix)
        pc = points_world @ inv[:3, :3].T + inv[:3, 3]
        if (pc[:, 2] <= 0).any():
            raise ConfigError(f"camera {self.name!r}: a point of the bin lies behind the camera")
        return np.stack([self.fx * pc[:, 0] / pc[:, 2] + self.cx, self.fy * pc[:, 1] / pc[:, 2] + self.cy], 1)

    def view_matrix(self, pose: Pose) -> list[float]:
        """OpenGL view matrix (column-major) for the pose: GL camera axes are optical x, -y, -z."""
        world_from_cam = pose.matrix.copy()
        world_from_cam[:3, 1:3] *= -1.0
        return np.linalg.inv(world_from_cam).T.reshape(-1).tolist()

    def projection_matrix(self) -> list[float]:
        """OpenGL projection (column-major) that reproduces the pinhole intrinsics exactly."""
        w, h, n, f = self.width, self.height, self.near_m, self.far_m
        m = np.zeros((4, 4))
        m[0, 0] = 2 * self.fx / w
        m[1, 1] = 2 * self.fy / h
        m[0, 2] = 1 - (2 * self.cx + 1) / w
        m[1, 2] = (2 * self.cy + 1) / h - 1
        m[2, 2] = -(f + n) / (f - n)
        m[2, 3] = -2 * f * n / (f - n)
        m[3, 2] = -1.0
        return m.T.reshape(-1).tolist()


@dataclass(frozen=True)
class RenderedFrame:
    """What one render gives: colour, depth in metres (NaN = missing), and the simulator's
    body id per pixel (ground truth for the ``/sim`` channel, never shown to policies)."""

    rgb: np.ndarray
    depth_m: np.ndarray
    body_ids: np.ndarray


def render(client: int, preset: CameraPreset, pose: Pose) -> RenderedFrame:
    """Render clean RGB-D with the TinyRenderer (no GPU, no window); see ``observe`` for noise."""
    import pybullet as p

    _, _, rgba, zbuf, seg = p.getCameraImage(
        preset.width, preset.height, preset.view_matrix(pose), preset.projection_matrix(),
        lightDirection=list(preset.light_direction), shadow=0, renderer=p.ER_TINY_RENDERER,
        physicsClientId=client,
    )  # fmt: skip
    rgb = np.ascontiguousarray(np.asarray(rgba, np.uint8).reshape(preset.height, preset.width, 4)[:, :, :3])
    zbuf = np.asarray(zbuf, np.float32).reshape(preset.height, preset.width)
    n, f = preset.near_m, preset.far_m
    depth = (f * n / (f - (f - n) * zbuf)).astype(np.float32)
    depth[zbuf >= 1.0] = np.nan  # nothing within the far plane
    body_ids = np.asarray(seg, np.int32).reshape(preset.height, preset.width)
    body_ids = np.where(body_ids >= 0, body_ids & ((1 << 24) - 1), -1)
    return RenderedFrame(rgb, depth, body_ids)


def observe(clean: RenderedFrame, preset: CameraPreset, rng: np.random.Generator) -> np.ndarray:
    """The depth the camera reports for a clean render: the preset's noise, drawn afresh each
    call (two frames of a still scene differ as a real camera's do)."""
    if preset.depth_noise is None:
        return clean.depth_m
    return apply_depth_noise(clean.depth_m, clean.rgb, preset.fx, preset.depth_noise, rng)


# -- presets ------------------------------------------------------------------------------------


def d435_overhead() -> CameraPreset:
    """A RealSense-D435-like colour camera at 640 x 480, 1.10 m above the bin floor: the bin's
    50 x 30 cm opening fills about 325 x 195 px. Perfect depth."""
    return CameraPreset(name="d435-overhead")


def d435_overhead_noisy() -> CameraPreset:
    """``d435-overhead`` with the D435-like depth noise model, for sim-to-real work."""
    return replace(d435_overhead(), name="d435-overhead-noisy", depth_noise=DepthNoise())


#: The camera of every collection and test unless one is named: perfect depth.
DEFAULT_CAMERA = "d435-overhead"
#: The same camera with the D435-like depth noise and edge holes (``noise.py``).
NOISY_CAMERA = "d435-overhead-noisy"

CAMERA_PRESETS: dict[str, Callable[[], CameraPreset]] = {
    "d435-overhead": d435_overhead,
    "d435-overhead-noisy": d435_overhead_noisy,
}


def camera_preset(name: str) -> CameraPreset:
    """A registered camera preset by name."""
    try:
        return CAMERA_PRESETS[name]()
    except KeyError:
        raise ConfigError(f"unknown camera preset {name!r}; known: {', '.join(CAMERA_PRESETS)}") from None
