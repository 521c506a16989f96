"""``suction collect``: record pick attempts in the simulated bin; ``suction replay``: play recorded
episodes back through the same loop."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.progress import TextColumn

from cli.console import out, progress
from cli.dataset import episode_files
from cli.settings import BackendOpt, RayAddressOpt, backend_of
from sim_collect.camera import CAMERA_PRESETS
from sim_collect.policies import POLICIES
from sim_collect.remote import is_url, staging_folder

if TYPE_CHECKING:
    from sim_collect.collector import CollectResult, Progress


def collect(
    out_dir: Annotated[str, typer.Option("--out", help=(
        "Folder for the episodes (one MCAP file per bin arrangement), or a folder's URL (s3://bucket/probes, "
        "file:///shared/probes): every finished file is committed there whole."))],
    picks: Annotated[int, typer.Option(min=1, help="Pick attempts to make, over all workers.")] = 100,
    objects: Annotated[str, typer.Option(
        help="Object catalog: seen, unseen (YCB), primitives, primitives-unseen, or a folder of URDF/OBJ/STL.")] = "seen",
    seed: Annotated[int, typer.Option(help="Seed; the same seed, workers and --created give the same files.")] = 0,
    workers: Annotated[int, typer.Option(min=1, max=64, help="Simulator processes side by side.")] = 1,
    policy: Annotated[str, typer.Option(help=f"Exploration policy: {', '.join(POLICIES)}.")] = "random",
    camera: Annotated[str, typer.Option(help=f"Camera preset: {', '.join(CAMERA_PRESETS)}.")] = "d435-overhead",
    rearrange_every: Annotated[int, typer.Option(min=1, help="Refill the bin after this many picks.")] = 50,
    min_objects: Annotated[int, typer.Option(min=1, help="Fewest objects per arrangement.")] = 20,
    max_objects: Annotated[int, typer.Option(min=1, help="Most objects per arrangement.")] = 30,
    cup_diameter_mm: Annotated[float, typer.Option(help="Suction cup diameter.")] = 20.0,
    vacuum_kpa: Annotated[float, typer.Option(help="Gauge vacuum when sealed.")] = 60.0,
    seal_surface: Annotated[str, typer.Option(
        help="What the lip's rays hit: visual (the objects as rendered) or collision (their collision "
             "shapes, as collections made before the option were judged).")] = "visual",
    probe_points: Annotated[int, typer.Option(min=0, max=10_000,
        help="Also probe this many pixels of each frame: the seal and wrench checks' verdict there, "
             "without a pick (simulation's labels, on their own channel). With --policy probe-oracle, "
             "probe-only collection: each pick goes to a pixel the probes passed.")] = 0,
    probe_on_objects: Annotated[float, typer.Option(min=0.0, max=1.0,
        help="Share of the probed pixels drawn among object pixels (the rest anywhere in the bin).")] = 0.75,
    created: Annotated[str | None, typer.Option(
        help="ISO 8601 time recorded as the collection time (default: now); fix it for byte-identical files.")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the collection in --out.")] = False,
    gui: Annotated[bool, typer.Option("--gui", help="Show the simulator (one worker only).")] = False,
    backend: BackendOpt = "local",
    ray_address: RayAddressOpt = None,
    stage_dir: Annotated[Path | None, typer.Option(
        help="With an --out URL: this machine's folder for the files before their commit (default: one per "
             "URL under the cache).", file_okay=False)] = None,
    cache_dir: Annotated[Path | None, typer.Option(
        help="Cache for processed meshes (default $SUCTION_CACHE_DIR, else $XDG_CACHE_HOME/suction-toolkit, "
             "else ~/.cache/suction-toolkit).")] = None,
) -> None:  # fmt: skip
    """Collect pick attempts in a simulated bin whose suction outcomes come from a physical seal model."""
    # The simulator's modules load here, not for every command's start (``suction --help`` included).
    from sim_collect.collector import CollectConfig
    from sim_collect.collector import collect as run_collect
    from sim_collect.cup import CupConfig
    from sim_collect.probe import ProbeConfig
    from sim_collect.scene import SceneConfig
    from sim_collect.seal import SealParams
    from suction_data.errors import ConfigError

    remote, folder = None, Path(out_dir)
    if is_url(out_dir):
        from sim_collect.catalog import default_cache_dir

        remote, folder = out_dir, stage_dir or staging_folder(out_dir, cache_dir or default_cache_dir())
    elif stage_dir is not None:
        raise ConfigError("--stage-dir is the staging folder of an --out URL; --out is a local folder here")
    if folder.is_file():
        raise ConfigError(f"--out {folder} is a file, not a folder")
    config = CollectConfig(
        out=folder, remote=remote, picks=picks, objects=objects, seed=seed, workers=workers, policy=policy, camera=camera,
        rearrange_every=rearrange_every, scene=SceneConfig(objects=(min_objects, max_objects)),
        cup=replace(CupConfig(), diameter_mm=cup_diameter_mm, vacuum_kpa=vacuum_kpa,
                    seal=SealParams(surface=seal_surface)), created=created,
        resume=resume, gui=gui, cache_dir=cache_dir, probes=ProbeConfig(probe_points, probe_on_objects),
        backend=backend_of(backend, ray_address),
    )  # fmt: skip
    result = _with_bar("collecting", picks, lambda show: run_collect(config, progress=show))
    rate = "n/a" if result.success_rate is None else f"{result.success_rate:.1%}"
    outcomes = ", ".join(f"{k}={v}" for k, v in result.outcomes.most_common())
    kept = f" ({result.resumed_picks} kept from before)" if result.resumed_picks else ""
    kept += f" ({result.retried} Ray tasks retried after their worker died)" if result.retried else ""
    out.print(
        f"wrote {result.picks} attempts{kept} in {len(result.episodes)} episodes to {out_dir}: "
        f"success {rate}; outcomes {outcomes}",
        markup=False,
    )


def _with_bar(
    label: str, total: int | None, run: Callable[[Callable[[Progress], None]], CollectResult]
) -> CollectResult:
    # The bar starts with the first attempt, so that a bad option fails without a dead bar.
    bar = progress(TextColumn("{task.fields[rate]}"), TextColumn("{task.fields[speed]}"))
    task = bar.add_task(label, total=total, rate="success -", speed="- picks/s", start=False)

    def show(p: Progress) -> None:
        if not bar.live.is_started:
            bar.start()
            bar.start_task(task)
        rate = "-" if p.success_rate is None else f"{p.success_rate:.1%}"
        bar.update(task, total=p.total, completed=p.picks + p.unanswered, rate=f"success {rate}",
                   speed=f"{p.picks_per_s:.2f} picks/s")  # fmt: skip

    try:
        return run(show)
    finally:
        bar.stop()


def replay(
    episodes: Annotated[list[Path], typer.Argument(help="Recorded episode files, or folders of them.", exists=True)],
    out_dir: Annotated[Path, typer.Option("--out", help="Folder for the replayed episodes.", file_okay=False)],
    policy: Annotated[str, typer.Option(
        help=f"replay (choose what the recording chose) or a policy: {', '.join(POLICIES)}.")] = "replay",
    tolerance_px: Annotated[float, typer.Option(min=0.0,
        help="Answer a pick within this many pixels of the recorded one with the recorded outcome.")] = 0.0,
    seed: Annotated[int, typer.Option(help="Seed of the policy's choices.")] = 0,
    created: Annotated[str | None, typer.Option(
        help="ISO 8601 time recorded as the replay's time (default: now).")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the replay in --out.")] = False,
) -> None:  # fmt: skip
    """Play recorded episodes (simulated or real) back through the collector's loop with a policy."""
    from sim_collect.playback import replay as run_replay

    files = episode_files(episodes)
    result = _with_bar("replaying", None, lambda show: run_replay(
        files, out_dir, policy=policy, tolerance_px=tolerance_px, seed=seed, created=created, resume=resume,
        progress=show))  # fmt: skip
    rate = "n/a" if result.success_rate is None else f"{result.success_rate:.1%}"
    outcomes = ", ".join(f"{k}={v}" for k, v in result.outcomes.most_common()) or "-"
    unanswered = (
        f"; {result.unanswered} picks unanswered (farther than {tolerance_px:g} px from the recorded pick)"
        if result.unanswered
        else ""
    )
    out.print(
        f"replayed {result.picks} attempts of {len(files)} recordings into {len(result.episodes)} episodes "
        f"in {out_dir}: success {rate}; outcomes {outcomes}{unanswered}",
        markup=False,
    )
