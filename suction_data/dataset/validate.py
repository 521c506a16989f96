"""``suction dataset validate``: a dataset is what its manifest says, byte for byte."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from suction_data.dataset.format import (
    PARQUET_META_KEY,
    SCHEMAS,
    DatasetError,
    check_version,
    geometry_differences,
)
from suction_data.dataset.manifest import read_manifest, sha256_file
from suction_data.dataset.stats import table_counts, totals
from suction_data.dataset.versions import CURRENT


@dataclass
class ValidationReport:
    root: Path
    shards_checked: int = 0
    rows_checked: int = 0
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def validate_dataset(root: str | os.PathLike[str]) -> ValidationReport:
    """Check hashes, schemas, versions and every count of the manifest against the shards."""
    root = Path(root)
    manifest = read_manifest(root)
    report = ValidationReport(root)
    problem = report.problems.append
    cfg = manifest["build_config"]
    configs = manifest.get("build_configs", {})
    for digest, other in configs.items():
        differs = geometry_differences(other, cfg)
        if differs:
            problem(f"build config {digest} differs from the dataset's in {', '.join(differs)}")
    listed = set()
    for entry in manifest["episodes"]:
        digest = entry.get("build_config_digest", manifest["build_config_digest"])
        if digest not in configs:
            problem(f"episode {entry['name']}: build config {digest} is not in build_configs")
        seen_counts: dict[str, dict[str, int]] = {}
        for shard in entry["shards"]:
            listed.add(shard["path"])
            path = root / shard["path"]
            if not path.is_file():
                problem(f"{shard['path']}: missing")
                continue
            if sha256_file(path) != shard["sha256"]:
                problem(f"{shard['path']}: sha256 differs from the manifest (file changed or damaged)")
                continue
            try:
                pf = pq.ParquetFile(path)
            except Exception as exc:  # pyarrow raises several types for damaged files
                problem(f"{shard['path']}: not readable as Parquet ({exc})")
                continue
            report.shards_checked += 1
            meta = json.loads((pf.schema_arrow.metadata or {}).get(PARQUET_META_KEY, b"{}"))
            try:
                version = check_version(meta.get("version"), shard["path"])
            except DatasetError as exc:
                problem(str(exc))
                continue
            if meta.get("kind") != shard["kind"] or meta.get("build_config_digest") != digest:
                problem(f"{shard['path']}: Parquet metadata kind/config digest do not match the manifest")
            expected = SCHEMAS[shard["kind"]]
            schema = pf.schema_arrow.remove_metadata()
            # A newer minor may add columns: those this toolkit knows must still be as it knows them.
            known = (
                pa.schema([schema.field(n) for n in expected.names if n in schema.names])
                if version > CURRENT
                else schema
            )
            if not known.equals(expected):
                problem(f"{shard['path']}: schema differs from the {shard['kind']} schema of this format")
                continue
            table = pf.read()
            report.rows_checked += table.num_rows
            if table.num_rows != shard["rows"]:
                problem(f"{shard['path']}: {table.num_rows} rows, manifest says {shard['rows']}")
            splits = set(table.column("split").to_pylist())
            if splits != {shard["split"]}:
                problem(f"{shard['path']}: rows of split(s) {sorted(splits)} in a {shard['split']} shard")
            counts = seen_counts.setdefault(shard["split"], {})
            counts.update(table_counts(table, shard["kind"], cfg["rotations"]))
        for split, counts in seen_counts.items():
            stated = entry["counts"].get(split, {})
            for key, value in counts.items():
                if stated.get(key) != value:
                    problem(
                        f"episode {entry['name']} ({split}): {key} is {value} in the shards, "
                        f"{stated.get(key)} in the manifest"
                    )
    recount = totals(manifest["episodes"])
    if any(recount[k] != manifest.get(k) for k in ("counts", "class_balance", "provenance")):
        problem("manifest totals do not add up from its episode entries")
    for entry in manifest["episodes"]:
        rule = configs.get(entry.get("build_config_digest"), cfg).get("split_by")
        if rule == "episode" and len({s["split"] for s in entry["shards"]}) > 1:
            problem(f"episode {entry['name']} has shards in both splits")
    on_disk = {str(p.relative_to(root)) for p in root.glob("*/*/*.parquet")}
    for stray in sorted(on_disk - listed):
        problem(f"{stray}: shard on disk that the manifest does not list")
    return report
