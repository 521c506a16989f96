"""Datasets shared across labs: merge several into one, filter one into a subset, export one for
the Hugging Face Hub.

Every operation writes a new folder and leaves its inputs as they were. Shards are copied
byte for byte and checked against their manifest's sha256 on the way (a damaged input is refused,
never passed on); shards are rewritten only when a filter drops rows. Counts are then counted
again from the written shards (``stats.py``), so the result's figures come from its data, not
from its inputs' totals. The output appears under its name only when complete: it is written
into a hidden sibling folder that is renamed at the end.
"""

from __future__ import annotations

import copy
import hashlib
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import AbstractContextManager
from dataclasses import asdict, dataclass, field
from datetime import UTC, date, datetime, timedelta
from pathlib import Path
from typing import Any, TypeVar

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from suction_data._version import __version__
from suction_data.atomic import staged_folder, write_atomic
from suction_data.dataset.build import same_recording, write_table
from suction_data.dataset.card import write_card
from suction_data.dataset.config import BuildConfig
from suction_data.dataset.format import KINDS, SPLITS, DatasetError, geometry_differences
from suction_data.dataset.fre import TRUTH_LABELS
from suction_data.dataset.manifest import digest_of, sha256_file, unsound, write_manifest
from suction_data.dataset.stats import PROVENANCE_KEYS, complete, empty_counts, episode_counts
from suction_data.dataset.validate import validate_dataset
from suction_data.dataset.versions import check_writable
from suction_data.episode.records import utc_now

Manifest = dict[str, Any]

#: Shards up to this size are read whole, checked and then written; larger ones are hashed
#: before they are copied in blocks of ``_COPY_BLOCK``.
_IN_MEMORY = 256 << 20
_COPY_BLOCK = 4 << 20
#: Files copied at once: enough to keep the disk busy while other copies hash or wait on fsync.
_COPY_THREADS = 8

T = TypeVar("T")
R = TypeVar("R")


def staged(out: Path) -> AbstractContextManager[Path]:
    """A hidden sibling folder to write into, renamed to ``out`` only if the block succeeds."""
    return staged_folder(out, DatasetError)


def copy_verified(src: Path, dst: Path, sha256: str) -> int:
    """Copy a file whose sha256 must be ``sha256``; returns its size. Nothing is written until
    the source has been read and matched: a file that does not match is refused."""
    try:
        size = src.stat().st_size
        if size <= _IN_MEMORY:
            data = src.read_bytes()
            if hashlib.sha256(data).hexdigest() != sha256:
                raise _damaged(src)
            write_atomic(dst, data)
            return len(data)
        if sha256_file(src) != sha256:
            raise _damaged(src)
        # Too large to hold: copied under a temporary name and hashed again on the way, since
        # the file may change between the two reads.
        tmp = dst.with_name(f".{dst.name}.copy")
        dst.parent.mkdir(parents=True, exist_ok=True)
        digest = hashlib.sha256()
        with open(src, "rb") as fin, open(tmp, "wb") as fout:
            while block := fin.read(_COPY_BLOCK):
                digest.update(block)
                fout.write(block)
            fout.flush()
            os.fsync(fout.fileno())
        if digest.hexdigest() != sha256:
            tmp.unlink()
            raise _damaged(src)
        os.replace(tmp, dst)
        return size
    except FileNotFoundError:
        raise DatasetError(f"{src}: listed in its manifest but missing") from None
    except IsADirectoryError:
        raise DatasetError(f"{src}: listed in its manifest as a shard, but a folder") from None


def _damaged(shard: Path) -> DatasetError:
    return DatasetError(
        f"{shard}: sha256 differs from its manifest (changed or damaged since it was written); "
        f"check it with `suction dataset validate {shard.parent.parent.parent}`"
    )


def read_verified(src: Path, sha256: str) -> pa.Table:
    """A shard's rows, read once and checked against ``sha256`` before they are used."""
    try:
        data = src.read_bytes()
    except FileNotFoundError:
        raise DatasetError(f"{src}: listed in its manifest but missing") from None
    if hashlib.sha256(data).hexdigest() != sha256:
        raise _damaged(src)
    return pq.ParquetFile(pa.BufferReader(data)).read()


