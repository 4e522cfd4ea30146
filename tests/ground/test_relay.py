"""``quadftc relay``: the model (seeded decisions, counts within binomial bounds, order, latency, bounds) through
real loopback sockets, the command line, and flights of the real plant and companion through it."""

from __future__ import annotations

import asyncio
import json
import math
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from ground_stack import compare_with_simulate

from quadftc.ground.relay import DIRECTIONS, LinkFaults, Relay, RelayConfig, decide, uniforms
from quadftc.lab.flight_data import COLUMNS, FlightData
from support.ports import free_udp_port
from support.processes import child_env

TIMEOUT_S = 20.0


def binomial_ok(k: int, n: int, p: float, sigmas: float = 4.5) -> bool:
    return abs(k - n * p) <= sigmas * math.sqrt(n * p * (1 - p)) + 1


# ---- the decisions -------------------------------------------------------------------------------------------------

def test_decisions_depend_on_seed_direction_and_index_only():
    f = LinkFaults(drop=0.3, duplicate=0.3, reorder=0.3, delay_ms=(1.0, 4.0))
    a = [decide(7, "p2c", n, f) for n in range(2000)]
    assert a == [decide(7, "p2c", n, f) for n in range(2000)]
    assert a[500:] == [decide(7, "p2c", n, f) for n in range(500, 2000)]  # no hidden state: any n, any order
    assert a != [decide(8, "p2c", n, f) for n in range(2000)]
    assert a != [decide(7, "c2p", n, f) for n in range(2000)]
    assert all(1e-3 <= d.delay_s <= 4e-3 for d in a)
    u = [x for n in range(5000) for x in uniforms(3, "c2p", n)]
    assert all(0.0 <= x < 1.0 for x in u)
    assert abs(sum(u) / len(u) - 0.5) < 4.5 * math.sqrt(1 / 12 / len(u))  # uniform mean


# ---- through sockets -----------------------------------------------------------------------------------------------

class _Sink(asyncio.DatagramProtocol):
    def __init__(self, echo: bool = False) -> None:
        self.got: list[tuple[int, float]] = []
        self.echo = echo
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        self.got.append((int(data.split(b":")[0]), time.monotonic()))
        if self.echo:
            self.transport.sendto(data, addr)


async def _until_read(relay: Relay, sink: _Sink, back: _Sink, sent: int, deadline: float) -> None:
    """Flow control for the test's own sockets: wait (bounded) until every socket on the path has read what
    reached it, so a loaded machine cannot overflow a loopback receive buffer and lose a datagram that the
    relay did not decide to lose."""
    loop = asyncio.get_running_loop()
    while loop.time() < deadline:
        s = relay.stats
        if s.stopped_by or (s.p2c.received == sent and len(sink.got) == s.p2c.forwarded
                            and (not sink.echo or s.c2p.received == len(sink.got))
                            and len(back.got) == s.c2p.forwarded):
            return
        await asyncio.sleep(0.0005)


async def _exchange(cfg_kw: dict, n: int, echo: bool = False, gap_every: int = 20,
                    sent_at: dict[int, float] | None = None):
    """Send datagrams 0..n-1 through a relay from a client socket to a sink (an echo server with ``echo``).
    Returns (sink arrivals, client arrivals, stats)."""
    loop = asyncio.get_running_loop()
    sink = _Sink(echo)
    st, _ = await loop.create_datagram_endpoint(lambda: sink, local_addr=("127.0.0.1", 0))
    back = _Sink()
    ct, _ = await loop.create_datagram_endpoint(lambda: back, local_addr=("127.0.0.1", 0))
    relay = Relay(RelayConfig(listen=("127.0.0.1", 0), to=st.get_extra_info("sockname")[:2], **cfg_kw))
    await relay.start()
    try:
        for i in range(n):
            if sent_at is not None:
                sent_at[i] = time.monotonic()
            ct.sendto(b"%d:" % i + b"x" * 40, relay.listen_address)
            if i % gap_every == gap_every - 1:
                await _until_read(relay, sink, back, sent=i + 1, deadline=loop.time() + TIMEOUT_S)
        deadline = loop.time() + TIMEOUT_S
        want = relay.stats.p2c.received if not echo else None
        while loop.time() < deadline:  # until everything due has arrived (bounded)
            await asyncio.sleep(0.02)
            s = relay.stats
            if want is not None and s.p2c.forwarded == len(sink.got) and relay._dirs["p2c"].pending == 0:
                break
            if echo and s.c2p.forwarded == len(back.got) and all(d.pending == 0 for d in relay._dirs.values()) \
                    and s.c2p.received == len(sink.got):
                break
        relay.stop("test")
        stats = await asyncio.wait_for(relay.wait(), TIMEOUT_S)
    finally:
        relay.close()
        st.close()
        ct.close()
    return sink.got, back.got, stats


