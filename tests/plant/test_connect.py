"""The autopilot face through a real plant process: QGroundControl's connect sequence, parameters, commands,
stream rates, two ground stations at once, clean shutdown."""

from __future__ import annotations

import signal
import socket
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from plant_flight import hover_items, item_int, upload
from plant_harness import Peer, mavlink

from support.ports import free_udp_port
from support.processes import REPO, child_env

pytestmark = pytest.mark.processes
M = mavlink


def test_qgc_connect_sequence(start_plant):
    p = start_plant("--fault-motor", "1", "--gamma", "0.15")
    g = p.gcs
    hb = g.expect("HEARTBEAT")
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, M.MAV_COMP_ID_AUTOPILOT1)
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.system_status == M.MAV_STATE_STANDBY
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.custom_mode == (4 << 16) | (3 << 24)  # PX4 AUTO.LOITER
    # AUTOPILOT_VERSION through MAV_CMD_REQUEST_MESSAGE, ACK first
    g.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                          0, 0, 0, 0, 0, 0))
    ack = g.expect("COMMAND_ACK")
    assert (ack.command, ack.result) == (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_RESULT_ACCEPTED)
    assert (ack.target_system, ack.target_component) == (255, 190)
    av = g.expect("AUTOPILOT_VERSION")
    for cap in ("MAVLINK2", "MISSION_INT", "COMMAND_INT", "PARAM_FLOAT", "MISSION_FLOAT", "FTP", "MISSION_FENCE",
                "MISSION_RALLY"):
        assert av.capabilities & getattr(M, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap
    for cap in ("SET_ATTITUDE_TARGET", "TERRAIN"):
        assert not av.capabilities & getattr(M, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap
    # the deprecated capabilities request gives the same message
    assert g.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1).result == M.MAV_RESULT_ACCEPTED
    assert g.expect("AUTOPILOT_VERSION").capabilities == av.capabilities
    # parameter download
    g.send(M.MAVLink_param_request_list_message(1, 1))
    got = {}
    INTEGER_NAMES = ("SIM_FAULT_MOT", "SIM_FAULT_KIND", "COM_OBL_ACT", "SIM_WIND_TURB", "SYS_FAILURE_EN", "GF_ACTION",
                     "RTL_TYPE", "FLW_TGT_ALT_M")
    # SIM_FAULT_MOT/_GAMMA/_T/_KIND, COM_OF_LOSS_T, COM_OBL_ACT, SIM_FAULT_RAMP/_LEVEL, SIM_WIND_*, the flight
    # modes' and failure injection's, the geofence's and RTL_TYPE, follow-me's FLW_TGT_*, the flight envelope's
    # MPC_*, MIS_DIST_* and NAV_ACC_RAD (docs/plant.md)
    n_params = 41
    while len(got) < n_params:
        pv = g.expect("PARAM_VALUE")
        # as PX4: integer parameters are INT32, their bytes in the float field (byte-wise); the others REAL32
        integer = pv.param_id in INTEGER_NAMES
        assert pv.param_count == n_params
        assert pv.param_type == (M.MAV_PARAM_TYPE_INT32 if integer else M.MAV_PARAM_TYPE_REAL32), pv.param_id
        value = struct.unpack("<i", struct.pack("<f", pv.param_value))[0] if integer else pv.param_value
        got[pv.param_index] = (pv.param_id, value)
    names = {v[0]: v[1] for v in got.values()}
    assert sorted(got) == list(range(n_params))
    assert names["SIM_FAULT_MOT"] == 1.0 and names["SIM_FAULT_T"] == 10.0
    assert names["SIM_FAULT_GAMMA"] == pytest.approx(0.15, abs=1e-7)
    assert names["COM_OF_LOSS_T"] == 1.0 and names["COM_OBL_ACT"] == 0.0
    # mission download of the empty plan: count 0, then the ground's ACK
    g.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    mc = g.expect("MISSION_COUNT")
    assert (mc.count, mc.mission_type, mc.target_system, mc.target_component) == (0, 0, 255, 190)


def test_param_read_set_and_range(start_plant):
    p = start_plant()
    g = p.gcs
    g.send(M.MAVLink_param_request_read_message(1, 1, b"SIM_FAULT_GAMMA", -1))
    pv = g.expect("PARAM_VALUE")
    assert (pv.param_id, pv.param_value, pv.param_index) == ("SIM_FAULT_GAMMA", 0.0, 1)
    g.send(M.MAVLink_param_request_read_message(1, 1, b"", 5))
    assert g.expect("PARAM_VALUE").param_id == "COM_OBL_ACT"
    g.send(M.MAVLink_param_set_message(1, 1, b"SIM_FAULT_GAMMA", 0.3, M.MAV_PARAM_TYPE_REAL32))
    pv = g.expect("PARAM_VALUE", cond=lambda m: m.param_id == "SIM_FAULT_GAMMA")
    assert pv.param_value == pytest.approx(0.3, abs=1e-7)
    # out of range: the unchanged value comes back, and a STATUSTEXT says why
    g.send(M.MAVLink_param_set_message(1, 1, b"SIM_FAULT_GAMMA", 1.5, M.MAV_PARAM_TYPE_REAL32))
    pv = g.expect("PARAM_VALUE", cond=lambda m: m.param_id == "SIM_FAULT_GAMMA")
    assert pv.param_value == pytest.approx(0.3, abs=1e-7)
    sev, text = g.expect_text("param: SIM_FAULT_GAMMA")
    assert "out of range" in text and sev == M.MAV_SEVERITY_WARNING
    g.send(M.MAVLink_param_set_message(1, 1, b"SIM_FAULT_MOT", 2.5, M.MAV_PARAM_TYPE_REAL32))
    assert g.expect("PARAM_VALUE", cond=lambda m: m.param_id == "SIM_FAULT_MOT").param_value == 0.0
    # another system's parameters are not ours
    g.send(M.MAVLink_param_set_message(9, 1, b"SIM_FAULT_MOT", 1.0, M.MAV_PARAM_TYPE_REAL32))
    g.send(M.MAVLink_param_request_read_message(1, 1, b"SIM_FAULT_MOT", -1))
    assert g.expect("PARAM_VALUE", cond=lambda m: m.param_id == "SIM_FAULT_MOT").param_value == 0.0


def test_commands_acked(start_plant):
    p = start_plant()
    g = p.gcs
    assert g.command(12345).result == M.MAV_RESULT_UNSUPPORTED
    assert g.command(M.MAV_CMD_DO_SET_SERVO).result == M.MAV_RESULT_UNSUPPORTED
    assert g.command(M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_DENIED  # not armed, and says why
    assert g.expect_text("mode TAKEOFF: refused")[1] == "mode TAKEOFF: refused, arm first"
    assert g.command(M.MAV_CMD_MISSION_START).result == M.MAV_RESULT_DENIED  # not armed
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert g.expect("HEARTBEAT", cond=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED).system_status == \
        M.MAV_STATE_ACTIVE
    assert g.command(M.MAV_CMD_MISSION_START).result == M.MAV_RESULT_DENIED  # no mission
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED  # on the ground
    g.expect("HEARTBEAT", cond=lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert g.command(M.MAV_CMD_REQUEST_MESSAGE, 99999).result == M.MAV_RESULT_DENIED
    # COMMAND_INT is answered the same way
    g.send(M.MAVLink_command_int_message(1, 1, 0, M.MAV_CMD_REQUEST_MESSAGE, 0, 0,
                                         M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 0, 0, 0, 0, 0, 0))
    ack = g.expect("COMMAND_ACK", cond=lambda m: m.command == M.MAV_CMD_REQUEST_MESSAGE)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    ess = g.expect("EXTENDED_SYS_STATE")
    assert ess.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    # set current on a mission
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    assert g.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 2).result == M.MAV_RESULT_ACCEPTED
    assert g.expect("MISSION_CURRENT", cond=lambda m: m.seq == 2).total == 3
    assert g.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 3).result == M.MAV_RESULT_DENIED
    # a command for another system gets no answer at all
    g.drain()
    g.send(M.MAVLink_command_long_message(7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    assert not [m for m in g.collect(0.5) if m.get_type() == "COMMAND_ACK"]


def test_message_interval_changes_the_stream(start_plant):
    p = start_plant()
    g = p.gcs
    msgid = M.MAVLINK_MSG_ID_ATTITUDE
    assert g.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 200_000).result == M.MAV_RESULT_ACCEPTED
    assert g.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, msgid).result == M.MAV_RESULT_ACCEPTED
    mi = g.expect("MESSAGE_INTERVAL")
    assert (mi.message_id, mi.interval_us) == (msgid, 200_000)
    g.drain()
    sent_at = [m.time_boot_ms for m in g.collect(2.0) if m.get_type() == "ATTITUDE"]
    # 5 Hz (the wall clock before a mission), by the vehicle's own stamps: a busy machine may delay one message, so
    # the typical gap is judged, not a count in the test's two seconds
    assert len(sent_at) >= 3 and 190 <= float(np.median(np.diff(sent_at))) <= 210, sent_at
    assert g.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, -1).result == M.MAV_RESULT_ACCEPTED
    g.drain()
    assert not [m for m in g.collect(1.0) if m.get_type() == "ATTITUDE"]
    assert g.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 0).result == M.MAV_RESULT_ACCEPTED  # default: 20 Hz
    g.drain()
    n20 = sum(1 for m in g.collect(1.0) if m.get_type() == "ATTITUDE")
    assert 15 <= n20 <= 25
    assert g.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 99999, 1000).result == M.MAV_RESULT_DENIED
    # the stream has every message of the design's list
    types = {m.get_type() for m in g.collect(1.5)}
    for t in ("HEARTBEAT", "SYS_STATUS", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
              "EXTENDED_SYS_STATE", "MISSION_CURRENT", "ESC_TELEMETRY_1_TO_4", "ACTUATOR_OUTPUT_STATUS",
              "SERVO_OUTPUT_RAW"):
        assert t in types, t


