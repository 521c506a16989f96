"""The geometric point rules: the curvature rule (the cup's lip on a quadric fitted to the depth
under it), the slope rule, and the clearance rule (nothing within the cup's reach stands above
the point)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from suction_data.dataset.point_rules import Pinhole, PointRules
from suction_data.errors import ConfigError

# 1 mm a pixel at 0.6 m: the 20 mm cup's lip is a 10 px circle.
CAMERA = Pinhole(600.0, 600.0, 320.0, 240.0)


def old_rules(max_slope_deg: float | None = 60.0, cup_diameter_mm: float = 20.0, floor_z: float | None = 0.0,
              floor_margin_m: float = 0.01, **on: object) -> PointRules:
    """The rules these tests state: the slope (at the relabelling's 60 degrees) and floor rules on
    unless turned off, the others only where named."""
    return PointRules.off(max_slope_deg=max_slope_deg, cup_diameter_mm=cup_diameter_mm, floor_z=floor_z,
                          floor_margin_m=floor_margin_m, **on)  # fmt: skip
Z = 0.6


def _cylinder(radius_m: float) -> np.ndarray:
    """A horizontal cylinder along v (a banana, a can on its side) on a floor 5 cm below its top."""
    u = (np.arange(640) - 320) * Z / CAMERA.fx
    top = np.where(np.abs(u) < radius_m, radius_m - np.sqrt(np.maximum(radius_m**2 - u**2, 0)), 0.05)
    return np.tile(Z + top, (480, 1)).astype(np.float32)


def _true_gap(radius_m: float, lip_m: float = 0.010) -> float:
    """The largest distance of the lip's circle, laid on the cylinder, from its least-squares plane."""
    t = np.linspace(0, 2 * np.pi, 96, endpoint=False)
    x, y = lip_m * np.cos(t), lip_m * np.sin(t)
    lip = np.stack([x, y, radius_m - np.sqrt(radius_m**2 - x**2)], axis=1)
    lip -= lip.mean(axis=0)
    return float(np.abs(lip @ np.linalg.svd(lip)[2][-1]).max())


def test_lip_gap_is_the_curvature_a_cup_feels() -> None:
    """On cylinders of radius 12, 15 and 30 mm the 20 mm cup's lip stands 2.9, 2.0 and 0.9 mm
    from flat; the quadric over the footprint finds that within 10 %."""
    rules = old_rules(max_planarity_mm=1.5)
    axis = np.array([[320, 240]])
    for radius in (0.012, 0.015, 0.030):
        gap = rules.lip_gap_m(_cylinder(radius), CAMERA, axis)[0]
        assert gap == pytest.approx(_true_gap(radius), rel=0.10), (radius, gap)
    assert rules.curved(_cylinder(0.015), CAMERA, axis).tolist() == [True]
    assert rules.curved(_cylinder(0.030), CAMERA, axis).tolist() == [False]


def test_flat_faces_pass_tilted_or_noisy_and_missing_depth_is_left_alone() -> None:
    rules = old_rules(max_planarity_mm=1.5)
    _, uu = np.mgrid[0:480, 0:640]
    tilted = (Z + np.tan(np.radians(30)) * (uu - 320) * Z / CAMERA.fx).astype(np.float32)
    noisy = (Z + np.random.default_rng(0).normal(0, 0.001, (480, 640))).astype(np.float32)
    points = np.array([[320, 240], [200, 100], [500, 400]])
    for depth in (tilted, noisy):
        assert rules.lip_gap_m(depth, CAMERA, points).max() < 0.0007
        assert not rules.curved(depth, CAMERA, points).any()
    holed = noisy.copy()
    holed[200:280, 280:360] = np.nan
    assert np.isnan(rules.lip_gap_m(holed, CAMERA, points[:1]))[0]
    assert rules.curved(holed, CAMERA, points).tolist() == [False, False, False]


def test_the_rule_is_off_by_default_and_joins_the_others() -> None:
    depth = _cylinder(0.012)
    axis = np.array([[320, 240], [100, 240]])  # the cylinder's top, and the floor beside it
    assert not old_rules().blocked(depth, CAMERA, None, axis).any()
    assert old_rules(max_planarity_mm=1.5).blocked(depth, CAMERA, None, axis).tolist() == [True, False]
    with pytest.raises(ConfigError, match="max_planarity_mm"):
        old_rules(max_planarity_mm=0.0)


def test_a_verdict_depends_on_the_point_alone() -> None:
    """The scale is each point's own depth: checking a cylinder's top together with floor points
    15 cm further away (as a region's batch would) gives the same gap as checking it alone."""
    rules = old_rules(max_planarity_mm=1.5)
    depth = _cylinder(0.018)
    depth[:, 500:] = 0.75
    alone = rules.lip_gap_m(depth, CAMERA, np.array([[320, 240]]))
    batch = rules.lip_gap_m(depth, CAMERA, np.array([[320, 240]] + [[u, 240] for u in range(520, 640, 5)]))
    assert batch[0] == pytest.approx(alone[0], rel=1e-9)
    assert rules.curved(depth, CAMERA, np.array([[320, 240], [560, 240]])).tolist() == [
        bool(alone[0] > 0.0015),
        False,
    ]


def test_fre_labels_use_the_rule_only_when_the_build_asks() -> None:
    """A build config leaves the setting out while it is off (so older toolkits can still extend
    the dataset, and its digest is the one it had), and passes it to the labels' rules when on."""
    from suction_data.dataset.build import point_rules_for
    from suction_data.dataset.config import BuildConfig

    off, on = BuildConfig(fre_rules=old_rules()), BuildConfig(fre_rules=old_rules(max_planarity_mm=1.5))
    assert "fre_max_planarity_mm" not in off.to_json() and on.to_json()["fre_max_planarity_mm"] == 1.5
    assert BuildConfig.from_json(off.to_json()) == off and BuildConfig.from_json(on.to_json()) == on
    assert off.digest != on.digest and on.fre_label_rule.endswith("point rules with lip under 1.5 mm")
    entry = {"calibration": {"fx": CAMERA.fx, "fy": CAMERA.fy, "cx": CAMERA.cx, "cy": CAMERA.cy,
                             "extrinsics": np.eye(4).tolist()}, "cup_diameter_mm": 20.0}  # fmt: skip
    top = np.array([[320, 240]])
    depth = _cylinder(0.012)
    for config, blocked in ((off, False), (on, True)):
        rule_out = point_rules_for(config, entry)
        assert rule_out is not None
        # With the camera as the bin frame the floor rule sees nothing (z = 0.6 m is far above 0).
        assert rule_out(depth, top, (0, 0)).tolist() == [blocked]


def test_the_slope_rule_also_judges_each_point_alone() -> None:
    """The footprint's radius comes from each point's own depth, as for the curvature rule: a steep
    strip 8-12 px from a point at 0.6 m lies under the 10 px footprint there, and stays under it
    when the same point is checked beside far floor points (whose depth would shrink a shared
    footprint to 7 px)."""
    rules = old_rules(max_slope_deg=40.0)
    _, uu = np.mgrid[0:480, 0:640]
    depth = np.full((480, 640), Z, np.float32)
    depth[:, 500:] = 0.9
    strip = (uu >= 328) & (uu < 333)
    depth[strip] += (np.tan(np.radians(70)) * (uu[strip] - 327) * Z / CAMERA.fx).astype(np.float32)
    depth[:, 333:500] = depth[0, 332]
    point = np.array([[320, 240]])
    far = np.array([[u, v] for u in range(510, 640, 6) for v in (100, 200, 300, 400)])
    assert rules.steep(depth, CAMERA, point).tolist() == [True]
    assert rules.steep(depth, CAMERA, np.concatenate([point, far]))[0]
    assert not rules.steep(depth, CAMERA, far).any()


# A camera 0.6 m above the floor looking straight down: the bin frame's z is the camera's -z.
LOOKING_DOWN = np.diag([1.0, -1.0, -1.0, 1.0])
LOOKING_DOWN[2, 3] = Z


def _wall(x_m: float, top_z: float) -> np.ndarray:
    """The floor, and past ``x = x_m`` a block whose top is at depth ``top_z``; its face towards the
    image's centre is seen obliquely: the ray through column u meets the plane x = x_m at depth
    ``x_m * fx / (u - cx)``."""
    u = np.arange(640, dtype=np.float64) - CAMERA.cx
    with np.errstate(divide="ignore"):
        row = np.where(u > 0, np.clip(x_m * CAMERA.fx / u, top_z, Z), Z)
    return np.tile(row, (480, 1)).astype(np.float32)


def test_the_clearance_rule_measures_in_3d() -> None:
    """A 5 cm block 12 mm from a floor point, within the 10 mm lip's reach plus 4 mm: the cup
    would land on it. Near the image's border its face is seen displaced: the pixels where it
    stands 10 mm above the floor are 15 px from the point, outside a 14 px disc, yet the rule,
    in 3-D, rules the point out; 32 mm away it does not."""
    rules = old_rules(None, floor_z=None, max_obstacle_mm=10.0)
    depth = _wall(0.192, 0.55)
    near, far = [500, 240], [480, 240]  # x = 180 and 160 mm: 12 and 32 mm from the block
    assert np.flatnonzero(depth[240] < Z - 0.010)[0] - near[0] > 14
    rise = rules.obstacle_m(depth, CAMERA, None, np.array([near, far]))
    assert 0.03 < rise[0] <= 0.05 and rise[1] == pytest.approx(0.0, abs=1e-6)
    assert rules.obstructed(depth, CAMERA, None, np.array([near, far])).tolist() == [True, False]
    # Checked beside a point far nearer the camera (whose window would be larger), the same.
    beside = rules.obstacle_m(np.where(np.arange(640) < 40, 0.3, depth).astype(np.float32), CAMERA, None,
                              np.array([near, far, [20, 240]]))  # fmt: skip
    assert beside[:2] == pytest.approx(rise)
    # The bin's vertical from the camera's pose is the same axis here.
    assert rules.obstacle_m(depth, CAMERA, LOOKING_DOWN, np.array([near, far])) == pytest.approx(rise)


def test_the_clearance_rule_passes_tilted_faces_and_joins_the_others() -> None:
    """A face tilted 30 degrees rises 8 mm within the reach: not an obstacle at 10 mm. The rule is
    off by default, runs in ``blocked`` when on, and leaves points without depth alone."""
    _, uu = np.mgrid[0:480, 0:640]
    # The plane z = Z - tan(30 deg) x in the camera frame, x = (u - cx) z / fx.
    tilted = (Z / (1 + np.tan(np.radians(30)) * (uu - 320) / CAMERA.fx)).astype(np.float32)
    points = np.array([[320, 240], [200, 100], [500, 400]])
    on = old_rules(None, floor_z=None, max_obstacle_mm=10.0)
    assert on.obstacle_m(tilted, CAMERA, None, points).max() < 0.009
    assert not on.obstructed(tilted, CAMERA, None, points).any()
    depth = _wall(0.192, 0.55)
    depth[230:250, 470:490] = np.nan
    point = np.array([[500, 240], [480, 240]])
    assert not old_rules(None, floor_z=None).blocked(depth, CAMERA, None, point).any()
    assert on.blocked(depth, CAMERA, None, point).tolist() == [True, False]
    assert np.isnan(on.obstacle_m(depth, CAMERA, None, point)[1])
    for bad in ({"max_obstacle_mm": 0.0}, {"clearance_mm": -1.0}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            old_rules(**bad)  # type: ignore[arg-type]


def test_the_clearance_rule_stands_depth_noise_and_needs_more_than_a_stray_pixel() -> None:
    """A flat face under D435-like noise (3 mm, as at 1.1 m): the single highest of the ~200
    pixels in reach, over the point's own noisy reading, stood above 10 mm at a third of the points;
    now almost none. One stray pixel 5 cm up within reach does not rule a point out; a 2 x 2 patch
    of them, a few square millimetres of an obstacle, does."""
    rules = old_rules(None, floor_z=None, max_obstacle_mm=10.0)
    d435 = Pinhole(615.0, 615.0, 320.0, 240.0)  # a face 1.08 m away: the reach is 8 px
    face = (1.08 + np.random.default_rng(1).normal(0, 0.003, (480, 640))).astype(np.float32)
    grid = np.array([[u, v] for u in range(100, 540, 11) for v in range(80, 400, 11)])
    assert rules.obstructed(face, d435, None, grid).mean() < 0.05
    noisy = (Z + np.random.default_rng(1).normal(0, 0.003, (480, 640))).astype(np.float32)
    assert rules.obstructed(
        _wall(0.192, 0.55) + noisy - Z, CAMERA, None, np.array([[500, 240]])
    ).tolist() == [True]
    flat = np.full((480, 640), Z, np.float32)
    stray = flat.copy()
    stray[240, 326] = Z - 0.05
    patch = flat.copy()
    patch[240:242, 326:328] = Z - 0.05
    point = np.array([[320, 240]])
    assert rules.obstructed(stray, CAMERA, None, point).tolist() == [False]
    assert rules.obstructed(patch, CAMERA, None, point).tolist() == [True]
    # The point's own height is its 3 x 3 median: a stray reading at the point itself moves nothing.
    dent = flat.copy()
    dent[240, 320] = Z + 0.03
    assert rules.obstacle_m(dent, CAMERA, None, point)[0] == pytest.approx(0.0, abs=1e-6)
    # Raw depth's 0 (missing) beside the point is no obstacle: it is not a reading at the camera.
    holes = flat.copy()
    holes[236:240, 322:326] = 0.0
    assert rules.obstacle_m(holes, CAMERA, None, point)[0] == pytest.approx(0.0, abs=1e-6)


def test_the_clearance_rule_measures_along_the_bins_vertical_from_a_tilted_camera() -> None:
    """A camera pitched 20 degrees sees the bare floor as a tilted plane. Along the bin's vertical
    (the pose's third row) nothing in reach rises; along the camera's axis the floor's far side
    rises by the reach times tan 20 degrees, about 5 mm."""
    c, s = np.cos(np.radians(20)), np.sin(np.radians(20))
    pose = np.eye(4)
    pose[:3, :3] = np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]]) @ np.diag([1.0, -1.0, -1.0])
    pose[2, 3] = Z
    vv, uu = np.mgrid[0:480, 0:640]
    rays = np.stack([(uu - CAMERA.cx) / CAMERA.fx, (vv - CAMERA.cy) / CAMERA.fy, np.ones_like(uu, float)], -1)
    floor = (-Z / (rays @ pose[2, :3])).astype(np.float32)  # depth where each ray meets z = 0
    rules = old_rules(None, floor_z=None, max_obstacle_mm=10.0)
    points = np.array([[320, 240], [200, 150], [450, 330]])
    assert np.abs(rules.obstacle_m(floor, CAMERA, pose, points)).max() < 0.0005
    tilt = rules.obstacle_m(floor, CAMERA, None, points)
    assert tilt == pytest.approx(0.014 * np.tan(np.radians(20)), abs=0.0015)


