"""How the detector chooses its point: the kernel E alone (the paper) against the kernel's choice
moved to the centre of its smooth surface (``DetectorConfig(selection="surface-centre")``), with a
finished run's final networks, on the run's own final scenes.

    .venv/bin/python benchmarks/experiments/selection.py RUN [RUN ...] --out DIR [--picks 150]
        [--policies two-step full-coverage] [--selections kernel surface-centre]

Each RUN is a finished `suction learn` run; every (policy, selection) pair is tested on seen and
unseen objects in the scenes of the run's final test (seed ``FINAL_SEED``), so the selection is
the only difference. Reruns resume: finished evaluations are read back from DIR. Prints
Markdown: per run, and pooled over the runs, with the failures by outcome.

``--reuse-run`` takes the kernel rows from the run's own final test (the same networks, scenes
and detector), which halves the cost; run with the thread count the run had, since training's and
inference's float rounding varies with it.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter, defaultdict
from dataclasses import replace
from pathlib import Path

from suction_loop.config import from_toml
from suction_loop.evaluate import PolicyResult, evaluate_policy, make_eval_policy, wilson
from suction_loop.files import STATE, read_json
from suction_loop.learn import FINAL_SEED, last_trained_round, loop_cup
from suction_train.selection import SELECTIONS


def evaluate(
    run: Path, out: Path, policy: str, selection: str, picks: int, reuse: bool
) -> dict[str, PolicyResult]:
    config = from_toml(run / "learn.toml")
    if reuse and selection == "kernel":
        done = read_json(run / "state.json", STATE)["done"]
        own = {side: done.get(f"final.{side}.{policy}") for side in ("seen", "unseen")}
        if all(own.values()):
            return {side: PolicyResult.from_json(r) for side, r in own.items()}
    rd = last_trained_round(run)
    results = {}
    cup = loop_cup(config)
    for side, objects in (("seen", config.collect.objects), ("unseen", config.collect.unseen_objects)):
        folder = out / run.name / f"{policy}-{selection}" / side
        done = folder / "result.json"
        if done.exists():
            results[side] = PolicyResult.from_json(json.loads(done.read_text()))
            continue
        det = make_eval_policy(policy, rd / "sgpa", rd / "fre", replace(config.detector, selection=selection),
                               cup_diameter_mm=cup.diameter_mm)  # fmt: skip
        r = evaluate_policy(det, policy, objects=objects, picks=picks, seed=FINAL_SEED, out=folder / "episodes",
                            cup=cup)  # fmt: skip
        done.write_text(json.dumps(r.to_json(), indent=1, sort_keys=True))
        results[side] = r
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--picks", type=int, default=150)
    parser.add_argument("--policies", nargs="+", default=["two-step"])
    parser.add_argument("--selections", nargs="+", default=list(SELECTIONS))
    parser.add_argument("--reuse-run", action="store_true")
    args = parser.parse_args()
    unknown = set(args.selections) - set(SELECTIONS)
    if unknown:
        parser.error(f"unknown selections {sorted(unknown)}; known: {', '.join(SELECTIONS)}")
    pooled: dict[tuple[str, str, str], list[int]] = defaultdict(lambda: [0, 0])
    failures: dict[tuple[str, str, str], Counter[str]] = defaultdict(Counter)
    print("| run | policy | selection | objects | success | 95 % CI |")
    print("|---|---|---|---|---|---|")
    for run in args.runs:
        for policy in args.policies:
            for selection in args.selections:
                for side, r in evaluate(run, args.out, policy, selection, args.picks, args.reuse_run).items():
                    lo, hi = wilson(r.successes, r.picks)
                    print(f"| {run.name} | {policy} | {selection} | {side} | {r.successes}/{r.picks} "
                          f"({r.successes / r.picks:.1%}) | {lo:.1%} - {hi:.1%} |")  # fmt: skip
                    key = (policy, selection, side)
                    pooled[key][0] += r.successes
                    pooled[key][1] += r.picks
                    failures[key].update({k: v for k, v in r.outcomes.items() if k != "held"})
    print()
    print("Pooled over the runs:")
    print()
    print("| policy | selection | objects | success | 95 % CI | failures by outcome |")
    print("|---|---|---|---|---|---|")
    for (policy, selection, side), (s, n) in pooled.items():
        lo, hi = wilson(s, n)
        why = ", ".join(f"{k} {v}" for k, v in failures[(policy, selection, side)].most_common())
        print(f"| {policy} | {selection} | {side} | {s}/{n} ({s / n:.1%}) | {lo:.1%} - {hi:.1%} | {why} |")


if __name__ == "__main__":
    main()
