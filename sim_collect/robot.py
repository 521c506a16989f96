"""The collector's robot side: a camera, an arm with a suction cup, a vacuum sensor, and the cell
that bundles them with what it knows about each episode.

The collection loop (``collector.run_episode``) needs nothing else, so any cell that implements
these protocols records episodes the toolkit reads: the pybullet bin (``collector.SimCell``), a
replay of recorded episodes (``replay.ReplayCell``), or a lab's own robot (``docs/real-robot.md``).
One attempt runs as:

    frame = cell.camera.capture()                    # RGB-D before the pick
    action = policy(frame, roi, rng)                 # None: the bin looks empty
    target = PickTarget.from_action(frame, action)   # 3-D point from depth and calibration
    report = cell.arm.pick(target)                   # down along -normal, seal, lift (None: not made)
    reading = cell.vacuum.read()                     # held after the lift: the label
    truth = cell.truth.observe(action, reading)      # simulators only
    ... the attempt is written ...
    cell.arm.place(reading.held)                     # put it away, clear the camera's view

Poses: ``Frame.extrinsics`` maps the camera optical frame into the world frame. A real cell
that takes its robot's base as the world frame gets ``PickTarget.world_point`` in robot
coordinates directly.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from suction_data.episode.records import (
    Frame,
    PickAction,
    SimGroundTruth,
    Source,
    SuctionCup,
    VacuumReading,
)
from suction_data.errors import ConfigError, SuctionError
from suction_data.geometry import PixelBox
from suction_data.surface import pick_point

#: Outcome of a real attempt the vacuum reported as not held (simulators name the failed check).
NOT_HELD = "not_held"
HELD = "held"
#: Header ``extra`` keys that the loop writes; a cell's own keys of these names are ignored.
LOOP_KEYS = ("episode_index", "planned_attempts", "policy", "collector")


class RobotError(SuctionError):
    """The robot side cannot go on as asked: a policy chose a pixel outside the image, a cell
    broke its contract, a replay was given nothing to play."""


Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class PickTarget:
    """Where the cup should go down: the policy's pixel, the 3-D point under it and the surface
    normal, in the camera optical frame and in the world frame. The cup approaches along
    ``-normal`` (the paper's cup, and the simulator's, only straight down)."""

    pixel: tuple[int, int]
    point: Vec3
    normal: Vec3
    world_point: Vec3
    world_normal: Vec3

    @classmethod
    def from_action(cls, frame: Frame, action: PickAction) -> PickTarget:
        """The loop trusts the policy's pixel, not its point: the depth is the median of the 3 x 3
        readings around the pixel (one missing or noisy reading does not lose the pick), and the
        policy's point is used only where none of them has a reading."""
        u, v = action.pixel
        point = pick_point(frame.depth.metres(), frame.intrinsics, u, v, half=1) or action.point
        m = frame.extrinsics.matrix
        world = m @ np.array([*point, 1.0])
        normal = m[:3, :3] @ np.asarray(action.normal)
        return cls(
            pixel=(u, v),
            point=(float(point[0]), float(point[1]), float(point[2])),
            normal=action.normal,
            world_point=(float(world[0]), float(world[1]), float(world[2])),
            world_normal=(float(normal[0]), float(normal[1]), float(normal[2])),
        )


@dataclass(frozen=True)
class PickReport:
    """What the arm did: ``point`` is where the cup went down, camera frame, metres (a robot that
    cannot measure the contact reports the target's point)."""

    point: Vec3


@dataclass(frozen=True)
class EpisodeInfo:
    """What the cell knows about an episode; the loop adds the collection's time, the episode's
    index and planned attempts, and the policy, and writes the header (``EpisodeMeta``)."""

    source: Source
    robot: str
    camera: str
    object_set: str
    cup: SuctionCup = field(default_factory=SuctionCup)
    #: The bin's inner opening in the image, where policies look and FRE regions are drawn.
    #: None: unknown; policies then see the whole image and the dataset gets no FRE frames.
    bin_roi: PixelBox | None = None
    lab: str = ""
    operator: str = ""
    #: The seed of a simulated arrangement; None for a real bin.
    seed: int | None = None
    extra: Mapping[str, str] = field(default_factory=dict)
    #: At most this many attempts in the episode (a replay: what was recorded); None: no limit.
    max_attempts: int | None = None

    def __post_init__(self) -> None:
        if self.source not in ("sim", "real"):
            raise ConfigError(f"episode source must be 'sim' or 'real', got {self.source!r}")
        for name in ("robot", "camera", "object_set"):
            if not getattr(self, name):
                raise ConfigError(f"episode info needs a non-empty {name}")
        if self.max_attempts is not None and self.max_attempts < 0:
            raise ConfigError(f"max_attempts must not be negative, got {self.max_attempts}")


