"""A ROS 2 recording (rosbag2, MCAP storage) to episode files.

The bag is read twice. The first pass keeps only stamps, calibration, picks and vacuum readings,
so that every pick can be paired, checked and counted before anything is written: a wrong topic,
encoding or frame fails before the output folder is touched. The second pass decodes only the
images that a pick needs and writes each attempt as soon as its frame is complete, so memory
stays at a few frames however long the recording is.
"""

from __future__ import annotations

import bisect
import math
import os
import re
import struct
import zlib
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import zstandard
from mcap.exceptions import McapError
from mcap.reader import McapReader, NonSeekingReader, SeekingReader, make_reader
from mcap.records import Channel, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory

from suction_data.episode.records import (
    Attempt,
    CameraIntrinsics,
    DepthImage,
    EpisodeMeta,
    Frame,
    PickAction,
    VacuumReading,
)
from suction_data.episode.writer import EpisodeWriter
from suction_data.geometry import PixelBox
from suction_data.paths import is_within
from suction_data.rosbag import messages as ros
from suction_data.rosbag.config import RosbagConfig
from suction_data.rosbag.messages import RosbagImportError
from suction_data.surface import pick_point, surface_normal

Progress = Callable[[int, int], None]

#: What the mcap library and its decompressors raise on a file cut short or damaged.
_DAMAGE = (McapError, struct.error, EOFError, zstandard.ZstdError, zlib.error, RuntimeError)

_EXPECTED_TYPES = {
    "colour": (ros.IMAGE,),
    "depth": (ros.IMAGE,),
    "camera_info": (ros.CAMERA_INFO,),
    "pick": (ros.POINT_STAMPED,),
    "bin_roi": (ros.ROI,),
}


# -- the bag's files and topics ---------------------------------------------------------------


def bag_files(bag: str | os.PathLike[str]) -> list[Path]:
    """The MCAP files of a bag: the file itself, or a rosbag2 folder's ``*.mcap`` in split order."""
    path = Path(bag)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise RosbagImportError(f"{path}: no such bag file or folder")
    files = list(path.glob("*.mcap"))
    if not files:
        if any(path.glob("*.db3")):
            raise RosbagImportError(
                f"{path} is a rosbag2 in sqlite3 storage; record with `ros2 bag record -s mcap` "
                f"or convert it with `ros2 bag convert` to MCAP"
            )
        raise RosbagImportError(f"{path} holds no .mcap files")

    if outside := [f.name for f in files if not is_within(f, path)]:
        raise RosbagImportError(f"{path}: {outside[0]} is a symlink out of the bag folder")

    def split_number(p: Path) -> tuple[int, str]:
        # rosbag2 names the splits <name>_0.mcap, <name>_1.mcap, ...; _10 comes after _9.
        m = re.search(r"_(\d+)$", p.stem)
        return (int(m.group(1)) if m else -1, p.name)

    return sorted(files, key=split_number)


def _schema_names_from_records(f: Any) -> dict[str, str]:
    """Topics and types of a file without a summary (a recording that was cut), by scanning it."""
    schemas: dict[int, str] = {}
    topics: dict[str, str] = {}
    try:
        for record in StreamReader(f, skip_magic=False).records:
            if isinstance(record, Schema):
                schemas[record.id] = record.name
            elif isinstance(record, Channel):
                topics[record.topic] = schemas.get(record.schema_id, "")
    except _DAMAGE:
        pass
    return topics


def _reader(f: Any) -> McapReader:
    """An indexed reader, or for a file whose end is missing (a recorder killed before it wrote
    the summary) one that reads straight through as far as the bytes go."""
    try:
        reader = make_reader(f)
        reader.get_summary()
        return reader
    except _DAMAGE:
        f.seek(0)
        return NonSeekingReader(f)


