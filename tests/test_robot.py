"""The robot side as an interface: a fake cell drives the loop, replays reproduce recordings."""

from __future__ import annotations

import json
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cli.main import main
from sim_collect.collector import CollectConfig, LoopConfig, collect, collect_cell
from sim_collect.playback import ReplayCell, replay
from sim_collect.policies import RandomPolicy
from sim_collect.robot import NOT_HELD, EpisodeInfo, PickReport, PickTarget, RobotError
from sim_collect.scene import SceneConfig
from suction_data.episode import (
    EpisodeWriter,
    Frame,
    PickAction,
    SuctionCup,
    VacuumReading,
    read_episode,
    summarize,
)
from suction_data.episode.format import TOPIC_SIM_TRUTH
from suction_data.episode.records import DepthImage
from suction_data.errors import (
    ConfigError,
    EpisodeError,
    NotAnEpisodeError,
    SuctionError,
    TruncatedEpisodeWarning,
)
from suction_data.geometry import PixelBox
from suction_data.synthetic import (
    BIN_BOX,
    EPOCH_NS,
    EXTRINSICS,
    FLOOR_M,
    INTRINSICS,
    synthetic_attempts,
    synthetic_label,
    synthetic_meta,
    synthetic_scene,
    write_synthetic_episode,
)

CREATED = "2026-01-01T00:00:00+00:00"


# -- a robot cell that is nothing but the interface ----------------------------------------------


