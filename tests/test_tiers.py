"""The test tiers (tests/support/tiers.py): which programs need which marker, the check that catches a test
starting one without it, and the fixtures that mark the tests using them."""

from __future__ import annotations

import os
import sys
import tomllib
from pathlib import Path

import pytest

from support import tiers
from support.processes import REPO, child_env


@pytest.mark.parametrize(("argv", "marker"), [
    ([sys.executable, "-m", "sitl_plant", "--gcs", "udpout:127.0.0.1:1"], "processes"),
    ([sys.executable, "-c", "pass"], "processes"),
    (["/opt/quadftc/.venv/bin/dask", "scheduler"], "processes"),
    (["openssl", "req"], "processes"),
    (["/usr/sbin/mosquitto", "-c", "m.conf"], "broker"),
    (["mosquitto_passwd", "-b", "f", "u", "p"], "broker"),
    (["docker", "compose", "up"], "docker"),
    (["/opt/quadftc/scripts/docker-engine", "start"], "docker"),
    (["/bin/sh", "-c", "docker info >/dev/null"], "docker"),
    (["/bin/sh", "-c", "mosquitto -c x"], "broker"),
    (["git", "ls-files", "-z"], None),
    (["/sbin/ldconfig", "-p"], None),
    ([b"/usr/bin/git", b"check-ignore"], None),
])
def test_each_program_needs_the_marker_of_what_it_is(argv, marker):
    assert tiers.marker_for(argv) == marker


def test_the_guard_records_the_spawn_events_of_a_test_and_names_the_missing_marker():
    guard = tiers.SpawnGuard()
    guard.audit("subprocess.Popen", (None, [sys.executable, "-m", "companion"], None, None))  # not recording yet
    guard.begin()
    guard.audit("open", ("/etc/hosts", "r", 0))  # not a start
    guard.audit("subprocess.Popen", (None, [sys.executable, "-m", "companion", "--connect", "x"], None, None))
    guard.audit("os.posix_spawn", ("/usr/sbin/mosquitto", ["mosquitto", "-c", "m.conf"], {}))
    guard.audit("os.system", (b"git status",))
    guard.end()
    guard.audit("os.fork", ())  # after the test: not its own
    assert guard.missing([]) == {"processes": [f"{sys.executable} -m companion --connect x"],
                                 "broker": ["/usr/sbin/mosquitto -c m.conf"]}
    assert guard.missing(["processes"]) == {"broker": ["/usr/sbin/mosquitto -c m.conf"]}
    assert guard.missing(["processes", "broker"]) == {}
    assert guard.missing(["docker"]) == {}  # a Docker test starts programs and brokers by nature
    guard.begin()
    guard.audit("os.fork", ())
    assert guard.missing(["broker"]) == {"processes": ["<fork of the test process>"]}


def test_a_fixture_declared_with_starts_marks_the_tests_that_use_it():
    def a_broker_fixture() -> None: ...

    assert tiers.starts("processes", "broker")(a_broker_fixture) is a_broker_fixture
    assert tiers.fixture_markers(["tmp_path", "a_broker_fixture"]) == {"processes", "broker"}
    assert tiers.fixture_markers(["tmp_path"]) == set()
    with pytest.raises(ValueError, match="not a tier marker"):
        tiers.starts("slow")


def test_the_tier_markers_are_the_registered_ones_and_the_fast_tier_leaves_out_each():
    ini = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert {m.split(":")[0] for m in ini["markers"]} == set(tiers.TIER_MARKERS)
    script = (REPO / "scripts" / "test").read_text()
    assert f'-m "not ({" or ".join(tiers.TIER_MARKERS)})"' in script


INNER = '''
import subprocess
import sys

import pytest

from support.tiers import starts


@pytest.fixture
@starts("processes")
def child():
    return subprocess.run([sys.executable, "-c", "pass"], timeout=60).returncode


def test_unmarked_start():
    subprocess.run([sys.executable, "-c", "pass"], timeout=60)


@pytest.mark.processes
def test_marked_start():
    subprocess.run([sys.executable, "-c", "pass"], timeout=60)


def test_start_through_a_declared_fixture(child):
    assert child == 0


@pytest.mark.processes
def test_marked_but_starts_a_broker_program():
    subprocess.run(["mosquitto_sub", "--help"], capture_output=True, timeout=60)


def test_nothing_started():
    assert True
'''


@pytest.mark.processes
def test_a_run_fails_the_test_that_starts_a_process_unmarked_and_the_fast_tier_leaves_out_the_marked(pytester,
                                                                                                      monkeypatch):
    pytester.makeconftest('pytest_plugins = ["support.tiers"]\n')
    pytester.makeini("[pytest]\nmarkers =\n" + "".join(f"    {m}: x\n" for m in tiers.TIER_MARKERS)
                     + "addopts = --strict-markers -p no:cacheprovider -p no:xdist\n")
    pytester.makepyfile(test_inner=INNER)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(Path(tiers.__file__).parents[1]),
                                                      child_env()["PYTHONPATH"]]))
    whole = pytester.runpytest_subprocess("-rA", timeout=300)
    whole.assert_outcomes(passed=5, errors=2)
    out = whole.stdout.str()
    assert "ERROR at teardown of test_unmarked_start" in out
    assert "ERROR at teardown of test_marked_but_starts_a_broker_program" in out
    assert "@pytest.mark.processes: " + sys.executable + " -c pass" in out
    assert "@pytest.mark.broker: mosquitto_sub --help" in out
    fast = pytester.runpytest_subprocess("-rA", "-m", "not (" + " or ".join(tiers.TIER_MARKERS) + ")", timeout=300)
    fast.assert_outcomes(passed=2, errors=1, deselected=3)  # the fixture's test is marked processes, deselected
    assert "PASSED test_inner.py::test_nothing_started" in fast.stdout.str()
