"""``quadftc campaign --ulog``: a ULog per flight named by its flight_id, each the flight its row describes (equal,
topic by topic, to ``quadftc simulate --ulog`` of the same flags), read with pyulog; the rows are the same with
and without it."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml
from pyulog import ULog

from pyulog_tools import pyulog_tools_say_nothing_wrong
from quadftc.cli import main as quadftc

# Two flights: motor 1 hard-over at 1 s, a mild fault and a near-total one.
SPEC = {"base": {"reference": "step", "duration": 4, "fault_time": 1.0}, "laws": ["cismc"],
        "axes": {"gamma": [0.2, 0.95]}}


def _topics(path):
    return {d.name: d.data for d in ULog(str(path)).data_list}


@pytest.mark.processes  # the campaign's local engine and pyulog's command-line tools run as processes
def test_campaign_ulog_writes_each_flight_and_leaves_the_rows_alone(tmp_path):
    spec = tmp_path / "two.yaml"
    spec.write_text(yaml.safe_dump(SPEC, sort_keys=False))
    plain, logged = tmp_path / "plain", tmp_path / "logged"
    assert quadftc(["campaign", str(spec), "--out", str(plain), "--no-progress"]) == 0
    assert quadftc(["campaign", str(spec), "--out", str(logged), "--no-progress", "--ulog"]) == 0
    assert not (plain / "ulog").exists()
    rows = pq.read_table(logged / "results.parquet")
    assert rows.equals(pq.read_table(plain / "results.parquet"))
    assert sorted(p.name for p in (logged / "ulog").iterdir()) == ["000000.ulg", "000001.ulg"]
    r = rows.to_pylist()
    assert [x["gamma"] for x in r] == [0.2, 0.95]
    for row in r:
        ulg = logged / "ulog" / f"{row['flight_id']:06d}.ulg"
        pyulog_tools_say_nothing_wrong(ulg, tmp_path / f"csv{row['flight_id']}")
        t = _topics(ulg)
        fault = t["sim_fault"]
        assert np.all(fault["gamma"] == np.float32(row["gamma"])) and np.all(fault["motor"] == 1)
        # the truth runs to the end of the flight the row records (flown_s: the crash, or the whole 4 s)
        gt = t["vehicle_local_position_groundtruth"]["timestamp"]
        assert gt[-1] <= round(row["flown_s"] * 1e6) < gt[-1] + 20_000
        # the same flight as simulate flies it on its own
        own = tmp_path / f"sim{row['flight_id']}.ulg"
        quadftc(["simulate", "--reference", "step", "--duration", "4", "--fault-time", "1.0", "--gamma",
                 str(row["gamma"]), "--no-plots", "--out", str(tmp_path / f"sim{row['flight_id']}"),
                 "--ulog", str(own)])
        s = _topics(own)
        assert set(s) == set(t)
        for name, fields in s.items():
            assert set(fields) == set(t[name]), name
            for f, col in fields.items():
                np.testing.assert_array_equal(t[name][f], col, err_msg=f"{name}.{f}")


@pytest.mark.processes
def test_campaign_ulog_after_the_rows_writes_only_the_missing_ones(tmp_path):
    spec = tmp_path / "two.yaml"
    spec.write_text(yaml.safe_dump(SPEC, sort_keys=False))
    out = tmp_path / "c"
    assert quadftc(["campaign", str(spec), "--out", str(out), "--no-progress", "--ulog"]) == 0
    first = out / "ulog" / "000000.ulg"
    second = out / "ulog" / "000001.ulg"
    kept = first.read_bytes()
    second.unlink()
    before = first.stat().st_mtime_ns
    assert quadftc(["campaign", str(spec), "--out", str(out), "--no-progress", "--ulog"]) == 0
    assert first.stat().st_mtime_ns == before and first.read_bytes() == kept
    assert second.is_file() and ULog(str(second)).data_list
    assert not list((out / "ulog").glob("*.tmp"))
