"""The collector: reproducible episodes, resume after a cut, early errors, workers."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest

from helpers import cube_stl
from sim_collect import seal
from sim_collect.collector import (
    COLLECTION_FILE,
    CollectConfig,
    collect,
    episode_finished,
    plan_wave,
    worker_budget,
)
from sim_collect.cup import CupConfig
from sim_collect.errors import CatalogError, SimulationError
from sim_collect.policies import FlattestPolicy, RandomPolicy
from sim_collect.probe import ProbeConfig
from sim_collect.scene import SceneConfig
from sim_collect.seal import SealParams
from suction_data.episode import read_episode
from suction_data.errors import ConfigError, SuctionError
from suction_loop.policies import MixedPolicy

CREATED = "2026-01-01T00:00:00+00:00"


def small(out: Path, **kw) -> CollectConfig:
    base = dict(out=out, picks=8, objects="primitives", seed=7, rearrange_every=4, created=CREATED,
                scene=SceneConfig(objects=(5, 6)))  # fmt: skip
    base.update(kw)
    return CollectConfig(**base)


def files(folder: Path) -> dict[str, bytes]:
    return {f.name: f.read_bytes() for f in sorted(folder.glob("*.mcap"))}


def test_same_seed_gives_bit_identical_episodes(tmp_path):
    a = collect(small(tmp_path / "a"))
    b = collect(small(tmp_path / "b"))
    assert (a.picks, a.successes, a.outcomes) == (b.picks, b.successes, b.outcomes)
    fa, fb = files(tmp_path / "a"), files(tmp_path / "b")
    assert a.picks == 8 and len(fa) == 2
    assert fa == fb
    c = collect(small(tmp_path / "c", seed=8))
    assert files(tmp_path / "c") != fa
    assert sum(c.outcomes.values()) == c.picks


def test_episode_contents(tmp_path):
    result = collect(small(tmp_path))
    ep = read_episode(result.episodes[0])
    assert ep.report.complete
    meta = ep.meta
    assert meta.source == "sim" and meta.camera == "d435-overhead" and meta.object_set == "primitives"
    assert meta.created == CREATED and meta.seed == 7 and meta.extra["planned_attempts"] == "4"
    assert meta.bin_roi is not None and 250 <= meta.bin_roi.width <= 350 and 150 <= meta.bin_roi.height <= 250
    stamps = [a.frame.stamp_ns for a in ep.attempts]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)  # the sim clock moves on
    for a in ep.attempts:
        assert a.sim is not None and a.sim.outcome in seal.OUTCOMES
        assert a.vacuum.held == (a.sim.outcome == seal.HELD)
        assert meta.bin_roi.contains(*a.action.pixel)
        assert a.action.point[2] > 0.8  # metres in front of the camera: the bin, not the lens
        assert a.frame.depth.data.dtype.name == "uint16"
    assert result.successes == sum(a.vacuum.held for e in result.episodes for a in read_episode(e).attempts)


def test_an_episode_its_policy_ended_is_finished_on_resume(tmp_path):
    # A detector that declines (or a policy that sees nothing) ends an episode early; a resume must
    # keep it rather than decide its picks again.
    from sim_collect.policies import RandomPolicy

    class EveryOther:
        def __init__(self) -> None:
            self.calls, self.inner = 0, RandomPolicy()

        def __call__(self, frame, roi, rng):
            self.calls += 1
            return None if self.calls % 2 == 0 else self.inner(frame, roi, rng)

    def never(frame, roi, rng):
        raise AssertionError("a kept episode was decided again")

    out = tmp_path / "run"
    first = collect(small(out, picks=4, rearrange_every=2), policy=EveryOther())
    assert len(first.episodes) == 4 and all(episode_finished(e) == 1 for e in first.episodes)
    again = collect(small(out, picks=4, rearrange_every=2, resume=True), policy=never)
    assert again.resumed_picks == 4
    (out / "episode-00002.ended.json").unlink()  # without the record, it is collected again
    assert episode_finished(out / "episode-00002.mcap") is None


def test_resume_recollects_a_cut_episode_and_keeps_finished_ones(tmp_path):
    out = tmp_path / "run"
    collect(small(out))
    reference = files(out)
    first, second = sorted(out.glob("*.mcap"))
    data = second.read_bytes()
    second.write_bytes(data[: len(data) // 2])  # killed in the middle of episode 1
    assert episode_finished(second) is None
    assert episode_finished(first) == 4
    mtime = first.stat().st_mtime_ns
    result = collect(small(out, resume=True))
    assert files(out) == reference
    assert first.stat().st_mtime_ns == mtime  # the finished episode was kept, not redone
    assert result.resumed_picks == 4 and result.picks == 8


def test_resume_refuses_other_options(tmp_path):
    out = tmp_path / "run"
    collect(small(out, picks=4))
    with pytest.raises(ConfigError, match="seed"):
        collect(small(out, picks=4, seed=9, resume=True))
    with pytest.raises(ConfigError, match="already holds a collection"):
        collect(small(out, picks=4))
    manifest = json.loads((out / COLLECTION_FILE).read_text())
    assert manifest["config"]["seed"] == 7 and manifest["created"] == CREATED


def test_resume_keeps_one_seal_surface_and_reads_older_collections_as_collision(tmp_path):
    out = tmp_path / "run"
    collision = CupConfig(seal=SealParams(surface="collision"))
    collect(small(out, picks=4))
    with pytest.raises(ConfigError, match=r"visual surface .* not the collision one"):
        collect(small(out, picks=4, cup=collision, resume=True))
    episode = read_episode(sorted(out.glob("*.mcap"))[0])
    assert json.loads(episode.meta.extra["seal_params"])["surface"] == "visual"
    # A collection from before the option has no surface: its lip was probed on collision shapes.
    manifest = json.loads((out / COLLECTION_FILE).read_text())
    del manifest["config"]["cup"]["seal"]["surface"]
    (out / COLLECTION_FILE).write_text(json.dumps(manifest))
    with pytest.raises(ConfigError, match=r"collision surface .* --seal-surface collision"):
        collect(small(out, picks=4, resume=True))
    assert collect(small(out, picks=4, cup=collision, resume=True)).resumed_picks == 4


def test_resume_refuses_another_depth_unit_or_changed_catalog_files(tmp_path):
    # The stored identity once lacked the robot, the depth unit and the catalog's files, so a
    # resume could mix millimetres with metres, or objects of two masses, in one collection.
    lab = tmp_path / "lab"
    lab.mkdir()
    cube_stl(lab / "block.stl", 50.0)
    (lab / "catalog.json").write_text(json.dumps({"defaults": {"scale": 0.001, "mass": 0.2}}))
    out = tmp_path / "run"
    base = dict(picks=2, objects=str(lab), rearrange_every=2, cache_dir=tmp_path / "cache",
                scene=SceneConfig(objects=(2, 3)))  # fmt: skip
    collect(small(out, **base))
    with pytest.raises(ConfigError, match="depth_unit"):
        collect(small(out, **base, depth_unit="m", resume=True))
    with pytest.raises(ConfigError, match="robot"):
        collect(small(out, **base, robot="ur5e", resume=True))
    (lab / "catalog.json").write_text(json.dumps({"defaults": {"scale": 0.001, "mass": 0.5}}))
    with pytest.raises(ConfigError, match=r"object catalog .* changed"):
        collect(small(out, **base, resume=True))
    (lab / "catalog.json").write_text(json.dumps({"defaults": {"scale": 0.001, "mass": 0.2}}))
    assert collect(small(out, **base, resume=True)).resumed_picks == 2
    # A collection made before these keys were recorded used the defaults, and still resumes.
    manifest = json.loads((out / COLLECTION_FILE).read_text())
    for key in ("robot", "depth_unit", "catalog_sha256"):
        del manifest["config"][key]
    (out / COLLECTION_FILE).write_text(json.dumps(manifest))
    assert collect(small(out, **base, resume=True)).resumed_picks == 2
    with pytest.raises(ConfigError, match="depth_unit"):
        collect(small(out, **base, depth_unit="m", resume=True))
    # Such a collection made in metres: its episodes say so.
    metres = tmp_path / "metres"
    collect(small(metres, **base, depth_unit="m"))
    manifest = json.loads((metres / COLLECTION_FILE).read_text())
    for key in ("robot", "depth_unit", "catalog_sha256"):
        del manifest["config"][key]
    (metres / COLLECTION_FILE).write_text(json.dumps(manifest))
    assert collect(small(metres, **base, depth_unit="m", resume=True)).resumed_picks == 2
    with pytest.raises(ConfigError, match="depth_unit"):
        collect(small(metres, **base, resume=True))
    # Files the catalog does not load (notes, a git folder, episodes written into it) do not count.
    (lab / "notes.txt").write_text("mugs from the kitchen")
    (lab / ".git").mkdir()
    (lab / ".git" / "index").write_bytes(b"\0" * 8)
    assert collect(small(out, **base, resume=True)).resumed_picks == 2


@pytest.mark.parametrize(
    ("kw", "error", "match"),
    [
        ({"objects": "no-such-catalog"}, CatalogError, "unknown object catalog"),
        ({"camera": "kinect"}, ConfigError, "unknown camera preset"),
        ({"policy": "psychic"}, ConfigError, "unknown policy"),
        ({"picks": 0}, ConfigError, "picks"),
        ({"created": "yesterday"}, ConfigError, "ISO 8601"),
    ],
)
def test_bad_input_fails_before_simulating(tmp_path, kw, error, match):
    with pytest.raises(error, match=match):
        collect(small(tmp_path / "x", **kw))
    assert not list((tmp_path / "x").glob("*.mcap")) if (tmp_path / "x").exists() else True


def test_a_learned_policy_is_any_callable(tmp_path):
    calls = []

    def centre_policy(frame, roi, rng):
        from sim_collect.policies import RandomPolicy

        action = RandomPolicy()(frame, roi, rng)
        calls.append(action)
        return (
            None
            if action is None
            else type(action)(
                pixel=action.pixel,
                point=action.point,
                policy="greedy",
                model_id="test-model",
                scores={"sgpa": 0.9},
            )
        )

    result = collect(small(tmp_path, picks=3, rearrange_every=3), policy=centre_policy)
    ep = read_episode(result.episodes[0])
    assert len(calls) == 3 and all(a.action.policy == "greedy" for a in ep.attempts)
    assert ep.attempts[0].action.model_id == "test-model" and ep.attempts[0].action.scores == {"sgpa": 0.9}


def test_policy_that_sees_nothing_ends_the_episode(tmp_path):
    result = collect(small(tmp_path, picks=2, rearrange_every=2), policy=lambda frame, roi, rng: None)
    assert result.picks == 0


def test_worker_budgets_add_up():
    assert [worker_budget(10, 3, w) for w in range(3)] == [4, 3, 3]


def test_two_workers_write_separate_episodes(tmp_path):
    result = collect(small(tmp_path, picks=8, workers=2))
    names = sorted(f.name for f in tmp_path.glob("*.mcap"))
    assert names == ["episode-00000.mcap", "episode-00001.mcap"]  # one arrangement per worker
    assert result.picks == 8
    # Episode 0 is the same whoever plays it and however many picks follow it.
    one = collect(small(tmp_path / "one", picks=4))
    assert (tmp_path / "episode-00000.mcap").read_bytes() == one.episodes[0].read_bytes()


def test_waves_plan_the_picks_without_the_workers():
    assert plan_wave(10, 4, 0, 0) == [(0, 4, 0), (1, 4, 4), (2, 2, 8)]
    assert plan_wave(3, 4, 5, 7) == [(5, 3, 7)]


def _greedy_after_four(n: int) -> float:
    return 1.0 if n >= 4 else 0.0


def test_any_number_of_workers_writes_the_same_episodes(tmp_path):
    # Small bins that a probe-picking policy empties: episodes end early, so the shortfall is
    # planned as a second and third wave, whose episodes must not depend on who played the first.
    kw = dict(picks=9, rearrange_every=4, scene=SceneConfig(objects=(2, 3)), policy="probe-oracle",
              probes=ProbeConfig(points=24))  # fmt: skip
    results = {w: collect(small(tmp_path / f"w{w}", workers=w, **kw)) for w in (1, 2, 3)}
    one = files(tmp_path / "w1")
    assert len(one) > 3  # more episodes than the first wave's three: a bin was emptied early
    assert files(tmp_path / "w2") == one and files(tmp_path / "w3") == one
    assert {r.picks for r in results.values()} == {9}
    # A policy that counts the collection's picks (the loop's greedy schedule) too: it is told
    # each episode's planned first pick, whichever worker plays it.
    mixed = MixedPolicy(FlattestPolicy(), RandomPolicy(), _greedy_after_four)
    for w in (1, 2):
        collect(small(tmp_path / f"m{w}", workers=w, picks=10, rearrange_every=3), policy=mixed)
    assert files(tmp_path / "m2") == files(tmp_path / "m1")
    kinds = {a.action.policy for p in sorted((tmp_path / "m1").glob("*.mcap")) for a in read_episode(p).attempts}
    assert len(kinds) == 2  # both the exploring and the greedy policy picked
    # And a collection started with one number of workers resumes with another.
    (tmp_path / "w3" / "episode-00001.mcap").unlink()
    collect(small(tmp_path / "w3", workers=2, resume=True, **kw))
    assert files(tmp_path / "w3") == one


def test_a_collection_planned_per_worker_resumes_as_it_was_planned(tmp_path):
    out = tmp_path / "old"
    collect(small(out, picks=7, rearrange_every=3, workers=2))
    before = files(out)
    manifest = json.loads((out / COLLECTION_FILE).read_text())
    del manifest["plan"]  # as format 1.0 wrote it, with the workers in its configuration
    manifest["format_version"], manifest["config"]["workers"] = "1.0", 2
    (out / COLLECTION_FILE).write_text(json.dumps(manifest))
    with pytest.raises(ConfigError, match="with 2 workers"):
        collect(small(out, picks=7, rearrange_every=3, workers=3, resume=True))
    (out / "episode-00002.mcap").unlink()
    result = collect(small(out, picks=7, rearrange_every=3, workers=2, resume=True))
    # Worker 0's share of 4 was episodes 0 (3 picks) and 2 (1): collected again, the same.
    assert files(out) == before and result.picks == 7 and result.resumed_picks == 6


class _Leaves:
    """A policy that ends its worker process with exit code 0 and no word to the collector."""

    def __call__(self, frame, roi, rng):
        os._exit(0)


class _FirstFailsSecondWaits:
    """In the first worker to pick, a refusal; in the other, a marker file written after a while,
    if that worker is still running then."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def __call__(self, frame, roi, rng):
        try:
            (self.folder / "first").touch(exist_ok=False)
        except FileExistsError:
            time.sleep(3.0)
            (self.folder / "still-running").touch()
            return None
        raise ConfigError("this policy refuses")


