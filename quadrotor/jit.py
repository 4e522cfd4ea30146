"""The one switch between compiled and interpreted numerical kernels.

Kernels are plain functions on numpy arrays and floats (no objects, no allocation per step), so numba can
compile them unchanged. Set ``QUADFTC_JIT=0`` to run them as ordinary Python: slower, same equations, handy
under a debugger. numba is a dependency of the project; where it cannot be imported every kernel runs
interpreted too.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

# The packages that hold kernels or call them; tests and benchmarks beside them at the root do not count.
_PACKAGES = ("quadrotor", "mavframe", "quadlaws", "sitl_plant", "companion", "quadftc")

_WANT_JIT = os.environ.get("QUADFTC_JIT", "1") not in ("0", "false", "no")


def _source_hash() -> str:
    """A hash of every source file of the project's packages. numba's on-disk cache is keyed on the file that holds
    a kernel, not on the kernels it calls from other files, so an edited callee would leave callers stale."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    sources = (p for pkg in _PACKAGES for p in (root / pkg).rglob("*.py"))
    for path in sorted(sources):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _use_versioned_cache() -> None:
    if "NUMBA_CACHE_DIR" in os.environ:  # set on purpose (e.g. the Docker image, compiled at build time)
        return
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "quadftc" / "numba"
    here = base / _source_hash()
    try:
        here.mkdir(parents=True, exist_ok=True)
        for old in base.iterdir():  # caches of other versions of the sources are dead weight
            if old != here and old.is_dir() and time.time() - old.stat().st_mtime > 3600:
                shutil.rmtree(old, ignore_errors=True)
    except OSError:
        return  # numba falls back to its own locations
    os.environ["NUMBA_CACHE_DIR"] = str(here)


if _WANT_JIT:
    _use_versioned_cache()

try:  # pragma: no cover - depends on the environment
    import numba as _numba_module
except ImportError:  # pragma: no cover
    _numba_module = None
_numba = _numba_module if _WANT_JIT else None
JIT_ENABLED = _numba is not None


def thread_count() -> int:
    """numba's thread count (every core, or NUMBA_NUM_THREADS), with or without QUADFTC_JIT; 1 without numba."""
    return int(_numba_module.get_num_threads()) if _numba_module is not None else 1


def numba_types() -> Any:
    """numba's type module, for a signature compiled ahead of a call (only where JIT_ENABLED)."""
    assert _numba is not None
    return _numba.types


def kernel(fn: F) -> F:
    """Compile ``fn`` with numba (nopython, cached on disk, no fastmath) when available.

    fastmath stays off: lockstep flights must be bit-identical run to run and across processes.
    """
    if _numba is None:
        return fn
    return _numba.njit(cache=True, fastmath=False, nogil=True)(fn)  # type: ignore[no-any-return]


def borrowing_kernel(fn: F) -> F:
    """Like :func:`kernel`, compiled without numba's reference counting (``_nrt=False``): for the kernels of the
    vehicle-step path, which only read and write arrays their caller owns and never allocate or keep one.

    With reference counting, every view a kernel takes (``k[4]``, ``out[O_REF:O_REF + 10]``) costs an atomic
    increment and decrement of its array's count: measured, about half of the batch loop's time went to those two
    instructions (benchmarks/bench_core.py, perf). The arithmetic is untouched, so every path stays bit-identical.
    A kernel that allocates fails to compile here (numba names the allocation): use :func:`kernel` for it.
    ``_nrt`` is a numba option of long standing that its own test suite uses, not part of its documented API:
    tests/test_kernels.py flies a control period through kernels compiled both ways and requires the same bits, so
    a numba upgrade that changed it would show there.
    """
    if _numba is None:
        return fn
    return _numba.njit(cache=True, fastmath=False, nogil=True, _nrt=False)(fn)  # type: ignore[no-any-return]


def vector_kernel(fn: F) -> F:
    """Like :func:`borrowing_kernel`, with numpy's error model (``error_model="numpy"``): for the kernels whose
    loops over the vehicles of a block the compiler must vectorise (quadrotor.physics.advance_block).

    Under Python's error model every float division checks its divisor for zero to raise ZeroDivisionError; that
    check is an exit from the loop, and LLVM does not vectorise a loop with one (its remark: "Early exit loop").
    Without it the division is the same IEEE division, so the bits are those of every other path; the divisors
    there (the vehicle's mass, the substep) are validated positive before any flight.
    """
    if _numba is None:
        return fn
    return _numba.njit(cache=True, fastmath=False, nogil=True, _nrt=False,  # type: ignore[no-any-return]
                       error_model="numpy")(fn)


def inline_kernel(fn: F) -> F:
    """Like :func:`kernel`, and inlined into every compiled caller at numba's IR level (``inline="always"``): for
    the small steps the framework calls once a control period through a seam (quadlaws.law_kernels), so that the
    seam costs no call at run time. The same operations in the same order: the results stay bit-identical. Called
    from Python it is an ordinary kernel."""
    if _numba is None:
        return fn
    return _numba.njit(cache=True, fastmath=False, nogil=True, inline="always")(fn)  # type: ignore[no-any-return]


def parallel_kernel(fn: F) -> F:
    """Like :func:`kernel`, with ``prange`` loops spread over the machine's cores."""
    if _numba is None:
        return fn
    return _numba.njit(cache=True, fastmath=False, nogil=True, parallel=True)(fn)  # type: ignore[no-any-return]


prange = _numba.prange if _numba is not None else range

COMPILE_NOTICE = ("compiling the numerical kernels: the first run of this version of the code takes 10-30 s more; "
                  "later runs load them from the cache")


def cache_is_cold(folder: str | None) -> bool:
    """True when the kernels will be compiled rather than loaded: numba is on and its cache folder holds no kernel
    (a fresh install, or sources edited since the last run)."""
    if _numba is None or not folder:
        return False
    return not any(Path(folder).rglob("*.nbi"))


# Taken when this module is first imported: a command may compile a kernel or two while it checks its arguments,
# before it gets to say anything.
COLD_AT_START = cache_is_cold(os.environ.get("NUMBA_CACHE_DIR"))
_announced = False


def announce_first_compile(stream: Any = None) -> bool:
    """Say so in one line, once, when this process started with a cold cache, so a silent first run does not look
    like a hang."""
    global _announced
    if not COLD_AT_START or _announced:
        return False
    _announced = True
    print(COMPILE_NOTICE, file=stream if stream is not None else sys.stderr, flush=True)
    return True
