"""``quadftc fly --connect`` with the issue's words (issue 24: it reported RMS 0.01998 m where simulate and fly
report 0.01975 m): against a plant and companion started by hand with the same words, the first flight is
simulate's bit for bit; a second flight of the same vehicle starts where the first landed, and the summary and the
verdict say so, with what differs."""

from __future__ import annotations

import json

import pytest
from ground_stack import compare_with_simulate, free_udp_port, scenario_of, starter, wait_log

from quadftc.lab.simulate import simulate

pytestmark = pytest.mark.processes

WORDS = ["--controller", "cismc", "--fault-motor", "1", "--gamma", "0.15", "--fault-time", "10"]


def test_the_issues_words_through_a_stack_started_by_hand_are_simulates_flight(tracker, tmp_path):
    gcs, comp = free_udp_port(), free_udp_port()
    rec_p, rec_c = tmp_path / "plant.csv", tmp_path / "companion.csv"
    start = starter(tracker, tmp_path)
    plant = start("plant", ["sitl_plant", "--gcs", f"udpout:127.0.0.1:{gcs}", "--companion",
                            f"udpout:127.0.0.1:{comp}", "--record", str(rec_p), *WORDS[2:]])
    companion = start("companion", ["companion", "--connect", f"udpin:127.0.0.1:{comp}", "--record", str(rec_c),
                                    *WORDS[:2]])
    wait_log(tmp_path / "companion.log", "event connected", companion, 120)
    records = ["--connect", f"udpin:127.0.0.1:{gcs}", "--plant-record", str(rec_p), "--companion-record",
               str(rec_c), "--no-plots"]
    r = tracker.quadftc(["fly", *WORDS, *records, "--out", str(tmp_path / "first")])
    assert r.code == 0, r.stderr
    s = json.loads((tmp_path / "first" / "summary.json").read_text())
    assert s["differs_from_simulate"] is None and "note:" not in r.stdout
    ref = simulate(scenario_of(WORDS), record=False).summary
    assert s["rms_position_error_m"] == ref["rms_position_error_m"]
    compare_with_simulate(tmp_path / "first", WORDS)

    wait_log(tmp_path / "plant.log", "(COM_DISARM_LAND)", plant, 60)
    r = tracker.quadftc(["fly", *WORDS, *records, "--out", str(tmp_path / "second")])
    assert r.code == 0, r.stderr
    s2 = json.loads((tmp_path / "second" / "summary.json").read_text())
    why = s2["differs_from_simulate"]
    assert why.startswith("the vehicle started at ") and "not at rest at the origin where simulate starts" in why
    assert f"note: {why}" in r.stdout
    assert s2["rms_position_error_m"] != ref["rms_position_error_m"]
