"""The command line: --help, and one clear line with exit status 2 for each bad value."""

from __future__ import annotations

import subprocess
import sys

import pytest

from support.ports import free_udp_port
from support.processes import child_env

pytestmark = pytest.mark.processes

BAD = {
    ("--controller", "lqr"): "--controller 'lqr' is not known; allowed: cismc, pid",
    ("--rate", "300"): "control rate 300.0 Hz gives a period of 3333.33",
    ("--state-source", "gps"): "state source 'gps' is not known; allowed: standard, hil",
    ("--pid-preset", "nope"): "PID preset 'nope' is not known; allowed: per-degree",
    ("--mqtt", "http://broker"): "scheme must be mqtt:// or mqtts://",
    ("--connect", "tcp:127.0.0.1:5760"): "connection 'tcp:127.0.0.1:5760' is not supported; allowed: udpin:",
    ("--poll", "-1"): "poll time -1.0 ms is out of range; allowed [0, 100]",
    ("--aftc-config", "/nonexistent/aftc.yaml"): "aftc file '/nonexistent/aftc.yaml' does not exist",
    ("--signing-key", "@/nonexistent/key"): "--signing-key: signing key file '/nonexistent/key' cannot be read",
    ("--command-key", "@/nonexistent/key"): "--command-key: signing key file '/nonexistent/key' cannot be read",
    ("--command-window", "0"): "--command-window: command window 0.0 s is out of range; allowed [0.1, 3600]",
}


def test_help_explains_the_options():
    r = subprocess.run([sys.executable, "-m", "companion", "--help"], capture_output=True, text=True,
                       env=child_env(), timeout=60)
    assert r.returncode == 0
    for opt in ("--connect", "--controller", "--state-source", "--mqtt", "--record", "udpin:0.0.0.0:14540"):
        assert opt in r.stdout


def test_bad_values_give_one_line_and_exit_2():
    procs = {args: subprocess.Popen([sys.executable, "-m", "companion", "--connect",
                                     f"udpin:127.0.0.1:{free_udp_port()}", *args], stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True, env=child_env())
             for args in BAD}
    try:
        for args, message in BAD.items():
            out, err = procs[args].communicate(timeout=60)
            assert procs[args].returncode == 2, (args, out, err)
            lines = [ln for ln in err.splitlines() if ln.startswith("companion:")]
            assert len(lines) == 1 and message in lines[0], (args, err)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()


def test_a_port_already_taken_is_a_clear_error():
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "companion", "--connect", f"udpin:127.0.0.1:{port}"],
                           capture_output=True, text=True, env=child_env(), timeout=60)
    assert r.returncode == 2
    assert f"companion: connection 'udpin:127.0.0.1:{port}': cannot open the socket" in r.stderr


def test_the_companion_imports_neither_the_plant_nor_the_ground():
    code = ("import sys, companion.cli, companion.daemon; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('sitl_plant', 'quadftc')))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=child_env(), timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
