"""A pick's label spread to the points beside it on the same surface: which points, the rows, the
counts, the card, training's weights, the loop's setting and the command line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from cli.main import main
from suction_data.dataset import BuildConfig, build_dataset, read_manifest
from suction_data.dataset.build import spread_points
from suction_data.dataset.card import render_card
from suction_data.dataset.stats import shard_counts
from suction_data.dataset.validate import validate_dataset
from suction_data.errors import ConfigError
from suction_data.synthetic import write_synthetic_episode
from suction_loop.config import learn_preset
from suction_loop.learn import build_config, round_train_config
from suction_train.config import preset
from suction_train.data import ShardStream
from suction_train.errors import TrainError

ROT = 16


@pytest.fixture(scope="module")
def episodes(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    root = tmp_path_factory.mktemp("spread-episodes")
    return [write_synthetic_episode(root / f"ep-{i}.mcap", 8, seed=20 + i) for i in range(3)]


@pytest.fixture(scope="module")
def spread(tmp_path_factory: pytest.TempPathFactory, episodes: list[Path]) -> Path:
    root = tmp_path_factory.mktemp("spread") / "ds"
    build_dataset(episodes, root, BuildConfig(split_by="attempt", val_fraction=0.4, spread_radius_px=3))
    return root


def test_spread_points_follow_the_surface() -> None:
    cfg = BuildConfig(spread_radius_px=3, spread_max_step_mm=2.0)
    raw = np.full((80, 80), 800, np.uint16)  # a flat top 0.8 m away, in millimetres
    raw[:, 42:] = 900  # a 10 cm step right of the pick
    raw[37, 40] = 0  # a hole above it
    got = spread_points(raw, 40, 40, cfg, 80, 80, side=46)
    # Eight about a circle of 3 px: the three on the step's side and the one in the hole are left out.
    assert sorted(got) == sorted([(37, 40), (38, 38), (38, 42), (40, 43)])
    assert all(round(np.hypot(u - 40, v - 40)) == 3 for u, v in got)
    raw[40, 39] = 801  # within the step allowed: still the same surface
    assert (37, 40) in spread_points(raw, 40, 40, cfg, 80, 80, side=46)
    assert spread_points(raw, 40, 40, BuildConfig(), 80, 80, side=46) == []  # off by default
    raw[40, 40] = 0
    assert spread_points(raw, 40, 40, cfg, 80, 80, side=46) == []  # no reading at the pick: no surface
    # Near the border a neighbour's patch does not fit: it is left out.
    flat = np.full((80, 80), 800, np.uint16)
    assert all(u >= 23 for u, _ in spread_points(flat, 23, 40, cfg, 80, 80, side=46))


def test_spread_rows_take_the_picks_label_in_training_only(spread: Path) -> None:
    m = read_manifest(spread)
    assert m["format"]["version"] == "1.5" and validate_dataset(spread).ok
    per = m["counts"]["per_split"]
    assert per["train"]["spread_points"] > 0 and per["val"]["spread_points"] == 0
    t = pq.read_table(spread / "sgpa").to_pandas()
    rows = t[t.label_source == "spread"]
    assert set(rows.split) == {"train"} and len(rows) == ROT * per["train"]["spread_points"]
    assert int(rows.label.sum()) == ROT * per["train"]["spread_positive"]
    picks = t[(t.label_source == "pick") & (t.rotation == 0)].set_index(["episode_sha256", "attempt"])
    for (sha, attempt), group in rows[rows.rotation == 0].groupby(["episode_sha256", "attempt"]):
        pick = picks.loc[(sha, attempt)]
        # Each point is the radius from its pick, and keeps the pick's reading.
        assert np.allclose(np.hypot(group.u - pick.u, group.v - pick.v), 3, atol=0.5)
        assert (group.label_original == pick.label_original).all()
        # The label is the reading, relabelled by the point's own slope as a pick's is.
        assert (group.label == group.label_original * ~group.relabelled).all()
        assert (group.relabelled == ((group.label_original == 1) & (group.gradient_deg > 60.0))).all()
    # The manifest's counts are the shards' own.
    for shard in (s for s in m["shards"] if s["kind"] == "sgpa" and s["split"] == "train"):
        counted = shard_counts(spread / shard["path"], "sgpa", ROT)
        assert counted["attempts"] * ROT + counted["spread_points"] * ROT == counted["sgpa_rows"]


def test_the_card_and_info_say_what_was_spread(spread: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert "points 3 px from it, eight about a circle" in render_card(read_manifest(spread))
    with pytest.raises(SystemExit) as exit_info:
        main(["dataset", "info", str(spread)])
    assert int(exit_info.value.code or 0) == 0
    assert "rows labelled by a pick 3 px away on the same surface" in capsys.readouterr().out


def test_spread_settings_are_checked_and_left_out_of_a_config_that_does_not_use_them() -> None:
    with pytest.raises(ConfigError, match="spread_radius_px"):
        BuildConfig(spread_radius_px=40)
    with pytest.raises(ConfigError, match="spread_max_step_mm"):
        BuildConfig(spread_max_step_mm=0)
    assert "spread_radius_px" not in BuildConfig().to_json()  # an older toolkit's digest stays
    assert BuildConfig.from_json(BuildConfig(spread_radius_px=2).to_json()).spread_radius_px == 2


def _shown(root: Path, weights: tuple[float, float, float]) -> int:
    return sum(len(t) for _, _, t in ShardStream(root, "sgpa", "train", 16, input_size=32, weights=weights))


def test_training_shows_spread_rows_by_their_weight(spread: Path) -> None:
    train = read_manifest(spread)["counts"]["per_split"]["train"]
    picks, points = train["attempts"] * ROT, train["spread_points"] * ROT
    assert _shown(spread, (1.0, 1.0, 1.0)) == picks + points
    assert _shown(spread, (1.0, 1.0, 0.0)) == picks
    assert _shown(spread, (0.0, 1.0, 1.0)) == points
    assert _shown(spread, (1.0, 1.0, 2.0)) == picks + 2 * points
    half = _shown(spread, (1.0, 1.0, 0.5)) - picks
    assert abs(half - points / 2) < 4 * np.sqrt(points)
    stream = ShardStream(spread, "sgpa", "train", 16, input_size=32, weights=(1.0, 1.0, 0.5))
    assert stream.rows == round(picks + points / 2)
    with pytest.raises(TrainError, match="spread_weight"):
        preset("smoke", "sgpa", spread_weight=-1)
    with pytest.raises(TrainError, match="spread_weight"):
        preset("smoke", "fre", spread_weight=0.5)  # FRE samples have no label source
    assert preset("smoke", "sgpa", spread_weight=0.5).weights == (1.0, 1.0, 0.5)


def test_the_loop_builds_and_trains_with_its_spread_settings(tmp_path: Path) -> None:
    config = learn_preset("smoke", ["sgpa.spread_radius_px=2", "sgpa.spread_weight=0.25"])
    assert build_config(config).spread_radius_px == 2
    assert round_train_config(config, tmp_path, 1, "sgpa").spread_weight == 0.25
    assert build_config(learn_preset("smoke")).digest == build_config(learn_preset("smoke")).digest
    with pytest.raises(Exception, match="spread_radius_px"):
        learn_preset("smoke", ["sgpa.spread_radius_px=-1"])


def test_build_dataset_takes_a_spread_radius(tmp_path: Path, episodes: list[Path],
                                             capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    out = tmp_path / "ds"
    with pytest.raises(SystemExit) as exit_info:
        main(["build-dataset", *map(str, episodes), "--out", str(out), "--split-by", "attempt", "--spread-radius", "2"])
    assert int(exit_info.value.code or 0) == 0, capsys.readouterr().err
    assert read_manifest(out)["build_config"]["spread_radius_px"] == 2
    assert "points labelled by a pick beside them" in capsys.readouterr().out


def test_the_class_weights_count_spread_rows_by_their_weight(spread: Path) -> None:
    import torch

    from suction_train.train import _loss

    train = read_manifest(spread)["counts"]["per_split"]["train"]
    for w in (0.0, 1.0, 3.0):
        pos = train["positive"] + w * train["spread_positive"]
        neg = train["attempts"] - train["positive"] + w * (train["spread_points"] - train["spread_positive"])
        loss = _loss(preset("smoke", "sgpa", balance_classes=True, spread_weight=w), spread, torch.device("cpu"))
        expected = [0.5 * (pos + neg) / neg, 0.5 * (pos + neg) / pos]
        assert torch.allclose(loss.weight, torch.tensor(expected, dtype=loss.weight.dtype))


def _rewrite_source(ds: Path, split: str, source: str) -> None:
    """Give every row of one ``split`` SGPA shard ``label_source = source``, and make the manifest
    agree with the new file's hash, as a careful sender would."""
    import hashlib
    import json

    import pyarrow as pa

    m = json.loads((ds / "manifest.json").read_text())
    shard = next(s for s in m["shards"] if s["kind"] == "sgpa" and s["split"] == split)
    path = ds / shard["path"]
    pf = pq.ParquetFile(path)
    table = pf.read()
    i = table.schema.get_field_index("label_source")
    table = table.set_column(i, "label_source", pa.array([source] * table.num_rows, pa.string()))
    pq.write_table(table.replace_schema_metadata(pf.schema_arrow.metadata), path)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    for entry in [*m["shards"], *(s for e in m["episodes"] for s in e["shards"])]:
        if entry["path"] == shard["path"]:
            entry.update(sha256=digest, bytes=path.stat().st_size)
    (ds / "manifest.json").write_text(json.dumps(m))


@pytest.mark.parametrize(("split", "source", "problem"), [
    ("train", "oracle", "label_source ['oracle'], not one of pick, probe, spread"),
    ("val", "spread", "spread labels in the val split (training only)"),
])  # fmt: skip
def test_validate_names_a_label_source_it_does_not_know_and_spread_validation(
    tmp_path: Path, spread: Path, split: str, source: str, problem: str
) -> None:
    import shutil

    ds = tmp_path / "ds"
    shutil.copytree(spread, ds)
    _rewrite_source(ds, split, source)
    assert any(problem in p for p in validate_dataset(ds).problems), validate_dataset(ds).problems
