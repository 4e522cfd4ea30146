"""The daemons a flight starts (sitl_plant, companion) as child processes that cannot outlive it.

Each child gets its own session (a Ctrl-C in the terminal reaches only ``quadftc``, which then disarms and stops
the children in order) and, on Linux, ``PR_SET_PDEATHSIG`` = SIGTERM, so even a ``quadftc`` killed by SIGKILL
takes its children with it. :class:`Children` is a context manager: leaving it, normally or by an exception,
sends SIGTERM to every child still running, waits a bounded time, then SIGKILLs what is left.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import quadrotor

TERM_TIMEOUT_S = 5.0
PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


def child_env() -> dict[str, str]:
    """The environment of a child: the source tree on PYTHONPATH (no install needed). MAVLink 2 needs nothing here:
    each daemon imports pymavlink through mavframe.dialect, which sets it."""
    env = dict(os.environ)
    src = str(Path(quadrotor.__file__).resolve().parents[1])  # the directory that holds the packages
    paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    if src not in paths:
        env["PYTHONPATH"] = os.pathsep.join([src, *paths])
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


@dataclass
class Child:
    name: str
    argv: list[str]
    popen: subprocess.Popen[bytes]
    log_path: Path

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    def log_text(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def last_log_line(self) -> str:
        lines = [ln for ln in self.log_text().splitlines() if ln.strip()]
        return lines[-1].strip() if lines else "(no output)"

    def stop(self, timeout_s: float = TERM_TIMEOUT_S, term: bool = True) -> int:
        """SIGTERM (unless already sent: a second one could land after the daemon has put back the default
        handler, mid-shutdown), wait up to ``timeout_s``, then SIGKILL; returns the exit code (negative: killed
        by a signal)."""
        if self.popen.poll() is None:
            if term:
                with contextlib.suppress(ProcessLookupError):
                    self.popen.send_signal(signal.SIGTERM)
            try:
                self.popen.wait(timeout_s)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    self.popen.kill()
                self.popen.wait(timeout_s)
        return int(self.popen.returncode)


@dataclass
class Children:
    """Every process one flight starts; stopped in reverse order of starting when the context ends."""

    log_dir: Path
    children: list[Child] = field(default_factory=list)

    def __enter__(self) -> Children:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()

    def start(self, name: str, module: str, args: list[str]) -> Child:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f"{name}.log"
        argv = [sys.executable, "-m", module, *args]
        with open(log_path, "wb") as log:
            popen = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                     env=child_env(), start_new_session=True,
                                     preexec_fn=_die_with_parent if sys.platform == "linux" else None)
        child = Child(name, argv, popen, log_path)
        self.children.append(child)
        self._write_manifest()
        return child

    def _write_manifest(self) -> None:
        """logs/processes.json: each child's pid and command line (to reproduce a flight by hand, and for tests
        that check nothing is left running)."""
        entries = [{"name": c.name, "pid": c.pid, "argv": c.argv} for c in self.children]
        tmp = self.log_dir / "processes.json.tmp"
        tmp.write_text(json.dumps(entries, indent=2) + "\n")
        os.replace(tmp, self.log_dir / "processes.json")  # readers never see half a file

    @property
    def pids(self) -> list[int]:
        return [c.pid for c in self.children]

    def dead(self) -> Child | None:
        """The first child that has exited, if any."""
        return next((c for c in self.children if not c.alive()), None)

    def stop_all(self, timeout_s: float = TERM_TIMEOUT_S) -> dict[str, int]:
        codes: dict[str, int] = {}
        # SIGTERM everyone first, so both daemons shut down in parallel, then collect (and kill stragglers).
        for c in reversed(self.children):
            if c.alive():
                with contextlib.suppress(ProcessLookupError):
                    c.popen.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        for c in reversed(self.children):
            codes[c.name] = c.stop(max(0.1, deadline - time.monotonic()), term=False)
        return codes


def pid_running(pid: int) -> bool:
    """Whether a process with this pid exists and is not a zombie (Linux: /proc; elsewhere: kill 0)."""
    stat = Path(f"/proc/{pid}/stat")
    if stat.parent.parent.is_dir() and Path("/proc/self").exists():
        try:
            text = stat.read_text()
        except OSError:
            return False
        return text.rsplit(")", 1)[-1].split()[0] != "Z"
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
