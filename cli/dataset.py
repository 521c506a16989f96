"""``suction build-dataset`` and ``suction dataset``: episodes to shards, and looking at them."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from cli.console import err, out, progress
from cli.settings import BackendOpt, RayAddressOpt, SetOpt, backend_of
from suction_data.dataset.format import DatasetError
from suction_data.geometry import PATCH_SIZE

app = typer.Typer(
    help="Inspect, check, merge, filter, export, push and upgrade dataset folders.", no_args_is_help=True
)


def episode_files(paths: list[Path] | list[str], cache_dir: Path | None = None) -> list[Path]:
    """Files as given; folders expand to the ``*.mcap`` files inside them, sorted; a folder's URL
    (``s3://bucket/probes``) to its episodes, fetched into a folder of the cache."""
    from sim_collect.remote import is_url

    files: list[Path] = []
    for given in paths:
        if is_url(given):
            from sim_collect.catalog import default_cache_dir
            from sim_collect.remote import fetch_episodes, staging_folder

            files.extend(fetch_episodes(given, staging_folder(given, cache_dir or default_cache_dir(), "fetched")))
            continue
        path = Path(given)
        if not path.exists():
            raise DatasetError(f"{path} does not exist")
        if path.is_dir():
            found = sorted(path.rglob("*.mcap"))
            if not found:
                raise DatasetError(f"{path} holds no .mcap episodes")
            files.extend(found)
        else:
            files.append(path)
    return files


def _by_content(paths: list[Path] | None) -> tuple[str, ...] | None:
    """``--val-episode``, ``--probes-only``: the sha256 of each file given (of each episode in a
    folder given)."""
    if not paths:
        return None
    from suction_data.dataset.manifest import sha256_file

    return tuple(sorted({sha256_file(f) for f in episode_files(paths)}))


def build(
    episodes: Annotated[
        list[str] | None,
        typer.Argument(help="Episode files, folders of them, or folders' URLs (s3://..., file://...; fetched "
                            "into the cache); none: relabel only."),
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
    val_episode: Annotated[
        list[Path] | None,
        typer.Option(
            "--val-episode",
            help="An episode file (or folder of them) whose samples all go to validation, whatever the split "
            "rule says; repeat for more. Held by content (sha256), so a renamed copy stays held out.",
            exists=True,
        ),
    ] = None,
    probes_only: Annotated[
        list[Path] | None,
        typer.Option(
            "--probes-only",
            help="An episode file (or folder of them) that gives its probes' rows and FRE frames but no pick rows "
            "(an oracle's picks beside your own); repeat for more. Held by content (sha256).",
            exists=True,
        ),
    ] = None,
    depth_unit: Annotated[
        str | None, typer.Option(help="Stored depth: mm (uint16, default) or m (float32).")
    ] = None,
    fre_label: Annotated[
        str | None,
        typer.Option(help="FRE label: best-point (default), best-logit, kernel-area, good-fraction (the paper's) or "
                    "probe-fraction (the share of the frame's probes in a region that held; no --sgpa-model)."),
    ] = None,
    point_rules: Annotated[
        bool | None,
        typer.Option(
            "--point-rules/--no-point-rules",
            help="FRE labels count only the points the detector's rules allow (default: on).",
        ),
    ] = None,
    fre_every: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="FRE frames from every Nth attempt of an episode (default 1: all): the frames of one bin "
            "arrangement differ little, and each costs an SGPA-Net labelling.",
        ),
    ] = None,
    spread_radius: Annotated[
        int | None,
        typer.Option(
            min=0, max=PATCH_SIZE // 2,
            help="A pick's label also labels the training points this many pixels from it, eight about a "
            "circle, on the same surface (default 0: none).",
        ),
    ] = None,
    license: Annotated[str, typer.Option(help="Licence written into the dataset card.")] = "cc-by-4.0",
    sets: SetOpt = None,
    backend: BackendOpt = "local",
    ray_address: RayAddressOpt = None,
) -> None:
    """Turn episodes into SGPA and FRE Parquet shards; new episodes are added incrementally.
    ``--set`` takes the build config's keys (``rotations=8``, ``fre_rules.max_obstacle_mm=none``)."""
    from suction_data.dataset import build_dataset
    from suction_data.dataset.build import resolve_build_config

    config = resolve_build_config(out_dir, {
        "gradient_threshold_deg": gradient_threshold, "val_fraction": val_fraction, "split_seed": split_seed,
        "split_by": split_by, "depth_unit": depth_unit, "fre_label": fre_label,
        "val_episodes": _by_content(val_episode), "probes_only": _by_content(probes_only), "fre_frame_every": fre_every, "spread_radius_px": spread_radius,
    }, point_rules, sets or [])  # fmt: skip
    files = episode_files(episodes or [])
    # An episode named by content is built whether or not it is also among the episodes given.
    listed = {f.resolve() for f in files}
    for f in episode_files([*(val_episode or []), *(probes_only or [])]):
        if f.resolve() not in listed:
            files.append(f)
            listed.add(f.resolve())
    where = backend_of(backend, ray_address)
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
            mapper=where.map if where.remote else None,
            progress=lambda done, total, name: bar.update(task, completed=done + len(files) - total),
        )
        bar.update(task, completed=len(files))
    for line in report.problems:
        err.print(f"warning: {line}", markup=False)
    out.print(report.summary(scorer.id if scorer else None), markup=False)


