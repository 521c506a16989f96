"""What the FRE label should measure: retrain a finished run's last FRE-Net with each label setting
and test the two-step detector on the run's own final scenes, with the run's last SGPA-Net.

    .venv/bin/python benchmarks/experiments/fre_labels.py RUN --out DIR [--variants best-point:rules good-fraction:none ...]

RUN is a finished `suction learn` run. Each variant is LABEL[:RULES[:FRAMES][:dihedral]], LABEL one
of suction_data.dataset.fre.FRE_LABELS and RULES `rules` (the detector's floor and slope rules,
the default) or `none`. The FRE frames are the ones the run's last round labelled (the same
episodes, `suction_loop.learn.recent_episodes`), or with FRAMES the most recent FRAMES frames
instead of the run's `fre.max_frames`; the FRE training is the run's own preset, with `dihedral`
augmentation (`TrainConfig.augment`) when the variant ends so; and every variant
is tested on the same scenes (the run's final-test seed), so the FRE label is the only difference.
The variant `run` is the run's own last FRE-Net and final test. Reruns resume: finished
variants are read back from DIR. Prints Markdown.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
from pathlib import Path

from suction_data.dataset import build_dataset, read_manifest
from suction_loop.config import LearnConfig, from_toml
from suction_loop.evaluate import evaluate_policy, make_eval_policy, wilson
from suction_loop.learn import FINAL_SEED, build_config, last_trained_round, loop_cup, recent_episodes
from suction_loop.report import load_summary
from suction_train.config import preset
from suction_train.scorer import SGPAScorer
from suction_train.train import train


def run_variant(
    run: Path,
    out: Path,
    label: str,
    rules: bool,
    picks: int,
    frames: int | None = None,
    augment: str = "none",
) -> dict[str, dict]:
    config = from_toml(run / "learn.toml")
    rd = last_trained_round(run)
    build = dataclasses.replace(
        build_config(config), fre_label=label, fre_rules=config.detector.rules if rules else None
    )
    if not (out / "fre-data" / "manifest.json").exists():
        shutil.rmtree(out / "fre-data", ignore_errors=True)
        eps = recent_episodes(run, int(rd.name[1:]), frames or config.fre.max_frames)
        build_dataset(eps, out / "fre-data", build, scorer=SGPAScorer(rd / "sgpa"))
    if not (out / "fre" / "done").exists():
        fre_config = preset(config.fre.preset, "fre", epochs=config.fre.epochs, augment=augment)
        train(out / "fre-data", out / "fre", fre_config, preset=config.fre.preset)
        (out / "fre" / "done").write_text("")
    results_file = out / "results.json"
    results = json.loads(results_file.read_text()) if results_file.exists() else {}
    if "ranking" not in results:
        results["ranking"] = ranking(out / "fre-data", out / "fre", rd / "sgpa", config)
        results_file.write_text(json.dumps(results, indent=1, sort_keys=True))
    cup = loop_cup(config)
    for side, objects in (("seen", config.collect.objects), ("unseen", config.collect.unseen_objects)):
        if side not in results:
            policy = make_eval_policy("two-step", rd / "sgpa", out / "fre", config.detector,
                                      cup_diameter_mm=cup.diameter_mm)  # fmt: skip
            r = evaluate_policy(policy, "two-step", objects=objects, picks=picks, seed=FINAL_SEED,
                                out=out / "final" / side, cup=cup)  # fmt: skip
            results[side] = r.to_json()
            results_file.write_text(json.dumps(results, indent=1, sort_keys=True))
    return results


def run_itself(run: Path, out: Path) -> dict[str, dict]:
    """The run's own last FRE-Net and final test, as the row to compare with."""
    summary = load_summary(run)
    results: dict[str, dict] = {}
    objects = from_toml(run / "learn.toml").collect.objects
    for f in summary["final"]:
        if f["policy"] == "two-step":
            results["seen" if f["objects"] == objects else "unseen"] = f
    out.mkdir(parents=True, exist_ok=True)
    results_file = out / "results.json"
    saved = json.loads(results_file.read_text()) if results_file.exists() else {}
    if "ranking" not in saved:
        rd = run / "rounds" / f"r{len(summary['rounds']):02d}"
        saved["ranking"] = ranking(rd / "fre-data", rd / "fre", rd / "sgpa", from_toml(run / "learn.toml"))
        results_file.write_text(json.dumps(saved, indent=1, sort_keys=True))
    rd = run / "rounds" / f"r{len(summary['rounds']):02d}"
    built = read_manifest(rd / "fre-data")["build_config"]
    return {
        **results,
        "ranking": saved["ranking"],
        "label": built["fre_label"],
        "rules": built["fre_point_rules"],
    }


