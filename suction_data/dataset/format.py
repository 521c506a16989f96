"""Dataset format v1: folder layout, Parquet schemas and versions, in one place.

The specification for readers without our code is ``docs/dataset-format.md``; what a minor and a
major version change mean is ``docs/versioning.md``.
"""

from __future__ import annotations

import json

import pyarrow as pa

from suction_data.errors import SuctionError

DATASET_FORMAT_NAME = "suction-dataset"
DATASET_MAJOR = 1
#: 1.1 added per-episode build config digests, ``build_configs``, ``lineage`` and ``provenance``
#: to the manifest (shards unchanged), so that datasets built with different labelling settings
#: can be merged without losing which setting labelled which sample.
#: 1.2 added each episode's camera ``calibration`` (intrinsics and pose) to the manifest, which
#: the FRE labels' geometric rules need (shards unchanged).
#: 1.3: FRE ``score_maps`` may hold NaN, at points the geometric rules ruled out, which are no
#: longer scored (every label counts them as 0); a 1.2 map, fully scored, is a valid 1.3 map.
#: 1.4: SGPA rows may come from probes (the simulator's checks at a pixel, without a pick): the
#: ``label_source`` column says which ("pick" or "probe"), and each split's counts gain
#: ``probe_points`` and ``probe_passing``; a 1.3 shard, without the column, holds picks only.
#: 1.5: a pick's label may be spread to points beside it on the same surface (``label_source =
#: "spread"``, ``BuildConfig.spread_radius_px``), and each split's counts gain ``spread_points``
#: and ``spread_positive``.
DATASET_MINOR = 5
DATASET_FORMAT_VERSION = f"{DATASET_MAJOR}.{DATASET_MINOR}"

MANIFEST = "manifest.json"
CARD = "README.md"
KINDS = ("sgpa", "fre")
SPLITS = ("train", "val")
#: Shards are per source episode and split: ``sgpa/train/<episode sha256[:16]>.parquet``.
SHARD_TEMPLATE = "{kind}/{split}/{episode}.parquet"
PARQUET_META_KEY = b"suction.dataset"


class DatasetError(SuctionError):
    """A dataset folder cannot be built, read or validated as asked."""


class DatasetVersionError(DatasetError):
    """The dataset's format version cannot be read by this toolkit as it is."""


#: Build settings that fix the shape and meaning of the stored arrays: samples built with
#: different values cannot share one dataset (a loader reads one patch size, one depth dtype,
#: one region grid, and counts attempts as rows over rotations).
GEOMETRY_KEYS = (
    "patch_size",
    "rotations",
    "depth_unit",
    "region_size",
    "region_rows",
    "region_cols",
    "grid_size",
)


def geometry_differences(a: dict, b: dict) -> list[str]:
    """The ``GEOMETRY_KEYS`` in which two build configs (as JSON) differ."""
    return [k for k in GEOMETRY_KEYS if a.get(k) != b.get(k)]


_PROVENANCE = [
    pa.field("episode_sha256", pa.string()),
    pa.field("attempt", pa.int32()),
    pa.field("split", pa.string()),
    pa.field("source", pa.string()),
    pa.field("lab", pa.string()),
    pa.field("robot", pa.string()),
    pa.field("camera", pa.string()),
    pa.field("cup_diameter_mm", pa.float32()),
    pa.field("object_set", pa.string()),
    pa.field("recorded", pa.string()),
]

SGPA_SCHEMA = pa.schema(
    [
        *_PROVENANCE,
        pa.field("rotation", pa.int16()),
        pa.field("angle_deg", pa.float32()),
        pa.field("u", pa.int32()),
        pa.field("v", pa.int32()),
        pa.field("rgb", pa.binary()),
        pa.field("depth", pa.binary()),
        pa.field("label", pa.int8()),
        pa.field("label_original", pa.int8()),
        pa.field("relabelled", pa.bool_()),
        pa.field("gradient_deg", pa.float32()),
        pa.field("depth_valid_fraction", pa.float32()),
        pa.field("policy", pa.string()),
        pa.field("sim_outcome", pa.string()),
        pa.field("label_source", pa.string()),
    ]
)
#: Where an SGPA row's label comes from: a pick's vacuum reading, a probe's verdict, or a pick's
#: label spread to a point beside it.
LABEL_SOURCES = ("pick", "probe", "spread")

FRE_SCHEMA = pa.schema(
    [
        *_PROVENANCE,
        pa.field("roi", pa.list_(pa.int32(), 4)),
        pa.field("crop_u0", pa.int32()),
        pa.field("crop_v0", pa.int32()),
        pa.field("crop_width", pa.int32()),
        pa.field("crop_height", pa.int32()),
        pa.field("rgb", pa.binary()),
        pa.field("depth", pa.binary()),
        pa.field("regions", pa.list_(pa.list_(pa.int32(), 4))),
        pa.field("labels", pa.list_(pa.float32())),
        pa.field("good_maps", pa.binary()),
        pa.field("score_maps", pa.binary()),
        pa.field("label_model", pa.string()),
    ]
)

SCHEMAS = {"sgpa": SGPA_SCHEMA, "fre": FRE_SCHEMA}
#: Columns a minor version added to a kind's shards: a shard of an older minor lacks them.
ADDED_COLUMNS: dict[str, dict[str, tuple[int, int]]] = {"sgpa": {"label_source": (1, 4)}}


def shard_schema(kind: str, version: tuple[int, int]) -> pa.Schema:
    """The schema of a ``kind`` shard written in ``version`` (this major, up to the current minor)."""
    schema = SCHEMAS[kind]
    for name, since in ADDED_COLUMNS.get(kind, {}).items():
        if version < since:
            schema = schema.remove(schema.get_field_index(name))
    return schema


def parquet_metadata(
    kind: str, config_digest: str, patch_size: int, depth_unit: str, grid: int
) -> dict[bytes, bytes]:
    return {
        PARQUET_META_KEY: json.dumps(
            {
                "format": DATASET_FORMAT_NAME,
                "version": DATASET_FORMAT_VERSION,
                "kind": kind,
                "build_config_digest": config_digest,
                "patch_size": patch_size,
                "depth_unit": depth_unit,
                "grid_size": grid,
            },
            sort_keys=True,
        ).encode()
    }


def parse_version(text: object, what: str) -> tuple[int, int]:
    try:
        major, minor = (int(x) for x in str(text).split("."))
    except ValueError:
        raise DatasetError(f"{what}: format version {text!r} is not MAJOR.MINOR") from None
    return major, minor


def check_version(text: object, what: str) -> tuple[int, int]:
    """The version as numbers, if this toolkit can read it (any minor of its own major)."""
    major, minor = parse_version(text, what)
    if major > DATASET_MAJOR:
        raise DatasetVersionError(
            f"{what}: dataset format {text} is newer than this toolkit reads ({DATASET_FORMAT_VERSION}); "
            "upgrade the toolkit (pip install -U suction-toolkit)"
        )
    if major < DATASET_MAJOR:
        raise DatasetVersionError(
            f"{what}: dataset format {text} is an older major version; convert it with "
            "`suction dataset upgrade OLD_FOLDER --out NEW_FOLDER`"
        )
    return major, minor
