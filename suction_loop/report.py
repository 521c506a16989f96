"""``suction report RUN``: the figures of the paper for one run, as PNGs and one Markdown page.

- success rate against picks, with the random floor (Figure 10);
- the final tests on seen and unseen objects (Figures 11 and 12);
- the method comparison (Figure 13) and the Table II analogue;
- the dataset's class balance over time, and the training curves.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from suction_loop.evaluate import PolicyResult, bar_chart, failures_markdown, results_markdown, table_ii
from suction_loop.files import SUMMARY, read_json
from suction_train.errors import TrainError


def _metrics(path: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()] if path.exists() else []


def load_summary(run: Path) -> dict[str, Any]:
    path = run / "summary.json"
    if not path.exists():
        raise TrainError(f"{run} has no summary.json: is it a finished `suction learn` run?")
    summary = read_json(path, SUMMARY)
    if not {"rounds", "final"} <= set(summary):
        raise TrainError(f"{path} is not a `suction learn` summary (no rounds and final results)")
    return summary



def _described(cfg: dict[str, Any]) -> dict[str, Any]:
    """What the report's heading names, from a summary's config: one table per concern, or the
    flat keys of a summary written before learn.toml version 18."""
    if "loop" in cfg:
        return {"preset": cfg["loop"]["preset"], "objects": cfg["collect"]["objects"], "seed": cfg["loop"]["seed"],
                "sgpa": cfg["sgpa"]["preset"], "fre": cfg["fre"]["preset"]}  # fmt: skip
    return {"preset": cfg["preset"], "objects": cfg["objects"], "seed": cfg["seed"], "sgpa": cfg["sgpa_preset"],
            "fre": cfg["fre_preset"]}  # fmt: skip


def write_report(run: str | Path) -> Path:
    """Write ``report/`` into a run folder; returns the Markdown page."""
    run = Path(run)
    summary = load_summary(run)
    out = run / "report"
    out.mkdir(exist_ok=True)
    rounds, final = summary["rounds"], [PolicyResult.from_json(d) for d in summary["final"]]
    floor = next((r for r in final if r.policy == "random"), None)

    # Figure 10: success against picks.
    fig, ax = plt.subplots(figsize=(6.5, 3.6), dpi=110)
    xs = [r["picks"] for r in rounds]
    ys = [100 * (r["test"]["success_rate"] or 0) for r in rounds]
    lo = [100 * r["test"]["ci95"][0] for r in rounds]
    hi = [100 * r["test"]["ci95"][1] for r in rounds]
    ax.plot(xs, ys, "o-", color="tab:green", label="two-step test after training")
    ax.fill_between(xs, lo, hi, color="tab:green", alpha=0.15, label="95 % CI")
    explore = [100 * r["collect"]["successes"] / max(r["collect"]["picks"], 1) for r in rounds]
    ax.plot(xs, explore, "s--", color="tab:blue", label="training picks (greedy + exploration)")
    if floor is not None and floor.success_rate is not None:
        ax.axhline(
            100 * floor.success_rate, color="tab:red", ls=":", label=f"random floor {floor.success_rate:.0%}"
        )
    ax.set_xlabel("training picks")
    ax.set_ylabel("suction success (%)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title("Success during learning (paper Figure 10)")
    fig.tight_layout()
    fig.savefig(out / "fig10_learning.png")
    plt.close(fig)

    two_step = [r for r in final if r.policy == "two-step"]
    bar_chart(two_step, out / "fig11_12_final.png", "Final test, seen and unseen (Figures 11, 12)")
    seen = [r for r in final if r.objects == two_step[0].objects] if two_step else final
    bar_chart(seen, out / "fig13_comparison.png", "Method comparison, same scenes (Figure 13)")

    # Class balance over time.
    fig, ax = plt.subplots(figsize=(6.5, 3.2), dpi=110)
    before = [100 * (r["build"]["class_balance"]["before_relabel"]["positive_fraction"] or 0) for r in rounds]
    after = [100 * (r["build"]["class_balance"]["after_relabel"]["positive_fraction"] or 0) for r in rounds]
    ax.plot(xs, before, "o-", label="held (vacuum signal)")
    ax.plot(xs, after, "s--", label="positive after gradient relabelling")
    ax.set_xlabel("training picks")
    ax.set_ylabel("positives in the dataset (%)")
    ax.legend(fontsize=8)
    ax.set_title("Class balance of the SGPA dataset")
    fig.tight_layout()
    fig.savefig(out / "class_balance.png")
    plt.close(fig)

    # Training curves of the last round, and validation AP per round.
    last = run / "rounds" / f"r{len(rounds):02d}"
    sgpa, fre = _metrics(last / "sgpa" / "metrics.jsonl"), _metrics(last / "fre" / "metrics.jsonl")
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2), dpi=110)
    if sgpa:
        axes[0].plot([m["epoch"] for m in sgpa], [m["train_loss"] for m in sgpa], label="train loss")
        axes[0].plot([m["epoch"] for m in sgpa], [m.get("val_loss") for m in sgpa], label="val loss")
        axes[0].plot(
            [m["epoch"] for m in sgpa], [m.get("val_average_precision") or 0 for m in sgpa], label="val AP"
        )
        axes[0].set_title("SGPA-Net, last round")
        axes[0].legend(fontsize=7)
    if fre:
        # The training loss (cross-entropy, squared error or a ranking loss, as the run's) and the
        # label of the validation frames' first-ranked regions, which every loss serves, on their
        # own axes.
        axes[1].plot([m["epoch"] for m in fre], [m["train_loss"] for m in fre], label="train loss")
        twin = axes[1].twinx()
        twin.plot([m["epoch"] for m in fre], [m.get("val_first_label") for m in fre], "C1",
                  label="val first region's label")  # fmt: skip
        twin.legend(fontsize=7, loc="upper center")
        axes[1].set_title("FRE-Net, last round")
        axes[1].legend(fontsize=7)
    axes[2].plot(
        xs,
        [(r["sgpa"]["best"] or {}).get("val_average_precision") or 0 for r in rounds],
        "o-",
        label="SGPA val AP",
    )
    axes[2].plot(
        xs, [(r["fre"]["best"] or {}).get("val_first_label") or 0 for r in rounds], "s--",
        label="FRE val first region's label",
    )
    axes[2].set_xlabel("training picks")
    axes[2].set_title("Kept epoch's validation per round")
    axes[2].legend(fontsize=7)
    for ax in axes[:2]:
        ax.set_xlabel("epoch")
    fig.tight_layout()
    fig.savefig(out / "training.png")
    plt.close(fig)

    cfg = _described(summary["config"])
    lines = [
        f"# Self-supervised suction learning: `{cfg['preset']}` run",
        "",
        f"{len(rounds)} rounds, {xs[-1] if xs else 0} training picks on `{cfg['objects']}` objects; "
        f"networks: SGPA `{cfg['sgpa']}` preset, FRE `{cfg['fre']}` preset; seed {cfg['seed']}. "
        "Everything below is computed from the run folder (`summary.json`, the episodes, `metrics.jsonl`).",
        "",
        "## Learning (Figure 10)",
        "",
        "![learning](fig10_learning.png)",
        "",
        "| round | training picks | greedy share | training-pick success | test picks | test success | 95 % CI | SGPA val AP | seconds (collect / SGPA / FRE labels / FRE / test) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    resumed = False
    for r in rounds:
        resumed |= any(r[k].get("unmeasured_runs") for k in ("collect", "sgpa", "fre_data", "fre", "test"))
        c, t = r["collect"], r["test"]
        share = c["greedy_picks"] / max(c["picks"], 1)
        ap = (r["sgpa"]["best"] or {}).get("val_average_precision")
        # "+": a run of the stage was killed too hard to record its time, so the figure is short.
        secs = " / ".join(
            f"{r[k].get('seconds', 0):.0f}{'+' if r[k].get('unmeasured_runs') else ''}"
            for k in ("collect", "sgpa", "fre_data", "fre", "test")
        )
        lines.append(
            f"| {r['round']} | {r['picks']} | {share:.0%} | {c['successes'] / max(c['picks'], 1):.1%} | {t['picks']} | "
            f"{(t['success_rate'] or 0):.1%} | {t['ci95'][0]:.1%} - {t['ci95'][1]:.1%} | {ap if ap is None else round(ap, 3)} | {secs} |"
        )
    if resumed:
        lines += ["", "Seconds marked + leave out a run of the stage that was killed before it could record its time."]
    lines += [
        "",
        "## Final tests (Figures 11, 12) and the comparison (Figure 13)",
        "",
        results_markdown(final),
        "",
        "![final](fig11_12_final.png) ![comparison](fig13_comparison.png)",
        "",
        "## Why picks failed",
        "",
        failures_markdown(final),
        "",
        "## Region detection (Table II analogue)",
        "",
        table_ii(final),
        "",
        "## Data and training",
        "",
        "![class balance](class_balance.png)",
        "",
        "![training](training.png)",
        "",
    ]
    page = out / "report.md"
    page.write_text("\n".join(lines))
    return page
