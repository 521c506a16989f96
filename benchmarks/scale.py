"""Throughput by backend and workers: picks per second (random policy) and probe points per second
(probe-only collection), with 1 and 2 workers, local processes against Ray tasks; picks per second
into a folder's URL (each episode committed by fsspec) against a local folder; episodes built into
a dataset per second, one process, 2 processes and Ray tasks; and Ray's own cost per task.

    .venv/bin/python benchmarks/scale.py [--jobs picks,probes,url,build] [--picks 60]
        [--probe-frames 24] [--probe-points 64] [--build-picks 240] [--repeats 3] [--out FILE]

Each configuration collects into a fresh folder (the seen YCB objects, default scene and camera,
a new arrangement every 10 picks), timed from the call to its return: the workers' start (a
process, or a Ray task on a local Ray instance started once before timing) is included, as a
user pays it. The configurations a ratio compares are run in turn within each repeat (local with
1 worker first), so that a change in the machine's load falls on all of them; the dataset builds
of ``--build-picks`` picks' episodes start after one untimed build. Medians over ``--repeats``.
Ray's cost per task: the median round trip of an empty task on a warm worker, and of the first
task on a fresh worker process. Prints Markdown and, with ``--out``, writes JSON beside the CPU
model.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from machine import cpu_model

from sim_collect.backend import Backend
from sim_collect.collector import CollectConfig, collect
from sim_collect.probe import ProbeConfig
from sim_collect.ray_backend import connect
from suction_data.dataset import build_dataset
from suction_data.episode import read_episode

CREATED = "2026-01-01T00:00:00+00:00"


def _run(
    root: Path, backend: str, workers: int, picks: int, probes: ProbeConfig | None, *, url: bool = False
) -> tuple[float, int]:
    """(seconds, picks or probe points) of one fresh collection; with ``url``, committed to a
    ``file://`` URL (a folder beside the staging one)."""
    out = Path(tempfile.mkdtemp(dir=root))
    extra: dict[str, Any] = {"policy": "probe-oracle", "probes": probes} if probes else {}
    if url:
        extra["remote"] = (out / "committed").as_uri()
        out = out / "staging"
    config = CollectConfig(out=out, picks=picks, objects="seen", seed=3, workers=workers, rearrange_every=10,
                           created=CREATED, backend=Backend(backend), **extra)  # fmt: skip
    t0 = time.perf_counter()
    result = collect(config)
    seconds = time.perf_counter() - t0
    count = result.picks
    if probes:
        count = sum(len(a.probes or ()) for p in result.episodes for a in read_episode(p).attempts)
    shutil.rmtree(out.parent if url else out)
    return seconds, count


def _build(root: Path, episodes: list[Path], backend: str, workers: int) -> tuple[float, int]:
    """(seconds, episodes) of one fresh dataset build of ``episodes``."""
    out = Path(tempfile.mkdtemp(dir=root)) / "dataset"
    mapper = Backend(backend).map if backend == "ray" else None
    t0 = time.perf_counter()
    build_dataset(episodes, out, workers=workers, mapper=mapper)
    seconds = time.perf_counter() - t0
    shutil.rmtree(out.parent)
    return seconds, len(episodes)


def _ray_task_cost(ray, repeats: int = 20) -> dict[str, float]:  # type: ignore[no-untyped-def]
    @ray.remote(num_cpus=1)
    def nothing() -> None:
        return None

    ray.get(nothing.remote())
    warm = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        ray.get(nothing.remote())
        warm.append(time.perf_counter() - t0)
    fresh = []
    for _ in range(3):
        task = ray.remote(num_cpus=1, max_calls=1)(lambda: None)  # each call on a new worker process
        t0 = time.perf_counter()
        ray.get(task.remote())
        fresh.append(time.perf_counter() - t0)
    return {"warm_task_ms": 1000 * statistics.median(warm), "fresh_worker_task_ms": 1000 * statistics.median(fresh)}