def _info_text(root: Path, m: dict[str, Any]) -> str:
    c, b = m["counts"], m["class_balance"]
    per = c["per_split"]

    def frac(x: float | None) -> str:
        return "n/a" if x is None else f"{x:.1%}"

    fre = m.get("fre_label_model")
    lines = [
        f"{root}",
        f"  format        suction-dataset {m['format']['stored']}"
        + (f" (read as {m['format']['version']})" if m["format"]["stored"] != m["format"]["version"] else "")
        + f" (toolkit {m['toolkit_version']})",
        f"  episodes      {c['episodes']} ({len(m['skipped'])} skipped)  attempts {c['attempts_read']} read, "
        f"{c['attempts_used']} used, {c['border_skipped']} too near the border",
        f"  sgpa rows     train {per['train']['sgpa_rows']}  val {per['val']['sgpa_rows']}",
        *(
            [f"  probes        {probes} points ({sum(per[s]['probe_passing'] for s in per)} pass), "
             f"train {per['train']['probe_points']}  val {per['val']['probe_points']}: rows labelled by the simulator"]
            if (probes := sum(per[s]["probe_points"] for s in per)) else []
        ),
        *(
            [f"  spread        {spread} points ({sum(per[s]['spread_positive'] for s in per)} positive), "
             f"train {per['train']['spread_points']}  val {per['val']['spread_points']}: rows labelled by a pick "
             f"{m['build_config'].get('spread_radius_px')} px away on the same surface"]
            if (spread := sum(per[s].get("spread_points", 0) for s in per)) else []
        ),
        f"  fre frames    train {per['train']['fre_frames']}  val {per['val']['fre_frames']}  "
        f"labels: {fre['id'] if fre else 'not labelled'}",
        f"  positives     {frac(b['all']['before_relabel']['positive_fraction'])} before relabelling, "
        f"{frac(b['all']['after_relabel']['positive_fraction'])} after ({b['all']['relabelled']} relabelled)",
        f"  split         {m['split']['unit']}, val {m['split']['val_fraction']}, seed {m['split']['seed']}",
        f"  shards        {len(m['shards'])}, {sum(s['bytes'] for s in m['shards']) / 1e6:.1f} MB",
        "  provenance    source/lab/robot/camera/cup/object set: episodes, attempts, held",
        *(
            f"    {g['source']}/{g['lab'] or '-'}/{g['robot']}/{g['camera']}/{g['cup_diameter_mm']:g} mm/"
            f"{g['object_set']}: {g['episodes']}, {g['attempts']}, {g['held']}"
            for g in m["provenance"]
        ),
    ]
    return "\n".join(lines)


@app.command("info")
def info(
    root: Annotated[Path, typer.Argument(help="Dataset folder.", exists=True, file_okay=False)],
    as_json: Annotated[bool, typer.Option("--json", help="Print the manifest's summary as JSON.")] = False,
) -> None:
    """Counts, class balance, split and shards of a dataset."""
    from suction_data.dataset import read_manifest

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
            "provenance",
            "lineage",
        )
        out.print(json.dumps({k: m.get(k) for k in keys}, indent=2), markup=False)
    else:
        out.print(_info_text(root, m), markup=False)


@app.command("validate")
def validate(
    root: Annotated[Path, typer.Argument(help="Dataset folder.", exists=True, file_okay=False)],
) -> None:
    """Check shard hashes, schemas, versions and counts against the manifest."""
    from suction_data.dataset.validate import validate_dataset

    report = validate_dataset(root)
    if report.ok:
        out.print(f"{root}: ok ({report.shards_checked} shards, {report.rows_checked} rows)", markup=False)
        return
    for line in report.problems:
        err.print(f"problem: {line}", markup=False)
    raise DatasetError(f"{root}: {len(report.problems)} problem(s) found")


@app.command("merge")
def merge(
    inputs: Annotated[
        list[Path], typer.Argument(help="Dataset folders to merge (two or more).", exists=True)
    ],
    out_dir: Annotated[Path, typer.Option("--out", help="New dataset folder.")],
    license: Annotated[
        str | None, typer.Option(help="Licence of the merged dataset (required when the inputs' differ).")
    ] = None,
) -> None:
    """One dataset from several: provenance kept, duplicates dropped, counts recounted."""
    from suction_data.dataset.share import merge_datasets

    report = merge_datasets(inputs, out_dir, license=license)
    for sha, kept, dropped in report.duplicates:
        err.print(f"duplicate: episode {sha[:16]} kept from {kept}, dropped from {dropped}", markup=False)
    for name, kept, dropped in report.cut_copies:
        err.print(f"cut copy: {name} kept whole from {kept}, its cut copy dropped from {dropped}", markup=False)
    c = report.manifest["counts"]
    out.print(
        f"{out_dir}: {report.episodes} episodes from {len(report.inputs)} datasets "
        f"({len(report.duplicates)} duplicates dropped), {c['attempts_used']} attempts, "
        f"{report.shards} shards, {report.bytes / 1e6:.1f} MB",
        markup=False,
    )


