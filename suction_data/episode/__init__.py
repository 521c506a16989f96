"""The episode format: one MCAP file of pick attempts in one bin arrangement."""

from suction_data.episode.format import FORMAT_NAME, FORMAT_VERSION
from suction_data.episode.reader import Episode, EpisodeReader, ReadReport, read_episode
from suction_data.episode.records import (
    Attempt,
    CameraIntrinsics,
    DepthImage,
    DepthUnit,
    EpisodeMeta,
    Frame,
    PickAction,
    Pose,
    Probes,
    SimGroundTruth,
    SuctionCup,
    VacuumReading,
)
from suction_data.episode.summary import EpisodeSummary, summarize
from suction_data.episode.writer import EpisodeWriter

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "Attempt",
    "CameraIntrinsics",
    "DepthImage",
    "DepthUnit",
    "Episode",
    "EpisodeMeta",
    "EpisodeReader",
    "EpisodeSummary",
    "EpisodeWriter",
    "Frame",
    "PickAction",
    "Pose",
    "Probes",
    "ReadReport",
    "SimGroundTruth",
    "SuctionCup",
    "VacuumReading",
    "read_episode",
    "summarize",
]
