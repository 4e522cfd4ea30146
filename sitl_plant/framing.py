"""The plant's hot-path frames: the state triple goes out through :class:`mavframe.FramePacker`, and the
companion's ``HIL_ACTUATOR_CONTROLS`` comes in through :func:`parse_hil_actuator_controls`."""

from __future__ import annotations

from typing import Any

from mavframe import MAGIC_V2, FrameDecoder, FramePacker, crc, split_frames
from mavframe.dialect import mavlink

__all__ = ["MAGIC_V2", "FramePacker", "crc", "parse_hil_actuator_controls", "split_frames"]

_HIL_ACT = FrameDecoder([mavlink.MAVLink_hil_actuator_controls_message])


def parse_hil_actuator_controls(d: bytes, signing: Any = None) -> tuple[int, int, int, tuple[float, ...], int] | None:
    """A datagram that is exactly one MAVLink 2 ``HIL_ACTUATOR_CONTROLS`` frame with a good CRC (unsigned; with
    ``signing``, the link's pymavlink signing state: signed with its key, not replayed) -> (sysid, compid,
    time_usec, controls[16], mode); anything else -> None (the caller falls back to pymavlink, which counts it)."""
    frames = _HIL_ACT.decode(d, signing)
    if frames is None or len(frames) != 1:
        return None
    _, sysid, compid, v = frames[0]
    return sysid, compid, v[0], v[2:18], v[18]
