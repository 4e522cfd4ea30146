"""MAVLink 2 signing on the companion link (issue 17, finding 6): a third process that sees the plant's states and
answers them first with HIL_ACTUATOR_CONTROLS motors 0 brings the vehicle down on an unsigned link; with the plant's
``--companion-signing-key`` and the companion's ``--signing-key`` its answers (unsigned, or signed with another
key) are counted and ignored, and the flight stays bit-identical to the in-process loop."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest
from companion_stack import start_flight, wait_log
from flight_records import read_plant_record
from link_proxy import LinkProxy
from test_companion_flight import assert_matches_in_process

from quadrotor.geodetic import Home
from quadrotor.mission import items_from_points
from quadrotor.protocol import VehicleEvent
from support.ports import free_udp_port

pytestmark = pytest.mark.processes
KEY = "3c" * 32
ATTACK_FROM_US = 2_000_000  # the vehicle is in the air (about 0.3 m up the ramp to 1 m)
HOLD_S = 0.002  # how long the tap holds each state before the companion gets it: the intruder answers first


class TapProxy(LinkProxy):
    """The link between plant and companion, with a tap: every plant datagram goes to the intruder at once and to
    the companion ``HOLD_S`` later; the companion's answers go back to the plant."""

    def __init__(self, companion_port: int, tap_port: int) -> None:
        self.tap = ("127.0.0.1", tap_port)
        super().__init__(companion_port)

    def from_plant(self, data: bytes) -> None:
        self.sock.sendto(data, self.tap)
        time.sleep(HOLD_S)  # link latency to the companion, not to the intruder
        super().from_plant(data)


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned-link", "signed-link"])
def test_an_intruder_answering_the_states_is_ignored_on_a_signed_link(procs, signed):
    cport, tap_port = free_udp_port(), free_udp_port()
    proxy = TapProxy(cport, tap_port)
    items = items_from_points([(0, 0, 0, 0), (3, 0.5, 0, 1.0), (8, 0.5, 0, 1.0)], Home())
    plant_stats = procs.tmp / f"plant-stats-{signed}.json"
    keys = (("--companion-signing-key", KEY), ("--signing-key", KEY)) if signed else ((), ())
    try:
        f = start_flight(procs, items, companion_port=cport, companion_args=keys[1],
                         plant_args=("--companion", f"udpout:127.0.0.1:{proxy.port}", "--stats", str(plant_stats),
                                     *keys[0]))
        try:
            assert proxy.plant is not None
            intruder = procs.start("intruder", [sys.executable, str(Path(__file__).with_name("intruder.py")),
                                                str(tap_port), *map(str, proxy.plant), str(ATTACK_FROM_US)])
            f.start_mission()
            if not signed:  # the control case: the intruder is effective, the vehicle falls
                f.gcs.wait_for(lambda m: f.gcs.saw(VehicleEvent.CRASH), 60.0, "the crash")
                (crash,) = [t for t in f.gcs.statustexts if t.startswith("crash")]
                assert "ground impact" in crash
                assert float(crash.rsplit("t=", 1)[1]) < ATTACK_FROM_US * 1e-6 + 2.0
                return
            f.fly_until(7.0)
            assert intruder.alive() and "answers sent" in intruder.log()  # it was answering all along
            f.finish()
        finally:
            f.gcs.close()
            procs.close()
    finally:
        proxy.close()
    assert not f.gcs.saw(VehicleEvent.CRASH)
    n, _ = assert_matches_in_process(f.plant_record, f.companion_record, items=items)
    assert n >= 7.0 / 0.004
    comp = json.loads(plant_stats.read_text())["links"]["companion"]
    attacked = n - ATTACK_FROM_US // 4000
    # two refused answers (unsigned, wrong key) per state from the attack on, the resends' answers too
    assert comp["rx_rejected_unsigned"] >= 2 * attacked * 0.9, comp
    assert json.loads(f.stats_path.read_text())["link"]["rx_rejected_unsigned"] == 0
    _, rec, _ = read_plant_record(f.plant_record)
    assert rec[-1, 11] > 0.9  # z: still up near the 1 m of the mission


def test_a_restarted_companion_is_accepted_on_the_signed_link(procs):
    """A new companion process on a signed link starts its signing timestamps afresh (from the wall clock): the
    plant, which remembers the old one's stream, must take it, and the flight is still the in-process one."""
    items = items_from_points([(0, 0, 0, 0), (2, 0.3, 0, 0.8), (4, 0.3, 0, 0.8)], Home())
    plant_stats = procs.tmp / "plant-stats-restart.json"
    f = start_flight(procs, items, companion_args=("--signing-key", KEY),
                     plant_args=("--companion-signing-key", KEY, "--stats", str(plant_stats)))
    try:
        assert f.companion.terminate() == 0
        rec = procs.tmp / "companion-restarted.csv"
        f.companion = procs.companion(f.companion_port, "--signing-key", KEY, "--record", str(rec))
        f.companion_record = rec
        wait_log(f.companion, "event mission_downloaded", 60.0)
        f.start_mission()
        f.fly_until(3.0)
        f.finish()
    finally:
        f.gcs.close()
    assert_matches_in_process(f.plant_record, f.companion_record, items=items)
    assert json.loads(plant_stats.read_text())["links"]["companion"]["rx_rejected_unsigned"] == 0