def _interleaved(job: str, configs: list[tuple[str, int, Callable[[], tuple[float, int]]]], repeats: int,
                 rows: list[dict[str, Any]]) -> None:
    """Each of ``configs`` (backend, workers, one timed run) once per repeat, in turn."""
    runs: list[list[tuple[float, int]]] = [[] for _ in configs]
    for _ in range(repeats):
        for i, (_, _, once) in enumerate(configs):
            runs[i].append(once())
    for (backend, workers, _), done in zip(configs, runs, strict=True):
        rates = [n / s for s, n in done]
        rows.append({"job": job, "backend": backend, "workers": workers, "per_s": statistics.median(rates),
                     "runs_per_s": rates, "seconds": [s for s, _ in done]})  # fmt: skip
        print(f"{job} {backend} x{workers}: {statistics.median(rates):.2f}/s", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", default="picks,probes,url,build")
    ap.add_argument("--picks", type=int, default=60)
    ap.add_argument("--probe-frames", type=int, default=24)
    ap.add_argument("--probe-points", type=int, default=64)
    ap.add_argument("--build-picks", type=int, default=240)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    jobs = set(args.jobs.split(","))
    if unknown := jobs - {"picks", "probes", "url", "build"}:
        ap.error(f"unknown jobs: {', '.join(sorted(unknown))}")
    ray = connect(None)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        _run(root, "local", 1, 4, None)  # meshes processed and cached before timing
        probes = ProbeConfig(points=args.probe_points)
        for job, picks, probing in (("picks", args.picks, None), ("probe points", args.probe_frames, probes)):
            if ("picks" if probing is None else "probes") in jobs:
                _interleaved(job, [(b, w, lambda b=b, w=w, n=picks, q=probing: _run(root, b, w, n, q))  # type: ignore[misc]
                                   for b in ("local", "ray") for w in (1, 2)], args.repeats, rows)  # fmt: skip
        if "url" in jobs:
            _interleaved("picks, local folder against a file:// URL",
                         [("local", 1, lambda: _run(root, "local", 1, args.picks, None)),
                          ("local, to the URL", 1, lambda: _run(root, "local", 1, args.picks, None, url=True))],
                         args.repeats, rows)  # fmt: skip
        if "build" in jobs:
            source = root / "episodes"
            collect(CollectConfig(out=source, picks=args.build_picks, objects="seen", seed=3, rearrange_every=10,
                                  created=CREATED, workers=2))  # fmt: skip
            episodes = sorted(source.glob("*.mcap"))
            _build(root, episodes, "local", 1)  # untimed: the first build pays the imports
            _interleaved("episodes built", [(b, w, lambda b=b, w=w: _build(root, episodes, b, w))  # type: ignore[misc]
                                            for b, w in (("local", 1), ("local", 2), ("ray", 2))], args.repeats, rows)  # fmt: skip
    cost = _ray_task_cost(ray)
    doc = {"cpu": cpu_model(), "args": vars(args) | {"out": str(args.out)}, "rows": rows, "ray_task": cost,
           "ray_version": ray.__version__}  # fmt: skip
    print(f"\n{doc['cpu']}, Ray {ray.__version__}; medians of {args.repeats}\n")
    print("| job | backend | workers | per second | x local 1 worker |\n|---|---|---|---|---|")
    for r in rows:
        base = next(x for x in rows if x["job"] == r["job"] and x["backend"] == "local" and x["workers"] == 1)
        print(f"| {r['job']} | {r['backend']} | {r['workers']} | {r['per_s']:.2f} | {r['per_s'] / base['per_s']:.2f} |")
    print(f"\nRay task round trip: {cost['warm_task_ms']:.1f} ms on a warm worker, "
          f"{cost['fresh_worker_task_ms']:.0f} ms on a fresh worker process")
    if args.out:
        args.out.write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
