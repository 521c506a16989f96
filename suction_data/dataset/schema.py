"""What a ``manifest.json`` must hold before anything in it is used.

A manifest may come from a lab we do not know, so every reader checks it whole first: the
types, required keys and ranges of every field (a count of 10^15 rows or a path of a megabyte is
refused before anything is allocated for it), every path (relative, normalised, inside the
dataset), and that its parts agree (the top-level shard list is exactly the episodes' shards,
the totals add up, every episode's build config is there). ``read_manifest`` refuses a manifest
with a problem, naming the first; ``suction dataset validate`` lists them all and then checks
the shards themselves.

Keys this toolkit does not know are allowed (a newer minor version may add some) and ignored.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

from suction_data.dataset.config import BuildConfig
from suction_data.dataset.format import KINDS, SPLITS, geometry_differences
from suction_data.dataset.stats import empty_counts, totals
from suction_data.errors import ConfigError
from suction_data.paths import path_problem

#: Far beyond any real dataset, small enough that nothing sized by them can exhaust a machine.
MAX_MANIFEST_BYTES = 512 << 20
MAX_ITEMS = 10_000_000
MAX_SHARD_ROWS = 2**31 - 1
MAX_SHARD_BYTES = 1 << 40
MAX_COUNT = 10**12
MAX_ATTEMPTS = 10**9
MAX_TEXT = 64 << 10
MAX_NAME = 1024
#: More problems than this and the rest are not listed (a hostile file could hold millions).
MAX_PROBLEMS = 50

Problems = list[str]
Check = Callable[[Any, str, Problems], None]
Manifest = dict[str, Any]


def _type_name(value: Any) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "true/false", type(None): "null"}.get(
        type(value), "a number"
    )


def integer(lo: int = 0, hi: int = MAX_COUNT) -> Check:
    def check(value: Any, where: str, problems: Problems) -> None:
        if not isinstance(value, int) or isinstance(value, bool):
            problems.append(f"{where}: {_type_name(value)}, not a whole number")
        elif not lo <= value <= hi:
            problems.append(f"{where}: {value} is out of range [{lo}, {hi}]")

    return check


def number(lo: float, hi: float) -> Check:
    def check(value: Any, where: str, problems: Problems) -> None:
        if not isinstance(value, int | float) or isinstance(value, bool):
            problems.append(f"{where}: {_type_name(value)}, not a number")
        elif not (math.isfinite(value) and lo <= value <= hi):
            problems.append(f"{where}: {value} is out of range [{lo:g}, {hi:g}]")

    return check


def text(max_chars: int = MAX_TEXT, pattern: str | None = None, choices: tuple[str, ...] = ()) -> Check:
    regex = re.compile(pattern) if pattern else None

    def check(value: Any, where: str, problems: Problems) -> None:
        if not isinstance(value, str):
            problems.append(f"{where}: {_type_name(value)}, not a string")
        elif len(value) > max_chars:
            problems.append(f"{where}: a string of {len(value)} characters (at most {max_chars})")
        elif choices and value not in choices:
            problems.append(f"{where}: {value!r} is not one of {', '.join(choices)}")
        elif regex is not None and not regex.fullmatch(value):
            problems.append(f"{where}: {value!r} is not {pattern}")

    return check


def boolean(value: Any, where: str, problems: Problems) -> None:
    if not isinstance(value, bool):
        problems.append(f"{where}: {_type_name(value)}, not true/false")


def nullable(inner: Check) -> Check:
    def check(value: Any, where: str, problems: Problems) -> None:
        if value is not None:
            inner(value, where, problems)

    return check


def array(item: Check, max_items: int = MAX_ITEMS, length: int | None = None) -> Check:
    def check(value: Any, where: str, problems: Problems) -> None:
        if not isinstance(value, list):
            problems.append(f"{where}: {_type_name(value)}, not a list")
        elif len(value) > max_items or (length is not None and len(value) != length):
            want = f"{length}" if length is not None else f"at most {max_items}"
            problems.append(f"{where}: a list of {len(value)} items ({want})")
        else:
            for i, x in enumerate(value):
                if len(problems) >= MAX_PROBLEMS:
                    return
                item(x, f"{where}[{i}]", problems)

    return check


def mapping(value_check: Check, key_check: Check | None = None, max_items: int = MAX_ITEMS) -> Check:
    key_check = key_check or text(MAX_NAME)

    def check(value: Any, where: str, problems: Problems) -> None:
        if not isinstance(value, dict):
            problems.append(f"{where}: {_type_name(value)}, not an object")
        elif len(value) > max_items:
            problems.append(f"{where}: an object of {len(value)} keys (at most {max_items})")
        else:
            for k, v in value.items():
                if len(problems) >= MAX_PROBLEMS:
                    return
                key_check(k, f"{where} key", problems)
                value_check(v, f"{where}.{k}", problems)

    return check


def record(required: dict[str, Check], optional: dict[str, Check] | None = None) -> Check:
    optional = optional or {}

    def check(value: Any, where: str, problems: Problems) -> None:
        if not isinstance(value, dict):
            problems.append(f"{where}: {_type_name(value)}, not an object")
            return
        if missing := [k for k in required if k not in value]:
            problems.append(f"{where}: missing key(s) {', '.join(missing)}")
        for key, inner in (*required.items(), *optional.items()):
            if key in value and len(problems) < MAX_PROBLEMS:
                inner(value[key], f"{where}.{key}", problems)

    return check


def any_json(value: Any, where: str, problems: Problems) -> None:
    """Free-form (a lineage note): any JSON value; its size is bounded by the file's."""
    del value, where, problems


