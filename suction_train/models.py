"""SGPA-Net and FRE-Net: one two-stream builder, one registry.

Both networks follow the paper (section III.B): an RGB stream and a (depth, depth, depth) stream,
each through a VGG-style convolutional trunk; one convolutional layer integrates the two; fully
connected layers lead to a 2-class output (SGPA-Net) or one regression output in [0, 1]
(FRE-Net). Trunks are data, as in torchvision (``cfgs``): a list of channel widths and ``"M"``
for max-pooling, built by torchvision's own ``make_layers`` so that ImageNet weights map onto
VGG-16's layers as they are.

What the paper leaves open, and what we chose (also in ``docs/training.md``):
- the streams do not share weights (the paper draws two streams);
- the integrating layer is a 3 x 3 convolution to 256 channels with ReLU, then global average
  pooling (so one head serves 32 x 32 patches and 100 x 100 regions alike);
- the fully connected layers are 256 -> 128 -> output with ReLU and dropout 0.5.
"""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import torch
from torch import nn
from torchvision.models.vgg import cfgs as VGG_CFGS
from torchvision.models.vgg import make_layers

from suction_train.errors import CheckpointError, TrainError

Task = Literal["sgpa", "fre"]

#: Trunks as data. ``vgg16`` is torchvision's configuration "D" (the paper's); ``compact`` is a
#: smaller VGG-style trunk for CPU work; ``tiny`` keeps model tests fast.
TRUNKS: dict[str, tuple[list[int | str], bool]] = {
    "vgg16": (VGG_CFGS["D"], False),
    "vgg16_bn": (VGG_CFGS["D"], True),
    "compact": ([32, "M", 64, "M", 128, 128, "M"], True),
    "tiny": ([8, "M", 16, "M"], False),
}

#: File names of torchvision's ImageNet weights, looked for in torch's hub cache (never fetched).
IMAGENET_FILES = {"vgg16": "vgg16-397923af.pth", "vgg16_bn": "vgg16_bn-6c64b313.pth"}


#: Side of the network input. SGPA-Nets see the 32 px patch; FRE-Net sees the 100 px region, which
#: CPU-sized trunks see resized to 50 px (four times fewer pixels; see docs/training.md).
def input_size(task: str, trunk: str) -> int:
    if task == "sgpa":
        return 32
    return 100 if trunk.startswith("vgg16") else 50


MODEL_VERSION = 1


@dataclass(frozen=True)
class ModelSpec:
    name: str
    task: Task
    trunk: str
    fuse_channels: int = 256
    hidden: tuple[int, ...] = (256, 128)
    dropout: float = 0.5
    version: int = MODEL_VERSION
    #: Side of the network's input; None: ``input_size(task, trunk)``. An SGPA-Net's is the patch
    #: size of the dataset it trains on, recorded in its run, so the detector cuts the same patches.
    size: int | None = None
    #: How depth reaches the network (``suction_data.dataset.normalize.DEPTH_INPUTS``): "relative"
    #: to the patch's middle (the paper's DDD), or "gradient" (the surface's slope per pixel and
    #: where depth is missing), which does not depend on where a patch was cut.
    depth_input: str = "relative"
    #: A fully convolutional SGPA-Net (``DenseSGPANet``) scores every point of a window in one pass,
    #: one point per ``stride`` pixels; None: a patch network, one point per patch.
    stride: int | None = None
    #: A fully convolutional SGPA-Net's window: the side of the patch one output sees (its
    #: field and one row and column for the slopes); None: ``DENSE_PATCH``.
    window: int | None = None
    #: A fully convolutional SGPA-Net's context branch (``ContextSGPANet``): its channels; None:
    #: none, each output sees its window alone.
    context: int | None = None

    @property
    def input_size(self) -> int:
        return self.size if self.size is not None else input_size(self.task, self.trunk)


def _width(cfg: Sequence[int | str | tuple[str, int]]) -> int:
    return [c for c in cfg if c != "M"][-1]  # type: ignore[return-value]


