"""The test tiers, as a pytest plugin (tests/conftest.py loads it): which tests start processes, and a check that
every test that starts one says so.

``./scripts/test --fast`` runs every test without a tier marker (``processes``, ``broker``, ``docker``,
``compose_flight``): lint and the unit tier, no process, broker or container. A test gets its marker two ways:

- by hand (``pytestmark = pytest.mark.processes``, or on the function), where nothing else gives it away;
- from a fixture that starts what the marker names: such a fixture is declared with :func:`starts`, and every test
  that uses it, directly or through another fixture, is marked at collection.

The check: while a test runs (setup, call and teardown), every program it starts is recorded through Python's audit
events (``subprocess.Popen``, ``os.posix_spawn``, ``os.system``, ``os.fork``, ``os.forkpty``), and at the end of
its call the children still alive are read from /proc (for a start that raises no audit event, such as
multiprocessing's spawn and forkserver methods). Each program needs a marker (:func:`marker_for`): a Mosquitto
program ``broker``, a Docker program ``docker``, anything else ``processes``, save the few short-lived tools in
:data:`TOOLS`; a ``docker`` test may start any of them. A test that started a program without its marker errors
at teardown, naming the program and the marker, in the fast tier and in the whole run alike.

Limits: the session's last test (of each xdist worker) is not checked during its teardown, since the session's
own fixtures are finalised there (a Docker engine stopped by the CLI) and their programs are nobody's test's.
"""

from __future__ import annotations

import os
import shlex
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import pytest

TIER_MARKERS = ("processes", "broker", "docker", "compose_flight")
# The tests of one Docker engine run in one pytest-xdist worker (--dist loadgroup): they share the engine, its
# images and its build cache, and a second worker building or pruning beside them would race them.
DOCKER_GROUP = "docker-engine"

# Programs a unit test may run: short, local, nothing to stop. git reads the checkout (tests/test_repository.py);
# the others are what the standard library and numba's or matplotlib's start-up probe the machine with.
TOOLS = frozenset({"git", "ldconfig", "ldconfig.real", "uname", "gcc", "cc", "ld", "objdump", "fc-list", "fc-match",
                   "file"})
_BROKER_PROGRAMS = ("mosquitto",)  # mosquitto, mosquitto_passwd, mosquitto_pub, mosquitto_sub
_DOCKER_PROGRAMS = frozenset({"docker", "dockerd", "docker-compose", "containerd", "docker-engine", "build-images"})
_SPAWN_EVENTS = frozenset({"subprocess.Popen", "os.posix_spawn", "os.system", "os.fork", "os.forkpty"})

_STARTING_FIXTURES: dict[str, tuple[str, ...]] = {}
F = TypeVar("F", bound=Callable[..., Any])


def starts(*markers: str) -> Callable[[F], F]:
    """Declare that the fixture below starts what ``markers`` name; put it under ``@pytest.fixture``. The
    fixture is known by its function's name (a fixture given another ``name=`` is not seen)."""
    unknown = set(markers) - set(TIER_MARKERS)
    if unknown:
        raise ValueError(f"not a tier marker: {sorted(unknown)}")

    def declare(fn: F) -> F:
        _STARTING_FIXTURES[fn.__name__] = tuple(markers)
        return fn

    return declare


def fixture_markers(fixturenames: Iterable[str]) -> set[str]:
    """The tier markers the fixtures a test uses imply."""
    return {m for name in fixturenames for m in _STARTING_FIXTURES.get(name, ())}


def _program(argv: Sequence[Any]) -> str:
    return Path(os.fsdecode(argv[0])).name if argv else ""


def marker_for(argv: Sequence[Any]) -> str | None:
    """The marker a test that starts ``argv`` must carry, or None for a short-lived tool of :data:`TOOLS`. A shell
    (``sh -c "..."``) is judged by the command it runs; a fork of the test process counts as a process."""
    prog = _program(argv)
    if prog in ("sh", "bash", "dash") and len(argv) >= 3 and os.fsdecode(argv[1]) == "-c":
        words = shlex.split(os.fsdecode(argv[2]))
        return marker_for(words) if words else None
    if prog.startswith(_BROKER_PROGRAMS):
        return "broker"
    if prog in _DOCKER_PROGRAMS:
        return "docker"
    if prog in TOOLS:
        return None
    return "processes"


