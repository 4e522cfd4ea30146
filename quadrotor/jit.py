"""The one switch between compiled and interpreted numerical kernels.

Kernels are plain functions on numpy arrays and floats (no objects, no allocation per step), so numba can
compile them unchanged. Set ``QUADFTC_JIT=0`` to run them as ordinary Python: slower, same equations, handy
under a debugger. numba is a dependency of the project; where it cannot be imported every kernel runs
interpreted too.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

# The packages whose modules may hold kernels or what kernels use; tests and benchmarks beside them do not count.
_PACKAGES = ("quadrotor", "mavframe", "quadlaws", "sitl_plant", "companion", "quadftc")
# A module defines kernels when it applies one of this module's decorators (``@borrowing_kernel``) or calls one, as
# quadlaws.law_kernels does on the parts it compiles; numba's own njit counts, and so, harmlessly, does any call of
# a function whose name ends in "kernel" (quadlaws.controller's control_kernel, whose module is reached anyway).
_DEFINES_KERNEL = re.compile(r"@[\w.]*kernel\b|kernel\(|njit\(")
_IMPORT = re.compile(r"(?m)^\s*(?:from\s+([\w.]+)\s+import\s+(\([^)]*\)|[^\n]*)|import\s+([^\n]+))")

_WANT_JIT = os.environ.get("QUADFTC_JIT", "1") not in ("0", "false", "no")


def _module_files(modules: dict[str, Path], dotted: str) -> list[Path]:
    """The project files that ``import dotted`` runs: every package ``__init__`` on the way and the module."""
    parts = dotted.split(".")
    return [modules[m] for m in (".".join(parts[:i]) for i in range(1, len(parts) + 1)) if m in modules]


def _imported_files(modules: dict[str, Path], text: str) -> set[Path]:
    """The project files a module's imports name, wherever they stand (a function-level import counts too)."""
    found: set[Path] = set()
    for frm, names, plain in _IMPORT.findall(text):
        if frm:
            found.update(_module_files(modules, frm))
            for name in re.findall(r"[A-Za-z_]\w*", names if "(" in names else names.split("#")[0]):
                found.update(_module_files(modules, f"{frm}.{name}"))  # ``from pkg import submodule``
        else:
            for name in plain.split("#")[0].split(","):
                found.update(_module_files(modules, name.split(" as ")[0].strip()))
    return found


def kernel_sources(root: Path) -> list[Path]:
    """The source files the compiled kernels depend on: each module that defines a kernel, and every project
    module it imports, transitively (the kernels it calls, the constants numba freezes into it, and what those
    import). A CLI, the plant's FTP server or the companion's MQTT bridge is not among them, so editing one leaves
    the cache warm; editing anything a kernel can reach recompiles every kernel."""
    modules: dict[str, Path] = {}
    for path in (p for pkg in _PACKAGES for p in (root / pkg).rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    text = {p: p.read_text(encoding="utf-8", errors="replace") for p in modules.values()}
    todo = [p for p, t in text.items() if _DEFINES_KERNEL.search(t)]
    seen: set[Path] = set()
    while todo:
        p = todo.pop()
        if p not in seen:
            seen.add(p)
            todo.extend(_imported_files(modules, text[p]) - seen)
    return sorted(seen)


def _source_hash() -> str:
    """A hash of the sources the kernels depend on (:func:`kernel_sources`), naming the cache folder.

    numba's on-disk cache is keyed on the file that holds a kernel (its time stamp and size), not on the kernels it
    calls or the constants it reads from other files, so an edited callee would leave its callers stale; a folder
    per hash of them all is the invalidation numba lacks. A law from a file is hashed with this and its own
    package (quadlaws.law_kernels.sources_hash)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in kernel_sources(root):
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


_VERSIONED = _WANT_JIT and "NUMBA_CACHE_DIR" not in os.environ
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

_ROOT = Path(__file__).resolve().parents[1]
# numba's own locators after ours, in numba's order (numba.core.caching.CacheImpl._locator_classes)
_LOCATORS = ("quadrotor.jit.CheckoutCacheLocator,UserProvidedCacheLocator,InTreeCacheLocator,UserWideCacheLocator,"
             "IPythonCacheLocator,ZipCacheLocator")

if _numba is not None:  # defined in every process: one started by us inherits the variable below
    try:
        from numba.core.caching import UserProvidedCacheLocator
    except ImportError:  # pragma: no cover - a numba that moved it: its own locators, keyed on the checkout's path
        UserProvidedCacheLocator = None

    if UserProvidedCacheLocator is not None:
        class CheckoutCacheLocator(UserProvidedCacheLocator):  # type: ignore[misc, valid-type]
            """numba's locator for a cache folder of our choosing, with the checkout's own files filed by their path
            inside the checkout rather than by their absolute path: a fresh clone elsewhere (CI) finds the kernels
            an earlier clone of the same sources compiled (numba checks each file's content, by hash, anyway)."""

            @classmethod
            def get_suitable_cache_subpath(cls, py_file: str) -> str:
                try:
                    rel = Path(py_file).resolve().parent.relative_to(_ROOT)
                except ValueError:  # a law from a file elsewhere, a generated module: numba's own naming
                    return str(super().get_suitable_cache_subpath(py_file))
                if not rel.parts or rel.parts[0] not in _PACKAGES:
                    # a law file inside the checkout but outside the packages (tests/law_files, examples) is loaded
                    # as a module named after its absolute path (quadlaws.registry), and its cached kernels name that
                    # module: another checkout's entry would name a module this one never loads
                    return str(super().get_suitable_cache_subpath(py_file))
                return "checkout_" + "_".join(rel.parts)

        if _VERSIONED:
            # through the environment, so that numba's re-reading of its NUMBA_* variables keeps it, and the
            # processes a command starts (which inherit the cache folder too) use it as well
            os.environ.setdefault("NUMBA_CACHE_LOCATOR_CLASSES", _LOCATORS)
            _numba.config.CACHE_LOCATOR_CLASSES = os.environ["NUMBA_CACHE_LOCATOR_CLASSES"]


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
