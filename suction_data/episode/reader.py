"""Reading episodes: typed attempts from an MCAP file, complete or cut short."""

from __future__ import annotations

import os
import struct
import warnings
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

import zstandard
from google.protobuf.message import DecodeError
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, DataEnd, Header, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader

from suction_data.episode import codec
from suction_data.episode import format as fmt
from suction_data.episode.records import Attempt, EpisodeMeta, Frame
from suction_data.errors import (
    CorruptEpisodeError,
    EpisodeError,
    MissingChannelError,
    NotAnEpisodeError,
    SuctionError,
    TruncatedEpisodeWarning,
)

# An attempt is one chunk of a few MB; anything far larger is a damaged length field.
_RECORD_LIMIT = 1 << 30

_EXPECTED_SCHEMAS = {
    fmt.TOPIC_COLOR: fmt.SCHEMA_RAW_IMAGE,
    fmt.TOPIC_DEPTH: fmt.SCHEMA_RAW_IMAGE,
    fmt.TOPIC_CALIBRATION: fmt.SCHEMA_CALIBRATION,
    fmt.TOPIC_TF: fmt.SCHEMA_TRANSFORM,
    fmt.TOPIC_ACTION: fmt.SCHEMA_ACTION,
    fmt.TOPIC_VACUUM: fmt.SCHEMA_VACUUM,
    fmt.TOPIC_SIM_TRUTH: fmt.SCHEMA_SIM_TRUTH,
    fmt.TOPIC_PROBES: fmt.SCHEMA_PROBES,
}

# What a damaged or cut file can raise from inside the mcap library, the decompressors (lz4
# raises RuntimeError) and protobuf.
_DAMAGE = (
    McapError,
    CRCValidationError,
    DecodeError,
    zstandard.ZstdError,
    struct.error,
    ValueError,
    EOFError,
    zlib.error,
    UnicodeDecodeError,
    IndexError,
    KeyError,
    RuntimeError,
)


class _BoundedFile:
    """A file whose reads never ask for more than what is left, so that a damaged length field
    cannot make the reader allocate gigabytes."""

    def __init__(self, file: BinaryIO, size: int) -> None:
        self._file, self._left = file, size

    def read(self, n: int = -1) -> bytes:
        n = self._left if n < 0 else min(n, self._left)
        data = self._file.read(n)
        self._left -= len(data)
        return data

    @property
    def at_end(self) -> bool:
        """Everything was read: a record that failed to parse now was cut, not damaged (the
        mcap library reports a short read as EndOfFile or as a struct error, by where it falls)."""
        return self._left == 0


@dataclass
class ReadReport:
    """How a read ended: complete, or cut short / damaged after ``attempts`` attempts."""

    attempts: int = 0
    complete: bool = False
    problem: str | None = None