@app.command("filter")
def filter_(
    root: Annotated[Path, typer.Argument(help="Dataset folder to filter.", exists=True, file_okay=False)],
    out_dir: Annotated[Path, typer.Option("--out", help="New dataset folder.")],
    source: Annotated[
        list[str] | None, typer.Option(help="Keep episodes from sim or real (repeatable).")
    ] = None,
    lab: Annotated[list[str] | None, typer.Option(help="Keep this lab's episodes (repeatable).")] = None,
    robot: Annotated[list[str] | None, typer.Option(help="Keep this robot's episodes (repeatable).")] = None,
    camera: Annotated[
        list[str] | None, typer.Option(help="Keep this camera's episodes (repeatable).")
    ] = None,
    object_set: Annotated[list[str] | None, typer.Option(help="Keep this object set (repeatable).")] = None,
    since: Annotated[str | None, typer.Option(help="Recorded on or after this ISO date/time.")] = None,
    until: Annotated[str | None, typer.Option(help="Recorded on or before this ISO date/time.")] = None,
    label: Annotated[int | None, typer.Option(help="Keep SGPA rows with this label (0 or 1).")] = None,
    kind: Annotated[list[str] | None, typer.Option(help="Keep sgpa and/or fre samples (repeatable).")] = None,
    split: Annotated[list[str] | None, typer.Option(help="Keep train and/or val (repeatable).")] = None,
) -> None:
    """A new dataset of the samples that match (fields combine with AND, repeats with OR)."""
    from suction_data.dataset.share import DatasetFilter, filter_dataset

    flt = DatasetFilter(
        sources=tuple(source or ()), labs=tuple(lab or ()), robots=tuple(robot or ()),
        cameras=tuple(camera or ()), object_sets=tuple(object_set or ()), since=since, until=until,
        label=label, kinds=tuple(kind or ()), splits=tuple(split or ()),
    )  # fmt: skip
    report = filter_dataset(root, out_dir, flt)
    out.print(
        f"{out_dir}: kept {report.episodes_kept} episodes ({report.episodes_dropped} dropped), "
        f"{report.rows_kept} rows ({report.rows_dropped} dropped); {report.shards_copied} shards copied, "
        f"{report.shards_rewritten} rewritten",
        markup=False,
    )


@app.command("export")
def export(
    root: Annotated[Path, typer.Argument(help="Dataset folder.", exists=True, file_okay=False)],
    out_dir: Annotated[Path, typer.Option("--out", help="Folder to write the export into (new).")],
    format: Annotated[
        str, typer.Option(help="Export format: hf (a Hugging Face Hub dataset repository).")
    ] = "hf",
    license: Annotated[
        str | None, typer.Option(help="Licence to publish under (default: the dataset's).")
    ] = None,
    name: Annotated[str | None, typer.Option(help="Pretty name shown on the Hub.")] = None,
) -> None:
    """A verified copy ready to publish (card with licence, configs and citation; LFS attributes)."""
    from suction_data.dataset.share import export_dataset

    report = export_dataset(root, out_dir, format=format, license=license, pretty_name=name)
    out.print(
        f"{out_dir}: {report.format} export, {report.shards} shards, {report.bytes / 1e6:.1f} MB; "
        f"publish with `suction dataset push {out_dir} --repo OWNER/NAME`",
        markup=False,
    )


@app.command("push")
def push(
    root: Annotated[Path, typer.Argument(help="Exported dataset folder.", exists=True, file_okay=False)],
    repo: Annotated[str, typer.Option(help="Hub dataset repository, OWNER/NAME (created if missing).")],
    token: Annotated[
        str | None, typer.Option(help="Hub token (default: HF_TOKEN or `huggingface-cli login`).")
    ] = None,
    private: Annotated[bool, typer.Option(help="Create the repository as private.")] = False,
    revision: Annotated[str | None, typer.Option(help="Branch to push to.")] = None,
) -> None:
    """Upload an export to the Hugging Face Hub (needs network and huggingface_hub)."""
    from suction_data.dataset.hub import push_dataset

    report = push_dataset(root, repo, token=token, private=private, revision=revision)
    out.print(f"pushed {report.files} files ({report.bytes / 1e6:.1f} MB) to {report.url}", markup=False)


@app.command("upgrade")
def upgrade(
    root: Annotated[Path, typer.Argument(help="Dataset folder.", exists=True, file_okay=False)],
    out_dir: Annotated[
        Path | None, typer.Option("--out", help="Write the upgraded copy here (default: in place).")
    ] = None,
) -> None:
    """Rewrite a dataset of an older format version as the current one."""
    from suction_data.dataset.upgrade import upgrade_dataset

    report = upgrade_dataset(root, out_dir)
    if not report.changed and out_dir is None:
        out.print(f"{root}: already format {report.version}", markup=False)
        return
    out.print(
        f"{report.root}: format {report.stored} -> {report.version} ({', '.join(report.steps) or 'copied'})",
        markup=False,
    )
