"""Dataset format v1: folder layout, Parquet schemas and versions, in one place.

The specification for readers without our code is ``docs/dataset-format.md``.
"""

from __future__ import annotations

import json

import pyarrow as pa

from suction_data.errors import SuctionError

DATASET_FORMAT_NAME = "suction-dataset"
DATASET_MAJOR = 1
DATASET_MINOR = 0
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
    """The dataset was written in a newer major format version."""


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
    ]
)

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


def check_version(text: str, what: str) -> None:
    try:
        major, _minor = (int(x) for x in text.split("."))
    except (AttributeError, ValueError):
        raise DatasetError(f"{what}: format version {text!r} is not MAJOR.MINOR") from None
    if major > DATASET_MAJOR:
        raise DatasetVersionError(
            f"{what}: dataset format {text} is newer than this toolkit reads ({DATASET_FORMAT_VERSION}); "
            "upgrade the toolkit (pip install -U suction-toolkit)"
        )
