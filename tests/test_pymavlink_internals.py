"""The pymavlink internals the daemons rely on, checked against the installed pymavlink.

`sitl_plant/links.py`, `sitl_plant/lockstep.py`, `companion/link.py` and `mavframe` go beneath pymavlink's API for
speed and control: they reset the parser between datagrams (``buf``, ``buf_index``, ``expected_length``), number
frames themselves (``seq``), keep pymavlink's send counters (``total_packets_sent``, ``total_bytes_sent``), set up
signing by its attributes and read ``signing.reject_count``, and pack frames from each message class's
``unpacker``, ``crc_extra`` and ``id``. pyproject.toml pins pymavlink to the releases where these are what the code
assumes (read in pymavlink's generator from 2.4.30 to 2.4.50); if a release changes one, these tests say which.
"""

from __future__ import annotations

import importlib.metadata
import re
import struct
import tomllib
from pathlib import Path

from mavframe import FrameDecoder, FramePacker
from mavframe.dialect import mavlink

ROOT = Path(__file__).resolve().parents[1]
# The parser's whole state between frames, as MAVLink.__init__ sets it and Link.parse resets it.
PARSE_STATE = {"buf": bytearray(), "buf_index": 0, "expected_length": mavlink.HEADER_LEN_V1 + 2,
               "have_prefix_error": False}
COUNTERS = {"total_packets_received", "total_bytes_received", "total_receive_errors", "total_packets_sent",
            "total_bytes_sent", "seq"}


def _version(text: str) -> tuple[int, ...]:
    return tuple(int(p) for p in re.findall(r"\d+", text)[:3])


def _pinned_range() -> tuple[tuple[int, ...], tuple[int, ...]]:
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    (spec,) = [d for d in deps if d.startswith("pymavlink")]
    low, high = re.fullmatch(r"pymavlink>=([\d.]+),<([\d.]+)", spec.replace(" ", "")).groups()  # type: ignore[union-attr]
    return _version(low), _version(high)


def _comparable(v: object) -> object:
    return v.format if isinstance(v, struct.Struct) else v


def _heartbeat() -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 0, 3)


def test_installed_pymavlink_is_in_the_pinned_range() -> None:
    low, high = _pinned_range()
    installed = _version(importlib.metadata.version("pymavlink"))
    assert low <= installed < high, f"pymavlink {installed} is outside the range pyproject.toml pins ({low}, {high})"


def test_a_fresh_parser_state_is_what_link_parse_resets_to() -> None:
    mav = mavlink.MAVLink(None, 1, 1)
    for name, value in PARSE_STATE.items():
        assert getattr(mav, name) == value, f"pymavlink's MAVLink.{name} starts as {getattr(mav, name)!r}"


def test_resetting_the_parse_state_forgets_a_truncated_frame_and_nothing_else_remains() -> None:
    sender = mavlink.MAVLink(None, 1, 1)
    frame = bytes(_heartbeat().pack(sender))
    mav = mavlink.MAVLink(None, 2, 1)
    mav.robust_parsing = True
    fresh = {k: v for k, v in vars(mavlink.MAVLink(None, 2, 1)).items() if k not in COUNTERS}
    assert not mav.parse_buffer(frame[:7])  # half a frame: the parser keeps it, waiting for the rest
    assert len(mav.buf) - mav.buf_index == 7
    for name, value in PARSE_STATE.items():
        setattr(mav, name, type(value)(value) if isinstance(value, bytearray) else value)
    left = {k: v for k, v in vars(mav).items() if k not in COUNTERS}
    differ = sorted(k for k in fresh if k not in ("startup_time", "signing", "robust_parsing")
                    and _comparable(fresh[k]) != _comparable(left.get(k)))
    assert not differ, f"parser state outside {sorted(PARSE_STATE)} survives a reset: {differ}"
    assert set(left) == set(fresh), f"pymavlink's MAVLink has new attributes: {sorted(set(left) ^ set(fresh))}"
    msgs = mav.parse_buffer(frame)  # the next datagram parses from its first byte
    assert [m.get_type() for m in msgs or []] == ["HEARTBEAT"]


def test_seq_is_the_next_frames_sequence_number_and_pack_does_not_advance_it() -> None:
    mav = mavlink.MAVLink(None, 1, 1)
    mav.seq = 200
    buf = bytes(_heartbeat().pack(mav))
    assert buf[0] == 0xFD and buf[4] == 200  # MAVLink 2: magic, len, incompat, compat, seq
    assert mav.seq == 200  # Link.pack and companion's _transmit advance it themselves


def test_send_counts_what_the_companion_counts_by_hand() -> None:
    class Sink:
        def __init__(self) -> None:
            self.data = b""

        def write(self, b: bytes) -> None:
            self.data += bytes(b)

    sink = Sink()
    mav = mavlink.MAVLink(sink, 1, 1)
    mav.send(_heartbeat())
    assert (mav.seq, mav.total_packets_sent, mav.total_bytes_sent) == (1, 1, len(sink.data))


def test_signing_attributes_and_the_unsigned_reject_count() -> None:
    key = bytes(range(32))
    signer = mavlink.MAVLink(None, 1, 1)
    for name, value in (("secret_key", key), ("link_id", 3), ("sign_outgoing", True), ("timestamp", 10**9)):
        assert hasattr(signer.signing, name), f"pymavlink's MAVLinkSigning has no {name}"
        setattr(signer.signing, name, value)
    signed = bytes(_heartbeat().pack(signer))
    assert signed[2] & 0x01 and len(signed) == 12 + 9 + 13  # header + heartbeat + signature

    receiver = mavlink.MAVLink(None, 2, 1)
    receiver.robust_parsing = True
    receiver.signing.secret_key = key
    receiver.signing.allow_unsigned_callback = lambda _mav, _msgid: False
    assert [m.get_type() for m in receiver.parse_buffer(signed) or []] == ["HEARTBEAT"]
    before = receiver.signing.reject_count
    unsigned = bytes(_heartbeat().pack(mavlink.MAVLink(None, 1, 1)))
    got = receiver.parse_buffer(unsigned) or []
    assert all(m.get_type() == "BAD_DATA" for m in got)
    assert receiver.signing.reject_count == before + 1


def test_message_classes_carry_what_mavframe_packs_from() -> None:
    cls = mavlink.MAVLink_hil_actuator_controls_message
    assert (cls.id, cls.crc_extra) == (mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS, 47)
    assert cls.unpacker.format.lstrip("<") == "QQ16fB"  # time_usec, flags, controls[16], mode (wire order)
    controls = [0.25, 0.5, 0.75, 1.0] + [0.0] * 12
    mav = mavlink.MAVLink(None, 1, 191)
    mav.seq = 7
    ours = FramePacker(cls, 1, 191).frame(7, 4000, 1, *controls, 129)
    assert ours == bytes(cls(4000, controls, 129, 1).pack(mav))
    (frame,) = FrameDecoder([cls]).decode(ours) or []
    assert frame.values[:2] == (4000, 1) and list(frame.values[2:18]) == controls and frame.values[18] == 129
