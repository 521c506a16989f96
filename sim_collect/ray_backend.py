"""The Ray backend of a collection: each worker's share of a wave runs as one Ray task, exactly as
a local worker process runs it (``collector.Share``: the same episodes, each from its own seed
stream), so a collection gives the same episodes byte for byte on either backend.

A task always runs with ``resume``: a task that Ray retries after its worker died (a lost node, a
preempted machine, an out-of-memory kill) keeps the episodes it finished and collects again, the
same, the one it was cut in, which had been written under a temporary name (``.mcap.partial``) and
is never mistaken for a finished file. The driver counts each task's starts: a start after the first
is a retry. Ray is imported only here, and only when a collection asks for it
(``pip install 'suction-toolkit[ray]'``). Every node must see the catalog's files and the output
folder at the same paths (a shared disk).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from sim_collect.errors import SimulationError
from suction_data.errors import ConfigError, SuctionError

if TYPE_CHECKING:
    from sim_collect.collector import Share, _Plan, _SimSetup
    from sim_collect.policies import Policy

#: How often Ray runs a task again after its worker process died.
RETRIES = 3


def ray_module() -> Any:
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "the ray backend needs Ray, which is not installed: pip install 'suction-toolkit[ray]'"
        ) from None
    return ray


def connect(address: str | None) -> Any:
    """Ray, connected: to the cluster at ``address`` (``auto``: the one this machine belongs to),
    or to a local instance started here when None (or one this process already started)."""
    ray = ray_module()
    if not ray.is_initialized():
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=False, configure_logging=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise SimulationError(f"cannot connect to Ray at {address or 'a new local instance'}: {exc}") from None
    return ray


def _task(setup: _SimSetup, plan: _Plan, policy: Policy, share: Share, events: Any) -> None:
    from sim_collect.collector import _sim_worker

    worker = share.worker
    events.put((worker, "start", None))
    try:
        _sim_worker(setup, replace(plan, resume=True), policy, share, lambda kind, data: events.put((worker, kind, data)))
    except SuctionError as exc:
        # Sent as text: an error of ours is the user's to read, not Ray's to retry.
        events.put((worker, "error", str(exc)))


def run_tasks(
    setup: _SimSetup,
    plan: _Plan,
    policy: Policy,
    shares: list[Share],
    handle: Callable[[str, object], None],
    address: str | None,
) -> int:
    """Run a wave's shares as Ray tasks, feeding their events to ``handle``; returns the number of
    retried tasks. Progress counts during a retry may run ahead (the cut episode's
    attempts are counted again); ``collect`` adds up each episode once, as first reported."""
    ray = connect(address)
    from ray.util.queue import Empty, Queue

    events = Queue()
    task = ray.remote(num_cpus=1, max_retries=RETRIES)(_task)
    refs = {task.remote(setup, plan, policy, share, events): share.worker for share in shares}
    starts: dict[int, int] = {}
    pending = dict(refs)
    try:
        while True:
            try:
                for worker, kind, data in events.get_nowait_batch(events.qsize()) or [events.get(timeout=0.5)]:
                    if kind == "start":
                        starts[worker] = starts.get(worker, 0) + 1
                    elif kind == "error":
                        raise SuctionError(f"worker {worker}: {data}")
                    else:
                        handle(kind, data)
            except Empty:
                pass
            if not pending:
                break
            done, _ = ray.wait(list(pending), timeout=0, num_returns=len(pending))
            for ref in done:
                try:
                    ray.get(ref)
                except ray.exceptions.RayError as exc:
                    raise SimulationError(
                        f"collector worker {pending[ref]} failed on Ray after {RETRIES} retries: {exc}"
                    ) from None
                del pending[ref]
            if not pending:
                time.sleep(0.2)  # the last events of a finished task may still be on their way
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        ray.kill(events.actor)
    return sum(n - 1 for n in starts.values())


def map_tasks(fn: Callable[..., Any], jobs: list[tuple[Any, ...]], address: str | None) -> list[Any]:
    """``[fn(*job) for job in jobs]``, each job a Ray task of one CPU, run side by side (retried as
    collection tasks are, so ``fn`` must be safe to run again: the toolkit's evaluations resume).
    ``fn`` must be importable on every node (a function of an installed module). An error of ours
    in a task is raised here as it was raised there."""
    ray = connect(address)
    task = ray.remote(num_cpus=1, max_retries=RETRIES)(fn)
    refs = [task.remote(*job) for job in jobs]
    try:
        return list(ray.get(refs))
    except BaseException as exc:
        for ref in refs:  # the others' work is not wanted: a rerun resumes what they finished
            ray.cancel(ref, force=True)
        if isinstance(exc, ray.exceptions.RayTaskError) and isinstance(exc.cause, SuctionError):
            raise exc.cause from None
        if isinstance(exc, ray.exceptions.RayError):
            raise SimulationError(f"a Ray task failed: {exc}") from None
        raise


__all__ = ["RETRIES", "connect", "map_tasks", "ray_module", "run_tasks"]
