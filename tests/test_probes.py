"""Probes: simulation's labels at many pixels of a frame, from collection to dataset to training."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from cli.main import main
from sim_collect import seal
from sim_collect.collector import CollectConfig, collect
from sim_collect.probe import ProbeConfig
from sim_collect.scene import SceneConfig
from suction_data.dataset import BuildConfig, build_dataset, read_manifest
from suction_data.dataset.format import DATASET_FORMAT_VERSION, DatasetError
from suction_data.dataset.schema import consistency_problems
from suction_data.dataset.share import merge_datasets
from suction_data.dataset.stats import shard_counts
from suction_data.dataset.validate import validate_dataset
from suction_data.episode import EpisodeWriter, Probes, codec, read_episode
from suction_data.errors import ConfigError, CorruptEpisodeError, EpisodeError
from suction_data.synthetic import synthetic_attempts, synthetic_meta
from suction_train.data import ShardStream

CREATED = "2026-01-01T00:00:00+00:00"
FIXTURE_1_3 = Path(__file__).parent / "data" / "dataset-v1.3"


def _cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """Exit code and standard error of ``suction ARGV``."""
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    return int(exit_info.value.code or 0), capsys.readouterr().err


def _small(out: Path, **kw) -> CollectConfig:  # type: ignore[no-untyped-def]
    base = dict(out=out, picks=6, objects="primitives", seed=3, rearrange_every=3, created=CREATED,
                scene=SceneConfig(objects=(5, 6)))  # fmt: skip
    base.update(kw)
    return CollectConfig(**base)  # type: ignore[arg-type]


def _probes(rng: np.random.Generator, n: int) -> Probes:
    """Probes inside the synthetic bin, a third of them passing."""
    pixels = np.stack([rng.integers(200, 440, n), rng.integers(170, 310, n)], axis=1)
    outcomes = tuple(seal.HELD if x < 1 / 3 else seal.GAP for x in rng.random(n))
    return Probes(pixels, outcomes)


def _episode_with_probes(path: Path, seed: int, attempts: int = 4, probes: int = 5) -> Path:
    rng = np.random.default_rng(seed)
    with EpisodeWriter(path, synthetic_meta(seed)) as w:
        for a in synthetic_attempts(rng, attempts):
            w.write(dataclasses.replace(a, probes=_probes(rng, probes)))
    return path


@pytest.fixture(scope="module")
def probed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A dataset of six synthetic episodes with probes on every frame, half of them validation."""
    root = tmp_path_factory.mktemp("probed")
    eps = [_episode_with_probes(root / f"ep{i}.mcap", 40 + i) for i in range(6)]
    build_dataset(eps, root / "ds", BuildConfig(val_fraction=0.5, split_seed=1, rotations=4))
    return root / "ds"


# -- the episode channel ---------------------------------------------------------------------------


def test_probes_round_trip_and_episodes_without_them_read_as_before(tmp_path: Path) -> None:
    path = _episode_with_probes(tmp_path / "p.mcap", 1)
    ep = read_episode(path, strict=True)
    assert ep.meta.extra is not None and all(a.probes is not None and len(a.probes) == 5 for a in ep.attempts)
    rng = np.random.default_rng(1)
    written = [dataclasses.replace(a, probes=_probes(rng, 5)) for a in synthetic_attempts(rng, 4)]
    assert ep.attempts == written
    plain = tmp_path / "plain.mcap"
    with EpisodeWriter(plain, synthetic_meta(2)) as w:
        for a in synthetic_attempts(np.random.default_rng(2), 2):
            w.write(a)
    assert all(a.probes is None for a in read_episode(plain).attempts)
    assert b"/sim/probes" not in plain.read_bytes()  # the channel comes with the first probes
    from suction_data.episode import summarize

    passed = sum(int(a.probes.passed.sum()) for a in written if a.probes is not None)
    assert (summarize(path).probes, summarize(path).probes_passed) == (20, passed)
    assert summarize(plain).probes == 0