def test_fre_labels_use_the_clearance_rule_only_when_the_build_asks() -> None:
    from suction_data.dataset.build import point_rules_for
    from suction_data.dataset.config import BuildConfig

    off, on = BuildConfig(fre_rules=old_rules()), BuildConfig(fre_rules=old_rules(max_obstacle_mm=10.0))
    assert "fre_max_obstacle_mm" not in off.to_json() and on.to_json()["fre_max_obstacle_mm"] == 10.0
    assert BuildConfig.from_json(on.to_json()) == on and off.digest != on.digest
    assert on.fre_label_rule.endswith("point rules, nothing 10 mm higher in reach (3 px)")
    with pytest.raises(ConfigError, match="max_obstacle_mm"):
        BuildConfig.from_json({**on.to_json(), "fre_max_obstacle_mm": -1.0})
    entry = {"calibration": {"fx": CAMERA.fx, "fy": CAMERA.fy, "cx": CAMERA.cx, "cy": CAMERA.cy,
                             "extrinsics": LOOKING_DOWN.tolist()}, "cup_diameter_mm": 20.0}  # fmt: skip
    # Floor points beside the block (floor_z=None: the floor rule would rule out both).
    for config, blocked in ((off, [False, False]), (on, [True, False])):
        rule_out = point_rules_for(dataclasses.replace(config, fre_rules=dataclasses.replace(config.fre_rules, floor_z=None)), entry)
        assert rule_out is not None
        assert rule_out(_wall(0.192, 0.55), np.array([[500, 240], [480, 240]]), (0, 0)).tolist() == blocked


