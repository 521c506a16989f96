"""Training configurations and their presets: the paper's Table I, a CPU preset, a smoke preset."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import TYPE_CHECKING, Any, Literal

from suction_train.errors import TrainError

if TYPE_CHECKING:
    from suction_train.models import Task

Precision = Literal["auto", "fp32", "bf16"]
#: ``TrainConfig.augment``'s parts, joined by "+" in this order ("dihedral+colour+depth-noise").
AUGMENT_PARTS = ("dihedral", "colour", "depth-noise")
#: ``TrainConfig.augment``'s values: "none", or any of the parts in their order.
AUGMENTS = ("none", *("+".join(p for i, p in enumerate(AUGMENT_PARTS) if mask >> i & 1) for mask in range(1, 8)))


@dataclass(frozen=True)
class TrainConfig:
    task: Task
    model: str
    optimizer: Literal["sgd", "adam"]
    lr: float
    epochs: int
    batch_size: int
    momentum: float = 0.0
    weight_decay: float = 0.0
    #: "auto": bf16 autocast with channels-last on a CPU with AMX or on CUDA; else fp32.
    precision: Precision = "auto"
    seed: int = 0
    num_workers: int = 0
    #: ImageNet weights: "auto" (torchvision's file if already in torch's hub cache), a path, or None.
    pretrained: str | None = "auto"
    #: Weight the loss by inverse class frequency (SGPA only); the paper uses plain cross-entropy.
    balance_classes: bool = False
    shuffle_buffer: int = 4096
    #: Which epoch the run keeps as its model: the best on the validation split (AP for SGPA-Net,
    #: MSE for FRE-Net, its loss for a ranking FRE-Net), or the last. A validation split of a few dozen picks can rank an
    #: undertrained epoch first (docs/training.md). "best-region" (FRE only): the epoch whose
    #: first-ranked regions of the validation frames hold the best labels, which is what the
    #: detector uses; meant for validation frames that show other bins than training's.
    keep: Literal["best", "best-region", "last"] = "best"
    #: A run folder (or its ``model.safetensors``) of the same model whose kept weights start this
    #: training instead of ImageNet's or random ones: fine-tuning a network on new picks (a
    #: sim-trained SGPA-Net on real ones), or the loop's warm start. For an FRE-Net, also an
    #: SGPA-Net of its trunk (``checkpoint.sgpa_to_fre``). None: train from scratch.
    init_from: str | None = None
    #: Training-time augmentation: "dihedral" shows each sample in one of its 8 flips and quarter
    #: turns, drawn per sample and epoch (a region's pickability does not change when the overhead
    #: view is turned or mirrored); "colour" turns each sample's hue by a random angle and scales
    #: its saturation and brightness (``data.colour_jitter``: a face's colour does not decide whether
    #: it holds); "depth-noise" adds a depth camera's noise and holes to each patch
    #: (``data.depth_noise``: a network trained on perfect simulated depth meets a real camera's);
    #: parts join with "+" ("dihedral+colour"); "none", the paper's. SGPA's dataset already holds 16
    #: rotations.
    augment: str = "none"
    #: FRE-Net's loss against its soft labels: "bce", cross-entropy on the logit (its gradient
    #: never vanishes); "mse", the paper's squared error of the sigmoid output; or "rank", a
    #: listwise loss over each frame's regions (``train.FrameRankLoss``): only their order counts,
    #: which is all the detector reads of FRE-Net, and batches hold whole frames.
    fre_loss: Literal["bce", "mse", "rank"] = "bce"
    #: SGPA only: how often each training row is shown per epoch, by where its label comes from
    #: (``label_source``): a pick's vacuum reading, a probe's verdict (simulation's checks at a
    #: pixel, without a pick), or a pick's reading spread to a point beside it on the same surface
    #: (``BuildConfig.spread_radius_px``; training split only). A weight w shows a row floor(w)
    #: times plus once more with probability w - floor(w), drawn per epoch; 0 leaves the source
    #: out, validation included.
    pick_weight: float = 1.0
    probe_weight: float = 1.0
    spread_weight: float = 1.0

    def __post_init__(self) -> None:
        # Imported here: the models bring torch, which the CLI's start (`suction --help`) need not load.
        from suction_train.models import model_spec

        spec = model_spec(self.model)
        if spec.task != self.task:
            raise TrainError(f"model {self.model!r} is a {spec.task} model, not {self.task}")
        checks = {
            "optimizer": self.optimizer in ("sgd", "adam"),
            "lr": self.lr > 0,
            "epochs": self.epochs >= 1,
            "batch_size": self.batch_size >= 2,
            "momentum": 0 <= self.momentum < 1,
            "weight_decay": self.weight_decay >= 0,
            "precision": self.precision in ("auto", "fp32", "bf16"),
            "num_workers": self.num_workers >= 0,
            "balance_classes": not (self.balance_classes and self.task == "fre"),
            "keep": self.keep in ("best", "last") or (self.keep == "best-region" and self.task == "fre"),
            "augment": self.augment in AUGMENTS,
            "fre_loss": self.fre_loss == "bce" or (self.fre_loss in ("mse", "rank") and self.task == "fre"),
            "pick_weight": 0 <= self.pick_weight <= 100 and (self.pick_weight == 1 or self.task == "sgpa"),
            "probe_weight": 0 <= self.probe_weight <= 100 and (self.probe_weight == 1 or self.task == "sgpa"),
            "spread_weight": 0 <= self.spread_weight <= 100 and (self.spread_weight == 1 or self.task == "sgpa"),
        }
        for name, ok in checks.items():
            if not ok:
                raise TrainError(f"train config {name}={getattr(self, name)!r} is not valid")
        if self.pick_weight + self.probe_weight == 0:
            raise TrainError("train config: pick_weight and probe_weight are both 0, which leaves no row")

    @property
    def weights(self) -> tuple[float, float, float]:
        """(pick, probe, spread): ``data.ShardStream``'s weights."""
        return (self.pick_weight, self.probe_weight, self.spread_weight)

    @property
    def loss(self) -> str:
        if self.task == "sgpa":
            return "CrossEntropyLoss"
        return {"mse": "MSELoss(sigmoid)", "rank": "FrameRankLoss"}.get(self.fre_loss, "BCEWithLogitsLoss")

    def to_json(self) -> dict[str, Any]:
        doc = {**asdict(self), "loss": self.loss}
        if doc["init_from"] is None:
            # Left out while off, so the config.json of a run from scratch is what it was before
            # the option, and such runs still resume.
            del doc["init_from"]
        for key, off in (("augment", "none"), ("fre_loss", "bce"), ("pick_weight", 1.0), ("probe_weight", 1.0),
                         ("spread_weight", 1.0)):
            if doc[key] == off:
                del doc[key]  # likewise
        return doc

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> TrainConfig:
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


