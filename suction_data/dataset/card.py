"""The dataset card: ``README.md`` with Hugging Face dataset-card YAML and a human summary."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from suction_data.dataset.format import CARD, DATASET_FORMAT_VERSION
from suction_data.dataset.fre import PROBE_TRUTH
from suction_data.dataset.manifest import write_atomic

CITATION = """@article{han2019suction,
  title   = {Object-Agnostic Suction Grasp Affordance Detection in Dense Cluster Using Self-Supervised Learning},
  author  = {Han, Mingshuo and Liu, Wenhai and Pan, Zhenyu and Xue, Teng and Shao, Quanquan and Ma, Jin and Wang, Weiming},
  journal = {arXiv preprint arXiv:1906.02995},
  year    = {2019}
}"""

_SPLIT_NAMES = {"train": "train", "val": "validation"}


_SIZE_BUCKETS = (
    "n<1K", "1K<n<10K", "10K<n<100K", "100K<n<1M", "1M<n<10M", "10M<n<100M", "100M<n<1B", "1B<n<10B",
)  # fmt: skip


def size_category(n: int) -> str:
    """The Hub's size bucket (powers of ten from 1,000) for ``n`` samples (pick attempts)."""
    bucket = 0
    while bucket < len(_SIZE_BUCKETS) - 1 and n >= 1000 * 10**bucket:
        bucket += 1
    return _SIZE_BUCKETS[bucket]


def _yaml(manifest: dict[str, Any]) -> str:
    kinds: dict[str, set[str]] = {}
    for shard in manifest["shards"]:
        kinds.setdefault(shard["kind"], set()).add(shard["split"])
    lines = [
        "---",
        f"license: {_yaml_text(manifest.get('license', 'cc-by-4.0'))}",
        "task_categories:",
        "- robotics",
        "tags:",
        "- suction-grasping",
        "- grasp-affordance",
        "- self-supervised",
        "- rgb-d",
        f"pretty_name: {_yaml_text(manifest.get('pretty_name') or 'Suction grasp attempts (SGPA patches and FRE regions)')}",
        f"size_categories:\n- {size_category(manifest['counts']['attempts_used'])}",
        "configs:",
    ]
    for kind in sorted(kinds):
        lines.append(f"- config_name: {kind}")
        lines.append("  data_files:")
        for split in ("train", "val"):
            if split in kinds[kind]:
                lines.append(f"  - split: {_SPLIT_NAMES[split]}")
                lines.append(f"    path: {kind}/{split}/*.parquet")
        if kind == "sgpa":
            lines.append("  default: true")
    lines.append("---")
    return "\n".join(lines)


