"""``suction episode``: look inside episode files, and write synthetic ones."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from cli.console import out, progress
from suction_data.episode import EpisodeWriter, summarize
from suction_data.episode.summary import EpisodeSummary
from suction_data.errors import TruncatedEpisodeWarning
from suction_data.synthetic import synthetic_attempts, synthetic_meta

app = typer.Typer(help="Inspect and write episode files (MCAP).", no_args_is_help=True)


def _table(s: EpisodeSummary) -> str:
    rate = "n/a" if s.success_rate is None else f"{s.success_rate:.1%}"
    lines = [
        f"{s.path}",
        f"  format      suction-episode {s.format_version} (toolkit {s.toolkit_version})",
        f"  source      {s.source}  robot={s.robot}  camera={s.camera}  objects={s.object_set}",
        f"  cup         {s.cup_diameter_mm:g} mm, {s.cup_vacuum_kpa:g} kPa",
        f"  created     {s.created}  seed={s.seed}  lab={s.lab or '-'}  operator={s.operator or '-'}",
        f"  attempts    {s.attempts}  successes {s.successes}  success rate {rate}",
        f"  duration    {s.duration_s:.1f} s   size {s.size_bytes / 1e6:.1f} MB",
        f"  policies    {', '.join(f'{k}={v}' for k, v in s.policies.items()) or '-'}",
    ]
    if s.outcomes:
        lines.append(f"  outcomes    {', '.join(f'{k}={v}' for k, v in s.outcomes.items())}")
    if s.probes:
        lines.append(f"  probes      {s.probes} pixels probed, {s.probes_passed} passed ({s.probes_passed / s.probes:.1%})")
    lines.append("  channels    " + ", ".join(f"{k} ({v})" for k, v in s.channels.items()))
    if not s.complete:
        lines.append(f"  INCOMPLETE  {s.problem}")
    return "\n".join(lines)


@app.command("info")
def info(
    files: Annotated[list[Path], typer.Argument(help="Episode files.", exists=True, dir_okay=False)],
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object per file, as a list.")] = False,
) -> None:
    """Attempts, successes, duration, channels, source and format version of episodes."""
    with warnings.catch_warnings():
        if not as_json:  # the table's INCOMPLETE line says it; JSON leaves it to stderr for a human
            warnings.simplefilter("ignore", TruncatedEpisodeWarning)
        summaries = [summarize(path) for path in files]
    if as_json:
        out.print(json.dumps([s.to_json() for s in summaries], indent=2), markup=False)
    else:
        out.print("\n\n".join(_table(s) for s in summaries), markup=False)


@app.command("synth")
def synth(
    out_file: Annotated[Path, typer.Option("--out", help="Episode file to write.", dir_okay=False)],
    attempts: Annotated[int, typer.Option(min=1, help="Number of attempts.")] = 20,
    seed: Annotated[int, typer.Option(help="Seed; the same seed gives the same file.")] = 0,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing file.")] = False,
) -> None:
    """Write an episode of synthetic attempts (boxes on a bin floor) for trying the tools."""
    rng = np.random.default_rng(seed)
    with EpisodeWriter(out_file, synthetic_meta(seed), overwrite=overwrite) as writer, progress() as bar:
        task = bar.add_task("writing", total=attempts)
        for attempt in synthetic_attempts(rng, attempts):
            writer.write(attempt)
            bar.advance(task)
    out.print(f"wrote {attempts} attempts to {out_file}", markup=False)
