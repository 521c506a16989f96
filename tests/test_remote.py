"""Collections at a filesystem URL: each finished episode committed whole, a resume fetching what
the URL holds, and a dataset built from the URL's episodes. On fsspec's in-memory filesystem
(one process) and on ``file://`` URLs (worker processes)."""

from __future__ import annotations

from pathlib import Path

import fsspec
import pytest

from sim_collect.collector import COLLECTION_FILE, CollectConfig, collect
from sim_collect.remote import Remote, is_url, staging_folder
from sim_collect.scene import SceneConfig
from suction_data.errors import ConfigError, SuctionError

CREATED = "2026-01-01T00:00:00+00:00"


def _config(out: Path, **kw: object) -> CollectConfig:
    base: dict[str, object] = dict(out=out, picks=6, objects="primitives", seed=4, rearrange_every=2,
                                   created=CREATED, scene=SceneConfig(objects=(4, 5)))  # fmt: skip
    base.update(kw)
    return CollectConfig(**base)  # type: ignore[arg-type]


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.mcap"))}


def _remote_files(url: str) -> dict[str, bytes]:
    fs, root = fsspec.core.url_to_fs(url)
    return {p.rsplit("/", 1)[-1]: fs.cat_file(p) for p in sorted(fs.glob(f"{root}/*.mcap"))}


@pytest.fixture
def memory_url(request: pytest.FixtureRequest) -> str:
    url = f"memory://suction-tests/{request.node.name}"
    yield url
    fs, root = fsspec.core.url_to_fs(url)
    if fs.exists(root):
        fs.rm(root, recursive=True)


def test_urls_are_told_from_paths(tmp_path: Path) -> None:
    assert is_url("s3://bucket/probes") and is_url("file:///tmp/x") and not is_url("runs/probes")
    assert not is_url(str(tmp_path)) and not is_url(tmp_path)  # type: ignore[arg-type]
    assert staging_folder("s3://a/b", tmp_path) != staging_folder("s3://a/c", tmp_path)
    with pytest.raises(ConfigError, match="not a filesystem URL"):
        Remote("runs/probes")
    with pytest.raises(SuctionError, match="plain file name"):
        Remote("memory://x").fetch("../escape.mcap", tmp_path / "e.mcap")


def test_a_collection_at_a_url_holds_the_local_collections_files(tmp_path: Path, memory_url: str) -> None:
    local = collect(_config(tmp_path / "local"))
    remote = collect(_config(tmp_path / "stage", remote=memory_url))
    assert _remote_files(memory_url) == _files(tmp_path / "local") and len(_files(tmp_path / "local")) == 3
    assert (remote.picks, remote.outcomes) == (local.picks, local.outcomes)
    names = Remote(memory_url).names()
    assert COLLECTION_FILE in names and not [n for n in names if n.endswith(".partial")]
    # Started again without --resume, it refuses: the URL holds a collection.
    with pytest.raises(ConfigError, match="already holds a collection"):
        collect(_config(tmp_path / "other-stage", remote=memory_url))
    # From the command line: --out takes the URL, --stage-dir this machine's folder.
    from cli.main import main

    url = memory_url + "-cli"
    with pytest.raises(SystemExit) as e:
        main(["collect", "--out", url, "--stage-dir", str(tmp_path / "cli-stage"), "--picks", "6", "--objects",
              "primitives", "--seed", "4", "--rearrange-every", "2", "--min-objects", "4", "--max-objects", "5",
              "--created", CREATED])  # fmt: skip
    assert e.value.code in (0, None) and _remote_files(url) == _files(tmp_path / "local")
    with pytest.raises(SystemExit) as e:
        main(["collect", "--out", str(tmp_path / "plain"), "--stage-dir", str(tmp_path / "s"), "--picks", "1"])
    assert e.value.code == 1


def test_a_resume_on_another_machine_fetches_what_the_url_holds(tmp_path: Path, memory_url: str) -> None:
    collect(_config(tmp_path / "stage", remote=memory_url))
    whole = _remote_files(memory_url)
    fs, root = fsspec.core.url_to_fs(memory_url)
    fs.rm_file(f"{root}/episode-00002.mcap")  # lost before its commit
    # Another machine: an empty staging folder. The URL's episodes are fetched and kept; only the
    # missing one is collected, the same as before, and committed.
    result = collect(_config(tmp_path / "elsewhere", remote=memory_url, resume=True))
    assert result.resumed_picks == 4 and result.picks == 6
    assert _remote_files(memory_url) == whole
    # A finished episode the URL never received (a kill between the rename and the commit) is
    # committed by the resume that keeps it.
    fs.rm_file(f"{root}/episode-00001.mcap")
    again = collect(_config(tmp_path / "elsewhere", remote=memory_url, resume=True))
    assert again.resumed_picks == 6 and _remote_files(memory_url) == whole


def test_workers_commit_to_a_shared_filesystem_url(tmp_path: Path) -> None:
    url = (tmp_path / "shared" / "probes").as_uri()
    collect(_config(tmp_path / "local"))
    collect(_config(tmp_path / "stage", remote=url, workers=2))
    assert _remote_files(url) == _files(tmp_path / "local")
    assert not list((tmp_path / "shared" / "probes").glob("*.partial"))


def test_a_dataset_builds_from_the_episodes_at_a_url(tmp_path: Path, memory_url: str) -> None:
    from cli.main import main
    from suction_data.dataset.manifest import read_manifest

    collect(_config(tmp_path / "local"))
    collect(_config(tmp_path / "stage", remote=memory_url))
    for args in ([str(tmp_path / "local")], [memory_url]):
        out = tmp_path / ("from-url" if args == [memory_url] else "from-folder")
        with pytest.raises(SystemExit) as e:
            main(["build-dataset", *args, "--out", str(out)])
        assert e.value.code in (0, None)
    one, two = (read_manifest(tmp_path / n) for n in ("from-folder", "from-url"))
    assert [e["sha256"] for e in one["episodes"]] == [e["sha256"] for e in two["episodes"]]
    assert one["counts"] == two["counts"]
    with pytest.raises(SystemExit) as e:
        main(["build-dataset", "memory://suction-tests/nothing-here", "--out", str(tmp_path / "none")])
    assert e.value.code == 1
