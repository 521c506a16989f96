"""A dataset from another lab is untrusted input: every crafted manifest or shard is refused with
one clear line, nothing outside the output folder changes, and what is accepted reads exactly as
the clean dataset does."""

from __future__ import annotations

import json
import os
import shutil
import stat
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
from hostile import CASES, COMMANDS, MAY_ACCEPT, VICTIM_BYTES, clean_dataset, snapshot, write_episodes
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cli.main import main
from suction_data.atomic import write_atomic
from suction_data.dataset import DatasetError, build_dataset, read_manifest
from suction_data.dataset.share import export_dataset
from suction_data.dataset.validate import validate_dataset
from suction_data.errors import SuctionError
from suction_data.paths import UnsafePathError, inside, path_problem


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("clean")
    episodes = write_episodes(root / "episodes", n=3)
    return {
        "ds": clean_dataset(root / "ds", episodes[:2]),
        "other": clean_dataset(root / "other", episodes[2:]),
        "episodes": root / "episodes",
    }


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    try:
        main(argv)
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    return code, capsys.readouterr().err


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_crafted_dataset_is_refused_by_every_command_and_changes_nothing_outside(
    tmp_path: Path, clean: dict[str, Path], case: str, capsys: pytest.CaptureFixture[str]
) -> None:
    victim = tmp_path / "victim.txt"
    victim.write_bytes(VICTIM_BYTES)
    ds = tmp_path / "ds"
    shutil.copytree(clean["ds"], ds)
    other = tmp_path / "other"
    shutil.copytree(clean["other"], other)
    CASES[case](ds, victim)
    for name, command in COMMANDS.items():
        argv, out = command(ds, other, tmp_path / f"out-{name}")
        before = snapshot(tmp_path, skip=(out,))
        code, err = _run(argv, capsys)
        assert snapshot(tmp_path, skip=(out,)) == before, f"{name} changed files outside {out}"
        assert victim.read_bytes() == VICTIM_BYTES
        assert "Traceback" not in err, err
        if name in MAY_ACCEPT.get(case, ()):
            continue
        assert code == 1, f"{name} accepted {case!r}: {err}"
        assert err.strip().splitlines()[-1].startswith("error: "), err
        if out != ds:
            assert not out.exists() and not list(tmp_path.glob(f".{out.name}*")), f"{name} left {out}"


def test_every_problem_names_its_entry(tmp_path: Path, clean: dict[str, Path]) -> None:
    ds = tmp_path / "ds"
    shutil.copytree(clean["ds"], ds)
    m = json.loads((ds / "manifest.json").read_text())
    m["episodes"][0]["shards"][0]["rows"] = "many"
    m["episodes"][1]["attempts"] = 10**15
    (ds / "manifest.json").write_text(json.dumps(m))
    problems = validate_dataset(ds).problems
    assert problems == [
        "manifest.episodes[0].shards[0].rows: a string, not a whole number",
        f"manifest.episodes[1].attempts: {10**15} is out of range [0, {10**9}]",
    ]
    with pytest.raises(DatasetError, match=r"episodes\[0\].shards\[0\].rows: a string, not a whole number \(and 1 more\).* validate"):
        read_manifest(ds)


def test_the_shard_lists_must_agree(tmp_path: Path, clean: dict[str, Path]) -> None:
    ds = tmp_path / "ds"
    shutil.copytree(clean["ds"], ds)
    m = json.loads((ds / "manifest.json").read_text())
    dropped = m["shards"].pop()
    m["shards"].append(dict(m["shards"][0]))
    (ds / "manifest.json").write_text(json.dumps(m))
    problems = validate_dataset(ds).problems
    assert f"manifest.shards[{len(m['shards']) - 1}]: {m['shards'][0]['path']} is listed twice" in problems
    assert any(dropped["path"] in p and "lacks" in p for p in problems)


def test_a_newer_minor_is_read_but_not_written(tmp_path: Path, clean: dict[str, Path]) -> None:
    ds = tmp_path / "ds"
    shutil.copytree(clean["ds"], ds)
    m = json.loads((ds / "manifest.json").read_text())
    m["format"]["version"] = "1.99"
    m["added_by_a_newer_minor"] = {"anything": [1, 2]}
    (ds / "manifest.json").write_text(json.dumps(m))
    assert validate_dataset(ds).ok
    with pytest.raises(DatasetError, match="newer than this toolkit writes"):
        export_dataset(ds, tmp_path / "out")