def bag_topics(files: Sequence[Path]) -> dict[str, str]:
    """Topic to message type (as the bag names it) over all files of a bag."""
    topics: dict[str, str] = {}
    for path in files:
        with open(path, "rb") as f:
            if f.read(8) != b"\x89MCAP0\r\n":
                raise RosbagImportError(
                    f"{path}: not an MCAP file (record the bag with `ros2 bag record -s mcap`)"
                )
            f.seek(0)
            reader = _reader(f)
            summary = reader.get_summary() if isinstance(reader, SeekingReader) else None
            if summary is None:
                f.seek(0)
                topics.update(_schema_names_from_records(f))
                continue
            for channel in summary.channels.values():
                schema = summary.schemas.get(channel.schema_id)
                topics[channel.topic] = schema.name if schema else ""
    return topics


def check_topics(config: RosbagConfig, topics: dict[str, str], bag: Path) -> None:
    """Every configured topic is in the bag and of a type the import reads."""
    listing = "; the bag has: " + (", ".join(f"{t} ({n})" for t, n in sorted(topics.items())) or "no topics")
    for role, topic in config.topics.required().items():
        if topic not in topics:
            raise RosbagImportError(f"{bag}: topic {topic} ([topics] {role}) is not in the bag{listing}")
        found = ros.type_name(topics[topic])
        if role == "vacuum":
            expected: tuple[str, ...] = (ros.BOOL,) if config.vacuum.kind == "bool" else ros.PRESSURE
        else:
            expected = _EXPECTED_TYPES[role]
        if found not in expected:
            hint = ""
            if found == "sensor_msgs/CompressedImage":
                hint = "; record the raw image topic (compressed images are not imported)"
            elif role == "vacuum" and found in ros.PRESSURE:
                hint = '; for a pressure reading set [vacuum] kind = "pressure" and threshold_kpa'
            raise RosbagImportError(
                f"{bag}: topic {topic} ([topics] {role}) is {topics[topic] or 'untyped'}, "
                f"expected {' or '.join(expected)}{hint}"
            )


# -- reading messages -------------------------------------------------------------------------


@dataclass(frozen=True)
class _Ref:
    """Where a message sits in the bag, so that the second pass finds it again."""

    file: int
    topic: str
    ordinal: int


def _messages(
    files: Sequence[Path],
    topics: Sequence[str],
    problems: list[str],
    keep: Callable[[_Ref], bool] | None = None,
) -> Iterator[tuple[_Ref, int, Any]]:
    """(reference, log time, decoded message) in file order; a cut file ends early with a note.
    With ``keep``, only the messages it accepts are decoded and yielded.

    Messages are decoded here rather than by the reader so that a message that does not decode
    is an error naming its topic, and only the end of a damaged file is taken as the end.
    """
    factory = DecoderFactory()
    for fi, path in enumerate(files):
        ordinals: Counter[str] = Counter()
        decoders: dict[int, Callable[[bytes], Any]] = {}
        with open(path, "rb") as f:
            # Straight through the file, chunk by chunk: the indexed reader decompresses every
            # matching chunk before it yields the first message (all of a bag's images at once),
            # and a damaged chunk anywhere would then lose the messages before it too.
            it = NonSeekingReader(f).iter_messages(topics=list(topics), log_time_order=False)
            while True:
                try:
                    schema, channel, message = next(it)
                except StopIteration:
                    break
                except _DAMAGE as exc:
                    note = f"{path.name}: read up to a damaged or cut end ({exc})"
                    if note not in problems:
                        problems.append(note)
                    break
                topic = channel.topic
                ref = _Ref(fi, topic, ordinals[topic])
                ordinals[topic] += 1
                if keep is not None and not keep(ref):
                    continue
                try:
                    decode = decoders.get(channel.id)
                    if decode is None:
                        decode = factory.decoder_for(channel.message_encoding, schema)
                        if decode is None:
                            raise RosbagImportError(
                                f"{topic}: messages are {channel.message_encoding!r} with a "
                                f"{schema.encoding if schema else 'missing'!r} schema; only ROS 2 CDR "
                                f"messages with ros2msg schemas (what rosbag2 records) are read"
                            )
                        decoders[channel.id] = decode
                    decoded = decode(message.data)
                except RosbagImportError:
                    raise
                except Exception as exc:  # the CDR decoder raises many kinds on bad bytes or schemas
                    raise RosbagImportError(
                        f"{path.name}: cannot decode a message on {topic}: {exc}"
                    ) from None
                yield ref, message.log_time, decoded


