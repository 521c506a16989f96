"""Geometric rules that rule a candidate suction point out before any network has its say.

Five rules, shared by the detector (which never chooses a ruled-out point) and the FRE labeller
(which does not count one as good or as a region's best, so that a region's label is made only of
points the detector could take there):

- **steep**: the dataset's gradient relabelling measure (the 95th percentile of the surface slope
  within the cup's footprint) exceeds the relabelling threshold. Such a point is a negative by the
  training target's own definition.
- **floor**: the point lies less than a margin above the bin floor. Depth relative to the patch,
  which is what SGPA-Net sees, cannot tell a bare floor from a flat top; the camera's pose can.
- **curved**: the cup's lip would not lie flat. A quadric fitted to the depth over the cup's
  footprint (hundreds of pixels, so the sensor's noise averages out) is sampled on the lip's circle,
  and the circle's largest distance from its best plane is the lip's predicted gap. A curved face
  (a banana, a can's side) fails the seal on planarity, and SGPA-Net's 32 px patch, relative depth
  and a few hundred labelled picks do not resolve the 1-2 mm this takes (docs/benchmarks.md).
  A second measure reads the depth on the lip's circle itself, less the depth's noise: it sees
  grooves a few pixels wide that the quadric smooths away (a Rubik's cube's).
- **walls**: the point lies within the cup's radius of the bin's inner walls, or outside them,
  where the bin's box is known (``bin_walls_m``, off by default). Seen from above, the inner wall
  faces lie inside the bin's region of interest, and no network was shown them as a pick.
- **obstructed**: something seen within the cup's reach (the lip's radius and a margin) stands
  higher than a limit above the point, measured in 3-D along the cup's approach. The cup comes
  down on that neighbour first and its lip lands on two objects.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from suction_data.dataset.relabel import disc_mask, slope_degrees
from suction_data.episode.records import SuctionCup
from suction_data.errors import ConfigError
from suction_data.geometry import PATCH_SIZE

#: How many pixels within reach must stand above the limit for the clearance rule to rule a point
#: out: at 1 m a pixel is 1.6 mm across, so 3 are a few square millimetres of an obstacle, more
#: than the sensor's noise makes of a flat face and less than a neighbour's edge shows.
OBSTACLE_PIXELS = 3

#: Where ``ring_gap_m`` reads the lip's circle: 48 points, under a pixel apart at 1 m (the 20 mm
#: lip's circle is some 39 px round there), so that no groove two pixels wide falls between two. (A
#: groove one pixel wide is a third of each 3 x 3 median and does not show.)
RING_SAMPLES = 48
#: How many of the footprint's noise deviations ``ring_gap_m`` takes off its measure. The largest
#: of 48 medians of 9 noisy pixels lies about 1.3 pixel deviations off a flat face; one deviation
#: with the rule's 1.5 mm keeps a D435's noise (2-3 mm at 1 m) from ruling out flat faces (under 1 %
#: of a flat face's points, 99 % with none). On a clean camera's 1 mm steps the estimate is near 0.
RING_NOISE_SIGMAS = 1.0


@dataclass(frozen=True)
class Pinhole:
    """What the rules need of a camera: focal lengths and principal point in the pixel
    coordinates of the depth image they are given (shift ``cx, cy`` for a crop)."""

    fx: float
    fy: float
    cx: float
    cy: float

    def shifted(self, du: int, dv: int) -> Pinhole:
        """The same camera for a crop whose pixel (0, 0) is the image's (du, dv)."""
        return Pinhole(self.fx, self.fy, self.cx - du, self.cy - dv)


