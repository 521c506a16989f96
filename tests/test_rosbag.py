"""``suction import-rosbag``: ROS 2 bags written here with mcap-ros2-support become episodes."""

from __future__ import annotations

import copy
import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.writer import Writer as McapWriter
from mcap_ros2.writer import Writer

from cli.main import main
from suction_data.dataset import BuildConfig, build_dataset, read_manifest
from suction_data.dataset.share import DatasetFilter, filter_dataset, merge_datasets
from suction_data.episode import CameraIntrinsics, DepthUnit, EpisodeReader, Pose, read_episode
from suction_data.errors import ConfigError
from suction_data.geometry import PixelBox
from suction_data.rosbag import RosbagConfig, RosbagImportError, import_rosbag
from suction_data.synthetic import (
    BIN_BOX,
    INTRINSICS,
    synthetic_label,
    synthetic_scene,
    write_synthetic_episode,
)

ROOT = Path(__file__).resolve().parents[1]
S = 1_000_000_000
T0 = 1_767_225_600 * S  # 2026-01-01T00:00:00Z

# -- ROS 2 message definitions, as rosbag2 stores them (the type, then its dependencies) ----------

_SEP = "=" * 80 + "\n"
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
_ROI = "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
MSGDEFS = {
    "sensor_msgs/msg/Image": "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
    "uint8 is_bigendian\nuint32 step\nuint8[] data\n" + _SEP + _HEADER + _SEP + _TIME,
    "sensor_msgs/msg/CameraInfo": "std_msgs/Header header\nuint32 height\nuint32 width\n"
    "string distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
    "uint32 binning_y\nRegionOfInterest roi\n"
    + _SEP
    + _HEADER
    + _SEP
    + "MSG: sensor_msgs/RegionOfInterest\n"
    + _ROI
    + _SEP
    + _TIME,
    "geometry_msgs/msg/PointStamped": "std_msgs/Header header\nPoint point\n"
    + _SEP
    + _HEADER
    + _SEP
    + "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
    + _SEP
    + _TIME,
    "std_msgs/msg/Bool": "bool data\n",
    "std_msgs/msg/Float32": "float32 data\n",
    "sensor_msgs/msg/RegionOfInterest": _ROI,
}

CAMERA_FRAME = "camera_color_optical_frame"
COLOUR, DEPTH, INFO, VACUUM, PICK, ROI = (
    "/camera/color/image_raw",
    "/camera/aligned_depth_to_color/image_raw",
    "/camera/color/camera_info",
    "/gripper/vacuum",
    "/picker/pick",
    "/bin/roi",
)


