"""Errors of the training side, under the toolkit's one root."""

from suction_data.errors import SuctionError


class TrainError(SuctionError):
    """Training, checkpoints or models cannot do what was asked."""


class CheckpointError(TrainError):
    """A run folder or weights file is missing, damaged, or belongs to another model."""
