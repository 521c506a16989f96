"""``manifest.json``: what a dataset holds, where it came from, and how it was built.

Counts and class balance are always recomputed from the per-episode entries (which are counted
from the data), never carried over or averaged, so a manifest is exact after any update.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

from suction_data.dataset.format import (
    DATASET_FORMAT_NAME,
    DATASET_FORMAT_VERSION,
    MANIFEST,
    SPLITS,
    DatasetError,
    check_version,
)


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def write_atomic(path: Path, data: bytes) -> None:
    """Write a file so that readers see the old content or the new, never a part."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def empty_counts() -> dict[str, int]:
    return {"attempts": 0, "held": 0, "positive": 0, "relabelled": 0, "sgpa_rows": 0, "fre_frames": 0}


def totals(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts per split and overall, and class balance before and after relabelling."""
    per_split = {split: empty_counts() for split in SPLITS}
    border = 0
    for entry in episodes:
        border += entry["border_skipped"]
        for split, counts in entry["counts"].items():
            for key, value in counts.items():
                per_split[split][key] += value
    overall = empty_counts()
    for counts in per_split.values():
        for key, value in counts.items():
            overall[key] += value

    def balance(c: dict[str, int]) -> dict[str, Any]:
        n = c["attempts"]
        return {
            "before_relabel": {
                "positive": c["held"],
                "negative": n - c["held"],
                "positive_fraction": c["held"] / n if n else None,
            },
            "after_relabel": {
                "positive": c["positive"],
                "negative": n - c["positive"],
                "positive_fraction": c["positive"] / n if n else None,
            },
            "relabelled": c["relabelled"],
        }

    return {
        "counts": {
            "episodes": len(episodes),
            "attempts_read": sum(e["attempts"] for e in episodes),
            "attempts_used": overall["attempts"],
            "border_skipped": border,
            "per_split": per_split,
        },
        "class_balance": {
            "all": balance(overall),
            **{split: balance(per_split[split]) for split in SPLITS},
        },
    }


def read_manifest(root: Path) -> dict[str, Any]:
    path = root / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{root} is not a dataset: no {MANIFEST}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path} is not valid JSON: {exc}") from None
    fmt = manifest.get("format", {})
    if fmt.get("name") != DATASET_FORMAT_NAME:
        raise DatasetError(f"{path} names format {fmt.get('name')!r}, not {DATASET_FORMAT_NAME!r}")
    check_version(fmt.get("version"), str(path))
    return manifest


def write_manifest(root: Path, manifest: dict[str, Any]) -> None:
    manifest["format"] = {"name": DATASET_FORMAT_NAME, "version": DATASET_FORMAT_VERSION}
    write_atomic(root / MANIFEST, (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode())


def manifest_digest(root: Path) -> str:
    """The dataset's identity, recorded by training runs: the sha256 of its manifest's canonical
    JSON without the times it was created and updated (a rebuild of the same data is the same
    dataset; any change to a shard, count or setting is not)."""
    manifest = read_manifest(root)
    stable = {k: v for k, v in manifest.items() if k not in ("created", "updated")}
    return hashlib.sha256(json.dumps(stable, sort_keys=True).encode()).hexdigest()
