"""What the FRE label should measure: retrain a finished run's last FRE-Net with each label setting
and test the two-step detector on the run's own final scenes, with the run's last SGPA-Net.

    .venv/bin/python benchmarks/fre_labels.py RUN --out DIR [--variants best-point:rules good-fraction:none ...]

RUN is a finished `suction learn` run. Each variant is LABEL:RULES, LABEL one of
suction_data.dataset.fre.FRE_LABELS and RULES `rules` (the detector's floor and slope rules, the
default) or `none`. The FRE frames are the ones the run's last round labelled (the same episodes,
`suction_loop.learn.recent_episodes`), the FRE training is the run's own preset, and every variant
is tested on the same scenes (the run's final-test seed), so the FRE label is the only difference.
Reruns resume: finished variants are read back from DIR. Prints Markdown.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
from pathlib import Path

from suction_data.dataset import build_dataset
from suction_loop.config import from_toml
from suction_loop.evaluate import evaluate_policy, make_eval_policy, wilson
from suction_loop.learn import DATASET_CONFIG, FINAL_SEED, recent_episodes
from suction_train.config import preset
from suction_train.scorer import SGPAScorer
from suction_train.train import train


def run_variant(run: Path, out: Path, label: str, rules: bool, picks: int) -> dict[str, dict]:
    config = from_toml(run / "learn.toml")
    last = max(int(p.name[1:]) for p in (run / "rounds").iterdir() if (p / "fre").exists())
    rd = run / "rounds" / f"r{last:02d}"
    build = dataclasses.replace(DATASET_CONFIG, fre_label=label, fre_point_rules=rules)
    if not (out / "fre-data" / "manifest.json").exists():
        shutil.rmtree(out / "fre-data", ignore_errors=True)
        eps = recent_episodes(run, last, config.fre_max_frames)
        build_dataset(eps, out / "fre-data", build, scorer=SGPAScorer(rd / "sgpa"))
    if not (out / "fre" / "done").exists():
        fre_config = preset(config.fre_preset, "fre", epochs=config.fre_epochs)
        train(out / "fre-data", out / "fre", fre_config, preset=config.fre_preset)
        (out / "fre" / "done").write_text("")
    results_file = out / "results.json"
    results = json.loads(results_file.read_text()) if results_file.exists() else {}
    for side, objects in (("seen", config.objects), ("unseen", config.unseen_objects)):
        if side not in results:
            policy = make_eval_policy("two-step", rd / "sgpa", out / "fre")
            r = evaluate_policy(policy, "two-step", objects=objects, picks=picks, seed=FINAL_SEED,
                                out=out / "final" / side)  # fmt: skip
            results[side] = r.to_json()
            results_file.write_text(json.dumps(results, indent=1, sort_keys=True))
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument(
        "--variants", nargs="+", default=["best-point:rules", "good-fraction:rules", "good-fraction:none"]
    )
    parser.add_argument("--picks", type=int, default=150)
    args = parser.parse_args()
    print(
        "| FRE label | geometric rules | seen: success (95 % CI) | unseen: success (95 % CI) | seen failures |"
    )
    print("|---|---|---|---|---|")
    for variant in args.variants:
        label, _, rules = variant.partition(":")
        results = run_variant(
            args.run, args.out / variant.replace(":", "-"), label, rules != "none", args.picks
        )
        cells = []
        for side in ("seen", "unseen"):
            k, n = results[side]["successes"], results[side]["picks"]
            lo, hi = wilson(k, n)
            cells.append(f"{k / n:.1%} ({k}/{n}; {lo:.1%} - {hi:.1%})")
        failed = {k: v for k, v in results["seen"]["outcomes"].items() if k not in ("held", "success")}
        top = ", ".join(f"{k} {v}" for k, v in sorted(failed.items(), key=lambda kv: -kv[1])[:4])
        print(
            f"| {label} | {'on' if rules != 'none' else 'off'} | {cells[0]} | {cells[1]} | {top} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
