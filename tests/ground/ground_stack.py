"""Harness for the ground tests: ``quadftc`` as a real process, the pids of everything it started (from the flight
directory's logs/processes.json), and exact comparisons of a stack flight with ``quadftc simulate``."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quadftc.cli import build_parser
from quadftc.ground.processes import pid_running
from quadftc.lab.flight_data import COLUMNS, FlightData
from quadftc.lab.scenario import Scenario, scenario_from_args
from quadftc.lab.simulate import simulate
from support.ports import free_udp_port
from support.processes import REPO, child_env

RUN_TIMEOUT_S = 180.0
VERDICT_KEYS = ("completed", "crash", "yaw_control_lost", "rms_position_error_m", "max_position_error_m",
                "max_tilt_deg", "final_position_error_m", "motor_saturation_fraction",
                "actuator_saturation_fraction", "flown_s")




@dataclass
class Run:
    code: int
    stdout: str
    stderr: str
    wall_s: float


def children_of(out: Path) -> list[dict]:
    """Every process a flight started, by logs/processes.json of each flight directory under ``out``."""
    found = []
    for manifest in sorted(out.rglob("logs/processes.json")):
        found += json.loads(manifest.read_text())
    return found


@dataclass
class Tracker:
    """Owns every process a test starts (quadftc and, through the flight directories, its children); ``close``
    kills whatever is still running, so nothing outlives a test, passed or failed."""

    procs: list[subprocess.Popen[str]] = field(default_factory=list)
    dirs: list[Path] = field(default_factory=list)

    def popen(self, args: list[str], out: Path | None = None, **kw) -> subprocess.Popen[str]:
        if out is not None:
            self.dirs.append(out)
        p = subprocess.Popen(args, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             cwd=kw.pop("cwd", REPO), **kw)
        self.procs.append(p)
        return p

    def quadftc(self, args: list[str], out: Path | None = None, timeout: float = RUN_TIMEOUT_S) -> Run:
        t0 = time.monotonic()
        p = self.popen([sys.executable, "-m", "quadftc", *args], out)
        try:
            stdout, stderr = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            stdout, stderr = p.communicate(timeout=10)
            raise AssertionError(f"quadftc {' '.join(args)} did not end within {timeout} s:\n"
                                 f"{stderr[-3000:]}") from None
        return Run(p.returncode, stdout, stderr, time.monotonic() - t0)

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.wait(10)
        for d in self.dirs:
            for c in children_of(d) if d.exists() else []:
                if pid_running(c["pid"]):
                    os.kill(c["pid"], signal.SIGKILL)


def assert_children_gone(out: Path, timeout_s: float = 5.0) -> list[dict]:
    kids = children_of(out)
    assert kids, f"no logs/processes.json under {out}: the flight started no process"
    deadline = time.monotonic() + timeout_s
    while any(pid_running(c["pid"]) for c in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    alive = [f"{c['name']} (pid {c['pid']})" for c in kids if pid_running(c["pid"])]
    assert not alive, f"left running: {', '.join(alive)}"
    return kids


def scenario_of(argv: list[str]) -> Scenario:
    """The scenario ``quadftc fly ARGV`` flies, parsed by the real parser."""
    args = build_parser().parse_args(["simulate", *argv])
    return scenario_from_args(args)


def compare_with_simulate(flight_dir: Path, argv: list[str]) -> None:
    """summary.json's verdict fields and flight.csv against ``simulate`` of the same flags, exactly."""
    ref = simulate(scenario_of(argv))
    summary = json.loads((flight_dir / "summary.json").read_text())
    data = FlightData.load_csv(flight_dir / "flight.csv")
    a, b = ref.data.table(), data.table()
    problems = []
    diff = {k: (ref.summary[k], summary.get(k)) for k in VERDICT_KEYS if ref.summary[k] != summary.get(k)}
    if diff:
        problems.append("verdict fields differ (simulate, stack): " + "; ".join(f"{k}: {v[0]!r} vs {v[1]!r}"
                                                                               for k, v in diff.items()))
    n = min(len(a), len(b))
    same = (a[:n] == b[:n]) | (np.isnan(a[:n]) & np.isnan(b[:n]))
    if len(a) != len(b):
        problems.append(f"flight.csv has {len(b)} rows, simulate's {len(a)}")
    if not same.all():
        k = int(np.argmin(same.all(axis=1)))
        cols = [COLUMNS[j] for j in np.flatnonzero(~same[k])]
        problems.append(f"flight.csv differs from simulate's from row {k} (t = {a[k, 0]:g} s) in {', '.join(cols[:6])}"
                        f"; max |dx| over the flight {np.nanmax(np.abs(a[:n, 1:13] - b[:n, 1:13])):.3g}")
    for k in ("controller", "fault", "duration_s", "settings"):
        if json.loads(json.dumps(ref.summary[k])) != summary.get(k):  # as summary.json holds it (tuples are lists)
            problems.append(f"summary[{k!r}] differs from simulate's")
    assert not problems, "the stack flight is not simulate's:\n- " + "\n- ".join(problems)


def wait_log(path, text: str, proc, timeout: float) -> None:
    """Wait (bounded) until ``text`` shows in the log file of the running process ``proc``."""
    deadline = time.monotonic() + timeout
    while text not in (path.read_text(errors="replace") if path.exists() else ""):
        assert proc.poll() is None, f"exited with {proc.returncode}: {path.read_text()[-2000:]}"
        assert time.monotonic() < deadline, f"no {text!r} within {timeout} s: {path.read_text()[-2000:]}"
        time.sleep(0.05)


def starter(tracker, tmp_path):
    """A function that starts ``python -m <args>`` logging to tmp_path/<name>.log, killed by ``tracker``."""
    def start(name: str, args: list[str]) -> subprocess.Popen[bytes]:
        log = (tmp_path / f"{name}.log").open("w")
        p = subprocess.Popen([sys.executable, "-m", *args], env=child_env(), stdout=log, stderr=subprocess.STDOUT)
        log.close()
        tracker.procs.append(p)  # killed by the fixture whatever happens
        return p

    return start


@dataclass
class HandStack:
    """A plant started by hand as a user would (``quadftc fly --connect`` flies it): its ports and record files."""

    start: object
    plant: subprocess.Popen[bytes]
    gcs: int
    comp: int
    listen: int
    rec_p: Path
    rec_c: Path


def plant_by_hand(tracker, tmp_path) -> HandStack:
    """sitl_plant calling the ground at ``gcs`` and the companion at ``comp``, listening for more ground stations
    at ``listen``, recording to plant.csv (the companion, companion.csv, is the caller's to start)."""
    gcs, comp, listen = free_udp_port(), free_udp_port(), free_udp_port()
    rec_p, rec_c = tmp_path / "plant.csv", tmp_path / "companion.csv"
    start = starter(tracker, tmp_path)
    plant = start("plant", ["sitl_plant", "--gcs", f"udpout:127.0.0.1:{gcs}", "--companion",
                            f"udpout:127.0.0.1:{comp}", "--gcs-listen", f"udpin:127.0.0.1:{listen}", "--record",
                            str(rec_p)])
    return HandStack(start, plant, gcs, comp, listen, rec_p, rec_c)

