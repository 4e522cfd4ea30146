"""Real MAVSDK-Python 4 (the stock PX4 ground-station library) against the real plant and companion, one pair for
the module: FTP, parameters, home, failure injection the PX4 way (SYS_FAILURE_EN, then the failure plugin), takeoff
and land, the mission (mission_raw upload, start_mission in PX4 Mission mode), hold, resume and return to launch,
and last examples/mavsdk_square.py as a user runs it. Nothing quadftc-specific is sent. Each test leaves the vehicle
landed, disarmed and without a fault."""

from __future__ import annotations

import asyncio
import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from gcs_stack import Stack, first, start_stack
from MAVProxy.modules.lib import param_ftp
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.failure import FailureAsync
from mavsdk.asyncio.plugins.ftp import FtpAsync
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.failure import FailureError, FailureResult, FailureType, FailureUnit
from mavsdk.plugins.ftp import FilesystemEntry, FtpError, FtpResult
from mavsdk.plugins.param import ParamError, ParamResult
from mavsdk.plugins.telemetry import FlightMode, LandedState

from quadrotor.geodetic import Home
from sitl_plant.params import PARAM_DEFS, Params
from support.processes import REPO, child_env

pytestmark = pytest.mark.processes
SQUARE = REPO / "missions" / "square.plan"
HOLD_S = 2.5  # the square's holds cut to this: 10 s of mission instead of 40
FLIGHT_TIMEOUT_S = 60.0


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    s = start_stack(tmp_path_factory.mktemp("stack"))
    try:
        yield s
    finally:
        s.close()


class Gcs:
    """The plugins a ground station uses, on one MAVSDK system."""

    def __init__(self, system) -> None:  # type: ignore[no-untyped-def]
        self.system = system
        self.action, self.failure, self.ftp = ActionAsync(system), FailureAsync(system), FtpAsync(system)
        self.mission, self.param, self.telemetry = MissionRawAsync(system), ParamAsync(system), TelemetryAsync(system)

    async def mode(self, want: FlightMode, timeout: float = FLIGHT_TIMEOUT_S) -> None:
        await first(self.telemetry.subscribe_flight_mode(), lambda m: m == want, timeout, f"flight mode {want.name}")

    async def landed_and_disarmed(self, timeout: float = FLIGHT_TIMEOUT_S) -> None:
        await first(self.telemetry.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, timeout,
                    "landed")
        await first(self.telemetry.subscribe_armed(), lambda armed: not armed, timeout, "disarmed after landing")


def run(stack: Stack, body) -> None:  # type: ignore[no-untyped-def]
    async def main() -> None:
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as m:
            await m.add_any_connection(stack.mavsdk_url)
            system = await m.first_autopilot(timeout_s=30.0)
            assert system is not None, f"MAVSDK found no autopilot on {stack.mavsdk_url}:\n{stack.logs()}"
            await body(Gcs(system))

    try:
        asyncio.run(asyncio.wait_for(main(), 150.0))
    except BaseException:
        print(stack.logs())
        raise


async def download(ftp: FtpAsync, remote: str, local_dir: Path, burst: bool) -> Path:
    local_dir.mkdir(exist_ok=True)
    async for result, _ in ftp.download(remote, str(local_dir), burst):
        if result == FtpResult.SUCCESS:
            break
    return local_dir / Path(remote).name


def test_mavsdk_ftp_lists_downloads_and_cannot_change_anything(vehicle, tmp_path):
    tlog = vehicle.tmp / "plant.tlog"

    async def body(g: Gcs) -> None:
        entries = {e.name: e for e in (await g.ftp.list_directory("/")).entries}
        assert set(entries) == {"@PARAM", "plant.tlog"}
        assert entries["@PARAM"].entry_type == FilesystemEntry.EntryType.DIRECTORY
        assert entries["plant.tlog"].entry_type == FilesystemEntry.EntryType.FILE
        assert entries["plant.tlog"].size_bytes > 0
        assert [e.name for e in (await g.ftp.list_directory("/@PARAM")).entries] == ["param.pck"]
        pck = await download(g.ftp, "/@PARAM/param.pck", tmp_path / "burst", burst=True)
        decoded = param_ftp.ftp_param_decode(pck.read_bytes())  # MAVProxy's decoder reads what MAVSDK fetched
        assert [n.decode() for n, _, _ in decoded.params] == Params.names()
        assert await g.ftp.are_files_identical(str(pck), "/@PARAM/param.pck")  # CalcFileCRC32, MAVSDK's CRC
        local = await download(g.ftp, "/plant.tlog", tmp_path / "plain", burst=False)
        data = local.read_bytes()
        assert len(data) > 0 and tlog.read_bytes()[:len(data)] == data  # the file as it was when opened
        for change in (g.ftp.remove_file("/plant.tlog"), g.ftp.create_directory("/x"),
                       g.ftp.rename("/plant.tlog", "/y.tlog"), g.ftp.remove_directory("/@PARAM")):
            with pytest.raises(FtpError) as e:
                await change
            assert e.value.result == FtpResult.FILE_PROTECTED
        assert tlog.exists()

    run(vehicle, body)


