"""The packages' layering, read from their sources (``ast``, nothing imported): quadrotor <- mavframe <- quadlaws <-
companion, sitl_plant <- quadftc. The lab never imports the daemons, the plant and the companion never import each
other, no module imports itself round a circle, and an import inside a function only defers an optional dependency
(docs/contributing.md, "Layers").
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("quadrotor", "mavframe", "quadlaws", "companion", "sitl_plant", "quadftc")
# What each package may import from the project (itself aside).
ALLOWED = {
    "quadrotor": set(),
    "mavframe": {"quadrotor"},
    "quadlaws": {"quadrotor", "mavframe"},
    "companion": {"quadrotor", "mavframe", "quadlaws"},
    "sitl_plant": {"quadrotor", "mavframe", "quadlaws"},
    "quadftc": {"quadrotor", "mavframe", "quadlaws"},
}
# The extras of pyproject.toml: a module may defer these to a function, so that the rest works without them.
OPTIONAL = {"matplotlib", "pyarrow", "dask", "distributed", "mavsdk", "mcap", "foxglove_schemas_protobuf", "google"}


@dataclass
class Module:
    name: str
    path: Path
    top: set[str] = field(default_factory=set)  # project modules imported at import time
    typing_only: set[str] = field(default_factory=set)  # under `if TYPE_CHECKING:`
    optional_top: set[str] = field(default_factory=set)  # optional dependencies imported at import time
    inner: list[tuple[int, str, str | None]] = field(default_factory=list)  # (line, imported, project module)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _imported(node: ast.Import | ast.ImportFrom, here: str, is_package: bool) -> list[str]:
    """Every dotted name the statement may load: the module and, for ``from m import x``, ``m.x`` (a submodule)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    base = node.module or ""
    if node.level:
        parts = here.split(".") if is_package else here.split(".")[:-1]
        parts = parts[:len(parts) - node.level + 1]
        base = ".".join([*parts, base] if base else parts)
    return [base, *(f"{base}.{a.name}" for a in node.names)]


def _scan() -> dict[str, Module]:
    paths = [p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))]
    mods = {_module_name(p): Module(_module_name(p), p) for p in paths}

    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    for m in mods.values():
        tree = ast.parse(m.path.read_text(), str(m.path))
        is_package = m.path.name == "__init__.py"

        def visit(node: ast.AST, in_function: bool, typing_only: bool, m: Module = m,
                  is_package: bool = is_package) -> None:
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.Import, ast.ImportFrom)):
                    for name in _imported(child, m.name, is_package):
                        target = resolve(name)
                        if in_function:
                            m.inner.append((child.lineno, name, target))
                        elif target is not None and target != m.name:
                            (m.typing_only if typing_only else m.top).add(target)
                        elif target is None and name.split(".")[0] in OPTIONAL:
                            m.optional_top.add(name.split(".")[0])
                fn = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
                tc = typing_only or (isinstance(child, ast.If) and _is_type_checking(child))
                visit(child, fn, tc)

        visit(tree, False, False)
    return mods


MODULES = _scan()


def _package(module: str) -> str:
    return module.split(".")[0]


def _needs_optional(name: str, seen: set[str] | None = None) -> set[str]:
    """The optional dependencies a project module loads at import time, through whatever it imports."""
    seen = set() if seen is None else seen
    if name in seen:
        return set()
    seen.add(name)
    m = MODULES[name]
    out = set(m.optional_top)
    for dep in m.top:
        out |= _needs_optional(dep, seen)
    return out


def test_the_scan_sees_the_packages_and_their_imports():
    assert {_package(m) for m in MODULES} == set(PACKAGES)
    assert "quadlaws.law" in MODULES["quadlaws.controller"].top
    assert "quadlaws.controller" in MODULES["quadlaws.bumpless"].typing_only
    assert _needs_optional("quadftc.lab.plots") == {"matplotlib"}


def test_each_package_imports_only_the_layers_below_it():
    wrong = []
    for m in MODULES.values():
        here = _package(m.name)
        for line, _name, target in [(0, t, t) for t in m.top | m.typing_only] + m.inner:
            if target is not None and _package(target) != here and _package(target) not in ALLOWED[here]:
                wrong.append(f"{m.path.relative_to(ROOT)}:{line or ''} imports {target}")
    assert not wrong, "imports against the layering (quadrotor <- mavframe <- quadlaws <- companion, sitl_plant " \
                      "<- quadftc):\n" + "\n".join(sorted(wrong))


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


def test_the_cycle_finder_finds_a_circle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_even_through_imports_inside_functions():
    """A function-level import does not make a circle go away, it only hides it until the call."""
    graph = {name: {t for t in m.top | {t for _, _, t in m.inner if t} if t != name} for name, m in MODULES.items()}
    assert _cycles(graph) == []


def test_imports_inside_functions_only_defer_an_optional_dependency_and_say_so():
    wrong = []
    for m in MODULES.values():
        lines = m.path.read_text().splitlines()
        loaded = _needs_optional(m.name)
        statements: dict[int, set[str]] = {}  # line -> what `from a import b` may load: a, a.b
        for line, name, target in m.inner:
            statements.setdefault(line, set()).update(
                _needs_optional(target) if target is not None else {name.split(".")[0]} & OPTIONAL)
        for line, deferred in sorted(statements.items()):
            where = f"{m.path.relative_to(ROOT)}:{line}: {lines[line - 1].strip()}"
            if not deferred - loaded:
                wrong.append(f"{where}: in a function, it defers no optional dependency; import it at the top")
            elif "optional" not in lines[line - 1]:
                wrong.append(f"{where}: say on the line that it defers an optional dependency (# optional: ...)")
    assert not wrong, "\n".join(wrong)


def test_no_module_of_the_packages_is_over_450_lines():
    long = {f"{m.path.relative_to(ROOT)}: {n}" for m in MODULES.values()
            if (n := len(m.path.read_text().splitlines())) > 450}
    assert not long, "modules over 450 lines (split them by what they do):\n" + "\n".join(sorted(long))
