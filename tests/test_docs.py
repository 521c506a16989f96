"""What the project writes for its readers (docs, comments, help texts) describes the toolkit, not
the team's way of working: things are dated by commit, never by the team's own work periods."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WORD = re.compile(r"\bsessions?\b", re.IGNORECASE)


def test_nothing_refers_to_work_sessions() -> None:
    files = [ROOT / "README.md", ROOT / "CHANGELOG.md", *ROOT.glob("docs/**/*.md")]
    for package in ("suction_data", "suction_train", "sim_collect", "suction_loop", "cli", "benchmarks", "tests"):
        files += (ROOT / package).rglob("*.py")
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in files if p.is_file()
            for i, line in enumerate(p.read_text().splitlines(), 1)
            if WORD.search(line) and p.name != "test_docs.py"]  # fmt: skip
    assert not hits, hits


def test_the_readme_is_a_front_page() -> None:
    assert len((ROOT / "README.md").read_text().splitlines()) <= 150