def test_mavsdk_reads_and_sets_integer_and_float_parameters(vehicle):
    async def body(g: Gcs) -> None:
        p = g.param
        await p.set_param_int("SIM_FAULT_MOT", 3)
        assert await p.get_param_int("SIM_FAULT_MOT") == 3
        await p.set_param_float("SIM_FAULT_GAMMA", 0.25)
        assert await p.get_param_float("SIM_FAULT_GAMMA") == pytest.approx(0.25, abs=1e-7)
        with pytest.raises(ParamError) as e:
            await p.set_param_int("SIM_FAULT_GAMMA", 1)  # MAVSDK's own type check: a float parameter
        assert e.value.result == ParamResult.WRONG_TYPE
        every = await p.get_all_params()
        ints = {q.name: q.value for q in every.int_params}
        floats = {q.name: q.value for q in every.float_params}
        assert set(ints) == {d.name for d in PARAM_DEFS if d.integer}
        assert set(floats) == {d.name for d in PARAM_DEFS if not d.integer}
        assert ints["SIM_FAULT_MOT"] == 3 and floats["SIM_FAULT_GAMMA"] == pytest.approx(0.25, abs=1e-7)
        await p.set_param_int("SIM_FAULT_MOT", 0)
        await p.set_param_float("SIM_FAULT_GAMMA", 0.0)
        assert await p.get_param_int("SIM_FAULT_MOT") == 0

    run(vehicle, body)
    assert "param: SIM_FAULT_MOT" not in vehicle.log("plant")  # no refusal on the way


def test_mavsdk_home(vehicle):
    async def body(g: Gcs) -> None:
        home = await first(g.telemetry.subscribe_home(), lambda h: math.isfinite(h.latitude_deg), 20.0, "home")
        ref = Home()
        assert home.latitude_deg == pytest.approx(ref.lat_deg, abs=1e-7)
        assert home.longitude_deg == pytest.approx(ref.lon_deg, abs=1e-7)
        assert home.absolute_altitude_m == pytest.approx(ref.alt_m, abs=0.01)
        # action.set_home: to a point 11 m north and 3 m up, then back to where the vehicle is (the origin)
        await g.action.set_home(False, ref.lat_deg + 1e-4, ref.lon_deg, ref.alt_m + 3.0)
        moved = await first(g.telemetry.subscribe_home(), lambda h: h.latitude_deg > ref.lat_deg + 5e-5, 10.0,
                            "the new home")
        assert moved.latitude_deg == pytest.approx(ref.lat_deg + 1e-4, abs=1e-6)  # float32 params, if it sends them
        assert moved.absolute_altitude_m == pytest.approx(ref.alt_m + 3.0, abs=0.01)
        pos = await first(g.telemetry.subscribe_position(), lambda p: p.relative_altitude_m < -2.5, 10.0,
                          "3 m below home")
        assert pos.relative_altitude_m == pytest.approx(-3.0, abs=0.01)
        await g.action.set_home(True, 0.0, 0.0, 0.0)
        back = await first(g.telemetry.subscribe_home(), lambda h: h.latitude_deg < ref.lat_deg + 5e-5, 10.0,
                           "home back at the vehicle")
        assert back.latitude_deg == pytest.approx(ref.lat_deg, abs=1e-7)
        assert back.absolute_altitude_m == pytest.approx(ref.alt_m, abs=0.01)

    run(vehicle, body)


