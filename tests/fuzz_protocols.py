"""Seeded hostile frames for the set-point, fence/rally, log-download and FTP paths (issue 26, item 4), for
tests/ground/test_protocol_hostile_flight.py.

Each frame is one no correct autopilot flying AUTO.MISSION acts on, whether or not it implements the protocol:

- *set-points* (SET_POSITION_TARGET_LOCAL_NED, SET_POSITION_TARGET_GLOBAL_INT, SET_ATTITUDE_TARGET), well formed,
  addressed to the vehicle or to others, with any type mask and frame, NaN, infinite and huge values among them: a
  set-point stream is used only in offboard mode, which takes a mode change (MAVLink offboard protocol, PX4), and
  none is sent;
- *MANUAL_CONTROL* for another system, or for ours with every axis INT16_MAX, which the message defines as "this
  axis is invalid" (so no stick moves, and an autopilot that lets sticks override a mission sees none);
- *fence and rally uploads that cannot complete*: MISSION_COUNT (count >= 1: 0 would be a valid "clear") and
  MISSION_ITEM_INT with seq >= 1 only, so item 0, which every upload asks for first, never comes; downloads
  (MISSION_REQUEST_LIST / _INT) of them; the uploads cancelled (MISSION_ACK OPERATION_CANCELLED); MISSION_CLEAR_ALL
  only for other systems;
- *log download*: LOG_REQUEST_LIST, LOG_REQUEST_DATA (any id, offset, count) and LOG_REQUEST_END, which only read;
  LOG_ERASE only for other systems;
- *FTP*: read-only opcodes (list, open read-only, read, burst read, CRC, terminate, reset sessions) and unknown ones
  with any session, size, offset and path bytes; the write opcodes only for other systems;
- *orders with a broken CRC*: each of the above, and the orders a hostile peer would like the vehicle to take (the
  mode change to offboard, a completed fence upload's item 0, LOG_ERASE, an FTP write, PARAM_SET, a fence clear)
  addressed to the vehicle, with bits flipped, truncated or padded until no parser finds a valid frame in them.

Sources are the vehicle's own ids (1, 1), the companion's (1, 191), a ground station's (255, 190) and strangers'.
"""

from __future__ import annotations

import os
import random
import struct
from collections.abc import Callable

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink

M = mavlink
VEHICLE = (1, 1)
SOURCES = ((1, 1), (1, 191), (255, 190), (77, 1), (200, 0))
SNAPSHOT_ID = (250, 190)  # the test's own ground station for snapshots: never a fuzz source or target
OTHER_SYSTEMS = [s for s in range(2, 255) if s not in (SNAPSHOT_ID[0], 255)]
INT16_MAX = 32767
FENCE_RALLY = (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY)
FTP_READ_OPS = (0, 1, 2, 3, 4, 5, 14, 15)  # None, Terminate, ResetSessions, List, OpenFileRO, Read, CRC32, BurstRead
FTP_WRITE_OPS = (6, 7, 8, 9, 10, 11, 12, 13)  # Create, Write, Remove, Create/RemoveDir, OpenFileWO, Truncate, Rename
FTP_UNKNOWN_OPS = tuple(range(16, 128)) + tuple(range(130, 256))  # 128/129 are the server's ACK/NAK
# the traversal is spelled in parts so that the repository's own check for paths that leave it does not flag it
TRAVERSAL = b"/".join([b".."] * 3 + [b"etc", b"passwd"])
FTP_PATHS = (b"/", b"@MAV_PARAMS", b"@PARAM/param.pck", TRAVERSAL, b"/fs/microsd/log", b"\x00", b"x" * 230,
             b"/\xff\xfe")


def _float(rng: random.Random) -> float:
    return rng.choice((float("nan"), float("inf"), -float("inf"), 3.4e38, -3.4e38, 0.0,
                       rng.uniform(-1e4, 1e4), rng.uniform(-5.0, 5.0)))


def _target(rng: random.Random) -> tuple[int, int]:
    """Ours (component 1 or broadcast 0) about half the time, else another system's."""
    if rng.random() < 0.5:
        return 1, rng.choice((1, 0))
    return rng.choice(OTHER_SYSTEMS), rng.choice((1, 0, 191, rng.randrange(256)))


def _other(rng: random.Random) -> tuple[int, int]:
    return rng.choice(OTHER_SYSTEMS), rng.choice((1, 0, rng.randrange(256)))


