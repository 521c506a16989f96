"""How ``dataset-v1.4/`` was written: two synthetic episodes of two attempts, FRE frames labelled
by a height scorer, with the toolkit at format 1.4 (up to commit 0820128):

    PYTHONPATH=<checkout at format 1.4> .venv/bin/python tests/data/make_dataset_v1_4.py OUT

Kept so that the fixture can be understood, not rerun: later toolkits write later versions.
"""

import dataclasses
import sys
from pathlib import Path

import numpy as np

from suction_data.dataset import BuildConfig, build_dataset
from suction_data.dataset.format import DATASET_FORMAT_VERSION
from suction_data.episode import EpisodeWriter
from suction_data.synthetic import synthetic_attempts, synthetic_meta

assert DATASET_FORMAT_VERSION == "1.4", DATASET_FORMAT_VERSION


class HeightScorer:
    id = "fixture-height-scorer"

    def __call__(self, rgb, depth_m):
        c = depth_m[:, 16, 16]
        return np.where(np.isfinite(c), np.clip((0.8 - c) * 10, 0, 1), 0).astype(np.float32)


out = Path(sys.argv[1])
eps = []
for i in range(2):
    p = out.parent / f"ep{i}.mcap"
    header = dataclasses.replace(
        synthetic_meta(100 + i), lab="lab-fixture", created="2026-12-16T10:00:00+00:00"
    )
    with EpisodeWriter(p, header) as w:
        for a in synthetic_attempts(np.random.default_rng(100 + i), 2):
            w.write(a)
    eps.append(p)
rep = build_dataset(eps, out, BuildConfig(val_fraction=0.5, split_seed=0), scorer=HeightScorer())
print(rep.manifest["format"], rep.manifest["counts"]["per_split"], rep.manifest["fre_label_model"])
print([e["calibration"] is not None for e in rep.manifest["episodes"]])