def _grooved(width_px: int = 3, depth_m: float = 0.002) -> np.ndarray:
    """A flat face at Z with a groove along v through the image's centre (a Rubik's cube's, a
    box's seam), in the camera's 1 mm steps."""
    depth = np.full((480, 640), Z, np.float64)
    half = width_px // 2
    depth[:, 320 - half : 320 - half + width_px] += depth_m
    return (np.round(depth * 1000) / 1000).astype(np.float32)


def test_the_ring_rule_sees_a_groove_the_quadric_smooths_away() -> None:
    """A 3 mm wide, 2 mm deep groove under the cup's axis: the lip bridges it twice, 2 mm off its
    plane. The quadric over the footprint bends a little towards it and predicts well under 1 mm;
    the depth on the lip's own circle shows nearly all of it."""
    rules = old_rules(max_ring_gap_mm=1.5)
    axis = np.array([[320, 240]])
    depth = _grooved()
    assert rules.lip_gap_m(depth, CAMERA, axis)[0] < 0.0008
    assert rules.ring_gap_m(depth, CAMERA, axis)[0] == pytest.approx(0.002, abs=0.0003)
    assert rules.curved(depth, CAMERA, axis).tolist() == [True]
    assert not old_rules(max_planarity_mm=1.0).curved(depth, CAMERA, axis).any()
    # A shallow seam the lip conforms to (1 mm) passes, and so does the face away from the groove.
    assert not rules.curved(_grooved(depth_m=0.001), CAMERA, axis).any()
    assert rules.curved(depth, CAMERA, np.array([[360, 240]])).tolist() == [False]