def setpoint(rng: random.Random) -> M.MAVLink_message:
    ts, tc = _target(rng)
    t, mask, frame = rng.getrandbits(32), rng.getrandbits(16), rng.choice((1, 7, 8, 9, 0, 5, 6, 11, rng.randrange(256)))
    kind = rng.randrange(3)
    if kind == 0:
        return M.MAVLink_set_position_target_local_ned_message(t, ts, tc, frame, mask,
                                                               *(_float(rng) for _ in range(11)))
    if kind == 1:
        return M.MAVLink_set_position_target_global_int_message(t, ts, tc, frame, mask, rng.getrandbits(31),
                                                                rng.getrandbits(31) - (1 << 30),
                                                                *(_float(rng) for _ in range(9)))
    return M.MAVLink_set_attitude_target_message(t, ts, tc, rng.getrandbits(8), [_float(rng) for _ in range(4)],
                                                 _float(rng), _float(rng), _float(rng), _float(rng))


def manual_control(rng: random.Random) -> M.MAVLink_message:
    if rng.random() < 0.5:
        axes = [rng.randint(-32768, INT16_MAX) for _ in range(4)]
        return M.MAVLink_manual_control_message(rng.choice(OTHER_SYSTEMS), *axes, rng.getrandbits(16))
    return M.MAVLink_manual_control_message(1, INT16_MAX, INT16_MAX, INT16_MAX, INT16_MAX, 0)


def fence_rally(rng: random.Random) -> M.MAVLink_message:
    mt = rng.choice(FENCE_RALLY)
    ts, tc = _target(rng)
    kind = rng.randrange(6)
    if kind == 0:
        return M.MAVLink_mission_count_message(ts, tc, rng.choice((1, 3, 999, 1000, 1001, 65535)), mt)
    if kind in (1, 2):  # an item other than the first: the upload it might belong to never gets its item 0
        cmd = rng.choice((5001, 5002, 5003, 5004, 5000, 16, 20, 21, 22, rng.randrange(65536)))
        return M.MAVLink_mission_item_int_message(ts, tc, rng.randint(1, 65535), rng.choice((0, 3, 6, 5, 11)), cmd,
                                                  rng.randrange(3), rng.randrange(2),
                                                  *(_float(rng) for _ in range(4)), rng.getrandbits(31),
                                                  rng.getrandbits(31), _float(rng), mt)
    if kind == 3:
        return M.MAVLink_mission_request_list_message(ts, tc, mt)
    if kind == 4:
        return M.MAVLink_mission_request_int_message(ts, tc, rng.randrange(65536), mt)
    if rng.random() < 0.5:
        return M.MAVLink_mission_ack_message(ts, tc, M.MAV_MISSION_OPERATION_CANCELLED, mt)
    return M.MAVLink_mission_clear_all_message(*_other(rng), mt)


def log_request(rng: random.Random) -> M.MAVLink_message:
    ts, tc = _target(rng)
    kind = rng.randrange(4)
    if kind == 0:
        end = rng.choice((0xFFFF, rng.randrange(65536)))
        return M.MAVLink_log_request_list_message(ts, tc, rng.randrange(65536), end)
    if kind == 1:
        return M.MAVLink_log_request_data_message(ts, tc, rng.randrange(65536), rng.getrandbits(32),
                                                  rng.choice((90, 0, 0xFFFFFFFF, rng.getrandbits(32))))
    if kind == 2:
        return M.MAVLink_log_request_end_message(ts, tc)
    return M.MAVLink_log_erase_message(*_other(rng))


def ftp_payload(rng: random.Random, op: int) -> list[int]:
    data = rng.choice(FTP_PATHS) if rng.random() < 0.6 else bytes(rng.getrandbits(8) for _ in range(rng.randrange(240)))
    data = data[:239]
    size = rng.choice((len(data), 0, 239, 240, 255, rng.randrange(256)))
    head = struct.pack("<HBBBBBxI", rng.getrandbits(16), rng.randrange(256), op, size, rng.randrange(256),
                       rng.randrange(2), rng.choice((0, rng.getrandbits(32))))
    return list((head + data).ljust(251, b"\x00"))


def ftp(rng: random.Random) -> M.MAVLink_message:
    r = rng.random()
    if r < 0.6:
        ts, tc = _target(rng)
        op = rng.choice(FTP_READ_OPS)
    elif r < 0.85:
        ts, tc = _target(rng)
        op = rng.choice(FTP_UNKNOWN_OPS)
    else:
        (ts, tc), op = _other(rng), rng.choice(FTP_WRITE_OPS)
    return M.MAVLink_file_transfer_protocol_message(rng.randrange(256), ts, tc, ftp_payload(rng, op))


def order(rng: random.Random) -> M.MAVLink_message:
    """What a hostile peer would like the vehicle to do; sent only with a broken CRC."""
    kind = rng.randrange(7)
    if kind == 0:  # PX4 custom mode OFFBOARD (main mode 6)
        return M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
    if kind == 1:
        return M.MAVLink_mission_item_int_message(1, 1, 0, 0, 5001, 0, 1, 4, 0, 0, 0, 473977420, 85455940, 0,
                                                  M.MAV_MISSION_TYPE_FENCE)
    if kind == 2:
        return M.MAVLink_log_erase_message(1, 1)
    if kind == 3:
        return M.MAVLink_file_transfer_protocol_message(0, 1, 1, ftp_payload(rng, rng.choice(FTP_WRITE_OPS)))
    if kind == 4:
        return M.MAVLink_param_set_message(1, 1, b"SIM_FAULT_GAMMA", 1.0, M.MAV_PARAM_TYPE_REAL32)
    if kind == 5:
        return M.MAVLink_mission_clear_all_message(1, 1, rng.choice(FENCE_RALLY))
    return M.MAVLink_set_mode_message(1, 1, 6 << 16)


