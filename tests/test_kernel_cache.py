"""The numba cache (quadrotor.jit): its key is the sources the kernels depend on, and only those; inside it the
checkout's kernels are filed by their place in the checkout, not by its path on the disk."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from quadrotor.jit import JIT_ENABLED, _source_hash, kernel_sources

ROOT = Path(__file__).resolve().parents[1]


def _tree(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


TREE = {
    "quadrotor/__init__.py": "",
    "quadrotor/jit.py": "def kernel(fn):\n    return fn\n",
    # no kernel here, but a kernel reads its constant (numba freezes it into the compiled code)
    "quadrotor/layout.py": "N = 12\n",
    # a kernel called by a kernel in another file
    "quadrotor/callee.py": ("from quadrotor.jit import inline_kernel\n\n@inline_kernel\ndef twice(x):\n"
                            "    return 2 * x\n"),
    "quadrotor/physics.py": ("from quadrotor import callee\nfrom quadrotor.jit import (\n    borrowing_kernel,\n)\n"
                             "from quadrotor.layout import N\n\n@borrowing_kernel\ndef step(x):\n"
                             "    return callee.twice(x) + N\n"),
    "quadrotor/helper.py": "def lazy():\n    import quadrotor.deep as d  # a function-level import counts too\n",
    "quadrotor/deep.py": "K = 1\n",
    "quadftc/__init__.py": "",
    "quadftc/lab.py": "from quadrotor.jit import parallel_kernel\nfrom quadrotor.helper import lazy\n\n"
                      "run = parallel_kernel(lambda x: x)\n",
    # imports kernels and quadrotor.jit, defines none: a caller, not a dependency
    "quadftc/cli.py": "from quadrotor.jit import announce_first_compile\nfrom quadftc.lab import run\n",
    "quadftc/ftp.py": "import os\n",
}


def test_the_kernels_modules_and_everything_they_import_are_hashed_and_nothing_else(tmp_path):
    _tree(tmp_path, TREE)
    got = {p.relative_to(tmp_path).as_posix() for p in kernel_sources(tmp_path)}
    assert got == {"quadrotor/__init__.py", "quadrotor/jit.py", "quadrotor/layout.py", "quadrotor/callee.py",
                   "quadrotor/physics.py", "quadrotor/helper.py", "quadrotor/deep.py",
                   "quadftc/lab.py"}


def test_on_the_real_tree_every_kernel_module_is_in_the_key_and_the_daemons_io_and_clis_are_not():
    got = {p.relative_to(ROOT).as_posix() for p in kernel_sources(ROOT)}
    for kernel_module in ("quadrotor/physics.py", "quadrotor/trig.py", "quadlaws/builtin_laws.py",
                          "quadlaws/law_kernels.py", "quadftc/lab/batch.py", "quadftc/lab/verdict.py"):
        assert kernel_module in got
    assert "quadlaws/controller.py" in got  # holds the state offsets the kernels index with
    for outside in ("sitl_plant/ftp.py", "companion/mqtt_bridge.py", "quadftc/cli/simulate.py", "quadftc/cli/fly.py"):
        assert outside not in got
    decorated = {p.relative_to(ROOT).as_posix() for pkg in ("quadrotor", "quadlaws", "quadftc", "sitl_plant",
                                                            "companion", "mavframe")
                 for p in (ROOT / pkg).rglob("*.py") if "@borrowing_kernel\n" in p.read_text()
                 or "@inline_kernel\n" in p.read_text() or "@kernel\n" in p.read_text()}
    assert decorated and decorated <= got


def test_the_key_is_a_hash_of_those_files():
    import hashlib

    h = hashlib.sha256()
    for path in kernel_sources(ROOT):
        h.update(path.relative_to(ROOT).as_posix().encode())
        h.update(path.read_bytes())
    assert _source_hash() == h.hexdigest()[:16]


@pytest.mark.skipif(not JIT_ENABLED, reason="QUADFTC_JIT=0: nothing is compiled, so nothing is cached")
def test_the_checkouts_kernels_are_filed_by_their_place_in_the_checkout_so_another_clone_finds_them():
    from quadrotor import jit, trig

    locator = trig.sin_cos._cache._impl._locator  # numba's choice for a kernel of ours
    assert type(locator) is jit.CheckoutCacheLocator
    assert Path(locator.get_cache_path()) == Path(os.environ["NUMBA_CACHE_DIR"]) / "checkout_quadrotor"
    assert jit.CheckoutCacheLocator.get_suitable_cache_subpath(str(ROOT / "quadlaws" / "law.py")) == \
        "checkout_quadlaws"
    elsewhere = "/opt/laws/my_law.py"  # a law from a file outside the checkout: numba's own naming, by its path
    assert jit.CheckoutCacheLocator.get_suitable_cache_subpath(elsewhere) == \
        jit.UserProvidedCacheLocator.get_suitable_cache_subpath(elsewhere)
