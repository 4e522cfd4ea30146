"""Flights through the two real processes (plant and companion on loopback UDP) in lockstep."""

from __future__ import annotations

import json
import time
from collections.abc import Callable

import numpy as np
import pytest
from companion_stack import Processes, mavlink, square_items, start_flight, wait_log
from flight_records import in_process_flight, read_plant_record
from link_proxy import LinkProxy

from companion.record import OUT_INDEX, read_record
from mavframe.dialect import px4_mode_is_mission
from quadrotor.geodetic import Home
from quadrotor.mission import items_from_points
from quadrotor.protocol import VehicleEvent
from support.ports import free_udp_port

pytestmark = pytest.mark.processes


def assert_matches_in_process(plant_csv, companion_csv, source="standard", law="cismc", items=None):
    header, rec, closing = read_plant_record(plant_csv)
    assert header[:13] == ["t_us", "phi", "dphi", "theta", "dtheta", "psi", "dpsi", "x", "dx", "y", "dy", "z", "dz"]
    t_c, v_c = read_record(companion_csv)
    # A forced disarm in the air stops the motors and the vehicle falls to the ground: the periods flown are those
    # up to the last commanded one, the fall (motors off) is the model's alone.
    np.testing.assert_array_equal(rec[:, 0], np.arange(len(rec)) * 4000.0)
    commanded = np.flatnonzero(rec[:, 13:17].any(axis=1))
    flown = int(commanded[-1]) + 1 if len(commanded) else len(rec)
    if flown < len(rec) and rec[flown - 1, 11] > 0.5:  # it was in the air
        rec, closing = rec[:flown], None
    n = len(rec)
    xs, w2s, outs, x_end = in_process_flight(n, law=law, source=source, items=items)
    np.testing.assert_array_equal(rec[:, 1:13], xs)  # the trajectory, bit for bit
    np.testing.assert_array_equal(rec[:, 13:17], w2s)
    if closing is not None:
        np.testing.assert_array_equal(closing[1:13], x_end)
    # the companion answered every period once (resends are not recorded twice); rows beyond the plant's last are
    # the answer to the state that was in flight when the plant was disarmed
    assert t_c[:n].tolist() == list(range(0, n * 4000, 4000))
    np.testing.assert_array_equal(v_c[:n], outs[:, OUT_INDEX])
    return n, xs


def test_square_through_the_processes_equals_the_in_process_loop(procs):
    from quadftc.ground.mission_files import load_mission
    from quadrotor.resources import missions_dir

    square = list(load_mission(missions_dir() / "square.plan").items)  # the file a user uploads
    f = start_flight(procs, square)
    try:
        t0 = time.monotonic()
        f.start_mission()
        f.fly_until(42.0)
        wall = time.monotonic() - t0
        assert f.gcs.reached == [0, 1, 2, 3, 4]
        f.finish()
    finally:
        f.gcs.close()
    n, xs = assert_matches_in_process(f.plant_record, f.companion_record, items=square)
    assert n * 0.004 >= 42.0
    # and it flew the square: at t = 40 s it is back over home at 2 m
    k40 = 10000
    assert abs(xs[k40, 6]) < 0.05 and abs(xs[k40, 8]) < 0.05 and abs(xs[k40, 10] - 2.0) < 0.05
    stats = json.loads(f.stats_path.read_text())
    assert stats["loop"]["controller_updates"] >= n
    assert stats["loop"]["compute"]["median_us"] > 0
    # lockstep: the companion reads states by polling after its answer, not by waking from epoll (how many is a CPU
    # figure, benchmarks/bench_ground.py: >= 90 % on a quiet machine, fewer when the plant is descheduled)
    assert stats["link"]["rx_polled"] > 0
    # nothing was lost, so nothing was asked again: no HEARTBEAT request before or at the mission's start
    assert "requesting one" not in f.companion.log()
    print(f"lockstep 42 s in {wall:.2f} s wall: real-time factor {42.0 / wall:.1f}")


def test_hil_state_source_flies_bit_identically_too(procs):
    items = items_from_points([(0, 0, 0, 0), (4, 0.5, 0, 1.5), (8, 0.5, 0.5, 1.5)], Home())
    f = start_flight(procs, items, companion_args=("--state-source", "hil"))
    try:
        f.start_mission()
        f.fly_until(8.0)
        f.finish()
    finally:
        f.gcs.close()
    n, xs = assert_matches_in_process(f.plant_record, f.companion_record, source="hil", items=items)
    assert n >= 2000 and abs(xs[-1, 10] - 1.5) < 0.2


