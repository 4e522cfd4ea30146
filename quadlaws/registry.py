"""The registered control laws: the entry-point group ``quadftc.laws`` (``importlib.metadata``), and laws named as
``path/to/file.py:OBJECT`` for a file that is not installed.

quadftc registers its own three (cismc, pid, aftc) in its pyproject.toml exactly as a user's package registers
theirs; a source tree run without installing still finds them. A file's OBJECT may be a :class:`Law` or a plain
class with ``reset()`` and ``update()`` (then it flies as a Python law named after the spec, with the gains
dataclass of its ``gains`` attribute, if any).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import sys
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path

from quadlaws.law import Law, LawError
from quadlaws.policy import policy_law

GROUP = "quadftc.laws"
BUILTINS = {"cismc": "quadlaws.builtin_laws:CISMC", "pid": "quadlaws.builtin_laws:PID",
            "aftc": "quadlaws.builtin_laws:AFTC"}


class UnknownLawError(LawError):
    pass


def is_policy_spec(name: str) -> bool:
    """``path/to/policy.npz``: a learned policy file (quadlaws.policy)."""
    return isinstance(name, str) and name.endswith(".npz")


def is_file_spec(name: str) -> bool:
    path, sep, obj = name.rpartition(":")
    return bool(sep) and path.endswith(".py") and bool(obj)


@functools.cache
def _entry_points() -> dict[str, EntryPoint]:
    found = {ep.name: ep for ep in entry_points(group=GROUP)}
    for name, value in BUILTINS.items():
        found.setdefault(name, EntryPoint(name, value, GROUP))
    # quadftc's own first, in the paper's order, then the others by name
    order = [*BUILTINS, *sorted(set(found) - set(BUILTINS))]
    return {name: found[name] for name in order}


def law_names() -> list[str]:
    """The registered names (laws from files are not listed: any file can be one)."""
    return list(_entry_points())


def unknown(name: object) -> UnknownLawError:
    return UnknownLawError(f"controller {name!r} is not known; allowed: {', '.join(law_names())} (the registered "
                           "laws: quadftc laws), path/to/file.py:OBJECT or path/to/policy.npz")


def _source_of(ep: EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    if dist is not None:
        return f"{dist.metadata['Name']} {dist.version} ({ep.value})"
    return f"quadftc (built in, {ep.value})"


def _as_law(obj: object, name: str, source: str) -> Law:
    if isinstance(obj, Law):
        law = obj
    elif isinstance(obj, type) and hasattr(obj, "update") and hasattr(obj, "reset"):
        law = Law(name=name, python=obj, gains=getattr(obj, "gains", None),
                  output=getattr(obj, "output", "u"), summary=(obj.__doc__ or "").strip().split("\n")[0])
    else:
        raise LawError(f"{source}: {obj!r} is neither a quadlaws.law.Law nor a class with reset() and update()")
    return law.with_source(source)


def _load_file(spec: str) -> Law:
    path_text, _, obj_name = spec.rpartition(":")
    path = Path(path_text).expanduser().resolve()
    if not path.is_file():
        raise UnknownLawError(f"controller file {path_text!r} does not exist")
    mod_name = "quadftc_law_file_" + hashlib.sha256(str(path).encode()).hexdigest()[:12]
    module = sys.modules.get(mod_name)
    if module is None:
        mod_spec = importlib.util.spec_from_file_location(mod_name, path)
        if mod_spec is None or mod_spec.loader is None:
            raise UnknownLawError(f"controller file {path_text!r} is not a Python module")
        module = importlib.util.module_from_spec(mod_spec)
        sys.modules[mod_name] = module
        try:
            mod_spec.loader.exec_module(module)
        except Exception as exc:
            del sys.modules[mod_name]
            raise LawError(f"controller file {path_text!r} failed to import: {type(exc).__name__}: {exc}") from exc
    obj = getattr(module, obj_name, None)
    if obj is None:
        raise UnknownLawError(f"controller file {path_text!r} has no {obj_name!r}")
    return _as_law(obj, canonical(spec), f"file {path}")


def canonical(name: str) -> str:
    """A law's name as it travels to other processes: a file spec with its absolute path."""
    if is_policy_spec(name):
        return str(Path(name).expanduser().resolve())
    if is_file_spec(name):
        path, _, obj = name.rpartition(":")
        return f"{Path(path).expanduser().resolve()}:{obj}"
    return name


@functools.cache
def get_law(name: str) -> Law:
    """The law registered as ``name`` (or in file ``path.py:OBJECT``); UnknownLawError lists the registered."""
    if not isinstance(name, str):
        raise unknown(name)
    if is_file_spec(name):
        return _load_file(name)
    if is_policy_spec(name):  # a learned policy (quadlaws.policy): its name is the file's absolute path

        return policy_law(canonical(name))
    ep = _entry_points().get(name)
    if ep is None:
        raise unknown(name)
    try:
        obj = ep.load()
    except Exception as exc:
        raise LawError(f"law {name!r} ({ep.value}) failed to load: {type(exc).__name__}: {exc}") from exc
    law = _as_law(obj, name, _source_of(ep))
    if law.name != name:
        raise LawError(f"law registered as {name!r} ({ep.value}) calls itself {law.name!r}")
    return law


def display_name(name: str) -> str:
    """A law's name for a person: a registered law's upper-cased, as the paper writes CISMC and PID; a file law's
    as it was given (``my_law.py:LAW``: a path below the working directory relative to it, as typed; any other
    absolute)."""
    if not is_file_spec(name):
        return name.upper()
    path, _, obj = name.rpartition(":")
    p = Path(path).expanduser()
    if p.is_absolute():
        with contextlib.suppress(ValueError):
            p = p.relative_to(Path.cwd())
    return f"{p}:{obj}"


def label(name: str) -> str:
    """A law's name fit for a directory or a table: a file spec as ``stem.OBJECT``."""
    if is_file_spec(name):
        path, _, obj = name.rpartition(":")
        return f"{Path(path).stem}.{obj}"
    if is_policy_spec(name):
        return Path(name).stem
    return name
