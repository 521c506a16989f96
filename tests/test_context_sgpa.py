"""The context SGPA-Net: it starts as the dense network it grows from, its scores of a frame are read
between its outputs, and the detector scores each frame once."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from helpers import make_detector, trained_looking
from suction_data.dataset import build_dataset
from suction_data.dataset.normalize import depth_gradient_input, rgb_input
from suction_data.geometry import PixelBox, grid_points, region_candidates
from suction_data.synthetic import BIN_BOX, INTRINSICS, synthetic_scene, write_synthetic_episode
from suction_train.config import preset
from suction_train.dense_scoring import CONTEXT_MARGIN, FrameScores, bilinear, bin_box, crop_frame, frame_box
from suction_train.errors import CheckpointError, TrainError
from suction_train.inference import InferenceNet
from suction_train.models import DENSE_STRIDE, ContextSGPANet, create_model
from suction_train.train import runtime, train


def _frame() -> tuple[np.ndarray, np.ndarray]:
    rgb, depth = synthetic_scene(np.random.default_rng(3))[:2]
    return rgb, depth.astype(np.float32)


def test_a_context_network_starts_as_its_dense_network_and_then_sees_further() -> None:
    dense = trained_looking(create_model("sgpa-dense"))
    model = create_model("sgpa-dense-context").eval()
    assert isinstance(model, ContextSGPANet)
    model.load_state_dict(ContextSGPANet.from_dense(dense.state_dict(), model))
    rgb, depth = _frame()
    x = (torch.from_numpy(rgb_input(rgb[None, 100:324, 150:470])), torch.from_numpy(depth_gradient_input(depth[None, 100:324, 150:470])))
    with torch.inference_mode():
        np.testing.assert_allclose(model.score_map(*x).numpy(), dense.score_map(*x).numpy(), atol=1e-5)
        # Once the head reads the context, a change far outside a point's window changes its score.
        torch.nn.init.normal_(model.head[0].weight, 0, 0.1)
        before = model.score_map(*x)[0, :, 5, 5]
        far = x[1].clone()
        far[..., 90:, 120:] = 0.5  # 50 px and more from the point: outside its window
        after = model.score_map(x[0], far)[0, :, 5, 5]
        near_dense = dense.score_map(x[0], far)[0, :, 5, 5]
    assert not torch.allclose(before, after, atol=1e-4)
    assert torch.allclose(dense.score_map(*x)[0, :, 5, 5], near_dense)  # the dense one cannot see it


def test_dense_weights_that_do_not_fit_are_refused() -> None:
    model = create_model("sgpa-dense-context")
    state = create_model("sgpa-dense-wide").state_dict()
    with pytest.raises(CheckpointError, match=r"has no place|needs"):
        ContextSGPANet.from_dense(state, model)  # type: ignore[arg-type]


def test_frame_scores_are_read_between_the_outputs() -> None:
    values = np.arange(12, dtype=np.float32).reshape(3, 4)
    at = np.array([[0, 0], [1, 2], [0.5, 0.5], [2, 3], [5, -1]])
    np.testing.assert_allclose(bilinear(values, at), [0, 6, 2.5, 11, 8])  # the last clamped to the edge
    rgb, depth = _frame()
    box = frame_box(np.array([[200, 150], [300, 220]]))
    assert box == (200 - CONTEXT_MARGIN, 150 - CONTEXT_MARGIN, 301 + CONTEXT_MARGIN, 221 + CONTEXT_MARGIN)
    c_rgb, c_depth = crop_frame(rgb, depth, (-10, -5, 50, 40))  # beyond the image: black, no depth
    assert c_rgb.shape == (45, 60, 3) and np.isnan(c_depth[:5]).all() and (c_rgb[:, :10] == 0).all()
    assert np.array_equal(c_depth[5:, 10:], depth[:40, :50])
    net = InferenceNet(trained_looking(create_model("sgpa-dense-context")), runtime("fp32"))
    scores = FrameScores.of(net, rgb, depth, box, depth_input="gradient", window=32, stride=DENSE_STRIDE)
    # The output (i, j) is the point (u0 + 16 + 4 j, v0 + 16 + 4 i).
    on_lattice = np.array([[box[0] + 16 + 4 * 3, box[1] + 16 + 4 * 2]])
    assert scores.at(on_lattice)[0] == pytest.approx(scores.prob[2, 3], abs=1e-6)
    assert scores.covers(rgb, depth, np.array([[250, 180]]))
    assert not scores.covers(rgb.copy(), depth, np.array([[250, 180]]))  # another frame
    assert not scores.covers(rgb, depth, np.array([[box[0] + 5, 180]]))  # outside its box


def test_the_detector_scores_a_frame_once_for_all_its_regions() -> None:
    sgpa = trained_looking(create_model("sgpa-dense-context"))
    det = make_detector(create_model("fre-tiny"), sgpa, grid=17, precision="fp32", good_threshold=0.999)
    calls = []
    original = det.sgpa.map
    det.sgpa.map = lambda *a: calls.append(a[0].shape) or original(*a)  # type: ignore[method-assign]
    rgb, depth = _frame()
    roi = PixelBox(*BIN_BOX)
    found = det.detect(rgb, depth, INTRINSICS, roi)
    assert len(calls) == 1 and len(found.sgpa_maps) == len(region_candidates(roi))  # nothing good: every region tried
    u0, v0, u1, v1 = bin_box(roi)
    assert (u0, v0, u1, v1) == frame_box(np.array([[roi.u0, roi.v0], [roi.u1 - 1, roi.v1 - 1]]))
    assert calls[0][-2:] == (v1 - v0, u1 - u0)
    # The scores the detector kept are the frame's, read at the region's points.
    index = next(iter(found.sgpa_maps))
    points = grid_points(region_candidates(roi)[index], 17)
    assert det._frame is not None
    expect = det._frame.at(points).reshape(17, 17)
    blocked = found.blocked_maps[index]
    np.testing.assert_allclose(found.sgpa_maps[index][~blocked], expect[~blocked], atol=1e-6)
    det.detect(rgb.copy(), depth, INTRINSICS, roi)  # a new frame: scored again
    assert len(calls) == 2
    # Over the whole bin, whichever points the rules allow, the box is the bin's too.
    full = make_detector(None, sgpa, mode="full-coverage", grid=17, precision="fp32")
    shapes = []
    inner = full.sgpa.map
    full.sgpa.map = lambda *a: shapes.append(a[0].shape) or inner(*a)  # type: ignore[method-assign]
    full.detect(rgb, depth, INTRINSICS, roi)
    assert shapes == [calls[0]]


def test_training_it_on_patches_is_refused(tmp_path: Path) -> None:
    episode = write_synthetic_episode(tmp_path / "ep.mcap", 4, seed=0)
    build_dataset([episode], tmp_path / "ds")
    with pytest.raises(TrainError, match="whole probed frames"):
        train(tmp_path / "ds", tmp_path / "run", preset("smoke", "sgpa", model="sgpa-dense-context", epochs=1))


def test_it_labels_no_fre_regions(tmp_path: Path) -> None:
    from suction_train import checkpoint as ck
    from suction_train.scorer import SGPAScorer

    run = tmp_path / "run"
    run.mkdir()
    model = create_model("sgpa-dense-context")
    (run / ck.CONFIG).write_text(
        '{"format": "suction-run", "version": "1.0", "task": "sgpa", "model": {"name": "sgpa-dense-context", "input_size": 32}}'
    )
    ck.save_weights(run / ck.WEIGHTS, model, {"model": "sgpa-dense-context"})
    with pytest.raises(TrainError, match="scores whole bins"):
        SGPAScorer(run)