def test_the_ring_rule_measures_curvature_as_the_lip_does() -> None:
    """On smooth cylinders the lip's circle read off the depth is the same geometry as the
    quadric's: within 10 % of the true gap."""
    rules = old_rules(max_ring_gap_mm=1.5)
    axis = np.array([[320, 240]])
    for radius in (0.012, 0.015, 0.030):
        gap = rules.ring_gap_m(_cylinder(radius), CAMERA, axis)[0]
        assert gap == pytest.approx(_true_gap(radius), rel=0.10), (radius, gap)


def test_the_ring_rule_takes_the_depth_noise_off(monkeypatch: pytest.MonkeyPatch) -> None:
    """A flat face at 1.08 m seen by a D435 (3 mm of noise there, in 1 mm steps): the largest of 48
    noisy readings stands off any plane by several millimetres, so without its noise term the rule
    would rule out nearly every point; with it, next to none. A groove under that noise cannot be
    seen, and the rule does not pretend to."""
    from suction_data.dataset import point_rules

    camera = Pinhole(615.0, 615.0, 320.0, 240.0)
    rng = np.random.default_rng(0)
    depth = np.round((1.08 + rng.normal(0, 0.003, (480, 640))) * 1000) / 1000
    points = np.array([[u, v] for u in range(60, 600, 30) for v in range(60, 440, 30)])
    rules = old_rules(max_ring_gap_mm=1.5)
    assert rules.curved(depth.astype(np.float32), camera, points).mean() < 0.015
    monkeypatch.setattr(point_rules, "RING_NOISE_SIGMAS", 0.0)
    assert rules.curved(depth.astype(np.float32), camera, points).mean() > 0.9