# -- the first pass: what the bag holds, without images ----------------------------------------


@dataclass(frozen=True)
class _Image:
    stamp_ns: int
    ref: _Ref
    width: int
    height: int


@dataclass(frozen=True)
class _Info:
    stamp_ns: int
    intrinsics: CameraIntrinsics
    frame_id: str


@dataclass(frozen=True)
class _Pick:
    index: int
    stamp_ns: int
    xyz: tuple[float, float, float]
    frame_id: str


@dataclass
class _Scan:
    colour: list[_Image] = field(default_factory=list)
    depth: list[_Image] = field(default_factory=list)
    infos: list[_Info] = field(default_factory=list)
    picks: list[_Pick] = field(default_factory=list)
    vacuum: list[tuple[int, float]] = field(default_factory=list)
    rois: list[tuple[int, PixelBox]] = field(default_factory=list)


def _stamp(msg: Any, log_time: int, topic: str, clock: str) -> int:
    stamp = ros.header_stamp_ns(msg)
    if clock == "log" or stamp is None:
        return int(log_time)
    if stamp == 0:
        raise RosbagImportError(
            f'{topic}: header.stamp is zero (the publisher does not set it); set [sync] clock = "log" '
            f"to pair by the time the recorder received each message"
        )
    return stamp


def _scan(files: Sequence[Path], config: RosbagConfig, problems: list[str]) -> _Scan:
    roles = {topic: role for role, topic in config.topics.required().items()}
    scan = _Scan()
    clock = config.sync.clock
    for ref, log_time, msg in _messages(files, list(roles), problems):
        role = roles[ref.topic]
        t = _stamp(msg, log_time, ref.topic, clock)
        if role in ("colour", "depth"):
            if role == "colour":
                ros.check_colour_encoding(msg.encoding, ref.topic)
            else:
                ros.check_depth_encoding(msg.encoding, ref.topic)
            getattr(scan, role).append(_Image(t, ref, int(msg.width), int(msg.height)))
        elif role == "camera_info":
            scan.infos.append(_Info(t, ros.intrinsics(msg, ref.topic), str(msg.header.frame_id)))
        elif role == "pick":
            p = msg.point
            xyz = (float(p.x), float(p.y), float(p.z))
            if not all(math.isfinite(x) for x in xyz):
                raise RosbagImportError(f"{ref.topic}: pick {len(scan.picks)} is not a finite point: {xyz}")
            scan.picks.append(_Pick(len(scan.picks), t, xyz, str(msg.header.frame_id)))
        elif role == "vacuum":
            scan.vacuum.append((t, ros.vacuum_value(msg)))
        elif role == "bin_roi":
            try:
                box = PixelBox(
                    int(msg.x_offset),
                    int(msg.y_offset),
                    int(msg.x_offset + msg.width),
                    int(msg.y_offset + msg.height),
                )
            except ValueError as exc:
                raise RosbagImportError(f"{ref.topic}: {exc}") from None
            scan.rois.append((t, box))
    # Split files and late-logged messages are not in stamp order; pairing needs it. The sorts
    # are stable, so equal stamps keep the order they were recorded in.
    for items in (scan.colour, scan.depth, scan.infos, scan.picks):
        items.sort(key=lambda item: item.stamp_ns)
    scan.vacuum.sort(key=lambda item: item[0])
    scan.rois.sort(key=lambda item: item[0])
    # Picks are numbered in stamp order: the order the robot made them.
    scan.picks = [_Pick(i, p.stamp_ns, p.xyz, p.frame_id) for i, p in enumerate(scan.picks)]
    return scan


