"""The self-supervised loop: the schedule, the mixed policy, a smoke run end to end, resume after
a kill at each stage, the report, and evaluation."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from helpers import write_tiny_episode
from suction_data.dataset import BuildConfig
from suction_data.dataset.manifest import sha256_file
from suction_data.settings import apply_sets
from suction_loop.config import LearnConfig, from_toml, learn_preset
from suction_loop.evaluate import make_eval_policy, wilson
from suction_loop.files import LOOP_FILES_VERSION
from suction_loop.learn import (
    _stage,
    _State,
    build_config,
    fre_frame_plan,
    fre_round_data,
    fre_val_config,
    learn,
    prepare_run,
    recent_episodes,
    round_train_config,
)
from suction_loop.policies import MixedPolicy
from suction_loop.report import write_report
from suction_loop.schedule import greedy_probability
from suction_train.checkpoint import load_run
from suction_train.errors import TrainError


def episodes(root: Path) -> dict[str, bytes]:
    """Every episode under ``root``, by its path there."""
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*.mcap"))}


def test_schedule_matches_equation_one() -> None:
    a_e, a_s, a_d = 0.05, 0.8, 2000
    for n in (0, 100, 1000, 5000, 50_000):
        assert greedy_probability(n) == pytest.approx(1 - (a_e + (a_s - a_e) * math.exp(-n / a_d)))
        assert greedy_probability(n, form="printed") == pytest.approx(
            1 - (a_e + (a_s - a_e)) * math.exp(-n / a_d)
        )
    assert greedy_probability(0) == pytest.approx(0.2)
    assert greedy_probability(10**7) == pytest.approx(0.95)  # 5 % exploration for ever
    assert greedy_probability(10**7, form="printed") == pytest.approx(1.0)
    with pytest.raises(TrainError):
        greedy_probability(0, form="typo")


def test_mixed_policy_follows_the_schedule_and_explores_when_greedy_sees_nothing() -> None:
    from suction_data.episode import PickAction

    calls = {"greedy": 0, "explore": 0}

    def greedy(frame, roi, rng):
        calls["greedy"] += 1
        return None if calls["greedy"] % 2 else PickAction(pixel=(1, 1), point=(0, 0, 1), policy="greedy")

    def explore(frame, roi, rng):
        calls["explore"] += 1
        return PickAction(pixel=(2, 2), point=(0, 0, 1), policy="random")

    policy = MixedPolicy(greedy, explore, lambda n: 0.7)
    rng = np.random.default_rng(0)
    actions = [policy(None, None, rng) for _ in range(2000)]  # type: ignore[arg-type]
    share = calls["greedy"] / 2000
    assert 0.66 < share < 0.74 and policy.n == 2000
    assert sum(a.policy == "greedy" for a in actions) == calls["greedy"] // 2
    none_first = MixedPolicy(None, explore, lambda n: 1.0)
    assert none_first(None, None, rng).policy == "random"  # type: ignore[arg-type, union-attr]


def test_a_resumed_collection_repeats_the_schedule_of_an_uninterrupted_one(tmp_path: Path) -> None:
    # The greedy share depends on the pick count: an episode collected again after a kill must
    # see the count it would have seen, not the count at the restart.
    from sim_collect import CollectConfig, RandomPolicy, collect, make_policy

    def policy() -> MixedPolicy:
        return MixedPolicy(make_policy("heuristic"), RandomPolicy(), lambda n: 0.0 if n < 3 else 1.0)

    def run(out: Path, resume: bool) -> None:
        cfg = CollectConfig(out=out, picks=6, objects="primitives", seed=3, rearrange_every=3,
                            created="2026-01-01T00:00:00+00:00", resume=resume)  # fmt: skip
        collect(cfg, policy=policy())

    run(tmp_path / "whole", resume=False)
    run(tmp_path / "cut", resume=False)
    (tmp_path / "cut" / "episode-00001.mcap").unlink()  # killed before its second episode
    run(tmp_path / "cut", resume=True)
    for name in ("episode-00000.mcap", "episode-00001.mcap"):
        assert (tmp_path / "cut" / name).read_bytes() == (tmp_path / "whole" / name).read_bytes(), name


def test_time_left_follows_the_recorded_stages() -> None:
    from cli.console import format_left
    from suction_loop.time_left import time_left

    config = learn_preset("smoke")  # 2 rounds, final tests of 3 picks: two-step twice, random once
    assert time_left(config, {}) is None
    r01 = {"collect": 10, "build": 1, "sgpa": 20, "fre-data": 5, "fre": 8, "test": 6}
    done: dict = {f"r01.{s}": {"seconds": t} for s, t in r01.items()}
    done["r01.test"]["picks"] = 3
    # Round 2 as round 1, SGPA-Net's training twice as long (twice the picks); 9 final picks at 2 s.
    assert time_left(config, done) == pytest.approx(10 + 1 + 40 + 5 + 8 + 6 + 9 * 2)
    done["r02.collect"] = {"seconds": 12}
    done["final.seen.random"] = {"seconds": 1}
    assert time_left(config, done) == pytest.approx(1 + 40 + 5 + 8 + 6 + 6 * 2)
    # Stopped early at the target: the final tests are all that is left.
    assert time_left(config, done, starting="final.seen.two-step") == pytest.approx(6 * 2)
    # With warm starts round 1 trains longer than the rest: no estimate from it alone.
    assert time_left(learn_preset("smoke", ["sgpa.warm_epochs=2"]), done) is None
    assert [format_left(s) for s in (None, 10, 600, 3900)] == [
        "", "about 1 min left", "about 10 min left", "about 1 h 05 min left"
    ]  # fmt: skip


def test_wilson_interval() -> None:
    lo, hi = wilson(93, 100)
    assert lo == pytest.approx(0.8625, abs=1e-3) and hi == pytest.approx(0.9657, abs=1e-3)
    assert wilson(0, 0) == (0.0, 1.0)


def test_failure_table_lists_the_most_failed_first() -> None:
    """Results read back from JSON (written with sorted keys) come in name order; the report's
    failure table still names the objects and outcomes that failed most."""
    from suction_loop.evaluate import PolicyResult, failures_markdown

    r = PolicyResult("two-step", "unseen", 150, 135, 0.9, (0.84, 0.94), 0.0,
                     outcomes={"gap": 3, "held": 135, "not_planar": 2, "shear": 10},
                     failed_objects={"002_master_chef_can": 2, "014_lemon": 1, "017_orange": 1, "036_wood_block": 10})  # fmt: skip
    row = failures_markdown([PolicyResult.from_json(json.loads(json.dumps(r.to_json(), sort_keys=True)))])
    assert "| shear 10, gap 3, not_planar 2 | 036_wood_block 10, 002_master_chef_can 2, 014_lemon 1 |" in row


def test_a_rerun_evaluation_keeps_its_decision_times(tmp_path: Path) -> None:
    # The kept episodes are not decided again, so their times must come from the first run.
    from sim_collect.policies import make_policy
    from suction_loop.evaluate import evaluate_policy

    def run() -> object:
        return evaluate_policy(make_policy("heuristic"), "heuristic", objects="primitives", picks=3, seed=0, out=tmp_path)

    first, again = run(), run()
    assert first.decision_ms["decide"] and again.decision_ms == first.decision_ms  # type: ignore[attr-defined]
    assert again.picks_per_hour == first.picks_per_hour  # type: ignore[attr-defined]
    assert json.loads((tmp_path / "decisions.json").read_text())["format"] == "suction-evaluation-decisions"


def test_results_of_several_seeds_are_told_apart(tmp_path: Path) -> None:
    # `suction evaluate --seeds 0 --seeds 1`: the rows and the chart's bars must say which is which.
    from suction_loop.evaluate import PolicyResult, bar_chart, failures_markdown, results_markdown

    rows = [PolicyResult("random", "seen", 10, s, s / 10, (0.1, 0.9), None, seed=seed) for seed, s in ((0, 3), (1, 5))]
    table, failures = results_markdown(rows), failures_markdown(rows)
    assert "| random (seed 0) | seen | 10 | 30.0% |" in table and "| random (seed 1) | seen | 10 | 50.0% |" in table
    assert "| random (seed 1) |" in failures
    assert "(seed" not in results_markdown(rows[:1])  # one seed: rows as before
    old = PolicyResult.from_json({k: v for k, v in rows[0].to_json().items() if k != "seed"})
    assert old.seed is None  # results saved before the field read back
    bar_chart(rows, tmp_path / "chart.png", "two seeds")
    assert (tmp_path / "chart.png").stat().st_size > 0


def test_fre_frames_that_repeat_the_one_before_are_not_counted_when_left_out(tmp_path: Path) -> None:
    from dataclasses import replace

    from helpers import tiny_attempt, tiny_meta
    from suction_data.episode import EpisodeWriter
    from suction_data.episode.summary import distinct_frames

    rng = np.random.default_rng(0)

    def episode(rd: str, shown: list[int]) -> Path:
        """Attempt i sees the frame of attempt shown[i]."""
        attempts = [tiny_attempt(rng, i) for i in range(len(shown))]
        path = tmp_path / "rounds" / rd / "collect" / "ep-0.mcap"
        path.parent.mkdir(parents=True)
        with EpisodeWriter(path, tiny_meta()) as writer:
            for a, j in zip(attempts, shown, strict=True):
                writer.write(replace(a, frame=replace(a.frame, rgb=attempts[j].frame.rgb, depth=attempts[j].frame.depth)))
        return path

    old, new = episode("r01", [0, 1, 2]), episode("r02", [0, 0, 0, 1])
    assert (distinct_frames(old), distinct_frames(new)) == (3, 2)
    keep = learn_preset("cpu", ["fre.max_frames=5"])
    skip = apply_sets(keep, ["fre.repeats=skip"])
    assert fre_frame_plan(tmp_path, 2, keep)[0] == [new]  # 4 attempts, and 3 more would pass 5
    assert fre_frame_plan(tmp_path, 2, skip)[0] == [new, old]  # 2 frames that are not repeats, then 3
    assert fre_round_data(tmp_path, 2, skip)[1].fre_skip_repeats
    spread = apply_sets(skip, ["fre.frames=spread", "fre.max_frames=3"])
    assert fre_frame_plan(tmp_path, 2, spread)[2] == 2  # 2 + 3 frames: every 2nd, 1 + 2


def test_fre_labels_take_the_newest_episodes_without_a_gap(tmp_path: Path) -> None:
    sizes = {"r01": [1], "r02": [3], "r03": [2, 3]}
    for rd, ns in sizes.items():
        for i, n in enumerate(ns):
            write_tiny_episode(tmp_path / "rounds" / rd / "collect" / f"ep-{i}.mcap", n)
    names = lambda eps: [f"{p.parent.parent.name}/{p.stem}" for p in eps]  # noqa: E731
    assert names(recent_episodes(tmp_path, 3, None)) == ["r03/ep-1", "r03/ep-0", "r02/ep-0", "r01/ep-0"]
    # r02's 3 frames would pass the 7: r01's one frame fits but would not be the most recent.
    assert names(recent_episodes(tmp_path, 3, 7)) == ["r03/ep-1", "r03/ep-0"]
    assert names(recent_episodes(tmp_path, 3, 1)) == ["r03/ep-1"]  # at least one episode
    # Validating on other arrangements: the newest episode older than the training ones...
    by_episode = learn_preset("cpu", ["fre.val=episode", "fre.max_frames=7"])
    train_eps, held, _ = fre_frame_plan(tmp_path, 3, by_episode)
    assert names(train_eps) == ["r03/ep-1", "r03/ep-0"] and names(held) == ["r02/ep-0"]
    # ...or, where all of them are trained on, the oldest of those; none where there is one.
    train_eps, held, _ = fre_frame_plan(tmp_path, 3, apply_sets(by_episode, ["fre.max_frames=none"]))
    assert names(train_eps) == ["r03/ep-1", "r03/ep-0", "r02/ep-0"] and names(held) == ["r01/ep-0"]
    assert [names(x) for x in fre_frame_plan(tmp_path, 1, by_episode)[:2]] == [["r01/ep-0"], []]
    assert fre_frame_plan(tmp_path, 3, learn_preset("cpu", ["fre.max_frames=7"]))[1] == []  # "attempt": as before
    cfg = fre_val_config(BuildConfig(split_by="attempt"), held)
    assert cfg.val_fraction == 0 and cfg.val_episodes == (sha256_file(held[0]),)
    # Spread: every episode so far, with the smallest stride that keeps 9 frames within the budget.
    spread = learn_preset("cpu", ["fre.frames=spread", "fre.max_frames=7"])
    eps, held, every = fre_frame_plan(tmp_path, 3, spread)
    assert names(eps) == ["r03/ep-1", "r03/ep-0", "r02/ep-0", "r01/ep-0"] and every == 2  # 2 + 1 + 2 + 1 frames
    assert held == [] and fre_frame_plan(tmp_path, 3, apply_sets(spread, ["fre.max_frames=4"]))[2] == 3
    # Fewer frames than episodes: one frame of each (the first attempt), not a stride past them all.
    assert fre_frame_plan(tmp_path, 3, apply_sets(spread, ["fre.max_frames=2"]))[2] == 3
    assert fre_frame_plan(tmp_path, 3, apply_sets(spread, ["fre.max_frames=none"]))[2] == 1
    assert fre_frame_plan(tmp_path, 3, learn_preset("cpu", ["fre.max_frames=7"])) == (recent_episodes(tmp_path, 3, 7), [], 1)
    # Validated on an episode: the oldest, whole; the stride fits the training episodes' 8 frames.
    eps, held, every = fre_frame_plan(tmp_path, 3, apply_sets(spread, ["fre.val=episode", "fre.max_frames=4"]))
    assert names(held) == ["r01/ep-0"] and len(eps) == 3 and every == 3
    episodes, cfg, held = fre_round_data(tmp_path, 3, apply_sets(spread, ["fre.val=episode", "fre.max_frames=4"]))
    assert episodes == [*eps, *held] and cfg.fre_frame_every == 3 and cfg.val_episodes == (sha256_file(held[0]),)
    # An episode without attempts gives no frames and takes no part in the stride.
    write_tiny_episode(tmp_path / "rounds" / "r03" / "collect" / "ep-2.mcap", 0)
    assert names(fre_frame_plan(tmp_path, 3, spread)[0]) == ["r03/ep-1", "r03/ep-0", "r02/ep-0", "r01/ep-0"]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("learn") / "run"
    config = learn_preset("smoke")
    learn(config, run)
    return run


def test_a_run_starts_from_given_networks_and_collects_probes(smoke_run: Path, tmp_path: Path) -> None:
    from suction_loop.learn import round_train_config

    config = learn_preset("smoke", ["loop.budget=6", f"loop.init={smoke_run}", "collect.probe_points=8",
                                    "sgpa.probe_weight=0.5"])  # fmt: skip
    run = tmp_path / "tuned"
    # Two simulator processes: the given networks' policy goes to each (it pickles).
    summary = learn(config, run, workers=2)
    assert from_toml(run / "learn.toml") == config
    # The given run's last round starts the first round's trainings, and its networks pick.
    for task in ("sgpa", "fre"):
        init = json.loads((run / "rounds" / "r01" / task / "config.json").read_text())["init"]
        assert Path(init["from"]) == smoke_run / "rounds" / "r02" / task
    assert round_train_config(config, run, 2, "sgpa").init_from == str(run / "rounds" / "r01" / "sgpa")
    assert summary["rounds"][0]["collect"]["picks"] == 6
    # Every training frame carries its probes, and the dataset counts them apart from the picks.
    from suction_data.episode import read_episode

    attempts = [a for p in (run / "rounds" / "r01" / "collect").glob("*.mcap") for a in read_episode(p).attempts]
    assert attempts and all(a.probes is not None and len(a.probes) <= 8 for a in attempts)
    per_split = json.loads((run / "dataset" / "manifest.json").read_text())["counts"]["per_split"]
    assert sum(s["probe_points"] for s in per_split.values()) == sum(len(a.probes or ()) for a in attempts)
    assert json.loads((run / "rounds" / "r01" / "sgpa" / "config.json").read_text())["train"]["probe_weight"] == 0.5
    with pytest.raises(TrainError, match="no sgpa or fre run"):
        learn(learn_preset("smoke", [f"loop.init={tmp_path}"]), tmp_path / "bad")
    assert not (tmp_path / "bad").exists()
    # Episodes recorded elsewhere (these probed ones) join the first round's dataset beside its
    # own picks, so that every round trains on them; this run probes nothing itself. Without
    # their picks (replay_picks = false), the pick rows are the run's own.
    recorded = run / "rounds" / "r01" / "collect"
    sets = ["loop.budget=6", f"loop.replay={recorded}", "loop.replay_picks=false"]
    replayed = learn(learn_preset("smoke", sets), tmp_path / "replayed")
    manifest = json.loads((tmp_path / "replayed" / "dataset" / "manifest.json").read_text())
    own = list((tmp_path / "replayed" / "rounds" / "r01" / "collect").glob("*.mcap"))
    assert replayed["rounds"][0]["build"]["replayed_episodes"] == len(list(recorded.glob("*.mcap"))) > 0
    assert len(manifest["episodes"]) == len(own) + len(list(recorded.glob("*.mcap")))
    per_split = manifest["counts"]["per_split"].values()
    assert sum(s["probe_points"] for s in per_split) == sum(len(a.probes or ()) for a in attempts)
    assert sum(s["attempts"] for s in per_split) == sum(len(read_episode(p).attempts) for p in own)
    replayed_shas = tuple(sorted(sha256_file(p) for p in recorded.glob("*.mcap")))
    assert build_config(learn_preset("smoke", sets)).probes_only == replayed_shas
    assert build_config(learn_preset("smoke", sets[:2])).probes_only == ()  # their picks too, by default
    with pytest.raises(TrainError, match=r"needs loop\.replay"):
        learn_preset("smoke", ["loop.replay_picks=false"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(TrainError, match="no episodes"):
        learn(learn_preset("smoke", [f"loop.replay={tmp_path / 'empty'}"]), tmp_path / "bad")
    assert not (tmp_path / "bad").exists()


def test_smoke_run_end_to_end(smoke_run: Path) -> None:
    summary = json.loads((smoke_run / "summary.json").read_text())
    assert summary["format"] == "suction-learn-summary" and summary["version"] == LOOP_FILES_VERSION
    assert json.loads((smoke_run / "state.json").read_text())["format"] == "suction-learn-state"
    rounds = summary["rounds"]
    assert [r["picks"] for r in rounds] == [6, 12]
    from suction_loop.learn import last_trained_round  # the benchmarks' way to the final networks

    assert last_trained_round(smoke_run) == smoke_run / "rounds" / "r02"
    assert rounds[0]["collect"]["greedy_picks"] == 0  # before the first training, every pick explores
    for r in rounds:
        assert r["test"]["picks"] == 3 and r["sgpa"]["best"] and r["fre"]["best"]
        assert r["fre_data"]["label_model"]["id"].startswith("sgpa-tiny:")
        fre_data = json.loads(
            (smoke_run / "rounds" / f"r{r['round']:02d}" / "fre-data" / "manifest.json").read_text()
        )
        assert (
            fre_data["build_config"]["fre_label"] == "best-point"
            and fre_data["build_config"]["fre_point_rules"]
        )
        assert all(e["calibration"] is not None for e in fre_data["episodes"])  # the floor rule can work
    final = {(f["policy"], f["objects"]) for f in summary["final"]}
    assert final == {("two-step", "primitives"), ("two-step", "primitives-unseen"), ("random", "primitives")}
    for f in summary["final"]:  # every failure is counted once, on the object the cup touched
        assert sum(f["failed_objects"].values()) == f["picks"] - f["successes"]
        assert sum(v for k, v in f["outcomes"].items() if k != "held") == f["picks"] - f["successes"]
    report = (smoke_run / "report" / "report.md").read_text()
    assert "Figure 10" in report and "Table II" in report and "## Why picks failed" in report
    assert "## Why picks failed" in (smoke_run / "final" / "results.md").read_text()
    for png in (
        "fig10_learning.png",
        "fig11_12_final.png",
        "fig13_comparison.png",
        "class_balance.png",
        "training.png",
    ):
        assert (smoke_run / "report" / png).stat().st_size > 1000
    assert (smoke_run / "final" / "results.json").exists()
    assert from_toml(smoke_run / "learn.toml") == learn_preset("smoke")
    # Test scenes are never training scenes: their episodes carry other seeds.
    from suction_data.episode import read_episode

    train_seeds = {read_episode(p).meta.seed for p in smoke_run.glob("rounds/*/collect/*.mcap")}
    test_seeds = {read_episode(p).meta.seed for p in smoke_run.glob("rounds/*/test/*.mcap")}
    assert train_seeds and test_seeds and not train_seeds & test_seeds




class Killed(Exception):
    """Stands for a kill: raised from the progress callback, it unwinds the loop mid-stage."""


def _outcome(s: dict) -> list:
    return [(r["picks"], r["collect"]["successes"], r["test"]["successes"]) for r in s["rounds"]] + [
        (f["policy"], f["objects"], f["picks"], f["successes"]) for f in s["final"]
    ]


QUICK = ["pick:4", "r01.fre-data", "final.seen.two-step"]
SLOW = ["r01.build", "r01.sgpa", "r01.fre", "r01.test", "r02.collect", "pick:9", "final.unseen.two-step"]


@pytest.mark.parametrize("kill_at", QUICK + [pytest.param(s, marks=pytest.mark.slow) for s in SLOW])
def test_resume_after_a_kill_at_each_stage(tmp_path: Path, smoke_run: Path, kill_at: str) -> None:
    """Kill the loop as a stage starts (or at the n-th pick), rerun the same command, and end
    with the same results as the run that was never killed."""
    run = tmp_path / "run"
    config = learn_preset("smoke")
    picks = {"n": 0}
    left: dict[str, float | None] = {}

    def killer(stage: str, info: dict) -> None:
        if stage == "pick":
            picks["n"] += 1
            if kill_at == f"pick:{picks['n']}":
                raise Killed(kill_at)
        else:
            left[stage] = info["left_s"]
            if stage == kill_at:
                raise Killed(kill_at)

    with pytest.raises(Killed):
        learn(config, run, progress=killer)
    assert not (run / "summary.json").exists()
    # An estimate of the time left once a round has finished, none before.
    assert left["r01.collect"] is None
    if kill_at == "final.seen.two-step":
        # Which of the two is larger depends on how long each round took on a loaded machine (it
        # failed once so); the formula is tested on fixed times in test_time_left_follows_the_recorded_stages.
        assert left["r02.collect"] is not None and left["r02.collect"] > 0
        assert left["final.seen.two-step"] is not None and left["final.seen.two-step"] > 0
    learn(learn_preset("smoke"), run)
    before = json.loads((smoke_run / "summary.json").read_text())
    after = json.loads((run / "summary.json").read_text())
    assert _outcome(after) == _outcome(before)
    # A kill mid-stage (at a pick) gives that stage two runs, both timed; a kill as a stage
    # starts leaves none half done.
    state = json.loads((run / "state.json").read_text())
    assert not state.get("partial")
    resumed = {k: (v["runs"], v["unmeasured_runs"]) for k, v in state["done"].items() if "runs" in v}
    assert list(resumed.values()) == ([(2, 0)] if kill_at.startswith("pick") else [])
    if kill_at == "pick:4":  # the report marks a stage time that leaves out a run it could not time
        assert "killed before it could record" not in (run / "report" / "report.md").read_text()
        after["rounds"][0]["collect"]["unmeasured_runs"] = 1
        (run / "summary.json").write_text(json.dumps(after))
        report = write_report(run).read_text()
        row = next(line for line in report.splitlines() if line.startswith("| 1 |"))
        assert f"| {after['rounds'][0]['collect']['seconds']:.0f}+ / " in row
        assert "killed before it could record its time" in report


def test_a_resumed_stage_reports_the_time_of_all_its_runs(tmp_path: Path) -> None:
    state = _State(tmp_path / "state.json", learn_preset("smoke"))

    def slow_then_killed() -> dict:
        time.sleep(0.05)
        raise Killed("mid-stage")

    with pytest.raises(Killed):
        _stage(state, "r01.sgpa", slow_then_killed, None)
    # A hard kill (SIGKILL, a power cut) writes nothing: its run stays unmeasured.
    with pytest.raises(Killed):
        _stage(state, "r01.sgpa", lambda: _hard_kill(state), None)
    again = _State(tmp_path / "state.json", learn_preset("smoke"))
    result = _stage(again, "r01.sgpa", lambda: {"epochs": 1}, None)
    assert result["runs"] == 3 and result["unmeasured_runs"] == 1 and result["seconds"] >= 0.05
    assert _State(tmp_path / "state.json", learn_preset("smoke")).get("r01.sgpa") == result
    assert _stage(again, "r01.fre", lambda: {"epochs": 1}, None).keys() == {"epochs", "seconds"}


def _hard_kill(state: _State) -> dict:
    # What a SIGKILL leaves: state.json as the stage started (runs counted, nothing else written).
    state.save = lambda: None  # type: ignore[method-assign]
    raise Killed("SIGKILL")


@pytest.mark.parametrize(
    ("script", "args"),
    [
        ("top_regions.py", ["--k", "2", "--picks", "2", "--objects", "seen"]),
        ("selection.py", ["--picks", "2", "--selections", "kernel"]),
        ("fre_transfer.py", ["--frames", "2"]),
        ("fre_validation.py", ["--rounds", "2", "--seeds", "0", "--frames", "4"]),
        ("fre_frames.py", ["--rounds", "2", "--seeds", "0", "1", "--frames", "4", "--picks", "2"]),
        ("detector_options.py", ["--variant", "paper", "--variant", "region:mode=random-region", "--picks", "2"]),
        ("fre_start.py", ["--frames", "recent", "spread", "--init", "scratch", "sgpa", "--seeds", "0"]),
    ],
)
def test_benchmarks_on_a_finished_run(smoke_run: Path, tmp_path: Path, script: str, args: list[str]) -> None:
    # The benchmarks that rebuild a run's detector break quietly when its settings grow (a keyword
    # given twice): run each on the smoke run, two picks, as a user would.
    root = Path(__file__).resolve().parent.parent
    done = subprocess.run(
        [sys.executable, str(root / "benchmarks" / "experiments" / script), str(smoke_run), "--out", str(tmp_path), *args],
        cwd=root, env={**os.environ, "PYTHONPATH": str(root)}, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert "|---|" in done.stdout and "%" in done.stdout


def test_a_finished_run_takes_a_new_baseline_without_redoing_anything(smoke_run: Path, tmp_path: Path) -> None:
    """docs/learn.md: add a name to ``baselines`` in the run's learn.toml and rerun with --config;
    only the new final stage runs, and the summary lists it."""
    import shutil

    from cli.main import main

    run = tmp_path / "run"
    shutil.copytree(smoke_run, run)
    toml = run / "learn.toml"
    toml.write_text(toml.read_text().replace('baselines = ["random"]', 'baselines = ["random", "one-random-region"]'))
    before = json.loads((run / "state.json").read_text())["done"]
    kept = {p: p.stat().st_mtime_ns for p in (run / "final").rglob("*.mcap")}
    with pytest.raises(SystemExit) as e:
        main(["learn", "--config", str(toml), "--out", str(run)])
    assert e.value.code in (0, None)
    after = json.loads((run / "state.json").read_text())["done"]
    assert set(after) - set(before) == {"final.seen.one-random-region"}
    assert all(after[k] == v for k, v in before.items())
    assert all(p.stat().st_mtime_ns == t for p, t in kept.items())
    final = json.loads((run / "summary.json").read_text())["final"]
    assert [f["policy"] for f in final][-1] == "one-random-region" and final[-1]["picks"] == 3
    assert "one-random-region" in (run / "report" / "report.md").read_text()


def test_a_rerun_with_other_settings_is_refused(smoke_run: Path) -> None:
    with pytest.raises(TrainError, match="other settings"):
        prepare_run(smoke_run, learn_preset("smoke", ["loop.budget=24"]))


def test_cli_report_and_evaluate(smoke_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from cli.main import main

    last = smoke_run / "rounds" / "r02"
    with pytest.raises(SystemExit) as e:
        main(["evaluate", "--model", str(last / "sgpa"), "--model", str(last / "fre"), "--policy", "two-step",
              "--policy", "random-region", "--policy", "one-random-region", "--policy", "heuristic",
              "--policy", "first-region", "--objects", "primitives", "--picks", "2",
              "--out", str(tmp_path / "eval")])  # fmt: skip
    assert e.value.code in (0, None)
    doc = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert (doc["format"], doc["version"]) == ("suction-evaluation-results", LOOP_FILES_VERSION)
    results = doc["results"]
    assert [r["policy"] for r in results] == ["two-step", "random-region", "one-random-region", "heuristic", "first-region"]
    assert all(r["picks"] == 2 for r in results)
    assert results[0]["decision_ms"]["fre"]["median"] > 0 and results[1]["decision_ms"]["fre"]["median"] == 0
    assert results[4]["decision_ms"]["fre"]["median"] > 0
    markdown = (tmp_path / "eval" / "results.md").read_text()
    assert "| One random region (primitives) |" in markdown and "| FRE-Net's first region only (primitives) |" in markdown
    # The first-region policy is the two-step without fallback, and its identity says which it is.
    one = json.loads((tmp_path / "eval" / "first-region-primitives-0" / "collection.json").read_text())
    assert one["config"]["policy"].startswith("first-region ") and "no-fallback" not in one["config"]["policy"]
    assert "untried-regions" in one["config"]["policy"].split()
    assert make_eval_policy("first-region", last / "sgpa", last / "fre").policy.region_fallback is False
    with pytest.raises(TrainError, match="no FRE run was given"):
        make_eval_policy("first-region", last / "sgpa", None)
    assert (tmp_path / "eval" / "success.png").exists()
    # One more policy into the same folder keeps the others' summaries; a rerun replaces its own.
    for _ in range(2):
        with pytest.raises(SystemExit) as e:
            main(["evaluate", "--policy", "random", "--objects", "primitives", "--picks", "2",
                  "--out", str(tmp_path / "eval")])  # fmt: skip
        assert e.value.code in (0, None)
    results = json.loads((tmp_path / "eval" / "results.json").read_text())["results"]
    assert [r["policy"] for r in results] == ["two-step", "random-region", "one-random-region", "heuristic",
                                              "first-region", "random"]  # fmt: skip
    assert "| heuristic |" in (tmp_path / "eval" / "results.md").read_text()
    with pytest.raises(SystemExit) as e:
        main(["evaluate", "--model", str(last / "sgpa"), "--model", str(last / "fre"), "--set",
              "detector.best_guess=false", "--set", "detector.top_regions=2", "--set", "detector.rules.ring_pits=false",
              "--set", "detector.max_covered_edge=none", "--set", "detector.region_fallback=false",
              "--objects", "primitives", "--picks", "6", "--out", str(tmp_path / "decline")])  # fmt: skip
    # Declined scenes count against the budget: six give the detector scenes where it picks.
    assert e.value.code in (0, None)
    declining = json.loads((tmp_path / "decline" / "results.json").read_text())["results"][0]
    assert declining["picks"] > 0
    assert declining["best_guesses"] == 0 and declining["arrangements"] >= 1
    collection = json.loads((tmp_path / "decline" / "two-step-primitives-0" / "collection.json").read_text())
    assert "no-best-guess selection=surface-centre-past-edge top_regions=2 no-fallback untried-regions max_slope" in collection["config"]["policy"]
    assert "max_ring_gap=1.5-1sd max_obstacle" in collection["config"]["policy"]  # the pits reading is off
    assert "max_covered_edge" not in collection["config"]["policy"]
    first = json.loads((tmp_path / "eval" / "two-step-primitives-0" / "collection.json").read_text())
    assert "max_ring_gap=1.5-1sd+pits max_obstacle" in first["config"]["policy"]
    assert "max_covered_edge=0.4 max_slope" in first["config"]["policy"]
    with pytest.raises(SystemExit) as e:
        main(
            [
                "evaluate",
                "--policy",
                "two-step",
                "--objects",
                "primitives",
                "--picks",
                "1",
                "--out",
                str(tmp_path / "x"),
            ]
        )
    assert e.value.code == 1 and "needs --model" in capsys.readouterr().err


def test_detect_on_a_frame_from_disk(
    smoke_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import cv2

    from cli.main import main
    from suction_data.episode import read_episode

    episode = read_episode(next(smoke_run.glob("rounds/r01/collect/*.mcap")))
    frame = episode.attempts[0].frame
    cv2.imwrite(str(tmp_path / "rgb.png"), frame.rgb[..., ::-1])
    cv2.imwrite(str(tmp_path / "depth.png"), frame.depth.data)
    k, roi = frame.intrinsics, episode.meta.bin_roi
    (tmp_path / "calib.json").write_text(
        json.dumps({"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "roi": list(roi.as_tuple())})
    )
    last = smoke_run / "rounds" / "r02"
    args = ["detect", "--rgb", str(tmp_path / "rgb.png"), "--depth", str(tmp_path / "depth.png"), "--calib",
            str(tmp_path / "calib.json"), "--model", str(last / "fre"), "--model", str(last / "sgpa"),
            "--out", str(tmp_path / "overlay.png")]  # fmt: skip
    with pytest.raises(SystemExit) as e:
        main(args)
    assert e.value.code in (0, None)
    info = json.loads(capsys.readouterr().out)
    assert len(info["fre_scores"]) == 12 and set(info["timings_ms"]) == {"fre", "sgpa", "select", "total"}
    overlay = cv2.imread(str(tmp_path / "overlay.png"))
    assert overlay.shape == frame.rgb.shape
    # With the camera's pose the detector rules out the bare floor: the pick stands above it.
    pose = {"translation": list(frame.extrinsics.translation), "rotation": list(frame.extrinsics.rotation)}
    calib = {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "roi": list(roi.as_tuple()), "extrinsics": pose}
    (tmp_path / "calib.json").write_text(json.dumps(calib))
    with pytest.raises(SystemExit) as e:
        main(args)
    info = json.loads(capsys.readouterr().out)
    assert info["cup_diameter_mm"] == 20.0  # the rules' own cup, where the calibration names none
    if info["point"] is not None:
        world = frame.extrinsics.matrix @ np.array([*info["point"], 1.0])
        assert world[2] >= 0.01
    # A real 30 mm cup is judged as 30 mm.
    (tmp_path / "calib.json").write_text(json.dumps({**calib, "cup_diameter_mm": 30}))
    with pytest.raises(SystemExit) as e:
        main(args)
    assert json.loads(capsys.readouterr().out)["cup_diameter_mm"] == 30.0
    (tmp_path / "calib.json").write_text(
        json.dumps({**calib, "extrinsics": {"translation": [0, 0, 1], "rotation": [0, 0, 0, 2]}})
    )
    with pytest.raises(SystemExit) as e:
        main(args)
    assert e.value.code == 1 and "unit norm" in capsys.readouterr().err
    (tmp_path / "calib.json").write_text(json.dumps({"fx": k.fx}))
    with pytest.raises(SystemExit) as e:
        main(args)
    assert e.value.code == 1 and "needs JSON with fx, fy, cx, cy and roi" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:  # refused before the networks run
        main([*args[:-1], str(tmp_path / "overlay.xyz")])
    assert e.value.code == 1 and "the overlay is an image" in capsys.readouterr().err
    (tmp_path / "calib.json").write_text(json.dumps(calib))
    # A camera's millimetres saved with numpy would pass as metres 1000 times too far.
    depth_at = args.index("--depth") + 1
    for name, array, message in [
        ("mm.npy", frame.depth.data, ".npy depth must be float metres, got uint16"),
        ("rgbd.npy", np.zeros((*frame.rgb.shape[:2], 2), np.float32), "one 2-D array"),
    ]:
        np.save(tmp_path / name, array)
        with pytest.raises(SystemExit) as e:
            main([*args[:depth_at], str(tmp_path / name), *args[depth_at + 1 :]])
        assert e.value.code == 1 and message in capsys.readouterr().err
    (tmp_path / "junk.npy").write_bytes(b"not numpy")
    with pytest.raises(SystemExit) as e:
        main([*args[:depth_at], str(tmp_path / "junk.npy"), *args[depth_at + 1 :]])
    assert e.value.code == 1 and "not a .npy array" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:  # only one of two SGPA runs could be used
        main([*args, "--model", str(smoke_run / "rounds" / "r01" / "sgpa")])
    assert e.value.code == 1 and "are both sgpa runs; give one" in capsys.readouterr().err


def test_evaluation_folders_of_catalog_folders_stay_inside_out(tmp_path: Path) -> None:
    from suction_loop.evaluate import episodes_folder

    assert episodes_folder(tmp_path, "two-step", "seen", 3) == tmp_path / "two-step-seen-3"
    a = episodes_folder(tmp_path, "random", "/data/a/objs", 0)
    b = episodes_folder(tmp_path, "random", "/data/b/objs/", 0)
    assert a.parent == b.parent == tmp_path and a.name.startswith("random-objs-") and a.name.endswith("-0")
    assert a != b
    # An evaluation begun under the old name continues there.
    (tmp_path / "random-mugs-0").mkdir()
    (tmp_path / "random-mugs-0" / "collection.json").write_text("{}")
    assert episodes_folder(tmp_path, "random", "mugs", 0) == tmp_path / "random-mugs-0"


def test_loop_files_carry_their_format_and_refuse_a_newer_major(tmp_path: Path) -> None:
    from suction_loop.evaluate import read_results
    from suction_loop.files import RESULTS, SUMMARY, read_json, write_json

    write_json(tmp_path / "s.json", SUMMARY, {"rounds": []})
    doc = json.loads((tmp_path / "s.json").read_text())
    assert (doc["format"], doc["version"]) == (SUMMARY, LOOP_FILES_VERSION)
    assert read_json(tmp_path / "s.json", SUMMARY) == {"rounds": []}
    with pytest.raises(TrainError, match="is not a suction-learn-state file"):
        read_json(tmp_path / "s.json", "suction-learn-state")
    (tmp_path / "new.json").write_text(json.dumps({"format": SUMMARY, "version": "2.0"}))
    newer = rf"new.json \(suction-learn-summary\) is loop file 2.0, newer than this toolkit reads \({LOOP_FILES_VERSION}\)"
    with pytest.raises(TrainError, match=newer):
        read_json(tmp_path / "new.json", SUMMARY)
    # Before 1.0 the files had no format; results were a bare list.
    (tmp_path / "results.json").write_text("[]")
    assert read_results(tmp_path) == [] and read_json(tmp_path / "results.json", RESULTS) == {"results": []}
    (tmp_path / "results.json").write_text('{"a": 1}')
    with pytest.raises(TrainError, match="is not a results file"):
        read_results(tmp_path)


def test_evaluation_counts_best_guesses_and_arrangements(tmp_path: Path) -> None:
    """Best guesses and their successes are counted from the recorded picks; a policy that
    declines ends the arrangement, and the next pick sees a fresh one."""
    from dataclasses import replace

    from sim_collect.policies import RandomPolicy
    from suction_loop.evaluate import evaluate_policy, results_markdown

    class Hesitant:
        name = "hesitant"

        def __init__(self) -> None:
            self.calls, self.inner = 0, RandomPolicy()

        def __call__(self, frame, roi, rng):  # type: ignore[no-untyped-def]
            self.calls += 1
            if self.calls == 3:
                return None  # declines once: the first arrangement ends after two picks
            action = self.inner(frame, roi, rng)
            return replace(action, scores={"best_guess": 1.0}) if self.calls % 2 else action

    result = evaluate_policy(
        Hesitant(), "hesitant", objects="primitives", picks=4, seed=0, out=tmp_path / "e"
    )
    assert result.picks == 4 and result.arrangements == 2
    assert result.best_guesses == 2  # calls 1 and 5 (call 3 declined, calls 2 and 4 were confident)
    assert result.best_guess_successes is not None and 0 <= result.best_guess_successes <= 2
    assert f"| {result.best_guesses} ({result.best_guess_successes}) |" in results_markdown([result])


def test_an_evaluation_resumes_only_for_the_same_models(tmp_path: Path) -> None:
    """Rerunning an evaluation into its folder continues it; another model (or another best-guess
    setting) in that folder is refused instead of being credited with the first one's picks."""
    from sim_collect.policies import AvoidRepeats, RandomPolicy
    from suction_data.errors import ConfigError
    from suction_loop.evaluate import evaluate_policy, policy_identity

    class Detector(RandomPolicy):
        def __init__(self, model_id: str, best_guess: bool = True) -> None:
            super().__init__()
            self.name, self.model_id, self.best_guess = "two-step", model_id, best_guess

    a = AvoidRepeats(Detector("fre:aaa+sgpa:bbb"))
    assert policy_identity(a, "two-step") == "two-step fre:aaa+sgpa:bbb"
    # A wider search is another policy; 1 (the paper's) keeps the older folders' identity.
    wide = Detector("m")
    wide.top_regions = 3
    assert policy_identity(wide, "two-step") == "two-step m top_regions=3"
    assert policy_identity(Detector("m", best_guess=False), "two-step") == "two-step m no-best-guess"
    # The learned row's detector knows the simulated bin's walls, and its folders say so.
    from suction_loop.points import learned_detector

    walled = Detector("m")
    walled.rules = learned_detector().rules
    assert walled.rules.bin_walls_m == (-0.25, -0.15, 0.25, 0.15)
    assert "walls=-0.25,-0.15,0.25,0.15" in policy_identity(walled, "two-step").split()
    # Folders of before learn.toml version 5 recorded the in-region centre as "surface-centre".
    centred = Detector("m")
    for selection, recorded in (("surface-centre-in-region", "surface-centre"),
                                ("surface-centre", "surface-centre-past-edge")):  # fmt: skip
        centred.selection = selection
        assert policy_identity(centred, "two-step") == f"two-step m selection={recorded}"
    out = tmp_path / "e"
    first = evaluate_policy(a, "two-step", objects="primitives", picks=2, seed=0, out=out)
    again = evaluate_policy(AvoidRepeats(Detector("fre:aaa+sgpa:bbb")), "two-step", objects="primitives",
                            picks=2, seed=0, out=out)  # fmt: skip
    assert again.picks == first.picks == 2 and again.successes == first.successes
    for other in (Detector("fre:ccc+sgpa:bbb"), Detector("fre:aaa+sgpa:bbb", best_guess=False)):
        # evaluate has no --resume switch, so the message names none.
        with pytest.raises(ConfigError, match=r"^cannot resume: .* collected with policy=.*options it was made with"):
            evaluate_policy(AvoidRepeats(other), "two-step", objects="primitives", picks=2, seed=0, out=out)


