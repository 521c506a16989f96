"""Writes that never leave a half result: a file is written under a temporary name and renamed,
a new folder is filled under a hidden name and renamed when complete.

Both follow the user's umask, as any other file the toolkit writes (``tempfile`` would make
them private to their owner).
"""

from __future__ import annotations

import os
import secrets
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from suction_data.errors import SuctionError


def write_atomic(path: Path, data: bytes) -> None:
    """Write a file so that readers see the old content or the new, never a part."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def partial_folder(out: Path) -> Path:
    """Where ``staged_folder`` fills ``out``: a hidden sibling, never part of any result."""
    return out.parent / f".{out.name}.partial"


@contextmanager
def staged_folder(out: Path, error: type[SuctionError] = SuctionError) -> Iterator[Path]:
    """A hidden sibling folder to write into, renamed to ``out`` only if the block succeeds; on
    any failure (Ctrl-C included) it is removed and ``out`` is as it was."""
    if out.is_symlink() or (out.exists() and (not out.is_dir() or any(out.iterdir()))):
        raise error(f"{out} exists and is not empty; choose a new folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = partial_folder(out)
    if tmp.is_symlink() or tmp.is_file():
        tmp.unlink()
    elif tmp.exists():  # left by an interrupted run
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out.exists():
        out.rmdir()
    os.replace(tmp, out)