def _pitted(depth_m: float = 0.003, pitch_px: int = 19) -> np.ndarray:
    """A flat face at Z with pits two pixels across on a square grid (where a Rubik's cube's
    grooves, finer than a pixel, cross), in the camera's 1 mm steps."""
    depth = np.full((480, 640), Z, np.float64)
    for v in range(0, 480, pitch_px):
        for u in range(0, 640, pitch_px):
            depth[v : v + 2, u : u + 2] += depth_m
    return (np.round(depth * 1000) / 1000).astype(np.float32)


def test_the_ring_rule_reads_pits_with_the_third_deepest_pixel() -> None:
    """A pit two pixels across on the lip's circle is four of a sample's nine pixels: the median
    reads the face, the third-deepest the pit. With ``ring_pits`` the gap is the larger of the
    two; a face without pits, and a point whose circle misses them, read the same either way."""
    depth = _pitted()
    plain, pits = old_rules(max_ring_gap_mm=1.5), old_rules(max_ring_gap_mm=1.5, ring_pits=True)
    on_pit = np.array([[19 * 10 + 1 + 10, 19 * 10 + 1]])  # a pit 10 px (the lip's radius) to its left
    assert plain.ring_gap_m(depth, CAMERA, on_pit)[0] < 0.0005
    assert pits.ring_gap_m(depth, CAMERA, on_pit)[0] == pytest.approx(
        0.003, rel=0.2
    )  # the plane leans in a little
    assert (plain.curved(depth, CAMERA, on_pit), pits.curved(depth, CAMERA, on_pit)) == ([False], [True])
    flat = np.full((480, 640), Z, np.float32)
    points = np.array([[u, v] for u in range(100, 540, 37) for v in range(100, 380, 41)])
    assert (pits.ring_gap_m(flat, CAMERA, points) == plain.ring_gap_m(flat, CAMERA, points)).all()
    # Only deeper pixels count: a bump two pixels across is the median's to see (it is not, here).
    bumped = (2 * Z - _pitted()).astype(np.float32)
    assert pits.ring_gap_m(bumped, CAMERA, on_pit)[0] < 0.0005