def read_checked(root: Path) -> Manifest:
    """The manifest of a dataset that passes ``suction dataset validate`` whole (its manifest and
    every shard it lists): an input from another lab is read by nothing less before it is copied
    or rewritten. A manifest that fails is refused as every reader refuses it; a shard that
    fails, with its first problem."""
    report = validate_dataset(root)
    if report.manifest_problems:
        raise unsound(root, report.manifest_problems)
    if not report.ok:
        more = f" (and {len(report.problems) - 1} more)" if len(report.problems) > 1 else ""
        raise DatasetError(
            f"{root} does not validate: {report.problems[0]}{more}; "
            f"`suction dataset validate {root}` lists every problem"
        )
    assert report.manifest is not None
    return report.manifest


def parallel(fn: Callable[[T], R], jobs: Sequence[T]) -> list[R]:
    """``fn`` over ``jobs`` in threads, results in order; the first error is raised. Copies wait
    on fsync and hash, decompress and decode outside the GIL, so threads overlap them: this is
    what makes a merge run near the speed of a plain copy (``benchmarks/merge.py``)."""
    if len(jobs) <= 1:
        return [fn(job) for job in jobs]
    with ThreadPoolExecutor(max_workers=_COPY_THREADS) as pool:
        return list(pool.map(fn, jobs))


def copy_dataset_files(src: Path, dst: Path, manifest: Manifest) -> int:
    """Copy every shard a manifest lists, verified; returns the bytes copied."""
    return sum(
        parallel(lambda s: copy_verified(src / s["path"], dst / s["path"], s["sha256"]), manifest["shards"])
    )


def check_combinable(reference: Manifest, ref_name: str, other: Manifest, name: str) -> None:
    """Refuse, saying why, datasets whose samples cannot share one folder: other array shapes or
    depth units (checked for every build config either holds), or a format this toolkit would
    have to mislabel when writing (a newer minor; other majors are refused on reading)."""
    check_writable(other, name)
    base = reference["build_config"]
    for digest, config in other["build_configs"].items():
        truth = [c.get("fre_label") in TRUTH_LABELS for c in (config, base)]
        if truth[0] != truth[1]:
            # A model can relabel a model's frames, never a frame without probes by its probes.
            raise DatasetError(
                f"cannot combine {name} with {ref_name}: build config {digest} labels FRE frames "
                f"{'by their probes' if truth[0] else 'by a model'} ({config.get('fre_label')!r}), {ref_name} "
                f"{'by their probes' if truth[1] else 'by a model'} ({base.get('fre_label')!r}); rebuild one "
                "from its episodes with the other's --fre-label"
            )
        differs = geometry_differences(config, base)
        if not differs:
            continue
        detail = ", ".join(f"{k} {config.get(k)!r} (in {ref_name}: {base.get(k)!r})" for k in differs)
        hint = (
            "rebuild it from its episodes with `suction build-dataset --depth-unit ...`"
            if differs == ["depth_unit"]
            else "rebuild it from its episodes with the same build settings"
        )
        raise DatasetError(
            f"cannot combine {name} with {ref_name}: build config {digest} has {detail}; these fix "
            f"the shape of the stored arrays, so the samples cannot share a dataset ({hint})"
        )


def _recount(root: Path, entry: dict[str, Any], configs: dict[str, Any], check: str | None) -> None:
    """Replace an episode's counts by those counted from its shards under ``root``. With
    ``check`` (the input's name), an episode copied whole whose input manifest said otherwise is
    refused: that input is inconsistent, and its other figures cannot be trusted either."""
    counted = episode_counts(root, entry, configs[entry["build_config_digest"]]["rotations"])
    if check is not None:
        stated = entry["counts"]
        for split in set(counted) | set(stated):
            if counted.get(split, empty_counts()) != {**empty_counts(), **stated.get(split, {})}:
                raise DatasetError(
                    f"{check}: episode {entry['name']}'s counts in the manifest do not match its "
                    f"shards; check it with `suction dataset validate {check}`"
                )
    entry["counts"] = counted


def _input_record(root: Path, manifest: Manifest) -> dict[str, Any]:
    return {
        "path": str(root),
        "manifest_digest": digest_of(manifest),
        "format": manifest["format"].get("stored", manifest["format"]["version"]),
        "episodes": len(manifest["episodes"]),
        "lineage": copy.deepcopy(manifest.get("lineage", [])),
    }


def _write(root: Path, manifest: Manifest) -> None:
    complete(manifest)
    manifest["toolkit_version"] = __version__
    manifest["updated"] = utc_now()
    write_card(root, manifest)
    write_manifest(root, manifest)