@runtime_checkable
class Camera(Protocol):
    def capture(self) -> Frame:
        """The RGB-D frame now: colour, depth registered to it, intrinsics, the camera's pose in
        the world (hand-eye calibration) and the capture time."""
        ...


@runtime_checkable
class Arm(Protocol):
    def pick(self, target: PickTarget) -> PickReport | None:
        """Go down to ``target`` along ``-target.world_normal``, seal, and lift with the object.
        None: the pick was not made (out of reach; a replay that did not record it), so the
        attempt has no outcome and is not written."""
        ...

    def place(self, held: bool) -> None:
        """After the reading: put a held object away (out of the bin), or vent the cup, and leave
        the camera's view of the bin."""
        ...


@runtime_checkable
class VacuumSensor(Protocol):
    def read(self) -> VacuumReading:
        """Whether the object is still held after the lift, stamped with the reading's time."""
        ...


@runtime_checkable
class GroundTruth(Protocol):
    def observe(self, action: PickAction, reading: VacuumReading) -> SimGroundTruth:
        """What only a simulator knows about the pick just made (the object, why it held or not)."""
        ...


@runtime_checkable
class Cell(Protocol):
    """A robot cell: the parts, the episode's setup, and a clock."""

    # Read-only properties, so that a plain attribute, a property, or the cell itself will do.
    @property
    def camera(self) -> Camera: ...

    @property
    def arm(self) -> Arm: ...

    @property
    def vacuum(self) -> VacuumSensor: ...

    @property
    def truth(self) -> GroundTruth | None:
        """The simulator's ground truth; None for a real robot (its episodes carry no ``/sim``
        channel)."""
        ...

    @property
    def repeatable(self) -> bool:
        """Whether an episode can be made again, the same, from its index and generator: then
        resume collects a cut episode again; otherwise (a real bin) it keeps the cut episode as
        it is and goes on with the next."""
        ...

    def begin_episode(self, index: int, rng: np.random.Generator) -> EpisodeInfo | None:
        """Make the bin ready for episode ``index``: the simulator drops a new arrangement drawn
        from ``rng``; a real cell has the operator refill (or swap) the bin; a replay opens its
        ``index``-th recording. None: the cell has no more episodes."""
        ...

    def bin_empty(self) -> bool:
        """True when the cell knows the bin is empty (the simulator does; a cell without a bin
        sensor returns False and lets the policy say so by returning None)."""
        ...

    def now_ns(self) -> int:
        """The cell's clock in nanoseconds: Unix time for a real robot, the simulation clock, the
        recording's clock for a replay. The loop stamps the policy's decision with it."""
        ...


_MEMBERS = {
    "camera": ("capture",),
    "arm": ("pick", "place"),
    "vacuum": ("read",),
}


def check_cell(cell: object) -> None:
    """Fail early, naming what is missing, when ``cell`` does not implement ``Cell``."""
    missing = [m for m in ("camera", "arm", "vacuum", "truth", "repeatable", "begin_episode", "bin_empty",
                           "now_ns") if not hasattr(cell, m)]  # fmt: skip
    for part, methods in _MEMBERS.items():
        if hasattr(cell, part):
            missing += [f"{part}.{m}" for m in methods if not callable(getattr(getattr(cell, part), m, None))]
    if missing:
        raise ConfigError(f"{type(cell).__name__} is not a robot cell: it lacks {', '.join(missing)}")


def outcome_of(reading: VacuumReading, truth: SimGroundTruth | None) -> str:
    """An attempt's outcome: the simulator's check, or held / not held from the vacuum."""
    if truth is not None:
        return truth.outcome
    return HELD if reading.held else NOT_HELD


__all__ = [
    "HELD",
    "LOOP_KEYS",
    "NOT_HELD",
    "Arm",
    "Camera",
    "Cell",
    "EpisodeInfo",
    "GroundTruth",
    "PickReport",
    "PickTarget",
    "RobotError",
    "VacuumSensor",
    "check_cell",
    "outcome_of",
]