def _provenance_table(manifest: dict[str, Any]) -> str:
    rows = [
        "| source | lab | robot | camera | cup (mm) | object set | episodes | attempts | held |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for g in manifest.get("provenance", []):
        rows.append(
            f"| {g['source']} | {g['lab'] or '-'} | {g['robot']} | {g['camera']} | {g['cup_diameter_mm']:g} "
            f"| {g['object_set']} | {g['episodes']} | {g['attempts']} | {g['held']} |"
        )
    return "\n".join(rows)


#: What each FRE label (``suction_data.dataset.fre.FRE_LABELS``) means, in the card's words.
_FRE_LABEL_WORDS = {
    "good-fraction": "the fraction of the points it calls good, as in the paper",
    "best-point": "its probability at the region's best point",
    "kernel-area": "its probabilities convolved with the paper's kernel E, at the region's best point",
    "best-logit": "its probability at the region's best point, on the logit scale (clipped to +-8, mapped to 0-1)",
}
#: Labels that no SGPA-Net gives, in the card's words for the whole sentence.
_FRE_TRUTH_WORDS = {
    "probe-fraction": "labelled by the simulator: the share of the frame's probes in the region that held",
}


def _fre_label_words(cfg: dict[str, Any]) -> str:
    label = cfg.get("fre_label", "good-fraction")
    if label in _FRE_TRUTH_WORDS:
        return _FRE_TRUTH_WORDS[label]
    return f"labelled by an SGPA-Net's scores of their 17 x 17 points: {_FRE_LABEL_WORDS.get(label, label)}"


def _fre_labeller(fre_model: dict[str, Any] | None) -> str:
    if fre_model is None:
        return "not (all) labelled yet"
    if fre_model["id"] == PROBE_TRUTH:
        return "the frames' probes"
    return f"SGPA model `{fre_model['id']}`"


def held_out(cfg: dict[str, Any]) -> str:
    """The card's words for episodes put in the validation split by name (``val_episodes``)."""
    n = len(cfg.get("val_episodes", ()))
    return f"; {n} chosen episode{'s' if n != 1 else ''} (by file sha256) held out for validation" if n else ""


def spread(cfg: dict[str, Any]) -> str:
    """The card's words for pick labels spread to the points beside them (``spread_radius_px``)."""
    r = cfg.get("spread_radius_px", 0)
    if not r:
        return ""
    return (f"\n- Each pick's reading also labels the points {r} px from it, eight about a circle, whose depth "
            f"is within {cfg.get('spread_max_step_mm', 2.0):g} mm of the pick's (the same surface), each relabelled "
            "by its own slope: rows with `label_source = spread`.")


def probes_only(cfg: dict[str, Any]) -> str:
    """The card's words for episodes that give probe rows and no pick rows (``probes_only``)."""
    n = len(cfg.get("probes_only", ()))
    if not n:
        return ""
    episodes, give, its = ("episodes", "give", "their") if n != 1 else ("episode", "gives", "its")
    return (f"\n- {n} chosen {episodes} (by file sha256) {give} the rows of {its} probes and {its} FRE frames, "
            f"not those of {its} picks.")


def _frame_stride(cfg: dict[str, Any]) -> str:
    every = cfg.get("fre_frame_every", 1)
    which = "each episode not held out" if cfg.get("val_episodes") else "each episode"
    if cfg.get("split_by") == "attempt":
        which += ", counted in each split"
    return f", from attempts 0, {every}, {2 * every}, ... of {which}" if every > 1 else ""


def render_card(manifest: dict[str, Any]) -> str:
    counts, balance = manifest["counts"], manifest["class_balance"]
    per = counts["per_split"]
    sources = sorted({e["source"] for e in manifest["episodes"]})
    labs = sorted({e["lab"] or "-" for e in manifest["episodes"]})
    objects = sorted({e["object_set"] for e in manifest["episodes"]})
    cfg = manifest["build_config"]
    fre_model = manifest.get("fre_label_model")
    after, before = balance["all"]["after_relabel"], balance["all"]["before_relabel"]

    def pct(x: float | None) -> str:
        return "n/a" if x is None else f"{x:.1%}"

    return f"""{_yaml(manifest)}

# Suction grasp dataset

Pick attempts of a vacuum suction cup in dense clutter, turned into training samples for the two
networks of Han et al. (2019): **SGPA** samples (32 x 32 px RGB-D patches around a pick point,
labelled by the vacuum sensor) and **FRE** samples (the bin's 12 candidate regions of 100 x 100 px,
{_fre_label_words(cfg)}). Built with
suction-toolkit {manifest["toolkit_version"]}, dataset format {DATASET_FORMAT_VERSION}.

## Where it came from

- {counts["episodes"]} episodes, {counts["attempts_read"]} pick attempts; sources: {", ".join(sources) or "-"};
  labs: {", ".join(labs) or "-"}; object sets: {", ".join(objects) or "-"}.
- Every sample keeps its provenance (episode sha256, attempt, source, lab, robot, camera, cup,
  object set, recording date); `manifest.json` lists every source episode with its sha256.

{_provenance_table(manifest)}

## What is in it

| | train | validation |
|---|---|---|
| attempts used | {per["train"]["attempts"]} | {per["val"]["attempts"]} |
| SGPA rows (x{cfg["rotations"]} rotations) | {per["train"]["sgpa_rows"]} | {per["val"]["sgpa_rows"]} |
| FRE frames (x{cfg["region_rows"] * cfg["region_cols"]} regions){_frame_stride(cfg)} | {per["train"]["fre_frames"]} | {per["val"]["fre_frames"]} |

Class balance: {pct(before["positive_fraction"])} held before relabelling, {pct(after["positive_fraction"])}
positive after ({balance["all"]["relabelled"]} held samples relabelled negative on steep or broken
surfaces). {counts["border_skipped"]} attempts were too close to the image border for a patch.
FRE labels: {_fre_labeller(fre_model)}.

## How it was built

- SGPA: the {cfg["patch_size"]} x {cfg["patch_size"]} px patch around each pick; label 1 if the object
  was held after the lift. A held sample whose depth slope under the cup (the
  {cfg["gradient_percentile"]:g}th percentile within {f"{cfg['gradient_radius_px']} px" if cfg["gradient_radius_px"] else "the cup's footprint"}) exceeds
  {cfg["gradient_threshold_deg"]:g} degrees is relabelled 0 (`label_original` and `relabelled` keep
  the record). Each sample appears in {cfg["rotations"]} rotations, cut from a larger crop so no
  corner is blank (depth by nearest neighbour: every stored depth was measured).{spread(cfg)}{probes_only(cfg)}
- Depth is stored losslessly as {"uint16 millimetres" if cfg["depth_unit"] == "mm" else "float32 metres"}, 0 = no reading.
- Split {1 - cfg["val_fraction"]:.0%} / {cfg["val_fraction"]:.0%} by {cfg["split_by"]}, by a seeded hash
  (seed {cfg["split_seed"]}), so rotations of one attempt never straddle the split{held_out(cfg)}.

## Reading it without the toolkit

```python
import numpy as np, pyarrow.parquet as pq
t = pq.read_table("sgpa/train").to_pandas()
rgb = np.frombuffer(t.rgb[0], np.uint8).reshape({cfg["patch_size"]}, {cfg["patch_size"]}, 3)
depth = np.frombuffer(t.depth[0], {'"<u2"' if cfg["depth_unit"] == "mm" else '"<f4"'}).reshape({cfg["patch_size"]}, {cfg["patch_size"]})
```

The full column reference is the toolkit's `docs/dataset-format.md`.

## Citation

```bibtex
{CITATION}
```
"""


def write_card(root: Path, manifest: dict[str, Any]) -> None:
    write_atomic(root / CARD, render_card(manifest).encode())


#: Text YAML reads back as the same string: from a letter on (so never a number, a date or hex).
_PLAIN = re.compile(r"[A-Za-z][A-Za-z0-9 ._()/+-]*[A-Za-z0-9.)]|[A-Za-z]")


def _yaml_text(value: str) -> str:
    """A user's text as a YAML scalar: as it is when plain letters, digits and punctuation that
    YAML reads as text, else double-quoted (JSON's string is valid YAML), so that a name with a
    colon, a hash or a quote stays one string."""
    text = str(value)
    return (
        text
        if _PLAIN.fullmatch(text) and text.lower() not in ("yes", "no", "true", "false", "null", "on", "off")
        else json.dumps(text, ensure_ascii=False)
    )
