"""The loop's configuration (``LearnConfig``), its presets, and its TOML form (``learn.toml``).

``LearnConfig`` nests one dataclass per concern, and ``learn.toml`` has one table for each:
``[loop]`` (budget, rounds, tests, seed), ``[collect]`` (objects, exploration, the simulated
seal), ``[sgpa]`` and ``[fre]`` (each round's training), ``[detector]`` and ``[detector.rules]``
(``suction_train.detector_config.DetectorConfig``). ``--config FILE`` and ``--set
section.key=value`` read and change the same objects (``suction_data.settings``). Older files
are read through the upgrade chain at the bottom of this module; ``CHANGELOG.md`` has the history.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

from sim_collect.camera import CAMERA_PRESETS, DEFAULT_CAMERA
from sim_collect.seal import SURFACES as SEAL_SURFACES
from suction_data.dataset.fre import FRE_LABELS, TRUTH_LABELS
from suction_data.documents import Chain, Document, parse_version
from suction_data.errors import SuctionError
from suction_data.geometry import PATCH_SIZE
from suction_data.settings import apply_sets, dump_toml, from_table, to_table
from suction_train.config import AUGMENTS
from suction_train.config import PRESETS as TRAIN_PRESETS
from suction_train.detector_config import DetectorConfig
from suction_train.errors import TrainError

#: Where a round's FRE-Net starts (``FRESettings.init``).
FRE_INITS = ("sgpa", "scratch")
#: The policies ``suction evaluate`` knows (``suction_loop.evaluate`` builds them): the paper's
#: method; ``first-region``, the two-step committed to FRE-Net's first region as the paper
#: describes its test (no fallback); ``one-random-region``, the paper's random-region baseline;
#: ``random-region``, regions in random order each after one without a good point, as the
#: two-step goes down FRE-Net's order; ``full-coverage``, SGPA-Net over the whole bin (Table II);
#: the heuristic and random picks.
POLICY_NAMES = ("two-step", "first-region", "one-random-region", "random-region", "full-coverage", "heuristic",
                "random")  # fmt: skip


def _check(section: str, checks: dict[str, tuple[bool, Any]]) -> None:
    for name, (ok, value) in checks.items():
        if not ok:
            raise TrainError(f"learn config {section}.{name} = {value!r} is not valid")


def _is_model(name: str, task: str) -> bool:
    # Imported here: the models bring torch, which the CLI's start need not load.
    from suction_train.models import list_models, model_spec

    return name in list_models() and model_spec(name).task == task


@dataclass(frozen=True)
class LoopSettings:
    """``[loop]``: how many picks, in which rounds, and the tests."""

    #: The preset this config started from (a name, recorded).
    preset: str = "cpu"
    #: Stop after this many training picks (the paper: 1,000 in simulation)...
    budget: int = 1000
    #: ...or as soon as a round's test reaches this success rate (none: run the whole budget).
    target_success: float | None = None
    #: Picks between trainings (the paper: 100), and greedy test picks after each training.
    round_picks: int = 100
    test_picks: int = 50
    #: The final test on seen and on unseen objects (the paper: 150 each), and the baselines'.
    final_picks: int = 150
    #: The final test's baselines, in the seen objects' scenes (``POLICY_NAMES``).
    baselines: tuple[str, ...] = ("first-region", "one-random-region", "random-region", "full-coverage", "heuristic",
                                  "random")  # fmt: skip
    #: Equation (1): "intended" or "printed" (``suction_loop.schedule``).
    schedule: str = "intended"
    #: Seed of the whole run: training scenes are seeded seed * 1000 + round.
    seed: int = 0
    #: Networks to start from (none: the training presets' start): a folder holding ``sgpa/`` and
    #: ``fre/`` run folders (a round of another run, or two ``suction train`` runs), or a
    #: ``suction learn`` run (its last trained round). They pick the first round's greedy picks,
    #: and every round's training fine-tunes the previous round's networks, the first round theirs
    #: (for ``warm_epochs``, else ``epochs``). A sim-pretrained pair, fine-tuned on picks.
    init: str | None = None
    #: A folder of episodes recorded elsewhere (the simulated probe collection a pretrained pair
    #: learned from, say; none: the run's own picks only). They join the run's dataset in its
    #: first round, so that every round's SGPA-Net trains on them beside the run's picks (each
    #: label source shown ``sgpa.pick_weight`` / ``sgpa.probe_weight`` times per epoch): fine-tuned
    #: on picks alone, a probe-pretrained network forgets what the probes taught it
    #: (docs/experiments/learned-detector.md). FRE-Net trains on the run's frames only.
    replay: str | None = None
    #: The replayed episodes' own picks join the run's pick rows (false: only their probes do).
    #: A probe collection's picks were made by whatever policy chose them (an oracle's, say), not
    #: by the run: false keeps the run's pick rows its own, so that what replay adds is the probes'.
    replay_picks: bool = True

    def __post_init__(self) -> None:
        unknown = sorted(set(self.baselines) - set(POLICY_NAMES))
        _check("loop", {
            "budget": (self.budget >= 1, self.budget),
            "round_picks": (1 <= self.round_picks <= self.budget and self.rounds < 1000, self.round_picks),
            "test_picks": (self.test_picks >= 1, self.test_picks),
            "final_picks": (self.final_picks >= 1, self.final_picks),
            "target_success": (self.target_success is None or 0 < self.target_success <= 1, self.target_success),
            "schedule": (self.schedule in ("intended", "printed"), self.schedule),
            "seed": (0 <= self.seed < 1000, self.seed),
            "baselines": (not unknown, ", ".join(unknown)),
        })  # fmt: skip
        if not self.replay_picks and self.replay is None:
            raise TrainError("learn config loop.replay_picks = false leaves out the picks of replayed episodes; "
                             "it needs loop.replay (a folder of them)")

    @property
    def rounds(self) -> int:
        return -(-self.budget // self.round_picks)


@dataclass(frozen=True)
class CollectSettings:
    """``[collect]``: what the loop's collections and tests pick, and how they are judged."""

    #: Training objects: a catalog name (``seen``, ``primitives``) or a folder.
    objects: str = "seen"
    #: The final unseen test's objects.
    unseen_objects: str = "unseen"
    #: Share of exploration picks drawn anywhere in the bin (floor and walls too) rather than on
    #: object pixels: without them SGPA-Net never learns that the floor does not hold.
    explore_anywhere: float = 0.1
    #: What the simulated cup's lip is probed on (``SealParams.surface``): "visual", the objects as
    #: the camera renders them, or "collision", their collision shapes.
    seal_surface: str = "visual"
    #: The camera preset of every collection and test (``sim_collect.camera``): perfect depth,
    #: or "d435-overhead-noisy", the D435-like noise and edge holes.
    camera: str = DEFAULT_CAMERA
    #: Picks per bin arrangement.
    rearrange_every: int = 50
    #: The simulated clock's start, fixed so that episodes are reproducible byte for byte.
    created: str = "2026-01-01T00:00:00+00:00"
    #: Probes per frame of the training collections (``sim_collect.probe``): simulation's labels
    #: at many pixels, which SGPA-Net then also trains on (``[sgpa] probe_weight``); 0: none, as
    #: the paper (and a real robot) has none.
    probe_points: int = 0

    def __post_init__(self) -> None:
        _check("collect", {
            "probe_points": (0 <= self.probe_points <= 10_000, self.probe_points),
            "explore_anywhere": (0 <= self.explore_anywhere <= 1, self.explore_anywhere),
            "seal_surface": (self.seal_surface in SEAL_SURFACES, self.seal_surface),
            "camera": (self.camera in CAMERA_PRESETS, self.camera),
            "rearrange_every": (self.rearrange_every >= 1, self.rearrange_every),
        })  # fmt: skip


