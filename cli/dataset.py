"""``suction build-dataset`` and ``suction dataset``: episodes to shards, and looking at them."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from cli.console import err, out, progress
from suction_data.dataset import BuildConfig, DatasetError, build_dataset, read_manifest
from suction_data.dataset.validate import validate_dataset

app = typer.Typer(help="Inspect and check dataset folders.", no_args_is_help=True)


def episode_files(paths: list[Path]) -> list[Path]:
    """Files as given; folders expand to the ``*.mcap`` files inside them, sorted."""
    files: list[Path] = []
    for path in paths:
        if path.is_dir():
            found = sorted(path.rglob("*.mcap"))
            if not found:
                raise DatasetError(f"{path} holds no .mcap episodes")
            files.extend(found)
        else:
            files.append(path)
    return files


def build(
    episodes: Annotated[
        list[Path] | None,
        typer.Argument(help="Episode files, or folders of them (none: relabel only).", exists=True),
    ] = None,
    out_dir: Annotated[Path, typer.Option("--out", help="Dataset folder (created, or extended).")] = Path(
        "dataset"
    ),
    sgpa_model: Annotated[
        Path | None,
        typer.Option("--sgpa-model", help="SGPA run whose model labels the FRE regions.", exists=True),
    ] = None,
    workers: Annotated[int, typer.Option(min=1, help="Episodes processed in parallel.")] = 1,
    strict: Annotated[bool, typer.Option(help="Fail on a truncated or unreadable episode.")] = False,
    gradient_threshold: Annotated[
        float | None, typer.Option(help="Relabel held samples steeper than this (degrees; default 60).")
    ] = None,
    val_fraction: Annotated[
        float | None, typer.Option(help="Share of episodes for validation (default 0.3).")
    ] = None,
    split_seed: Annotated[
        int | None, typer.Option(help="Seed of the train/validation split (default 0).")
    ] = None,
    split_by: Annotated[str | None, typer.Option(help="Split unit: episode (default) or attempt.")] = None,
    depth_unit: Annotated[
        str | None, typer.Option(help="Stored depth: mm (uint16, default) or m (float32).")
    ] = None,
    license: Annotated[str, typer.Option(help="Licence written into the dataset card.")] = "cc-by-4.0",
) -> None:
    """Turn episodes into SGPA and FRE Parquet shards; new episodes are added incrementally."""
    given = {
        "gradient_threshold_deg": gradient_threshold, "val_fraction": val_fraction, "split_seed": split_seed,
        "split_by": split_by, "depth_unit": depth_unit,
    }  # fmt: skip
    # No build option: an existing dataset keeps its own config (a new one gets the defaults).
    config = (
        BuildConfig(**{k: v for k, v in given.items() if v is not None})
        if any(v is not None for v in given.values())
        else None
    )
    files = episode_files(episodes or [])
    scorer = None
    if sgpa_model is not None:
        from suction_train.scorer import SGPAScorer

        scorer = SGPAScorer(sgpa_model)
    with progress() as bar:
        task = bar.add_task("episodes", total=len(files))
        report = build_dataset(
            files,
            out_dir,
            config,
            scorer=scorer,
            workers=workers,
            strict=strict,
            license=license,
            progress=lambda done, total, name: bar.update(task, completed=done + len(files) - total),
        )
        bar.update(task, completed=len(files))
    for line in report.problems:
        err.print(f"warning: {line}", markup=False)
    c = report.manifest["counts"]
    out.print(
        f"{out_dir}: added {len(report.added)} episodes ({len(report.already_present)} already present, "
        f"{len(report.skipped)} unreadable); "
        f"{c['episodes']} episodes, {c['attempts_used']} attempts, "
        f"{sum(s['sgpa_rows'] for s in c['per_split'].values())} SGPA rows"
        + (f"; {report.fre_relabelled_frames} FRE frames labelled by {scorer.id}" if scorer else ""),
        markup=False,
    )


def _info_text(root: Path, m: dict[str, Any]) -> str:
    c, b = m["counts"], m["class_balance"]
    per = c["per_split"]

    def frac(x: float | None) -> str:
        return "n/a" if x is None else f"{x:.1%}"

    fre = m.get("fre_label_model")
    lines = [
        f"{root}",
        f"  format        suction-dataset {m['format']['version']} (toolkit {m['toolkit_version']})",
        f"  episodes      {c['episodes']} ({len(m['skipped'])} skipped)  attempts {c['attempts_read']} read, "
        f"{c['attempts_used']} used, {c['border_skipped']} too near the border",
        f"  sgpa rows     train {per['train']['sgpa_rows']}  val {per['val']['sgpa_rows']}",
        f"  fre frames    train {per['train']['fre_frames']}  val {per['val']['fre_frames']}  "
        f"labels: {fre['id'] if fre else 'not labelled'}",
        f"  positives     {frac(b['all']['before_relabel']['positive_fraction'])} before relabelling, "
        f"{frac(b['all']['after_relabel']['positive_fraction'])} after ({b['all']['relabelled']} relabelled)",
        f"  split         {m['split']['unit']}, val {m['split']['val_fraction']}, seed {m['split']['seed']}",
        f"  shards        {len(m['shards'])}, {sum(s['bytes'] for s in m['shards']) / 1e6:.1f} MB",
    ]
    return "\n".join(lines)


@app.command("info")
def info(
    root: Annotated[Path, typer.Argument(help="Dataset folder.", exists=True, file_okay=False)],
    as_json: Annotated[bool, typer.Option("--json", help="Print the manifest's summary as JSON.")] = False,
) -> None:
    """Counts, class balance, split and shards of a dataset."""
    m = read_manifest(root)
    if as_json:
        keys = (
            "format",
            "toolkit_version",
            "counts",
            "class_balance",
            "split",
            "fre_label_model",
            "build_config",
            "build_config_digest",
        )
        out.print(json.dumps({k: m.get(k) for k in keys}, indent=2), markup=False)
    else:
        out.print(_info_text(root, m), markup=False)


@app.command("validate")
def validate(
    root: Annotated[Path, typer.Argument(help="Dataset folder.", exists=True, file_okay=False)],
) -> None:
    """Check shard hashes, schemas, versions and counts against the manifest."""
    report = validate_dataset(root)
    if report.ok:
        out.print(f"{root}: ok ({report.shards_checked} shards, {report.rows_checked} rows)", markup=False)
        return
    for line in report.problems:
        err.print(f"problem: {line}", markup=False)
    raise DatasetError(f"{root}: {len(report.problems)} problem(s) found")
