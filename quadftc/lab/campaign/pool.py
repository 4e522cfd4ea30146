"""The local engine's worker processes: one per core, each flying whole chunks on one kernel thread, while this
process (the only one that writes) turns the verdicts into Parquet parts.

Why processes rather than one parallel kernel per chunk: a parallel kernel waits at the end of each chunk for its
slowest thread (and a thread the OS takes away on a busy machine stalls the whole chunk), and the chunk's Python
work in between runs on one core while the others idle. Independent single-threaded workers keep every core on a
chunk all the time. A row does not depend on the thread count, so the rows are the same.

A worker must never outlive this process: it exits when its pipe closes (this process gone, by any death), and
on Linux the kernel sends it SIGKILL the moment this process dies (PR_SET_PDEATHSIG), even mid-chunk.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import socket
import subprocess
import sys
import threading
import traceback
from collections import deque
from collections.abc import Callable
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

import quadftc
from quadftc.lab.campaign.tasks import Task, run_task

OnResult = Callable[[Task, dict[str, list[Any]]], None]
IN_FLIGHT = 2  # tasks held by each worker: the next one is already there when a chunk ends
TAIL_MIN = 16  # the campaign's last chunks are halved down to this size, so that no worker waits long for another
_PR_SET_PDEATHSIG = 1
_stop = threading.Event()  # never set: the parent watch runs for the worker's life


def _die_with(parent: int) -> None:
    """Be killed when ``parent`` dies: PR_SET_PDEATHSIG where there is one, and a watch on the parent id
    everywhere (it also covers the instant between our start and the prctl)."""
    if sys.platform.startswith("linux"):
        # a libc without prctl: the watch below does it alone
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)

    def watch() -> None:
        while not _stop.wait(0.5):
            if os.getppid() != parent:
                os._exit(1)

    if os.getppid() != parent:
        os._exit(1)
    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _serve(conn: Connection, parent: int) -> None:
    _die_with(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C is the parent's to handle; it then closes our pipe
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        try:
            reply: tuple[str, Any] = ("ok", run_task(task))
        except BaseException:
            reply = ("error", traceback.format_exc())
        try:
            conn.send(reply)
        except (BrokenPipeError, OSError):
            return


def main(argv: list[str]) -> None:
    """A worker: ``python -m quadftc.lab.campaign.pool FD PARENT_PID``, FD its end of a socket pair."""
    _serve(Connection(int(argv[0])), int(argv[1]))


def _start_worker() -> tuple[subprocess.Popen[bytes], Connection]:
    mine, theirs = socket.socketpair()
    # Not multiprocessing's spawn: that re-runs the caller's main module in the child (a script without a
    # __main__ guard would start a campaign in every worker). A plain interpreter with this very quadftc first on
    # its path (-P: not the working directory, which may hold another checkout), and one kernel thread.
    root = str(Path(quadftc.__file__).resolve().parents[1])
    env = {**os.environ, "NUMBA_NUM_THREADS": "1",
           "PYTHONPATH": os.pathsep.join([root, *filter(None, [os.environ.get("PYTHONPATH")])])}
    try:
        proc = subprocess.Popen([sys.executable, "-P", "-m", "quadftc.lab.campaign.pool", str(theirs.fileno()),
                                 str(os.getpid())], pass_fds=(theirs.fileno(),), env=env, stdin=subprocess.DEVNULL)
    finally:
        theirs.close()
    return proc, Connection(mine.detach())


class WorkerError(RuntimeError):
    pass


def _split(task: Task) -> tuple[Task, Task]:
    h = task.size // 2
    return (Task(task.law, task.flags, task.flight_ids[:h], task.vehicle_flags[:h]),
            Task(task.law, task.flags, task.flight_ids[h:], task.vehicle_flags[h:]))


def _next(queue: deque[Task], workers: int) -> Task:
    """The next task to hand out: near the end (fewer queued than workers hold), halved while it is big, the
    other half queued first. A row does not depend on its chunk, so this changes only how the work is cut."""
    task = queue.popleft()
    while len(queue) < workers * IN_FLIGHT and task.size >= 2 * TAIL_MIN:
        task, rest = _split(task)
        queue.appendleft(rest)
    return task


def run_pool(tasks: list[Task], on_result: OnResult, workers: int) -> None:
    """Run ``tasks`` on ``workers`` spawned processes, handing each result to ``on_result`` in this process as
    it comes. Any failure (a task's exception, a worker's death) stops the campaign with the worker's message."""
    queue = deque(tasks)
    procs: list[subprocess.Popen[bytes]] = []
    conns: dict[Connection, tuple[subprocess.Popen[bytes], deque[Task]]] = {}
    finished = False
    try:
        for _ in range(min(workers, len(tasks))):
            proc, mine = _start_worker()
            procs.append(proc)
            held: deque[Task] = deque()
            conns[mine] = (proc, held)
            for _ in range(IN_FLIGHT):
                if queue:
                    held.append(_next(queue, workers))
                    mine.send(held[-1])
        while any(held for _, held in conns.values()):
            for conn in wait([c for c, (_, held) in conns.items() if held]):
                assert isinstance(conn, Connection)
                proc, held = conns[conn]
                try:
                    status, value = conn.recv()
                except (EOFError, OSError):
                    code = proc.wait(timeout=5)
                    raise WorkerError(f"a campaign worker (pid {proc.pid}) died (exit code {code}) "
                                      f"flying flights {held[0].flight_ids[0]}..{held[0].flight_ids[-1]}") from None
                task = held.popleft()
                if status != "ok":
                    raise WorkerError(f"flights {task.flight_ids[0]}..{task.flight_ids[-1]} failed in a "
                                      f"worker:\n{value}")
                if queue:
                    held.append(_next(queue, workers))
                    conn.send(held[-1])
                on_result(task, value)
        finished = True
    finally:
        for conn in conns:
            with contextlib.suppress(OSError):
                conn.send(None)
            conn.close()
        for proc in procs:
            if finished:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=5)
            if proc.poll() is None:  # stopped mid-chunk (a signal, an error): its chunks are flown again on resume
                proc.kill()
                proc.wait(timeout=5)


if __name__ == "__main__":
    main(sys.argv[1:])
