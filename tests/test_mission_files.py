"""Mission files: the Table 3 square as committed, exact round trips, compatibility with MAVProxy's mavwp, and a
clear error (file, item, field) for every kind of bad file."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quadftc.ground import mission_files as mf
from quadrotor.geodetic import Home
from quadrotor.mission import MissionItem, schedule_from_items

REPO = Path(__file__).resolve().parents[1]
SQUARE_PLAN = REPO / "missions" / "square.plan"
SQUARE_WAYPOINTS = REPO / "missions" / "square.waypoints"

# The paper's Table 3, read as ENU metres about home (x east, y north, z up), and its times.
TABLE3_POINTS = np.array([[0, 0, 0], [1.5, 0, 2], [1.5, 1.5, 2], [0, 1.5, 2], [0, 0, 2]], dtype=float)
TABLE3_TIMES = np.array([0.0, 10.0, 20.0, 30.0, 40.0])


# ------------------------------------------------------------------------------------------- the square


@pytest.mark.parametrize("path", [SQUARE_PLAN, SQUARE_WAYPOINTS], ids=["plan", "waypoints"])
def test_square_file_is_table3(path: Path) -> None:
    mission = mf.load_mission(path)
    assert len(mission.items) == 5
    schedule = schedule_from_items(mission.items, Home())
    np.testing.assert_array_equal(schedule.times, TABLE3_TIMES)
    # 1e-7 degree quantisation: at most half a step, 0.56 cm north and 0.38 cm east here
    err = np.linalg.norm(schedule.points - TABLE3_POINTS, axis=1)
    assert err.max() < 0.01, err
    np.testing.assert_allclose(schedule.yaw, 0.0, atol=1e-12)  # psi_d = 0 throughout
    for item in mission.items:
        assert (item.command, item.frame, item.param4, item.autocontinue) == (16, 6, 90.0, 1)
    assert [i.param1 for i in mission.items] == [10.0, 10.0, 10.0, 10.0, 0.0]


def test_square_coordinates_by_hand() -> None:
    """1.5 m east / north of the PX4 SITL home in 1e-7 degrees, from the WGS-84 radii of curvature."""
    items = mf.load_mission(SQUARE_PLAN).items
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    lat = math.radians(47.397742)
    w = 1 - e2 * math.sin(lat) ** 2
    n_radius = a / math.sqrt(w)  # prime vertical
    m_radius = a * (1 - e2) / w**1.5  # meridian
    d_lon = round(math.degrees(1.5 / (n_radius * math.cos(lat))) * 1e7)
    d_lat = round(math.degrees(1.5 / m_radius) * 1e7)
    assert (d_lon, d_lat) == (199, 135)
    x0, y0 = 473977420, 85455940
    assert [(i.x - x0, i.y - y0) for i in items] == [(0, 0), (0, d_lon), (d_lat, d_lon), (d_lat, 0), (0, 0)]
    assert [i.z for i in items] == [0.0, 2.0, 2.0, 2.0, 2.0]


def test_square_plan_and_waypoints_hold_identical_items() -> None:
    plan, wpl = mf.load_mission(SQUARE_PLAN), mf.load_mission(SQUARE_WAYPOINTS)
    assert mf.same_items(plan.items, wpl.items)
    assert plan.home == Home() and wpl.home is None


@pytest.mark.processes
def test_committed_square_is_what_make_missions_writes(tmp_path: Path) -> None:
    check = subprocess.run([sys.executable, str(REPO / "scripts" / "make-missions"), "--check"],
                           capture_output=True, text=True, timeout=60)
    assert check.returncode == 0, check.stderr
    # and --check notices a stale file
    (tmp_path / "square.plan").write_text("{}")
    stale = subprocess.run([sys.executable, str(REPO / "scripts" / "make-missions"), "--check", "--out",
                            str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert stale.returncode == 1 and "square.plan" in stale.stderr


@pytest.mark.processes
def test_make_missions_other_home(tmp_path: Path) -> None:
    home = Home(-33.8688, 151.2093, 20.0)
    run = subprocess.run([sys.executable, str(REPO / "scripts" / "make-missions"), "--out", str(tmp_path),
                          "--home=-33.8688,151.2093,20"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    mission = mf.load_mission(tmp_path / "square.plan")
    assert mission.home == home
    schedule = schedule_from_items(mission.items, home)
    assert np.linalg.norm(schedule.points - TABLE3_POINTS, axis=1).max() < 0.01


def test_square_plan_has_the_keys_qgroundcontrol_requires() -> None:
    """The keys and JSON types QGroundControl's MissionController/MissionItem loaders validate."""
    doc = json.loads(SQUARE_PLAN.read_text())
    assert (doc["fileType"], doc["version"], doc["groundStation"]) == ("Plan", 1, "QGroundControl")
    m = doc["mission"]
    assert (m["version"], m["firmwareType"], m["vehicleType"]) == (2, 12, 2)
    assert isinstance(m["cruiseSpeed"], float) and isinstance(m["hoverSpeed"], float)
    assert m["plannedHomePosition"] == [47.397742, 8.545594, 488.0]
    assert doc["geoFence"] == {"circles": [], "polygons": [], "version": 2}
    assert doc["rallyPoints"] == {"points": [], "version": 2}
    for n, item in enumerate(m["items"], start=1):
        assert item["type"] == "SimpleItem" and item["doJumpId"] == n
        assert isinstance(item["autoContinue"], bool) and len(item["params"]) == 7
        assert (item["AltitudeMode"], item["AMSLAltAboveTerrain"]) == (1, None)
        assert item["Altitude"] == item["params"][6]


