"""``manifest.json``: what a dataset holds, where it came from, and how it was built.

Counts and class balance are always recomputed from the per-episode entries (which are counted
from the data, ``stats.py``), never carried over or averaged, so a manifest is exact after any
update.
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
    DatasetError,
)
from suction_data.dataset.versions import check_writable, normalise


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


def read_stored_manifest(root: Path) -> dict[str, Any]:
    """The manifest exactly as stored, whatever its version (``read_manifest`` for reading data)."""
    path = root / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{root} is not a dataset: no {MANIFEST}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path} is not valid JSON: {exc}") from None
    if not isinstance(manifest, dict):
        raise DatasetError(f"{path} is not a dataset manifest (not a JSON object)")
    return manifest


def read_manifest(root: Path) -> dict[str, Any]:
    """The manifest as the current format describes it (see ``versions.normalise``)."""
    return normalise(read_stored_manifest(root), str(root / MANIFEST))


def write_manifest(root: Path, manifest: dict[str, Any]) -> None:
    check_writable(manifest, str(root / MANIFEST))
    manifest["format"] = {"name": DATASET_FORMAT_NAME, "version": DATASET_FORMAT_VERSION}
    write_atomic(root / MANIFEST, (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode())


def manifest_digest(root: Path) -> str:
    """The dataset's identity, recorded by training runs: the sha256 of its manifest's canonical
    JSON without the times it was created and updated, the record of how it was made and the
    toolkit version that last wrote it (a rebuild of the same data, an exported copy or an
    upgraded older version is the same dataset; any change to a shard, count or setting is not)."""
    return digest_of(read_manifest(root))


def digest_of(manifest: dict[str, Any]) -> str:
    """``manifest_digest`` of a manifest already read."""
    volatile = ("created", "updated", "lineage", "toolkit_version")
    stable = {k: v for k, v in manifest.items() if k not in volatile}
    stable["format"] = {k: v for k, v in manifest["format"].items() if k != "stored"}
    return hashlib.sha256(json.dumps(stable, sort_keys=True).encode()).hexdigest()
