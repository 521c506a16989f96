"""``suction train sgpa|fre``: train one network on a dataset, resumably."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.progress import TextColumn

from cli.console import out, progress
from suction_train.config import PRESETS, preset

if TYPE_CHECKING:
    from suction_train.models import Task

app = typer.Typer(help="Train SGPA-Net or FRE-Net (paper Table I, or a faster preset).", no_args_is_help=True)

DatasetArg = Annotated[
    Path, typer.Argument(help="Dataset folder (from build-dataset).", exists=True, file_okay=False)
]
OutOpt = Annotated[Path, typer.Option("--out", help="Run folder; rerun the same command to resume.")]
PresetOpt = Annotated[str, typer.Option("--preset", help=f"Starting point: {', '.join(PRESETS)}.")]
EpochsOpt = Annotated[int | None, typer.Option(help="Override the preset's epochs.")]
BatchOpt = Annotated[int | None, typer.Option("--batch-size", help="Override the batch size.")]
LrOpt = Annotated[float | None, typer.Option(help="Override the learning rate.")]
ModelOpt = Annotated[str | None, typer.Option(help="Override the model (see the registry).")]
SeedOpt = Annotated[int | None, typer.Option(help="Seed of initialisation and data order.")]
WorkersOpt = Annotated[int | None, typer.Option("--workers", help="Data loader worker processes.")]
PrecisionOpt = Annotated[str | None, typer.Option(help="auto, fp32 or bf16.")]
BalanceOpt = Annotated[
    bool | None,
    typer.Option(help="SGPA: weight the loss by inverse class frequency, so that P > 0.5 means good."),
]
KeepOpt = Annotated[
    str | None,
    typer.Option(
        help="Which epoch to keep as the model: best (on the validation split), last, or (FRE) best-region: "
        "the epoch whose first-ranked validation regions hold the best labels."
    ),
]
InitOpt = Annotated[
    Path | None,
    typer.Option(
        "--init-from",
        help="Start from this run's kept weights (same model, or for FRE-Net an SGPA-Net of its trunk), e.g. to "
        "fine-tune a sim-trained network on real picks.",
        exists=True,
    ),
]
AugmentOpt = Annotated[
    str | None,
    typer.Option(help="none; dihedral (each sample in one of its 8 flips and quarter turns, per epoch); colour (a random hue turn, saturation and brightness); depth-noise (a depth camera's noise and holes); or parts joined by + in that order (dihedral+colour, colour+depth-noise)."),
]
PretrainedOpt = Annotated[
    str | None,
    typer.Option(help="ImageNet weights: a local .pth/.safetensors file, 'auto' (hub cache) or 'none'."),
]


LossOpt = Annotated[str | None, typer.Option(
    "--loss", help="FRE: bce (cross-entropy on the logit), mse (the paper's squared error of the sigmoid) or "
    "rank (listwise over each frame's regions; docs/training.md). Default: the preset's.")]
PickWeightOpt = Annotated[float | None, typer.Option(
    min=0.0, max=100.0, help="SGPA: times each pick row is shown per epoch (fractions drawn; 0: no pick rows).")]
ProbeWeightOpt = Annotated[float | None, typer.Option(
    min=0.0, max=100.0, help="SGPA: times each probe row (simulation's labels) is shown per epoch; 0: none.")]
SpreadWeightOpt = Annotated[float | None, typer.Option(
    min=0.0, max=100.0, help="SGPA: times each spread row (a pick's label beside it) is shown per epoch; 0: none.")]


def _run(task: Task, dataset: Path, out_dir: Path, preset_name: str, **overrides: Any) -> None:
    from suction_train.train import train as run_training

    no_weights = overrides.get("pretrained") == "none"
    config = preset(
        preset_name, task, **{k: v for k, v in overrides.items() if not (k == "pretrained" and no_weights)}
    )
    if no_weights:
        config = replace(config, pretrained=None)
    metric = "val_average_precision" if task == "sgpa" else "val_loss" if config.fre_loss == "rank" else "val_mse"
    with progress(TextColumn("{task.fields[stats]}")) as bar:
        bars: dict[int, Any] = {}

        def show(epoch: int, step: int, steps: int, stats: dict[str, Any]) -> None:
            if epoch not in bars:
                bars[epoch] = bar.add_task(f"epoch {epoch}/{config.epochs}", total=steps, stats="")
            text = f"loss {stats['loss']:.4f}"
            for name in (metric, "val_first_label"):
                if stats.get(name) is not None:
                    text += f"  {name} {stats[name]:.4f}"
            bar.update(bars[epoch], completed=step, stats=text)

        result = run_training(dataset, out_dir, config, preset=preset_name, progress=show)
    best = result.best or {}
    resumed = f" (resumed after epoch {result.resumed_from})" if result.resumed_from else ""
    scores = "".join(
        f" {name} {round(best[name], 4)}" for name in (metric, "val_first_label") if best.get(name) is not None
    )
    out.print(
        f"{out_dir}: {result.epochs_done}/{config.epochs} epochs{resumed}; kept epoch {best.get('epoch')} "
        f"({config.keep}){scores or f' {metric} None'}",
        markup=False,
    )


def _command(task: Task, doc: str):  # type: ignore[no-untyped-def]
    """One typer command per task; both take the same options."""

    def command(dataset: DatasetArg, out_dir: OutOpt, preset_name: PresetOpt = "cpu", epochs: EpochsOpt = None,
                batch_size: BatchOpt = None, lr: LrOpt = None, model: ModelOpt = None, seed: SeedOpt = None,
                workers: WorkersOpt = None, precision: PrecisionOpt = None, pretrained: PretrainedOpt = None,
                balance_classes: BalanceOpt = None, keep: KeepOpt = None, init_from: InitOpt = None,
                augment: AugmentOpt = None, pick_weight: PickWeightOpt = None,
                probe_weight: ProbeWeightOpt = None, spread_weight: SpreadWeightOpt = None,
                loss: LossOpt = None) -> None:  # fmt: skip
        _run(task, dataset, out_dir, preset_name, epochs=epochs, batch_size=batch_size, lr=lr, model=model,
             seed=seed, num_workers=workers, precision=precision, pretrained=pretrained,
             balance_classes=balance_classes, keep=keep, init_from=None if init_from is None else str(init_from),
             augment=augment, pick_weight=pick_weight, probe_weight=probe_weight,
             spread_weight=spread_weight, fre_loss=loss)  # fmt: skip

    command.__doc__ = doc
    return command


app.command("sgpa")(
    _command("sgpa", "Train SGPA-Net (cross-entropy; SGD in the paper preset) on the dataset's SGPA patches.")
)
app.command("fre")(
    _command(
        "fre", "Train FRE-Net (Adam, cross-entropy on the soft label) on the dataset's labelled FRE regions."
    )
)