# ------------------------------------------------------------------------------------------- round trips

f32s = st.floats(width=32, allow_nan=False, allow_infinity=False)
f32_or_nan = st.one_of(f32s, st.just(float("nan")))


@st.composite
def missions(draw: st.DrawFn, with_current: bool) -> list[MissionItem]:
    n = draw(st.integers(1, 8))
    items = []
    for seq in range(n):
        items.append(MissionItem(
            seq=seq, command=draw(st.sampled_from([16, 21, 22])), frame=draw(st.sampled_from([0, 3, 5, 6])),
            param1=draw(st.floats(0, 3600, width=32)), param2=draw(st.floats(0, 1e6, width=32)),
            param3=draw(f32_or_nan), param4=draw(f32_or_nan),
            x=draw(st.integers(-900_000_000, 900_000_000)), y=draw(st.integers(-1_800_000_000, 1_800_000_000)),
            z=draw(f32s), autocontinue=draw(st.integers(0, 1)),
            current=draw(st.integers(0, 1)) if with_current else 0))
    return items


@settings(max_examples=150, deadline=None)
@given(missions(with_current=False))
def test_plan_round_trip_is_exact(items: list[MissionItem]) -> None:
    back = mf.loads_plan(mf.dumps_plan(items, Home(10.0, 20.0, 30.0)))
    assert mf.same_items(back.items, items)
    assert back.home == Home(10.0, 20.0, 30.0)


@settings(max_examples=150, deadline=None)
@given(missions(with_current=True))
def test_waypoints_round_trip_is_exact(items: list[MissionItem]) -> None:
    assert mf.same_items(mf.loads_waypoints(mf.dumps_waypoints(items)).items, items)


def test_save_then_load_files(tmp_path: Path) -> None:
    items = mf.load_mission(SQUARE_PLAN).items
    odd = [replace(items[0], param4=float("nan"), param3=0.1, z=float(np.float32(1e-3))), *items[1:]]
    for name in ("a.plan", "a.waypoints", "a.txt"):
        fmt = mf.WAYPOINTS if name.endswith(".txt") else None
        assert mf.save_mission(tmp_path / name, odd, fmt=fmt) in mf.FORMATS
        assert mf.same_items(mf.load_mission(tmp_path / name).items, odd)  # .txt: recognised by its content
    assert not mf.same_items(odd, items)  # same_items does see a difference
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.plan", "a.txt", "a.waypoints"]  # no temp files


def test_save_renumbers_and_refuses_bad_items(tmp_path: Path) -> None:
    items = mf.load_mission(SQUARE_WAYPOINTS).items
    shifted = [replace(i, seq=i.seq + 7) for i in items]
    mf.save_mission(tmp_path / "r.waypoints", shifted)
    assert mf.same_items(mf.load_mission(tmp_path / "r.waypoints").items, items)
    with pytest.raises(mf.MissionFileError, match=r"bad\.plan: item 1: hold time \(param1\) = -1.0 s must be >= 0"):
        mf.save_mission(tmp_path / "bad.plan", [items[0], replace(items[1], param1=-1.0)])
    with pytest.raises(mf.MissionFileError, match="empty"):
        mf.save_mission(tmp_path / "e.plan", [])
    with pytest.raises(mf.MissionFileError, match=r"unknown mission file type '\.kml'"):
        mf.save_mission(tmp_path / "m.kml", items)
    assert not (tmp_path / "bad.plan").exists() and not (tmp_path / "e.plan").exists()


