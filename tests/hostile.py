"""Crafted datasets, as a lab we do not know could send them: each case damages a clean dataset
folder in one way (paths out of the folder, symlinks, duplicated or dropped entries, wrong types,
missing keys, huge counts, hash mismatches, format versions) and every command that reads a
dataset must refuse it cleanly without touching anything outside its output folder.

Shared by ``tests/test_untrusted_datasets.py`` and ``benchmarks/hostile_inputs.py``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from suction_data.dataset import BuildConfig, build_dataset
from suction_data.dataset.manifest import sha256_file
from suction_data.dataset.stats import totals
from suction_data.episode import EpisodeWriter
from suction_data.synthetic import synthetic_attempts, synthetic_meta

Case = Callable[[Path, Path], None]
VICTIM_BYTES = b"a file of the receiving lab that no dataset may change\n"


def write_episodes(folder: Path, n: int = 2, attempts: int = 3) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for seed in range(n):
        path = folder / f"ep{seed}.mcap"
        header = dataclasses.replace(synthetic_meta(seed), lab=f"lab-{seed % 2}")
        with EpisodeWriter(path, header) as writer:
            for attempt in synthetic_attempts(np.random.default_rng(seed), attempts):
                writer.write(attempt)
        paths.append(path)
    return paths


def clean_dataset(root: Path, episodes: list[Path]) -> Path:
    """A dataset of ``episodes``, the last held out for validation (so that it trains)."""
    build_dataset(episodes, root, BuildConfig(val_episodes=(sha256_file(episodes[-1]),)))
    return root


def load(ds: Path) -> dict[str, Any]:
    return json.loads((ds / "manifest.json").read_text())


def save(ds: Path, manifest: Any) -> None:
    (ds / "manifest.json").write_text(json.dumps(manifest))


def edit(fn: Callable[[dict[str, Any]], Any]) -> Case:
    """A case that changes the manifest only."""

    def case(ds: Path, victim: Path) -> None:
        del victim
        m = load(ds)
        fn(m)
        save(ds, m)

    return case


def _both_lists(m: dict[str, Any], path: str, **changes: Any) -> None:
    """Point one shard at ``path`` in the episode's list and the top-level list alike, as a
    careful attacker would, so that the lists still agree."""
    shard = m["episodes"][0]["shards"][0]
    old = shard["path"]
    for s in (shard, next(s for s in m["shards"] if s["path"] == old)):
        s.update(path=path, **changes)


def _victim_sha(victim: Path) -> dict[str, Any]:
    data = victim.read_bytes()
    return {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}


def traversal(relative: Callable[[Path, Path], str]) -> Case:
    def case(ds: Path, victim: Path) -> None:
        m = load(ds)
        _both_lists(m, relative(ds, victim), **_victim_sha(victim))
        save(ds, m)

    return case


def _up(ds: Path, victim: Path) -> str:
    return os.path.relpath(victim, ds)


def _kind_up(ds: Path, victim: Path) -> str:
    return "sgpa/train/" + os.path.relpath(victim, ds / "sgpa" / "train")


def symlinked_shard(ds: Path, victim: Path) -> None:
    m = load(ds)
    shard = m["episodes"][0]["shards"][0]
    (ds / shard["path"]).unlink()
    (ds / shard["path"]).symlink_to(victim)
    _both_lists(m, shard["path"], **_victim_sha(victim))
    save(ds, m)


def symlinked_folder(ds: Path, victim: Path) -> None:
    # The shards of one kind live outside: their bytes are right, their place is not.
    outside = victim.parent / f"{ds.name}-outside-sgpa"
    shutil.move(ds / "sgpa", outside)
    (ds / "sgpa").symlink_to(outside, target_is_directory=True)


def duplicated_top_shard(m: dict[str, Any]) -> None:
    m["shards"].append(dict(m["shards"][0]))


def dropped_top_shard(m: dict[str, Any]) -> None:
    m["shards"].pop()


def extra_top_shard(m: dict[str, Any]) -> None:
    m["shards"].append({**m["shards"][0], "path": "sgpa/train/ffffffffffffffff.parquet"})


def duplicated_episode(m: dict[str, Any]) -> None:
    m["episodes"].append(json.loads(json.dumps(m["episodes"][0])))


def top_shard_other_rows(m: dict[str, Any]) -> None:
    m["shards"][0]["rows"] += 1


def shard_of_another_episode(m: dict[str, Any]) -> None:
    other = m["episodes"][1]["sha256"]
    shard = m["episodes"][0]["shards"][0]
    for s in (shard, next(s for s in m["shards"] if s["path"] == shard["path"])):
        s["episode_sha256"] = other


def counts_that_lie_consistently(m: dict[str, Any]) -> None:
    """An episode claims one more held pick, and the totals are made to agree with it."""
    counts = m["episodes"][0]["counts"]
    counts[next(iter(counts))]["held"] += 1
    m.update(totals(m["episodes"]))


def damaged_shard(ds: Path, victim: Path) -> None:
    del victim
    shard = next(s for s in load(ds)["shards"] if s["kind"] == "sgpa")  # what training reads
    data = bytearray((ds / shard["path"]).read_bytes())
    data[len(data) // 2] ^= 0xFF
    (ds / shard["path"]).write_bytes(bytes(data))


def garbage_shard_with_its_hash(ds: Path, victim: Path) -> None:
    """A shard replaced by bytes that are not Parquet, the manifest updated to their hash."""
    del victim
    m = load(ds)
    garbage = b"not parquet at all" * 100
    shard = m["episodes"][0]["shards"][0]
    (ds / shard["path"]).write_bytes(garbage)
    _both_lists(m, shard["path"], sha256=hashlib.sha256(garbage).hexdigest(), bytes=len(garbage))
    save(ds, m)


def _raw(text: str | bytes) -> Case:
    def case(ds: Path, victim: Path) -> None:
        del victim
        (ds / "manifest.json").write_bytes(text.encode() if isinstance(text, str) else text)

    return case


def huge_manifest(ds: Path, victim: Path) -> None:
    del victim
    with open(ds / "manifest.json", "r+b") as f:  # sparse: costs no disk
        f.truncate(3 << 30)


def _set(path: tuple[Any, ...], value: Any) -> Callable[[dict[str, Any]], None]:
    def fn(m: dict[str, Any]) -> None:
        node = m
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return fn


def _del(path: tuple[Any, ...]) -> Callable[[dict[str, Any]], None]:
    def fn(m: dict[str, Any]) -> None:
        node = m
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]

    return fn


def _version(v: str) -> Callable[[dict[str, Any]], None]:
    return _set(("format", "version"), v)


EP, SH = ("episodes", 0), ("episodes", 0, "shards", 0)

#: name -> case; every one must be refused by validate and by every command that reads it.
CASES: dict[str, Case] = {
    "traversal ../ in both lists": traversal(_up),
    "traversal under the kind folder": traversal(_kind_up),
    "absolute path in both lists": traversal(lambda ds, victim: str(victim)),
    "traversal in the episode list only": edit(_set((*SH, "path"), "../../x.parquet")),
    "traversal in the top list only": edit(_set(("shards", 0, "path"), "sgpa/../../x.parquet")),
    "backslash path": edit(_set((*SH, "path"), "sgpa\\train\\x.parquet")),
    "path with a NUL": edit(_set((*SH, "path"), "sgpa/train/\x00.parquet")),
    "shard under another kind": edit(lambda m: _both_lists(m, "fre/val/" + m["episodes"][0]["shards"][0]["path"].split("/")[-1])),
    "symlinked shard": symlinked_shard,
    "symlinked kind folder": symlinked_folder,
    "duplicated top-level shard": edit(duplicated_top_shard),
    "dropped top-level shard": edit(dropped_top_shard),
    "extra top-level shard": edit(extra_top_shard),
    "duplicated episode": edit(duplicated_episode),
    "top-level shard with other rows": edit(top_shard_other_rows),
    "shard of another episode": edit(shard_of_another_episode),
    "rows is a string": edit(_set((*SH, "rows"), "32")),
    "rows is true": edit(_set((*SH, "rows"), True)),
    "episodes is an object": edit(_set(("episodes",), {})),
    "sha256 is a number": edit(_set((*SH, "sha256"), 12)),
    "counts is a list": edit(_set((*EP, "counts"), [])),
    "build config is a string": edit(_set(("build_config",), "x")),
    "build config value of a wrong type": edit(_set(("build_config", "patch_size"), "big")),
    "missing shards": edit(_del(("shards",))),
    "missing episode sha256": edit(_del((*EP, "sha256"))),
    "missing build config": edit(_del(("build_config",))),
    "missing format": edit(_del(("format",))),
    "10^15 rows": edit(lambda m: _both_lists(m, m["episodes"][0]["shards"][0]["path"], rows=10**15)),
    "10^15 attempts": edit(_set((*EP, "attempts"), 10**15)),
    "negative bytes": edit(_set((*SH, "bytes"), -1)),
    "NaN cup diameter": edit(_set((*EP, "cup_diameter_mm"), float("nan"))),
    "a megabyte episode name": edit(_set((*EP, "name"), "x" * (1 << 20))),
    "a manifest of 3 GB": huge_manifest,
    "damaged shard": damaged_shard,
    "garbage shard with its own hash": garbage_shard_with_its_hash,
    "counts that lie": edit(lambda m: m["episodes"][0]["counts"][next(iter(m["episodes"][0]["counts"]))].update(held=99)),
    "counts that lie, totals made to agree": edit(counts_that_lie_consistently),
    "newer major version": edit(_version("2.0")),
    "version not MAJOR.MINOR": edit(_version("one")),
    "unknown format name": edit(_set(("format", "name"), "other")),
    "not JSON": _raw("{not json"),
    "a JSON list": _raw("[]"),
    "a 5,000 digit number": _raw('{"format": {"name": "suction-dataset", "version": "1.3"}, "n": ' + "9" * 5000 + "}"),
    "nested 100,000 deep": _raw("[" * 100_000 + "]" * 100_000),
    "not UTF-8": _raw(b"\xff\xfe{}"),
}


#: Cases whose manifest is sound, and the commands that may go on with them: those that read no
#: shard (info, an incremental build with nothing new) or only what the case leaves intact
#: (training reads the SGPA shards' rows, not the manifest's counts).
MAY_ACCEPT: dict[str, set[str]] = {
    "damaged shard": {"info", "build-dataset"},
    "garbage shard with its own hash": {"info", "build-dataset"},
    "counts that lie, totals made to agree": {"info", "build-dataset", "train"},
}


def snapshot(folder: Path, skip: tuple[Path, ...] = ()) -> dict[str, tuple[int, str]]:
    """Every file under ``folder`` (outside ``skip``) with its mode and hash; symlinks by target."""
    out: dict[str, tuple[int, str]] = {}
    for dirpath, dirnames, filenames in os.walk(folder):
        here = Path(dirpath)
        dirnames[:] = [d for d in dirnames if here / d not in skip]
        for name in filenames:
            p = here / name
            if p.is_symlink():
                out[str(p)] = (0, os.readlink(p))
            elif p.stat().st_size > 1 << 28:  # a sparse giant: its size stands for it
                out[str(p)] = (p.stat().st_mode, f"size {p.stat().st_size}")
            else:
                out[str(p)] = (p.stat().st_mode, hashlib.sha256(p.read_bytes()).hexdigest())
    return out


#: The commands that read a dataset: name -> (``suction`` arguments, the one folder it may write)
#: for a dataset DS, a second clean dataset OTHER and a new folder OUT.
COMMANDS: dict[str, Callable[[Path, Path, Path], tuple[list[str], Path]]] = {
    "validate": lambda ds, other, out: (["dataset", "validate", str(ds)], out),
    "info": lambda ds, other, out: (["dataset", "info", str(ds)], out),
    "merge": lambda ds, other, out: (["dataset", "merge", str(other), str(ds), "--out", str(out)], out),
    "filter": lambda ds, other, out: (["dataset", "filter", str(ds), "--label", "1", "--out", str(out)], out),
    "export": lambda ds, other, out: (["dataset", "export", str(ds), "--out", str(out)], out),
    "upgrade": lambda ds, other, out: (["dataset", "upgrade", str(ds), "--out", str(out)], out),
    "train": lambda ds, other, out: (["train", "sgpa", str(ds), "--out", str(out), "--preset", "smoke"], out),
    # With no new episode, an incremental build only tidies and rewrites its own folder.
    "build-dataset": lambda ds, other, out: (["build-dataset", "--out", str(ds)], ds),
}
