"""The loader over dataset shards: decode whole row groups, shuffle by row group and buffer,
deal row groups out by rank and worker.

A row group (256 rows) is the unit of reading, caching and dealing. Each epoch the row groups are
permuted with a seed derived from the run's seed and the epoch (so a resumed run sees the same
order as an uninterrupted one), dealt round-robin to ranks and then to loader workers, decoded in
one ``np.frombuffer`` per column, mixed in a shuffle buffer and cut into batches. Decoded row
groups are kept in memory (``cache``): a derived, rebuildable cache that never leaves the process.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from torch.utils.data import IterableDataset, get_worker_info

from suction_data.dataset import read_manifest
from suction_data.dataset.manifest import sha256_file
from suction_data.dataset.normalize import depth_to_metres, patch_input, region_input
from suction_data.dataset.stats import source_mask
from suction_train.errors import TrainError

Batch = tuple[torch.Tensor, torch.Tensor, torch.Tensor]


@dataclass(frozen=True)
class RowGroup:
    path: str
    index: int
    rows: int


NOT_LABELLED = "FRE frames are not labelled yet: build the dataset with an SGPA model (--sgpa-model)"


def row_groups(root: Path, kind: str, split: str) -> list[RowGroup]:
    """Every row group of the dataset's ``kind`` shards in ``split``, in manifest order."""
    manifest = read_manifest(root)
    out: list[RowGroup] = []
    for shard in manifest["shards"]:
        if shard["kind"] != kind or shard["split"] != split:
            continue
        if kind == "fre" and not shard.get("label_model") and not manifest.get("fre_label_model"):
            raise TrainError(NOT_LABELLED)
        path = root / shard["path"]
        size, expected = (path.stat().st_size if path.is_file() else None), shard.get("bytes", -1)
        if size is None or expected not in (size, -1):
            found = "is missing" if size is None else f"has {size} bytes, not the manifest's {expected}"
            raise _shard_error(root, shard["path"], found)
        if sha256_file(path) != shard["sha256"]:
            raise _shard_error(root, shard["path"], "differs from its manifest's sha256 (changed or damaged)")
        meta = _parquet(root, shard["path"]).metadata
        out += [RowGroup(shard["path"], i, meta.row_group(i).num_rows) for i in range(meta.num_row_groups)]
    return out


def _shard_error(root: Path, rel: str, problem: str) -> TrainError:
    return TrainError(f"dataset shard {root / rel} {problem}: run `suction dataset validate {root}`")


def _parquet(root: Path, rel: str) -> pq.ParquetFile:
    try:
        return pq.ParquetFile(root / rel)
    except (pa.ArrowException, OSError) as exc:
        raise _shard_error(root, rel, f"cannot be read ({exc})") from None


def decode_sgpa(table, patch: int, unit: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb (N, P, P, 3) uint8, depth (N, P, P) float32 metres, label (N,) int64)."""
    n = table.num_rows
    rgb = np.frombuffer(b"".join(table.column("rgb").to_pylist()), np.uint8).reshape(n, patch, patch, 3)
    dtype = "<u2" if unit == "mm" else "<f4"
    raw = np.frombuffer(b"".join(table.column("depth").to_pylist()), dtype).reshape(n, patch, patch)
    label = table.column("label").to_numpy().astype(np.int64)
    return rgb, depth_to_metres(raw, unit), label


def decode_fre(table, unit: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every region of every frame: (rgb (N, S, S, 3), depth (N, S, S) metres, label (N,) float32)."""
    cols = table.to_pydict()
    if any(labels is None for labels in cols["labels"]):
        raise TrainError(NOT_LABELLED)
    dtype = "<u2" if unit == "mm" else "<f4"
    rgbs, depths, labels = [], [], []
    for j in range(table.num_rows):
        h, w = cols["crop_height"][j], cols["crop_width"][j]
        rgb = np.frombuffer(cols["rgb"][j], np.uint8).reshape(h, w, 3)
        depth = np.frombuffer(cols["depth"][j], dtype).reshape(h, w)
        u0, v0 = cols["crop_u0"][j], cols["crop_v0"][j]
        for (ru0, rv0, ru1, rv1), label in zip(cols["regions"][j], cols["labels"][j], strict=True):
            rgbs.append(rgb[rv0 - v0 : rv1 - v0, ru0 - u0 : ru1 - u0])
            depths.append(depth[rv0 - v0 : rv1 - v0, ru0 - u0 : ru1 - u0])
            labels.append(label)
    return np.stack(rgbs), depth_to_metres(np.stack(depths), unit), np.asarray(labels, np.float32)


