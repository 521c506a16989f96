"""docs/results.md's generator: what it says of how a benchmark's runs were trained."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _page():  # type: ignore[no-untyped-def]
    sys.path.insert(0, str(ROOT / "benchmarks"))  # the page imports its neighbour machine.py
    spec = importlib.util.spec_from_file_location("results_page", ROOT / "benchmarks" / "results_page.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_benchmark_says_which_runs_trained_with_the_rules() -> None:
    page = _page()
    ruled = " ".join(page.trained_how([{"name": "a", "preset": "cpu"}, {"name": "b", "preset": "demo"}]))
    assert ruled.startswith("These runs were trained with the geometric rules on")
    free = " ".join(page.trained_how([{"name": "p", "preset": "paper"}, {"name": "l", "preset": "learned"}]))
    assert "trained without hand-written rules" in free and "rules on" not in free
    mixed = " ".join(page.trained_how([{"name": "c", "preset": "cpu"}, {"name": "l", "preset": "learned"}]))
    assert mixed.startswith("Runs c were trained with the geometric rules on")
    # A record says which rules the run trained with, whatever its preset is called.
    recorded = [{"name": "c", "preset": "cpu", "trained_rules": []},
                {"name": "l", "preset": "learned", "trained_rules": ["rules.max_slope_deg"]}]  # fmt: skip
    assert " ".join(page.trained_how(recorded)).startswith("Runs l were trained with the geometric rules on")
    # A run that learned from more than its picks says so; records before loop files 1.6 do not.
    from suction_loop.benchmark import summary_tables

    doc = json.loads((ROOT / "docs" / "results" / "benchmark-learned-test.json").read_text())["benchmark"]
    assert "more than its picks" not in summary_tables(doc)[0]
    doc["runs"][0]["beyond_picks"] = ["loop.init", "loop.replay"]
    assert "(preset learned, seed 0; learned from more than its picks: loop.init, loop.replay)" in summary_tables(doc)[0]
    # The overview's cells are the benchmark's own figures.
    full = json.loads((ROOT / "docs" / "results" / "benchmark-learned-test.json").read_text())
    first = full["benchmark"]["summary"][1]  # the learned row, seen objects, clean depth
    assert first["row"] == "learned" and first["picks"] > 0
    table = "\n".join(page.overview([full]))
    assert f"| learned-test | learned, 1 seed | {first['camera']} (trained on it) | learned | {first['success_rate']:.1%} ({first['picks']}) |" in table
    # Every file the page is made from renders, and the page in the repository is what they make.
    assert page.render() == (ROOT / "docs" / "results.md").read_text()
