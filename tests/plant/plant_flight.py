"""Test-side helpers: upload a mission as a ground station would, and an in-test "companion" that flies the
plant in lockstep on an altitude-only controller (equal motors, so the attitude stays level)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from plant_harness import Peer, mavlink

from quadrotor.airframe import load_airframe
from quadrotor.geodetic import Home
from quadrotor.mission import MissionItem, items_from_points

ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
HOVER_FRACTION = load_airframe("paper").hover_w2 / load_airframe("paper").w2_max


def hover_items(z: float = 2.0, hold_s: float = 5.0, home: Home | None = None) -> list[MissionItem]:
    return items_from_points([(0.0, 0.0, 0.0, z), (hold_s, 0.0, 0.0, z), (2 * hold_s, 0.0, 0.0, z)], home or Home())


def item_int(it: MissionItem, mission_type: int = 0) -> Any:
    return mavlink.MAVLink_mission_item_int_message(1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue,
                                                    it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                                                    mission_type)


def upload(gcs: Peer, items: list[MissionItem], timeout: float = 10.0) -> int:
    """The ground's side of a clean upload; returns the MISSION_ACK type."""
    gcs.send(mavlink.MAVLink_mission_count_message(1, 1, len(items), 0))
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = gcs.expect(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), end - time.monotonic())
        if m.get_type() == "MISSION_ACK":
            return int(m.type)
        gcs.send(item_int(items[m.seq]))
    raise AssertionError("upload did not finish")


def arm_and_start(gcs: Peer) -> None:
    assert gcs.command(400, 1).result == mavlink.MAV_RESULT_ACCEPTED
    assert gcs.command(300, 0, 0).result == mavlink.MAV_RESULT_ACCEPTED


def altitude_control(z: float, vz_up: float, z_ref: float) -> float:
    u = HOVER_FRACTION * (1.0 + 0.6 * (z_ref - z) - 0.8 * vz_up)
    return min(1.0, max(0.0, u))


class StateTriple:
    def __init__(self) -> None:
        self.hsq: Any = None
        self.att: Any = None
        self.lpn: Any = None


def next_state(comp: Peer, timeout: float = 5.0) -> StateTriple:
    """The next full triple (HIL_STATE_QUATERNION, ATTITUDE, LOCAL_POSITION_NED) of one period."""
    st = StateTriple()
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = comp.expect(("HIL_STATE_QUATERNION", "ATTITUDE", "LOCAL_POSITION_NED"), end - time.monotonic())
        t = m.get_type()
        if t == "HIL_STATE_QUATERNION":
            st = StateTriple()
            st.hsq = m
        elif st.hsq is not None and t == "ATTITUDE" and m.time_boot_ms * 1000 == st.hsq.time_usec:
            st.att = m
        elif st.att is not None and t == "LOCAL_POSITION_NED" and m.time_boot_ms * 1000 == st.hsq.time_usec:
            st.lpn = m
            return st
    raise AssertionError("no full state triple")


def answer(comp: Peer, time_usec: int, u: float | list[float], mode: int = ARMED) -> None:
    controls = (([u] * 4 if isinstance(u, float) else list(u)) + [0.0] * 16)[:16]
    comp.send(mavlink.MAVLink_hil_actuator_controls_message(time_usec, controls, mode, 0))


def fly(comp: Peer, periods: int, z_ref: float = 2.0, period_us: int = 4000) -> list[StateTriple]:
    """Answer ``periods`` consecutive states, from the plant's next one; returns the states seen."""
    seen: list[StateTriple] = []
    expected = None
    last: tuple[int, float] | None = None
    end = time.monotonic() + 10.0 + 0.1 * periods
    while len(seen) < periods:
        assert time.monotonic() < end, f"{len(seen)} of {periods} periods flown before the deadline"
        st = next_state(comp)
        if expected is not None and st.hsq.time_usec != expected:
            if last is not None and st.hsq.time_usec == last[0]:
                answer(comp, *last)  # the plant resends a state whose answer it did not take: answer it again
            continue  # a stale triple
        seen.append(st)
        last = (st.hsq.time_usec, altitude_control(-st.lpn.z, -st.lpn.vz, z_ref))
        answer(comp, *last)
        expected = st.hsq.time_usec + period_us
    return seen


def fly_targets(comp: Peer, periods: int, period_us: int = 4000,
                stop: Callable[[StateTriple], bool] | None = None) -> list[tuple[StateTriple, Any]]:
    """Like :func:`fly`, tracking the altitude of the vehicle's set-point (the POSITION_TARGET_LOCAL_NED sent just
    before each state in a flight mode other than the timed mission) instead of a fixed one; returns (state,
    set-point or None) pairs. Stops early when ``stop(state)`` says so."""
    out: list[tuple[StateTriple, Any]] = []
    expected = None
    z_ref = None
    last: tuple[int, float] | None = None
    deadline = time.monotonic() + 60.0
    while len(out) < periods:
        assert time.monotonic() < deadline, f"{len(out)} of {periods} periods flown in 60 s"
        st = next_state(comp)
        if expected is not None and st.hsq.time_usec != expected:
            if last is not None and st.hsq.time_usec == last[0]:
                answer(comp, *last)  # as fly(): a resent state's answer did not arrive in time; without this the
                # plant resends the state and the peer waits for the next one until the deadline (seen under load)
            if stop is not None and stop(st):
                break
            continue
        ms = st.hsq.time_usec // 1000
        tgt = next((m for m in reversed(comp.received[-12:])
                    if m.get_type() == "POSITION_TARGET_LOCAL_NED" and m.time_boot_ms == ms), None)
        if tgt is not None:
            z_ref = -tgt.z
        out.append((st, tgt))
        last = (st.hsq.time_usec, altitude_control(-st.lpn.z, -st.lpn.vz, 2.0 if z_ref is None else z_ref))
        answer(comp, *last)
        expected = st.hsq.time_usec + period_us
        if stop is not None and stop(st):
            break
    return out
