"""MAVLink 2 frames packed by hand for the per-period hot path (state out, actuator commands in).

pymavlink builds a message object, a header object and several byte strings per message; at 250 Hz and many
times real time that is most of the plant's budget. These packers write the same bytes (the tests compare them
with pymavlink's own ``pack``) from precomputed structs. Unsigned frames only: with signing the plant uses
pymavlink's packer, which signs.
"""

from __future__ import annotations

import struct
from typing import Any

from sitl_plant.mav import mavlink

try:
    from fastcrc import crc16 as _fastcrc16

    def _crc(data: bytes) -> int:
        return _fastcrc16.mcrf4xx(data, 0xFFFF)  # type: ignore[no-any-return]
except ImportError:  # pragma: no cover - fastcrc comes with pymavlink's dependencies
    from pymavlink.generator.mavcrc import x25crc

    def _crc(data: bytes) -> int:
        return x25crc(data).crc  # type: ignore[no-any-return]

MAGIC_V2 = 0xFD
HEADER_LEN = 10
_CRC = struct.Struct("<H")


def crc(data: bytes) -> int:
    """CRC-16/MCRF4XX (X.25) as MAVLink uses it."""
    return _crc(data)


class FramePacker:
    """Packs one message type into MAVLink 2 frames; values in wire order (``msgcls.unpacker.format``)."""

    __slots__ = ("_compid", "_crc_extra", "_msgid", "_struct", "_sysid")

    def __init__(self, msgcls: Any, sysid: int, compid: int) -> None:
        self._struct = struct.Struct(msgcls.unpacker.format)
        self._msgid = struct.pack("<I", msgcls.id)[:3]
        self._crc_extra = bytes((msgcls.crc_extra,))
        self._sysid = sysid
        self._compid = compid

    def frame(self, seq: int, *values: Any) -> bytes:
        payload = self._struct.pack(*values)
        n = len(payload)
        while n > 1 and payload[n - 1] == 0:  # MAVLink 2 payload truncation, as pymavlink does it
            n -= 1
        body = bytes((n, 0, 0, seq, self._sysid, self._compid)) + self._msgid + payload[:n]
        return b"\xfd" + body + _CRC.pack(_crc(body + self._crc_extra))


_HIL_ACT = mavlink.MAVLink_hil_actuator_controls_message
_HIL_ACT_ID = struct.pack("<I", _HIL_ACT.id)[:3]
_HIL_ACT_STRUCT = struct.Struct(_HIL_ACT.unpacker.format)  # time_usec, flags, controls[16], mode
_HIL_ACT_SIZE = _HIL_ACT_STRUCT.size
_HIL_ACT_CRC_EXTRA = bytes((_HIL_ACT.crc_extra,))


def parse_hil_actuator_controls(d: bytes) -> tuple[int, int, int, tuple[float, ...], int] | None:
    """A datagram that is exactly one unsigned MAVLink 2 ``HIL_ACTUATOR_CONTROLS`` frame with a good CRC ->
    (sysid, compid, time_usec, controls[16], mode); anything else -> None (the caller falls back to pymavlink)."""
    n = len(d)
    if n < 12 or d[0] != MAGIC_V2 or d[2] != 0 or d[7:10] != _HIL_ACT_ID:
        return None
    plen = d[1]
    if n != plen + 12 or plen > _HIL_ACT_SIZE:
        return None
    if _CRC.unpack_from(d, n - 2)[0] != _crc(d[1:n - 2] + _HIL_ACT_CRC_EXTRA):
        return None
    payload = d[10:n - 2]
    if plen < _HIL_ACT_SIZE:
        payload = payload + bytes(_HIL_ACT_SIZE - plen)
    v = _HIL_ACT_STRUCT.unpack(payload)
    return d[5], d[6], v[0], v[2:18], v[18]


def split_frames(buf: bytes) -> list[bytes]:
    """Split a datagram of well-formed MAVLink 2/1 frames into frames (for the tlog); stops at the first junk."""
    out = []
    i, n = 0, len(buf)
    while i < n:
        magic = buf[i]
        if magic == MAGIC_V2 and i + 3 <= n:
            size = buf[i + 1] + 12 + (13 if buf[i + 2] & 1 else 0)
        elif magic == 0xFE and i + 2 <= n:
            size = buf[i + 1] + 8
        else:
            break
        if i + size > n:
            break
        out.append(buf[i:i + size])
        i += size
    return out
