"""examples/mavsdk_square.py's command line: bad arguments and a missing vehicle are one line and exit 2 (its flight
against the real stack is the last test of test_mavsdk.py)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from support.ports import free_udp_port
from support.processes import REPO, child_env

pytestmark = pytest.mark.processes

EXAMPLE = REPO / "examples" / "mavsdk_square.py"


def run_example(*args: str, timeout: float = 150.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(EXAMPLE), *args], capture_output=True, text=True, env=child_env(),
                          cwd=REPO, timeout=timeout)


@pytest.mark.parametrize(("args", "says"), [
    (("--motor", "7"), "--motor 7 is out of range; allowed 1-4"),
    (("--gamma", "0"), "--gamma 0.0 is out of range; allowed (0, 1]"),
    (("--plan", "nope.plan"), "--plan nope.plan: no such file"),
    (("--failure", "melt"), "invalid choice: 'melt'"),
])
def test_bad_arguments_are_one_line_and_exit_2(args, says):
    r = run_example(*args, timeout=30.0)
    assert r.returncode == 2 and says in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_no_vehicle_is_exit_2_within_the_connect_timeout():
    url = f"udpin://127.0.0.1:{free_udp_port()}"
    r = run_example("--connect", url, "--connect-timeout", "1", timeout=30.0)
    assert r.returncode == 2 and f"no autopilot on {url} within 1 s" in r.stderr, r.stderr
