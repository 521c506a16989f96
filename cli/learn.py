"""``suction learn``, ``suction report``, ``suction evaluate``, ``suction detect``."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import TextColumn

from cli.console import TimeLeftColumn, err, out, progress
from cli.settings import BackendOpt, CameraOpt, ConfigOpt, RayAddressOpt, SetOpt, backend_of

PresetOpt = Annotated[str | None, typer.Option("--preset", help="paper, cpu, learned (cpu without hand-written rules), demo or smoke (default cpu).")]


def learn(
    out_dir: Annotated[
        Path, typer.Option("--out", help="Run folder; rerun the same command to resume.")
    ] = Path("runs/learn"),
    preset_name: PresetOpt = None,
    config_file: ConfigOpt = None,
    sets: SetOpt = None,
    seed: Annotated[int | None, typer.Option(help="Seed of the whole run, 0-999 (loop.seed).")] = None,
    budget: Annotated[int | None, typer.Option(help="Training picks in all (loop.budget).")] = None,
    camera: CameraOpt = None,
    workers: Annotated[int, typer.Option(
        min=1, max=64, help="Simulators side by side in each collection (the same picks with any number).")] = 1,
    backend: BackendOpt = "local",
    ray_address: RayAddressOpt = None,
) -> None:
    """The self-supervised loop: pick, build, train SGPA-Net and FRE-Net, test; then report.
    Every setting is a --set key (docs/config.md); a run's learn.toml reproduces it with --config.
    Where it runs (--workers, --backend) is not a setting: it changes no result."""
    from suction_loop.learn import learn as run_learn
    from suction_loop.settings_file import learn_config

    everyday = [f"loop.{k}={v}" for k, v in (("seed", seed), ("budget", budget)) if v is not None]
    everyday += [f"collect.camera={camera}"] if camera else []
    config = learn_config(preset_name, config_file, [*everyday, *(sets or [])])
    with progress(TextColumn("{task.fields[info]}"), TimeLeftColumn()) as bar:
        task = bar.add_task("starting", total=config.loop.budget, info="", left_s=None)
        summary = run_learn(config, out_dir, progress=loop_progress(bar, task, config.loop.round_picks),
                            backend=backend_of(backend, ray_address), workers=workers)  # fmt: skip
    for r in summary["final"]:
        rate = "no pick made" if not r["picks"] else f"{r['success_rate']:.1%} ({r['successes']}/{r['picks']})"
        out.print(f"{r['policy']:>17} on {r['objects']:<10} {rate}", markup=False)
    if empty := [f"{r['policy']} on {r['objects']}" for r in summary["final"] if not r["picks"]]:
        err.print(f"warning: no pick made in the final test by {', '.join(empty)} (every scene declined)", markup=False)
    out.print(f"report: {out_dir / 'report' / 'report.md'}", markup=False)


def loop_progress(bar: Any, task: Any, round_picks: int) -> Any:
    """The loop's ``progress`` callback drawn on ``bar``: picks over the whole budget, the stage,
    the success so far and the time left."""

    def show(stage: str, info: dict[str, Any]) -> None:
        if stage == "pick":
            done = (info["round"] - 1) * round_picks + info["done"]
            bar.update(task, completed=done, info=f"success {info['successes'] / max(info['done'], 1):.0%}")
        else:
            bar.update(task, description=stage, left_s=info.get("left_s"), left_at=time.monotonic())

    return show


def report(
    run: Annotated[Path, typer.Argument(help="A suction learn run folder.", exists=True, file_okay=False)],
) -> None:
    """Write the run's figures and Markdown page (report/report.md)."""
    from suction_loop.report import write_report

    out.print(str(write_report(run)), markup=False)