def test_probes_are_checked(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="outcomes"):
        Probes(np.zeros((3, 2), np.int64), ("held",))
    with pytest.raises(ConfigError, match=r"\(N, 2\) integers"):
        Probes(np.zeros((3, 2)), ("held",) * 3)
    a = next(iter(synthetic_attempts(np.random.default_rng(0), 1)))
    with pytest.raises(ConfigError, match="outside"):
        dataclasses.replace(a, probes=Probes(np.array([[640, 10]]), ("held",)))
    with pytest.raises(ConfigError, match="simulation"):
        dataclasses.replace(a, sim=None, probes=Probes(np.array([[1, 1]]), ("held",)))
    real = dataclasses.replace(synthetic_meta(0), source="real")
    with EpisodeWriter(tmp_path / "r.mcap", real) as w, pytest.raises(EpisodeError, match="simulation"):
        w.write(dataclasses.replace(a, probes=Probes(np.array([[1, 1]]), ("held",))))
    for bad in (b'{"u": [1], "v": [1, 2], "outcome": ["held"]}', b'{"u": [1.5], "v": [1], "outcome": ["held"]}',
                b'{"u": [1], "v": [1], "outcome": [""]}', b'{"u": 1, "v": 1, "outcome": "held"}'):  # fmt: skip
        with pytest.raises(CorruptEpisodeError):
            codec.decode_probes(bad)


# -- collection ------------------------------------------------------------------------------------


def test_probing_changes_no_pick_and_labels_as_a_pick_would(tmp_path: Path) -> None:
    plain = collect(_small(tmp_path / "plain"))
    probed = collect(_small(tmp_path / "probed", probes=ProbeConfig(points=30)))
    assert (plain.picks, plain.outcomes) == (probed.picks, probed.outcomes)
    for a_path, b_path in zip(plain.episodes, probed.episodes, strict=True):
        a_ep, b_ep = read_episode(a_path), read_episode(b_path)
        assert [dataclasses.replace(a, probes=None) for a in b_ep.attempts] == a_ep.attempts
        for attempt in b_ep.attempts:
            assert attempt.probes is not None and 0 < len(attempt.probes) <= 30
            assert set(attempt.probes.outcomes) <= set(seal.OUTCOMES) - {seal.DROPPED}
            assert len({tuple(p) for p in attempt.probes.pixels.tolist()}) == len(attempt.probes)
    again = collect(_small(tmp_path / "again", probes=ProbeConfig(points=30)))
    assert [p.read_bytes() for p in again.episodes] == [p.read_bytes() for p in probed.episodes]


def test_probe_only_collection_picks_where_the_probes_passed(tmp_path: Path) -> None:
    result = collect(_small(tmp_path / "oracle", policy="probe-oracle", probes=ProbeConfig(points=80)))
    attempts = [a for p in result.episodes for a in read_episode(p).attempts]
    assert attempts and all(a.action.policy == "probe-oracle" for a in attempts)
    for a in attempts:
        assert a.probes is not None
        passed = {tuple(p) for p in a.probes.pixels[a.probes.passed].tolist()}
        assert a.action.pixel in passed
    # The checks a probe runs are those of the pick before its lift: the oracle's picks seal.
    assert all(a.sim is not None and a.sim.outcome in (seal.HELD, seal.DROPPED) for a in attempts)


def test_probe_options_are_checked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ConfigError, match="probe-oracle"):
        _small(tmp_path / "x", policy="probe-oracle")
    with pytest.raises(ConfigError, match="probe points"):
        ProbeConfig(points=-1)
    code, err = _cli(["collect", "--out", str(tmp_path / "y"), "--picks", "2", "--policy", "probe-oracle"], capsys)
    assert code == 1 and "--probe-points" in err and "Traceback" not in err
    assert not (tmp_path / "y").exists()


def test_resume_refuses_other_probes_and_reads_older_collections_as_without(tmp_path: Path) -> None:
    out = tmp_path / "c"
    collect(_small(out, picks=3, probes=ProbeConfig(points=10)))
    with pytest.raises(ConfigError, match="probes"):
        collect(_small(out, picks=3, resume=True))
    manifest = json.loads((out / "collection.json").read_text())
    manifest["config"].pop("probes")  # as written before probes existed
    (out / "collection.json").write_text(json.dumps(manifest))
    assert collect(_small(out, picks=3, resume=True)).resumed_picks == 3