class TwoStreamNet(nn.Module):
    """RGB and depth streams, a fusing convolution, and a fully connected head."""

    def __init__(self, spec: ModelSpec) -> None:
        super().__init__()
        cfg, bn = TRUNKS[spec.trunk]
        self.spec = spec
        self.rgb = make_layers(cfg, batch_norm=bn)
        self.depth = make_layers(cfg, batch_norm=bn)
        width = _width(cfg)
        self.fuse = nn.Sequential(
            nn.Conv2d(2 * width, spec.fuse_channels, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
            nn.AdaptiveAvgPool2d(1),
            nn.Flatten(),
        )
        layers: list[nn.Module] = []
        prev = spec.fuse_channels
        for h in spec.hidden:
            layers += [nn.Linear(prev, h), nn.ReLU(inplace=True), nn.Dropout(spec.dropout)]
            prev = h
        layers.append(nn.Linear(prev, 2 if spec.task == "sgpa" else 1))
        self.head = nn.Sequential(*layers)
        self._init()

    def _init(self) -> None:
        # torchvision's VGG initialisation: it is what makes random initialisation train.
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
            elif isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, 0, 0.01)
                nn.init.zeros_(m.bias)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """``rgb`` (N, 3, S, S) standardised; ``depth`` (N, 1, S, S) relative depth.

        Returns logits: (N, 2) for SGPA-Net, and (N,) for FRE-Net, whose region label (in
        [0, 1], ``suction_data.dataset.fre.FRE_LABELS``) is their sigmoid (``probability``).
        FRE-Net trains on the logit, so that a confident output keeps its gradient: through a
        sigmoid that rounds to 1, a squared error has none.
        """
        # The paper's (depth, depth, depth); contiguous, or convolutions take a slow path.
        d = depth.expand(-1, 3, -1, -1).contiguous(memory_format=_layout(depth))
        x = torch.cat([self.rgb(rgb), self.depth(d)], dim=1)
        out = self.head(self.fuse(x))
        return out.squeeze(1) if self.spec.task == "fre" else out

    def probability(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """P(good) for SGPA-Net; the region label itself for FRE-Net."""
        out = self(rgb, depth)
        # Softmax in fp32: bf16 logits would quantise probabilities near 1 to steps of 0.004,
        # and the detector ranks points by them.
        return out.float().softmax(dim=1)[:, 1] if self.spec.task == "sgpa" else torch.sigmoid(out.float())


#: The fully convolutional SGPA-Net: the compact trunk's widths without its last pooling, every
#: convolution unpadded, so that its output at a point depends on that point's window alone. With
#: the default window it sees 30 px around a point (the patch's rows and columns c - 15 to c + 14
#: about its centre index c) and steps ``DENSE_STRIDE`` px between outputs.
DENSE_TRUNK: list[int | str | tuple[str, int]] = [32, "M", 64, "M", 128, 128]
DENSE_STRIDE = 4
#: The default window, the smallest patch it trains on: the slope at its window's last row looks
#: one row on.
DENSE_PATCH = 32


#: How much a wider window adds per dilated convolution.
DENSE_CONTEXT_STEP = 16


def dense_window(spec: ModelSpec) -> int:
    """The side of the patch one output of a fully convolutional SGPA-Net sees."""
    return spec.window if spec.window is not None else DENSE_PATCH


def _unpadded_layers(cfg: list[int | str | tuple[str, int]], in_channels: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for c in cfg:
        if c == "M":
            layers.append(nn.MaxPool2d(2, 2))
        elif isinstance(c, tuple):  # ("D", channels): dilated by 2
            layers += [nn.Conv2d(in_channels, c[1], 3, dilation=2), nn.BatchNorm2d(c[1]), nn.ReLU(inplace=True)]
            in_channels = c[1]
        else:
            layers += [nn.Conv2d(in_channels, int(c), 3), nn.BatchNorm2d(int(c)), nn.ReLU(inplace=True)]
            in_channels = int(c)
    return nn.Sequential(*layers)


class DenseSGPANet(TwoStreamNet):
    """SGPA-Net as one fully convolutional function of a window: on a 32 px patch it gives that
    patch's logits, and on a larger window (``score_map``) the logits of every point
    ``DENSE_STRIDE`` px apart, each equal to what its own patch would give. Nothing in it is
    padded and its depth input (slopes, missing pixels) does not depend on where a patch was cut,
    which is what makes the two equal. A region's 25 x 25 points cost one pass over a 128 px window
    instead of 625 patches."""

    def __init__(self, spec: ModelSpec) -> None:
        nn.Module.__init__(self)
        self.spec = spec
        self.window = dense_window(spec)
        width = _width(DENSE_TRUNK)
        # A wider window adds 3 x 3 convolutions dilated by 2 at the trunk's stride of 4 (16 px of
        # field each): still unpadded, still one output per 4 px.
        context = [("D", width)] * ((self.window - DENSE_PATCH) // DENSE_CONTEXT_STEP)
        self.rgb = _unpadded_layers([*DENSE_TRUNK, *context], 3)
        self.depth = _unpadded_layers([*DENSE_TRUNK, *context], 3)
        # The fusing convolution covers the trunks' last 2 x 2 cells, and the head is the
        # patch network's fully connected layers as 1 x 1 convolutions.
        self.fuse = nn.Sequential(nn.Conv2d(2 * width, spec.fuse_channels, kernel_size=2), nn.ReLU(inplace=True))
        layers: list[nn.Module] = []
        prev = spec.fuse_channels
        for h in spec.hidden:
            layers += [nn.Conv2d(prev, h, 1), nn.ReLU(inplace=True), nn.Dropout(spec.dropout)]
            prev = h
        layers.append(nn.Conv2d(prev, 2, 1))
        self.head = nn.Sequential(*layers)
        self._init()
        for m in self.head.modules():  # as the patch network's fully connected layers start
            if isinstance(m, nn.Conv2d) and m.bias is not None:
                nn.init.normal_(m.weight, 0, 0.01)
                nn.init.zeros_(m.bias)

    def score_map(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """Logits (N, 2, h, w) of a window's points. Point (i, j) is the patch centred at row
        ``W / 2 + 4 i`` and column ``W / 2 + 4 j`` of the window, W the network's window
        (``dense_window``, 32 for ``sgpa-dense``); a window of side ``4 (n - 1) + W`` has n points a
        side."""
        return self.head(self.local(rgb, depth))

    def local(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """The fused features (N, C, h, w) of a window's points, before the head."""
        return self.fuse(torch.cat([self.rgb(rgb[..., 1:, 1:]), self.depth(depth[..., 1:, 1:])], dim=1))

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """Logits (N, 2) of patches (N, C, S, S), S >= 32: the window about each centre."""
        c, half = rgb.shape[-1] // 2, self.window // 2
        window = slice(c - half, c + half)
        out = self.score_map(rgb[..., window, window], depth[..., window, window])
        return out[..., 0, 0]

    def probability_map(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """P(good) (N, h, w) of a window's points (``score_map``)."""
        return self.score_map(rgb, depth).float().softmax(dim=1)[:, 1]


#: The context branch's halvings of its input (the frame's depth input averaged over 4 x 4 px, one
#: cell per output of the dense network): to 64 px, where a 3 x 3 convolution spans 192 px (30 cm at
#: 1 m), a large box's face and its ends.
CONTEXT_LEVELS = 4
#: The context branch's channels in the registry's ``sgpa-dense-context``.
CONTEXT_CHANNELS = 64


class ContextSGPANet(DenseSGPANet):
    """``DenseSGPANet`` with a context branch: the frame's surface slopes averaged over the dense
    network's 4 px cells, through strided convolutions to 64 px cells and brought back, so that each
    point's score also sees the shape of the object it lies on (how far a face runs on, where its
    weight pulls), which no window of a few centimetres shows. The context reads depth alone, so that
    colour cannot tell it which training object a point lies on; what it learns of an object's
    weight from its shape carries to other objects only where the training masses vary
    (docs/experiments/context-sgpa.md). The head reads the local features and the context together; the
    context's share of it starts at zero (``from_dense``), so a context network starts as the dense
    network it grows from. Its outputs depend on the whole input, not on each point's window alone:
    it scores a box of a frame (``dense_scoring.FrameScores``), not patches."""

    def __init__(self, spec: ModelSpec) -> None:
        super().__init__(spec)
        assert spec.context is not None
        c, fused = spec.context, spec.fuse_channels
        down: list[nn.Module] = [nn.Conv2d(3, c, 3, padding=1), nn.BatchNorm2d(c), nn.ReLU(inplace=True)]
        for _ in range(CONTEXT_LEVELS):
            down += [nn.Conv2d(c, c, 3, stride=2, padding=1), nn.BatchNorm2d(c), nn.ReLU(inplace=True)]
        self.context = nn.Sequential(*down)
        # Mixed at the coarsest level, where it is cheap, then brought back by interpolation: what
        # it says is the object's, and changes across an object, not from pixel to pixel.
        self.lift = nn.Sequential(nn.Conv2d(c, c, 3, padding=1), nn.ReLU(inplace=True))
        first = self.head[0]
        assert isinstance(first, nn.Conv2d)
        widened = nn.Conv2d(fused + c, first.out_channels, 1)
        nn.init.normal_(widened.weight, 0, 0.01)
        self.head[0] = widened
        for m in [widened, *self.context.modules(), *self.lift.modules()]:
            if isinstance(m, nn.Conv2d) and m is not widened:
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            if isinstance(m, nn.Conv2d) and m.bias is not None:
                nn.init.zeros_(m.bias)
        #: The 4 px cell of the context's input under the dense network's first output.
        self.offset = (self.window // 2 - 3) // DENSE_STRIDE

    @staticmethod
    def context_cells(depth: torch.Tensor) -> torch.Tensor:
        """The context branch's input (N, 3, H', W'): the depth input (N, 3, H, W) averaged over the
        dense network's 4 px cells."""
        return nn.functional.avg_pool2d(depth[..., 1:, 1:], DENSE_STRIDE)

    def context_map(self, cells: torch.Tensor, size: Sequence[int]) -> torch.Tensor:
        """The context features (N, c, h, w) at the ``size`` = (h, w) outputs of the dense network
        over the window whose ``context_cells`` are ``cells``."""
        coarse = self.lift(self.context(cells))
        ctx = nn.functional.interpolate(coarse, size=cells.shape[-2:], mode="bilinear", align_corners=False)
        return ctx[..., self.offset : self.offset + size[0], self.offset : self.offset + size[1]]

    def head_of(self, local: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """Logits (N, 2, h, w) from the fused local features and the depth input of a frame."""
        return self.head(torch.cat([local, self.context_map(self.context_cells(depth), local.shape[-2:])], dim=1))

    def score_map(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        return self.head_of(self.local(rgb, depth), depth)

    @staticmethod
    def from_dense(state: dict[str, torch.Tensor], model: ContextSGPANet) -> dict[str, torch.Tensor]:
        """A dense SGPA-Net's weights as this network's: its trunks, fusion and head as they are,
        the head's context inputs at zero, the context branch as ``model`` has it."""
        out = dict(model.state_dict())
        for k, v in state.items():
            if k not in out:
                raise CheckpointError(f"a dense SGPA-Net's weight {k!r} has no place in {model.spec.name}")
            if k == "head.0.weight":
                w = torch.zeros_like(out[k])
                w[:, : v.shape[1]] = v
                v = w
            if out[k].shape != v.shape:
                raise CheckpointError(f"weight {k!r} is {tuple(v.shape)}, {model.spec.name} needs {tuple(out[k].shape)}")
            out[k] = v
        return out


_REGISTRY: dict[str, Callable[[], ModelSpec]] = {}


def register_model(name: str, factory: Callable[[], ModelSpec]) -> None:
    if name in _REGISTRY:
        raise TrainError(f"model {name!r} is already registered")
    _REGISTRY[name] = factory


for _task in ("sgpa", "fre"):
    for _trunk in TRUNKS:
        register_model(
            f"{_task}-{_trunk}",
            lambda task=_task, trunk=_trunk: ModelSpec(f"{task}-{trunk}", task, trunk),  # type: ignore[misc]
        )
register_model(
    "sgpa-dense", lambda: ModelSpec("sgpa-dense", "sgpa", "dense", depth_input="gradient", stride=DENSE_STRIDE)
)
# Its 64 px window (about 10 cm at 1 m) sees the ends of a box's face from its middle: where the
# weight's moment will break the seal, which a 32 px window cannot tell from the face's middle.
register_model(
    "sgpa-dense-wide",
    lambda: ModelSpec("sgpa-dense-wide", "sgpa", "dense", size=64, depth_input="gradient", stride=DENSE_STRIDE,
                      window=64),
)


register_model(
    "sgpa-dense-context",
    lambda: ModelSpec("sgpa-dense-context", "sgpa", "dense", depth_input="gradient", stride=DENSE_STRIDE,
                      context=CONTEXT_CHANNELS),
)


def list_models() -> list[str]:
    return sorted(_REGISTRY)


def model_spec(name: str) -> ModelSpec:
    try:
        return _REGISTRY[name]()
    except KeyError:
        raise TrainError(f"unknown model {name!r}; known: {', '.join(list_models())}") from None


def create_model(name: str, *, input_size: int | None = None) -> TwoStreamNet:
    """Build a registered model with random weights (``load_pretrained`` loads ImageNet's);
    ``input_size``: the side of its input where it is not the registry's (``ModelSpec.size``)."""
    spec = model_spec(name)
    if input_size is not None:
        if not (isinstance(input_size, int) and 8 <= input_size <= 1024):
            raise TrainError(f"model {name}: input size {input_size!r} is not a side in pixels (8-1024)")
        spec = replace(spec, size=input_size)
    if spec.stride is not None:
        if spec.input_size < dense_window(spec):
            raise TrainError(
                f"model {name} sees {dense_window(spec) - 2} px around a point and needs patches of at least "
                f"{dense_window(spec)} px; this dataset's are {spec.input_size} (build it with --set "
                f"patch_size={dense_window(spec)})"
            )
        return ContextSGPANet(spec) if spec.context is not None else DenseSGPANet(spec)
    return TwoStreamNet(spec)


class NoPretrainedWeightsWarning(UserWarning):
    """A trunk that has ImageNet weights starts from random ones: none were found."""


def load_pretrained(model: TwoStreamNet, pretrained: str | Path | None) -> str | None:
    """Load ImageNet weights into both streams' trunks from a local file (torchvision ``.pth`` or
    ``.safetensors``), or with ``"auto"`` from torch's hub cache if torchvision's file is already
    there; nothing is ever downloaded. Returns the weights' sha256, or None when the model starts
    from random weights, which, for a trunk ImageNet weights exist for, it says in one warning."""
    if pretrained is None:
        return None
    path = find_imagenet_weights(model.spec.trunk) if pretrained == "auto" else Path(pretrained)
    if path is None:
        if model.spec.trunk in IMAGENET_FILES:
            warnings.warn(
                f"{model.spec.name} starts from random weights: no ImageNet weights "
                f"({IMAGENET_FILES[model.spec.trunk]}) in {Path(torch.hub.get_dir()) / 'checkpoints'}; "
                "give --pretrained PATH to use a local copy",
                NoPretrainedWeightsWarning,
                stacklevel=2,
            )
        return None
    load_imagenet_trunks(model, path)
    return _sha256(path)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def find_imagenet_weights(trunk: str) -> Path | None:
    """torchvision's ImageNet weights for a trunk, if a user already has them in the hub cache."""
    name = IMAGENET_FILES.get(trunk)
    if name is None:
        return None
    path = Path(torch.hub.get_dir()) / "checkpoints" / name
    return path if path.is_file() else None


def load_imagenet_trunks(model: TwoStreamNet, path: Path) -> None:
    """Copy the ``features.*`` weights of a torchvision VGG state dict into both streams."""
    if model.spec.trunk not in IMAGENET_FILES:
        raise CheckpointError(f"trunk {model.spec.trunk!r} has no ImageNet weights")
    if not path.is_file():
        raise CheckpointError(f"ImageNet weights {path} not found")
    try:
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            state = load_file(str(path))
        else:
            state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch and safetensors raise several kinds for a bad file
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise CheckpointError(f"cannot read ImageNet weights {path} (a torchvision .pth or .safetensors): {first}") from None
    features = {k.removeprefix("features."): v for k, v in state.items() if k.startswith("features.")}
    for stream in (model.rgb, model.depth):
        try:
            stream.load_state_dict(features)
        except RuntimeError as exc:
            detail = str(exc).strip().splitlines()[1:2] or [str(exc)]
            raise CheckpointError(
                f"{path} does not fit trunk {model.spec.trunk}: {detail[0].strip()}"
            ) from None


def _layout(x: torch.Tensor) -> torch.memory_format:
    return (
        torch.channels_last
        if x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()
        else torch.contiguous_format
    )