# -- pairing picks with frames and readings ----------------------------------------------------


@dataclass(frozen=True)
class SkippedPick:
    """A pick that did not become an attempt: its number in the bag (stamp order), and why."""

    pick: int
    stamp_ns: int
    reason: str
    detail: str = ""

    def __str__(self) -> str:
        return f"pick {self.pick}: {self.reason}" + (f" ({self.detail})" if self.detail else "")


@dataclass(frozen=True)
class _Planned:
    pick: _Pick
    episode: int
    colour: _Image
    depth: _Image
    info: _Info
    pixel: tuple[int, int]
    point: tuple[float, float, float] | None
    held: bool
    pressure_kpa: float | None
    vacuum_ns: int
    roi: PixelBox | None


def _newest(stamps: list[int], t: int) -> int | None:
    i = bisect.bisect_right(stamps, t) - 1
    return i if i >= 0 else None


def _nearest(x: float) -> int:
    """The pixel whose centre is nearest (ROS puts pixel centres on integer coordinates)."""
    return math.floor(x + 0.5)


def _seconds(ns: int) -> str:
    return f"{ns / 1e9:.3f} s"


class _Planner:
    """Pairs each pick with its frame, calibration and vacuum reading (pure: no images read)."""

    def __init__(self, scan: _Scan, config: RosbagConfig) -> None:
        self.scan, self.config = scan, config
        self.colour_t = [x.stamp_ns for x in scan.colour]
        self.depth_t = [x.stamp_ns for x in scan.depth]
        self.info_t = [x.stamp_ns for x in scan.infos]
        self.vacuum_t = [t for t, _ in scan.vacuum]
        self.roi_t = [t for t, _ in scan.rois]
        self.pick_t = [p.stamp_ns for p in scan.picks]
        self.extrinsics = config.episode.extrinsics.pose()

    def plan(self) -> tuple[list[_Planned], list[SkippedPick]]:
        planned: list[_Planned] = []
        skipped: list[SkippedPick] = []
        episode, prev, prev_roi = 0, None, None
        for pick in self.scan.picks:
            roi = self._roi(pick.stamp_ns)
            gap = self.config.split.gap_s
            if prev is not None and (
                (gap is not None and pick.stamp_ns - prev.stamp_ns > gap * 1e9) or roi != prev_roi
            ):
                episode += 1
            result = self._pair(pick, prev, episode, roi)
            if isinstance(result, SkippedPick):
                skipped.append(result)
            else:
                planned.append(result)
            prev, prev_roi = pick, roi
        return planned, skipped

    def _roi(self, t: int) -> PixelBox | None:
        if self.config.topics.bin_roi is None:
            return self.config.episode.roi()
        if not self.scan.rois:
            return None
        # A region published after the first pick (a late latched topic) still names the bin.
        i = _newest(self.roi_t, t)
        return self.scan.rois[0 if i is None else i][1]

    def _frame(self, kind: str, pick: _Pick) -> _Image | SkippedPick:
        images = getattr(self.scan, kind)
        i = _newest(self.colour_t if kind == "colour" else self.depth_t, pick.stamp_ns)
        max_age = self.config.sync.max_frame_age_s
        if i is None:
            return SkippedPick(pick.index, pick.stamp_ns, f"no {kind} frame before the pick")
        image = images[i]
        age = pick.stamp_ns - image.stamp_ns
        if age > max_age * 1e9:
            return SkippedPick(
                pick.index,
                pick.stamp_ns,
                f"no {kind} frame within max_frame_age_s = {max_age:g} s before the pick",
                f"the newest is {_seconds(age)} old",
            )
        return image

    def _pair(
        self, pick: _Pick, prev: _Pick | None, episode: int, roi: PixelBox | None
    ) -> _Planned | SkippedPick:
        sync = self.config.sync
        colour = self._frame("colour", pick)
        if isinstance(colour, SkippedPick):
            return colour
        depth = self._frame("depth", pick)
        if isinstance(depth, SkippedPick):
            return depth
        skew = abs(colour.stamp_ns - depth.stamp_ns)
        if skew > sync.max_colour_depth_skew_s * 1e9:
            return SkippedPick(
                pick.index,
                pick.stamp_ns,
                f"colour and depth stamps further apart than max_colour_depth_skew_s = {sync.max_colour_depth_skew_s:g} s",
                f"{skew / 1e6:.1f} ms apart",
            )
        if (
            sync.require_new_frame
            and prev is not None
            and min(colour.stamp_ns, depth.stamp_ns) <= prev.stamp_ns
        ):
            return SkippedPick(
                pick.index,
                pick.stamp_ns,
                "no new frame since the previous pick",
                f"the newest frame is {_seconds(pick.stamp_ns - min(colour.stamp_ns, depth.stamp_ns))} old "
                f"and the previous pick {_seconds(pick.stamp_ns - prev.stamp_ns)} ago",
            )
        i = _newest(self.info_t, pick.stamp_ns)
        if i is None:
            return SkippedPick(pick.index, pick.stamp_ns, "no camera_info before the pick")
        info = self.scan.infos[i]
        self._check_sizes(colour, depth, info, roi)
        located = self._locate(pick, info)
        if isinstance(located, SkippedPick):
            return located
        pixel, point = located
        reading = self._vacuum(pick)
        if isinstance(reading, SkippedPick):
            return reading
        held, pressure, t_vacuum = reading
        return _Planned(pick, episode, colour, depth, info, pixel, point, held, pressure, t_vacuum, roi)

    def _check_sizes(self, colour: _Image, depth: _Image, info: _Info, roi: PixelBox | None) -> None:
        # A size mismatch is a wrong topic or an unregistered depth stream: every pick would
        # fail the same way, so it is an error rather than a skip.
        t = self.config.topics
        k = info.intrinsics
        if (colour.width, colour.height) != (k.width, k.height):
            raise RosbagImportError(
                f"{t.camera_info} describes a {k.width}x{k.height} image but {t.colour} is "
                f"{colour.width}x{colour.height}; use the colour camera's camera_info"
            )
        if (depth.width, depth.height) != (colour.width, colour.height):
            raise RosbagImportError(
                f"{t.depth} is {depth.width}x{depth.height} but {t.colour} is {colour.width}x{colour.height}: "
                f"depth must be registered to the colour image (e.g. RealSense aligned_depth_to_color)"
            )
        if roi is not None and not roi.inside(k.width, k.height):
            raise RosbagImportError(f"bin region {roi} does not lie inside the {k.width}x{k.height} image")

    def _locate(
        self, pick: _Pick, info: _Info
    ) -> tuple[tuple[int, int], tuple[float, float, float] | None] | SkippedPick:
        k = info.intrinsics
        if self.config.pick.kind == "pixel":
            u, v = _nearest(pick.xyz[0]), _nearest(pick.xyz[1])
            point = None
        else:
            point = self._camera_point(pick, info)
            x, y, z = point
            if z <= 0:
                return SkippedPick(
                    pick.index, pick.stamp_ns, "pick point is not in front of the camera", f"z = {z:g} m"
                )
            u, v = _nearest(k.fx * x / z + k.cx), _nearest(k.fy * y / z + k.cy)
        if not (0 <= u < k.width and 0 <= v < k.height):
            return SkippedPick(
                pick.index,
                pick.stamp_ns,
                "pick pixel outside the image",
                f"({u}, {v}) in a {k.width}x{k.height} image",
            )
        return (u, v), point

    def _camera_point(self, pick: _Pick, info: _Info) -> tuple[float, float, float]:
        pose = self.extrinsics
        if pick.frame_id in ("", info.frame_id):
            return pick.xyz
        if pick.frame_id == pose.parent_frame:
            m = pose.matrix
            p = m[:3, :3].T @ (np.asarray(pick.xyz) - m[:3, 3])
            return (float(p[0]), float(p[1]), float(p[2]))
        raise RosbagImportError(
            f"{self.config.topics.pick}: pick {pick.index} is in frame {pick.frame_id!r}, which is neither the "
            f"camera frame {info.frame_id!r} nor the extrinsics' parent frame {pose.parent_frame!r}; publish "
            f"picks in the camera frame or set [episode.extrinsics] to the camera's pose in {pick.frame_id!r}"
        )

    def _vacuum(self, pick: _Pick) -> tuple[bool, float | None, int] | SkippedPick:
        rule = self.config.vacuum
        end = pick.stamp_ns + round(rule.window_s * 1e9)
        # The next pick's readings belong to it, not to this one.
        after = bisect.bisect_right(self.pick_t, pick.stamp_ns)
        if after < len(self.pick_t):
            end = min(end, self.pick_t[after] - 1)
        i = _newest(self.vacuum_t, end)
        in_window = i is not None and self.vacuum_t[i] > pick.stamp_ns
        if i is None or not (in_window or rule.latched):
            return SkippedPick(
                pick.index,
                pick.stamp_ns,
                "no vacuum reading in the window after the pick",
                f"window {round((end - pick.stamp_ns) / 1e9, 3):g} s"
                + (
                    "" if rule.latched else "; [vacuum] latched = true if the sensor publishes only on change"
                ),
            )
        t, value = self.scan.vacuum[i]
        pressure = value * rule.kpa_per_unit if rule.kind == "pressure" else None
        return rule.held(value), pressure, t