def test_the_pit_reading_stands_depth_noise() -> None:
    """The third-deepest of nine noisy pixels lies further off than their median, but by the same
    on every sample, and no more scattered: under a D435's noise on a flat face the rule with
    pits rules out about as few points as without."""
    camera = Pinhole(615.0, 615.0, 320.0, 240.0)
    rng = np.random.default_rng(0)
    depth = (np.round((1.08 + rng.normal(0, 0.003, (480, 640))) * 1000) / 1000).astype(np.float32)
    points = np.array([[u, v] for u in range(60, 600, 30) for v in range(60, 440, 30)])
    assert old_rules(max_ring_gap_mm=1.5, ring_pits=True).curved(depth, camera, points).mean() < 0.03


def test_the_ring_rule_is_off_by_default_judges_each_point_alone_and_joins_the_others() -> None:
    depth = _grooved()
    depth[:, 500:] = 0.3  # an object close to the camera beside the face: its points' lips are twice as wide
    axis = np.array([[320, 240]])
    rules = old_rules(max_ring_gap_mm=1.5)
    batch = np.concatenate([axis, [[u, 240] for u in range(520, 640, 5)]])
    assert rules.ring_gap_m(depth, CAMERA, batch)[0] == rules.ring_gap_m(depth, CAMERA, axis)[0]
    assert not old_rules().blocked(depth, CAMERA, None, axis).any()
    assert rules.blocked(depth, CAMERA, None, np.array([[320, 240], [360, 240], [580, 240]])).tolist() == [
        True, False, False,
    ]  # fmt: skip
    holed = depth.copy()
    holed[220:260, :] = np.nan  # the lip's circle half unseen: left to the other rules
    assert np.isnan(rules.ring_gap_m(holed, CAMERA, axis))[0] and not rules.curved(holed, CAMERA, axis).any()
    with pytest.raises(ConfigError, match="max_ring_gap_mm"):
        old_rules(max_ring_gap_mm=-1.0)