def ranking(fre_data: Path, fre_run: Path, sgpa_run: Path, config: LearnConfig) -> dict[str, float]:
    """How well FRE-Net learned its labels, on its validation frames: the mean label of the
    region it ranks first, of the best region, and of all regions (a random choice)."""
    import numpy as np
    import pyarrow.parquet as pq

    from suction_data.dataset.normalize import depth_to_metres
    from suction_data.geometry import PixelBox
    from suction_train.detector import TwoStepDetector

    det = TwoStepDetector.from_runs(
        fre_run, sgpa_run, config.detector, cup_diameter_mm=loop_cup(config).diameter_mm
    )
    chosen, best, mean = [], [], []
    table = pq.read_table(fre_data / "fre" / "val").to_pandas()
    for row in table.itertuples():
        h, w, u0, v0 = row.crop_height, row.crop_width, row.crop_u0, row.crop_v0
        rgb = np.frombuffer(row.rgb, np.uint8).reshape(h, w, 3)
        depth = depth_to_metres(np.frombuffer(row.depth, "<u2").reshape(h, w), "mm")
        regions = [PixelBox(r[0] - u0, r[1] - v0, r[2] - u0, r[3] - v0) for r in row.regions]
        labels = np.asarray(row.labels)
        chosen.append(labels[int(np.argmax(det.score_regions(rgb, depth, regions)))])
        best.append(labels.max())
        mean.append(labels.mean())
    return {"frames": len(table), "chosen": float(np.mean(chosen)), "best": float(np.mean(best)),
            "mean": float(np.mean(mean))}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument(
        "--variants",
        nargs="+",
        default=["run", "best-point:rules", "good-fraction:rules", "good-fraction:none"],
    )
    parser.add_argument("--picks", type=int, default=150)
    args = parser.parse_args()
    print(
        "| FRE label | geometric rules | seen: success (95 % CI) | unseen: success (95 % CI) | seen failures "
        "| val frames: label of FRE-Net's first region / best / mean |"
    )
    print("|---|---|---|---|---|---|")
    for variant in args.variants:
        if variant == "run":  # the run's own FRE-Net: the paper's label before this benchmark existed
            results = run_itself(args.run, args.out / "run")
            label, rules = f"{results['label']} (the run's own)", "rules" if results["rules"] else "none"
        else:
            parts = variant.split(":")
            label, rules, more = parts[0], parts[1] if len(parts) > 1 else "rules", parts[2:]
            augment, frames = "none", ""
            for part in more:
                if part == "dihedral":
                    augment = part
                elif part.isdigit():
                    frames = part
                else:
                    parser.error(f"variant {variant!r}: {part!r} is neither a frame count nor 'dihedral'")
            results = run_variant(
                args.run, args.out / variant.replace(":", "-"), label, rules != "none", args.picks,
                int(frames) if frames else None, augment,
            )  # fmt: skip
            if frames:
                label = f"{label}, {frames} frames"
            if augment != "none":
                label = f"{label}, {augment}"
        cells = []
        for side in ("seen", "unseen"):
            k, n = results[side]["successes"], results[side]["picks"]
            lo, hi = wilson(k, n)
            cells.append(f"{k / n:.1%} ({k}/{n}; {lo:.1%} - {hi:.1%})")
        failed = {k: v for k, v in results["seen"]["outcomes"].items() if k not in ("held", "success")}
        top = ", ".join(f"{k} {v}" for k, v in sorted(failed.items(), key=lambda kv: -kv[1])[:5])
        rk = results["ranking"]
        rank = f"{rk['chosen']:.3f} / {rk['best']:.3f} / {rk['mean']:.3f} ({rk['frames']} frames)"
        print(
            f"| {label} | {'on' if rules != 'none' else 'off'} | {cells[0]} | {cells[1]} | {top} | {rank} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