def test_two_ground_stations_and_listen_port(start_plant):
    port = free_udp_port()
    p = start_plant("--gcs-listen", f"udpin:127.0.0.1:{port}")
    a, b = Peer(sysid=250), Peer(sysid=251)
    p.peers += [a, b]
    for peer in (a, b):
        peer.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
                  ("127.0.0.1", port))
    for peer in (a, b):
        peer.expect("HEARTBEAT", 3.0)  # each answered at its own source address
    a.send(M.MAVLink_param_set_message(1, 1, b"SIM_FAULT_GAMMA", 0.5, M.MAV_PARAM_TYPE_REAL32))
    # the change is announced to every ground station, on every link
    for peer in (a, b, p.gcs):
        pv = peer.expect("PARAM_VALUE", cond=lambda m: m.param_id == "SIM_FAULT_GAMMA")
        assert pv.param_value == 0.5
    # b downloads while a uploads: the plan a uploaded is what b sees
    assert upload(a, hover_items()) == M.MAV_MISSION_ACCEPTED
    b.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    assert b.expect("MISSION_COUNT").count == 3


def test_sigint_and_sigterm_shut_down_cleanly(start_plant, tmp_path):
    for sig in (signal.SIGINT, signal.SIGTERM):
        p = start_plant("--tlog", str(tmp_path / f"s{sig}.tlog"))
        assert p.stop(sig) == 0  # within stop's 10 s, or it fails
        assert "plant down" in p.log()
        assert (tmp_path / f"s{sig}.tlog").stat().st_size > 0


