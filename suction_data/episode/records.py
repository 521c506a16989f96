"""Typed records of an episode: what one pick attempt is, independent of how it is stored."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from enum import StrEnum
from typing import Literal

import numpy as np

from suction_data._version import __version__
from suction_data.episode.format import FORMAT_NAME, FORMAT_VERSION, FRAME_CAMERA, FRAME_WORLD
from suction_data.errors import CalibrationMismatchError, ConfigError
from suction_data.geometry import PixelBox

Source = Literal["sim", "real"]


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of the colour camera (depth is registered to it)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion_model: str = "plumb_bob"
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ConfigError(f"camera size must be positive, got {self.width}x{self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise ConfigError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if not (0 <= self.cx <= self.width and 0 <= self.cy <= self.height):
            raise ConfigError(
                f"principal point ({self.cx}, {self.cy}) lies outside the {self.width}x{self.height} image"
            )

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], dtype=np.float64)

    def deproject(self, u: float, v: float, z: float) -> tuple[float, float, float]:
        """Pixel and depth (metres) to a point in the camera optical frame."""
        return ((u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z)


@dataclass(frozen=True)
class Pose:
    """A rigid transform: ``p_parent = R(rotation) @ p_child + translation``.

    ``rotation`` is a unit quaternion ``(x, y, z, w)``. For the camera extrinsics the parent is
    the world (bin) frame and the child the camera optical frame.
    """

    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    parent_frame: str = FRAME_WORLD
    child_frame: str = FRAME_CAMERA

    def __post_init__(self) -> None:
        norm = math.sqrt(sum(q * q for q in self.rotation))
        if not math.isclose(norm, 1.0, abs_tol=1e-6):
            raise ConfigError(f"rotation quaternion must have unit norm, got norm {norm:.6f}")

    @property
    def matrix(self) -> np.ndarray:
        x, y, z, w = self.rotation
        m = np.eye(4)
        m[:3, :3] = [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
        m[:3, 3] = self.translation
        return m


class DepthUnit(StrEnum):
    """How depth values are stored: 16-bit integer millimetres or 32-bit float metres."""

    MILLIMETRES = "mm"
    METRES = "m"


@dataclass(frozen=True, eq=False)
class DepthImage:
    """A depth image exactly as stored. Zero (or NaN for metres) means no reading."""

    data: np.ndarray
    unit: DepthUnit

    def __post_init__(self) -> None:
        unit = DepthUnit(self.unit)
        object.__setattr__(self, "unit", unit)
        expected = np.uint16 if unit is DepthUnit.MILLIMETRES else np.float32
        if self.data.ndim != 2 or self.data.dtype != expected:
            raise ConfigError(
                f"depth in {unit.value} must be a 2-D {np.dtype(expected).name} array, "
                f"got {self.data.ndim}-D {self.data.dtype}"
            )

    @property
    def shape(self) -> tuple[int, int]:
        return self.data.shape  # type: ignore[return-value]

    def metres(self) -> np.ndarray:
        """Depth as float32 metres, with missing readings as NaN."""
        if self.unit is DepthUnit.MILLIMETRES:
            out = self.data.astype(np.float32) / np.float32(1000.0)
            out[self.data == 0] = np.nan
            return out
        out = self.data.astype(np.float32, copy=True)
        out[out == 0] = np.nan
        return out

    @classmethod
    def from_metres(cls, metres: np.ndarray, unit: DepthUnit = DepthUnit.MILLIMETRES) -> DepthImage:
        """Store metres (NaN = missing) in the given unit; millimetres round to the nearest mm."""
        metres = np.asarray(metres, dtype=np.float32)
        if DepthUnit(unit) is DepthUnit.METRES:
            return cls(np.nan_to_num(metres, nan=0.0).astype(np.float32), DepthUnit.METRES)
        mm = np.rint(np.nan_to_num(metres, nan=0.0) * 1000.0)
        if mm.size and (mm.min() < 0 or mm.max() > np.iinfo(np.uint16).max):
            raise ConfigError("depth out of the 0-65.535 m range of 16-bit millimetres")
        return cls(mm.astype(np.uint16), DepthUnit.MILLIMETRES)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DepthImage):
            return NotImplemented
        return self.unit is other.unit and np.array_equal(self.data, other.data, equal_nan=True)


@dataclass(frozen=True, eq=False)
class Frame:
    """The RGB-D frame taken before a pick, with the calibration it was taken under."""

    rgb: np.ndarray
    depth: DepthImage
    intrinsics: CameraIntrinsics
    extrinsics: Pose = field(default_factory=Pose)
    stamp_ns: int = 0

    def __post_init__(self) -> None:
        size = (self.intrinsics.height, self.intrinsics.width)
        if self.rgb.dtype != np.uint8 or self.rgb.ndim != 3 or self.rgb.shape[2] != 3:
            raise ConfigError(f"rgb must be an HxWx3 uint8 array, got {self.rgb.shape} {self.rgb.dtype}")
        if self.rgb.shape[:2] != size:
            raise CalibrationMismatchError(
                f"colour image is {self.rgb.shape[1]}x{self.rgb.shape[0]} but the calibration "
                f"says {size[1]}x{size[0]}"
            )
        if self.depth.shape != size:
            raise CalibrationMismatchError(
                f"depth image is {self.depth.shape[1]}x{self.depth.shape[0]} but the calibration "
                f"says {size[1]}x{size[0]}"
            )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Frame):
            return NotImplemented
        return (
            np.array_equal(self.rgb, other.rgb)
            and self.depth == other.depth
            and self.intrinsics == other.intrinsics
            and self.extrinsics == other.extrinsics
            and self.stamp_ns == other.stamp_ns
        )


def _vec3(name: str, value: tuple[float, ...]) -> tuple[float, float, float]:
    if len(value) != 3 or not all(math.isfinite(x) for x in value):
        raise ConfigError(f"{name} must be three finite numbers, got {value!r}")
    return (float(value[0]), float(value[1]), float(value[2]))


@dataclass(frozen=True)
class PickAction:
    """Where the cup went down and what chose it.

    ``point`` (metres) and ``normal`` (unit, out of the surface, so ``(0, 0, -1)`` faces the
    camera) are in the camera optical frame; ``pixel`` is (u, v) = (column, row).
    """

    pixel: tuple[int, int]
    point: tuple[float, float, float]
    normal: tuple[float, float, float] = (0.0, 0.0, -1.0)
    policy: str = "random"
    region_index: int | None = None
    model_id: str | None = None
    scores: Mapping[str, float] = field(default_factory=dict)
    stamp_ns: int = 0

    def __post_init__(self) -> None:
        if len(self.pixel) != 2:
            raise ConfigError(f"pixel must be (u, v), got {self.pixel!r}")
        object.__setattr__(self, "pixel", (int(self.pixel[0]), int(self.pixel[1])))
        object.__setattr__(self, "point", _vec3("point", self.point))
        object.__setattr__(self, "normal", _vec3("normal", self.normal))
        scores = {str(k): float(v) for k, v in self.scores.items()}
        if not all(math.isfinite(x) for x in scores.values()):
            raise ConfigError(f"scores must be finite numbers, got {scores!r}")
        object.__setattr__(self, "scores", scores)
        if not self.policy:
            raise ConfigError("policy must name what chose the pick (random, greedy, ...)")


@dataclass(frozen=True)
class VacuumReading:
    """The vacuum sensor after the lift and hold: ``held`` is the attempt's label."""

    held: bool
    pressure_kpa: float | None = None
    stamp_ns: int = 0


