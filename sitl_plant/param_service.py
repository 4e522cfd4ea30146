"""The parameter protocol (PARAM_REQUEST_LIST / _READ / PARAM_SET, integers byte-wise as PX4) and the fault model
the SIM_FAULT_* parameters describe: applied to the vehicle when they change, its onset announced once."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from mavframe import param_value as param_wire
from mavframe.dialect import mavlink as mav
from quadrotor.fault import Fault
from quadrotor.physics import Vehicle
from quadrotor.protocol import VehicleEvent
from sitl_plant.links import Address, Link
from sitl_plant.params import ALL_MOTORS, PARAM_DEFS, ParamError, Params

INTEGER_PARAMS = {d.name: d.integer for d in PARAM_DEFS}
FAULT_PARAMS = ("SIM_FAULT_KIND", "SIM_FAULT_GAMMA", "SIM_FAULT_LEVEL", "SIM_FAULT_RAMP", "SIM_FAULT_T",
                "SIM_FAULT_MOT")

Say = Callable[..., None]  # a STATUSTEXT to every link: (severity, text, event=...)


class FaultMonitor:
    """The SIM_FAULT_* fault on the vehicle (beside the command line's --fault extras), and its announcements."""

    def __init__(self, params: Params, vehicle: Vehicle, extra: tuple[Fault, ...], say: Say) -> None:
        self.params, self.vehicle, self.extra, self.say = params, vehicle, extra, say
        self.reported = False  # the onset was announced (SYS_STATUS CRITICAL from then)

    def apply(self) -> None:
        faults = self.params.faults()
        was = self.vehicle.faults[:-len(self.extra) or None]
        self.vehicle.set_fault((*faults, *self.extra))
        if self.reported and faults[0].active_kind == "none":
            self.reported = False
            self.say(mav.MAV_SEVERITY_NOTICE, f"fault: cleared at t={self.vehicle.t_us * 1e-6:.3f}",
                     event=VehicleEvent.FAULT_CLEARED)
        elif self.reported and faults != was:
            self.reported = False  # a different fault: announce it when it acts

    def check_onset(self, t0_us: int, period_us: int, substeps: int) -> None:
        """Before the period from ``t0_us``: announce the fault if it acts within it."""
        f = self.vehicle.faults[0]
        if self.reported or f.active_kind == "none":
            return
        onset_us = round(f.onset_s * 1e6)
        if t0_us + period_us - period_us // substeps >= onset_us:  # its last substep
            self.reported = True
            t = max(onset_us, t0_us) * 1e-6
            which = "all" if int(self.params["SIM_FAULT_MOT"]) == ALL_MOTORS else str(f.motor)
            self.say(mav.MAV_SEVERITY_CRITICAL, f"fault: motor {which} {f.kind} gamma {f.gamma:g} active at t={t:.3f}",
                     event=VehicleEvent.FAULT_ONSET)


class ParamService:
    def __init__(self, params: Params, ids: tuple[int, int], links: list[Link],
                 refuse: Callable[[str, Link, Address], None], faults: FaultMonitor, vehicle: Vehicle) -> None:
        self.params, self.ids, self.links, self.refuse = params, ids, links, refuse
        self.faults, self.vehicle = faults, vehicle
        self.changed: Callable[[tuple[str, ...]], None] | None = None  # told each change (the flight log)

    def value(self, name: str) -> Any:
        names = self.params.names()
        ptype = param_wire.INT32 if INTEGER_PARAMS[name] else param_wire.REAL32  # as PX4: integers byte-wise
        return mav.MAVLink_param_value_message(name.encode(), param_wire.encode(float(np.float32(self.params[name])),
                                                                                ptype),
                                               ptype, len(names), names.index(name))

    def announce(self, names: tuple[str, ...]) -> None:
        if self.changed is not None:
            self.changed(names)
        for name in names:
            for lk in self.links:
                lk.send(self.value(name))

    def fault_changed(self) -> None:
        """The SIM_FAULT_* parameters were changed (MAV_CMD_INJECT_FAILURE): apply them and announce each on every
        link, as a PARAM_SET of them is."""
        self.faults.apply()
        self.announce(FAULT_PARAMS)

    def handle(self, m: Any, link: Link, addr: Address) -> None:
        t = m.get_type()
        if m.target_system not in (0, self.ids[0]) or m.target_component not in (0, self.ids[1]):
            return
        names = self.params.names()
        if t == "PARAM_REQUEST_LIST":
            for n in names:
                link.send(self.value(n), addr)
            return
        pid = m.param_id if isinstance(m.param_id, str) else m.param_id.decode("ascii", "replace")
        pid = pid.rstrip("\x00")
        if t == "PARAM_REQUEST_READ":
            if 0 <= m.param_index < len(names):
                link.send(self.value(names[m.param_index]), addr)
            elif m.param_index == -1 and pid in names:
                link.send(self.value(pid), addr)
            return
        # PARAM_SET
        if pid not in names:
            self.refuse(f"param: {pid!r} is not a parameter of this vehicle", link, addr)
            return
        try:
            if m.param_type != param_wire.REAL32 and not INTEGER_PARAMS[pid]:
                # an integer type for a float parameter: PX4 refuses the mismatch (REAL32 is taken for any)
                raise ParamError(f"{pid} is a float parameter; set it as MAV_PARAM_TYPE_REAL32, not type "
                                 f"{m.param_type}")
            self.params.set(pid, param_wire.decode(m.param_value, m.param_type))
        except ParamError as e:
            self.refuse(f"param: {e}", link, addr)
            link.send(self.value(pid), addr)
            return
        if pid.startswith("SIM_FAULT_"):
            self.faults.apply()
        if pid.startswith("SIM_WIND_"):
            v = self.vehicle
            v.set_world(replace(v.world, wind=self.params.wind(v.world.wind)))
        self.announce((pid,))
