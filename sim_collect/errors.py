"""Errors of the simulated collector, all under the toolkit's ``SuctionError`` root."""

from __future__ import annotations

from suction_data.errors import ConfigError, SuctionError


class CatalogError(SuctionError):
    """An object catalog cannot be used: unknown name, missing folder, or a broken mesh or URDF."""


class SimulationError(SuctionError):
    """The simulator could not be started or a scene could not be built as asked."""


__all__ = ["CatalogError", "ConfigError", "SimulationError", "SuctionError"]