def test_mavsdk_failure_injection_the_px4_way(vehicle):
    async def body(g: Gcs) -> None:
        assert await g.param.get_param_int("SYS_FAILURE_EN") == 0  # PX4's default
        with pytest.raises(FailureError) as e:  # MAVSDK reads SYS_FAILURE_EN and, once it has it, does not ask
            await g.failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1)
        assert e.value.result in (FailureResult.DISABLED, FailureResult.DENIED)  # DENIED: the vehicle, if asked
        assert await g.param.get_param_int("SIM_FAULT_MOT") == 0
        await g.param.set_param_int("SYS_FAILURE_EN", 1)
        # MAVSDK's failure plugin reads SYS_FAILURE_EN when it starts (a set through its own param plugin does not
        # reach it): a plugin made after the set, as a script that enables injection first has it
        g.failure = FailureAsync(g.system)
        await g.failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 2)
        # the same fault the plant's own parameters describe: motor 2, gamma 1 (dead)
        assert await g.param.get_param_int("SIM_FAULT_MOT") == 2
        assert await g.param.get_param_float("SIM_FAULT_GAMMA") == 1.0
        await g.failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OK, 2)  # OK clears it
        assert await g.param.get_param_int("SIM_FAULT_MOT") == 0
        await g.param.set_param_float("SIM_FAULT_GAMMA", 0.0)  # no fault left for the tests after this one

    run(vehicle, body)


def test_mavsdk_takeoff_and_land(vehicle):
    async def body(g: Gcs) -> None:
        alt = await g.action.get_takeoff_altitude()  # MIS_TAKEOFF_ALT
        assert alt > 0.5
        await g.action.arm()
        await g.action.takeoff()
        await g.mode(FlightMode.TAKEOFF, 10.0)
        await first(g.telemetry.subscribe_position(), lambda p: abs(p.relative_altitude_m - alt) < 0.2,
                    FLIGHT_TIMEOUT_S, f"at the takeoff altitude {alt} m")
        await g.mode(FlightMode.HOLD)  # PX4 holds once the takeoff is done
        await g.action.land()
        await g.mode(FlightMode.LAND, 10.0)
        await g.landed_and_disarmed()

    run(vehicle, body)


def test_mavsdk_mission_hold_resume_and_return_to_launch(vehicle):
    async def body(g: Gcs) -> None:
        imported = await g.mission.import_qgroundcontrol_mission(str(SQUARE))  # MAVSDK's own plan reader
        items = imported.mission_items
        assert [(i.command, i.frame) for i in items] == [(16, 6)] * 5
        for it in items:
            it.param1 = min(it.param1, HOLD_S)
        await g.mission.upload_mission(items)
        back = await g.mission.download_mission()
        assert [(i.seq, i.command, i.x, i.y, i.z, i.param1) for i in back] == \
            [(i.seq, i.command, i.x, i.y, i.z, i.param1) for i in items]
        await g.action.arm()
        await g.mission.start_mission()  # PX4 Mission mode (MAV_CMD_DO_SET_MODE 4/4)
        await g.mode(FlightMode.MISSION, 10.0)
        await first(g.mission.subscribe_mission_progress(), lambda p: p.current >= 2, FLIGHT_TIMEOUT_S, "item 2")
        await g.action.hold()
        await g.mode(FlightMode.HOLD, 10.0)
        await g.mission.start_mission()  # resumes
        await g.mode(FlightMode.MISSION, 10.0)
        await first(g.mission.subscribe_mission_progress(), lambda p: p.current >= 3, FLIGHT_TIMEOUT_S, "item 3")
        await g.action.return_to_launch()
        await g.mode(FlightMode.RETURN_TO_LAUNCH, 10.0)
        await g.landed_and_disarmed()
        ref = Home()
        pos = await g.telemetry.position()
        assert pos.latitude_deg == pytest.approx(ref.lat_deg, abs=2e-6)  # ~0.2 m: back at home
        assert pos.longitude_deg == pytest.approx(ref.lon_deg, abs=3e-6)
        assert pos.relative_altitude_m == pytest.approx(0.0, abs=0.3)

    run(vehicle, body)


def test_the_example_flies_the_square_fails_a_motor_and_lands(vehicle):
    """examples/mavsdk_square.py (``--short``: the square's holds cut to 2.5 s), a motor failure at item 2."""
    r = subprocess.run([sys.executable, str(REPO / "examples" / "mavsdk_square.py"), "--connect", vehicle.mavsdk_url,
                        "--short", "--failure", "slow", "--motor", "1", "--fault-item", "2", "--timeout", "120"],
                       capture_output=True, text=True, env=child_env(), cwd=REPO, timeout=150)
    out = r.stdout
    assert r.returncode == 0, f"exit {r.returncode}\n{out}\n{r.stderr[-3000:]}\n{vehicle.logs()}"
    for line in ("uploaded 5 items", "failure injection enabled", "armed", "mission started",
                 "injected: motor 1 slow", "mission complete", "landing", "landed and disarmed"):
        assert line in out, f"{line!r} not in the example's output:\n{out}"
    assert out.index("mission item 2/5") < out.index("injected: motor 1 slow") < out.index("mission complete")
