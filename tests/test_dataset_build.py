"""Dataset build end to end: episodes to shards, manifests, cards, foreign readers, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from suction_data.dataset import (
    DATASET_FORMAT_VERSION,
    BuildConfig,
    DatasetError,
    build_dataset,
    read_manifest,
    split_of,
)
from suction_data.dataset.validate import validate_dataset
from suction_data.errors import SuctionError
from suction_data.geometry import PixelBox
from suction_data.synthetic import write_synthetic_episode

ROT = 16


@pytest.fixture(scope="module")
def episodes(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    root = tmp_path_factory.mktemp("episodes")
    return [write_synthetic_episode(root / f"ep-{i}.mcap", 6, seed=i) for i in range(5)]


def shard_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.glob("*/*/*.parquet"))}


def stable(manifest: dict) -> dict:
    """What makes two manifests the same dataset: all but times, lineage and the writer's version."""
    drop = ("created", "updated", "lineage", "toolkit_version", "format")
    return {k: v for k, v in manifest.items() if k not in drop} | {"format": manifest["format"]["version"]}


def test_build_counts_rows_and_provenance(tmp_path: Path, episodes: list[Path]) -> None:
    report = build_dataset(episodes, tmp_path / "ds")
    m = report.manifest
    assert m["counts"]["episodes"] == 5 and m["counts"]["attempts_read"] == 30
    per = m["counts"]["per_split"]
    assert per["train"]["attempts"] + per["val"]["attempts"] == 30
    assert per["train"]["sgpa_rows"] == ROT * per["train"]["attempts"]
    table = pq.read_table(tmp_path / "ds" / "sgpa").to_pandas()
    assert len(table) == 30 * ROT
    assert set(table.columns) >= {"rgb", "depth", "label", "label_original", "relabelled", "episode_sha256"}
    assert (table.source == "sim").all() and (table.object_set == "synthetic-boxes").all()
    row = table.iloc[0]
    assert len(row.rgb) == 32 * 32 * 3 and len(row.depth) == 32 * 32 * 2
    # Class balance in the manifest is counted from the data.
    positives = int(table.label.sum()) // ROT
    assert m["class_balance"]["all"]["after_relabel"]["positive"] == positives
    assert m["class_balance"]["all"]["before_relabel"]["positive"] == int(table.label_original.sum()) // ROT
    assert (table[table.relabelled].label_original == 1).all() and (table[table.relabelled].label == 0).all()
    assert validate_dataset(tmp_path / "ds").ok


def test_pick_patch_is_cut_around_the_pick(tmp_path: Path, episodes: list[Path]) -> None:
    from suction_data.episode import read_episode

    build_dataset(episodes[:1], tmp_path / "ds")
    table = pq.read_table(tmp_path / "ds" / "sgpa").to_pandas()
    ep = read_episode(episodes[0])
    row = table[(table.attempt == 2) & (table.rotation == 0)].iloc[0]
    a = ep.attempts[2]
    u, v = a.action.pixel
    assert (row.u, row.v) == (u, v)
    depth = np.frombuffer(row.depth, "<u2").reshape(32, 32)
    assert np.array_equal(depth, a.frame.depth.data[v - 16 : v + 16, u - 16 : u + 16])
    rgb = np.frombuffer(row.rgb, np.uint8).reshape(32, 32, 3)
    assert np.array_equal(rgb, a.frame.rgb[v - 16 : v + 16, u - 16 : u + 16])
    assert row.label_original == int(a.vacuum.held)


def test_split_never_leaks(tmp_path: Path, episodes: list[Path]) -> None:
    for unit in ("episode", "attempt"):
        root = tmp_path / unit
        build_dataset(episodes, root, BuildConfig(split_by=unit, val_fraction=0.5))
        t = pq.read_table(root / "sgpa").to_pandas()
        key = ["episode_sha256"] if unit == "episode" else ["episode_sha256", "attempt"]
        assert (t.groupby(key).split.nunique() == 1).all()
        assert validate_dataset(root).ok
    assert split_of("abc", 0, 0.3) == split_of("abc", 0, 0.3)
    fractions = np.mean([split_of(f"k{i}", 3, 0.3) == "val" for i in range(4000)])
    assert 0.27 < fractions < 0.33