# -- the report --------------------------------------------------------------------------------


@dataclass
class ImportReport:
    """What an import did (or, for a dry run, would do): the episodes, and every pick that was not
    imported, with why."""

    bag: Path
    episodes: list[Path]
    attempts_per_episode: list[int]
    picks: int
    imported: int
    held: int
    skipped: list[SkippedPick]
    #: Notes on the bag itself (a split file cut short), for the user to see.
    problems: list[str] = field(default_factory=list)
    dry_run: bool = False

    def reasons(self) -> dict[str, int]:
        """Skipped picks by reason, most frequent first."""
        return dict(Counter(s.reason for s in self.skipped).most_common())

    def summary(self) -> str:
        verb = "would import" if self.dry_run else "imported"
        line = (
            f"{self.bag}: {verb} {self.imported} of {self.picks} picks ({self.held} held) "
            f"into {len(self.episodes)} episode(s); skipped {len(self.skipped)}"
        )
        if self.skipped:
            line += ": " + "; ".join(f"{n} {reason}" for reason, n in self.reasons().items())
        return line


# -- the second pass: frames to attempts -------------------------------------------------------


def _created(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, UTC).isoformat(timespec="seconds")


def _bag_name(bag: Path) -> str:
    bag = Path(os.path.abspath(bag))  # "." or "..": the folder's own name (a symlink keeps its own)
    return bag.stem if bag.is_file() else bag.name


