"""Versioned documents: one reader for every file the toolkit writes with a format version.

A document kind (``learn.toml``, a run's ``config.json``, the loop's JSON files, a dataset
manifest, an episode's metadata) names its current version and, for each older version, one small step that turns a
document of that version into one of the next. Reading an older document applies the chain of
steps in memory; a document of a newer major version is refused with a message that says what to
do. A field that only got a new default needs no step: the step exists to keep an old document
meaning what it meant when it was written.

Versions are ``(major, minor)`` pairs; a kind with plain numbers (``learn.toml``'s
``config_version``) uses ``(n, 0)``, where every number is a major step.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from suction_data.errors import ConfigError

Version = tuple[int, int]
Document = dict[str, Any]


def parse_version(text: Any, where: str) -> Version:
    """``"1.3"`` -> (1, 3); ``17`` -> (17, 0); anything else is refused."""
    if isinstance(text, int) and not isinstance(text, bool):
        return (text, 0)
    if isinstance(text, str):
        parts = text.split(".")
        if len(parts) == 2 and all(p.isdigit() and len(p) <= 6 for p in parts):
            return (int(parts[0]), int(parts[1]))
    raise ConfigError(f"{where}: version {text!r} is not MAJOR.MINOR")


@dataclass(frozen=True)
class Chain:
    """The versions of one kind of document and the steps between them.

    ``steps[v]`` is ``(next version, step)``: the step rewrites a version-``v`` document (a dict,
    in place) as one of the next version. ``minor_newer_ok``: a document of a newer minor of the
    current major is read as it is (a minor only adds keys); a newer major is always refused."""

    kind: str
    current: Version
    steps: Mapping[Version, tuple[Version, Callable[[Document], None]]] = field(default_factory=dict)
    minor_newer_ok: bool = True
    #: What to tell a user who has a newer document than this toolkit reads.
    newer_hint: str = "upgrade the toolkit"

    def check(self, version: Version, where: str) -> None:
        """Refuse a version this toolkit cannot read."""
        newer = version[0] > self.current[0] or (version > self.current and not self.minor_newer_ok)
        if newer:
            raise ConfigError(
                f"{where} is {self.kind} {_text(version)}, newer than this toolkit reads "
                f"({_text(self.current)}); {self.newer_hint}"
            )

    def path(self, version: Version, where: str) -> list[tuple[Version, Callable[[Document], None]]]:
        """The steps from ``version`` up to the current one, in order."""
        self.check(version, where)
        out, at = [], version
        while at < self.current:
            if at not in self.steps:
                # Nothing to do from here to the next step: such versions only added settings,
                # whose defaults mean what the documents before them did.
                at = min((v for v in self.steps if v > at), default=self.current)
                continue
            to, step = self.steps[at]
            out.append((to, step))
            at = to
        return out

    def upgrade(self, doc: Document, version: Version, where: str) -> Document:
        """``doc`` (of ``version``) as the current version describes it, changed in place."""
        for _, step in self.path(version, where):
            step(doc)
        return doc


def _text(version: Version) -> str:
    return f"{version[0]}.{version[1]}"


__all__ = ["Chain", "Document", "Version", "parse_version"]
