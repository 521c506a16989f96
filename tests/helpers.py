"""Small episodes that tests build for themselves."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from suction_data.episode import (
    Attempt,
    CameraIntrinsics,
    DepthImage,
    DepthUnit,
    EpisodeMeta,
    EpisodeWriter,
    Frame,
    PickAction,
    Pose,
    SimGroundTruth,
    VacuumReading,
)
from suction_data.geometry import PixelBox


def tiny_intrinsics(width: int = 48, height: int = 36) -> CameraIntrinsics:
    return CameraIntrinsics(width, height, fx=50.0, fy=50.0, cx=width / 2, cy=height / 2)


def tiny_meta(source: str = "sim", **kw: object) -> EpisodeMeta:
    base: dict[str, object] = dict(
        source=source,
        robot="test-arm",
        camera="test-cam",
        object_set="test-objects",
        seed=7,
        created="2026-01-01T00:00:00+00:00",
        lab="test-lab",
        operator="pytest",
        bin_roi=PixelBox(4, 4, 44, 32),
    )
    base.update(kw)
    return EpisodeMeta(**base)  # type: ignore[arg-type]


def tiny_attempt(
    rng: np.random.Generator,
    index: int,
    *,
    intrinsics: CameraIntrinsics | None = None,
    unit: DepthUnit = DepthUnit.MILLIMETRES,
    source: str = "sim",
) -> Attempt:
    k = intrinsics or tiny_intrinsics()
    rgb = rng.integers(0, 256, size=(k.height, k.width, 3), dtype=np.uint8)
    if unit is DepthUnit.MILLIMETRES:
        depth = DepthImage(rng.integers(0, 2000, size=(k.height, k.width), dtype=np.uint16), unit)
    else:
        depth = DepthImage(rng.uniform(0.2, 2.0, size=(k.height, k.width)).astype(np.float32), unit)
    t = 1_000_000_000 * (index + 1)
    u, v = int(rng.integers(k.width)), int(rng.integers(k.height))
    held = bool(rng.integers(2))
    return Attempt(
        index=index,
        frame=Frame(rgb, depth, k, Pose((0.0, 0.1, 0.8), (1.0, 0.0, 0.0, 0.0)), t),
        action=PickAction(
            pixel=(u, v),
            point=k.deproject(u, v, 0.7),
            normal=(0.0, 0.0, -1.0),
            policy="random",
            region_index=int(rng.integers(12)),
            model_id="m-1",
            scores={"sgpa": float(rng.random())},
            stamp_ns=t + 10,
        ),
        vacuum=VacuumReading(held, pressure_kpa=float(rng.uniform(0, 80)), stamp_ns=t + 20),
        sim=SimGroundTruth(
            "held" if held else "edge",
            object_id=3,
            object_name="box",
            values={"seal_gap_mm": 0.5},
            stamp_ns=t + 30,
        )
        if source == "sim"
        else None,
    )


def write_tiny_episode(path: Path, n: int, seed: int = 0, **meta_kw: object) -> list[Attempt]:
    rng = np.random.default_rng(seed)
    meta = tiny_meta(**meta_kw)
    attempts = [tiny_attempt(rng, i, source=meta.source) for i in range(n)]
    with EpisodeWriter(path, meta) as writer:
        for attempt in attempts:
            writer.write(attempt)
    return attempts


def cube_stl(path: Path, size: float) -> None:
    """A binary STL of a cube ``size`` across (in the file's units), centred on the origin."""
    h = size / 2
    v = np.array([[x, y, z] for x in (-h, h) for y in (-h, h) for z in (-h, h)])
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
             (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]  # fmt: skip
    data = bytearray(80) + struct.pack("<I", len(faces))
    for f in faces:
        data += struct.pack("<3f", 0, 0, 0) + b"".join(struct.pack("<3f", *v[i]) for i in f) + b"\0\0"
    path.write_bytes(bytes(data))


def make_detector(fre, sgpa, *, mode: str = "two-step", cup_diameter_mm: float | None = None, **settings):  # type: ignore[no-untyped-def]
    """A ``TwoStepDetector`` from settings named by their field, wherever each is declared: the
    point rules' (``max_slope_deg``), the detector's (``selection``) or the runtime's (``precision``)."""
    from dataclasses import fields, replace

    from suction_data.dataset.point_rules import PointRules
    from suction_train.detector import TwoStepDetector
    from suction_train.detector_config import DetectorConfig, RuntimeConfig

    def part(cls):  # type: ignore[no-untyped-def]
        return {k: settings.pop(k) for k in [f.name for f in fields(cls)] if k in settings}

    rules, runtime = part(PointRules), part(RuntimeConfig)
    config = DetectorConfig(**part(DetectorConfig))
    if settings:
        raise TypeError(f"not a detector setting: {', '.join(settings)}")
    config = replace(config, rules=replace(config.rules, **rules))
    return TwoStepDetector(fre, sgpa, config, mode=mode, runtime=RuntimeConfig(**runtime),
                           cup_diameter_mm=cup_diameter_mm)  # fmt: skip


def trained_looking(model, seed: int = 0):  # type: ignore[no-untyped-def]
    """A fully convolutional SGPA-Net in eval mode with random weights, batch-norm statistics and
    a head that spread its outputs, so that a wrong window or a wrong box shows."""
    import torch

    torch.manual_seed(seed)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.3, 0.3)
            m.running_var.uniform_(0.5, 1.5)
    for m in model.head.modules():
        if isinstance(m, torch.nn.Conv2d):
            torch.nn.init.normal_(m.weight, 0, 0.1)
    return model.eval()
