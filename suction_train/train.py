"""Training SGPA-Net and FRE-Net on a dataset folder, resumably, on one process or under torchrun."""

from __future__ import annotations

import json
import os
import time
import warnings
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader

from suction_data._version import __version__
from suction_data.dataset import read_manifest
from suction_data.dataset.manifest import manifest_digest, manifest_digests, write_atomic
from suction_data.episode.records import utc_now
from suction_train import checkpoint as ck
from suction_train.config import TrainConfig
from suction_train.data import ShardStream, row_groups
from suction_train.errors import TrainError
from suction_train.metrics import classification, region_ranking, regression
from suction_train.models import TwoStreamNet, create_model, load_pretrained

#: progress(epoch, step, steps, stats): stats holds "loss" and, once an epoch ends, validation.
Progress = Callable[[int, int, int, dict[str, Any]], None]


@dataclass
class RunResult:
    run: Path
    epochs_done: int
    #: The metrics of the epoch kept as the run's model (``TrainConfig.keep``: best or last).
    best: dict[str, Any] | None
    resumed_from: int
    complete: bool
    #: The model after the last epoch run (the kept one is in the run folder).
    model: TwoStreamNet | None = None


@dataclass(frozen=True)
class Runtime:
    device: torch.device
    bf16: bool
    channels_last: bool
    rank: int
    world: int


def _cpu_has_bf16() -> bool:
    # Private torch probes; a torch without one reads as "no" (fp32, the safe choice).
    probes = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    return any(bool(getattr(torch.cpu, name, lambda: False)()) for name in probes)