def _header(t_ns: int, frame_id: str = CAMERA_FRAME) -> dict[str, Any]:
    return {"stamp": {"sec": t_ns // S, "nanosec": t_ns % S}, "frame_id": frame_id}


class Bag:
    """Writes one MCAP file of a rosbag2 recording, message by message."""

    def __init__(self, writer: Writer) -> None:
        self.w = writer
        self.schemas: dict[str, Any] = {}

    def put(self, topic: str, type_name: str, msg: dict[str, Any], log_ns: int) -> None:
        if type_name not in self.schemas:
            self.schemas[type_name] = self.w.register_msgdef(type_name, MSGDEFS[type_name])
        self.w.write_message(topic, self.schemas[type_name], msg, log_time=log_ns, publish_time=log_ns)

    def image(
        self, topic: str, t_ns: int, pixels: np.ndarray, encoding: str, *, pad: int = 0, big_endian: bool = False,
        log_ns: int | None = None,
    ) -> None:  # fmt: skip
        h, w = pixels.shape[:2]
        dtype = pixels.dtype.newbyteorder(">" if big_endian else "<")
        rows = np.ascontiguousarray(pixels.astype(dtype)).view(np.uint8).reshape(h, -1)
        rows = np.concatenate([rows, np.full((h, pad), 0xAB, np.uint8)], axis=1)
        msg = {"header": _header(t_ns), "height": h, "width": w, "encoding": encoding,
               "is_bigendian": int(big_endian), "step": rows.shape[1], "data": rows.tobytes()}  # fmt: skip
        self.put(topic, "sensor_msgs/msg/Image", msg, t_ns + 5_000_000 if log_ns is None else log_ns)

    def info(self, t_ns: int, k: CameraIntrinsics, topic: str = INFO) -> None:
        msg = {"header": _header(t_ns), "height": k.height, "width": k.width, "distortion_model": "plumb_bob",
               "d": [0.01, -0.02, 0.0, 0.0, 0.003], "k": list(k.matrix.ravel()), "r": [1.0, 0, 0, 0, 1, 0, 0, 0, 1],
               "p": [k.fx, 0, k.cx, 0, 0, k.fy, k.cy, 0, 0, 0, 1, 0], "binning_x": 0, "binning_y": 0,
               "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}  # fmt: skip
        self.put(topic, "sensor_msgs/msg/CameraInfo", msg, t_ns + 5_000_000)

    def frame(self, t_ns: int, rgb: np.ndarray, depth_mm: np.ndarray, k: CameraIntrinsics, **kw: Any) -> None:
        """One RGB-D frame as a RealSense driver publishes it: bgr8 colour, 16UC1 depth, camera_info."""
        self.image(COLOUR, t_ns, np.ascontiguousarray(rgb[:, :, ::-1]), "bgr8", **kw)
        self.image(DEPTH, t_ns, depth_mm, "16UC1")
        self.info(t_ns, k)

    def pick(self, t_ns: int, xyz: tuple[float, float, float], frame_id: str = CAMERA_FRAME) -> None:
        msg = {"header": _header(t_ns, frame_id), "point": dict(zip("xyz", xyz, strict=True))}
        self.put(PICK, "geometry_msgs/msg/PointStamped", msg, t_ns + 1_000_000)

    def vacuum(self, t_ns: int, value: bool | float) -> None:
        if isinstance(value, bool):
            self.put(VACUUM, "std_msgs/msg/Bool", {"data": value}, t_ns)
        else:
            self.put(VACUUM, "std_msgs/msg/Float32", {"data": value}, t_ns)

    def roi(self, t_ns: int, box: tuple[int, int, int, int]) -> None:
        u0, v0, u1, v1 = box
        msg = {"x_offset": u0, "y_offset": v0, "width": u1 - u0, "height": v1 - v0, "do_rectify": False}
        self.put(ROI, "sensor_msgs/msg/RegionOfInterest", msg, t_ns)


@contextmanager
def bag_file(path: Path, chunk_size: int = 1024 * 1024) -> Iterator[Bag]:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f, Writer(f, chunk_size=chunk_size) as writer:
        yield Bag(writer)


BASE: dict[str, Any] = {
    "topics": {"colour": COLOUR, "depth": DEPTH, "camera_info": INFO, "vacuum": VACUUM, "pick": PICK},
    "vacuum": {"window_s": 2.0},
    "sync": {"max_frame_age_s": 0.5, "max_colour_depth_skew_s": 0.02},
    "pick": {"policy": "heuristic"},
    "episode": {
        "robot": "ur5e", "camera": "realsense-d435", "object_set": "parcels-15", "lab": "kbe", "operator": "mh",
        "cup_diameter_mm": 25.0, "cup_vacuum_kpa": 70.0, "bin_roi": [20, 20, 140, 110],
        "extrinsics": {"translation": [0.0, 0.1, 0.8], "rotation": [1.0, 0.0, 0.0, 0.0]},
        "extra": {"gripper": "piab-bl20"},
    },
}  # fmt: skip


def config(**sections: dict[str, Any]) -> RosbagConfig:
    """The base config with sections updated (a value of None removes that key)."""
    data = copy.deepcopy(BASE)
    for name, values in sections.items():
        section = data.setdefault(name, {})
        for key, value in values.items():
            if value is None:
                section.pop(key, None)
            else:
                section[key] = value
    return RosbagConfig.from_dict(data)


# -- a small recording: 160x120, three picks, several frames around each ------------------------

K = CameraIntrinsics(160, 120, fx=140.0, fy=141.0, cx=80.5, cy=59.5)


def small_frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    rgb = rng.integers(0, 256, size=(K.height, K.width, 3), dtype=np.uint8)
    depth = rng.integers(500, 900, size=(K.height, K.width)).astype(np.uint16)
    depth[0, :5] = 0  # missing readings stay missing
    return rgb, depth


def write_small_bag(path: Path, rng: np.random.Generator) -> dict[str, Any]:
    """Three picks, each with an older frame, the frame that belongs to it and a frame taken
    after it (the cup in view); the vacuum reads held on contact and then the outcome."""
    expect: dict[str, Any] = {"frames": [], "stamps": [], "pixels": [], "held": []}
    picks = [(1, (40, 30), True), (3, (100, 70), False), (5, (120, 90), True)]
    with bag_file(path) as bag:
        for i, (sec, (u, v), held) in enumerate(picks):
            t = T0 + sec * S
            old, chosen, after = (small_frame(rng) for _ in range(3))
            bag.frame(t - 600_000_000, *old, K, pad=4)
            bag.frame(t - 200_000_000, *chosen, K, pad=4)
            bag.frame(t + 100_000_000, *after, K, pad=4)
            z = float(chosen[1][v, u]) / 1000
            point = K.deproject(u, v, z)
            if i == 2:  # published in the world frame: p_world = R p_camera + t, R = diag(1, -1, -1)
                bag.pick(t, (point[0], 0.1 - point[1], 0.8 - point[2]), frame_id="world")
            else:
                bag.pick(t, point)
            bag.vacuum(t + 300_000_000, True)  # on contact: not the label
            bag.vacuum(t + 1_200_000_000, held)
            expect["frames"].append(chosen)
            expect["stamps"].append((t - 200_000_000, t, t + 1_200_000_000))
            expect["pixels"].append((u, v))
            expect["held"].append(held)
    return expect


def test_import_fills_every_field_from_the_frame_before_each_pick(tmp_path: Path) -> None:
    expect = write_small_bag(tmp_path / "bag.mcap", np.random.default_rng(1))
    report = import_rosbag(tmp_path / "bag.mcap", config(), tmp_path / "eps")
    assert (report.picks, report.imported, report.held, report.skipped) == (3, 3, 2, [])
    assert report.episodes == [tmp_path / "eps" / "bag-000.mcap"]
    episode = read_episode(report.episodes[0])
    meta = episode.meta
    assert (meta.source, meta.robot, meta.camera, meta.object_set) == (
        "real",
        "ur5e",
        "realsense-d435",
        "parcels-15",
    )
    assert (meta.lab, meta.operator, meta.cup.diameter_mm, meta.cup.vacuum_kpa) == ("kbe", "mh", 25.0, 70.0)
    assert meta.bin_roi == PixelBox(20, 20, 140, 110) and meta.seed is None
    assert meta.created == "2026-01-01T00:00:00+00:00"
    assert meta.extra == {"gripper": "piab-bl20", "rosbag": "bag", "rosbag_picks": "0-2"}
    assert len(episode.attempts) == 3
    for i, attempt in enumerate(episode.attempts):
        rgb, depth_mm = expect["frames"][i]
        t_frame, t_pick, t_vacuum = expect["stamps"][i]
        frame = attempt.frame
        assert attempt.index == i
        assert np.array_equal(frame.rgb, rgb), "bgr8 with row padding becomes the same RGB"
        assert frame.depth.unit is DepthUnit.MILLIMETRES and np.array_equal(frame.depth.data, depth_mm)
        assert frame.stamp_ns == t_frame
        assert frame.intrinsics == CameraIntrinsics(
            160, 120, 140.0, 141.0, 80.5, 59.5, "plumb_bob", (0.01, -0.02, 0.0, 0.0, 0.003)
        )
        assert frame.extrinsics == Pose((0.0, 0.1, 0.8), (1.0, 0.0, 0.0, 0.0))
        u, v = expect["pixels"][i]
        action = attempt.action
        assert action.pixel == (u, v)
        assert action.point == pytest.approx(K.deproject(u, v, depth_mm[v, u] / 1000), abs=1e-9)
        assert action.policy == "heuristic" and action.stamp_ns == t_pick
        assert np.linalg.norm(action.normal) == pytest.approx(1.0) and action.normal[2] < 0
        assert attempt.vacuum.held is expect["held"][i] and attempt.vacuum.pressure_kpa is None
        assert attempt.vacuum.stamp_ns == t_vacuum
        assert attempt.sim is None


def test_the_next_pick_closes_the_vacuum_window(tmp_path: Path) -> None:
    path = tmp_path / "bag.mcap"
    rng = np.random.default_rng(2)
    with bag_file(path) as bag:
        for sec, late in ((1, False), (3, True)):
            t = T0 + sec * S
            bag.frame(t - 100_000_000, *small_frame(rng), K)
            bag.pick(t, K.deproject(80, 60, 0.7))
            bag.vacuum(t + 500_000_000, False)
            if late:  # after the next pick would be; a window of 3 s reaches it
                bag.vacuum(t + 2_500_000_000, True)
        bag.frame(T0 + 4_900_000_000, *small_frame(rng), K)
        bag.pick(T0 + 5 * S, K.deproject(80, 60, 0.7))
        bag.vacuum(T0 + 5_400_000_000, True)
    report = import_rosbag(path, config(vacuum={"window_s": 3.0}), tmp_path / "eps")
    held = [a.vacuum.held for a in read_episode(report.episodes[0]).attempts]
    assert held == [False, False, True]


@pytest.mark.parametrize(
    ("encoding", "store", "scale_m", "unit"),
    [("32FC1", "auto", None, DepthUnit.METRES), ("16UC1", "auto", 0.0001, DepthUnit.MILLIMETRES), ("32FC1", "mm", None, DepthUnit.MILLIMETRES)],
)  # fmt: skip
def test_rgb8_float_depth_pixel_picks_and_a_pressure_sensor(
    tmp_path: Path, encoding: str, store: str, scale_m: float | None, unit: DepthUnit
) -> None:
    path = tmp_path / "bag.mcap"
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 256, size=(K.height, K.width, 3), dtype=np.uint8)
    metres = rng.uniform(0.5, 0.9, size=(K.height, K.width)).astype(np.float32)
    metres[10:20, 10:20] = 0.0  # no reading
    # Tenths of a millimetre, off the half so that rounding to millimetres is unambiguous.
    tenths = np.where(metres > 0, np.rint(metres * 1000) * 10 + 3, 0).astype(np.uint16)
    raw = metres if encoding == "32FC1" else tenths
    with bag_file(path) as bag:
        for i, (u, v, kpa) in enumerate([(30, 40, -65.0), (120, 100, -4.0), (15, 15, -60.0)]):
            t = T0 + (1 + 2 * i) * S
            bag.image(COLOUR, t - 50_000_000, rgb, "rgb8")
            bag.image(DEPTH, t - 50_000_000, raw, encoding, big_endian=i == 1)
            bag.info(t - 50_000_000, K)
            bag.pick(t, (u + 0.3, v - 0.2, 0.0))
            bag.vacuum(t + 800_000_000, kpa)
    cfg = config(
        vacuum={"kind": "pressure", "threshold_kpa": 20.0, "kpa_per_unit": -1.0},
        depth={"store": store, **({"scale_m": scale_m} if scale_m else {})},
        pick={"kind": "pixel"},
    )
    report = import_rosbag(path, cfg, tmp_path / "eps")
    assert report.imported == 2 and report.held == 1
    assert [str(s) for s in report.skipped] == ["pick 2: no depth reading around the pick pixel ((15, 15))"]
    attempts = read_episode(report.episodes[0]).attempts
    assert [a.vacuum.held for a in attempts] == [True, False]
    assert [a.vacuum.pressure_kpa for a in attempts] == [65.0, 4.0]
    assert [a.action.pixel for a in attempts] == [(30, 40), (120, 100)]
    for a in attempts:
        assert np.array_equal(a.frame.rgb, rgb)
        assert a.frame.depth.unit is unit
        expected = raw if (encoding == "32FC1" and store == "auto") else None
        if expected is not None:
            assert np.array_equal(a.frame.depth.data, expected)
        else:
            assert np.array_equal(a.frame.depth.data, np.rint(metres * 1000).astype(np.uint16))
        u, v = a.action.pixel
        assert a.action.point == pytest.approx(
            K.deproject(u, v, float(np.median(a.frame.depth.metres()[v - 2 : v + 3, u - 2 : u + 3]))),
            abs=1e-6,
        )


def test_a_strict_failure_found_while_writing_leaves_earlier_episodes_as_they_were(tmp_path: Path) -> None:
    # The missing depth under a pick is only seen once its image is decoded, in the writing pass,
    # after the first episode of the bag has been written.
    path = tmp_path / "bag.mcap"
    rng = np.random.default_rng(5)
    rgb = rng.integers(0, 256, size=(K.height, K.width, 3), dtype=np.uint8)
    metres = rng.uniform(0.5, 0.9, size=(K.height, K.width)).astype(np.float32)
    metres[10:20, 10:20] = 0.0

    def record(last_pick: tuple[int, int]) -> None:
        with bag_file(path) as bag:
            for sec, (u, v) in [(1, (30, 40)), (2, (50, 60)), (10, (70, 80)), (11, last_pick)]:
                t = T0 + sec * S
                bag.image(COLOUR, t - 50_000_000, rgb, "rgb8")
                bag.image(DEPTH, t - 50_000_000, metres, "32FC1")
                bag.info(t - 50_000_000, K)
                bag.pick(t, (u, v, 0.0))
                bag.vacuum(t + 500_000_000, sec % 2 == 0)

    cfg = config(pick={"kind": "pixel"}, split={"gap_s": 4.0})
    out = tmp_path / "eps"
    record((90, 90))
    assert import_rosbag(path, cfg, out).attempts_per_episode == [2, 2]
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    record((15, 15))
    with pytest.raises(RosbagImportError, match="pick 3: no depth reading"):
        import_rosbag(path, cfg, out, strict=True, overwrite=True)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_gap_or_a_new_bin_region_starts_an_episode(tmp_path: Path) -> None:
    path = tmp_path / "shift.mcap"
    rng = np.random.default_rng(4)
    with bag_file(path) as bag:
        bag.roi(T0, (10, 10, 150, 110))
        for sec in (1, 2, 3, 10, 11, 12):
            t = T0 + sec * S
            if sec == 12:
                bag.roi(t - 300_000_000, (0, 0, 120, 100))
            bag.frame(t - 100_000_000, *small_frame(rng), K)
            bag.pick(t, K.deproject(60, 50, 0.7))
            bag.vacuum(t + 500_000_000, sec % 2 == 0)
    cfg = config(topics={"bin_roi": ROI}, episode={"bin_roi": None}, split={"gap_s": 4.0})
    report = import_rosbag(path, cfg, tmp_path / "eps")
    assert [p.name for p in report.episodes] == ["shift-000.mcap", "shift-001.mcap", "shift-002.mcap"]
    assert report.attempts_per_episode == [3, 2, 1]
    metas = [read_episode(p).meta for p in report.episodes]
    assert [m.bin_roi for m in metas] == [PixelBox(10, 10, 150, 110)] * 2 + [PixelBox(0, 0, 120, 100)]
    assert [m.extra["rosbag_picks"] for m in metas] == ["0-2", "3-4", "5-5"]
    assert metas[1].created == "2026-01-01T00:00:09+00:00"
    with pytest.raises(ConfigError, match="either as"):
        config(topics={"bin_roi": ROI})


# -- picks that cannot be paired, and bags that cannot be read -----------------------------------


def write_messy_bag(path: Path) -> None:
    rng = np.random.default_rng(5)
    with bag_file(path) as bag:
        bag.frame(T0 + 800_000_000, *small_frame(rng), K)  # pick 0: fine
        bag.pick(T0 + 1 * S, K.deproject(80, 60, 0.7))
        bag.vacuum(T0 + 1_500_000_000, True)
        rgb, depth = small_frame(rng)  # pick 1: depth 60 ms older than colour
        bag.image(COLOUR, T0 + 2_800_000_000, rgb[:, :, ::-1].copy(), "bgr8")
        bag.image(DEPTH, T0 + 2_740_000_000, depth, "16UC1")
        bag.info(T0 + 2_800_000_000, K)
        bag.pick(T0 + 3 * S, K.deproject(80, 60, 0.7))
        bag.vacuum(T0 + 3_500_000_000, True)
        bag.frame(T0 + 4_200_000_000, *small_frame(rng), K)  # pick 2: its frame is 0.8 s old
        bag.pick(T0 + 5 * S, K.deproject(80, 60, 0.7))
        bag.vacuum(T0 + 5_500_000_000, False)
        bag.frame(T0 + 6_800_000_000, *small_frame(rng), K)  # pick 3: fine
        bag.pick(T0 + 7 * S, K.deproject(80, 60, 0.7))
        bag.vacuum(T0 + 7_100_000_000, False)
        bag.pick(T0 + 7_200_000_000, K.deproject(80, 60, 0.7))  # pick 4: no frame since pick 3
        bag.vacuum(T0 + 7_300_000_000, True)
        bag.frame(T0 + 8_800_000_000, *small_frame(rng), K)  # pick 5: no vacuum reading after it
        bag.pick(T0 + 9 * S, K.deproject(80, 60, 0.7))


def test_unpairable_picks_are_skipped_with_reasons_or_fail_with_strict(tmp_path: Path) -> None:
    write_messy_bag(tmp_path / "messy.mcap")
    report = import_rosbag(tmp_path / "messy.mcap", config(), tmp_path / "eps")
    assert (report.picks, report.imported, report.held) == (6, 2, 1)
    assert [str(s) for s in report.skipped] == [
        "pick 1: colour and depth stamps further apart than max_colour_depth_skew_s = 0.02 s (60.0 ms apart)",
        "pick 2: no colour frame within max_frame_age_s = 0.5 s before the pick (the newest is 0.800 s old)",
        "pick 4: no new frame since the previous pick (the newest frame is 0.400 s old and the previous pick 0.200 s ago)",
        "pick 5: no vacuum reading in the window after the pick (window 2 s; [vacuum] latched = true if the sensor publishes only on change)",
    ]
    assert (
        "imported 2 of 6 picks (1 held) into 1 episode(s); skipped 4: 1 colour and depth" in report.summary()
    )
    assert [a.action.stamp_ns for a in read_episode(report.episodes[0]).attempts] == [T0 + S, T0 + 7 * S]

    with pytest.raises(
        RosbagImportError, match=r"pick 1: colour and depth stamps .* \(and 3 more\); without --strict"
    ):
        import_rosbag(tmp_path / "messy.mcap", config(), tmp_path / "strict", strict=True)
    assert not (tmp_path / "strict").exists(), "strict fails before writing anything"

    lenient = config(sync={"max_frame_age_s": 1.0, "max_colour_depth_skew_s": 0.1, "require_new_frame": False},
                     vacuum={"latched": True})  # fmt: skip
    report = import_rosbag(tmp_path / "messy.mcap", lenient, tmp_path / "lenient")
    assert report.imported == 6 and report.skipped == []
    attempts = read_episode(report.episodes[0]).attempts
    assert attempts[4].frame == attempts[3].frame and attempts[5].vacuum.held is True


def test_a_missing_topic_is_named_with_the_topics_the_bag_has(tmp_path: Path) -> None:
    write_small_bag(tmp_path / "bag.mcap", np.random.default_rng(6))
    with pytest.raises(RosbagImportError) as info:
        import_rosbag(
            tmp_path / "bag.mcap", config(topics={"depth": "/camera/depth/image_rect_raw"}), tmp_path / "o"
        )
    text = str(info.value)
    assert "topic /camera/depth/image_rect_raw ([topics] depth) is not in the bag" in text
    assert f"the bag has: {DEPTH} (sensor_msgs/msg/Image), {INFO} (sensor_msgs/msg/CameraInfo)" in text
    assert f"{PICK} (geometry_msgs/msg/PointStamped)" in text
    with pytest.raises(RosbagImportError, match=r"is std_msgs/msg/Bool, expected std_msgs/Float32 or .*"):
        import_rosbag(
            tmp_path / "bag.mcap", config(vacuum={"kind": "pressure", "threshold_kpa": 5.0}), tmp_path / "o"
        )
    swapped = config(topics={"pick": VACUUM, "vacuum": PICK})
    with pytest.raises(
        RosbagImportError,
        match=r"\[topics\] vacuum\) is geometry_msgs/msg/PointStamped, expected std_msgs/Bool",
    ):
        import_rosbag(tmp_path / "bag.mcap", swapped, tmp_path / "o")
    not_mcap = tmp_path / "bag.db3"
    not_mcap.write_bytes(b"SQLite format 3\x00")
    with pytest.raises(RosbagImportError, match="not an MCAP file"):
        import_rosbag(not_mcap, config(), tmp_path / "o")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("topic", "encoding", "pixels", "message"),
    [
        (COLOUR, "mono8", np.zeros((120, 160), np.uint8), f"{COLOUR}: colour encoding 'mono8' is not supported; use one of rgb8, bgr8"),
        (COLOUR, "yuv422", np.zeros((120, 160, 2), np.uint8), f"{COLOUR}: colour encoding 'yuv422'"),
        (DEPTH, "16SC1", np.zeros((120, 160), np.int16), f"{DEPTH}: depth encoding '16SC1' is not supported; use 16UC1"),
    ],
)  # fmt: skip
def test_an_unknown_encoding_names_the_topic_and_encoding(
    tmp_path: Path, topic: str, encoding: str, pixels: np.ndarray, message: str
) -> None:
    rng = np.random.default_rng(7)
    rgb, depth = small_frame(rng)
    with bag_file(tmp_path / "bag.mcap") as bag:
        bag.frame(T0, rgb, depth, K)
        bag.image(topic, T0 + 100_000_000, pixels, encoding)
        bag.pick(T0 + S, K.deproject(80, 60, 0.7))
        bag.vacuum(T0 + 1_500_000_000, True)
    with pytest.raises(RosbagImportError) as info:
        import_rosbag(tmp_path / "bag.mcap", config(), tmp_path / "eps")
    assert str(info.value).startswith(message)


def test_bags_that_cannot_be_paired_at_all_are_errors(tmp_path: Path) -> None:
    rng = np.random.default_rng(8)
    rgb, depth = small_frame(rng)
    with bag_file(tmp_path / "unregistered.mcap") as bag:  # raw depth stream, not aligned to colour
        bag.image(COLOUR, T0, rgb, "rgb8")
        bag.image(DEPTH, T0, depth[::2, ::2].copy(), "16UC1")
        bag.info(T0, K)
        bag.pick(T0 + 100_000_000, K.deproject(80, 60, 0.7))
        bag.vacuum(T0 + 500_000_000, True)
    with pytest.raises(RosbagImportError, match=r"is 80x60 but .* is 160x120: depth must be registered"):
        import_rosbag(tmp_path / "unregistered.mcap", config(), tmp_path / "eps")

    with bag_file(tmp_path / "frame.mcap") as bag:
        bag.frame(T0, rgb, depth, K)
        bag.pick(T0 + 100_000_000, (0.0, 0.0, 0.5), frame_id="base_link")
        bag.vacuum(T0 + 500_000_000, True)
    with pytest.raises(
        RosbagImportError,
        match="in frame 'base_link', which is neither the camera frame 'camera_color_optical_frame' nor",
    ):
        import_rosbag(tmp_path / "frame.mcap", config(), tmp_path / "eps")

    # A planner that never published: the topic is in the bag, with no messages.
    with open(tmp_path / "nopicks.mcap", "wb") as f:
        plain = McapWriter(f)
        plain.start(profile="ros2")
        for topic, type_name in ((COLOUR, "Image"), (DEPTH, "Image"), (INFO, "CameraInfo")):
            sid = plain.register_schema(
                f"sensor_msgs/msg/{type_name}", "ros2msg", MSGDEFS[f"sensor_msgs/msg/{type_name}"].encode()
            )
            plain.register_channel(topic, "cdr", sid)
        for topic, type_name in ((VACUUM, "std_msgs/msg/Bool"), (PICK, "geometry_msgs/msg/PointStamped")):
            plain.register_channel(
                topic, "cdr", plain.register_schema(type_name, "ros2msg", MSGDEFS[type_name].encode())
            )
        plain.finish()
    with pytest.raises(RosbagImportError, match="no messages on the pick topic /picker/pick"):
        import_rosbag(tmp_path / "nopicks.mcap", config(), tmp_path / "eps")
    assert not (tmp_path / "eps").exists()


def test_an_import_of_no_pick_at_all_is_an_error(tmp_path: Path) -> None:
    # Every reading comes after the vacuum window: each pick is skipped for the same reason, and
    # an import of nothing must not exit as if it had worked.
    rng = np.random.default_rng(13)
    with bag_file(tmp_path / "late.mcap") as bag:
        for sec in (1, 11):
            bag.frame(T0 + sec * S - 100_000_000, *small_frame(rng), K)
            bag.pick(T0 + sec * S, K.deproject(70, 50, 0.6))
            bag.vacuum(T0 + (sec + 5) * S, True)
    with pytest.raises(
        RosbagImportError, match=r"none of its 2 picks could be paired; 2 for this reason: pick 0"
    ):
        import_rosbag(tmp_path / "late.mcap", config(), tmp_path / "eps")
    assert not (tmp_path / "eps").exists()
    # Every pick failed: most likely a window that ends before the hold, said as a warning.
    with bag_file(tmp_path / "cell" / "bag.mcap") as bag:
        for sec in (1, 11):
            bag.frame(T0 + sec * S - 100_000_000, *small_frame(rng), K)
            bag.pick(T0 + sec * S, K.deproject(70, 50, 0.6))
            bag.vacuum(T0 + sec * S + 500_000_000, False)
    report = import_rosbag(tmp_path / "cell" / "bag.mcap", config(), tmp_path / "eps")
    assert report.imported == 2 and any("none of the 2 imported picks is held" in p for p in report.problems)


def test_a_bag_given_as_dot_names_its_episodes_by_its_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from suction_data.rosbag.importer import _bag_name

    (tmp_path / "run-7").mkdir()
    monkeypatch.chdir(tmp_path / "run-7")
    assert _bag_name(Path(".")) == "run-7"


def test_unset_header_stamps_ask_for_the_log_clock(tmp_path: Path) -> None:
    rng = np.random.default_rng(9)
    rgb, depth = small_frame(rng)
    with bag_file(tmp_path / "nostamps.mcap") as bag:
        for i, sec in enumerate((1, 3)):
            bag.image(COLOUR, 0, rgb, "rgb8", log_ns=T0 + sec * S - 100_000_000)
            bag.image(DEPTH, 0, depth, "16UC1", log_ns=T0 + sec * S - 95_000_000)
            bag.put(INFO, "sensor_msgs/msg/CameraInfo", {"header": _header(0), "height": 120, "width": 160,
                    "distortion_model": "", "d": [], "k": list(K.matrix.ravel()), "r": [0.0] * 9, "p": [0.0] * 12,
                    "binning_x": 0, "binning_y": 0, "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0,
                    "do_rectify": False}}, T0 + sec * S - 90_000_000)  # fmt: skip
            bag.put(PICK, "geometry_msgs/msg/PointStamped",
                    {"header": _header(0, ""), "point": dict(zip("xyz", K.deproject(80, 60, 0.7), strict=True))}, T0 + sec * S)  # fmt: skip
            bag.vacuum(T0 + sec * S + 400_000_000, i == 0)
    with pytest.raises(RosbagImportError, match=r'header.stamp is zero .* set \[sync\] clock = "log"'):
        import_rosbag(tmp_path / "nostamps.mcap", config(), tmp_path / "eps")
    report = import_rosbag(tmp_path / "nostamps.mcap", config(sync={"clock": "log"}), tmp_path / "eps")
    attempts = read_episode(report.episodes[0]).attempts
    assert [a.vacuum.held for a in attempts] == [True, False]
    assert attempts[0].frame.stamp_ns == T0 + S - 100_000_000
    assert attempts[0].action.pixel == (80, 60)  # empty frame_id: the camera frame
    assert (
        attempts[0].frame.intrinsics.distortion_model == "plumb_bob"
        and attempts[0].frame.intrinsics.distortion == ()
    )