@dataclass(frozen=True)
class SGPASettings:
    """``[sgpa]``: each round's SGPA-Net training."""

    #: The training preset (``suction_train.config.PRESETS``).
    preset: str = "cpu"
    #: The registered model it trains (none: the preset's). "sgpa-dense" is fully convolutional:
    #: with ``detector.grid = 25`` it scores a region's points in one pass.
    model: str | None = None
    #: Epochs (none: the preset's).
    epochs: int | None = None
    #: From round 2 on, start from the previous round's SGPA-Net and train this many epochs over
    #: the whole dataset (none: from scratch, for ``epochs``, every round).
    warm_epochs: int | None = None
    #: Weight the loss by inverse class frequency, so that P > 0.5 means "held and failed equally
    #: likely a priori"; unweighted, few points look good.
    balance_classes: bool = True
    #: Which epoch to keep: "last", or "best" on the round's validation split (a few dozen picks).
    keep: str = "last"
    #: Training augmentation (``TrainConfig.augment``): "colour" turns each patch's hue at random
    #: (in simulation one colour is one object, which SGPA-Net must not learn); "+depth-noise"
    #: adds a depth camera's noise and holes.
    augment: str = "colour"
    #: How often each pick row and each probe row is shown per epoch (``TrainConfig.pick_weight``).
    pick_weight: float = 1.0
    probe_weight: float = 1.0
    #: A pick's label also labels the points this many pixels from it on the same surface
    #: (``BuildConfig.spread_radius_px``; 0: none, as the paper), shown ``spread_weight`` times
    #: per epoch each.
    spread_radius_px: int = 0
    spread_weight: float = 1.0

    def __post_init__(self) -> None:
        _check("sgpa", {
            # Within a patch, as the build config asks, but checked before the run's first pick.
            "spread_radius_px": (isinstance(self.spread_radius_px, int) and 0 <= self.spread_radius_px <= PATCH_SIZE // 2,
                                 self.spread_radius_px),
            "spread_weight": (0 <= self.spread_weight <= 100, self.spread_weight),
            "pick_weight": (0 <= self.pick_weight <= 100, self.pick_weight),
            "probe_weight": (0 <= self.probe_weight <= 100 and self.pick_weight + self.probe_weight > 0,
                             self.probe_weight),
            "preset": (self.preset in TRAIN_PRESETS, self.preset),
            "model": (self.model is None or _is_model(self.model, "sgpa"), self.model),
            "epochs": (self.epochs is None or self.epochs >= 1, self.epochs),
            "warm_epochs": (self.warm_epochs is None or self.warm_epochs >= 1, self.warm_epochs),
            "keep": (self.keep in ("best", "last"), self.keep),
            "augment": (self.augment in AUGMENTS, self.augment),
        })  # fmt: skip


