"""Storage faults degrade, never kill (issue 17, finding 3): the plant's record and tlog on a 160 KiB disk that
fills a fraction of a second into the mission. The vehicle flies on in lockstep, the ground hears of each file
once, the record keeps whole rows only, and the plant stops cleanly."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from plant_flight import arm_and_start, fly, hover_items, upload
from plant_harness import mavlink

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from support.small_disk import small_disk

pytestmark = pytest.mark.processes
M = mavlink
PERIODS = 600


def test_a_full_disk_in_flight_costs_the_records_not_the_flight(start_plant, tmp_path):
    with small_disk(tmp_path / "disk", 160) as disk:
        rec, tlog, stats = disk / "rec.csv", disk / "flight.tlog", tmp_path / "stats.json"
        p = start_plant("--record", str(rec), "--tlog", str(tlog), "--stats", str(stats))
        g, c = p.gcs, p.comp
        assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
        arm_and_start(g)
        seen = fly(c, PERIODS)
        assert [s.hsq.time_usec for s in seen] == [k * 4000 for k in range(PERIODS)]  # not one period lost
        g.expect_text("storage: record", 5.0)
        g.expect_text("storage: tlog", 5.0)
        texts = [t for _, t in g.texts() if t.startswith("storage:")]
        assert sorted(t.split()[1] for t in texts) == ["record", "tlog"], texts  # each file told once
        assert all("ENOSPC" in t and "flight goes on" in t for t in texts), texts
        c.poll()
        assert sorted(t for _, t in c.texts() if t.startswith("storage:")) == sorted(texts)  # the companion too
        assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196).result == M.MAV_RESULT_ACCEPTED
        assert p.stop() == 0, p.log()
        assert "Traceback" not in p.log()
        lines = rec.read_text().splitlines()
        assert lines[0].startswith("t_us,phi,")
        rows = [ln.split(",") for ln in lines[1:]]
        assert 0 < len(rows) < PERIODS
        assert all(len(r) == 25 for r in rows)  # whole rows only: the cut one is gone
        assert [int(r[0]) for r in rows] == [k * 4000 for k in range(len(rows))]
    failures = json.loads(stats.read_text())["storage_failures"]
    assert sorted(f["output"] for f in failures) == ["record", "tlog"]