class EpisodeReader:
    """Iterate the attempts of one episode file.

    ``meta`` is read on construction. Iteration yields ``Attempt`` records in order. A file cut
    short (a collector killed mid-attempt) or damaged after some complete attempts yields those
    attempts, then warns with ``TruncatedEpisodeWarning`` (or, with ``strict=True``, raises
    ``CorruptEpisodeError``); ``report`` says which. Every other problem raises a
    ``SuctionError`` that names the file.
    """

    def __init__(self, path: str | os.PathLike[str], *, strict: bool = False) -> None:
        self.path = Path(path)
        self.strict = strict
        self.report = ReadReport()
        try:
            size = self.path.stat().st_size
            self._file: BinaryIO = open(self.path, "rb")  # noqa: SIM115 (closed by close())
        except OSError as exc:
            raise EpisodeError(f"cannot open episode {self.path}: {exc.strerror}") from None
        self._bounded = _BoundedFile(self._file, size)
        self._records = StreamReader(
            self._bounded,  # type: ignore[arg-type]
            validate_crcs=True,
            record_size_limit=_RECORD_LIMIT,
        ).records
        self._schemas: dict[int, str] = {}
        self._topics: dict[int, str] = {}
        #: Messages read so far per topic, including foreign topics the toolkit does not use.
        self.channel_counts: dict[str, int] = {}
        try:
            self.meta = self._read_meta()
        except BaseException:
            self.close()
            raise
        self.required_topics = fmt.REQUIRED_TOPICS + (
            (fmt.TOPIC_SIM_TRUTH,) if self.meta.source == "sim" else ()
        )

    def __enter__(self) -> EpisodeReader:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        self._file.close()

    def _error(self, cls: type[SuctionError], text: str) -> SuctionError:
        return cls(f"{self.path}: {text}")

    def _read_meta(self) -> EpisodeMeta:
        try:
            header = next(self._records)
        except _DAMAGE:
            raise self._error(NotAnEpisodeError, "not an MCAP file") from None
        except StopIteration:
            raise self._error(NotAnEpisodeError, "empty file") from None
        if not isinstance(header, Header):
            raise self._error(NotAnEpisodeError, "MCAP file does not start with a header")
        while True:
            try:
                record = next(self._records)
            except StopIteration:
                raise self._error(NotAnEpisodeError, "MCAP file has no episode metadata") from None
            except EndOfFile:
                raise self._error(CorruptEpisodeError, "cut short before the episode metadata") from None
            except _DAMAGE as exc:
                if self._bounded.at_end:
                    raise self._error(CorruptEpisodeError, "cut short before the episode metadata") from None
                raise self._error(
                    CorruptEpisodeError, f"damaged before the episode metadata ({exc})"
                ) from None
            if isinstance(record, Metadata) and record.name == fmt.METADATA_NAME:
                break
            if isinstance(record, Message):
                raise self._error(
                    NotAnEpisodeError,
                    f"MCAP file has no {fmt.METADATA_NAME!r} metadata before its first message",
                )
            self._track(record)
        data = record.metadata
        if data.get("format_name") != fmt.FORMAT_NAME:
            raise self._error(
                NotAnEpisodeError,
                f"metadata names format {data.get('format_name')!r}, not {fmt.FORMAT_NAME!r}",
            )
        version = fmt.parse_version(data.get("format_version", ""))
        fmt.check_readable(version, path=str(self.path))
        try:
            return EpisodeMeta.from_record(data)
        except (SuctionError, ValueError) as exc:
            raise self._error(CorruptEpisodeError, f"bad episode metadata: {exc}") from None

    def _track(self, record: object) -> None:
        if isinstance(record, Schema):
            self._schemas[record.id] = record.name
        elif isinstance(record, Channel):
            expected = _EXPECTED_SCHEMAS.get(record.topic)
            got = self._schemas.get(record.schema_id)
            if expected is not None and got != expected:
                raise self._error(
                    NotAnEpisodeError, f"channel {record.topic} has schema {got!r}, not {expected!r}"
                )
            self._topics[record.id] = record.topic

    def __iter__(self) -> Iterator[Attempt]:
        group: dict[str, Message] = {}
        index = -1
        while True:
            try:
                record = next(self._records)
            except (StopIteration, *_DAMAGE) as exc:
                # Chunks are whole attempts, so a group holding every topic is intact.
                if self._is_complete(group):
                    yield self._attempt(index, group)
                    group = {}
                if isinstance(exc, StopIteration):
                    why = "the file ends before its data-end record"
                elif isinstance(exc, EndOfFile) or self._bounded.at_end:
                    why = "the file is cut short in the middle of a record"
                else:
                    why = f"{type(exc).__name__}: {exc}".rstrip(": ")
                self._stop(group, why)
                return
            if isinstance(record, DataEnd):
                if group and fmt.TOPIC_VACUUM not in group:
                    # The vacuum reading is an attempt's last message: without it the attempt was
                    # cut off in writing, then the file finished (an older writer, or another
                    # tool), and the complete attempts count, as in a cut file. A reading with
                    # another channel missing is a broken writer, named below.
                    self._stop(group, "its last attempt was cut off while being written")
                    return
                if group:
                    yield self._attempt(index, group)
                self.report.complete = True
                return
            if not isinstance(record, Message):
                self._track(record)
                continue
            topic = self._topics.get(record.channel_id)
            if topic is None:
                raise self._error(CorruptEpisodeError, f"message on unknown channel {record.channel_id}")
            if record.sequence != index:
                if group:
                    yield self._attempt(index, group)
                if record.sequence != index + 1:
                    raise self._error(
                        CorruptEpisodeError,
                        f"attempt {record.sequence} follows attempt {index}; attempts must be in order",
                    )
                index, group = record.sequence, {}
            group[topic] = record
            self.channel_counts[topic] = self.channel_counts.get(topic, 0) + 1

    def _is_complete(self, group: dict[str, Message]) -> bool:
        return all(topic in group for topic in self.required_topics)

    def _stop(self, group: dict[str, Message], why: str) -> None:
        """The stream broke: keep what was complete and say what happened."""
        lost = " (the attempt in progress was lost)" if group else ""
        self.report.problem = (
            f"{self.path}: read {self.report.attempts} complete attempts, then stopped: {why}{lost}"
        )
        if self.strict:
            raise CorruptEpisodeError(self.report.problem)
        warnings.warn(self.report.problem, TruncatedEpisodeWarning, stacklevel=3)

    def _attempt(self, index: int, group: dict[str, Message]) -> Attempt:
        for topic in self.required_topics:
            if topic not in group:
                raise self._error(MissingChannelError, f"attempt {index} has no message on {topic}")
        try:
            rgb, t_frame = codec.decode_rgb(group[fmt.TOPIC_COLOR].data)
            depth, _ = codec.decode_depth(group[fmt.TOPIC_DEPTH].data)
            frame = Frame(
                rgb=rgb,
                depth=depth,
                intrinsics=codec.decode_calibration(group[fmt.TOPIC_CALIBRATION].data),
                extrinsics=codec.decode_transform(group[fmt.TOPIC_TF].data),
                stamp_ns=t_frame,
            )
            action = group[fmt.TOPIC_ACTION]
            vacuum = group[fmt.TOPIC_VACUUM]
            sim = group.get(fmt.TOPIC_SIM_TRUTH)
            probes = group.get(fmt.TOPIC_PROBES)
            attempt = Attempt(
                index=index,
                frame=frame,
                action=codec.decode_action(action.data, action.log_time),
                vacuum=codec.decode_vacuum(vacuum.data, vacuum.log_time),
                sim=None if sim is None else codec.decode_sim_truth(sim.data, sim.log_time),
                probes=None if probes is None else codec.decode_probes(probes.data),
            )
        except SuctionError as exc:
            raise type(exc)(f"{self.path}: attempt {index}: {exc}") from None
        except _DAMAGE as exc:
            raise self._error(CorruptEpisodeError, f"attempt {index}: {exc}") from None
        self.report.attempts += 1
        return attempt


@dataclass
class Episode:
    """A whole episode in memory."""

    path: Path
    meta: EpisodeMeta
    attempts: list[Attempt] = field(default_factory=list)
    report: ReadReport = field(default_factory=ReadReport)


def read_episode(path: str | os.PathLike[str], *, strict: bool = False) -> Episode:
    """Read every complete attempt of an episode (see ``EpisodeReader`` for what is tolerated)."""
    with EpisodeReader(path, strict=strict) as reader:
        attempts = list(reader)
        return Episode(reader.path, reader.meta, attempts, reader.report)
