"""The build configuration: every number that shapes a dataset, named, checked and recorded."""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, Literal

from suction_data.dataset.fre import FRE_LABELS, TRUTH_LABELS
from suction_data.dataset.point_rules import OBSTACLE_PIXELS, RING_NOISE_SIGMAS, PointRules
from suction_data.errors import ConfigError
from suction_data.geometry import GRID_SIZE, PATCH_SIZE, REGION_COLS, REGION_ROWS, REGION_SIZE

SplitUnit = Literal["episode", "attempt"]


#: Settings added after format 1.1, with the value that means what 1.1 did (the 1.1 -> 1.2 step
#: writes these into old build configs).
ADDED_SINCE_1_1: dict[str, Any] = {
    "fre_point_rules": False,
    "fre_label": "good-fraction",
    "floor_z": 0.0,
    "floor_margin_m": 0.01,
}

#: Settings added since without a format change, with the value that means what the toolkits
#: before them did. At that value a setting is left out of the written config (and so of its
#: digest), so that a dataset that does not use it stays one that older toolkits can extend.
ADDED_OPTIONAL: dict[str, Any] = {
    "fre_max_planarity_mm": None,
    "val_episodes": (),
    "probes_only": (),
    "fre_frame_every": 1,
    "fre_max_obstacle_mm": None,
    "fre_max_ring_gap_mm": None,
    "fre_ring_pits": False,
    "fre_clearance_mm": PointRules.clearance_mm,
    "fre_skip_repeats": False,
    "spread_radius_px": 0,
    "spread_max_step_mm": 2.0,
    "fre_bin_walls_m": None,
}

#: How ``fre_rules`` is stored: one key per rule, named as the point rules were before they were
#: one ``PointRules`` (so that the configs, and the digests, of existing datasets stay theirs).
#: The slope rule and its percentile are the relabelling's unless ``fre_max_slope_deg`` and
#: ``fre_percentile`` say otherwise, as they were before those keys.
_RULE_KEYS = {
    "floor_z": "floor_z",
    "floor_margin_m": "floor_margin_m",
    "fre_max_planarity_mm": "max_planarity_mm",
    "fre_max_obstacle_mm": "max_obstacle_mm",
    "fre_max_ring_gap_mm": "max_ring_gap_mm",
    "fre_ring_pits": "ring_pits",
    "fre_clearance_mm": "clearance_mm",
    "fre_bin_walls_m": "bin_walls_m",
}


