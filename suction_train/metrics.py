"""Validation metrics: accuracy, precision, recall and average precision (SGPA); MSE, MAE (FRE)."""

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