def test_a_rosbag2_folder_of_split_files_reads_in_split_order(tmp_path: Path) -> None:
    folder = tmp_path / "run1"
    rng = np.random.default_rng(10)
    frames = [small_frame(rng) for _ in range(3)]
    # rosbag2 numbers splits _0, _1, ..., _10: the frame of pick 2 lies in split 10.
    for n, sec in ((0, 1), (1, 3), (10, 5)):
        with bag_file(folder / f"run1_{n}.mcap") as bag:
            bag.frame(T0 + sec * S - 100_000_000, *frames[[0, 1, 10].index(n)], K)
            bag.pick(T0 + sec * S, K.deproject(70, 50, 0.6))
            bag.vacuum(T0 + sec * S + 500_000_000, True)
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  storage_identifier: mcap\n")
    report = import_rosbag(folder, config(), tmp_path / "eps")
    assert report.episodes == [tmp_path / "eps" / "run1-000.mcap"]
    attempts = read_episode(report.episodes[0]).attempts
    assert [np.array_equal(a.frame.rgb, f[0]) for a, f in zip(attempts, frames, strict=True)] == [True] * 3

    sqlite = tmp_path / "old"
    sqlite.mkdir()
    (sqlite / "old_0.db3").write_bytes(b"")
    with pytest.raises(RosbagImportError, match="sqlite3 storage; record with `ros2 bag record -s mcap`"):
        import_rosbag(sqlite, config(), tmp_path / "eps2")