def test_the_loop_picks_with_its_selection(tmp_path: Path) -> None:
    """``selection`` and the rules reach every detector of the loop (the round's, which
    also makes the next round's greedy picks, the final tests' and the detector baselines'), whose
    folders record them in the policy's identity; with a warm start, round 2's SGPA-Net starts
    from round 1's, and with ``fre_init = "sgpa"`` each FRE-Net from its round's SGPA-Net."""
    run = tmp_path / "run"
    config = learn_preset("smoke", ["detector.selection=surface-centre", 'loop.baselines=["random-region"]',
                                    "sgpa.warm_epochs=1", "detector.rules.max_slope_deg=35",
                                    "detector.rules.max_planarity_mm=2.5", "fre.val=episode", "fre.keep=best-region",
                                    "fre.frames=spread", "fre.max_frames=3", "fre.init=sgpa"])  # fmt: skip
    summary = learn(config, run)
    sgpa = [json.loads((run / "rounds" / f"r0{r}" / "sgpa" / "config.json").read_text()) for r in (1, 2)]
    assert "init" not in sgpa[0] and sgpa[0]["train"]["epochs"] == 2  # the smoke preset's
    assert sgpa[1]["init"]["from"] == str(run / "rounds" / "r01" / "sgpa") and sgpa[1]["train"]["epochs"] == 1
    assert sgpa[1]["init"]["model_id"] == load_run(run / "rounds" / "r01" / "sgpa")[1]["model_id"]
    fre = [json.loads((run / "rounds" / f"r0{r}" / "fre" / "config.json").read_text()) for r in (1, 2)]
    # FRE-Net validates on round 1's bins, so it does not start from round 1's FRE-Net (below), but
    # from its own round's SGPA-Net.
    for r, doc in ((1, fre[0]), (2, fre[1])):
        sgpa_run = run / "rounds" / f"r0{r}" / "sgpa"
        assert doc["init"] == {"from": str(sgpa_run), "model_id": load_run(sgpa_run)[1]["model_id"]}
    warm = round_train_config(apply_sets(config, ["fre.val=attempt", "fre.warm_epochs=1"]), run, 2, "fre")
    assert (warm.init_from, warm.epochs) == (str(run / "rounds" / "r01" / "fre"), 1)
    # FRE-Net from the round's own SGPA-Net, unless a warm start from the previous FRE-Net applies.
    from_sgpa = apply_sets(config, ["fre.init=sgpa"])
    assert round_train_config(from_sgpa, run, 2, "fre").init_from == str(run / "rounds" / "r02" / "sgpa")
    warm_sgpa = apply_sets(from_sgpa, ["fre.val=attempt", "fre.warm_epochs=1"])
    assert round_train_config(warm_sgpa, run, 1, "fre").init_from == str(run / "rounds" / "r01" / "sgpa")
    assert round_train_config(warm_sgpa, run, 2, "fre").init_from == str(run / "rounds" / "r01" / "fre")
    with pytest.raises(TrainError, match=r"fre.val = 'episode' cannot be used with fre.warm_epochs"):
        apply_sets(config, ["fre.warm_epochs=1"]).checked()
    # Round 1 has one episode, validated by attempt; round 2 validates on round 1's bins.
    held = [entry["fre_data"]["val_episodes"] for entry in summary["rounds"]]
    assert held == [[], [next((run / "rounds" / "r01" / "collect").glob("*.mcap")).relative_to(run).as_posix()]]
    # Spread: every other attempt of each training episode fits 3 frames; the held-out one is whole.
    assert [entry["fre_data"]["frame_every"] for entry in summary["rounds"]] == [2, 2]
    assert summary["rounds"][1]["fre_data"]["val_frames"] == 6
    r02 = json.loads((run / "rounds" / "r02" / "fre-data" / "manifest.json").read_text())
    assert r02["build_config"]["fre_frame_every"] == 2
    assert fre[1]["train"]["keep"] == "best-region" and "val_first_label" in summary["rounds"][1]["fre"]["best"]
    policies = {p.parent.relative_to(run).as_posix(): json.loads(p.read_text())["config"]["policy"]
                for p in run.glob("**/collection.json")}  # fmt: skip
    surfaces = {json.loads(p.read_text())["config"]["cup"]["seal"]["surface"] for p in run.glob("**/collection.json")}
    assert surfaces == {"visual"}  # every collection and test of the run probes the rendered surface
    detectors = {k: v for k, v in policies.items() if "collect" not in k}
    assert set(detectors) == {"rounds/r01/test", "rounds/r02/test", "final/seen/two-step",
                              "final/unseen/two-step", "final/seen/random-region"}  # fmt: skip
    assert all(v.endswith("selection=surface-centre-past-edge max_covered_edge=0.4 max_slope=35 max_planarity=2.5 "
                          "max_ring_gap=1.5-1sd+pits max_obstacle=10x3px")
               for v in detectors.values()), (
        detectors
    )
    # The FRE labels count the points that rule allows; the round keeps SGPA-Net's last epoch.
    fre_data = json.loads((run / "rounds" / "r01" / "fre-data" / "manifest.json").read_text())
    assert fre_data["build_config"]["fre_max_slope_deg"] == 35.0
    assert fre_data["build_config"]["fre_max_planarity_mm"] == 2.5
    assert fre_data["build_config"]["fre_max_obstacle_mm"] == 10.0
    assert fre_data["build_config"]["fre_max_ring_gap_mm"] == 1.5 and fre_data["build_config"]["fre_ring_pits"]
    assert fre_data["fre_label_model"]["rule"].endswith(
        "point rules, slope under 35 deg with lip under 2.5 mm, lip's circle under 1.5 mm (1 sd) with pits, "
        "nothing 10 mm higher in reach (3 px)"
    )
    assert (
        json.loads((run / "rounds" / "r01" / "sgpa" / "config.json").read_text())["train"]["keep"] == "last"
    )


