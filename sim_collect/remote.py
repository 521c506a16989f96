"""A collection's folder at a filesystem URL: an object store (``s3://``, ``gs://``, ``az://``) or any
filesystem fsspec opens (``file://``, ``sftp://``, ``memory://``).

Each worker writes its episodes into a staging folder on its own disk, as a local collection does,
and *commits* each finished file to the URL: on an object store one upload (an object appears
whole when its upload ends, or not at all); elsewhere an upload under a temporary name
(``.partial``) and a rename. So the URL never holds a file that looks whole and is not, and a
resume on any machine fetches what the URL holds before it collects anything again. fsspec is
imported only here, and only when a URL is given; an object store needs its fsspec filesystem
(``pip install s3fs``, ``gcsfs``, ``adlfs``).
"""

from __future__ import annotations

import hashlib
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeGuard

from sim_collect.errors import SimulationError
from suction_data.errors import ConfigError

#: Filesystems whose uploads are atomic: an object is there whole or not at all.
WHOLE_OBJECTS = frozenset({"s3", "s3a", "gs", "gcs", "az", "abfs", "abfss", "memory"})
#: What a file of a collection may be called: a plain name, never a path.
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")


def is_url(text: str | os.PathLike[str]) -> TypeGuard[str]:
    """Whether ``text`` names a filesystem URL (``scheme://...``) rather than a local path."""
    return isinstance(text, str) and _URL.match(text) is not None


def staging_folder(url: str, cache_dir: Path, kind: str = "staging") -> Path:
    """The folder under the cache for the files of ``url``: the staging folder of a collection
    written there (``staging``), or the copies read from it (``fetched``); one per URL."""
    return cache_dir / kind / hashlib.sha256(url.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Remote:
    """The collection's folder at ``url``."""

    url: str

    def __post_init__(self) -> None:
        if not is_url(self.url):
            raise ConfigError(f"not a filesystem URL: {self.url!r} (expected scheme://...)")

    def _fs(self) -> tuple[Any, str]:
        try:
            import fsspec
        except ImportError:
            raise ConfigError(f"writing to {self.url} needs fsspec: pip install fsspec") from None
        try:
            fs, root = fsspec.core.url_to_fs(self.url)
        except (ImportError, ValueError) as exc:
            raise ConfigError(f"cannot open {self.url}: {exc}") from None
        return fs, str(root).rstrip("/")

    @property
    def whole_objects(self) -> bool:
        fs, _ = self._fs()
        protocols = fs.protocol if isinstance(fs.protocol, tuple) else (fs.protocol,)
        return any(p in WHOLE_OBJECTS for p in protocols)

    def _path(self, name: str) -> tuple[Any, str]:
        if not _NAME.match(name):
            raise SimulationError(f"refusing the file name {name!r} at {self.url}: not a plain file name")
        fs, root = self._fs()
        return fs, f"{root}/{name}"

    def names(self) -> list[str]:
        """The plain file names in the folder (none when it does not exist yet)."""
        fs, root = self._fs()
        try:
            listed = fs.ls(root, detail=False)
        except FileNotFoundError:
            return []
        except Exception as exc:  # each filesystem raises its own kinds
            raise SimulationError(f"cannot list {self.url}: {exc}") from None
        names = (str(p).rstrip("/").rsplit("/", 1)[-1] for p in listed)
        return sorted(n for n in names if _NAME.match(n))

    def has(self, name: str) -> bool:
        fs, path = self._path(name)
        try:
            return bool(fs.exists(path))
        except Exception as exc:
            raise SimulationError(f"cannot look for {name} at {self.url}: {exc}") from None

    def fetch(self, name: str, local: Path) -> bool:
        """Copy ``name`` from the folder to ``local`` (written whole, by rename); False when the
        folder has no such file."""
        if not self.has(name):
            return False
        fs, path = self._path(name)
        tmp = local.with_name(local.name + ".fetching")
        local.parent.mkdir(parents=True, exist_ok=True)
        try:
            fs.get_file(path, str(tmp))
            os.replace(tmp, local)
        except Exception as exc:
            tmp.unlink(missing_ok=True)
            raise SimulationError(f"cannot fetch {name} from {self.url}: {exc}") from None
        return True

    def commit(self, local: Path) -> None:
        """Put the finished file ``local`` into the folder under its own name, whole or not at all."""
        fs, path = self._path(local.name)
        try:
            if self.whole_objects:
                fs.put_file(str(local), path)
            else:
                fs.makedirs(path.rsplit("/", 1)[0], exist_ok=True)
                fs.put_file(str(local), path + ".partial")
                fs.mv(path + ".partial", path)
        except Exception as exc:
            raise SimulationError(f"cannot commit {local.name} to {self.url}: {exc}") from None


def fetch_episodes(url: str, into: Path) -> list[Path]:
    """The episodes (``*.mcap``) of the folder at ``url``, copied into ``into`` (each whole, by
    rename; a file of the same name there is replaced), in name order."""
    remote = Remote(url)
    names = [n for n in remote.names() if n.endswith(".mcap")]
    if not names:
        raise SimulationError(f"{url} holds no .mcap episodes")
    paths = []
    for name in names:
        if not remote.fetch(name, into / name):
            raise SimulationError(f"{name} left {url} while it was being fetched")
        paths.append(into / name)
    return paths


__all__ = ["WHOLE_OBJECTS", "Remote", "fetch_episodes", "is_url", "staging_folder"]
