"""A bounded, seeded fuzz of every plant port: random bytes, mutated real frames, well-formed frames with random
payloads (some claiming the vehicle's own ids or the companion's), MAVLink 1 and framing edge cases. Afterwards
the plant still answers and its state is unharmed."""

from __future__ import annotations

import random
import struct
import sys
import time
from pathlib import Path

import pytest
from plant_flight import arm_and_start, fly, hover_items, upload
from plant_harness import Peer, mavlink

from sitl_plant.framing import crc
from support.ports import free_udp_port

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from fuzz_frames import spoofed_frame

pytestmark = pytest.mark.processes
M = mavlink
N_PER_PORT = 2000
SEED = 20261212
# Well-formed messages that legitimately change the vehicle (a ground station's commands) are left out of the
# random-payload class: with a valid CRC they are not fuzz but orders. Everything else is fair game.
STATEFUL = {"PARAM_SET", "COMMAND_LONG", "COMMAND_INT", "SETUP_SIGNING"} | {
    n for n in (c.msgname for c in M.mavlink_map.values()) if n.startswith("MISSION_")}


def _samples(mav: M.MAVLink) -> list[bytes]:
    msgs = [
        M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3),
        M.MAVLink_param_request_list_message(1, 1),
        M.MAVLink_param_set_message(1, 1, b"SIM_FAULT_GAMMA", 0.9, 9),
        M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        M.MAVLink_mission_count_message(1, 1, 3, 0),
        M.MAVLink_mission_clear_all_message(1, 1, 0),
        M.MAVLink_hil_actuator_controls_message(0, [0.5] * 16, 128, 0),
        M.MAVLink_statustext_message(0, b"hello", 0, 0),
    ]
    out = []
    for m in msgs:
        out.append(bytes(m.pack(mav)))
        mav.seq = (mav.seq + 1) & 0xFF
    return out


def _random_valid_frame(rng: random.Random) -> bytes:
    while True:
        cls = rng.choice(list(M.mavlink_map.values()))
        if cls.msgname not in STATEFUL:
            break
    n = rng.randint(1, cls.unpacker.size)
    payload = bytes(rng.getrandbits(8) for _ in range(n))
    hdr = bytes((n, 0, 0, rng.getrandbits(8), rng.getrandbits(8), rng.getrandbits(8))) + struct.pack("<I", cls.id)[:3]
    return b"\xfd" + hdr + payload + struct.pack("<H", crc(hdr + payload + bytes((cls.crc_extra,))))


def _mutate(rng: random.Random, frame: bytes) -> bytes:
    """A real frame with at least one bit flipped inside it (so its CRC fails, as on a noisy link), then maybe
    truncated, extended, or with a changed length or flags byte."""
    b = bytearray(frame)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(5)
        if op == 0 and b:
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
        elif op == 1 and b:
            del b[rng.randrange(len(b)):]
        elif op == 2:
            b += bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 20)))
        elif op == 3 and len(b) > 2:
            b[1] = rng.getrandbits(8)  # length byte
        elif op == 4 and len(b) > 3:
            b[2] = rng.getrandbits(8)  # incompat flags (signing bit, unknown bits)
    if b and b[:len(frame)] == frame[:len(b)]:  # the ops above can undo each other: break it for sure
        i = rng.randrange(min(len(b), len(frame)))
        b[i] ^= 1 << rng.randrange(8)
    return bytes(b)


def fuzz_datagrams(rng: random.Random, n: int) -> list[bytes]:
    samples = _samples(M.MAVLink(None, 200, 1))
    out = []
    for _ in range(n):
        kind = rng.randrange(7)
        if kind == 0:
            out.append(bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 300))))
        elif kind == 1:
            out.append(_mutate(rng, rng.choice(samples)))
        elif kind == 2:
            out.append(_random_valid_frame(rng))
        elif kind == 3:
            out.append(b"".join(_random_valid_frame(rng) for _ in range(rng.randint(2, 5))))
        elif kind == 4:  # MAVLink 1 start, runs of magic bytes, oversize claims
            out.append(rng.choice([b"\xfe" * rng.randint(1, 300), b"\xfd\xff" + bytes(20), b"\xfe\x09" + bytes(5),
                                   b"\xfd" * 280, bytes(rng.randint(0, 8))]))
        elif kind == 5:
            out.append(b"".join(_mutate(rng, f) for f in rng.sample(samples, 3)))
        else:  # well-formed, claiming the vehicle's own ids or the companion's
            out.append(b"".join(spoofed_frame(rng) for _ in range(rng.randint(1, 3))))
    return out


def from_vehicle(m) -> bool:
    return m.get_srcSystem() == 1 and m.get_srcComponent() == 1


def test_fuzz_every_port(start_plant):
    listen = free_udp_port()
    p = start_plant("--gcs-listen", f"udpin:127.0.0.1:{listen}")
    g, c = p.gcs, p.comp
    assert upload(g, hover_items(z=3.0)) == M.MAV_MISSION_ACCEPTED
    g.send(M.MAVLink_param_request_list_message(1, 1))
    before = {}
    while len(before) < 6:
        pv = g.expect("PARAM_VALUE")
        before[pv.param_id] = pv.param_value
    rng = random.Random(SEED)
    fuzzer = Peer(sysid=77)
    p.peers.append(fuzzer)
    t0 = time.monotonic()
    for port_addr in (g.remote, c.remote, ("127.0.0.1", listen)):
        for i, d in enumerate(fuzz_datagrams(rng, N_PER_PORT)):
            fuzzer.send_raw(d, port_addr)
            if i % 200 == 199:
                fuzzer.poll()  # keep our own receive buffer from filling
                time.sleep(0.01)  # pace: loopback UDP drops what the plant's buffer cannot hold
        assert time.monotonic() - t0 < 60
    assert p.proc.poll() is None, p.log()
    # still answering, state unharmed
    g.drain()
    # the plant routes what other systems send, and a fuzzed datagram can be a valid frame of system 77's: read the
    # vehicle's own answers only
    hb = g.expect("HEARTBEAT", 3.0, cond=from_vehicle)
    assert hb.system_status == M.MAV_STATE_STANDBY and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    g.send(M.MAVLink_param_request_list_message(1, 1))
    after = {}
    while len(after) < 6:
        pv = g.expect("PARAM_VALUE", cond=from_vehicle)
        after[pv.param_id] = pv.param_value
    assert after == before
    g.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    assert g.expect("MISSION_COUNT", cond=from_vehicle).count == 3
    g.send(M.MAVLink_mission_request_int_message(1, 1, 1, 0))
    assert g.expect("MISSION_ITEM_INT", cond=from_vehicle).z == 3.0
    # and the companion link still flies
    arm_and_start(g)
    seen = fly(c, 25)
    assert [s.hsq.time_usec for s in seen] == [k * 4000 for k in range(25)]
    assert p.stop() == 0
    assert "Traceback" not in p.log()
