"""The companion's hand-written hot path (mavframe's decoder for the state triple, the HIL_ACTUATOR_CONTROLS
packer) against pymavlink's parser and packer: the same values and the same bytes, so a flight through either
path is the same flight."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.state_input import STATE_MESSAGES, StateAssembler
from mavframe import FrameDecoder, FramePacker
from mavframe.dialect import COMPANION_COMPONENT_ID, LOCKSTEP_FLAG, mavlink
from quadrotor.geodetic import Home
from sitl_plant.links import Link
from sitl_plant.lockstep import StatePacker

HOME = Home()
DECODER = FrameDecoder(STATE_MESSAGES)
angles = st.floats(-3.0, 3.0, allow_nan=False)
rates = st.floats(-20.0, 20.0, allow_nan=False)
positions = st.floats(-500.0, 500.0, allow_nan=False)


def _triple(t_us: int, x: np.ndarray) -> bytes:
    link = Link("t", "udpout:127.0.0.1:9", 1, 1, 1)
    try:
        return StatePacker(link, 1, 1, HOME).datagram(t_us, x)
    finally:
        link.close()


def _pymavlink(dgram: bytes) -> list:
    mav = mavlink.MAVLink(None)
    return mav.parse_buffer(dgram)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.one_of(angles, rates, positions), min_size=12, max_size=12), st.integers(0, 10**9))
def test_the_state_triple_decodes_as_pymavlink_decodes_it(x, k):
    x = np.array(x)
    t_us = 4000 * k
    dgram = _triple(t_us, x)
    frames = DECODER.decode(dgram)
    msgs = _pymavlink(dgram)
    assert frames is not None and [f.msgid for f in frames] == [m.get_msgId() for m in msgs]
    for f, m in zip(frames, msgs, strict=True):
        assert (f.sysid, f.compid) == (m.get_srcSystem(), m.get_srcComponent())
        flat = []
        for name in m.ordered_fieldnames:
            v = getattr(m, name)
            flat.extend(v if isinstance(v, list) else [v])
        assert list(f.values) == flat  # the same numbers, bit for bit
    # and both paths give the controller the same measured state, for either state source
    for source in ("standard", "hil"):
        via_msgs, via_frames = StateAssembler(source, HOME), StateAssembler(source, HOME)
        a = [s for m in msgs if (s := via_msgs.feed(m)) is not None]
        b = [s for f in frames if (s := via_frames.feed_wire(f.msgid, f.values)) is not None]
        assert len(a) == len(b) == 1
        assert a[0].t_us == b[0].t_us == t_us and a[0].t == b[0].t
        np.testing.assert_array_equal(a[0].xm, b[0].xm)


def test_anything_but_a_clean_datagram_of_state_messages_goes_to_pymavlink():
    good = _triple(8000, np.zeros(12))
    assert DECODER.decode(good) is not None
    corrupt = bytearray(good)
    corrupt[20] ^= 0x01
    assert DECODER.decode(bytes(corrupt)) is None  # a CRC error
    assert DECODER.decode(good[:-1]) is None  # cut short
    assert DECODER.decode(good + b"\x00") is None  # trailing junk
    signed = bytearray(good)
    signed[2] = 0x01  # the incompat flag of a signed frame
    assert DECODER.decode(bytes(signed)) is None
    hb = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mavlink.MAVLink(None, 1, 1))
    assert DECODER.decode(bytes(hb)) is None  # another message
    assert DECODER.decode(good + bytes(hb)) is None  # mixed with one
    assert DECODER.decode(b"") is None


@pytest.mark.parametrize("seq", [0, 1, 255])
@pytest.mark.parametrize("controls", [(0.5, 0.25, 1.0, 0.0), (0.0, 0.0, 0.0, 0.0), (1e-7, math.pi / 4, 0.999, 0.5)])
def test_the_answer_is_packed_to_pymavlink_bytes(seq, controls):
    full = (*controls, *(0.0,) * 12)
    mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    fast = FramePacker(mavlink.MAVLink_hil_actuator_controls_message, 1, COMPANION_COMPONENT_ID)
    mav = mavlink.MAVLink(None, 1, COMPANION_COMPONENT_ID)
    mav.seq = seq
    ref = mavlink.MAVLink_hil_actuator_controls_message(123_456_000, full, mode, LOCKSTEP_FLAG).pack(mav)
    assert fast.frame(seq, 123_456_000, LOCKSTEP_FLAG, *full, mode) == bytes(ref)


# ---------------------------------------------------------------------------------------------- MAVLink 2 signing
KEY = bytes(range(32))


def _signing(mav, key: bytes = KEY, stamp: int = 10**11, link_id: int = 1):
    sg = mav.signing
    sg.secret_key, sg.link_id, sg.timestamp, sg.sign_outgoing = key, link_id, stamp, True
    sg.allow_unsigned_callback = lambda _m, _i: False
    return sg


def _signed_triple(t_us: int, x: np.ndarray, key: bytes = KEY) -> tuple[bytes, bytes]:
    """(the plant's hand-packed signed triple, pymavlink's signing packer's bytes for the same three messages)."""
    from quadrotor.wire import encode_hil, encode_standard_into

    link = Link("t", "udpout:127.0.0.1:9", 1, 1, 1, key=key)
    try:
        link.mav.signing.timestamp = 10**11
        fast = StatePacker(link, 1, 1, HOME).datagram(t_us, x)
    finally:
        link.close()
    mav = mavlink.MAVLink(None, 1, 1)
    _signing(mav, key)
    std = np.empty(12)
    encode_standard_into(x, std)
    s, h = std.tolist(), encode_hil(x, HOME)
    ms = t_us // 1000
    ref = b""
    for m in (
        mavlink.MAVLink_hil_state_quaternion_message(t_us, list(h.attitude_quaternion), h.rollspeed, h.pitchspeed,
                                                     h.yawspeed, h.lat, h.lon, h.alt, h.vx, h.vy, h.vz, 0, 0, 0, 0, 0),
        mavlink.MAVLink_attitude_message(ms, *s[0:6]), mavlink.MAVLink_local_position_ned_message(ms, *s[6:12])):
        ref += bytes(m.pack(mav))
        mav.seq += 1  # pack alone does not advance it
    return fast, ref


def test_signed_frames_are_pymavlinks_bytes_and_verify_both_ways():
    x = np.linspace(-1.0, 1.0, 12)
    fast, ref = _signed_triple(12_000, x)
    assert fast == ref  # the plant's hand-signed triple: pymavlink's bytes, signature and timestamps included
    # pymavlink with the key accepts all three; the hand decoder with the key gives the unsigned decoder's values
    rx = mavlink.MAVLink(None, 2, 2)
    _signing(rx, stamp=0)
    msgs = rx.parse_buffer(fast)
    assert [m.get_type() for m in msgs] == ["HIL_STATE_QUATERNION", "ATTITUDE", "LOCAL_POSITION_NED"]
    assert all(m.get_signed() for m in msgs) and rx.signing.goodsig_count == 3
    plain = DECODER.decode(_triple(12_000, x))
    mine = mavlink.MAVLink(None, 2, 2)
    sg = _signing(mine, stamp=0)
    got = DECODER.decode(fast, sg)
    assert got is not None and [f.values for f in got] == [f.values for f in plain]
    assert sg.stream_timestamps == {(1, 1, 1): 10**11 + 2} and sg.timestamp == 10**11 + 2
    # the same datagram again is a replay; the unsigned triple and another key are refused; nothing moved
    assert DECODER.decode(fast, sg) is None
    assert DECODER.decode(_triple(16_000, x), sg) is None
    other, _ = _signed_triple(16_000, x, key=b"\x01" * 32)
    assert DECODER.decode(other, sg) is None
    assert sg.stream_timestamps == {(1, 1, 1): 10**11 + 2}
    # the answer, hand-signed, is pymavlink's bytes
    full = (0.5, 0.25, 1.0, 0.0, *(0.0,) * 12)
    mav = mavlink.MAVLink(None, 1, COMPANION_COMPONENT_ID)
    sref = _signing(mav)
    ref_ans = bytes(mavlink.MAVLink_hil_actuator_controls_message(4000, full, 129, LOCKSTEP_FLAG).pack(mav))
    sfast = _signing(mavlink.MAVLink(None, 1, COMPANION_COMPONENT_ID))
    packer = FramePacker(mavlink.MAVLink_hil_actuator_controls_message, 1, COMPANION_COMPONENT_ID)
    assert packer.signed_frame(sfast, 0, 4000, LOCKSTEP_FLAG, *full, 129) == ref_ans
    assert sfast.timestamp == sref.timestamp == 10**11 + 1


def test_a_forged_frame_with_a_future_timestamp_does_not_lock_out_the_genuine_stream():
    """pymavlink's own check stores a stream's timestamp before comparing the signature, so one forged frame from
    anyone who can reach the port makes every genuine frame after it a "replay"; mavframe's check does not."""
    from mavframe import install_signature_check

    x = np.zeros(12)
    genuine, _ = _signed_triple(4000, x)
    forged = bytearray(genuine[: genuine[1] + 25])  # the first frame alone, its timestamp moved far ahead
    cut = len(forged) - 12
    forged[cut:cut + 6] = (2**47).to_bytes(6, "little")
    for fixed in (False, True):
        rx = mavlink.MAVLink(None, 2, 2)
        rx.robust_parsing = True
        _signing(rx, stamp=0)
        if fixed:
            install_signature_check(rx)
        assert all(m.get_type() == "BAD_DATA" for m in rx.parse_buffer(bytes(forged)) or [])
        good = [m for m in rx.parse_buffer(genuine) or [] if m.get_type() != "BAD_DATA"]
        assert len(good) == (3 if fixed else 0)
