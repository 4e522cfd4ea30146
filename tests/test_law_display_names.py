"""Law names as a person gave them (issue 24: ``my_law.py:LAW`` came out of sweep and fly as
``MY_LAW.PY:LAW: COMPLETED``); the registered laws stay upper-cased, as the paper writes CISMC and PID."""

from __future__ import annotations

from pathlib import Path

import pytest

from quadftc.lab.verdict import verdict_line
from quadlaws.registry import canonical, display_name

NO_FAULT = {"kind": "none", "motor": 1, "gamma": 0.0, "onset_s": 0.0}


def _summary(controller: str) -> dict:
    return {"controller": controller, "fault": NO_FAULT, "completed": True, "rms_position_error_m": 0.0198,
            "max_position_error_m": 0.0866}


@pytest.mark.parametrize(("given", "shown"), [
    ("cismc", "CISMC"), ("pid", "PID"), ("indi", "INDI"),
    ("my_law.py:LAW", "my_law.py:LAW"), ("laws/My_Law.py:Pd", "laws/My_Law.py:Pd"),
])
def test_a_name_is_shown_as_given_after_its_trip_through_the_summary(given, shown, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    travelled = canonical(given)  # what summary.json and the daemons' command lines carry
    assert display_name(travelled) == shown
    assert verdict_line(_summary(travelled)).startswith(f"{shown}: COMPLETED the mission (no fault); RMS error "
                                                        "0.020 m")


def test_a_file_outside_the_working_directory_is_shown_by_its_absolute_path(tmp_path, monkeypatch):
    (tmp_path / "here").mkdir()
    monkeypatch.chdir(tmp_path / "here")
    spec = canonical("../elsewhere/law.py:LAW")
    assert display_name(spec) == f"{Path(tmp_path / 'elsewhere' / 'law.py')}:LAW"