def runtime(precision: str, device: str | None = None) -> Runtime:
    """Device (CUDA when there is one, unless ``device`` says otherwise), precision and ranks.
    bf16 + channels-last are chosen where measured faster: CUDA, or a CPU with bf16 matrix
    instructions (AMX tiles, or AVX-512 BF16 as on Zen 4); see docs/benchmarks.md."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    if device != "cpu" and torch.cuda.is_available():
        chosen = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        fast = torch.cuda.is_bf16_supported()
    else:
        chosen = torch.device("cpu")
        fast = _cpu_has_bf16()
    bf16 = precision == "bf16" or (precision == "auto" and fast)
    return Runtime(chosen, bf16, bf16 and chosen.type == "cpu", rank, world)


def _init_distributed(rt: Runtime) -> None:
    if rt.world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if rt.device.type == "cuda" else "gloo")
        if rt.device.type == "cuda":
            torch.cuda.set_device(rt.device)


def _config_doc(config: TrainConfig, preset: str, dataset: Path, model: TwoStreamNet, rt: Runtime) -> dict[str, Any]:
    manifest = read_manifest(dataset)
    return {
        "format": ck.RUN_FORMAT,
        "version": ck.RUN_VERSION,
        "toolkit_version": __version__,
        "task": config.task,
        "model": {"name": config.model, "version": model.spec.version, "input_size": model.spec.input_size,
                  "trunk": model.spec.trunk},
        "preset": preset,
        "train": config.to_json(),
        "seed": config.seed,
        "dataset": {
            "path": str(dataset),
            "manifest_digest": manifest_digest(dataset),
            "class_balance": manifest["class_balance"],
            "counts": manifest["counts"],
        },
        "runtime": {"device": rt.device.type, "bf16": rt.bf16, "channels_last": rt.channels_last, "world_size": rt.world},
        "created": utc_now(),
    }  # fmt: skip


def _same_run(old: dict[str, Any], new: dict[str, Any], digests: list[str]) -> str | None:
    """What differs between a run folder's recorded ``config.json`` and this call's (None: the
    same run). ``digests``: the dataset's identities under every toolkit that could have read it
    (``manifest_digests``), so that a run trained before the dataset format gained a minor resumes."""
    old = dict(old)
    if isinstance(old.get("train"), dict) and "keep" not in old["train"]:
        # Written before ``keep`` existed: that run kept its best epoch, and resumes so.
        old["train"] = {**old["train"], "keep": "best"}
    # The starting weights are compared by their model id (below), not by the path they were
    # named with: a run resumed from another working folder, or by an absolute path, is the same.
    old["train"] = {k: v for k, v in (old.get("train") or {}).items() if k != "init_from"}
    new = {**new, "train": {k: v for k, v in new["train"].items() if k != "init_from"}}
    for key, what in (("task", "task"), ("model", "model"), ("train", "training config")):
        if old.get(key) != new.get(key):
            return what
    if old["dataset"]["manifest_digest"] not in digests:
        return "dataset (its manifest changed)"
    if (old.get("init") or {}).get("model_id") != (new.get("init") or {}).get("model_id"):
        return "initial weights (init_from's model changed)"
    return None


def _init(model: TwoStreamNet, source: str, run: Path) -> dict[str, Any]:
    """``config.json``'s ``init``: the starting weights loaded into ``model``, or, for a run that
    resumes from its own checkpoint (which replaces them), the recorded ones once the source
    folder has been moved or deleted."""
    if not ck.weights_path(source).is_file() and (run / ck.LAST_JSON).exists():
        recorded = ck.read_config(run).get("init")
        if recorded is not None:
            return {**recorded, "from": source}
    return {"from": source, "model_id": ck.init_weights(model, source)}


def _optimizer(config: TrainConfig, model: nn.Module) -> torch.optim.Optimizer:
    if config.optimizer == "sgd":
        return torch.optim.SGD(model.parameters(), lr=config.lr, momentum=config.momentum, weight_decay=config.weight_decay)
    return torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)


class SigmoidMSE(nn.Module):
    """The paper's FRE-Net loss: the squared error of the sigmoid output against the label."""

    def forward(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return nn.functional.mse_loss(torch.sigmoid(logits), target)


#: ``FrameRankLoss``'s temperature on the labels: two regions 0.1 apart in label are e times
#: apart in the target's share of the frame.
RANK_TEMPERATURE = 0.1


class FrameRankLoss(nn.Module):
    """A listwise loss over each frame's regions (ListNet's top-one form): the cross-entropy of the
    softmax of a frame's logits against the softmax of its labels over ``RANK_TEMPERATURE``.

    Why: the detector reads FRE-Net only through the order of a frame's regions (it searches the
    first), where a per-region loss spends itself on matching every region's level, a frame's
    weak regions as much as its best. ``logits`` and ``target`` hold ``per_frame`` regions of
    each frame in turn (``ShardStream(frames=True)``); a shift of a frame's logits changes
    nothing, so the outputs rank regions within a frame, not across frames."""

    def __init__(self, per_frame: int) -> None:
        super().__init__()
        if per_frame < 2:
            raise TrainError("fre_loss = 'rank' needs FRE frames of at least 2 regions")
        self.per_frame = per_frame

    def forward(self, logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        if logits.numel() % self.per_frame:
            raise TrainError(f"a batch of {logits.numel()} regions is not whole frames of {self.per_frame}")
        scores = logits.reshape(-1, self.per_frame)
        wanted = torch.softmax(target.reshape(-1, self.per_frame) / RANK_TEMPERATURE, dim=1)
        return -(wanted * torch.log_softmax(scores, dim=1)).sum(dim=1).mean()


def _regions_per_frame(dataset: Path) -> int:
    cfg = read_manifest(dataset)["build_config"]
    return int(cfg["region_rows"]) * int(cfg["region_cols"])


def _loss(config: TrainConfig, dataset: Path, device: torch.device) -> nn.Module:
    if config.task == "fre" and config.fre_loss == "mse":
        return SigmoidMSE()
    if config.task == "fre" and config.fre_loss == "rank":
        return FrameRankLoss(_regions_per_frame(dataset))
    if config.task == "fre":
        # Cross-entropy against the soft label, on the logit: its gradient (sigmoid - label) never
        # vanishes, where a squared error through the sigmoid does once the output saturates; an
        # FRE-Net trained so on labels near 1 could stop at 1.0 for every region (docs/training.md).
        return nn.BCEWithLogitsLoss()
    if not config.balance_classes:
        return nn.CrossEntropyLoss()
    train = read_manifest(dataset)["counts"]["per_split"]["train"]
    # The classes as training shows them: picks, probed points and spread points, each by its
    # source's weight.
    wp, wq, ws = config.weights
    spread, spread_pos = train.get("spread_points", 0), train.get("spread_positive", 0)
    pos = max(train["positive"] * wp + train["probe_passing"] * wq + spread_pos * ws, 1)
    neg = max((train["attempts"] - train["positive"]) * wp + (train["probe_points"] - train["probe_passing"]) * wq
              + (spread - spread_pos) * ws, 1)  # fmt: skip
    weights = torch.tensor([0.5 * (pos + neg) / neg, 0.5 * (pos + neg) / pos], device=device)
    return nn.CrossEntropyLoss(weight=weights)


def evaluate(model: TwoStreamNet, stream: ShardStream, rt: Runtime, loss_fn: nn.Module) -> dict[str, Any]:
    """Validation over the whole split (every rank computes the same numbers)."""
    model.eval()
    outs, targets, losses, n = [], [], 0.0, 0
    with torch.no_grad(), _autocast(rt):
        for rgb, depth, target in stream:
            rgb, depth, target = _to(rt, rgb, depth, target)
            out = model(rgb, depth).float()
            losses += float(loss_fn(out, target)) * len(target)
            n += len(target)
            outs.append(out.softmax(1)[:, 1] if model.spec.task == "sgpa" else torch.sigmoid(out))
            targets.append(target)
    pred = torch.cat(outs).cpu().numpy()
    truth = torch.cat(targets).cpu().numpy()
    metrics: dict[str, Any] = {"val_loss": losses / max(n, 1), "val_samples": n}
    if model.spec.task == "sgpa":
        metrics.update({f"val_{k}": v for k, v in classification(pred, truth).items()})
    else:
        metrics.update({f"val_{k}": v for k, v in regression(pred, truth).items()})
        ranked = region_ranking(pred, truth, stream.regions_per_frame) or {}
        metrics.update({f"val_{k}": v for k, v in ranked.items()})
    return metrics


def _autocast(rt: Runtime):
    return torch.autocast(rt.device.type, dtype=torch.bfloat16) if rt.bf16 else nullcontext()


def _to(rt: Runtime, rgb: torch.Tensor, depth: torch.Tensor, target: torch.Tensor):
    fmt = torch.channels_last if rt.channels_last else torch.contiguous_format
    return (rgb.to(rt.device, memory_format=fmt), depth.to(rt.device, memory_format=fmt), target.to(rt.device))


class NoValidationWarning(UserWarning):
    """A run trains without validation metrics: its dataset has no validation samples."""


def _better(config: TrainConfig, new: dict[str, Any], best: dict[str, Any] | None) -> bool:
    if config.keep == "best-region":
        # The detector searches FRE-Net's first region only: the epoch whose first regions hold
        # the best labels, then the lower MSE (the lower loss for a ranking loss, which leaves the
        # MSE meaningless).
        if new.get("val_first_label") is None:
            raise TrainError("keep = 'best-region' needs FRE validation frames with all their regions")
        if best is None:
            return True
        a, b = new["val_first_label"], best["val_first_label"]
        tie = "val_loss" if config.fre_loss == "rank" else "val_mse"
        return a > b or (a == b and new[tie] < best[tie])
    if best is None:
        return True
    if config.task == "fre":
        # A ranking loss leaves each frame's level free, so its outputs' MSE means nothing.
        key = "val_loss" if config.fre_loss == "rank" else "val_mse"
        return new[key] < best[key]
    # Average precision, not accuracy: with 20 % positives, "always fail" is 80 % accurate, and
    # the detector uses the ranking of points, which is what AP measures.
    a, b = new["val_average_precision"] or 0.0, best["val_average_precision"] or 0.0
    return a > b or (a == b and new["val_loss"] < best["val_loss"])


def train(
    dataset: str | os.PathLike[str],
    out: str | os.PathLike[str],
    config: TrainConfig,
    *,
    preset: str = "custom",
    progress: Progress | None = None,
    stop_after: int | None = None,
) -> RunResult:
    """Train one network; rerunning the same call on the same ``out`` resumes after the last
    finished epoch (``stop_after`` ends this call after that many epochs, as a kill would)."""
    dataset, run = Path(dataset), Path(out)
    rt = runtime(config.precision)
    _init_distributed(rt)
    torch.manual_seed(config.seed)
    size = read_manifest(dataset)["build_config"]["patch_size"] if config.task == "sgpa" else None
    model = create_model(config.model, input_size=size)
    if model.spec.context is not None:
        # Its scores depend on the whole frame: a dataset's patches cannot teach it.
        raise TrainError(
            f"{config.model} trains on whole probed frames, not on a dataset's patches: grow it from a "
            "trained sgpa-dense run with benchmarks/experiments/context_sgpa.py (docs/training.md)"
        )
    weights = load_pretrained(model, config.pretrained)
    doc = _config_doc(config, preset, dataset, model, rt)
    doc["pretrained"] = {"loaded": weights is not None, "sha256": weights}
    if config.init_from is not None:
        doc["init"] = _init(model, config.init_from, run)
    model = model.to(rt.device)
    resumed_from = 0
    optimizer = _optimizer(config, model)
    state: dict[str, Any] = {"epoch": 0, "best": None}
    if (run / ck.CONFIG).exists():
        old = ck.read_config(run)
        differs = _same_run(old, doc, manifest_digests(dataset))
        if differs:
            raise TrainError(f"{run} holds a run with another {differs}; choose a new --out or delete it")
        doc["created"] = old["created"]
        if (run / ck.LAST_JSON).exists():
            state = ck.load_state(run, model, optimizer)
            resumed_from = state["epoch"]
    if rt.channels_last:
        model = model.to(memory_format=torch.channels_last)
    net: nn.Module = model
    if rt.world > 1:
        net = nn.parallel.DistributedDataParallel(model, device_ids=[rt.device.index] if rt.device.type == "cuda" else None)
    loss_fn = _loss(config, dataset, rt.device)
    ranked = config.task == "fre" and config.fre_loss == "rank"
    size = model.spec.input_size
    train_stream = ShardStream(
        dataset, config.task, "train", config.batch_size, input_size=size, seed=config.seed,
        start_epoch=state["epoch"], rank=rt.rank, world=rt.world, shuffle_buffer=config.shuffle_buffer,
        augment=config.augment, weights=config.weights,
        depth_input=model.spec.depth_input, frames=ranked,
    )  # fmt: skip
    if rt.world > 1:
        train_stream.steps = max(1, train_stream.rows // (rt.world * train_stream.batch_size))
    val_stream = None
    if row_groups(dataset, config.task, "val"):
        val_stream = ShardStream(dataset, config.task, "val", 256, input_size=size, shuffle=False,
                                 weights=config.weights,
                                 depth_input=model.spec.depth_input, frames=ranked)  # fmt: skip
    else:
        # A small dataset split by hash can leave validation empty (a loop's first round of a few
        # picks): it trains all the same, and says so.
        kept = "" if config.keep == "last" else f"; it keeps the last epoch, not the {config.keep} one"
        warnings.warn(f"{dataset} has no {config.task} samples in the val split: no validation metrics{kept}",
                      NoValidationWarning, stacklevel=2)  # fmt: skip
    if config.keep == "best-region" and val_stream is not None and val_stream.regions_per_frame < 2:
        raise TrainError("keep = 'best-region' needs FRE frames of at least 2 regions to rank")
    loader = DataLoader(train_stream, batch_size=None, num_workers=config.num_workers,
                        persistent_workers=config.num_workers > 0)  # fmt: skip
    steps = train_stream.steps or -(-train_stream.rows // train_stream.batch_size)
    # Written once the inputs are known good: a start refused for its dataset leaves no run folder
    # behind that would refuse the corrected command as "another dataset".
    if rt.rank == 0:
        run.mkdir(parents=True, exist_ok=True)
        write_atomic(run / ck.CONFIG, json.dumps(doc, indent=2, sort_keys=True).encode())
        _trim_metrics(run, state["epoch"])
    done_now = 0
    for epoch in range(state["epoch"] + 1, config.epochs + 1):
        net.train()
        t0, seen, total_loss, correct = time.perf_counter(), 0, 0.0, 0
        for step, (rgb, depth, target) in enumerate(loader, 1):
            if len(target) < 2:
                continue  # batch norm cannot train on one sample
            rgb, depth, target = _to(rt, rgb, depth, target)
            with _autocast(rt):
                logits = net(rgb, depth)
            loss = loss_fn(logits.float(), target)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            seen += len(target)
            total_loss += float(loss.detach()) * len(target)
            if config.task == "sgpa":
                correct += int((logits.argmax(1) == target).sum())
            if progress:
                progress(epoch, step, steps, {"loss": total_loss / seen})
        elapsed = time.perf_counter() - t0
        record = {"epoch": epoch, "train_loss": total_loss / max(seen, 1), "train_samples": seen,
                  "epoch_seconds": elapsed, "samples_per_second": seen * rt.world / elapsed if elapsed else None}  # fmt: skip
        if config.task == "sgpa":
            record["train_accuracy"] = correct / max(seen, 1)
        if val_stream is not None:
            record.update(evaluate(model, val_stream, rt, loss_fn))
        is_best = config.keep == "last" or val_stream is None or _better(config, record, state["best"])
        if is_best:
            state["best"] = record
        state["epoch"] = epoch
        if rt.rank == 0:
            if is_best:
                ck.save_weights(run / ck.WEIGHTS, model, {"model": config.model, "epoch": str(epoch), "format": ck.RUN_FORMAT})
            with open(run / ck.METRICS, "a") as f:
                f.write(json.dumps({**record, "best": is_best}, sort_keys=True) + "\n")
            ck.save_state(run, model, optimizer, state)
        if progress:
            progress(epoch, steps, steps, {"loss": record["train_loss"], **record})
        done_now += 1
        if stop_after is not None and done_now >= stop_after and epoch < config.epochs:
            break
    if rt.world > 1:
        dist.barrier()
    return RunResult(run, state["epoch"], state["best"], resumed_from, state["epoch"] >= config.epochs, model)


def _trim_metrics(run: Path, epoch: int) -> None:
    """Drop metric lines of epochs after the checkpoint (a kill between the two writes)."""
    path = run / ck.METRICS
    if not path.exists():
        return
    lines = [ln for ln in path.read_text().splitlines() if ln.strip() and json.loads(ln)["epoch"] <= epoch]
    write_atomic(path, ("\n".join(lines) + "\n" if lines else "").encode())
