"""The detector's settings (``DetectorConfig``) and where its networks run (``RuntimeConfig``).

One declaration each. ``suction learn`` holds a ``DetectorConfig`` as its ``[detector]`` table, and
``suction evaluate`` and ``suction detect`` read the same table from ``--config`` and ``--set
detector.key=value``. The measurements behind the defaults are in ``docs/experiments/``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from suction_data.dataset.point_rules import PointRules
from suction_data.geometry import GRID_SIZE, REGION_COLS, REGION_ROWS, REGION_SIZE
from suction_train.errors import TrainError
from suction_train.selection import CENTRING, KERNEL_INPUTS, KERNELS, SELECTIONS


@dataclass(frozen=True)
class DetectorConfig:
    """How the two-step detector chooses a pick, given its two networks."""

    #: The geometric rules: a point they rule out is never chosen, whatever SGPA-Net says.
    rules: PointRules = field(default_factory=PointRules)
    #: How the point is chosen among the good ones: the kernel's choice moved to the good point
    #: nearest the centre of its smooth surface, looking past the region's edge
    #: ("surface-centre") or not ("surface-centre-in-region"); or the kernel E alone ("kernel",
    #: the paper's). A 32 px patch cannot see where a heavy object's centre of mass is.
    selection: str = "surface-centre"
    #: A region without a good point hands over to the next in FRE-Net's order. Without fallback
    #: the detector commits to its first region, as the paper describes its test: its best guess
    #: there, or a blind pick at the region's centre where geometry rules out all of it.
    region_fallback: bool = True
    #: SGPA-Net scores FRE-Net's best K regions and picks in the one with the best kernel score;
    #: the rest follow in FRE-Net's order as fallbacks. 1 is the paper's.
    top_regions: int = 1
    #: Candidate points a region side: 17 is the paper's 289. At 25 they lie 4 px apart, the
    #: fully convolutional SGPA-Net's stride (``sgpa.model = "sgpa-dense"``), which then scores all
    #: 625 in one pass over the region; with a patch network each point is a patch. Full coverage
    #: and the search past a region's edge use the same spacing.
    grid: int = GRID_SIZE
    #: The selection kernel: "symmetric" (the paper's E made symmetric), "printed" (as printed),
    #: "point" (none: the most probable good point), or "distance" (the good point farthest from
    #: any that is not: ``selection.DistanceKernel``).
    kernel: str = "symmetric"
    #: What the kernel is convolved with: "good", the binary map of good points (the paper's), or
    #: "probability", SGPA-Net's probability at them, so that of two good areas the surer wins.
    kernel_input: str = "good"
    #: SGPA-Net's P(good) above which a point is good (at or below 0 every allowed point is good:
    #: the detector's cost with every point searched).
    good_threshold: float = 0.5
    #: As a policy, with no good point anywhere: pick the most probable allowed point anyway
    #: (true), or report the bin as empty (false), which ends the arrangement.
    best_guess: bool = True
    #: A good point whose smooth surface is bordered for more than this share of its outline by
    #: something standing above it is not chosen (such a face runs on under its neighbours, and the
    #: centre of what is seen is not the object's); none: off.
    max_covered_edge: float | None = 0.4

    def __post_init__(self) -> None:
        regions = REGION_ROWS * REGION_COLS
        checks = {
            "selection": (self.selection in SELECTIONS, f"one of {', '.join(SELECTIONS)}"),
            "top_regions": (
                isinstance(self.top_regions, int) and 1 <= self.top_regions <= regions,
                f"a whole number from 1 to {regions}",
            ),
            "kernel": (self.kernel in KERNELS, f"one of {', '.join(KERNELS)}"),
            "kernel_input": (self.kernel_input in KERNEL_INPUTS, f"one of {', '.join(KERNEL_INPUTS)}"),
            "grid": (isinstance(self.grid, int) and 3 <= self.grid <= REGION_SIZE, f"a whole number from 3 to {REGION_SIZE}"),
            "good_threshold": (self.good_threshold < 1, "below 1"),
            "max_covered_edge": (
                self.max_covered_edge is None or 0 < self.max_covered_edge <= 1,
                "a share in (0, 1], or none",
            ),
        }
        for name, (ok, want) in checks.items():
            if not ok:
                raise TrainError(f"detector {name} = {getattr(self, name)!r}: must be {want}")

    def hand_written_rules(self) -> list[str]:
        """The hand-written geometric judgements this detector makes beside SGPA-Net: the point
        rules that are on (``PointRules.hand_written``), the covered-face rule, and a selection
        that moves the kernel's choice to the centre of its surface. Empty: the networks choose."""
        rules = [f"rules.{name}" for name in self.rules.hand_written()]
        if self.max_covered_edge is not None:
            rules.append("max_covered_edge")
        if self.selection in CENTRING:
            rules.append(f"selection = {self.selection}")
        return rules


#: ``RuntimeConfig.precision``'s values: "auto" is bf16 autocast with channels-last where the
#: hardware runs it faster (CUDA, a CPU with AMX or AVX-512 BF16), fp32 elsewhere.
PRECISIONS = ("auto", "fp32", "bf16")


@dataclass(frozen=True)
class RuntimeConfig:
    """Where and how the detector's networks run. None of it changes which pick is chosen beyond
    bf16's rounding."""

    #: "cuda", "cpu", or none: CUDA when there is one.
    device: str | None = None
    precision: str = "auto"
    #: ``torch.compile`` the networks (tens of seconds once, then faster picks).
    compile: bool = False
    #: Patches per network call (none: the runtime's default, ``inference.default_max_batch``).
    max_batch: int | None = None

    def __post_init__(self) -> None:
        if self.precision not in PRECISIONS:
            raise TrainError(f"runtime precision = {self.precision!r}: must be one of {', '.join(PRECISIONS)}")
        if self.device not in (None, "cpu", "cuda") and not str(self.device).startswith("cuda:"):
            raise TrainError(f"runtime device = {self.device!r}: must be cpu, cuda, cuda:N or none")
        if self.max_batch is not None and self.max_batch < 1:
            raise TrainError(f"runtime max_batch = {self.max_batch!r}: must be at least 1, or none")


__all__ = ["PRECISIONS", "DetectorConfig", "RuntimeConfig"]
