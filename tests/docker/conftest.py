"""Fixtures for the tests that need a Docker engine: they get one (and fail, never skip, when they cannot).

``docker_engine`` runs scripts/docker-engine once per session; if no engine answered before, the one it started
is stopped again at the end of the session, and nothing of it may be left running. ``docker_images`` runs
scripts/build-images (stand-in base images, wheelhouse, quadftc:local). ``docker_resources`` gives each test a
label for what it creates and removes all of it afterwards, passed or failed.

The flights through compose have the marker ``compose_flight`` (``-m "not compose_flight"`` leaves them out).
"""

from __future__ import annotations

import subprocess
from collections.abc import Iterator

import pytest
from docker_harness import BUILD_SCRIPT, ENGINE_SCRIPT, CommandError, Resources, engine_answers, run

from support.tiers import starts

ENGINE_TIMEOUT_S = 600.0  # apt-get install of docker.io/docker-compose/debootstrap on a fresh machine included
BUILD_TIMEOUT_S = 1200.0  # two debootstraps, the wheelhouse and the project image on a fresh machine


# A session fixture whose setup failed is set up again for every test that asks for it: remember the failure,
# so that a missing engine costs one attempt, not one per test.
_FAILED: dict[str, str] = {}


def _once(what: str, cmd: list[str], timeout: float) -> None:
    if what not in _FAILED:
        try:
            run(cmd, timeout=timeout)
            return
        except CommandError as e:
            _FAILED[what] = str(e)
    pytest.fail(f"{what}:\n{_FAILED[what]}", pytrace=False)


@pytest.fixture(scope="session")
@starts("docker")
def docker_engine() -> Iterator[None]:
    answered_before = engine_answers()
    _once("no Docker engine could be had", [str(ENGINE_SCRIPT), "start"], ENGINE_TIMEOUT_S)
    yield
    if answered_before:
        return
    run([str(ENGINE_SCRIPT), "stop"], timeout=120)
    # Process names are cut to 15 characters: containerd-shim-runc-v2 shows as containerd-shim.
    left = [f"{name} {pid}" for name in ("dockerd", "containerd", "containerd-shim", "docker-proxy")
            for pid in subprocess.run(["pgrep", "-x", name], capture_output=True, text=True,
                                      timeout=10).stdout.split()]
    assert not left, f"engine processes left after scripts/docker-engine stop: {left}"


@pytest.fixture(scope="session")
@starts("docker")
def docker_images(docker_engine: None) -> None:
    _once("the images could not be built", [str(BUILD_SCRIPT)], BUILD_TIMEOUT_S)


@pytest.fixture
@starts("docker")
def docker_resources(docker_engine: None) -> Iterator[Resources]:
    res = Resources()
    try:
        yield res
    finally:
        left = res.cleanup()
    assert not left, f"left behind after the test: {left}"