def test_a_worker_that_exits_without_finishing_is_an_error_not_a_hang(tmp_path):
    with pytest.raises(SimulationError, match=r"worker [01] exited without finishing"):
        collect(small(tmp_path / "out", picks=2, workers=2), policy=_Leaves())


def test_a_worker_error_stops_the_other_workers_at_once(tmp_path):
    with pytest.raises(SuctionError, match="this policy refuses"):
        collect(small(tmp_path / "out", picks=2, workers=2), policy=_FirstFailsSecondWaits(tmp_path))
    # The collector used to wait up to 10 s for each other worker: long enough for the marker.
    time.sleep(5.0)
    assert (tmp_path / "first").exists() and not (tmp_path / "still-running").exists()


def test_errors_are_suction_errors(tmp_path):
    with pytest.raises(SuctionError):
        collect(small(tmp_path, objects=str(tmp_path / "missing")))


def test_region_ground_truth_counts_the_objects_the_policy_saw(tmp_path):
    """A held pick takes its object out of the scene; the region's object pixels must still count
    it, or a region holding only that object would read as an omission."""
    import dataclasses

    from sim_collect.policies import RandomPolicy
    from suction_data.geometry import region_candidates

    def region_policy(frame, roi, rng):
        action = RandomPolicy()(frame, roi, rng)
        if action is None:
            return None
        u, v = action.pixel
        inside = [i for i, r in enumerate(region_candidates(roi)) if r.u0 <= u < r.u1 and r.v0 <= v < r.v1]
        return dataclasses.replace(action, region_index=inside[0] if inside else None)

    result = collect(
        small(tmp_path, picks=16, rearrange_every=16, scene=SceneConfig(objects=(3, 3))), policy=region_policy
    )
    attempts = [a for a in read_episode(result.episodes[0]).attempts if a.action.region_index is not None]
    held = [a for a in attempts if a.vacuum.held]
    assert held, "the scene gave no held pick inside a region"
    assert all(a.sim.values["region_object_pixels"] > 0 for a in held)


