"""Dataset format versions: reading older minors, and upgrading a dataset to the current version.

The policy (``docs/versioning.md``): a minor version only adds (manifest keys, columns, metadata);
a reader reads every minor of its own major, older ones by the same in-memory steps that
``upgrade_dataset`` writes out, and a newer one as it is, ignoring what it does not know, but it
will not write into it. A major version changes the meaning or layout of something that exists;
readers refuse other majors, and ``upgrade.upgrade_dataset`` converts an older one into a new folder.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from suction_data.dataset.config import ADDED_SINCE_1_1, BuildConfig
from suction_data.dataset.format import (
    DATASET_FORMAT_NAME,
    DATASET_FORMAT_VERSION,
    DATASET_MAJOR,
    DATASET_MINOR,
    DatasetError,
    DatasetVersionError,
    check_version,
    parse_version,
)
from suction_data.dataset.stats import provenance_summary
from suction_data.documents import Chain
from suction_data.errors import ConfigError

Manifest = dict[str, Any]


@dataclass(frozen=True)
class Step:
    """One version step. ``manifest`` rewrites the manifest in memory (and is what a reader of an
    older minor applies); ``shards``, for a step that must also rewrite shards (a major change),
    rewrites them in a copied folder, so the source is never half converted."""

    to: tuple[int, int]
    manifest: Callable[[Manifest], None]
    shards: Callable[[Path, Manifest], None] | None = None

    def __call__(self, m: Manifest) -> None:
        self.manifest(m)


def _1_0_to_1_1(m: Manifest) -> None:
    # A 1.0 dataset had one build config for everything: make that explicit per episode.
    digest = m["build_config_digest"]
    for entry in m["episodes"]:
        entry.setdefault("build_config_digest", digest)
    m.setdefault("build_configs", {digest: m["build_config"]})
    m.setdefault("lineage", [])
    m["provenance"] = provenance_summary(m["episodes"])
    m["split"]["mixed"] = False


def _1_1_to_1_2(m: Manifest) -> None:
    # 1.1 recorded no camera, and labelled FRE regions by their share of good points without the
    # geometric rules: say so in its build configs (their digests stay those they were stored under).
    for entry in m["episodes"]:
        entry.setdefault("calibration", None)
    for config in [m["build_config"], *m.get("build_configs", {}).values()]:
        for key, value in ADDED_SINCE_1_1.items():
            config.setdefault(key, value)
    rule = BuildConfig.from_json(m["build_config"]).fre_label_rule
    for shard in [*(s for e in m["episodes"] for s in e["shards"]), *m.get("shards", [])]:
        if shard.get("kind") == "fre" and shard.get("label_model") is not None:
            shard.setdefault("label_rule", rule)
    if m.get("fre_label_model"):
        m["fre_label_model"].setdefault("rule", rule)


def _1_2_to_1_3(m: Manifest) -> None:
    # 1.3 only allows what 1.2 never wrote (NaN in score maps): a 1.2 manifest is a 1.3 one.
    del m


def _1_3_to_1_4(m: Manifest) -> None:
    # 1.3 had no probes: every split's counts gain zero probed points (its shards, without the
    # label_source column, read as picks).
    _add_counts(m, {"probe_points": 0, "probe_passing": 0})


def _1_4_to_1_5(m: Manifest) -> None:
    # 1.4 spread no label: every split's counts gain zero spread points.
    _add_counts(m, {"spread_points": 0, "spread_positive": 0})


def _add_counts(m: Manifest, added: dict[str, int]) -> None:
    splits = [c for e in m["episodes"] for c in e["counts"].values()]
    per_split = (m.get("counts") or {}).get("per_split") or {}
    for counts in [*splits, *(c for c in per_split.values() if isinstance(c, dict))]:
        for key, value in added.items():
            counts.setdefault(key, value)


#: From each version, the step to the next. A new format version adds one entry here, a test
#: fixture written by it under ``tests/data/``, and a line in ``docs/versioning.md``.
STEPS: dict[tuple[int, int], Step] = {
    (1, 0): Step((1, 1), _1_0_to_1_1),
    (1, 1): Step((1, 2), _1_1_to_1_2),
    (1, 2): Step((1, 3), _1_2_to_1_3),
    (1, 3): Step((1, 4), _1_3_to_1_4),
    (1, 4): Step((1, 5), _1_4_to_1_5),
}

CURRENT = (DATASET_MAJOR, DATASET_MINOR)


#: The manifest's versions on the chain every versioned document of the toolkit reads through
#: (``suction_data.documents``); a step's shard rewrite, if any, rides along on the step.
MANIFEST_CHAIN = Chain("dataset format", CURRENT, {v: (step.to, step) for v, step in STEPS.items()},
                       newer_hint="upgrade the toolkit (pip install -U suction-toolkit)")  # fmt: skip


def steps_from(version: tuple[int, int]) -> list[Step]:
    """The steps from a version of this major up to the current one, in order."""
    try:
        path = MANIFEST_CHAIN.path(version, "dataset")
    except ConfigError as exc:
        raise DatasetVersionError(str(exc)) from None
    return [step for _, step in path]  # type: ignore[misc]


def reader_forms(manifest: Manifest, what: str) -> list[Manifest]:
    """A stored manifest as each toolkit since its version has read it: first as a reader of its
    own version did, then after each step up to the current minor (each a copy, with that reader's
    ``format``). A newer minor has one form, as it is stored: no reader here knew another."""
    stored_version(manifest, what)
    at = check_version(manifest["format"]["version"], what)  # another major has no forms here
    form = copy.deepcopy(manifest)
    if at > CURRENT:
        form["format"] = {"name": DATASET_FORMAT_NAME, "version": manifest["format"]["version"]}
        return [form]
    forms = []
    while True:
        form["format"] = {"name": DATASET_FORMAT_NAME, "version": f"{at[0]}.{at[1]}"}
        forms.append(copy.deepcopy(form))
        if at >= CURRENT:
            return forms
        if at in STEPS:
            STEPS[at](form)
        at = (at[0], at[1] + 1)


def stored_version(manifest: Manifest, what: str) -> tuple[int, int]:
    """The version a manifest was written in, whatever it is; anything but a suction dataset
    manifest with a ``MAJOR.MINOR`` version is refused."""
    fmt = manifest.get("format")
    if not isinstance(fmt, dict) or fmt.get("name") != DATASET_FORMAT_NAME:
        fmt = fmt if isinstance(fmt, dict) else {}
        raise DatasetError(f"{what} names format {fmt.get('name')!r}, not {DATASET_FORMAT_NAME!r}")
    return parse_version(fmt.get("version"), what)


def normalise(manifest: Manifest, what: str) -> Manifest:
    """The manifest as the current minor describes it (older minors of this major are upgraded
    in memory; a newer minor is returned as it is). ``format.stored`` keeps the version on disk."""
    stored_version(manifest, what)
    fmt = manifest["format"]
    stored = check_version(fmt["version"], what)
    for step in steps_from(stored):
        step.manifest(manifest)
    manifest["format"] = {
        "name": DATASET_FORMAT_NAME,
        "version": fmt["version"] if stored > CURRENT else DATASET_FORMAT_VERSION,
        "stored": fmt["version"],
    }
    return manifest


def check_writable(manifest: Manifest, what: str) -> None:
    """Refuse to write into a dataset of a newer minor: rewriting its manifest as ours would drop
    or mislabel what the newer version added."""
    stored = (manifest.get("format") or {}).get("stored")
    if stored is not None and parse_version(stored, what) > CURRENT:
        raise DatasetVersionError(
            f"{what} is dataset format {stored}, newer than this toolkit writes "
            f"({DATASET_FORMAT_VERSION}); it can be read, but change it with a newer toolkit"
        )
