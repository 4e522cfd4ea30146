"""The vehicle's view of its control loop (sitl_plant.deadlines) and the arrival stamps it is timed from."""

from __future__ import annotations

import math
import select
import socket
import time

import numpy as np
import pytest

from sitl_plant.deadlines import N_BINS, DeadlineMonitor
from sitl_plant.links import Link


def test_percentiles_are_those_of_the_latencies_to_the_microsecond():
    rng = np.random.default_rng(7)
    lat_us = rng.integers(20, 3000, size=5001)  # whole microseconds: each falls inside its bin, not on an edge
    m = DeadlineMonitor(0.004)
    for k, us in enumerate(lat_us):
        t0 = 10.0 + k * 0.004
        m.sent(k * 4000, t0)
        m.answered_at(k * 4000, t0 + (us + 0.5) * 1e-6)
    assert m.answered == len(lat_us)
    for q in (50, 99):
        # the rank-ceil percentile, reported at the upper edge of its 1 us bin
        expected = np.sort(lat_us)[math.ceil(q / 100 * len(lat_us)) - 1] + 1
        assert m.percentile_s(q) * 1e6 == pytest.approx(expected, abs=1e-6)
    assert m.max_latency_s * 1e6 == pytest.approx(lat_us.max() + 0.5)
    d = m.as_dict()
    assert d["latency_p50_us"] <= d["latency_p99_us"] <= d["latency_max_us"] + 1


def test_a_resend_keeps_the_first_send_time_and_other_answers_do_not_count():
    m = DeadlineMonitor(0.004)
    m.sent(4000, 1.0)
    m.sent(4000, 1.05)  # the resend of the same state
    m.answered_at(0, 1.06)  # the answer to an older state: not this one's
    assert m.answered == 0
    m.answered_at(4000, 1.06)
    m.answered_at(4000, 1.07)  # a duplicate
    assert m.answered == 1 and m.max_latency_s == pytest.approx(0.06)


def test_a_step_flown_without_the_latest_answer_is_a_missed_deadline():
    m = DeadlineMonitor(0.004)
    m.stepped(1.000, 1.000)  # nothing sent yet: nothing to miss
    m.sent(4000, 1.0001)
    m.answered_at(4000, 1.0004)
    m.stepped(1.004, 1.00401)  # on time, answered
    m.sent(8000, 1.0041)
    m.stepped(1.008, 1.0081)  # the answer to 8000 has not come
    m.answered_at(8000, 1.0090)  # too late: the step flew the older command
    m.sent(12000, 1.0082)
    m.stepped(1.012, 1.0175)  # 5.5 ms after its slot: the plant itself was late
    d = m.as_dict()
    assert d["answered"] == 1 and d["missed_deadlines"] == 2 and d["late_steps"] == 1
    assert d["max_step_lateness_us"] == pytest.approx(5500.0)


def test_latencies_beyond_the_histogram_keep_their_true_maximum():
    m = DeadlineMonitor(0.004)
    m.sent(0, 0.0)
    m.answered_at(0, 0.2)  # 200 ms, past the last bin
    assert m.percentile_s(99) == pytest.approx(0.2) and N_BINS * 1e-6 < 0.2
    assert math.isnan(DeadlineMonitor(0.004).percentile_s(50))
    assert DeadlineMonitor(0.004).as_dict()["latency_p99_us"] is None


def _read_late(link: Link, tx: socket.socket, payload: bytes, late_s: float) -> tuple[float, float, float, bytes]:
    """Send ``payload`` to ``link``, let it wait ``late_s`` on the socket, read it: (sent, arrived, read, data)."""
    t_send = time.monotonic()
    tx.sendto(payload, link.local_address)
    assert select.select([link.sock], [], [], 5.0)[0], "the datagram never arrived"
    t_arrived = time.monotonic()
    while time.monotonic() < t_arrived + late_s:  # the loop reads it late
        pass
    got = link.recv()
    assert got is not None
    return t_send, t_arrived, time.monotonic(), got[0]


def test_an_answer_is_timed_from_its_arrival_not_from_when_it_was_read():
    link = Link("companion", "udpout:127.0.0.1:9", 1, 1, 1)  # bound to a free loopback port
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert link.stamp_arrivals()
        # Linux turns receive stamping on for the whole stack lazily (a deferred static key): until then the
        # kernel stamps a datagram when it is read. Wait, boundedly, until arrivals are stamped.
        for _ in range(200):
            t_send, t_arrived, t_read, data = _read_late(link, tx, b"warm-up", 0.005)
            if link.rx_monotonic <= t_arrived + 1e-3:
                break
        t_send, t_arrived, t_read, data = _read_late(link, tx, b"\xfd answer", 0.05)
    finally:
        tx.close()
        link.close()
    assert data == b"\xfd answer"
    assert t_send - 1e-3 <= link.rx_monotonic <= t_arrived + 1e-3
    assert t_read - link.rx_monotonic >= 0.05