def test_avoid_repeats_forgets_a_spot_only_when_the_surface_there_changes() -> None:
    """A failed spot stays excluded after a pick elsewhere changed another part of the bin, and
    is offered again once its own surroundings change."""
    import numpy as np

    from sim_collect.policies import AvoidRepeats
    from suction_data.episode.records import DepthImage, Frame, PickAction
    from suction_data.geometry import PixelBox
    from suction_data.synthetic import EXTRINSICS, INTRINSICS

    preference = [(100, 100), (300, 300), (500, 100)]

    class Stubborn:
        """Always the first preferred pixel not excluded (within 12 px)."""

        accepts_exclude = True
        name = "stubborn"

        def __call__(self, frame, roi, rng, exclude=()):  # type: ignore[no-untyped-def]
            for u, v in preference:
                if all(abs(u - x) > 12 or abs(v - y) > 12 for x, y in exclude):
                    return PickAction(pixel=(u, v), point=(0.0, 0.0, 1.0), normal=(0.0, 0.0, -1.0))
            return None

    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (INTRINSICS.height, INTRINSICS.width, 3), dtype=np.uint8)
    depth = np.full((INTRINSICS.height, INTRINSICS.width), 1.0, np.float32)

    def frame(d: np.ndarray) -> Frame:
        # The colour changes everywhere (a settling pile, a moving shadow): only depth counts.
        shade = np.random.default_rng(int(d.sum()) % 1000).integers(0, 255, rgb.shape, dtype=np.uint8)
        return Frame(shade, DepthImage.from_metres(d), INTRINSICS, EXTRINSICS, 0)

    # One flat depth everywhere is one surface: this test is about spots, not surfaces.
    policy = AvoidRepeats(Stubborn(), surface_failures=None)
    roi = PixelBox(0, 0, INTRINSICS.width, INTRINSICS.height)
    assert policy(frame(depth), roi, rng).pixel == (100, 100)
    assert policy(frame(depth), roi, rng).pixel == (300, 300)  # nothing moved: (100, 100) failed
    elsewhere = depth.copy()
    elsewhere[400:470, 550:630] = 0.9  # a pick far from both spots changed the bin there
    assert policy(frame(elsewhere), roi, rng).pixel == (500, 100)
    assert policy(frame(elsewhere), roi, rng) is None  # every preferred spot failed, all unchanged
    taken = elsewhere.copy()
    taken[85:115, 85:115] = 1.1  # the object under the first spot was taken
    assert policy(frame(taken), roi, rng).pixel == (100, 100)
    with pytest.raises(ConfigError):
        AvoidRepeats(Stubborn(), tolerance_m=0)


