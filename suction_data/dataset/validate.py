"""``suction dataset validate``: a dataset is what its manifest says, byte for byte."""

from __future__ import annotations

import json
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from suction_data.dataset.format import (
    LABEL_SOURCES,
    PARQUET_META_KEY,
    DatasetError,
    check_version,
    shard_schema,
)
from suction_data.dataset.manifest import manifest_problems, read_stored_manifest, sha256_file
from suction_data.dataset.stats import table_counts
from suction_data.dataset.versions import CURRENT

_THREADS = 8
#: What ``validate`` decodes of each kind of shard.
COUNTED = {"sgpa": ("split", "label", "label_original", "relabelled", "label_source"), "fre": ("split",)}


@dataclass
class ValidationReport:
    root: Path
    shards_checked: int = 0
    rows_checked: int = 0
    problems: list[str] = field(default_factory=list)
    #: The problems of the manifest itself (``schema.py``), which every reader refuses, and the
    #: manifest as the current format reads it (None where its shards could not be read safely).
    manifest_problems: list[str] = field(default_factory=list)
    manifest: dict[str, Any] | None = None

    @property
    def ok(self) -> bool:
        return not self.problems


def validate_dataset(root: str | os.PathLike[str]) -> ValidationReport:
    """Check the manifest whole (``schema.py``), then every shard it lists against it: hashes,
    schemas, versions and counts; and that no shard lies on disk that it does not list."""
    root = Path(root)
    report = ValidationReport(root)
    manifest, found = manifest_problems(root, read_stored_manifest(root))
    report.manifest, report.manifest_problems, report.problems[:] = manifest, list(found), found
    if manifest is None:  # its paths and counts cannot be trusted to read shards by
        return report
    rotations = manifest["build_config"]["rotations"]
    jobs = [(entry, shard) for entry in manifest["episodes"] for shard in entry["shards"]]
    # Hashing and Parquet decoding run outside the GIL: threads overlap them with the reads.
    with ThreadPoolExecutor(max_workers=_THREADS) as pool:
        checked = list(pool.map(lambda job: _check_shard(root, job[1], job[0]["build_config_digest"], rotations), jobs))
    seen: dict[int, dict[str, dict[str, int]]] = {}
    for (entry, shard), (problems, counts, rows) in zip(jobs, checked, strict=True):
        report.problems += problems
        if counts is not None:
            report.shards_checked += 1
            report.rows_checked += rows
            seen.setdefault(id(entry), {}).setdefault(shard["split"], {}).update(counts)
    for entry in manifest["episodes"]:
        for split, counts in seen.get(id(entry), {}).items():
            stated = entry["counts"].get(split, {})
            for key, value in counts.items():
                if stated.get(key) != value:
                    report.problems.append(
                        f"episode {entry['name']} ({split}): {key} is {value} in the shards, "
                        f"{stated.get(key)} in the manifest"
                    )
    listed = {s["path"] for s in manifest["shards"]}
    on_disk = {p.relative_to(root).as_posix() for p in root.glob("*/*/*.parquet")}
    for stray in sorted(on_disk - listed):
        report.problems.append(f"{stray}: shard on disk that the manifest does not list")
    return report


def _check_shard(
    root: Path, shard: dict[str, Any], digest: str, rotations: int
) -> tuple[list[str], dict[str, int] | None, int]:
    """(problems, counts, rows) of one shard; counts is None when it could not be read as one."""
    rel, problems = shard["path"], []
    path = root / rel
    if not path.is_file():
        return [f"{rel}: missing"], None, 0
    if sha256_file(path) != shard["sha256"]:
        return [f"{rel}: sha256 differs from the manifest (file changed or damaged)"], None, 0
    try:
        pf = pq.ParquetFile(path)
        meta = json.loads((pf.schema_arrow.metadata or {}).get(PARQUET_META_KEY, b"{}"))
        version = check_version(meta.get("version") if isinstance(meta, dict) else None, rel)
    except DatasetError as exc:
        return [str(exc)], None, 0
    except Exception as exc:  # pyarrow raises several types for damaged files
        return [f"{rel}: not readable as Parquet ({str(exc)[:200]})"], None, 0
    if meta.get("kind") != shard["kind"] or meta.get("build_config_digest") != digest:
        problems.append(f"{rel}: Parquet metadata kind/config digest do not match the manifest")
    expected = shard_schema(shard["kind"], min(version, CURRENT))
    schema = pf.schema_arrow.remove_metadata()
    # A newer minor may add columns: those this toolkit knows must still be as it knows them.
    known = (
        pa.schema([schema.field(n) for n in expected.names if n in schema.names]) if version > CURRENT else schema
    )
    if not known.equals(expected):
        return [*problems, f"{rel}: schema differs from the {shard['kind']} schema of this format"], None, 0
    if pf.metadata.num_rows != shard["rows"]:
        return [*problems, f"{rel}: {pf.metadata.num_rows} rows, manifest says {shard['rows']}"], None, 0
    try:
        # The columns that are counted; the image columns are checked by the shard's hash.
        table = pf.read(columns=[c for c in COUNTED[shard["kind"]] if c in expected.names])
    except Exception as exc:  # a column chunk that does not decode
        return [*problems, f"{rel}: not readable as Parquet ({str(exc)[:200]})"], None, 0
    splits = set(table.column("split").to_pylist())
    if splits - {shard["split"]}:
        problems.append(f"{rel}: rows of split(s) {sorted(splits)} in a {shard['split']} shard")
    if "label_source" in table.column_names:
        sources = set(table.column("label_source").to_pylist())
        if unknown := sources - set(LABEL_SOURCES):
            problems.append(f"{rel}: label_source {sorted(map(str, unknown))}, not one of {', '.join(LABEL_SOURCES)}")
        if "spread" in sources and shard["split"] != "train":
            # Validation scores a network against what was measured, never against a spread label.
            problems.append(f"{rel}: spread labels in the {shard['split']} split (training only)")
    return problems, table_counts(table, shard["kind"], rotations), table.num_rows