def test_a_recording_cut_short_is_read_up_to_the_cut(tmp_path: Path) -> None:
    path = tmp_path / "cut.mcap"
    rng = np.random.default_rng(11)
    with bag_file(path, chunk_size=64 * 1024) as bag:  # a recorder's chunks: the cut loses only the last
        for sec in (1, 3, 5, 7):
            bag.frame(T0 + sec * S - 100_000_000, *small_frame(rng), K)
            bag.pick(T0 + sec * S, K.deproject(70, 50, 0.6))
            bag.vacuum(T0 + sec * S + 500_000_000, True)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 3 // 4])
    report = import_rosbag(path, config(), tmp_path / "eps")
    assert report.problems and "cut.mcap: read up to a damaged or cut end" in report.problems[0]
    assert 0 < report.imported < 4


def test_a_damaged_chunk_keeps_the_picks_before_it(tmp_path: Path) -> None:
    # An indexed reader decompresses every chunk before it yields a message: one damaged chunk
    # in the middle then cost every pick of the file (and all its images sat in memory at once).
    from mcap.reader import make_reader

    path = tmp_path / "damaged.mcap"
    rng = np.random.default_rng(12)
    with bag_file(path, chunk_size=64 * 1024) as bag:
        for sec in (1, 3, 5, 7, 9, 11):
            bag.frame(T0 + sec * S - 100_000_000, *small_frame(rng), K)
            bag.pick(T0 + sec * S, K.deproject(70, 50, 0.6))
            bag.vacuum(T0 + sec * S + 500_000_000, True)
    with open(path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    middle = chunks[len(chunks) * 2 // 3]
    data = bytearray(path.read_bytes())
    at = middle.chunk_start_offset + middle.chunk_length // 2
    data[at : at + 256] = bytes(256)
    path.write_bytes(bytes(data))
    report = import_rosbag(path, config(), tmp_path / "eps")
    assert report.problems and "damaged.mcap: read up to a damaged or cut end" in report.problems[0]
    assert 0 < report.imported < 6


def test_existing_episodes_are_kept_unless_overwrite(tmp_path: Path) -> None:
    write_small_bag(tmp_path / "bag.mcap", np.random.default_rng(12))
    import_rosbag(tmp_path / "bag.mcap", config(), tmp_path / "eps")
    with pytest.raises(RosbagImportError, match=r"bag-000\.mcap exists; pass --overwrite"):
        import_rosbag(tmp_path / "bag.mcap", config(), tmp_path / "eps")
    report = import_rosbag(tmp_path / "bag.mcap", config(), tmp_path / "eps", overwrite=True)
    assert report.imported == 3
    dry = import_rosbag(tmp_path / "bag.mcap", config(), tmp_path / "dry", dry_run=True)
    assert (
        dry.dry_run
        and dry.imported == 3
        and dry.attempts_per_episode == [3]
        and not (tmp_path / "dry").exists()
    )


# -- the config file ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"topics": {"color": COLOUR}}, "unknown key(s) in [topics]: 'color' (did you mean 'colour'?)"),
        ({"episode": {"robot": None}}, "missing key [episode] robot"),
        ({"episode": None}, "missing section [episode]"),
        ({"vacuum": {"window_s": "2"}}, "[vacuum] window_s = '2': must be a number"),
        ({"vacuum": {"kind": "pressure"}}, 'kind = "pressure" needs threshold_kpa'),
        ({"vacuum": {"kind": "analog"}}, "[vacuum] kind = 'analog': must be one of 'bool', 'pressure'"),
        ({"sync": {"max_frame_age_s": -1}}, "[sync] max_frame_age_s = -1.0: must be a non-negative"),
        ({"topics": {"pick": "picker/pick"}}, "a ROS 2 topic name starts with '/'"),
        ({"topics": {"depth": COLOUR}}, f"[topics] colour and depth are both {COLOUR}"),
        ({"episode": {"bin_roi": [10, 10, 5, 50]}}, "[episode] empty pixel box"),
        ({"episode": {"extrinsics": {"rotation": [0.0, 0.0, 0.0, 2.0]}}}, "[episode.extrinsics] rotation quaternion must have unit norm"),
        ({"episode": {"extrinsics": {"translation": [0.0, 0.1]}}}, "[episode.extrinsics] translation = [0.0, 0.1]: must be a list of 3 numbers"),
        ({"split": {"gap_s": 0}}, "[split] gap_s = 0.0"),
        ({"vacuum": {"kind": "pressure", "threshold_kpa": float("nan")}}, "[vacuum] threshold_kpa = nan: must be a number"),
        ({"vacuum": {"kpa_per_unit": 1000.0}}, 'kpa_per_unit only applies to kind = "pressure"'),
        ({"episode": {"extrinsics": {"translation": [float("nan"), 0.0, 0.0]}}}, "[episode.extrinsics] translation [nan, 0.0, 0.0] and rotation"),
        ({"version": 2}, "topics config version 2 is not supported"),
        ({"extra_section": {}}, "unknown key(s) in the top level: 'extra_section'"),
    ],
)  # fmt: skip
def test_config_errors_name_the_key(change: dict[str, Any], message: str) -> None:
    data = copy.deepcopy(BASE)
    for section, values in change.items():
        if values is None:
            del data[section]
        elif not isinstance(values, dict) or section not in data:
            data[section] = values
        else:
            for key, value in values.items():
                if value is None:
                    del data[section][key]
                elif isinstance(value, dict):
                    data[section][key] = {**data[section].get(key, {}), **value}
                else:
                    data[section][key] = value
    with pytest.raises(ConfigError) as info:
        RosbagConfig.from_dict(data, source="topics.toml")
    assert str(info.value).startswith("topics.toml: ") and message in str(info.value)


