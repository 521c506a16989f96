"""The two-step detector: kernel E, fallbacks, geometry shared with the dataset, and end to end."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from helpers import make_detector
from suction_data.episode import DepthImage, Frame
from suction_data.geometry import PixelBox, grid_points, region_candidates
from suction_data.surface import pick_point, without_depth
from suction_data.synthetic import BIN_BOX, EXTRINSICS, INTRINSICS, synthetic_scene, write_synthetic_episode
from suction_train.detector import TwoStepDetector
from suction_train.inference import InferenceNet, compiled_batch
from suction_train.models import create_model
from suction_train.selection import KERNEL_PRINTED, KERNEL_SYMMETRIC, kernel, select_point, selection_map
from suction_train.train import runtime


def test_symmetric_kernel_is_symmetric_and_printed_one_is_kept() -> None:
    assert np.array_equal(KERNEL_SYMMETRIC, KERNEL_SYMMETRIC.T)
    assert np.array_equal(KERNEL_SYMMETRIC, KERNEL_SYMMETRIC[::-1, ::-1])
    assert not np.array_equal(KERNEL_PRINTED, KERNEL_PRINTED[::-1])
    assert list(KERNEL_PRINTED[4]) == pytest.approx([0.1, 0.5, 0.8, 0.3, 0.1])
    assert kernel("printed") is KERNEL_PRINTED


def test_kernel_prefers_the_centre_of_a_good_area() -> None:
    good = np.zeros((17, 17), np.uint8)
    good[3:8, 3:8] = 1  # a 5 x 5 good area
    good[14, 14] = 1  # an isolated good point with the highest probability
    prob = np.full((17, 17), 0.6, np.float32)
    prob[14, 14] = 0.99
    assert select_point(good, prob) == (5, 5)
    # Bad points never win, however surrounded by good ones.
    ring = np.ones((17, 17), np.uint8)
    ring[8, 8] = 0
    assert selection_map(ring)[8, 8] == 0 and select_point(ring, prob) != (8, 8)
    assert select_point(np.zeros((17, 17), np.uint8), prob) is None


def test_the_point_kernel_takes_the_most_probable_good_point() -> None:
    good = np.zeros((17, 17), np.uint8)
    good[3:8, 3:8] = 1
    good[14, 14] = 1
    prob = np.full((17, 17), 0.6, np.float32)
    prob[14, 14] = 0.99
    prob[0, 0] = 1.0  # not good (ruled out): never chosen
    assert select_point(good, prob, kernel("point")) == (14, 14)
    assert np.array_equal(selection_map(good, kernel("point")), good.astype(np.float32))


def test_the_distance_kernel_takes_the_deepest_point_of_a_large_good_area() -> None:
    """E saturates inside any good area of its own size, so on a large face the probability picks
    among many "central" points; the distance to the nearest point that is not good does not."""
    good = np.zeros((25, 25), np.uint8)
    good[2:23, 2:15] = 1  # a large face: 21 x 13 points, its centre (12, 8)
    prob = np.full((25, 25), 0.7, np.float32)
    prob[4, 4] = 0.95  # 3 points in from two of its edges: central enough for E
    assert select_point(good, prob, kernel("symmetric")) == (4, 4)
    assert select_point(good, prob, kernel("distance")) == (12, 8)
    depth = selection_map(good, kernel("distance"))
    assert depth[2, 2] == 1 and depth[12, 8] == 7 and depth[0, 0] == 0
    edge = np.ones((5, 5), np.uint8)  # the map's edge counts as not good
    assert select_point(edge, np.full((5, 5), 0.7, np.float32), kernel("distance")) == (2, 2)
    assert select_point(np.zeros((5, 5), np.uint8), prob[:5, :5], kernel("distance")) is None


def test_printed_kernel_breaks_the_symmetry() -> None:
    good = (np.random.default_rng(0).random((17, 17)) < 0.3).astype(np.uint8)
    sym = selection_map(good, KERNEL_SYMMETRIC)
    printed = selection_map(good, KERNEL_PRINTED)
    assert not np.allclose(sym, printed)
    # The symmetric kernel treats a map and its mirror image alike; the printed one does not.
    assert np.allclose(selection_map(good[::-1], KERNEL_SYMMETRIC)[::-1], sym)
    assert not np.allclose(selection_map(good[::-1], KERNEL_PRINTED)[::-1], printed)


def test_detector_regions_are_the_dataset_regions(tmp_path) -> None:
    """The regions the builder labels are the regions the detector scores, on the same frame."""
    import pyarrow.parquet as pq

    from suction_data.dataset import build_dataset
    from suction_data.episode import read_episode

    path = write_synthetic_episode(tmp_path / "ep.mcap", 1, seed=2)
    build_dataset([path], tmp_path / "ds")
    stored = pq.read_table(tmp_path / "ds" / "fre").to_pylist()[0]["regions"]
    episode = read_episode(path)
    frame = episode.attempts[0].frame
    fre = _Fixed("fre", lambda r, d: torch.zeros(len(r)))
    sgpa = _Fixed("sgpa", lambda r, d: torch.zeros(len(r)))
    det = make_detector(fre, sgpa, precision="fp32").detect(  # type: ignore[arg-type]
        frame.rgb, frame.depth.metres(), frame.intrinsics, episode.meta.bin_roi
    )
    assert [list(r.as_tuple()) for r in det.regions] == stored and len(stored) == 12
    assert all(np.array_equal(det.points[i], grid_points(det.regions[i])) for i in det.points)


class _Fixed(torch.nn.Module):
    """A stand-in network with a fixed answer, to test the detector's rules."""

    def __init__(self, task: str, fn) -> None:
        super().__init__()
        self.spec = create_model(f"{task}-tiny").spec
        self.fn = fn

    def probability(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        return self.fn(rgb, depth)


def _frame():
    rgb, depth, _ = synthetic_scene(np.random.default_rng(3))
    return rgb, depth


def test_no_good_point_falls_back_to_the_next_region_and_none_is_empty() -> None:
    rgb, depth = _frame()
    roi = PixelBox(*BIN_BOX)
    fre_scores = torch.linspace(0.9, 0.1, 12)
    fre = _Fixed("fre", lambda r, d: fre_scores[: len(r)])
    calls = []

    def sgpa_fn(r, d):
        # Only the third region tried has a good point, in its centre (patches may come in chunks).
        start = sum(calls)
        calls.append(len(r))
        p = torch.zeros(len(r))
        at = 2 * 289 + 144 - start
        if 0 <= at < len(r):
            p[at] = 0.9
        return p

    # The slope and clearance rules off: every point is scored, so a patch's place in the calls is
    # its point's.
    det = make_detector(
        fre, _Fixed("sgpa", sgpa_fn), precision="fp32", max_slope_deg=None, max_obstacle_mm=None
    ).detect(rgb, depth, INTRINSICS, roi)  # type: ignore[arg-type]
    assert sum(calls) == 3 * 289
    assert det.region_index == 2 and not det.empty
    region = det.region
    assert region is not None and region.contains(*det.pixel)
    assert det.pixel == tuple(grid_points(region)[144])
    assert det.point is not None and det.point[2] == pytest.approx(
        float(depth[det.pixel[1], det.pixel[0]]), abs=0.002
    )
    assert set(det.timings) == {"fre", "sgpa", "select", "total"}
    nothing = make_detector(fre, _Fixed("sgpa", lambda r, d: torch.zeros(len(r))), precision="fp32")  # type: ignore[arg-type]
    det = nothing.detect(rgb, depth, INTRINSICS, roi)
    assert det.empty and len(det.sgpa_maps) == 12 and det.region_index is None


def test_without_fallback_the_two_step_commits_to_its_first_untried_region() -> None:
    """The paper's two-step (``first-region``): FRE-Net's first region, its best guess there when it
    has no good point, and in a scene where a pick in that region failed, FRE-Net's next region."""
    rgb, depth = _frame()
    roi = PixelBox(*BIN_BOX)
    regions = region_candidates(roi)
    fre = _Fixed("fre", lambda r, d: torch.linspace(0.9, 0.1, 12)[: len(r)])
    # SGPA-Net is unsure everywhere (no good point), surest at each region's centre. Patches may
    # come in chunks, so a patch's place is counted over the calls (each detection scores one region).
    calls: list[int] = []

    def sgpa_fn(r, d):
        start = sum(calls)
        calls.append(len(r))
        return torch.tensor([0.4 if (start + i) % 289 == 144 else 0.0 for i in range(len(r))])

    sgpa = _Fixed("sgpa", sgpa_fn)
    kw = dict(precision="fp32", max_slope_deg=None, max_obstacle_mm=None, max_planarity_mm=None,
              max_ring_gap_mm=None, floor_z=None, selection="kernel")  # fmt: skip
    first = make_detector(fre, sgpa, region_fallback=False, **kw)  # type: ignore[arg-type]
    frame = Frame(rgb, DepthImage.from_metres(depth), INTRINSICS, EXTRINSICS, 0)
    action = first(frame, roi, np.random.default_rng(0))
    assert action is not None and action.region_index == 0 and action.scores["best_guess"] == 1.0
    assert action.pixel == tuple(grid_points(regions[0])[144]) and list(first.last.sgpa_maps) == [0]
    # The pick failed at the first region's centre, which the second region overlaps too: the
    # third is the first that holds no failed pick.
    tried = [i for i, b in enumerate(regions) if b.contains(*action.pixel)]
    calls.clear()
    again = first(frame, roi, np.random.default_rng(0), exclude=(action.pixel,))
    assert again is not None and again.region_index == min(set(range(12)) - set(tried)) and len(tried) >= 2
    assert list(first.last.sgpa_maps) == [again.region_index]
    # With fallback the detector searches on instead: no region has a good point, so all 12.
    calls.clear()
    det = make_detector(fre, sgpa, **kw).detect(rgb, depth, INTRINSICS, roi)  # type: ignore[arg-type]
    assert det.empty and len(det.sgpa_maps) == 12


def test_a_chosen_point_without_depth_falls_back_to_the_next_region() -> None:
    # A real camera's hole (black or shiny surfaces): the first region's best point has no depth
    # reading within reach, so the detector must go on to the next regions, not fail. (Regions
    # overlap: the second region's best point lies in the first's hole too.)
    rgb, depth = _frame()
    roi = PixelBox(*BIN_BOX)
    first = region_candidates(roi)[0]
    depth = depth.copy()
    depth[first.v0 : first.v1, first.u0 : first.u1] = np.nan
    fre = _Fixed("fre", lambda r, d: torch.linspace(0.9, 0.1, 12)[: len(r)])
    sgpa = _Fixed("sgpa", lambda r, d: torch.full((len(r),), 0.9))
    det = make_detector(fre, sgpa, precision="fp32", max_slope_deg=None).detect(rgb, depth, INTRINSICS, roi)  # type: ignore[arg-type]
    assert det.region_index is not None and det.region_index > 0 and not det.empty
    assert not first.contains(*det.pixel)
    assert det.point is not None and np.isfinite(det.point).all()


def test_without_depth_is_where_pick_point_has_no_reading() -> None:
    rng = np.random.default_rng(0)
    depth = np.full((60, 80), 0.8, np.float32)
    for _ in range(12):  # holes of several sizes, some at the border
        v, u, r = rng.integers(0, 60), rng.integers(0, 80), rng.integers(1, 6)
        depth[max(v - r, 0) : v + r, max(u - r, 0) : u + r] = np.nan if rng.random() < 0.5 else 0.0
    points = np.stack([rng.integers(0, 80, 500), rng.integers(0, 60, 500)], axis=1)
    expected = [pick_point(depth, INTRINSICS, int(u), int(v)) is None for u, v in points]
    assert without_depth(depth, points).tolist() == expected
    assert 0 < sum(expected) < len(expected)


def test_a_hole_inside_the_best_region_keeps_the_pick_in_that_region() -> None:
    # The points without depth are ruled out like steep ones, so the region's other good points
    # stay available instead of the whole region being given up.
    rgb, depth = _frame()
    roi = PixelBox(*BIN_BOX)
    first = region_candidates(roi)[0]
    depth = depth.copy()
    cu, cv = (first.u0 + first.u1) // 2, (first.v0 + first.v1) // 2
    depth[cv - 20 : cv + 20, cu - 20 : cu + 20] = np.nan
    # SGPA-Net likes the hole best (it is white in the image), so without the rule it would choose there.
    rgb = rgb.copy()
    rgb[cv - 20 : cv + 20, cu - 20 : cu + 20] = 255
    fre = _Fixed("fre", lambda r, d: torch.linspace(0.9, 0.1, 12)[: len(r)])
    sgpa = _Fixed("sgpa", lambda r, d: 0.6 + 0.39 * (r.mean(dim=(1, 2, 3)) > 1.5).float())
    det = make_detector(fre, sgpa, precision="fp32", max_slope_deg=None).detect(rgb, depth, INTRINSICS, roi)  # type: ignore[arg-type]
    assert det.region_index == 0 and det.point is not None and np.isfinite(det.point).all()
    u, v = det.pixel
    assert not (abs(u - cu) < 18 and abs(v - cv) < 18)
    assert det.blocked_maps[0].reshape(-1)[144]  # the region's centre point lies in the hole


def test_detector_end_to_end_on_an_episode_frame(tmp_path) -> None:
    from suction_data.episode import read_episode

    path = write_synthetic_episode(tmp_path / "ep.mcap", 2, seed=5)
    frame = read_episode(path).attempts[0].frame
    det = make_detector(
        create_model("fre-tiny"), create_model("sgpa-tiny"), good_threshold=0.0, precision="fp32"
    )
    action = det(frame, PixelBox(*BIN_BOX), np.random.default_rng(0))
    assert action is not None and action.policy == "greedy"
    assert PixelBox(*BIN_BOX).contains(*action.pixel)
    assert action.region_index is not None and 0 <= action.scores["fre"] <= 1
    assert np.linalg.norm(action.normal) == pytest.approx(1.0, abs=1e-5)


def test_as_a_policy_it_still_picks_its_best_guess_unless_told_to_report_empty() -> None:
    from suction_data.episode import DepthImage, Frame
    from suction_data.synthetic import EXTRINSICS

    rgb, depth = _frame()
    frame = Frame(rgb, DepthImage.from_metres(depth), INTRINSICS, EXTRINSICS, 0)
    roi = PixelBox(*BIN_BOX)
    fre = _Fixed("fre", lambda r, d: torch.linspace(0.9, 0.1, 12)[: len(r)])
    calls = []

    def low(r, d):
        start = sum(calls)  # patches scored so far in this detection (they may come in chunks)
        calls.append(len(r))
        p = torch.full((len(r),), 0.1)
        at = 289 + 100 - start  # the most probable point, in the second region tried, still below 0.5
        if 0 <= at < len(r):
            p[at] = 0.3
        return p

    # floor_z=None: the point chosen here is bare floor, which the floor rule (tested below) rules
    # out; no slope or clearance rule either, so that every point is scored and found by its place
    # in the calls.
    guess = make_detector(fre, _Fixed("sgpa", low), precision="fp32", floor_z=None, max_slope_deg=None,  # type: ignore[arg-type]
                            max_obstacle_mm=None)  # fmt: skip
    action = guess(frame, roi, np.random.default_rng(0))
    assert (
        action is not None
        and action.scores["best_guess"] == 1.0
        and action.scores["sgpa"] == pytest.approx(0.3)
    )
    assert action.region_index == 1 and action.pixel == tuple(grid_points(region_candidates(roi)[1])[100])
    # A spot that failed in this unchanged scene is not chosen again.
    calls.clear()
    again = guess(frame, roi, np.random.default_rng(0), exclude=(action.pixel,))
    assert again is not None and again.pixel != action.pixel
    calls.clear()
    strict = make_detector(fre, _Fixed("sgpa", low), precision="fp32", best_guess=False)  # type: ignore[arg-type]
    assert strict(frame, roi, np.random.default_rng(0)) is None


def test_baseline_modes() -> None:
    from suction_train.detector import full_coverage_points

    rgb, depth = _frame()
    roi = PixelBox(*BIN_BOX)
    pts, shape = full_coverage_points(roi)
    assert shape[0] * shape[1] == len(pts) and all(roi.contains(u, v) for u, v in pts)
    assert abs(pts[1, 0] - pts[0, 0] - 100 / 17) <= 1
    sgpa = _Fixed("sgpa", lambda r, d: torch.linspace(0, 1, len(r)))
    full = make_detector(None, sgpa, mode="full-coverage", precision="fp32").detect(
        rgb, depth, INTRINSICS, roi
    )  # type: ignore[arg-type]
    assert full.pixel is not None and full.region_index is None and full.sgpa_maps[-1].shape == shape
    assert full.timings["fre"] == 0.0
    rand = make_detector(None, sgpa, mode="random-region", precision="fp32")  # type: ignore[arg-type]
    picked = {
        rand.detect(rgb, depth, INTRINSICS, roi, rng=np.random.default_rng(s)).region_index for s in range(8)
    }
    assert len(picked) > 1
    with pytest.raises(Exception, match="FRE model"):
        make_detector(None, sgpa, precision="fp32")  # type: ignore[arg-type]


def test_one_random_region_stays_in_its_region_where_random_regions_move_on() -> None:
    """The paper's baseline commits to the region it draws: no good point there gives its best
    guess there, and a region geometry rules out entirely gives a blind pick at its centre; the
    random-order baseline goes on to another region instead."""
    from suction_data.episode import DepthImage, Frame
    from suction_data.synthetic import EXTRINSICS

    rgb, depth = _frame()
    roi = PixelBox(*BIN_BOX)
    regions = region_candidates(roi)
    frame = Frame(rgb, DepthImage.from_metres(depth), INTRINSICS, EXTRINSICS, 0)
    # Good (0.9) only in the region at index 5: SGPA-Net says so by the patch's place in the bin.
    target = regions[5]
    seen: list[int] = []  # which region each SGPA-Net call scores: 5, or -1 for any other

    def only_in_five(r, d):
        return torch.full((len(r),), 0.9 if seen[-1] == 5 else 0.2)

    def score_points(det):
        inner = det.score_points

        def wrapped(rgb_, depth_, points):
            seen.append(5 if all(target.contains(*q) for q in points) else -1)
            return inner(rgb_, depth_, points)

        det.score_points = wrapped
        return det

    kw = dict(precision="fp32", max_slope_deg=None, max_obstacle_mm=None, max_planarity_mm=None,
              max_ring_gap_mm=None, floor_z=None)  # fmt: skip
    one = score_points(make_detector(None, _Fixed("sgpa", only_in_five), mode="one-random-region", **kw))  # type: ignore[arg-type]
    turn = score_points(make_detector(None, _Fixed("sgpa", only_in_five), mode="random-region", **kw))  # type: ignore[arg-type]
    for s in range(6):
        seen.clear()
        det = one.detect(rgb, depth, INTRINSICS, roi, rng=np.random.default_rng(s))
        assert len(det.sgpa_maps) == 1  # one region scored, whatever it held
        drawn = next(iter(det.sgpa_maps))
        assert det.empty == (drawn != 5)
        action = one(frame, roi, np.random.default_rng(s))
        assert action is not None and action.policy == "one-random-region" and action.region_index == drawn
        assert ("best_guess" in action.scores) == (drawn != 5)
        seen.clear()
        assert turn.detect(rgb, depth, INTRINSICS, roi, rng=np.random.default_rng(s)).region_index == 5

    # Every point ruled out (a slope of about 80 degrees everywhere): the random-order baseline
    # sees nothing pickable; the one-region baseline picks blind at its region's centre.
    steep_depth = (0.6 + 0.01 * np.arange(depth.shape[0], dtype=np.float32))[:, None] * np.ones_like(depth)
    steep = Frame(rgb, DepthImage.from_metres(steep_depth), INTRINSICS, EXTRINSICS, 0)
    kw["max_slope_deg"] = 40.0
    blind_one = make_detector(
        None, _Fixed("sgpa", lambda r, d: torch.full((len(r),), 0.9)), mode="one-random-region", **kw
    )  # type: ignore[arg-type]
    blind_turn = make_detector(
        None, _Fixed("sgpa", lambda r, d: torch.full((len(r),), 0.9)), mode="random-region", **kw
    )  # type: ignore[arg-type]
    assert blind_turn(steep, roi, np.random.default_rng(0)) is None
    action = blind_one(steep, roi, np.random.default_rng(0))
    assert action is not None and action.scores["blind"] == 1.0 and action.scores["best_guess"] == 1.0
    box = regions[action.region_index]
    assert (
        abs(action.pixel[0] - (box.u0 + box.u1) / 2) < 6 and abs(action.pixel[1] - (box.v0 + box.v1) / 2) < 6
    )
    # In this unchanged scene, a region where a pick failed is passed over for one where none did;
    # where a pick failed in every region, the draw stands and the failed spot is not taken again.
    again = blind_one(steep, roi, np.random.default_rng(0), exclude=(action.pixel,))
    assert again is not None and again.region_index != action.region_index and again.scores["blind"] == 1.0
    everywhere = (action.pixel, *(((b.u0 + b.u1) // 2, (b.v0 + b.v1) // 2) for b in regions))
    again = blind_one(steep, roi, np.random.default_rng(0), exclude=everywhere)
    assert again is not None and again.region_index == action.region_index and again.pixel != action.pixel
    # The whole bin has no regions to fall back between: no blind pick, and the setting reads as on.
    whole = make_detector(None, _Fixed("sgpa", lambda r, d: torch.full((len(r),), 0.9)), mode="full-coverage",
                            region_fallback=False, **kw)  # type: ignore[arg-type]  # fmt: skip
    assert whole.region_fallback and whole(steep, roi, np.random.default_rng(0)) is None
    # Random regions in turn without fallback are the one-region baseline, recorded as such.
    from suction_loop.evaluate import policy_identity

    no_turn = make_detector(None, _Fixed("sgpa", lambda r, d: torch.full((len(r),), 0.9)), mode="random-region",
                              region_fallback=False, **kw)  # type: ignore[arg-type]  # fmt: skip
    assert "no-fallback" in policy_identity(no_turn, "random-region").split()
    assert "no-fallback" not in policy_identity(blind_one, "one-random-region")


def test_detector_never_chooses_what_relabelling_calls_negative() -> None:
    """A point whose slope under the cup exceeds the relabelling threshold is not chosen, however
    probable SGPA-Net thinks it is."""
    rgb, depth = _frame()
    roi = PixelBox(*BIN_BOX)
    region = region_candidates(roi)[0]
    pts = grid_points(region)
    tilted = depth.copy()
    # A steep ramp under the first region's first rows of points.
    tilted[region.v0 : region.v0 + 20, region.u0 : region.u1] = (
        0.7
        + 0.02 * np.arange(region.u1 - region.u0, dtype=np.float32)[None, :] * 0
        + 0.01 * np.arange(20)[:, None]
    )
    fre = _Fixed("fre", lambda r, d: torch.linspace(0.9, 0.1, 12)[: len(r)])
    favour_first_row = _Fixed(
        "sgpa", lambda r, d: torch.cat([torch.full((17,), 0.99), torch.full((len(r) - 17,), 0.6)])
    )
    det = make_detector(fre, favour_first_row, precision="fp32")  # type: ignore[arg-type]
    steep = det.steep(tilted, INTRINSICS, pts)
    assert steep[:17].all() and not steep[17 * 8 : 17 * 9].all()
    chosen = det.detect(rgb, tilted, INTRINSICS, roi)
    assert chosen.pixel is not None and chosen.pixel[1] > pts[16, 1]
    off = make_detector(fre, favour_first_row, precision="fp32", max_slope_deg=None)  # type: ignore[arg-type]
    assert not off.steep(tilted, INTRINSICS, pts).any()


def test_tied_regions_are_tried_in_random_order() -> None:
    """An FRE-Net that says 1 for every region does not send every pick to the first region."""
    rgb, depth = _frame()
    roi = PixelBox(*BIN_BOX)
    flat = _Fixed("fre", lambda r, d: torch.ones(len(r)))
    sgpa = _Fixed("sgpa", lambda r, d: torch.full((len(r),), 0.9))
    det = make_detector(flat, sgpa, precision="fp32", max_slope_deg=None)  # type: ignore[arg-type]
    assert det.detect(rgb, depth, INTRINSICS, roi).region_index == 0  # no rng: stable order
    picked = {
        det.detect(rgb, depth, INTRINSICS, roi, rng=np.random.default_rng(s)).region_index for s in range(8)
    }
    assert len(picked) > 2
    ranked = _Fixed("fre", lambda r, d: torch.linspace(0.1, 0.9, 12)[: len(r)])
    det = make_detector(ranked, sgpa, precision="fp32", max_slope_deg=None)  # type: ignore[arg-type]
    assert {
        det.detect(rgb, depth, INTRINSICS, roi, rng=np.random.default_rng(s)).region_index for s in range(4)
    } == {11}


def test_points_ruled_out_by_geometry_are_not_scored() -> None:
    """SGPA-Net sees only the points the slope and floor rules allow; the others are 0 in the map,
    in the two-step detector and over the whole bin alike."""
    from suction_data.synthetic import EXTRINSICS

    rgb, depth = _frame()
    roi = PixelBox(*BIN_BOX)
    fre = _Fixed("fre", lambda r, d: torch.linspace(0.9, 0.1, 12)[: len(r)])
    seen: list[int] = []

    def count(r, d):
        seen.append(len(r))
        return torch.full((len(r),), 0.7)

    det = make_detector(fre, _Fixed("sgpa", count), precision="fp32")  # type: ignore[arg-type]
    found = det.detect(rgb, depth, INTRINSICS, roi, extrinsics=EXTRINSICS)
    blocked = found.blocked_maps[0]
    assert found.region_index == 0 and 0 < blocked.sum() < blocked.size
    assert sum(seen) == (~blocked).sum()
    assert (found.sgpa_maps[0][blocked] == 0).all() and (found.sgpa_maps[0][~blocked] == pytest.approx(0.7))
    seen.clear()
    full = make_detector(None, _Fixed("sgpa", count), mode="full-coverage", precision="fp32")  # type: ignore[arg-type]
    whole = full.detect(rgb, depth, INTRINSICS, roi, extrinsics=EXTRINSICS)
    assert sum(seen) == (~whole.blocked_maps[-1]).sum() < whole.blocked_maps[-1].size


def test_bf16_inference_agrees_with_fp32_and_leaves_the_model_alone() -> None:
    torch.manual_seed(0)
    model = create_model("sgpa-tiny").eval()
    rng = np.random.default_rng(0)
    x_rgb = rng.normal(size=(64, 3, 32, 32)).astype(np.float32)
    x_depth = rng.normal(size=(64, 1, 32, 32)).astype(np.float32)
    fp32 = InferenceNet(model, runtime("fp32", "cpu"))(x_rgb, x_depth)
    bf16_net = InferenceNet(model, runtime("bf16", "cpu"))
    bf16 = bf16_net(x_rgb, x_depth)
    assert bf16.dtype == np.float32 and bf16.shape == (64,)
    assert np.abs(bf16 - fp32).max() < 0.02
    assert next(bf16_net.model.parameters()).dtype == torch.bfloat16
    assert all(p.dtype == torch.float32 for p in model.parameters())


def test_inference_in_chunks_gives_each_patch_its_own_score() -> None:
    """A call larger than ``max_batch`` runs in chunks (the last one short) and returns one score
    per patch, in order, as one whole batch would."""
    torch.manual_seed(0)
    model = create_model("sgpa-tiny").eval()
    rng = np.random.default_rng(3)
    x_rgb = rng.normal(size=(70, 3, 32, 32)).astype(np.float32)
    x_depth = rng.normal(size=(70, 1, 32, 32)).astype(np.float32)
    rt = runtime("fp32", "cpu")
    whole = InferenceNet(model, rt, max_batch=1000)(x_rgb, x_depth)
    chunked = InferenceNet(model, rt, max_batch=16)(x_rgb, x_depth)
    assert chunked.shape == (70,) and np.allclose(chunked, whole, atol=1e-6)
    assert np.allclose(
        InferenceNet(model, rt, max_batch=16)(x_rgb[::-1], x_depth[::-1]), whole[::-1], atol=1e-6
    )
    assert InferenceNet(model, rt).max_batch == 128
    with pytest.raises(ValueError, match="max_batch"):
        InferenceNet(model, rt, max_batch=0)


@pytest.mark.slow
def test_compiled_inference_agrees_with_eager() -> None:
    torch.manual_seed(0)
    model = create_model("sgpa-tiny")
    rng = np.random.default_rng(1)
    x_rgb = rng.normal(size=(16, 3, 32, 32)).astype(np.float32)
    x_depth = rng.normal(size=(16, 1, 32, 32)).astype(np.float32)
    rt = runtime("fp32", "cpu")
    eager = InferenceNet(model, rt)(x_rgb, x_depth)
    compiled = InferenceNet(model, rt, compile=True)(x_rgb, x_depth)
    assert np.allclose(eager, compiled, atol=1e-4)


def test_compiled_inference_runs_a_few_batch_sizes(monkeypatch: pytest.MonkeyPatch) -> None:
    """A compiled network sees only padded power-of-two batches (it is specialised to each size),
    and each patch still gets its own score."""
    shapes: list[int] = []

    def recording_compile(fn, **kw):
        def run(r, d):
            shapes.append(len(r))
            return fn(r, d)

        return run

    monkeypatch.setattr(torch, "compile", recording_compile)
    torch.manual_seed(0)
    model = create_model("sgpa-tiny").eval()
    rt = runtime("fp32", "cpu")
    rng = np.random.default_rng(2)
    x_rgb = rng.normal(size=(300, 3, 32, 32)).astype(np.float32)
    x_depth = rng.normal(size=(300, 1, 32, 32)).astype(np.float32)
    eager = InferenceNet(model, rt)
    compiled = InferenceNet(model, rt, compile=True)
    for n in (1, 5, 17, 40, 100, 129, 300):
        assert np.allclose(compiled(x_rgb[:n], x_depth[:n]), eager(x_rgb[:n], x_depth[:n]), atol=1e-6)
    assert set(shapes) <= {16, 32, 64, 128} and max(shapes) == 128
    assert compiled_batch(3, 128) == 16 and compiled_batch(100, 128) == 128 and compiled_batch(5, 4) == 5


def test_a_failed_compile_falls_back_to_eager(monkeypatch: pytest.MonkeyPatch) -> None:
    def broken_compile(fn, **kw):
        def run(*a):
            raise RuntimeError("no C++ compiler")

        return run

    monkeypatch.setattr(torch, "compile", broken_compile)
    model = create_model("sgpa-tiny")
    x_rgb = np.zeros((4, 3, 32, 32), np.float32)
    x_depth = np.zeros((4, 1, 32, 32), np.float32)
    net = InferenceNet(model, runtime("fp32", "cpu"), compile=True)
    with pytest.warns(RuntimeWarning, match="no C\\+\\+ compiler"):
        out = net(x_rgb, x_depth)
    assert out.shape == (4,) and np.allclose(out, InferenceNet(model, runtime("fp32", "cpu"))(x_rgb, x_depth))


def test_detector_never_chooses_the_bare_floor_when_it_knows_the_camera_pose() -> None:
    """With the camera's pose, points at the floor's height are ruled out, whatever SGPA-Net says
    of them; without it (or with ``floor_z=None``) the network alone decides."""
    from suction_data.episode.records import DepthImage, Frame
    from suction_data.synthetic import EXTRINSICS

    rgb, depth, ids = synthetic_scene(np.random.default_rng(3), n_boxes=4)
    roi = PixelBox(*BIN_BOX)
    fre = _Fixed("fre", lambda r, d: torch.linspace(0.9, 0.1, 12)[: len(r)])
    everything_good = _Fixed("sgpa", lambda r, d: torch.full((len(r),), 0.99))
    det = make_detector(fre, everything_good, precision="fp32")  # type: ignore[arg-type]
    pts = np.concatenate([grid_points(r) for r in region_candidates(roi)])
    floor = det.on_floor(depth, INTRINSICS, EXTRINSICS, pts)
    assert np.array_equal(floor, ids[pts[:, 1], pts[:, 0]] == 0) and floor.any() and not floor.all()
    assert not det.on_floor(depth, INTRINSICS, None, pts).any()
    unaware = make_detector(fre, everything_good, precision="fp32", floor_z=None)  # type: ignore[arg-type]
    assert not unaware.on_floor(depth, INTRINSICS, EXTRINSICS, pts).any()
    blind = unaware.detect(rgb, depth, INTRINSICS, roi, extrinsics=EXTRINSICS).pixel
    chosen = det.detect(rgb, depth, INTRINSICS, roi, extrinsics=EXTRINSICS)
    assert chosen.pixel is not None and ids[chosen.pixel[1], chosen.pixel[0]] != 0
    assert blind is not None and ids[blind[1], blind[0]] == 0  # the network alone takes the floor
    for index, blocked in chosen.blocked_maps.items():
        assert not chosen.good_maps[index][blocked].any()
    # An empty bin is reported empty, and the best guess never picks the floor either.
    bare = depth.copy()
    bare[roi.v0 : roi.v1, roi.u0 : roi.u1] = 0.8
    frame = Frame(rgb, DepthImage.from_metres(bare), INTRINSICS, EXTRINSICS, 0)
    assert det(frame, roi, np.random.default_rng(0)) is None
    assert det.last is not None and det.last.empty and len(det.last.sgpa_maps) == 12


@pytest.mark.parametrize("name", ["sgpa-compact", "fre-compact", "sgpa-tiny"])
def test_inference_folding_computes_the_same_function(name: str) -> None:
    """Batch norms folded into convolutions: same outputs, no batch norm left, every other
    layer where it was, the trained model untouched."""
    from suction_train.inference import fold_for_inference

    torch.manual_seed(0)
    model = create_model(name).eval()
    for m in model.modules():  # trained-looking statistics, so that folding has work to do
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.uniform_(-0.2, 0.2)
    size = model.spec.input_size
    rgb, depth = torch.randn(8, 3, size, size), torch.randn(8, 1, size, size)
    folded = fold_for_inference(model)
    with torch.inference_mode():
        assert torch.allclose(folded(rgb, depth), model(rgb, depth), atol=1e-5)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
    has_bn = name != "sgpa-tiny"  # the tiny trunk has no batch norm: nothing to fold
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules()) == has_bn
    kinds = [type(m).__name__ for m in folded.rgb]
    assert kinds == [type(m).__name__ for m in model.rgb if not isinstance(m, torch.nn.BatchNorm2d)]


def _box_scene():
    """A red 110 x 80 px box top 10 cm above a grey floor, straddling the bin's upper-left regions."""
    rgb = np.full((480, 640, 3), 60, np.uint8)
    depth = np.full((480, 640), 0.70, np.float32)
    u0, v0, u1, v1 = 200, 150, 310, 230
    rgb[v0:v1, u0:u1] = (230, 20, 20)
    depth[v0:v1, u0:u1] = 0.60
    return rgb, depth, ((u0 + u1 - 1) / 2, (v0 + v1 - 1) / 2)


def test_surface_centre_moves_to_the_good_point_nearest_the_face_centre() -> None:
    from suction_train.selection import surface_centre

    _, depth, (cu, cv) = _box_scene()
    candidates = np.array([[205, 155], [240, 180], [300, 225], [400, 300]])  # the last is floor
    assert surface_centre(depth, (205, 155), candidates) == 1
    # On the floor (one big surface) there is no centre to aim at: the choice stays.
    assert surface_centre(depth, (400, 300), candidates) is None
    assert surface_centre(depth, (400, 300), candidates, max_area_px=10**6) == 3
    # Missing depth at the chosen point, or no candidate on its surface: the choice stays.
    holed = depth.copy()
    holed[155, 205] = np.nan
    assert surface_centre(holed, (205, 155), candidates) is None
    assert surface_centre(depth, (205, 155), candidates[3:]) is None
    assert np.hypot(*(candidates[1] - (cu, cv))) < np.hypot(*(candidates[0] - (cu, cv)))


def test_detector_with_surface_centre_selection_picks_nearer_the_box_centre() -> None:
    """The network calls every red point good. The kernel E takes the centre of the good area the
    region sees; surface-centre takes, among the region's good points, the one nearest the centre
    of the whole face, which the region cuts."""
    rgb, depth, (cu, cv) = _box_scene()
    roi = PixelBox(*BIN_BOX)
    fre = _Fixed("fre", lambda r, d: torch.linspace(0.9, 0.1, 12)[: len(r)])
    red = _Fixed("sgpa", lambda r, d: torch.where(r[:, 0, 16, 16] > 1.0, 0.9, 0.1))
    picks = {}
    default = make_detector(fre, red, precision="fp32")  # type: ignore[arg-type]
    assert (default.selection, default.rules.max_slope_deg) == ("surface-centre", 40.0)
    for selection in ("kernel", "surface-centre"):
        det = make_detector(fre, red, precision="fp32", floor_z=None, selection=selection)  # type: ignore[arg-type]
        d = det.detect(rgb, depth, INTRINSICS, roi)
        assert d.region_index == 0 and d.pixel is not None
        assert 200 <= d.pixel[0] < 310 and 150 <= d.pixel[1] < 230  # on the box either way
        picks[selection] = np.hypot(d.pixel[0] - cu, d.pixel[1] - cv)
    assert picks["surface-centre"] < picks["kernel"]
    with pytest.raises(Exception, match="detector selection"):
        make_detector(fre, red, precision="fp32", selection="centre")  # type: ignore[arg-type]


def test_surface_centre_looks_past_the_region_edge_for_the_face_centre() -> None:
    """A face the first region cuts at u = 270. Kept inside the region, the centre is the region's
    edge nearest it; past the edge, the pick is the good point nearest the face's centre (which
    SGPA-Net scored too), still credited to the region FRE-Net chose. Only good points qualify:
    where the network calls the far part of the face bad, the pick stops where the good part ends;
    and an excluded pixel (a failure there) is not chosen again."""
    rgb = np.full((480, 640, 3), 60, np.uint8)
    depth = np.full((480, 640), 0.70, np.float32)
    u0, v0, u1, v1 = 240, 150, 380, 230
    rgb[v0:v1, u0:u1] = (230, 20, 20)
    depth[v0:v1, u0:u1] = 0.60
    centre = np.array([(u0 + u1 - 1) / 2, (v0 + v1 - 1) / 2])
    roi = PixelBox(*BIN_BOX)
    assert region_candidates(roi)[0].u1 == 270
    fre = _Fixed("fre", lambda r, d: torch.linspace(0.9, 0.1, 12)[: len(r)])
    red = _Fixed("sgpa", lambda r, d: torch.where(r[:, 0, 16, 16] > 1.0, 0.9, 0.1))

    def pick(selection: str, image: np.ndarray = rgb, exclude=()):  # type: ignore[no-untyped-def]
        det = make_detector(fre, red, precision="fp32", floor_z=None, selection=selection)  # type: ignore[arg-type]
        d = det.detect(image, depth, INTRINSICS, roi, exclude)
        assert d.region_index == 0 and d.pixel is not None
        return d

    inside, past = pick("surface-centre-in-region"), pick("surface-centre")
    assert 260 <= inside.pixel[0] < 270 and "past_edge" not in inside.scores
    assert np.hypot(*(np.array(past.pixel) - centre)) < 6 and past.scores["past_edge"] == 1.0
    assert past.scores["sgpa"] == pytest.approx(0.9) and past.scores["fre"] == pytest.approx(0.9)
    assert past.point is not None and past.normal is not None
    half_bad = rgb.copy()
    half_bad[v0:v1, 300:u1] = (20, 200, 20)  # the same face in depth; the network calls it bad
    stopped = pick("surface-centre", half_bad)
    assert 290 <= stopped.pixel[0] < 300, stopped.pixel
    again = pick("surface-centre", rgb, (past.pixel,))
    assert np.hypot(*(np.array(again.pixel) - past.pixel)) > 8 and again.pixel[0] >= 270


def test_top_regions_picks_in_the_best_of_fres_first_k_regions() -> None:
    """With ``top_regions=K`` SGPA-Net scores FRE-Net's first K regions and the pick goes to the
    one with the best kernel score; regions without a good point still fall back in FRE order."""
    rgb, depth = _frame()
    roi = PixelBox(*BIN_BOX)
    fre = _Fixed("fre", lambda r, d: torch.linspace(0.9, 0.1, 12)[: len(r)])
    block = {r * 17 + c for r in range(7, 10) for c in range(7, 10)}
    wide = {r * 17 + c for r in range(6, 11) for c in range(6, 11)}
    # Good points by the order regions are scored in (FRE-Net's): one lone point, a 3 x 3 block,
    # a 5 x 5 block (the kernel's size); then, for the fallback case, nothing until the fourth.
    layouts = {"ranked": [{144}, block, wide], "fallback": [set(), set(), set(), block], "tied": [wide, wide]}
    # Two areas that both fill the kernel tie on its score: the more probable one wins, as over the
    # whole bin.
    sure = {("tied", 1): 0.95}

    def run(layout: str, k: int) -> tuple[int | None, int]:
        calls: list[int] = []

        def sgpa_fn(r, d):
            start = sum(calls)
            calls.append(len(r))
            p = torch.zeros(len(r))
            for j in range(len(r)):
                region, point = divmod(start + j, 289)
                if region < len(layouts[layout]) and point in layouts[layout][region]:
                    p[j] = sure.get((layout, region), 0.9)
            return p

        det = make_detector(fre, _Fixed("sgpa", sgpa_fn), precision="fp32", max_slope_deg=None,  # type: ignore[arg-type]
                              max_obstacle_mm=None, selection="kernel",
                              top_regions=k).detect(rgb, depth, INTRINSICS, roi)  # fmt: skip
        return det.region_index, sum(calls) // 289

    assert run("ranked", 1) == (0, 1)  # the paper's: FRE-Net's first region, whatever its points
    assert run("ranked", 2) == (1, 2)
    assert run("ranked", 3) == (2, 3)
    assert run("fallback", 2) == (3, 4)
    assert run("tied", 1) == (0, 1) and run("tied", 2) == (1, 2)
    with pytest.raises(Exception, match="top_regions"):
        make_detector(fre, fre, precision="fp32", top_regions=0)  # type: ignore[arg-type]


def test_covered_edge_reads_how_much_of_a_face_runs_on_under_something_above_it() -> None:
    from suction_train.selection import covered_edge, surface_extent

    _, depth, (cu, cv) = _box_scene()
    face, _ = surface_extent(depth, (int(cu), int(cv)))
    assert covered_edge(depth, face) == 0.0  # a box top on the floor: every side drops away
    # A slab 2 cm above the box lies across its right third, which it hides: the seen face now ends
    # under it along one short side of four.
    covered = depth.copy()
    covered[140:240, 275:330] = 0.58
    seen, _ = surface_extent(covered, (int(cu) - 20, int(cv)))
    share = covered_edge(covered, seen)
    assert 0.15 < share < 0.35
    # A rise under the 5 mm step is the same face's texture, not a neighbour; missing depth counts for nothing.
    low = depth.copy()
    low[140:240, 275:330] = 0.598
    assert covered_edge(low, surface_extent(low, (int(cu) - 20, int(cv)))[0]) < 0.05
    holed = covered.copy()
    holed[140:240, 275:330] = np.nan
    assert covered_edge(holed, surface_extent(holed, (int(cu) - 20, int(cv)))[0]) == 0.0
    # Buried on three sides of four: most of the outline.
    deep = depth.copy()
    deep[140:240, 190:320] = 0.55
    deep[150:230, 200:310] = 0.60
    deep[150:230, 200:205] = 0.70  # the left side drops away to the floor
    assert covered_edge(deep, surface_extent(deep, (int(cu), int(cv)))[0]) > 0.6


def test_detector_passes_over_a_covered_face_for_an_open_one() -> None:
    """SGPA-Net calls both box tops good; the kernel E prefers the larger, which slabs above it
    cover on three sides. With the rule the open one is taken; without it the covered one."""
    rgb = np.full((480, 640, 3), 60, np.uint8)
    depth = np.full((480, 640), 0.70, np.float32)
    roi = PixelBox(*BIN_BOX)
    first = region_candidates(roi)[0]
    u0, v0 = first.u0, first.v0
    depth[v0 + 15 : v0 + 85, u0 + 5 : u0 + 50] = 0.55  # the slabs...
    depth[v0 + 30 : v0 + 75, u0 + 5 : u0 + 40] = 0.60  # ...around the larger box top
    depth[v0 + 30 : v0 + 75, u0 + 5 : u0 + 8] = 0.70  # whose left side drops to the floor
    depth[v0 + 30 : v0 + 60, u0 + 60 : u0 + 85] = 0.60  # the smaller, open box top

    def on_box_tops(det: TwoStepDetector) -> TwoStepDetector:
        det.score_points = lambda rgb_, depth_, points: np.where(  # type: ignore[method-assign]
            np.isclose(depth_[points[:, 1], points[:, 0]], 0.60), 0.9, 0.1
        ).astype(np.float32)
        return det

    fre = _Fixed("fre", lambda r, d: torch.linspace(0.9, 0.1, 12)[: len(r)])
    sgpa = _Fixed("sgpa", lambda r, d: torch.zeros(len(r)))
    kw = dict(precision="fp32", floor_z=None, max_obstacle_mm=None, max_planarity_mm=None, max_ring_gap_mm=None,
              selection="kernel")  # fmt: skip
    plain = on_box_tops(make_detector(fre, sgpa, max_covered_edge=None, **kw))  # type: ignore[arg-type]
    ruled = on_box_tops(make_detector(fre, sgpa, **kw))  # type: ignore[arg-type]
    a = plain.detect(rgb, depth, INTRINSICS, roi)
    b = ruled.detect(rgb, depth, INTRINSICS, roi)
    assert a.region_index == b.region_index == 0 and "covered_edge" not in a.scores
    assert u0 + 8 <= a.pixel[0] < u0 + 40  # the larger, covered top
    assert u0 + 60 <= b.pixel[0] < u0 + 85 and b.scores["covered_edge"] <= 0.4  # the open one
    covered = b.good_maps[0].reshape(-1)[(grid_points(first)[:, 0] < u0 + 40)]
    assert not covered.any()  # the covered face's points are out of the good map
    with pytest.raises(Exception, match="max_covered_edge"):
        make_detector(fre, sgpa, max_covered_edge=1.5, precision="fp32")  # type: ignore[arg-type]


def test_the_rules_judge_the_cup_that_picks() -> None:
    # The detector judges for the cup it is given (an episode's, a calibration's), not 20 mm always.
    fre, sgpa = create_model("fre-tiny"), create_model("sgpa-tiny")
    assert make_detector(fre, sgpa).rules.cup_diameter_mm == 20.0
    wide = make_detector(fre, sgpa, cup_diameter_mm=30.0)
    assert wide.rules.cup_diameter_mm == 30.0 and wide.config.rules.cup_diameter_mm == 20.0
    with pytest.raises(Exception, match="cup_diameter_mm must be positive"):
        make_detector(fre, sgpa, cup_diameter_mm=-1.0)


def test_the_kernel_on_probabilities_prefers_the_surer_of_two_good_areas() -> None:
    from suction_train.detector_config import DetectorConfig

    good = np.zeros((17, 17), np.uint8)
    prob = np.zeros((17, 17), np.float32)
    good[2:9, 2:9], prob[2:9, 2:9] = 1, 0.55  # a large area, barely good
    good[11:15, 11:15], prob[11:15, 11:15] = 1, 0.99  # a smaller one the network is sure of
    row, col = select_point(good, prob, KERNEL_SYMMETRIC)  # type: ignore[misc]
    assert 3 <= row <= 7 and 3 <= col <= 7  # the paper's: inside the larger area
    row, col = select_point(good, prob, KERNEL_SYMMETRIC, on_probability=True)  # type: ignore[misc]
    assert 11 <= row < 15 and 11 <= col < 15
    weighted = selection_map(good, KERNEL_SYMMETRIC, prob)
    assert (weighted[good == 0] == 0).all() and weighted.max() > 0
    with pytest.raises(Exception, match="kernel_input"):
        DetectorConfig(kernel_input="logits")