class LossyProxy(LinkProxy):
    """The link between plant and companion, losing the datagrams ``lose(direction, n, data)`` picks (direction 0:
    plant -> companion, 1: back; n counts each direction's datagrams from 1)."""

    def __init__(self, companion_port: int, lose: Callable[[int, int, bytes], bool]) -> None:
        self.lose = lose
        self.counts = [0, 0]
        self.dropped = [0, 0]
        super().__init__(companion_port)

    def _pass(self, d: int, data: bytes) -> bool:
        self.counts[d] += 1
        if self.lose(d, self.counts[d], data):
            self.dropped[d] += 1
            return False
        return True

    def from_plant(self, data: bytes) -> None:
        if self._pass(0, data):
            super().from_plant(data)

    def from_companion(self, data: bytes) -> None:
        if self._pass(1, data):
            super().from_companion(data)


def test_lost_datagrams_cost_time_not_numbers(procs):
    """Every 97th datagram lost each way: the plant resends the state, the companion answers it from its cache
    (no second controller update), and the trajectory stays bit-identical."""
    cport = free_udp_port()
    proxy = LossyProxy(cport, lambda _d, n, _data: n % 97 == 0)
    items = items_from_points([(0, 0, 0, 0), (3, 0.5, 0, 1.0), (6, 0.5, 0, 1.0)], Home())
    try:
        f = start_flight(procs, items, plant_args=("--companion", f"udpout:127.0.0.1:{proxy.port}",
                                                   "--resend-timeout", "10"), companion_port=cport)
        try:
            f.start_mission()
            f.fly_until(5.0)
            f.finish()
        finally:
            f.gcs.close()
    finally:
        proxy.close()
    assert proxy.dropped[0] >= 5 and proxy.dropped[1] >= 5
    assert_matches_in_process(f.plant_record, f.companion_record, items=items)
    stats = json.loads(f.stats_path.read_text())
    assert stats["loop"]["resends"] >= proxy.dropped[1] // 2  # answers lost -> the same state again


def test_killing_the_companion_mid_flight_triggers_the_plants_failsafe(procs):
    f = start_flight(procs, plant_args=("--loss-timeout", "1"))
    try:
        f.start_mission()
        f.fly_until(5.0)
        f.companion.kill()
        f.gcs.wait_for(lambda m: f.gcs.saw(VehicleEvent.FAILSAFE), 15.0, "the plant's failsafe event")
        assert any(t.startswith("failsafe: companion lost") for t in f.gcs.statustexts)
    finally:
        f.gcs.close()


def test_sigterm_stops_cleanly_and_a_restarted_plant_is_flown_again(procs):
    """SIGTERM mid-flight: exit 0 at once, record flushed. And the companion survives a plant restart: it
    reconnects to the new plant, downloads its mission and flies it."""
    items = items_from_points([(0, 0, 0, 0), (3, 0, 0, 1.0), (6, 0, 0, 1.0)], Home())
    f = start_flight(procs, items)
    try:
        f.start_mission()
        f.fly_until(2.0)
        f.plant.kill()  # the plant dies; the companion waits for it
    finally:
        f.gcs.close()
    f2 = start_flight_on(procs, f, items)
    try:
        f2.start_mission()
        f2.fly_until(6.0)
        rc = f2.companion.terminate(10.0)
        assert rc == 0  # within the 10 s, or it would have been killed (-9)
    finally:
        f2.gcs.close()
    log = f2.companion.log()
    assert log.count("event connected") >= 2 and "event stopping" in log
    t_c, _ = read_record(f2.companion_record)
    assert t_c[-1] >= 6_000_000 - 4000  # flushed at SIGTERM, the second flight included
    stats = json.loads(f2.stats_path.read_text())
    assert stats["downloads"] >= 2


def start_flight_on(procs: Processes, f, items):
    """A new plant (new ground station) on the running companion's port."""
    from companion_gcs import Gcs
    from companion_stack import Flight

    gp = free_udp_port()
    gcs = Gcs(gp)
    seen = f.companion.log().count("event mission_downloaded {'count': 3")
    plant = procs.plant(gp, f.companion_port, f.plant_record.with_name("plant-restarted.csv"))
    gcs.wait_vehicle(30.0)
    gcs.upload(items)
    wait_log(f.companion, "event mission_downloaded {'count': 3", 15.0, count=seen + 1)
    return Flight(procs, gcs, plant, f.companion, plant.log_path.with_name("plant-restarted.csv"),
                  f.companion_record, f.stats_path, f.companion_port, gp)


def test_square_file_matches_the_built_items():
    from quadftc.ground.mission_files import load_mission
    from quadrotor.resources import missions_dir

    items = list(load_mission(missions_dir() / "square.plan").items)
    assert [(i.x, i.y, i.z, i.param1) for i in items] == [(i.x, i.y, i.z, i.param1) for i in square_items()]