def _none_paired(bag: Path, skipped: Sequence[SkippedPick]) -> RosbagImportError:
    """No pick became an attempt: an import of nothing that exits as if it had worked would
    break a scripted pipeline quietly. Names the most common reason."""
    reasons = Counter(s.reason for s in skipped)
    reason, n = reasons.most_common(1)[0]
    example = next(s for s in skipped if s.reason == reason)
    return RosbagImportError(
        f"{bag}: none of its {len(skipped)} picks could be paired; {n} for this reason: {example}"
        + (f" (other reasons: {', '.join(r for r in reasons if r != reason)})" if len(reasons) > 1 else "")
    )


def import_rosbag(
    bag: str | os.PathLike[str],
    config: RosbagConfig,
    out: str | os.PathLike[str],
    *,
    strict: bool = False,
    overwrite: bool = False,
    dry_run: bool = False,
    progress: Progress | None = None,
) -> ImportReport:
    """Turn a rosbag2 (an ``.mcap`` file or a rosbag2 folder) into episodes ``<bag>-NNN.mcap`` in ``out``.

    Each pick becomes an attempt paired with the newest colour, depth and camera_info messages at
    or before it and labelled by the vacuum reading after it (``docs/rosbag.md`` has the rules).
    A pick that cannot be paired is skipped and listed in the report; with ``strict`` it is an
    error, and nothing is written. ``dry_run`` pairs and reports without writing.
    """
    bag, out = Path(bag), Path(out)
    files = bag_files(bag)
    check_topics(config, bag_topics(files), bag)
    problems: list[str] = []
    scan = _scan(files, config, problems)
    if not scan.picks:
        raise RosbagImportError(
            f"{bag}: no messages on the pick topic {config.topics.pick}; nothing to import"
        )
    planned, skipped = _Planner(scan, config).plan()
    if not planned:
        raise _none_paired(bag, skipped)
    if strict and skipped:
        more = f" (and {len(skipped) - 1} more)" if len(skipped) > 1 else ""
        raise RosbagImportError(
            f"{bag}: {skipped[0]}{more}; without --strict such picks are skipped and reported"
        )

    number = {e: n for n, e in enumerate(sorted({p.episode for p in planned}))}
    name = _bag_name(bag)
    paths = [out / f"{name}-{n:03d}.mcap" for n in range(len(number))]
    if dry_run:
        counts = Counter(number[p.episode] for p in planned)
        return ImportReport(
            bag, paths, [counts[n] for n in range(len(paths))], len(scan.picks), len(planned),
            sum(p.held for p in planned), skipped, problems, dry_run=True,
        )  # fmt: skip
    if not overwrite:
        existing = [p for p in paths if p.exists()]
        if existing:
            raise RosbagImportError(
                f"{existing[0]} exists; pass --overwrite to replace it or choose another --out"
            )
    out.mkdir(parents=True, exist_ok=True)

    # Episodes are written under a temporary name and renamed only once the whole bag has been
    # read: a failure (a --strict check that needs the decoded depth, a bag cut short) then
    # leaves the folder as it was, and --overwrite never replaces good episodes with part of one.
    partial = [p.with_name(p.name + ".partial") for p in paths]
    writer = _Writer(bag, config, planned, number, partial, strict, progress)
    try:
        writer.run(files, problems)
    except BaseException:
        for p in partial:
            p.unlink(missing_ok=True)
        raise
    if not sum(writer.attempts):
        for p in partial:
            p.unlink(missing_ok=True)
        raise _none_paired(bag, skipped + writer.skipped)
    for tmp, path in zip(partial, paths, strict=True):
        if tmp.exists():
            os.replace(tmp, path)
        else:
            # Every pick of it was skipped: an earlier import's file of that name is not this one's.
            path.unlink(missing_ok=True)
    if not writer.held:
        problems.append(
            f"none of the {sum(writer.attempts)} imported picks is held: check [vacuum] (window_s must reach "
            "past the lift into the hold and end before the release; held_if for the sensor's sense)"
        )
    return ImportReport(
        bag=bag,
        episodes=[p for p, n in zip(paths, writer.attempts, strict=True) if n],
        attempts_per_episode=[n for n in writer.attempts if n],
        picks=len(scan.picks),
        imported=sum(writer.attempts),
        held=writer.held,
        skipped=sorted(skipped + writer.skipped, key=lambda s: s.pick),
        problems=problems,
    )