def _predicted_order(seed: int, f: LinkFaults, n: int) -> list[int]:
    """The model's arrival order for datagrams sent faster than the hold time, without latency."""
    out: list[int] = []
    held: list[tuple[int, int]] = []
    for i in range(n):
        d = decide(seed, "p2c", i, f)
        if d.drop:
            continue
        copies = 2 if d.duplicate else 1
        if d.reorder:
            held.append((i, copies))
            continue
        out += [i] * copies
        for j, c in held:
            out += [j] * c
        held = []
    for j, c in held:
        out += [j] * c
    return out


def test_drops_duplicates_and_reorders_are_the_seeded_ones_and_binomial():
    n, seed = 4000, 11
    f = LinkFaults(drop=0.05, duplicate=0.02, reorder=0.03)
    got, _, s = asyncio.run(_exchange({"p2c": f, "seed": seed}, n))
    order = [i for i, _ in got]
    assert order == _predicted_order(seed, f, n)
    drops = sum(decide(seed, "p2c", i, f).drop for i in range(n))
    assert s.p2c.received == n and s.p2c.dropped == drops and n - drops == len(set(order))
    assert binomial_ok(s.p2c.dropped, n, 0.05)
    kept = n - s.p2c.dropped
    assert binomial_ok(s.p2c.duplicated, kept, 0.02) and s.p2c.duplicated == len(order) - len(set(order))
    assert binomial_ok(s.p2c.reordered + s.p2c.reorder_expired, kept, 0.03)
    assert s.p2c.forwarded == len(order) and s.p2c.overflow == 0 and s.p2c.unsent_at_stop == 0
    assert s.c2p.received == 0


def test_each_direction_has_its_own_rates_and_answers_go_back_to_the_client():
    n, seed = 2000, 5
    cfg = {"p2c": LinkFaults(), "c2p": LinkFaults(drop=0.5), "seed": seed}
    at_server, at_client, s = asyncio.run(_exchange(cfg, n, echo=True))
    assert [i for i, _ in at_server] == list(range(n))  # p2c clean
    expect_back = [i for i in range(n) if not decide(seed, "c2p", i, LinkFaults(drop=0.5)).drop]
    assert [i for i, _ in at_client] == expect_back  # the echoes, seeded drops of their own direction
    assert s.p2c.dropped == 0 and binomial_ok(s.c2p.dropped, n, 0.5) and s.c2p.forwarded == len(expect_back)


def test_latency_is_in_range_and_keeps_the_order():
    n = 300
    sent: dict[int, float] = {}
    got, _, s = asyncio.run(_exchange({"p2c": LinkFaults(delay_ms=(5.0, 15.0))}, n, gap_every=5, sent_at=sent))
    assert [i for i, _ in got] == list(range(n))  # FIFO: latency alone reorders nothing
    lat = [t - sent[i] for i, t in got]
    assert min(lat) >= 0.005  # never early
    assert s.p2c.delayed == n and s.p2c.reordered == 0


