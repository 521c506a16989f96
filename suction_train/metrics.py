"""Validation metrics: accuracy, precision, recall and average precision (SGPA); MSE, MAE and the
label of the region ranked first (FRE)."""

from __future__ import annotations

import numpy as np


def average_precision(scores: np.ndarray, labels: np.ndarray) -> float | None:
    """Area under the precision-recall curve as the mean precision at each positive (ranked)."""
    positives = int(labels.sum())
    if positives == 0:
        return None
    order = np.argsort(-scores, kind="stable")
    hits = labels[order].astype(np.float64)
    precision_at = np.cumsum(hits) / np.arange(1, len(hits) + 1)
    return float((precision_at * hits).sum() / positives)


def classification(prob: np.ndarray, labels: np.ndarray, threshold: float = 0.5) -> dict[str, float | None]:
    pred = prob > threshold
    truth = labels.astype(bool)
    tp = int((pred & truth).sum())
    fp = int((pred & ~truth).sum())
    fn = int((~pred & truth).sum())
    return {
        "accuracy": float((pred == truth).mean()) if len(truth) else None,
        "precision": tp / (tp + fp) if tp + fp else None,
        "recall": tp / (tp + fn) if tp + fn else None,
        "average_precision": average_precision(prob, labels),
        "positive_fraction": float(truth.mean()) if len(truth) else None,
    }


def regression(pred: np.ndarray, target: np.ndarray) -> dict[str, float]:
    err = pred.astype(np.float64) - target
    return {"mse": float((err**2).mean()), "mae": float(np.abs(err).mean())}


def region_ranking(pred: np.ndarray, target: np.ndarray, per_frame: int) -> dict[str, float] | None:
    """How FRE-Net's ranking of each frame's regions serves the detector, which searches only the
    region ranked first: the mean label of that region (``first_label``), of the frame's best
    region and of all its regions (a random region's), and ``first_gain``, the share of what
    ranking could add over a random region that it does add: (first - mean) / (best - mean).

    ``pred`` and ``target`` hold ``per_frame`` regions of each frame in turn. None when they do
    not divide into frames. The MSE weighs every region alike, where only the order at the top
    matters to the detector, so the two can rank epochs differently (docs/training.md)."""
    if per_frame < 2 or len(pred) == 0 or len(pred) % per_frame:
        return None
    scores = pred.reshape(-1, per_frame)
    labels = target.reshape(-1, per_frame).astype(np.float64)
    first = float(labels[np.arange(len(labels)), scores.argmax(axis=1)].mean())
    best, mean = float(labels.max(axis=1).mean()), float(labels.mean())
    spread = best - mean
    return {
        "first_label": first,
        "best_label": best,
        "mean_label": mean,
        "first_gain": (first - mean) / spread if spread > 1e-9 else 0.0,
    }
