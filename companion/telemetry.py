"""The companion's MQTT telemetry sample: the state, the reference, the controller's outputs, the fault as the
vehicle's parameters say, the session (armed, flying) and the mission (docs/companion.md lists the fields)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from companion.mission_sync import MissionSync
from companion.session import Session
from companion.state_input import MeasuredState
from companion.stats import LoopStats
from quadlaws.controller import O_PHID, O_REF, O_THETAD, O_UCMD, O_USAT, O_W2, Controller
from quadrotor.fault import FAULT_KIND_BY_CODE, GAMMA_KINDS


def fault_state(f: dict[str, float], t: float) -> dict[str, Any]:
    """The vehicle's fault from its SIM_FAULT_* parameters, and whether it is active at mission time ``t``."""
    motor = int(f.get("SIM_FAULT_MOT", 0))
    kind = FAULT_KIND_BY_CODE.get(int(f.get("SIM_FAULT_KIND", 0)), "hard-over")
    onset = f.get("SIM_FAULT_T")
    gamma = f.get("SIM_FAULT_GAMMA", 0.0)
    return {"known": bool(f), "motor": motor, "kind": kind if motor else "none", "gamma": gamma,
            "onset_s": onset, "active": bool(motor and (gamma > 0 or kind not in GAMMA_KINDS) and onset is not None
                                             and t >= onset)}


def telemetry_sample(st: MeasuredState, output: np.ndarray, ctl: Controller, w2_max: float,
                     fault: dict[str, float], fdi: tuple[int, int], session: Session, mission: MissionSync,
                     stats: LoopStats) -> dict[str, Any]:
    x = st.xm.tolist()
    out = output.tolist()
    ref = out[O_REF:O_REF + 10]
    return {
        "t": st.t, "t_us": st.t_us, "wall_time": time.time(),
        "position": [x[6], x[8], x[10]], "velocity": [x[7], x[9], x[11]],
        "attitude": [x[0], x[2], x[4]], "rates": [x[1], x[3], x[5]],
        "reference": {"position": ref[0:3], "velocity": ref[3:6], "acceleration": ref[6:9], "psi": ref[9],
                      "phi_d": out[O_PHID], "theta_d": out[O_THETAD]},
        "u_cmd": out[O_UCMD:O_UCMD + 4], "u": out[O_USAT:O_USAT + 4],
        "w2": out[O_W2:O_W2 + 4], "w2_normalised": [v / w2_max for v in out[O_W2:O_W2 + 4]],
        "fault": fault_state(fault, st.t),
        "controller": {"law": ctl.config.law, "pid_preset": ctl.config.pid_preset,
                       "reference": ctl.config.reference},
        "fdi": {"motor": fdi[0], "mode": fdi[1]},
        "armed": session.armed, "flying": session.flying,
        "mission": {"current": mission.current[0], "total": mission.current[1],
                    "items": len(mission.items) if mission.items is not None else None},
        "loop": stats.as_dict(max_age_s=1.0),
    }
