"""What a Dask worker must share with the client for its rows to be the client's: the source of the packages
that fly (quadrotor, quadlaws, companion, quadftc) and the data files they read (configs, missions), as one digest. The
same checkout, wheel or Docker image gives the same digest wherever it is installed (paths are relative)."""

from __future__ import annotations

import functools
import hashlib
import importlib
from pathlib import Path

from quadrotor.resources import configs_dir, missions_dir

PACKAGES = ("quadrotor", "quadlaws", "companion", "quadftc")


def _files(root: Path, pattern: str) -> list[Path]:
    return sorted(p for p in root.rglob(pattern) if p.is_file() and "__pycache__" not in p.parts)


@functools.cache
def code_fingerprint() -> str:
    h = hashlib.sha256()
    roots = [(name, Path(str(importlib.import_module(name).__file__)).resolve().parent, "*.py") for name in PACKAGES]
    roots += [("configs", configs_dir(), "*"), ("missions", missions_dir(), "*")]
    for label, root, pattern in roots:
        for f in _files(root, pattern):
            h.update(f"{label}/{f.relative_to(root).as_posix()}\0".encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]
