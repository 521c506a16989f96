"""Episode format v1: round trips, cut and damaged files, versions, and foreign readers."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import Writer

from helpers import tiny_attempt, tiny_intrinsics, tiny_meta, write_tiny_episode
from suction_data.episode import (
    DepthUnit,
    EpisodeReader,
    EpisodeWriter,
    codec,
    read_episode,
)
from suction_data.episode import format as fmt
from suction_data.errors import (
    CalibrationMismatchError,
    ConfigError,
    CorruptEpisodeError,
    EpisodeError,
    EpisodeVersionError,
    MissingChannelError,
    NotAnEpisodeError,
    SuctionError,
    TruncatedEpisodeWarning,
)

# ---- round trips ---------------------------------------------------------------------------------


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 4),
    width=st.integers(1, 40),
    height=st.integers(1, 30),
    unit=st.sampled_from(list(DepthUnit)),
    source=st.sampled_from(["sim", "real"]),
)
def test_round_trip_is_exact(
    tmp_path: Path, seed: int, n: int, width: int, height: int, unit: DepthUnit, source: str
) -> None:
    rng = np.random.default_rng(seed)
    k = tiny_intrinsics(width, height)
    meta = tiny_meta(source, seed=seed, extra={"gripper": "piab-20"})
    attempts = [tiny_attempt(rng, i, intrinsics=k, unit=unit, source=source) for i in range(n)]
    path = tmp_path / f"ep-{seed}-{n}-{width}-{height}-{unit.value}-{source}.mcap"
    with EpisodeWriter(path, meta) as writer:
        for attempt in attempts:
            writer.write(attempt)
    episode = read_episode(path)
    assert episode.meta == meta
    assert episode.report.complete and episode.report.problem is None
    assert episode.attempts == attempts
    for got in episode.attempts:
        assert got.frame.depth.unit is unit
        assert got.frame.depth.data.dtype == (np.uint16 if unit is DepthUnit.MILLIMETRES else np.float32)


def test_same_input_gives_same_bytes(tmp_path: Path) -> None:
    write_tiny_episode(tmp_path / "a.mcap", 3, seed=5)
    write_tiny_episode(tmp_path / "b.mcap", 3, seed=5)
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_metres_of_millimetre_depth_marks_missing_as_nan() -> None:
    from suction_data.episode import DepthImage

    depth = DepthImage(np.array([[0, 1500]], dtype=np.uint16), DepthUnit.MILLIMETRES)
    metres = depth.metres()
    assert np.isnan(metres[0, 0]) and metres[0, 1] == pytest.approx(1.5)
    assert DepthImage.from_metres(metres) == depth


# ---- cut and damaged files -----------------------------------------------------------------------


class _Written(tuple):
    """(bytes, attempts) of a written episode, with a short repr for hypothesis reports."""

    def __repr__(self) -> str:
        return f"<episode of {len(self[1])} attempts, {len(self[0])} bytes>"


@pytest.fixture(scope="module")
def episode_bytes(tmp_path_factory: pytest.TempPathFactory) -> _Written:
    path = tmp_path_factory.mktemp("ep") / "full.mcap"
    attempts = write_tiny_episode(path, 5, seed=11)
    return _Written((path.read_bytes(), attempts))


def _read_bytes(tmp_path: Path, data: bytes, name: str):
    path = tmp_path / name
    path.write_bytes(data)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        episode = read_episode(path)
    return episode, [w for w in caught if issubclass(w.category, TruncatedEpisodeWarning)]


def _metadata_end(tmp_path: Path, data: bytes) -> int:
    """The shortest prefix of ``data`` that reads as an episode (its metadata is whole), found by
    bisection: about 430 bytes here, which depends on the metadata's size."""
    lo, hi = 0, len(data)
    while lo < hi:
        mid = (lo + hi) // 2
        try:
            _read_bytes(tmp_path, data[:mid], "probe.mcap")
            hi = mid
        except (NotAnEpisodeError, CorruptEpisodeError):
            lo = mid + 1
    return lo


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fraction=st.floats(0.0, 1.0, exclude_max=True))
@example(fraction=0.0076)  # inside the metadata record, past the 400 bytes once assumed
def test_cut_file_reads_up_to_last_complete_attempt(tmp_path: Path, episode_bytes, fraction: float) -> None:
    data, attempts = episode_bytes
    cut = int(len(data) * fraction)
    try:
        episode, warned = _read_bytes(tmp_path, data[:cut], f"cut-{cut}.mcap")
    except (NotAnEpisodeError, CorruptEpisodeError) as exc:
        # Cut before the metadata's end: nothing to read, said clearly.
        assert cut < _metadata_end(tmp_path, data)
        assert "cut short" in str(exc) or "not an MCAP" in str(exc) or "empty" in str(exc)
        return
    if episode.report.complete:
        # Cut inside the summary, after the data: nothing was lost.
        assert episode.attempts == attempts and not warned
    else:
        assert episode.attempts == attempts[: len(episode.attempts)]
        assert warned and "complete attempts" in str(warned[0].message)