@pytest.mark.parametrize(("args", "needle"), [
    (["--fault-motor", "5"], "--fault-motor 5"),
    (["--fault-motor", "1", "--gamma", "1.5"], "--gamma 1.5"),
    (["--gamma", "0.2"], "--fault-motor"),
    (["--fault-motor", "1", "--gamma", "0.1", "--fault-time", "-1"], "--fault-time -1"),
    (["--state-rate", "300"], "300"),
    (["--physics-rate", "900"], "900"),
    (["--gcs", "tcp:localhost:5760"], "--gcs"),
    (["--home", "100,0,0"], "latitude"),
    (["--airframe", "nosuch"], "nosuch"),
    (["--sysid", "0"], "--sysid 0"),
    (["--poll", "150"], "--poll 150.0 ms is out of range; allowed [0, 100]"),
    (["--spin", "3"], "--spin 3.0 ms is out of range; allowed [0, half a period]"),
    (["--wind-speed", "80"], "wind speed 80.0 is out of range; allowed [0, 50]"),
    (["--state-noise", "gps"], "state noise 'gps' is neither a preset"),
    (["--fault", "stuck:9"], "fault motor 9 is out of range"),
    (["--mass-scale", "20"], "mass scale 20.0 is out of range; allowed [0.1, 10]"),
    (["--seed", "-4"], "--seed -4 is out of range"),
])
def test_cli_rejects_bad_values_in_one_line(args, needle, capsys):
    from sitl_plant.cli import main

    assert main(args) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], lines


def test_cli_bad_value_exit_code_from_the_module():
    r = subprocess.run([sys.executable, "-m", "sitl_plant", "--fault-motor", "1", "--gamma", "-0.1"],
                       capture_output=True, text=True, timeout=60, env=child_env(), cwd=REPO)
    assert r.returncode == 2
    assert r.stderr.strip() == "sitl_plant: error: --gamma -0.1 is out of range; allowed [0, 1]"


def test_listen_port_in_use_is_a_one_line_error():
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    try:
        url = f"udpin:127.0.0.1:{busy.getsockname()[1]}"
        r = subprocess.run([sys.executable, "-m", "sitl_plant", "--gcs-listen", url], capture_output=True, text=True,
                           timeout=60, env=child_env(), cwd=REPO)
    finally:
        busy.close()
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and url in lines[0] and "in use" in lines[0], r.stderr


