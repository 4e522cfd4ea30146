"""The one switch between compiled and interpreted numerical kernels.

Kernels are plain functions on numpy arrays and floats (no objects, no allocation per step), so numba can
compile them unchanged. Set ``QUADFTC_JIT=0`` to run them as ordinary Python: slower, same equations, handy
under a debugger. numba is optional; without it every kernel runs interpreted.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

_WANT_JIT = os.environ.get("QUADFTC_JIT", "1") not in ("0", "false", "no")

try:  # pragma: no cover - depends on the environment
    if not _WANT_JIT:
        raise ImportError
    import numba as _numba

    JIT_ENABLED = True
except ImportError:  # pragma: no cover
    _numba = None
    JIT_ENABLED = False


def kernel(fn: F) -> F:
    """Compile ``fn`` with numba (nopython, cached on disk, no fastmath) when available.

    fastmath stays off: lockstep flights must be bit-identical run to run and across processes.
    """
    if _numba is None:
        return fn
    return _numba.njit(cache=True, fastmath=False, nogil=True)(fn)  # type: ignore[no-any-return]


def parallel_kernel(fn: F) -> F:
    """Like :func:`kernel`, with ``prange`` loops spread over the machine's cores."""
    if _numba is None:
        return fn
    return _numba.njit(cache=True, fastmath=False, nogil=True, parallel=True)(fn)  # type: ignore[no-any-return]


prange = _numba.prange if _numba is not None else range
