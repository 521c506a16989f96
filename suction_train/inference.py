"""A trained network made ready for batched inference on its runtime (detector, FRE labelling)."""

from __future__ import annotations

import copy
import warnings

import numpy as np
import torch
from torch.nn.utils.fusion import fuse_conv_bn_eval

from suction_train.models import TwoStreamNet
from suction_train.train import Runtime


class InferenceNet:
    """One batched, no-grad call from normalised network inputs to probabilities.

    With bf16 the weights themselves are converted once, instead of running under autocast:
    autocast casts every weight again on every call, which for the two VGG-16 streams' 30 M weights
    was about 15 % of a CPU detection (``docs/benchmarks.md``).

    Before that, each convolution absorbs the batch norm after it (``fold_for_inference``), which
    is exact arithmetic and 0.74x the compact trunk's time on this CPU.

    ``compile``: ``torch.compile`` with frozen weights (oneDNN prepacks them and fuses each
    convolution with its ReLU), about 15-20 % faster for VGG-16 on this CPU, for a one-off cost
    of 10-20 s per network and batch shape. Worth it for a detector that runs many picks
    (``suction evaluate --compile``), not for one frame. Where compiling fails (no C++ compiler),
    the network runs as it is, with a warning.

    ``max_batch``: a call's patches go through the network this many at a time (None: the
    runtime's default, ``default_max_batch``). On the CPU a small batch keeps each layer's
    activations in cache: the compact SGPA-Net in bf16 labels 2.5x the patches per second at 128
    as at 2,048 (``benchmarks/inference.py``).
    """

    def __init__(
        self, model: TwoStreamNet, rt: Runtime, *, compile: bool = False, max_batch: int | None = None
    ) -> None:
        if max_batch is not None and max_batch < 1:
            raise ValueError(f"max_batch must be at least 1, got {max_batch}")
        self.max_batch = default_max_batch(rt) if max_batch is None else max_batch
        self.rt = rt
        self.dtype = torch.bfloat16 if rt.bf16 else torch.float32
        self.fmt = torch.channels_last if rt.channels_last else torch.contiguous_format
        # A copy: the caller's model keeps its fp32 weights (it may be trained further).
        prepared = fold_for_inference(model)
        self.model = prepared.to(rt.device, dtype=self.dtype).to(memory_format=self.fmt)
        self._run = self.model.probability
        if compile:
            self._run = torch.compile(self.model.probability, dynamic=False, options={"freezing": True})
        self._compiled = compile

    def __call__(self, x_rgb: np.ndarray, x_depth: np.ndarray) -> np.ndarray:
        n = len(x_rgb)
        if n <= self.max_batch:
            return self._batch(x_rgb, x_depth)
        return np.concatenate(
            [
                self._batch(x_rgb[s : s + self.max_batch], x_depth[s : s + self.max_batch])
                for s in range(0, n, self.max_batch)
            ]
        )

    def _batch(self, x_rgb: np.ndarray, x_depth: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            r, d = self._tensor(x_rgb), self._tensor(x_depth)
            n = len(r)
            if self._compiled:
                # A compiled network is specialised to each batch size it sees, and the detector's
                # batches (the points the rules allow) vary with every region: pad to a few sizes
                # so that it compiles a handful of times, not once per detection.
                size = compiled_batch(n, self.max_batch)
                r = torch.cat([r, r.new_zeros((size - n, *r.shape[1:]))]) if size > n else r
                d = torch.cat([d, d.new_zeros((size - n, *d.shape[1:]))]) if size > n else d
            try:
                out = self._run(r, d).float()[:n]
            except Exception as exc:  # inductor raises many types when it cannot build a kernel
                if not self._compiled:
                    raise
                warnings.warn(
                    f"torch.compile failed, running uncompiled: {exc}", RuntimeWarning, stacklevel=2
                )
                self._run, self._compiled = self.model.probability, False
                out = self._run(r, d).float()[:n]
        if self.rt.device.type == "cuda":
            torch.cuda.synchronize()
        return out.cpu().numpy()

    def map(self, x_rgb: np.ndarray, x_depth: np.ndarray) -> np.ndarray:
        """A fully convolutional network's P(good) over windows (``DenseSGPANet.score_map``):
        (N, h, w). Eager, whatever ``compile`` says: every window has its own size."""
        with torch.inference_mode():
            out = self.model.probability_map(self._tensor(x_rgb), self._tensor(x_depth)).float()  # type: ignore[operator]
        if self.rt.device.type == "cuda":
            torch.cuda.synchronize()
        return out.cpu().numpy()

    def _tensor(self, x: np.ndarray) -> torch.Tensor:
        """A network input on the runtime's device, dtype and memory layout."""
        return torch.from_numpy(np.ascontiguousarray(x)).to(self.rt.device, dtype=self.dtype, memory_format=self.fmt)


def compiled_batch(n: int, max_batch: int) -> int:
    """The batch a compiled network runs ``n`` patches in: the next power of two from 16 up,
    and never above ``max_batch`` (a chunk is at most that): on the CPU 16 to 128, four sizes."""
    return max(n, min(max(16, 1 << (n - 1).bit_length()), max_batch))


def default_max_batch(rt: Runtime) -> int:
    """Patches per network call: 128 on the CPU, where larger batches spill each layer's
    activations out of cache (measured best for the compact trunk in bf16; fp32 is flat from 64
    to 256), and no limit on CUDA, where one large batch fills the GPU."""
    return 128 if rt.device.type == "cpu" else 1 << 30


def fold_for_inference(model: TwoStreamNet) -> TwoStreamNet:
    """An eval-mode copy computing the same function in fewer passes over memory: every
    ``Conv2d`` followed by a ``BatchNorm2d`` becomes one convolution with the statistics folded
    into its weights. At batch 2,048 of 32 px patches in bf16 the compact SGPA-Net takes 0.74x
    the time (``benchmarks/inference.py``). ReLUs stay right after their convolutions, where
    compiled inference fuses them (moving them after the pools measured 4 % faster eager but
    made compiled VGG-16 slower than eager)."""
    out = copy.deepcopy(model).eval()
    for seq in [m for m in out.modules() if isinstance(m, torch.nn.Sequential)]:
        layers, i, new = list(seq), 0, list[torch.nn.Module]()
        while i < len(layers):
            a, b = layers[i], layers[i + 1] if i + 1 < len(layers) else None
            if isinstance(a, torch.nn.Conv2d) and isinstance(b, torch.nn.BatchNorm2d):
                new.append(fuse_conv_bn_eval(a, b))
                i += 2
            else:
                new.append(a)
                i += 1
        for name in list(seq._modules):
            del seq._modules[name]
        for j, layer in enumerate(new):
            seq.add_module(str(j), layer)
    return out
