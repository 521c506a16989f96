"""The loop's configuration, its presets, and its TOML form (the run folder's ``learn.toml``)."""

from __future__ import annotations

import re
import tomllib
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from sim_collect.seal import SURFACES as SEAL_SURFACES
from suction_data.dataset.fre import FRE_LABELS
from suction_train.config import AUGMENTS
from suction_train.config import PRESETS as TRAIN_PRESETS
from suction_train.errors import TrainError
from suction_train.selection import SELECTIONS

#: The version of ``learn.toml``. 2 added ``fre_label`` and ``fre_point_rules``; a file without
#: ``config_version`` is version 1 and reads with the FRE labels of then (the paper's, no rules).
#: 3 added ``selection``; older files read with the kernel E alone, as their runs picked.
#: 4 added ``sgpa_keep`` and ``max_slope_deg``; older files keep SGPA-Net's best validation epoch
#: and the detector's 60-degree slope rule, as their runs did. 5: "surface-centre" may leave the
#: FRE region for its surface's centre; a version 4 file's "surface-centre" reads as
#: "surface-centre-in-region", as its run picked. 6 added ``max_planarity_mm``; older files have no
#: curvature rule. 7 added ``sgpa_warm_epochs`` and ``fre_warm_epochs``; older files train every round from scratch.
#: 8 added ``top_regions``; older files search FRE-Net's first region, as their runs did.
#: 9 added ``fre_augment``; older files train FRE-Net on its regions as they are ("none").
#: 10 added ``fre_val`` and ``fre_keep``; older files validate FRE-Net on a split by attempt and
#: keep its epoch of least MSE ("attempt", "best"). 11 added ``fre_frames``; older files label the
#: newest frames ("recent"). 12 added ``max_obstacle_mm``; older files have no clearance rule.
#: 13 added ``seal_surface``; older files' runs were judged on the collision shapes ("collision").
#: 14 added ``max_ring_gap_mm`` and ``sgpa_augment``; older files have no curvature rule on the lip's
#: circle and train SGPA-Net on its patches as they are ("none").
#: 15 added ``ring_pits``; older files read the lip's circle with medians alone (False).
#: 16 added ``max_covered_edge``; older files have no rule on faces that run on under neighbours.
#: 17 added ``fre_init``; older files train each round's FRE-Net from random weights ("scratch").
CONFIG_VERSION = 17

#: Where a round's FRE-Net starts (``LearnConfig.fre_init``).
FRE_INITS = ("sgpa", "scratch")


