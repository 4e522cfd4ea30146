"""The daemon's shutdown ends a task whose cancellation Python 3.11's ``asyncio.wait_for`` swallowed."""

from __future__ import annotations

import asyncio
import contextlib
import sys

from companion.task_stop import cancel_until_done


async def _sender_like_aiomqtts(confirmation: asyncio.Future, rounds: list[int]) -> None:
    """aiomqtt's publish: the confirmation awaited through ``wait_for``, then the sender's loop goes on."""
    await asyncio.wait_for(confirmation, 5.0)
    while True:
        rounds[0] += 1
        await asyncio.wait_for(asyncio.sleep(0.01), 5.0)


def _race(cancel) -> tuple[bool, int]:
    """Cancel the sender in the very loop iteration its confirmation arrives; return (ended, loops run after)."""

    async def main() -> tuple[bool, int]:
        confirmation = asyncio.get_running_loop().create_future()
        rounds = [0]
        task = asyncio.create_task(_sender_like_aiomqtts(confirmation, rounds))
        await asyncio.sleep(0)  # the sender now waits inside wait_for
        confirmation.set_result(None)
        await cancel(task)
        ended = task.done()
        if not ended:  # only the one-cancel case on 3.11 gets here; end it for the loop's sake
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
        return ended, rounds[0]

    return asyncio.run(main())


def test_one_cancel_is_lost_on_python_3_11_and_cancel_until_done_ends_the_task_anyway():
    async def cancel_once(task: asyncio.Task) -> None:
        task.cancel()
        await asyncio.wait({task}, timeout=0.3)

    async def cancel_until(task: asyncio.Task) -> None:
        left = await cancel_until_done([task], rounds=5, round_s=0.1)
        assert left == set()

    ended, _ = _race(cancel_once)
    # the bug this module exists for: on 3.11 the sender outlives its cancel (fixed in 3.12)
    assert ended is (sys.version_info >= (3, 12))
    ended, loops = _race(cancel_until)
    assert ended
    assert loops <= 20 if sys.version_info < (3, 12) else loops == 0  # one round of 0.1 s at 10 ms a loop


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
