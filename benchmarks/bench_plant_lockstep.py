"""Lockstep throughput of the plant process against a trivial echo peer (the cost of the plant alone).

The echo peer answers each state datagram with a pre-packed hover ``HIL_ACTUATOR_CONTROLS`` carrying the state's
time_usec, reading the time straight from the frame, so nearly all the time measured is the plant's: receive,
parse, step the physics (RK4, 4 substeps), encode and send the state triple, telemetry to the GCS link. Also
times the per-period pieces in-process.

    .venv/bin/python benchmarks/bench_plant_lockstep.py [--periods 20000] [--record]
"""

from __future__ import annotations

import argparse
import os
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ["MAVLINK20"] = "1"
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from mavframe.dialect import mavlink as M  # noqa: E402, N812
from quadrotor.airframe import load_airframe  # noqa: E402
from quadrotor.geodetic import Home  # noqa: E402
from quadrotor.mission import items_from_points  # noqa: E402
from quadrotor.physics import Vehicle  # noqa: E402
from sitl_plant.framing import FramePacker, parse_hil_actuator_controls  # noqa: E402
from sitl_plant.links import Link  # noqa: E402
from sitl_plant.lockstep import StatePacker  # noqa: E402

HSQ_ID = struct.pack("<I", M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION)[:3]


def _sock() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def _recv_msg(s: socket.socket, mav, kind: str, timeout: float = 10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        s.settimeout(end - time.monotonic())
        data, addr = s.recvfrom(65535)
        for m in mav.parse_buffer(data) or []:
            if m.get_type() == kind:
                return m, addr
    raise TimeoutError(kind)


def _cpu_s(pid: int) -> float:
    """user + system CPU seconds of a process (Linux /proc)."""
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def run_process(periods: int, record: bool, extra: tuple[str, ...] = ("--no-log",)) -> dict[str, float]:
    """``extra``: more plant flags; by default no ULog (benchmarks/bench_ulog.py measures its cost)."""
    gcs, comp = _sock(), _sock()
    tmp = Path(tempfile.mkdtemp())
    args = [sys.executable, "-m", "sitl_plant", "--speed-factor", "0",
            "--gcs", f"udpout:127.0.0.1:{gcs.getsockname()[1]}",
            "--companion", f"udpout:127.0.0.1:{comp.getsockname()[1]}", "--log-level", "WARNING", *extra]
    if record:
        args += ["--record", str(tmp / "rec.csv")]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    if os.environ.get("BENCH_PROFILE"):
        args[1:3] = ["-m", "cProfile", "-o", os.environ["BENCH_PROFILE"], "-m", "sitl_plant"]
    proc = subprocess.Popen(args, env=env, cwd=tmp)
    try:
        gmav = M.MAVLink(None, 255, 190)
        _, plant_gcs = _recv_msg(gcs, gmav, "HEARTBEAT", 30.0)

        def send(msg):
            gcs.sendto(msg.pack(gmav), plant_gcs)
            gmav.seq = (gmav.seq + 1) & 0xFF

        items = items_from_points([(0.0, 0, 0, 2.0), (1e6, 0, 0, 2.0)], Home())
        send(M.MAVLink_mission_count_message(1, 1, len(items), 0))
        while True:
            m, _ = _recv_msg(gcs, gmav, "MISSION_REQUEST_INT")
            it = items[m.seq]
            send(M.MAVLink_mission_item_int_message(1, 1, it.seq, it.frame, it.command, 0, 1, it.param1, it.param2,
                                                    it.param3, it.param4, it.x, it.y, it.z, 0))
            if m.seq == len(items) - 1:
                break
        for cmd in ((400, 1.0), (300, 0.0)):
            send(M.MAVLink_command_long_message(1, 1, cmd[0], 0, cmd[1], 0, 0, 0, 0, 0, 0))
            _recv_msg(gcs, gmav, "COMMAND_ACK")
        af = load_airframe("paper")
        u = af.hover_w2 / af.w2_max * 1.02
        packer = FramePacker(M.MAVLink_hil_actuator_controls_message, 1, 196)
        comp.settimeout(5.0)
        seq = 0
        t_start = None
        done = 0
        while done < periods:
            data, addr = comp.recvfrom(65535)
            if data[7:10] != HSQ_ID:
                continue
            t_us = struct.unpack_from("<Q", data, 10)[0]
            if t_start is None:
                t_start = time.perf_counter()
                cpu0 = _cpu_s(proc.pid)
            comp.sendto(packer.frame(seq, t_us, 0, u, u, u, u, *([0.0] * 12), 128), addr)
            seq = (seq + 1) & 0xFF
            done += 1
        wall = time.perf_counter() - t_start
        cpu = _cpu_s(proc.pid) - cpu0
        return {"periods": periods, "wall_s": wall, "datagrams_per_s": periods / wall,
                "x_real_time": periods * 0.004 / wall, "cpu_us_per_period": cpu / periods * 1e6,
                "load": os.getloadavg()[0]}
    finally:
        proc.send_signal(2)  # SIGINT: a clean stop (and the profile, if any, is written)
        proc.wait(10)
        gcs.close()
        comp.close()


def time_pieces(n: int = 20000) -> dict[str, float]:
    af = load_airframe("paper")
    v = Vehicle(af)
    v.reset()
    link = Link("bench", "udpout:127.0.0.1:9", 1, 1, 1)
    sp = StatePacker(link, 1, 1, Home())
    cmd = np.full(4, af.hover_w2 * 1.02)
    ctl = FramePacker(M.MAVLink_hil_actuator_controls_message, 1, 196).frame(0, 4000, 0, *([0.5] * 16), 128)
    out = {}
    for name, fn in (("vehicle.step", lambda: v.step(cmd)),
                     ("state triple pack", lambda: sp.datagram(v.t_us, v.x)),
                     ("HIL_ACTUATOR_CONTROLS parse", lambda: parse_hil_actuator_controls(ctl)),
                     ("pymavlink parse of the same", lambda: link.mav.parse_buffer(ctl))):
        fn()
        t = time.perf_counter()
        for _ in range(n):
            fn()
        out[name] = (time.perf_counter() - t) / n * 1e6
    link.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=20000)
    ap.add_argument("--record", action="store_true", help="also write the truth record")
    a = ap.parse_args()
    for name, us in time_pieces().items():
        print(f"{name:32s} {us:8.2f} us")
    r = run_process(a.periods, a.record)
    print(f"lockstep through the plant process ({'with' if a.record else 'without'} --record): "
          f"{r['datagrams_per_s']:.0f} state datagrams/s = {r['x_real_time']:.1f}x real time "
          f"({r['periods']} periods in {r['wall_s']:.2f} s); plant CPU {r['cpu_us_per_period']:.0f} us/period "
          f"(= {4000 / r['cpu_us_per_period']:.0f}x real time if it had a core to itself); load average "
          f"{r['load']:.1f} on {os.cpu_count()} CPUs")


if __name__ == "__main__":
    main()