@dataclass(frozen=True)
class FRESettings:
    """``[fre]``: each round's FRE labels and FRE-Net training."""

    preset: str = "cpu"
    epochs: int | None = None
    #: As ``[sgpa] warm_epochs``, for FRE-Net.
    warm_epochs: int | None = None
    #: Where each round's FRE-Net starts: "scratch" (the preset's own start) or "sgpa" (the
    #: round's SGPA-Net, its output's two logits becoming their difference).
    init: str = "scratch"
    #: Training augmentation: "none" (the paper's) or "dihedral" (flips and quarter turns), ...
    augment: str = "none"
    #: Validation frames: "attempt" (from the training episodes) or "episode" (a further episode:
    #: other bin arrangements).
    val: str = "attempt"
    #: Which epoch to keep: "best" (least validation MSE; least validation loss with ``loss =
    #: "rank"``), "best-region" or "last".
    keep: str = "best"
    #: Label and train on at most this many frames a round (none: all, as the paper), besides a
    #: validation episode's; a frame's label costs 3,468 SGPA patches.
    max_frames: int | None = 300
    #: Which frames: "recent" (every frame of the newest episodes) or "spread" (every Nth frame of
    #: every episode so far, within ``max_frames``).
    frames: str = "recent"
    #: A frame that repeats the one before it in its episode byte for byte (a pick that failed
    #: before touching anything, on a camera without noise): "keep" (labelled and trained on
    #: again, as the paper's loop) or "skip" (``BuildConfig.fre_skip_repeats``; the labelling it
    #: saves is each repeat's 3,468 SGPA patches).
    repeats: str = "keep"
    #: What a region's label measures (``suction_data.dataset.fre.FRE_LABELS``): "best-point", the
    #: probability at its best point, which is what the detector picks there; or the paper's
    #: "good-fraction", the share of good points; "probe-fraction", the share of the frame's probes
    #: in it that held (no model; needs ``collect.probe_points``); ...
    label: str = "best-point"
    #: The labels count only points the detector's rules allow (``[detector.rules]``).
    point_rules: bool = True
    #: FRE-Net's loss: "bce" (cross-entropy on the logit), "mse" (the paper's squared error of
    #: the sigmoid) or "rank" (listwise over each frame's regions, ``TrainConfig.fre_loss``);
    #: none: the training preset's ("mse" in ``paper``, else "bce").
    loss: str | None = None

    def __post_init__(self) -> None:
        _check("fre", {
            "loss": (self.loss in (None, "bce", "mse", "rank"), self.loss),
            "preset": (self.preset in TRAIN_PRESETS, self.preset),
            "epochs": (self.epochs is None or self.epochs >= 1, self.epochs),
            "warm_epochs": (self.warm_epochs is None or self.warm_epochs >= 1, self.warm_epochs),
            "init": (self.init in FRE_INITS, self.init),
            "augment": (self.augment in AUGMENTS, self.augment),
            "val": (self.val in ("attempt", "episode"), self.val),
            "keep": (self.keep in ("best", "best-region", "last"), self.keep),
            "max_frames": (self.max_frames is None or self.max_frames >= 1, self.max_frames),
            "frames": (self.frames in ("recent", "spread"), self.frames),
            "repeats": (self.repeats in ("keep", "skip"), self.repeats),
            "label": (self.label in FRE_LABELS, self.label),
        })  # fmt: skip


