"""The build transforms on constructed inputs: relabelling, rotation, geometry, normalisation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from suction_data.dataset import BuildConfig
from suction_data.dataset.fre import (
    FrameCrop,
    cut_frame,
    kernel_area,
    patches_at,
    region_labels,
    score_regions,
)
from suction_data.dataset.normalize import depth_input, depth_to_metres, rgb_input
from suction_data.dataset.patches import crop_centred, fits, rotate_patches, rotation_angles
from suction_data.dataset.relabel import gradient_measure, relabel, slope_degrees
from suction_data.errors import ConfigError
from suction_data.geometry import KERNEL_E, PixelBox, grid_points, region_candidates

F = 615.0  # focal length of the D435-like camera, px


def plane(tilt_deg: float, z0: float = 0.7, side: int = 32) -> np.ndarray:
    """Depth of a plane tilted about the image's vertical axis, seen from z0."""
    x = (np.arange(side) - side // 2) * z0 / F  # metres across the patch
    z = z0 + np.tan(np.radians(tilt_deg)) * x
    return np.tile(z, (side, 1)).astype(np.float32)


@pytest.mark.parametrize("tilt", [0.0, 10.0, 30.0, 50.0, 70.0])
def test_slope_of_a_tilted_plane_is_its_tilt(tilt: float) -> None:
    measure, valid = gradient_measure(plane(tilt), F, radius_px=9, percentile=95)
    assert valid == 1.0
    assert measure == pytest.approx(tilt, abs=1.5)


def test_flat_patch_keeps_its_label_and_step_edge_is_relabelled() -> None:
    cfg = BuildConfig()
    flat = np.full((32, 32), 0.7, np.float32)
    step = flat.copy()
    step[:, 20:] = 0.74  # a 4 cm step 4 px right of the pick: the cup straddles an edge
    flat_m, _ = gradient_measure(flat, F, 9, cfg.gradient_percentile)
    step_m, _ = gradient_measure(step, F, 9, cfg.gradient_percentile)
    assert relabel(True, flat_m, cfg.gradient_threshold_deg) == (True, False)
    assert relabel(True, step_m, cfg.gradient_threshold_deg) == (False, True)
    # Negatives never change, whatever the surface.
    assert relabel(False, step_m, cfg.gradient_threshold_deg) == (False, False)
    assert relabel(False, flat_m, cfg.gradient_threshold_deg) == (False, False)


def test_missing_depth_is_not_a_gradient_but_too_much_missing_is_unsealable() -> None:
    d = np.full((32, 32), 0.7, np.float32)
    d[3, 3] = np.nan  # outside the disc
    assert gradient_measure(d, F, 9, 95)[0] == pytest.approx(0.0, abs=1e-3)
    d[8:24, 8:24] = np.nan
    measure, valid = gradient_measure(d, F, 9, 95)
    assert measure == 90.0 and valid < 0.5
    assert np.isnan(slope_degrees(d, F)[16, 16])


def arrow(side: int) -> np.ndarray:
    """An image with a bright arrow from the centre pointing right (+u)."""
    img = np.zeros((side, side, 3), np.uint8)
    c = side // 2
    img[c - 1 : c + 2, c : c + side // 3] = 255
    return img


def centroid_direction(patch: np.ndarray) -> np.ndarray:
    vs, us = np.nonzero(patch[..., 0] > 128)
    c = patch.shape[0] // 2
    return np.array([us.mean() - c, vs.mean() - c])


def test_rotated_arrow_points_where_it_should() -> None:
    cfg = BuildConfig()
    angles = rotation_angles(cfg.rotations)
    assert angles[1] == 22.5 and len(angles) == 16
    patches = rotate_patches(arrow(cfg.rotated_crop), angles, cfg.patch_size, nearest=False)
    for angle, patch in zip(angles, patches, strict=True):
        d = centroid_direction(patch)
        # Counter-clockwise on screen: rows grow downwards, so +angle turns +u towards -v.
        expected = np.array([np.cos(np.radians(angle)), -np.sin(np.radians(angle))])
        assert np.dot(d / np.linalg.norm(d), expected) > 0.97, angle


def test_rotations_have_no_blank_corners_and_depth_is_never_invented() -> None:
    cfg = BuildConfig()
    rng = np.random.default_rng(0)
    depth = rng.integers(600, 800, size=(cfg.rotated_crop, cfg.rotated_crop), dtype=np.uint16)
    rotated = rotate_patches(depth, rotation_angles(16), cfg.patch_size, nearest=True)
    assert rotated.shape == (16, 32, 32)
    assert (rotated > 0).all()
    assert set(np.unique(rotated)) <= set(np.unique(depth))
    assert np.array_equal(rotated[0], depth[8:40, 8:40])
    rgb = np.full((cfg.rotated_crop, cfg.rotated_crop, 3), 200, np.uint8)
    assert (rotate_patches(rgb, rotation_angles(16), 32, nearest=False) == 200).all()


def test_crop_centred_and_fits() -> None:
    img = np.arange(100, dtype=np.uint16).reshape(10, 10)
    c = crop_centred(img, 5, 4, 4)
    assert c[2, 2] == img[4, 5] and c.shape == (4, 4)
    edge = crop_centred(img, 0, 0, 4)
    assert edge[2, 2] == img[0, 0] and edge[0, 0] == 0
    assert fits(10, 10, 5, 5, 4) and not fits(10, 10, 1, 5, 4)


def test_region_candidates_cover_the_bin() -> None:
    roi = PixelBox(170, 140, 470, 340)
    regions = region_candidates(roi)
    assert len(regions) == 12
    assert all(r.width == r.height == 100 for r in regions)
    assert all(roi.u0 <= r.u0 and r.u1 <= roi.u1 and roi.v0 <= r.v0 and r.v1 <= roi.v1 for r in regions)
    assert regions[0].as_tuple()[:2] == (roi.u0, roi.v0) and regions[-1].as_tuple()[2:] == (roi.u1, roi.v1)
    assert [r.v0 for r in regions[:4]] == [140] * 4  # row-major
    with pytest.raises(ConfigError, match="smaller than one"):
        region_candidates(PixelBox(0, 0, 90, 300))


def test_grid_points_are_289_inside_the_region() -> None:
    region = PixelBox(170, 140, 270, 240)
    pts = grid_points(region)
    assert pts.shape == (289, 2)
    assert all(region.contains(u, v) for u, v in pts)
    grid = pts.reshape(17, 17, 2)
    assert (grid[0, :, 1] == grid[0, 0, 1]).all() and (grid[:, 0, 0] == grid[0, 0, 0]).all()


def test_patches_at_matches_crop_centred() -> None:
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 255, (60, 70, 3), dtype=np.uint8)
    depth = rng.random((60, 70)).astype(np.float32)
    pts = np.array([[16, 16], [40, 30], [53, 43]])
    prgb, pdepth = patches_at(rgb, depth, pts, 32)
    for i, (u, v) in enumerate(pts):
        assert np.array_equal(prgb[i], crop_centred(rgb, u, v, 32))
        assert np.array_equal(pdepth[i], crop_centred(depth, u, v, 32))
    with pytest.raises(ValueError):
        patches_at(rgb, depth, np.array([[5, 5]]), 32)


class CentreHeightScorer:
    """Good where the patch centre is nearer the camera than 0.75 m (on top of a box)."""

    id = "test-centre-height"

    def __call__(self, rgb: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        assert rgb.shape[1:] == (32, 32, 3) and depth_m.shape[1:] == (32, 32)
        return (depth_m[:, 16, 16] < 0.75).astype(np.float32)


def test_fre_label_is_the_fraction_of_good_points() -> None:
    depth_mm = np.full((480, 640), 800, np.uint16)
    depth_mm[140:240, 170:220] = 700  # a box covering half of the first region
    rgb = np.zeros((480, 640, 3), np.uint8)
    roi = PixelBox(170, 140, 470, 340)
    crop = cut_frame(rgb, depth_mm, roi, 32)
    assert isinstance(crop, FrameCrop) and crop.origin == (154, 124)
    regions = region_candidates(roi)
    labels, good, scores = score_regions(
        crop,
        depth_to_metres(crop.depth, "mm"),
        regions,
        CentreHeightScorer(),
        grid=17,
        patch=32,
        good_threshold=0.5,
        label="good-fraction",
    )
    assert good.shape == (12, 17, 17) and scores.dtype == np.float32
    offsets = np.floor((np.arange(17) + 0.5) * 100 / 17)
    expected = (offsets < 50).sum() / 17
    assert labels[0] == pytest.approx(expected)
    assert (labels[1:] == 0).all() or labels[1] < labels[0]
    assert labels[-1] == 0


class ColumnScorer:
    """A probability that grows with the patch centre's image column (u / 1000)."""

    id = "test-column"

    def __call__(self, rgb: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        return np.clip(rgb[:, 16, 16, 0].astype(np.float32) * 4 / 1000, 0, 1)


def test_best_logit_label_is_best_point_on_the_logit_scale() -> None:
    # Same order as best-point, but the saturated top is spread out: 0.95 and 0.999 far apart.
    p = np.array([0.0, 0.5, 0.95, 0.999, 1.0], np.float32)
    scores = np.zeros((5, 17, 17), np.float32)
    scores[:, 3, 4] = p
    allowed = np.ones_like(scores, bool)
    labels, _ = region_labels(scores, allowed, 0.5, "best-logit")
    logit = np.log(p[1:4].astype(np.float64) / (1 - p[1:4]))
    assert labels[1:4] == pytest.approx((logit + 8) / 16, abs=1e-6)
    assert labels[0] == 0.0 and labels[4] == 1.0  # no finite logit: the clip's ends
    assert labels[3] - labels[2] > 0.2  # best-point: 0.049
    best, _ = region_labels(scores, allowed, 0.5, "best-point")
    assert (np.argsort(labels, kind="stable") == np.argsort(best, kind="stable")).all()
    allowed[3, 3, 4] = False  # a ruled-out best point counts as 0, as in best-point
    assert region_labels(scores, allowed, 0.5, "best-logit")[0][3] == 0.0


def test_best_point_label_and_ruled_out_points() -> None:
    """``best-point`` labels a region with its best allowed point's probability; ruled-out points
    are never good and never a region's best, and never scored (NaN in the score maps)."""
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[..., 0] = (np.arange(640) // 4).astype(np.uint8)[None, :]  # the scorer reads u back
    depth_mm = np.full((480, 640), 700, np.uint16)
    roi = PixelBox(170, 140, 470, 340)
    crop = cut_frame(rgb, depth_mm, roi, 32)
    regions = region_candidates(roi)
    depth_m = depth_to_metres(crop.depth, "mm")
    kw = dict(grid=17, patch=32, good_threshold=0.35)
    labels, good, scores = score_regions(crop, depth_m, regions, ColumnScorer(), **kw)  # best-point
    right = np.array([grid_points(r, 17)[:, 0].max() for r in regions])  # each region's last column
    assert labels == pytest.approx(np.floor(right / 4) * 4 / 1000)
    u0 = crop.origin[0]

    def right_half(depth: np.ndarray, points: np.ndarray) -> np.ndarray:
        return points[:, 0] + u0 >= 320

    seen: list[int] = []

    def scorer(rgb_p: np.ndarray, depth_p: np.ndarray) -> np.ndarray:
        seen.append(len(rgb_p))
        return ColumnScorer()(rgb_p, depth_p)

    scorer.id = "test-column"  # type: ignore[attr-defined]
    labels, good, kept = score_regions(
        crop, depth_m, regions, scorer, label="best-point", rule_out=right_half, **kw
    )
    assert seen == [int((~points_right_of(regions, 320)).sum())]  # only allowed points are scored
    ruled = points_right_of(regions, 320)
    assert np.isnan(kept[ruled]).all() and (kept[~ruled] == scores[~ruled]).all()  # not scored
    points = np.concatenate([grid_points(r, 17) for r in regions]).reshape(12, 17, 17, 2)
    assert not good[points[..., 0] >= 320].any() and good[(points[..., 0] < 320) & (scores > 0.35)].all()
    allowed_best = np.where(points[..., 0] < 320, scores, 0).reshape(12, -1).max(axis=1)
    assert labels == pytest.approx(allowed_best) and (labels[regions_right_of(regions, 320)] == 0).all()
    fraction, *_ = score_regions(
        crop, depth_m, regions, ColumnScorer(), rule_out=right_half, label="good-fraction", **kw
    )
    assert fraction == pytest.approx(good.reshape(12, -1).mean(axis=1))
    with pytest.raises(ValueError, match="unknown FRE label"):
        score_regions(crop, depth_m, regions, ColumnScorer(), label="mean", **kw)
    with pytest.raises(ValueError, match="comes from probes, not scores"):
        score_regions(crop, depth_m, regions, ColumnScorer(), label="probe-fraction", **kw)


def test_kernel_area_label_prefers_a_face_to_a_lone_point() -> None:
    """``kernel-area``: a region whose whole top is good is worth 1, a region with one thin strip
    of good points the kernel's centre column over its sum, though both have a certain best
    point; it equals the detector's convolution of the map with E."""
    depth_mm = np.full((480, 640), 800, np.uint16)
    depth_mm[140:240, 170:270] = 700  # a box top covering the first region
    depth_mm[300:340, 419:422] = 700  # a strip one grid column wide in the last region
    rgb = np.zeros((480, 640, 3), np.uint8)
    roi = PixelBox(170, 140, 470, 340)
    crop = cut_frame(rgb, depth_mm, roi, 32)
    regions = region_candidates(roi)
    depth_m = depth_to_metres(crop.depth, "mm")
    kw = dict(grid=17, patch=32, good_threshold=0.5)
    best, *_ = score_regions(crop, depth_m, regions, CentreHeightScorer(), label="best-point", **kw)
    area, *_ = score_regions(crop, depth_m, regions, CentreHeightScorer(), label="kernel-area", **kw)
    assert best[0] == best[11] == 1
    assert area[0] == pytest.approx(1) and area[11] == pytest.approx(KERNEL_E[:, 2].sum() / KERNEL_E.sum())
    assert (area <= best + 1e-6).all()
    u0 = crop.origin[0]
    ruled, *_ = score_regions(
        crop,
        depth_m,
        regions,
        CentreHeightScorer(),
        label="kernel-area",
        rule_out=lambda d, p: p[:, 0] + u0 < 270,
        **kw,
    )
    assert ruled[0] == 0 and ruled[11] == pytest.approx(area[11])  # ruled-out points count as 0
    rng = np.random.default_rng(3)
    maps = rng.random((4, 17, 17)).astype(np.float32)
    lopsided = KERNEL_E.copy()
    lopsided[4] = [0.1, 0.5, 0.8, 0.3, 0.1]  # the paper's printed E: a half-turn changes it
    for e in (KERNEL_E, lopsided):
        conv = [cv2.filter2D(m, -1, cv2.flip(e, -1), borderType=cv2.BORDER_CONSTANT).max() for m in maps]
        assert kernel_area(maps, e) == pytest.approx(np.array(conv) / e.sum(), rel=1e-5)


def points_right_of(regions: list[PixelBox], u: int) -> np.ndarray:
    return np.concatenate([grid_points(r, 17) for r in regions]).reshape(12, 17, 17, 2)[..., 0] >= u


def regions_right_of(regions: list[PixelBox], u: int) -> np.ndarray:
    return np.array([r.u0 >= u for r in regions])


def test_network_inputs() -> None:
    d = np.full((2, 32, 32), 0.7, np.float32)
    d[0, :8] = 0.68  # a quarter of the patch 2 cm nearer; the median stays on the rest
    d[1, 0, 0] = np.nan
    x = depth_input(d)
    assert x.shape == (2, 1, 32, 32)
    assert x[0, 0, 0, 0] == pytest.approx(0.02 / 0.05, abs=1e-5) and x[0, 0, 20, 0] == 0.0
    assert x[1, 0, 0, 0] == 0.0 and np.abs(x).max() <= 1.0
    far = depth_input(np.concatenate([np.full((1, 32, 16), 0.5), np.full((1, 32, 16), 1.0)], axis=2))
    assert far.min() == -1.0 and far.max() == 1.0
    r = rgb_input(np.zeros((3, 32, 32, 3), np.uint8))
    assert r.shape == (3, 3, 32, 32) and r.dtype == np.float32
    assert r[0, 0, 0, 0] == pytest.approx(-0.485 / 0.229)


def test_build_config_names_the_bad_value() -> None:
    with pytest.raises(ConfigError, match="gradient_threshold_deg=95"):
        BuildConfig(gradient_threshold_deg=95)
    with pytest.raises(ConfigError, match="split_by"):
        BuildConfig(split_by="frame")  # type: ignore[arg-type]
    assert BuildConfig().rotated_crop >= 32 * 2**0.5
    assert BuildConfig(val_fraction=0.2).digest != BuildConfig().digest


def test_measuring_disc_is_the_cup_footprint() -> None:
    from suction_data.dataset.build import cup_radius_px
    from suction_data.episode import EpisodeMeta, SuctionCup

    meta = EpisodeMeta("sim", "r", "c", "o", cup=SuctionCup(20.0, 60.0))
    depth = np.full((32, 32), 1.1, np.float32)
    assert cup_radius_px(BuildConfig(), meta, depth, 615.0) == pytest.approx(0.01 * 615 / 1.1)
    assert cup_radius_px(BuildConfig(gradient_radius_px=7), meta, depth, 615.0) == 7
    assert cup_radius_px(BuildConfig(), meta, np.full((32, 32), 0.1, np.float32), 615.0) == 16


def test_row_percentile_is_numpys_nanpercentile() -> None:
    from suction_data.dataset.point_rules import row_nanpercentile

    rng = np.random.default_rng(0)
    values = rng.uniform(0, 90, (500, 81))
    values[rng.random(values.shape) < 0.4] = np.nan
    values[0] = np.nan
    values[0, 7] = 12.5  # one known value: every percentile is that value
    for q in (0, 37.5, 50, 95, 100):
        assert np.allclose(row_nanpercentile(values, q), np.nanpercentile(values, q, axis=1), atol=1e-12)
    assert row_nanpercentile(values, 95)[0] == 12.5
