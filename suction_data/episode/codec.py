"""Bytes on each channel: records to Foxglove protobuf / JSON messages and back."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from google.protobuf.timestamp_pb2 import Timestamp

from suction_data.episode.format import (
    COLOR_ENCODINGS,
    DEPTH_ENCODINGS,
    FRAME_CAMERA,
)
from suction_data.episode.records import (
    MAX_PROBES,
    CameraIntrinsics,
    DepthImage,
    DepthUnit,
    PickAction,
    Pose,
    Probes,
    SimGroundTruth,
    VacuumReading,
)
from suction_data.errors import CorruptEpisodeError

PROTO_TYPES = {
    "foxglove.RawImage": RawImage,
    "foxglove.CameraCalibration": CameraCalibration,
    "foxglove.FrameTransform": FrameTransform,
    "foxglove.ImageAnnotations": ImageAnnotations,
}


def file_descriptor_set(message_type: Any) -> bytes:
    """The serialized FileDescriptorSet that MCAP stores as a protobuf channel's schema."""
    fds = FileDescriptorSet()
    seen: set[str] = set()

    def add(file: Any) -> None:
        for dep in file.dependencies:
            if dep.name not in seen:
                seen.add(dep.name)
                add(dep)
        file.CopyToProto(fds.file.add())

    add(message_type.DESCRIPTOR.file)
    return fds.SerializeToString()