@dataclass(frozen=True)
class LearnConfig:
    """Everything a self-supervised run depends on; ``learn.toml`` in the run folder is this."""

    loop: LoopSettings = field(default_factory=LoopSettings)
    collect: CollectSettings = field(default_factory=CollectSettings)
    sgpa: SGPASettings = field(default_factory=SGPASettings)
    fre: FRESettings = field(default_factory=FRESettings)
    detector: DetectorConfig = field(default_factory=DetectorConfig)

    def beyond_picks(self) -> list[str]:
        """The settings by which a run learns from more than its own picks, the paper's only
        signal: its collections' probes (simulation's labels), networks trained elsewhere, episodes
        recorded elsewhere. Empty: the paper's protocol, as a real robot would run it."""
        used = {"collect.probe_points": self.collect.probe_points > 0, "loop.init": self.loop.init is not None,
                "loop.replay": self.loop.replay is not None}  # fmt: skip
        return [name for name, on in used.items() if on]

    def checked(self) -> LearnConfig:
        """This config, once its settings agree with each other; else a ``TrainError`` naming them.

        Checked when the whole config is known (a preset or file with every ``--set`` applied),
        not as each is applied: ``--set fre.label=probe-fraction --set collect.probe_points=64``
        must not fail on the first for want of the second."""
        if self.fre.init == "sgpa":
            from suction_train.config import preset as train_preset

            # Registered models are named TASK-TRUNK; the SGPA-Net's trunk must be the FRE-Net's.
            models = [self.sgpa.model or train_preset(self.sgpa.preset, "sgpa").model,
                      train_preset(self.fre.preset, "fre").model]  # fmt: skip
            trunks = [m.split("-", 1)[1] for m in models]
            if trunks[0] != trunks[1]:
                raise TrainError(
                    f"learn config fre.init = 'sgpa' starts FRE-Net from SGPA-Net, which needs one trunk: "
                    f"sgpa.preset {self.sgpa.preset!r} trains {trunks[0]}, fre.preset {self.fre.preset!r} {trunks[1]}"
                )
        if self.fre.label in TRUTH_LABELS and self.collect.probe_points == 0:
            raise TrainError(
                f"learn config fre.label = {self.fre.label!r} labels FRE frames by their probes: set "
                "collect.probe_points (only frames with probes become FRE samples)"
            )
        if self.fre.val == "episode" and self.fre.warm_epochs is not None:
            raise TrainError(
                "learn config fre.val = 'episode' cannot be used with fre.warm_epochs: a warm-started FRE-Net "
                "has trained on the older episode it would validate on"
            )
        return self

    @property
    def rounds(self) -> int:
        return self.loop.rounds

    def final_tests(self) -> list[tuple[str, str, str]]:
        """The final tests in the order they run, as (side, policy, objects): the two-step on both
        object sets, then the baselines in the seen objects' scenes."""
        c = self.collect
        return [("seen", "two-step", c.objects), ("unseen", "two-step", c.unseen_objects),
                *(("seen", b, c.objects) for b in self.loop.baselines)]  # fmt: skip


#: The paper's detector: FRE-Net's first region, the kernel E as printed, no geometric rule.
PAPER_DETECTOR = {
    "selection": "kernel", "kernel": "printed", "region_fallback": False, "max_covered_edge": None,
    "rules": {"max_slope_deg": None, "floor_z": None, "max_planarity_mm": None, "max_ring_gap_mm": None,
              "ring_pits": False, "max_obstacle_mm": None},
}  # fmt: skip