def test_episodes_held_out_by_name_are_validation_whatever_the_rule(tmp_path: Path, episodes: list[Path]) -> None:
    from suction_data.dataset.card import render_card
    from suction_data.dataset.manifest import sha256_file

    held = [sha256_file(episodes[1]), sha256_file(episodes[3])]
    cfg = BuildConfig(split_by="attempt", val_fraction=0.0, val_episodes=tuple(held))
    root = tmp_path / "held"
    manifest = build_dataset(episodes, root, cfg).manifest
    for kind in ("sgpa", "fre"):
        t = pq.read_table(root / kind).to_pandas()
        assert set(t[t.split == "val"].episode_sha256) == set(held)
        assert set(t[t.split == "train"].episode_sha256).isdisjoint(held)
    assert manifest["split"]["val_episodes"] == sorted(held) and validate_dataset(root).ok
    assert "2 chosen episodes (by file sha256) held out for validation" in render_card(manifest)
    # Read back from its manifest, the config is the same one: the dataset grows as any other.
    assert BuildConfig.from_json(manifest["build_config"]) == cfg
    assert BuildConfig(split_by="attempt", val_fraction=0.0, val_episodes=tuple(held[::-1])) == cfg  # any order
    assert build_dataset(episodes, root).already_present
    # Without the setting, the config (and its digest) is what it was before the setting existed.
    assert "val_episodes" not in BuildConfig().to_json()
    with pytest.raises(SuctionError, match="val_episodes"):
        BuildConfig(val_episodes=("ep-1.mcap",))


def test_fre_frames_can_come_from_every_nth_attempt(tmp_path: Path, episodes: list[Path]) -> None:
    from suction_data.dataset.card import render_card
    from suction_data.dataset.manifest import sha256_file

    cfg = BuildConfig(fre_frame_every=4)
    manifest = build_dataset(episodes, tmp_path / "ds", cfg).manifest
    fre = pq.read_table(tmp_path / "ds" / "fre").to_pandas()
    # 6 attempts an episode: attempts 0 and 4 of each are FRE frames; SGPA keeps every attempt.
    assert sorted(set(fre.attempt)) == [0, 4] and len(fre) == 2 * len(episodes)
    assert len(pq.read_table(tmp_path / "ds" / "sgpa").to_pandas()) == 30 * ROT
    per = manifest["counts"]["per_split"]
    assert sum(s["fre_frames"] for s in per.values()) == 10 and validate_dataset(tmp_path / "ds").ok
    assert BuildConfig.from_json(manifest["build_config"]) == cfg
    assert "from attempts 0, 4, 8, ... of each episode" in render_card(manifest)
    # Every attempt, the default, leaves the config and its digest as they were before the setting.
    assert "fre_frame_every" not in BuildConfig().to_json()
    assert "from attempts" not in render_card(build_dataset(episodes[:1], tmp_path / "all").manifest)
    # An episode held out for validation keeps every frame: it is all that validation has.
    held = BuildConfig(fre_frame_every=4, val_fraction=0.0, val_episodes=(sha256_file(episodes[0]),))
    build_dataset(episodes, tmp_path / "held", held)
    fre = pq.read_table(tmp_path / "held" / "fre").to_pandas()
    assert sorted(fre[fre.split == "val"].attempt) == [0, 1, 2, 3, 4, 5]
    # Split by attempt, the stride counts each split's attempts: validation keeps its frames, where
    # attempts 0, 4, 8, ... of an episode could all fall in training.
    by_attempt = BuildConfig(fre_frame_every=4, split_by="attempt", val_fraction=0.5)
    manifest = build_dataset(episodes, tmp_path / "by-attempt", by_attempt).manifest
    frames = pq.read_table(tmp_path / "by-attempt" / "fre").to_pandas()
    sgpa = pq.read_table(tmp_path / "by-attempt" / "sgpa").to_pandas()
    for (episode, split), attempts in sgpa.groupby(["episode_sha256", "split"]).attempt:
        taken = frames[(frames.episode_sha256 == episode) & (frames.split == split)].attempt
        assert sorted(taken) == sorted(set(attempts))[::4], (episode, split)
    assert (frames.split == "val").any() and "counted in each split" in render_card(manifest)
    assert set(fre[fre.split == "train"].attempt) == {0, 4}
    for bad in (0, 1.5):
        with pytest.raises(SuctionError, match="fre_frame_every"):
            BuildConfig(fre_frame_every=bad)  # type: ignore[arg-type]


