"""The command lines of the two processes of a flight through the stack: the same scenario words as ``quadftc
simulate`` takes, as ``sitl_plant`` and ``companion`` flags (the plant flies the true airframe and the world, the
companion knows the nominal airframe), and a free loopback port to give them."""

from __future__ import annotations

import random
import socket
from pathlib import Path

from quadftc.lab.scenario import Scenario
from quadrotor.world_flags import world_argv


def _ephemeral_range() -> tuple[int, int]:
    try:
        lo, hi = (int(v) for v in Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split())
        return lo, hi
    except (OSError, ValueError):
        return 32768, 60999  # Linux's default


def free_udp_port() -> int:
    """A loopback UDP port free now, for the companion to listen on, chosen below the kernel's ephemeral range.

    A port from bind(0) is itself ephemeral: released, it can be handed to any socket that sends before binding
    (the plant's own ``udpout`` links start that way), and a run once lost its companion to "Address already in
    use". The kernel never hands out a port below the range by itself."""
    lo, _ = _ephemeral_range()
    rng = random.Random()
    for _ in range(200):
        port = rng.randrange(max(1024, lo - 12000), lo)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # the low ports are all taken: the kernel's choice
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _num(v: float) -> str:
    return repr(float(v))


def plant_args(sc: Scenario, gcs_port: int, companion_port: int, out: Path, realtime: bool,
               log_level: str, signing_key: str | None = None, ulog: bool = True) -> list[str]:
    h = sc.home
    # the plant flies the true airframe; the companion keeps the nominal one
    plant_airframe = sc.mismatch.plant_airframe or sc.airframe
    if Path(plant_airframe).suffix:
        plant_airframe = str(Path(plant_airframe).resolve())
    a = [f"--airframe={plant_airframe}", f"--gcs=udpout:127.0.0.1:{gcs_port}",
         f"--companion=udpout:127.0.0.1:{companion_port}", f"--state-rate={_num(sc.timing.control_rate_hz)}",
         f"--physics-rate={_num(sc.timing.physics_rate_hz)}", f"--home={_num(h.lat_deg)},{_num(h.lon_deg)},"
         f"{_num(h.alt_m)}", f"--record={out / 'plant.csv'}", f"--tlog={out / 'plant.tlog'}",
         f"--ulog={out / 'flight.ulg'}" if ulog else "--no-log",
         f"--stats={out / 'plant-stats.json'}", f"--log-level={log_level}", "--realtime" if realtime else "--lockstep",
         "--speed-factor=0"]
    f = sc.fault
    if f.active_kind != "none":
        a += [f"--fault-motor={f.motor}", f"--gamma={_num(f.gamma)}", f"--fault-time={_num(f.onset_s)}",
              f"--fault-kind={f.kind}", f"--fault-ramp={_num(f.ramp_s)}", f"--fault-level={_num(f.level)}"]
    if signing_key is not None:
        a.append(f"--companion-signing-key={signing_key}")
    return a + world_argv(sc.world, sc.mismatch, sc.extra_faults)


def companion_args(sc: Scenario, port: int, out: Path, mqtt: str | None, log_level: str,
                   signing_key: str | None = None) -> list[str]:
    c = sc.controller
    h = sc.home
    a = [f"--connect=udpin:127.0.0.1:{port}", f"--controller={c.law}", f"--pid-preset={c.pid_preset}",
         f"--reference={c.reference}", f"--yaw-inversion={c.yaw_for_inversion}", f"--filter-tau={_num(c.filter_tau)}",
         f"--airframe={sc.airframe}", f"--state-source={sc.state_source}", f"--rate={_num(sc.timing.control_rate_hz)}",
         f"--home={_num(h.lat_deg)},{_num(h.lon_deg)},{_num(h.alt_m)}", f"--record={out / 'companion.csv'}",
         f"--stats={out / 'companion-stats.json'}", f"--log-level={log_level}"]
    gains = c.gains or {"cismc": c.cismc_gains, "pid": c.pid_gains}.get(c.law)
    if gains:
        a.append(f"--gains={Path(gains).resolve()}")  # the companion may run in another directory
    if c.aftc:
        a.append(f"--aftc-config={Path(c.aftc).resolve()}")  # the companion may run in another directory
    if mqtt:
        a.append(f"--mqtt={mqtt}")
    if signing_key is not None:
        a.append(f"--signing-key={signing_key}")
    return a
