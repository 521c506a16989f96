"""Write ``docs/results.md`` from the result files of finished ``suction learn`` runs and
``suction benchmark`` folders.

    .venv/bin/python benchmarks/results_page.py --add NAME RUN_FOLDER [--command "suction learn ..."]
    .venv/bin/python benchmarks/results_page.py --add-benchmark NAME OUT [--command "suction benchmark ..."]
    .venv/bin/python benchmarks/results_page.py            # render docs/results.md again

``--add`` copies the run's ``summary.json`` into ``docs/results/NAME.json``, ``--add-benchmark``
a benchmark's summary into ``docs/results/benchmark-NAME.json`` (and draws its figure into
``docs/figures/``), each with the command, commit, CPU and date it was run under; the page is
then made from every such file, so what it shows is what the runs wrote and it cannot drift from
them. Every row is shown, the baselines that beat the method included.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from datetime import date
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from machine import cpu_model  # noqa: E402

from suction_loop.benchmark import (  # noqa: E402
    curve_figure,
    curve_table,
    figure,
    read_benchmark,
    summarise,
    summarise_points,
    summary_tables,
)
from suction_loop.evaluate import PolicyResult, results_markdown  # noqa: E402
from suction_loop.files import CURVE, SUMMARY, read_json  # noqa: E402

RESULTS = ROOT / "docs" / "results"
PAGE = ROOT / "docs" / "results.md"
FIGURES = ROOT / "docs" / "figures"


def commit() -> str:
    done = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    return done.stdout.strip() or "unknown"


def add(name: str, run: Path, command: str, made_at: str | None = None) -> Path:
    summary = read_json(run / "summary.json", SUMMARY)
    doc = {"name": name, "command": command, "commit": made_at or commit(), "cpu": cpu_model(), "date": date.today().isoformat(),
           "summary": summary}  # fmt: skip
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / f"{name}.json"
    out.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    return out


def add_benchmark(name: str, out: Path, command: str, made_at: str | None = None) -> Path:
    bench = read_benchmark(out)
    doc: dict[str, Any] = {"name": name, "command": command, "commit": made_at or commit(), "cpu": cpu_model(),
                           "date": date.today().isoformat(),
                           "benchmark": {**{k: bench[k] for k in ("suite", "split", "runs")},
                                         "summary": summarise(bench["results"]),
                                         "points_summary": summarise_points(bench.get("points") or [])}}  # fmt: skip
    curve = out / "curve" / "curve.json"
    if curve.is_file():
        c = read_json(curve, CURVE)
        doc["curve"] = {k: c[k] for k in ("suite", "objects", "runs", "summary")}
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"benchmark-{name}.json"
    path.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    FIGURES.mkdir(parents=True, exist_ok=True)
    figure(doc["benchmark"], FIGURES / f"benchmark-{name}.png")
    if "curve" in doc:
        curve_figure(doc["curve"], FIGURES / f"benchmark-{name}-curve.png")
    return path


#: Presets whose detector has no hand-written rule: how runs recorded before ``trained_rules``
#: (loop files 1.5) are told apart.
RULE_FREE = ("paper", "learned")


def trained_rules(run: dict) -> list[str] | None:
    """The hand-written rules a benchmark's run trained with (its greedy picks'), from its record,
    or by its preset for records that predate ``trained_rules`` (None: a preset that had them)."""
    if "trained_rules" in run:
        return list(run["trained_rules"])
    return [] if run.get("preset") in RULE_FREE else None


def trained_how(runs: list[dict]) -> list[str]:
    """What the ``learned`` and ``paper`` rows of these runs are: networks trained with the rules
    on, taken away for the row, or networks that picked without them all along."""
    with_rules = [r["name"] for r in runs if trained_rules(r) != []]
    if not with_rules:
        return ["These runs trained without hand-written rules (their greedy picks' detector had none):",
                "their greedy picks were the networks' own, and their `default` row, their own detector, is",
                "their `learned` row."]
    which = "These runs were" if len(with_rules) == len(runs) else f"Runs {', '.join(with_rules)} were"
    return [f"{which} trained with the geometric rules on: their `learned` and `paper` rows are the same",
            "networks with the rules taken away, not networks trained without them."]


#: The rows the page's overview shows: what learning adds (the networks alone, the paper's as
#: printed), against the rules and a baseline without networks.
OVERVIEW_ROWS = ("learned", "paper", "default", "rules-only", "heuristic")


def overview(docs: list[dict]) -> list[str]:
    """One table of the sealed benchmarks' main rows, success per object set, so that the
    sections below need not be read to compare them; each cell is the section's own figure."""
    benchmarks = [d for d in docs if "benchmark" in d]
    if not benchmarks:
        return []
    objects = list(dict.fromkeys(o for d in benchmarks for o in d["benchmark"]["suite"]["objects"]))
    lines = ["## Overview of the sealed benchmarks", "",
             "Success on the test scenes (picks in brackets, pooled over the runs); every row, interval and",
             "failure is in the benchmark's section below. `learned` and `paper`: the networks without",
             "hand-written rules; `default`: the run's own detector; `rules-only`: its rules without SGPA-Net.", "",
             f"| benchmark | runs | camera | row | {' | '.join(objects)} |",
             "|---|---|---|---|" + "---|" * len(objects)]  # fmt: skip
    for doc in benchmarks:
        b = doc["benchmark"]
        n = len(b["runs"])
        runs = ", ".join(sorted({r["preset"] for r in b["runs"]})) + f", {n} seed{'s' if n != 1 else ''}"
        if beyond := sorted({x for r in b["runs"] for x in r.get("beyond_picks", [])}):
            runs += f" (+ {', '.join(beyond)})"
        cells = {(x["camera"], x["row"], x["objects"]): x for x in b["summary"]}
        trained = {r["trained_camera"] for r in b["runs"]}
        for camera in b["suite"]["cameras"]:
            seen_by = f"{camera} (trained on it)" if trained == {camera} else camera
            for row in (r for r in OVERVIEW_ROWS if r in b["suite"]["rows"]):
                got = [cells.get((camera, row, o)) for o in objects]
                text = [f"{x['success_rate']:.1%} ({x['picks']})" if x and x["picks"] else "no pick" if x else "-"
                        for x in got]  # fmt: skip
                lines.append(f"| {doc['name']} | {runs} | {seen_by} | {row} | {' | '.join(text)} |")
    return [*lines, ""]


