"""The closed loop in one process, no sockets: the same physics, measurement, controller and verdict code that
the daemons run, stepped in the lockstep order (state k -> command k -> physics over period k)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from quadftc import __version__
from quadftc.lab.flight_data import FlightData
from quadftc.lab.scenario import Scenario
from quadftc.lab.verdict import A_CRASH, new_accumulator, verdict_end, verdict_fields, verdict_row
from quadlaws.controller import O_PHID, O_REF, O_UCMD, O_USAT, O_W2, Controller
from quadlaws.saturation import ActuatorLimits
from quadrotor.esc import esc_sample_into
from quadrotor.physics import Vehicle
from quadrotor.wire import measure, measure_standard_into, motor_command_scaled_into


@dataclass
class FlightResult:
    data: FlightData
    summary: dict[str, Any]


def build_summary(scenario: Scenario, acc: np.ndarray, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    summary: dict[str, Any] = {
        "controller": scenario.controller.law,
        "fault": scenario.fault.as_dict(),
        **verdict_fields(acc, scenario.duration_s),
        "duration_s": scenario.duration_s,
        "version": __version__,
        "settings": scenario.settings(),
    }
    if extra:
        summary.update(extra)
    return summary


def judge(scenario: Scenario, data: FlightData) -> np.ndarray:
    """Replay a recorded flight through the verdict accumulator (used for flights through the stack)."""
    af = scenario.load_airframe()
    lim = ActuatorLimits.paper(af, scenario.controller.filter_tau).vector()
    crit = scenario.criteria.vector()
    acc = new_accumulator()
    flown = np.isfinite(data.u_cmd[:, 0])
    for k in range(len(data.t)):
        if flown[k]:
            verdict_row(acc, data.t[k], data.x[k], data.ref[k], data.u_cmd[k], data.w2_cmd[k], data.w2_cap[k], lim,
                        crit)
        else:
            verdict_end(acc, data.t[k], data.x[k], crit)
        if acc[A_CRASH] != 0.0:
            break
    return acc


@dataclass
class Flight:
    """One flight in-process: the record, the verdict accumulator and the controller as it ended."""

    data: FlightData
    acc: np.ndarray
    controller: Controller
    t_end: float
    wall_s: float


def fly(scenario: Scenario, record: bool = True) -> Flight:
    af = scenario.load_airframe()
    plant_af = scenario.plant_airframe()
    sched = scenario.schedule()
    vehicle = Vehicle(plant_af, scenario.faults, scenario.timing, scenario.criteria, scenario.world)
    ctrl = Controller(af, sched, scenario.controller, dt=scenario.timing.dt)
    crit = scenario.criteria.vector()
    n = scenario.n_steps
    data = FlightData.empty(n + 1)
    acc = new_accumulator()
    xm = np.empty(12)
    scratch = np.empty(12)
    w2_wire = np.empty(4)
    standard = scenario.state_source == "standard"
    period_us = scenario.timing.period_us
    esc_period_us = ctrl.esc_period_us
    esc = np.zeros(5)
    wall0 = time.perf_counter()
    k = 0
    while k < n:
        t = (k * period_us) / 1e6
        # what the plant publishes: its state estimate (the true state unless the world has estimate errors)
        x_est = vehicle.estimate()
        if standard:
            measure_standard_into(x_est, scratch, xm)
        else:
            xm = measure(x_est, scenario.state_source, scenario.home)
        esc_rpm = None
        if esc_period_us > 0 and (k * period_us) % esc_period_us == 0:
            # The plant's ESC_TELEMETRY_1_TO_4, due at multiples of its interval: the applied speeds as rpm.
            esc_sample_into(vehicle.w2_applied, 1.0, esc)
            esc_rpm = esc[0:4]
        out = ctrl.update(t, xm, esc_rpm)
        data.t[k] = t
        data.x[k] = vehicle.x
        w2_cmd = out[O_W2:O_W2 + 4].copy()
        motor_command_scaled_into(w2_cmd, af.w2_max, plant_af.w2_max, w2_wire)
        vehicle.step(w2_wire)
        data.ref[k] = out[O_REF:O_REF + 10]
        data.u_cmd[k] = out[O_UCMD:O_UCMD + 4]
        data.u_sat[k] = out[O_USAT:O_USAT + 4]
        data.w2_cmd[k] = w2_cmd
        data.att_ref[k] = out[O_PHID:O_PHID + 2]
        data.w2[k] = vehicle.w2_applied
        data.w2_cap[k] = vehicle.w2_cap
        verdict_row(acc, t, data.x[k], data.ref[k], data.u_cmd[k], w2_cmd, data.w2_cap[k], ctrl._lim, crit)
        k += 1
        if acc[A_CRASH] != 0.0 or vehicle.crashed:
            break
    t_end = (k * period_us) / 1e6
    data.t[k] = t_end
    data.x[k] = vehicle.x
    verdict_end(acc, t_end, vehicle.x, crit)
    wall = time.perf_counter() - wall0
    data = data.truncated(k + 1)
    return Flight(data if record else data.truncated(0), acc, ctrl, t_end, wall)


def simulate(scenario: Scenario, record: bool = True) -> FlightResult:
    f = fly(scenario, record)
    ctrl = f.controller
    extra: dict[str, Any] = {}
    report = ctrl.aftc_report
    if report is not None:
        extra[ctrl.law.name] = report
    summary = build_summary(scenario, f.acc, {
        **extra,
        "clip_counts": ctrl.clip_counts,
        "wall_time_s": f.wall_s,
        "real_time_factor": f.t_end / f.wall_s if f.wall_s > 0 else None,
        "path": "in-process",
    })
    return FlightResult(f.data, summary)
