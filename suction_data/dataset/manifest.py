"""``manifest.json``: what a dataset holds, where it came from, and how it was built.

Counts and class balance are always recomputed from the per-episode entries (which are counted
from the data, ``stats.py``), never carried over or averaged, so a manifest is exact after any
update.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from suction_data.atomic import write_atomic as write_atomic  # most writers import it from here
from suction_data.dataset.format import (
    DATASET_FORMAT_NAME,
    DATASET_FORMAT_VERSION,
    MANIFEST,
    DatasetError,
    check_version,
)
from suction_data.dataset.schema import (
    MAX_MANIFEST_BYTES,
    consistency_problems,
    path_problems,
    structure_problems,
)
from suction_data.dataset.versions import CURRENT, check_writable, normalise, reader_forms, stored_version


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def read_stored_manifest(root: Path) -> dict[str, Any]:
    """The manifest exactly as stored, whatever its version (``read_manifest`` for reading data);
    only its size and its JSON are checked."""
    path = root / MANIFEST
    try:
        size = path.stat().st_size
        if size > MAX_MANIFEST_BYTES:
            raise DatasetError(f"{path} is {size} bytes, more than a manifest may be ({MAX_MANIFEST_BYTES})")
        manifest = json.loads(path.read_bytes(), parse_constant=_refuse_constant)
    except FileNotFoundError:
        raise DatasetError(f"{root} is not a dataset: no {MANIFEST}") from None
    except IsADirectoryError:
        raise DatasetError(f"{path} is a folder, not a manifest") from None
    except (ValueError, RecursionError) as exc:  # JSON, UTF-8, an int of 5,000 digits, deep nesting
        raise DatasetError(f"{path} is not valid JSON: {str(exc)[:200]}") from None
    if not isinstance(manifest, dict):
        raise DatasetError(f"{path} is not a dataset manifest (not a JSON object)")
    return manifest


def _refuse_constant(name: str) -> None:
    raise ValueError(f"{name} is not a JSON number")


def manifest_problems(root: Path, stored: dict[str, Any]) -> tuple[dict[str, Any] | None, list[str]]:
    """Everything wrong with a stored manifest (``schema.py``), and the manifest as the current
    format describes it (see ``versions.normalise``) if its shards can be read safely (None when
    its structure or a path is wrong). A newer major or an unknown format is raised, not listed:
    nothing else about it can be judged."""
    what = str(root / MANIFEST)
    version = stored_version(stored, what)
    check_version(stored["format"]["version"], what)
    problems = structure_problems(stored, min(version, CURRENT))
    if problems:
        return None, problems
    manifest = normalise(stored, what)
    unsafe = path_problems(manifest, root)
    return (None if unsafe else manifest), unsafe + consistency_problems(manifest)


def read_manifest(root: Path) -> dict[str, Any]:
    """The manifest as the current format describes it, once it has passed every check that
    needs no shard (``schema.py``); a manifest that fails one is refused, naming the first."""
    manifest, problems = manifest_problems(root, read_stored_manifest(root))
    if problems:
        raise unsound(root, problems)
    assert manifest is not None
    return manifest


def unsound(root: Path, problems: list[str]) -> DatasetError:
    """The one error every command gives for a manifest with ``problems``."""
    more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
    return DatasetError(
        f"{root / MANIFEST} is not a sound dataset manifest: {problems[0]}{more}; "
        f"`suction dataset validate {root}` lists every problem"
    )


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


def manifest_digests(root: Path) -> list[str]:
    """Every ``manifest_digest`` the dataset has had, one per toolkit that could have read it as
    stored: under the reader of its stored version, then of each later minor (``reader_forms``),
    the current one (``manifest_digest``) last. A training run recorded the digest of the toolkit
    it ran with; when that toolkit read an older format, the run's digest is an earlier one of
    these, and the dataset is the same."""
    read_manifest(root)  # only a sound manifest has an identity
    return [digest_of(form) for form in reader_forms(read_stored_manifest(root), str(root / MANIFEST))]


def digest_of(manifest: dict[str, Any]) -> str:
    """``manifest_digest`` of a manifest already read."""
    volatile = ("created", "updated", "lineage", "toolkit_version")
    stable = {k: v for k, v in manifest.items() if k not in volatile}
    stable["format"] = {k: v for k, v in manifest["format"].items() if k != "stored"}
    return hashlib.sha256(json.dumps(stable, sort_keys=True).encode()).hexdigest()
