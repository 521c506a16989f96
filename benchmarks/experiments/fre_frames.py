"""Which frames should FRE-Net learn from? For rounds of a loop run, FRE-Net is trained again on
the round's frames chosen in other ways, and each is scored on scenes never trained on, as
``fre_transfer.py`` does (the exact label of the region it ranks first; no picks).

    .venv/bin/python benchmarks/experiments/fre_frames.py RUN --out DIR --rounds 5 [--variants recent spread all]
        [--seeds 0 1] [--frames 250] [--picks 150]

Variants, each labelled by the round's SGPA-Net with the run's FRE build settings:
- ``recent``: the newest episodes, up to ``fre.max_frames`` frames (``fre.frames = "recent"``);
- ``spread``: the same number of frames spread over every episode so far (``fre.frames =
  "spread"``: every Nth attempt of each, ``BuildConfig.fre_frame_every``), so they show every bin
  arrangement of the run;
- ``all``: every frame of every episode (the paper's; labelling and training cost grow with it).

The run's own choice (its ``fre.frames``) is its own data, and for seed 0 its own FRE-Net (the
loop trains with seed 0); other seeds train on that data again. Every variant is validated as
the run was (``fre.val``).

The new-scene frames are the run's round tests, labelled by each round's SGPA-Net and cached in
DIR under ``fre_transfer.py``'s names. For each variant it prints the frames, arrangements
(episodes) and seconds of labelling, and per training seed and averaged over seeds the label of
FRE-Net's first region against the best and mean region's; then each variant against
``recent`` on the same frames with a 95 % bootstrap interval. With ``--picks N``, each FRE-Net
also picks N times with the round's SGPA-Net in the final test's scenes on seen objects (the
loop's detector settings), and the successes are pooled over seeds. Prints Markdown.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from fre_transfer import exact_labels, paired_ci, ranking, test_frames

from suction_data.dataset import build_dataset, read_manifest
from suction_loop.config import from_toml
from suction_loop.evaluate import evaluate_policy, make_eval_policy, wilson
from suction_loop.learn import FINAL_SEED, fre_round_data, loop_cup, round_train_config
from suction_train.scorer import SGPAScorer
from suction_train.train import train

VARIANTS = ("recent", "spread", "all")


def variant_data(run: Path, r: int, variant: str, out: Path) -> tuple[Path, int, int, float]:
    """(FRE data folder, frames, episodes, labelling seconds) of round ``r`` chosen as ``variant``,
    with the run's validation (``fre.val``) as the loop builds it."""
    ran = from_toml(run / "learn.toml")
    if ran.fre.warm_epochs is not None:
        raise SystemExit(
            "the run warm-starts FRE-Net from the previous round's, which trained on its own frames"
        )
    if variant == ran.fre.frames:
        folder = run / "rounds" / f"r{r:02d}" / "fre-data"
        return folder, *_counts(folder), _state_seconds(run, f"r{r:02d}.fre-data")
    config = (
        replace(ran, fre=replace(ran.fre, max_frames=None, frames="recent"))
        if variant == "all"
        else replace(ran, fre=replace(ran.fre, frames=variant))
    )
    episodes, cfg, _ = fre_round_data(run, r, config)
    folder = out / f"r{r:02d}" / variant / "fre-data"
    t0 = time.perf_counter()
    # Every time: a build adds only what the folder lacks, and so finishes one stopped part way.
    build_dataset(episodes, folder, cfg, scorer=SGPAScorer(run / "rounds" / f"r{r:02d}" / "sgpa"))
    return folder, *_counts(folder), time.perf_counter() - t0


def _state_seconds(run: Path, stage: str) -> float:
    return float(json.loads((run / "state.json").read_text())["done"][stage].get("seconds", float("nan")))


def _counts(folder: Path) -> tuple[int, int]:
    counts = read_manifest(folder)["counts"]
    return sum(s["fre_frames"] for s in counts["per_split"].values()), counts["episodes"]