def test_same_inputs_give_identical_shards_with_any_worker_count(tmp_path: Path, episodes: list[Path]) -> None:
    build_dataset(episodes, tmp_path / "a")
    build_dataset(list(reversed(episodes)), tmp_path / "b", workers=2)
    assert shard_bytes(tmp_path / "a") == shard_bytes(tmp_path / "b")
    assert stable(read_manifest(tmp_path / "a")) == stable(read_manifest(tmp_path / "b"))


def test_incremental_build_equals_full_build(tmp_path: Path, episodes: list[Path]) -> None:
    full = build_dataset(episodes, tmp_path / "full")
    build_dataset(episodes[:2], tmp_path / "inc")
    second = build_dataset(episodes[1:], tmp_path / "inc")
    assert len(second.added) == 3 and second.already_present == [str(episodes[1])]
    assert shard_bytes(tmp_path / "full") == shard_bytes(tmp_path / "inc")
    assert stable(full.manifest) == stable(read_manifest(tmp_path / "inc"))
    assert (tmp_path / "full" / "README.md").read_text() == (tmp_path / "inc" / "README.md").read_text()


def test_other_config_into_existing_dataset_is_refused(tmp_path: Path, episodes: list[Path]) -> None:
    build_dataset(episodes[:1], tmp_path / "ds")
    with pytest.raises(DatasetError, match=r"another build config \(gradient_threshold_deg=60.0, not 20"):
        build_dataset(episodes[1:2], tmp_path / "ds", BuildConfig(gradient_threshold_deg=20))
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="not empty"):
        build_dataset(episodes[:1], tmp_path / "other")


def test_bad_episodes_are_reported_and_skipped(tmp_path: Path, episodes: list[Path]) -> None:
    cut = tmp_path / "cut.mcap"
    data = episodes[0].read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an episode at all")
    report = build_dataset([cut, junk, episodes[1]], tmp_path / "ds")
    names = " ".join(report.problems)
    assert "cut.mcap" in names and "junk.mcap" in names
    m = report.manifest
    entry = {e["name"]: e for e in m["episodes"]}
    assert 0 < entry["cut.mcap"]["attempts"] < 6 and not entry["cut.mcap"]["complete"]
    assert [s["name"] for s in m["skipped"]] == ["junk.mcap"]
    assert validate_dataset(tmp_path / "ds").ok
    with pytest.raises(SuctionError, match=r"junk\.mcap"):
        build_dataset([junk], tmp_path / "strict", strict=True)
    with pytest.raises(DatasetError, match="does not exist"):
        build_dataset([tmp_path / "missing.mcap"], tmp_path / "ds2")
    # Nothing readable is an error, not an empty dataset, and it leaves nothing that would refuse
    # the corrected build.
    with pytest.raises(DatasetError, match=r"none of the 1 episode\(s\) could be read.*junk\.mcap"):
        build_dataset([junk], tmp_path / "ds3")
    assert not (tmp_path / "ds3").exists() or not any((tmp_path / "ds3").iterdir())
    assert len(build_dataset([episodes[1]], tmp_path / "ds3").added) == 1