@dataclass(frozen=True)
class PointRules:
    """The rules' settings, one declaration for the detector and FRE labelling; None turns a rule
    off. The defaults are the detector's (``docs/experiments/point-rules.md`` has the measurements
    behind each); ``PointRules.off()`` has every rule off."""

    #: Steep: the slope measure under the cup above this (degrees) rules a point out. A bellows cup
    #: seals up to about 40 degrees of tilt (the simulator's ``max_tilt_deg``).
    max_slope_deg: float | None = 40.0
    #: The cup the rules judge for. The detector replaces it with the cup that picks (an
    #: episode's header, ``suction detect --calib``'s ``cup_diameter_mm``) where that is known.
    cup_diameter_mm: float = SuctionCup.diameter_mm
    #: The floor's height in the bin frame (the episode format puts it at z = 0 in simulation).
    floor_z: float | None = 0.0
    floor_margin_m: float = 0.01
    #: The bin's inner walls in the bin frame, (x_min, y_min, x_max, y_max) in metres: a point
    #: whose x or y lies nearer a wall than the cup's radius, or beyond it, is ruled out. None:
    #: off (the default detector's slope rule already sees the walls' faces).
    bin_walls_m: tuple[float, float, float, float] | None = None
    #: The slope measure is this percentile of the slopes within the cup's footprint.
    percentile: float = 95.0
    #: Curved: the lip's largest predicted distance from a plane on a quadric fitted to the depth
    #: under the cup, mm. Under the simulated cup's 1.5 mm compliance (``SealParams.planarity_tol_m``),
    #: since the quadric smooths a fifth to a quarter of the gap away.
    max_planarity_mm: float | None = 1.0
    #: Curved, read off the depth at the lip's circle itself (``ring_gap_m``), mm past the depth's
    #: noise: the quadric's smoothing cannot see narrow grooves, this can. The cup's own 1.5 mm.
    max_ring_gap_mm: float | None = 1.5
    #: ``ring_gap_m`` also reads each sample's third-deepest pixel, not only its median, and takes
    #: the larger gap: a pit two pixels across (where a Rubik's cube's grooves cross) holds four of
    #: a sample's nine pixels, which the median does not show.
    ring_pits: bool = True
    #: Obstructed: a point is ruled out where anything seen within the lip's radius plus
    #: ``clearance_mm`` of it, across the cup's approach, stands more than this above it (mm). The
    #: cup comes down on that first: the lip lands on two objects (the simulator's ``gap``).
    max_obstacle_mm: float | None = 10.0
    #: Beyond the lip's radius: a neighbour's edge pixels go missing in depth (a stereo camera's
    #: edge dropouts, the simulator's too), so its edge is nearer than its first seen pixel.
    clearance_mm: float = 4.0

    @classmethod
    def off(cls, **settings: object) -> PointRules:
        """Every rule off, then ``settings`` (``PointRules.off(max_slope_deg=60.0)``)."""
        base = cls(max_slope_deg=None, floor_z=None, max_planarity_mm=None, max_ring_gap_mm=None,
                   ring_pits=False, max_obstacle_mm=None)  # fmt: skip
        return replace(base, **settings)  # type: ignore[arg-type]

    def hand_written(self) -> list[str]:
        """The rules that are on and judge what a point looks like (slope, lip, ring, pits,
        neighbours); the floor and the bin's walls are the cell's known geometry, not a judgement."""
        on = [name for name in ("max_slope_deg", "max_planarity_mm", "max_ring_gap_mm", "max_obstacle_mm")
              if getattr(self, name) is not None]  # fmt: skip
        return on + (["ring_pits"] if self.ring_pits else [])

    def __post_init__(self) -> None:
        if self.max_obstacle_mm is not None and not self.max_obstacle_mm > 0:
            raise ConfigError(f"max_obstacle_mm must be positive, got {self.max_obstacle_mm}")
        if self.clearance_mm < 0:
            raise ConfigError(f"clearance_mm must be >= 0, got {self.clearance_mm}")
        if self.max_planarity_mm is not None and not self.max_planarity_mm > 0:
            raise ConfigError(f"max_planarity_mm must be positive, got {self.max_planarity_mm}")
        if self.max_ring_gap_mm is not None and not self.max_ring_gap_mm > 0:
            raise ConfigError(f"max_ring_gap_mm must be positive, got {self.max_ring_gap_mm}")
        if self.max_slope_deg is not None and not 0 < self.max_slope_deg < 90:
            raise ConfigError(f"max_slope_deg must be in (0, 90), got {self.max_slope_deg}")
        if self.bin_walls_m is not None:
            x0, y0, x1, y1 = self.bin_walls_m
            if not (x0 < x1 and y0 < y1):
                raise ConfigError(
                    f"bin_walls_m must be (x_min, y_min, x_max, y_max) with min < max, got {self.bin_walls_m}"
                )
        if self.floor_margin_m < 0:
            raise ConfigError(f"floor_margin_m must be >= 0, got {self.floor_margin_m}")
        if self.cup_diameter_mm <= 0:
            raise ConfigError(f"cup_diameter_mm must be positive, got {self.cup_diameter_mm}")

    def steep(
        self, depth_m: np.ndarray, camera: Pinhole, points: np.ndarray, slope: np.ndarray | None = None
    ) -> np.ndarray:
        """(N,) True where the slope measure under the cup exceeds ``max_slope_deg`` (or fewer
        than half of its slopes are known). ``points``: (N, 2) of (u, v) inside ``depth_m``;
        ``slope``: the image's ``slope_degrees`` map, when already computed."""
        if self.max_slope_deg is None or not len(points):
            return np.zeros(len(points), bool)
        focal = (camera.fx + camera.fy) / 2
        at = depth_m[points[:, 1], points[:, 0]].astype(np.float64)
        # Each point's footprint at its own depth (a point without depth: the others' median), so
        # that a verdict does not depend on which other points are checked with it.
        fallback = float(np.nanmedian(at)) if np.isfinite(at).any() else 1.0
        z = np.where(np.isfinite(at) & (at > 0), at, fallback)
        radii = np.clip(
            np.rint(self.cup_diameter_mm / 2000 * focal / np.maximum(z, 1e-3)), 2, PATCH_SIZE // 2
        )
        slope = slope_degrees(depth_m, focal) if slope is None else slope
        measure = np.full(len(points), 90.0)
        big = int(radii.max())
        padded = np.pad(slope, big, constant_values=np.nan)
        for r in np.unique(radii).astype(int):  # a few radii: the bin is shallow against its distance
            at_r = np.flatnonzero(radii == r)
            side = 2 * r + 1
            pts = points[at_r] + (big - r)  # the window's corner in the padded image
            values = sliding_window_view(padded, (side, side))[pts[:, 1], pts[:, 0]][:, disc_mask(side, r)]
            enough = np.isfinite(values).mean(axis=1) >= 0.5
            if enough.any():
                measure[at_r[enough]] = row_nanpercentile(values[enough], self.percentile)
        return measure > self.max_slope_deg

    def lip_gap_m(self, depth_m: np.ndarray, camera: Pinhole, points: np.ndarray) -> np.ndarray:
        """(N,) the lip's predicted largest distance from a plane, metres (NaN where too little of
        the footprint has depth). At each point, at its own depth's scale: a quadric is fitted to
        the footprint's pixels within 1 cm of the point's depth (the surface the cup lands on, not a
        neighbour below), the lip's circle is sampled on it at 24 angles, and a plane is fitted to
        those samples. Each point's verdict depends on its own pixels only, not on which other
        points are checked with it. The window is at most ``PATCH_SIZE`` px: a lip wider than that (a
        camera closer than about 0.4 m at 600 px focal length) is sampled past the fitted pixels."""
        return _quadric_gap(len(points), _fit_footprints(depth_m, camera, points, self.cup_diameter_mm))

    def ring_gap_m(self, depth_m: np.ndarray, camera: Pinhole, points: np.ndarray) -> np.ndarray:
        """(N,) the lip's largest distance from a plane read off the depth on the lip's own
        circle, less the footprint's noise, metres (NaN where too little of the circle or the
        footprint has depth). ``lip_gap_m``'s quadric is smooth, so it cannot see a groove a few
        pixels wide that the lip bridges (a Rubik's cube's, a box's seam): here the depth is read at
        ``RING_SAMPLES`` points of the circle (the median of each one's 3 x 3 pixels, those within
        1 cm of the point's depth), lifted into 3-D, and a plane fitted to them; the largest
        distance from it, less ``RING_NOISE_SIGMAS`` times the depth's noise on the footprint (from
        its pixels' second differences), is the measure. The noise term keeps a noisy camera from
        reading its own noise as grooves: under a D435's 3 mm at 1 m no groove the cup cares about
        can be seen, and the rule then rules out next to nothing. Limits: the noise estimate is
        for noise independent from pixel to pixel (the simulator's D435 model); a real stereo
        camera's noise is correlated over its matching window, which the estimate misses (3 mm
        blurred over 3 x 3 pixels read as 1.2 mm, and 85 % of a flat face was ruled out), so check
        the rule on your own frames. A groove one pixel wide does not show; a slot deeper than
        1 cm drops out of the samples and reads as flat here (the slope rule sees its walls); a
        footprint with no three known pixels in a row has no noise estimate and gives NaN."""
        fit = _fit_footprints(depth_m, camera, points, self.cup_diameter_mm)
        return _ring_gap(depth_m, camera, points, fit, self._ring_percentiles)

    @property
    def _ring_percentiles(self) -> tuple[float, ...]:
        """Which of each sample's pixels ``ring_gap_m`` reads: the median, and the third-deepest."""
        return (50.0, 75.0) if self.ring_pits else (50.0,)

    def curved(self, depth_m: np.ndarray, camera: Pinhole, points: np.ndarray) -> np.ndarray:
        """(N,) True where the lip's predicted gap (``lip_gap_m``) exceeds ``max_planarity_mm``,
        or its gap on the depth itself (``ring_gap_m``) exceeds ``max_ring_gap_mm``. A point
        without enough depth is left to the other rules and the network."""
        out = np.zeros(len(points), bool)
        if not len(points) or (self.max_planarity_mm is None and self.max_ring_gap_mm is None):
            return out
        fit = _fit_footprints(depth_m, camera, points, self.cup_diameter_mm)  # one fit for both
        with np.errstate(invalid="ignore"):
            if self.max_planarity_mm is not None:
                out |= _quadric_gap(len(points), fit) > self.max_planarity_mm / 1000
            if self.max_ring_gap_mm is not None:
                out |= (
                    _ring_gap(depth_m, camera, points, fit, self._ring_percentiles)
                    > self.max_ring_gap_mm / 1000
                )
        return out

    def obstacle_m(
        self, depth_m: np.ndarray, camera: Pinhole, extrinsics: np.ndarray | None, points: np.ndarray
    ) -> np.ndarray:
        """(N,) how high the pixels seen within ``clearance_mm`` past the lip's radius stand above
        each point, metres: the height that ``OBSTACLE_PIXELS`` of them reach (among the pixels
        within twice that reach in the image), measured along the cup's approach: the bin's vertical
        with ``extrinsics`` (the camera's 4 x 4 pose in the bin frame), the camera's axis without
        (NaN where the point has no depth; 0 when nothing stands above it). In 3-D, not in the
        image: near the image's border a taller neighbour is seen displaced outwards by
        centimetres, so a disc of pixels misjudges it.

        The point's height is the median of its 3 x 3 pixels, and a few pixels must stand high,
        not one: with a D435's noise (3 mm at 1.1 m) the single highest of some 200 pixels over the
        single point's reading ruled out 30 % of the points of a flat face at 1.08 m; this way,
        1.5 % (docs/evaluate.md)."""
        out = np.full(len(points), np.nan)
        at, known = _known_depth(depth_m, points)
        if not len(known):
            return out
        # 0 is how a camera's raw depth marks a missing pixel; lifted, it would be the camera itself.
        clean = np.where(depth_m > 0, depth_m, np.nan).astype(np.float64)
        at[known] = _median_3x3(clean, points[known])
        up = np.array([0.0, 0.0, -1.0]) if extrinsics is None else np.asarray(extrinsics, np.float64)[2, :3]
        up = up / np.linalg.norm(up)
        reach = (self.cup_diameter_mm / 2 + self.clearance_mm) / 1000
        focal = (camera.fx + camera.fy) / 2
        # Each point's window is twice its reach in pixels at its own depth (so that its verdict
        # does not depend on the other points checked with it): a neighbour standing higher is seen
        # displaced outwards from the principal point, by (offset from it) x (height) / (depth),
        # but the part of its face just over ``max_obstacle_mm`` is displaced least, and that is
        # what the rule must find.
        half = np.zeros(len(points))
        half[known] = np.clip(np.ceil(2 * reach * focal / at[known]), 2, 2 * PATCH_SIZE)
        pad, (h, w) = int(half[known].max()), depth_m.shape
        padded = np.pad(clean, pad, constant_values=np.nan)
        # Chunks of points of like window size, each cut at its own largest: one reading near the
        # camera (a flying pixel) would otherwise make every point's window the largest.
        by_size = known[np.argsort(half[known], kind="stable")]
        for chunk in np.array_split(by_size, max(1, len(known) // 256)):
            r = int(half[chunk].max())
            dv, du = (g.ravel() for g in np.mgrid[-r : r + 1, -r : r + 1])
            u, v, z0 = points[chunk, 0].astype(np.float64), points[chunk, 1].astype(np.float64), at[chunk]
            inner = padded[pad - r : pad + h + r, pad - r : pad + w + r]  # the image padded by r
            z = sliding_window_view(inner, (2 * r + 1, 2 * r + 1))[points[chunk, 1], points[chunk, 0]]
            z = z.reshape(len(chunk), -1)
            z = np.where(np.maximum(np.abs(du), np.abs(dv)) <= half[chunk, None], z, np.nan)
            # The window's pixels less the point, in the camera frame.
            dx = ((u[:, None] + du - camera.cx) * z - (u[:, None] - camera.cx) * z0[:, None]) / camera.fx
            dy = ((v[:, None] + dv - camera.cy) * z - (v[:, None] - camera.cy) * z0[:, None]) / camera.fy
            dz = z - z0[:, None]
            rise = dx * up[0] + dy * up[1] + dz * up[2]
            with np.errstate(invalid="ignore"):
                near = (dx * dx + dy * dy + dz * dz - rise * rise) < reach * reach
                rise = np.where(near, rise, -np.inf)
            highest = -np.partition(-rise, OBSTACLE_PIXELS - 1, axis=1)[:, OBSTACLE_PIXELS - 1]
            # Fewer pixels within reach than that (a point among missing depth): the highest seen.
            out[chunk] = np.where(np.isfinite(highest), highest, rise.max(axis=1))
        return out

    def obstructed(
        self, depth_m: np.ndarray, camera: Pinhole, extrinsics: np.ndarray | None, points: np.ndarray
    ) -> np.ndarray:
        """(N,) True where something stands more than ``max_obstacle_mm`` above the point within
        the cup's reach (``obstacle_m``). A point without depth is left to the other rules."""
        if self.max_obstacle_mm is None or not len(points):
            return np.zeros(len(points), bool)
        with np.errstate(invalid="ignore"):
            return self.obstacle_m(depth_m, camera, extrinsics, points) > self.max_obstacle_mm / 1000

    def on_floor(
        self, depth_m: np.ndarray, camera: Pinhole, extrinsics: np.ndarray | None, points: np.ndarray
    ) -> np.ndarray:
        """(N,) True where the point lies less than ``floor_margin_m`` above ``floor_z``.
        ``extrinsics``: the camera's 4 x 4 pose in the bin frame; without it (or with ``floor_z``
        None) nothing is on the floor. A point without depth is left to the network."""
        if self.floor_z is None or extrinsics is None or not len(points):
            return np.zeros(len(points), bool)
        height = _in_bin_frame(depth_m, camera, extrinsics, points)[:, 2]
        with np.errstate(invalid="ignore"):
            return height < self.floor_z + self.floor_margin_m

    def near_walls(
        self, depth_m: np.ndarray, camera: Pinhole, extrinsics: np.ndarray | None, points: np.ndarray
    ) -> np.ndarray:
        """(N,) True where the point lies nearer the bin's inner walls (``bin_walls_m``) than the
        cup's radius, or outside them. Without the walls or ``extrinsics``, none is; a point
        without depth is left to the network."""
        if self.bin_walls_m is None or extrinsics is None or not len(points):
            return np.zeros(len(points), bool)
        xyz = _in_bin_frame(depth_m, camera, extrinsics, points)
        x0, y0, x1, y1 = self.bin_walls_m
        r = self.cup_diameter_mm / 2000
        x, y = xyz[:, 0], xyz[:, 1]
        with np.errstate(invalid="ignore"):
            return (x < x0 + r) | (x > x1 - r) | (y < y0 + r) | (y > y1 - r)

    def blocked(
        self,
        depth_m: np.ndarray,
        camera: Pinhole,
        extrinsics: np.ndarray | None,
        points: np.ndarray,
        slope: np.ndarray | None = None,
    ) -> np.ndarray:
        """(N,) True where any rule rules the point out; the clearance and curvature rules only
        where the cheaper ones have not."""
        out = self.steep(depth_m, camera, points, slope) | self.on_floor(depth_m, camera, extrinsics, points)
        out |= self.near_walls(depth_m, camera, extrinsics, points)
        if self.max_obstacle_mm is not None and not out.all():
            out[~out] = self.obstructed(depth_m, camera, extrinsics, points[~out])
        if (self.max_planarity_mm is not None or self.max_ring_gap_mm is not None) and not out.all():
            out[~out] = self.curved(depth_m, camera, points[~out])
        return out


@dataclass(frozen=True)
class _Footprints:
    """Quadrics fitted to the cup's footprints at the points that have enough depth there."""

    #: Which of the points were fitted.
    index: np.ndarray
    #: (m,) each one's depth, its lip's radius in pixels, and metres per pixel at its depth.
    z0: np.ndarray
    ring_px: np.ndarray
    metres_per_px: np.ndarray
    #: The window's half size, px; ``coef`` is in its units (offsets / half) and relative to z0.
    half: int
    coef: np.ndarray
    #: (m, side, side) the footprint's depths, NaN outside it.
    pixels: np.ndarray

    def noise_m(self) -> np.ndarray:
        """(m,) the depth's noise over each footprint, metres: the scaled median absolute deviation
        of its pixels' second differences along rows and columns (whose variance is six times a
        pixel's, for noise independent from pixel to pixel). A slope or an object-sized curve adds
        next to nothing to them, and a groove's edges only a minority; the quadric's residuals
        would count its misfit to a groove as noise. NaN where no three pixels in a row are known."""
        near = self.pixels
        second = np.concatenate(
            [
                (near[:, :, :-2] - 2 * near[:, :, 1:-1] + near[:, :, 2:]).reshape(len(near), -1),
                (near[:, :-2, :] - 2 * near[:, 1:-1, :] + near[:, 2:, :]).reshape(len(near), -1),
            ],
            axis=1,
        )
        centre = row_nanpercentile(second, 50.0)
        return 1.4826 * row_nanpercentile(np.abs(second - centre[:, None]), 50.0) / np.sqrt(6.0)


def _fit_footprints(
    depth_m: np.ndarray, camera: Pinhole, points: np.ndarray, cup_diameter_mm: float
) -> _Footprints | None:
    """The quadric of ``PointRules.lip_gap_m`` at each point (None when no point has enough depth)."""
    at, known = _known_depth(depth_m, points)
    if not len(known):
        return None
    pts, z0 = points[known], at[known]
    metres_per_px = z0 / ((camera.fx + camera.fy) / 2)
    ring = cup_diameter_mm / 2000 / metres_per_px  # each point's lip radius, px
    # A window that holds every point's footprint: pixels outside a point's own footprint
    # weigh nothing, so its size changes no verdict (and the window units cancel out).
    r = int(np.clip(np.ceil(1.15 * ring.max()), 2, PATCH_SIZE // 2))
    side = 2 * r + 1
    padded = np.pad(depth_m.astype(np.float64), r, constant_values=np.nan)
    windows = sliding_window_view(padded, (side, side))[pts[:, 1], pts[:, 0]].reshape(len(pts), -1)
    # Pixel offsets in window units (|x| <= 1) keep the normal equations well conditioned.
    dv, du = (g.ravel() / r for g in np.mgrid[-r : r + 1, -r : r + 1])
    design = np.stack([np.ones_like(du), du, dv, du * du, du * dv, dv * dv], axis=1)  # (P, 6)
    rel = windows - z0[:, None]
    with np.errstate(invalid="ignore"):
        w = (np.hypot(du, dv)[None] * r <= 1.15 * ring[:, None]) & (np.abs(rel) < 0.01)
    ok = w.sum(axis=1) >= 30
    if not ok.any():
        return None
    wf, rel_ok = w[ok].astype(np.float64), np.where(w[ok], rel[ok], 0.0)
    outer = (design[:, :, None] * design[:, None, :]).reshape(len(design), 36)
    normal = (wf @ outer).reshape(-1, 6, 6) + 1e-9 * np.eye(6)
    coef = np.linalg.solve(normal, (rel_ok @ design)[..., None])[..., 0]  # (m, 6)
    pixels = np.where(w[ok], windows[ok], np.nan).reshape(-1, side, side)
    return _Footprints(known[ok], z0[ok], ring[ok], metres_per_px[ok], r, coef, pixels)


def _quadric_gap(n: int, fit: _Footprints | None) -> np.ndarray:
    """(n,) ``PointRules.lip_gap_m`` from the points' fitted quadrics."""
    out = np.full(n, np.nan)
    if fit is None:
        return out
    t = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    rho = (fit.ring_px / fit.half)[:, None]
    x, y = rho * np.cos(t), rho * np.sin(t)  # (m, 24), window units
    coef = fit.coef
    lip_z = coef[:, :1] + coef[:, 1:2] * x + coef[:, 2:3] * y + coef[:, 3:4] * x * x
    lip_z = lip_z + coef[:, 4:5] * x * y + coef[:, 5:6] * y * y
    scale = (fit.half * fit.metres_per_px)[:, None]
    out[fit.index] = _plane_gap(np.stack([x * scale, y * scale, lip_z], axis=2))
    return out


def _ring_gap(
    depth_m: np.ndarray,
    camera: Pinhole,
    points: np.ndarray,
    fit: _Footprints | None,
    percentiles: tuple[float, ...] = (50.0,),
) -> np.ndarray:
    """(N,) ``PointRules.ring_gap_m`` at the points, given their fitted quadrics: the largest gap
    over the samples read at each of ``percentiles`` of their 3 x 3 pixels (50: the median; 75: the
    third-deepest of nine)."""
    out = np.full(len(points), np.nan)
    if fit is None:
        return out
    clean = np.where(depth_m > 0, depth_m, np.nan).astype(np.float64)
    pad = int(np.ceil(fit.ring_px.max())) + 1
    padded = np.pad(clean, pad, constant_values=np.nan)
    t = np.linspace(0, 2 * np.pi, RING_SAMPLES, endpoint=False)
    pts = points[fit.index].astype(np.float64)
    u = np.rint(pts[:, :1] + fit.ring_px[:, None] * np.cos(t)).astype(np.intp)  # (m, K)
    v = np.rint(pts[:, 1:2] + fit.ring_px[:, None] * np.sin(t)).astype(np.intp)
    near = np.stack(
        [padded[v + pad + dv, u + pad + du] for dv in (-1, 0, 1) for du in (-1, 0, 1)], axis=2
    )  # (m, K, 9)
    z0 = fit.z0[:, None, None]
    with np.errstate(invalid="ignore"):
        near = np.where(np.abs(near - z0) < 0.01, near, np.nan)
    flat = near.reshape(-1, 9)
    gap = np.fmax.reduce(
        np.stack(
            [_circle_gap(camera, u, v, row_nanpercentile(flat, q).reshape(u.shape)) for q in percentiles]
        )
    )
    ok = np.isfinite(gap)
    out[fit.index[ok]] = gap[ok] - RING_NOISE_SIGMAS * fit.noise_m()[ok]
    return out


def _circle_gap(camera: Pinhole, u: np.ndarray, v: np.ndarray, z: np.ndarray) -> np.ndarray:
    """(m,) the largest distance from their best plane of the (m, K) samples ``z`` at pixels
    (``u``, ``v``) lifted into 3-D; NaN where under 75 % of a circle is known."""
    out = np.full(len(z), np.nan)
    known = np.isfinite(z)
    ok = known.mean(axis=1) >= 0.75
    if not ok.any():
        return out
    # Unknown samples (a quarter of the circle at most) take the known ones' centroid, which lies on
    # their best plane: they change neither the plane nor the largest distance from it.
    xyz = np.stack([(u - camera.cx) * z / camera.fx, (v - camera.cy) * z / camera.fy, z], axis=2)[ok]
    centre = np.nanmean(xyz, axis=1, keepdims=True)
    xyz = np.where(known[ok][..., None], xyz, centre)
    out[ok] = _plane_gap(xyz)
    return out


def _plane_gap(lip: np.ndarray) -> np.ndarray:
    """(m,) the largest distance of each row of (m, K, 3) points from their best plane."""
    lip = lip - lip.mean(axis=1, keepdims=True)
    # The best plane's normal: the covariance's eigenvector of the smallest eigenvalue.
    plane_normal = np.linalg.eigh(np.einsum("nkc,nkd->ncd", lip, lip))[1][:, :, 0]
    return np.abs(np.einsum("nkc,nc->nk", lip, plane_normal)).max(axis=1)


def _median_3x3(depth_m: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N,) the median of the known (finite) depths in the 3 x 3 pixels around each point."""
    padded = np.pad(depth_m, 1, constant_values=np.nan)
    windows = sliding_window_view(padded, (3, 3))[points[:, 1], points[:, 0]].reshape(len(points), 9)
    return row_nanpercentile(windows, 50.0)


def _known_depth(depth_m: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(depth at each point, float64; indices of the points with a reading)."""
    at = depth_m[points[:, 1], points[:, 0]].astype(np.float64) if len(points) else np.zeros(0)
    return at, np.flatnonzero(np.isfinite(at) & (at > 0))


def row_nanpercentile(values: np.ndarray, q: float) -> np.ndarray:
    """``np.nanpercentile(values, q, axis=1)`` (linear interpolation) for rows with at least one
    known value, by one sort: numpy's version loops over rows in Python, which for an FRE frame's
    3,468 points took a fifth of a second."""
    ordered = np.sort(values, axis=1)  # NaN sorts last
    known = np.isfinite(values).sum(axis=1)
    pos = (known - 1) * (q / 100.0)
    lo = np.floor(pos).astype(np.intp)
    hi = np.minimum(lo + 1, known - 1)
    rows = np.arange(len(values))
    a, b = ordered[rows, lo], ordered[rows, hi]
    return a + (b - a) * (pos - lo)


def _in_bin_frame(
    depth_m: np.ndarray, camera: Pinhole, extrinsics: np.ndarray, points: np.ndarray
) -> np.ndarray:
    """(N, 3) the points (u, v) with their depth, in the bin frame (NaN where there is no depth)."""
    u, v = points[:, 0].astype(np.float64), points[:, 1].astype(np.float64)
    z = depth_m[points[:, 1], points[:, 0]].astype(np.float64)
    xyz = np.stack([(u - camera.cx) * z / camera.fx, (v - camera.cy) * z / camera.fy, z], axis=1)
    m = np.asarray(extrinsics, np.float64)
    return xyz @ m[:3, :3].T + m[:3, 3]


__all__ = ["Pinhole", "PointRules", "row_nanpercentile"]
