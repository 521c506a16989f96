"""The two-step detector (paper III.C, "Test"): FRE-Net picks a region, SGPA-Net scores its 289
points, the kernel E picks the point.

Given one RGB-D frame and the bin's region of interest, ``TwoStepDetector.detect`` scores the 12
region candidates with FRE-Net in one batch and tries them best first: the region's 17 x 17
points go to SGPA-Net in one batch; if any is good, the kernel E chooses one, and the pixel
becomes a 3-D point and a surface normal. A region without a good point hands over to the next
best region; when no region has one, the detection reports the bin as empty (nothing pickable
seen). It is also a collector policy (``__call__``), which is how the self-supervised loop uses it.
"""

from __future__ import annotations

import os
import time
from contextlib import nullcontext
from dataclasses import dataclass, field

import numpy as np
import torch

from suction_data.dataset.fre import cut_frame, patches_at
from suction_data.dataset.normalize import depth_input, region_input, rgb_input
from suction_data.episode.records import CameraIntrinsics, Frame, PickAction
from suction_data.geometry import GRID_SIZE, PATCH_SIZE, REGION_SIZE, PixelBox, grid_points, region_candidates
from suction_data.surface import pick_point, surface_normal
from suction_train.checkpoint import load_run
from suction_train.errors import TrainError
from suction_train.models import TwoStreamNet
from suction_train.selection import kernel, select_point
from suction_train.train import Runtime, runtime


@dataclass
class Detection:
    """What the detector saw and chose; ``pixel`` is None when the bin looks empty."""

    pixel: tuple[int, int] | None
    point: tuple[float, float, float] | None
    normal: tuple[float, float, float] | None
    region_index: int | None
    regions: list[PixelBox]
    fre_scores: np.ndarray  # (12,)
    sgpa_maps: dict[int, np.ndarray] = field(default_factory=dict)  # region index -> (17, 17) P(good)
    good_maps: dict[int, np.ndarray] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)  # seconds per stage

    @property
    def empty(self) -> bool:
        return self.pixel is None

    @property
    def region(self) -> PixelBox | None:
        return None if self.region_index is None else self.regions[self.region_index]


class _Net:
    """A model with its runtime: one batched, no-grad call."""

    def __init__(self, model: TwoStreamNet, rt: Runtime) -> None:
        self.rt = rt
        self.model = model.to(rt.device, memory_format=torch.channels_last if rt.channels_last else torch.contiguous_format)

    def __call__(self, x_rgb: np.ndarray, x_depth: np.ndarray) -> np.ndarray:
        fmt = torch.channels_last if self.rt.channels_last else torch.contiguous_format
        cast = torch.autocast(self.rt.device.type, dtype=torch.bfloat16) if self.rt.bf16 else nullcontext()
        with torch.no_grad(), cast:
            r = torch.from_numpy(x_rgb).to(self.rt.device, memory_format=fmt)
            d = torch.from_numpy(x_depth).to(self.rt.device, memory_format=fmt)
            out = self.model.probability(r, d).float()
        if self.rt.device.type == "cuda":
            torch.cuda.synchronize()
        return out.cpu().numpy()


