"""The Ray backend: the same episodes byte for byte as local workers (of any number), and a killed
worker's task retried without a duplicate or a missing attempt. On a local Ray instance of 2 CPUs."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

from sim_collect.backend import Backend
from sim_collect.collector import CollectConfig, collect
from sim_collect.policies import RandomPolicy
from sim_collect.probe import ProbeConfig
from sim_collect.scene import SceneConfig
from suction_data.episode import read_episode
from suction_data.errors import ConfigError

ray = pytest.importorskip("ray")
CREATED = "2026-01-01T00:00:00+00:00"
RAY = Backend("ray")


@pytest.fixture(scope="module", autouse=True)
def local_ray():  # type: ignore[no-untyped-def]
    # The tests' own policy below is sent by value: Ray's workers cannot import this file.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    ray.init(num_cpus=2, _node_ip_address="127.0.0.1", include_dashboard=False, log_to_driver=False,
             configure_logging=False)  # fmt: skip
    yield
    ray.shutdown()


def _config(out: Path, **kw: object) -> CollectConfig:
    base: dict[str, object] = dict(out=out, picks=8, objects="primitives", seed=5, workers=2, rearrange_every=2,
                                   created=CREATED, scene=SceneConfig(objects=(5, 6)))  # fmt: skip
    base.update(kw)
    return CollectConfig(**base)  # type: ignore[arg-type]


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.mcap"))}


def test_ray_tasks_write_the_local_workers_episodes_byte_for_byte(tmp_path: Path) -> None:
    local = collect(_config(tmp_path / "local", workers=1))
    on_ray = collect(_config(tmp_path / "ray", backend=RAY))
    assert _files(tmp_path / "ray") == _files(tmp_path / "local") and len(_files(tmp_path / "ray")) == 4
    assert (on_ray.picks, on_ray.successes, on_ray.outcomes) == (local.picks, local.successes, local.outcomes)
    assert on_ray.retried == 0
    # Committed by the tasks to a folder's URL (a shared filesystem here; an object store alike).
    url = (tmp_path / "shared").as_uri()
    collect(_config(tmp_path / "stage", backend=RAY, remote=url))
    assert _files(tmp_path / "shared") == _files(tmp_path / "local")
    # Probe-only collection, the heaviest job, too, on bins small enough to be emptied: the
    # shortfall's later waves run as tasks of their own.
    kw: dict[str, object] = dict(policy="probe-oracle", probes=ProbeConfig(points=20), scene=SceneConfig(objects=(2, 3)),
                                 rearrange_every=3)  # fmt: skip
    collect(_config(tmp_path / "p-local", workers=1, **kw))
    collect(_config(tmp_path / "p-ray", backend=RAY, **kw))
    assert _files(tmp_path / "p-ray") == _files(tmp_path / "p-local") and len(_files(tmp_path / "p-ray")) > 3


class DiesOnce:
    """The random policy, whose process dies at its fifth pick the first time a marker file is
    absent: a worker lost mid-episode."""

    name = "random"

    def __init__(self, marker: Path) -> None:
        self.marker, self.calls, self.inner = marker, 0, RandomPolicy()

    def __call__(self, frame, roi, rng: np.random.Generator):  # type: ignore[no-untyped-def]
        self.calls += 1
        if self.calls == 3 and not self.marker.exists():
            self.marker.write_text("died")
            os._exit(1)
        return self.inner(frame, roi, rng)


def test_a_killed_workers_task_is_retried_without_a_duplicate_or_a_missing_attempt(tmp_path: Path) -> None:
    collect(_config(tmp_path / "local"))
    result = collect(_config(tmp_path / "ray", backend=RAY), policy=DiesOnce(tmp_path / "marker"))
    assert (tmp_path / "marker").exists() and result.retried == 1
    assert _files(tmp_path / "ray") == _files(tmp_path / "local")
    assert not list((tmp_path / "ray").glob("*.partial"))
    attempts = [len(read_episode(p).attempts) for p in sorted((tmp_path / "ray").glob("*.mcap"))]
    assert result.picks == sum(attempts) == 8


def test_backend_options_are_checked(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="GUI"):
        _config(tmp_path / "x", backend=RAY, gui=True, workers=1)


def test_a_dataset_built_by_ray_tasks_is_the_one_process_build(tmp_path: Path) -> None:
    from suction_data.dataset import build_dataset
    from suction_data.dataset.manifest import read_manifest

    collect(_config(tmp_path / "episodes", workers=1, probes=ProbeConfig(points=10)))
    episodes = sorted((tmp_path / "episodes").glob("*.mcap"))
    build_dataset(episodes, tmp_path / "one")
    build_dataset(list(reversed(episodes)), tmp_path / "ray", mapper=RAY.map)

    def shards(root: Path) -> dict[str, bytes]:
        return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*.parquet"))}

    def stable(root: Path) -> dict:
        m = read_manifest(root)
        return {k: v for k, v in m.items() if k not in ("created", "updated", "lineage")}

    assert shards(tmp_path / "ray") == shards(tmp_path / "one") and shards(tmp_path / "one")
    assert stable(tmp_path / "ray") == stable(tmp_path / "one")
    assert (tmp_path / "ray" / "README.md").read_text() == (tmp_path / "one" / "README.md").read_text()
