"""Datasets shared across labs: merge, filter, export, push, and format upgrades."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

from cli.main import main
from suction_data.dataset import (
    DATASET_FORMAT_VERSION,
    BuildConfig,
    DatasetError,
    build_dataset,
    read_manifest,
)
from suction_data.dataset.format import DatasetVersionError
from suction_data.dataset.hub import push_dataset
from suction_data.dataset.manifest import digest_of, manifest_digest, manifest_digests
from suction_data.dataset.share import DatasetFilter, export_dataset, filter_dataset, merge_datasets
from suction_data.dataset.upgrade import upgrade_dataset
from suction_data.dataset.validate import validate_dataset
from suction_data.episode import EpisodeWriter
from suction_data.synthetic import synthetic_attempts, synthetic_meta

FIXTURE_1_0 = Path(__file__).parent / "data" / "dataset-v1.0"
FIXTURE_1_1 = Path(__file__).parent / "data" / "dataset-v1.1"
FIXTURE_1_2 = Path(__file__).parent / "data" / "dataset-v1.2"
FIXTURE_1_3 = Path(__file__).parent / "data" / "dataset-v1.3"
FIXTURE_1_4 = Path(__file__).parent / "data" / "dataset-v1.4"
#: Every fixture and the steps that upgrade it to the current version.
FIXTURES = {
    FIXTURE_1_0: ["1.0 -> 1.1", "1.1 -> 1.2", "1.2 -> 1.3", "1.3 -> 1.4", "1.4 -> 1.5"],
    FIXTURE_1_1: ["1.1 -> 1.2", "1.2 -> 1.3", "1.3 -> 1.4", "1.4 -> 1.5"],
    FIXTURE_1_2: ["1.2 -> 1.3", "1.3 -> 1.4", "1.4 -> 1.5"],
    FIXTURE_1_3: ["1.3 -> 1.4", "1.4 -> 1.5"],
    FIXTURE_1_4: ["1.4 -> 1.5"],
}
ROT = 16


def write_episode(path: Path, seed: int, attempts: int = 6, **meta: Any) -> Path:
    """A synthetic episode with the given provenance (lab, source, camera, created, ...)."""
    header = dataclasses.replace(synthetic_meta(seed), **meta)
    with EpisodeWriter(path, header) as writer:
        for attempt in synthetic_attempts(np.random.default_rng(seed), attempts):
            # A real robot knows nothing of the simulator's ground truth.
            writer.write(attempt if header.source == "sim" else dataclasses.replace(attempt, sim=None))
    return path


@pytest.fixture(scope="module")
def labs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[Path]]:
    """Episodes of two labs: a simulator run and a real cell with another camera, a month apart."""
    root = tmp_path_factory.mktemp("episodes")
    a = [
        write_episode(root / f"a{i}.mcap", seed=i, lab="lab-a", created="2026-01-05T10:00:00+00:00")
        for i in range(4)
    ]
    b = [
        write_episode(
            root / f"b{i}.mcap",
            seed=10 + i,
            lab="lab-b",
            source="real",
            camera="zivid-2",
            object_set="warehouse-totes",
            created="2026-02-10T10:00:00+00:00",
        )
        for i in range(3)
    ]
    return {"a": a, "b": b}


CONFIG = BuildConfig(val_fraction=0.4, split_seed=3)


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory, labs: dict[str, list[Path]]) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("datasets")
    build_dataset(labs["a"], root / "a", CONFIG)
    build_dataset(labs["b"], root / "b", CONFIG)
    build_dataset(labs["a"] + labs["b"], root / "full", CONFIG)
    return {"a": root / "a", "b": root / "b", "full": root / "full"}


def shard_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.glob("*/*/*.parquet"))}


def test_merge_keeps_provenance_and_equals_a_full_rebuild(tmp_path: Path, built: dict[str, Path]) -> None:
    report = merge_datasets([built["a"], built["b"]], tmp_path / "m")
    merged, full = read_manifest(tmp_path / "m"), read_manifest(built["full"])
    assert validate_dataset(tmp_path / "m").ok
    assert report.episodes == 7 and report.duplicates == []
    for key in ("counts", "class_balance", "provenance", "shards", "episodes", "build_configs"):
        assert merged[key] == full[key], key
    assert shard_bytes(tmp_path / "m") == shard_bytes(built["full"])
    assert manifest_digest(tmp_path / "m") == manifest_digest(built["full"])
    rows = pq.read_table(tmp_path / "m" / "sgpa").to_pandas()
    assert set(rows.lab) == {"lab-a", "lab-b"}
    assert set(rows[rows.lab == "lab-b"].source) == {"real"}
    assert set(rows[rows.lab == "lab-b"].camera) == {"zivid-2"}
    by_lab = {g["lab"]: g for g in merged["provenance"]}
    assert by_lab["lab-b"]["episodes"] == 3 and by_lab["lab-a"]["source"] == "sim"
    assert by_lab["lab-a"]["attempts"] + by_lab["lab-b"]["attempts"] == merged["counts"]["attempts_used"]
    assert merged["lineage"][-1]["op"] == "merge"
    assert [i["manifest_digest"] for i in merged["lineage"][-1]["inputs"]] == [
        manifest_digest(built["a"]),
        manifest_digest(built["b"]),
    ]


def test_merge_drops_duplicate_episodes_by_hash(
    tmp_path: Path, built: dict[str, Path], labs: dict[str, list[Path]]
) -> None:
    build_dataset(labs["a"][:2] + labs["b"][:1], tmp_path / "overlap", CONFIG)
    report = merge_datasets([built["a"], tmp_path / "overlap"], tmp_path / "m")
    assert len(report.duplicates) == 2
    assert {d[1] for d in report.duplicates} == {str(built["a"])}
    expected = tmp_path / "expected"
    build_dataset(labs["a"] + labs["b"][:1], expected, CONFIG)
    assert read_manifest(tmp_path / "m")["counts"] == read_manifest(expected)["counts"]
    assert validate_dataset(tmp_path / "m").ok


def test_merge_keeps_the_whole_copy_of_a_recording_cut_in_one_input(
    tmp_path: Path, built: dict[str, Path], labs: dict[str, list[Path]]
) -> None:
    data = labs["a"][0].read_bytes()
    cut = tmp_path / "cut" / labs["a"][0].name
    cut.parent.mkdir()
    cut.write_bytes(data[: len(data) // 2])
    build_dataset([cut], tmp_path / "cut-ds", CONFIG)
    for inputs in ([tmp_path / "cut-ds", built["a"]], [built["a"], tmp_path / "cut-ds"]):
        report = merge_datasets(inputs, tmp_path / f"m-{inputs[0].name}")
        assert report.cut_copies == [(cut.name, str(built["a"]), str(tmp_path / "cut-ds"))]
        merged = read_manifest(report.root)
        assert merged["counts"] == read_manifest(built["a"])["counts"] and validate_dataset(report.root).ok
        assert merged["lineage"][-1]["cut_copies_dropped"] == 1


def test_merge_recounts_from_the_data_and_refuses_an_inconsistent_input(
    tmp_path: Path, built: dict[str, Path]
) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(built["b"], bad)
    manifest = json.loads((bad / "manifest.json").read_text())
    entry = manifest["episodes"][0]
    split = next(iter(entry["counts"]))
    entry["counts"][split]["held"] += 1  # a manifest that lies about its data
    (bad / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match="not a sound dataset manifest: manifest totals do not add up"):
        merge_datasets([built["a"], bad], tmp_path / "m")
    assert not (tmp_path / "m").exists()
    assert not list(tmp_path.glob(".m.partial*"))


def test_merge_refuses_a_damaged_shard_and_leaves_nothing(tmp_path: Path, built: dict[str, Path]) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(built["b"], bad)
    shard = next(bad.glob("sgpa/*/*.parquet"))
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match="sha256 differs"):
        merge_datasets([built["a"], bad], tmp_path / "m")
    assert not (tmp_path / "m").exists()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"depth_unit": "m"}, "depth_unit 'm'"),
        ({"patch_size": 24}, "patch_size 24"),
        ({"rotations": 8}, "rotations 8"),
    ],
)
def test_merge_refuses_other_geometry_or_depth_unit(
    tmp_path: Path, built: dict[str, Path], labs: dict[str, list[Path]], change: dict, message: str
) -> None:
    build_dataset(labs["b"][:1], tmp_path / "other", dataclasses.replace(CONFIG, **change))
    with pytest.raises(DatasetError, match=message) as err:
        merge_datasets([built["a"], tmp_path / "other"], tmp_path / "m")
    assert "cannot share a dataset" in str(err.value)
    assert not (tmp_path / "m").exists()


def test_merge_refuses_other_format_versions(tmp_path: Path, built: dict[str, Path]) -> None:
    for version, message in (
        ("2.0", "newer than this toolkit reads"),
        ("1.7", "newer than this toolkit writes"),
    ):
        other = tmp_path / f"v{version}"
        shutil.copytree(built["b"], other)
        manifest = json.loads((other / "manifest.json").read_text())
        manifest["format"]["version"] = version
        (other / "manifest.json").write_text(json.dumps(manifest))
        with pytest.raises(DatasetVersionError, match=message):
            merge_datasets([built["a"], other], tmp_path / "m")


def test_merge_of_other_labelling_settings_keeps_each_config(
    tmp_path: Path, built: dict[str, Path], labs: dict[str, list[Path]]
) -> None:
    strict = dataclasses.replace(CONFIG, gradient_threshold_deg=30.0)
    build_dataset(labs["b"], tmp_path / "strict", strict)
    merge_datasets([built["a"], tmp_path / "strict"], tmp_path / "m")
    m = read_manifest(tmp_path / "m")
    assert set(m["build_configs"]) == {CONFIG.digest, strict.digest}
    assert {e["build_config_digest"] for e in m["episodes"] if e["lab"] == "lab-b"} == {strict.digest}
    assert m["build_config_digest"] == CONFIG.digest and m["split"]["mixed"] is False
    assert validate_dataset(tmp_path / "m").ok
    # The merged dataset grows like any other: new episodes are built with its own config.
    extra = write_episode(tmp_path / "extra.mcap", seed=99, lab="lab-c")
    build_dataset([extra], tmp_path / "m")
    grown = read_manifest(tmp_path / "m")
    assert grown["counts"]["episodes"] == 8
    assert validate_dataset(tmp_path / "m").ok


def test_merge_needs_a_licence_when_the_inputs_differ(
    tmp_path: Path, built: dict[str, Path], labs: dict[str, list[Path]]
) -> None:
    build_dataset(labs["b"], tmp_path / "nc", CONFIG, license="cc-by-nc-4.0")
    with pytest.raises(DatasetError, match="different licences"):
        merge_datasets([built["a"], tmp_path / "nc"], tmp_path / "m")
    merge_datasets([built["a"], tmp_path / "nc"], tmp_path / "m", license="cc-by-nc-4.0")
    assert read_manifest(tmp_path / "m")["license"] == "cc-by-nc-4.0"
    assert "license: cc-by-nc-4.0" in (tmp_path / "m" / "README.md").read_text()


def test_filter_by_provenance_date_label_and_kind(tmp_path: Path, built: dict[str, Path]) -> None:
    full = read_manifest(built["full"])
    real = filter_dataset(built["full"], tmp_path / "real", DatasetFilter(sources=("real",)))
    assert real.episodes_kept == 3 and real.episodes_dropped == 4
    assert read_manifest(tmp_path / "real")["counts"] == read_manifest(built["b"])["counts"]
    assert shard_bytes(tmp_path / "real") == shard_bytes(built["b"])

    january = filter_dataset(
        built["full"], tmp_path / "jan", DatasetFilter(since="2026-01-01", until="2026-01-31")
    )
    assert {e["lab"] for e in january.manifest["episodes"]} == {"lab-a"}

    held = filter_dataset(built["full"], tmp_path / "held", DatasetFilter(label=1, kinds=("sgpa",)))
    m = read_manifest(tmp_path / "held")
    assert validate_dataset(tmp_path / "held").ok
    assert m["counts"]["attempts_used"] == full["class_balance"]["all"]["after_relabel"]["positive"]
    assert m["class_balance"]["all"]["after_relabel"]["positive_fraction"] == 1.0
    assert not list((tmp_path / "held").glob("fre/*/*.parquet"))
    assert set(pq.read_table(tmp_path / "held" / "sgpa").column("label").to_pylist()) == {1}
    assert held.rows_kept + held.rows_dropped == sum(s["rows"] for s in full["shards"])
    assert held.shards_rewritten > 0

    val = filter_dataset(
        built["full"], tmp_path / "val", DatasetFilter(splits=("val",), labs=("lab-a", "lab-b"))
    )
    assert {s["split"] for s in val.manifest["shards"]} == {"val"}
    assert validate_dataset(tmp_path / "val").ok
    assert m["lineage"][-1]["filter"] == {"label": 1, "kinds": ["sgpa"]}


def test_filter_that_matches_nothing_says_what_is_there(tmp_path: Path, built: dict[str, Path]) -> None:
    with pytest.raises(DatasetError, match="lab values present: 'lab-a', 'lab-b'"):
        filter_dataset(built["full"], tmp_path / "none", DatasetFilter(labs=("lab-z",)))
    with pytest.raises(DatasetError, match="label must be 0 or 1"):
        DatasetFilter(label=2)
    with pytest.raises(DatasetError, match="not an ISO date"):
        filter_dataset(built["full"], tmp_path / "none", DatasetFilter(since="last tuesday"))
    assert not (tmp_path / "none").exists()


def test_export_is_a_hub_repository_that_datasets_loads(tmp_path: Path, built: dict[str, Path]) -> None:
    datasets = pytest.importorskip("datasets")
    report = export_dataset(built["full"], tmp_path / "hf", pretty_name=None)
    root = tmp_path / "hf"
    card = (root / "README.md").read_text()
    head = card.split("---")[1]
    for line in (
        "license: cc-by-4.0",
        "task_categories:\n- robotics",
        "config_name: sgpa",
        "config_name: fre",
    ):
        assert line in head
    assert "size_categories:\n- n<1K" in head
    assert "@article{han2019suction" in card and "arXiv:1906.02995" in card
    assert "*.parquet filter=lfs" in (root / ".gitattributes").read_text()
    assert validate_dataset(root).ok
    assert manifest_digest(root) == manifest_digest(built["full"])
    assert report.shards == len(read_manifest(built["full"])["shards"])
    per = read_manifest(root)["counts"]["per_split"]
    sgpa = datasets.load_dataset(str(root), "sgpa")
    assert sgpa["train"].num_rows == per["train"]["sgpa_rows"]
    assert sgpa["validation"].num_rows == per["val"]["sgpa_rows"]
    fre = datasets.load_dataset(str(root), "fre")
    assert fre["train"].num_rows == per["train"]["fre_frames"]
    with pytest.raises(DatasetError, match="unknown export format"):
        export_dataset(built["full"], tmp_path / "x", format="tfrecord")
    # A name YAML would otherwise split (a colon) stays one string in the card's header.
    import yaml

    for i, name in enumerate(("Suction: lab A #2", "2024", "0x1F")):  # a number would read as one
        export_dataset(built["full"], tmp_path / f"named-{i}", pretty_name=name)
        header = (tmp_path / f"named-{i}" / "README.md").read_text().split("---\n")[1]
        assert yaml.safe_load(header)["pretty_name"] == name


class FakeHub:
    def __init__(self, fail: bool = False) -> None:
        self.calls: list[tuple[str, dict]] = []
        self.fail = fail

    def create_repo(self, repo_id: str, **kwargs: Any) -> None:
        self.calls.append(("create_repo", {"repo_id": repo_id, **kwargs}))

    def upload_folder(self, **kwargs: Any) -> str:
        if self.fail:
            raise ConnectionError("no route to host")
        self.calls.append(("upload_folder", kwargs))
        return f"https://huggingface.co/datasets/{kwargs['repo_id']}/commit/abc"


def test_push_validates_then_uploads_as_a_dataset_repository(tmp_path: Path, built: dict[str, Path]) -> None:
    export_dataset(built["a"], tmp_path / "hf")
    hub = FakeHub()
    report = push_dataset(tmp_path / "hf", "lab-a/suction-picks", private=True, api=hub)
    assert [c[0] for c in hub.calls] == ["create_repo", "upload_folder"]
    assert hub.calls[0][1] == {
        "repo_id": "lab-a/suction-picks",
        "repo_type": "dataset",
        "private": True,
        "exist_ok": True,
    }
    assert (
        hub.calls[1][1]["folder_path"] == str(tmp_path / "hf") and hub.calls[1][1]["repo_type"] == "dataset"
    )
    assert report.url.endswith("/commit/abc") and report.files >= 6
    with pytest.raises(DatasetError, match="OWNER/NAME"):
        push_dataset(tmp_path / "hf", "no-owner", api=hub)
    with pytest.raises(DatasetError, match="not an export"):
        push_dataset(built["a"], "lab-a/x", api=hub)
    with pytest.raises(DatasetError, match="failed: ConnectionError"):
        push_dataset(tmp_path / "hf", "lab-a/x", api=FakeHub(fail=True))
    next((tmp_path / "hf").glob("sgpa/*/*.parquet")).write_bytes(b"damaged")
    with pytest.raises(DatasetError, match="does not validate"):
        push_dataset(tmp_path / "hf", "lab-a/x", api=hub)


@pytest.mark.parametrize("fixture", list(FIXTURES), ids=lambda p: p.name)
def test_each_fixture_reads_and_upgrades(tmp_path: Path, fixture: Path) -> None:
    stored = json.loads((fixture / "manifest.json").read_text())["format"]["version"]
    # Read as it is: an older minor is upgraded in memory.
    old = read_manifest(fixture)
    assert old["format"] == {"name": "suction-dataset", "version": DATASET_FORMAT_VERSION, "stored": stored}
    before_1_2 = fixture in (FIXTURE_1_0, FIXTURE_1_1)  # no camera, and the paper's FRE labels
    assert all((e["calibration"] is None) == before_1_2 for e in old["episodes"])
    # As it was labelled.
    labelled = (old["build_config"]["fre_label"], old["build_config"]["fre_point_rules"])
    assert labelled == (("good-fraction", False) if before_1_2 else ("best-point", True))
    assert validate_dataset(fixture).ok
    copy = tmp_path / "ds"
    shutil.copytree(fixture, copy)
    report = upgrade_dataset(copy)
    assert report.steps == FIXTURES[fixture]
    on_disk = json.loads((copy / "manifest.json").read_text())
    assert on_disk["format"]["version"] == DATASET_FORMAT_VERSION
    assert all(e["build_config_digest"] == on_disk["build_config_digest"] for e in on_disk["episodes"])
    assert on_disk["lineage"][-1]["op"] == "upgrade" and on_disk["lineage"][-1]["from"] == stored
    assert validate_dataset(copy).ok
    assert on_disk["counts"] == old["counts"] and on_disk["fre_label_model"] == old["fre_label_model"]
    assert manifest_digest(copy) == manifest_digest(fixture)
    # Its identity under each toolkit that read it: first as its own version's reader saw it (the
    # manifest as stored), then one per minor since, today's last; once upgraded, only today's.
    digests = manifest_digests(fixture)
    assert digests[0] == digest_of(json.loads((fixture / "manifest.json").read_text()))
    assert digests[-1] == manifest_digest(fixture) and len(set(digests)) == len(digests) > 1
    assert manifest_digests(copy) == [manifest_digest(copy)]
    assert shard_bytes(copy) == shard_bytes(fixture)
    assert not upgrade_dataset(copy).changed
    # Into a new folder, the source untouched.
    report = upgrade_dataset(fixture, tmp_path / "new")
    assert report.copied_shards == 4 and validate_dataset(tmp_path / "new").ok
    assert json.loads((fixture / "manifest.json").read_text())["format"]["version"] == stored
    # Relabelling and filtering an old dataset rewrite shards under the digest it stored.
    relabelled = tmp_path / "relabelled"
    shutil.copytree(fixture, relabelled)
    # The model that labelled it, under the rule it used: nothing to do; another model: all.
    assert (
        build_dataset([], relabelled, scorer=_HalfScorer("fixture-height-scorer")).fre_relabelled_frames == 0
    )
    assert build_dataset([], relabelled, scorer=_HalfScorer()).fre_relabelled_frames > 0
    assert validate_dataset(relabelled).ok
    filter_dataset(fixture, tmp_path / "filtered", DatasetFilter(label=1))
    assert validate_dataset(tmp_path / "filtered").ok


class _HalfScorer:
    def __init__(self, id: str = "test-half") -> None:
        self.id = id

    def __call__(self, rgb: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        return np.full(len(rgb), 0.5, np.float32)


@pytest.mark.parametrize("fixture", list(FIXTURES), ids=lambda p: p.name)
def test_an_old_dataset_grows_into_the_current_version(
    tmp_path: Path, labs: dict[str, list[Path]], fixture: Path
) -> None:
    copy = tmp_path / "ds"
    shutil.copytree(fixture, copy)
    build_dataset(labs["a"][:1], copy)
    m = json.loads((copy / "manifest.json").read_text())
    assert m["format"]["version"] == DATASET_FORMAT_VERSION and m["counts"]["episodes"] == 3
    # The new episode records its camera; episodes from before 1.2 stay without (their FRE
    # labels cannot use the geometric rules).
    calibrated = 1 if fixture in (FIXTURE_1_0, FIXTURE_1_1) else 3
    assert sum(e["calibration"] is not None for e in m["episodes"]) == calibrated
    assert validate_dataset(copy).ok


def test_newer_minor_is_read_but_not_written(
    tmp_path: Path, built: dict[str, Path], labs: dict[str, list[Path]]
) -> None:
    newer = tmp_path / "newer"
    shutil.copytree(built["a"], newer)
    manifest = json.loads((newer / "manifest.json").read_text())
    manifest["format"]["version"] = "1.9"
    manifest["added_by_1_9"] = {"anything": True}
    (newer / "manifest.json").write_text(json.dumps(manifest))
    assert read_manifest(newer)["counts"] == read_manifest(built["a"])["counts"]
    with pytest.raises(DatasetVersionError, match="newer than this toolkit writes"):
        build_dataset(labs["b"][:1], newer)
    with pytest.raises(DatasetVersionError, match="nothing to upgrade"):
        upgrade_dataset(newer)
    older_major = tmp_path / "old-major"
    shutil.copytree(built["a"], older_major)
    manifest["format"]["version"] = "0.3"
    (older_major / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetVersionError, match="older major version"):
        read_manifest(older_major)


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    captured = capsys.readouterr()
    return int(exit_info.value.code or 0), " ".join(captured.out.split()), captured.err


def test_cli_merge_filter_export_upgrade(
    tmp_path: Path, built: dict[str, Path], labs: dict[str, list[Path]], capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = run(
        ["dataset", "merge", str(built["a"]), str(built["b"]), "--out", str(tmp_path / "m")], capsys
    )
    assert code == 0, err
    assert "7 episodes from 2 datasets (0 duplicates dropped)" in out
    f = str(tmp_path / "f")
    code, out, err = run(
        ["dataset", "filter", str(tmp_path / "m"), "--out", f, "--lab", "lab-b", "--label", "0"], capsys
    )
    assert code == 0, err
    assert "kept 3 episodes (4 dropped)" in out
    code, out, _ = run(["dataset", "export", f, "--out", str(tmp_path / "hf")], capsys)
    assert code == 0 and "suction dataset push" in out
    code, out, _ = run(["dataset", "info", f], capsys)
    assert "real/lab-b/synthetic/zivid-2/20 mm/warehouse-totes: 3" in out
    copy = tmp_path / "old"
    shutil.copytree(FIXTURE_1_0, copy)
    code, out, _ = run(["dataset", "upgrade", str(copy)], capsys)
    assert code == 0 and "format 1.0 -> 1.5 (1.0 -> 1.1, 1.1 -> 1.2, 1.2 -> 1.3, 1.3 -> 1.4, 1.4 -> 1.5)" in out
    code, out, _ = run(["dataset", "push", str(tmp_path / "hf"), "--repo", "bad"], capsys)
    assert code == 1
    build_dataset(labs["b"][:1], tmp_path / "metres", dataclasses.replace(CONFIG, depth_unit="m"))
    code, _, err = run(
        ["dataset", "merge", str(built["a"]), str(tmp_path / "metres"), "--out", str(tmp_path / "x")], capsys
    )
    assert code == 1
    assert (
        err.startswith("error: cannot combine") and "depth_unit" in err and len(err.strip().splitlines()) == 1
    )
