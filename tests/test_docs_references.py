"""Every code reference in the docs resolves (README.md and docs/*.md): a backticked ``pkg.module.name`` imports and
has the attribute, a ``pkg.module:OBJECT`` too, a backticked ``path/to/file.py`` (with ``:name`` or ``::test`` after
it, or not) is a file of the repository, and a backticked bare ``snake_case`` or ``UPPER_CASE`` name is a name the
repository's code, configs or MAVLink know. A reference to a function that was renamed or a module that moved is
found here, not by the next engineer who follows it.
"""

from __future__ import annotations

import ast
import functools
import importlib
import re
import subprocess
from pathlib import Path

import pytest

from mavframe.dialect import mavlink, mavutil

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("quadrotor", "mavframe", "quadlaws", "companion", "sitl_plant", "quadftc")
# Dotted names that are not Python: the entry-point group laws register under
NOT_CODE = {"quadftc.laws", "quadftc.campaign", "quadftc.state"}  # a Parquet metadata key, an MCAP schema
FILE_SUFFIXES = {"csv", "json", "md", "yaml", "pass", "key", "log", "png", "tlog", "txt", "parquet", "plan"}
# Bare names the docs use that belong to other software: compose's volume, MAVSDK, PX4 (topics), the SIM_FAULT_* stem
NOT_OURS = {"quadftc_flights", "mavsdk_server", "goto_location", "mavlink_log", "sim_fault", "sensor_combined"}
BARE = re.compile(r"^[A-Za-z_][A-Za-z0-9]*_\w*$")
DOTTED = re.compile(r"^(?:" + "|".join(PACKAGES) + r")(?:\.[A-Za-z_]\w*)+(?::[A-Za-z_]\w*)?(?:\(\))?$")
# A relative path with a directory and a file extension, then maybe :name or ::test (no spaces, globs, <placeholders>)
PATH = re.compile(r"^((?:[\w.-]+/)+[\w.-]+\.[A-Za-z0-9]+)(?:::?[\w.\[\]-]+)?$")
BACKTICKED = re.compile(r"`([^`\s]+)`")


def _docs() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _references(doc: Path) -> list[tuple[int, str]]:
    text = doc.read_text()
    text = re.sub(r"^```.*?^```", lambda m: "\n" * m.group(0).count("\n"), text, flags=re.M | re.S)  # not code blocks
    return [(n, m.group(1)) for n, line in enumerate(text.splitlines(), 1) for m in BACKTICKED.finditer(line)]


def resolve_dotted(ref: str) -> str | None:
    """None if ``ref`` (``pkg.mod.attr``, ``pkg.mod:attr``) resolves, else what does not."""
    ref = ref.removesuffix("()")
    if ref in NOT_CODE or ref.rpartition(".")[2] in FILE_SUFFIXES:  # companion.csv is a file name
        return None
    module_part, _, obj = ref.partition(":")
    parts = module_part.split(".")
    module = None
    for i in range(len(parts), 0, -1):  # the longest prefix that imports
        try:
            module = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError as exc:
            if exc.name is not None and not ".".join(parts[:i]).startswith(exc.name):
                raise  # the module exists and itself imports something missing: that is a failure of its own
            continue
        attrs = parts[i:] + ([obj] if obj else [])
        break
    if module is None:
        return f"no module {parts[0]}"
    target: object = module
    for a in attrs:
        if not hasattr(target, a):
            return f"{getattr(target, '__name__', target)} has no {a!r}"
        target = getattr(target, a)
    return None


def _ignored(rel: str) -> bool:
    """An output the project writes (git ignores it: flights/, docker/.build/), not a file of the repository."""
    try:
        return subprocess.run(["git", "check-ignore", "-q", "--no-index", rel], cwd=ROOT, timeout=30).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


def resolve_path(ref: str) -> str | None:
    m = PATH.match(ref)
    assert m is not None
    rel = m.group(1)
    first = rel.split("/", 1)[0]
    if not (ROOT / first).is_dir() or first.startswith("."):
        return None  # not a path of the repository (a file the user names: /tmp/..., my_laws/...)
    if (ROOT / rel).exists() or _ignored(rel):
        return None
    return f"{rel} is not a file of the repository"


@functools.cache
def known_names() -> frozenset[str]:
    """Every name the code holds (definitions, attributes, arguments, the words of its strings), the configs' and
    scripts' words, and MAVLink's (each enum value's trailing parts: ``COMPONENT_ARM_DISARM``), lower-cased."""
    words: set[str] = set()
    me = Path(__file__).resolve()
    for path in ROOT.glob("*/**/*.py"):
        if ".venv" in path.parts or path.resolve() == me:
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            for attr in ("id", "attr", "name", "arg"):
                if isinstance(getattr(node, attr, None), str):
                    words.add(getattr(node, attr))
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                words.update(re.findall(r"[A-Za-z_]\w*", node.value))
    for path in [*ROOT.glob("configs/**/*.yaml"), *ROOT.glob("scripts/*"), *ROOT.glob("docker/*"),
                 ROOT / "pyproject.toml"]:
        if path.is_file():
            words.update(re.findall(r"[A-Za-z_]\w*", path.read_text(errors="replace")))
    for name in dir(mavlink):
        parts = name.split("_")
        words.update("_".join(parts[i:]) for i in range(len(parts)))
    words.update(dir(mavutil.mavfile))
    return frozenset(w.lower() for w in words)


def resolve_bare(ref: str) -> str | None:
    name = ref.removesuffix("()")
    if name.lower() in known_names() or name.lower() in NOT_OURS:
        return None
    return "no code, config or MAVLink name is called that"


def test_the_resolvers_tell_a_good_reference_from_a_stale_one():
    assert resolve_dotted("quadlaws.law.Law") is None
    assert resolve_dotted("quadlaws.law.Law.read_gains") is None
    assert resolve_dotted("quadftc.cli:main") is None
    assert resolve_dotted("quadlaws.controller.control_step") == "quadlaws.controller has no 'control_step'"
    assert resolve_dotted("quadlaws.nothing_here.f") == "quadlaws has no 'nothing_here'"
    assert resolve_path("quadlaws/controller.py") is None
    assert resolve_path("tests/test_laws.py::test_x") is None
    assert resolve_path("quadlaws/gone.py") == "quadlaws/gone.py is not a file of the repository"
    assert resolve_path("flights/demo/verdicts.md") is None  # an output (git-ignored)
    assert DOTTED.match("quadrotor.jit.kernel") and not DOTTED.match("summary.json")
    assert resolve_dotted("companion.csv") is None  # a file name
    assert resolve_bare("read_gains") is None and resolve_bare("COMPONENT_ARM_DISARM") is None
    assert resolve_bare("control_step") == "no code, config or MAVLink name is called that"
    assert PATH.match("sitl_plant/ftp.py:FtpServer") and not PATH.match("docs/*.md")


@pytest.mark.parametrize("doc", _docs(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_code_reference_in_the_docs_resolves(doc: Path):
    bad = []
    for line, ref in _references(doc):
        if DOTTED.match(ref):
            why = resolve_dotted(ref)
        elif PATH.match(ref) and "*" not in ref and "<" not in ref:
            why = resolve_path(ref)
        elif BARE.match(ref.removesuffix("()")):
            why = resolve_bare(ref)
        else:
            continue
        if why is not None:
            bad.append(f"line {line}: `{ref}`: {why}")
    assert not bad, f"{doc.relative_to(ROOT)}:\n" + "\n".join(bad)
