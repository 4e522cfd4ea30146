"""The daemon's shutdown ends a task whose cancellation Python 3.11's ``asyncio.wait_for`` swallowed."""

from __future__ import annotations

import asyncio
import contextlib
import sys

from companion.task_stop import cancel_until_done


class _CountingTask(asyncio.Task):
    """A task that counts the cancellations asked of it."""

    cancels = 0

    def cancel(self, msg: object = None) -> bool:
        self.cancels += 1
        return super().cancel(msg)


async def _sender_like_aiomqtts(confirmation: asyncio.Future, rounds: list[int]) -> None:
    """aiomqtt's publish: the confirmation awaited through ``wait_for``, then the sender's loop goes on to wait for
    its next message (which never comes here, so nothing but a cancellation ends it)."""
    await asyncio.wait_for(confirmation, 5.0)
    while True:
        rounds[0] += 1
        await asyncio.Event().wait()


def _race(cancel) -> tuple[bool, int, int]:
    """Cancel the sender in the very loop iteration its confirmation arrives; return (ended, times the sender's
    loop ran after it, cancellations asked)."""

    async def main() -> tuple[bool, int, int]:
        confirmation = asyncio.get_running_loop().create_future()
        rounds = [0]
        task = _CountingTask(_sender_like_aiomqtts(confirmation, rounds))
        await asyncio.sleep(0)  # the sender now waits inside wait_for
        confirmation.set_result(None)
        await cancel(task)
        ended, cancels = task.done(), task.cancels
        if not ended:  # only the one-cancel case on 3.11 gets here; end it for the loop's sake
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
        return ended, rounds[0], cancels

    return asyncio.run(main())


def test_one_cancel_is_lost_on_python_3_11_and_cancel_until_done_ends_the_task_anyway():
    async def cancel_once(task: asyncio.Task) -> None:
        task.cancel()
        await asyncio.wait({task}, timeout=0.3)

    async def cancel_until(task: asyncio.Task) -> None:
        left = await cancel_until_done([task], rounds=5, round_s=0.1)
        assert left == set()

    fixed = sys.version_info >= (3, 12)
    ended, _, _ = _race(cancel_once)
    # the bug this module exists for: on 3.11 the sender outlives its cancel (fixed in 3.12)
    assert ended is fixed
    ended, loops, cancels = _race(cancel_until)
    assert ended
    # on 3.11 the first cancellation is swallowed, the sender goes on once and the second round's ends it
    assert (loops, cancels) == ((0, 1) if fixed else (1, 2))


def test_a_task_that_outlasts_the_rounds_is_reported_with_its_name(caplog):
    async def main() -> tuple[list[str], bool]:
        async def stubborn() -> None:
            for _ in range(5):  # swallows five cancellations, then lets the sixth through
                with contextlib.suppress(asyncio.CancelledError):
                    await asyncio.sleep(10.0)
            await asyncio.sleep(10.0)

        task = asyncio.create_task(stubborn(), name="stubborn")
        await asyncio.sleep(0)
        left = await cancel_until_done([task], rounds=3, round_s=0.05)
        names = [t.get_name() for t in left]
        await cancel_until_done([task], rounds=3, round_s=0.05)
        return names, task.cancelled()

    names, ended = asyncio.run(main())
    assert names == ["stubborn"]
    assert "task stubborn did not end after 3 cancellations" in caplog.text
    assert ended
