"""ROS 2 recordings (rosbag2 in MCAP storage) to episodes: ``suction import-rosbag``."""

from suction_data.rosbag.config import CONFIG_VERSION, RosbagConfig
from suction_data.rosbag.importer import ImportReport, SkippedPick, bag_files, bag_topics, import_rosbag
from suction_data.rosbag.messages import RosbagImportError

__all__ = [
    "CONFIG_VERSION",
    "ImportReport",
    "RosbagConfig",
    "RosbagImportError",
    "SkippedPick",
    "bag_files",
    "bag_topics",
    "import_rosbag",
]
