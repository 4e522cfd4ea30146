"""A flight's records as a ULog: ``quadftc simulate --ulog`` and ``quadftc export --ulog``.

The topics are the vehicle's own (mavframe.flight_ulog, the writer the plant logs with), sampled from the flight's
rows at PX4's intervals, and the lab knows more of the flight than the vehicle does: the companion's reference and
attitude set-point (``vehicle_attitude_setpoint`` from ``phi_d``, ``theta_d``, ``psi_ref``; the trajectory set-point
the reference, velocity included). What it does not know is logged as NaN (the wind: flight.csv does not hold it),
never made up. Row k of a flight holds the state at t_k and the motors applied over period k; a ULog sample at t_k
shows, as the vehicle's does, the motors of the period just flown (row k - 1).

Time stamps are boot time: mission time plus ``t0_us`` (the flight's ``FLIGHT_T0`` when its tlog has one, so the
ULog lines up with the tlog; 0 for ``simulate``, whose mission time is the only clock).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mavframe.flight_ulog import FlightUlog, Status, VehicleSample
from mavframe.px4_topics import NAV_STATE_BY_SUB_MODE
from quadftc.lab.flight_data import FlightData
from quadrotor.geodetic import Home
from quadrotor.protocol import FAULT_CODE_BY_KIND, PX4_SUB_AUTO_MISSION


@dataclass
class FlightMeta:
    home: Home
    w2_max: float  # the true airframe's (the plant's)
    fault: dict[str, object] = field(default_factory=dict)  # quadrotor.fault.Fault.as_dict()
    t0_us: int = 0  # boot time of mission time 0
    texts: list[tuple[int, int, str]] = field(default_factory=list)  # (boot us, MAV_SEVERITY, text)
    params: list[tuple[str, float, bool]] = field(default_factory=list)  # (name, value, is an integer)
    info: dict[str, str | int] = field(default_factory=dict)


def write_flight_ulog(path: Path, data: FlightData, meta: FlightMeta) -> Path:
    n = len(data.t)
    t_us = np.rint(data.t * 1e6).astype(np.int64)
    start = meta.t0_us + (int(t_us[0]) if n else 0)
    info: dict[str, str | int] = {"sys_name": "quadftc", "ver_hw": "SITL", "sys_os_name": "Linux",
                                  "sys_toolchain": "CPython", "time_ref_utc": 0, **meta.info}
    params = [(name, value, value, integer) for name, value, integer in meta.params]
    u = FlightUlog(path, start, meta.home, meta.w2_max, info, params)
    try:
        _samples(u, data, t_us, meta)
    finally:
        u.close()
    return path


def _samples(u: FlightUlog, data: FlightData, t_us: np.ndarray, meta: FlightMeta) -> None:
    f = meta.fault
    kind = str(f.get("kind", "none"))
    u.fault.motor = int(f.get("motor", 0)) if kind != "none" else 0  # type: ignore[call-overload]
    u.fault.kind = FAULT_CODE_BY_KIND.get(kind, 0)
    u.fault.gamma = float(f.get("gamma", 0.0))  # type: ignore[arg-type]
    u.fault.onset_s = float(f.get("onset_s", 0.0))  # type: ignore[arg-type]
    s = VehicleSample()
    s.wind = np.full(3, np.nan)  # not in the flight's records
    texts = sorted(meta.texts)
    ti = 0
    zeros = np.zeros(4)
    airborne = False
    status = Status(armed=True, nav_state=NAV_STATE_BY_SUB_MODE[PX4_SUB_AUTO_MISSION], armed_time_us=u.start_us,
                    takeoff_time_us=u.start_us)
    for k in range(len(t_us)):
        t = meta.t0_us + int(t_us[k])
        while ti < len(texts) and texts[ti][0] <= t:
            u.text(*texts[ti])
            ti += 1
        x = data.x[k]
        airborne = airborne or x[10] > 0.0
        if status.landed == airborne:
            status = Status(**{**vars(status), "landed": not airborne, "maybe_landed": not airborne})
        u.status(t, status)
        if not u.due(t):
            continue
        s.t_mission_us = int(t_us[k])
        s.x_true = x
        s.w2 = data.w2[k - 1] if k > 0 and np.isfinite(data.w2[k - 1, 0]) else zeros
        s.w2_cap = data.w2_cap[k - 1] if k > 0 and np.isfinite(data.w2_cap[k - 1, 0]) else np.full(4, meta.w2_max)
        r = data.ref[k]
        s.setpoint[:] = (r[0], r[1], r[2], r[3], r[4], r[5], r[9])
        s.attitude_sp[:] = (data.att_ref[k, 0], data.att_ref[k, 1], r[9])
        u.fault.active = u.fault.motor != 0 and t_us[k] >= u.fault.onset_s * 1e6
        u.write(t, s)
    for text in texts[ti:]:
        u.text(*text)


def meta_from_summary(summary: dict[str, object], texts: Iterable[tuple[int, int, str]] = (),
                      params: Iterable[tuple[str, float, bool]] = (), t0_us: int = 0) -> FlightMeta:
    """What a flight directory's summary.json says of the vehicle: home, the true airframe's w2max, the fault."""
    st = summary.get("settings", {})
    assert isinstance(st, dict)
    home = Home(**st["home"]) if "home" in st else Home()
    w2_max = float(st["airframe"]["w2_max"])
    resolved = st.get("mismatch", {}).get("plant_airframe_resolved")
    if resolved:
        w2_max = float(resolved["w2_max"])
    fault = summary.get("fault") or {}
    assert isinstance(fault, dict)
    info: dict[str, str | int] = {}
    if isinstance(summary.get("version"), str):
        info["ver_sw"] = str(summary["version"])
    return FlightMeta(home, w2_max, fault, t0_us, list(texts), list(params), info)
