"""Writing episodes: one MCAP file per bin arrangement, one chunk per attempt."""

from __future__ import annotations

import os
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

import mcap
from mcap.writer import CompressionType, Writer

from suction_data._version import __version__
from suction_data.episode import codec
from suction_data.episode import format as fmt
from suction_data.episode.records import Attempt, EpisodeMeta
from suction_data.errors import ConfigError, EpisodeError

LIBRARY = f"suction-toolkit/{__version__} mcap/{mcap.__version__}"

_CHANNELS = (
    (fmt.TOPIC_COLOR, fmt.SCHEMA_RAW_IMAGE),
    (fmt.TOPIC_DEPTH, fmt.SCHEMA_RAW_IMAGE),
    (fmt.TOPIC_CALIBRATION, fmt.SCHEMA_CALIBRATION),
    (fmt.TOPIC_TF, fmt.SCHEMA_TRANSFORM),
    (fmt.TOPIC_ACTION, fmt.SCHEMA_ACTION),
    (fmt.TOPIC_VACUUM, fmt.SCHEMA_VACUUM),
    (fmt.TOPIC_ANNOTATION, fmt.SCHEMA_ANNOTATIONS),
    (fmt.TOPIC_SIM_TRUTH, fmt.SCHEMA_SIM_TRUTH),
)