def test_cli_learn_passes_its_settings_and_refuses_a_bad_seed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import suction_loop.learn as loop
    from cli.main import main

    seen: list[LearnConfig] = []
    where: list[tuple] = []

    def fake_learn(config: LearnConfig, out: Path, progress=None, backend=None, workers=1) -> dict:  # type: ignore[no-untyped-def]
        loop.prepare_run(Path(out), config)
        seen.append(config)
        where.append((backend, workers))
        return {"final": []}

    monkeypatch.setattr(loop, "learn", fake_learn)
    sets = ["collect.objects=primitives", "fre.label=good-fraction", "detector.selection=surface-centre",
            "sgpa.warm_epochs=3", "detector.top_regions=2", "fre.augment=dihedral", "sgpa.augment=dihedral+colour",
            "fre.val=episode", "fre.keep=best-region", "fre.frames=spread", "detector.rules.max_obstacle_mm=none"]
    with pytest.raises(SystemExit) as e:
        main(["learn", "--preset", "smoke", "--seed", "7", *(x for s in sets for x in ("--set", s)),
              "--workers", "3", "--out", str(tmp_path / "run")])  # fmt: skip
    assert e.value.code == 0
    from sim_collect.backend import Backend

    assert where == [(Backend(), 3)]  # where it runs is no setting: learn.toml does not hold it
    c = seen[0]
    assert (c.collect.objects, c.collect.unseen_objects, c.loop.seed) == ("primitives", "primitives-unseen", 7)
    assert (c.fre.label, c.detector.selection, c.sgpa.warm_epochs) == ("good-fraction", "surface-centre", 3)
    assert c.detector.top_regions == 2 and c.detector.rules.max_obstacle_mm is None
    fre_train = round_train_config(c, tmp_path / "run", 2, "fre")
    assert fre_train.augment == "dihedral" and round_train_config(c, tmp_path, 2, "sgpa").augment == "dihedral+colour"
    assert c.fre.val == "episode" and fre_train.keep == "best-region" and c.fre.frames == "spread"
    assert from_toml(tmp_path / "run" / "learn.toml") == c == learn_preset("smoke", ["loop.seed=7", *sets])
    # --config reproduces the run; --set changes a copy of it; --budget is loop.budget.
    with pytest.raises(SystemExit) as e:
        main(["learn", "--config", str(tmp_path / "run" / "learn.toml"), "--budget", "6", "--out", str(tmp_path / "b")])
    assert e.value.code == 0 and seen[-1] == apply_sets(c, ["loop.budget=6"])
    with pytest.raises(SystemExit) as e:
        main(["learn", "--config", str(tmp_path / "run" / "learn.toml"), "--preset", "cpu", "--out", str(tmp_path / "c")])
    assert e.value.code == 1 and "--preset and --config" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:  # a rerun with other settings names them
        main(["learn", "--preset", "smoke", "--seed", "8", "--out", str(tmp_path / "run")])
    assert e.value.code == 1 and "other settings (" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["learn", "--preset", "smoke", "--seed", "1000", "--out", str(tmp_path / "bad")])
    assert e.value.code == 1 and "loop.seed = 1000" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
    with pytest.raises(SystemExit) as e:
        main(["learn", "--preset", "smoke", "--set", "detector.rules.max_obstacl=3", "--out", str(tmp_path / "bad")])
    assert e.value.code == 1 and "valid keys: max_slope_deg, cup_diameter_mm" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["learn", "--preset", "smoke", "--set", "collect.unseen_objects=primitives", "--out", str(tmp_path / "same")])
    assert e.value.code == 1 and "collect.unseen_objects must differ from collect.objects" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["learn", "--preset", "smoke", "--set", "collect.objects=primitivs", "--out", str(tmp_path / "typo")])
    assert e.value.code == 1 and "unknown object catalog 'primitivs'" in capsys.readouterr().err
    assert not (tmp_path / "typo").exists()


