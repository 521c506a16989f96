"""Episode format v1: names, versions, topics and schemas, in one place.

The full specification, written for labs that produce episodes without our code, is
``docs/episode-format.md``. Anything that changes here changes the format and the spec with it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from suction_data.documents import Chain
from suction_data.errors import ConfigError, EpisodeVersionError, NotAnEpisodeError

FORMAT_NAME = "suction-episode"
FORMAT_MAJOR = 1
#: 1.1 added the optional probes channel (``TOPIC_PROBES``).
FORMAT_MINOR = 1
FORMAT_VERSION = f"{FORMAT_MAJOR}.{FORMAT_MINOR}"

#: Name of the MCAP metadata record that holds the episode header.
METADATA_NAME = "suction.episode"

# Topics. Depth is registered to the colour camera, so one calibration serves both images.
TOPIC_COLOR = "/camera/color/image_raw"
TOPIC_DEPTH = "/camera/depth/image_raw"
TOPIC_CALIBRATION = "/camera/color/camera_info"
TOPIC_TF = "/tf"
TOPIC_ACTION = "/pick/action"
TOPIC_VACUUM = "/pick/vacuum"
TOPIC_ANNOTATION = "/pick/annotation"
TOPIC_SIM_TRUTH = "/sim/ground_truth"
#: Optional, simulation only: the seal and wrench checks at many pixels of the frame (1.1).
TOPIC_PROBES = "/sim/probes"

#: Topics every attempt must carry. Simulated episodes also need ``TOPIC_SIM_TRUTH``.
REQUIRED_TOPICS = (TOPIC_COLOR, TOPIC_DEPTH, TOPIC_CALIBRATION, TOPIC_TF, TOPIC_ACTION, TOPIC_VACUUM)

# Foxglove well-known schemas (protobuf encoding).
SCHEMA_RAW_IMAGE = "foxglove.RawImage"
SCHEMA_CALIBRATION = "foxglove.CameraCalibration"
SCHEMA_TRANSFORM = "foxglove.FrameTransform"
SCHEMA_ANNOTATIONS = "foxglove.ImageAnnotations"

# Our own schemas (jsonschema encoding, JSON messages).
SCHEMA_ACTION = "suction.PickAction"
SCHEMA_VACUUM = "suction.VacuumReading"
SCHEMA_SIM_TRUTH = "suction.SimGroundTruth"
SCHEMA_PROBES = "suction.Probes"

#: Frame ids. The camera frame is the optical frame: +x right, +y down, +z into the scene.
FRAME_WORLD = "world"
FRAME_CAMERA = "camera"

COLOR_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8")
DEPTH_ENCODINGS = {"16UC1": "mm", "mono16": "mm", "32FC1": "m"}

_VEC3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}

JSON_SCHEMAS: dict[str, dict] = {
    SCHEMA_ACTION: {
        "title": SCHEMA_ACTION,
        "description": "Where and why the cup went down. Point and normal in the camera frame.",
        "type": "object",
        "required": ["attempt", "u", "v", "point", "normal", "policy"],
        "properties": {
            "attempt": {"type": "integer", "minimum": 0},
            "u": {"type": "integer", "description": "pixel column of the pick"},
            "v": {"type": "integer", "description": "pixel row of the pick"},
            "point": {**_VEC3, "description": "pick point, metres, camera frame"},
            "normal": {**_VEC3, "description": "unit surface normal out of the surface, camera frame"},
            "frame_id": {"type": "string"},
            "region_index": {"type": ["integer", "null"]},
            "policy": {"type": "string", "description": "random, greedy, heuristic, ..."},
            "model_id": {"type": ["string", "null"]},
            "scores": {"type": "object", "additionalProperties": {"type": "number"}},
        },
    },
    SCHEMA_VACUUM: {
        "title": SCHEMA_VACUUM,
        "description": "The vacuum sensor after the lift: the label of the attempt.",
        "type": "object",
        "required": ["attempt", "held"],
        "properties": {
            "attempt": {"type": "integer", "minimum": 0},
            "held": {"type": "boolean"},
            "pressure_kpa": {"type": ["number", "null"], "description": "gauge vacuum, kPa"},
        },
    },
    SCHEMA_SIM_TRUTH: {
        "title": SCHEMA_SIM_TRUTH,
        "description": "What the simulator knows and a real robot cannot.",
        "type": "object",
        "required": ["attempt", "outcome"],
        "properties": {
            "attempt": {"type": "integer", "minimum": 0},
            "object_id": {"type": ["integer", "null"]},
            "object_name": {"type": ["string", "null"]},
            "outcome": {"type": "string", "description": "held, or the check that failed"},
            "values": {"type": "object", "additionalProperties": {"type": "number"}},
        },
    },
    SCHEMA_PROBES: {
        "title": SCHEMA_PROBES,
        "description": "The simulator's seal and static wrench checks at pixels of the attempt's frame, "
        "made without a pick: a label at each pixel.",
        "type": "object",
        "required": ["attempt", "u", "v", "outcome"],
        "properties": {
            "attempt": {"type": "integer", "minimum": 0},
            "u": {"type": "array", "items": {"type": "integer"}, "description": "pixel columns"},
            "v": {"type": "array", "items": {"type": "integer"}, "description": "pixel rows, as many"},
            "outcome": {"type": "array", "items": {"type": "string"},
                        "description": "per pixel: held (the checks pass) or the check that failed"},
        },
    },
}


def json_schema_bytes(name: str) -> bytes:
    return json.dumps(JSON_SCHEMAS[name], sort_keys=True).encode()


@dataclass(frozen=True, order=True)
class FormatVersion:
    major: int
    minor: int

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}"


def parse_version(text: str) -> FormatVersion:
    """Parse ``"MAJOR.MINOR"``; raise ``NotAnEpisodeError`` for anything else."""
    try:
        major, minor = (int(part) for part in text.split("."))
    except ValueError:
        raise NotAnEpisodeError(f"episode format version {text!r} is not MAJOR.MINOR") from None
    return FormatVersion(major, minor)


#: The episode format on the chain every versioned document reads through: its minors only added
#: fields or optional channels, which readers default, so there is no step; a newer major is refused.
EPISODE_CHAIN = Chain("episode format", (FORMAT_MAJOR, FORMAT_MINOR),
                      newer_hint="upgrade the toolkit (pip install -U suction-toolkit)")  # fmt: skip


def check_readable(version: FormatVersion, *, path: str = "") -> None:
    """Refuse a newer major version; a newer minor is read (unknown fields are ignored)."""
    try:
        EPISODE_CHAIN.check((version.major, version.minor), path or "the episode")
    except ConfigError as exc:
        raise EpisodeVersionError(str(exc)) from None
    if version.major < 1:
        raise EpisodeVersionError(f"episode format {version} predates version 1 and has no reader")
