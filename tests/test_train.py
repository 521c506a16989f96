"""Models, loader, trainers, checkpoints and DDP on tiny data the tests make."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from safetensors.torch import load_file

from suction_data.dataset import BuildConfig, build_dataset
from suction_data.dataset.normalize import DEPTH_CHANNELS
from suction_data.synthetic import write_synthetic_episode
from suction_train.checkpoint import load_run
from suction_train.config import preset
from suction_train.data import ShardStream
from suction_train.errors import TrainError
from suction_train.models import create_model, list_models, load_imagenet_trunks
from suction_train.scorer import SGPAScorer
from suction_train.train import NoValidationWarning, train


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("train")
    eps = [write_synthetic_episode(root / "eps" / f"ep-{i}.mcap", 10, seed=100 + i) for i in range(6)]
    build_dataset(eps, root / "ds")
    return root / "ds"


@pytest.mark.parametrize("name", [n for n in list_models() if "vgg16" not in n])
def test_every_small_model_runs_forward_and_backward(name: str) -> None:
    model = create_model(name)
    s, c = model.spec.input_size, DEPTH_CHANNELS[model.spec.depth_input]
    out = model(torch.randn(3, 3, s, s), torch.randn(3, c, s, s))
    assert out.shape == ((3, 2) if model.spec.task == "sgpa" else (3,))
    out.float().sum().backward()
    assert all(p.grad is not None for p in model.parameters())
    x = (torch.randn(3, 3, s, s), torch.randn(3, c, s, s))
    p = model.eval().probability(*x)
    assert p.shape == (3,) and ((p >= 0) & (p <= 1)).all()
    with torch.no_grad():  # forward gives logits (training's losses take them), probability maps them
        out = model(*x).float()
    assert torch.allclose(p, out.softmax(1)[:, 1] if model.spec.task == "sgpa" else torch.sigmoid(out))


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in list_models() if "vgg16" in n])
def test_vgg16_models_run_forward_and_backward(name: str) -> None:
    test_every_small_model_runs_forward_and_backward(name)


def test_vgg16_takes_torchvision_imagenet_weights(tmp_path: Path) -> None:
    from torchvision.models import vgg16

    reference = vgg16(weights=None).state_dict()
    path = tmp_path / "vgg16-397923af.pth"
    torch.save(reference, path)
    model = create_model("sgpa-vgg16")
    load_imagenet_trunks(model, path)
    for stream in (model.rgb, model.depth):
        assert torch.equal(stream[0].weight, reference["features.0.weight"])
        assert torch.equal(stream[28].bias, reference["features.28.bias"])
    with pytest.raises(TrainError, match="does not fit"):
        load_imagenet_trunks(create_model("sgpa-vgg16_bn"), path)


def test_registry_refuses_unknown_and_duplicates() -> None:
    from suction_train.models import register_model

    with pytest.raises(TrainError, match="unknown model"):
        create_model("sgpa-resnet")
    with pytest.raises(TrainError, match="already registered"):
        register_model("sgpa-tiny", lambda: None)  # type: ignore[arg-type, return-value]


def test_loader_covers_every_row_once_per_epoch_and_splits_by_rank(dataset: Path) -> None:
    full = ShardStream(dataset, "sgpa", "train", 32, input_size=32, shuffle_buffer=300)
    labels = [t for _, _, t in full]
    assert sum(len(t) for t in labels) == full.rows
    first = torch.cat(labels)
    second = torch.cat([t for _, _, t in full])  # next epoch: same rows, new order
    assert sorted(first.tolist()) == sorted(second.tolist())
    ranks = [ShardStream(dataset, "sgpa", "train", 32, input_size=32, rank=r, world=2) for r in range(2)]
    counts = [sum(len(t) for _, _, t in s) for s in ranks]
    assert sum(counts) == full.rows
    fixed = ShardStream(dataset, "sgpa", "train", 32, input_size=32, rank=1, world=2, steps=7)
    assert sum(1 for _ in fixed) == 7
    rgb, depth, _ = next(iter(full))
    assert rgb.shape[1:] == (3, 32, 32) and depth.shape[1:] == (1, 32, 32)
    assert depth.abs().max() <= 1.0


def _views(a: np.ndarray) -> list[np.ndarray]:
    """The 8 flips and quarter turns of a square image (H, W, ...)."""
    turns = [np.rot90(a, k) for k in range(4)]
    return turns + [t[:, ::-1] for t in turns]


def test_dihedral_shows_each_sample_in_one_of_its_eight_views() -> None:
    from suction_train.data import dihedral

    depth = np.arange(16, dtype=np.float32).reshape(4, 4)  # no symmetry: 8 distinct views
    rgb = np.stack([depth.astype(np.uint8)] * 3, axis=-1)
    out_rgb, out_depth = dihedral(np.stack([rgb] * 400), np.stack([depth] * 400), np.random.default_rng(0))
    seen = {d.tobytes() for d in out_depth}
    assert seen == {v.tobytes() for v in _views(depth)}
    assert (out_rgb[..., 1] == out_depth.astype(np.uint8)).all()  # image and depth turn together
    wide = np.arange(24, dtype=np.float32).reshape(4, 6)
    _, out = dihedral(np.zeros((200, 4, 6, 3), np.uint8), np.stack([wide] * 200), np.random.default_rng(0))
    assert out.shape == (200, 4, 6) and len({d.tobytes() for d in out}) == 4


def test_colour_jitter_turns_hues_and_keeps_greys_and_edges() -> None:
    """A colour goes round the whole hue circle; a grey stays grey (only its brightness changes);
    an edge between two colours stays an edge."""
    from suction_train.data import BRIGHTNESS_RANGE, colour_jitter

    tan = np.zeros((400, 2, 2, 3), np.uint8)
    tan[..., :] = (190, 150, 100)  # the wooden block's colour, about
    out = colour_jitter(tan, np.random.default_rng(0)).astype(int)[:, 0, 0]
    assert (out[:, 2] > out[:, 0]).mean() > 0.3 and (out[:, 1] > out[:, 0]).mean() > 0.3  # bluer, greener
    assert len({tuple(c // 16) for c in out}) > 50
    grey = np.full((200, 2, 2, 3), 128, np.uint8)
    g = colour_jitter(grey, np.random.default_rng(1)).astype(int)[:, 0, 0]
    assert (np.ptp(g, axis=1) <= 1).all()
    assert 128 * BRIGHTNESS_RANGE[0] - 1 <= g.min() and g.max() <= 128 * BRIGHTNESS_RANGE[1] + 1
    edge = np.zeros((50, 4, 4, 3), np.uint8)
    edge[:, :, :2] = (200, 40, 40)
    edge[:, :, 2:] = (40, 40, 200)
    e = colour_jitter(edge, np.random.default_rng(2)).astype(int)
    assert (np.abs(e[:, :, 1] - e[:, :, 2]).sum(axis=(1, 2)) > 100).all()
    # One turn per sample, the same at every pixel: two colours a sample holds keep their angle on
    # the hue circle (red and blue, 120 degrees apart; grey axis removed, in the plane it spans).
    def hue(rgb: np.ndarray) -> np.ndarray:
        c = rgb - rgb.mean(axis=-1, keepdims=True)
        return np.degrees(np.arctan2(np.sqrt(3) * (c[..., 1] - c[..., 2]), 2 * c[..., 0] - c[..., 1] - c[..., 2]))

    turn = (hue(e[:, 0, 0].astype(float)) - hue(e[:, 0, 3].astype(float))) % 360
    before = (hue(edge[0, 0, 0].astype(float)) - hue(edge[0, 0, 3].astype(float))) % 360
    assert np.abs((turn - before + 180) % 360 - 180).max() < 8  # up to rounding and clipping
    assert len({round(float(h) / 30) for h in hue(e[:, 0, 0].astype(float))}) > 6  # while both go round


def test_colour_batches_keep_depth_and_targets(dataset: Path) -> None:
    kw = dict(input_size=32, seed=3, shuffle_buffer=10**6)
    plain = next(iter(ShardStream(dataset, "sgpa", "train", 64, **kw)))
    aug = next(iter(ShardStream(dataset, "sgpa", "train", 64, augment="colour", **kw)))
    both = next(iter(ShardStream(dataset, "sgpa", "train", 64, augment="dihedral+colour", **kw)))
    assert torch.equal(plain[2], aug[2]) and torch.equal(plain[1], aug[1]) and torch.equal(plain[2], both[2])
    assert not torch.equal(plain[0], aug[0]) and not torch.equal(plain[1], both[1])
    # "dihedral+colour" turns the hue too: its images are not mere flips and turns of the plain ones.
    assert any(
        not any(np.allclose(v, b) for v in _views(np.moveaxis(a, 0, -1)))
        for a, b in zip(plain[0].numpy(), np.moveaxis(both[0].numpy(), 1, -1), strict=True)
    )
    with pytest.raises(TrainError, match="augment"):
        preset("smoke", "sgpa", augment="hue")


def test_depth_noise_is_a_camera_s_noise_and_holes_of_a_strength_drawn_per_sample() -> None:
    """Noise of a standard deviation from none up to a D435's at 1 m, drawn per sample; pixels by a
    depth step go missing, pixels far from one almost never; the same generator, the same noise."""
    from suction_train.data import NOISE_EDGE_WIDTH_PX, NOISE_SIGMA_M, depth_noise

    step = np.full((300, 32, 32), 0.95, np.float32)
    step[:, :, 16:] = 0.93  # a 2 cm step at column 16
    step[:, 0, 0] = np.nan  # missing stays missing
    out = depth_noise(step, np.random.default_rng(0))
    assert np.array_equal(out, depth_noise(step, np.random.default_rng(0)), equal_nan=True)
    assert np.isnan(out[:, 0, 0]).all()
    flat = out[:, 4:28, 2:12]  # on the upper face, away from the step
    sd = np.nanstd(flat - 0.95, axis=(1, 2))
    assert sd.max() < NOISE_SIGMA_M * 1.1 and sd.min() < NOISE_SIGMA_M * 0.2
    assert 0.3 * NOISE_SIGMA_M < np.median(sd) < 0.7 * NOISE_SIGMA_M  # a uniform draw's median
    near = np.isnan(out[:, 1:, 16 - NOISE_EDGE_WIDTH_PX - 1 : 16 + NOISE_EDGE_WIDTH_PX + 1])
    assert 0.2 < near.mean() < 0.4  # a share up to 0.6 drawn per sample: 0.3 on average
    assert np.isnan(out[:, 1:, 2:12]).mean() < 0.01
    assert np.isnan(out[:, 1:, : 16 - NOISE_EDGE_WIDTH_PX - 1]).mean() < 0.01
    assert np.ptp(near.mean(axis=(1, 2))) > 0.3  # each sample its own share


def test_depth_noise_batches_keep_images_and_targets(dataset: Path) -> None:
    kw = dict(input_size=32, seed=3, shuffle_buffer=10**6)
    plain = next(iter(ShardStream(dataset, "sgpa", "train", 64, **kw)))
    noisy = next(iter(ShardStream(dataset, "sgpa", "train", 64, augment="colour+depth-noise", **kw)))
    coloured = next(iter(ShardStream(dataset, "sgpa", "train", 64, augment="colour", **kw)))
    assert torch.equal(plain[2], noisy[2]) and torch.equal(coloured[0], noisy[0])
    assert not torch.equal(plain[1], noisy[1])
    assert preset("smoke", "sgpa", augment="dihedral+colour+depth-noise").augment.endswith("depth-noise")
    with pytest.raises(TrainError, match="augment"):
        preset("smoke", "sgpa", augment="depth-noise+colour")  # the parts keep their order


def test_augmented_batches_are_views_of_the_same_samples(dataset: Path) -> None:
    kw = dict(input_size=32, seed=3, shuffle_buffer=10**6)
    plain = next(iter(ShardStream(dataset, "sgpa", "train", 64, **kw)))
    aug = next(iter(ShardStream(dataset, "sgpa", "train", 64, augment="dihedral", **kw)))
    assert torch.equal(plain[2], aug[2])
    moved = 0
    for a, b in zip(plain[1][:, 0].numpy(), aug[1][:, 0].numpy(), strict=True):
        assert any(np.array_equal(v, b) for v in _views(a))
        moved += not np.array_equal(a, b)
    assert moved > 32


def test_training_augments_the_training_split_only(
    tmp_path: Path, dataset: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import suction_train.train as trainer

    made: list[tuple[str, str]] = []

    class Recording(ShardStream):
        def __init__(self, root, kind, split, *args, augment="none", **kw):  # type: ignore[no-untyped-def]
            made.append((split, augment))
            super().__init__(root, kind, split, *args, augment=augment, **kw)

    monkeypatch.setattr(trainer, "ShardStream", Recording)
    train(dataset, tmp_path / "run", preset("smoke", "sgpa", epochs=1, augment="dihedral"))
    assert made == [("train", "dihedral"), ("val", "none")]


def test_a_network_fits_a_tiny_dataset(tmp_path: Path, dataset: Path) -> None:
    config = preset("smoke", "sgpa", epochs=6)
    result = train(dataset, tmp_path / "run", config, preset="smoke")
    lines = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert len(lines) == 6 and result.complete
    assert lines[-1]["train_loss"] < 0.7 * lines[0]["train_loss"]
    chance = max(lines[-1]["val_positive_fraction"], 1 - lines[-1]["val_positive_fraction"])
    assert result.best["train_accuracy"] > chance + 0.03 or result.best["val_accuracy"] > chance
    for key in ("val_precision", "val_recall", "val_average_precision", "val_loss"):
        assert key in lines[-1]
    # The run folder holds no pickles: weights are safetensors, everything else JSON.
    files = {p.name for p in (tmp_path / "run").iterdir()}
    assert files == {"config.json", "model.safetensors", "metrics.jsonl", "last.safetensors", "last.json"}
    config_doc = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config_doc["model"]["name"] == "sgpa-tiny" and config_doc["preset"] == "smoke"
    assert len(config_doc["dataset"]["manifest_digest"]) == 64 and "class_balance" in config_doc["dataset"]
    model, _ = load_run(tmp_path / "run")
    assert set(model.state_dict()) == set(load_file(str(tmp_path / "run" / "model.safetensors")))
    assert config_doc["pretrained"] == {"loaded": False, "sha256": None}


def test_sgpa_net_sees_its_datasets_patches_and_the_detector_cuts_them(tmp_path: Path) -> None:
    from dataclasses import replace

    from suction_train.detector import TwoStepDetector

    eps = [write_synthetic_episode(tmp_path / "eps" / f"ep-{i}.mcap", 6, seed=200 + i) for i in range(3)]
    build_dataset(eps, tmp_path / "ds48", replace(BuildConfig(), patch_size=48, rotations=2))
    # Three episodes split by their hash may leave validation empty; the patch size is the point here.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NoValidationWarning)
        train(tmp_path / "ds48", tmp_path / "run", preset("smoke", "sgpa", epochs=1, keep="last"), preset="smoke")
    model, config = load_run(tmp_path / "run")
    assert model.spec.input_size == config["model"]["input_size"] == 48
    assert TwoStepDetector(None, model, mode="full-coverage").patch_size == 48


def test_imagenet_weights_are_loaded_or_their_absence_said(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import hashlib

    from torchvision.models import vgg16

    from suction_train.models import NoPretrainedWeightsWarning, load_pretrained

    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))  # an empty cache
    with pytest.warns(NoPretrainedWeightsWarning, match="sgpa-vgg16 starts from random weights"):
        assert load_pretrained(create_model("sgpa-vgg16"), "auto") is None
    assert load_pretrained(create_model("sgpa-compact"), "auto") is None  # no ImageNet trunk: nothing to say
    path = tmp_path / "vgg16.pth"
    torch.save(vgg16(weights=None).state_dict(), path)
    assert load_pretrained(create_model("sgpa-vgg16"), path) == hashlib.sha256(path.read_bytes()).hexdigest()
    with pytest.raises(TrainError, match="not found"):
        load_pretrained(create_model("sgpa-vgg16"), tmp_path / "missing.pth")


def test_resume_gives_the_same_weights_as_an_uninterrupted_run(tmp_path: Path, dataset: Path) -> None:
    config = preset("smoke", "sgpa", epochs=4)
    train(dataset, tmp_path / "whole", config)
    first = train(dataset, tmp_path / "killed", config, stop_after=2)
    assert first.epochs_done == 2 and not first.complete
    second = train(dataset, tmp_path / "killed", config)
    assert second.resumed_from == 2 and second.complete
    a = load_file(str(tmp_path / "whole" / "last.safetensors"))
    b = load_file(str(tmp_path / "killed" / "last.safetensors"))
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key
    assert len((tmp_path / "killed" / "metrics.jsonl").read_text().splitlines()) == 4
    with pytest.raises(TrainError, match="another training config"):
        train(dataset, tmp_path / "killed", preset("smoke", "sgpa", epochs=4, lr=0.5))


@pytest.mark.filterwarnings("ignore::suction_train.train.NoValidationWarning")
def test_a_run_trained_when_its_dataset_was_read_as_an_older_format_resumes(tmp_path: Path) -> None:
    import shutil

    from suction_data.dataset.manifest import digest_of

    data = tmp_path / "ds"
    shutil.copytree(Path(__file__).parent / "data" / "dataset-v1.4", data)
    config = preset("smoke", "sgpa", epochs=2)
    train(data, tmp_path / "run", config, stop_after=1)
    # The toolkit that read this dataset as format 1.4, its current version then, recorded this:
    doc = json.loads((tmp_path / "run" / "config.json").read_text())
    doc["dataset"]["manifest_digest"] = digest_of(json.loads((data / "manifest.json").read_text()))
    (tmp_path / "run" / "config.json").write_text(json.dumps(doc))
    assert train(data, tmp_path / "run", config).resumed_from == 1
    doc["dataset"]["manifest_digest"] = "0" * 64  # another dataset
    (tmp_path / "run" / "config.json").write_text(json.dumps(doc))
    with pytest.raises(TrainError, match="another dataset"):
        train(data, tmp_path / "run", config)


def test_keep_last_keeps_the_last_epoch_and_runs_from_before_it_resume(tmp_path: Path, dataset: Path) -> None:
    result = train(dataset, tmp_path / "last", preset("smoke", "sgpa", epochs=3, keep="last"))
    lines = [json.loads(x) for x in (tmp_path / "last" / "metrics.jsonl").read_text().splitlines()]
    assert [x["best"] for x in lines] == [True, True, True] and result.best["epoch"] == 3
    kept = load_file(str(tmp_path / "last" / "model.safetensors"))
    last = load_file(str(tmp_path / "last" / "last.safetensors"))
    for key, value in kept.items():
        assert torch.equal(value, last[f"model.{key}"]), key
    with pytest.raises(TrainError, match="keep"):
        preset("smoke", "sgpa", keep="median")
    # A run folder written before ``keep`` existed trained with the default and resumes so.
    train(dataset, tmp_path / "old", preset("smoke", "sgpa", epochs=2), stop_after=1)
    doc = json.loads((tmp_path / "old" / "config.json").read_text())
    del doc["train"]["keep"]
    (tmp_path / "old" / "config.json").write_text(json.dumps(doc))
    # So does its last.json, which named no format then; a newer major one is refused.
    state = json.loads((tmp_path / "old" / "last.json").read_text())
    assert (state.pop("format"), state.pop("version")) == ("suction-run", "1.0")
    (tmp_path / "old" / "last.json").write_text(json.dumps({**state, "version": "2.0"}))
    with pytest.raises(TrainError, match=r"last.json is suction-run 2.0, this toolkit resumes 1.x"):
        train(dataset, tmp_path / "old", preset("smoke", "sgpa", epochs=2))
    (tmp_path / "old" / "last.json").write_text(json.dumps(state))
    assert train(dataset, tmp_path / "old", preset("smoke", "sgpa", epochs=2)).resumed_from == 1


def test_init_from_starts_a_run_from_another_runs_weights(tmp_path: Path, dataset: Path) -> None:
    base = train(dataset, tmp_path / "base", preset("smoke", "sgpa", epochs=1)).run
    base_weights = load_file(str(base / "model.safetensors"))
    # A learning rate of 1e-12 leaves the weights where they started: from base's, not fresh ones.
    tiny = {"epochs": 1, "lr": 1e-12}
    warm = train(dataset, tmp_path / "warm", preset("smoke", "sgpa", init_from=str(base), **tiny)).run
    cold = train(dataset, tmp_path / "cold", preset("smoke", "sgpa", seed=7, **tiny)).run
    warm_weights = load_file(str(warm / "model.safetensors"))
    cold_weights = load_file(str(cold / "model.safetensors"))
    convs = [k for k, v in base_weights.items() if k.endswith("weight") and v.dim() == 4]
    assert convs
    for key in convs:
        assert torch.allclose(warm_weights[key], base_weights[key], atol=1e-6), key
        assert not torch.allclose(cold_weights[key], base_weights[key], atol=1e-3), key
    doc = json.loads((warm / "config.json").read_text())
    assert doc["init"] == {"from": str(base), "model_id": load_run(base)[1]["model_id"]}
    assert doc["train"]["init_from"] == str(base)
    # Off, the option leaves a run's config as before it existed (so older runs still resume).
    assert "init_from" not in json.loads((cold / "config.json").read_text())["train"]
    # Named by another path to the same weights, the run is the same run.
    again = train(dataset, tmp_path / "warm", preset("smoke", "sgpa", init_from=os.path.relpath(base), **tiny))
    assert again.complete and again.resumed_from == 1
    # A run whose starting weights changed does not resume as if they had not.
    train(dataset, tmp_path / "other", preset("smoke", "sgpa", epochs=1, seed=3))
    (tmp_path / "base" / "model.safetensors").write_bytes((tmp_path / "other" / "model.safetensors").read_bytes())
    with pytest.raises(TrainError, match="initial weights"):
        train(dataset, tmp_path / "warm", preset("smoke", "sgpa", init_from=str(base), **tiny))
    with pytest.raises(TrainError, match="holds a sgpa-tiny model, not sgpa-compact"):
        train(dataset, tmp_path / "wrong", preset("smoke", "sgpa", model="sgpa-compact", init_from=str(base)))
    with pytest.raises(TrainError, match="not found"):
        train(dataset, tmp_path / "none", preset("smoke", "sgpa", init_from=str(tmp_path / "nothing.safetensors")))
    # A run killed after its first epoch resumes from its own checkpoint once its source is gone;
    # one that never started from those weights does not take the gap for them.
    two = {**tiny, "epochs": 2}
    train(dataset, tmp_path / "from-a", preset("smoke", "sgpa", init_from=str(warm), **two), stop_after=1)
    train(dataset, tmp_path / "from-b", preset("smoke", "sgpa", **two), stop_after=1)
    shutil.rmtree(warm)
    resumed = train(dataset, tmp_path / "from-a", preset("smoke", "sgpa", init_from=str(warm), **two))
    assert resumed.complete and resumed.resumed_from == 1
    with pytest.raises(TrainError, match="not found"):
        train(dataset, tmp_path / "from-b", preset("smoke", "sgpa", init_from=str(warm), **two))


def test_fre_trains_on_labels_from_an_sgpa_run(tmp_path: Path, dataset: Path) -> None:
    sgpa = train(dataset, tmp_path / "sgpa", preset("smoke", "sgpa", epochs=1)).run
    # FRE labelling scores 3,468 patches a frame: keep this dataset to a few frames.
    eps = [write_synthetic_episode(tmp_path / f"ep-{i}.mcap", 3, seed=200 + i) for i in range(2)]
    labelled = tmp_path / "ds"
    # One frame per row group: validation reads them across groups and shards, in frame order.
    build_dataset(eps, labelled, BuildConfig(split_by="attempt", val_fraction=0.5, row_group_rows=1))
    with pytest.raises(TrainError, match="not labelled"):
        train(labelled, tmp_path / "fre0", preset("smoke", "fre"))
    assert not (tmp_path / "fre0").exists()  # so the same command works once the frames are labelled
    scorer = SGPAScorer(sgpa, precision="fp32")
    probs = scorer(np.zeros((5, 32, 32, 3), np.uint8), np.full((5, 32, 32), 0.7, np.float32))
    assert probs.shape == (5,) and ((probs >= 0) & (probs <= 1)).all()
    report = build_dataset([], labelled, scorer=scorer)
    assert report.manifest["fre_label_model"]["id"] == scorer.id
    result = train(labelled, tmp_path / "fre", preset("smoke", "fre"))
    assert result.complete and "val_mse" in result.best and "val_mae" in result.best
    best = result.best
    assert max(best["val_first_label"], best["val_mean_label"]) <= best["val_best_label"]  # a 2-epoch net may be worse than random
    frames = pq.read_table(labelled / "fre" / "val").column("labels").to_pylist()
    assert len(frames) >= 2 and len({len(f) for f in frames}) == 1
    # Regions grouped into the wrong frames would give another mean of the frames' best labels.
    assert best["val_best_label"] == pytest.approx(np.mean([max(f) for f in frames]), abs=1e-6)
    assert best["val_mean_label"] == pytest.approx(np.mean(frames), abs=1e-6)
    by_region = train(labelled, tmp_path / "fre-region", preset("smoke", "fre", epochs=3, keep="best-region"))
    epochs = [json.loads(line) for line in (tmp_path / "fre-region" / "metrics.jsonl").read_text().splitlines()]
    top = max(e["val_first_label"] for e in epochs)
    kept = min((e for e in epochs if e["val_first_label"] == top), key=lambda e: e["val_mse"])
    assert by_region.best["epoch"] == kept["epoch"]
    with pytest.raises(TrainError, match="keep"):
        preset("smoke", "sgpa", keep="best-region")
    assert "augment" not in json.loads((tmp_path / "fre" / "config.json").read_text())["train"]
    augmented = train(labelled, tmp_path / "fre-aug", preset("smoke", "fre", augment="dihedral"))
    assert augmented.complete
    assert json.loads((tmp_path / "fre-aug" / "config.json").read_text())["train"]["augment"] == "dihedral"
    with pytest.raises(TrainError, match="augment"):
        preset("smoke", "fre", augment="mixup")
    # FRE-Net may start from an SGPA-Net of its trunk: all but the output layer as they are, and
    # one output, the logit of "holds" (at a learning rate of 1e-12 the weights stay put).
    from_sgpa = train(labelled, tmp_path / "fre-from-sgpa", preset("smoke", "fre", init_from=str(sgpa), lr=1e-12)).run
    start, kept = load_file(str(sgpa / "model.safetensors")), load_file(str(from_sgpa / "model.safetensors"))
    out = max(k for k in start if k.startswith("head.") and k.endswith(".weight"))
    assert set(kept) == set(start)
    for key, value in start.items():
        want = value if not key.startswith(out.removesuffix("weight")) else (value[1] - value[0]).reshape(kept[key].shape)
        assert torch.allclose(kept[key], want, atol=1e-6), key
    doc = json.loads((from_sgpa / "config.json").read_text())
    assert doc["init"] == {"from": str(sgpa), "model_id": load_run(sgpa)[1]["model_id"]}
    # The SGPA-Net's first output for a region, as a logit difference, is the new FRE-Net's.
    fre_net, sgpa_net = load_run(from_sgpa)[0], load_run(sgpa)[0]
    rgb, depth = torch.randn(3, 3, 16, 16), torch.randn(3, 1, 16, 16)
    logits = sgpa_net(rgb, depth)
    assert torch.allclose(fre_net(rgb, depth), logits[:, 1] - logits[:, 0], atol=1e-5)
    with pytest.raises(TrainError, match="holds a sgpa-tiny model, not fre-compact or sgpa-compact"):
        train(labelled, tmp_path / "fre-wrong", preset("smoke", "fre", model="fre-compact", init_from=str(sgpa)))
    # Weights that are not a two-stream network's are refused with the toolkit's error, not a traceback.
    from safetensors.torch import save_file

    for name, tensors in (("flat", {"head.weight": torch.ones(1, 4)}), ("bias", {"head.0.bias": torch.ones(2)})):
        save_file(tensors, str(tmp_path / f"{name}.safetensors"))
        with pytest.raises(TrainError, match="does not fit model fre-tiny"):
            train(labelled, tmp_path / f"fre-{name}", preset("smoke", "fre", init_from=str(tmp_path / f"{name}.safetensors")))


def test_a_model_id_does_not_depend_on_the_metadata_order(tmp_path: Path) -> None:
    """Two saves of the same weights differ in bytes (safetensors orders metadata by a hash map),
    never in id; other weights get another id."""
    from safetensors.torch import save_file

    from suction_train.checkpoint import file_id

    weights = {"a": torch.arange(6.0).reshape(2, 3), "b": torch.ones(4)}
    save_file(weights, tmp_path / "one.safetensors", metadata={"epoch": "1", "model": "m", "format": "f"})
    data = (tmp_path / "one.safetensors").read_bytes()
    n = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + n])
    reordered = json.dumps({**dict(reversed(list(header.items())))}, separators=(",", ":")).encode()
    reordered = reordered.ljust(n)  # safetensors pads its header with spaces to an aligned length
    (tmp_path / "two.safetensors").write_bytes(data[:8] + reordered + data[8 + n :])
    assert (tmp_path / "two.safetensors").read_bytes() != data
    assert file_id(tmp_path / "two.safetensors") == file_id(tmp_path / "one.safetensors")
    save_file({**weights, "b": torch.zeros(4)}, tmp_path / "other.safetensors", metadata={"epoch": "1"})
    assert file_id(tmp_path / "other.safetensors") != file_id(tmp_path / "one.safetensors")


def test_region_ranking_scores_the_first_region_against_the_best_and_a_random_one() -> None:
    from suction_train.metrics import region_ranking

    labels = np.array([0.2, 0.9, 0.4, 1.0, 0.0, 0.5])  # two frames of three regions
    pred = np.array([0.1, 0.3, 0.8, 0.9, 0.2, 0.1])  # ranks 0.4 first in frame 1, 1.0 in frame 2
    m = region_ranking(pred, labels, 3)
    assert m is not None
    assert m["first_label"] == pytest.approx(0.7) and m["best_label"] == pytest.approx(0.95)
    assert m["mean_label"] == pytest.approx(0.5)
    assert m["first_gain"] == pytest.approx((0.7 - 0.5) / (0.95 - 0.5))
    assert region_ranking(pred[:5], labels[:5], 3) is None  # not whole frames
    assert region_ranking(pred, np.full(6, 0.3), 3)["first_gain"] == 0.0  # nothing to gain


def test_a_saturated_fre_net_still_learns() -> None:
    """FRE-Net's loss is taken on its logit: where its sigmoid has rounded to 1 (a logit of 30),
    a label of 0.9 still pulls the logit down by about 0.1, where a squared error through the
    sigmoid gives exactly nothing and leaves the network stuck at 1 for every region."""
    from suction_train.train import _loss

    logit = torch.tensor([30.0], requires_grad=True)
    _loss(preset("smoke", "fre"), Path("unused"), torch.device("cpu"))(logit, torch.tensor([0.9])).backward()
    assert torch.sigmoid(logit.detach()) == 1.0 and logit.grad.item() == pytest.approx(0.1, abs=1e-6)
    through = torch.tensor([30.0], requires_grad=True)
    torch.nn.functional.mse_loss(torch.sigmoid(through), torch.tensor([0.9])).backward()
    assert through.grad.item() == 0.0


def test_the_papers_fre_loss_is_the_squared_error_of_the_sigmoid() -> None:
    from suction_train.config import paper
    from suction_train.train import _loss

    config = preset("smoke", "fre", fre_loss="mse")
    assert paper("fre").fre_loss == "mse" and config.loss == "MSELoss(sigmoid)"
    assert config.to_json()["fre_loss"] == "mse" and "fre_loss" not in preset("smoke", "fre").to_json()
    logit = torch.tensor([0.0, 2.0], requires_grad=True)
    value = _loss(config, Path("unused"), torch.device("cpu"))(logit, torch.tensor([1.0, 0.0]))
    expected = ((0.5 - 1.0) ** 2 + float(torch.sigmoid(torch.tensor(2.0))) ** 2) / 2
    assert float(value) == pytest.approx(expected, rel=1e-6)
    with pytest.raises(TrainError, match="fre_loss"):
        preset("smoke", "sgpa", fre_loss="mse")


def test_the_ranking_fre_loss_compares_a_frames_regions_only() -> None:
    """``fre_loss = "rank"``: the cross-entropy of each frame's softmax of logits against the
    softmax of its labels over the temperature; a frame's level is free, and a batch that is not
    whole frames is refused."""
    from suction_train.train import RANK_TEMPERATURE, FrameRankLoss

    config = preset("smoke", "fre", fre_loss="rank")
    assert config.loss == "FrameRankLoss" and config.to_json()["fre_loss"] == "rank"
    loss = FrameRankLoss(3)
    logits = torch.tensor([0.0, 1.0, -1.0, 2.0, 2.0, 0.5], requires_grad=True)
    labels = torch.tensor([0.2, 0.9, 0.4, 1.0, 0.0, 0.5])
    want = 0.0
    for f in range(2):
        p = np.exp(labels[3 * f : 3 * f + 3].numpy() / RANK_TEMPERATURE)
        p /= p.sum()
        z = logits[3 * f : 3 * f + 3].detach().numpy()
        want += -(p * (z - np.log(np.exp(z).sum()))).sum() / 2
    value = loss(logits, labels)
    assert float(value.detach()) == pytest.approx(want, rel=1e-5)
    shifted = logits.detach() + torch.tensor([5.0, 5.0, 5.0, -3.0, -3.0, -3.0])
    assert float(loss(shifted, labels)) == pytest.approx(float(value.detach()), rel=1e-5)
    value.backward()
    grad = logits.grad.numpy()
    assert grad[1] < 0 < grad[2] and grad[3] < 0 < grad[4]  # pulls each frame's best region up, its worst down
    assert grad[:3].sum() == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(TrainError, match="not whole frames of 3"):
        loss(logits[:4], labels[:4])
    with pytest.raises(TrainError, match="at least 2 regions"):
        FrameRankLoss(1)
    with pytest.raises(TrainError, match="fre_loss"):
        preset("smoke", "sgpa", fre_loss="rank")


def test_a_ranking_fre_net_keeps_its_epoch_by_its_own_loss() -> None:
    """Its outputs' level is free, so their MSE says nothing of it: the epoch of least validation
    loss is kept, and the loss breaks a tie of ``best-region``."""
    from suction_train.train import _better

    old = {"val_loss": 2.0, "val_mse": 0.01, "val_first_label": 0.8}
    new = {"val_loss": 1.5, "val_mse": 0.30, "val_first_label": 0.8}
    assert _better(preset("smoke", "fre", fre_loss="rank"), new, old)
    assert not _better(preset("smoke", "fre"), new, old)
    assert _better(preset("smoke", "fre", fre_loss="rank", keep="best-region"), new, old)
    assert not _better(preset("smoke", "fre", keep="best-region"), new, old)


class _PatchHashScorer:
    """Labels that differ from region to region: a patch's mean depth, folded into [0, 1)."""

    id = "test-patch-hash"

    def __call__(self, rgb: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        return (np.nanmean(depth_m, axis=(1, 2)) * 997.0 % 1.0).astype(np.float32)


def test_ranking_fre_trains_on_batches_of_whole_frames(tmp_path: Path) -> None:
    # A synthetic episode shows one arrangement: six episodes, six frames that differ.
    eps = [write_synthetic_episode(tmp_path / f"ep-{i}.mcap", 2, seed=300 + i) for i in range(6)]
    ds = tmp_path / "ds"
    cfg = BuildConfig(split_by="attempt", val_fraction=0.5, row_group_rows=1, fre_rules=None, fre_label="good-fraction")
    build_dataset(eps, ds, cfg, scorer=_PatchHashScorer())
    frames = {tuple(np.asarray(f, np.float32)) for f in pq.read_table(ds / "fre").column("labels").to_pylist()}
    per_frame = len(next(iter(frames)))
    assert per_frame == 12 and len(frames) == 6
    stream = ShardStream(ds, "fre", "train", 30, input_size=32, seed=3, frames=True, shuffle_buffer=1)
    assert stream.batch_size == 24
    seen = []
    for _rgb, _depth, target in stream:
        assert len(target) % per_frame == 0
        seen += [tuple(t) for t in target.numpy().reshape(-1, per_frame)]
    assert set(seen) <= frames and len(seen) == stream.rows // per_frame
    # The same stream without frames mixes regions of different frames in its order.
    mixed = [tuple(t) for _r, _d, target in ShardStream(ds, "fre", "train", 24, input_size=32, seed=3)
             for t in target.numpy().reshape(-1, per_frame)]  # fmt: skip
    assert not set(mixed) <= frames
    with pytest.raises(TrainError, match="only FRE"):
        ShardStream(ds, "sgpa", "train", 24, input_size=32, frames=True)
    result = train(ds, tmp_path / "fre", preset("smoke", "fre", fre_loss="rank", epochs=3))
    assert result.complete
    epochs = [json.loads(line) for line in (tmp_path / "fre" / "metrics.jsonl").read_text().splitlines()]
    assert result.best["epoch"] == min(epochs, key=lambda e: e["val_loss"])["epoch"]  # its own loss, not the MSE
    assert json.loads((tmp_path / "fre" / "config.json").read_text())["train"]["loss"] == "FrameRankLoss"


@pytest.mark.skipif(sys.platform != "linux", reason="gloo over loopback")
def test_ddp_two_processes_agree_and_resume(tmp_path: Path, dataset: Path) -> None:
    """torchrun with 2 CPU processes (gloo): both ranks end with the same weights, and the same
    command run again after a stop resumes after the last finished epoch."""
    script = tmp_path / "ddp.py"
    script.write_text(
        f"""
import os, sys, torch
from safetensors.torch import save_file
from suction_train.config import preset
from suction_train.train import train
torch.set_num_threads(1)
stop = {{"stop": 1, "all": None}}[sys.argv[1]]  # a stop after epoch 1 is what a kill then leaves
result = train({str(dataset)!r}, {str(tmp_path / "ddp-run")!r}, preset("smoke", "sgpa", epochs=2), stop_after=stop)
state = {{k: v.contiguous() for k, v in result.model.state_dict().items()}}
save_file(state, os.path.join({str(tmp_path)!r}, "rank-" + os.environ["RANK"] + ".safetensors"))
os.write(1, f"resumed_from {{result.resumed_from}}\\n".encode())  # one write: the ranks share stdout
"""
    )
    env = {**os.environ, "OMP_NUM_THREADS": "1"}

    def torchrun(how: str) -> subprocess.CompletedProcess[str]:
        command = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29517",
                   str(script), how]  # fmt: skip
        proc = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-3000:]
        return proc

    assert torchrun("stop").stdout.count("resumed_from 0") == 2
    assert torchrun("all").stdout.count("resumed_from 1") == 2  # both ranks picked up after epoch 1
    dumps = sorted(tmp_path.glob("rank-*.safetensors"))
    assert len(dumps) == 2
    a, b = (load_file(str(p)) for p in dumps)
    for key in a:
        assert torch.equal(a[key], b[key]), key
    lines = (tmp_path / "ddp-run" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["epoch"] for x in lines] == [1, 2] and json.loads(lines[0])["train_samples"] > 0


