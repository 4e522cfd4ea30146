"""Companion loop benchmark: compute time per control step, and the lockstep real-time factor through the processes.

    .venv/bin/python benchmarks/bench_companion_loop.py [--sim-time 42] [--mqtt] [--state-source standard|hil]
        [--signing]

1. In-process, no sockets: the time of one ``Controller.update`` (the control chain) and of the companion's whole
   per-state path (decode the plant's state datagram, lockstep rules, controller, pack HIL_ACTUATOR_CONTROLS), over
   a flight of the square; median and p99. The path runs twice in the same loop: through the hand-written codecs
   the daemon uses (mavframe) and, as the baseline, through pymavlink's ``parse_buffer`` and ``pack``.
2. Through the processes: ``python -m sitl_plant`` and ``python -m companion`` on loopback UDP in lockstep, a
   ground station uploads the square, arms and starts; the real-time factor is mission time / wall time from
   MISSION_START until the ground sees ``--sim-time`` of mission time. The companion's own loop statistics
   (compute per step inside the daemon, answers later than one period) come from its ``--stats`` file.
3. With ``--mqtt``: a Mosquitto on a free port, the companion publishing telemetry (20 Hz asked), a subscriber
   counting what arrives during the flight.
4. With ``--signing``: the flight through the processes with MAVLink 2 signing on the companion link (the plant's
   ``--companion-signing-key``, the companion's ``--signing-key``). Step 1 always times the signed per-state path
   too (verify the three signatures, sign the answer).
5. With ``--outage S``: two real-time flights of S seconds with MQTT, one with the broker killed at S/3 and
   restarted at 2S/3; the companion's missed deadlines and latencies of both, side by side.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ["MAVLINK20"] = "1"
REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests" / "companion")]

import numpy as np  # noqa: E402

from companion.lockstep import LockstepResponder  # noqa: E402
from companion.state_input import STATE_MESSAGES, StateAssembler  # noqa: E402
from companion.stats import LoopStats  # noqa: E402
from mavframe import FrameDecoder, FramePacker  # noqa: E402
from mavframe.dialect import LOCKSTEP_FLAG, mavlink  # noqa: E402
from quadlaws.controller import Controller, ControllerConfig  # noqa: E402
from quadrotor.airframe import load_airframe  # noqa: E402
from quadrotor.geodetic import Home  # noqa: E402
from quadrotor.mission import schedule_from_items  # noqa: E402
from quadrotor.physics import Vehicle  # noqa: E402
from sitl_plant.links import Link  # noqa: E402
from sitl_plant.lockstep import StatePacker  # noqa: E402

os.environ["PX4_SIM_SPEED_FACTOR"] = "0"  # the plants it starts: lockstep as fast as possible


def in_process(law: str, steps: int) -> dict[str, float]:
    from companion_stack import square_items

    home = Home()
    af = load_airframe("paper")
    sched = schedule_from_items(square_items(home), home)
    ctl = Controller(af, sched, ControllerConfig(law=law), dt=0.004)
    responder = LockstepResponder(Controller(af, sched, ControllerConfig(law=law), dt=0.004), LoopStats(0.004))
    baseline = LockstepResponder(Controller(af, sched, ControllerConfig(law=law), dt=0.004), LoopStats(0.004))
    asm, asm_base = StateAssembler("standard", home), StateAssembler("standard", home)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    decoder = FrameDecoder(STATE_MESSAGES)
    packer = FramePacker(mavlink.MAVLink_hil_actuator_controls_message, 1, 191)
    plant_link = Link("bench", "udpout:127.0.0.1:9", 1, 1, 1)
    state_packer = StatePacker(plant_link, 1, 1, home)
    key = bytes(32)
    signed_link = Link("bench-signed", "udpout:127.0.0.1:9", 1, 1, 1, key=key)
    signed_packer = StatePacker(signed_link, 1, 1, home)
    signed_rx = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    sg = signed_rx.signing
    sg.secret_key, sg.sign_outgoing, sg.timestamp = key, True, signed_link.mav.signing.timestamp
    signed = LockstepResponder(Controller(af, sched, ControllerConfig(law=law), dt=0.004), LoopStats(0.004))
    asm_signed = StateAssembler("standard", home)
    v = Vehicle(af)
    ctl_t, path_t, base_t, sig_t = np.empty(steps), np.empty(steps), np.empty(steps), np.empty(steps)
    for k in range(steps):
        dgram = state_packer.datagram(k * 4000, v.x)
        sdgram = signed_packer.datagram(k * 4000, v.x)
        ts = time.perf_counter()
        for f in decoder.decode(sdgram, sg):
            if (ss := asm_signed.feed_wire(f.msgid, f.values)) is not None:
                controls, mode = signed.answer(ss, True)
                packer.signed_frame(sg, k & 255, ss.t_us, LOCKSTEP_FLAG, *controls, mode)
        sig_t[k] = time.perf_counter() - ts
        t0 = time.perf_counter()
        for f in decoder.decode(dgram):
            if (st := asm.feed_wire(f.msgid, f.values)) is not None:
                controls, mode = responder.answer(st, True)
                packer.frame(k & 255, st.t_us, LOCKSTEP_FLAG, *controls, mode)
        t1 = time.perf_counter()
        for m in mav.parse_buffer(dgram):
            if (sb := asm_base.feed(m)) is not None:
                cb, mb = baseline.answer(sb, True)
                mavlink.MAVLink_hil_actuator_controls_message(sb.t_us, cb, mb, LOCKSTEP_FLAG).pack(mav)
        t2 = time.perf_counter()
        out = ctl.update(st.t, st.xm)
        t3 = time.perf_counter()
        path_t[k], base_t[k], ctl_t[k] = t1 - t0, t2 - t1, t3 - t2
        v.step(out[8:12])
    plant_link.close()
    signed_link.close()
    skip = min(100, steps // 10)  # the first calls load the compiled kernels
    c, p, b, sp = ctl_t[skip:] * 1e6, path_t[skip:] * 1e6, base_t[skip:] * 1e6, sig_t[skip:] * 1e6
    return {"controller_update_median_us": float(np.median(c)), "controller_update_p99_us": float(np.percentile(c, 99)),
            "per_state_path_median_us": float(np.median(p)), "per_state_path_p99_us": float(np.percentile(p, 99)),
            "signed_per_state_path_median_us": float(np.median(sp)),
            "signed_per_state_path_p99_us": float(np.percentile(sp, 99)),
            "baseline_pymavlink_path_median_us": float(np.median(b)),
            "baseline_pymavlink_path_p99_us": float(np.percentile(b, 99)),
            "ratio_baseline_over_fast_median": float(np.median(b) / np.median(p))}


def through_processes(sim_time: float, source: str, use_mqtt: bool, signing: bool = False) -> dict[str, object]:
    from companion_stack import Processes, Subscriber, free_tcp_port, start_flight

    with tempfile.TemporaryDirectory() as tmp:
        procs = Processes(Path(tmp))
        sub = None
        try:
            args: tuple[str, ...] = ("--state-source", source)
            if use_mqtt:
                port = free_tcp_port()
                procs.mosquitto(port)
                sub = Subscriber(port)
                args += ("--mqtt", f"mqtt://127.0.0.1:{port}")
            plant_args: tuple[str, ...] = ()
            if signing:
                args += ("--signing-key", "bench passphrase")
                plant_args = ("--companion-signing-key", "bench passphrase")
            f = start_flight(procs, companion_args=args, plant_args=plant_args)
            try:
                t0 = time.monotonic()
                f.start_mission()
                f.fly_until(sim_time, timeout=600.0)
                wall = time.monotonic() - t0
                f.finish()
            finally:
                f.gcs.close()
            stats = json.loads(f.stats_path.read_text())
            result: dict[str, object] = {"signing": signing, "sim_time_s": sim_time, "wall_s": wall,
                                         "real_time_factor": sim_time / wall,
                                         "companion_loop": stats["loop"]}
            if sub is not None:
                times = [t for t, _ in sub.of("/telemetry") if t0 <= t <= t0 + wall]
                span = times[-1] - times[0] if len(times) > 1 else float("nan")
                result["telemetry"] = {"messages": len(times), "window_s": span,
                                       "rate_hz": (len(times) - 1) / span if len(times) > 1 else 0.0,
                                       "asked_hz": 20.0}
            return result
        finally:
            if sub is not None:
                sub.close()
            procs.close()


def broker_outage_in_real_time(sim_time: float) -> dict[str, object]:
    """A real-time flight (deadlines are real there) with MQTT; the broker is killed at 1/3 of the flight and
    restarted at 2/3. Returns the companion's loop statistics for it and for the same flight with no outage."""
    from companion_stack import Processes, free_tcp_port, start_flight

    out: dict[str, object] = {}
    for label, outage in (("no_outage", False), ("broker_killed_and_restarted", True)):
        with tempfile.TemporaryDirectory() as tmp:
            procs = Processes(Path(tmp))
            try:
                port = free_tcp_port()
                broker = procs.mosquitto(port)
                f = start_flight(procs, companion_args=("--mqtt", f"mqtt://127.0.0.1:{port}"),
                                 plant_args=("--realtime",))
                try:
                    f.start_mission()
                    f.fly_until(sim_time / 3, timeout=sim_time * 3)
                    if outage:
                        broker.kill()
                    f.fly_until(2 * sim_time / 3, timeout=sim_time * 3)
                    if outage:
                        procs.mosquitto(port)
                    f.fly_until(sim_time, timeout=sim_time * 3)
                    f.finish()
                finally:
                    f.gcs.close()
                stats = json.loads(f.stats_path.read_text())
                out[label] = {"loop": stats["loop"], "mqtt": stats["mqtt"]}
            finally:
                procs.close()
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sim-time", type=float, default=42.0, help="mission seconds to fly through the processes [42]")
    p.add_argument("--steps", type=int, default=15000, help="in-process control steps [15000 = 60 s]")
    p.add_argument("--controller", default="cismc", choices=("cismc", "pid"))
    p.add_argument("--state-source", default="standard", choices=("standard", "hil"))
    p.add_argument("--mqtt", action="store_true", help="also measure the telemetry rate through a Mosquitto")
    p.add_argument("--signing", action="store_true", help="sign the companion link in the flight through the processes")
    p.add_argument("--outage", type=float, default=0.0, metavar="S",
                   help="also fly S seconds in real time twice, with and without a broker outage, and compare the "
                        "missed deadlines [off]")
    a = p.parse_args()
    report: dict[str, object] = {"in_process": in_process(a.controller, a.steps),
                                 "lockstep_two_processes": through_processes(a.sim_time, a.state_source, a.mqtt,
                                                                             a.signing)}
    if a.outage > 0:
        report["real_time_broker_outage"] = broker_outage_in_real_time(a.outage)
    report.update({"cpus": os.cpu_count(), "load_average": os.getloadavg()})
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
