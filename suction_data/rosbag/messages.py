"""ROS 2 messages as the episode records need them: images, calibration, stamps, vacuum values.

The messages arrive decoded by ``mcap_ros2`` as plain objects with the fields of their ``.msg``
definition; nothing here depends on a ROS installation.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from suction_data.episode.records import CameraIntrinsics, DepthImage, DepthUnit
from suction_data.errors import ConfigError, EpisodeError
from suction_data.rosbag.config import DepthRule

COLOUR_ENCODINGS = {"rgb8": (3, False), "bgr8": (3, True), "rgba8": (4, False), "bgra8": (4, True)}
DEPTH_ENCODINGS: dict[str, np.dtype] = {
    "16UC1": np.dtype("u2"),
    "mono16": np.dtype("u2"),
    "32FC1": np.dtype("f4"),
}

IMAGE = "sensor_msgs/Image"
CAMERA_INFO = "sensor_msgs/CameraInfo"
POINT_STAMPED = "geometry_msgs/PointStamped"
ROI = "sensor_msgs/RegionOfInterest"
BOOL = "std_msgs/Bool"
#: Number types a pressure sensor may publish (``data`` in the unit the config converts).
PRESSURE = (
    "std_msgs/Float32",
    "std_msgs/Float64",
    "std_msgs/Int16",
    "std_msgs/Int32",
    "std_msgs/UInt16",
    "std_msgs/UInt32",
    "sensor_msgs/FluidPressure",
)


class RosbagImportError(EpisodeError):
    """A bag cannot be turned into episodes: a topic is missing, of the wrong type or encoding,
    or (with ``strict``) a pick has no usable frame or vacuum reading."""


def type_name(schema_name: str) -> str:
    """``pkg/msg/Type`` (rosbag2) and ``pkg/Type`` (older writers) name the same type."""
    parts = schema_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return f"{parts[0]}/{parts[2]}"
    return schema_name


def header_stamp_ns(msg: Any) -> int | None:
    """``header.stamp`` in nanoseconds, or None for a message without a header."""
    header = getattr(msg, "header", None)
    if header is None:
        return None
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _rows(msg: Any, topic: str, bytes_per_pixel: int) -> np.ndarray:
    """The image's pixel bytes as (height, width * bytes_per_pixel), row padding dropped."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise RosbagImportError(f"{topic}: image of size {w}x{h}")
    if step < w * bytes_per_pixel:
        raise RosbagImportError(
            f"{topic}: step {step} is shorter than a row of {w} {msg.encoding} pixels ({w * bytes_per_pixel} bytes)"
        )
    data = np.frombuffer(msg.data, np.uint8)
    if data.size < step * h:
        raise RosbagImportError(
            f"{topic}: image holds {data.size} bytes, {w}x{h} with step {step} needs {step * h}"
        )
    return data[: step * h].reshape(h, step)[:, : w * bytes_per_pixel]


def check_colour_encoding(encoding: str, topic: str) -> None:
    if encoding not in COLOUR_ENCODINGS:
        raise RosbagImportError(
            f"{topic}: colour encoding {encoding!r} is not supported; use one of "
            f"{', '.join(COLOUR_ENCODINGS)} (e.g. the camera driver's rgb8 colour stream)"
        )


def check_depth_encoding(encoding: str, topic: str) -> None:
    if encoding not in DEPTH_ENCODINGS:
        raise RosbagImportError(
            f"{topic}: depth encoding {encoding!r} is not supported; use 16UC1 (millimetres, "
            f"or [depth] scale_m) or 32FC1 (metres)"
        )


def colour_image(msg: Any, topic: str) -> np.ndarray:
    """An ``HxWx3`` uint8 RGB array from an rgb8 / bgr8 / rgba8 / bgra8 Image."""
    check_colour_encoding(msg.encoding, topic)
    channels, swap = COLOUR_ENCODINGS[msg.encoding]
    pixels = _rows(msg, topic, channels).reshape(int(msg.height), int(msg.width), channels)[:, :, :3]
    return np.ascontiguousarray(pixels[:, :, ::-1] if swap else pixels)


def depth_image(msg: Any, topic: str, rule: DepthRule) -> DepthImage:
    """The depth image in the unit the config asks for; an exact copy when nothing converts."""
    check_depth_encoding(msg.encoding, topic)
    dtype = DEPTH_ENCODINGS[msg.encoding]
    raw = _rows(msg, topic, dtype.itemsize).copy().view(dtype.newbyteorder(">" if msg.is_bigendian else "<"))
    raw = raw.astype(dtype.newbyteorder("="))
    floating = dtype.kind == "f"
    store = rule.store if rule.store != "auto" else ("m" if floating else "mm")
    if not floating and store == "mm" and rule.scale_m == 0.001:
        return DepthImage(raw, DepthUnit.MILLIMETRES)
    # Missing readings: 0 in integer images; 0, NaN or inf (and nothing behind the camera) in float ones.
    metres = raw.astype(np.float64) * (1.0 if floating else rule.scale_m)
    metres[~np.isfinite(metres) | (metres <= 0)] = np.nan
    try:
        return DepthImage.from_metres(metres.astype(np.float32), DepthUnit(store))
    except ConfigError as exc:  # beyond the 65.535 m that 16-bit millimetres hold
        raise RosbagImportError(f'{topic}: {exc}; set [depth] store = "m"') from None


def intrinsics(msg: Any, topic: str) -> CameraIntrinsics:
    """The colour camera's pinhole intrinsics from a ROS 2 CameraInfo (fields ``k``, ``d``)."""
    k = [float(x) for x in msg.k]
    if len(k) != 9 or k[0] == 0 or k[4] == 0:
        raise RosbagImportError(
            f"{topic}: camera_info has no calibration (K = {k}); calibrate the camera first"
        )
    if int(msg.binning_x) > 1 or int(msg.binning_y) > 1:
        raise RosbagImportError(
            f"{topic}: binned camera_info (binning {msg.binning_x}x{msg.binning_y}) is not supported"
        )
    try:
        return CameraIntrinsics(
            width=int(msg.width),
            height=int(msg.height),
            fx=k[0],
            fy=k[4],
            cx=k[2],
            cy=k[5],
            distortion_model=str(msg.distortion_model) or "plumb_bob",
            distortion=tuple(float(x) for x in msg.d),
        )
    except ValueError as exc:  # ConfigError from the record's own checks
        raise RosbagImportError(f"{topic}: {exc}") from None


def vacuum_value(msg: Any) -> float:
    """The number a vacuum message carries: ``data`` (Bool as 0/1), or a FluidPressure's pascals."""
    if hasattr(msg, "fluid_pressure"):
        return float(msg.fluid_pressure)
    return float(msg.data)
