"""Where a campaign's tasks run.

``local`` (the default) flies them on this machine: with several cores and several chunks, on one spawned
single-threaded worker process per core (quadftc.lab.campaign.pool), this process writing the results; with one
core or one chunk, in this process, the batch kernel spreading the chunk over the cores (numba's prange).
``dask`` submits each task to a Dask distributed scheduler; a worker runs the very same function (quadftc must
be installed there). All hand each finished task to ``on_result`` as it comes, in whatever order the tasks
finish.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

from quadftc.lab.campaign.fingerprint import code_fingerprint
from quadftc.lab.campaign.pool import run_pool
from quadftc.lab.campaign.tasks import Task, run_task
from quadrotor.jit import thread_count

ENGINES = ("local", "dask")
OnResult = Callable[[Task, dict[str, list[Any]]], None]


def local_workers() -> int:
    """The local engine's worker count: the kernel's thread count (every core, or NUMBA_NUM_THREADS)."""
    return thread_count()


def run_local(tasks: list[Task], on_result: OnResult, workers: int | None = None) -> None:
    workers = local_workers() if workers is None else workers
    if workers > 1 and len(tasks) > 1:
        run_pool(tasks, on_result, workers)
        return
    for task in tasks:
        on_result(task, run_task(task))


def run_dask(tasks: list[Task], on_result: OnResult, scheduler: str, name: str) -> None:
    try:
        from distributed import Client, as_completed  # optional: the campaign extra
    except ImportError:
        raise RuntimeError("--engine dask needs dask distributed: pip install 'quadftc[campaign]'") from None
    try:
        client = Client(scheduler, timeout="20s")
    except (OSError, TimeoutError) as exc:
        raise RuntimeError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    futures: dict[Any, Task] = {}
    try:
        _check_workers(client, scheduler)

        mine = code_fingerprint()
        for task in tasks:
            # A key per chunk and run: a re-run after an interruption must not meet a cancelled run's keys.
            key = f"quadftc-campaign-{name}-{task.flight_ids[0]}-{task.size}"
            futures[client.submit(run_task, replace(task, fingerprint=mine), key=key, retries=2)] = task
        for fut in as_completed(futures):
            on_result(futures[fut], fut.result())
            fut.release()
    finally:
        for fut in list(futures):
            fut.cancel()
        client.close(timeout=5)


def _check_workers(client: Any, scheduler: str) -> None:
    """Refuse workers that run another quadftc: their rows would differ from this one's (or their tasks fail)."""
    mine = code_fingerprint()
    # A worker without this function (an older quadftc) answers with its exception: another quadftc too.
    theirs = {addr: fp if isinstance(fp, str) else f"none: {fp!r}"[:80]
              for addr, fp in client.run(code_fingerprint, on_error="return").items()}
    other = sorted(addr for addr, fp in theirs.items() if fp != mine)
    if other:
        raise RuntimeError(f"--scheduler {scheduler}: worker(s) {', '.join(other)} run another quadftc (code "
                           f"fingerprint {theirs[other[0]]}, here {mine}); allowed: workers with this very quadftc "
                           "(the same source, configs and missions)")
