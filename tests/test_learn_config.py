"""``LearnConfig``: its tables, presets, ``--set`` overrides, and the upgrade chain of ``learn.toml``."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from suction_data.dataset.point_rules import PointRules
from suction_data.errors import SuctionError
from suction_data.settings import apply_sets
from suction_loop.config import (
    CONFIG_VERSION,
    LEARN_PRESETS,
    LearnConfig,
    differences,
    from_toml,
    learn_preset,
    to_toml,
)
from suction_loop.settings_file import detector_settings, learn_config
from suction_train.errors import TrainError

#: A version 17 file (the last with flat keys), as the toolkit of then wrote it for the demo preset.
V17 = (Path(__file__).parent / "data" / "learn-v17-demo.toml").read_text()


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "learn.toml"
    path.write_text(text)
    return path


def old(version: int, *drop: str) -> str:
    """The version 17 file as an older toolkit would have written it: its ``config_version``
    changed and the lines of settings added since left out."""
    lines = [x for x in V17.splitlines() if not any(x.startswith(f"{k} = ") or x == f"# {k} = (none)" for k in drop)]
    return "\n".join(lines).replace("config_version = 17", f"config_version = {version}") + "\n"


def demo(*sets: str) -> LearnConfig:
    return learn_preset("demo", list(sets))


def test_every_preset_round_trips_through_toml(tmp_path: Path) -> None:
    for name in LEARN_PRESETS:
        assert from_toml(_write(tmp_path, to_toml(learn_preset(name)))) == learn_preset(name), name
    changed = demo("loop.seed=3", "loop.target_success=0.9", "detector.rules.max_obstacle_mm=none",
                   "fre.frames=spread", "detector.top_regions=3")  # fmt: skip
    assert from_toml(_write(tmp_path, to_toml(changed))) == changed
    assert changed.detector.rules.max_obstacle_mm is None and changed.loop.seed == 3
    assert sorted(differences(demo(), changed)) == ["detector.rules.max_obstacle_mm", "detector.top_regions",
                                                    "fre.frames", "loop.seed", "loop.target_success"]  # fmt: skip
    text = to_toml(demo())
    for table in ("[loop]", "[collect]", "[sgpa]", "[fre]", "[detector]", "[detector.rules]"):
        assert f"\n{table}\n" in text
    assert learn_preset("paper").fre.max_frames is None and 'max_frames = "none"' in to_toml(learn_preset("paper"))


def test_each_rule_default_is_declared_once() -> None:
    # The clearance rule's default, read where each part uses it: the detector, FRE labelling.
    from suction_data.dataset.config import BuildConfig
    from suction_train.detector_config import DetectorConfig

    assert LearnConfig().detector == DetectorConfig()
    assert BuildConfig().fre_rules == DetectorConfig().rules
    root = Path(__file__).resolve().parent.parent
    sources = [p.read_text() for p in root.glob("[scs]*/**/*.py")]
    assert sum(s.count("max_obstacle_mm: float | None = 10.0") for s in sources) == 1


def test_bad_values_name_their_key(tmp_path: Path) -> None:
    for sets, message in (
        (["loop.seed=1000"], "loop.seed"),
        (["loop.budget=0"], "loop.budget"),
        (["fre.label=mean"], "fre.label"),
        (["detector.selection=nearest"], "detector selection"),
        (["sgpa.keep=median"], "sgpa.keep"),
        (["detector.rules.max_slope_deg=90"], "max_slope_deg"),
        (["detector.top_regions=13"], "top_regions"),
        (["detector.max_covered_edge=1.5"], "max_covered_edge"),
        (["fre.init=imagenet"], "fre.init"),
        (["collect.seal_surface=hull"], "collect.seal_surface"),
        (["detector.rules.max_obstacle_mm=0"], "max_obstacle_mm"),
        (["fre.repeats=drop"], "fre.repeats"),
    ):
        with pytest.raises(SuctionError, match=message):
            demo(*sets)
    with pytest.raises(TrainError, match="unknown learn preset"):
        learn_preset("turbo")
    with pytest.raises(TrainError, match=r"sgpa.preset 'smoke' trains tiny, fre.preset 'cpu' compact"):
        demo("fre.init=sgpa", "sgpa.preset=smoke")
    with pytest.raises(TrainError, match=r"labels FRE frames by their probes: set collect.probe_points"):
        demo("fre.label=probe-fraction")
    assert demo("fre.label=probe-fraction", "collect.probe_points=64").fre.label == "probe-fraction"


def test_set_lists_the_valid_keys_on_a_typo() -> None:
    with pytest.raises(SuctionError, match="unknown key 'rulez'; valid keys: rules, selection"):
        demo("detector.rulez.max_slope_deg=30")
    with pytest.raises(SuctionError, match="unknown key 'budgett'; valid keys: preset, budget"):
        demo("loop.budgett=3")
    with pytest.raises(SuctionError, match="is not a whole number"):
        demo("loop.budget=many")
    with pytest.raises(SuctionError, match=r"expected section.key=value"):
        demo("loop.budget")
    with pytest.raises(SuctionError, match=r"ring_pits = .none. is not true or false"):
        demo("detector.rules.ring_pits=none")
    # Values are TOML's: numbers, booleans, lists; a bare word is a string.
    c = demo("loop.baselines=[\"random\"]", "detector.rules.ring_pits=false", "fre.frames=spread", "loop.budget=300")
    assert (c.loop.baselines, c.detector.rules.ring_pits, c.fre.frames, c.loop.budget) == (("random",), False, "spread", 300)


def test_the_loop_leaves_out_repeated_fre_frames_when_asked() -> None:
    from suction_loop.learn import build_config

    assert build_config(demo("fre.repeats=skip")).fre_skip_repeats
    assert not build_config(demo()).fre_skip_repeats and demo().fre.repeats == "keep"


def test_config_and_set_reproduce_and_change_a_run(tmp_path: Path) -> None:
    stored = _write(tmp_path, to_toml(demo("loop.seed=4")))
    assert learn_config(None, stored) == demo("loop.seed=4")
    assert learn_config(None, stored, ["fre.epochs=2"]) == demo("loop.seed=4", "fre.epochs=2")
    assert learn_config("smoke", None, ["loop.seed=2"]) == learn_preset("smoke", ["loop.seed=2"])
    with pytest.raises(TrainError, match="--preset and --config"):
        learn_config("demo", stored)
    # Settings that depend on each other are checked once the --set over the file are applied.
    (tmp_path / "half").mkdir()
    half = _write(tmp_path / "half", to_toml(dataclasses.replace(demo(), fre=dataclasses.replace(demo().fre, label="probe-fraction"))))
    with pytest.raises(TrainError, match=r"set collect\.probe_points"):
        learn_config(None, half)
    assert learn_config(None, half, ["collect.probe_points=64"]).collect.probe_points == 64
    # suction evaluate and detect read the detector of a run's learn.toml, or a file of the tables.
    assert detector_settings(stored).detector == demo().detector
    tables = tmp_path / "detector.toml"
    tables.write_text('[detector]\nselection = "kernel"\n[detector.rules]\nmax_obstacle_mm = "none"\n'
                      '[runtime]\nprecision = "fp32"\n')  # fmt: skip
    settings = detector_settings(tables, ["detector.top_regions=2"])
    assert settings.detector.selection == "kernel" and settings.detector.rules.max_obstacle_mm is None
    assert settings.runtime.precision == "fp32" and settings.detector.top_regions == 2
    tables.write_text("[sgpa]\nepochs = 3\n")
    with pytest.raises(SuctionError, match="unknown key 'sgpa'; valid keys: detector, runtime, collect"):
        detector_settings(tables)


def test_version_17_reads_as_today(tmp_path: Path) -> None:
    assert from_toml(_write(tmp_path, V17)) == demo()


@pytest.mark.parametrize(
    ("version", "drop", "means"),
    [
        # Before the FRE label options, regions were labelled as the paper does.
        (1, ("config_version", "fre_label", "fre_point_rules", "selection", "sgpa_keep", "max_slope_deg",
             "max_planarity_mm", "max_obstacle_mm", "seal_surface", "max_ring_gap_mm", "sgpa_augment", "ring_pits",
             "max_covered_edge"),
         ("fre.label=good-fraction", "fre.point_rules=false", "detector.selection=kernel", "sgpa.keep=best",
          "detector.rules.max_slope_deg=60", "detector.rules.max_planarity_mm=none",
          "detector.rules.max_obstacle_mm=none", "collect.seal_surface=collision",
          "detector.rules.max_ring_gap_mm=none", "sgpa.augment=none", "detector.rules.ring_pits=false",
          "detector.max_covered_edge=none")),
        # Version 4's "surface-centre" sought the centre inside the region; a file without the
        # key had that default.
        (4, ("selection", "max_planarity_mm", "max_obstacle_mm", "seal_surface", "max_ring_gap_mm", "sgpa_augment",
             "ring_pits", "max_covered_edge"),
         ("detector.selection=surface-centre-in-region", "detector.rules.max_planarity_mm=none",
          "detector.rules.max_obstacle_mm=none", "collect.seal_surface=collision",
          "detector.rules.max_ring_gap_mm=none", "sgpa.augment=none", "detector.rules.ring_pits=false",
          "detector.max_covered_edge=none")),
        # Versions 6-10 only added settings whose defaults mean what the files before them did.
        (10, ("fre_frames", "sgpa_warm_epochs", "top_regions", "max_obstacle_mm", "seal_surface", "max_ring_gap_mm",
              "sgpa_augment", "ring_pits", "max_covered_edge"),
         ("detector.rules.max_obstacle_mm=none", "collect.seal_surface=collision",
          "detector.rules.max_ring_gap_mm=none", "sgpa.augment=none", "detector.rules.ring_pits=false",
          "detector.max_covered_edge=none")),
        (13, ("max_ring_gap_mm", "sgpa_augment", "ring_pits", "max_covered_edge"),
         ("detector.rules.max_ring_gap_mm=none", "sgpa.augment=none", "detector.rules.ring_pits=false",
          "detector.max_covered_edge=none")),
        (15, ("max_covered_edge",), ("detector.max_covered_edge=none",)),
        (16, ("fre_init",), ()),
    ],
)
def test_older_versions_read_as_their_runs_ran(tmp_path: Path, version: int, drop: tuple[str, ...],
                                               means: tuple[str, ...]) -> None:  # fmt: skip
    assert from_toml(_write(tmp_path, old(version, *drop))) == demo(*means)


def test_a_hand_edited_or_newer_file_is_refused_by_key(tmp_path: Path) -> None:
    text = to_toml(demo())
    for line, message in (('budget = "ten"', "loop.budget = 'ten' is not a whole number"),
                          ('baselines = "random"', "loop.baselines = 'random' is not a list of names"),
                          ("colour = 3", "unknown key 'colour'")):  # fmt: skip
        key = line.split(" ")[0]
        kept = [x if not x.startswith(f"{key} = ") else line for x in text.splitlines()]
        if key == "colour":
            kept.insert(kept.index("[loop]") + 1, line)
        with pytest.raises(TrainError, match=message):
            from_toml(_write(tmp_path, "\n".join(kept) + "\n"))
    with pytest.raises(TrainError, match="unknown keys colour"):
        from_toml(_write(tmp_path, V17 + "colour = 3\n"))
    with pytest.raises(TrainError, match="newer than this toolkit reads"):
        from_toml(_write(tmp_path, text.replace(f"config_version = {CONFIG_VERSION}", f"config_version = {CONFIG_VERSION + 1}")))
    assert dataclasses.replace(demo(), loop=dataclasses.replace(demo().loop, budget=300)) == apply_sets(demo(), ["loop.budget=300"])


def test_the_settings_reference_shows_the_resolved_cpu_preset() -> None:
    text = (Path(__file__).resolve().parent.parent / "docs" / "config.md").read_text()
    assert "```toml\n" + to_toml(learn_preset("cpu")) + "```" in text


def test_the_paper_preset_is_the_paper_end_to_end() -> None:
    from suction_loop.learn import round_train_config

    config = learn_preset("paper")
    d = config.detector
    assert (d.selection, d.kernel, d.region_fallback, d.max_covered_edge) == ("kernel", "printed", False, None)
    assert d.rules == PointRules.off()
    assert (config.fre.label, config.fre.point_rules, config.fre.loss) == ("good-fraction", False, "mse")
    assert round_train_config(config, Path("run"), 1, "fre").fre_loss == "mse"
    small = learn_preset("paper", ["sgpa.preset=cpu", "fre.preset=cpu"])  # at CPU scale: the same loss
    assert round_train_config(small, Path("run"), 1, "fre").fre_loss == "mse"
    assert round_train_config(learn_preset("cpu"), Path("run"), 1, "fre").fre_loss == "bce"
    # The paper's self-supervision is its picks alone; a run told to use more says which.
    assert config.beyond_picks() == [] and learn_preset("cpu").beyond_picks() == []
    pretrained = learn_preset("learned", ["loop.init=runs/pre", "loop.replay=runs/probes", "collect.probe_points=8"])
    assert pretrained.beyond_picks() == ["collect.probe_points", "loop.init", "loop.replay"]


def test_the_learned_preset_is_cpu_with_the_benchmarks_learned_detector() -> None:
    from dataclasses import replace

    from suction_loop.benchmark import ROWS

    config, cpu = learn_preset("learned"), learn_preset("cpu")
    assert config.detector == ROWS["learned"].detector(cpu.detector)  # type: ignore[misc]
    assert replace(config, detector=cpu.detector, loop=cpu.loop) == cpu and config.loop.preset == "learned"
    assert config.detector.rules.bin_walls_m is not None and config.detector.rules.max_slope_deg is None


def test_a_detector_names_the_hand_written_rules_it_keeps() -> None:
    assert learn_preset("learned").detector.hand_written_rules() == []
    assert learn_preset("paper").detector.hand_written_rules() == []
    cpu = learn_preset("cpu").detector.hand_written_rules()
    assert {"rules.max_slope_deg", "rules.ring_pits", "max_covered_edge", "selection = surface-centre"} <= set(cpu)
    # One rule back on, by --set, makes the learned preset a detector with rules.
    slope = learn_preset("learned", ["detector.rules.max_slope_deg=40"]).detector.hand_written_rules()
    assert slope == ["rules.max_slope_deg"]