def _paper() -> dict[str, Any]:
    # Table I for both networks (FRE-Net's squared error included), the paper's FRE label over
    # every point, and its detector. At CPU scale: --set sgpa.preset=cpu --set fre.preset=cpu
    # (fre.loss stays the paper's).
    return {"loop": {"preset": "paper"}, "sgpa": {"preset": "paper"},
            "fre": {"preset": "paper", "max_frames": None, "label": "good-fraction", "point_rules": False,
                    "loss": "mse"},
            "detector": PAPER_DETECTOR}  # fmt: skip


def _cpu() -> dict[str, Any]:
    return {"fre": {"epochs": 10, "max_frames": 150}}


def _learned() -> dict[str, Any]:
    # The cpu preset with the learned detector: no hand-written rule, only the simulated bin's
    # floor and walls (the sealed benchmark's ``learned`` row), so that the networks pick every
    # greedy pick, and on a noisy camera, where the rules rule out every point, pick at all.
    from suction_loop.points import learned_detector

    d = learned_detector()
    return {**_cpu(), "loop": {"preset": "learned"}, "detector": {"selection": d.selection, "max_covered_edge": d.max_covered_edge,
                                   "rules": to_table(d.rules)}}  # fmt: skip


def _demo() -> dict[str, Any]:
    return {"loop": {"preset": "demo", "budget": 200, "round_picks": 100, "test_picks": 30, "final_picks": 50},
            "sgpa": {"epochs": 6}, "fre": {"epochs": 6, "max_frames": 50}}  # fmt: skip


def _smoke() -> dict[str, Any]:
    return {"loop": {"preset": "smoke", "budget": 12, "round_picks": 6, "test_picks": 3, "final_picks": 3,
                     "baselines": ["random"]},
            "collect": {"objects": "primitives", "unseen_objects": "primitives-unseen", "rearrange_every": 6},
            "sgpa": {"preset": "smoke"}, "fre": {"preset": "smoke", "max_frames": 6}}  # fmt: skip


#: Presets as the tables they change from ``LearnConfig()``'s defaults.
LEARN_PRESETS = {"paper": _paper, "cpu": _cpu, "learned": _learned, "demo": _demo, "smoke": _smoke}


def learn_preset(name: str, sets: list[str] | tuple[str, ...] = ()) -> LearnConfig:
    """A preset, with ``section.key=value`` overrides applied in order."""
    try:
        tables = LEARN_PRESETS[name]()
    except KeyError:
        raise TrainError(f"unknown learn preset {name!r}; known: {', '.join(LEARN_PRESETS)}") from None
    return apply_sets(from_table(LearnConfig, tables, f"preset {name}"), sets).checked()


def flat(config: Any, prefix: str = "") -> dict[str, Any]:
    """Every setting by its dotted key (``detector.rules.max_obstacle_mm``)."""
    out: dict[str, Any] = {}
    for f in fields(config):
        value = getattr(config, f.name)
        if is_dataclass(value):
            out.update(flat(value, f"{prefix}{f.name}."))
        else:
            out[prefix + f.name] = value
    return out


def differences(a: LearnConfig, b: LearnConfig) -> list[str]:
    """The dotted keys whose values differ."""
    fa, fb = flat(a), flat(b)
    return [k for k in fa if fa[k] != fb[k]]


def to_toml(config: LearnConfig) -> str:
    """The config as ``learn.toml`` (an optional setting that is off reads ``"none"``)."""
    header = ["suction learn: the fully resolved configuration of this run.",
              "Reproduce: suction learn --config learn.toml --out DIR", ""]  # fmt: skip
    return dump_toml({"config_version": CONFIG_VERSION, **to_table(config)}, header)


# -- reading, and the upgrade chain of learn.toml ---------------------------------------------------

#: The version of ``learn.toml``; ``LEARN_TOML.steps`` upgrades older files.
CONFIG_VERSION = 18

#: Written before 18: a None was a comment line of this form (TOML has no null).
_NONE_LINE = re.compile(r"# (\w+) = \(none\)")