# ------------------------------------------------------------------------------------------- other tools


def test_waypoints_file_reads_in_mavproxy_mavwp() -> None:
    from pymavlink import mavwp

    loader = mavwp.MAVWPLoader()
    assert loader.load(str(SQUARE_WAYPOINTS)) == 5
    ours = mf.load_mission(SQUARE_WAYPOINTS).items
    for wp, item in zip(loader.wpoints, ours, strict=True):
        assert (wp.seq, wp.frame, wp.command, wp.current, wp.autocontinue) == (
            item.seq, item.frame, item.command, item.current, item.autocontinue)
        assert (wp.param1, wp.param4, wp.z) == (item.param1, item.param4, item.z)
        assert round(wp.x * 1e7) == item.x and round(wp.y * 1e7) == item.y


def test_mavwp_saved_file_loads(tmp_path: Path) -> None:
    """MAVProxy's `wp save` writes %f: lat/lon to 1e-6 degrees, so its files lose the 7th decimal."""
    from pymavlink import mavwp

    loader = mavwp.MAVWPLoader()
    loader.load(str(SQUARE_WAYPOINTS))
    loader.save(str(tmp_path / "mavproxy.waypoints"))
    theirs = mf.load_mission(tmp_path / "mavproxy.waypoints").items
    ours = mf.load_mission(SQUARE_WAYPOINTS).items
    for a, b in zip(theirs, ours, strict=True):
        assert abs(a.x - b.x) <= 5 and abs(a.y - b.y) <= 5  # 0.5e-6 degrees
        assert mf.same_items([replace(a, x=b.x, y=b.y)], [b])


def test_qgroundcontrol_style_waypoints_line() -> None:
    """QGroundControl writes 18 significant digits (as in the MAVLink file-format page); the 1e-7 grid comes back."""
    text = ("QGC WPL 110\r\n0\t1\t0\t16\t0.149999999999999994\t0\t0\t0\t8.54800000000000004\t"
            "47.3759999999999977\t550\t1\r\n")
    (item,) = mf.loads_waypoints(text).items
    assert (item.x, item.y, item.z, item.current, item.frame) == (85480000, 473760000, 550.0, 1, 0)
    assert item.param1 == float(np.float32(0.15))


def test_qgroundcontrol_null_params_are_nan() -> None:
    doc = json.loads(SQUARE_PLAN.read_text())
    doc["mission"]["items"][0]["params"][3] = None  # QGC writes yaw "unchanged" (NaN) as null
    items = mf.loads_plan(json.dumps(doc)).items
    assert math.isnan(items[0].param4)
    assert mf.dumps_plan(items).count("null") == 5 + 1  # AMSLAltAboveTerrain x5 and the yaw


def test_qgroundcontrol_mixed_altitude_plan() -> None:
    """As QGroundControl writes a PX4 plan: a takeoff in frame 3 with yaw null, then a waypoint whose altitude it
    computed above terrain (AltitudeMode 3: frame 0, AMSL in params[6], the height above terrain in Altitude)."""
    text = json.dumps({
        "fileType": "Plan", "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl", "version": 1,
        "rallyPoints": {"points": [], "version": 2},
        "mission": {"cruiseSpeed": 15, "firmwareType": 12, "globalPlanAltitudeMode": 3, "hoverSpeed": 5,
                    "plannedHomePosition": [47.3977507, 8.5456074, 487.9], "vehicleType": 2, "version": 2,
                    "items": [
                        {"AMSLAltAboveTerrain": None, "Altitude": 16, "AltitudeMode": 1, "autoContinue": True,
                         "command": 22, "doJumpId": 1, "frame": 3, "type": "SimpleItem",
                         "params": [0, 0, 0, None, 47.3977507, 8.5456074, 16]},
                        {"AMSLAltAboveTerrain": 499, "Altitude": 16, "AltitudeMode": 3, "autoContinue": True,
                         "command": 16, "doJumpId": 2, "frame": 0, "type": "SimpleItem",
                         "params": [0, 0, 0, None, 47.39919907, 8.54621452, 499]}]}})
    mission = mf.loads_plan(text)
    takeoff, wp = mission.items
    assert (takeoff.command, takeoff.frame, takeoff.x, takeoff.y, takeoff.z) == (22, 3, 473977507, 85456074, 16.0)
    assert math.isnan(takeoff.param4)
    assert (wp.frame, wp.x, wp.y, wp.z) == (0, 473991991, 85462145, 499.0)
    assert mission.home == Home(47.3977507, 8.5456074, 487.9)
    assert mf.same_items(mf.loads_plan(mf.dumps_plan(mission.items, mission.home)).items, mission.items)