def trained(
    run: Path, r: int, variant: str, data: Path, out: Path, seed: int, init: str | None = None,
    loss: str | None = None,
) -> Path:
    """FRE-Net trained on ``data`` with the run's settings and training ``seed`` (resumes); with
    ``init``, started as ``LearnConfig.fre.init`` says instead of as the run's were; with ``loss``,
    trained with that ``TrainConfig.fre_loss``."""
    ran = from_toml(run / "learn.toml")
    config = ran if init is None else replace(ran, fre=replace(ran.fre, init=init)).checked()
    own_loss = round_train_config(ran, run, r, "fre").fre_loss
    if variant == ran.fre.frames and seed == 0 and config.fre.init == ran.fre.init and loss in (None, own_loss):
        return run / "rounds" / f"r{r:02d}" / "fre"
    name = variant if init is None else f"{variant}-{init}"
    if loss not in (None, own_loss):
        name += f"-{loss}"
    folder = out / f"r{r:02d}" / name / f"seed-{seed}"
    settings = replace(round_train_config(config, run, r, "fre"), seed=seed)
    if loss is not None:
        settings = replace(settings, fre_loss=loss)  # type: ignore[arg-type]  # argparse's choices
    train(data, folder, settings, preset=config.fre.preset)
    return folder


def picks(run: Path, r: int, fre: Path, out: Path, n: int) -> tuple[int, int]:
    """(successes, picks) of the two-step with ``fre`` and round ``r``'s SGPA-Net, ``n`` picks on
    seen objects in the final test's scenes (resumes)."""
    config = from_toml(run / "learn.toml")
    sgpa = run / "rounds" / f"r{r:02d}" / "sgpa"
    cup = loop_cup(config)
    policy = make_eval_policy("two-step", sgpa, fre, config.detector, cup_diameter_mm=cup.diameter_mm)
    result = evaluate_policy(policy, "two-step", objects=config.collect.objects, picks=n, seed=FINAL_SEED,
                             out=out, cup=cup)  # fmt: skip
    return result.successes, result.picks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--rounds", type=int, nargs="+", required=True)
    parser.add_argument("--variants", nargs="+", choices=VARIANTS, default=["recent", "spread"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--frames", type=int, default=250, help="new-scene frames (round tests, in order)")
    parser.add_argument("--picks", type=int, default=0, help="final-test picks per FRE-Net (0: none)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    for r in args.rounds:
        rd = args.run / "rounds" / f"r{r:02d}"
        frames = test_frames(args.run, "seen", args.frames, "tests")
        labels = exact_labels(args.run, rd, args.out, "tests-seen", frames)
        print(f"\n### Round {r}: {len(frames)} new-scene frames\n")
        print("| frames chosen | FRE frames | episodes | labelling s | seed | first / best / mean label | gain "
              "| final-test picks held (95 % CI) |")  # fmt: skip
        print("|---|---|---|---|---|---|---|---|")
        best, mean = float(labels.max(axis=1).mean()), float(labels.mean(axis=1).mean())
        per_variant: dict[str, np.ndarray] = {}
        for variant in args.variants:
            data, n, episodes, seconds = variant_data(args.run, r, variant, args.out)
            per_seed, held = [], [0, 0]
            for seed in args.seeds:
                fre = trained(args.run, r, variant, data, args.out, seed)
                t = ranking(fre, rd / "sgpa", args.run, frames, labels)
                per_seed.append(t["per_frame"])
                cell = ""
                if args.picks:
                    k, m = picks(
                        args.run, r, fre, args.out / f"r{r:02d}" / variant / f"picks-{seed}", args.picks
                    )
                    held = [held[0] + k, held[1] + m]
                    cell = _rate(k, m)
                print(f"| {variant} | {n} | {episodes} | {seconds:.0f} | {seed} | {t['first']:.3f} / {t['best']:.3f} / "
                      f"{t['mean']:.3f} | {t['gain']:.0%} | {cell} |", flush=True)  # fmt: skip
            per_variant[variant] = np.mean(per_seed, axis=0)
            first = float(per_variant[variant].mean())
            pooled = _rate(*held) if args.picks else ""
            print(f"| {variant} | {n} | {episodes} | | mean of {len(args.seeds)} | {first:.3f} / {best:.3f} / "
                  f"{mean:.3f} | {(first - mean) / (best - mean) if best > mean else float('nan'):.0%} | {pooled} |", flush=True)  # fmt: skip
        base = args.variants[0]
        for variant in args.variants[1:]:
            d, lo, hi = paired_ci(per_variant[base], per_variant[variant], rng)
            print(f"\nRound {r}, {variant} against {base}, first-region label averaged over seeds: "
                  f"{d:+.3f} (95 % CI {lo:+.3f} to {hi:+.3f})", flush=True)  # fmt: skip


def _rate(k: int, n: int) -> str:
    lo, hi = wilson(k, n)
    return f"{k}/{n} = {k / n:.1%} ({lo:.1%}-{hi:.1%})"


if __name__ == "__main__":
    main()
