"""The toolkit's exception tree.

Every error that a user can cause (bad input, bad files, bad options) is a ``SuctionError``; the
CLI turns it into one line on stderr and a non-zero exit code. Anything else is a bug and keeps its
traceback.
"""

from __future__ import annotations


class SuctionError(Exception):
    """Root of every error the toolkit raises on purpose."""


class ConfigError(SuctionError, ValueError):
    """A configuration or option value is out of range or inconsistent."""


class EpisodeError(SuctionError):
    """An episode file cannot be written or read as asked."""


class NotAnEpisodeError(EpisodeError):
    """The file is not MCAP, or is MCAP but not a suction episode."""


class EpisodeVersionError(EpisodeError):
    """The episode was written in a format major version this toolkit does not read."""


class MissingChannelError(EpisodeError):
    """An episode lacks a channel that the format requires."""


class CalibrationMismatchError(EpisodeError):
    """An image's size does not match the camera calibration recorded with it."""


class CorruptEpisodeError(EpisodeError):
    """The bytes of an episode are damaged beyond the last complete attempt."""


class TruncatedEpisodeWarning(UserWarning):
    """An episode ended mid-attempt (a collector was killed); complete attempts were kept."""


__all__ = [
    "CalibrationMismatchError",
    "ConfigError",
    "CorruptEpisodeError",
    "EpisodeError",
    "EpisodeVersionError",
    "MissingChannelError",
    "NotAnEpisodeError",
    "SuctionError",
    "TruncatedEpisodeWarning",
]
