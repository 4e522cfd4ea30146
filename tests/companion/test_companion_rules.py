"""The companion's per-state rules, the state decoding and the record, without sockets."""

from __future__ import annotations

import math

import numpy as np
import pytest
from companion_stack import square_items

from companion.lockstep import ZERO_CONTROLS, LockstepResponder
from companion.record import COLUMNS, OUT_INDEX, FlightRecord, read_record
from companion.state_input import MeasuredState, StateAssembler
from companion.stats import LoopStats
from mavframe.dialect import FLYING_MODE, PX4_AUTO_MISSION, mavlink, px4_mode_is_mission
from quadlaws.controller import O_W2, Controller, ControllerConfig
from quadrotor.airframe import load_airframe
from quadrotor.geodetic import Home
from quadrotor.mission import schedule_from_items
from quadrotor.wire import decode_hil, decode_standard, encode_hil, encode_standard

AF = load_airframe("paper")
HOME = Home()


def controller(law: str = "cismc") -> Controller:
    return Controller(AF, schedule_from_items(square_items(HOME), HOME), ControllerConfig(law=law), dt=0.004)


def hover_state(t_us: int, z: float = 1.0) -> MeasuredState:
    xm = np.zeros(12)
    xm[10] = z
    return MeasuredState(t_us, t_us / 1e6, xm)


def test_px4_auto_mission_mode_is_main_4_sub_4():
    assert PX4_AUTO_MISSION == (4 << 16) | (4 << 24) == 67371008
    assert px4_mode_is_mission(PX4_AUTO_MISSION)
    assert px4_mode_is_mission(PX4_AUTO_MISSION | 0x1234)  # low 16 bits reserved
    assert not px4_mode_is_mission((4 << 16) | (3 << 24))  # AUTO.LOITER
    assert not px4_mode_is_mission(6 << 16)  # OFFBOARD
    assert FLYING_MODE == mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED == 129


def test_not_flying_answers_zeros_with_armed_flag_clear_and_leaves_the_controller_alone():
    r = LockstepResponder(controller(), LoopStats(0.004))
    controls, mode = r.answer(hover_state(0), flying=False)
    assert controls == ZERO_CONTROLS and len(controls) == 16
    assert mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED == 0
    assert not r.controller.state.any() and r.stats.updates == 0


def test_a_resend_gets_the_cached_answer_and_no_second_update():
    ctl = controller()
    r = LockstepResponder(ctl, LoopStats(0.004))
    first = r.answer(hover_state(0), True)
    second_state = hover_state(4000)
    a = r.answer(second_state, True)
    state_after = ctl.state.copy()
    again = r.answer(second_state, True)
    assert again == a and again is not None and again[1] == FLYING_MODE
    np.testing.assert_array_equal(ctl.state, state_after)  # integrators did not advance twice
    assert r.stats.updates == 2 and r.stats.resends == 1
    # the answer is the controller's w^2 / w^2max, the same double the in-process loop computes
    ref = controller()
    ref.update(0.0, hover_state(0).xm)
    out = ref.update(0.004, second_state.xm)
    assert list(a[0][:4]) == (out[O_W2:O_W2 + 4] / AF.w2_max).tolist()
    assert first is not None and a[0][4:] == (0.0,) * 12


def test_late_datagrams_are_not_answered_and_time_zero_restarts_the_mission():
    ctl = controller()
    r = LockstepResponder(ctl, LoopStats(0.004))
    for k in range(5):
        r.answer(hover_state(k * 4000), True)
    assert r.answer(hover_state(8000), True) is None and r.stale == 1
    r.answer(hover_state(0), True)  # a new mission: the controller starts from zero state
    fresh = controller()
    fresh.update(0.0, hover_state(0).xm)
    np.testing.assert_array_equal(ctl.state, fresh.state)


