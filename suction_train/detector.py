"""The two-step detector (paper III.C, "Test"): FRE-Net picks a region, SGPA-Net scores its 289
points, the kernel E picks the point.

Given one RGB-D frame and the bin's region of interest, ``TwoStepDetector.detect`` scores the 12
region candidates with FRE-Net in one call and tries them best first: the region's 17 x 17
points (``DetectorConfig.grid``) that the slope and floor rules allow go to SGPA-Net in one call
(``InferenceNet`` splits it into chunks on the CPU; a fully convolutional SGPA-Net scores a
region's points that lie on its stride in one pass instead); if any is good, the kernel E chooses one, and the pixel
becomes a 3-D point and a surface normal. A region without a good point hands over to the next
best region; when no region has one, the detection reports the bin as empty (nothing pickable
seen). It is also a collector policy (``__call__``), which is how the self-supervised loop uses it.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field, replace

import numpy as np

from suction_data.dataset.fre import cut_frame
from suction_data.dataset.normalize import region_input
from suction_data.dataset.point_rules import Pinhole
from suction_data.dataset.relabel import slope_degrees
from suction_data.episode.records import CameraIntrinsics, Frame, PickAction, Pose
from suction_data.errors import SuctionError
from suction_data.geometry import (
    EXCLUDE_RADIUS_PX,
    GRID_SIZE,
    REGION_SIZE,
    PixelBox,
    grid_points,
    region_candidates,
)
from suction_data.surface import pick_point, surface_normal, without_depth
from suction_train.checkpoint import load_run
from suction_train.dense_scoring import FrameScores, bin_box, frame_box, score_at
from suction_train.detector_config import DetectorConfig, RuntimeConfig
from suction_train.errors import TrainError
from suction_train.inference import InferenceNet
from suction_train.models import TwoStreamNet, dense_window
from suction_train.selection import (
    CENTRING,
    covered_edge,
    kernel,
    nearest_on_surface,
    select_point,
    selection_map,
    surface_extent,
)
from suction_train.train import runtime as runtime_for

#: Detector modes and the policy name each records in episodes: the paper's method, and the
#: baselines that use SGPA-Net without FRE-Net. ``one-random-region`` is the paper's Figure 13 c:
#: one region drawn at random per pick, SGPA-Net's point in it, whatever the region holds (a bin
#: with few objects left draws empty regions, where the paper saw it fail). ``random-region`` is
#: FRE-Net's ranking replaced by chance: regions in random order, each after one without a good
#: point, as the two-step detector goes down FRE-Net's order. ``full-coverage`` is Table II's
#: third column, SGPA-Net over the whole bin. Like the two-step without fallback, the one-region
#: baseline passes over regions that hold a pick that failed in the unchanged scene
#: (``_untried_first``), which the paper does not describe: the two commit alike.
MODES = {"two-step": "greedy", "one-random-region": "one-random-region", "random-region": "random-region",
         "full-coverage": "full-coverage"}  # fmt: skip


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
    #: Points ruled out by geometry before the network's say: too steep, or on the bin floor.
    blocked_maps: dict[int, np.ndarray] = field(default_factory=dict)
    points: dict[int, np.ndarray] = field(default_factory=dict)  # (u, v) of each map's points
    #: Seconds per stage; "sgpa" includes the geometric rules, which decide what SGPA-Net sees.
    timings: dict[str, float] = field(default_factory=dict)
    scores: dict[str, float] = field(default_factory=dict)  # the numbers that chose the pick

    @property
    def empty(self) -> bool:
        return self.pixel is None

    @property
    def region(self) -> PixelBox | None:
        return None if self.region_index is None else self.regions[self.region_index]


class TwoStepDetector:
    """FRE-Net + SGPA-Net + kernel E (``mode="two-step"``), or SGPA-Net on one random region
    (``"one-random-region"``), on random regions in turn (``"random-region"``) or over the whole
    bin (``"full-coverage"``): ``MODES``. Build with ``from_runs``."""

    accepts_exclude = True

    def __init__(
        self,
        fre: TwoStreamNet | None,
        sgpa: TwoStreamNet,
        config: DetectorConfig = DetectorConfig(),
        *,
        mode: str = "two-step",
        runtime: RuntimeConfig = RuntimeConfig(),
        model_id: str | None = None,
        cup_diameter_mm: float | None = None,
    ) -> None:
        """``cup_diameter_mm``: the cup that picks (an episode's, a calibration's), which the rules
        judge for; None: ``config.rules.cup_diameter_mm``."""
        if mode not in MODES:
            raise TrainError(f"unknown detector mode {mode!r}; known: {', '.join(MODES)}")
        if sgpa.spec.task != "sgpa" or (mode == "two-step" and (fre is None or fre.spec.task != "fre")):
            raise TrainError("the detector needs an FRE model and an SGPA model, in that order")
        self.config = config
        self.mode, self.policy_name = mode, MODES[mode]
        self.top_regions = config.top_regions
        #: ``one-random-region`` never falls back; ``full-coverage`` has no regions to fall back
        #: between, so the setting does not apply to it.
        self.region_fallback = mode == "full-coverage" or (config.region_fallback and mode != "one-random-region")
        self.max_covered_edge = config.max_covered_edge
        self.selection = config.selection
        self.best_guess = config.best_guess
        self.good_threshold = config.good_threshold
        self.kernel = kernel(config.kernel)
        self.on_probability = config.kernel_input == "probability"
        self.kernel_name = config.kernel
        rt = runtime_for(runtime.precision, runtime.device)
        self.fre = (
            InferenceNet(fre, rt, compile=runtime.compile, max_batch=runtime.max_batch) if fre is not None else None
        )
        self.sgpa = InferenceNet(sgpa, rt, compile=runtime.compile, max_batch=runtime.max_batch)
        self.fre_size = fre.spec.input_size if fre is not None else 0
        #: SGPA-Net sees the patches it was trained on (the dataset's ``patch_size``, in its run).
        self.patch_size = sgpa.spec.input_size
        self.depth_input = sgpa.spec.depth_input
        #: A fully convolutional SGPA-Net's step between points (None: a patch network).
        self.stride = sgpa.spec.stride
        self.window = dense_window(sgpa.spec)
        #: A context SGPA-Net scores a box of the frame once (``FrameScores``), kept for the frame.
        self.context = sgpa.spec.context is not None
        self._frame: FrameScores | None = None
        self.grid = config.grid
        self.model_id = model_id
        self.last: Detection | None = None
        rules = config.rules
        if cup_diameter_mm is not None and cup_diameter_mm != rules.cup_diameter_mm:
            try:
                rules = replace(rules, cup_diameter_mm=float(cup_diameter_mm))
            except SuctionError as exc:
                raise TrainError(f"detector: {exc}") from None
        self.rules = rules

    @classmethod
    def from_runs(
        cls,
        fre_run: str | os.PathLike[str] | None,
        sgpa_run: str | os.PathLike[str],
        config: DetectorConfig = DetectorConfig(),
        **kw: object,
    ) -> TwoStepDetector:
        """The detector of two run folders (``fre_run`` None for the modes without FRE-Net);
        ``kw``: ``mode``, ``runtime``, ``cup_diameter_mm``."""
        sgpa, sgpa_cfg = load_run(sgpa_run)
        model_id = f"sgpa:{sgpa_cfg['model_id']}"
        fre = None
        if fre_run is not None:
            fre, fre_cfg = load_run(fre_run)
            model_id = f"fre:{fre_cfg['model_id']}+{model_id}"
        return cls(fre, sgpa, config, model_id=model_id, **kw)  # type: ignore[arg-type]

    # -- stages -----------------------------------------------------------------------------------

    def score_regions(self, rgb: np.ndarray, depth_m: np.ndarray, regions: list[PixelBox]) -> np.ndarray:
        """FRE-Net on every region candidate, one call."""
        assert self.fre is not None
        crops = [cut_frame(rgb, depth_m, r, 0) for r in regions]
        x_rgb, x_depth = region_input(
            np.stack([c.rgb for c in crops]), np.stack([c.depth for c in crops]), self.fre_size
        )
        return self.fre(x_rgb, x_depth)

    def score_points(self, rgb: np.ndarray, depth_m: np.ndarray, points: np.ndarray) -> np.ndarray:
        """SGPA-Net's P(good) (N,) at points (N, 2) of (u, v): each point's patch (``patch_size``,
        32 px by default), one call; for a fully convolutional SGPA-Net, the points that lie on one
        lattice of its stride from one pass over the window that holds them (``dense_scoring``),
        which gives each point what its patch would; for a context SGPA-Net, a box of the frame
        around them (``FrameScores``), once per frame."""
        if self.context:
            assert self.stride is not None
            if self._frame is None or not self._frame.covers(rgb, depth_m, points):
                self._frame = FrameScores.of(self.sgpa, rgb, depth_m, frame_box(points), depth_input=self.depth_input,
                                             window=self.window, stride=self.stride)  # fmt: skip
            return self._frame.at(points)
        m = self.patch_size // 2
        padded_rgb = np.pad(rgb, ((m, m), (m, m), (0, 0)))
        padded_depth = np.pad(depth_m, ((m, m), (m, m)), constant_values=np.nan)
        return score_at(self.sgpa, padded_rgb, padded_depth, points + m, patch=self.patch_size,
                        stride=self.stride, depth_input=self.depth_input, window=self.window)  # fmt: skip

    def frame(self, rgb: np.ndarray, depth_m: np.ndarray, roi: PixelBox) -> None:
        """Score a frame's bin in one go where the SGPA-Net scores frames (a context network), so
        that every region's points, whichever the rules allow, read one box: the one it trained on
        (``dense_scoring.bin_box``). Nothing for other networks."""
        if self.context:
            assert self.stride is not None
            self._frame = FrameScores.of(self.sgpa, rgb, depth_m, bin_box(roi), depth_input=self.depth_input,
                                         window=self.window, stride=self.stride)  # fmt: skip

    def score_allowed(
        self, rgb: np.ndarray, depth_m: np.ndarray, points: np.ndarray, blocked: np.ndarray
    ) -> np.ndarray:
        """(N,) float32 P(good) at the points geometry allows, 0 where ``blocked``: a ruled-out
        point is never chosen whatever SGPA-Net says, so it is not shown to the network (in a
        cluttered bin the slope and floor rules rule out about three points in four)."""
        prob = np.zeros(len(points), np.float32)
        if not blocked.all():
            prob[~blocked] = self.score_points(rgb, depth_m, points[~blocked])
        return prob

    def steep(
        self, depth_m: np.ndarray, k: CameraIntrinsics, points: np.ndarray, slope: np.ndarray | None = None
    ) -> np.ndarray:
        """(N,) True where the relabelling's slope measure under the cup rules the point out."""
        return self.rules.steep(depth_m, _pinhole(k), points, slope)

    def on_floor(
        self, depth_m: np.ndarray, k: CameraIntrinsics, extrinsics: Pose | None, points: np.ndarray
    ) -> np.ndarray:
        """(N,) True where the point is bare floor (all False without a camera pose)."""
        return self.rules.on_floor(depth_m, _pinhole(k), _matrix(extrinsics), points)

    def blocked(
        self,
        depth_m: np.ndarray,
        k: CameraIntrinsics,
        extrinsics: Pose | None,
        points: np.ndarray,
        slope: np.ndarray | None = None,
    ) -> np.ndarray:
        """(N,) True where geometry rules a point out before the network's say, or where the depth
        has no reading to place a pick at."""
        return without_depth(depth_m, points) | self.rules.blocked(
            depth_m, _pinhole(k), _matrix(extrinsics), points, slope
        )

    def select(
        self, prob: np.ndarray, points: np.ndarray, blocked: np.ndarray, depth_m: np.ndarray
    ) -> tuple[int, int] | None:
        """The pixel the detector's selection (``config.selection``, the kernel E, covered
        surfaces) takes from a probability map (rows, cols) over ``points``, as over the whole
        bin; None when no point is good."""
        _, choice, _ = self._choose(prob, points, (), blocked, depth_m)
        if choice is None:
            return None
        u, v = points[choice[0] * prob.shape[1] + choice[1]]
        return int(u), int(v)

    def _choose(
        self,
        prob: np.ndarray,
        points: np.ndarray,
        exclude: tuple[tuple[int, int], ...],
        blocked: np.ndarray | None = None,
        depth_m: np.ndarray | None = None,
    ):  # type: ignore[no-untyped-def]
        """(good map, chosen (row, col) or None, the chosen surface's ``covered_edge`` share or
        None) for a probability map over ``points``. A choice on a covered surface
        (``max_covered_edge``) takes that surface's points out of the good map, and the choice is
        made again without them."""
        good = self._good_map(prob, points, exclude, blocked)
        flat, cols = good.reshape(-1), good.shape[1]
        centring = self.selection in CENTRING
        while True:
            choice = select_point(good, prob, self.kernel, self.on_probability)
            if choice is None or depth_m is None or not (centring or self.max_covered_edge is not None):
                return good, choice, None
            found = surface_extent(depth_m, tuple(points[choice[0] * cols + choice[1]]))
            share = None
            if found is not None and self.max_covered_edge is not None:
                share = covered_edge(depth_m, found[0])
                if share > self.max_covered_edge:
                    flat[found[0][points[:, 1], points[:, 0]]] = 0
                    flat[choice[0] * cols + choice[1]] = 0
                    continue
            if found is not None and centring:
                idx = np.flatnonzero(flat)
                j = nearest_on_surface(*found, points[idx])
                if j is not None:
                    choice = divmod(int(idx[j]), cols)
            return good, choice, share

    def _good_map(
        self,
        prob: np.ndarray,
        points: np.ndarray,
        exclude: tuple[tuple[int, int], ...],
        blocked: np.ndarray | None,
    ) -> np.ndarray:
        """1 where a point is good and may be taken (not ruled out, not excluded), else 0."""
        good = (prob > self.good_threshold).astype(np.uint8)
        flat = good.reshape(-1)
        if blocked is not None:
            flat[blocked] = 0
        flat[_excluded(points, exclude)] = 0
        return good

    def _area_score(
        self, points: np.ndarray, blocked: np.ndarray, prob: np.ndarray, exclude: tuple[tuple[int, int], ...]
    ) -> tuple[float, float]:
        """What ``select_point`` ranks a region's choice by: the kernel E's best score (rounded, so
        that float noise does not break its ties) and the SGPA probability at that choice, counting
        only points ``_choose`` may take; (-1, -1) without one. The kernel saturates on any good
        area as large as itself, so between such regions the probability decides, as it does over
        the whole bin."""
        good = self._good_map(prob, points, exclude, blocked)
        choice = select_point(good, prob, self.kernel, self.on_probability)
        if choice is None:
            return -1.0, -1.0
        weights = prob if self.on_probability else None
        return round(float(selection_map(good, self.kernel, weights)[choice]), 6), float(prob[choice])

    # -- the detector -----------------------------------------------------------------------------

    def detect(
        self,
        rgb: np.ndarray,
        depth_m: np.ndarray,
        k: CameraIntrinsics,
        roi: PixelBox,
        exclude: tuple[tuple[int, int], ...] = (),
        rng: np.random.Generator | None = None,
        extrinsics: Pose | None = None,
    ) -> Detection:
        """Detect a pick in one frame. ``depth_m``: float metres, NaN where unknown. Points within
        ``EXCLUDE_RADIUS_PX`` of an ``exclude`` pixel (picks that failed in this same scene) are
        not chosen; ``rng`` orders the regions of the random-region baseline; ``extrinsics`` (the
        camera's pose in the bin frame) lets the detector rule out the bare floor."""
        t0 = time.perf_counter()
        regions = region_candidates(roi)
        if self.mode == "full-coverage":
            return self._full_coverage(rgb, depth_m, k, roi, regions, exclude, extrinsics, t0)
        if self.mode == "two-step":
            fre_scores = self.score_regions(rgb, depth_m, regions)
            order = np.argsort(-fre_scores, kind="stable")
            if rng is not None and len(np.unique(fre_scores)) < len(fre_scores):
                # Tied regions (an FRE-Net saturated at 1) are tried in random order, not always
                # from the bin's top-left corner.
                order = np.lexsort((rng.permutation(len(regions)), -fre_scores))
        else:
            fre_scores = np.full(len(regions), np.nan, np.float32)
            order = (rng if rng is not None else np.random.default_rng()).permutation(len(regions))
        det = Detection(
            None,
            None,
            None,
            None,
            regions,
            fre_scores,
            timings={"fre": time.perf_counter() - t0 if self.mode == "two-step" else 0.0},
        )
        ts = time.perf_counter()
        self.frame(rgb, depth_m, roi)
        sgpa_time, select_time = time.perf_counter() - ts, 0.0
        slope = None if self.rules.max_slope_deg is None else slope_degrees(depth_m, (k.fx + k.fy) / 2)
        scored: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

        def scored_region(index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            if index not in scored:
                points = grid_points(regions[index], self.grid)
                blocked = self.blocked(depth_m, k, extrinsics, points, slope)
                prob = self.score_allowed(rgb, depth_m, points, blocked).reshape(self.grid, self.grid)
                scored[index] = points, blocked, prob
            return scored[index]

        if self.mode == "two-step" and self.top_regions > 1:
            ts = time.perf_counter()
            head = [int(i) for i in order[: self.top_regions]]
            best = [self._area_score(*scored_region(i), exclude) for i in head]
            # The region select_point would choose from over all K maps at once first; full ties
            # (and regions without a good point) keep FRE-Net's order.
            head = [head[j] for j in sorted(range(len(head)), key=lambda j: (-best[j][0], -best[j][1]))]
            order = np.array(head + [int(i) for i in order[self.top_regions :]])
            sgpa_time += time.perf_counter() - ts
        if not self.region_fallback:
            order = _untried_first(order, regions, exclude)[:1]
        for index in order:
            ts = time.perf_counter()
            points, blocked, prob = scored_region(int(index))
            tm = time.perf_counter()
            good, choice, covered = self._choose(prob, points, exclude, blocked, depth_m)
            det.sgpa_maps[int(index)], det.good_maps[int(index)] = prob, good
            det.blocked_maps[int(index)] = blocked.reshape(prob.shape)
            det.points[int(index)] = points
            sgpa_time, select_time = sgpa_time + (tm - ts), select_time + (time.perf_counter() - tm)
            if choice is None:
                continue  # no good point here: fall back to the next best region
            u, v = (int(x) for x in points[choice[0] * self.grid + choice[1]])
            score, scores = float(prob[choice]), {}
            if self.selection == "surface-centre":
                ts = time.perf_counter()
                moved = self._past_edge(
                    rgb, depth_m, k, extrinsics, slope, roi, regions[index], (u, v), exclude
                )
                sgpa_time += time.perf_counter() - ts
                if moved is not None and pick_point(depth_m, k, *moved[0]) is not None:
                    (u, v), score, scores = moved[0], moved[1], {"past_edge": 1.0}
            point = pick_point(depth_m, k, u, v)
            if point is None:
                continue
            det.pixel, det.point, det.region_index = (u, v), point, int(index)
            det.normal = surface_normal(depth_m, k, u, v)
            det.scores = {"sgpa": score, **scores}
            if covered is not None:
                det.scores["covered_edge"] = covered
            if self.mode == "two-step":
                det.scores["fre"] = float(fre_scores[index])
            break
        det.timings.update(sgpa=sgpa_time, select=select_time, total=time.perf_counter() - t0)
        return det

    def _past_edge(  # type: ignore[no-untyped-def]
        self, rgb, depth_m, k, extrinsics, slope, roi: PixelBox, region: PixelBox, uv, exclude
    ) -> tuple[tuple[int, int], float] | None:
        """A good point of the chosen point's smooth surface outside ``region``, nearer the
        surface's centroid than ``uv``, and the nearest such, with its P(good); None when there is
        none. The candidates are the full-coverage grid's points on that surface (the region's own
        points were weighed already), under the same rules and exclusions; SGPA-Net scores only
        those nearer the centre than ``uv`` (on a large face, up to a few hundred).

        Why: a region is 100 px and a large face is not. Kept inside the region, the surface's
        centre became the region's edge nearest it: in one demo run's seen final (``demo-v8``),
        10 of the two-step detector's 21 failures were torque, at picks a median 34 px from their
        surface's centroid with 74 % of that surface outside the region, where held picks were
        3 px from it (docs/benchmarks.md)."""
        found = surface_extent(depth_m, uv)
        if found is None:
            return None
        surface, (cu, cv) = found
        pts, _ = full_coverage_points(roi, self.grid)
        dist = np.hypot(pts[:, 0] - cu, pts[:, 1] - cv)
        u, v = pts[:, 0], pts[:, 1]
        inside = (u >= region.u0) & (u < region.u1) & (v >= region.v0) & (v < region.v1)
        keep = surface[v, u] & ~inside & (dist < np.hypot(uv[0] - cu, uv[1] - cv))
        if not keep.any():
            return None
        cand, dist = pts[keep], dist[keep]
        blocked = self.blocked(depth_m, k, extrinsics, cand, slope) | _excluded(cand, exclude)
        prob = self.score_allowed(rgb, depth_m, cand, blocked)
        ok = np.flatnonzero((prob > self.good_threshold) & ~blocked)
        if not len(ok):
            return None
        j = int(ok[np.argmin(dist[ok])])
        return (int(cand[j, 0]), int(cand[j, 1])), float(prob[j])

    def _full_coverage(self, rgb, depth_m, k, roi, regions, exclude, extrinsics, t0) -> Detection:  # type: ignore[no-untyped-def]
        """SGPA-Net over the whole bin at the two-step grid's spacing, one call; the kernel E
        then chooses over the whole map (the paper's Table II, third column)."""
        points, shape = full_coverage_points(roi, self.grid)
        blocked = self.blocked(depth_m, k, extrinsics, points, None)
        self.frame(rgb, depth_m, roi)
        prob = self.score_allowed(rgb, depth_m, points, blocked).reshape(shape)
        t1 = time.perf_counter()
        good, choice, covered = self._choose(prob, points, exclude, blocked, depth_m)
        det = Detection(None, None, None, None, regions, np.full(len(regions), np.nan, np.float32))
        det.sgpa_maps[-1], det.good_maps[-1], det.points[-1] = prob, good, points
        det.blocked_maps[-1] = blocked.reshape(prob.shape)
        if choice is not None:
            u, v = (int(x) for x in points[choice[0] * shape[1] + choice[1]])
            point = pick_point(depth_m, k, u, v)
            if point is not None:
                det.pixel, det.point, det.normal = (u, v), point, surface_normal(depth_m, k, u, v)
                det.scores = {"sgpa": float(prob[choice])}
                if covered is not None:
                    det.scores["covered_edge"] = covered
        t2 = time.perf_counter()
        det.timings = {"fre": 0.0, "sgpa": t1 - t0, "select": t2 - t1, "total": t2 - t0}
        return det

    def _best_guess(self, det: Detection, depth_m: np.ndarray, k: CameraIntrinsics, exclude) -> bool:  # type: ignore[no-untyped-def]
        """When no point is good, take the most probable point seen (marked ``best_guess``):
        a robot facing a full bin must still pick; never a point ruled out by geometry. Returns
        whether one was found."""
        best: tuple[float, int, int] | None = None
        for index, prob in det.sgpa_maps.items():
            flat = prob.reshape(-1).copy()
            blocked = det.blocked_maps.get(index)
            if blocked is not None:
                flat[blocked.reshape(-1)] = -1
            flat[_excluded(det.points[index], exclude)] = -1
            i = int(np.argmax(flat))
            if flat[i] >= 0 and (best is None or flat[i] > best[0]):
                best = (float(flat[i]), index, i)
        if best is None:
            return not self.region_fallback and self._blind_pick(det, depth_m, k, exclude)
        p, index, i = best
        u, v = (int(x) for x in det.points[index][i])
        point = pick_point(depth_m, k, u, v)
        if point is None:
            return False
        det.pixel, det.point, det.normal = (u, v), point, surface_normal(depth_m, k, u, v)
        det.region_index = index if index >= 0 else None
        det.scores = {"sgpa": p, "best_guess": 1.0}
        if index >= 0 and np.isfinite(det.fre_scores[index]):
            det.scores["fre"] = float(det.fre_scores[index])
        return True

    def _blind_pick(self, det: Detection, depth_m: np.ndarray, k: CameraIntrinsics, exclude) -> bool:  # type: ignore[no-untyped-def]
        """The pick of a detector without fallback (the one-random-region baseline, or
        ``region_fallback=False``) in a region where geometry rules out every point (bare floor, a
        wall): the point nearest the region's centre that has depth, marked ``blind``, away from
        spots that failed in this unchanged scene. It has committed to its region, as the paper's
        detector and baseline do; moving on to another is the fallback it does without. Returns
        whether one was found."""
        (index,) = det.sgpa_maps
        region, points = det.regions[index], det.points[index]
        centre = ((region.u0 + region.u1) / 2, (region.v0 + region.v1) / 2)
        nearest = np.argsort(np.hypot(points[:, 0] - centre[0], points[:, 1] - centre[1]), kind="stable")
        for i in nearest[~_excluded(points[nearest], exclude)]:
            u, v = (int(x) for x in points[i])
            point = pick_point(depth_m, k, u, v)
            if point is not None:
                det.pixel, det.point, det.normal = (u, v), point, surface_normal(depth_m, k, u, v)
                det.region_index = index
                det.scores = {
                    "sgpa": float(det.sgpa_maps[index].reshape(-1)[i]),
                    "best_guess": 1.0,
                    "blind": 1.0,
                }
                return True
        return False

    def __call__(
        self, frame: Frame, roi: PixelBox, rng: np.random.Generator, exclude: tuple[tuple[int, int], ...] = ()
    ) -> PickAction | None:
        """The collector's policy interface: the detected pick, or None when the bin looks empty."""
        depth = frame.depth.metres()
        det = self.detect(frame.rgb, depth, frame.intrinsics, roi, exclude, rng, frame.extrinsics)
        self.last = det
        if det.empty and not (self.best_guess and self._best_guess(det, depth, frame.intrinsics, exclude)):
            return None
        assert det.pixel is not None and det.point is not None and det.normal is not None
        return PickAction(
            pixel=det.pixel,
            point=det.point,
            normal=det.normal,
            policy=self.policy_name,
            region_index=det.region_index,
            model_id=self.model_id,
            scores=det.scores,
        )


def _untried_first(
    order: np.ndarray, regions: list[PixelBox], exclude: tuple[tuple[int, int], ...]
) -> np.ndarray:
    """``order`` with the regions that hold an ``exclude`` pixel (a pick that failed in this scene)
    moved behind the others, each part in its own order.

    For a detector that commits to one region: in a scene that did not move it sees the same frame
    again, so without this it names the same region again, where its best point has just failed;
    a region without a good point then gets one best guess after another until the bin is
    rearranged (89 best guesses in 150 picks, 5 held, with one run's networks; docs/benchmarks.md).
    It is ``AvoidRepeats``'s rule for spots, at the scale of the region the detector commits to.
    Regions overlap, so a failed pick marks up to four and a few failures most of them; from then on
    the order stands (a count of the pixels instead sent more picks to bare floor; docs/benchmarks.md).
    """
    if not exclude:
        return order
    tried = [any(r.contains(u, v) for u, v in exclude) for r in regions]
    return np.array([int(i) for i in order if not tried[i]] + [int(i) for i in order if tried[i]])


def _excluded(points: np.ndarray, exclude: tuple[tuple[int, int], ...]) -> np.ndarray:
    """(N,) True for points within ``EXCLUDE_RADIUS_PX`` of an excluded pixel."""
    out = np.zeros(len(points), bool)
    for u, v in exclude:
        out |= np.hypot(points[:, 0] - u, points[:, 1] - v) <= EXCLUDE_RADIUS_PX
    return out


def _pinhole(k: CameraIntrinsics) -> Pinhole:
    return Pinhole(k.fx, k.fy, k.cx, k.cy)


def _matrix(pose: Pose | None) -> np.ndarray | None:
    return None if pose is None else pose.matrix


def full_coverage_points(roi: PixelBox, grid: int = GRID_SIZE) -> tuple[np.ndarray, tuple[int, int]]:
    """Every point of the bin at the two-step grid's spacing (region size / ``grid``), row-major,
    and the (rows, cols) of that grid."""
    step = REGION_SIZE / grid
    us = np.floor(np.arange(roi.u0 + step / 2, roi.u1, step)).astype(int)
    vs = np.floor(np.arange(roi.v0 + step / 2, roi.v1, step)).astype(int)
    vv, uu = np.meshgrid(vs, us, indexing="ij")
    return np.stack([uu.ravel(), vv.ravel()], axis=1), (len(vs), len(us))


class RulesOnlyDetector(TwoStepDetector):
    """The geometric rules alone: SGPA-Net's score replaced by a constant, so that every point
    the rules allow is equally good and the selection (kernel, surface centre) chooses among
    them. The sealed benchmark's ``rules-only`` row: what the hand-written rules do without the
    networks."""

    #: What a test of it records beside the detector's settings (its episodes are not SGPA-Net's).
    identity_note = "constant-score"

    def score_points(self, rgb: np.ndarray, depth_m: np.ndarray, points: np.ndarray) -> np.ndarray:
        del rgb, depth_m
        return np.ones(len(points), np.float32)


__all__ = ["EXCLUDE_RADIUS_PX", "MODES", "Detection", "RulesOnlyDetector", "TwoStepDetector", "full_coverage_points"]
