"""Messages that broke the plant's handlers (issue 17, finding 7): each is answered as its protocol says, and
nothing raises inside the plant."""

from __future__ import annotations

import math
import time

import pytest
from plant_harness import mavlink

pytestmark = pytest.mark.processes
M = mavlink


def test_get_message_interval_with_a_nan_or_too_large_id_is_denied_and_a_good_one_answered(start_plant):
    p = start_plant()
    g = p.gcs
    for bad in (math.nan, math.inf, 70000.0, -3.0, 30.5):
        ack = g.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, bad)
        assert ack.result == M.MAV_RESULT_DENIED, bad
    ack = g.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, float(M.MAVLINK_MSG_ID_ATTITUDE))
    assert ack.result == M.MAV_RESULT_ACCEPTED
    mi = g.expect("MESSAGE_INTERVAL", cond=lambda m: m.message_id == M.MAVLINK_MSG_ID_ATTITUDE)
    assert mi.interval_us == 50_000  # 20 Hz on the ground link
    assert not g.find("MESSAGE_INTERVAL", lambda m: m.message_id != M.MAVLINK_MSG_ID_ATTITUDE)
    assert p.stop() == 0
    assert "Traceback" not in p.log()


def test_mission_current_from_a_peer_is_ignored_without_an_error(start_plant):
    p = start_plant()
    g = p.gcs
    for _ in range(5):
        g.send(M.MAVLink_mission_current_message(0, 3, 0, 0))
    assert g.command(M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_HEARTBEAT)).result == M.MAV_RESULT_ACCEPTED
    assert p.stop() == 0
    assert "Traceback" not in p.log() and "error handling" not in p.log()


def test_a_refused_param_set_is_told_to_the_sender_only_and_rate_limited(start_plant):
    p = start_plant()
    g, c = p.gcs, p.comp
    n = 40
    for i in range(n):
        g.send(M.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM" if i % 2 else b"SIM_FAULT_GAMMA",
                                           7.0, M.MAV_PARAM_TYPE_REAL32))
    # the parameter protocol's answer to a refused set is the current value: one per known name
    for _ in range(n // 2):
        pv = g.expect("PARAM_VALUE", cond=lambda m: m.param_id == "SIM_FAULT_GAMMA")
        assert pv.param_value == 0.0
    # a round trip after the burst: everything the burst caused has arrived
    g.command(M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_HEARTBEAT))
    c.command(M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_HEARTBEAT))
    refusals = [t for _, t in g.texts() if t.startswith("param:")]
    assert 1 <= len(refusals) <= 5, refusals  # the first ones, then at most one a second
    assert not [t for _, t in c.texts() if t.startswith("param:")]  # nothing on the other link
    assert p.stop() == 0


def test_a_crash_to_a_non_finite_state_leaves_the_plant_answering(start_plant, tmp_path):
    """Finding 2: motors 2 and 4 full, 1 and 3 off spin the vehicle up in yaw until the as-printed rotational drag
    (-k psi_dot^2) makes the state non-finite within 0.1 s. The plant reports the crash, keeps heartbeating with
    MAV_STATE_EMERGENCY, keeps answering, and stops cleanly with its record closed."""
    from plant_flight import answer, arm_and_start, hover_items, next_state, upload

    rec = tmp_path / "rec.csv"
    p = start_plant("--record", str(rec))
    g, c = p.gcs, p.comp
    assert upload(g, hover_items()) == M.MAV_MISSION_ACCEPTED
    arm_and_start(g)
    for _ in range(100):
        try:
            st = next_state(c, 2.0)
        except AssertionError:
            break  # no more states: the vehicle has crashed
        answer(c, st.hsq.time_usec, [0.0, 1.0, 0.0, 1.0])
    sev, _ = g.expect_text("crash: non-finite state", 5.0)
    assert sev == M.MAV_SEVERITY_EMERGENCY
    g.drain()
    for _ in range(2):  # the 1 Hz heartbeat goes on, saying emergency
        hb = g.expect("HEARTBEAT", 3.0, cond=lambda m: m.get_srcComponent() == 1)
        assert hb.system_status == M.MAV_STATE_EMERGENCY
    for msgid in (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
                  M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4):
        assert g.command(M.MAV_CMD_REQUEST_MESSAGE, float(msgid)).result == M.MAV_RESULT_ACCEPTED
        g.expect(M.mavlink_map[msgid].msgname, 3.0)
    g.send(M.MAVLink_param_request_read_message(1, 1, b"SIM_FAULT_GAMMA", -1))
    assert g.expect("PARAM_VALUE").param_id == "SIM_FAULT_GAMMA"
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_DENIED  # crashed: restart the plant
    assert p.stop() == 0, p.log()
    assert "Traceback" not in p.log()
    last = rec.read_text().splitlines()[-1].split(",")
    assert last[1:13] == ["nan"] * 12  # the closing row: the state it crashed to