def test_cut_points_lose_at_most_the_attempt_in_progress(tmp_path: Path, episode_bytes) -> None:
    """Every attempt whose chunk was fully written survives a cut right after it."""
    data, attempts = episode_bytes
    counts = []
    for cut in range(500, len(data), max(1, len(data) // 200)):
        episode, _ = _read_bytes(tmp_path, data[:cut], "cut.mcap")
        counts.append(len(episode.attempts))
    assert counts == sorted(counts) and counts[-1] >= len(attempts) - 1


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    positions=st.lists(st.floats(0.0, 1.0, exclude_max=True), min_size=1, max_size=4),
    value=st.integers(1, 255),
)
def test_damaged_bytes_never_give_wrong_data(tmp_path: Path, episode_bytes, positions, value) -> None:
    data, attempts = episode_bytes
    damaged = bytearray(data)
    for p in positions:
        damaged[int(p * len(data))] ^= value
    try:
        episode, warned = _read_bytes(tmp_path, bytes(damaged), "damaged.mcap")
    except SuctionError:
        return
    # Whatever is returned is exactly what was written; anything lost is said.
    assert episode.attempts == attempts[: len(episode.attempts)]
    if len(episode.attempts) < len(attempts):
        assert warned
    if not warned:
        assert episode.meta == tiny_meta()


def test_damaged_metadata_is_reported(tmp_path: Path, episode_bytes) -> None:
    """The metadata has no checksum of its own; the data-section CRC catches it."""
    data, attempts = episode_bytes
    at = data.index(b"test-arm")
    damaged = data[:at] + b"tesT-arm" + data[at + 8 :]
    episode, warned = _read_bytes(tmp_path, damaged, "meta.mcap")
    assert episode.attempts == attempts
    assert warned and "CRC" in str(warned[0].message).upper()


def test_strict_reader_raises_on_a_cut_file(tmp_path: Path, episode_bytes) -> None:
    data, _ = episode_bytes
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(SuctionError, match="complete attempts"):
        read_episode(path, strict=True)


def test_killed_writer_leaves_a_readable_file(tmp_path: Path) -> None:
    """A real kill -9 of a writing process, after three attempts were written."""
    path = tmp_path / "killed.mcap"
    script = f"""
import sys, time, numpy as np
sys.path.insert(0, {str(Path(__file__).parent)!r})
from helpers import tiny_attempt, tiny_meta
from suction_data.episode import EpisodeWriter
rng = np.random.default_rng(0)
with EpisodeWriter({str(path)!r}, tiny_meta()) as w:
    for i in range(3):
        w.write(tiny_attempt(rng, i))
    print("ready", flush=True)
    time.sleep(60)
"""
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    finally:
        proc.kill()
        proc.wait()
    with pytest.warns(TruncatedEpisodeWarning):
        episode = read_episode(path)
    rng = np.random.default_rng(0)
    assert episode.attempts == [tiny_attempt(rng, i) for i in range(3)]


def test_exception_inside_writer_keeps_attempts_and_finishes_file(tmp_path: Path) -> None:
    path = tmp_path / "ep.mcap"
    rng = np.random.default_rng(1)
    with pytest.raises(RuntimeError), EpisodeWriter(path, tiny_meta()) as writer:
        writer.write(tiny_attempt(rng, 0))
        raise RuntimeError("collector crashed")
    episode = read_episode(path)
    assert len(episode.attempts) == 1 and episode.report.complete


def _interrupt_second_attempt(monkeypatch: pytest.MonkeyPatch, writer: EpisodeWriter) -> None:
    """Raise KeyboardInterrupt on the third message of the writer's second attempt."""
    inner = writer._writer
    assert inner is not None
    add, calls = inner.add_message, []

    def add_message(*args: object, **kw: object) -> None:
        calls.append(kw.get("sequence"))
        if calls.count(1) == 3:
            raise KeyboardInterrupt
        add(*args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(inner, "add_message", add_message)


def test_an_attempt_cut_off_while_written_loses_only_itself(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Ctrl-C between an attempt's messages: the file must not end as a complete episode whose
    # last attempt lacks channels, which no reader could take.
    path = tmp_path / "ep.mcap"
    rng = np.random.default_rng(2)
    with pytest.raises(KeyboardInterrupt), EpisodeWriter(path, tiny_meta()) as writer:
        writer.write(tiny_attempt(rng, 0))
        _interrupt_second_attempt(monkeypatch, writer)
        writer.write(tiny_attempt(rng, 1))
    with pytest.warns(TruncatedEpisodeWarning):
        episode = read_episode(path)
    assert [a.index for a in episode.attempts] == [0] and not episode.report.complete
    with pytest.raises(CorruptEpisodeError):
        read_episode(path, strict=True)


def test_a_finished_file_with_a_broken_last_attempt_keeps_the_complete_ones(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "ep.mcap"
    rng = np.random.default_rng(3)
    writer = EpisodeWriter(path, tiny_meta())
    writer.open()
    writer.write(tiny_attempt(rng, 0))
    _interrupt_second_attempt(monkeypatch, writer)
    with pytest.raises(KeyboardInterrupt):
        writer.write(tiny_attempt(rng, 1))
    writer._mid_attempt = False  # finish it anyway, as another writer might
    writer.close()
    with pytest.warns(TruncatedEpisodeWarning, match="cut off while being written"):
        episode = read_episode(path)
    assert [a.index for a in episode.attempts] == [0] and not episode.report.complete


def test_a_writer_that_fails_to_start_closes_its_file_and_leaves_none(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "ep.mcap"
    opened: list[object] = []

    def fail(self: EpisodeWriter, file: object) -> None:
        opened.append(file)
        raise OSError("disk full")

    monkeypatch.setattr(EpisodeWriter, "_start", fail)
    with pytest.raises(OSError, match="disk full"), EpisodeWriter(path, tiny_meta()):
        pass
    assert opened[0].closed and not path.exists()  # type: ignore[attr-defined]
    monkeypatch.undo()
    with EpisodeWriter(path, tiny_meta()) as writer:  # a rerun needs no --overwrite
        writer.write(tiny_attempt(np.random.default_rng(2), 0))
    assert len(read_episode(path).attempts) == 1


# ---- refusals ------------------------------------------------------------------------------------


def test_not_mcap(tmp_path: Path) -> None:
    for name, data in {"text.mcap": b"hello world, not an episode", "empty.mcap": b""}.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(NotAnEpisodeError, match=name):
            read_episode(tmp_path / name)


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(EpisodeError, match="cannot open"):
        read_episode(tmp_path / "nope.mcap")


def test_mcap_that_is_not_an_episode(tmp_path: Path) -> None:
    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/x", "json", sid)
        w.add_message(cid, log_time=0, publish_time=0, data=b"{}")
        w.finish()
    with pytest.raises(NotAnEpisodeError, match="metadata"):
        read_episode(path)


def test_newer_major_version_is_refused_with_advice(tmp_path: Path) -> None:
    path = tmp_path / "v2.mcap"
    write_tiny_episode(path, 1, format_version="2.0")
    with pytest.raises(EpisodeVersionError, match="upgrade"):
        read_episode(path)


def test_newer_minor_version_is_read(tmp_path: Path) -> None:
    path = tmp_path / "v1_9.mcap"
    written = write_tiny_episode(path, 2, format_version="1.9", extra={"future_field": "x"})
    assert read_episode(path).attempts == written


def _hand_written(path: Path, *, skip: str | None = None, image_size=(48, 36), calib_size=(48, 36)) -> None:
    """An episode written with the plain mcap writer, to make files our writer refuses to."""
    rng = np.random.default_rng(0)
    attempt = tiny_attempt(rng, 0, intrinsics=tiny_intrinsics(*image_size))
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata(fmt.METADATA_NAME, tiny_meta().to_record())
        ids = {}
        for name, proto in codec.PROTO_TYPES.items():
            ids[name] = w.register_schema(name, "protobuf", codec.file_descriptor_set(proto))
        for name in fmt.JSON_SCHEMAS:
            ids[name] = w.register_schema(name, "jsonschema", fmt.json_schema_bytes(name))
        payloads = {
            fmt.TOPIC_COLOR: (fmt.SCHEMA_RAW_IMAGE, codec.encode_rgb(attempt.frame.rgb, 0)),
            fmt.TOPIC_DEPTH: (fmt.SCHEMA_RAW_IMAGE, codec.encode_depth(attempt.frame.depth, 0)),
            fmt.TOPIC_CALIBRATION: (
                fmt.SCHEMA_CALIBRATION,
                codec.encode_calibration(tiny_intrinsics(*calib_size), 0),
            ),
            fmt.TOPIC_TF: (fmt.SCHEMA_TRANSFORM, codec.encode_transform(attempt.frame.extrinsics, 0)),
            fmt.TOPIC_ACTION: (fmt.SCHEMA_ACTION, codec.encode_action(attempt.action, 0)),
            fmt.TOPIC_SIM_TRUTH: (fmt.SCHEMA_SIM_TRUTH, codec.encode_sim_truth(attempt.sim, 0)),
            fmt.TOPIC_VACUUM: (fmt.SCHEMA_VACUUM, codec.encode_vacuum(attempt.vacuum, 0)),
        }
        for topic, (schema, data) in payloads.items():
            if topic == skip:
                continue
            enc = "protobuf" if schema in codec.PROTO_TYPES else "json"
            cid = w.register_channel(topic, enc, ids[schema])
            w.add_message(cid, log_time=0, publish_time=0, data=data, sequence=0)
        w.finish()


def test_missing_channel_is_named(tmp_path: Path) -> None:
    path = tmp_path / "nodepth.mcap"
    _hand_written(path, skip=fmt.TOPIC_DEPTH)
    with pytest.raises(MissingChannelError, match=fmt.TOPIC_DEPTH):
        read_episode(path)


def test_image_size_must_match_calibration(tmp_path: Path) -> None:
    path = tmp_path / "mismatch.mcap"
    _hand_written(path, image_size=(48, 36), calib_size=(64, 48))
    with pytest.raises(CalibrationMismatchError, match="calibration says 64x48"):
        read_episode(path)


def test_hand_written_episode_reads(tmp_path: Path) -> None:
    """The spec is enough: a file written without EpisodeWriter reads."""
    path = tmp_path / "ok.mcap"
    _hand_written(path)
    assert len(read_episode(path).attempts) == 1


def test_writer_refuses_bad_sequences(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    with EpisodeWriter(tmp_path / "a.mcap", tiny_meta()) as writer:
        with pytest.raises(EpisodeError, match="out of order"):
            writer.write(tiny_attempt(rng, 1))
        with pytest.raises(EpisodeError, match="ground truth"):
            writer.write(tiny_attempt(rng, 0, source="real"))
    with pytest.raises(EpisodeError, match="exists"):
        EpisodeWriter(tmp_path / "a.mcap", tiny_meta())


def test_records_validate_themselves() -> None:
    from suction_data.episode import CameraIntrinsics, Pose

    with pytest.raises(ConfigError, match="principal point"):
        CameraIntrinsics(64, 48, 50, 50, 100, 24)
    with pytest.raises(ConfigError, match="unit norm"):
        Pose(rotation=(0.0, 0.0, 0.0, 2.0))
    with pytest.raises(ConfigError, match="source"):
        tiny_meta(source="dream")
    with pytest.raises(CalibrationMismatchError):
        tiny_attempt(np.random.default_rng(0), 0, intrinsics=tiny_intrinsics(10, 10)).frame.__class__(
            np.zeros((5, 5, 3), np.uint8),
            tiny_attempt(np.random.default_rng(0), 0).frame.depth,
            tiny_intrinsics(10, 10),
        )


# ---- what other tools see ------------------------------------------------------------------------


def test_plain_mcap_reader_sees_foxglove_schemas(tmp_path: Path) -> None:
    path = tmp_path / "ep.mcap"
    written = write_tiny_episode(path, 2)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {s.name: s.encoding for s in summary.schemas.values()}
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert schemas["foxglove.RawImage"] == "protobuf"
        assert schemas["foxglove.CameraCalibration"] == "protobuf"
        assert topics[fmt.TOPIC_COLOR] == topics[fmt.TOPIC_DEPTH] == "foxglove.RawImage"
        assert topics[fmt.TOPIC_TF] == "foxglove.FrameTransform"
        assert summary.statistics.message_count == 2 * 8
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert metadata[fmt.METADATA_NAME]["format_version"] == fmt.FORMAT_VERSION
        depth = [m for _, c, m in reader.iter_messages(topics=[fmt.TOPIC_DEPTH])]
    msg = RawImage.FromString(depth[0].data)
    assert (msg.encoding, msg.width, msg.height) == ("16UC1", 48, 36)
    assert np.array_equal(np.frombuffer(msg.data, "<u2").reshape(36, 48), written[0].frame.depth.data)


def test_reader_is_lazy_and_counts_channels(tmp_path: Path) -> None:
    path = tmp_path / "ep.mcap"
    write_tiny_episode(path, 3)
    with EpisodeReader(path) as reader:
        it = iter(reader)
        first = next(it)
        assert first.index == 0 and reader.report.attempts == 1
        rest = list(it)
    assert [a.index for a in rest] == [1, 2]
    assert reader.channel_counts[fmt.TOPIC_VACUUM] == 3


def test_bgr_and_padded_rows_decode() -> None:
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    bgr_padded = np.zeros((2, 12), np.uint8)
    bgr_padded[:, :9] = rgb[..., ::-1].reshape(2, 9)
    msg = RawImage(width=3, height=2, encoding="bgr8", step=12, data=bgr_padded.tobytes())
    decoded, _ = codec.decode_rgb(msg.SerializeToString())
    assert np.array_equal(decoded, rgb)


def test_attempt_count_reads_the_summary_or_falls_back(tmp_path: Path) -> None:
    from suction_data.episode.summary import attempt_count

    path = tmp_path / "ep.mcap"
    write_tiny_episode(path, 4)
    assert attempt_count(path) == 4
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
    with pytest.warns(TruncatedEpisodeWarning):
        assert 0 < attempt_count(cut) < 4