@dataclass(frozen=True)
class SimGroundTruth:
    """What only a simulator knows: the object touched and why the seal held or failed."""

    outcome: str
    object_id: int | None = None
    object_name: str | None = None
    values: Mapping[str, float] = field(default_factory=dict)
    stamp_ns: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "values", {str(k): float(v) for k, v in self.values.items()})


#: Points one frame's probes may hold: far more than a bin's grid (the two-step grid over a whole
#: bin is under 2,000), few enough that a hostile file cannot ask for gigabytes.
MAX_PROBES = 100_000


@dataclass(frozen=True, eq=False)
class Probes:
    """The simulator's seal and static wrench checks (those a pick runs before its lift) at many
    pixels of an attempt's frame, made without moving anything: a label source of its own.
    ``pixels`` (N, 2) are (u, v); ``outcomes`` hold ``held`` where the checks pass, else the first
    check that fails (the lift is not simulated, so no probe reads ``dropped``). They are stamped
    with their frame."""

    pixels: np.ndarray
    outcomes: tuple[str, ...]

    def __post_init__(self) -> None:
        pixels = np.asarray(self.pixels)
        if pixels.size == 0:
            pixels = pixels.reshape(0, 2)
        if pixels.ndim != 2 or pixels.shape[1] != 2 or not np.issubdtype(pixels.dtype, np.integer):
            raise ConfigError(f"probe pixels must be (N, 2) integers, got shape {pixels.shape} {pixels.dtype}")
        if len(pixels) > MAX_PROBES:
            raise ConfigError(f"a frame holds at most {MAX_PROBES:,} probes, got {len(pixels):,}")
        outcomes = tuple(str(o) for o in self.outcomes)
        if len(outcomes) != len(pixels):
            raise ConfigError(f"{len(pixels)} probe pixels but {len(outcomes)} outcomes")
        if not all(outcomes):
            raise ConfigError("a probe outcome must name held or the check that failed")
        object.__setattr__(self, "pixels", pixels.astype(np.int32))
        object.__setattr__(self, "outcomes", outcomes)

    def __len__(self) -> int:
        return len(self.outcomes)

    @property
    def passed(self) -> np.ndarray:
        """(N,) bool: the checks pass at the pixel."""
        return np.array([o == "held" for o in self.outcomes], dtype=bool)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Probes):
            return NotImplemented
        return np.array_equal(self.pixels, other.pixels) and self.outcomes == other.outcomes


