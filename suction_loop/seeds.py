"""Which scenes serve which purpose: the seed ranges of training, development and test scenes.

A collection's seed fixes its scenes (``sim_collect.collector.episode_rng``). The loop collects
its training picks with seeds in ``TRAIN``; ``suction evaluate``, the loop's round tests and its
final tests use ``DEV``, as does any experiment that chooses a default. ``TEST`` is read by the
sealed benchmark's ``test`` split alone (``suction_loop.benchmark``): no default may be chosen on
its scenes, and a test checks that no other module names it.
"""

from __future__ import annotations

from suction_data.errors import ConfigError

TRAIN = range(0, 1_000_000)
DEV = range(1_000_000, 2_000_000)
TEST = range(9_000_000, 10_000_000)


def dev_seed(seed: int) -> int:
    """The collection seed of ``suction evaluate --seeds SEED`` (and of the loop's tests)."""
    if not 0 <= seed < len(DEV):
        raise ConfigError(f"test scene seed {seed} is out of range: 0 to {len(DEV) - 1}")
    return DEV.start + seed


def suite_seed(split: str, run_seed: int) -> int:
    """The collection seed of the sealed benchmark's scenes for a run of ``run_seed``: every row
    of one run plays these scenes, and each training seed has its own. ``dev`` scenes lie in the
    upper half of ``DEV``, away from ``suction evaluate``'s and the loop's tests."""
    if not 0 <= run_seed < 1000:
        raise ConfigError(f"run seed {run_seed} is out of range: 0 to 999")
    if split == "test":
        return TEST.start + run_seed
    if split == "dev":
        return DEV.start + len(DEV) // 2 + run_seed
    raise ConfigError(f"unknown split {split!r}; one of dev, test")


def benchmark_dev_seed(run_seed: int) -> int:
    """The sealed benchmark's ``dev`` scenes for a run of ``run_seed``, for an experiment that
    plays them outside the benchmark: it can name no test scene."""
    return suite_seed("dev", run_seed)
