"""``suction dataset upgrade``: rewrite a dataset of an older format version as the current one."""

from __future__ import annotations

import copy
import os
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path

from suction_data._version import __version__
from suction_data.dataset.card import write_card
from suction_data.dataset.format import (
    DATASET_FORMAT_VERSION,
    MANIFEST,
    DatasetError,
    DatasetVersionError,
)
from suction_data.dataset.manifest import manifest_problems, read_stored_manifest, unsound, write_manifest
from suction_data.dataset.share import copy_dataset_files, read_checked, staged
from suction_data.dataset.stats import complete
from suction_data.dataset.versions import CURRENT, steps_from, stored_version
from suction_data.episode.records import utc_now


@dataclass
class UpgradeReport:
    root: Path
    stored: str
    version: str
    steps: list[str] = field(default_factory=list)
    copied_shards: int = 0

    @property
    def changed(self) -> bool:
        return bool(self.steps)


def upgrade_dataset(root: str | os.PathLike[str], out: str | os.PathLike[str] | None = None) -> UpgradeReport:
    """Rewrite a dataset of an older format version as the current one.

    In place (``out`` None) when every step only touches the manifest: its rewrite is atomic, so
    an interrupted upgrade leaves the old, still readable dataset. With ``out``, a verified copy
    is upgraded and the source is left as it was (required for a step that rewrites shards).
    """
    src = Path(root)
    path = src / MANIFEST
    raw = read_stored_manifest(src)
    stored = stored_version(raw, str(path))
    fmt = raw["format"]
    if stored > CURRENT:
        raise DatasetVersionError(
            f"{path}: dataset format {fmt['version']} is newer than this toolkit "
            f"({DATASET_FORMAT_VERSION}); there is nothing to upgrade"
        )
    _, problems = manifest_problems(src, copy.deepcopy(raw))
    if problems:
        raise unsound(src, problems)
    if out is not None:
        read_checked(src)  # a copy is only made of a dataset that is what its manifest says
    steps = steps_from(stored)
    if any(step.shards for step in steps) and out is None:
        raise DatasetError(
            f"upgrading {src} from {fmt['version']} rewrites its shards: give --out NEW_FOLDER"
        )
    report = UpgradeReport(src if out is None else Path(out), fmt["version"], DATASET_FORMAT_VERSION)
    if not steps and out is None:
        return report
    manifest = copy.deepcopy(raw)
    with staged(Path(out)) if out is not None else nullcontext(src) as root_out:
        if out is not None:
            copy_dataset_files(src, root_out, manifest)
            report.copied_shards = len(manifest["shards"])
        at = stored
        for step in steps:
            step.manifest(manifest)
            if step.shards is not None:
                step.shards(root_out, manifest)
            report.steps.append(f"{at[0]}.{at[1]} -> {step.to[0]}.{step.to[1]}")
            at = step.to
        complete(manifest)
        manifest.setdefault("lineage", []).append(
            {
                "op": "upgrade",
                "time": utc_now(),
                "toolkit_version": __version__,
                "from": fmt["version"],
                "to": DATASET_FORMAT_VERSION,
            }
        )
        write_card(root_out, manifest)
        write_manifest(root_out, manifest)
    return report