@dataclass
class MergeReport:
    root: Path
    inputs: list[str]
    episodes: int
    #: (episode sha256, the input it was kept from, the input whose copy was dropped)
    duplicates: list[tuple[str, str, str]]
    shards: int
    bytes: int
    manifest: Manifest
    #: (episode name, the input whose longer copy was kept, the input whose cut copy was dropped):
    #: one recording, cut by a kill in one dataset and whole in another.
    cut_copies: list[tuple[str, str, str]] = field(default_factory=list)


def merge_datasets(
    inputs: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    *,
    license: str | None = None,
) -> MergeReport:
    """One dataset from several, keeping each sample's provenance and split.

    An episode present in several inputs (same source episode sha256) is kept once, from the
    first input that has it. The first input's build config becomes the one for episodes added
    later; the others stay recorded in ``build_configs``, and every episode names its own.
    """
    if len(inputs) < 2:
        raise DatasetError("merge needs at least two datasets")
    roots = [Path(p) for p in inputs]
    if len({r.resolve() for r in roots}) < len(roots):
        raise DatasetError("the same dataset is given twice")
    manifests = [read_checked(r) for r in roots]
    for root, manifest in zip(roots[1:], manifests[1:], strict=True):
        check_combinable(manifests[0], str(roots[0]), manifest, str(root))
    check_writable(manifests[0], str(roots[0]))
    licenses = {m.get("license") for m in manifests}
    if license is None and len(licenses) > 1:
        raise DatasetError(
            f"the datasets have different licences ({', '.join(sorted(str(x) for x in licenses))}); "
            "choose the merged dataset's licence with --license (it must allow every input's terms)"
        )
    base = manifests[0]
    merged: Manifest = {
        "created": utc_now(),
        "episodes": [],
        "skipped": [],
        "build_config": base["build_config"],
        "build_config_digest": base["build_config_digest"],
        "build_configs": {},
        "license": license or base.get("license"),
        "lineage": [],
    }
    if base.get("pretty_name"):
        merged["pretty_name"] = base["pretty_name"]
    origin: dict[str, str] = {}
    duplicates: list[tuple[str, str, str]] = []
    taken: list[tuple[Path, dict[str, Any]]] = []
    cut_copies: list[tuple[str, str, str]] = []
    for root, manifest in zip(roots, manifests, strict=True):
        merged["build_configs"].update(manifest["build_configs"])
        for entry in manifest["episodes"]:
            if entry["sha256"] in origin:
                duplicates.append((entry["sha256"], origin[entry["sha256"]], str(root)))
                continue
            # A cut copy and the whole copy of one recording hold the same first attempts: keep
            # the longer one, as an incremental build does.
            other = same_recording([e for _, e in taken], entry)
            if other is not None:
                i = next(k for k, (_, e) in enumerate(taken) if e is other)
                if (other["attempts"], other["complete"]) >= (entry["attempts"], entry["complete"]):
                    cut_copies.append((entry["name"], str(taken[i][0]), str(root)))
                    continue
                cut_copies.append((entry["name"], str(root), str(taken[i][0])))
                origin.pop(other["sha256"])
                del taken[i]
            origin[entry["sha256"]] = str(root)
            taken.append((root, copy.deepcopy(entry)))
    skipped: dict[str, dict[str, Any]] = {}
    for manifest in manifests:
        for entry in manifest["skipped"]:
            if entry["sha256"] not in origin:
                skipped.setdefault(entry["sha256"], entry)
    merged["skipped"] = [skipped[k] for k in sorted(skipped)]
    merged["lineage"].append(
        {
            "op": "merge",
            "time": merged["created"],
            "toolkit_version": __version__,
            "inputs": [_input_record(r, m) for r, m in zip(roots, manifests, strict=True)],
            "duplicates_dropped": len(duplicates),
            **({"cut_copies_dropped": len(cut_copies)} if cut_copies else {}),
        }
    )
    paths: set[str] = set()
    for _root, entry in taken:
        for shard in entry["shards"]:
            if shard["path"] in paths:  # two episodes whose hashes share 16 hex digits
                raise DatasetError(f"two source episodes map to the same shard {shard['path']}")
            paths.add(shard["path"])

    def copy_episode(job: tuple[Path, dict[str, Any]]) -> int:
        root, entry = job
        size = sum(copy_verified(root / s["path"], tmp / s["path"], s["sha256"]) for s in entry["shards"])
        _recount(tmp, entry, merged["build_configs"], str(root))
        return size

    with staged(Path(out)) as tmp:
        size = sum(parallel(copy_episode, taken))
        merged["episodes"].extend(entry for _root, entry in taken)
        merged["episodes"].sort(key=lambda e: e["sha256"])
        _write(tmp, merged)
    return MergeReport(Path(out), [str(r) for r in roots], len(taken), duplicates, len(paths), size, merged,
                       cut_copies)  # fmt: skip