def test_fre_labels_use_the_ring_rule_only_when_the_build_asks() -> None:
    from suction_data.dataset.build import point_rules_for
    from suction_data.dataset.config import BuildConfig

    off, on = BuildConfig(fre_rules=old_rules()), BuildConfig(fre_rules=old_rules(max_ring_gap_mm=1.5))
    assert "fre_max_ring_gap_mm" not in off.to_json() and on.to_json()["fre_max_ring_gap_mm"] == 1.5
    assert BuildConfig.from_json(on.to_json()) == on and off.digest != on.digest
    assert on.fre_label_rule.endswith("point rules, lip's circle under 1.5 mm (1 sd)")
    entry = {"calibration": {"fx": CAMERA.fx, "fy": CAMERA.fy, "cx": CAMERA.cx, "cy": CAMERA.cy,
                             "extrinsics": np.eye(4).tolist()}, "cup_diameter_mm": 20.0}  # fmt: skip
    for config, blocked in ((off, False), (on, True)):
        rule_out = point_rules_for(config, entry)
        assert rule_out is not None and rule_out(_grooved(), np.array([[320, 240]]), (0, 0)).tolist() == [
            blocked
        ]
    with pytest.raises(ConfigError, match="max_ring_gap_mm"):
        BuildConfig.from_json({**on.to_json(), "fre_max_ring_gap_mm": 0.0})
    # Pits: left out of the config (and its digest) while off; on, they count and are named.
    pits = BuildConfig(fre_rules=old_rules(max_ring_gap_mm=1.5, ring_pits=True))
    assert "fre_ring_pits" not in on.to_json() and pits.to_json()["fre_ring_pits"] is True
    assert BuildConfig.from_json(pits.to_json()) == pits and pits.digest != on.digest
    assert pits.fre_label_rule.endswith("lip's circle under 1.5 mm (1 sd) with pits")
    on_pit = np.array([[19 * 10 + 1 + 10, 19 * 10 + 1]])
    for config, blocked in ((on, False), (pits, True)):
        rule_out = point_rules_for(config, entry)
        assert rule_out is not None and rule_out(_pitted(), on_pit, (0, 0)).tolist() == [blocked]


def test_the_walls_rule_keeps_the_cup_a_radius_inside_the_bins_known_box() -> None:
    """With the bin's inner box (bin frame) and the camera's pose, a point whose x or y lies
    nearer a wall than the cup's radius, or beyond it, is ruled out; without the box or the pose,
    or without depth at the point, none is. The box is a setting (a list of four numbers)."""
    from suction_data.settings import apply_sets

    # Camera 0.6 m above the floor looking straight down: the bin frame's x, y are the camera's
    # x, -y; z is height.
    pose = np.array([[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, Z], [0, 0, 0, 1]], float)
    depth = np.full((480, 640), Z, np.float32)
    depth[240, 330] = np.nan
    rules = PointRules.off(bin_walls_m=(-0.1, -0.1, 0.1, 0.1))  # 1 mm a pixel: walls at 100 px
    # u 320 + 95: x = 95 mm, 5 mm from the wall, inside the cup's 10 mm radius; 85 mm is clear.
    points = np.array([[320, 240], [415, 240], [405, 240], [320, 145], [320, 152], [500, 240], [330, 240]])
    near = rules.near_walls(depth, CAMERA, pose, points)
    assert near.tolist() == [False, True, False, True, False, True, False]
    assert rules.blocked(depth, CAMERA, pose, points).tolist() == near.tolist()
    assert not rules.near_walls(depth, CAMERA, None, points).any()
    assert not PointRules.off().near_walls(depth, CAMERA, pose, points).any()
    with pytest.raises(ConfigError, match="min < max"):
        PointRules.off(bin_walls_m=(0.1, -0.1, -0.1, 0.1))
    set_rules = apply_sets(PointRules.off(), ["bin_walls_m=[-0.1, -0.1, 0.1, 0.1]"])
    assert set_rules.bin_walls_m == (-0.1, -0.1, 0.1, 0.1)
    for bad in ("bin_walls_m=[0.1, 0.2]", 'bin_walls_m=["a", "b", "c", "d"]', "bin_walls_m=0.1"):
        with pytest.raises(ConfigError, match="list of 4 numbers"):
            apply_sets(PointRules.off(), [bad])