class FakeBin:
    """Synthetic boxes on a bin floor, and a clock: what the fake camera, arm and vacuum share."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rgb, self.depth, self.ids = synthetic_scene(rng, n_boxes=6)
        self.clock = EPOCH_NS


class FakeCamera:
    def __init__(self, cell: FakeCell) -> None:
        self.cell = cell

    def capture(self) -> Frame:
        b = self.cell.bin
        b.clock += 30_000_000
        return Frame(b.rgb.copy(), DepthImage.from_metres(b.depth), INTRINSICS, EXTRINSICS, b.clock)


class FakeArm:
    def __init__(self, cell: FakeCell) -> None:
        self.cell = cell
        self.targets: list[PickTarget] = []
        self.placed: list[bool] = []
        self.held = False

    def pick(self, target: PickTarget) -> PickReport:
        b = self.cell.bin
        self.targets.append(target)
        b.clock += 1_500_000_000
        self.held, _, _ = synthetic_label(b.depth, b.ids, *target.pixel)
        return PickReport(target.point)

    def place(self, held: bool) -> None:
        self.placed.append(held)
        if held:  # the box leaves the bin
            b = self.cell.bin
            u, v = self.targets[-1].pixel
            gone = b.ids == b.ids[v, u]
            b.depth[gone], b.ids[gone], b.rgb[gone] = FLOOR_M, 0, (150, 140, 120)


class FakeVacuum:
    def __init__(self, cell: FakeCell) -> None:
        self.cell = cell

    def read(self) -> VacuumReading:
        held = self.cell.arm.held
        return VacuumReading(held, 55.0 if held else 2.0, stamp_ns=self.cell.bin.clock)


class FakeCell:
    """A real-robot cell in memory: no simulator, no ground truth, episodes it cannot repeat."""

    repeatable = False
    truth = None

    def __init__(self, episodes: int = 2) -> None:
        self.episodes = episodes
        self.camera, self.arm, self.vacuum = FakeCamera(self), FakeArm(self), FakeVacuum(self)
        self.began: list[int] = []

    def begin_episode(self, index: int, rng: np.random.Generator) -> EpisodeInfo | None:
        if index >= self.episodes:
            return None
        self.began.append(index)
        self.bin = FakeBin(rng)  # the operator refills the bin
        return EpisodeInfo(source="real", robot="fake-ur5", camera="fake-d435", object_set="boxes",
                           cup=SuctionCup(20.0, 60.0), bin_roi=PixelBox(*BIN_BOX), lab="test-lab",
                           operator="pytest", extra={"gripper": "fake-bellows", "policy": "ignored"})  # fmt: skip

    def bin_empty(self) -> bool:
        return not (self.bin.ids > 0).any()

    def now_ns(self) -> int:
        return self.bin.clock + 5_000_000


def test_a_fake_cell_drives_the_loop(tmp_path):
    cell = FakeCell(episodes=5)
    result = collect_cell(cell, RandomPolicy(), LoopConfig(out=tmp_path, picks=10, rearrange_every=5, seed=3,
                                                           created=CREATED))  # fmt: skip
    assert result.picks == 10 and len(result.episodes) == 2 and cell.began == [0, 1]
    attempts = [a for path in result.episodes for a in read_episode(path).attempts]
    assert [a.vacuum.held for a in attempts] == cell.arm.placed
    assert result.successes == sum(cell.arm.placed)
    assert result.outcomes["held"] + result.outcomes[NOT_HELD] == 10
    for a, target in zip(attempts, cell.arm.targets, strict=True):
        assert a.sim is None and a.action.pixel == target.pixel and a.action.point == target.point
        assert a.frame.stamp_ns < a.action.stamp_ns < a.vacuum.stamp_ns  # the cell's clock
        # The target in the world: the camera looks straight down from 0.8 m onto the floor at z = 0.
        assert target.world_point[2] == pytest.approx(FLOOR_M - target.point[2], abs=1e-6)
        assert target.world_normal[2] > 0.9
    ep = read_episode(result.episodes[0])
    meta = ep.meta
    assert (meta.source, meta.robot, meta.lab, meta.seed, meta.created) == (
        "real",
        "fake-ur5",
        "test-lab",
        None,
        CREATED,
    )
    assert meta.extra["gripper"] == "fake-bellows" and meta.extra["policy"] == "random"  # the loop's key wins
    assert meta.extra["planned_attempts"] == "5"
    summary = summarize(result.episodes[0])
    assert summary.source == "real" and TOPIC_SIM_TRUTH not in summary.channels
    stored = json.loads((tmp_path / "collection.json").read_text())["config"]
    assert stored == {"picks": 10, "seed": 3, "rearrange_every": 5, "policy": "random"}


def test_a_real_cell_keeps_a_cut_episode_on_resume(tmp_path):
    collect_cell(
        FakeCell(), RandomPolicy(), LoopConfig(out=tmp_path, picks=6, rearrange_every=3, created=CREATED)
    )
    second = tmp_path / "episode-00001.mcap"
    data = second.read_bytes()
    second.write_bytes(data[: len(data) * 2 // 3])  # the robot PC lost power
    cut = second.read_bytes()
    cell = FakeCell(episodes=5)
    with pytest.warns(TruncatedEpisodeWarning):
        result = collect_cell(cell, RandomPolicy(), LoopConfig(out=tmp_path, picks=6, rearrange_every=3,
                                                               created=CREATED, resume=True))  # fmt: skip
    assert second.read_bytes() == cut  # real attempts are never thrown away
    kept = result.resumed_picks
    assert 3 <= kept < 6 and cell.began == [2]  # the bin goes on as a new episode
    assert result.picks == 6
    with pytest.raises(ConfigError, match="seed"):
        collect_cell(FakeCell(), RandomPolicy(), LoopConfig(out=tmp_path, picks=6, rearrange_every=3, seed=1,
                                                            resume=True))  # fmt: skip


def test_a_real_episode_cut_before_its_first_attempt_is_collected_again(tmp_path):
    collect_cell(
        FakeCell(), RandomPolicy(), LoopConfig(out=tmp_path, picks=6, rearrange_every=3, created=CREATED)
    )
    second = tmp_path / "episode-00001.mcap"
    data = second.read_bytes()
    # The largest cut (in hundredths) that holds the header and no attempt.
    counts = [_attempts_in(tmp_path / "probe.mcap", data[: len(data) * i // 100]) for i in range(1, 60, 2)]
    cut = data[: len(data) * (1 + 2 * max(i for i, c in enumerate(counts) if c == 0)) // 100]
    second.write_bytes(cut)
    cell = FakeCell(episodes=5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedEpisodeWarning)
        result = collect_cell(cell, RandomPolicy(), LoopConfig(out=tmp_path, picks=6, rearrange_every=3,
                                                               created=CREATED, resume=True))  # fmt: skip
    assert result.resumed_picks == 3 and result.picks == 6 and cell.began == [1]
    assert len(read_episode(second).attempts) == 3


def test_a_real_episode_that_found_the_bin_empty_is_kept_on_resume(tmp_path):
    class EmptySecondBin(FakeCell):
        def begin_episode(self, index, rng):
            info = super().begin_episode(index, rng)
            if index == 1:
                self.bin.ids[:] = 0  # the operator forgot to refill it
            return info

    config = LoopConfig(out=tmp_path, picks=7, rearrange_every=3, created=CREATED)
    first = collect_cell(EmptySecondBin(episodes=4), RandomPolicy(), config)
    assert len(read_episode(tmp_path / "episode-00001.mcap").attempts) == 0
    cell = EmptySecondBin(episodes=4)
    again = collect_cell(cell, RandomPolicy(), replace(config, resume=True))
    assert cell.began == [] and again.picks == first.picks  # nothing collected twice


def _attempts_in(path, data):
    path.write_bytes(data)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", TruncatedEpisodeWarning)
            return len(read_episode(path).attempts)
    except SuctionError:
        return None


def test_cell_contract_errors(tmp_path):
    with pytest.raises(ConfigError, match=r"lacks .*now_ns"):
        collect_cell(object(), RandomPolicy(), LoopConfig(out=tmp_path / "a", picks=1))  # type: ignore[arg-type]

    class SimulatedWithoutTruth(FakeCell):
        def begin_episode(self, index, rng):
            info = super().begin_episode(index, rng)
            return None if info is None else replace(info, source="sim")

    with pytest.raises(RobotError, match="ground truth"):
        collect_cell(SimulatedWithoutTruth(), RandomPolicy(), LoopConfig(out=tmp_path / "b", picks=1))

    def outside(frame, roi, rng):
        return PickAction(pixel=(frame.intrinsics.width, 0), point=(0.0, 0.0, 1.0))

    with pytest.raises(RobotError, match="outside the image"):
        collect_cell(FakeCell(), outside, LoopConfig(out=tmp_path / "c", picks=1))


# -- replays -----------------------------------------------------------------------------------------


def write_real_episode(path: Path, attempts: int = 6, seed: int = 0) -> Path:
    """A 'real' recording: frames, picks and vacuum readings only, stamped as the episode-format
    page's example is (the action and the reading at the frame's time)."""
    meta = replace(synthetic_meta(seed), source="real", seed=None, robot="ur5e", camera="realsense-d435",
                   lab="kbe", operator="mh")  # fmt: skip
    with EpisodeWriter(path, meta) as writer:
        for a in synthetic_attempts(np.random.default_rng(seed), attempts, rearrange_every=3):
            writer.write(replace(a, action=replace(a.action, stamp_ns=0), vacuum=replace(a.vacuum, stamp_ns=0),
                                 sim=None))  # fmt: skip
    return path


def assert_same_attempts(original: Path, replayed: Path) -> None:
    a, b = read_episode(original), read_episode(replayed)
    assert len(a.attempts) == len(b.attempts) > 0
    assert all(x == y for x, y in zip(a.attempts, b.attempts, strict=True))
    for key in ("source", "robot", "camera", "object_set", "cup", "bin_roi", "lab", "operator", "seed"):
        assert getattr(a.meta, key) == getattr(b.meta, key), key
    assert b.meta.extra["replay_of"] == original.name and b.meta.extra["policy"] == "replay"


def test_replay_reproduces_real_and_simulated_recordings(tmp_path):
    real = write_real_episode(tmp_path / "real.mcap")
    synthetic = write_synthetic_episode(tmp_path / "synthetic.mcap", attempts=5, seed=1)
    sim = collect(CollectConfig(out=tmp_path / "sim", picks=3, objects="primitives", seed=7, rearrange_every=3,
                                created=CREATED, scene=SceneConfig(objects=(5, 6)))).episodes[0]  # fmt: skip
    result = replay([real, synthetic, sim], tmp_path / "replayed", created=CREATED)
    out = sorted((tmp_path / "replayed").glob("*.mcap"))
    assert result.unanswered == 0 and result.picks == 6 + 5 + 3 and len(out) == 3
    for original, replayed in zip((real, synthetic, sim), out, strict=True):
        assert_same_attempts(original, replayed)
    assert read_episode(out[0]).meta.source == "real" and read_episode(out[2]).attempts[0].sim is not None
    # Replaying again is deterministic, and resume keeps what is done.
    again = replay([real, synthetic, sim], tmp_path / "again", created=CREATED)
    assert [p.read_bytes() for p in again.episodes] == [p.read_bytes() for p in out]
    resumed = replay([real, synthetic, sim], tmp_path / "again", created=CREATED, resume=True)
    assert resumed.resumed_picks == 14
    with pytest.raises(ConfigError, match="tolerance_px"):
        replay([real, synthetic, sim], tmp_path / "again", tolerance_px=2, resume=True)


def _shifted_policy(recording: Path, du: int, dv: int):
    """A policy that picks near, not at, the recorded pixel (found by the frame's stamp)."""
    recorded = {a.frame.stamp_ns: a.action for a in read_episode(recording).attempts}

    def near(frame, roi, rng):
        u, v = recorded[frame.stamp_ns].pixel
        return PickAction(
            pixel=(u + du, v + dv), point=(0.0, 0.0, 0.7), policy="greedy", scores={"sgpa": 0.8}
        )

    return near


def test_replay_answers_another_policy_only_near_the_recorded_pick(tmp_path):
    real = write_real_episode(tmp_path / "real.mcap", attempts=4)
    recorded = read_episode(real).attempts
    far = replay([real], tmp_path / "far", policy=_shifted_policy(real, 3, 4), tolerance_px=4.9)
    assert far.picks == 0 and far.unanswered == 4 and len(read_episode(far.episodes[0]).attempts) == 0
    near = replay([real], tmp_path / "near", policy=_shifted_policy(real, 3, 4), tolerance_px=5)
    assert near.picks == 4 and near.unanswered == 0
    for a, r in zip(read_episode(near.episodes[0]).attempts, recorded, strict=True):
        assert a.action.pixel == (r.action.pixel[0] + 3, r.action.pixel[1] + 4)
        assert a.action.policy == "greedy" and a.action.scores == {"sgpa": 0.8}
        assert a.action.point == r.action.point  # where the recorded cup went down
        assert a.vacuum == r.vacuum and a.frame == r.frame


def test_the_loop_runs_a_policy_on_real_recordings(tmp_path):
    real = write_real_episode(tmp_path / "real.mcap", attempts=6)
    result = replay([real], tmp_path / "out", policy="heuristic", tolerance_px=1000)
    assert result.picks == 6 and result.unanswered == 0
    ep = read_episode(result.episodes[0])
    assert ep.meta.source == "real" and {a.action.policy for a in ep.attempts} == {"heuristic"}
    assert [a.vacuum for a in ep.attempts] == [a.vacuum for a in read_episode(real).attempts]


def test_replay_refuses_bad_input(tmp_path):
    with pytest.raises(RobotError, match="nothing to replay"):
        replay([], tmp_path / "out")
    text = tmp_path / "notes.mcap"
    text.write_text("not an episode")
    with pytest.raises(NotAnEpisodeError):
        replay([text], tmp_path / "out")
    with pytest.raises(EpisodeError, match="cannot open"):
        replay([tmp_path / "missing.mcap"], tmp_path / "out")
    real = write_real_episode(tmp_path / "real.mcap", attempts=2)
    with pytest.raises(ConfigError, match="tolerance_px"):
        ReplayCell([real], tolerance_px=-1)
    with pytest.raises(ConfigError, match="unknown policy"):
        replay([real], tmp_path / "out", policy="psychic")
    # A recording cut before its first attempt is refused, not replayed into an empty episode;
    # one cut later warns once (counting it does not warn again).
    whole = real.read_bytes()
    head, cut = tmp_path / "head.mcap", tmp_path / "cut.mcap"
    head.write_bytes(whole[: len(whole) // 8])
    with pytest.raises(RobotError, match=r"nothing to replay in head\.mcap: no complete attempt"):
        replay([real, head], tmp_path / "out")
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").glob("*.mcap"))
    cut.write_bytes(whole[: len(whole) * 3 // 4])
    with pytest.warns(TruncatedEpisodeWarning) as caught:
        result = replay([cut], tmp_path / "cut-out")
    assert len([w for w in caught if issubclass(w.category, TruncatedEpisodeWarning)]) == 1
    assert result.picks == 1


def test_replay_cli(tmp_path, capsys):
    real = write_real_episode(tmp_path / "rec" / "real.mcap", attempts=3)
    with pytest.raises(SystemExit) as done:
        main(["replay", str(real.parent), "--out", str(tmp_path / "out"), "--created", CREATED])
    assert done.value.code in (0, None)
    assert "replayed 3 attempts of 1 recordings into 1 episodes" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["replay", str(real), "--out", str(tmp_path / "near"), "--policy", "random"])
    assert "unanswered (farther than 0 px" in capsys.readouterr().out
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n garbage")
    with pytest.raises(SystemExit) as failed:
        main(["replay", str(bad), "--out", str(tmp_path / "x")])
    assert failed.value.code == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[-1].startswith("error: ") and "Traceback" not in "\n".join(lines)


def test_errors_are_suction_errors():
    assert issubclass(RobotError, SuctionError)