class TwoStepDetector:
    """FRE-Net + SGPA-Net + kernel E. Build with ``from_runs`` or from models."""

    policy_name = "greedy"

    def __init__(
        self,
        fre: TwoStreamNet,
        sgpa: TwoStreamNet,
        *,
        kernel_name: str = "symmetric",
        good_threshold: float = 0.5,
        precision: str = "auto",
        device: str | None = None,
        model_id: str | None = None,
    ) -> None:
        if fre.spec.task != "fre" or sgpa.spec.task != "sgpa":
            raise TrainError("the detector needs an FRE model and an SGPA model, in that order")
        rt = runtime(precision, device)
        self.fre, self.sgpa = _Net(fre.eval(), rt), _Net(sgpa.eval(), rt)
        self.fre_size = fre.spec.input_size
        self.kernel = kernel(kernel_name)
        self.good_threshold = good_threshold
        self.model_id = model_id

    @classmethod
    def from_runs(cls, fre_run: str | os.PathLike[str], sgpa_run: str | os.PathLike[str], **kw: object) -> TwoStepDetector:
        fre, fre_cfg = load_run(fre_run)
        sgpa, sgpa_cfg = load_run(sgpa_run)
        return cls(fre, sgpa, model_id=f"fre:{fre_cfg['model_id']}+sgpa:{sgpa_cfg['model_id']}", **kw)  # type: ignore[arg-type]

    # -- stages -----------------------------------------------------------------------------------

    def score_regions(self, rgb: np.ndarray, depth_m: np.ndarray, regions: list[PixelBox]) -> np.ndarray:
        """FRE-Net on every region candidate, one batch."""
        crops_rgb, crops_depth = [], []
        for r in regions:
            box = cut_frame(rgb, depth_m, r, 0)
            crops_rgb.append(box.rgb)
            crops_depth.append(box.depth)
        x_rgb, x_depth = region_input(np.stack(crops_rgb), np.stack(crops_depth), self.fre_size)
        return self.fre(x_rgb, x_depth)

    def score_points(self, rgb: np.ndarray, depth_m: np.ndarray, points: np.ndarray) -> np.ndarray:
        """SGPA-Net on 32 x 32 patches around points (N, 2) of (u, v), one batch."""
        m = PATCH_SIZE // 2
        padded_rgb = np.pad(rgb, ((m, m), (m, m), (0, 0)))
        padded_depth = np.pad(depth_m, ((m, m), (m, m)), constant_values=np.nan)
        p_rgb, p_depth = patches_at(padded_rgb, padded_depth, points + m, PATCH_SIZE)
        return self.sgpa(rgb_input(p_rgb), depth_input(p_depth))

    # -- the detector -----------------------------------------------------------------------------

    def detect(self, rgb: np.ndarray, depth_m: np.ndarray, k: CameraIntrinsics, roi: PixelBox) -> Detection:
        """Detect a pick in one frame. ``depth_m``: float metres, NaN where unknown."""
        t0 = time.perf_counter()
        regions = region_candidates(roi)
        fre_scores = self.score_regions(rgb, depth_m, regions)
        t1 = time.perf_counter()
        det = Detection(None, None, None, None, regions, fre_scores, timings={"fre": t1 - t0})
        sgpa_time = select_time = 0.0
        for index in np.argsort(-fre_scores, kind="stable"):
            ts = time.perf_counter()
            points = grid_points(regions[index])
            prob = self.score_points(rgb, depth_m, points).reshape(GRID_SIZE, GRID_SIZE)
            tm = time.perf_counter()
            good = (prob > self.good_threshold).astype(np.uint8)
            det.sgpa_maps[int(index)], det.good_maps[int(index)] = prob, good
            choice = select_point(good, prob, self.kernel)
            te = time.perf_counter()
            sgpa_time, select_time = sgpa_time + (tm - ts), select_time + (te - tm)
            if choice is None:
                continue  # no good point here: fall back to the next best region
            u, v = (int(x) for x in points[choice[0] * GRID_SIZE + choice[1]])
            point = pick_point(depth_m, k, u, v)
            if point is None:
                continue
            det.pixel, det.point, det.region_index = (u, v), point, int(index)
            det.normal = surface_normal(depth_m, k, u, v)
            break
        det.timings.update(sgpa=sgpa_time, select=select_time, total=time.perf_counter() - t0)
        return det

    def __call__(self, frame: Frame, roi: PixelBox, rng: np.random.Generator) -> PickAction | None:
        """The collector's policy interface: the detected pick, or None when the bin looks empty."""
        det = self.detect(frame.rgb, frame.depth.metres(), frame.intrinsics, roi)
        if det.empty:
            return None
        assert det.pixel and det.point and det.normal and det.region_index is not None
        r, c = _grid_index(det)
        return PickAction(
            pixel=det.pixel,
            point=det.point,
            normal=det.normal,
            policy=self.policy_name,
            region_index=det.region_index,
            model_id=self.model_id,
            scores={"fre": float(det.fre_scores[det.region_index]), "sgpa": float(det.sgpa_maps[det.region_index][r, c])},
        )


def _grid_index(det: Detection) -> tuple[int, int]:
    region = det.region
    assert region is not None and det.pixel is not None
    pts = grid_points(region).reshape(GRID_SIZE, GRID_SIZE, 2)
    hit = np.argwhere((pts[..., 0] == det.pixel[0]) & (pts[..., 1] == det.pixel[1]))[0]
    return int(hit[0]), int(hit[1])


__all__ = ["REGION_SIZE", "Detection", "TwoStepDetector"]