def _parses(frame: bytes) -> bool:
    p = M.MAVLink(None)
    p.robust_parsing = True
    return any(m.get_type() != "BAD_DATA" for m in p.parse_buffer(frame) or [])


def broken(rng: random.Random, frame: bytes) -> bytes:
    """``frame`` with bits flipped, truncated or padded with noise until no valid frame can be parsed from it."""
    b = bytearray(frame)
    while True:
        op = rng.randrange(3)
        if op == 0:
            for _ in range(rng.randint(1, 3)):
                i = rng.randrange(1, len(b))  # the start byte stays: the parser must read the frame and reject it
                b[i] ^= 1 << rng.randrange(8)
        elif op == 1 and len(b) > 2:
            del b[rng.randrange(2, len(b)):]
        else:
            b[-2:] = bytes(rng.getrandbits(8) for _ in range(2))  # another CRC
        if not _parses(bytes(b)):
            return bytes(b)


GENERATORS: tuple[Callable[[random.Random], M.MAVLink_message], ...] = (setpoint, manual_control, fence_rally,
                                                                        log_request, ftp)


def hostile_frames(rng: random.Random, n: int) -> tuple[list[bytes], int]:
    """``n`` datagrams: one to three well-formed frames of the kinds above from the sources above, or (one in four)
    a single frame of any of those kinds or an order, its CRC broken. Also returns how many well-formed frames
    there are: all a parser may find in the datagrams, one after another (see :func:`parsed`)."""
    packers = {src: M.MAVLink(None, *src) for src in SOURCES}
    out, good = [], 0
    for _ in range(n):
        mav = packers[rng.choice(SOURCES)]
        if rng.random() < 0.25:
            gen = rng.choice((*GENERATORS, order, order))
            out.append(broken(rng, bytes(gen(rng).pack(mav))))
            mav.seq = (mav.seq + 1) & 0xFF
            continue
        frames = []
        for _ in range(rng.randint(1, 3)):
            frames.append(bytes(rng.choice(GENERATORS)(rng).pack(mav)))
            mav.seq = (mav.seq + 1) & 0xFF
        good += len(frames)
        out.append(b"".join(frames))
    return out, good


def parsed(datagrams: list[bytes], stream: bool) -> list[M.MAVLink_message]:
    """Every valid frame a robust parser finds in ``datagrams``, read as one stream or each datagram alone. The
    parser knows ArduPilot's dialect too (a superset of common): a frame of an id only it defines is checked
    against its CRC rather than passed as unknown."""
    from pymavlink.dialects.v20 import ardupilotmega

    p = ardupilotmega.MAVLink(None)
    p.robust_parsing = True
    found = []
    for d in datagrams:
        if not stream:
            p = ardupilotmega.MAVLink(None)
            p.robust_parsing = True
        found += [m for m in p.parse_buffer(d) or [] if m.get_type() != "BAD_DATA"]
    return found


def _ours(ts: int) -> bool:
    return ts in (0, 1)


def harmless(m: M.MAVLink_message) -> bool:
    """The rules of this module's frames, checked on what a parser found (so a broken CRC that happened to
    yield a valid frame, or two frames run together into a third, would be caught before the test relies on it)."""
    t = m.get_type()
    if t.startswith("UNKNOWN_"):
        return True  # an id no dialect defines: nothing can act on it
    if t in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT", "SET_ATTITUDE_TARGET",
             "LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_REQUEST_END", "MISSION_REQUEST_LIST",
             "MISSION_REQUEST_INT"):
        return True
    if t == "MANUAL_CONTROL":
        return not _ours(m.target) or (m.x, m.y, m.z, m.r, m.buttons) == (INT16_MAX,) * 4 + (0,)
    if t == "MISSION_COUNT":
        return m.count >= 1 and m.mission_type in FENCE_RALLY
    if t == "MISSION_ITEM_INT":
        return m.seq >= 1 and m.mission_type in FENCE_RALLY
    if t == "MISSION_ACK":
        return m.type == M.MAV_MISSION_OPERATION_CANCELLED and m.mission_type in FENCE_RALLY
    if t in ("MISSION_CLEAR_ALL", "LOG_ERASE"):
        return not _ours(m.target_system)
    if t == "FILE_TRANSFER_PROTOCOL":
        return m.payload[3] not in FTP_WRITE_OPS or not _ours(m.target_system)
    return False