class EpisodeWriter:
    """Write the attempts of one episode; use it as a context manager.

    Each ``write`` ends with its own compressed MCAP chunk, flushed and (unless ``fsync=False``)
    fsynced, so a collector killed mid-episode leaves a file that ``EpisodeReader``
    reads up to the last completed attempt. Leaving the ``with`` block writes the summary and
    index that make the file complete; leaving it by an exception still does, keeping every
    attempt written so far.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        meta: EpisodeMeta,
        *,
        overwrite: bool = False,
        fsync: bool = True,
        compression: str = "zstd",
    ) -> None:
        self.path = Path(path)
        self.meta = meta
        self._fsync = fsync
        try:
            self._compression = {
                "zstd": CompressionType.ZSTD,
                "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE,
            }[compression]
        except KeyError:
            raise ConfigError(f"compression must be zstd, lz4 or none, got {compression!r}") from None
        if self.path.exists() and not overwrite:
            raise EpisodeError(f"{self.path} exists; replace it only on purpose (--overwrite, overwrite=True)")
        self._file: BinaryIO | None = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._next_index = 0
        self.attempts_written = 0
        self._mid_attempt = False
        self.successes = 0

    # -- lifecycle ------------------------------------------------------------------------------

    def __enter__(self) -> EpisodeWriter:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def open(self) -> None:
        if self._writer is not None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # noqa: SIM115 (closed by close())
        try:
            self._writer = self._start(self._file)
            self._sync()
        except BaseException:
            # close() only finishes a started writer: without this the handle would leak, and
            # the headerless file left behind would block a rerun without --overwrite.
            self._file.close()
            self._file, self._writer = None, None
            self.path.unlink(missing_ok=True)
            raise

    def _start(self, file: BinaryIO) -> Writer:
        # Chunks are finished by hand after each attempt, so the size limit only bounds memory.
        writer = Writer(file, chunk_size=64 * 1024 * 1024, compression=self._compression, enable_data_crcs=True)
        writer.start(profile="", library=LIBRARY)
        writer.add_metadata(fmt.METADATA_NAME, self.meta.to_record())
        schema_ids: dict[str, int] = {}
        for name, proto in codec.PROTO_TYPES.items():
            schema_ids[name] = writer.register_schema(name, "protobuf", codec.file_descriptor_set(proto))
        for name in fmt.JSON_SCHEMAS:
            if name == fmt.SCHEMA_PROBES:
                continue  # with its channel, on first use
            schema_ids[name] = writer.register_schema(name, "jsonschema", fmt.json_schema_bytes(name))
        for topic, schema in _CHANNELS:
            if topic == fmt.TOPIC_SIM_TRUTH and self.meta.source != "sim":
                continue
            encoding = "protobuf" if schema in codec.PROTO_TYPES else "json"
            self._channels[topic] = writer.register_channel(topic, encoding, schema_ids[schema])
        return writer

    def close(self) -> None:
        """Finish the file (summary and indexes). Safe to call twice."""
        if self._writer is None:
            return
        try:
            # Cut off inside write() (Ctrl-C, a failing disk): finishing would put the attempt's
            # first messages before the data-end record, a complete file with a broken last
            # attempt. Left unfinished, it is what a kill leaves: its complete attempts readable.
            if not self._mid_attempt:
                self._writer.finish()
                self._sync()
        finally:
            assert self._file is not None
            self._file.close()
            self._writer = None
            self._file = None

    def _sync(self) -> None:
        assert self._file is not None
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())

    # -- writing --------------------------------------------------------------------------------

    @property
    def next_index(self) -> int:
        """The index the next attempt must carry."""
        return self._next_index

    def write(self, attempt: Attempt) -> None:
        """Append one completed attempt; it is durable when this returns."""
        if self._writer is None:
            raise EpisodeError("the episode writer is not open; use it in a with block")
        if attempt.index != self._next_index:
            raise EpisodeError(f"attempt index {attempt.index} out of order; expected {self._next_index}")
        if attempt.probes is not None and self.meta.source != "sim":
            raise EpisodeError(f"probes are simulation's labels; this episode's source is {self.meta.source!r}")
        if (attempt.sim is None) == (self.meta.source == "sim"):
            raise EpisodeError(
                "simulated attempts need sim ground truth and real ones must not carry it "
                f"(episode source is {self.meta.source!r})"
            )
        frame, action, vacuum, i = attempt.frame, attempt.action, attempt.vacuum, attempt.index
        t_frame = frame.stamp_ns
        t_action = max(action.stamp_ns, t_frame)
        t_result = max(vacuum.stamp_ns, t_action)
        messages = [
            (fmt.TOPIC_CALIBRATION, t_frame, codec.encode_calibration(frame.intrinsics, t_frame)),
            (fmt.TOPIC_TF, t_frame, codec.encode_transform(frame.extrinsics, t_frame)),
            (fmt.TOPIC_COLOR, t_frame, codec.encode_rgb(frame.rgb, t_frame)),
            (fmt.TOPIC_DEPTH, t_frame, codec.encode_depth(frame.depth, t_frame)),
            *([(fmt.TOPIC_PROBES, t_frame, codec.encode_probes(attempt.probes, i))] if attempt.probes is not None else []),
            (fmt.TOPIC_ACTION, t_action, codec.encode_action(action, i)),
            (fmt.TOPIC_ANNOTATION, t_frame, codec.encode_annotation(action, vacuum.held, t_frame)),
        ]
        if attempt.sim is not None:
            t_sim = max(attempt.sim.stamp_ns, t_result)
            messages.append((fmt.TOPIC_SIM_TRUTH, t_sim, codec.encode_sim_truth(attempt.sim, i)))
        # The vacuum reading goes last: it is the label, and marks the attempt complete.
        messages.append((fmt.TOPIC_VACUUM, t_result, codec.encode_vacuum(vacuum, i)))
        if attempt.probes is not None and fmt.TOPIC_PROBES not in self._channels:
            # Registered with the first probes, so an episode without them is byte for byte as before.
            schema = self._writer.register_schema(
                fmt.SCHEMA_PROBES, "jsonschema", fmt.json_schema_bytes(fmt.SCHEMA_PROBES)
            )
            self._channels[fmt.TOPIC_PROBES] = self._writer.register_channel(fmt.TOPIC_PROBES, "json", schema)
        self._mid_attempt = True
        for topic, stamp, data in messages:
            self._writer.add_message(
                self._channels[topic], log_time=stamp, data=data, publish_time=stamp, sequence=i
            )
        self._writer.flush()
        self._mid_attempt = False
        self._sync()
        self._next_index += 1
        self.attempts_written += 1
        self.successes += int(vacuum.held)
