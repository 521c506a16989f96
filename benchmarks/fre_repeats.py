"""How many FRE frames repeat the one before them byte for byte, and what leaving them out saves.

A pick that fails its seal or wrench checks never touches the bin, so on a camera without noise
the next frame is the one before it (``BuildConfig.fre_skip_repeats``, ``[fre] repeats`` in
``learn.toml``). For each policy and camera this collects ``--picks`` picks (seen objects, a new
arrangement every ``--rearrange-every``), counts the frames that repeat the previous one, and, with
``--sgpa RUN``, builds the FRE frames twice, keeping and leaving out the repeats, each labelled by
that SGPA run, and times the builds (one process, alternating, medians of ``--repeats``).

    .venv/bin/python benchmarks/fre_repeats.py [--picks 100] [--policies random,heuristic]
        [--cameras d435-overhead,d435-overhead-noisy] [--sgpa RUN] [--repeats 3] [--out FILE]

Prints Markdown and, with ``--out``, writes JSON beside the CPU model.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

from machine import cpu_model

from sim_collect.collector import CollectConfig, collect
from suction_data.dataset import BuildConfig, build_dataset
from suction_data.episode import read_episode
from suction_data.episode.summary import frame_digest

CREATED = "2026-01-01T00:00:00+00:00"


def repeats_of(episodes: list[Path]) -> tuple[int, int, Counter[str]]:
    """(frames, repeats, the outcomes of the picks whose next frame repeated their own)."""
    frames = repeats = 0
    before: Counter[str] = Counter()
    for path in episodes:
        previous, outcome = None, None
        for attempt in read_episode(path).attempts:
            digest = frame_digest(attempt)
            frames += 1
            if digest == previous:
                repeats += 1
                before[str(outcome)] += 1
            previous, outcome = digest, attempt.sim.outcome if attempt.sim is not None else None
    return frames, repeats, before


def _timed_build(episodes: list[Path], root: Path, skip: bool, scorer: Any) -> float:
    out = Path(tempfile.mkdtemp(dir=root)) / "fre"
    config = BuildConfig(split_by="attempt", fre_skip_repeats=skip)
    t0 = time.perf_counter()
    build_dataset(episodes, out, config, scorer=scorer)
    seconds = time.perf_counter() - t0
    shutil.rmtree(out.parent)
    return seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--picks", type=int, default=100)
    ap.add_argument("--policies", default="random,heuristic")
    ap.add_argument("--cameras", default="d435-overhead,d435-overhead-noisy")
    ap.add_argument("--rearrange-every", type=int, default=25)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--sgpa", type=Path, help="an SGPA training run to label the FRE frames with")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    scorer = None
    if args.sgpa is not None:
        from suction_train.scorer import SGPAScorer

        scorer = SGPAScorer(args.sgpa)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for camera in args.cameras.split(","):
            for policy in args.policies.split(","):
                folder = root / f"{camera}-{policy}"
                result = collect(CollectConfig(out=folder, picks=args.picks, objects="seen", seed=args.seed,
                                               policy=policy, camera=camera, rearrange_every=args.rearrange_every,
                                               created=CREATED))  # fmt: skip
                frames, repeats, before = repeats_of(result.episodes)
                row: dict[str, Any] = {"camera": camera, "policy": policy, "frames": frames, "repeats": repeats,
                                       "held": result.successes, "after": dict(before.most_common())}  # fmt: skip
                if scorer is not None:
                    keep, skip = [], []
                    for _ in range(args.repeats):
                        keep.append(_timed_build(result.episodes, root, False, scorer))
                        skip.append(_timed_build(result.episodes, root, True, scorer))
                    row |= {"build_keep_s": statistics.median(keep), "build_skip_s": statistics.median(skip),
                            "runs_keep_s": keep, "runs_skip_s": skip}  # fmt: skip
                rows.append(row)
                print(json.dumps(row), flush=True)
    print(f"\n{cpu_model()}; {args.picks} picks per row, medians of {args.repeats}\n")
    print("| camera | policy | frames | held | repeats | share | picks before a repeat | build s, kept | build s, "
          "left out | ratio |\n|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        after = ", ".join(f"{k} {v}" for k, v in list(r["after"].items())[:4]) or "-"
        timing = "- | - | -"
        if "build_keep_s" in r:
            timing = f"{r['build_keep_s']:.1f} | {r['build_skip_s']:.1f} | {r['build_skip_s'] / r['build_keep_s']:.2f}x"
        print(f"| {r['camera']} | {r['policy']} | {r['frames']} | {r['held']} | {r['repeats']} | "
              f"{r['repeats'] / max(r['frames'], 1):.1%} | {after} | {timing} |")
    if args.out:
        doc = {"cpu": cpu_model(), "args": vars(args) | {"out": str(args.out), "sgpa": str(args.sgpa)}, "rows": rows}
        args.out.write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
