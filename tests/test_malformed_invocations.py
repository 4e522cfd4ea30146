"""Malformed invocations of the four commands (issue 17, finding 8): each one is refused with exit code 2 and one
line on stderr naming the flag or file, with no traceback, before anything starts.

Each command's ``main`` runs in this process (dozens of interpreter start-ups would cost a minute); a daemon that
accepted its arguments would start, so starting is replaced by a failure that names the invocation.
"""

from __future__ import annotations

import pytest

from companion import cli as companion_cli
from quadftc import cli as quadftc_cli
from quadftc.cli import simulate as simulate_cli
from sitl_plant import cli as plant_cli

BAD_YAML = "a: 1\nk_x: [1, 2\nb: 3\n"


class StartedError(AssertionError):
    pass


def _refuse_start(*_a, **_k):
    raise StartedError("the command accepted the invocation and started")


@pytest.fixture
def files(tmp_path):
    (tmp_path / "bad.yaml").write_text(BAD_YAML)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    return tmp_path


# (command, arguments, what the one line must name); {d} is a temporary folder holding bad.yaml, afile and adir/
CASES: list[tuple[str, list[str], str]] = [
    # sitl_plant
    ("plant", ["--state-rate", "0"], "--state-rate"),
    ("plant", ["--state-rate", "nan"], "--state-rate"),
    ("plant", ["--physics-rate", "300"], "--physics-rate"),
    ("plant", ["--physics-rate", "inf"], "--physics-rate"),
    ("plant", ["--tlog", "/proc/version"], "--tlog"),
    ("plant", ["--tlog", "{d}/adir"], "--tlog"),
    ("plant", ["--record", "{d}/adir"], "--record"),
    ("plant", ["--record", "{d}/missing/folder/x.csv"], "--record"),
    ("plant", ["--stats", "/dev/full"], "--stats"),
    ("plant", ["--sysid", "0"], "--sysid"),
    ("plant", ["--sysid", "x"], "--sysid"),
    ("plant", ["--fault-motor", "1", "--gamma", "2"], "--gamma"),
    ("plant", ["--gamma", "0.5"], "--gamma"),
    ("plant", ["--fault-motor", "5"], "--fault-motor"),
    ("plant", ["--fault-time", "-1"], "--fault-time"),
    ("plant", ["--fault-kind", "melt"], "--fault-kind"),
    ("plant", ["--gcs", "tcp:1.2.3.4:5"], "--gcs"),
    ("plant", ["--companion", "udpout:127.0.0.1:99999"], "--companion"),
    ("plant", ["--gcs-listen", "udpin:0.0.0.0:x"], "--gcs-listen"),
    ("plant", ["--loss-timeout", "0"], "--loss-timeout"),
    ("plant", ["--loss-action", "explode"], "--loss-action"),
    ("plant", ["--resend-timeout", "0"], "--resend-timeout"),
    ("plant", ["--poll", "-1"], "--poll"),
    ("plant", ["--spin", "100"], "--spin"),
    ("plant", ["--airframe", "nosuch"], "nosuch"),
    ("plant", ["--airframe", "{d}/bad.yaml"], "line 3"),
    ("plant", ["--airframe", "{d}/adir"], "adir"),
    ("plant", ["--home", "1,2"], "--home"),
    ("plant", ["--signing-key", " "], "--signing-key"),
    # companion
    ("companion", ["--gains", "{d}/adir"], "adir"),
    ("companion", ["--gains", "{d}/bad.yaml"], "line 3"),
    ("companion", ["--gains", "{d}/missing.yaml"], "missing.yaml"),
    ("companion", ["--record", "{d}/adir"], "--record"),
    ("companion", ["--record", "{d}/missing/folder/x.csv"], "--record"),
    ("companion", ["--stats", "/dev/full"], "--stats"),
    ("companion", ["--mqtt", "mqtt://localhost", "--mqtt-ca", "{d}/missing-file"], "--mqtt-ca"),
    ("companion", ["--mqtt", "mqtt://localhost", "--mqtt-ca", "{d}/adir"], "--mqtt-ca"),
    ("companion", ["--mqtt", "mqtts://localhost", "--mqtt-cert", "{d}/none.crt", "--mqtt-key", "{d}/afile"],
     "--mqtt-cert"),
    ("companion", ["--mqtt", "ftp://localhost"], "--mqtt"),
    ("companion", ["--controller", "lqr"], "--controller"),
    ("companion", ["--pid-preset", "sideways"], "sideways"),
    ("companion", ["--reference", "teleport"], "teleport"),
    ("companion", ["--yaw-inversion", "sideways"], "sideways"),
    ("companion", ["--rate", "0"], "--rate"),
    ("companion", ["--rate", "333"], "--rate"),
    ("companion", ["--target-system", "0"], "--target-system"),
    ("companion", ["--state-source", "gps"], "--state-source"),
    ("companion", ["--connect", "tcp:localhost:5760"], "--connect"),
    ("companion", ["--link-timeout", "0"], "--link-timeout"),
    ("companion", ["--telemetry-rate", "0"], "--telemetry-rate"),
    ("companion", ["--poll", "1000"], "--poll"),
    ("companion", ["--filter-tau", "-1"], "--filter-tau"),
    ("companion", ["--home", "north"], "--home"),
    ("companion", ["--controller", "aftc", "--aftc-config", "{d}/adir"], "adir"),
    ("companion", ["--airframe", "{d}/bad.yaml"], "line 3"),
    ("companion", ["--signing-key", " "], "--signing-key"),
    # quadftc
    ("quadftc", ["simulate", "--out", "/proc/x"], "--out"),
    ("quadftc", ["simulate", "--out", "{d}/afile"], "--out"),
    ("quadftc", ["simulate", "--gamma", "2", "--fault-motor", "1"], "--gamma"),
    ("quadftc", ["simulate", "--controller", "lqr"], "--controller"),
    ("quadftc", ["simulate", "--duration", "-1"], "--duration"),
    ("quadftc", ["simulate", "--airframe", "{d}/bad.yaml"], "line 3"),
    ("quadftc", ["simulate", "--gains", "{d}/adir"], "adir"),
    ("quadftc", ["sweep", "--out", "/proc/x/y"], "--out"),
    ("quadftc", ["fly", "--out", "/proc/x"], "--out"),
    ("quadftc", ["compare", "--out", "{d}/afile"], "--out"),
    ("quadftc", ["report", "--out", "/proc/x"], "--out"),
    ("quadftc", ["mission", "upload", "{d}/missing.plan"], "missing.plan"),
    ("quadftc", ["mission", "upload", "{d}/adir"], "adir"),
    ("quadftc", ["nosuch"], "COMMAND"),
    # quadftc relay
    ("quadftc", ["relay", "--drop", "2"], "--drop"),
    ("quadftc", ["relay", "--listen", "nohost"], "--listen"),
    ("quadftc", ["relay", "--stats", "{d}/adir"], "--stats"),
    ("quadftc", ["relay", "--seed", "-1"], "--seed"),
    ("quadftc", ["relay", "--delay-ms", "5-1"], "--delay-ms"),
]


@pytest.mark.parametrize(("command", "args", "names"), CASES, ids=[f"{c} {' '.join(a)}" for c, a, _ in CASES])
def test_a_malformed_invocation_is_one_line_and_exit_2(command, args, names, files, capsys, monkeypatch):
    monkeypatch.chdir(files)
    monkeypatch.setattr("sitl_plant.autopilot.Autopilot.run", _refuse_start)
    monkeypatch.setattr("companion.daemon.Companion.run", _refuse_start)
    monkeypatch.setattr("quadftc.lab.simulate.simulate", _refuse_start)
    # and where the command took it at import (imported here first, it must not keep the stand-in afterwards)
    monkeypatch.setattr(simulate_cli, "simulate", _refuse_start)
    monkeypatch.setattr("subprocess.Popen", _refuse_start)
    argv = [a.replace("{d}", str(files)) for a in args]
    main = {"plant": plant_cli.main, "companion": companion_cli.main, "quadftc": quadftc_cli.main}[command]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own refusals exit from inside the parser
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, f"exit {code}; stderr: {err}"
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert names in lines[0], lines[0]
    assert "Traceback" not in err