def test_paths_are_confined_lexically_and_through_symlinks(tmp_path: Path) -> None:
    for bad in ("../x", "/etc/passwd", "a/../../x", "a//b", "./a", "a\\b", "C:/x", "", "a\x00b", 3, None):
        assert path_problem(bad) is not None, bad
    assert path_problem("sgpa/train/0123.parquet") is None
    (tmp_path / "inner").mkdir()
    (tmp_path / "inner" / "out").symlink_to(tmp_path)
    assert inside(tmp_path / "inner", "a/b.parquet", "x") == tmp_path / "inner" / "a" / "b.parquet"
    with pytest.raises(UnsafePathError, match="leads out of"):
        inside(tmp_path / "inner", "out/file", "shard")


# ---- writes -------------------------------------------------------------------------------------


def test_what_we_write_follows_the_umask(tmp_path: Path, clean: dict[str, Path]) -> None:
    old = os.umask(0o022)
    try:
        write_atomic(tmp_path / "f.json", b"{}")
        ds = export_dataset(clean["ds"], tmp_path / "export").root
    finally:
        os.umask(old)
    modes = {stat.S_IMODE(p.stat().st_mode) for p in [tmp_path / "f.json", *ds.rglob("*")] if p.is_file()}
    folders = {stat.S_IMODE(p.stat().st_mode) for p in [ds, *ds.rglob("*")] if p.is_dir()}
    assert modes == {0o644} and folders == {0o755}


def test_a_dangling_symlink_is_skipped_with_a_warning(tmp_path: Path, clean: dict[str, Path]) -> None:
    folder = tmp_path / "episodes"
    shutil.copytree(clean["episodes"], folder)
    (folder / "gone.mcap").symlink_to(tmp_path / "nowhere.mcap")
    with pytest.warns(UserWarning, match="dangling|does not exist"):
        report = build_dataset(sorted(folder.glob("*.mcap")), tmp_path / "ds")
    assert str(folder / "gone.mcap") in report.skipped and len(report.added) == 3
    only = tmp_path / "only"
    only.mkdir()
    (only / "gone.mcap").symlink_to(tmp_path / "nowhere.mcap")
    with pytest.warns(UserWarning), pytest.raises(DatasetError, match="dangling symlink"):
        build_dataset([only / "gone.mcap"], tmp_path / "ds2")
    assert not (tmp_path / "ds2").exists()


def test_a_build_with_no_input_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "empty").mkdir()
    code, err = _run(["build-dataset", str(tmp_path / "empty"), "--out", str(tmp_path / "ds")], capsys)
    assert code == 1 and err.startswith("error: ") and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "ds").exists()


# ---- random damage ------------------------------------------------------------------------------

JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=40),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
    max_leaves=6,
)