HEX16 = text(16, "[0-9a-f]{16}")
HEX64 = text(64, "[0-9a-f]{64}")
LABEL = nullable(text(MAX_NAME))

_SHARD = {
    "path": text(MAX_NAME),
    "kind": text(8, choices=KINDS),
    "split": text(8, choices=SPLITS),
    "rows": integer(0, MAX_SHARD_ROWS),
    "bytes": integer(0, MAX_SHARD_BYTES),
    "sha256": HEX64,
    "episode_sha256": HEX64,
}
SHARD = record(_SHARD, {"label_model": LABEL, "label_rule": LABEL})


def both(*checks: Check) -> Check:
    def check(value: Any, where: str, problems: Problems) -> None:
        for inner in checks:
            before = len(problems)
            inner(value, where, problems)
            if len(problems) > before:
                return

    return check


#: Count keys a minor version added, and since when they are required.
ADDED_COUNTS = {"probe_points": (1, 4), "probe_passing": (1, 4), "spread_points": (1, 5), "spread_positive": (1, 5)}


@cache
def split_counts(version: tuple[int, int]) -> Check:
    required = {k: integer() for k in empty_counts() if version >= ADDED_COUNTS.get(k, (1, 0))}
    optional = {k: integer() for k in empty_counts() if k not in required}
    return mapping(both(mapping(integer()), record(required, optional)), key_check=text(8, choices=SPLITS))
CALIBRATION = record(
    {
        **{k: number(-1e6, 1e6) for k in ("fx", "fy", "cx", "cy")},
        "extrinsics": array(array(number(-1e6, 1e6), length=4), length=4),
    }
)


#: What this toolkit reads of a build config before ``BuildConfig`` checks the rest: the array
#: shapes and the split, which readers use as they are stored.
BUILD_CONFIG = record(
    {
        "patch_size": integer(8, 1024),
        "rotations": integer(1, 360),
        "depth_unit": text(8, choices=("mm", "m")),
        "region_size": integer(1, 10_000),
        "region_rows": integer(1, 100),
        "region_cols": integer(1, 100),
        "grid_size": integer(1, 1000),
        "split_by": text(16, choices=("episode", "attempt")),
        "split_seed": integer(-(2**63), 2**63),
        "val_fraction": number(0, 1),
    },
    {"row_group_rows": integer(1, 1 << 30), "fre_good_threshold": number(0, 1)},
)