def test_ranks_and_their_loader_workers_share_out_every_row_once(dataset: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from types import SimpleNamespace

    import suction_train.data as data

    def rows(stream: ShardStream) -> list[bytes]:
        return [bytes(np.asarray(x).tobytes()) for rgb, _, _ in stream for x in rgb.numpy()]

    everything = rows(ShardStream(dataset, "sgpa", "train", 32, input_size=32, seed=3))
    dealt: list[bytes] = []
    for rank in range(2):
        for worker in range(2):
            monkeypatch.setattr(data, "get_worker_info", lambda w=worker: SimpleNamespace(id=w, num_workers=2))
            dealt += rows(ShardStream(dataset, "sgpa", "train", 32, input_size=32, seed=3, rank=rank, world=2))
    assert sorted(dealt) == sorted(everything) and len(set(everything)) > 1


@pytest.mark.parametrize(
    ("amx", "avx512_bf16", "want"), [(True, False, True), (False, True, True), (False, False, False)]
)
def test_auto_precision_picks_bf16_on_cpus_with_bf16_instructions(monkeypatch, amx, avx512_bf16, want):
    from suction_train import train as train_module

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx, raising=False)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16, raising=False)
    rt = train_module.runtime("auto")
    assert (rt.bf16, rt.channels_last) == (want, want)
    assert not train_module.runtime("fp32").bf16
    assert train_module.runtime("bf16").bf16


def test_a_dataset_without_validation_trains_and_keeps_its_last_epoch(tmp_path: Path) -> None:
    eps = [write_synthetic_episode(tmp_path / "eps" / f"ep-{i}.mcap", 4, seed=300 + i) for i in range(2)]
    build_dataset(eps, tmp_path / "ds", BuildConfig(val_fraction=0.0, rotations=2))
    with pytest.warns(NoValidationWarning, match="no validation metrics; it keeps the last epoch, not the best one"):
        result = train(tmp_path / "ds", tmp_path / "best", preset("smoke", "sgpa", epochs=2, keep="best"), preset="smoke")
    assert result.epochs_done == 2 and result.best["epoch"] == 2 and "val_loss" not in result.best
    assert (tmp_path / "best" / "model.safetensors").is_file()
    with pytest.warns(NoValidationWarning, match="no validation metrics$"):
        train(tmp_path / "ds", tmp_path / "last", preset("smoke", "sgpa", epochs=1, keep="last"), preset="smoke")
