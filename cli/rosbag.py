"""``suction import-rosbag``: a ROS 2 recording (rosbag2, MCAP storage) to episode files."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.console import err, out, progress
from suction_data.rosbag import RosbagConfig, import_rosbag


def import_bag(
    bag: Annotated[
        Path,
        typer.Argument(help="A rosbag2 folder (ros2 bag record -s mcap) or one .mcap file.", exists=True),
    ],
    config_file: Annotated[
        Path,
        typer.Option(
            "--config", help="Topics and metadata (TOML; see docs/rosbag.md).", exists=True, dir_okay=False
        ),
    ],
    out_dir: Annotated[
        Path, typer.Option("--out", help="Folder for the episodes <bag>-NNN.mcap.", file_okay=False)
    ],
    strict: Annotated[
        bool, typer.Option(help="Fail on the first pick that cannot be paired, writing nothing.")
    ] = False,
    overwrite: Annotated[
        bool, typer.Option(help="Replace episodes of an earlier import of this bag.")
    ] = False,
    dry_run: Annotated[
        bool, typer.Option(help="Pair and report, write nothing: for checking a config.")
    ] = False,
) -> None:
    """Turn each pick of a bag into an attempt paired with the frame before it and its vacuum reading."""
    config = RosbagConfig.from_toml(config_file)
    with progress() as bar:
        task = bar.add_task("attempts", total=None)
        report = import_rosbag(
            bag,
            config,
            out_dir,
            strict=strict,
            overwrite=overwrite,
            dry_run=dry_run,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
        )
    for note in report.problems:
        err.print(f"warning: {note}", markup=False)
    for skipped in report.skipped:
        err.print(f"skipped {skipped}", markup=False)
    out.print(report.summary(), markup=False)
    for path, n in zip(report.episodes, report.attempts_per_episode, strict=True):
        out.print(f"  {path}  {n} attempts", markup=False)