def _episode(version: tuple[int, int]) -> Check:
    required: dict[str, Check] = {
        "name": text(MAX_NAME),
        "sha256": HEX64,
        "attempts": integer(0, MAX_ATTEMPTS),
        "border_skipped": integer(),
        "complete": boolean,
        "problem": nullable(text()),
        "counts": split_counts(version),
        "shards": array(SHARD, max_items=2 * len(KINDS) * len(SPLITS)),
        "recorded": text(64),
        **{k: LABEL for k in ("source", "lab", "robot", "camera", "object_set")},
        "cup_diameter_mm": nullable(number(0, 1000)),
    }
    added = {"build_config_digest": ((1, 1), HEX16), "calibration": ((1, 2), nullable(CALIBRATION))}
    optional: dict[str, Check] = {"header_sha256": HEX64, "fre_repeats": integer(0, MAX_ATTEMPTS),
                                  "fre_without_probes": integer(0, MAX_ATTEMPTS),
                                  "picks_left_out": integer(0, MAX_ATTEMPTS)}
    for key, (since, check) in added.items():
        (required if version >= since else optional)[key] = check
    return record(required, optional)


@cache
def manifest_schema(version: tuple[int, int]) -> Check:
    """The check of a manifest stored in ``version`` (keys a later minor added are optional in
    an older one; the in-memory upgrade fills them in)."""
    required: dict[str, Check] = {
        "format": record({"name": text(64), "version": text(16)}),
        "created": text(64),
        "build_config": BUILD_CONFIG,
        "build_config_digest": HEX16,
        "episodes": array(_episode(version)),
        "skipped": array(record({"sha256": HEX64, "name": text(MAX_NAME)})),
        "shards": array(SHARD),
        "counts": mapping(any_json),
        "class_balance": mapping(any_json),
        "split": record(
            {
                "unit": text(16, choices=("episode", "attempt")),
                "seed": integer(-(2**63), 2**63),
                "val_fraction": number(0, 1),
                "rule": text(),
            },
            {"mixed": boolean},
        ),
        "toolkit_version": text(64),
        "license": nullable(text(MAX_NAME)),
        "fre_label_model": nullable(record({"id": LABEL}, {"good_threshold": number(0, 1), "rule": LABEL})),
    }
    optional: dict[str, Check] = {
        "updated": text(64),
        "pretty_name": text(MAX_NAME),
        "fre_unlabelled_frames": integer(),
    }
    added = {
        "build_configs": mapping(BUILD_CONFIG, key_check=HEX16),
        "lineage": array(mapping(any_json)),
        "provenance": array(mapping(any_json)),
    }
    (required if version >= (1, 1) else optional).update(added)
    return record(required, optional)


def structure_problems(manifest: Any, version: tuple[int, int]) -> Problems:
    """What is wrong with the types, keys, ranges and sizes of a manifest as stored."""
    problems: Problems = []
    manifest_schema(version)(manifest, "manifest", problems)
    return problems[:MAX_PROBLEMS]


def _identity(shard: dict[str, Any]) -> tuple[Any, ...]:
    return tuple(shard[k] for k in _SHARD)


