"""Triangle meshes for the catalog: read STL/OBJ, recentre on the centroid, write OBJ, decompose.

pybullet puts a body's centre of mass at its base frame, so every mesh is written with its
volumetric centroid at the origin; the wrench check then uses the real lever arm of gravity.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from sim_collect.errors import CatalogError
from suction_data.atomic import write_atomic

_STL_RECORD = np.dtype([("normal", "<f4", 3), ("tri", "<f4", (3, 3)), ("attr", "<u2")])


def read_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(V, 3)`` float64 and triangles ``(F, 3)`` int64 of an STL (binary or ASCII) or
    OBJ file; raises ``CatalogError`` naming the file when it is not a usable mesh."""
    suffix = path.suffix.lower()
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CatalogError(f"cannot read mesh {path}: {exc.strerror}") from None
    try:
        if suffix == ".stl":
            verts, faces = _read_stl(data)
        elif suffix == ".obj":
            verts, faces = _read_obj(data.decode("utf-8", errors="replace"))
        else:
            raise CatalogError(f"{path}: meshes must be .stl or .obj, got {suffix!r}")
    except (ValueError, struct.error, IndexError) as exc:
        raise CatalogError(f"broken mesh {path}: {exc}") from None
    if len(faces) < 4 or not np.isfinite(verts).all():
        raise CatalogError(f"broken mesh {path}: {len(faces)} triangles, or non-finite vertices")
    if faces.min() < 0 or faces.max() >= len(verts):
        raise CatalogError(f"broken mesh {path}: a face refers to a vertex that does not exist")
    return verts, faces


def _read_stl(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    if len(data) >= 84:
        n = struct.unpack("<I", data[80:84])[0]
        if 84 + 50 * n == len(data):
            tris = np.frombuffer(data, _STL_RECORD, count=n, offset=84)["tri"].reshape(-1, 3)
            return _weld(tris.astype(np.float64))
    text = data.decode("ascii", errors="replace")
    if not text.lstrip().startswith("solid"):
        raise ValueError("neither a binary STL (size does not match its triangle count) nor ASCII STL")
    coords = [line.split()[1:4] for line in text.splitlines() if line.strip().startswith("vertex")]
    if len(coords) % 3:
        raise ValueError("ASCII STL with a vertex count that is not a multiple of 3")
    return _weld(np.asarray(coords, dtype=np.float64))


def _weld(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    verts, inverse = np.unique(corners, axis=0, return_inverse=True)
    return verts, inverse.reshape(-1, 3).astype(np.int64)


def _read_obj(text: str) -> tuple[np.ndarray, np.ndarray]:
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    for line in text.splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            verts.append([float(x) for x in parts[1:4]])
        elif parts[0] == "f":
            idx = [int(tok.split("/")[0]) for tok in parts[1:]]
            idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
            faces.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
    return np.asarray(verts, dtype=np.float64).reshape(-1, 3), np.asarray(faces, dtype=np.int64).reshape(
        -1, 3
    )


def centroid(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Volumetric centroid of a closed mesh; the area-weighted surface centroid when the mesh
    encloses (almost) no volume, as open scans do."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    if abs(vol.sum()) > 1e-12:
        return ((a + b + c) / 4.0 * vol[:, None]).sum(axis=0) / vol.sum()
    area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    return ((a + b + c) / 3.0 * area[:, None]).sum(axis=0) / max(area.sum(), 1e-12)


def write_obj(path: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    """Write an OBJ atomically (a cache entry is either whole or absent)."""
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in verts]
    lines += [f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces]
    write_atomic(path, "".join(lines).encode())


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """V-HACD prints its progress from C on file descriptor 1; keep it off our stdout."""
    try:
        fd = os.dup(1)
    except OSError:  # no stdout at all
        yield
        return
    with open(os.devnull, "wb") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(fd, 1)
            os.close(fd)


def convex_decomposition(src: Path, dst: Path, client: int, *, resolution: int = 100_000) -> None:
    """Approximate convex decomposition of ``src`` (OBJ) into ``dst`` with pybullet's V-HACD."""
    import pybullet as p

    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = str(dst.with_name(f".{dst.name}.{secrets.token_hex(6)}.obj"))
    log = tmp + ".log"
    try:
        with _quiet_stdout():
            p.vhacd(str(src), tmp, log, resolution=resolution, physicsClientId=client)
        if os.path.getsize(tmp) == 0:
            raise CatalogError(f"convex decomposition of {src} produced nothing; is the mesh closed?")
        os.replace(tmp, dst)
    finally:
        for leftover in (tmp, log):
            with contextlib.suppress(FileNotFoundError):
                os.remove(leftover)
