"""``suction learn``, ``suction report``, ``suction evaluate``, ``suction detect``."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import TextColumn

from cli.console import TimeLeftColumn, err, out, progress

#: Detector options that ``suction evaluate`` and ``suction detect`` share.
MaxCoveredEdge = Annotated[
    float,
    typer.Option(
        help="Points on a face bordered by something above it for more than this share of its outline "
        "are never picked (it runs on under its neighbours); 0 turns it off."
    ),
]
RegionFallback = Annotated[
    bool,
    typer.Option(
        help="A region without a good point hands over to the next; --no-region-fallback commits to the "
        "first region, as the paper's detector (its best guess there, or a blind pick at its centre)."
    ),
]


def learn(
    out_dir: Annotated[
        Path, typer.Option("--out", help="Run folder; rerun the same command to resume.")
    ] = Path("runs/learn"),
    preset_name: Annotated[
        str | None, typer.Option("--preset", help="paper, cpu, demo or smoke (default cpu).")
    ] = None,
    config_file: Annotated[
        Path | None, typer.Option("--config", help="A learn.toml to reproduce.", exists=True)
    ] = None,
    budget: Annotated[int | None, typer.Option(help="Training picks in all.")] = None,
    round_picks: Annotated[int | None, typer.Option(help="Picks between trainings.")] = None,
    test_picks: Annotated[int | None, typer.Option(help="Greedy test picks after each training.")] = None,
    final_picks: Annotated[
        int | None, typer.Option(help="Final test picks per policy and object set.")
    ] = None,
    target: Annotated[
        float | None, typer.Option(help="Stop when a round's test reaches this success rate.")
    ] = None,
    objects: Annotated[
        str | None, typer.Option(help="Training objects: seen, primitives, or a folder.")
    ] = None,
    unseen_objects: Annotated[
        str | None,
        typer.Option(help="Objects of the final unseen test: unseen, primitives-unseen, or a folder."),
    ] = None,
    seed: Annotated[int | None, typer.Option(help="Seed of the whole run (0-999).")] = None,
    schedule: Annotated[str | None, typer.Option(help="Equation (1): intended or printed.")] = None,
    fre_label: Annotated[
        str | None,
        typer.Option(help="What FRE labels measure: best-point (default), best-logit, kernel-area or good-fraction."),
    ] = None,
    selection: Annotated[
        str | None,
        typer.Option(
            help="The detector's point among the good ones: surface-centre (default; may leave the "
            "region for its surface's centre), surface-centre-in-region, or kernel (the paper's)."
        ),
    ] = None,
    sgpa_warm_epochs: Annotated[
        int | None,
        typer.Option(
            help="Warm start: each round's SGPA-Net after the first starts from the previous round's and "
            "trains this many epochs (default: from scratch every round)."
        ),
    ] = None,
    fre_warm_epochs: Annotated[
        int | None, typer.Option(help="The same warm start for FRE-Net (default: from scratch every round).")
    ] = None,
    fre_init: Annotated[
        str | None,
        typer.Option(
            help="Where each round's FRE-Net starts: scratch (default; the preset's own start, random weights "
            "for cpu) or sgpa (the round's SGPA-Net: all but its output layer, whose two logits become their "
            "difference; with --fre-warm-epochs, round 1 only)."
        ),
    ] = None,
    top_regions: Annotated[
        int | None,
        typer.Option(help="Two-step: SGPA-Net searches FRE-Net's best K regions (1-12; default 1, the paper's)."),
    ] = None,
    fre_augment: Annotated[
        str | None,
        typer.Option(help="FRE-Net's training augmentation: none (default, the paper's), dihedral (flips, quarter turns), colour or dihedral+colour."),
    ] = None,
    sgpa_augment: Annotated[
        str | None,
        typer.Option(
            help="SGPA-Net's training augmentation: colour (default; a random hue turn, saturation and "
            "brightness per patch), none (the paper's), dihedral, or dihedral+colour."
        ),
    ] = None,
    fre_val: Annotated[
        str | None,
        typer.Option(
            help="FRE-Net's validation frames: attempt (default; from its training episodes) or episode "
            "(a further episode: other bin arrangements)."
        ),
    ] = None,
    fre_keep: Annotated[
        str | None,
        typer.Option(
            help="FRE-Net's kept epoch: best (least validation MSE, default), best-region (best label of its "
            "first-ranked validation regions) or last."
        ),
    ] = None,
    fre_frames: Annotated[
        str | None,
        typer.Option(
            help="FRE-Net's frames: recent (default; every frame of the newest episodes) or spread (every "
            "Nth frame of every episode so far, within the same frame budget)."
        ),
    ] = None,
    max_obstacle: Annotated[
        float | None,
        typer.Option(
            help="The detector's clearance rule: points with anything more than this (mm) higher within "
            "the cup's reach are never picked (default 10; 0 turns it off)."
        ),
    ] = None,
    max_ring_gap: Annotated[
        float | None,
        typer.Option(
            help="The detector's curvature rule on the depth at the cup's lip: points where the lip would "
            "stand more than this (mm, past the depth's noise) from flat are never picked (default 1.5; 0: off)."
        ),
    ] = None,
    ring_pits: Annotated[
        bool | None,
        typer.Option(
            help="That rule also reads each lip sample's third-deepest pixel, for pits two pixels across "
            "(default on)."
        ),
    ] = None,
    max_covered_edge: Annotated[
        float | None,
        typer.Option(
            help="The detector's rule on covered faces: points on a face bordered by something above it for "
            "more than this share of its outline are never picked (default 0.4; 0 turns it off)."
        ),
    ] = None,
    seal_surface: Annotated[
        str | None,
        typer.Option(
            help="What the simulated lip is probed on: visual (default; the objects as rendered) or "
            "collision (their collision shapes, as runs before the option were judged)."
        ),
    ] = None,
) -> None:
    """The self-supervised loop: pick, build, train SGPA-Net and FRE-Net, test; then report."""
    from suction_loop.config import learn_preset
    from suction_loop.learn import learn as run_learn
    from suction_loop.learn import prepare_run
    from suction_train.errors import TrainError

    overrides = dict(budget=budget, round_picks=round_picks, test_picks=test_picks, final_picks=final_picks,
                     target_success=target, objects=objects, unseen_objects=unseen_objects, seed=seed,
                     schedule=schedule, fre_label=fre_label, selection=selection,
                     sgpa_warm_epochs=sgpa_warm_epochs, fre_warm_epochs=fre_warm_epochs, fre_init=fre_init,
                     top_regions=top_regions, fre_augment=fre_augment, sgpa_augment=sgpa_augment, fre_val=fre_val,
                     fre_keep=fre_keep, fre_frames=fre_frames, max_obstacle_mm=max_obstacle or None,
                     max_ring_gap_mm=max_ring_gap or None, ring_pits=ring_pits, seal_surface=seal_surface,
                     max_covered_edge=max_covered_edge or None)  # fmt: skip
    config = None
    if config_file is None:
        config = learn_preset(preset_name or "cpu", **overrides)
        if max_obstacle == 0:
            config = replace(config, max_obstacle_mm=None)
        if max_ring_gap == 0:
            config = replace(config, max_ring_gap_mm=None)
        if max_covered_edge == 0:
            config = replace(config, max_covered_edge=None)
    else:
        given = [k for k, v in overrides.items() if v is not None] + (["preset"] if preset_name is not None else [])
        given += ["max_obstacle_mm"] if max_obstacle == 0 else []
        given += ["max_ring_gap_mm"] if max_ring_gap == 0 else []
        given += ["max_covered_edge"] if max_covered_edge == 0 else []
        if given:
            # Silently ignoring them would run something other than what the command line says.
            raise TrainError(
                f"--config reproduces its file as it is; it takes no other settings (given: {', '.join(given)}): "
                "edit a copy of the file instead"
            )
    config = prepare_run(out_dir, config, config_file)
    with progress(TextColumn("{task.fields[info]}"), TimeLeftColumn()) as bar:
        task = bar.add_task("starting", total=config.budget, info="", left_s=None)
        picks_before = {"n": 0, "round": 0}

        def show(stage: str, info: dict[str, Any]) -> None:
            if stage == "pick":
                if info["round"] != picks_before["round"]:
                    picks_before.update(round=info["round"], n=(info["round"] - 1) * config.round_picks)
                rate = info["successes"] / max(info["done"], 1)
                bar.update(task, completed=picks_before["n"] + info["done"], info=f"success {rate:.0%}")
            else:
                bar.update(task, description=stage, left_s=info.get("left_s"), left_at=time.monotonic())

        summary = run_learn(config, out_dir, progress=show)
    final = {(r["policy"], r["objects"]): r for r in summary["final"]}
    for (policy, objects), r in final.items():
        out.print(
            f"{policy:>14} on {objects:<10} {(r['success_rate'] or 0):.1%} ({r['successes']}/{r['picks']})",
            markup=False,
        )
    out.print(f"report: {out_dir / 'report' / 'report.md'}", markup=False)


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
    objects: Annotated[str, typer.Option(help="seen, unseen, primitives, or a folder.")] = "seen",
    picks: Annotated[int, typer.Option(min=1, help="Test picks per policy and seed.")] = 50,
    seeds: Annotated[
        list[int] | None, typer.Option("--seeds", help="Test scene seeds (repeat the option).")
    ] = None,
    out_dir: Annotated[Path, typer.Option("--out", help="Where episodes and results go.")] = Path(
        "runs/evaluate"
    ),
    compile: Annotated[
        bool, typer.Option(help="torch.compile the networks (10-20 s once, then faster picks; VGG-16).")
    ] = False,
    best_guess: Annotated[
        bool,
        typer.Option(
            help="When no point looks good: pick the most probable one anyway (as the loop does), "
            "or decline, which ends the arrangement so that the next pick sees a fresh one."
        ),
    ] = True,
    selection: Annotated[
        str,
        typer.Option(
            help="The point among the good ones: surface-centre (default; may leave the region for "
            "its surface's centre), surface-centre-in-region, or kernel (the paper's)."
        ),
    ] = "surface-centre",
    max_slope: Annotated[
        float,
        typer.Option(help="The slope rule: points steeper than this (degrees) are never picked."),
    ] = 40.0,
    max_planarity: Annotated[
        float,
        typer.Option(
            help="The curvature rule: points where the cup's lip would stand more than this (mm) from "
            "flat are never picked; 0 turns it off."
        ),
    ] = 1.0,
    max_obstacle: Annotated[
        float,
        typer.Option(
            help="The clearance rule: points with anything more than this (mm) higher within the cup's "
            "reach (its radius plus 4 mm) are never picked; 0 turns it off."
        ),
    ] = 10.0,
    max_ring_gap: Annotated[
        float,
        typer.Option(
            help="The curvature rule on the depth at the lip's circle (grooves the other rule smooths "
            "away): points where it stands more than this (mm, past the depth's noise) from flat are never "
            "picked; 0 turns it off."
        ),
    ] = 1.5,
    ring_pits: Annotated[
        bool, typer.Option(help="That rule also reads each lip sample's third-deepest pixel (pits two pixels across).")
    ] = True,
    max_covered_edge: MaxCoveredEdge = 0.4,
    region_fallback: RegionFallback = True,
    top_regions: Annotated[
        int,
        typer.Option(help="Two-step: SGPA-Net searches FRE-Net's best K regions, 1-12 (1: the paper's)."),
    ] = 1,
    seal_surface: Annotated[
        str,
        typer.Option(
            help="What the simulated lip is probed on: visual (the objects as rendered) or collision "
            "(their collision shapes, as evaluations before the option were judged)."
        ),
    ] = "visual",
) -> None:
    """Test policies in fresh scenes: success (Wilson 95 % CI), omission, timings, picks/hour."""
    from suction_loop.evaluate import (
        episodes_folder,
        evaluate_policy,
        make_eval_policy,
        with_saved_results,
        write_results,
    )
    from suction_train.checkpoint import model_runs
    from suction_train.errors import TrainError

    runs = model_runs(models or [])
    results = []
    for name in policy or ["two-step"]:
        for seed in seeds or [0]:
            pol = make_eval_policy(
                name, runs.get("sgpa"), runs.get("fre"), compile=compile, best_guess=best_guess,
                selection=selection, max_slope_deg=max_slope, max_planarity_mm=max_planarity or None,
                max_obstacle_mm=max_obstacle or None, max_ring_gap_mm=max_ring_gap or None,
                ring_pits=ring_pits, top_regions=top_regions, max_covered_edge=max_covered_edge or None,
                region_fallback=region_fallback,
            )  # fmt: skip
            err.print(f"evaluating {name} on {objects}, seed {seed}", markup=False)
            results.append(
                evaluate_policy(
                    pol,
                    name,
                    objects=objects,
                    picks=picks,
                    seed=seed,
                    out=episodes_folder(out_dir, name, objects, seed),
                    seal_surface=seal_surface,
                )
            )
    if not results:
        raise TrainError("nothing to evaluate")
    results = with_saved_results(results, out_dir)
    sets = sorted({r.objects for r in results})
    write_results(results, out_dir, f"Evaluation on {', '.join(sets)}")
    out.print((out_dir / "results.md").read_text(), markup=False)


def detect(
    rgb: Annotated[Path, typer.Option(help="Colour image (PNG/JPEG, any camera).", exists=True)],
    depth: Annotated[
        Path, typer.Option(help="Depth image: 16-bit PNG in mm, or .npy in metres.", exists=True)
    ],
    calib: Annotated[
        Path, typer.Option(help="JSON with fx, fy, cx, cy and roi (a list u0, v0, u1, v1).", exists=True)
    ],
    models: Annotated[list[Path], typer.Option("--model", help="The FRE and SGPA run folders.")],
    out_file: Annotated[Path, typer.Option("--out", help="Overlay image to write.")] = Path("detection.png"),
    selection: Annotated[
        str, typer.Option(help="The point among the good ones: surface-centre, surface-centre-in-region or kernel.")
    ] = "surface-centre",
    max_slope: Annotated[float, typer.Option(help="The slope rule, degrees.")] = 40.0,
    max_planarity: Annotated[
        float,
        typer.Option(
            help="The curvature rule: the lip's largest predicted gap, mm (1.0 for a cup that conforms to 1.5: "
            "the estimate runs low); 0 turns it off."
        ),
    ] = 1.0,
    max_obstacle: Annotated[
        float, typer.Option(help="The clearance rule: the highest obstacle within the cup's reach, mm; 0: off.")
    ] = 10.0,
    max_ring_gap: Annotated[
        float,
        typer.Option(help="The curvature rule on the depth at the lip's circle, mm past the depth's noise; 0: off."),
    ] = 1.5,
    ring_pits: Annotated[
        bool, typer.Option(help="That rule also reads each lip sample's third-deepest pixel (pits two pixels across).")
    ] = True,
    max_covered_edge: MaxCoveredEdge = 0.4,
    region_fallback: RegionFallback = True,
    top_regions: Annotated[
        int,
        typer.Option(help="Two-step: SGPA-Net searches FRE-Net's best K regions, 1-12 (1: the paper's)."),
    ] = 1,
) -> None:
    """Run the two-step detector on one frame from disk and draw the result."""
    from suction_loop.detect_file import detect_file

    det = detect_file(rgb, depth, calib, models, out_file, selection=selection, max_slope_deg=max_slope,
                      max_planarity_mm=max_planarity or None, max_obstacle_mm=max_obstacle or None,
                      max_ring_gap_mm=max_ring_gap or None, ring_pits=ring_pits, top_regions=top_regions,
                      max_covered_edge=max_covered_edge or None, region_fallback=region_fallback)  # fmt: skip
    info = {"pixel": det.pixel, "point": det.point, "normal": det.normal, "region_index": det.region_index,
            "fre_scores": [round(float(x), 4) for x in det.fre_scores], "timings_ms": {k: round(v * 1e3, 1) for k, v in det.timings.items()},
            "overlay": str(out_file)}  # fmt: skip
    out.print(json.dumps(info, indent=2), markup=False)