@dataclass(frozen=True, eq=False)
class Attempt:
    """One pick attempt: the frame before it, the action, the outcome, and sim ground truth."""

    index: int
    frame: Frame
    action: PickAction
    vacuum: VacuumReading
    sim: SimGroundTruth | None = None
    #: Simulation only: the checks' verdicts at other pixels of the same frame.
    probes: Probes | None = None

    def __post_init__(self) -> None:
        if self.probes is not None and self.sim is None:
            raise ConfigError(f"attempt {self.index}: probes are simulation's and need its ground truth")
        if self.probes is not None and len(self.probes):
            w, h = self.frame.intrinsics.width, self.frame.intrinsics.height
            px = self.probes.pixels
            if px.min(initial=0) < 0 or (px[:, 0] >= w).any() or (px[:, 1] >= h).any():
                raise ConfigError(f"attempt {self.index}: a probe pixel lies outside the {w}x{h} image")
        if self.index < 0:
            raise ConfigError(f"attempt index must be >= 0, got {self.index}")
        u, v = self.action.pixel
        if not (0 <= u < self.frame.intrinsics.width and 0 <= v < self.frame.intrinsics.height):
            raise ConfigError(
                f"attempt {self.index}: pick pixel ({u}, {v}) lies outside the "
                f"{self.frame.intrinsics.width}x{self.frame.intrinsics.height} image"
            )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Attempt):
            return NotImplemented
        return (
            self.index == other.index
            and self.frame == other.frame
            and self.action == other.action
            and self.vacuum == other.vacuum
            and self.sim == other.sim
            and self.probes == other.probes
        )


@dataclass(frozen=True)
class SuctionCup:
    diameter_mm: float = 20.0
    vacuum_kpa: float = 60.0

    def __post_init__(self) -> None:
        if not (self.diameter_mm > 0 and self.vacuum_kpa > 0):
            raise ConfigError(f"cup diameter and vacuum must be positive, got {self}")


def utc_now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


@dataclass(frozen=True)
class EpisodeMeta:
    """The episode header: who recorded what, with which robot, cup, camera and objects."""

    source: Source
    robot: str
    camera: str
    object_set: str
    cup: SuctionCup = field(default_factory=SuctionCup)
    #: The bin's inner opening in the image: where region candidates are drawn.
    bin_roi: PixelBox | None = None
    seed: int | None = None
    lab: str = ""
    operator: str = ""
    created: str = field(default_factory=utc_now)
    toolkit_version: str = __version__
    format_name: str = FORMAT_NAME
    format_version: str = FORMAT_VERSION
    extra: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.source not in ("sim", "real"):
            raise ConfigError(f"source must be 'sim' or 'real', got {self.source!r}")
        for name in ("robot", "camera", "object_set"):
            if not getattr(self, name):
                raise ConfigError(f"episode metadata needs a non-empty {name}")
        object.__setattr__(self, "extra", {str(k): str(v) for k, v in self.extra.items()})

    _KEYS = (
        "format_name",
        "format_version",
        "toolkit_version",
        "created",
        "source",
        "robot",
        "camera",
        "object_set",
        "lab",
        "operator",
    )

    def to_record(self) -> dict[str, str]:
        """The MCAP metadata map (string to string); ``extra`` keys go under ``extra.``."""
        record = {key: str(getattr(self, key)) for key in self._KEYS}
        record["cup_diameter_mm"] = repr(float(self.cup.diameter_mm))
        record["cup_vacuum_kpa"] = repr(float(self.cup.vacuum_kpa))
        record["seed"] = "" if self.seed is None else str(self.seed)
        record["bin_roi"] = "" if self.bin_roi is None else str(self.bin_roi)
        record.update({f"extra.{k}": v for k, v in self.extra.items()})
        return record

    @classmethod
    def from_record(cls, record: Mapping[str, str]) -> EpisodeMeta:
        """Inverse of ``to_record``; unknown keys (from a newer minor version) are kept in extra."""
        known = set(cls._KEYS) | {"cup_diameter_mm", "cup_vacuum_kpa", "seed", "bin_roi"}
        extra = {k.removeprefix("extra."): v for k, v in record.items() if k not in known}
        seed = record.get("seed", "")
        return cls(
            **{key: record.get(key, "") for key in cls._KEYS},  # type: ignore[arg-type]
            cup=SuctionCup(
                float(record.get("cup_diameter_mm", "0")), float(record.get("cup_vacuum_kpa", "0"))
            ),
            seed=int(seed) if seed else None,
            bin_roi=PixelBox.parse(record["bin_roi"]) if record.get("bin_roi") else None,
            extra=extra,
        )