def test_avoid_repeats_gives_up_a_surface_after_two_failures_on_it() -> None:
    """Two failures on one smooth surface exclude all of it, however far the next preferred spot
    on it lies from both; another surface stays open."""
    import numpy as np

    from sim_collect.policies import AvoidRepeats
    from suction_data.episode.records import DepthImage, Frame, PickAction
    from suction_data.geometry import PixelBox
    from suction_data.synthetic import EXTRINSICS, INTRINSICS

    h, w = INTRINSICS.height, INTRINSICS.width
    depth = np.full((h, w), 1.1, np.float32)  # the floor
    ramp = (slice(100, 300), slice(100, 300))
    depth[ramp] = 0.85 + 0.001 * np.arange(200, dtype=np.float32)[None, :]  # a tilted face, 5 cm up at most
    depth[100:200, 400:500] = 0.95  # a flat box top, 15 cm above the floor
    on_ramp = [(120, 150), (160, 250), (280, 280)]
    box = (450, 150)

    class Stubborn:
        accepts_exclude = True
        name = "stubborn"

        def __call__(self, frame, roi, rng, exclude=()):  # type: ignore[no-untyped-def]
            for u, v in [*on_ramp, box]:
                if all(abs(u - x) > 12 or abs(v - y) > 12 for x, y in exclude):
                    return PickAction(pixel=(u, v), point=(0.0, 0.0, 1.0), normal=(0.0, 0.0, -1.0))
            return None

    rgb = np.random.default_rng(0).integers(0, 255, (h, w, 3), dtype=np.uint8)
    frame = Frame(rgb, DepthImage.from_metres(depth), INTRINSICS, EXTRINSICS, 0)
    roi, rng = PixelBox(0, 0, w, h), np.random.default_rng(0)
    policy = AvoidRepeats(Stubborn())
    picks = [policy(frame, roi, rng).pixel for _ in range(3)]
    assert picks == [on_ramp[0], on_ramp[1], box]  # the third spot on the ramp is never tried
    spot_only = AvoidRepeats(Stubborn(), surface_failures=None)
    assert [spot_only(frame, roi, rng).pixel for _ in range(3)] == on_ramp
    surface = policy.failed_surfaces(frame.depth.metres(), on_ramp[:2])
    assert surface and all(100 <= u < 300 and 100 <= v < 300 for u, v in surface)
    assert policy.failed_surfaces(frame.depth.metres(), [on_ramp[0], box]) == []  # one failure each


def test_ctrl_c_then_resume_gives_the_uninterrupted_episodes(tmp_path):
    reference = files(collect(small(tmp_path / "ref")).out)

    def stop_at_pick_six(p):
        if p.picks == 6:  # in the middle of the second episode
            raise KeyboardInterrupt

    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        collect(small(out), progress=stop_at_pick_six)
    assert files(out) != reference
    result = collect(small(out, resume=True))
    assert files(out) == reference and result.resumed_picks == 4


def test_a_collection_killed_before_it_wrote_anything_resumes(tmp_path):
    out = tmp_path / "run"
    out.mkdir()  # the folder was made, then the process was killed
    reference = files(collect(small(tmp_path / "ref")).out)
    collect(small(out, resume=True))
    assert files(out) == reference and (out / COLLECTION_FILE).exists()