def from_toml(path: Path, check: bool = True) -> LearnConfig:
    """A ``learn.toml`` of any version this toolkit reads, as the current ``LearnConfig``; with
    ``check = False`` its settings are not yet checked against each other (``LearnConfig.checked``),
    for a caller that changes some first."""
    try:
        text = path.read_text()
        data = tomllib.loads(text)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise TrainError(f"cannot read learn config {path}: {exc}") from None
    try:
        version = parse_version(data.pop("config_version", 1), str(path))
        if version < (18, 0):
            for line in text.splitlines():
                m = _NONE_LINE.fullmatch(line.strip())
                if m and m.group(1) not in data:
                    data[m.group(1)] = None
        LEARN_TOML.upgrade(data, version, str(path))
        config = from_table(LearnConfig, data, str(path))
        return config.checked() if check else config
    except SuctionError as exc:
        raise TrainError(str(exc)) from None


def _defaults(**old: Any) -> Any:
    """A step that gives files written before some settings existed the values that mean what
    their runs did."""

    def step(doc: Document) -> None:
        for key, value in old.items():
            doc.setdefault(key, value)

    return step


def _centre_in_region(doc: Document) -> None:
    # Until version 5, "surface-centre" sought the centre inside the region, which is now
    # "surface-centre-in-region"; a version 4 file without the key had that default.
    if doc.setdefault("selection", "surface-centre") == "surface-centre":
        doc["selection"] = "surface-centre-in-region"


#: Version 18's tables, and the flat keys of versions 1-17 that go into each (old name: new name).
_TABLES: dict[str, dict[str, str]] = {
    "loop": {k: k for k in ("preset", "budget", "target_success", "round_picks", "test_picks", "final_picks",
                            "baselines", "schedule", "seed")},
    "collect": {k: k for k in ("objects", "unseen_objects", "explore_anywhere", "seal_surface", "rearrange_every",
                               "created")},
    "sgpa": {f"sgpa_{k}": k for k in ("preset", "epochs", "warm_epochs", "balance_classes", "keep", "augment")},
    "fre": {f"fre_{k}": k for k in ("preset", "epochs", "warm_epochs", "init", "augment", "val", "keep",
                                    "max_frames", "frames", "label", "point_rules")},
    "detector": {k: k for k in ("selection", "top_regions", "max_covered_edge")},
    "detector.rules": {k: k for k in ("max_slope_deg", "max_planarity_mm", "max_obstacle_mm", "max_ring_gap_mm",
                                      "ring_pits")},
}  # fmt: skip


def _nest(doc: Document) -> None:
    """17 -> 18: one table per concern."""
    flat_doc = dict(doc)
    doc.clear()
    for table, names in _TABLES.items():
        target = doc
        for part in table.split("."):
            target = target.setdefault(part, {})
        for old, new in names.items():
            if old in flat_doc:
                target[new] = flat_doc.pop(old)
    if flat_doc:
        known = sorted(k for names in _TABLES.values() for k in names)
        raise TrainError(f"unknown keys {', '.join(sorted(flat_doc))}; a version 17 file has {', '.join(known)}")


#: From each version, the step to the next. A version that only added a setting whose default
#: means what the files before it did needs none.
LEARN_TOML = Chain(
    "learn.toml",
    (CONFIG_VERSION, 0),
    {
        (1, 0): ((2, 0), _defaults(fre_label="good-fraction", fre_point_rules=False)),
        (2, 0): ((3, 0), _defaults(selection="kernel")),
        (3, 0): ((4, 0), _defaults(sgpa_keep="best", max_slope_deg=60.0)),
        (4, 0): ((5, 0), _centre_in_region),
        (5, 0): ((6, 0), _defaults(max_planarity_mm=None)),
        (11, 0): ((12, 0), _defaults(max_obstacle_mm=None)),
        (12, 0): ((13, 0), _defaults(seal_surface="collision")),
        (13, 0): ((14, 0), _defaults(max_ring_gap_mm=None, sgpa_augment="none")),
        (14, 0): ((15, 0), _defaults(ring_pits=False)),
        (15, 0): ((16, 0), _defaults(max_covered_edge=None)),
        (17, 0): ((18, 0), _nest),
    },
    minor_newer_ok=False,
    newer_hint="upgrade the toolkit",
)


__all__ = [
    "CONFIG_VERSION",
    "FRE_INITS",
    "LEARN_PRESETS",
    "LEARN_TOML",
    "POLICY_NAMES",
    "CollectSettings",
    "FRESettings",
    "LearnConfig",
    "LoopSettings",
    "SGPASettings",
    "differences",
    "flat",
    "from_toml",
    "learn_preset",
    "to_toml",
]
