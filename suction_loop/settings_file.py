"""The settings ``suction evaluate`` and ``suction detect`` read: the detector's, where its
networks run, and the simulated collection's, from ``--config FILE`` and ``--set``."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from suction_data.settings import apply_sets, from_table
from suction_loop.config import CollectSettings, LearnConfig, from_toml, learn_preset
from suction_train.detector_config import DetectorConfig, RuntimeConfig
from suction_train.errors import TrainError


@dataclass(frozen=True)
class DetectorSettings:
    """``[detector]`` (with ``[detector.rules]``), ``[runtime]`` and ``[collect]`` (its
    ``seal_surface``, in ``suction evaluate``'s simulated tests)."""

    detector: DetectorConfig = field(default_factory=DetectorConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    collect: CollectSettings = field(default_factory=CollectSettings)


def detector_settings(config_file: Path | None, sets: list[str] | tuple[str, ...] = ()) -> DetectorSettings:
    """The settings of ``config_file`` (a TOML of these tables, or a run's ``learn.toml``, whose
    detector and collection are taken), with ``sets`` applied over them."""
    base = DetectorSettings()
    if config_file is not None:
        try:
            data = tomllib.loads(config_file.read_text())
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise TrainError(f"cannot read settings {config_file}: {exc}") from None
        if "config_version" in data or "loop" in data:
            run = from_toml(config_file)
            base = DetectorSettings(detector=run.detector, collect=run.collect)
        else:
            base = from_table(DetectorSettings, data, str(config_file))
    return apply_sets(base, sets)


def learn_config(
    preset: str | None, config_file: Path | None, sets: list[str] | tuple[str, ...] = ()
) -> LearnConfig:
    """The run's config: a preset (``cpu`` by default) or a ``learn.toml``, with ``sets`` over it."""
    if config_file is not None and preset is not None:
        raise TrainError("--preset and --config both name where the settings start: give one")
    if config_file is None:
        return learn_preset(preset or "cpu", sets)
    return apply_sets(from_toml(config_file, check=False), sets).checked()


__all__ = ["DetectorSettings", "detector_settings", "learn_config"]