def test_real_time_plant_is_flown_too(procs):
    """--realtime: the plant paces itself by the wall clock and holds the last command; the companion answers every
    state it gets and the vehicle follows the mission."""
    items = items_from_points([(0, 0, 0, 0), (2, 0, 0, 1.0), (4, 0, 0, 1.0)], Home())
    plant_stats = procs.tmp / "plant-stats.json"
    f = start_flight(procs, items, plant_args=("--realtime", "--stats", str(plant_stats)))
    try:
        t0 = time.monotonic()
        f.start_mission()
        f.fly_until(4.0, timeout=20.0)
        wall = time.monotonic() - t0
        f.finish()
    finally:
        f.gcs.close()
    assert wall > 3.5  # it really ran at the wall clock's pace
    header, rec, _ = read_plant_record(f.plant_record)
    assert len(rec) >= 990 and abs(rec[-1, header.index("z")] - 1.0) < 0.1
    stats = json.loads(f.stats_path.read_text())
    assert stats["loop"]["controller_updates"] >= 0.95 * len(rec)
    # (that the companion does not spin for states in real time is a CPU figure, printed by
    # benchmarks/bench_realtime.py: on a loaded machine every late wake-up is followed by a poll)
    # the vehicle's view: every period it flew had an answer timed, and a step without one counts as missed
    loop = json.loads(plant_stats.read_text())["loop"]
    assert loop["answered"] + loop["missed_deadlines"] >= 0.95 * len(rec)
    assert 0 < loop["latency_p50_us"] <= loop["latency_p99_us"] <= loop["latency_max_us"] + 1
    assert not f.gcs.saw(VehicleEvent.CRASH, VehicleEvent.FAILSAFE)


def test_companion_can_be_the_one_that_calls(procs):
    """--connect udpout: the plant listens (udpin) and learns the companion's address from its heartbeat."""
    port = free_udp_port()
    items = items_from_points([(0, 0, 0, 0), (2, 0, 0, 1.0), (4, 0, 0, 1.0)], Home())
    f = start_flight(procs, items, plant_args=("--companion", f"udpin:127.0.0.1:{port}"),
                     companion_args=("--connect", f"udpout:127.0.0.1:{port}"))
    try:
        f.start_mission()
        f.fly_until(4.0)
        f.finish()
    finally:
        f.gcs.close()
    assert_matches_in_process(f.plant_record, f.companion_record, items=items)


def test_lost_heartbeats_mid_mission_resume_the_flight_bit_identically(procs):
    """The plant is frozen (SIGSTOP) mid-mission until the companion, with --link-timeout 1 s, calls the vehicle
    lost; thawed, it heartbeats again as the same vehicle, armed, in the same mission, and the companion resumes:
    the controller, its integrators and the record carry on, so the lockstep flight is still the in-process one,
    bit for bit, instead of a second mission started from a reset controller at t > 0."""
    import signal

    items = square_items()
    f = start_flight(procs, items, companion_args=("--link-timeout", "1.0"))
    try:
        f.start_mission()
        f.fly_until(10.0)
        # (before the mission, at the plant's 1 Hz heartbeat, the companion may have called it lost already)
        lost = f.companion.log().count("event disconnected")
        f.plant.popen.send_signal(signal.SIGSTOP)
        try:
            wait_log(f.companion, "event disconnected", 15.0, count=lost + 1)
        finally:
            f.plant.popen.send_signal(signal.SIGCONT)
        wait_log(f.companion, "event mission_resumed", 15.0)
        f.fly_until(20.0)
        f.finish()
    finally:
        f.gcs.close()
    log = f.companion.log()
    # one mission, never restarted; every loss in flight resumed (the freeze's, and on a loaded machine a stall of
    # the plant longer than the link timeout is a loss too, resumed the same way)
    assert log.count("event mission_started") == 1
    in_flight = log.split("event mission_started", 1)[1]
    resumed = in_flight.count("event mission_resumed")
    assert resumed >= 1 and resumed == in_flight.count("event disconnected")
    n, _ = assert_matches_in_process(f.plant_record, f.companion_record, items=items)
    assert n * 0.004 >= 20.0


