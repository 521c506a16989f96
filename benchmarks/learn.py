"""The self-supervised loop's results: success on seen and unseen objects after the budget, for
several seeds, the baselines, the time per stage and the wall time.

    .venv/bin/python benchmarks/learn.py --preset cpu --seeds 0 1 2 --out runs/bench-learn [--budget N]
        [--fre-label kernel-area|best-point|best-logit|good-fraction]

Each seed is a full `suction learn` run in OUT/seed-S (rerunning resumes them). Prints Markdown.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from pathlib import Path

from suction_data.dataset.fre import SCORED_LABELS
from suction_loop.config import learn_preset
from suction_loop.evaluate import wilson
from suction_loop.learn import learn, prepare_run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--budget", type=int)
    parser.add_argument("--final-picks", type=int)
    parser.add_argument("--fre-label", choices=SCORED_LABELS, help="the preset's FRE label otherwise")
    parser.add_argument("--out", type=Path, default=Path("runs/bench-learn"))
    args = parser.parse_args()
    pooled: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0])
    # Picks the detector made as a best guess (no good point anywhere), per policy and objects:
    # [best guesses, their successes, confident picks, their successes].
    guesses: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0, 0, 0])
    stage_seconds: dict[str, float] = defaultdict(float)
    walls = []
    print("| seed | policy | objects | success | 95 % CI |")
    print("|---|---|---|---|---|")
    for seed in args.seeds:
        run = args.out / f"seed-{seed}"
        sets = [f"loop.seed={seed}"]
        sets += [f"loop.budget={args.budget}"] if args.budget is not None else []
        sets += [f"loop.final_picks={args.final_picks}"] if args.final_picks is not None else []
        sets += [f'fre.label="{args.fre_label}"'] if args.fre_label is not None else []
        config = prepare_run(run, learn_preset(args.preset, sets))
        t0 = time.perf_counter()
        summary = learn(config, run)
        walls.append(time.perf_counter() - t0)
        for r in summary["rounds"]:
            for stage in ("collect", "build", "sgpa", "fre_data", "fre", "test"):
                stage_seconds[stage] += r[stage].get("seconds", 0.0)
        for f in summary["final"]:
            pooled[(f["policy"], f["objects"])][0] += f["successes"]
            pooled[(f["policy"], f["objects"])][1] += f["picks"]
            if f.get("best_guesses") is not None:  # None in results written before the field
                g, gs = f["best_guesses"], f["best_guess_successes"]
                for key, n in enumerate((g, gs, f["picks"] - g, f["successes"] - gs)):
                    guesses[(f["policy"], f["objects"])][key] += n
            lo, hi = f["ci95"]
            print(
                f"| {seed} | {f['policy']} | {f['objects']} | {f['success_rate']:.1%} | {lo:.1%} - {hi:.1%} |"
            )
    print("\n| pooled over seeds | objects | success | 95 % CI |\n|---|---|---|---|")
    for (policy, objects), (k, n) in pooled.items():
        lo, hi = wilson(k, n)
        print(f"| {policy} | {objects} | {k / max(n, 1):.1%} ({k}/{n}) | {lo:.1%} - {hi:.1%} |")
    print(
        "\n| pooled over seeds | objects | best guesses | their success | confident picks | their success |"
    )
    print("|---|---|---|---|---|---|")
    for (policy, objects), (g, gs, c, cs) in guesses.items():
        if g + c and policy in (
            "two-step",
            "first-region",
            "one-random-region",
            "random-region",
            "full-coverage",
        ):
            print(
                f"| {policy} | {objects} | {g / (g + c):.0%} ({g}) | {gs / max(g, 1):.0%} | {c} | {cs / max(c, 1):.0%} |"
            )
    print("\nseconds per stage, summed over rounds and seeds (resumed stages count their first run): "
          + ", ".join(f"{k} {v:.0f}" for k, v in stage_seconds.items()))  # fmt: skip
    print(f"wall time of this invocation per seed: {', '.join(f'{w / 60:.1f} min' for w in walls)}")


if __name__ == "__main__":
    main()