def test_a_bool_vacuum_topic_can_mean_the_seal_is_lost() -> None:
    from suction_data.rosbag.config import VacuumRule

    assert VacuumRule().held(True) and not VacuumRule().held(False)
    lost = VacuumRule(held_if="below")  # a normally closed switch, or a "vacuum_lost" topic
    assert not lost.held(True) and lost.held(False)


def test_a_config_that_is_not_text_is_a_clear_error(tmp_path: Path) -> None:
    (tmp_path / "bag.mcap").write_bytes(b"\x89MCAP0\r\n\xff\xfe")
    with pytest.raises(ConfigError, match="not a text file"):
        RosbagConfig.from_toml(tmp_path / "bag.mcap")


def test_the_documented_example_config_loads(tmp_path: Path) -> None:
    cfg = RosbagConfig.from_toml(ROOT / "docs" / "examples" / "rosbag-topics.toml")
    assert cfg.topics.colour == "/camera/camera/color/image_raw" and cfg.episode.robot
    bad = tmp_path / "bad.toml"
    bad.write_text("[topics\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML"):
        RosbagConfig.from_toml(bad)
    with pytest.raises(ConfigError, match="cannot read topics config"):
        RosbagConfig.from_toml(tmp_path / "absent.toml")


# -- the command ----------------------------------------------------------------------------------


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    captured = capsys.readouterr()
    return int(exit_info.value.code or 0), captured.out, captured.err


