"""The companion's control chain, in the order PX4 runs it: reference -> position controllers -> Eq. (4) ->
attitude controllers -> actuator saturation filter -> inverse mixer (Eq. 2) -> normalised motor commands.

The law in the middle is a plug-in (:mod:`quadlaws.law`, :mod:`quadlaws.registry`); the framework around it
(:mod:`quadlaws.law_kernels`) is compiled once per law, and the daemon, the in-process simulation and the batched
sweep all call that, so every path computes the same numbers. :class:`Controller` is the plain object around it,
with one ``update(t, state)`` in the manner of RotorPy.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from quadlaws.cascade import YAW_FOR_INVERSION
from quadlaws.law import Law, LawContext
from quadlaws.law_kernels import (
    C_CLIP_W2,
    C_LAW,
    C_USAT,
    C_W2,
    N_ESC,
    N_OUT,
    O_PHID,
    O_REF,
    O_THETAD,
    O_UCMD,
    O_USAT,
    O_W2,
    control_kernel,
    output_stage,
)
from quadlaws.reference import N_REF, mode_code, reference_at
from quadlaws.registry import canonical, get_law, law_names
from quadlaws.saturation import ActuatorLimits
from quadrotor.airframe import Airframe
from quadrotor.mission import Schedule
from quadrotor.mixer import inverse_mixer_matrix, mixer_matrix
from quadrotor.model import model_params

__all__ = ["C_CLIP_W2", "C_LAW", "C_USAT", "C_W2", "N_ESC", "N_OUT", "O_PHID", "O_REF", "O_THETAD", "O_UCMD",
           "O_USAT", "O_W2", "Controller", "ControllerConfig", "law_names"]


@dataclass(frozen=True)
class ControllerConfig:
    law: str = "cismc"  # a registered law (quadlaws.registry) or path/to/file.py:OBJECT
    pid_preset: str = "per-degree"
    reference: str = "ramp"
    yaw_for_inversion: str = "desired"
    filter_tau: float = 50.0  # 1/s, readings #3
    # Floor on u1 where the x/y channels divide by it, as a fraction of m g (readings #11).
    u1_min_fraction: float = 0.1
    # Floor on cos(phi) cos(theta) where the z channel divides by it (the only other singularity of g, Sec. 3).
    cos_min: float = 0.1
    gains: str | None = None  # path: the chosen law's gains YAML; default its own file
    cismc_gains: str | None = None  # path; default configs/controllers/cismc.yaml (cismc, and aftc's passive law)
    pid_gains: str | None = None  # path; default configs/controllers/pid.yaml
    aftc: str | None = None  # path; default configs/controllers/aftc.yaml

    def __post_init__(self) -> None:
        object.__setattr__(self, "law", canonical(self.law) if isinstance(self.law, str) else self.law)
        get_law(self.law)  # UnknownLawError (a ValueError) lists the registered laws
        if self.yaw_for_inversion not in YAW_FOR_INVERSION:
            raise ValueError(f"yaw for Eq. (4) {self.yaw_for_inversion!r} is not known; allowed: "
                             f"{', '.join(YAW_FOR_INVERSION)}")
        mode_code(self.reference)
        if not 0.0 < self.u1_min_fraction <= 1.0:
            raise ValueError(f"u1_min_fraction {self.u1_min_fraction!r} is out of range; allowed (0, 1]")
        if not 0.0 < self.cos_min <= 1.0:
            raise ValueError(f"cos_min {self.cos_min!r} is out of range; allowed (0, 1]")

    @property
    def law_spec(self) -> Law:
        return get_law(self.law)

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass
class Controller:
    """A controller for one vehicle; ``update`` takes the measured state and returns the output vector.

    The law comes from the registry (``config.law``); its gains are read and packed once, here."""

    airframe: Airframe
    schedule: Schedule
    config: ControllerConfig = field(default_factory=ControllerConfig)
    dt: float = 0.004

    def __post_init__(self) -> None:
        self.law: Law = get_law(self.config.law)
        self.ctx = LawContext(self.airframe, self.config, self.dt)
        self.params = model_params(self.airframe)
        self.limits = ActuatorLimits.paper(self.airframe, self.config.filter_tau)
        self._lim = self.limits.vector()
        self.minv = inverse_mixer_matrix(self.airframe)
        self.mix = mixer_matrix(self.airframe)
        self.gains: Any = self.law.read_gains(self.config.gains, self.ctx)
        self.prm = np.ascontiguousarray(self.law.pack(self.gains, self.ctx), dtype=float)
        self.ref_mode = mode_code(self.config.reference)
        self.set_schedule(self.schedule)
        self.state = np.zeros(C_LAW + self.law.n_state)
        self.out = np.zeros(N_OUT)
        self.esc = np.zeros(N_ESC)
        self.impl: Any = None
        if self.law.python is not None:
            self.impl = self.law.python(self.gains, self.airframe, self.dt)
            self._step = None
        else:
            self._step = control_kernel(self.config.law)

    def set_schedule(self, schedule: Schedule, shift_s: float = 0.0) -> None:
        """Fly ``schedule`` with its times shifted by ``shift_s`` (a mission resumed at an item is a new leg: that
        item's time is the controller time of the resumption)."""
        self.schedule = schedule
        self.shift_s = shift_s
        times = np.ascontiguousarray(schedule.times, dtype=float)
        self._times = times + shift_s if shift_s != 0.0 else times
        self._points = np.ascontiguousarray(schedule.points, dtype=float)
        self._yaws = np.ascontiguousarray(schedule.yaw, dtype=float)
        # one period's set-point (POSITION_TARGET_LOCAL_NED) as a two-point ramp: position at t, velocity to t + 1
        self._sp_times = np.zeros(2)
        self._sp_points = np.zeros((2, 3))
        self._sp_yaws = np.zeros(2)

    def reset(self) -> None:
        self.state[:] = 0.0
        self.out[:] = 0.0
        self.esc[:] = 0.0
        if self.impl is not None:
            self.impl.reset()

    def update(self, t: float, xm: np.ndarray, esc_rpm: np.ndarray | None = None,
               setpoint: tuple[np.ndarray, np.ndarray, float] | None = None) -> np.ndarray:
        """One control period. ``esc_rpm``: the four rpm fields of an ESC_TELEMETRY_1_TO_4 that arrived since the
        last period (quadrotor.esc encodes them), or None when none did. ``setpoint``: (position, velocity, yaw),
        ENU, the vehicle's set-point for this period (a flight mode other than the timed mission), or None: the
        schedule."""
        if esc_rpm is None:
            self.esc[4] = 0.0
        else:
            self.esc[0:4] = esc_rpm
            self.esc[4] = 1.0
        times, points, yaws, mode = self._times, self._points, self._yaws, self.ref_mode
        if setpoint is not None:
            pos, vel, yaw = setpoint
            times, points, yaws, mode = self._sp_times, self._sp_points, self._sp_yaws, 0
            times[0], times[1] = t, t + 1.0
            points[0] = pos
            points[1] = pos + vel
            yaws[0] = yaws[1] = yaw
        if self._step is not None:
            self._step(t, xm, times, points, yaws, mode, self.prm, self.params, self._lim,
                       self.minv, self.mix, self.airframe.w2_max, self.dt, self.esc, self.state, self.out)
            return self.out
        out = self.out
        ref = out[O_REF:O_REF + N_REF]
        reference_at(t, times, points, yaws, mode, ref)
        out[O_UCMD:O_UCMD + 4] = self.impl.update(t, xm, ref)
        att = getattr(self.impl, "attitude_reference", None)  # (phi_d, theta_d), for the records, if it has them
        if att is not None:
            out[O_PHID:O_PHID + 2] = att
        output_stage(self.state, out, self._lim, self.minv, self.mix, self.airframe.w2_max, self.dt,
                     self.law.output == "w2")
        return out

    @property
    def law_state(self) -> np.ndarray:
        return self.state[C_LAW:]

    @property
    def esc_period_us(self) -> int:
        """The ESC telemetry period the law reads (0: it reads none), in whole control periods."""
        if self.law.esc_period_us is None:
            return 0
        return int(self.law.esc_period_us(self.gains, round(self.dt * 1e6)))

    @property
    def aftc_status(self) -> tuple[int, int]:
        """(detected motor 1-4 or 0, mode 0 passive / 1 reallocated / 2 relaxed yaw) of a fault-aware law: cheap to
        poll every period, so a daemon can announce a change (MQTT event, STATUSTEXT) with :attr:`aftc_report`."""
        if self.law.status is None:
            return 0, 0
        return self.law.status(self.law_state)

    @property
    def aftc_report(self) -> dict[str, object] | None:
        """The law's findings (fault detection and reconfiguration for aftc), or None."""
        if self.law.report is None:
            return None
        return self.law.report(self.law_state, self.gains, self.ctx)

    @property
    def w2_normalised(self) -> np.ndarray:
        return self.out[O_W2:O_W2 + 4] / self.airframe.w2_max

    @property
    def clip_counts(self) -> dict[str, int]:
        counts = {name: int(self.state[C_LAW + i]) for name, i in self.law.counters.items()}
        counts["motor_range"] = int(self.state[C_CLIP_W2])
        return counts