def test_a_completed_episode_replaces_its_truncated_copy(tmp_path: Path, episodes: list[Path]) -> None:
    """A collection cut by a kill is built up to its last whole attempt; once ``collect --resume``
    completes the same file, the next build replaces that entry instead of adding the first
    attempts a second time."""
    ep = tmp_path / "eps" / "ep-0.mcap"
    ep.parent.mkdir()
    data = episodes[0].read_bytes()
    ep.write_bytes(data[: len(data) * 2 // 3])
    first = build_dataset([ep, episodes[1]], tmp_path / "ds")
    cut = {e["name"]: e for e in first.manifest["episodes"]}["ep-0.mcap"]
    assert not cut["complete"] and 0 < cut["attempts"] < 6
    ep.write_bytes(data)
    second = build_dataset([ep, episodes[1]], tmp_path / "ds")
    assert second.replaced == [str(ep)] and second.added == [str(ep)]
    assert second.manifest["counts"]["attempts_used"] == 12 and second.manifest["counts"]["episodes"] == 2
    assert not any((tmp_path / "ds" / s["path"]).exists() for s in cut["shards"])
    assert second.manifest["lineage"][-1]["episodes_replaced"] == 1
    assert validate_dataset(tmp_path / "ds").ok
    # The same as building the whole recordings in one go.
    build_dataset([episodes[0], episodes[1]], tmp_path / "whole")
    assert shard_bytes(tmp_path / "ds") == shard_bytes(tmp_path / "whole")
    # Another recording under the same name (another collection's first episode, another seed) is
    # another episode, even beside a truncated one: nothing is replaced.
    ep.write_bytes(data[: len(data) * 2 // 3])
    build_dataset([ep], tmp_path / "ds2")
    other = tmp_path / "other" / "ep-0.mcap"
    other.parent.mkdir()
    other.write_bytes(episodes[2].read_bytes())
    both = build_dataset([other], tmp_path / "ds2")
    assert both.replaced == [] and both.manifest["counts"]["episodes"] == 2


def test_cut_and_whole_copies_keep_the_whole_one_in_any_order(tmp_path: Path, episodes: list[Path]) -> None:
    data = episodes[0].read_bytes()
    cut, whole = tmp_path / "cut" / "ep-0.mcap", tmp_path / "whole" / "ep-0.mcap"
    cut.parent.mkdir()
    whole.parent.mkdir()
    cut.write_bytes(data[: len(data) * 2 // 3])
    whole.write_bytes(data)
    reference = build_dataset([whole], tmp_path / "ref")
    for order in ([cut, whole], [whole, cut]):  # one batch
        one = build_dataset(order, tmp_path / f"batch-{order[0].parent.name}")
        assert one.manifest["counts"]["attempts_used"] == 6 and one.added == [str(whole)]
        assert one.superseded == [str(cut)] and one.replaced == []
        assert shard_bytes(one.root) == shard_bytes(reference.root)
    # The cut copy after the whole one adds nothing.
    later = build_dataset([cut], tmp_path / "ref")
    assert later.added == [] and later.superseded == [str(cut)]
    assert later.manifest["counts"]["attempts_used"] == 6 and validate_dataset(tmp_path / "ref").ok


class _Interrupts:
    """A scorer that stands for Ctrl-C in the middle of FRE labelling."""

    id = "test-interrupts"

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, rgb: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        self.calls += 1
        if self.calls == 3:
            raise KeyboardInterrupt
        return np.ones(len(rgb), np.float32)


def test_a_build_stopped_midway_leaves_the_folder_as_its_manifest_says(tmp_path: Path, episodes: list[Path]) -> None:
    cut = tmp_path / "cut.mcap"
    data = episodes[1].read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    # A first build that fails leaves nothing behind, so the corrected command works.
    with pytest.raises(SuctionError):
        build_dataset([episodes[0], cut], tmp_path / "new", strict=True)
    assert not (tmp_path / "new").exists()
    # Into an existing dataset: the shards of the episodes read before the error go too.
    root = tmp_path / "ds"
    build_dataset(episodes[:1], root, scorer=EverythingScorer())
    before = shard_bytes(root)
    with pytest.raises(SuctionError):
        build_dataset([episodes[2], cut], root, strict=True)
    assert shard_bytes(root) == before and validate_dataset(root).ok
    # FRE labelling stopped by Ctrl-C: the labelled shards are written beside the ones the
    # manifest lists, and only a written manifest switches to them.
    with pytest.raises(KeyboardInterrupt):
        build_dataset(episodes[2:3], root, scorer=_Interrupts())
    assert shard_bytes(root) == before and validate_dataset(root).ok
    again = build_dataset(episodes[2:3], root, scorer=FlatTopScorer())
    assert again.fre_relabelled_frames == 12 and validate_dataset(root).ok
    assert set(pq.read_table(root / "fre").to_pandas().label_model) == {"test-flat-top"}
    # A hard kill (nothing could clean up) leaves stray files and, in a first build, the marker;
    # the next build clears them.
    (root / "sgpa" / "train" / "0123456789abcdef.parquet").write_bytes(b"half")
    (root / "fre" / "tmp-split").mkdir()
    (root / "fre" / "tmp-split" / ".x.parquet.abc.tmp").write_bytes(b"half")
    assert not validate_dataset(root).ok
    build_dataset([], root)
    assert validate_dataset(root).ok and not list(root.glob("*/*/*.tmp"))
    killed = tmp_path / "killed"
    (killed / "sgpa" / "val").mkdir(parents=True)
    (killed / ".build-in-progress").write_text("")
    (killed / "sgpa" / "val" / "0123456789abcdef.parquet").write_bytes(b"half")
    build_dataset(episodes[:1], killed)
    assert validate_dataset(killed).ok and not (killed / ".build-in-progress").exists()
    with pytest.raises(DatasetError, match="is a file"):
        build_dataset(episodes[:1], cut)


def test_a_build_with_no_usable_attempt_is_an_error(tmp_path: Path) -> None:
    from helpers import write_tiny_episode

    write_tiny_episode(tmp_path / "tiny.mcap", 4)  # a 48 x 36 image: no pick fits a 48 px crop
    with pytest.raises(DatasetError, match=r"no usable attempt .* cut off by the image border"):
        build_dataset([tmp_path / "tiny.mcap"], tmp_path / "ds")
    with pytest.raises(DatasetError, match="no episode file was given"):
        build_dataset([], tmp_path / "ds")
    assert not (tmp_path / "ds").exists() and not list(tmp_path.glob(".ds*"))


class FlatTopScorer:
    id = "test-flat-top"

    def __call__(self, rgb: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        centre = depth_m[:, 12:20, 12:20]
        return ((np.nanmax(centre, axis=(1, 2)) - np.nanmin(centre, axis=(1, 2)) < 0.003) & (centre[:, 4, 4] < 0.79)).astype(
            np.float32
        )


class EverythingScorer:
    id = "test-everything"

    def __call__(self, rgb: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        return np.ones(len(rgb), np.float32)


def test_fre_labels_come_from_the_scorer_and_follow_a_new_model(tmp_path: Path, episodes: list[Path]) -> None:
    root = tmp_path / "ds"
    report = build_dataset(episodes[:2], root, BuildConfig(fre_label="good-fraction"), scorer=FlatTopScorer())
    assert report.fre_relabelled_frames == 12
    m = report.manifest
    assert m["fre_label_model"]["id"] == "test-flat-top" and m["fre_unlabelled_frames"] == 0
    assert m["fre_label_model"]["rule"] == (  # a new build counts the detector's default rules
        "good-fraction, good above 0.5, point rules, slope under 40 deg with lip under 1 mm, lip's circle under "
        "1.5 mm (1 sd) with pits, nothing 10 mm higher in reach (3 px)"
    )
    assert "the fraction of the points it calls good" in (root / "README.md").read_text()  # the card
    fre = pq.read_table(root / "fre").to_pandas()
    assert len(fre) == 12
    labels = np.stack(fre.labels.to_numpy())
    assert labels.shape == (12, 12) and (labels >= 0).all() and (labels <= 1).all() and labels.max() > 0
    maps = np.frombuffer(fre.good_maps.iloc[0], np.uint8).reshape(12, 17, 17)
    assert np.allclose(maps.reshape(12, -1).mean(axis=1), labels[0])
    # Adding an episode with another model relabels every frame with that model.
    report = build_dataset(episodes[2:3], root, scorer=EverythingScorer())
    assert report.fre_relabelled_frames == 18
    fre = pq.read_table(root / "fre").to_pandas()
    assert set(fre.label_model) == {"test-everything"}
    maps = np.stack([np.frombuffer(b, np.uint8) for b in fre.good_maps]).reshape(18, 12, -1)
    assert np.allclose(maps.mean(axis=2), np.stack(fre.labels.to_numpy()))
    assert validate_dataset(root).ok
    # Without a scorer, new frames are stored unlabelled and the manifest says so.
    report = build_dataset(episodes[3:4], root)
    assert report.manifest["fre_label_model"] is None and report.manifest["fre_unlabelled_frames"] == 6


def test_fre_labels_count_only_points_the_detector_could_take(tmp_path: Path, episodes: list[Path]) -> None:
    """A scorer that calls everything good labels every region 1 without the geometric rules;
    with them (the default) bare floor (0.8 m from the synthetic camera) and steep points are
    not good, so a region's label is the share of points the detector could choose."""
    from suction_data.dataset.normalize import depth_to_metres
    from suction_data.geometry import grid_points

    off = build_dataset(episodes[:1], tmp_path / "off", BuildConfig(fre_rules=None), scorer=EverythingScorer())
    assert off.manifest["episodes"][0]["calibration"]["extrinsics"][2][3] == pytest.approx(0.8)
    fre = pq.read_table(tmp_path / "off" / "fre").to_pandas()
    assert (np.stack(fre.labels.to_numpy()) == 1).all()
    build_dataset(episodes[:1], tmp_path / "on", BuildConfig(fre_label="good-fraction"), scorer=EverythingScorer())
    fre = pq.read_table(tmp_path / "on" / "fre").to_pandas()
    labels = np.stack(fre.labels.to_numpy())
    assert 0 < labels.mean() < 1
    floor_points = good_floor = 0
    for row in fre.itertuples():
        depth = depth_to_metres(np.frombuffer(row.depth, np.uint16).reshape(row.crop_height, row.crop_width), "mm")
        good = np.frombuffer(row.good_maps, np.uint8).reshape(12, -1)
        for r, region in enumerate(row.regions):
            pts = grid_points(PixelBox(*region), 17) - np.array([row.crop_u0, row.crop_v0])
            z = depth[pts[:, 1], pts[:, 0]]
            floor_points += int((z > 0.795).sum())
            good_floor += int((good[r].astype(bool) & (z > 0.795)).sum())
    assert floor_points > 0 and good_floor == 0
    # The default label, the best point's probability: 1 wherever any point is allowed.
    build_dataset(episodes[:1], tmp_path / "best", scorer=EverythingScorer())
    best = np.stack(pq.read_table(tmp_path / "best" / "fre").to_pandas().labels.to_numpy())
    assert ((best == 1) == (labels > 0)).all() and ((best == 0) == (labels == 0)).all()


def test_shards_load_without_our_code(tmp_path: Path, episodes: list[Path]) -> None:
    import pandas as pd
    import pyarrow.dataset as pads

    root = tmp_path / "ds"
    build_dataset(episodes, root, BuildConfig(val_fraction=0.5))
    n = sum(1 for _ in root.glob("sgpa/*/*.parquet"))
    assert n >= 2
    assert pads.dataset(root / "sgpa", format="parquet").count_rows() == 30 * ROT
    frame = pd.read_parquet(root / "sgpa" / "train")
    assert len(frame) > 0 and frame.label.isin([0, 1]).all()
    meta = pq.read_schema(next(root.glob("sgpa/train/*.parquet"))).metadata[b"suction.dataset"]
    assert json.loads(meta)["version"] == DATASET_FORMAT_VERSION


def test_hugging_face_datasets_reads_the_card_configs(tmp_path: Path, episodes: list[Path]) -> None:
    datasets = pytest.importorskip("datasets")
    root = tmp_path / "ds"
    build_dataset(episodes, root, BuildConfig(val_fraction=0.5))
    card = (root / "README.md").read_text()
    assert card.startswith("---\nlicense: cc-by-4.0") and "task_categories:\n- robotics" in card
    ds = datasets.load_dataset(str(root), "sgpa", cache_dir=str(tmp_path / "hf-cache"))
    m = read_manifest(root)
    assert ds["train"].num_rows == m["counts"]["per_split"]["train"]["sgpa_rows"]
    assert ds["validation"].num_rows == m["counts"]["per_split"]["val"]["sgpa_rows"]
    fre = datasets.load_dataset(str(root), "fre", cache_dir=str(tmp_path / "hf-cache"))
    assert fre["train"].num_rows + fre["validation"].num_rows == 30


def test_validate_catches_tampering(tmp_path: Path, episodes: list[Path]) -> None:
    root = tmp_path / "ds"
    build_dataset(episodes[:2], root)
    shard = next(root.glob("sgpa/*/*.parquet"))
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    (root / "sgpa" / "train" / "stray.parquet").write_bytes(b"x")
    m = json.loads((root / "manifest.json").read_text())
    m["counts"]["attempts_used"] += 1
    (root / "manifest.json").write_text(json.dumps(m))
    problems = " | ".join(validate_dataset(root).problems)
    assert "sha256 differs" in problems and "stray.parquet" in problems and "do not add up" in problems


def test_newer_dataset_version_is_refused(tmp_path: Path, episodes: list[Path]) -> None:
    root = tmp_path / "ds"
    build_dataset(episodes[:1], root)
    m = json.loads((root / "manifest.json").read_text())
    m["format"]["version"] = "2.0"
    (root / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DatasetError, match="upgrade"):
        read_manifest(root)


def test_missing_depth_is_stored_as_zero_in_either_unit() -> None:
    import dataclasses

    from helpers import tiny_attempt
    from suction_data.dataset.build import stored_depth
    from suction_data.episode import DepthImage, DepthUnit

    attempt = tiny_attempt(np.random.default_rng(0), 0, unit=DepthUnit.METRES)
    data = attempt.frame.depth.data.copy()
    data[3, 4] = np.nan  # a metres frame may mark a missing reading NaN
    frame = dataclasses.replace(attempt.frame, depth=DepthImage(data, DepthUnit.METRES))
    attempt = dataclasses.replace(attempt, frame=frame)
    for unit in ("m", "mm"):
        stored = stored_depth(attempt, unit)
        assert stored[3, 4] == 0 and np.isfinite(stored).all(), unit


def test_fre_frames_that_repeat_the_one_before_can_be_left_out(tmp_path: Path, episodes: list[Path]) -> None:
    from dataclasses import replace

    from suction_data.episode import EpisodeWriter, read_episode

    # Attempts 2 and 3 see the frame of attempt 1 (picks that failed before touching the bin);
    # attempt 5 sees attempt 3's again, but after another frame: not a repeat.
    source = read_episode(episodes[0])
    frames = []
    for a in source.attempts:  # the synthetic bin looks the same after every pick: make it change
        rgb = a.frame.rgb.copy()
        rgb[0, 0, 0] = a.index
        frames.append(replace(a.frame, rgb=rgb))
    seen = [frames[0], frames[1], frames[1], frames[1], frames[4], frames[1]]
    path = tmp_path / "repeats.mcap"
    with EpisodeWriter(path, source.meta) as writer:
        for attempt, shown in zip(source.attempts, seen, strict=True):
            writer.write(replace(attempt, frame=replace(attempt.frame, rgb=shown.rgb, depth=shown.depth)))
    skip = BuildConfig(fre_skip_repeats=True, val_fraction=0.0)
    report = build_dataset([path], tmp_path / "skip", skip)
    fre = pq.read_table(tmp_path / "skip" / "fre").to_pandas()
    assert sorted(fre.attempt) == [0, 1, 4, 5]
    assert len(pq.read_table(tmp_path / "skip" / "sgpa").to_pandas()) == 6 * ROT  # every attempt's
    assert report.manifest["episodes"][0]["fre_repeats"] == 2 and "2 FRE frames left out" in report.summary()
    assert report.manifest["counts"]["per_split"]["train"]["fre_frames"] == 4 and validate_dataset(tmp_path / "skip").ok
    assert BuildConfig.from_json(report.manifest["build_config"]) == skip
    kept = build_dataset([path], tmp_path / "kept", BuildConfig(val_fraction=0.0))
    assert len(pq.read_table(tmp_path / "kept" / "fre")) == 6 and "fre_repeats" not in kept.manifest["episodes"][0]
    # Off, the default, leaves the config and its digest as they were before the setting.
    assert "fre_skip_repeats" not in BuildConfig().to_json()
    # The stride counts the frames that are not repeats: 0, 1, 4, 5 -> 0 and 4.
    strided = build_dataset([path], tmp_path / "strided", replace(skip, fre_frame_every=2))
    assert sorted(pq.read_table(tmp_path / "strided" / "fre").to_pandas().attempt) == [0, 4]
    assert strided.manifest["episodes"][0]["fre_repeats"] == 2
    with pytest.raises(SuctionError, match="fre_skip_repeats"):
        BuildConfig(fre_skip_repeats="yes")  # type: ignore[arg-type]


def test_a_build_with_the_bins_walls_grows_with_the_same_config(tmp_path: Path, episodes: list[Path]) -> None:
    from suction_data.dataset.point_rules import PointRules

    walls = PointRules.off(floor_z=0.0, bin_walls_m=(-0.25, -0.15, 0.25, 0.15))
    cfg = BuildConfig(split_by="attempt", fre_rules=walls)
    root = tmp_path / "walls"
    first = build_dataset(episodes[:2], root, cfg).manifest
    # Read back from the manifest, the config is the one given: the next build extends the dataset.
    assert BuildConfig.from_json(first["build_config"]) == cfg
    assert "clear of the bin's walls" in cfg.fre_label_rule
    assert build_dataset(episodes[2:3], root, cfg).manifest["counts"]["episodes"] == 3
    assert BuildConfig(fre_rules=PointRules.off(floor_z=0.0)).to_json().get("fre_bin_walls_m") is None
