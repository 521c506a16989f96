"""The dataset format and its build: episodes to SGPA and FRE Parquet shards."""

from typing import TYPE_CHECKING

from suction_data.lazy import lazy_exports

if TYPE_CHECKING:
    from suction_data.dataset.build import BuildReport, build_dataset, label_fre_shards, split_of
    from suction_data.dataset.config import BuildConfig
    from suction_data.dataset.format import DATASET_FORMAT_VERSION, DatasetError
    from suction_data.dataset.fre import PatchScorer
    from suction_data.dataset.manifest import read_manifest

_EXPORTS = {
    "BuildReport": "build",
    "build_dataset": "build",
    "label_fre_shards": "build",
    "split_of": "build",
    "BuildConfig": "config",
    "DATASET_FORMAT_VERSION": "format",
    "DatasetError": "format",
    "PatchScorer": "fre",
    "read_manifest": "manifest",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())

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
