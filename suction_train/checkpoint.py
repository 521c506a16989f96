"""Run folders: weights in safetensors, everything else in JSON. No pickles.

    run/config.json       what was trained on what (format version, model, preset, dataset hash)
    run/model.safetensors the kept weights: best by validation, or last (metadata: model name, epoch)
    run/metrics.jsonl     one line per epoch
    run/last.safetensors  model, optimizer tensors and RNG state after the last finished epoch
    run/last.json         the rest of that state (epoch, best so far, optimizer hyper-parameters)
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from suction_data.dataset.manifest import write_atomic
from suction_data.documents import Chain, parse_version
from suction_data.errors import ConfigError
from suction_data.paths import inside
from suction_train.errors import CheckpointError
from suction_train.models import TwoStreamNet, create_model

RUN_FORMAT = "suction-run"
RUN_VERSION = "1.0"
#: A run's ``config.json``: a newer major is refused; a minor only adds keys.
RUN_CONFIG = Chain("run format", parse_version(RUN_VERSION, "RUN_VERSION"), newer_hint="upgrade the toolkit")
CONFIG, WEIGHTS, METRICS, LAST, LAST_JSON = "config.json", "model.safetensors", "metrics.jsonl", "last.safetensors", "last.json"


def _plain(model: torch.nn.Module) -> torch.nn.Module:
    inner = getattr(model, "module", None)  # DistributedDataParallel's wrapped model
    return inner if isinstance(inner, torch.nn.Module) else model


def _save_tensors(path: Path, tensors: dict[str, torch.Tensor], metadata: dict[str, str]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    save_file({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, str(tmp), metadata=metadata)
    os.replace(tmp, path)


def save_weights(path: Path, model: torch.nn.Module, metadata: dict[str, str]) -> None:
    _save_tensors(path, _plain(model).state_dict(), metadata)


def file_id(path: Path) -> str:
    """A model's id: the first 16 hex digits of the sha256 of its weights file, with the file's
    JSON header in canonical form (sorted keys). safetensors writes the metadata in the order of a
    Rust hash map, which changes from process to process, so the raw bytes of two saves of the
    same weights differ; the id, which every pick records, must not (it feeds the episodes'
    hashes, and the dataset's train/validation split is drawn from those)."""
    data = path.read_bytes()
    n = int.from_bytes(data[:8], "little")
    try:
        header = json.loads(data[8 : 8 + n])
    except ValueError:
        raise CheckpointError(f"{path} is not a safetensors file") from None
    canonical = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    return hashlib.sha256(canonical + data[8 + n :]).hexdigest()[:16]


def save_state(run: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer, state: dict[str, Any]) -> None:
    """Everything needed to resume after ``state['epoch']``, written so a crash leaves the old."""
    tensors = {f"model.{k}": v for k, v in _plain(model).state_dict().items()}
    opt = optimizer.state_dict()
    scalars: dict[str, dict[str, Any]] = {}
    for idx, values in opt["state"].items():
        for key, value in values.items():
            if torch.is_tensor(value):
                tensors[f"optim.{idx}.{key}"] = value
            else:
                scalars.setdefault(str(idx), {})[key] = value
    tensors["rng.torch"] = torch.get_rng_state()
    _save_tensors(run / LAST, tensors, {"format": RUN_FORMAT, "version": RUN_VERSION})
    doc = {**state, "param_groups": opt["param_groups"], "optim_scalars": scalars,
           "format": RUN_FORMAT, "version": RUN_VERSION}  # fmt: skip
    write_atomic(run / LAST_JSON, json.dumps(doc, indent=2, sort_keys=True).encode())


def load_state(run: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer) -> dict[str, Any]:
    try:
        tensors = load_file(str(run / LAST))
        doc = json.loads((run / LAST_JSON).read_text())
    except (OSError, SafetensorError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"cannot resume from {run}: {exc}") from None
    # Like the tensors beside it, last.json names the run format; older files without it read as 1.0.
    version = str(doc.pop("version", RUN_VERSION))
    if doc.pop("format", RUN_FORMAT) != RUN_FORMAT:
        raise CheckpointError(f"cannot resume from {run}: {LAST_JSON} is not a {RUN_FORMAT} file")
    if version.split(".")[0] != RUN_VERSION.split(".")[0]:
        raise CheckpointError(
            f"cannot resume from {run}: {LAST_JSON} is {RUN_FORMAT} {version}, this toolkit resumes "
            f"{RUN_VERSION.split('.')[0]}.x; use the toolkit that wrote it, or a new --out"
        )
    _plain(model).load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")})
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        if key.startswith("optim."):
            _, idx, name = key.split(".", 2)
            state.setdefault(int(idx), {})[name] = value
    for idx, values in doc.pop("optim_scalars").items():
        state.setdefault(int(idx), {}).update(values)
    optimizer.load_state_dict({"state": state, "param_groups": doc.pop("param_groups")})
    torch.set_rng_state(tensors["rng.torch"])
    return doc


def read_config(run: Path) -> dict[str, Any]:
    try:
        config = json.loads(inside(run, CONFIG, "run config").read_text())
    except FileNotFoundError:
        raise CheckpointError(f"{run} is not a run folder: no {CONFIG}") from None
    except (ValueError, RecursionError) as exc:  # JSON, UTF-8
        raise CheckpointError(f"{run / CONFIG} is not valid JSON: {str(exc)[:200]}") from None
    if not isinstance(config, dict) or config.get("format") != RUN_FORMAT:
        raise CheckpointError(f"{run / CONFIG} is not a {RUN_FORMAT} config")
    model = config.get("model")
    if not isinstance(model, dict) or not isinstance(model.get("name"), str):
        raise CheckpointError(f"{run / CONFIG} names no model (model.name)")
    try:
        RUN_CONFIG.upgrade(config, parse_version(str(config.get("version", "1.0")), str(run / CONFIG)), str(run))
    except ConfigError as exc:
        raise CheckpointError(str(exc)) from None
    return config


def model_runs(runs: list[Path]) -> dict[str, Path]:
    """The ``--model`` run folders by task (``sgpa``, ``fre``); two of one task are refused, since
    only one of them could be used."""
    by_task: dict[str, Path] = {}
    for run in runs:
        task = read_config(run)["task"]
        if task in by_task:
            raise CheckpointError(f"--model {by_task[task]} and --model {run} are both {task} runs; give one")
        by_task[task] = run
    return by_task


def weights_path(source: str | os.PathLike[str]) -> Path:
    """The kept weights a run folder or a weights file names (which may not exist)."""
    path = Path(source)
    return inside(path, WEIGHTS, "run weights") if path.is_dir() else path


def init_weights(model: TwoStreamNet, source: str | os.PathLike[str]) -> str:
    """Load the kept weights of a run folder (or a ``model.safetensors`` file) into ``model``;
    returns their model id.

    The source is the same registered model, or, for an FRE-Net, an SGPA-Net of the same trunk
    (``sgpa_to_fre``): the two differ only in their output layer.
    """
    path = Path(source)
    if path.is_dir():
        name = read_config(path)["model"]["name"]
        if name != model.spec.name and not _sgpa_of(name, model):
            raise CheckpointError(
                f"{path} holds a {name} model, not {model.spec.name}"
                + (f" or {model.spec.name.replace('fre-', 'sgpa-', 1)}" if model.spec.task == "fre" else "")
                + ": it cannot start this run"
            )
    path = weights_path(path)
    if not path.is_file():
        raise CheckpointError(f"initial weights {path} not found (has that run finished an epoch?)")
    try:
        state = load_file(str(path))
        if model.spec.task == "fre" and _is_sgpa_state(state, model):
            state = sgpa_to_fre(state)
        _plain(model).load_state_dict(state)
    except (SafetensorError, RuntimeError) as exc:
        raise CheckpointError(f"{path} does not fit model {model.spec.name}: {exc}") from None
    return file_id(path)


def _sgpa_of(name: str, model: TwoStreamNet) -> bool:
    """Whether registered model ``name`` is the SGPA-Net of ``model``'s (an FRE-Net's) trunk."""
    return model.spec.task == "fre" and name == model.spec.name.replace("fre-", "sgpa-", 1)


def _output_keys(state: dict[str, torch.Tensor]) -> tuple[str, str] | None:
    """The output layer's weight and bias, the head's last linear layer (None: no such head)."""
    parts = [k.split(".") for k in state if k.startswith("head.") and k.endswith(".weight")]
    layers = sorted(int(p[1]) for p in parts if len(p) == 3 and p[1].isdigit())
    return (f"head.{layers[-1]}.weight", f"head.{layers[-1]}.bias") if layers else None


def _is_sgpa_state(state: dict[str, torch.Tensor], model: TwoStreamNet) -> bool:
    keys = _output_keys(state)
    if keys is None or keys[1] not in state:
        return False  # not a TwoStreamNet's: load_state_dict says what does not fit
    weight, _ = keys
    own = _plain(model).state_dict().get(weight)
    return own is not None and state[weight].shape[0] == 2 and own.shape[0] == 1


def sgpa_to_fre(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """An SGPA-Net's weights as the FRE-Net of its trunk. Everything but the output layer is the
    same shape and is kept: the streams, the fusing convolution and the hidden layers. The two
    class logits become one, their difference, so that the new FRE-Net's first output is SGPA-Net's
    logit of "holds" for the whole (resized) region, a start near the FRE label's meaning.

    Why: the paper starts both networks from ImageNet's VGG-16 features, which cannot be
    downloaded here, and FRE-Net trains on a few hundred frames of three or four bin arrangements
    a round where SGPA-Net trains on every pick so far; started from SGPA-Net, FRE-Net ranked the
    regions of new scenes better (docs/benchmarks.md). The paper's future work names the same
    step: the two networks sharing what they learn.
    """
    keys = _output_keys(state)
    if keys is None:
        raise CheckpointError("these weights have no output layer (head.N.weight): not an SGPA-Net's")
    weight, bias = keys
    out = dict(state)
    out[weight] = (state[weight][1] - state[weight][0]).unsqueeze(0).contiguous()
    out[bias] = (state[bias][1] - state[bias][0]).reshape(1).contiguous()
    return out


def load_run(run: str | os.PathLike[str], device: str | torch.device = "cpu") -> tuple[TwoStreamNet, dict[str, Any]]:
    """The best model of a run, in eval mode, and the run's config."""
    run = Path(run)
    config = read_config(run)
    path = inside(run, WEIGHTS, "run weights")
    if not path.is_file():
        raise CheckpointError(f"{run} has no {WEIGHTS} yet (has an epoch finished?)")
    model = create_model(config["model"]["name"], input_size=config["model"].get("input_size"))
    try:
        model.load_state_dict(load_file(str(path)))
    except (SafetensorError, RuntimeError) as exc:
        raise CheckpointError(f"{path} does not fit model {config['model']['name']}: {exc}") from None
    config["model_id"] = file_id(path)
    return model.to(device).eval(), config