# -- the dataset -----------------------------------------------------------------------------------


def test_probes_become_sgpa_rows_marked_and_counted_apart(probed: Path) -> None:
    m = read_manifest(probed)
    assert m["format"]["version"] == DATASET_FORMAT_VERSION and validate_dataset(probed).ok
    per = m["counts"]["per_split"]
    assert sum(s["probe_points"] for s in per.values()) == 6 * 4 * 5
    assert sum(s["attempts"] for s in per.values()) == 6 * 4
    rows, recounted = 0, {split: dict.fromkeys(("attempts", "probe_points", "probe_passing", "positive"), 0)
                          for split in per}  # fmt: skip
    for shard in (s for s in m["shards"] if s["kind"] == "sgpa"):
        t = pq.read_table(probed / shard["path"]).to_pydict()
        rows += len(t["label"])
        for source, label, outcome, policy, relabelled in zip(
            t["label_source"], t["label"], t["sim_outcome"], t["policy"], t["relabelled"], strict=True
        ):
            assert source in ("pick", "probe")
            if source == "probe":
                assert label == int(outcome == seal.HELD) and policy == "probe" and not relabelled
        counts = shard_counts(probed / shard["path"], "sgpa", 4)
        for key in recounted[shard["split"]]:
            recounted[shard["split"]][key] += counts[key]
    assert recounted == {split: {k: per[split][k] for k in recounted[split]} for split in per}
    assert rows == sum(s["sgpa_rows"] for s in per.values()) == (6 * 4 + 6 * 4 * 5) * 4
    # Validation recounts them: a manifest that says otherwise is caught.
    ep = m["episodes"][0]
    split = next(iter(ep["counts"]))
    ep["counts"][split]["probe_points"] += 1
    assert "do not add up" in " ".join(consistency_problems(m))


def test_probes_only_episodes_give_their_probes_and_frames_not_their_picks(tmp_path: Path) -> None:
    from suction_data.dataset.card import render_card
    from suction_data.dataset.manifest import sha256_file

    eps = [_episode_with_probes(tmp_path / f"ep{i}.mcap", 50 + i) for i in range(3)]
    oracle = sha256_file(eps[0])
    cfg = BuildConfig(rotations=4, val_fraction=0.0, probes_only=(oracle,))
    report = build_dataset(eps, tmp_path / "ds", cfg)
    m = report.manifest
    t = pq.read_table(tmp_path / "ds" / "sgpa").to_pandas()
    mine = t[t.episode_sha256 == oracle]
    assert len(mine) == 4 * 5 * 4 and set(mine.label_source) == {"probe"}  # 4 frames x 5 probes x 4 rotations
    others = t[t.episode_sha256 != oracle]
    assert (others.label_source == "pick").sum() == 2 * 4 * 4 and (others.label_source == "probe").sum() == 2 * 4 * 5 * 4
    # Its frames still become FRE samples.
    fre = pq.read_table(tmp_path / "ds" / "fre").to_pandas()
    assert (fre.episode_sha256 == oracle).sum() == 4
    entry = next(e for e in m["episodes"] if e["sha256"] == oracle)
    assert entry["picks_left_out"] == 4 and validate_dataset(tmp_path / "ds").ok
    assert sum(s["attempts"] for s in m["counts"]["per_split"].values()) == 2 * 4
    assert "the picks of 4 attempts left out (probes only)" in report.summary()
    assert "1 chosen episode (by file sha256) gives the rows of its probes" in render_card(m)
    assert BuildConfig.from_json(m["build_config"]) == cfg and build_dataset(eps, tmp_path / "ds").already_present
    # Without the setting, the config (and its digest) is what it was before the setting existed.
    assert "probes_only" not in BuildConfig().to_json()
    with pytest.raises(ConfigError, match="probes_only"):
        BuildConfig(probes_only=("ep0.mcap",))