def test_cli_detect_passes_its_settings(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import suction_loop.detect_file as detect_file
    from cli.main import main
    from suction_train.detector import Detection
    from suction_train.detector_config import DetectorConfig, RuntimeConfig

    seen: list[tuple[DetectorConfig, RuntimeConfig]] = []

    class _Rules:
        cup_diameter_mm = 20.0

    class _Detector:
        rules = _Rules()

    def fake(rgb, depth, calib, models, out, config, runtime):  # type: ignore[no-untyped-def]
        seen.append((config, runtime))
        return Detection(None, None, None, None, [], np.zeros(12, np.float32)), _Detector()

    monkeypatch.setattr(detect_file, "detect_file", fake)
    for path in ("rgb.png", "depth.png", "calib.json"):
        (tmp_path / path).write_text("")
    base = ["detect", "--rgb", str(tmp_path / "rgb.png"), "--depth", str(tmp_path / "depth.png"),
            "--calib", str(tmp_path / "calib.json"), "--model", "a", "--model", "b"]  # fmt: skip
    sets = ["detector.rules.max_planarity_mm=none", "detector.selection=kernel", "detector.rules.max_slope_deg=35",
            "detector.top_regions=3", "detector.rules.max_obstacle_mm=none", "detector.rules.max_ring_gap_mm=off",
            "detector.rules.ring_pits=false", "detector.max_covered_edge=null", "detector.region_fallback=false",
            "runtime.precision=fp32"]
    for extra in ([], [x for s in sets for x in ("--set", s)]):
        with pytest.raises(SystemExit) as e:
            main(base + extra)
        assert e.value.code in (0, None)
    assert seen[0] == (DetectorConfig(), RuntimeConfig())
    config, runtime = seen[1]
    rules = config.rules
    assert (config.selection, config.top_regions, config.max_covered_edge, config.region_fallback) == ("kernel", 3, None, False)
    assert (rules.max_slope_deg, rules.max_planarity_mm, rules.max_obstacle_mm, rules.max_ring_gap_mm) == (35.0, None, None, None)
    assert not rules.ring_pits and runtime.precision == "fp32"


# ---- the sealed benchmark -----------------------------------------------------------------------


def test_the_benchmark_plays_every_row_on_the_runs_own_scenes_and_resumes(
    tmp_path: Path, smoke_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cli.main import main
    from suction_loop.benchmark import SUITES, read_benchmark
    from suction_loop.seeds import suite_seed

    out = tmp_path / "bench"
    argv = ["benchmark", str(smoke_run), "--suite", "smoke", "--split", "dev", "--out", str(out)]
    with pytest.raises(SystemExit) as done:
        main(argv)
    assert done.value.code == 0
    doc = read_benchmark(out)
    suite = SUITES["smoke"]
    assert [x["row"] for x in doc["summary"]] == list(suite.rows)
    assert all(x["picks"] == suite.picks for x in doc["summary"])
    assert doc["runs"][0]["trained_rules"] == learn_preset("smoke").detector.hand_written_rules() != []
    assert doc["runs"][0]["beyond_picks"] == [] and "learned from more than" not in (out / "benchmark.md").read_text()
    seeds = {json.loads(f.read_text())["config"]["seed"] for f in out.rglob("collection.json")}
    assert seeds == {suite_seed("dev", 0)}  # every row of the run on the same scenes
    assert (out / "benchmark.md").read_text().startswith("# Benchmark: suite smoke v3, dev scenes")
    assert (out / "success.png").stat().st_size > 1000
    # The point-level score: every point row on the same truth frames of the run's scenes.
    points = doc["points_summary"]
    assert [x["row"] for x in points] == ["learned", "default", "rules-only"]
    assert all(x["frames"] == suite.point_frames for x in points)
    assert next(x for x in points if x["row"] == "rules-only")["auc"] in (0.5, None)  # a constant ranks nothing
    for x in points:
        assert x["random"] is None or 0 <= x["random"] <= 1
    frames = json.loads(next(out.rglob("frames.json")).read_text())
    assert frames["scenes"] == suite_seed("dev", 0)
    assert "Point-level score on d435-overhead" in (out / "benchmark.md").read_text()
    first = {f: f.stat().st_mtime_ns for f in [*out.rglob("*.mcap"), *out.rglob("*.npz")]}
    with pytest.raises(SystemExit):
        main(argv)  # resumes: nothing is played again
    assert {f: f.stat().st_mtime_ns for f in [*out.rglob("*.mcap"), *out.rglob("*.npz")]} == first
    assert read_benchmark(out)["summary"] == doc["summary"]
    assert read_benchmark(out)["points_summary"] == json.loads(json.dumps(points))
    with pytest.raises(SystemExit) as refused:
        main([*argv[:-4], "--split", "test", "--out", str(out)])
    assert refused.value.code == 1 and "not smoke v3 (test)" in capsys.readouterr().err


def test_evaluate_scores_the_sgpa_run_at_every_point_of_its_scenes(
    smoke_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cli.main import main

    last = smoke_run / "rounds" / "r02"
    argv = ["evaluate", "--model", str(last / "sgpa"), "--policy", "full-coverage", "--objects", "primitives",
            "--picks", "2", "--point-frames", "2", "--out", str(tmp_path / "eval")]  # fmt: skip
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code in (0, None)
    doc = json.loads((tmp_path / "eval" / "points.json").read_text())
    assert [r["row"] for r in doc["rows"]] == ["learned", "with rules"] and all(r["frames"] == 2 for r in doc["rows"])
    assert "## Point-level score" in (tmp_path / "eval" / "results.md").read_text()
    frames = json.loads(next((tmp_path / "eval" / "points").rglob("frames.json")).read_text())
    from suction_loop.seeds import dev_seed

    assert frames["scenes"] == dev_seed(0)  # the evaluation's own scenes
    with pytest.raises(SystemExit) as e:
        main(["evaluate", "--policy", "random", "--objects", "primitives", "--picks", "1", "--point-frames", "1",
              "--out", str(tmp_path / "bad")])  # fmt: skip
    assert e.value.code == 1 and "judges an SGPA run" in capsys.readouterr().err


def test_the_point_level_auc_counts_ties_as_half_and_needs_both_classes() -> None:
    from suction_loop.points import auc

    label = np.array([True, True, False, False])
    assert auc(np.array([0.9, 0.8, 0.2, 0.1]), label) == 1.0
    assert auc(np.array([0.1, 0.2, 0.8, 0.9]), label) == 0.0
    assert auc(np.ones(4), label) == 0.5
    assert auc(np.array([0.9, 0.5, 0.5, 0.1]), label) == pytest.approx(0.875)
    assert auc(np.ones(3), np.array([True, True, True])) is None


def test_on_ray_the_benchmark_and_evaluate_give_the_local_results(smoke_run: Path, tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    from cli.main import main
    from sim_collect.backend import Backend
    from suction_data.errors import ConfigError
    from suction_loop.benchmark import play

    last = smoke_run / "rounds" / "r02"
    argv = ["evaluate", "--model", str(last / "sgpa"), "--model", str(last / "fre"), "--policy", "two-step",
            "--policy", "heuristic", "--seeds", "0", "--seeds", "1", "--objects", "primitives", "--picks", "2",
            "--point-frames", "1"]  # fmt: skip
    local = play([smoke_run], "smoke", "dev", tmp_path / "local")
    with pytest.raises(SystemExit) as e:
        main([*argv, "--out", str(tmp_path / "eval-local")])
    assert e.value.code in (0, None)
    ray.init(num_cpus=2, _node_ip_address="127.0.0.1", include_dashboard=False, log_to_driver=False,
             configure_logging=False)  # fmt: skip
    try:
        on_ray = play([smoke_run], "smoke", "dev", tmp_path / "ray", backend=Backend("ray"))
        with pytest.raises(SystemExit) as e:
            main([*argv, "--out", str(tmp_path / "eval-ray"), "--backend", "ray"])
        assert e.value.code in (0, None)
    finally:
        ray.shutdown()

    assert episodes(tmp_path / "eval-ray") == episodes(tmp_path / "eval-local") and episodes(tmp_path / "eval-local")
    unclocked = ("decision_ms", "picks_per_hour", "episodes")
    evaluated = {side: [{k: v for k, v in r.items() if k not in unclocked}
                        for r in json.loads((tmp_path / f"eval-{side}" / "results.json").read_text())["results"]]
                 for side in ("local", "ray")}  # fmt: skip
    assert evaluated["ray"] == evaluated["local"] and len(evaluated["local"]) == 4
    points = {side: json.loads((tmp_path / f"eval-{side}" / "points.json").read_text()) for side in ("local", "ray")}
    assert points["ray"] == points["local"]
    assert episodes(tmp_path / "ray") == episodes(tmp_path / "local") and episodes(tmp_path / "local")
    unclocked = [{k: v for k, v in x.items() if k not in ("decision_ms_median", "picks_per_hour")} for x in local["summary"]]
    assert [{k: v for k, v in x.items() if k not in ("decision_ms_median", "picks_per_hour")}
            for x in on_ray["summary"]] == unclocked  # fmt: skip
    # The point-level truth frames too, each run's object set and camera a task of its own.
    assert on_ray["points"] == local["points"] and local["points"]
    with pytest.raises(ConfigError, match="backend"):
        Backend("slurm")
    with pytest.raises(ConfigError, match="needs the ray backend"):
        Backend("local", "auto")


@pytest.mark.slow
def test_on_ray_the_loop_writes_the_local_loops_episodes(smoke_run: Path, tmp_path: Path) -> None:
    """The smoke loop with its collections as two Ray tasks, its dataset builds and its tests as
    tasks too, writes the episodes of the same loop run locally with one worker."""
    ray = pytest.importorskip("ray")
    from sim_collect.backend import Backend

    ray.init(num_cpus=2, _node_ip_address="127.0.0.1", include_dashboard=False, log_to_driver=False,
             configure_logging=False)  # fmt: skip
    try:
        learn(learn_preset("smoke"), tmp_path / "loop", backend=Backend("ray"), workers=2)
    finally:
        ray.shutdown()
    loop, alone = episodes(tmp_path / "loop"), episodes(smoke_run)
    assert loop == {k: v for k, v in alone.items() if k in loop} and any(k.startswith("final/") for k in loop)
    assert {k for k in loop if "/collect/" in k} == {k for k in alone if "/collect/" in k}


def test_a_clustered_interval_widens_when_picks_cluster() -> None:
    from suction_loop.benchmark import clustered_interval

    rng = np.random.default_rng(0)
    spread = [[[1, 2]] * 20]  # 20 arrangements of 2 picks, half held in each
    clustered = [[[2, 2]] * 10 + [[0, 2]] * 10]  # the same picks, all or nothing per arrangement
    lo_s, hi_s = clustered_interval(spread, rng)
    lo_c, hi_c = clustered_interval(clustered, rng)
    assert lo_s == hi_s == 0.5 and lo_c < 0.35 and hi_c > 0.65


def test_the_learned_row_keeps_the_runs_grid_and_kernel_and_none_of_its_rules() -> None:
    from suction_loop.benchmark import ROWS
    from suction_loop.points import learned_detector
    from suction_train.detector_config import DetectorConfig

    run = DetectorConfig(grid=25, kernel="point")
    learned = ROWS["learned"].detector(run)  # type: ignore[misc]
    assert (learned.grid, learned.kernel) == (25, "point")
    assert learned.rules == learned_detector().rules != run.rules
    paper = ROWS["paper"].detector(run)  # type: ignore[misc]
    assert (paper.grid, paper.kernel) == (17, "printed")  # the paper's 289 points and its E


def test_the_test_scenes_are_read_by_the_benchmark_alone() -> None:
    import re

    root = Path(__file__).resolve().parent.parent
    sources = [p for d in ("suction_data", "suction_train", "sim_collect", "suction_loop", "cli", "benchmarks")
               for p in (root / d).rglob("*.py")]  # fmt: skip
    naming = {p.relative_to(root).as_posix() for p in sources if re.search(r"\bTEST\b(?!_)", p.read_text())}
    assert naming == {"suction_loop/seeds.py"}
    asking = {p.relative_to(root).as_posix() for p in sources if re.search(r"suite_seed\(", p.read_text())}
    assert asking == {"suction_loop/seeds.py", "suction_loop/benchmark.py"}
    from suction_loop.seeds import DEV, TEST, TRAIN, benchmark_dev_seed, dev_seed, suite_seed

    assert benchmark_dev_seed(3) == suite_seed("dev", 3) and benchmark_dev_seed(3) in DEV

    assert not set(TEST) & set(DEV) and not set(TEST) & set(TRAIN)
    assert suite_seed("test", 999) in TEST and suite_seed("dev", 0) in DEV and dev_seed(999_999) in DEV


def test_the_learning_curve_plays_every_round_on_the_same_dev_scenes(tmp_path: Path, smoke_run: Path) -> None:
    from suction_loop.benchmark import CURVE_ROWS, learning_curve
    from suction_loop.seeds import suite_seed

    doc = learning_curve([smoke_run], "smoke", tmp_path / "bench")
    assert [(x["round"], x["row"]) for x in doc["summary"]] == [(r, row) for r in (1, 2) for row in CURVE_ROWS]
    assert [x["training_picks"] for x in doc["summary"]] == [6, 6, 12, 12]
    seeds = {json.loads(f.read_text())["config"]["seed"] for f in (tmp_path / "bench" / "curve").rglob("collection.json")}
    assert seeds == {suite_seed("dev", 0)}
    assert (tmp_path / "bench" / "curve" / "curve.png").is_file()
    assert "| 2 | 12 | learned |" in (tmp_path / "bench" / "curve" / "curve.md").read_text()


def test_an_evaluation_that_made_no_pick_says_so_and_exits_1(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from cli.main import main
    from suction_loop import evaluate as ev

    def declined(policy, name, *, objects, picks, seed, out, **kw):  # type: ignore[no-untyped-def]
        out.mkdir(parents=True, exist_ok=True)
        return ev.PolicyResult(name, objects, 0, 0, None, ev.wilson(0, 0), None, episodes=str(out), seed=seed)

    monkeypatch.setattr(ev, "evaluate_policy", declined)
    with pytest.raises(SystemExit) as done:
        main(["evaluate", "--policy", "heuristic", "--objects", "primitives", "--picks", "5", "--out", str(tmp_path)])
    captured = capsys.readouterr()
    assert done.value.code == 1
    assert "error: heuristic (seed 0) made no pick of the 5 asked" in captured.err
    assert "| heuristic | primitives | 0 | n/a |" in captured.out  # the results are still written and shown
    assert (tmp_path / "results.json").is_file()