def render_benchmark(doc: dict) -> list[str]:
    b = doc["benchmark"]
    return [
        f"## Sealed benchmark: {doc['name']}",
        "",
        f"Command: `{doc['command']}`; commit `{doc['commit']}`, {doc['cpu']}, {doc['date']}.",
        "",
        *summary_tables(b, level=3),
        "",
        *trained_how(b["runs"]),
        "Decision times are those of the benchmark's machine beside other jobs; the detector's speed",
        "is measured in [benchmarks.md](benchmarks.md).",
        "",
        f"![success by row](figures/benchmark-{doc['name']}.png)",
        "",
        *([*curve_table(doc["curve"]), "", f"![learning curve](figures/benchmark-{doc['name']}-curve.png)", ""]
          if "curve" in doc else []),
    ]


def render() -> str:
    lines = [
        "# Results",
        "",
        "Generated by `benchmarks/results_page.py` from the files in `docs/results/` (each a run's",
        "`summary.json`, with the command, commit and CPU it ran on); do not edit by hand. Every row of",
        "each run's final test is here, the baselines that match or beat the method included.",
        "",
        "The sealed benchmark's sections come first: its test scenes are played by nothing else, and",
        "no default was chosen on them ([benchmark.md](benchmark.md)). A run's own final tests replay",
        "its fixed development scenes (seed 10,000), on which the detector's defaults were chosen.",
        "",
        "The default detector (presets `cpu` and `demo`) is the two-step detector with the geometric",
        "rules: on development scenes with clean depth it holds more picks than the same networks without",
        "them (the `default` and `learned` rows of each learning curve below). On the noisy camera it makes",
        "no pick at all (its rows say so): there the networks alone are the toolkit's answer (`--preset",
        "learned`, [learn.md](learn.md#presets)).",
        "",
    ]
    docs = [json.loads(p.read_text()) for p in sorted(RESULTS.glob("*.json"))]
    if not docs:
        lines.append("No run has been added yet (`--add NAME RUN`).")
    lines += overview(docs)
    for doc in (d for d in docs if "benchmark" in d):
        lines += render_benchmark(doc)
    for doc in (d for d in docs if "summary" in d):
        s = doc["summary"]
        rounds = s["rounds"]
        lines += [
            f"## {doc['name']}",
            "",
            f"Command: `{doc['command']}`; commit `{doc['commit']}`, {doc['cpu']}, {doc['date']}.",
            "",
            "Learning curve (each round's greedy test in scenes never trained on):",
            "",
            "| round | training picks | test success | 95 % CI |",
            "|---|---|---|---|",
        ]
        for r in rounds:
            t = r["test"]
            lines.append(f"| {r['round']} | {r['picks']} | {(t['success_rate'] or 0):.1%} | "
                         f"{t['ci95'][0]:.1%} - {t['ci95'][1]:.1%} |")  # fmt: skip
        lines += ["", "Final tests:", "", results_markdown([PolicyResult.from_json(f) for f in s["final"]]), ""]
    return "\n".join(lines).rstrip() + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--add", nargs=2, metavar=("NAME", "RUN"))
    parser.add_argument("--add-benchmark", nargs=2, metavar=("NAME", "OUT"))
    parser.add_argument("--command", default="", help="The command that made the run or benchmark.")
    parser.add_argument("--commit", help="The commit the run or benchmark was made at (default: HEAD).")
    args = parser.parse_args()
    if args.add:
        print(add(args.add[0], Path(args.add[1]), args.command, args.commit))
    if args.add_benchmark:
        print(add_benchmark(args.add_benchmark[0], Path(args.add_benchmark[1]), args.command, args.commit))
    PAGE.write_text(render())
    print(PAGE)


if __name__ == "__main__":
    main()