def _nodes(node: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [path]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _nodes(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _nodes(v, (*path, i))
    return out


def _mutate(m: Any, where: tuple[Any, ...], how: str, value: Any) -> Any:
    if not where:
        return value
    parent = m
    for key in where[:-1]:
        parent = parent[key]
    key = where[-1]
    if how == "replace":
        parent[key] = value
    elif how == "delete":
        del parent[key]
    elif isinstance(parent, list):
        parent.insert(key, json.loads(json.dumps(parent[key])))  # a duplicated item
    else:
        parent[key] = [parent[key], parent[key]]
    return m


def _rows(ds: Path) -> dict[str, list[Any]]:
    m = read_manifest(ds)
    return {s["path"]: pq.read_table(ds / s["path"]).to_pylist() for s in m["shards"]}


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_random_manifest_damage_is_refused_or_harmless(
    tmp_path_factory: pytest.TempPathFactory, clean: dict[str, Path], data: st.DataObject
) -> None:
    scratch = tmp_path_factory.mktemp("fuzz")
    ds = scratch / "ds"
    shutil.copytree(clean["ds"], ds)
    manifest = json.loads((ds / "manifest.json").read_text())
    where = data.draw(st.sampled_from(_nodes(manifest)), label="where")
    how = data.draw(st.sampled_from(["replace", "delete", "duplicate"]) if where else st.just("replace"))
    value = data.draw(JSON_VALUES, label="value")
    (ds / "manifest.json").write_text(json.dumps(_mutate(manifest, where, how, value)))
    before = snapshot(scratch, skip=(scratch / "out",))
    try:
        export_dataset(ds, scratch / "out")
    except SuctionError:
        assert not (scratch / "out").exists()
    else:
        assert _rows(scratch / "out") == _rows(clean["ds"])
    assert snapshot(scratch, skip=(scratch / "out",)) == before
    try:
        valid = validate_dataset(ds).ok
    except SuctionError:  # not a manifest at all, or not one of ours
        valid = False
    assert valid or not (scratch / "out").exists()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(positions=st.lists(st.floats(0, 1, exclude_max=True), min_size=1, max_size=4), value=st.integers(0, 255))
def test_random_episode_damage_gives_the_clean_rows_or_fewer(
    tmp_path_factory: pytest.TempPathFactory, clean: dict[str, Path], positions: list[float], value: int
) -> None:
    scratch = tmp_path_factory.mktemp("fuzz-ep")
    source = sorted(clean["episodes"].glob("*.mcap"))[0]
    reference = _by_attempt(build_dataset([source], scratch / "ref").root)
    data = bytearray(source.read_bytes())
    for pos in positions:
        data[int(pos * len(data))] = value
    damaged = scratch / source.name
    damaged.write_bytes(bytes(data))
    try:
        built = build_dataset([damaged], scratch / "ds").root
    except SuctionError:
        return
    got = _by_attempt(built)
    assert set(got) <= set(reference)  # rows are per attempt and rotation: a damaged file never invents one
    for key, row in got.items():
        assert row == reference[key], key


def _by_attempt(ds: Path) -> dict[tuple[Any, ...], dict[str, Any]]:
    out = {}
    for rows in _rows(ds).values():
        for row in rows:
            row = {k: v for k, v in row.items() if k not in ("episode_sha256", "split")}
            out[(row.get("attempt"), row.get("rotation"), "rotation" in row)] = row
    return out


# ---- other folders from elsewhere ---------------------------------------------------------------


def test_a_catalog_loads_nothing_from_outside_its_folder(tmp_path: Path) -> None:
    from helpers import cube_stl
    from sim_collect.catalog import folder_catalog
    from sim_collect.errors import CatalogError

    outside = tmp_path / "outside.stl"
    cube_stl(outside, 0.05)
    linked = tmp_path / "linked"
    linked.mkdir()
    (linked / "box.stl").symlink_to(outside)
    with pytest.raises(CatalogError, match=r"box\.stl is a symlink out of the folder"):
        folder_catalog(linked, cache_dir=tmp_path / "cache")
    urdf = tmp_path / "urdf"
    urdf.mkdir()
    (urdf / "mug.urdf").write_text(
        '<robot name="m"><link name="l"><visual><geometry><mesh filename="../outside.stl"/></geometry>'
        "</visual></link></robot>"
    )
    with pytest.raises(CatalogError, match=r"mug.urdf references \.\./outside.stl, outside the folder"):
        folder_catalog(urdf, cache_dir=tmp_path / "cache")


def test_a_run_folder_reads_nothing_from_outside_it(tmp_path: Path) -> None:
    from suction_train.checkpoint import read_config, weights_path

    secret = tmp_path / "secret.json"
    secret.write_text(json.dumps({"format": "suction-run"}))
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").symlink_to(secret)
    with pytest.raises(UnsafePathError, match=r"run config: config\.json leads out of"):
        read_config(run)
    (run / "config.json").unlink()
    (run / "config.json").write_text("[]")
    with pytest.raises(SuctionError, match="is not a suction-run config"):
        read_config(run)
    (run / "config.json").unlink()
    other = tmp_path / "elsewhere.safetensors"
    other.write_bytes(b"")
    (run / "model.safetensors").symlink_to(other)
    with pytest.raises(UnsafePathError, match=r"run weights: model\.safetensors leads out of"):
        weights_path(run)


def test_a_bag_folder_reads_no_split_from_outside_it(tmp_path: Path) -> None:
    from suction_data.rosbag import RosbagImportError
    from suction_data.rosbag.importer import bag_files

    (tmp_path / "elsewhere.mcap").write_bytes(b"")
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "bag_0.mcap").write_bytes(b"")
    (bag / "bag_1.mcap").symlink_to(tmp_path / "elsewhere.mcap")
    with pytest.raises(RosbagImportError, match=r"bag_1\.mcap is a symlink out of the bag folder"):
        bag_files(bag)