class _Writer:
    """The second pass: decodes the images that planned attempts need and writes them in order."""

    def __init__(
        self,
        bag: Path,
        config: RosbagConfig,
        planned: list[_Planned],
        number: dict[int, int],
        paths: list[Path],
        strict: bool,
        progress: Progress | None,
    ) -> None:
        self.bag, self.config, self.planned, self.number, self.paths = bag, config, planned, number, paths
        self.strict, self.progress = strict, progress
        self.needs: dict[_Ref, int] = Counter()
        for p in planned:
            self.needs[p.colour.ref] += 1
            self.needs[p.depth.ref] += 1
        self.frames: dict[_Ref, Any] = {}
        self.next = 0
        self.attempts = [0] * len(paths)
        self.held = 0
        self.skipped: list[SkippedPick] = []
        self._open: tuple[int, EpisodeWriter] | None = None

    def run(self, files: Sequence[Path], problems: list[str]) -> None:
        t = self.config.topics
        try:
            for ref, _, msg in _messages(files, [t.colour, t.depth], problems, keep=self.needs.__contains__):
                if ref.topic == t.colour:
                    self.frames[ref] = ros.colour_image(msg, ref.topic)
                else:
                    self.frames[ref] = ros.depth_image(msg, ref.topic, self.config.depth)
                self._drain()
            if self.next < len(self.planned):
                # Only a bag that changed between the passes gets here.
                raise RosbagImportError(
                    f"{self.bag}: images of {len(self.planned) - self.next} picks vanished while reading"
                )
        finally:
            self._close()

    def _drain(self) -> None:
        while self.next < len(self.planned):
            p = self.planned[self.next]
            if p.colour.ref not in self.frames or p.depth.ref not in self.frames:
                return
            rgb, depth = self.frames[p.colour.ref], self.frames[p.depth.ref]
            for ref in (p.colour.ref, p.depth.ref):
                self.needs[ref] -= 1
                if not self.needs[ref]:
                    del self.frames[ref]
            self.next += 1
            self._write(p, rgb, depth)
            if self.progress:
                self.progress(self.next, len(self.planned))

    def _writer_for(self, p: _Planned) -> EpisodeWriter:
        n = self.number[p.episode]
        if self._open is not None and self._open[0] == n:
            return self._open[1]
        self._close()
        cfg = self.config.episode
        first = next(q for q in self.planned if q.episode == p.episode)
        last = [q for q in self.planned if q.episode == p.episode][-1]
        meta = EpisodeMeta(
            source="real",
            robot=cfg.robot,
            camera=cfg.camera,
            object_set=cfg.object_set,
            cup=cfg.cup(),
            bin_roi=p.roi,
            lab=cfg.lab,
            operator=cfg.operator,
            created=_created(first.colour.stamp_ns),
            extra={
                **cfg.extra,
                "rosbag": _bag_name(self.bag),
                "rosbag_picks": f"{first.pick.index}-{last.pick.index}",
            },
        )
        writer = EpisodeWriter(self.paths[n], meta, overwrite=True)
        writer.open()
        self._open = (n, writer)
        return writer

    def _close(self) -> None:
        if self._open is not None:
            self._open[1].close()
            self._open = None

    def _write(self, p: _Planned, rgb: np.ndarray, depth: DepthImage) -> None:
        k = p.info.intrinsics
        u, v = p.pixel
        metres = depth.metres()
        point = p.point if p.point is not None else pick_point(metres, k, u, v)
        if point is None:
            skip = SkippedPick(
                p.pick.index, p.pick.stamp_ns, "no depth reading around the pick pixel", f"({u}, {v})"
            )
            if self.strict:
                raise RosbagImportError(f"{self.bag}: {skip}")
            self.skipped.append(skip)
            return
        writer = self._writer_for(p)
        n = self.number[p.episode]
        writer.write(
            Attempt(
                index=writer.next_index,
                frame=Frame(rgb, depth, k, self.config.episode.extrinsics.pose(), p.colour.stamp_ns),
                action=PickAction(
                    pixel=(u, v),
                    point=point,
                    normal=surface_normal(metres, k, u, v),
                    policy=self.config.pick.policy,
                    stamp_ns=p.pick.stamp_ns,
                ),
                vacuum=VacuumReading(p.held, pressure_kpa=p.pressure_kpa, stamp_ns=p.vacuum_ns),
            )
        )
        self.attempts[n] += 1
        self.held += int(p.held)
