"""A law from a file in a campaign spec (``laws: [path/to/law.py:OBJECT]``), as every other command takes it
(issue 24: the spec refused it as "not a known law"): flown by the local engine with simulate's rows, refused by
the Dask engine with the reason, before anything is written or sent."""

import argparse
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from quadftc.lab.campaign.run import run_campaign
from quadftc.lab.campaign.spec import SpecError, parse_spec
from quadftc.lab.scenario import add_scenario_arguments, scenario_from_args
from quadftc.lab.simulate import simulate

ROOT = Path(__file__).resolve().parents[2]
LAW = "tests/law_files/my_laws.py:COMPILED"  # relative to the working directory, as --controller takes it
BASE = {"reference": "step", "duration": 4, "fault_time": 1}
GAMMAS = [0.0, 0.6]


def _doc(*laws: str) -> dict:
    return {"base": BASE, "laws": list(laws), "axes": {"gamma": GAMMAS}}


def _simulate(law: str, gamma: float) -> dict:
    p = argparse.ArgumentParser()
    add_scenario_arguments(p)
    sc = scenario_from_args(p.parse_args(["--controller", law, "--reference", "step", "--duration", "4",
                                          "--fault-time", "1", "--gamma", str(gamma)]))
    return simulate(sc, record=False).summary


def _rows(doc: dict, out: Path, chunk: int) -> list[dict]:
    text = yaml.safe_dump(doc, sort_keys=False)
    return pq.read_table(run_campaign(parse_spec(doc), text, out, chunk=chunk, progress=False)).to_pylist()


def _check_rows(rows: list[dict]) -> None:
    assert [(r["law"], r["gamma"]) for r in rows] == [(LAW, g) for g in GAMMAS] + [("cismc", g) for g in GAMMAS]
    for r in rows:
        s = _simulate(r["law"], r["gamma"])
        assert (r["completed"], r["rms_position_error_m"], r["crash_time_s"]) == (
            s["completed"], s["rms_position_error_m"], (s["crash"] or {}).get("time_s"))


@pytest.mark.processes  # the local engine starts its worker processes
def test_a_file_law_is_a_campaign_law_with_simulates_rows(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    _check_rows(_rows(_doc(LAW, "cismc"), tmp_path / "c", chunk=len(GAMMAS)))


@pytest.mark.processes
def test_the_local_engines_worker_processes_find_the_file_too(tmp_path, monkeypatch):
    """One chunk per flight: several chunks, so the local engine hands them to its worker processes, which resolve
    the relative path from the same working directory."""
    monkeypatch.chdir(ROOT)
    monkeypatch.setattr("quadftc.lab.campaign.engines.local_workers", lambda: 2)
    _check_rows(_rows(_doc(LAW, "cismc"), tmp_path / "c", chunk=1))


@pytest.mark.parametrize(("law", "says"), [
    ("tests/law_files/missing.py:LAW", "controller file 'tests/law_files/missing.py' does not exist"),
    ("tests/law_files/my_laws.py:NOPE", "has no 'NOPE'"),
])
def test_a_file_law_that_cannot_be_loaded_is_refused_naming_it(law, says, monkeypatch):
    monkeypatch.chdir(ROOT)
    with pytest.raises(SpecError, match=r"laws\[1\]: .*" + says.replace("(", r"\(").replace(")", r"\)")):
        parse_spec(_doc("cismc", law))
    with pytest.raises(SpecError, match=r"laws\[0\]: 'nope' is not a known law; allowed: cismc, pid, aftc.* or "
                                        r"path/to/file.py:OBJECT"):
        parse_spec(_doc("nope"))


def test_the_dask_engine_refuses_a_file_law_with_the_reason_before_it_starts(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    doc = _doc(LAW, "cismc")
    out = tmp_path / "c"
    # no scheduler listens there: the refusal comes before any connection
    with pytest.raises(RuntimeError, match=r"laws: tests/law_files/my_laws.py:COMPILED is a file, which Dask workers "
                                           r"cannot import; allowed with --engine dask: registered laws"):
        run_campaign(parse_spec(doc), yaml.safe_dump(doc), out, engine="dask", scheduler="tcp://127.0.0.1:9",
                     progress=False)
    assert not out.exists()