@dataclass(frozen=True)
class LearnConfig:
    """Everything a self-supervised run depends on; ``learn.toml`` in the run folder is this."""

    preset: str = "cpu"
    objects: str = "seen"
    unseen_objects: str = "unseen"
    #: Stop after this many training picks (the paper: 1000 in simulation)...
    budget: int = 1000
    #: ...or as soon as a round's test reaches this success rate (None: run the whole budget).
    target_success: float | None = None
    #: Picks between trainings (the paper: 100), and greedy test picks after each training (50).
    round_picks: int = 100
    test_picks: int = 50
    #: The final test on seen and on unseen objects (the paper: 150 each), and the baselines'.
    final_picks: int = 150
    #: ``first-region`` is the two-step committed to FRE-Net's first region (the paper's, no
    #: fallback) and ``one-random-region`` the paper's random-region baseline: the pair measures
    #: FRE-Net's ranking in picks. ``random-region`` goes on to other random regions as the
    #: two-step detector goes down FRE-Net's order (``evaluate.POLICY_NAMES``).
    baselines: tuple[str, ...] = ("first-region", "one-random-region", "random-region", "full-coverage", "heuristic",
                                  "random")  # fmt: skip
    sgpa_preset: str = "cpu"
    fre_preset: str = "cpu"
    sgpa_epochs: int | None = None
    fre_epochs: int | None = None
    #: Weight SGPA-Net's loss by inverse class frequency. Held picks are 17-35 % of the data, so an
    #: unweighted SGPA-Net rarely says more than 0.5 where it is unsure, and the detector's and the
    #: FRE labels' "good" (P > 0.5) then mean "good beyond doubt": few good points, FRE labels
    #: near 0. Weighted, 0.5 is the point where held and failed are equally likely a priori.
    #: Measured on the demo preset, same scenes: two-step 62 % against 30 % unweighted
    #: (docs/benchmarks.md).
    sgpa_balance_classes: bool = True
    #: Which epoch of each round's SGPA-Net the loop keeps (``TrainConfig.keep``). Not the best on
    #: validation: a round's validation split is a few dozen picks (61 in the demo's round 2), and
    #: its AP kept an epoch-1 network that calls nearly every point good, the worst of six epochs
    #: against the simulator's checks (AUC 0.606 against 0.687 for the last; docs/benchmarks.md).
    sgpa_keep: str = "last"
    #: Warm start: from the second round on, each round's SGPA-Net starts from the previous
    #: round's and trains this many epochs over the whole dataset (None: from scratch, for the
    #: preset's epochs, every round). The dataset grows by a round's picks each round, so the
    #: loop's SGPA training costs grow with the square of the rounds; N epochs instead of the
    #: preset's E divide that cost by about E/N (docs/benchmarks.md).
    sgpa_warm_epochs: int | None = None
    #: The same for FRE-Net, whose rounds train on up to ``fre_max_frames`` frames each: not a
    #: growing cost, but on that CPU the largest stage per round after the first few.
    fre_warm_epochs: int | None = None
    #: Where each round's FRE-Net starts (unless warm-started from the previous round's): "scratch",
    #: random weights (the default), or "sgpa", the round's own SGPA-Net (``checkpoint.sgpa_to_fre``:
    #: its streams, fusion and hidden layers, and its logit of "holds" as the output). The paper
    #: starts both networks from ImageNet's VGG-16, which a user here may not have; FRE-Net learns
    #: from a few bin arrangements a round, SGPA-Net from every pick so far. Retrained on the round-10
    #: frames of three runs, SGPA-Net's start raised FRE-Net's first region of new scenes from 83 % to
    #: 87 % (seen) and 77 % to 78 % (unseen) holding a point the detector may take, and added nothing
    #: on top of ``fre_frames = "spread"`` (docs/benchmarks.md), so it is not the default. With
    #: ``fre_warm_epochs`` only round 1 starts from SGPA-Net, the later rounds from the previous
    #: FRE-Net. With ``fre_val = "episode"`` SGPA-Net has trained on the validation episode's picks,
    #: as the SGPA-Net that labels its frames has: FRE-Net itself has not seen its frames, which is
    #: what a warm start would break. "scratch" is the FRE preset's own start: random weights, or
    #: ImageNet's where the ``paper`` preset finds them (``TrainConfig.pretrained``).
    fre_init: str = "scratch"
    #: FRE-Net's training augmentation (``TrainConfig.augment``): "dihedral" shows each region in
    #: one of its 8 flips and quarter turns per epoch, against FRE-Net fitting the few bin
    #: arrangements its frames come from; "none" is the paper's.
    fre_augment: str = "none"
    #: SGPA-Net's, likewise: "colour" (the default) turns each patch's hue by a random angle and
    #: scales its saturation and brightness, so that SGPA-Net cannot learn which colours failed (one
    #: colour is one object in simulation) and carry that to new objects; "none" is the paper's. On
    #: the eighteenth session's seed 0, retrained on its own data, unseen picks held 135 of 150
    #: against 120 (docs/benchmarks.md).
    sgpa_augment: str = "colour"
    #: FRE-Net's validation frames: "attempt", a share of the training episodes' frames, which
    #: show the very bins it trains on; or "episode", a further episode of other arrangements
    #: (``fre_frame_plan``), which is what a new scene asks of it. With "attempt" its validation
    #: came within 0.01-0.03 of the best region's label while on new scenes it gained about 60 %
    #: of what ranking could (docs/benchmarks.md). The further episode's frames are labelled too,
    #: beyond ``fre_max_frames``. Not with ``fre_warm_epochs``: the previous round's FRE-Net, where
    #: this one starts, trained on that episode. On two rounds of one run, neither "episode" nor
    #: ``fre_keep`` chose FRE-Nets that did better on new scenes (docs/benchmarks.md).
    fre_val: str = "attempt"
    #: Which epoch of each round's FRE-Net the loop keeps (``TrainConfig.keep``): "best" (least
    #: validation MSE), "best-region" (best label of the first-ranked validation regions) or "last".
    fre_keep: str = "best"
    #: FRE labels cost 3,468 SGPA patches a frame: label and train FRE-Net on at most this many
    #: frames (None: all, as in the paper), besides a validation episode's.
    fre_max_frames: int | None = 300
    #: Which frames those are: "recent", every frame of the newest episodes (a few bin
    #: arrangements); or "spread", every Nth frame of every episode so far, N chosen to fit
    #: ``fre_max_frames`` (``BuildConfig.fre_frame_every``), so that FRE-Net sees every
    #: arrangement of the run at the same labelling cost. On rounds 4 and 5 of a `cpu` run, two
    #: training seeds each, spread frames ranked new scenes' regions better (+0.02-0.03 in the
    #: first region's label) and held no more final-test picks (505 against 507 of 600;
    #: docs/benchmarks.md), so "recent" stays the default.
    fre_frames: str = "recent"
    #: What an FRE region's label measures (``suction_data.dataset.fre.FRE_LABELS``): the
    #: probability at its best point ("best-point", the default), the kernel-weighted probability
    #: of its best area ("kernel-area"), or the paper's share of good points ("good-fraction"). The detector picks the best point of the region FRE-Net chooses;
    #: a share of good points favours big faces the network half likes, where picks fail. Same
    #: networks and scenes, 150 seen picks: two-step 74.0 % against 61.3 %, and 68.0 % against
    #: 65.3 % on a second run's networks (docs/benchmarks.md).
    fre_label: str = "best-point"
    #: FRE labels count only points the detector's floor and slope rules allow.
    fre_point_rules: bool = True
    #: How the detector chooses its point among the good ones, in greedy picks, round tests and
    #: the final tests (``suction_train.selection.SELECTIONS``): the kernel's choice moved to the
    #: centre of its smooth surface, past the region's edge if the surface goes on
    #: ("surface-centre", the default) or inside the region ("surface-centre-in-region"), or the
    #: paper's kernel E alone ("kernel"). A 32 px patch cannot see where a heavy object's centre of mass is, and SGPA-Net
    #: rates torque failures as good as holds; against the simulator's checks at every point of
    #: 120 test frames the centre's choice passed more often on 23 of 24 networks (by 6.8 points on
    #: average, level on one), and it gained 5.7 points over 450 real picks (docs/benchmarks.md).
    selection: str = "surface-centre"
    #: The detector's slope rule in every detector of the loop (``TwoStepDetector.max_slope_deg``):
    #: a point steeper than this under the cup is never picked.
    max_slope_deg: float = 40.0
    #: The detector's curvature rule, likewise (``TwoStepDetector.max_planarity_mm``; None: off): a
    #: point where the cup's lip would stand more than this from flat is never picked. 1.0 mm, below
    #: the simulated cup's 1.5 mm: the rule's estimate runs a fifth to a quarter under the seal's
    #: own measure, and at 1.0 the eighteenth session's networks held 405 of 450 seen picks
    #: against 365 at 1.5 (docs/benchmarks.md).
    max_planarity_mm: float | None = 1.0
    #: The detector's clearance rule, likewise (``TwoStepDetector.max_obstacle_mm``; None: off): a
    #: point with anything more than this higher within the cup's reach is never picked.
    max_obstacle_mm: float | None = 10.0
    #: The detector's curvature rule on the depth at the lip's circle, likewise
    #: (``TwoStepDetector.max_ring_gap_mm``; None: off): the quadric of ``max_planarity_mm`` smooths
    #: away narrow grooves (a Rubik's cube's), which this reads. 1.5 mm, the simulated cup's own
    #: tolerance: the measure is the depth's, less its noise.
    max_ring_gap_mm: float | None = 1.5
    #: That rule also reads each sample's third-deepest pixel (``TwoStepDetector.ring_pits``): the
    #: pits where a Rubik's cube's grooves cross are two pixels across, which the median misses.
    ring_pits: bool = True
    #: The detector's rule on covered faces, likewise (``TwoStepDetector.max_covered_edge``; None:
    #: off): a point whose smooth surface is bordered for more than this share of its outline by
    #: something above it is not chosen. Such faces run on under their neighbours.
    max_covered_edge: float | None = 0.4
    #: The two-step detector's search, likewise (``TwoStepDetector.top_regions``): SGPA-Net scores
    #: FRE-Net's best K regions and picks in the one with the best kernel score. 1 is the paper's.
    top_regions: int = 1
    #: Share of exploration picks drawn anywhere in the bin (floor and walls too) rather than on
    #: object pixels: without them the SGPA-Net never learns that the floor does not hold.
    explore_anywhere: float = 0.1
    #: What the simulated cup's lip is probed on, in every collection and test of the run
    #: (``SealParams.surface``): "visual", the objects as the camera renders them, or "collision",
    #: their collision shapes (a mesh's convex decomposition), as runs before the option were judged.
    seal_surface: str = "visual"
    #: Equation (1): "intended" (the default) or "printed" (see suction_loop/schedule.py).
    schedule: str = "intended"
    seed: int = 0
    rearrange_every: int = 50
    #: The simulated clock's start, fixed so that episodes are reproducible byte for byte (training's
    #: float rounding, and with it the networks, varies with the torch thread count).
    created: str = "2026-01-01T00:00:00+00:00"

    def __post_init__(self) -> None:
        checks = {
            "budget": self.budget >= 1,
            # Training scenes are seeded seed * 1000 + round, test scenes from a million up.
            "round_picks": 1 <= self.round_picks <= self.budget and self.rounds < 1000,
            "test_picks": self.test_picks >= 1,
            "final_picks": self.final_picks >= 1,
            "target_success": self.target_success is None or 0 < self.target_success <= 1,
            "sgpa_preset": self.sgpa_preset in TRAIN_PRESETS,
            "fre_preset": self.fre_preset in TRAIN_PRESETS,
            "fre_max_frames": self.fre_max_frames is None or self.fre_max_frames >= 1,
            "fre_frames": self.fre_frames in ("recent", "spread"),
            "schedule": self.schedule in ("intended", "printed"),
            "seal_surface": self.seal_surface in SEAL_SURFACES,
            "rearrange_every": self.rearrange_every >= 1,
            "explore_anywhere": 0 <= self.explore_anywhere <= 1,
            "seed": 0 <= self.seed < 1000,
            "fre_label": self.fre_label in FRE_LABELS,
            "selection": self.selection in SELECTIONS,
            "sgpa_keep": self.sgpa_keep in ("best", "last"),
            "max_slope_deg": 0 < self.max_slope_deg < 90,
            "max_planarity_mm": self.max_planarity_mm is None or self.max_planarity_mm > 0,
            "max_obstacle_mm": self.max_obstacle_mm is None or self.max_obstacle_mm > 0,
            "max_ring_gap_mm": self.max_ring_gap_mm is None or self.max_ring_gap_mm > 0,
            "max_covered_edge": self.max_covered_edge is None or 0 < self.max_covered_edge <= 1,
            "top_regions": 1 <= self.top_regions <= 12,
            "sgpa_warm_epochs": self.sgpa_warm_epochs is None or self.sgpa_warm_epochs >= 1,
            "fre_warm_epochs": self.fre_warm_epochs is None or self.fre_warm_epochs >= 1,
            "fre_init": self.fre_init in FRE_INITS,
            "fre_augment": self.fre_augment in AUGMENTS,
            "sgpa_augment": self.sgpa_augment in AUGMENTS,
            "fre_val": self.fre_val in ("attempt", "episode"),
            "fre_keep": self.fre_keep in ("best", "best-region", "last"),
        }
        for name, ok in checks.items():
            if not ok:
                raise TrainError(f"learn config {name}={getattr(self, name)!r} is not valid")
        if self.fre_init == "sgpa":
            from suction_train.config import preset as train_preset

            # Registered models are named TASK-TRUNK; the SGPA-Net's trunk must be the FRE-Net's.
            trunks = [train_preset(name, task).model.split("-", 1)[1]  # type: ignore[arg-type]
                      for name, task in ((self.sgpa_preset, "sgpa"), (self.fre_preset, "fre"))]  # fmt: skip
            if trunks[0] != trunks[1]:
                raise TrainError(
                    f"learn config fre_init='sgpa' starts FRE-Net from SGPA-Net, which needs one trunk: "
                    f"sgpa_preset {self.sgpa_preset!r} trains {trunks[0]}, fre_preset {self.fre_preset!r} {trunks[1]}"
                )
        if self.fre_val == "episode" and self.fre_warm_epochs is not None:
            raise TrainError(
                "learn config fre_val='episode' cannot be used with fre_warm_epochs: a warm-started FRE-Net "
                "has trained on the older episode it would validate on"
            )
        from suction_loop.evaluate import POLICY_NAMES

        unknown = set(self.baselines) - set(POLICY_NAMES)
        if unknown:
            raise TrainError(f"learn config baselines: unknown {', '.join(sorted(unknown))}")

    @property
    def rounds(self) -> int:
        return -(-self.budget // self.round_picks)

    def final_tests(self) -> list[tuple[str, str, str]]:
        """The final tests in the order they run, as (side, policy, objects): the two-step on both
        object sets, then the baselines in the seen objects' scenes."""
        return [("seen", "two-step", self.objects), ("unseen", "two-step", self.unseen_objects),
                *(("seen", b, self.objects) for b in self.baselines)]  # fmt: skip

    def detector_kw(self) -> dict[str, Any]:
        """The settings every detector of the run is built with (``TwoStepDetector``'s keywords):
        its greedy picks, round tests, final tests, and benchmarks that rebuild them."""
        return {"selection": self.selection, "max_slope_deg": self.max_slope_deg,
                "max_planarity_mm": self.max_planarity_mm, "max_obstacle_mm": self.max_obstacle_mm,
                "max_ring_gap_mm": self.max_ring_gap_mm, "ring_pits": self.ring_pits,
                "max_covered_edge": self.max_covered_edge, "top_regions": self.top_regions}  # fmt: skip


def _demo() -> LearnConfig:
    return LearnConfig(preset="demo", budget=200, round_picks=100, test_picks=30, final_picks=50,
                       sgpa_epochs=6, fre_epochs=6, fre_max_frames=50)  # fmt: skip


def _smoke() -> LearnConfig:
    return LearnConfig(preset="smoke", objects="primitives", unseen_objects="primitives-unseen", budget=12,
                       round_picks=6, test_picks=3, final_picks=3, baselines=("random",), sgpa_preset="smoke",
                       fre_preset="smoke", fre_max_frames=6, rearrange_every=6)  # fmt: skip


LEARN_PRESETS = {
    "paper": lambda: LearnConfig(
        preset="paper", sgpa_preset="paper", fre_preset="paper", fre_max_frames=None
    ),
    "cpu": lambda: LearnConfig(preset="cpu", fre_epochs=10, fre_max_frames=150),
    "demo": _demo,
    "smoke": _smoke,
}


def learn_preset(name: str, **overrides: Any) -> LearnConfig:
    """A preset with options overriding it (None: keep the preset's value)."""
    try:
        base = LEARN_PRESETS[name]()
    except KeyError:
        raise TrainError(f"unknown learn preset {name!r}; known: {', '.join(LEARN_PRESETS)}") from None
    changes = {k: v for k, v in overrides.items() if v is not None}
    unknown = set(changes) - {f.name for f in fields(LearnConfig)}
    if unknown:
        raise TrainError(f"unknown learn options: {', '.join(sorted(unknown))}")
    return replace(base, **changes)


def to_toml(config: LearnConfig) -> str:
    """The config as TOML (``None`` values are written as comments: TOML has no null)."""

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, tuple | list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    lines = [
        "# suction learn: the fully resolved configuration of this run.",
        "# Reproduce: suction learn --config learn.toml --out DIR",
        "",
        f"config_version = {CONFIG_VERSION}",
    ]
    for key, v in asdict(config).items():
        lines.append(f"# {key} = (none)" if v is None else f"{key} = {value(v)}")
    return "\n".join(lines) + "\n"


_NONE_LINE = re.compile(r"# (\w+) = \(none\)")


def from_toml(path: Path) -> LearnConfig:
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise TrainError(f"cannot read learn config {path}: {exc}") from None
    version = data.pop("config_version", 1)
    if not isinstance(version, int) or isinstance(version, bool):
        raise TrainError(f"{path}: config_version must be a whole number, got {version!r}")
    if version > CONFIG_VERSION:
        raise TrainError(
            f"{path}: config_version {version!r} is newer than this toolkit reads ({CONFIG_VERSION})"
        )
    names = {f.name for f in fields(LearnConfig)}
    # TOML has no null: ``to_toml`` writes a None as a comment of this form, which reads back as
    # None (not as the field's default, which may be a number: ``fre_max_frames``).
    for line in path.read_text().splitlines():
        m = _NONE_LINE.fullmatch(line.strip())
        if m and m.group(1) in names and m.group(1) not in data:
            data[m.group(1)] = None
    unknown = set(data) - names
    if unknown:
        raise TrainError(f"{path}: unknown keys {', '.join(sorted(unknown))}")
    if version < 2:
        # Written before the FRE label options: its runs labelled FRE regions as the paper does.
        data.setdefault("fre_label", "good-fraction")
        data.setdefault("fre_point_rules", False)
    if version < 3:
        data.setdefault("selection", "kernel")  # before the option, every run picked with kernel E
    if version < 4:
        data.setdefault("sgpa_keep", "best")  # before the option, the trainer kept the best epoch
        data.setdefault("max_slope_deg", 60.0)  # and the detector's slope rule was 60 degrees
    if version < 6:
        data.setdefault("max_planarity_mm", None)  # before the option, no curvature rule
    if version < 11:
        data.setdefault("fre_frames", "recent")  # before the option, the newest frames
    if version < 12:
        data.setdefault("max_obstacle_mm", None)  # before the option, no clearance rule
    if version < 13:
        data.setdefault("seal_surface", "collision")  # before the option, rays hit collision shapes
    if version < 14:
        data.setdefault("max_ring_gap_mm", None)  # before the option, the quadric's rule alone
        data.setdefault("sgpa_augment", "none")
    if version < 15:
        data.setdefault("ring_pits", False)  # before the option, the circle's medians alone
    if version < 16:
        data.setdefault("max_covered_edge", None)  # before the option, covered faces were taken
    if version < 17:
        data.setdefault("fre_init", "scratch")  # before the option, FRE-Net started from random weights
    if version == 4:
        data.setdefault("selection", "surface-centre")  # version 4's default, which stayed in the region
    if version < 5 and data.get("selection") == "surface-centre":
        data["selection"] = "surface-centre-in-region"  # the centre was sought inside the region
    for key, value in data.items():
        _check_type(path, key, value)
    if "baselines" in data:
        data["baselines"] = tuple(data["baselines"])
    return LearnConfig(**data)


_TYPES: dict[str, tuple[type, ...]] = {"int": (int,), "float": (int, float), "str": (str,), "bool": (bool,)}


def _check_type(path: Path, key: str, value: Any) -> None:
    """A value of the field's type (from its annotation), so that a hand-edited file fails with
    the key's name rather than deep inside a check."""
    annotation = str(next(f.type for f in fields(LearnConfig) if f.name == key))
    if value is None:
        if "None" not in annotation:
            raise TrainError(f"{path}: {key} cannot be empty")
        return
    if annotation.startswith("tuple["):
        ok = isinstance(value, list) and all(isinstance(v, str) for v in value)
        want = "a list of names"
    else:
        allowed = tuple(t for name in annotation.split(" | ") for t in _TYPES.get(name, ()))
        ok = not allowed or (
            isinstance(value, allowed) and (bool in allowed or not isinstance(value, bool))
        )
        want = " or ".join(n for n in annotation.split(" | ") if n != "None")
    if not ok:
        raise TrainError(f"{path}: {key} = {value!r} is not {want}")
