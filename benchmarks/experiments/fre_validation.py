"""Does FRE-Net's validation pick the networks that carry over to new scenes? For rounds of a loop
run, FRE-Net is trained again on the round's frames with a validation episode of other bin
arrangements (the loop's ``fre.val = "episode"``), keeping every epoch; each epoch's validation
(MSE, and the label of its first-ranked regions) is then set against how it ranks regions in
scenes never trained on, measured as ``fre_transfer.py`` does (exact labels, no picks).

    .venv/bin/python benchmarks/experiments/fre_validation.py RUN --out DIR --rounds 5 6 [--seeds 0 1] [--frames 250]

The new-scene frames are the run's round tests (``fre_transfer.py --frames-from tests``), labelled by
each round's SGPA-Net and cached in DIR (the same cache file names, so ``fre_transfer.py``'s can
be reused). For each round it prints every epoch, then what each way of keeping an epoch gives on
the new scenes: the run's own FRE-Net (validation cut by attempt, least MSE), and on the episode
validation the least MSE (``fre.keep = "best"``), the best first-region label (``"best-region"``)
and the last epoch; and the rank correlation of each validation measure with the new-scene one
over all epochs and seeds. Prints Markdown.
"""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
from fre_transfer import exact_labels, paired_ci, ranking, test_frames

from suction_data.dataset import build_dataset
from suction_loop.config import from_toml
from suction_loop.learn import fre_round_data, round_train_config
from suction_train.checkpoint import CONFIG, WEIGHTS
from suction_train.scorer import SGPAScorer
from suction_train.train import train


def episode_data(run: Path, r: int, out: Path) -> tuple[Path, list[str]]:
    """Round ``r``'s FRE frames with a validation episode of other arrangements, labelled by its SGPA-Net."""
    ran = from_toml(run / "learn.toml")
    config = replace(ran, fre=replace(ran.fre, val="episode")).checked()
    folder = out / f"r{r:02d}" / "fre-data"
    episodes, cfg, held = fre_round_data(run, r, config)
    # Every time: a build adds only what the folder lacks, and so finishes one stopped part way.
    build_dataset(episodes, folder, cfg, scorer=SGPAScorer(run / "rounds" / f"r{r:02d}" / "sgpa"))
    return folder, [p.relative_to(run).as_posix() for p in held]


def epochs_of(run: Path, r: int, data: Path, out: Path, seed: int) -> list[tuple[dict, Path]]:
    """Train with ``seed`` and keep every epoch as a run folder of its own: (its metrics, folder)."""
    config = from_toml(run / "learn.toml")
    folder = out / f"r{r:02d}" / f"seed-{seed}"
    train_config = replace(round_train_config(config, run, r, "fre"), keep="last", seed=seed)
    while not (folder / "metrics.jsonl").exists() or len(_metrics(folder)) < train_config.epochs:
        train(data, folder, train_config, preset=config.fre.preset, stop_after=1)
        epoch = len(_metrics(folder))
        kept = folder / f"epoch-{epoch:02d}"
        kept.mkdir(exist_ok=True)
        for name in (CONFIG, WEIGHTS):
            shutil.copy2(folder / name, kept / name)
    return [(m, folder / f"epoch-{m['epoch']:02d}") for m in _metrics(folder)]


def _metrics(folder: Path) -> list[dict]:
    return [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines() if line.strip()]


def _mse(row: tuple) -> float:
    return row[1]["val_mse"]


def _first_region(row: tuple) -> tuple[float, float]:
    return row[1]["val_first_label"], -row[1]["val_mse"]


def spearman(a: list[float], b: list[float]) -> float:
    ra, rb = (np.argsort(np.argsort(x)).astype(float) for x in (a, b))
    return float(np.corrcoef(ra, rb)[0, 1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--rounds", type=int, nargs="+", required=True)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--frames", type=int, default=250, help="new-scene frames (round tests, in order)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for r in args.rounds:
        rd = args.run / "rounds" / f"r{r:02d}"
        frames = test_frames(args.run, "seen", args.frames, "tests")
        labels = exact_labels(args.run, rd, args.out, "tests-seen", frames)
        data, held = episode_data(args.run, r, args.out)
        own = ranking(rd / "fre", rd / "sgpa", args.run, frames, labels)
        print(f"\n### Round {r}: validation episode {', '.join(held) or '(none: by attempt)'}, "
              f"{len(frames)} new-scene frames (best {own['best']:.3f}, mean {own['mean']:.3f})\n")  # fmt: skip
        print("| seed | epoch | val MSE | val first / best label | new scenes: first label | gain |")
        print("|---|---|---|---|---|---|")
        rows = []
        for seed in args.seeds:
            for m, folder in epochs_of(args.run, r, data, args.out, seed):
                t = ranking(folder, rd / "sgpa", args.run, frames, labels)
                rows.append((seed, m, t))
                print(f"| {seed} | {m['epoch']} | {m['val_mse']:.4f} | {m['val_first_label']:.3f} / "
                      f"{m['val_best_label']:.3f} | {t['first']:.3f} | {t['gain']:.0%} |", flush=True)  # fmt: skip
        print(
            "\n| kept epoch | new scenes: first label, mean over seeds | gain | against the run's own (95 % CI) |"
        )
        print("|---|---|---|---|")
        ran = from_toml(args.run / "learn.toml")
        print(
            f"| the run's own ({ran.fre.val} validation, keep {ran.fre.keep}) | {own['first']:.3f} | {own['gain']:.0%} | |"
        )
        rules = {
            "episode validation, least MSE": lambda rs: min(rs, key=_mse),
            "episode validation, best first-region label": lambda rs: max(rs, key=_first_region),
            "last": lambda rs: rs[-1],
        }
        rng = np.random.default_rng(0)
        for name, pick in rules.items():
            chosen = [pick([x for x in rows if x[0] == s]) for s in args.seeds]
            per_frame = np.mean([c[2]["per_frame"] for c in chosen], axis=0)
            first = float(per_frame.mean())
            gain = (first - own["mean"]) / (own["best"] - own["mean"])
            d, lo, hi = paired_ci(own["per_frame"], per_frame, rng)
            epochs = ", ".join(str(c[1]["epoch"]) for c in chosen)
            print(
                f"| {name} (epochs {epochs}) | {first:.3f} | {gain:.0%} | {d:+.3f} ({lo:+.3f} to {hi:+.3f}) |"
            )
        new = [x[2]["first"] for x in rows]
        print(
            f"\nRank correlation with the new-scene first label over {len(rows)} epochs: "
            f"validation first-region label {spearman([x[1]['val_first_label'] for x in rows], new):+.2f}, "
            f"validation MSE (lower better) {spearman([-x[1]['val_mse'] for x in rows], new):+.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