def _argv_of(event: str, args: tuple[Any, ...]) -> list[Any] | None:
    if event == "subprocess.Popen":  # (executable, args, cwd, env)
        argv = args[1]
        if isinstance(argv, str | bytes | os.PathLike):
            argv = [argv]
        argv = list(argv)
        if args[0] is not None and argv:
            argv[0] = args[0]
        return argv or [args[0]]
    if event == "os.posix_spawn":  # (path, argv, env)
        return [args[0], *list(args[1])[1:]]
    if event == "os.system":  # (command,)
        return ["sh", "-c", os.fsdecode(args[0])]
    return ["<fork of the test process>"]  # os.fork, os.forkpty


def _live_children() -> dict[int, list[str]]:
    """This process's children alive now, with their command lines (from /proc; empty where there is none)."""
    pids: set[int] = set()
    try:
        for task in Path("/proc/self/task").iterdir():
            pids.update(int(p) for p in (task / "children").read_text().split())
    except OSError:
        return {}
    found = {}
    for pid in pids:
        try:
            found[pid] = [a for a in Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")
                          if a]
        except OSError:
            continue  # gone meanwhile
    return found


class SpawnGuard:
    """Records the programs started while a test runs, and says which markers they need that the test lacks."""

    def __init__(self) -> None:
        self.recording = False
        self.started: list[list[Any]] = []
        self._children_before: set[int] = set()

    def audit(self, event: str, args: tuple[Any, ...]) -> None:
        if not self.recording or event not in _SPAWN_EVENTS:  # every audit event of the process comes here
            return
        argv = _argv_of(event, args)
        if argv is not None:
            self.started.append(argv)

    def begin(self) -> None:
        self.started = []
        self._children_before = set(_live_children())
        self.recording = True

    def note_children(self) -> None:
        """Take in the children started since :meth:`begin` that are still alive."""
        for pid, argv in _live_children().items():
            if pid not in self._children_before:
                self.started.append(argv or [f"<child process {pid}>"])

    def end(self) -> None:
        self.recording = False

    def missing(self, markers: Iterable[str]) -> dict[str, list[str]]:
        """For each marker the started programs need and ``markers`` lack, the programs (as command lines)."""
        have = set(markers)
        if have & {"docker", "compose_flight"}:  # a Docker test runs programs and brokers by nature (the CLI)
            have |= {"processes", "broker"}
        out: dict[str, list[str]] = {}
        for argv in self.started:
            need = marker_for(argv)
            if need is not None and need not in have:
                line = " ".join(os.fsdecode(a) if isinstance(a, str | bytes | os.PathLike) else str(a)
                                for a in argv)
                out.setdefault(need, [])
                if line not in out[need]:
                    out[need].append(line)
        return out


_guard = SpawnGuard()
_hooked = False


def pytest_configure(config: pytest.Config) -> None:
    global _hooked
    if not _hooked:  # an audit hook cannot be removed: install it once per process, idle between tests
        sys.addaudithook(_guard.audit)
        _hooked = True


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    grouping = config.pluginmanager.hasplugin("xdist")
    for item in items:
        for marker in sorted(fixture_markers(getattr(item, "fixturenames", ()))):
            item.add_marker(marker)
        if grouping and (any(item.iter_markers("docker")) or any(item.iter_markers("compose_flight"))):
            item.add_marker(pytest.mark.xdist_group(DOCKER_GROUP))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item: pytest.Item) -> Any:
    _guard.begin()
    return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Any:
    try:
        return (yield)
    finally:
        _guard.note_children()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item: pytest.Item, nextitem: pytest.Item | None) -> Any:
    if nextitem is None:
        _guard.end()
    try:
        result = yield
    finally:
        _guard.end()
    missing = _guard.missing(m.name for m in item.iter_markers())
    if missing:
        lines = [f"@pytest.mark.{m}: {', '.join(progs[:3])}" + (" ..." if len(progs) > 3 else "")
                 for m, progs in sorted(missing.items())]
        pytest.fail("this test starts programs without the marker they need (support/tiers.py; mark the test, or "
                    "declare its fixture with support.tiers.starts):\n  " + "\n  ".join(lines), pytrace=False)
    return result
