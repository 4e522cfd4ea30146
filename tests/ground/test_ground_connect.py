"""``quadftc fly --connect``: a plant and companion started by hand (as docs/ground.md says), flown by quadftc as
their ground station, judged from their record files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ground_stack import compare_with_simulate, plant_by_hand, scenario_of, starter, wait_log

from companion.record import read_record
from quadftc.lab.flight_data import FlightData
from quadftc.lab.simulate import judge, simulate
from quadftc.lab.verdict import verdict_fields
from support.ports import free_udp_port
from support.processes import stop_process
from support.small_disk import small_disk

pytestmark = pytest.mark.processes


def test_fly_connects_to_a_stack_started_by_hand(tracker, tmp_path):
    h = plant_by_hand(tracker, tmp_path)
    start, plant, gcs, comp, listen, rec_p, rec_c = h.start, h.plant, h.gcs, h.comp, h.listen, h.rec_p, h.rec_c
    companion = start("companion", ["companion", "--connect", f"udpin:127.0.0.1:{comp}", "--record", str(rec_c)])
    wait_log(tmp_path / "companion.log", "event connected", companion, 30)
    argv = ["--duration", "10"]
    out = tmp_path / "fly"
    # ended by a landing, --connect's default: a forced disarm in the air would drop the vehicle to the ground,
    # crashed (restart the plant)
    r = tracker.quadftc(["fly", *argv, "--connect", f"udpin:127.0.0.1:{gcs}", "--plant-record", str(rec_p),
                         "--companion-record", str(rec_c), "--out", str(out), "--no-plots"])
    assert r.code == 0, r.stderr
    assert r.stdout.startswith("CISMC: COMPLETED the mission")
    s = json.loads((out / "summary.json").read_text())
    assert s["connect"] == f"udpin:127.0.0.1:{gcs}" and s["path"] == "stack"
    # the daemons are not ours: they are still running, disarmed, ready for the next flight
    assert plant.poll() is None and companion.poll() is None
    assert not (out / "logs").exists()
    compare_with_simulate(out, argv)
    # and again, on the plant's listening GCS port, once it has landed and disarmed (COM_DISARM_LAND after touchdown):
    # the vehicle has flown once: its time stamps run on from boot, the mission's time from the new start (FLIGHT_T0)
    wait_log(tmp_path / "plant.log", "(COM_DISARM_LAND)", plant, 60)
    out2 = tmp_path / "fly2"
    r = tracker.quadftc(["fly", "--duration", "5", "--connect", f"udpout:127.0.0.1:{listen}", "--plant-record",
                         str(rec_p), "--companion-record", str(rec_c), "--out", str(out2), "--no-plots"])
    assert r.code == 0, r.stderr
    s2 = json.loads((out2 / "summary.json").read_text())
    # 5 s of the new mission's time, not 5 s of boot time (which is past the first flight's 10 s); the vehicle
    # starts where it landed, so this flight is not simulate's from the origin
    assert s2["flown_s"] == 5.0 and s2["final_row"].startswith("plant record row 1250")
    assert s2["plant_record_rows"] > 1250


def test_fly_connect_without_records_reports_the_telemetry_verdict(tracker, tmp_path):
    gcs, comp = free_udp_port(), free_udp_port()
    start = starter(tracker, tmp_path)
    start("plant", ["sitl_plant", "--gcs", f"udpout:127.0.0.1:{gcs}", "--companion", f"udpout:127.0.0.1:{comp}"])
    companion = start("companion", ["companion", "--connect", f"udpin:127.0.0.1:{comp}"])
    wait_log(tmp_path / "companion.log", "event connected", companion, 30)
    out = tmp_path / "fly"
    r = tracker.quadftc(["fly", "--duration", "5", "--connect", f"udpin:127.0.0.1:{gcs}", "--out", str(out)])
    assert r.code == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["path"] == "connect (telemetry only)" and s["completed"] is True and s["flown_s"] == 5.0
    assert "COMPLETED" in r.stdout and "telemetry" in r.stdout


def test_a_record_that_fails_in_flight_is_said_in_summary_json_beside_the_verdict(tracker, tmp_path):
    """Issue 17, finding 3, as the ground reports it: the companion records to a 64 KiB disk (a real tmpfs) that
    fills a second into the mission. The flight flies on, the companion tells the ground (its STORAGE_FAILED event
    through the vehicle), and ``quadftc fly`` writes ``records_complete: false`` with the failure, and the verdict,
    judged from the plant's whole truth record, is still simulate's."""
    h = plant_by_hand(tracker, tmp_path)
    argv = ["--duration", "6"]
    with small_disk(tmp_path / "disk", 64) as disk:
        rec_c = disk / "companion.csv"
        companion = h.start("companion", ["companion", "--connect", f"udpin:127.0.0.1:{h.comp}", "--record",
                                          str(rec_c)])
        wait_log(tmp_path / "companion.log", "event connected", companion, 30)
        out = tmp_path / "fly"
        r = tracker.quadftc(["fly", *argv, "--connect", f"udpin:127.0.0.1:{h.gcs}", "--plant-record",
                             str(h.rec_p), "--companion-record", str(rec_c), "--out", str(out), "--no-plots"])
        assert stop_process(companion) == 0  # before the disk goes: it holds the record open
        rows, _ = read_record(rec_c)  # whole rows only
    assert r.code == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["records_complete"] is False
    assert [x for x in s["storage_failures"] if x.startswith("storage: companion record: ENOSPC")], s
    assert any("companion record has no row" in n for n in s["record_notes"]), s.get("record_notes")
    # the flight itself is untouched: the plant's truth record is simulate's, bit for bit, to the end
    sc = scenario_of(argv)
    ref = simulate(sc)
    np.testing.assert_array_equal(FlightData.load_csv(out / "flight.csv").x, ref.data.x)
    # and the verdict is there: the crash checks over the whole flight, the errors over the periods the companion
    # recorded (judged as simulate's flight would be with the rest of its controller rows lost)
    assert 0 < len(rows) < sc.n_steps
    ref.data.u_cmd[len(rows):] = np.nan
    assert s["completed"] is True and s["flown_s"] == 6.0
    expected = verdict_fields(judge(sc, ref.data), sc.duration_s)
    assert {k: s[k] for k in expected} == json.loads(json.dumps(expected))