def test_a_refused_command_is_told_to_its_sender_only_and_an_event_to_every_link(start_plant):
    """Finding 7, the amplifier: a refused COMMAND_LONG (mission start, mode change) is answered on the link that
    sent it, ACK and STATUSTEXT, and nothing of it reaches the other link; what the vehicle does (home moved) is
    told on every link."""
    p = start_plant()
    g, c = p.gcs, p.comp
    custom = float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    assert g.command(M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_DENIED  # disarmed
    assert g.command(M.MAV_CMD_DO_SET_MODE, custom, 4, 5).result == M.MAV_RESULT_DENIED  # RTL, disarmed
    assert c.command(M.MAV_CMD_DO_SET_MODE, 0.0, 4, 3).result == M.MAV_RESULT_DENIED  # not a custom mode
    g.expect_text("mission start: refused, arm first")
    g.expect_text("mode RTL: refused, arm first")
    c.expect_text("mode: refused, set a PX4 custom mode")
    assert g.command(M.MAV_CMD_DO_SET_HOME, 1.0).result == M.MAV_RESULT_ACCEPTED
    for peer in (g, c):
        peer.expect_text("home: set to")
    # a round trip on each link after the commands: whatever they caused has arrived
    for peer in (g, c):
        assert peer.command(M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_HEARTBEAT)).result \
            == M.MAV_RESULT_ACCEPTED
    assert not [t for _, t in c.texts() if t.startswith(("mission start", "mode RTL"))], c.texts()
    assert not [t for _, t in g.texts() if t.startswith("mode: refused")], g.texts()
    assert not c.find("COMMAND_ACK", lambda m: m.command in (M.MAV_CMD_MISSION_START, M.MAV_CMD_DO_SET_HOME))
    assert len(g.find("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_DO_SET_MODE)) == 1
    assert p.stop() == 0


def test_a_flood_of_refused_commands_is_told_at_the_refusal_rate(start_plant):
    """Each refused command gets its COMMAND_ACK (the protocol's answer), but the STATUSTEXTs saying why are
    bounded by the link's token bucket: burst + rate x elapsed, not one per command."""
    from sitl_plant.rate_limit import TokenBucket

    bucket = TokenBucket()
    p = start_plant()
    g, c = p.gcs, p.comp
    n = 40
    t0 = time.monotonic()
    for _ in range(n):
        g.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0))
    for _ in range(n):
        ack = g.expect("COMMAND_ACK", cond=lambda m: m.command == M.MAV_CMD_MISSION_START)
        assert ack.result == M.MAV_RESULT_DENIED
    for peer in (g, c):
        assert peer.command(M.MAV_CMD_REQUEST_MESSAGE, float(M.MAVLINK_MSG_ID_HEARTBEAT)).result \
            == M.MAV_RESULT_ACCEPTED
    elapsed = time.monotonic() - t0
    told = [t for _, t in g.texts() if t.startswith("mission start")]
    assert 1 <= len(told) <= bucket.burst + bucket.rate_hz * elapsed, (len(told), elapsed)
    assert not [t for _, t in c.texts() if t.startswith("mission start")]
    assert not c.find("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_MISSION_START)
    assert p.stop() == 0
