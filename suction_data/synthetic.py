"""Synthetic pick attempts: boxes on a bin floor, labelled by a simple flatness rule.

Not a simulator (that is ``sim_collect``): a fast, dependency-free source of plausible episodes
for demos, tests and benchmarks of the recording and dataset code. The label rule (held when
the depth under the cup is flat and on one box) makes the data learnable, so tests downstream
can check that a network fits it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from suction_data.episode.records import (
    Attempt,
    CameraIntrinsics,
    DepthImage,
    DepthUnit,
    EpisodeMeta,
    Frame,
    PickAction,
    Pose,
    SimGroundTruth,
    SuctionCup,
    VacuumReading,
)
from suction_data.episode.writer import EpisodeWriter
from suction_data.geometry import PixelBox

#: A RealSense-D435-like colour camera at 640 x 480.
INTRINSICS = CameraIntrinsics(width=640, height=480, fx=615.0, fy=615.0, cx=320.0, cy=240.0)
#: Camera 0.8 m above the bin floor, looking straight down (optical z = world -z).
EXTRINSICS = Pose(translation=(0.0, 0.0, 0.8), rotation=(1.0, 0.0, 0.0, 0.0))
FLOOR_M = 0.8
#: The bin as seen from the camera: (u0, v0, u1, v1), about 300 x 200 px.
BIN_BOX = (170, 140, 470, 340)
FLAT_TOLERANCE_M = 0.004
CUP_RADIUS_PX = 9
EPOCH_NS = 1_767_225_600_000_000_000  # 2026-01-01T00:00:00Z; synthetic clocks start here


def synthetic_scene(rng: np.random.Generator, n_boxes: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RGB (HxWx3 uint8), depth in metres (HxW float32) and an object-id map (0 = floor)."""
    h, w = INTRINSICS.height, INTRINSICS.width
    depth = np.full((h, w), 1.2, np.float32)  # outside the bin: the table further down
    ids = np.zeros((h, w), np.int32)
    u0, v0, u1, v1 = BIN_BOX
    depth[v0:v1, u0:u1] = FLOOR_M
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[:] = (90, 90, 95)
    rgb[v0:v1, u0:u1] = (150, 140, 120)
    for obj in range(1, n_boxes + 1):
        cu, cv = rng.uniform(u0 + 15, u1 - 15), rng.uniform(v0 + 15, v1 - 15)
        size = rng.uniform(14, 55, size=2)
        angle = rng.uniform(0, 180)
        corners = cv2.boxPoints(((cu, cv), (float(size[0]), float(size[1])), angle))
        mask = np.zeros((h, w), np.uint8)
        cv2.fillPoly(mask, [np.round(corners).astype(np.int32)], 1)
        top = FLOOR_M - rng.uniform(0.02, 0.12)
        # Boxes stack: a new box lands on top of whatever is highest under it.
        under = depth[mask.astype(bool)]
        if under.size == 0:
            continue
        top = min(top, float(under.min()) - 0.015)
        depth[mask.astype(bool)] = top
        ids[mask.astype(bool)] = obj
        rgb[mask.astype(bool)] = rng.integers(30, 230, size=3, dtype=np.uint8)
    noise = rng.normal(0, 3, size=rgb.shape)
    rgb = np.clip(rgb.astype(np.float32) + noise, 0, 255).astype(np.uint8)
    return rgb, depth, ids


def synthetic_label(depth: np.ndarray, ids: np.ndarray, u: int, v: int) -> tuple[bool, str, dict[str, float]]:
    """Held when the cup's footprint lies on one object and its depth is flat."""
    r = CUP_RADIUS_PX
    patch = depth[v - r : v + r + 1, u - r : u + r + 1]
    objs = ids[v - r : v + r + 1, u - r : u + r + 1]
    spread = float(patch.max() - patch.min())
    if ids[v, u] == 0:
        return False, "no_object", {"depth_spread_m": spread}
    if (objs != ids[v, u]).any():
        return False, "seal_open", {"depth_spread_m": spread}
    if spread > FLAT_TOLERANCE_M:
        return False, "not_flat", {"depth_spread_m": spread}
    return True, "held", {"depth_spread_m": spread}


def synthetic_attempts(
    rng: np.random.Generator, n: int, *, rearrange_every: int = 10, label_noise: float = 0.03
) -> Iterator[Attempt]:
    """``n`` attempts of random picks on object pixels, the scene redrawn every few picks."""
    margin = 24
    scene = None
    for i in range(n):
        if i % rearrange_every == 0:
            scene = synthetic_scene(rng)
        assert scene is not None
        rgb, depth, ids = scene
        vs, us = np.nonzero(ids[margin:-margin, margin:-margin])
        k = int(rng.integers(len(us)))
        u, v = int(us[k]) + margin, int(vs[k]) + margin
        held, outcome, values = synthetic_label(depth, ids, u, v)
        if rng.random() < label_noise:
            held, outcome = not held, "noise"
        t = EPOCH_NS + i * 1_500_000_000
        z = float(depth[v, u])
        frame = Frame(rgb, DepthImage.from_metres(depth, DepthUnit.MILLIMETRES), INTRINSICS, EXTRINSICS, t)
        yield Attempt(
            index=i,
            frame=frame,
            action=PickAction(
                pixel=(u, v),
                point=INTRINSICS.deproject(u, v, z),
                normal=(0.0, 0.0, -1.0),
                policy="random",
                stamp_ns=t + 100_000_000,
            ),
            vacuum=VacuumReading(held, pressure_kpa=55.0 if held else 2.0, stamp_ns=t + 1_200_000_000),
            sim=SimGroundTruth(
                outcome, object_id=int(ids[v, u]) or None, values=values, stamp_ns=t + 1_200_000_000
            ),
        )


def synthetic_meta(seed: int) -> EpisodeMeta:
    return EpisodeMeta(
        source="sim",
        robot="synthetic",
        camera="synthetic-d435",
        object_set="synthetic-boxes",
        cup=SuctionCup(20.0, 60.0),
        bin_roi=PixelBox(*BIN_BOX),
        seed=seed,
        created="2026-01-01T00:00:00+00:00",
    )


def write_synthetic_episode(
    path: str | os.PathLike[str], attempts: int, seed: int = 0, *, overwrite: bool = False
) -> Path:
    """Write one synthetic episode; the same seed gives the same bytes."""
    rng = np.random.default_rng(seed)
    with EpisodeWriter(path, synthetic_meta(seed), overwrite=overwrite) as writer:
        for attempt in synthetic_attempts(rng, attempts):
            writer.write(attempt)
    return Path(path)