def test_cli_help():
    r = subprocess.run([sys.executable, "-m", "sitl_plant", "--help"], capture_output=True, text=True, timeout=60,
                       env=child_env(), cwd=REPO)
    assert r.returncode == 0
    for flag in ("--airframe", "--fault-motor", "--gamma", "--fault-time", "--gcs", "--companion", "--sysid",
                 "--home", "--lockstep", "--realtime", "--physics-rate", "--state-rate", "--tlog", "--signing-key",
                 "--log-level", "--record", "--gcs-listen"):
        assert flag in r.stdout


def test_statustext_long_messages_are_chunked(start_plant):
    p = start_plant()
    g = p.gcs
    long_name = b"X" * 16
    g.send(M.MAVLink_param_set_message(1, 1, long_name, 1.0, M.MAV_PARAM_TYPE_REAL32))
    first = g.expect("STATUSTEXT", cond=lambda m: m.id != 0)
    assert first.chunk_seq == 0 and len(first.text) == 50
    chunks = [first]
    while len(chunks[-1].text) == 50:
        chunks.append(g.expect("STATUSTEXT", cond=lambda m: m.id == first.id))
    text = "".join(c.text for c in chunks)
    assert [c.chunk_seq for c in chunks] == list(range(len(chunks)))
    assert text.startswith("param: 'XXXXXXXXXXXXXXXX' is not a parameter")


def test_item_int_helper_round_trip():
    it = hover_items()[1]
    m = item_int(it)
    assert (m.seq, m.x, m.y, m.z, m.param1) == (1, it.x, it.y, it.z, it.param1)


def _barrier(peer: Peer, addr: tuple[str, int] | None = None) -> None:
    """Return once the plant has handled everything ``peer`` sent before: its answer to a PARAM_REQUEST_READ comes
    after it, on the same socket, and anything the plant forwarded meanwhile has reached the other peers' buffers
    (loopback delivers at ``sendto``)."""
    peer.send(M.MAVLink_param_request_read_message(1, 1, b"COM_OF_LOSS_T", -1), addr)
    peer.expect("PARAM_VALUE", cond=lambda m: m.param_id == "COM_OF_LOSS_T")


def _from(peer: Peer, sender: tuple[int, int], kind: str) -> list[bytes]:
    peer.poll()
    return [bytes(m.get_msgbuf()) for m in peer.find(kind, lambda m: (m.get_srcSystem(), m.get_srcComponent())
                                                              == sender)]


