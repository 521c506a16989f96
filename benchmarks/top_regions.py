"""How many of FRE-Net's best regions SGPA-Net should search (``TwoStepDetector(top_regions=K)``):
K = 1 is the paper's two-step, and SGPA-Net over the whole bin is the ceiling; a finished run's
final networks, on the run's own final scenes.

    .venv/bin/python benchmarks/top_regions.py RUN [RUN ...] --out DIR [--k 1 2 3] [--picks N]
        [--objects seen unseen]

Every variant uses the run's last networks, its detector settings and the scenes of its final test
(seed ``FINAL_SEED``, ``final_picks`` picks unless ``--picks``), so K is the only difference. Reruns
resume: finished evaluations are read back from DIR. Prints Markdown: success with its interval,
the failures by outcome, and the median decision time, per run and K.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from suction_loop.config import from_toml
from suction_loop.evaluate import PolicyResult, evaluate_policy, make_eval_policy
from suction_loop.learn import FINAL_SEED


def evaluate(run: Path, out: Path, k: int, side: str, picks: int | None) -> PolicyResult:
    config = from_toml(run / "learn.toml")
    folder = out / run.name / f"top-{k}" / side
    done = folder / "result.json"
    if done.exists():
        return PolicyResult.from_json(json.loads(done.read_text()))
    last = max(
        int(p.name[1:]) for p in (run / "rounds").iterdir() if (p / "fre" / "model.safetensors").exists()
    )
    rd = run / "rounds" / f"r{last:02d}"
    det = make_eval_policy("two-step", rd / "sgpa", rd / "fre", **config.detector_kw(), top_regions=k)
    objects = config.objects if side == "seen" else config.unseen_objects
    result = evaluate_policy(det, "two-step", objects=objects, picks=picks or config.final_picks,
                             seed=FINAL_SEED, out=folder / "episodes")  # fmt: skip
    done.write_text(json.dumps(result.to_json(), indent=1, sort_keys=True))
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--k", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--picks", type=int)
    parser.add_argument("--objects", nargs="+", default=["seen", "unseen"], choices=["seen", "unseen"])
    args = parser.parse_args()
    print("| run | K | objects | success | 95 % CI | failures | decision ms (median) |")
    print("|---|---|---|---|---|---|---|")
    for run in args.runs:
        for k in args.k:
            for side in args.objects:
                r = evaluate(run, args.out, k, side, args.picks)
                lo, hi = r.ci95
                fails = ", ".join(f"{o} {n}" for o, n in sorted(r.outcomes.items()) if o != "held")
                ms = r.decision_ms.get("total", {}).get("median")
                print(f"| {run.name} | {k} | {side} | {r.success_rate:.1%} ({r.successes}/{r.picks}) | "
                      f"{lo:.1%} - {hi:.1%} | {fails} | {ms:.0f} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
