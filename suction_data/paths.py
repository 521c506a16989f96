"""Paths read from files someone else made: a manifest's shards, a run folder's weights, a
catalog's meshes. Each must name a place inside its own folder, so that a crafted file can never
make the toolkit read, overwrite or delete anything else on the machine.
"""

from __future__ import annotations

from pathlib import Path, PurePosixPath, PureWindowsPath

from suction_data.errors import SuctionError

#: Longer than any path this toolkit writes by far; a longer one is refused before it is used.
MAX_PATH_CHARS = 1024


class UnsafePathError(SuctionError):
    """A path read from a file names a place outside the folder it belongs to."""


def path_problem(rel: object) -> str | None:
    """Why ``rel`` is not a relative, normalised POSIX path that stays in its folder (None if
    it is one). Lexical only: ``inside`` also follows symlinks."""
    if not isinstance(rel, str):
        return f"path {rel!r} is not a string"
    if not rel:
        return "path is empty"
    if len(rel) > MAX_PATH_CHARS:
        return f"path of {len(rel)} characters (at most {MAX_PATH_CHARS})"
    if "\x00" in rel or "\\" in rel or any(ord(c) < 32 for c in rel):
        return f"path {rel!r} holds a backslash or a control character"
    if rel.startswith("/") or PureWindowsPath(rel).drive:
        return f"path {rel!r} is absolute"
    parts = rel.split("/")
    if ".." in parts:
        return f"path {rel!r} leaves its folder (..)"
    if any(p in ("", ".") for p in parts) or PurePosixPath(rel).as_posix() != rel:
        return f"path {rel!r} is not normalised"
    return None


def is_within(path: Path, folder: Path) -> bool:
    """Whether ``path``, with every symlink followed, lies in ``folder`` (also followed)."""
    return path.resolve().is_relative_to(folder.resolve())


def inside(folder: Path, rel: object, what: str) -> Path:
    """``folder / rel``, for a ``rel`` read from a file: refused, naming ``what``, unless it is
    relative, normalised, and (symlinks followed) inside ``folder``."""
    problem = path_problem(rel)
    if problem is not None:
        raise UnsafePathError(f"{what}: {problem}")
    full = Path(folder) / str(rel)
    if not is_within(full, Path(folder)):
        raise UnsafePathError(f"{what}: {rel} leads out of {folder} (a symlink)")
    return full
