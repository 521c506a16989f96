"""The fully convolutional SGPA-Net: its slope input, one pass over a window equal to its patches,
the detector's dense scoring, and training it from a dataset."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from helpers import make_detector, trained_looking
from suction_data.dataset import build_dataset
from suction_data.dataset.fre import patches_at
from suction_data.dataset.normalize import GRADIENT_SCALE_M, depth_gradient_input, rgb_input
from suction_data.geometry import PixelBox, grid_points, region_candidates
from suction_data.synthetic import BIN_BOX, synthetic_scene, write_synthetic_episode
from suction_train.checkpoint import load_run
from suction_train.config import preset
from suction_train.dense_scoring import dense_windows
from suction_train.errors import TrainError
from suction_train.models import DENSE_STRIDE, DenseSGPANet, create_model
from suction_train.train import train


def _scene_with_holes(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rgb, depth = synthetic_scene(np.random.default_rng(seed))[:2]
    depth = depth.astype(np.float32).copy()
    depth[120:128, 230:260] = np.nan  # a hole, as a real camera leaves at edges
    depth[200:203, 300:302] = 0
    return rgb, depth


def test_slope_input_reads_neighbours_only() -> None:
    ramp = np.tile(1.0 - 0.001 * np.arange(40, dtype=np.float32), (40, 1))  # 1 mm nearer per column
    ramp[10, 10] = np.nan
    x = depth_gradient_input(ramp[None])[0]
    assert x.shape == (3, 40, 40)
    assert x[0, 0, 0] == pytest.approx(0.001 / GRADIENT_SCALE_M, rel=1e-4)
    assert (x[0, :, -1] == 0).all() and (x[1, -1, :] == 0).all()  # no neighbour past the edge
    assert x[0, 10, 9] == 0 and x[0, 10, 10] == 0 and x[1, 9, 10] == 0  # either side missing
    assert x[2, 10, 10] == 1 and x[2].sum() == 1
    assert (x[1] == 0).all()  # the ramp is flat down the rows
    step = np.full((8, 8), 1.0, np.float32)
    step[:, 4:] = 0.9  # a 10 cm edge saturates
    assert depth_gradient_input(step[None])[0, 0, 0, 3] == 1.0
    # A patch's input is the frame's input cut out (except its last row and column).
    _, depth = _scene_with_holes()
    whole = depth_gradient_input(depth[None])[0]
    patch = depth_gradient_input(depth[None, 110:142, 220:252])[0]
    assert np.array_equal(patch[:, :-1, :-1], whole[:, 110:141, 220:251])


@pytest.mark.parametrize(("name", "w"), [("sgpa-dense", 32), ("sgpa-dense-wide", 64)])
def test_one_pass_over_a_window_gives_every_point_its_patch_score(name: str, w: int) -> None:
    model = trained_looking(create_model(name))
    assert isinstance(model, DenseSGPANet) and model.window == w
    rgb, depth = _scene_with_holes()
    n = 6
    side = DENSE_STRIDE * (n - 1) + w
    v0, u0 = 100 - w // 2 + 16, 210 - w // 2 + 16  # the window's corner: the same points for both
    with torch.inference_mode():
        window = model.score_map(
            torch.from_numpy(rgb_input(rgb[None, v0 : v0 + side, u0 : u0 + side])),
            torch.from_numpy(depth_gradient_input(depth[None, v0 : v0 + side, u0 : u0 + side])),
        )[0].numpy()
        assert window.shape == (2, n, n)
        centres = np.array([(u0 + w // 2 + DENSE_STRIDE * j, v0 + w // 2 + DENSE_STRIDE * i)
                            for i in range(n) for j in range(n)])  # fmt: skip
        p_rgb, p_depth = patches_at(rgb, depth, centres, w)
        patches = model(torch.from_numpy(rgb_input(p_rgb)), torch.from_numpy(depth_gradient_input(p_depth)))
    logits = window.reshape(2, -1).T
    assert logits.std(axis=0).min() > 0.01  # the outputs differ from point to point, by far more than atol
    np.testing.assert_allclose(logits, patches.numpy(), rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize(("grid", "name"), [(25, "sgpa-dense"), (17, "sgpa-dense"), (25, "sgpa-dense-wide")])
def test_dense_scoring_in_the_detector_equals_scoring_patches(grid: int, name: str) -> None:
    sgpa = trained_looking(create_model(name))
    det = make_detector(create_model("fre-tiny"), sgpa, grid=grid, precision="fp32")
    rgb, depth = _scene_with_holes()
    regions = region_candidates(PixelBox(*BIN_BOX))
    # A region's grid, a scatter of the full-coverage points, and points at the image's corner.
    points = np.concatenate([grid_points(regions[0], grid), grid_points(regions[7], grid)[::3], [[0, 0], [639, 479]]])
    dense = det.score_points(rgb, depth, points)
    det.stride = None  # every point as its own patch
    np.testing.assert_allclose(dense, det.score_points(rgb, depth, points), atol=1e-5)
    windows = dense_windows(grid_points(regions[0], grid), DENSE_STRIDE)
    if grid == 25:  # the points lie on the network's stride: one pass for the region
        assert len(windows) == 1 and len(windows[0][0]) == 625
    else:  # the paper's points fall on 16 lattices of the stride, each its own window
        assert len(windows) == 16 and sum(len(w[0]) for w in windows) == 17 * 17
    # Points far apart on one lattice cost less as patches than as the window that holds them.
    assert dense_windows(np.array([[20, 20], [400, 20], [20, 300]]), DENSE_STRIDE) == []


def test_a_dense_detector_picks_where_its_patches_say(tmp_path: Path) -> None:
    sgpa = trained_looking(create_model("sgpa-dense"))
    rgb, depth = _scene_with_holes()
    from suction_data.synthetic import INTRINSICS

    det = make_detector(create_model("fre-tiny"), sgpa, grid=25, precision="fp32", good_threshold=0.5)
    found = det.detect(rgb, depth, INTRINSICS, PixelBox(*BIN_BOX))
    det.stride = None
    again = det.detect(rgb, depth, INTRINSICS, PixelBox(*BIN_BOX))
    assert found.pixel == again.pixel and found.region_index == again.region_index
    index = next(iter(found.sgpa_maps))
    assert found.sgpa_maps[index].shape == (25, 25)


def test_the_dense_network_needs_patches_of_its_window() -> None:
    with pytest.raises(TrainError, match="at least 32 px"):
        create_model("sgpa-dense", input_size=24)
    assert create_model("sgpa-dense", input_size=48)(torch.zeros(2, 3, 48, 48), torch.zeros(2, 3, 48, 48)).shape == (2, 2)
    with pytest.raises(TrainError, match="patch_size=64"):
        create_model("sgpa-dense-wide", input_size=32)
    from suction_train.dense_scoring import score_at
    from suction_train.inference import InferenceNet
    from suction_train.train import runtime

    net = InferenceNet(create_model("sgpa-dense-wide").eval(), runtime("fp32"))
    rgb, depth = _scene_with_holes()
    with pytest.raises(TrainError, match="64 px patches, and these are 32 px"):
        score_at(net, rgb, depth, np.array([[300, 200]]), patch=32, stride=4, depth_input="gradient", window=64)


@pytest.mark.filterwarnings("ignore::suction_train.train.NoValidationWarning")
def test_it_trains_from_a_dataset_and_loads_back(tmp_path: Path) -> None:
    eps = [write_synthetic_episode(tmp_path / "eps" / f"ep-{i}.mcap", 8, seed=300 + i) for i in range(3)]
    build_dataset(eps, tmp_path / "ds")
    config = preset("smoke", "sgpa", model="sgpa-dense", epochs=1, batch_size=32)
    train(tmp_path / "ds", tmp_path / "run", config, preset="smoke")
    model, cfg = load_run(tmp_path / "run")
    assert cfg["model"]["name"] == "sgpa-dense" and isinstance(model, DenseSGPANet)
    det = make_detector(create_model("fre-tiny"), model, grid=25, precision="fp32")
    rgb, depth = _scene_with_holes()
    p = det.score_points(rgb, depth, grid_points(region_candidates(PixelBox(*BIN_BOX))[3], 25))
    assert p.shape == (625,) and ((p >= 0) & (p <= 1)).all()
    # The FRE labeller's scorer gives the crop's points in windows what their patches give, and
    # labels regions through them: the same labels as from the patches.
    from suction_data.dataset.fre import PointScorer, cut_frame, score_regions
    from suction_train.scorer import SGPAScorer

    scorer = SGPAScorer(tmp_path / "run", precision="fp32")
    assert isinstance(scorer, PointScorer)
    roi = PixelBox(*BIN_BOX)
    crop = cut_frame(rgb, depth, roi, 32)
    regions = region_candidates(roi)
    labelled = score_regions(crop, crop.depth, regions, scorer, grid=25, patch=32, good_threshold=0.5)

    class Patches:  # the same network, given patches only
        id = scorer.id

        def __call__(self, r: np.ndarray, d: np.ndarray) -> np.ndarray:
            return scorer(r, d)

    by_patch = score_regions(crop, crop.depth, regions, Patches(), grid=25, patch=32, good_threshold=0.5)
    for a, b in zip(labelled, by_patch, strict=True):
        assert np.allclose(a, b, atol=1e-4, equal_nan=True)


def test_an_evaluation_records_the_grid_and_kernel() -> None:
    from suction_loop.evaluate import policy_identity

    sgpa = create_model("sgpa-dense")
    assert "grid=25" in policy_identity(make_detector(create_model("fre-tiny"), sgpa, grid=25), "two-step").split()
    assert "grid=" not in policy_identity(make_detector(create_model("fre-tiny"), sgpa), "two-step")
    point = make_detector(create_model("fre-tiny"), sgpa, kernel="point")
    assert "kernel=point" in policy_identity(point, "two-step").split()
    assert "kernel=" not in policy_identity(make_detector(create_model("fre-tiny"), sgpa), "two-step")