@pytest.mark.parametrize("forward", [True, False])
def test_the_plant_routes_between_its_links_as_mavlink_routing_has_it(start_plant, forward):
    """Broadcasts cross to every other link unchanged (the companion's HEARTBEAT to both ground stations, a ground
    station's to the companion and the other ground station); addressed messages go only to where their addressee
    was heard; messages for the autopilot and the actuator input stay put. With --no-forward nothing crosses."""
    listen = free_udp_port()
    p = start_plant("--gcs-listen", f"udpin:127.0.0.1:{listen}", *([] if forward else ["--no-forward"]))
    qgc = Peer(sysid=254, compid=190)
    p.peers.append(qgc)
    at_listen = ("127.0.0.1", listen)
    _barrier(qgc, at_listen)  # now a peer of the listening link, and heard as (254, 190)
    gcs_hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3)
    raw_qgc_hb = qgc.pack(gcs_hb)
    qgc.send_raw(raw_qgc_hb)
    comp_hb = p.comp.pack(M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                      M.MAV_STATE_ACTIVE, 3))
    p.comp.send_raw(comp_hb)
    raw_gcs_hb = p.gcs.pack(gcs_hb)
    p.gcs.send_raw(raw_gcs_hb)
    for peer, addr in ((qgc, at_listen), (p.comp, None), (p.gcs, None)):
        _barrier(peer, addr)  # every sender heard (the plant reads its sockets in no promised order)
    # for the companion's component (heard on the companion link), from QGC; and the companion's answer to QGC
    to_comp = qgc.pack(M.MAVLink_command_long_message(1, 196, M.MAV_CMD_REQUEST_MESSAGE, 0, 1, 0, 0, 0, 0, 0, 0))
    qgc.send_raw(to_comp)
    ack = p.comp.pack(M.MAVLink_command_ack_message(M.MAV_CMD_REQUEST_MESSAGE, M.MAV_RESULT_UNSUPPORTED, 0, 0,
                                                    254, 190))
    p.comp.send_raw(ack)
    # for the autopilot; and the actuator input
    p.gcs.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 1, 0, 0, 0, 0, 0, 0))
    p.comp.send(M.MAVLink_hil_actuator_controls_message(0, [0.5] * 16, 0, 0))
    for peer, addr in ((qgc, at_listen), (p.comp, None), (p.gcs, None)):
        _barrier(peer, addr)
    comp, gcs, qgc_id = (1, 196), (255, 190), (254, 190)
    crossed = {
        "companion HEARTBEAT at --gcs": _from(p.gcs, comp, "HEARTBEAT"),
        "companion HEARTBEAT at --gcs-listen": _from(qgc, comp, "HEARTBEAT"),
        "--gcs HEARTBEAT at the companion": _from(p.comp, gcs, "HEARTBEAT"),
        "--gcs HEARTBEAT at --gcs-listen": _from(qgc, gcs, "HEARTBEAT"),
        "--gcs-listen HEARTBEAT at the companion": _from(p.comp, qgc_id, "HEARTBEAT"),
        "--gcs-listen HEARTBEAT at --gcs": _from(p.gcs, qgc_id, "HEARTBEAT"),
        "QGC's command for the companion at the companion": _from(p.comp, qgc_id, "COMMAND_LONG"),
        "the companion's answer at QGC": _from(qgc, comp, "COMMAND_ACK"),
    }
    if forward:
        assert crossed == {
            "companion HEARTBEAT at --gcs": [comp_hb], "companion HEARTBEAT at --gcs-listen": [comp_hb],
            "--gcs HEARTBEAT at the companion": [raw_gcs_hb], "--gcs HEARTBEAT at --gcs-listen": [raw_gcs_hb],
            "--gcs-listen HEARTBEAT at the companion": [raw_qgc_hb], "--gcs-listen HEARTBEAT at --gcs": [raw_qgc_hb],
            "QGC's command for the companion at the companion": [to_comp], "the companion's answer at QGC": [ack]}
    else:
        assert crossed == {k: [] for k in crossed}
    # never: an addressed message anywhere but to its addressee, the autopilot's own, the actuator input
    assert _from(p.gcs, qgc_id, "COMMAND_LONG") == [] and _from(p.gcs, comp, "COMMAND_ACK") == []
    assert _from(p.comp, gcs, "COMMAND_LONG") == [] and _from(qgc, gcs, "COMMAND_LONG") == []
    assert _from(p.gcs, comp, "HIL_ACTUATOR_CONTROLS") == [] and _from(qgc, comp, "HIL_ACTUATOR_CONTROLS") == []
    assert p.proc.poll() is None, p.log()


def test_the_companions_statustext_reaches_the_ground_station(start_plant):
    """The plant forwards what the companion says (STATUSTEXT) to the ground unchanged: the same text, severity and
    sender (the companion's system and component id), as PX4 forwards between its MAVLink links."""
    p = start_plant()
    p.comp.send(M.MAVLink_statustext_message(M.MAV_SEVERITY_WARNING, b"AFTC: motor 1 cap 320 reallocated", 0, 0))
    sev, text = p.gcs.expect_text("AFTC: motor 1")
    assert (sev, text) == (M.MAV_SEVERITY_WARNING, "AFTC: motor 1 cap 320 reallocated")
    (m,) = p.gcs.find("STATUSTEXT", lambda m: m.text.startswith("AFTC"))
    assert (m.get_srcSystem(), m.get_srcComponent()) == (1, 196)
    # and nothing goes back to where it came from
    p.comp.collect(0.3)
    assert not p.comp.find("STATUSTEXT", lambda m: m.text.startswith("AFTC"))


def test_speed_factor_default_env_and_flag(monkeypatch):
    """sitl_plant alone paces lockstep at real time (1, as PX4 SITL); PX4_SIM_SPEED_FACTOR changes it; the flag wins;
    quadftc fly and the tests run at 0 (as fast as possible)."""
    from sitl_plant.cli import build_parser, config_from_args

    def speed(*argv: str) -> float:
        return config_from_args(build_parser().parse_args(list(argv))).speed_factor

    monkeypatch.delenv("PX4_SIM_SPEED_FACTOR", raising=False)
    assert speed() == 1.0
    monkeypatch.setenv("PX4_SIM_SPEED_FACTOR", "0")
    assert speed() == 0.0
    assert speed("--speed-factor", "2.5") == 2.5
    from quadftc.ground.stack_args import plant_args
    from quadftc.lab.scenario import Scenario

    assert "--speed-factor=0" in plant_args(Scenario(), 1, 2, Path("/tmp/x"), False, "INFO")