def test_a_held_datagram_goes_after_the_hold_time_when_nothing_overtakes_it():
    async def one() -> tuple[list, float, object]:
        loop = asyncio.get_running_loop()
        sink = _Sink()
        st, _ = await loop.create_datagram_endpoint(lambda: sink, local_addr=("127.0.0.1", 0))
        ct, _ = await loop.create_datagram_endpoint(asyncio.DatagramProtocol, local_addr=("127.0.0.1", 0))
        cfg = RelayConfig(listen=("127.0.0.1", 0), to=st.get_extra_info("sockname")[:2],
                          p2c=LinkFaults(reorder=1.0), reorder_hold_ms=80.0)
        async with Relay(cfg) as relay:
            t0 = time.monotonic()
            ct.sendto(b"0:", relay.listen_address)
            for _ in range(int(TIMEOUT_S / 0.01)):
                if sink.got:
                    break
                await asyncio.sleep(0.01)
        st.close()
        ct.close()
        return sink.got, t0, relay.stats

    got, t0, s = asyncio.run(one())
    assert len(got) == 1 and got[0][1] - t0 >= 0.08
    assert s.p2c.reorder_expired == 1 and s.p2c.reordered == 0


def test_max_datagrams_and_duration_bound_the_run():
    got, _, s = asyncio.run(_exchange({"max_datagrams": 150}, 400))
    assert s.stopped_by == "max-datagrams" and s.p2c.received == 150 and len(got) == 150

    async def idle() -> tuple[float, object]:
        cfg = RelayConfig(listen=("127.0.0.1", 0), to=("127.0.0.1", free_udp_port()), duration_s=0.3)
        relay = Relay(cfg)
        t0 = time.monotonic()
        stats = await asyncio.wait_for(relay.run(), TIMEOUT_S)
        return time.monotonic() - t0, stats

    wall, stats = asyncio.run(idle())
    assert stats.stopped_by == "duration" and 0.3 <= wall < TIMEOUT_S and stats.wall_s >= 0.3


def test_overflow_bounds_what_waits():
    got, _, s = asyncio.run(_exchange({"p2c": LinkFaults(delay_ms=(200.0, 200.0)), "max_pending": 10}, 100,
                                      gap_every=1000))
    assert s.p2c.overflow == 90 and len(got) == 10 and s.p2c.forwarded == 10


# ---- the command line ----------------------------------------------------------------------------------------------

def _relay_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "quadftc", "relay", *args]


@pytest.mark.processes
@pytest.mark.parametrize("flag,value,allowed", [
    ("--drop", "1.5", "a probability in [0, 1]"),
    ("--duplicate", "0.1,0.2,0.3", "has 3 values"),
    ("--reorder", "nan", "a probability in [0, 1]"),
    ("--delay-ms", "5-2", "LO <= HI"),
    ("--delay-ms", "-3", "milliseconds"),
    ("--seed", "-1", "integer in [0, "),
    ("--listen", "127.0.0.1", "HOST:PORT"),
    ("--to", "127.0.0.1:70000", "HOST:PORT"),
    ("--max-datagrams", "0", "integer in [1, "),
    ("--duration", "inf", "seconds"),
])
def test_bad_flags_give_one_line_and_exit_2(flag, value, allowed):
    r = subprocess.run(_relay_cmd("--duration", "1", "--listen", "127.0.0.1:0", f"{flag}={value}"), env=child_env(),
                       capture_output=True, text=True, timeout=TIMEOUT_S)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"quadftc relay: error: {flag} {value!r}") and allowed in lines[0]
    assert r.stdout == ""


