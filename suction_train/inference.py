"""A trained network made ready for batched inference on its runtime (detector, FRE labelling)."""

from __future__ import annotations

import copy
import warnings

import numpy as np
import torch

from suction_train.models import TwoStreamNet
from suction_train.train import Runtime


class InferenceNet:
    """One batched, no-grad call from normalised network inputs to probabilities.

    With bf16 the weights themselves are converted once, instead of running under autocast:
    autocast casts every weight again on every call, which for the two VGG-16 streams' 30 M weights
    was about 15 % of a CPU detection (``docs/benchmarks.md``).

    ``compile``: ``torch.compile`` with frozen weights (oneDNN prepacks them and fuses each
    convolution with its ReLU), about 15-20 % faster for VGG-16 on this CPU, for a one-off cost
    of 10-20 s per network and batch shape. Worth it for a detector that runs many picks
    (``suction evaluate --compile``), not for one frame. Where compiling fails (no C++ compiler),
    the network runs as it is, with a warning.
    """

    def __init__(self, model: TwoStreamNet, rt: Runtime, *, compile: bool = False) -> None:
        self.rt = rt
        self.dtype = torch.bfloat16 if rt.bf16 else torch.float32
        self.fmt = torch.channels_last if rt.channels_last else torch.contiguous_format
        # A copy: the caller's model keeps its fp32 weights (it may be trained further).
        self.model = copy.deepcopy(model).eval().to(rt.device, dtype=self.dtype, memory_format=self.fmt)
        self._run = self.model.probability
        if compile:
            self._run = torch.compile(self.model.probability, dynamic=False, options={"freezing": True})
        self._compiled = compile

    def __call__(self, x_rgb: np.ndarray, x_depth: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            r = torch.from_numpy(x_rgb).to(self.rt.device, dtype=self.dtype, memory_format=self.fmt)
            d = torch.from_numpy(x_depth).to(self.rt.device, dtype=self.dtype, memory_format=self.fmt)
            try:
                out = self._run(r, d).float()
            except Exception as exc:  # inductor raises many types when it cannot build a kernel
                if not self._compiled:
                    raise
                warnings.warn(
                    f"torch.compile failed, running uncompiled: {exc}", RuntimeWarning, stacklevel=2
                )
                self._run, self._compiled = self.model.probability, False
                out = self._run(r, d).float()
        if self.rt.device.type == "cuda":
            torch.cuda.synchronize()
        return out.cpu().numpy()