def test_probe_fraction_is_the_share_of_a_regions_probes_that_held() -> None:
    from suction_data.dataset.fre import probe_labels
    from suction_data.geometry import PixelBox

    regions = [PixelBox(0, 0, 10, 10), PixelBox(5, 0, 15, 10)]  # overlapping, as FRE's regions do
    pixels = np.array([[1, 1], [6, 2], [9, 9], [12, 3], [20, 20]])
    outcomes = (seal.HELD, seal.GAP, seal.HELD, seal.HELD, seal.HELD)
    assert probe_labels(regions, pixels, outcomes).tolist() == pytest.approx([2 / 3, 2 / 3])
    assert probe_labels(regions, pixels[:3], outcomes[:3]).tolist() == pytest.approx([2 / 3, 1 / 2])
    assert probe_labels([*regions, PixelBox(30, 30, 40, 40)], pixels, outcomes) is None  # unknown, not 0


def _episode_probing_the_bin(path: Path, seed: int, probes: int) -> Path:
    """A synthetic episode whose frames hold ``probes`` probes over the whole bin (0: none)."""
    from suction_data.synthetic import BIN_BOX

    rng = np.random.default_rng(seed)
    with EpisodeWriter(path, synthetic_meta(seed)) as w:
        for a in synthetic_attempts(rng, 3):
            if probes:
                pixels = np.stack([rng.integers(BIN_BOX[0], BIN_BOX[2], probes),
                                   rng.integers(BIN_BOX[1], BIN_BOX[3], probes)], axis=1)  # fmt: skip
                outcomes = tuple(seal.HELD if x < 0.4 else seal.TORQUE for x in rng.random(probes))
                a = dataclasses.replace(a, probes=Probes(pixels, outcomes))
            w.write(a)
    return path


