"""A client of a Dask scheduler the test has just started: connect once it listens, bounded in time."""

from __future__ import annotations

import time
from typing import Any


def connect(address: str, timeout_s: float, workers: int) -> Any:
    """A ``distributed.Client`` of ``address`` once it answers and has ``workers`` workers; raises after
    ``timeout_s`` for each (the scheduler refuses connections until it listens, which takes a moment)."""
    import distributed

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            client = distributed.Client(address, timeout="5s", set_as_default=False)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    client.wait_for_workers(workers, timeout=timeout_s)
    return client
