"""Campaigns flown: rows equal single simulate runs, do not depend on the chunking, survive SIGTERM and kill -9,
and the report is rebuilt from the Parquet alone."""

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from quadftc.lab.campaign.run import run_campaign
from quadftc.lab.campaign.spec import parse_spec
from quadftc.lab.campaign.summary import wilson
from quadftc.lab.scenario import add_scenario_arguments, scenario_from_args
from quadftc.lab.simulate import simulate

pytestmark = pytest.mark.processes

SMALL = {"base": {"reference": "step", "duration": 14}, "laws": ["cismc", "pid", "aftc"],
         "axes": {"gamma": {"from": 0.0, "to": 0.9, "step": 0.15}, "motor": [1, 2], "fault_time": [1.0, 2.5]}}
# Long enough that a kill lands mid-campaign (parts come every few tens of milliseconds), short for CI.
KILLABLE = {"base": {"reference": "step", "duration": 12}, "laws": ["cismc", "pid"],
            "axes": {"gamma": {"from": 0.0, "to": 0.5, "step": 0.05}, "motor": [1, 2], "fault_time": [1, 2, 3]}}


def _run(doc, out, chunk):
    text = yaml.safe_dump(doc, sort_keys=False)
    return pq.read_table(run_campaign(parse_spec(doc), text, out, chunk=chunk, progress=False))


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("small")
    return out, _run(SMALL, out, chunk=5)


def test_rows_equal_single_simulate_runs_bit_for_bit(small):
    _, table = small
    rows = table.to_pylist()
    assert len(rows) == 3 * 7 * 2 * 2
    p = argparse.ArgumentParser()
    add_scenario_arguments(p)
    picks = [r for r in rows if (r["law"], r["gamma"], r["motor"], r["fault_time"]) in
             {("cismc", 0.6, 2, 2.5), ("pid", 0.3, 1, 1.0), ("aftc", 0.45, 2, 1.0)}]
    assert len(picks) == 3
    for r in picks:
        sc = scenario_from_args(p.parse_args(["--controller", r["law"], "--reference", "step", "--duration", "14",
                                              "--gamma", str(r["gamma"]), "--fault-motor", str(r["motor"]),
                                              "--fault-time", str(r["fault_time"])]))
        s = simulate(sc, record=False).summary
        assert r["completed"] == s["completed"]
        assert r["crash_time_s"] == (s["crash"]["time_s"] if s["crash"] else None)
        assert r["crash_reason"] == (s["crash"]["reason"] if s["crash"] else None)
        for k in ("rms_position_error_m", "max_position_error_m", "max_tilt_deg", "flown_s"):
            assert r[k] == s[k], k
        assert [r[f"motor{m}_saturation"] for m in (1, 2, 3, 4)] == s["motor_saturation_fraction"]
    aftc = [r for r in rows if r["law"] == "aftc" and r["gamma"] >= 0.45]
    assert all(r["fdi_detected_motor"] in (r["motor"], None) for r in aftc)
    assert any(r["fdi_detected_motor"] == r["motor"] and r["fdi_detection_time_s"] > r["fault_time"] for r in aftc)
    assert all(r["fdi_mode"] is None for r in rows if r["law"] != "aftc")


def test_rows_do_not_depend_on_the_chunk_size(small, tmp_path):
    _, table = small
    assert _run(SMALL, tmp_path, chunk=256).equals(table)


def test_summary_counts_each_cell_and_pools_marginals_with_wilson_intervals(small):
    import json

    out, table = small
    doc = json.loads((out / "summary.json").read_text())
    assert doc["flights"] == table.num_rows and len(doc["cells"]) == table.num_rows  # one sample per cell
    ok = np.array(table.column("completed").to_pylist())
    law = np.array(table.column("law").to_pylist())
    gamma = np.array(table.column("gamma").to_pylist())
    for lw in ("cismc", "pid", "aftc"):
        k, n = int(ok[law == lw].sum()), int((law == lw).sum())
        assert doc["laws"][lw]["survived"] == k and doc["laws"][lw]["n"] == n
        assert doc["laws"][lw]["wilson95"] == list(wilson(k, n))
        for e in doc["marginals"]["gamma"][lw]:
            m = (law == lw) & (gamma == e["value"])
            assert (e["n"], e["survived"]) == (4, int(ok[m].sum()))
    for lw in ("cismc", "pid", "aftc"):  # no fault: every flight completes
        assert doc["marginals"]["gamma"][lw][0] == {"value": 0.0, "n": 4, "survived": 4, "survival": 1.0,
                                                    "wilson95": list(wilson(4, 4))}
    assert 0 < doc["survived"] < doc["flights"]
    assert "| cismc |" in (out / "summary.md").read_text()


