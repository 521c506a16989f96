"""A dataset's counts and class balance, always from the data.

Per-episode counts are counted from the rows of that episode's shards (``shard_counts``); every
total is a sum of those, recomputed after every build, merge, filter or upgrade, never carried
over from an input's totals or averaged from its fractions, so a manifest is exact after any of
them and ``suction dataset validate`` can recount it.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from suction_data.dataset.format import SPLITS

#: What a dataset records of where an episode came from, in the order summaries group it.
PROVENANCE_KEYS = ("source", "lab", "robot", "camera", "cup_diameter_mm", "object_set")
SPLIT_KEYS = ("split_by", "split_seed", "val_fraction")


def _split_rule(cfg: dict[str, Any]) -> dict[str, Any]:
    return {**{k: cfg[k] for k in SPLIT_KEYS}, "val_episodes": sorted(cfg.get("val_episodes", ()))}


def empty_counts() -> dict[str, int]:
    """A split's counts: pick attempts and their labels, then the probed points (format 1.4), then
    the points a pick's label was spread to (format 1.5)."""
    return {"attempts": 0, "held": 0, "positive": 0, "relabelled": 0, "sgpa_rows": 0, "fre_frames": 0,
            "probe_points": 0, "probe_passing": 0, "spread_points": 0, "spread_positive": 0}  # fmt: skip


#: What ``table_counts`` reads of an SGPA shard (``label_source`` where the shard has it).
LABEL_COLUMNS = ("label", "label_original", "relabelled", "label_source")


def source_mask(table: pa.Table, source: str) -> pa.Array:
    """(N,) bool: the SGPA rows whose ``label_source`` is ``source``; a table without the column (a
    shard from before format 1.4) holds picks only."""
    if "label_source" not in table.column_names:
        return pa.array([source == "pick"] * table.num_rows, pa.bool_())
    return pc.fill_null(pc.equal(table.column("label_source"), source), source == "pick")


def table_counts(table: pa.Table, kind: str, rotations: int) -> dict[str, int]:
    """The counts one shard contributes; an SGPA shard needs ``label``, ``label_original`` and
    ``relabelled``, and ``label_source`` if it holds probes (every rotation of an attempt or a
    probed point is a row with the same labels; a shard without the column holds picks only)."""
    if kind == "fre":
        return {"fre_frames": table.num_rows}
    rows = table.num_rows
    picks, probes, spread = (table.filter(source_mask(table, s)) for s in ("pick", "probe", "spread"))

    def ones(t: pa.Table, name: str) -> int:
        return int(pc.sum(t.column(name).cast(pa.int64())).as_py() or 0)

    return {
        "sgpa_rows": rows,
        "attempts": picks.num_rows // rotations,
        "positive": ones(picks, "label") // rotations,
        "held": ones(picks, "label_original") // rotations,
        "relabelled": ones(picks, "relabelled") // rotations,
        "probe_points": probes.num_rows // rotations,
        "probe_passing": ones(probes, "label") // rotations,
        "spread_points": spread.num_rows // rotations,
        "spread_positive": ones(spread, "label") // rotations,
    }


def shard_counts(path: Path, kind: str, rotations: int) -> dict[str, int]:
    """``table_counts`` of a shard file, reading only the label columns."""
    if kind == "fre":
        return {"fre_frames": pq.ParquetFile(path).metadata.num_rows}
    # ParquetFile, not read_table: read_table loads pyarrow.dataset (and pandas) on first use.
    pf = pq.ParquetFile(path)
    table = pf.read(columns=[c for c in LABEL_COLUMNS if c in pf.schema_arrow.names])
    return table_counts(table, kind, rotations)


def episode_counts(root: Path, entry: dict[str, Any], rotations: int) -> dict[str, dict[str, int]]:
    """An episode's counts per split, from its shards under ``root``."""
    counts: dict[str, dict[str, int]] = {}
    for shard in entry["shards"]:
        split = counts.setdefault(shard["split"], empty_counts())
        split.update(shard_counts(root / shard["path"], shard["kind"], rotations))
    return counts


def provenance_summary(episodes: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """Episodes, attempts and held picks per distinct provenance (source, lab, robot, camera,
    cup, object set): what a pooled dataset is made of."""
    groups: dict[tuple, dict[str, Any]] = {}
    for entry in episodes:
        key = tuple(entry.get(k) for k in PROVENANCE_KEYS)
        group = groups.setdefault(
            key, {**dict(zip(PROVENANCE_KEYS, key, strict=True)), "episodes": 0, "attempts": 0, "held": 0}
        )
        group["episodes"] += 1
        for counts in entry["counts"].values():
            group["attempts"] += counts["attempts"]
            group["held"] += counts["held"]
    return [groups[k] for k in sorted(groups, key=lambda k: tuple("" if v is None else str(v) for v in k))]


def totals(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts per split and overall, class balance before and after relabelling, and the
    provenance summary, all summed from the per-episode entries."""
    per_split = {split: empty_counts() for split in SPLITS}
    border = 0
    for entry in episodes:
        border += entry["border_skipped"]
        for split, counts in entry["counts"].items():
            for key, value in counts.items():
                per_split[split][key] = per_split[split].get(key, 0) + value
    overall = empty_counts()
    for counts in per_split.values():
        for key, value in counts.items():
            overall[key] = overall.get(key, 0) + value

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
        "provenance": provenance_summary(episodes),
    }


def complete(manifest: dict[str, Any]) -> None:
    """Everything in a manifest that follows from its episode entries: totals, the shard list,
    and which SGPA model labelled the FRE frames under which rule (one of each, or none when
    the frames disagree)."""
    manifest.update(totals(manifest["episodes"]))
    manifest["shards"] = sorted(
        (s for e in manifest["episodes"] for s in e["shards"]), key=lambda s: s["path"]
    )
    fre = [s for s in manifest["shards"] if s["kind"] == "fre"]
    models = {(s.get("label_model"), s.get("label_rule")) for s in fre}
    one = next(iter(models)) if len(models) == 1 else (None, None)
    manifest["fre_label_model"] = (
        {"id": one[0], "good_threshold": manifest["build_config"]["fre_good_threshold"], "rule": one[1]}
        if one[0] is not None
        else None
    )
    manifest["fre_unlabelled_frames"] = sum(s["rows"] for s in fre if s.get("label_model") is None)
    used = {e["build_config_digest"] for e in manifest["episodes"]}
    configs = manifest.get("build_configs", {})
    manifest["build_configs"] = {
        d: c for d, c in configs.items() if d in used or d == manifest["build_config_digest"]
    }
    manifest["build_configs"][manifest["build_config_digest"]] = manifest["build_config"]
    cfg = manifest["build_config"]
    rule = _split_rule(cfg)
    manifest["split"] = {
        "unit": cfg["split_by"],
        "seed": cfg["split_seed"],
        "val_fraction": cfg["val_fraction"],
        "rule": "val if the first 8 bytes of sha256('<seed>:<key>') / 2**64 < val_fraction; "
        "key = episode sha256 (unit episode) or '<episode sha256>:<attempt>' (unit attempt)",
        # Merged datasets keep every sample on the side its source put it: the rule above is
        # then the one for episodes added from now on, and build_configs holds the others.
        "mixed": any(_split_rule(c) != rule for c in manifest["build_configs"].values()),
    }
    if cfg.get("val_episodes"):
        # Only then: the manifest of a dataset without them, and so its digest, stays as it was.
        manifest["split"]["rule"] += "; episodes whose sha256 is in val_episodes are val"
        manifest["split"]["val_episodes"] = list(cfg["val_episodes"])