def paper(task: Task) -> TrainConfig:
    """Table I of the paper, with VGG-16. Batch size is not given there; 64 is our choice."""
    if task == "sgpa":
        return TrainConfig("sgpa", "sgpa-vgg16", "sgd", lr=1e-3, momentum=0.9, weight_decay=1e-5, epochs=100, batch_size=64)
    return TrainConfig("fre", "fre-vgg16", "adam", lr=1e-3, epochs=300, batch_size=64, fre_loss="mse")


def cpu(task: Task) -> TrainConfig:
    """The best validation we measured within minutes on the 2-core CPU (docs/training.md): the
    compact trunk with batch norm, bf16 + channels-last, Adam, fewer epochs."""
    if task == "sgpa":
        return TrainConfig("sgpa", "sgpa-compact", "adam", lr=1e-3, epochs=8, batch_size=128)
    return TrainConfig("fre", "fre-compact", "adam", lr=1e-3, epochs=20, batch_size=64)


def smoke(task: Task) -> TrainConfig:
    """Seconds, for tests: the tiny trunk, two epochs."""
    if task == "sgpa":
        return TrainConfig("sgpa", "sgpa-tiny", "adam", lr=3e-3, epochs=2, batch_size=32, precision="fp32",
                           pretrained=None, shuffle_buffer=512)  # fmt: skip
    return TrainConfig("fre", "fre-tiny", "adam", lr=3e-3, epochs=2, batch_size=16, precision="fp32",
                       pretrained=None, shuffle_buffer=512)  # fmt: skip


PRESETS = {"paper": paper, "cpu": cpu, "smoke": smoke}


def preset(name: str, task: Task, **overrides: Any) -> TrainConfig:
    """A preset for a task, with options overriding its fields (None means: keep the preset's)."""
    try:
        base = PRESETS[name](task)
    except KeyError:
        raise TrainError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}") from None
    changes = {k: v for k, v in overrides.items() if v is not None}
    unknown = set(changes) - {f.name for f in fields(TrainConfig)}
    if unknown:
        raise TrainError(f"unknown train options: {', '.join(sorted(unknown))}")
    return replace(base, **changes)
