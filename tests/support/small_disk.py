"""A small tmpfs mounted for one test, so a record fills a real disk (ENOSPC from the kernel, no fakes) without
touching the machine's disks. Needs root (mount); unmounted whatever the test does."""

from __future__ import annotations

import contextlib
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest


@contextlib.contextmanager
def small_disk(where: Path, size_kib: int) -> Iterator[Path]:
    where.mkdir(parents=True, exist_ok=True)
    # CI runs as root: there a full disk that cannot be made is a failure, not a skip that hides the feature
    miss = pytest.fail if os.environ.get("CI") else pytest.skip
    if os.geteuid() != 0:
        miss("mounting a tmpfs needs root")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kib}k,mode=0777", "tmpfs", str(where)],
                       capture_output=True, text=True, timeout=10)
    if r.returncode != 0:
        miss(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield where
    finally:
        if subprocess.run(["umount", str(where)], capture_output=True, timeout=10).returncode != 0:
            subprocess.run(["umount", "-l", str(where)], capture_output=True, timeout=10)