def test_report_rebuilds_the_summary_and_figures_from_the_parquet_alone(small, tmp_path):
    out, _ = small
    only = tmp_path / "only"
    only.mkdir()
    (only / "results.parquet").write_bytes((out / "results.parquet").read_bytes())
    r = subprocess.run([sys.executable, "-m", "quadftc", "campaign", "report", str(only)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert (only / "summary.json").read_text() == (out / "summary.json").read_text()
    assert (only / "summary.md").read_text() == (out / "summary.md").read_text()
    for name in ("survival_vs_gamma.png", "heatmap_gamma_motor.png", "heatmap_gamma_fault_time.png",
                 "heatmap_motor_fault_time.png"):
        assert (only / name).stat().st_size > 10_000, name


def _parts(out: Path) -> int:
    return len(list((out / "parts").glob("part-*.parquet")))


def _children(pid: int) -> list[int]:
    """The live processes whose parent is ``pid`` (from /proc; zombies are dead)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def _start_and_stop(cmd, out: Path, sig: int, more_than: int) -> int:
    """Start the campaign, wait (bounded) until it has written more than ``more_than`` parts, send ``sig``; its
    worker processes (one per kernel thread: two here) must be gone within a few seconds, whatever the signal."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "NUMBA_NUM_THREADS": "2"})
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None and _parts(out) <= more_than:
            time.sleep(0.005)
        assert proc.poll() is None, f"finished before the signal: {proc.communicate()}"
        workers = _children(proc.pid)
        assert len(workers) == 2, workers
        os.kill(proc.pid, sig)
        proc.wait(timeout=60)  # not communicate(): workers left behind would hold its pipes open
        gone = time.monotonic() + 10
        while time.monotonic() < gone and any(_alive(w) for w in workers):
            time.sleep(0.01)
        assert not [w for w in workers if _alive(w)], f"workers left after {signal.Signals(sig).name}"
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    if sig == signal.SIGTERM:
        assert "stopped by SIGTERM" in err and "same command again" in err, err
    return proc.returncode


def test_sigterm_then_kill_9_then_the_same_command_finishes_what_is_missing(tmp_path):
    spec = tmp_path / "killable.yaml"
    spec.write_text(yaml.safe_dump(KILLABLE, sort_keys=False))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "quadftc", "campaign", str(spec), "--out", str(out), "--chunk", "3",
           "--no-progress"]
    n_tasks = 2 * 2 * 3 * 4  # 12 groups of 11 gammas, each in chunks of 3, 3, 3 and 2
    assert _start_and_stop(cmd, out, signal.SIGTERM, 0) == 128 + signal.SIGTERM
    after_term = _parts(out)
    assert 0 < after_term < n_tasks and not (out / "results.parquet").exists()
    assert _start_and_stop(cmd, out, signal.SIGKILL, after_term) == -signal.SIGKILL
    after_kill = _parts(out)
    assert after_term < after_kill < n_tasks and not (out / "results.parquet").exists()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    resumed = pq.read_table(out / "results.parquet")
    whole = _run(KILLABLE, tmp_path / "whole", chunk=256)
    assert resumed.num_rows == 132 and resumed.column("flight_id").to_pylist() == list(range(132))
    assert resumed.equals(whole)


WORLD = {"base": {"reference": "step", "duration": 12, "turbulence": "moderate", "wind_speed": 3.0,
                  "fault_time": 11},
         "laws": ["cismc"], "seed": 5,
         "axes": {"gamma": [0.1, 0.2], "seeds": 3, "mass_scale": {"uniform": [0.9, 1.1]}}}


def test_world_flags_are_axes_seeded_from_the_spec_and_rows_equal_simulate(tmp_path):
    import zlib

    table = _run(WORLD, tmp_path, chunk=256)
    rows = table.to_pylist()
    assert len(rows) == 6 and [r["sample"] for r in rows] == [0, 1, 2, 0, 1, 2]

    def draws(name):
        ss = np.random.SeedSequence(5, spawn_key=(zlib.crc32(name.encode()),))
        return np.random.Generator(np.random.PCG64(ss))

    seeds = draws("seed").integers(0, 2**31 - 1, 3).tolist()
    scales = draws("mass_scale").uniform(0.9, 1.1, 3).tolist()
    assert [r["seed"] for r in rows] == seeds * 2 and [r["mass_scale"] for r in rows] == scales * 2
    assert len({r["rms_position_error_m"] for r in rows[:3]}) == 3  # each seed its own turbulence
    p = argparse.ArgumentParser()
    add_scenario_arguments(p)
    r = rows[4]
    sc = scenario_from_args(p.parse_args(["--reference", "step", "--duration", "12", "--turbulence", "moderate",
                                          "--wind-speed", "3", "--fault-time", "11", "--gamma", "0.2",
                                          "--seed", str(r["seed"]), "--mass-scale", repr(r["mass_scale"])]))
    s = simulate(sc, record=False).summary
    assert (r["completed"], r["rms_position_error_m"], r["max_tilt_deg"]) == (
        s["completed"], s["rms_position_error_m"], s["max_tilt_deg"])


def test_a_plug_in_law_is_a_campaign_law_like_the_built_in_ones(tmp_path):
    from quadlaws.registry import law_names

    assert "pd" in law_names()  # examples/laws, installed by scripts/setup
    doc = {"base": {"reference": "step", "duration": 14, "fault_time": 11}, "laws": ["pd", "cismc"],
           "axes": {"gamma": [0.0, 0.3, 0.6]}}
    rows = _run(doc, tmp_path, chunk=2).to_pylist()
    assert [(r["law"], r["gamma"]) for r in rows] == [("pd", 0.0), ("pd", 0.3), ("pd", 0.6), ("cismc", 0.0),
                                                      ("cismc", 0.3), ("cismc", 0.6)]
    p = argparse.ArgumentParser()
    add_scenario_arguments(p)
    sc = scenario_from_args(p.parse_args(["--controller", "pd", "--reference", "step", "--duration", "14",
                                          "--fault-time", "11", "--gamma", "0.3"]))
    s = simulate(sc, record=False).summary
    assert (rows[1]["completed"], rows[1]["rms_position_error_m"]) == (s["completed"], s["rms_position_error_m"])