def _stamp(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def _ns(stamp: Timestamp) -> int:
    return stamp.seconds * 1_000_000_000 + stamp.nanos


# ---- images -------------------------------------------------------------------------------------


def encode_rgb(rgb: np.ndarray, stamp_ns: int) -> bytes:
    h, w, _ = rgb.shape
    return RawImage(
        timestamp=_stamp(stamp_ns),
        frame_id=FRAME_CAMERA,
        width=w,
        height=h,
        encoding="rgb8",
        step=w * 3,
        data=np.ascontiguousarray(rgb).tobytes(),
    ).SerializeToString()


def encode_depth(depth: DepthImage, stamp_ns: int) -> bytes:
    h, w = depth.shape
    if depth.unit is DepthUnit.MILLIMETRES:
        encoding, data = "16UC1", depth.data.astype("<u2", copy=False)
    else:
        encoding, data = "32FC1", depth.data.astype("<f4", copy=False)
    return RawImage(
        timestamp=_stamp(stamp_ns),
        frame_id=FRAME_CAMERA,
        width=w,
        height=h,
        encoding=encoding,
        step=w * data.itemsize,
        data=np.ascontiguousarray(data).tobytes(),
    ).SerializeToString()


def _pixels(msg: RawImage, dtype: str, channels: int) -> np.ndarray:
    itemsize = np.dtype(dtype).itemsize
    row = msg.width * channels * itemsize
    if msg.step < row or len(msg.data) < msg.step * msg.height:
        raise CorruptEpisodeError(
            f"{msg.encoding} image {msg.width}x{msg.height} with step {msg.step} has {len(msg.data)} bytes"
        )
    rows = np.frombuffer(msg.data, dtype=np.uint8, count=msg.step * msg.height)
    rows = rows.reshape(msg.height, msg.step)[:, :row]
    shape = (msg.height, msg.width, channels) if channels > 1 else (msg.height, msg.width)
    return np.ascontiguousarray(rows).view(dtype).reshape(shape)


def decode_rgb(data: bytes) -> tuple[np.ndarray, int]:
    """An RGB uint8 array (converted from bgr8/rgba8/bgra8 where needed) and its stamp."""
    msg = RawImage.FromString(data)
    if msg.encoding not in COLOR_ENCODINGS:
        raise CorruptEpisodeError(
            f"colour image encoding {msg.encoding!r} is not one of {', '.join(COLOR_ENCODINGS)}"
        )
    channels = 4 if msg.encoding.endswith("a8") else 3
    px = _pixels(msg, "u1", channels)[..., :3]
    if msg.encoding.startswith("bgr"):
        px = px[..., ::-1]
    return np.ascontiguousarray(px), _ns(msg.timestamp)


def decode_depth(data: bytes) -> tuple[DepthImage, int]:
    msg = RawImage.FromString(data)
    unit = DEPTH_ENCODINGS.get(msg.encoding)
    if unit is None:
        raise CorruptEpisodeError(
            f"depth image encoding {msg.encoding!r} is not one of {', '.join(DEPTH_ENCODINGS)}"
        )
    if unit == "mm":
        return DepthImage(_pixels(msg, "<u2", 1).astype(np.uint16), DepthUnit.MILLIMETRES), _ns(msg.timestamp)
    return DepthImage(_pixels(msg, "<f4", 1).astype(np.float32), DepthUnit.METRES), _ns(msg.timestamp)


# ---- calibration and transform ------------------------------------------------------------------


def encode_calibration(k: CameraIntrinsics, stamp_ns: int) -> bytes:
    return CameraCalibration(
        timestamp=_stamp(stamp_ns),
        frame_id=FRAME_CAMERA,
        width=k.width,
        height=k.height,
        distortion_model=k.distortion_model,
        D=list(k.distortion),
        K=[k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    ).SerializeToString()


def decode_calibration(data: bytes) -> CameraIntrinsics:
    msg = CameraCalibration.FromString(data)
    if len(msg.K) != 9:
        raise CorruptEpisodeError(f"camera calibration K has {len(msg.K)} values, not 9")
    return CameraIntrinsics(
        width=msg.width,
        height=msg.height,
        fx=msg.K[0],
        fy=msg.K[4],
        cx=msg.K[2],
        cy=msg.K[5],
        distortion_model=msg.distortion_model,
        distortion=tuple(msg.D),
    )


def encode_transform(pose: Pose, stamp_ns: int) -> bytes:
    msg = FrameTransform(
        timestamp=_stamp(stamp_ns), parent_frame_id=pose.parent_frame, child_frame_id=pose.child_frame
    )
    msg.translation.x, msg.translation.y, msg.translation.z = pose.translation
    msg.rotation.x, msg.rotation.y, msg.rotation.z, msg.rotation.w = pose.rotation
    return msg.SerializeToString()


def decode_transform(data: bytes) -> Pose:
    msg = FrameTransform.FromString(data)
    t, q = msg.translation, msg.rotation
    return Pose(
        translation=(t.x, t.y, t.z),
        rotation=(q.x, q.y, q.z, q.w),
        parent_frame=msg.parent_frame_id,
        child_frame=msg.child_frame_id,
    )


def encode_annotation(action: PickAction, held: bool, stamp_ns: int) -> bytes:
    """A circle on the pick pixel, green if held and red if not, for Foxglove's image panel."""
    msg = ImageAnnotations()
    circle = msg.circles.add()
    circle.timestamp.CopyFrom(_stamp(stamp_ns))
    circle.position.x, circle.position.y = float(action.pixel[0]), float(action.pixel[1])
    circle.diameter, circle.thickness = 12.0, 2.0
    circle.outline_color.r, circle.outline_color.g = (0.1, 0.9) if held else (0.95, 0.15)
    circle.outline_color.b, circle.outline_color.a = 0.1, 1.0
    return msg.SerializeToString()


# ---- JSON channels ------------------------------------------------------------------------------


def _dumps(obj: dict[str, Any]) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def _loads(data: bytes, what: str) -> dict[str, Any]:
    try:
        obj = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CorruptEpisodeError(f"{what} message is not JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise CorruptEpisodeError(f"{what} message is not a JSON object")
    return obj


def encode_action(action: PickAction, attempt: int) -> bytes:
    return _dumps(
        {
            "attempt": attempt,
            "u": action.pixel[0],
            "v": action.pixel[1],
            "point": list(action.point),
            "normal": list(action.normal),
            "frame_id": FRAME_CAMERA,
            "region_index": action.region_index,
            "policy": action.policy,
            "model_id": action.model_id,
            "scores": dict(action.scores),
        }
    )


def decode_action(data: bytes, stamp_ns: int) -> PickAction:
    obj = _loads(data, "action")
    try:
        return PickAction(
            pixel=(obj["u"], obj["v"]),
            point=tuple(obj["point"]),
            normal=tuple(obj["normal"]),
            policy=obj["policy"],
            region_index=obj.get("region_index"),
            model_id=obj.get("model_id"),
            scores=obj.get("scores") or {},
            stamp_ns=stamp_ns,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise CorruptEpisodeError(f"action message is missing or has a bad field: {exc}") from None


def encode_vacuum(vacuum: VacuumReading, attempt: int) -> bytes:
    return _dumps({"attempt": attempt, "held": bool(vacuum.held), "pressure_kpa": vacuum.pressure_kpa})


def decode_vacuum(data: bytes, stamp_ns: int) -> VacuumReading:
    obj = _loads(data, "vacuum")
    held = obj.get("held")
    if not isinstance(held, bool):
        raise CorruptEpisodeError(f"vacuum message needs a boolean 'held', got {held!r}")
    pressure = obj.get("pressure_kpa")
    return VacuumReading(held, None if pressure is None else float(pressure), stamp_ns)


def encode_sim_truth(truth: SimGroundTruth, attempt: int) -> bytes:
    return _dumps(
        {
            "attempt": attempt,
            "object_id": truth.object_id,
            "object_name": truth.object_name,
            "outcome": truth.outcome,
            "values": dict(truth.values),
        }
    )


def decode_sim_truth(data: bytes, stamp_ns: int) -> SimGroundTruth:
    obj = _loads(data, "sim ground truth")
    try:
        return SimGroundTruth(
            outcome=str(obj["outcome"]),
            object_id=obj.get("object_id"),
            object_name=obj.get("object_name"),
            values=obj.get("values") or {},
            stamp_ns=stamp_ns,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise CorruptEpisodeError(f"sim ground truth is missing or has a bad field: {exc}") from None


def encode_probes(probes: Probes, attempt: int) -> bytes:
    return _dumps({"attempt": attempt, "u": probes.pixels[:, 0].tolist(), "v": probes.pixels[:, 1].tolist(),
                   "outcome": list(probes.outcomes)})  # fmt: skip


def decode_probes(data: bytes) -> Probes:
    obj = _loads(data, "probes")
    u, v, outcome = obj.get("u"), obj.get("v"), obj.get("outcome")
    if not (isinstance(u, list) and isinstance(v, list) and isinstance(outcome, list)):
        raise CorruptEpisodeError("probes message needs lists 'u', 'v' and 'outcome'")
    if len(u) != len(v) or len(u) != len(outcome):
        raise CorruptEpisodeError(f"probes message has {len(u)} u, {len(v)} v and {len(outcome)} outcomes")
    if len(u) > MAX_PROBES:
        raise CorruptEpisodeError(f"probes message holds {len(u):,} points, over the {MAX_PROBES:,} a frame may hold")
    ints = all(type(x) is int and 0 <= x < 2**31 for x in (*u, *v))
    if not ints or not all(isinstance(o, str) and o for o in outcome):
        raise CorruptEpisodeError("probes message: u and v must be pixel indices and outcomes non-empty strings")
    return Probes(np.array([u, v], dtype=np.int64).T.reshape(-1, 2), tuple(outcome))