def test_fre_frames_labelled_by_their_probes_need_no_model(tmp_path: Path) -> None:
    from suction_data.dataset.build import decode_fre_frame
    from suction_data.dataset.fre import PROBE_TRUTH, probe_labels
    from suction_train.config import preset
    from suction_train.train import train

    eps = [_episode_probing_the_bin(tmp_path / f"ep{i}.mcap", 60 + i, 600) for i in range(4)]
    bare = _episode_probing_the_bin(tmp_path / "bare.mcap", 70, 0)
    cfg = BuildConfig(fre_label="probe-fraction", split_by="attempt", val_fraction=0.4, rotations=2)
    report = build_dataset([*eps, bare], tmp_path / "ds", cfg)
    m = report.manifest
    assert validate_dataset(tmp_path / "ds").ok
    assert m["fre_label_model"]["id"] == PROBE_TRUTH and m["fre_unlabelled_frames"] == 0
    assert m["fre_label_model"]["rule"] == "probe-fraction, the frame's probes"
    assert sum(s["fre_frames"] for s in m["counts"]["per_split"].values()) == 4 * 3
    assert next(e for e in m["episodes"] if e["name"] == "bare.mcap")["fre_without_probes"] == 3
    assert report.summary().endswith("; 3 FRE frames left out for want of a probe in every region; "
                                     "12 FRE frames labelled by their probes")  # fmt: skip
    assert "the share of the frame's probes in the region that held" in (tmp_path / "ds" / "README.md").read_text()
    # Each frame's labels are its own probes' shares, in its regions' order.
    by_attempt = {(p.name, a.index): a for p in eps for a in read_episode(p).attempts}
    names = {e["sha256"]: e["name"] for e in m["episodes"]}
    for shard in (s for s in m["shards"] if s["kind"] == "fre"):
        cols = pq.read_table(tmp_path / "ds" / shard["path"]).to_pydict()
        for j in range(len(cols["labels"])):
            _crop, _depth, regions = decode_fre_frame(cols, j, cfg.depth_unit)
            a = by_attempt[(names[cols["episode_sha256"][j]], cols["attempt"][j])]
            want = probe_labels(regions, a.probes.pixels, a.probes.outcomes)
            assert cols["labels"][j] == pytest.approx(want.tolist()) and cols["label_model"][j] == PROBE_TRUTH
            assert 0 < np.mean(cols["labels"][j]) < 1
    # A scorer given to a later build labels nothing: the truth stays.
    class Everything:
        id = "everything"

        def __call__(self, rgb: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
            return np.ones(len(rgb), np.float32)

    assert build_dataset([], tmp_path / "ds", scorer=Everything()).fre_relabelled_frames == 0
    assert read_manifest(tmp_path / "ds")["fre_label_model"]["id"] == PROBE_TRUTH
    assert train(tmp_path / "ds", tmp_path / "fre", preset("smoke", "fre", epochs=1)).complete
    # Frames without probes cannot be labelled by them: such datasets do not merge.
    build_dataset([bare], tmp_path / "scored", BuildConfig(split_by="attempt", val_fraction=0.4, rotations=2),
                  scorer=Everything())  # fmt: skip
    with pytest.raises(DatasetError, match=r"labels FRE frames by a model .'best-point'., .* by their probes"):
        merge_datasets([tmp_path / "ds", tmp_path / "scored"], tmp_path / "merged")
    assert not (tmp_path / "merged").exists()


def test_a_format_1_3_dataset_reads_as_picks_and_filtering_it_writes_the_column(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    m = read_manifest(FIXTURE_1_3)
    assert m["format"]["stored"] == "1.3"
    assert all(c["probe_points"] == 0 for c in m["counts"]["per_split"].values())
    assert validate_dataset(FIXTURE_1_3).ok
    code, err = _cli(["dataset", "filter", str(FIXTURE_1_3), "--out", str(tmp_path / "f"), "--label", "1"], capsys)
    assert code == 0, err
    for shard in (s for s in read_manifest(tmp_path / "f")["shards"] if s["kind"] == "sgpa"):
        assert set(pq.read_table(tmp_path / "f" / shard["path"]).column("label_source").to_pylist()) == {"pick"}
    assert validate_dataset(tmp_path / "f").ok


# -- training --------------------------------------------------------------------------------------


def _shown(root: Path, weights: tuple[float, float], split: str = "train", shuffle: bool = True) -> int:
    """Rows one epoch shows with (pick, probe) weights."""
    stream = ShardStream(root, "sgpa", split, 16, input_size=32, shuffle=shuffle, weights=(*weights, 1.0))
    return sum(len(t) for _, _, t in stream)


def test_training_shows_each_source_by_its_weight(probed: Path) -> None:
    per = read_manifest(probed)["counts"]["per_split"]["train"]
    picks, probes = per["attempts"] * 4, per["probe_points"] * 4
    assert _shown(probed, (1.0, 1.0)) == picks + probes
    assert _shown(probed, (1.0, 0.0)) == picks
    assert _shown(probed, (0.0, 1.0)) == probes
    assert _shown(probed, (3.0, 1.0)) == 3 * picks + probes
    half = _shown(probed, (1.0, 0.5))
    assert picks + 0.3 * probes < half < picks + 0.7 * probes
    # Validation shows every row of a kept source once.
    val = read_manifest(probed)["counts"]["per_split"]["val"]
    assert _shown(probed, (3.0, 0.0), "val", shuffle=False) == val["attempts"] * 4


def test_train_cli_takes_the_weights(probed: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, err = _cli(["train", "sgpa", str(probed), "--out", str(tmp_path / "run"), "--preset", "smoke", "--epochs", "1",
                 "--pick-weight", "2", "--probe-weight", "0.5", "--precision", "fp32"], capsys)  # fmt: skip
    assert code == 0, err
    train = json.loads((tmp_path / "run" / "config.json").read_text())["train"]
    assert (train["pick_weight"], train["probe_weight"]) == (2.0, 0.5)
    code, err = _cli(["train", "sgpa", str(probed), "--out", str(tmp_path / "plain"), "--preset", "smoke",
                      "--epochs", "1", "--precision", "fp32"], capsys)  # fmt: skip
    assert code == 0, err
    assert "probe_weight" not in json.loads((tmp_path / "plain" / "config.json").read_text())["train"]