def test_standard_pair_is_matched_by_time_boot_ms_in_either_order():
    x = np.array([0.05, 0.1, -0.03, 0.2, 0.3, -0.1, 1.0, 0.5, -2.0, 0.25, 1.5, -0.2])
    f = encode_standard(x)
    asm = StateAssembler("standard", HOME)

    class Msg:
        def __init__(self, kind: str, ms: int, **kw: float) -> None:
            self.kind, self.time_boot_ms = kind, ms
            self.__dict__.update(kw)

        def get_type(self) -> str:
            return self.kind

    att = {k: f[k] for k in ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed")}
    pos = {k: f[k] for k in ("x", "y", "z", "vx", "vy", "vz")}
    assert asm.feed(Msg("LOCAL_POSITION_NED", 12, **pos)) is None
    assert asm.feed(Msg("ATTITUDE", 8, **att)) is None  # another period's half: no pair
    st = asm.feed(Msg("ATTITUDE", 12, **att))
    assert st is not None and st.t_us == 12000 and st.t == 12 / 1000
    np.testing.assert_array_equal(st.xm, decode_standard(f))
    st2 = asm.feed(Msg("ATTITUDE", 16, **att))
    assert st2 is None
    assert asm.feed(Msg("LOCAL_POSITION_NED", 16, **pos)).t_us == 16000
    assert 8 not in asm._att  # the unpaired older half was dropped


def test_hil_state_decodes_like_the_wire_codec():
    x = np.array([0.05, 0.1, -0.03, 0.2, 0.3, -0.1, 1.0, 0.5, -2.0, 0.25, 1.5, -0.2])
    h = encode_hil(x, HOME)
    msg = mavlink.MAVLink_hil_state_quaternion_message(123456, list(h.attitude_quaternion), h.rollspeed,
                                                       h.pitchspeed, h.yawspeed, h.lat, h.lon, h.alt, h.vx, h.vy,
                                                       h.vz, 0, 0, 0, 0, 0)
    m = mavlink.MAVLink(None)
    decoded = m.parse_buffer(msg.pack(m))[0]
    st = StateAssembler("hil", HOME).feed(decoded)
    assert st.t_us == 123456 and st.t == 123456 / 1e6
    np.testing.assert_array_equal(st.xm, decode_hil(h, HOME))
    with pytest.raises(ValueError, match="allowed: standard, hil"):
        StateAssembler("gps", HOME)


def test_record_reads_back_bit_exactly(tmp_path):
    ctl = controller()
    rows = []
    with FlightRecord(tmp_path / "c.csv") as rec:
        for k in range(3):
            out = ctl.update(k * 0.004, hover_state(k * 4000, 0.3).xm)
            rec.add(k * 4000, out)
            rows.append(out[OUT_INDEX].copy())
    t, v = read_record(tmp_path / "c.csv")
    assert COLUMNS[0] == "t_us" and len(COLUMNS) == 25 and COLUMNS[-2:] == ("phi_d", "theta_d")
    assert t.tolist() == [0, 4000, 8000]
    np.testing.assert_array_equal(v, np.array(rows))
    assert math.isfinite(v.sum())


def test_each_mission_starts_the_record_anew(tmp_path):
    with FlightRecord(tmp_path / "c.csv") as rec:
        r = LockstepResponder(controller(), LoopStats(0.004), rec)
        for k in range(3):
            r.answer(hover_state(k * 4000), True)
        r.start_mission()
        for k in range(2):
            r.answer(hover_state(k * 4000), True)
            r.record_pending()  # as the daemon does once the answer is sent
    t, v = read_record(tmp_path / "c.csv")
    assert t.tolist() == [0, 4000] and v.shape == (2, 24)


def test_an_event_may_carry_a_field_called_name():
    from companion.daemon import Companion

    seen = []

    class Fake:
        last_state = None
        mqtt = None

    d = Fake()
    d.mqtt = type("M", (), {"publish_event": lambda self, p: seen.append(p)})()
    Companion.event(d, "param_value", name="SIM_FAULT_GAMMA", value=0.3)
    assert seen[0]["event"] == "param_value" and seen[0]["name"] == "SIM_FAULT_GAMMA" and seen[0]["value"] == 0.3
