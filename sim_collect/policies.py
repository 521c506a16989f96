"""Exploration policies: given the frame and the bin's region, choose where the cup goes down.

A policy is any callable ``(frame, roi, rng) -> PickAction | None`` (None: the bin looks
empty). The learned two-step detector plugs in the same way, from ``suction_train``, without
``sim_collect`` importing torch. The collector trusts the returned pixel and recomputes the 3-D
point from the depth and the calibration.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from suction_data.dataset.relabel import slope_degrees
from suction_data.episode.records import Frame, PickAction
from suction_data.errors import ConfigError
from suction_data.geometry import EXCLUDE_RADIUS_PX, PixelBox
from suction_data.surface import smooth_surface, surface_normal


@runtime_checkable
class Policy(Protocol):
    """Chooses a pick in a frame; ``None`` means the bin looks empty.

    A policy whose choices depend on how far the collection has come (``suction_loop``'s greedy
    schedule) may also define ``start_episode(first_pick)``: the collector calls it before each
    episode it plays with the picks planned before that episode, which no worker's history
    changes, so an episode is the same whichever worker plays it and after a resume.
    """

    def __call__(self, frame: Frame, roi: PixelBox, rng: np.random.Generator) -> PickAction | None: ...


def world_points(frame: Frame) -> np.ndarray:
    """``(H, W, 3)`` world coordinates of every depth pixel (NaN where depth is missing)."""
    k = frame.intrinsics
    z = frame.depth.metres()
    vv, uu = np.mgrid[0 : k.height, 0 : k.width].astype(np.float32)
    pc = np.stack([(uu - k.cx) * z / k.fx, (vv - k.cy) * z / k.fy, z], axis=-1)
    m = frame.extrinsics.matrix.astype(np.float32)
    return pc @ m[:3, :3].T + m[:3, 3]


class RandomPolicy:
    """Uniform among the bin's object pixels, found from depth alone.

    An object pixel lies inside the region, has a depth reading, stands at least
    ``min_height_m`` above the floor, and is not on a near-vertical surface (the bin's inner
    walls, seen from above, would otherwise pass as objects). The floor height is ``floor_z``
    (world frame) when the cell is calibrated, else the lowest reading in the region.
    """

    name = "random"

    def __init__(self, *, floor_z: float | None = 0.0, min_height_m: float = 0.01,
                 max_slope_deg: float = 75.0, anywhere: float = 0.0) -> None:  # fmt: skip
        if not 0 <= anywhere <= 1:
            raise ConfigError(f"random policy: anywhere must be in [0, 1], got {anywhere}")
        #: Share of picks drawn from every pixel of the region with a depth reading (floor and
        #: walls too), so that a network learning from these picks sees what failing there means.
        self.anywhere = anywhere
        if min_height_m < 0 or not 0 < max_slope_deg <= 90:
            raise ConfigError(f"random policy: min_height_m >= 0 and 0 < max_slope_deg <= 90, got "
                              f"{min_height_m}, {max_slope_deg}")  # fmt: skip
        self.floor_z = floor_z
        self.min_height_m = min_height_m
        self.max_slope = float(np.tan(np.radians(max_slope_deg)))

    def candidates(self, frame: Frame, roi: PixelBox) -> np.ndarray:
        """``(N, 2)`` (u, v) of the object pixels, row-major."""
        xyz = world_points(frame)[roi.v0 : roi.v1, roi.u0 : roi.u1]
        height = xyz[..., 2]
        valid = np.isfinite(height)
        if not valid.any():
            return np.zeros((0, 2), dtype=np.int64)
        floor = self.floor_z if self.floor_z is not None else float(np.nanmin(height))
        with np.errstate(invalid="ignore"):
            mask = valid & (height > floor + self.min_height_m)
            # Slope of the surface: how fast height changes per metre of horizontal travel.
            gz_v, gz_u = np.gradient(height)
            gx = np.gradient(xyz[..., 0], axis=1)
            gy = np.gradient(xyz[..., 1], axis=0)
            slope = np.hypot(gz_u / np.where(gx == 0, np.nan, gx), gz_v / np.where(gy == 0, np.nan, gy))
            # NaN slope: no horizontal extent at all, i.e. a vertical face.
            mask &= slope <= self.max_slope
        # One pixel off every boundary: what survives is an object's surface, not a silhouette
        # edge or the corner where two bin walls meet.
        mask = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        vs, us = np.nonzero(mask)
        return np.stack([us + roi.u0, vs + roi.v0], axis=1)

    def __call__(self, frame: Frame, roi: PixelBox, rng: np.random.Generator) -> PickAction | None:
        cand = self.candidates(frame, roi)
        if len(cand) == 0:
            return None
        if self.anywhere and rng.random() < self.anywhere:
            known = np.isfinite(frame.depth.metres()[roi.v0 : roi.v1, roi.u0 : roi.u1])
            vs, us = np.nonzero(known)
            cand = np.stack([us + roi.u0, vs + roi.v0], axis=1)
        u, v = (int(x) for x in cand[int(rng.integers(len(cand)))])
        z = float(frame.depth.metres()[v, u])
        return PickAction(pixel=(u, v), point=frame.intrinsics.deproject(u, v, z),
                          normal=surface_normal(frame.depth.metres(), frame.intrinsics, u, v), policy=self.name)  # fmt: skip


class FlattestPolicy(RandomPolicy):
    """A geometric heuristic without learning (the kind of rule APC teams and Dex-Net's baselines
    used): among the object pixels, the one whose surroundings are flattest (smallest mean slope
    within the cup's footprint, from depth) and, among near-equals, highest in the pile.

    ``footprint_px`` is the side of the window the slope is averaged over; ``height_weight`` trades
    degrees of slope against centimetres of height.
    """

    name = "heuristic"

    def __init__(self, *, footprint_px: int = 11, height_weight_deg_per_cm: float = 1.0, **kw: float) -> None:
        super().__init__(**kw)  # type: ignore[arg-type]
        if footprint_px < 3:
            raise ConfigError(f"heuristic policy: footprint_px must be at least 3, got {footprint_px}")
        self.footprint_px = footprint_px
        self.height_weight = height_weight_deg_per_cm

    accepts_exclude = True

    def __call__(
        self, frame: Frame, roi: PixelBox, rng: np.random.Generator, exclude: tuple[tuple[int, int], ...] = ()
    ) -> PickAction | None:
        cand = self.candidates(frame, roi)
        if exclude and len(cand):
            near = np.zeros(len(cand), bool)
            for u, v in exclude:
                near |= np.hypot(cand[:, 0] - u, cand[:, 1] - v) <= EXCLUDE_RADIUS_PX
            cand = cand[~near]
        if len(cand) == 0:
            return None
        depth = frame.depth.metres()
        k = frame.intrinsics
        slope = slope_degrees(depth, (k.fx + k.fy) / 2)
        known = np.isfinite(slope)
        size = (self.footprint_px, self.footprint_px)
        # Mean slope over the footprint; unknown slopes (edges, holes) count as vertical.
        mean_slope = cv2.blur(np.where(known, slope, 90.0).astype(np.float32), size)
        height_cm = (np.nanmax(depth[roi.v0 : roi.v1, roi.u0 : roi.u1]) - depth) * 100
        score = -mean_slope + self.height_weight * np.nan_to_num(height_cm, nan=-100.0)
        values = score[cand[:, 1], cand[:, 0]]
        best = np.flatnonzero(values >= values.max() - 1e-6)
        u, v = (int(x) for x in cand[int(best[rng.integers(len(best))])])
        z = float(depth[v, u])
        return PickAction(pixel=(u, v), point=k.deproject(u, v, z), normal=surface_normal(depth, k, u, v),
                          policy=self.name, scores={"heuristic": float(score[v, u])})  # fmt: skip


class AvoidRepeats:
    """Keeps a deterministic policy from trying a spot again while the surface there is unchanged,
    and from trying a surface again once it has failed twice.

    A failed seal leaves the objects where they were, so a deterministic policy would choose the
    same pixel again, and it would even after a pick elsewhere changed another part of the bin
    (a memory that forgets on any change lets a policy fail on the same face a dozen times in 50
    picks, measured on the loop's round tests). This wrapper remembers each pick with the depth
    image around it (``window`` px square) and passes the policy, as ``exclude``, the picks whose
    surroundings are still where they were (median depth change under ``tolerance_m``); a spot
    whose surface changed (the object was taken, or something fell on it) is forgotten. Depth,
    not colour: when a pick elsewhere lets the pile settle by a pixel, or moves a shadow, the
    colour around a failed spot changes while the face there stays as it was.

    A spot 12 px from a failure is still the same face, and a network that likes a large tilted
    face or a curved one likes all of it: after 1,000 training picks, 37 of the two-step
    detector's 64 failures in 150 test picks were a third or later failure on one object. So once
    ``surface_failures`` remembered picks lie on one smooth surface (pixels joined by depth
    steps under ``surface_step_m``, found by flood fill in the current depth image), the whole
    surface is excluded, as points on a grid of ``surface_grid_px`` over it (None: off). A robot
    needs nothing but the images for this; policies without ``accepts_exclude`` are called as
    they are.
    """

    def __init__(
        self,
        policy: Policy,
        *,
        tolerance_m: float = 0.005,
        window: int = 25,
        memory: int = 64,
        surface_failures: int | None = 2,
        surface_step_m: float = 0.004,
        surface_grid_px: int = 8,
    ) -> None:
        if tolerance_m <= 0 or window < 1 or memory < 1:
            raise ConfigError(f"avoid repeats: tolerance_m > 0, window >= 1, memory >= 1, got "
                              f"{tolerance_m}, {window}, {memory}")  # fmt: skip
        if (
            (surface_failures is not None and surface_failures < 1)
            or surface_step_m <= 0
            or surface_grid_px < 1
        ):
            raise ConfigError(f"avoid repeats: surface_failures >= 1, surface_step_m > 0, surface_grid_px >= 1, "
                              f"got {surface_failures}, {surface_step_m}, {surface_grid_px}")  # fmt: skip
        self.policy = policy
        self.name = getattr(policy, "name", getattr(policy, "policy_name", "policy"))
        self.tolerance_m, self.window, self.memory = tolerance_m, window, memory
        self.surface_failures, self.surface_step_m, self.surface_grid_px = (
            surface_failures, surface_step_m, surface_grid_px)  # fmt: skip
        self._tried: list[tuple[tuple[int, int], np.ndarray]] = []

    def _around(self, depth_m: np.ndarray, pixel: tuple[int, int]) -> np.ndarray:
        u, v = pixel
        r = self.window // 2
        return depth_m[max(v - r, 0) : v + r + 1, max(u - r, 0) : u + r + 1].copy()

    def unchanged(self, depth_m: np.ndarray) -> list[tuple[int, int]]:
        """The remembered picks whose surroundings are where they were; forgets the others."""
        kept = []
        for pixel, before in self._tried:
            now = self._around(depth_m, pixel)
            if now.shape != before.shape:
                continue
            # A reading that appeared or vanished counts as a change of a metre.
            change = np.where(np.isfinite(now) & np.isfinite(before), np.abs(now - before), 1.0)
            change[~np.isfinite(now) & ~np.isfinite(before)] = 0.0
            if float(np.median(change)) < self.tolerance_m:
                kept.append((pixel, before))
        self._tried = kept
        return [pixel for pixel, _ in kept]

    def failed_surfaces(self, depth_m: np.ndarray, failed: list[tuple[int, int]]) -> list[tuple[int, int]]:
        """Grid points over every smooth surface that holds ``surface_failures`` of ``failed``."""
        if self.surface_failures is None or len(failed) < self.surface_failures:
            return []
        h, w = depth_m.shape
        labels = np.zeros((h, w), np.int32)
        counts: dict[int, int] = {}
        for u, v in failed:
            if not (0 <= u < w and 0 <= v < h) or not np.isfinite(depth_m[v, u]):
                continue
            if labels[v, u] == 0:
                surface = smooth_surface(depth_m, u, v, self.surface_step_m)
                assert surface is not None
                labels[surface] = len(counts) + 1
                counts[len(counts) + 1] = 0
            counts[int(labels[v, u])] += 1
        points: list[tuple[int, int]] = []
        g = self.surface_grid_px
        for label, n in counts.items():
            if n >= self.surface_failures:
                vs, us = np.nonzero(labels[g // 2 :: g, g // 2 :: g] == label)
                points += [(int(u) * g + g // 2, int(v) * g + g // 2) for u, v in zip(us, vs, strict=True)]
        return points

    def __call__(self, frame: Frame, roi: PixelBox, rng: np.random.Generator) -> PickAction | None:
        depth = frame.depth.metres()
        failed = self.unchanged(depth)
        exclude = tuple(failed)
        if getattr(self.policy, "accepts_exclude", False):
            exclude += tuple(self.failed_surfaces(depth, failed))
            action = self.policy(frame, roi, rng, exclude=exclude)  # type: ignore[call-arg]
        else:
            action = self.policy(frame, roi, rng)
        if action is not None:
            remembered = (action.pixel, self._around(depth, action.pixel))
            self._tried = [*self._tried, remembered][-self.memory :]
        return action


def _probe_oracle() -> Policy:
    from sim_collect.probe import ProbeOracle  # it builds on this module's RandomPolicy

    return ProbeOracle()


POLICIES: dict[str, Callable[[], Policy]] = {
    "random": RandomPolicy,
    "heuristic": lambda: AvoidRepeats(FlattestPolicy()),
    "probe-oracle": _probe_oracle,
}


def make_policy(name: str) -> Policy:
    """A registered policy by name (``random``)."""
    try:
        return POLICIES[name]()
    except KeyError:
        raise ConfigError(f"unknown policy {name!r}; known: {', '.join(POLICIES)}") from None
