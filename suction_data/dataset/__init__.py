"""The dataset format and its build: episodes to SGPA and FRE Parquet shards."""

from suction_data.dataset.build import BuildReport, build_dataset, label_fre_shards, split_of
from suction_data.dataset.config import BuildConfig
from suction_data.dataset.format import DATASET_FORMAT_VERSION, DatasetError
from suction_data.dataset.fre import PatchScorer
from suction_data.dataset.manifest import read_manifest

__all__ = [
    "DATASET_FORMAT_VERSION",
    "BuildConfig",
    "BuildReport",
    "DatasetError",
    "PatchScorer",
    "build_dataset",
    "label_fre_shards",
    "read_manifest",
    "split_of",
]
