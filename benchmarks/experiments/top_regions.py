"""How many of FRE-Net's best regions SGPA-Net should search (``DetectorConfig(top_regions=K)``):
K = 1 is the paper's two-step, and SGPA-Net over the whole bin is the ceiling; a finished run's
final networks, on the run's own final scenes.

    .venv/bin/python benchmarks/experiments/top_regions.py RUN [RUN ...] --out DIR [--k 1 3 6 12] [--picks N]
        [--objects seen unseen]

Every variant uses the run's last networks, its detector settings and the scenes of its final test
(seed ``FINAL_SEED``, ``loop.final_picks`` picks unless ``--picks``), so K is the only difference. Reruns
resume: finished evaluations are read back from DIR. Prints Markdown: success with its interval,
the failures by outcome, and the median decision time, per run and K; then where the picks lay in
FRE-Net's ranking: FRE-Net is rerun on each pick's frame, and the pick's region is the one whose
FRE score the pick recorded (its rank counts the regions FRE-Net scored higher).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from detector_options import evaluate as evaluate_settings

from suction_data.episode import read_episode
from suction_data.geometry import region_candidates
from suction_loop.evaluate import PolicyResult
from suction_loop.learn import last_trained_round


def fre_ranks(run: Path, episodes: Path) -> tuple[np.ndarray, np.ndarray]:
    """(rank of each pick's region in FRE-Net's order, held) over the picks that name a region."""
    from suction_train.detector import TwoStepDetector

    rd = last_trained_round(run)
    det = TwoStepDetector.from_runs(rd / "fre", rd / "sgpa")
    ranks, held = [], []
    for path in sorted(episodes.glob("*.mcap")):
        episode = read_episode(path)
        if episode.meta.bin_roi is None:  # the loop's episodes always carry one
            raise SystemExit(f"{path}: no bin_roi in its metadata, so its regions are unknown")
        regions = region_candidates(episode.meta.bin_roi)
        for a in episode.attempts:
            fre = a.action.scores.get("fre")
            if fre is not None:
                scores = det.score_regions(a.frame.rgb, a.frame.depth.metres(), regions)
                ranks.append(int((scores > fre + 1e-6).sum()))
                held.append(a.vacuum.held)
    return np.array(ranks), np.array(held, bool)


def evaluate(run: Path, out: Path, k: int, side: str, picks: int | None) -> PolicyResult:
    folder = out / run.name / f"top-{k}" / side
    return evaluate_settings(run, last_trained_round(run), folder, {"top_regions": k}, side, picks)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--k", type=int, nargs="+", default=[1, 3, 6, 12])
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
    print(
        "\n| run | K | objects | picks in FRE-Net's first region | in its first three | held in the first three | held elsewhere |"
    )
    print("|---|---|---|---|---|---|---|")
    for run in args.runs:
        for k in args.k:
            for side in args.objects:
                ranks, held = fre_ranks(run, args.out / run.name / f"top-{k}" / side / "episodes")
                top3 = ranks < 3
                elsewhere = held[~top3].mean() if (~top3).any() else float("nan")
                print(f"| {run.name} | {k} | {side} | {(ranks == 0).mean():.1%} | {top3.mean():.1%} | "
                      f"{held[top3].mean():.1%} | {elsewhere:.1%} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