def _wait_text(path: Path, text: str, proc: subprocess.Popen, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while text not in (path.read_text(errors="replace") if path.exists() else ""):
        assert proc.poll() is None, f"exited with {proc.returncode}: {path.read_text()[-2000:]}"
        assert time.monotonic() < deadline, f"no {text!r} within {timeout} s: {path.read_text()[-2000:]}"
        time.sleep(0.05)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_the_command_stops_cleanly_on_a_signal_and_reports(tracker, tmp_path, sig):
    port, sink_port = free_udp_port(), free_udp_port()
    stats, log = tmp_path / "stats.json", tmp_path / "relay.log"
    with log.open("w") as f:
        p = subprocess.Popen(_relay_cmd("--listen", f"127.0.0.1:{port}", "--to", f"127.0.0.1:{sink_port}", "--drop",
                                        "0.5", "--seed", "3", "--stats", str(stats)), env=child_env(), stderr=f,
                             stdout=subprocess.PIPE, text=True)
    tracker.procs.append(p)  # killed by the fixture whatever happens
    _wait_text(log, "listening on", p, TIMEOUT_S)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink, socket.socket(socket.AF_INET,
                                                                                socket.SOCK_DGRAM) as c:
        sink.bind(("127.0.0.1", sink_port))
        sink.settimeout(0.2)
        got = 0
        deadline = time.monotonic() + TIMEOUT_S
        sent = 0
        while got < 20 and time.monotonic() < deadline:  # the relay is up once datagrams come through
            c.sendto(b"%d:" % sent, ("127.0.0.1", port))
            sent += 1
            try:
                sink.recv(100)
                got += 1
            except TimeoutError:
                pass
        assert got == 20
    p.send_signal(sig)
    out, _ = p.communicate(timeout=TIMEOUT_S)
    assert p.returncode == 0, log.read_text()
    s = json.loads(stats.read_text())
    assert s["stopped_by"] == sig.name and s["p2c"]["received"] == sent
    assert s["p2c"]["forwarded"] == sum(not decide(3, "p2c", i, LinkFaults(drop=0.5)).drop for i in range(sent))
    assert s["config"]["p2c"]["drop"] == 0.5 and s["config"]["seed"] == 3
    assert "forwarded" in out and "dropped" in out and f"stopped by {sig.name}" in out
    assert set(DIRECTIONS) <= set(s)


# ---- flights of the real plant and companion through the relay ------------------------------------------------------

MISSION_S = "12"
FLY_TIMEOUT_S = 240.0


def _fly_through_relay(tracker, tmp_path: Path, name: str, relay_args: list[str], realtime: bool = False,
                       resend_ms: str = "5", link_timeout: tuple[str, ...] = ()) -> dict:
    """Relay, plant (companion link to the relay), companion (behind the relay), then ``quadftc fly --connect`` as
    the ground station with both records. Returns the summary, the plant record's bytes, the relay's counts."""
    d = tmp_path / name
    d.mkdir()
    relay_port, comp_port, gcs_port = free_udp_port(), free_udp_port(), free_udp_port()
    rec_p, rec_c, stats = d / "plant.csv", d / "companion.csv", d / "relay.json"

    def start(log_name: str, args: list[str]) -> subprocess.Popen[bytes]:
        with (d / log_name).open("w") as log:
            p = subprocess.Popen([sys.executable, "-m", *args], env=child_env(), stdout=log, stderr=subprocess.STDOUT)
        tracker.procs.append(p)  # killed by the fixture whatever happens
        return p

    # lockstep: with --connect the ground gives the companion 1 s after arming to fetch the mission; through a
    # 20 % lossy link its download (250 ms re-requests) can take longer, and a lockstep plant waiting for its first
    # answer would call the companion lost after the default 1 s. The plant waits instead; the flight is the same.
    clock = ["--realtime"] if realtime else ["--lockstep", "--resend-timeout", resend_ms, "--loss-timeout", "10"]
    relay = start("relay.log", ["quadftc", "relay", "--listen", f"127.0.0.1:{relay_port}", "--to",
                                f"127.0.0.1:{comp_port}", "--stats", str(stats), *relay_args])
    _wait_text(d / "relay.log", "listening on", relay, TIMEOUT_S)
    start("plant.log", ["sitl_plant", "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--companion",
                        f"udpout:127.0.0.1:{relay_port}", "--record", str(rec_p), *clock])
    companion = start("companion.log", ["companion", "--connect", f"udpin:127.0.0.1:{comp_port}", "--record",
                                        str(rec_c), *link_timeout])
    _wait_text(d / "companion.log", "event connected", companion, 30)  # the companion hears the plant via the relay
    out = d / "fly"
    argv = ["--duration", MISSION_S]
    r = tracker.quadftc(["fly", *argv, *(["--realtime"] if realtime else []), "--connect",
                         f"udpin:127.0.0.1:{gcs_port}", "--plant-record", str(rec_p), "--companion-record",
                         str(rec_c), "--out", str(out), "--no-plots", "--no-progress"], timeout=FLY_TIMEOUT_S)
    assert r.code == 0, r.stderr[-3000:]
    relay.send_signal(signal.SIGTERM)
    assert relay.wait(TIMEOUT_S) == 0
    summary = json.loads((out / "summary.json").read_text())
    return {"summary": summary, "argv": argv, "out": out, "plant_record": rec_p.read_bytes(),
            "companion_record": rec_c.read_bytes(),
            "relay": json.loads(stats.read_text()), "fly_wall_s": r.wall_s}


LOSSY = {"0": ["--drop", "0"], "5": ["--drop", "0.05", "--duplicate", "0.01", "--reorder", "0.02", "--delay-ms", "0-2",
               "--seed", "1"],
         "20": ["--drop", "0.2", "--duplicate", "0.02", "--reorder", "0.05", "--delay-ms", "0-2", "--seed", "2"]}


def _flown(record: bytes) -> list[bytes]:
    """The header and the period rows of the mission, t <= MISSION_S. After its end the vehicle holds until the
    ground's end action (a landing, or a disarm and the fall) reaches it, at a mission time set by the wall clock:
    those rows are not the flight's to compare."""
    lines = record.splitlines()
    end_us = int(MISSION_S) * 1_000_000
    return [lines[0], *(ln for ln in lines[1:] if ln and int(ln.split(b",", 1)[0]) <= end_us)]


@pytest.mark.processes
def test_lockstep_flights_through_a_lossy_link_are_the_clean_flight(tracker, tmp_path):
    """At 20 % loss each way (plus duplicates, reordering, latency) the lockstep flight is bit for bit the clean
    one: the plant record equals the clean flight's and both equal ``quadftc simulate``. (5 % is a milder case of the
    same mechanism: the real-time test below flies it and checks the relay's 5 % statistics.)

    The companion's link timeout is raised: at 20 % loss three heartbeats in a row are lost now and then, and each
    loss and resume costs ~5 s of wall time here; that a lost and resumed lockstep flight stays the same is
    tests/companion/test_companion_flight.py's lost-heartbeats test."""
    flights = {k: _fly_through_relay(tracker, tmp_path, f"loss{k}", LOSSY[k], link_timeout=("--link-timeout", "30"))
               for k in ("0", "20")}
    clean = flights["0"]
    for k, f in flights.items():
        s, rel = f["summary"], f["relay"]
        print(f"loss {k} %: fly {f['fly_wall_s']:.1f} s, flight {s['wall_time_s']:.2f} s wall, relay p2c {rel['p2c']}, "
              f"c2p {rel['c2p']}")
        assert s["completed"] is True and s["flown_s"] == float(MISSION_S)
        a, b = _flown(clean["plant_record"]), _flown(f["plant_record"])
        assert len(a) == len(b) == 1 + 250 * int(MISSION_S) + 1, f"loss {k} %: {len(b)} rows"
        assert a == b, f"loss {k} %: the plant record differs from the clean one"
        compare_with_simulate(f["out"], f["argv"])
    _assert_relay_statistics(flights["20"]["relay"], 0.2)
    assert flights["0"]["relay"]["p2c"]["dropped"] == 0


def _assert_relay_statistics(rel: dict, p_drop: float) -> None:
    for direction in DIRECTIONS:
        c = rel[direction]
        # the states (12 s at 250 Hz) and their answers went through it (in real time, no answer to a lost state)
        assert c["received"] > 0.9 * 250 * int(MISSION_S)
        assert binomial_ok(c["dropped"], c["received"], p_drop)
        assert c["duplicated"] > 0 and c["reordered"] + c["reorder_expired"] > 0


def _tracking(out: Path, ref: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, position, reference position) of a flight directory; ``ref`` replaces the reference (the companion's record
    has no row for a period whose state was lost, the reference is a function of t alone)."""
    t = FlightData.load_csv(out / "flight.csv").table()
    pos = t[:, [COLUMNS.index(k) for k in ("x", "y", "z")]]
    return t[:, 0], pos, t[:, [COLUMNS.index(k) for k in ("x_ref", "y_ref", "z_ref")]] if ref is None else ref


def _rms(e: np.ndarray) -> float:
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e**2)))


@pytest.mark.processes
def test_a_real_time_flight_through_a_5_percent_lossy_link_completes_close_to_the_clean_one(tracker, tmp_path):
    """Real time: a lost state or answer is a period the plant flies on the held command. The flight completes and,
    once the companion flies, tracks as the clean real-time flight does (bounds and figures in docs/relay.md).

    The plant keeps its default 1 s companion-loss timeout. A lost HEARTBEAT announcing the mission costs the
    companion milliseconds (it requests one when the mission's states come without it), not the second up to the
    next heartbeat, which raced that timeout."""
    clean = _fly_through_relay(tracker, tmp_path, "clean", LOSSY["0"], realtime=True, link_timeout=())
    lossy = _fly_through_relay(tracker, tmp_path, "loss5", LOSSY["5"], realtime=True, link_timeout=())
    for f in (clean, lossy):
        s = f["summary"]
        assert s["completed"] is True and s["flown_s"] == float(MISSION_S) and s["clock"] == "real time", s.get("end")
    _assert_relay_statistics(lossy["relay"], 0.05)
    t, pos_c, ref = _tracking(clean["out"])
    t_l, pos_l, _ = _tracking(lossy["out"], ref)
    assert np.array_equal(t, t_l)  # both judged over the same periods
    first = {k: float(f["companion_record"].splitlines()[1].split(b",")[0]) / 1e6 for k, f in (("clean", clean),
                                                                                                ("loss5", lossy))}
    err_c, err_l = np.linalg.norm(pos_c - ref, axis=1), np.linalg.norm(pos_l - ref, axis=1)
    late = t >= 4.0
    figures = {"first_command_s": first, "rms_m": (clean["summary"]["rms_position_error_m"],
                                                   lossy["summary"]["rms_position_error_m"]),
               "max_m": (clean["summary"]["max_position_error_m"], lossy["summary"]["max_position_error_m"]),
               "rms_after_4s_m": (_rms(err_c[late]), _rms(err_l[late])),
               "max_path_difference_after_8s_m": float(np.nanmax(np.linalg.norm(pos_c - pos_l, axis=1)[t >= 8.0]))}
    print("real time through the relay:", figures)
    assert first["clean"] < 0.1 and first["loss5"] < 0.1  # the companion flies from the first periods
    # so the lossy flight's errors are the clean one's, give or take the held periods (measured: within 0.5 mm RMS)
    assert lossy["summary"]["rms_position_error_m"] <= clean["summary"]["rms_position_error_m"] + 0.015
    assert lossy["summary"]["max_position_error_m"] <= clean["summary"]["max_position_error_m"] + 0.05
    # once flying, 5 % loss (~1 period in 20 on the held command) changes the tracking by millimetres (measured
    # +4.5 mm RMS after 4 s, paths 1 cm apart after 8 s)
    assert figures["rms_after_4s_m"][1] <= figures["rms_after_4s_m"][0] + 0.015
    assert figures["max_path_difference_after_8s_m"] <= 0.03