def evaluate(
    models: Annotated[
        list[Path] | None,
        typer.Option("--model", help="Run folders (an SGPA run, and an FRE run for two-step and first-region)."),
    ] = None,
    policy: Annotated[
        list[str] | None,
        typer.Option(
            "--policy",
            help="two-step, first-region (two-step without fallback), one-random-region, random-region, "
            "full-coverage, heuristic, random.",
        ),
    ] = None,
    objects: Annotated[str | None, typer.Option(help="seen, unseen, primitives, or a folder (collect.objects).")] = None,
    picks: Annotated[int, typer.Option(min=1, help="Test picks per policy and seed.")] = 50,
    seeds: Annotated[
        list[int] | None, typer.Option("--seeds", help="Test scene seeds (repeat the option).")
    ] = None,
    out_dir: Annotated[Path, typer.Option("--out", help="Where episodes and results go.")] = Path(
        "runs/evaluate"
    ),
    camera: CameraOpt = None,
    config_file: ConfigOpt = None,
    sets: SetOpt = None,
    point_frames: Annotated[int, typer.Option(
        min=0, max=10_000, help="Also score the SGPA run against the simulator's checks at every grid point of "
                                "this many frames per seed (AUC, chosen point, precision@10).")] = 0,
    backend: BackendOpt = "local",
    ray_address: RayAddressOpt = None,
) -> None:
    """Test policies in fresh scenes: success (Wilson 95 % CI), omission, timings, picks/hour.
    The detector's settings are --set detector.KEY and runtime.KEY (docs/config.md). Exits 1 when
    a policy made no pick at all."""
    from suction_loop.evaluate import NoPicksError, evaluate_policies
    from suction_loop.settings_file import detector_settings

    given = [f"collect.{k}={v}" for k, v in (("objects", objects), ("camera", camera)) if v]
    settings = detector_settings(config_file, [*(sets or []), *given])
    try:
        evaluate_policies(models or [], policy or ["two-step"], objects=settings.collect.objects, picks=picks,
                          seeds=seeds or [0], out=out_dir, settings=settings, point_frames=point_frames,
                          announce=lambda line: err.print(line, markup=False),
                          backend=backend_of(backend, ray_address))  # fmt: skip
    except NoPicksError:
        out.print((out_dir / "results.md").read_text(), markup=False)
        raise
    out.print((out_dir / "results.md").read_text(), markup=False)


def benchmark(
    runs: Annotated[list[Path], typer.Argument(help="suction learn run folders (one per training seed).", exists=True, file_okay=False)],
    suite_name: Annotated[str, typer.Option("--suite", help="smoke, demo or standard (docs/benchmark.md).")] = "demo",
    split: Annotated[str, typer.Option(help="test (reported figures only) or dev (for choosing anything).")] = "test",
    out_dir: Annotated[Path, typer.Option("--out", help="Where episodes and results go; rerun to resume.")] = Path(
        "runs/benchmark"
    ),
    curve: Annotated[
        bool, typer.Option("--learning-curve", help="Also each round's learned and default rows on dev scenes.")
    ] = False,
    backend: BackendOpt = "local",
    ray_address: RayAddressOpt = None,
) -> None:
    """The sealed benchmark: every row of the suite on each run's own scenes, seen, unseen and
    untuned objects, clean and noisy depth; writes benchmark.json, benchmark.md and success.png."""
    from suction_loop.benchmark import learning_curve, play

    announce = lambda line: err.print(line, markup=False)  # noqa: E731
    where = backend_of(backend, ray_address)
    doc = play(runs, suite_name, split, out_dir, announce=announce, backend=where)
    out.print((out_dir / "benchmark.md").read_text(), markup=False)
    if curve:
        learning_curve(runs, suite_name, out_dir, announce=announce, backend=where)
        out.print((out_dir / "curve" / "curve.md").read_text(), markup=False)
    if empty := [f"{x['row']} on {x['objects']}, {x['camera']}" for x in doc["summary"] if x["picks"] == 0]:
        err.print(f"warning: no pick made by {'; '.join(empty)}", markup=False)


def detect(
    rgb: Annotated[Path, typer.Option(help="Colour image (PNG/JPEG, any camera).", exists=True)],
    depth: Annotated[
        Path, typer.Option(help="Depth image: 16-bit PNG in mm, or .npy in metres.", exists=True)
    ],
    calib: Annotated[
        Path,
        typer.Option(
            help="JSON with fx, fy, cx, cy and roi (u0, v0, u1, v1); optionally extrinsics, floor_z and "
            "cup_diameter_mm (the cup the rules judge for).",
            exists=True,
        ),
    ],
    models: Annotated[list[Path], typer.Option("--model", help="The FRE and SGPA run folders.")],
    out_file: Annotated[Path, typer.Option("--out", help="Overlay image to write.")] = Path("detection.png"),
    config_file: ConfigOpt = None,
    sets: SetOpt = None,
) -> None:
    """Run the two-step detector on one frame from disk and draw the result."""
    from suction_loop.detect_file import detect_file
    from suction_loop.settings_file import detector_settings

    settings = detector_settings(config_file, sets or [])
    det, detector = detect_file(rgb, depth, calib, models, out_file, settings.detector, settings.runtime)
    info = {"pixel": det.pixel, "point": det.point, "normal": det.normal, "region_index": det.region_index,
            "fre_scores": [round(float(x), 4) for x in det.fre_scores], "cup_diameter_mm": detector.rules.cup_diameter_mm,
            "timings_ms": {k: round(v * 1e3, 1) for k, v in det.timings.items()}, "overlay": str(out_file)}  # fmt: skip
    out.print(json.dumps(info, indent=2), markup=False)
