"""The processes a test starts: their environment, and their end (SIGTERM, SIGKILL if they have not gone)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def child_env() -> dict[str, str]:
    """This process's environment with the checkout first on PYTHONPATH (``python -m sitl_plant`` runs this tree's
    code whatever is installed) and MAVLink 2 (pymavlink reads MAVLINK20 before its first import)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["MAVLINK20"] = "1"
    return env


def stop_process(proc: subprocess.Popen, timeout: float = 10.0) -> int | None:
    """Terminate ``proc`` (if it still runs) and return its exit code; killed after ``timeout`` s (then -9)."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
    return proc.returncode
