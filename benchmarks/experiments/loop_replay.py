"""Does replaying the pretraining probes in every round keep a probe-pretrained SGPA-Net from
forgetting them while the loop fine-tunes it on picks? The same loop with and without
``loop.replay``, on development scenes only (the loop's own final tests). And is it the probes that
do it, or the replayed collection's own picks (an oracle's, nearly all held)?

    .venv/bin/python benchmarks/experiments/loop_replay.py --config LEARN_TOML --replay EPISODES
        --out DIR [--seeds 0 1 2] [--probe-weight 0.25] [--variants picks replay probes]

``--config``: a ``suction learn`` configuration that starts from pretrained networks
(``loop.init``), for example a run's ``learn.toml``. For each seed, ``suction learn --config
LEARN_TOML --set loop.seed=S`` into ``DIR/picks-sS`` (fine-tuned on the run's picks alone) and
the same with ``--set loop.replay=EPISODES --set sgpa.probe_weight=W`` into ``DIR/replay-sS``,
and with ``--set loop.replay_picks=false`` as well (the replayed episodes' probes without their
picks) into ``DIR/probes-sS``; a finished run is read back, an unfinished one resumes. The pretrained pair itself (``loop.init``,
no loop) plays the same final tests into ``DIR/pretrained`` (the final tests' scenes do not depend
on the seed). Writes ``DIR/loop-replay.json`` (each
run's round tests and final tests, with the CPU model) and prints Markdown: the final two-step
tests pooled over the seeds, with Wilson's 95 % interval over picks (narrower than it should be:
picks within an arrangement are not independent), and each seed's round tests.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from machine import cpu_model

from suction_loop.config import from_toml
from suction_loop.evaluate import PolicyResult, wilson
from suction_loop.learn import final_test, init_networks

VARIANTS = ("picks", "replay", "probes")


def run(variant: str, seed: int, args: argparse.Namespace) -> dict:
    out = args.out / f"{variant}-s{seed}"
    if not (out / "summary.json").is_file():
        sets = ["--set", f"loop.seed={seed}"]
        if variant in ("replay", "probes"):
            sets += ["--set", f"loop.replay={args.replay}", "--set", f"sgpa.probe_weight={args.probe_weight}"]
        if variant == "probes":
            sets += ["--set", "loop.replay_picks=false"]
        suction = Path(sys.executable).parent / "suction"
        subprocess.run(
            [str(suction), "learn", "--config", str(args.config), *sets, "--out", str(out)], check=True
        )
    summary = json.loads((out / "summary.json").read_text())
    finals = {(r["policy"], r["objects"]): r for r in summary["final"]}
    return {
        "variant": variant, "seed": seed, "run": str(out),
        "rounds": [[x["test"]["successes"], x["test"]["picks"]] for x in summary["rounds"]],
        "final": {f"{p} {o}": [r["successes"], r["picks"], r["outcomes"]] for (p, o), r in finals.items()},
    }  # fmt: skip


def pretrained(args: argparse.Namespace) -> dict:
    """The final tests of ``loop.init``'s networks, as a run's last round would play them."""
    config = from_toml(args.config)
    final = {}
    for objects in (config.collect.objects, config.collect.unseen_objects):
        out = args.out / "pretrained" / objects
        done = out / "result.json"
        if not done.is_file():
            result = final_test(
                config, str(init_networks(config)), str(out / "episodes"), "two-step", objects
            )
            out.mkdir(parents=True, exist_ok=True)
            done.write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
        r = PolicyResult.from_json(json.loads(done.read_text()))
        key = "seen" if objects == config.collect.objects else "unseen"
        final[f"two-step {key}"] = [r.successes, r.picks, r.outcomes]
    return {
        "variant": "pretrained",
        "seed": None,
        "run": str(args.out / "pretrained"),
        "rounds": [],
        "final": final,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", type=Path, required=True)
    ap.add_argument("--replay", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--probe-weight", type=float, default=0.25)
    ap.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    args = ap.parse_args()
    runs = [pretrained(args), *(run(v, s, args) for s in args.seeds for v in args.variants)]
    doc = {"cpu": cpu_model(), "args": {k: str(v) for k, v in vars(args).items()}, "runs": runs}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "loop-replay.json").write_text(json.dumps(doc, indent=1) + "\n")
    print(f"{doc['cpu']}; seeds {args.seeds}\n")
    print("| variant | final test | picks | success (95 % CI) | per seed |")
    print("|---|---|---|---|---|")
    for variant in ("pretrained", *args.variants):
        mine = [r for r in runs if r["variant"] == variant]
        for test in ("two-step seen", "two-step unseen"):
            held = sum(r["final"][test][0] for r in mine)
            picks = sum(r["final"][test][1] for r in mine)
            lo, hi = wilson(held, picks)
            seeds = ", ".join(f"{r['final'][test][0]}/{r['final'][test][1]}" for r in mine)
            print(f"| {variant} | {test} | {picks} | {held / picks:.1%} ({lo:.1%} - {hi:.1%}) | {seeds} |")
    print("\n| variant | seed | round tests (held / picks) |")
    print("|---|---|---|")
    for r in runs[1:]:
        print(f"| {r['variant']} | {r['seed']} | " + ", ".join(f"{h}/{n}" for h, n in r["rounds"]) + " |")


if __name__ == "__main__":
    main()