def _parse_time(text: str, *, end: bool) -> datetime:
    """An ISO date or time; a date alone means the whole day (``end``: up to its last instant)."""
    try:
        if len(text) == 10:
            day = date.fromisoformat(text)
            moment = datetime(day.year, day.month, day.day, tzinfo=UTC)
            return moment + timedelta(days=1) - timedelta(microseconds=1) if end else moment
        moment = datetime.fromisoformat(text)
    except ValueError:
        raise DatasetError(
            f"{text!r} is not an ISO date (2026-03-01) or time (2026-03-01T12:00:00Z)"
        ) from None
    return moment if moment.tzinfo else moment.replace(tzinfo=UTC)


#: filter field -> the episode entry's provenance key
_FILTER_FIELDS = {
    "sources": "source",
    "labs": "lab",
    "robots": "robot",
    "cameras": "camera",
    "object_sets": "object_set",
}


@dataclass(frozen=True)
class DatasetFilter:
    """Which samples to keep. Empty tuples and None keep everything; several values of one field
    keep any of them; fields combine with AND. ``since``/``until`` are inclusive and compare the
    time each episode was recorded. ``label`` keeps SGPA rows of that training label (FRE frames
    have no single label and are kept unless ``kinds`` drops them)."""

    sources: tuple[str, ...] = ()
    labs: tuple[str, ...] = ()
    robots: tuple[str, ...] = ()
    cameras: tuple[str, ...] = ()
    object_sets: tuple[str, ...] = ()
    since: str | None = None
    until: str | None = None
    label: int | None = None
    kinds: tuple[str, ...] = ()
    splits: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.label not in (None, 0, 1):
            raise DatasetError(f"label must be 0 or 1, got {self.label!r}")
        for name, allowed in (("kinds", KINDS), ("splits", SPLITS)):
            bad = set(getattr(self, name)) - set(allowed)
            if bad:
                raise DatasetError(
                    f"unknown {name[:-1]} {', '.join(sorted(bad))}; one of {', '.join(allowed)}"
                )
        if self.since and self.until and self._since() > self._until():
            raise DatasetError(f"since {self.since} is after until {self.until}")

    def _since(self) -> datetime:
        return _parse_time(self.since, end=False) if self.since else datetime.min.replace(tzinfo=UTC)

    def _until(self) -> datetime:
        return _parse_time(self.until, end=True) if self.until else datetime.max.replace(tzinfo=UTC)

    def matches(self, entry: dict[str, Any]) -> bool:
        for name, key in _FILTER_FIELDS.items():
            wanted = getattr(self, name)
            if wanted and (entry.get(key) or "") not in wanted:
                return False
        if self.since or self.until:
            recorded = _parse_time(entry["recorded"], end=False)
            if not self._since() <= recorded <= self._until():
                return False
        return True

    def describe(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if v not in ((), None)}

    def why_empty(self, manifest: Manifest) -> str:
        present = []
        for name, key in _FILTER_FIELDS.items():
            if getattr(self, name):
                values = sorted({e.get(key) or "" for e in manifest["episodes"]})
                present.append(f"{key} values present: {', '.join(repr(v) for v in values)}")
        if self.since or self.until:
            times = sorted(e["recorded"] for e in manifest["episodes"])
            if times:
                present.append(f"recorded from {times[0]} to {times[-1]}")
        return "; ".join(present)


@dataclass
class FilterReport:
    root: Path
    episodes_kept: int
    episodes_dropped: int
    rows_kept: int
    rows_dropped: int
    shards_copied: int
    shards_rewritten: int
    manifest: Manifest


