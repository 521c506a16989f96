"""The import configuration (``topics.toml``): which topics hold what, and what the bag cannot know.

A robot's recording names its own topics, reports suction in its own way and knows nothing of the
cup, the object set or where the camera hangs; this file says all of that, once per setup. Every
key is checked: an unknown key (a typo) or a missing required one is an error that names the file,
the section and the key, so a misspelt option never falls back to a default unnoticed.
"""

from __future__ import annotations

import difflib
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Literal

from suction_data.episode.records import Pose, SuctionCup
from suction_data.errors import ConfigError
from suction_data.geometry import PixelBox

#: The version of the ``topics.toml`` layout; a file may state it as ``version = 1``.
CONFIG_VERSION = 1


@dataclass(frozen=True)
class Topics:
    """The bag's topic names."""

    #: ``sensor_msgs/msg/Image``: rgb8, bgr8, rgba8 or bgra8.
    colour: str
    #: ``sensor_msgs/msg/Image`` registered to the colour image: 16UC1 / mono16 or 32FC1.
    depth: str
    #: ``sensor_msgs/msg/CameraInfo`` of the colour camera.
    camera_info: str
    #: ``std_msgs/msg/Bool`` (``vacuum.kind = "bool"``) or a number (``"pressure"``).
    vacuum: str
    #: ``geometry_msgs/msg/PointStamped``: one message per pick attempt.
    pick: str
    #: Optional ``sensor_msgs/msg/RegionOfInterest``: the bin's opening in the colour image.
    bin_roi: str | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
            name = getattr(self, f.name)
            if name is not None and not name.startswith("/"):
                raise ConfigError(f"[topics] {f.name} = {name!r}: a ROS 2 topic name starts with '/'")
        seen: dict[str, str] = {}
        for role, topic in self.required().items():
            if topic in seen:
                raise ConfigError(f"[topics] {seen[topic]} and {role} are both {topic}")
            seen[topic] = role

    def required(self) -> dict[str, str]:
        """Role to topic, for every topic the import reads."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}


@dataclass(frozen=True)
class VacuumRule:
    """How the vacuum topic becomes the attempt's label (``held``).

    The reading that decides is the last one within ``window_s`` after the pick (and before the
    next pick): the state after the lift and a short hold, as the paper's vacuum switch reports it.
    """

    kind: Literal["bool", "pressure"] = "bool"
    window_s: float = 2.0
    #: ``"pressure"`` only: held when the reading, in kPa, is on the ``held_if`` side of this.
    threshold_kpa: float | None = None
    held_if: Literal["above", "below"] = "above"
    #: ``"pressure"`` only: kPa per unit of the message (1000 for a sensor that reports MPa,
    #: 0.001 for Pa; a negative factor turns a negative gauge reading into vacuum).
    kpa_per_unit: float = 1.0
    #: The sensor publishes only when the state changes: without a reading in the window, the
    #: last one before it still holds.
    latched: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.window_s) and self.window_s > 0):
            raise ConfigError(f"[vacuum] window_s = {self.window_s!r}: must be a positive number of seconds")
        if self.kind == "pressure" and self.threshold_kpa is None:
            raise ConfigError('[vacuum] kind = "pressure" needs threshold_kpa (held on one side of it)')
        if self.kind == "bool" and self.threshold_kpa is not None:
            raise ConfigError('[vacuum] threshold_kpa only applies to kind = "pressure"')
        if self.kind == "bool" and self.kpa_per_unit != 1.0:
            raise ConfigError('[vacuum] kpa_per_unit only applies to kind = "pressure"')
        if self.threshold_kpa is not None and not math.isfinite(self.threshold_kpa):
            raise ConfigError(f"[vacuum] threshold_kpa = {self.threshold_kpa!r}: must be a number")
        if not (math.isfinite(self.kpa_per_unit) and self.kpa_per_unit != 0):
            raise ConfigError(f"[vacuum] kpa_per_unit = {self.kpa_per_unit!r}: must be a non-zero number")

    def held(self, value: float) -> bool:
        if self.kind == "bool":
            # held_if = "below": the topic is true when the seal is lost (a normally closed
            # switch, a "vacuum_lost" signal).
            return bool(value) if self.held_if == "above" else not bool(value)
        assert self.threshold_kpa is not None
        kpa = value * self.kpa_per_unit
        return kpa >= self.threshold_kpa if self.held_if == "above" else kpa <= self.threshold_kpa


@dataclass(frozen=True)
class SyncRule:
    """How close in time the frame before a pick must be, and which clock says so."""

    #: The newest colour and depth frames at or before the pick may be at most this old.
    max_frame_age_s: float = 0.5
    #: Colour and depth stamps further apart than this are not one RGB-D frame.
    max_colour_depth_skew_s: float = 0.05
    #: ``"header"``: each message's ``header.stamp`` (capture time), falling back to the bag's
    #: log time for messages without a header (``std_msgs/Bool``); ``"log"``: the time the
    #: recorder received each message, for publishers that leave stamps unset.
    clock: Literal["header", "log"] = "header"
    #: A pick whose newest frame is older than the previous pick sees the scene before that pick
    #: moved things: skipped (false: allowed, e.g. when nothing is ever placed back).
    require_new_frame: bool = True

    def __post_init__(self) -> None:
        for name in ("max_frame_age_s", "max_colour_depth_skew_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"[sync] {name} = {value!r}: must be a non-negative number of seconds")


@dataclass(frozen=True)
class DepthRule:
    #: Metres per unit of an integer depth image (16UC1); 0.001 (millimetres, as RealSense and
    #: REP 118 give it) is copied exactly. 32FC1 images are metres by REP 118.
    scale_m: float = 0.001
    #: How the episode stores depth: ``"auto"`` keeps the bag's kind (16UC1 as mm, 32FC1 as m).
    store: Literal["auto", "mm", "m"] = "auto"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale_m) and self.scale_m > 0):
            raise ConfigError(f"[depth] scale_m = {self.scale_m!r}: must be a positive number")


@dataclass(frozen=True)
class PickRule:
    #: ``"point"``: the PointStamped is the pick point in metres, in the camera optical frame
    #: (the colour camera_info's frame_id, or an empty frame_id) or in the extrinsics' parent
    #: frame; its pixel is its projection. ``"pixel"``: x and y are the pixel (u, v) of the
    #: colour image and z is ignored; the point is read from the depth image.
    kind: Literal["point", "pixel"] = "point"
    #: What chose the picks: random, heuristic, human, greedy, or a planner's own name.
    policy: str = "external"

    def __post_init__(self) -> None:
        if not self.policy:
            raise ConfigError("[pick] policy must name what chose the picks")


@dataclass(frozen=True)
class ExtrinsicsConfig:
    """Camera extrinsics: ``p_parent = R(rotation) p_camera + translation``; identity by default."""

    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: A unit quaternion (x, y, z, w).
    rotation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    parent_frame: str = "world"

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (*self.translation, *self.rotation)):
            raise ConfigError(
                f"[episode.extrinsics] translation {list(self.translation)} and rotation "
                f"{list(self.rotation)} must be finite numbers"
            )

    def pose(self) -> Pose:
        return Pose(self.translation, self.rotation, parent_frame=self.parent_frame)


@dataclass(frozen=True)
class EpisodeInfo:
    """The episode metadata that a bag cannot know."""

    robot: str
    camera: str
    object_set: str
    lab: str = ""
    operator: str = ""
    cup_diameter_mm: float = 20.0
    cup_vacuum_kpa: float = 60.0
    #: The bin's opening in the colour image, ``[u0, v0, u1, v1]`` (half-open pixels). Without it
    #: (and without a bin_roi topic) the dataset gets SGPA samples but no FRE frames.
    bin_roi: tuple[int, int, int, int] | None = None
    extrinsics: ExtrinsicsConfig = field(default_factory=ExtrinsicsConfig)
    #: Anything else to keep, as ``extra.<key>`` in the episode header.
    extra: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("robot", "camera", "object_set"):
            if not getattr(self, name):
                raise ConfigError(f"[episode] {name} must not be empty")
        checks = (("episode", self.cup), ("episode.extrinsics", self.extrinsics.pose), ("episode", self.roi))
        for section, check in checks:
            try:
                check()
            except ConfigError as exc:
                raise ConfigError(f"[{section}] {exc}") from None

    def cup(self) -> SuctionCup:
        return SuctionCup(self.cup_diameter_mm, self.cup_vacuum_kpa)

    def roi(self) -> PixelBox | None:
        return None if self.bin_roi is None else PixelBox(*self.bin_roi)


@dataclass(frozen=True)
class SplitRule:
    """How one bag becomes episodes (one episode is one bin arrangement)."""

    #: A pause longer than this between two picks starts a new episode (the bin was refilled);
    #: None: the whole bag is one episode (a change of the bin_roi topic also starts one).
    gap_s: float | None = None

    def __post_init__(self) -> None:
        if self.gap_s is not None and not (math.isfinite(self.gap_s) and self.gap_s > 0):
            raise ConfigError(f"[split] gap_s = {self.gap_s!r}: must be a positive number of seconds")


@dataclass(frozen=True)
class RosbagConfig:
    """Everything ``suction import-rosbag`` needs besides the bag; see ``docs/rosbag.md``."""

    topics: Topics
    episode: EpisodeInfo
    vacuum: VacuumRule = field(default_factory=VacuumRule)
    sync: SyncRule = field(default_factory=SyncRule)
    depth: DepthRule = field(default_factory=DepthRule)
    pick: PickRule = field(default_factory=PickRule)
    split: SplitRule = field(default_factory=SplitRule)
    version: int = CONFIG_VERSION

    def __post_init__(self) -> None:
        if self.version != CONFIG_VERSION:
            raise ConfigError(
                f"topics config version {self.version} is not supported (this toolkit reads "
                f"version {CONFIG_VERSION}); see docs/rosbag.md for the current layout"
            )
        if self.topics.bin_roi is not None and self.episode.bin_roi is not None:
            raise ConfigError(
                "give the bin region either as [topics] bin_roi or as [episode] bin_roi, not both"
            )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = "config") -> RosbagConfig:
        """Build from parsed TOML; errors name ``source``, the section and the key."""
        try:
            return _build(cls, data, "")
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None

    @classmethod
    def from_toml(cls, path: str | Path) -> RosbagConfig:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ConfigError(f"cannot read topics config {path}: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise ConfigError(f"{path}: not a text file (the topics config is TOML)") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML: {exc}") from None
        return cls.from_dict(data, source=str(path))


# -- a small typed loader: TOML tables to the dataclasses above -----------------------------------


def _where(section: str, key: str) -> str:
    return f"[{section}] {key}" if section else key


def _build(cls: type, data: Any, section: str) -> Any:
    if not isinstance(data, Mapping):
        raise ConfigError(f"[{section}] must be a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in fields(cls)]
    unknown = [k for k in data if k not in names]
    if unknown:
        hints_text = []
        for key in unknown:
            close = difflib.get_close_matches(key, names, n=1)
            hints_text.append(f"{key!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
        where = f"[{section}]" if section else "the top level"
        raise ConfigError(f"unknown key(s) in {where}: {', '.join(hints_text)}; known: {', '.join(names)}")
    kwargs: dict[str, Any] = {}
    for f in fields(cls):
        sub = f"{section}.{f.name}" if section else f.name
        if f.name not in data:
            if f.default is MISSING and f.default_factory is MISSING:
                if is_dataclass(hints[f.name]):
                    raise ConfigError(f"missing section [{sub}]")
                raise ConfigError(f"missing key {_where(section, f.name)}")
            continue
        kwargs[f.name] = _value(data[f.name], hints[f.name], section, f.name)
    return cls(**kwargs)


def _value(value: Any, hint: Any, section: str, key: str) -> Any:
    where = _where(section, key)
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if isinstance(hint, type) and is_dataclass(hint):
        return _build(hint, value, f"{section}.{key}" if section else key)
    if origin in (types.UnionType, typing.Union):
        # Only ``X | None`` is used; TOML has no null, so None is spelt by leaving the key out.
        (inner,) = (a for a in args if a is not type(None))
        return _value(value, inner, section, key)
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{where} = {value!r}: must be one of {', '.join(repr(a) for a in args)}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r}: must be true or false")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {value!r}: must be a whole number")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where} = {value!r}: must be a number")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: must be a string")
        return value
    if origin is tuple:
        if not isinstance(value, list) or len(value) != len(args):
            raise ConfigError(f"{where} = {value!r}: must be a list of {len(args)} numbers")
        return tuple(_value(v, a, section, key) for v, a in zip(value, args, strict=True))
    if origin is Mapping:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where} must be a table of strings")
        return {str(k): _value(v, str, f"{section}.{key}", str(k)) for k, v in value.items()}
    raise TypeError(f"no TOML conversion for {hint!r}")  # a bug in the dataclasses above