# ------------------------------------------------------------------------------------------- bad files


def _plan_doc() -> dict:
    return json.loads(SQUARE_PLAN.read_text())


def _plan_with(tmp_path: Path, edit) -> Path:
    doc = _plan_doc()
    edit(doc)
    path = tmp_path / "bad.plan"
    path.write_text(json.dumps(doc).replace('"__1e400__"', "1e400"))  # json.dumps would write Infinity
    return path


def _set_item(i: int, key: str, value):
    def edit(doc: dict) -> None:
        doc["mission"]["items"][i][key] = value
    return edit


def _set_param(i: int, k: int, value):
    def edit(doc: dict) -> None:
        doc["mission"]["items"][i]["params"][k] = value
        if k == 6:
            doc["mission"]["items"][i]["Altitude"] = value
    return edit


def _drop_item_key(i: int, key: str):
    def edit(doc: dict) -> None:
        del doc["mission"]["items"][i][key]
    return edit


def _drop_mission_key(key: str):
    def edit(doc: dict) -> None:
        del doc["mission"][key]
    return edit


PLAN_CASES = {
    "missing command": (_drop_item_key(2, "command"), r"mission\.items\[2\]: command is missing"),
    "missing params": (_drop_item_key(0, "params"), r"mission\.items\[0\]: params is missing"),
    "missing autoContinue": (_drop_item_key(1, "autoContinue"), r"items\[1\]: autoContinue is missing"),
    "missing type": (_drop_item_key(4, "type"), r"items\[4\]: type is missing"),
    "missing home": (_drop_mission_key("plannedHomePosition"), r"mission: plannedHomePosition is missing"),
    "missing items": (_drop_mission_key("items"), r"mission: items is missing"),
    "unknown frame": (_set_item(3, "frame", 99), r"items\[3\]: frame = 99 is not a known MAV_FRAME; allowed: 0 "),
    "unsupported frame": (_set_item(3, "frame", 1),
                          r"items\[3\]: frame = 1 \(MAV_FRAME_LOCAL_NED\) is not supported"),
    "unknown command": (_set_item(1, "command", 9999), r"items\[1\]: command = 9999 is not a known MAV_CMD"),
    "unsupported command": (_set_item(1, "command", 178),
                            r"command = 178 \(MAV_CMD_DO_CHANGE_SPEED\) is not supported; allowed: 16 "),
    "NaN latitude": (_set_param(2, 4, None), r"items\[2\]: params\[4\] \(latitude\) = null must be a finite"),
    "NaN hold": (_set_param(2, 0, None),
                 r"items\[2\]: params\[0\] \(param1, hold time s\) = NaN must be a finite number"),
    "inf altitude": (_set_param(1, 6, "__1e400__"), r"items\[1\]: params\[6\] \(altitude m\) = inf must be a finite"),
    "float32 overflow": (_set_param(1, 1, 1e39), r"params\[1\] \(param2, acceptance radius m\) = 1e\+39 does not"),
    "latitude 91": (_set_param(0, 4, 91.0), r"items\[0\]: params\[4\] \(latitude\) = 91.0 is out of range; "
                    r"allowed \[-90, 90\]"),
    "longitude -180.5": (_set_param(0, 5, -180.5), r"params\[5\] \(longitude\) = -180.5 is out of range"),
    "negative hold": (_set_param(3, 0, -2.5), r"items\[3\]: hold time \(param1\) = -2.5 s must be >= 0"),
    "string param": (_set_param(3, 0, "10"), r"items\[3\]: params\[0\] = '10' must be a number or null"),
    "six params": (_set_item(0, "params", [0, 0, 0, 0, 47.0, 8.0]), r"items\[0\]: params = .* must be a list of 7"),
    "complex item": (_set_item(2, "type", "ComplexItem"), r"items\[2\]: type = 'ComplexItem' is not supported"),
    "bool command": (_set_item(0, "command", True), r"items\[0\]: command = True must be an integer"),
    "autoContinue 1": (_set_item(0, "autoContinue", 1), r"items\[0\]: autoContinue = 1 must be true or false"),
    "altitude copy differs": (_set_item(1, "Altitude", 5), r"items\[1\]: Altitude = 5 differs from params\[6\] = 2"),
    "terrain altitude mode": (_set_item(1, "AltitudeMode", 4),
                              r"items\[1\]: AltitudeMode = 4 does not match frame 6; allowed 1 "),
    "empty mission": (lambda d: d["mission"].__setitem__("items", []), r"bad\.plan: the mission is empty"),
    "wrong file type": (lambda d: d.__setitem__("fileType", "GeoFence"), r"fileType = 'GeoFence', expected 'Plan'"),
    "mission version 3": (lambda d: d["mission"].__setitem__("version", 3), r"mission: version = 3 is not supp"),
    "home latitude 95": (lambda d: d["mission"].__setitem__("plannedHomePosition", [95, 8, 488]),
                         r"mission: plannedHomePosition is invalid: home latitude 95.0 is out of range"),
    "home of 2 values": (lambda d: d["mission"].__setitem__("plannedHomePosition", [47, 8]),
                         r"plannedHomePosition = \[47, 8\] must be \[latitude, longitude, altitude AMSL\]"),
}