def test_the_record_reaches_the_disk_while_the_vehicle_still_flies(procs):
    """Rows are written in blocks of 2500 (10 s), at disarm and at least every 0.25 s: with the plant frozen at
    t ~ 5 s (no disarm, no block full, the link not yet called lost), the first seconds are on disk within 1 s."""
    import signal

    from companion.record import read_record

    f = start_flight(procs, square_items())
    try:
        f.start_mission()
        f.fly_until(5.0)
        f.plant.popen.send_signal(signal.SIGSTOP)
        try:
            deadline = time.monotonic() + 1.0  # under the companion's 3 s link timeout
            rows = 0
            while time.monotonic() < deadline and rows < 1250:
                time.sleep(0.05)
                rows = len(read_record(f.companion_record)[0])
            assert "event disconnected" not in f.companion.log()
        finally:
            f.plant.popen.send_signal(signal.SIGCONT)
        assert rows >= 1250, f"{rows} rows on disk at t >= 5 s"
        f.finish()
    finally:
        f.gcs.close()


def test_the_ground_sees_the_companion_through_the_vehicle_and_a_command_to_it_is_answered(procs):
    """Through the plant's routing: the companion's HEARTBEAT reaches the ground station as an onboard computer of
    the vehicle's system, and a command the ground addresses to it comes back refused (COMMAND_ACK UNSUPPORTED, to
    the sender), not left to time out; the plant's own commands are still the plant's."""
    f = start_flight(procs)
    try:
        hb = f.gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191, 10.0,
                            "the companion's heartbeat")
        assert (hb.get_srcSystem(), hb.type, hb.autopilot) == (1, mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                               mavlink.MAV_AUTOPILOT_INVALID)
        f.gcs.conn.mav.command_long_send(1, 191, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                         mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        ack = f.gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK", 10.0, "the companion's COMMAND_ACK")
        assert (ack.get_srcSystem(), ack.get_srcComponent()) == (1, 191)
        assert (ack.command, ack.result) == (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_RESULT_UNSUPPORTED)
        assert (ack.target_system, ack.target_component) == (255, 190)
        wait_log(f.companion, "event command_refused", 5.0)
        # the same command for the autopilot: answered by the autopilot alone
        f.gcs.conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                         mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        ack = f.gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK", 10.0, "the autopilot's COMMAND_ACK")
        assert (ack.get_srcComponent(), ack.result) == (1, mavlink.MAV_RESULT_ACCEPTED)
        f.gcs.wait_for(lambda m: m.get_type() == "AUTOPILOT_VERSION", 10.0, "AUTOPILOT_VERSION")
        assert f.companion.log().count("event command_refused") == 1
    finally:
        f.gcs.close()


def _the_first_mission_heartbeat() -> Callable[[int, int, bytes], bool]:
    """For LossyProxy: lose exactly one datagram, the vehicle's first HEARTBEAT saying armed in AUTO.MISSION (what
    a lossy radio does to the companion at mission start, made certain)."""
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    lost: list[bytes] = []

    def lose(direction: int, _n: int, data: bytes) -> bool:
        if direction != 0 or lost:
            return False
        msgs = mav.parse_buffer(data) or []
        mav.buf, mav.buf_index = bytearray(), 0
        if any(m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
               and m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and px4_mode_is_mission(m.custom_mode)
               for m in msgs):
            lost.append(data)
            return True
        return False

    return lose


@pytest.mark.parametrize("clock", ["--realtime", "--lockstep"])
def test_a_lost_mission_heartbeat_costs_milliseconds_not_a_failsafe(procs, clock):
    """The plant's default 1 s companion-loss timeout, and the HEARTBEAT announcing the mission lost on the way to
    the companion. The companion sees the vehicle begin the mission without it (real time: mission time advancing;
    lockstep, where time waits for its first armed answer: MISSION_ITEM_REACHED 0) and asks the vehicle for a
    HEARTBEAT (MAV_CMD_REQUEST_MESSAGE), so it flies from the first periods. It used to wait for the next heartbeat
    (1 Hz): ~1 s of held command in real time, right at the failsafe's edge."""
    cp = free_udp_port()
    link = LossyProxy(cp, _the_first_mission_heartbeat())
    items = items_from_points([(0, 0, 0, 0), (2, 0, 0, 1.0)], Home())
    f = start_flight(procs, items, companion_port=cp,
                     plant_args=(clock, "--loss-timeout", "1", "--companion", f"udpout:127.0.0.1:{link.port}"))
    try:
        f.start_mission()
        f.fly_until(2.0, timeout=20.0)
        f.finish()
    finally:
        f.gcs.close()
        link.close()
    assert link.dropped == [1, 0]
    t_c, _ = read_record(f.companion_record)
    assert t_c[0] <= 50_000, t_c[:3]  # flying within 50 ms of mission time, not ~1 s
    assert "requesting one" in f.companion.log()
    assert not f.gcs.saw(VehicleEvent.CRASH, VehicleEvent.FAILSAFE), f.gcs.statustexts
