"""The loop's JSON files (a run's ``state.json`` and ``summary.json``, an evaluation's
``results.json``, each episodes folder's ``decisions.json``, and ``suction benchmark``'s
``benchmark.json``): each names its format and version, and is replaced atomically."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from suction_data.dataset.manifest import write_atomic
from suction_data.documents import Chain, parse_version
from suction_data.errors import ConfigError
from suction_train.errors import TrainError

#: ``MAJOR.MINOR`` as in ``docs/versioning.md``: a minor adds keys, a major changes what one means.
LOOP_FILES_VERSION = "1.6"
#: Minors 1.1-1.6 only added keys (1.4: results' ``camera`` and ``scenes``; the benchmark's file;
#: 1.5: a benchmark run's ``trained_rules``; 1.6: its ``beyond_picks``), so no step is needed to
#: read 1.0 on; a newer major is refused.
LOOP_FILES = Chain("loop file", parse_version(LOOP_FILES_VERSION, "LOOP_FILES_VERSION"))
STATE, SUMMARY, RESULTS = "suction-learn-state", "suction-learn-summary", "suction-evaluation-results"
DECISIONS = "suction-evaluation-decisions"
BENCHMARK, CURVE = "suction-benchmark", "suction-benchmark-curve"


def write_json(path: Path, kind: str, body: dict[str, Any]) -> None:
    doc = {"format": kind, "version": LOOP_FILES_VERSION, **body}
    write_atomic(path, (json.dumps(doc, indent=2, sort_keys=True) + "\n").encode())


def read_json(path: Path, kind: str) -> dict[str, Any]:
    """The body of a file :func:`write_json` wrote (without ``format`` and ``version``). Files from
    before the loop's files were versioned have neither key and read as 1.0; an evaluation's
    results were then a bare list, read as ``{"results": [...]}``."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise TrainError(f"cannot read {path}: {exc}") from None
    if kind == RESULTS and isinstance(doc, list):
        doc = {"results": doc}
    if not isinstance(doc, dict) or doc.get("format", kind) != kind:
        raise TrainError(f"{path} is not a {kind} file; move it away or choose another folder")
    version = str(doc.pop("version", "1.0"))
    doc.pop("format", None)
    try:
        return LOOP_FILES.upgrade(doc, parse_version(version, str(path)), f"{path} ({kind})")
    except ConfigError as exc:
        raise TrainError(str(exc)) from None


__all__ = ["BENCHMARK", "CURVE", "DECISIONS", "LOOP_FILES_VERSION", "RESULTS", "STATE", "SUMMARY", "read_json", "write_json"]