@pytest.mark.parametrize("case", sorted(PLAN_CASES))
def test_bad_plan_is_rejected_with_file_item_and_field(tmp_path: Path, case: str) -> None:
    edit, pattern = PLAN_CASES[case]
    path = _plan_with(tmp_path, edit)
    with pytest.raises(mf.MissionFileError, match=pattern) as info:
        mf.load_mission(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and "\n" not in message


@pytest.mark.parametrize(("text", "pattern"), [
    ('{"fileType": "Plan", ', r"bad\.plan: not valid JSON: Expecting property name enclosed in double quotes "
                              r"at line 1 column 22"),
    ('{"fileType": "Plan", "version": 1, "mission": {"version": 2, "firmwareType": 12, "plannedHomePosition": '
     '[NaN, 8, 488], "items": []}}', r"bad\.plan: not valid JSON: NaN is not valid JSON"),
    ("[1, 2]", r"bad\.plan: not a QGroundControl plan: the top level must be a JSON object"),
    ("QGC WPL 110\n", r"bad\.plan: not valid JSON"),
])
def test_bad_plan_text(tmp_path: Path, text: str, pattern: str) -> None:
    path = tmp_path / "bad.plan"
    path.write_text(text)
    with pytest.raises(mf.MissionFileError, match=pattern):
        mf.load_mission(path)


GOOD_LINE = ["1", "0", "6", "16", "10", "0", "0", "90", "47.3977420", "8.5456139", "2", "1"]


def _wpl_line(**changes: str) -> str:
    cols = list(GOOD_LINE)
    for name, value in changes.items():
        cols[mf.WPL_COLUMNS.index(name)] = value
    return "\t".join(cols)


WPL_HEAD = "QGC WPL 110\n0\t0\t6\t16\t10\t0\t0\t90\t47.3977420\t8.5455940\t0\t1\n"
WPL_CASES = {
    "11 columns": (WPL_HEAD + "\t".join(GOOD_LINE[:11]) + "\n",
                   r"line 3: 11 columns, expected 12: INDEX CURRENT COORD_FRAME COMMAND"),
    "unknown frame": (WPL_HEAD + _wpl_line(COORD_FRAME="42") + "\n",
                      r"line 3 \(item 1\): COORD_FRAME = 42 is not a known MAV_FRAME"),
    "unsupported frame": (WPL_HEAD + _wpl_line(COORD_FRAME="8") + "\n",
                          r"line 3 \(item 1\): COORD_FRAME = 8 \(MAV_FRAME_BODY_NED\) is not supported"),
    "unknown command": (WPL_HEAD + _wpl_line(COMMAND="12345") + "\n",
                        r"line 3 \(item 1\): COMMAND = 12345 is not a known MAV_CMD"),
    "unsupported command": (WPL_HEAD + _wpl_line(COMMAND="20") + "\n",
                            r"COMMAND = 20 \(MAV_CMD_NAV_RETURN_TO_LAUNCH\) is not supported"),
    "frame not integer": (WPL_HEAD + _wpl_line(COORD_FRAME="6.0") + "\n",
                          r"line 3 \(item 1\): COORD_FRAME = '6.0' must be an integer"),
    "NaN latitude": (WPL_HEAD + _wpl_line(LATITUDE="nan") + "\n",
                     r"line 3 \(item 1\): LATITUDE = NaN must be a finite number of degrees"),
    "NaN altitude": (WPL_HEAD + _wpl_line(ALTITUDE="NaN") + "\n",
                     r"line 3 \(item 1\): ALTITUDE = NaN must be a finite number"),
    "inf hold": (WPL_HEAD + _wpl_line(PARAM1="inf") + "\n", r"line 3 \(item 1\): PARAM1 = inf must be a finite"),
    "latitude -90.5": (WPL_HEAD + _wpl_line(LATITUDE="-90.5") + "\n",
                       r"line 3 \(item 1\): LATITUDE = -90.5 is out of range; allowed \[-90, 90\] degrees"),
    "longitude 200": (WPL_HEAD + _wpl_line(LONGITUDE="200") + "\n", r"LONGITUDE = 200 is out of range"),
    "latitude text": (WPL_HEAD + _wpl_line(LATITUDE="47,39") + "\n", r"LATITUDE = '47,39' must be a number"),
    "negative hold": (WPL_HEAD + _wpl_line(PARAM1="-0.5") + "\n",
                      r"line 3 \(item 1\): hold time \(param1\) = -0.5 s must be >= 0"),
    "index out of order": (WPL_HEAD + _wpl_line(INDEX="2") + "\n",
                           r"line 3 \(item 1\): INDEX = 2, expected 1 \(items are numbered 0, 1, 2"),
    "current 2": (WPL_HEAD + _wpl_line(CURRENT="2") + "\n", r"CURRENT = 2 is out of range; allowed \[0, 1\]"),
    "empty mission": ("QGC WPL 110\n\n", r"bad\.waypoints: the mission is empty"),
    "wrong version": ("QGC WPL 120\n" + WPL_HEAD.split("\n", 1)[1],
                      r"not a 'QGC WPL 110' waypoint file: first line is 'QGC WPL 120'"),
    "a plan in disguise": (SQUARE_PLAN.read_text(), r"not a 'QGC WPL 110' waypoint file: first line is '\{'"),
    "empty file": ("", r"not a 'QGC WPL 110' waypoint file: first line is ''"),
}


@pytest.mark.parametrize("case", sorted(WPL_CASES))
def test_bad_waypoints_is_rejected_with_file_item_and_field(tmp_path: Path, case: str) -> None:
    text, pattern = WPL_CASES[case]
    path = tmp_path / "bad.waypoints"
    path.write_text(text)
    with pytest.raises(mf.MissionFileError, match=pattern) as info:
        mf.load_mission(path)
    assert str(info.value).startswith(f"{path}: ") and "\n" not in str(info.value)


def test_waypoints_comments_and_blank_lines_are_skipped() -> None:
    text = "QGC WPL 110\n# written by hand\n\n" + WPL_HEAD.split("\n", 1)[1] + "# next\n" + _wpl_line() + "\n"
    assert len(mf.loads_waypoints(text).items) == 2


def test_unreadable_paths(tmp_path: Path) -> None:
    with pytest.raises(mf.MissionFileError, match=r"nope\.plan: no such file"):
        mf.load_mission(tmp_path / "nope.plan")
    (tmp_path / "m.kml").write_text("<kml/>")
    with pytest.raises(mf.MissionFileError, match=r"m\.kml: unknown mission file type '\.kml'; use \.plan"):
        mf.load_mission(tmp_path / "m.kml")
    (tmp_path / "bin.plan").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(mf.MissionFileError, match=r"bin\.plan: not a text file"):
        mf.load_mission(tmp_path / "bin.plan")


def test_the_same_mission_whichever_item_is_current() -> None:
    from dataclasses import replace

    from quadrotor.geodetic import Home
    from quadrotor.mission import items_from_points, same_mission

    items = items_from_points([(0, 0, 0, 0), (4, 1.0, 0, 2.0), (8, 1.0, 1.0, 2.0)], Home())
    flown = [replace(i, current=int(i.seq == 1)) for i in items]  # a download mid-mission
    assert same_mission(items, flown)
    no_yaw = [replace(i, param4=float("nan")) for i in items]  # yaw "unchanged": NaN equals NaN
    assert same_mission(no_yaw, [replace(i, current=1) for i in no_yaw])
    assert not same_mission(items, items[:2])
    assert not same_mission(items, [*items[:2], replace(items[2], z=items[2].z + 0.5)])
    assert not same_mission(items, [*items[:2], replace(items[2], param1=1.0)])
