"""Storage faults degrade, never kill (issue 17, finding 3): the companion's record on a 64 KiB disk that fills
a second into the mission. The controller flies on (the flight is still the in-process one, bit for bit), the
ground hears of it through the vehicle and MQTT subscribers would get a ``storage_error`` event, and the companion
stops cleanly with its record cut to whole rows."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from companion_stack import start_flight
from flight_records import in_process_flight, read_plant_record

from companion.record import read_record

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from support.small_disk import small_disk

pytestmark = pytest.mark.processes


def test_a_full_disk_in_flight_costs_the_companion_record_not_the_flight(procs, tmp_path):
    with small_disk(tmp_path / "disk", 64) as disk:
        rec = disk / "companion.csv"
        f = start_flight(procs, companion_args=("--record", str(rec)))
        try:
            f.start_mission()
            f.fly_until(4.0)
            # the ground station reads on while it waits: lockstep streams telemetry faster than real time, and a
            # socket left unread for seconds overflows and drops what comes next (the companion's STATUSTEXT too)
            deadline = time.monotonic() + 20.0
            while not (any(t.startswith("storage: companion record: ENOSPC") for t in f.gcs.statustexts)
                       and "event storage_error" in f.companion.log()):
                assert time.monotonic() < deadline, f"no storage event and STATUSTEXT; got {f.gcs.statustexts}"
                f.gcs.recv(["STATUSTEXT"], 0.1)  # reads (and notes) everything for up to 0.1 s
            f.fly_until(6.0)
            f.finish()
        finally:
            f.gcs.close()
        assert f.companion.popen.returncode == 0
        assert "Traceback" not in f.companion.log()
        t, _ = read_record(rec)  # whole rows only
        assert 0 < len(t) < 1500 and t.tolist() == list(range(0, len(t) * 4000, 4000))
    _, states, _ = read_plant_record(f.plant_record)
    xs, _, _, _ = in_process_flight(len(states))
    np.testing.assert_array_equal(states[:, 1:13], xs)  # the flight itself is untouched
    failures = json.loads(f.stats_path.read_text())["storage_failures"]
    assert [x["output"] for x in failures] == ["record"] and "ENOSPC" in failures[0]["error"]