@dataclass(frozen=True)
class BuildConfig:
    """How episodes become SGPA and FRE samples.

    The gradient measure is the surface slope under the cup in degrees (depth gradient scaled by
    focal length over depth, so it means the same for any camera and distance);
    ``gradient_threshold_deg`` was chosen from the histogram in ``docs/dataset-format.md``.
    """

    patch_size: int = PATCH_SIZE
    rotations: int = 16
    #: Radius (px) of the disc around the pick in which the depth gradient is measured. None: the
    #: cup's own footprint, from its diameter, the focal length and the depth at the pick.
    gradient_radius_px: int | None = None
    #: A held sample whose gradient measure exceeds this is relabelled negative (paper III.C).
    gradient_threshold_deg: float = 60.0
    #: The gradient measure: this percentile of the slope inside the disc (high, so that a thin
    #: edge crossing the disc counts).
    gradient_percentile: float = 95.0
    #: Stored unit of depth patches: uint16 millimetres, or float32 metres.
    depth_unit: Literal["mm", "m"] = "mm"
    val_fraction: float = 0.3
    split_seed: int = 0
    split_by: SplitUnit = "episode"
    #: Episodes (by the sha256 of their file) whose samples all go to the validation split
    #: whatever the rule above says: recordings held out on purpose, such as another day's bins
    #: or the loop's FRE frames of other arrangements than those it trains on.
    val_episodes: tuple[str, ...] = ()
    #: Episodes (by the sha256 of their file) that give their probes' rows and their FRE frames but
    #: no pick rows: a collection wanted for what its probes measured whose picks were made by
    #: another policy (an oracle's, replayed beside a run's own picks) and would count as the run's.
    probes_only: tuple[str, ...] = ()
    region_size: int = REGION_SIZE
    region_rows: int = REGION_ROWS
    region_cols: int = REGION_COLS
    grid_size: int = GRID_SIZE
    #: Probability above which the SGPA scorer calls a point good when labelling FRE regions.
    fre_good_threshold: float = 0.5
    #: FRE labels count a point as good only where the detector could take it: not ruled out by
    #: these rules (``suction_data.dataset.point_rules``; the floor rule needs the episode's camera
    #: pose, and the cup is each episode's own); None: every point counts. Without them a young
    #: SGPA-Net's love of bare floor and steep faces teaches FRE-Net to prefer regions where the
    #: detector then finds nothing to take.
    fre_rules: PointRules | None = field(default_factory=PointRules)
    #: What a region's label measures (``suction_data.dataset.fre.FRE_LABELS``): the probability
    #: at the region's best point, which is what the detector picks there; the kernel-weighted
    #: probability of its best area; the paper's share of good points; or "probe-fraction", the
    #: share of the frame's probes in the region that held (simulation's truth, no model: only
    #: frames with probes in every region become FRE samples).
    fre_label: str = "best-point"
    #: FRE frames come from every this-many-th attempt of each episode in each split (its attempts
    #: 0, N, 2N, ... there; 1: every attempt). The frames of one bin arrangement differ by a picked
    #: object or two, and labelling a frame costs thousands of SGPA patches: a stride spreads a
    #: labelling budget over more arrangements. SGPA samples, and the FRE frames of
    #: ``val_episodes``, come from every attempt whatever this says.
    fre_frame_every: int = 1
    #: Leave out an FRE frame that repeats its episode's previous attempt's frame byte for byte: a
    #: pick that failed before it touched anything (the seal or wrench checks) leaves the bin as it
    #: was, and on a camera without noise the next frame is the same, to be labelled again for the
    #: same label. Such a frame does not count towards ``fre_frame_every``; its SGPA samples are
    #: kept (another point was tried). A real camera's frames always differ: it changes nothing there.
    fre_skip_repeats: bool = False
    #: A pick's label also labels the points this many pixels from it, eight about a circle, that
    #: lie on the same surface (``label_source = "spread"``; 0: none). A pick labels one point of
    #: a surface whose neighbours a cup a few millimetres over would meet alike; each neighbour
    #: gets the pick's reading, relabelled by its own slope as the pick is.
    spread_radius_px: int = 0
    #: A neighbour is on the pick's surface when its depth is within this many millimetres of the
    #: pick's (and it has a reading).
    spread_max_step_mm: float = 2.0
    #: Rows per Parquet row group: the unit of random access and of splitting across workers.
    row_group_rows: int = 256

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> ConfigError:
            return ConfigError(f"build config {name}={getattr(self, name)!r}: {why}")

        if self.patch_size < 8 or self.patch_size % 2:
            raise bad("patch_size", "must be an even number of pixels, at least 8")
        if not 1 <= self.rotations <= 360:
            raise bad("rotations", "must be between 1 and 360")
        if self.gradient_radius_px is not None and not 0 < self.gradient_radius_px <= self.patch_size // 2:
            raise bad("gradient_radius_px", f"must be in 1..{self.patch_size // 2}")
        if not 0 < self.gradient_threshold_deg < 90:
            raise bad("gradient_threshold_deg", "must be between 0 and 90 degrees")
        if not 0 < self.gradient_percentile <= 100:
            raise bad("gradient_percentile", "must be in (0, 100]")
        if self.depth_unit not in ("mm", "m"):
            raise bad("depth_unit", "must be 'mm' or 'm'")
        if not 0 <= self.val_fraction < 1:
            raise bad("val_fraction", "must be in [0, 1)")
        if self.split_by not in ("episode", "attempt"):
            raise bad("split_by", "must be 'episode' or 'attempt'")
        # A list read back from JSON becomes the tuple that the config compares and hashes as;
        # sorted, so that the same episodes given in another order are the same config.
        for name in ("val_episodes", "probes_only"):
            object.__setattr__(self, name, tuple(sorted(set(getattr(self, name)))))
            if not all(isinstance(h, str) and re.fullmatch("[0-9a-f]{64}", h) for h in getattr(self, name)):
                raise bad(name, "must be the sha256 hex digests of episode files")
        if self.region_size < self.patch_size:
            raise bad("region_size", "must be at least the patch size")
        if min(self.region_rows, self.region_cols, self.grid_size) < 1:
            raise bad("grid_size", "region rows, columns and grid size must be at least 1")
        if not 0 < self.fre_good_threshold < 1:
            raise bad("fre_good_threshold", "must be in (0, 1)")
        if self.fre_label not in FRE_LABELS:
            raise bad("fre_label", f"must be one of {', '.join(FRE_LABELS)}")
        if self.fre_rules is not None and not isinstance(self.fre_rules, PointRules):
            raise bad("fre_rules", "must be point rules, or none")
        if not (isinstance(self.fre_frame_every, int) and self.fre_frame_every >= 1):
            raise bad("fre_frame_every", "must be an integer, at least 1")
        if not isinstance(self.fre_skip_repeats, bool):
            raise bad("fre_skip_repeats", "must be true or false")
        if not (isinstance(self.spread_radius_px, int) and 0 <= self.spread_radius_px <= self.patch_size // 2):
            raise bad("spread_radius_px", f"must be an integer in 0..{self.patch_size // 2}")
        if not 0 < self.spread_max_step_mm <= 100:
            raise bad("spread_max_step_mm", "must be in (0, 100] millimetres")
        if self.row_group_rows < 1:
            raise bad("row_group_rows", "must be at least 1")

    @property
    def fre_label_rule(self) -> str:
        """What an FRE label means under this config, as recorded with each labelled shard:
        frames labelled by one model under another rule are labelled again."""
        if self.fre_label in TRUTH_LABELS:
            return f"{self.fre_label}, the frame's probes"  # no threshold, no point rule
        rules, r = "", self.fre_rules
        if r is not None:
            rules = ", point rules"
            if r.max_slope_deg != self.gradient_threshold_deg:
                rules += ", no slope rule" if r.max_slope_deg is None else f", slope under {r.max_slope_deg:g} deg"
            if r.max_planarity_mm is not None:
                rules += f" with lip under {r.max_planarity_mm:g} mm"
            if r.max_ring_gap_mm is not None:
                rules += f", lip's circle under {r.max_ring_gap_mm:g} mm ({RING_NOISE_SIGMAS:g} sd)"
                rules += " with pits" if r.ring_pits else ""
            if r.bin_walls_m is not None:
                rules += ", clear of the bin's walls"
            if r.max_obstacle_mm is not None:
                # The pixel count names the rule's form: frames labelled before it are labelled again.
                rules += f", nothing {r.max_obstacle_mm:g} mm higher in reach ({OBSTACLE_PIXELS} px)"
        return f"{self.fre_label}, good above {self.fre_good_threshold:g}{rules}"

    @property
    def rotated_crop(self) -> int:
        """Side of the crop that is rotated before its centre is cut, so no corner is blank."""
        side = int(-(-self.patch_size * 2**0.5 // 1)) + 2
        return side + side % 2

    def to_json(self) -> dict[str, Any]:
        doc = asdict(self)
        rules = self.fre_rules or PointRules()
        del doc["fre_rules"]
        doc["fre_point_rules"] = self.fre_rules is not None
        for key, name in _RULE_KEYS.items():
            doc[key] = getattr(rules, name) if self.fre_rules is not None else ADDED_OPTIONAL.get(key, getattr(rules, name))
        if self.fre_rules is not None:
            if rules.max_slope_deg != self.gradient_threshold_deg:
                doc["fre_max_slope_deg"] = rules.max_slope_deg
            if rules.percentile != self.gradient_percentile:
                doc["fre_percentile"] = rules.percentile
        return {k: v for k, v in doc.items() if not (k in ADDED_OPTIONAL and v == ADDED_OPTIONAL[k])}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> BuildConfig:
        data = dict(data)
        rule_keys = {*_RULE_KEYS, "fre_point_rules", "fre_max_slope_deg", "fre_percentile"}
        stored = {k: data.pop(k) for k in list(data) if k in rule_keys}
        known = {f.name for f in fields(cls)} - {"fre_rules"}
        unknown = set(data) - known
        if unknown:
            raise ConfigError(f"unknown build config keys: {', '.join(sorted(unknown))}")
        base = cls(**data)  # checks the other settings
        if not stored.get("fre_point_rules", True):
            return replace(base, fre_rules=None)
        settings = {name: stored.get(key, ADDED_OPTIONAL.get(key, ADDED_SINCE_1_1.get(key))) for key, name in _RULE_KEYS.items()}
        if isinstance(walls := settings["bin_walls_m"], list):  # JSON has no tuple
            settings["bin_walls_m"] = tuple(walls)
        settings["max_slope_deg"] = stored.get("fre_max_slope_deg", base.gradient_threshold_deg)
        settings["percentile"] = stored.get("fre_percentile", base.gradient_percentile)
        try:
            rules = PointRules(**settings)  # type: ignore[arg-type]  # checked by PointRules itself
        except (TypeError, ConfigError) as exc:
            raise ConfigError(f"build config point rules: {exc}") from None
        return replace(base, fre_rules=rules)

    @property
    def digest(self) -> str:
        """A short hash of the config: datasets built with different configs do not mix.

        A setting added by a later format version enters the hash only when it differs from
        what the versions before it did (``ADDED_SINCE_1_1``), so a config read back from an older
        dataset hashes to the digest it was stored under, and its shards still match."""
        kept = {
            k: v for k, v in self.to_json().items() if not (k in ADDED_SINCE_1_1 and v == ADDED_SINCE_1_1[k])
        }
        return hashlib.sha256(json.dumps(kept, sort_keys=True).encode()).hexdigest()[:16]