TOML = f"""
version = 1
[topics]
colour = "{COLOUR}"
depth = "{DEPTH}"
camera_info = "{INFO}"
vacuum = "{VACUUM}"
pick = "{PICK}"
[episode]
robot = "ur5e"
camera = "realsense-d435"
object_set = "parcels-15"
bin_roi = [20, 20, 140, 110]
"""


def test_cli_imports_and_reports_skipped_picks(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_messy_bag(tmp_path / "messy.mcap")
    (tmp_path / "topics.toml").write_text(TOML)
    args = [
        "import-rosbag",
        str(tmp_path / "messy.mcap"),
        "--config",
        str(tmp_path / "topics.toml"),
        "--out",
        str(tmp_path / "eps"),
    ]
    code, out, err = run(args, capsys)
    assert code == 0
    assert "imported 2 of 6 picks (1 held) into 1 episode(s); skipped 4:" in out
    assert f"{tmp_path / 'eps' / 'messy-000.mcap'}  2 attempts" in out
    assert "skipped pick 1: colour and depth stamps further apart" in err
    assert err.count("skipped pick") == 4
    code, out, err = run([*args, "--strict", "--overwrite"], capsys)
    assert code == 1 and out == ""
    assert err.strip().splitlines()[-1].startswith("error: ") and "Traceback" not in err
    (tmp_path / "wrong.toml").write_text(TOML.replace(DEPTH, "/camera/depth/image_rect_raw"))
    code, out, err = run(
        [*args[:2], "--config", str(tmp_path / "wrong.toml"), "--out", str(tmp_path / "x")], capsys
    )
    assert (
        code == 1
        and "error: " in err
        and "topic /camera/depth/image_rect_raw ([topics] depth) is not in the bag" in err
    )
    assert len([ln for ln in err.splitlines() if ln.startswith("error")]) == 1
    (tmp_path / "typo.toml").write_text(TOML.replace("object_set", "objects"))
    code, _, err = run(
        [*args[:2], "--config", str(tmp_path / "typo.toml"), "--out", str(tmp_path / "x")], capsys
    )
    assert code == 1 and "unknown key(s) in [episode]: 'objects' (did you mean 'object_set'?)" in err


# -- end to end: a recorded bin, imported, built into a dataset, trained on ---------------------


def write_scene_bag(path: Path, picks_per_scene: int, scenes: int, seed: int) -> list[bool]:
    """Synthetic bins (boxes, 640x480) as a camera would record them; the vacuum follows the
    synthetic seal rule, so the labels are learnable. Scenes are 30 s apart (the bin refilled)."""
    rng = np.random.default_rng(seed)
    held_all: list[bool] = []
    margin = 24
    with bag_file(path) as bag:
        for scene in range(scenes):
            rgb, depth_m, ids = synthetic_scene(rng)
            depth_mm = np.rint(depth_m * 1000).astype(np.uint16)
            vs, us = np.nonzero(ids[margin:-margin, margin:-margin])
            for i in range(picks_per_scene):
                t = T0 + (scene * 30 + i * 2 + 1) * S
                k = int(rng.integers(len(us)))
                u, v = int(us[k]) + margin, int(vs[k]) + margin
                held, _, _ = synthetic_label(depth_m, ids, u, v)
                bag.frame(t - 100_000_000, rgb, depth_mm, INTRINSICS)
                bag.pick(t, INTRINSICS.deproject(u, v, float(depth_m[v, u])))
                bag.vacuum(t + 300_000_000, True)
                bag.vacuum(t + 1_000_000_000, held)
                held_all.append(held)
    return held_all


def test_end_to_end_bag_to_dataset_to_trained_model(tmp_path: Path) -> None:
    from suction_train.config import preset
    from suction_train.train import train

    held = write_scene_bag(tmp_path / "bins.mcap", picks_per_scene=8, scenes=4, seed=21)
    cfg = config(episode={"bin_roi": list(BIN_BOX)}, split={"gap_s": 10.0})
    report = import_rosbag(tmp_path / "bins.mcap", cfg, tmp_path / "episodes")
    assert report.imported == 32 and report.held == sum(held) and report.attempts_per_episode == [8] * 4
    with EpisodeReader(report.episodes[0]) as reader:
        first = next(iter(reader))
    assert first.frame.intrinsics.width == 640 and reader.meta.bin_roi == PixelBox(*BIN_BOX)

    built = build_dataset(report.episodes, tmp_path / "dataset", BuildConfig(split_by="attempt"))
    manifest = read_manifest(tmp_path / "dataset")
    counts = manifest["counts"]
    assert built.problems == [] and counts["episodes"] == 4
    assert counts["attempts_used"] == 32
    assert manifest["class_balance"]["all"]["before_relabel"]["positive"] == sum(held)
    assert all(e["source"] == "real" and e["robot"] == "ur5e" for e in manifest["episodes"])
    assert sum(s["fre_frames"] for s in counts["per_split"].values()) == 32
    assert counts["per_split"]["train"]["sgpa_rows"] > 0 and counts["per_split"]["val"]["sgpa_rows"] > 0

    # Pooled with a simulator's dataset and taken apart again by provenance.
    sim = [write_synthetic_episode(tmp_path / f"sim{i}.mcap", 4, seed=i) for i in range(2)]
    build_dataset(sim, tmp_path / "sim", BuildConfig(split_by="attempt"))
    merge_datasets([tmp_path / "dataset", tmp_path / "sim"], tmp_path / "pooled")
    pooled = read_manifest(tmp_path / "pooled")
    assert {g["source"] for g in pooled["provenance"]} == {"real", "sim"}
    filter_dataset(tmp_path / "pooled", tmp_path / "real", DatasetFilter(sources=("real",)))
    assert read_manifest(tmp_path / "real")["counts"] == counts

    result = train(tmp_path / "dataset", tmp_path / "run", preset("smoke", "sgpa"), preset="smoke")
    assert result.complete
    lines = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert len(lines) == 2 and all(
        np.isfinite(ln["train_loss"]) and np.isfinite(ln["val_loss"]) for ln in lines
    )
    assert (tmp_path / "run" / "model.safetensors").exists()
