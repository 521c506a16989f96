"""A trained SGPA-Net as a ``PointScorer``: what the dataset build uses to label FRE regions."""

from __future__ import annotations

import os

import numpy as np

from suction_data.dataset.fre import patches_at
from suction_data.dataset.normalize import patch_input
from suction_train.checkpoint import load_run
from suction_train.dense_scoring import score_at
from suction_train.errors import TrainError
from suction_train.inference import InferenceNet
from suction_train.models import dense_window
from suction_train.train import runtime


class SGPAScorer:
    """Scores 32 x 32 RGB-D patches with the best model of an SGPA run, in batches."""

    def __init__(
        self,
        run: str | os.PathLike[str],
        *,
        batch_size: int = 2048,
        precision: str = "auto",
        max_batch: int | None = None,
    ) -> None:
        self.rt = runtime(precision)
        model, self.config = load_run(run, self.rt.device)
        if self.config["task"] != "sgpa":
            raise TrainError(f"{run} is a {self.config['task']} run; FRE labels need an SGPA run")
        if model.spec.context is not None:
            # The FRE labeller scores a region's crop, which is not the box the context trained on.
            raise TrainError(
                f"{run} is a {model.spec.name} run, which scores whole bins, not region crops: label FRE "
                "regions with the sgpa-dense run it was grown from"
            )
        # batch_size bounds the memory of one normalised input; max_batch is what the network
        # sees at a time (InferenceNet's default: 128 on the CPU).
        self.net = InferenceNet(model, self.rt, max_batch=max_batch)
        self.depth_input = model.spec.depth_input
        self.stride = model.spec.stride
        self.window = dense_window(model.spec)
        self.id = f"{self.config['model']['name']}:{self.config['model_id']}"
        self.batch_size = batch_size

    def __call__(self, rgb: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        out = np.empty(len(rgb), np.float32)
        for s in range(0, len(rgb), self.batch_size):
            batch = slice(s, s + self.batch_size)
            out[batch] = self.net(*patch_input(rgb[batch], depth_m[batch], self.depth_input))
        return out

    def at_points(self, rgb: np.ndarray, depth_m: np.ndarray, points: np.ndarray, patch: int) -> np.ndarray:
        """P(good) at points (N, 2) of (u, v) of a crop that holds each point's patch whole: a
        fully convolutional network scores the windows of their lattices (``dense_scoring``),
        any other the points' patches, in batches."""
        if self.stride is None:
            return self(*patches_at(rgb, depth_m, points, patch))
        return score_at(self.net, rgb, depth_m, points, patch=patch, stride=self.stride, depth_input=self.depth_input,
                        window=self.window)  # fmt: skip