def path_problems(m: Manifest, root: Path) -> Problems:
    """The shard paths of a manifest (the episodes' and the top-level list) that are not
    relative, normalised, under their kind and split, and (symlinks followed, for the episodes'
    shards, which the top-level list must repeat) inside ``root``."""
    problems: Problems = []
    base = root.resolve()
    episodes = [
        (f"manifest.episodes[{i}].shards[{j}]", s)
        for i, e in enumerate(m["episodes"])
        for j, s in enumerate(e["shards"])
    ]
    top = [(f"manifest.shards[{j}]", s) for j, s in enumerate(m["shards"])]
    for n, (where, shard) in enumerate(episodes + top):
        path, folder = shard["path"], f"{shard['kind']}/{shard['split']}/"
        if (bad := path_problem(path)) is not None:
            problems.append(f"{where}: {bad}")
        elif not (path.startswith(folder) and path.endswith(".parquet")):
            problems.append(
                f"{where}: a {shard['kind']} {shard['split']} shard must be a .parquet file under {folder}, not {path!r}"
            )
        elif n < len(episodes) and not (root / path).resolve().is_relative_to(base):
            problems.append(f"{where}: {path} leads out of {root} (a symlink)")
        if len(problems) >= MAX_PROBLEMS:
            break
    return problems


def consistency_problems(m: Manifest) -> Problems:
    """What disagrees within a manifest whose structure is sound, read as the current version:
    build configs, paths, the shard list, and the totals."""
    problems: Problems = []
    configs = m["build_configs"]
    for where, config in [("build_config", m["build_config"])] + [
        (f"build_configs.{d}", c) for d, c in configs.items()
    ]:
        try:
            written = BuildConfig.from_json(config).to_json()
        except (ConfigError, TypeError, ValueError) as exc:
            problems.append(f"manifest.{where}: {exc}")
            continue
        if missing := sorted(set(written) - set(config)):
            problems.append(f"manifest.{where}: missing key(s) {', '.join(missing)}")
    if problems:
        return problems
    for digest, other in configs.items():
        if differs := geometry_differences(other, m["build_config"]):
            problems.append(f"build config {digest} differs from the dataset's in {', '.join(differs)}")
    rule = {d: c.get("split_by") for d, c in configs.items()}
    episodes: set[str] = set()
    listed: dict[str, tuple[Any, ...]] = {}
    for i, entry in enumerate(m["episodes"]):
        where = f"manifest.episodes[{i}] ({entry['name']})"
        if entry["sha256"] in episodes:
            problems.append(f"{where}: episode {entry['sha256'][:16]} is listed twice")
        episodes.add(entry["sha256"])
        if entry["build_config_digest"] not in configs:
            problems.append(f"{where}: build config {entry['build_config_digest']} is not in build_configs")
        elif (
            rule[entry["build_config_digest"]] == "episode" and len({s["split"] for s in entry["shards"]}) > 1
        ):
            problems.append(f"{where}: shards in both splits, but its build splits by episode")
        for j, shard in enumerate(entry["shards"]):
            at = f"{where}.shards[{j}]"
            path = shard["path"]
            if shard["episode_sha256"] != entry["sha256"]:
                problems.append(f"{at}: belongs to episode {shard['episode_sha256'][:16]}, not this one")
            if path in listed:
                problems.append(f"{at}: {path} is listed twice")
            listed[path] = _identity(shard)
        if len(problems) >= MAX_PROBLEMS:
            return problems[:MAX_PROBLEMS]
    top: dict[str, tuple[Any, ...]] = {}
    for j, shard in enumerate(m["shards"]):
        at = f"manifest.shards[{j}]"
        if shard["path"] in top:
            problems.append(f"{at}: {shard['path']} is listed twice")
        elif shard["path"] not in listed:
            problems.append(f"{at}: {shard['path']} is not a shard of any episode")
        elif _identity(shard) != listed[shard["path"]]:
            problems.append(f"{at}: {shard['path']} differs from its episode's entry (hash, rows or split)")
        top[shard["path"]] = _identity(shard)
    for path in sorted(set(listed) - set(top))[:MAX_PROBLEMS]:
        problems.append(f"manifest.shards: lacks {path}, a shard of an episode (training would skip it)")
    if not problems:
        recount = totals(m["episodes"])
        if any(recount[k] != m.get(k) for k in ("counts", "class_balance", "provenance")):
            problems.append("manifest totals do not add up from its episode entries")
    return problems[:MAX_PROBLEMS]
