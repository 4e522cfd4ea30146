"""Ending the daemon's tasks at shutdown, even the ones that swallowed their cancellation.

Python 3.11's ``asyncio.wait_for`` returns the result of a future that completes in the same loop iteration as
the cancellation of the task awaiting it, and the ``CancelledError`` is lost (CPython gh-86296, fixed in 3.12,
where ``wait_for`` is built on ``asyncio.timeout``). aiomqtt awaits every publish confirmation through
``wait_for``, so a companion stopped while a PUBACK or a socket write came in kept its sender task alive, and a
CI run saw the daemon outlive its SIGTERM. One ``cancel()`` is therefore not enough: a task still running after
a round is cancelled again, a bounded number of times.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Iterable

log = logging.getLogger(__name__)

CANCEL_ROUNDS = 10
CANCEL_ROUND_S = 0.2  # a cancelled task that does not end within this is cancelled again


async def cancel_until_done(tasks: Iterable[asyncio.Task], rounds: int = CANCEL_ROUNDS,
                            round_s: float = CANCEL_ROUND_S) -> set[asyncio.Task]:
    """Cancel ``tasks`` and wait for them, cancelling again whatever still runs; return the ones left running
    after ``rounds`` (each logged with its stack: a task that ignores cancellation is a bug to fix)."""
    tasks = list(tasks)
    pending = {t for t in tasks if not t.done()}
    for _ in range(rounds):
        if not pending:
            break
        for t in pending:
            t.cancel()
        _, pending = await asyncio.wait(pending, timeout=round_s)
    for t in tasks:
        if t.done() and not t.cancelled():
            t.exception()  # retrieved: a spawned task's error was logged where it happened, not again at exit
    for t in pending:
        log.error("task %s did not end after %d cancellations", t.get_name(), rounds)
        t.print_stack()
    return pending