class ShardStream(IterableDataset):
    """Batches ``(rgb, depth, target)`` of normalised network input from a dataset's shards.

    Use with ``DataLoader(stream, batch_size=None, num_workers=k)``. ``steps`` fixes the number of
    batches per epoch (DDP needs every rank to take the same number of steps); ranks that run
    out of data start another pass over theirs.
    """

    def __init__(
        self,
        root: str | Path,
        kind: str,
        split: str,
        batch_size: int,
        *,
        input_size: int,
        shuffle: bool = True,
        seed: int = 0,
        start_epoch: int = 0,
        rank: int = 0,
        world: int = 1,
        steps: int | None = None,
        shuffle_buffer: int = 4096,
        cache: bool = True,
        augment: str = "none",
        weights: tuple[float, float, float] = (1.0, 1.0, 1.0),
        depth_input: str = "relative",
        frames: bool = False,
    ) -> None:
        self.root = Path(root)
        manifest = read_manifest(self.root)
        self.unit = manifest["build_config"]["depth_unit"]
        self.patch = manifest["build_config"]["patch_size"]
        self.regions_per_frame = (
            manifest["build_config"]["region_rows"] * manifest["build_config"]["region_cols"]
        )
        self.kind, self.split, self.batch_size = kind, split, batch_size
        self.input_size, self.shuffle, self.seed = input_size, shuffle, seed
        self.rank, self.world, self.steps = rank, world, steps
        self.shuffle_buffer, self.cache, self.augment = shuffle_buffer, cache, augment
        #: (pick, probe, spread): rows shown per epoch by label source (``TrainConfig.pick_weight``).
        self.weights = tuple(weights)
        #: SGPA only: how its network takes depth (``ModelSpec.depth_input``).
        self.depth_input = depth_input
        #: FRE only: keep each frame's regions together, in their order, and batch whole frames
        #: (``batch_size`` rounded down to a multiple of the regions per frame, one frame at least),
        #: as a loss over a frame's regions needs.
        self.frames = frames
        if frames:
            if kind != "fre":
                raise TrainError("only FRE samples come in frames")
            self.batch_size = max(1, batch_size // self.regions_per_frame) * self.regions_per_frame
        self._counts = manifest["counts"]["per_split"][split]
        self._rotations = manifest["build_config"]["rotations"]
        self.groups = row_groups(self.root, kind, split)
        if not self.groups:
            raise TrainError(f"{self.root} has no {kind} samples in the {split} split")
        self._epoch = start_epoch
        self._cache: dict[RowGroup, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    @property
    def rows(self) -> int:
        """Samples in this split (regions, for FRE); for SGPA, as many as the weights show per epoch
        on average."""
        if self.kind == "fre":
            return sum(g.rows for g in self.groups) * self.regions_per_frame
        total = sum(g.rows for g in self.groups)
        if self._weighted:
            probes = self._counts.get("probe_points", 0) * self._rotations
            spread = self._counts.get("spread_points", 0) * self._rotations
            wp, wq, ws = self.weights
            return round((total - probes - spread) * wp + probes * wq + spread * ws)
        return total

    @property
    def _weighted(self) -> bool:
        return self.kind == "sgpa" and any(w != 1.0 for w in self.weights)

    def _load(self, group: RowGroup) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        hit = self._cache.get(group)
        if hit is not None:
            return hit
        try:
            table = _parquet(self.root, group.path).read_row_group(group.index)
        except (pa.ArrowException, OSError) as exc:
            raise _shard_error(self.root, group.path, f"cannot be read ({exc})") from None
        arrays = (
            decode_sgpa(table, self.patch, self.unit) if self.kind == "sgpa" else decode_fre(table, self.unit)
        )
        if self.frames and any(len(r) != self.regions_per_frame for r in table.column("regions").to_pylist()):
            raise _shard_error(self.root, group.path, f"has frames without {self.regions_per_frame} regions")
        if self._weighted:
            # The weights' repeats are drawn per epoch (``_weigh``); a source weighted 0 is dropped here.
            w = np.zeros(table.num_rows)
            for source, weight in zip(("pick", "probe", "spread"), self.weights, strict=True):
                w[np.asarray(source_mask(table, source), dtype=bool)] = weight
            keep = w > 0
            arrays = (*(a[keep] for a in arrays), w[keep])  # type: ignore[assignment]
        if self.cache:
            self._cache[group] = arrays
        return arrays

    def _to_batch(self, rgb: np.ndarray, depth: np.ndarray, target: np.ndarray) -> Batch:
        if self.kind == "sgpa":
            x_rgb, x_depth = patch_input(rgb, depth, self.depth_input)
        else:
            x_rgb, x_depth = region_input(rgb, depth, self.input_size)
        return torch.from_numpy(x_rgb), torch.from_numpy(x_depth), torch.from_numpy(target)

    def __iter__(self) -> Iterator[Batch]:
        epoch = self._epoch
        self._epoch += 1  # persistent workers each count epochs the same way
        info = get_worker_info()
        wid, nw = (info.id, info.num_workers) if info is not None else (0, 1)
        steps = None
        if self.steps is not None:
            steps = self.steps // nw + (wid < self.steps % nw)
        emitted, pass_ = 0, 0
        while True:
            rng = np.random.default_rng([self.seed, epoch, pass_])
            order = rng.permutation(len(self.groups)) if self.shuffle else np.arange(len(self.groups))
            mine = [self.groups[i] for i in order[self.rank :: self.world]][wid::nw]
            for batch in self._batches(mine, rng):
                yield batch
                emitted += 1
                if steps is not None and emitted >= steps:
                    return
            pass_ += 1
            if steps is None or not mine:
                return

    def _batches(self, groups: list[RowGroup], rng: np.random.Generator) -> Iterator[Batch]:
        buf: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        held = 0
        for i, group in enumerate(groups):
            arrays = self._load(group)
            buf.append(arrays)
            held += len(arrays[2])
            last = i == len(groups) - 1
            if held < self.shuffle_buffer and not last:
                continue
            rgb, depth, target = (np.concatenate([b[k] for b in buf]) for k in range(3))
            if self._weighted:
                shown = self._weigh(np.concatenate([b[3] for b in buf]), rng)  # type: ignore[misc]
                rgb, depth, target = rgb[shown], depth[shown], target[shown]
            if self.shuffle:
                if self.frames:
                    r = self.regions_per_frame
                    perm = (rng.permutation(len(target) // r)[:, None] * r + np.arange(r)).ravel()
                else:
                    perm = rng.permutation(len(target))
                rgb, depth, target = rgb[perm], depth[perm], target[perm]
            if "dihedral" in self.augment.split("+"):
                rgb, depth = dihedral(rgb, depth, rng)
            if "colour" in self.augment.split("+"):
                rgb = colour_jitter(rgb, rng)
            if "depth-noise" in self.augment.split("+"):
                depth = depth_noise(depth, rng)
            full = len(target) // self.batch_size * self.batch_size
            cut = len(target) if last else full
            for s in range(0, cut, self.batch_size):
                yield self._to_batch(
                    rgb[s : s + self.batch_size],
                    depth[s : s + self.batch_size],
                    target[s : s + self.batch_size],
                )
            rest = (rgb[cut:], depth[cut:], target[cut:])
            if self._weighted:
                rest = (*rest, np.ones(len(target) - cut))  # type: ignore[assignment]  # shown already: once more
            buf = [rest] if cut < len(target) else []
            held = len(target) - cut


    def _weigh(self, w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Indices of the rows to show, row i repeated by its weight w[i]: floor(w) times, and once
        more with probability w - floor(w)."""
        if not self.shuffle:  # validation: every kept row once
            return np.flatnonzero(w > 0)
        times = np.floor(w).astype(np.int64) + (rng.random(len(w)) < w - np.floor(w))
        return np.repeat(np.arange(len(w)), times)


#: ``colour_jitter``'s ranges: the saturation and brightness factors.
SATURATION_RANGE = (0.6, 1.4)
BRIGHTNESS_RANGE = (0.75, 1.25)


def colour_jitter(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Each sample of ``rgb`` (N, H, W, 3, uint8) with its hue turned by an angle drawn from the
    whole circle (a rotation of the colours about the grey axis), its saturation and brightness
    scaled by factors drawn from ``SATURATION_RANGE`` and ``BRIGHTNESS_RANGE``.

    Why: simulated objects are one colour each, so colour names the object, and a network that
    learns which colours failed (the banana's yellow) carries that to new objects:
    a ``cpu`` run's SGPA-Net (docs/experiments/sgpa-training.md) gave the flat top of an unseen wooden block a P(good) of 0.00
    to 0.07, and 0.46 to 1.00 once the same pixels were repainted blue; the block then failed on
    shear at the ends of its face. Turning the hue keeps edges and shading (but for the clipping of
    saturated colours at 0 and 255), not the colour. A grey has no hue to turn: only its brightness
    changes, so a network can still tell grey from colour."""
    n = len(rgb)
    theta = rng.uniform(-np.pi, np.pi, n)
    sat = rng.uniform(*SATURATION_RANGE, n)
    gain = rng.uniform(*BRIGHTNESS_RANGE, n)
    # Rodrigues' rotation about the unit grey axis a: R = cI + s[a]x + (1 - c) a a^T.
    a = np.full(3, 1 / np.sqrt(3))
    cross = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    c, s = np.cos(theta)[:, None, None], np.sin(theta)[:, None, None]
    rot = c * np.eye(3) + s * cross + (1 - c) * np.outer(a, a)  # (N, 3, 3)
    x = rgb.astype(np.float32)
    grey = x.mean(axis=-1, keepdims=True)
    chroma = np.einsum("nij,nhwj->nhwi", rot.astype(np.float32), x - grey)
    out = gain[:, None, None, None] * (grey + sat[:, None, None, None] * chroma)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


#: ``depth_noise``'s settings: the largest standard deviation of the noise (a D435's at 1 m,
#: ``sim_collect.noise``: z^2 * 0.08 px / (f * 50 mm), 2.6 mm at the simulated camera's focal
#: length), a depth jump that makes an edge, how far from it pixels may go missing and the largest
#: share that does, and the share of isolated missing pixels.
NOISE_SIGMA_M = 0.003
NOISE_EDGE_JUMP_M = 0.008
NOISE_EDGE_WIDTH_PX = 2
NOISE_EDGE_DROPOUT = 0.6
NOISE_SPECKLE = 0.002


def depth_noise(depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Each sample of ``depth`` (N, H, W, float32 metres, NaN missing) as an active stereo camera
    might have seen it: Gaussian noise of a standard deviation drawn from [0, ``NOISE_SIGMA_M``],
    pixels within ``NOISE_EDGE_WIDTH_PX`` of a jump of more than ``NOISE_EDGE_JUMP_M`` missing with a
    probability drawn from [0, ``NOISE_EDGE_DROPOUT``], both per sample, and isolated missing
    pixels.

    Why: a network trained on perfect depth learns the millimetre-true surfaces of a renderer.
    The fully convolutional SGPA-Net reads depth as slopes between neighbouring pixels, which
    per-pixel noise reaches undamped: trained on perfect depth it held 0-2 % of picks on the
    noisy camera (docs/experiments/dense-sgpa.md). Each sample's own strength, from none up,
    keeps the clean case in training too."""
    n = len(depth)
    sigma = rng.uniform(0.0, NOISE_SIGMA_M, n).astype(np.float32)
    out = depth + sigma[:, None, None] * rng.standard_normal(depth.shape, dtype=np.float32)
    with np.errstate(invalid="ignore"):  # a missing neighbour is no edge
        jump_u = np.abs(np.diff(depth, axis=2)) > NOISE_EDGE_JUMP_M
        jump_v = np.abs(np.diff(depth, axis=1)) > NOISE_EDGE_JUMP_M
    edge = np.zeros(depth.shape, bool)
    edge[:, :, 1:] |= jump_u
    edge[:, :, :-1] |= jump_u
    edge[:, 1:] |= jump_v
    edge[:, :-1] |= jump_v
    edge = _dilate(edge, NOISE_EDGE_WIDTH_PX)
    p_edge = rng.uniform(0.0, NOISE_EDGE_DROPOUT, n).astype(np.float32)
    drop = edge & (rng.random(depth.shape, dtype=np.float32) < p_edge[:, None, None])
    drop |= rng.random(depth.shape, dtype=np.float32) < NOISE_SPECKLE
    out[drop] = np.nan
    return out


def _dilate(mask: np.ndarray, r: int) -> np.ndarray:
    """``mask`` (N, H, W) grown by ``r`` pixels in each direction of each sample (a square)."""
    wide = mask.copy()
    for s in range(1, r + 1):
        wide[:, :, s:] |= mask[:, :, :-s]
        wide[:, :, :-s] |= mask[:, :, s:]
    out = wide.copy()
    for s in range(1, r + 1):
        out[:, s:] |= wide[:, :-s]
        out[:, :-s] |= wide[:, s:]
    return out


def dihedral(rgb: np.ndarray, depth: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Each sample of ``rgb`` (N, H, W, 3) and ``depth`` (N, H, W) in one of its 8 flips and quarter
    turns, drawn from ``rng`` (only the 4 that keep the shape when H != W)."""
    n, h, w = depth.shape
    codes = rng.integers(0, 8 if h == w else 4, n)
    out_rgb, out_depth = rgb.copy(), depth.copy()
    for code in range(1, 8):
        idx = np.flatnonzero(codes == code)
        if not len(idx):
            continue
        # Codes 0-3 (non-square): identity, flip up-down, flip left-right, half turn; 4-7 add the
        # quarter turns and the two diagonal mirrors of a square.
        turns, mirror = (0, code) if code < 4 else (1, code - 4)
        r, d = rgb[idx], depth[idx]
        if mirror & 1:
            r, d = r[:, ::-1], d[:, ::-1]
        if mirror & 2:
            r, d = r[:, :, ::-1], d[:, :, ::-1]
        if turns:
            r, d = np.rot90(r, 1, axes=(1, 2)), np.rot90(d, 1, axes=(1, 2))
        out_rgb[idx], out_depth[idx] = r, d
    return out_rgb, out_depth
