"""SGPA-Net retrained on a finished run's data with another training augmentation, in real picks.

    .venv/bin/python benchmarks/experiments/sgpa_augment.py RUN --out DIR [--augment colour ...]
        [--detector KEY=VALUE,...] [--objects seen unseen] [--picks N]

For each augmentation (``TrainConfig.augment``) SGPA-Net is trained as the run's last round
trained it (``round_train_config``: its preset, epochs, class weights and kept epoch, on the run's
whole dataset, which is what that round trained on), with only the augmentation changed, into
``DIR/RUN/sgpa-AUG``. Then the two-step detector with the round's FRE-Net and each SGPA-Net,
the round's own (``run``) first, plays the scenes of the run's final test (seed ``FINAL_SEED``,
``loop.final_picks`` picks unless ``--picks``). The detector's settings are the run's
(``LearnConfig.detector``), changed by ``--detector`` (``detector_options.py``'s variant
syntax, without a name or a mode): every row is scored under the same rules. FRE-Net is the round's, whose
labels the round's SGPA-Net made: this measures SGPA-Net's part alone. Reruns resume: finished
trainings and evaluations are read back. Prints Markdown.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, cast

from detector_options import apply_variant, parse_variant, round_folder

from suction_data.settings import to_table
from suction_loop.config import from_toml
from suction_loop.evaluate import PolicyResult, evaluate_policy, make_eval_policy
from suction_loop.learn import FINAL_SEED, loop_cup, round_train_config
from suction_train.config import AUGMENTS
from suction_train.train import train


def retrain(run: Path, r: int, augment: str, out: Path) -> float:
    """Train SGPA-Net as round ``r`` of ``run`` did, with ``augment``; the seconds it took (0 when
    already trained)."""
    if (out / "model.safetensors").exists() and (out / "result.json").exists():
        return 0.0
    config = from_toml(run / "learn.toml")
    cfg = replace(round_train_config(config, run, r, "sgpa"), augment=cast(Any, augment))
    t0 = time.perf_counter()
    train(run / "dataset", out, cfg, preset=config.sgpa.preset)
    (out / "result.json").write_text(json.dumps({"augment": augment, "seconds": time.perf_counter() - t0}))
    return time.perf_counter() - t0


def play(
    run: Path, rd: Path, sgpa: Path, kw: dict[str, Any], side: str, picks: int | None, folder: Path
) -> PolicyResult:
    """The two-step detector with ``rd``'s FRE-Net and ``sgpa`` in the run's final ``side`` scenes."""
    done = folder / "result.json"
    if done.exists():
        return PolicyResult.from_json(json.loads(done.read_text()))
    config = from_toml(run / "learn.toml")
    _, settings = apply_variant(config.detector, kw)
    cup = loop_cup(config)
    det = make_eval_policy("two-step", sgpa, rd / "fre", settings, cup_diameter_mm=cup.diameter_mm)
    objects = config.collect.objects if side == "seen" else config.collect.unseen_objects
    result = evaluate_policy(det, "two-step", objects=objects, picks=picks or config.loop.final_picks,
                             seed=FINAL_SEED, out=folder / "episodes", cup=cup)  # fmt: skip
    (folder / "settings.json").write_text(
        json.dumps({"sgpa": str(sgpa), **to_table(settings)}, indent=1, sort_keys=True)
    )
    done.write_text(json.dumps(result.to_json(), indent=1, sort_keys=True))
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    # "none" too: a run whose SGPA-Net trained with colour (the default since learn.toml version 14)
    # has its baseline in a retraining without it.
    parser.add_argument("--augment", nargs="+", default=["colour"], choices=AUGMENTS)
    parser.add_argument("--detector", default="", help="KEY=VALUE,... over the run's detector settings")
    parser.add_argument("--objects", nargs="+", default=["seen", "unseen"], choices=["seen", "unseen"])
    parser.add_argument("--picks", type=int)
    args = parser.parse_args()
    _, kw = parse_variant(f"detector:{args.detector}")
    if "mode" in kw:
        parser.error("--detector: the mode is the two-step's here")
    apply_variant(from_toml(args.run / "learn.toml").detector, kw)  # a bad key fails before any training
    rd = round_folder(args.run, None)
    r = int(rd.name[1:])
    base = args.out / args.run.name
    models = {"run": rd / "sgpa"}
    seconds = {}
    for augment in args.augment:
        models[augment] = base / f"sgpa-{augment}"
        seconds[augment] = retrain(args.run, r, augment, models[augment])
    tag = "-".join(f"{k}={v}" for k, v in sorted(kw.items())) or "run-settings"
    print(f"{args.run} round {rd.name}; detector: {tag}\n")
    print("| SGPA-Net | objects | success | 95 % CI | failures | training s |")
    print("|---|---|---|---|---|---|")
    for name, sgpa in models.items():
        for side in args.objects:
            res = play(args.run, rd, sgpa, kw, side, args.picks, base / tag / name / side)
            lo, hi = res.ci95
            fails = ", ".join(f"{o} {n}" for o, n in sorted(res.outcomes.items()) if o != "held")
            took = f"{seconds[name]:.0f}" if seconds.get(name) else "-"
            print(f"| {name} | {side} | {res.success_rate:.1%} ({res.successes}/{res.picks}) | "
                  f"{lo:.1%} - {hi:.1%} | {fails} | {took} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