def filter_dataset(
    src: str | os.PathLike[str], out: str | os.PathLike[str], flt: DatasetFilter
) -> FilterReport:
    """A new dataset of the samples of ``src`` that ``flt`` keeps."""
    src = Path(src)
    source = read_checked(src)
    check_writable(source, str(src))
    configs = source["build_configs"]
    result: Manifest = {
        "created": utc_now(),
        "episodes": [],
        "skipped": [],
        **{k: source[k] for k in ("build_config", "build_config_digest", "build_configs", "license")},
        "lineage": [
            {
                "op": "filter",
                "time": utc_now(),
                "toolkit_version": __version__,
                "inputs": [_input_record(src, source)],
                "filter": flt.describe(),
            }
        ],
    }
    if source.get("pretty_name"):
        result["pretty_name"] = source["pretty_name"]
    rows_total = sum(s["rows"] for s in source["shards"])
    copied = rewritten = 0
    with staged(Path(out)) as tmp:
        for entry in source["episodes"]:
            if not flt.matches(entry):
                continue
            kept = copy.deepcopy(entry)
            kept["shards"] = []
            config = BuildConfig.from_json(configs[entry["build_config_digest"]])
            for shard in entry["shards"]:
                if (flt.kinds and shard["kind"] not in flt.kinds) or (
                    flt.splits and shard["split"] not in flt.splits
                ):
                    continue
                if flt.label is None or shard["kind"] != "sgpa":
                    copy_verified(src / shard["path"], tmp / shard["path"], shard["sha256"])
                    kept["shards"].append(dict(shard))
                    copied += 1
                    continue
                table = read_verified(src / shard["path"], shard["sha256"])
                table = table.filter(pc.equal(table.column("label"), flt.label))
                if table.num_rows == 0:
                    continue
                new = write_table(tmp, shard["path"], "sgpa", table.replace_schema_metadata(None), config)
                kept["shards"].append({**shard, **new})
                rewritten += 1
            if kept["shards"]:
                _recount(tmp, kept, configs, None)
                result["episodes"].append(kept)
        if not result["episodes"]:
            why = flt.why_empty(source)
            raise DatasetError(f"no sample of {src} matches {flt.describe()}" + (f" ({why})" if why else ""))
        _write(tmp, result)
    rows_kept = sum(s["rows"] for s in result["shards"])
    return FilterReport(
        Path(out),
        len(result["episodes"]),
        len(source["episodes"]) - len(result["episodes"]),
        rows_kept,
        rows_total - rows_kept,
        copied,
        rewritten,
        result,
    )


EXPORT_FORMATS = ("hf",)

#: Parquet shards go through Git LFS on the Hub (what the Hub's own repositories declare).
_GITATTRIBUTES = "*.parquet filter=lfs diff=lfs merge=lfs -text\n"


@dataclass
class ExportReport:
    root: Path
    format: str
    shards: int
    bytes: int
    files: list[str] = field(default_factory=list)


def export_dataset(
    src: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    format: str = "hf",
    license: str | None = None,
    pretty_name: str | None = None,
) -> ExportReport:
    """A clean, verified copy ready to publish: for ``hf``, the shards, the manifest, a dataset
    card whose YAML the Hub reads (licence, task category, size, the ``sgpa``/``fre`` configs with
    train and validation splits) and which cites the paper, and ``.gitattributes`` for LFS.

    The copy is still a dataset of this toolkit, with the same ``manifest_digest`` as ``src``
    (training runs recorded against one match the other) unless ``license`` or ``pretty_name``
    change it; ``lineage`` notes the export.
    """
    if format not in EXPORT_FORMATS:
        raise DatasetError(f"unknown export format {format!r}; one of {', '.join(EXPORT_FORMATS)}")
    src = Path(src)
    manifest = read_checked(src)
    check_writable(manifest, str(src))
    record = _input_record(src, manifest)
    if license:
        manifest["license"] = license
    if pretty_name:
        manifest["pretty_name"] = pretty_name
    with staged(Path(out)) as tmp:
        size = copy_dataset_files(src, tmp, manifest)
        manifest.setdefault("lineage", []).append(
            {
                "op": "export",
                "time": utc_now(),
                "toolkit_version": __version__,
                "format": format,
                "inputs": [record],
            }
        )
        (tmp / ".gitattributes").write_text(_GITATTRIBUTES)
        _write(tmp, manifest)
    files = sorted(str(p.relative_to(out)) for p in Path(out).rglob("*") if p.is_file())
    return ExportReport(Path(out), format, len(manifest["shards"]), size, files)


__all__ = [
    "PROVENANCE_KEYS",
    "DatasetFilter",
    "ExportReport",
    "FilterReport",
    "MergeReport",
    "copy_verified",
    "export_dataset",
    "filter_dataset",
    "merge_datasets",
]
