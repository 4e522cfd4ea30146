"""The vehicle's physics: fixed-step RK4 of Eq. (3) with the motors held over each control period.

One control period (default 4 ms, 250 Hz) is ``n_sub`` physics substeps (default 1 ms, 1 kHz). At each substep
the motor limits and the fault give the applied w^2, the mixer of Eq. (2) gives u, Omega_r the gyroscopic term,
and RK4 advances the state. Before take-off the vehicle rests on the ground (readings #15): it cannot sink below
z = 0, slide or turn, nor slide or turn while its legs are still on it (within GROUND_CONTACT_M). Mission time is
kept in integer microseconds so that every path computes the same times.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from quadrotor.airframe import Airframe
from quadrotor.crash import CRASH_REASONS, CrashCriteria, physical_crash
from quadrotor.estimate import N_ESTIMATE, N_ESTIMATE_STATE, estimate_into
from quadrotor.fault import Fault, apply_motor_limits, fault_vector
from quadrotor.jit import borrowing_kernel, inline_kernel, kernel
from quadrotor.mixer import apply4, mixer_matrix, rotor_imbalance
from quadrotor.model import N_STATE, derivatives, model_params
from quadrotor.motors import MP_ON, N_MOTOR, motor_lag
from quadrotor.wind import N_WIND, N_WIND_STATE, wind_step
from quadrotor.world import (
    N_WORLD,
    WS_AIR,
    WS_EST,
    WS_OMEGA,
    WS_WIND,
    WV_EST,
    WV_MOTOR,
    WV_SEED,
    WV_WIND,
    World,
    new_world_state,
)

TAKEOFF_HEIGHT_M = 0.1  # readings #14: "after take-off (first z > 0.1 m)"
# Before take-off the vehicle stands on its legs while below this height: it may rise and tilt, not slide or turn.
# A controller that holds it at z = 0 before a mission's first climb commands a thrust that balances the weight to
# the last bits, which leaves it ~1e-9 m up; by z <= 0 alone the ground would not hold it there, and a fault's yaw
# torque would spin it up where it stands. A real lift-off passes a micrometre within its first substep.
GROUND_CONTACT_M = 1e-6
# Vehicle status vector: [taken_off, crash_code, crash_time_us]
S_TAKEN_OFF, S_CRASH, S_CRASH_US = range(3)


@dataclass(frozen=True)
class Timing:
    """Control period and physics substeps (readings #5: 250 Hz control, 1 kHz RK4 by default)."""

    control_rate_hz: float = 250.0
    physics_rate_hz: float = 1000.0

    def __post_init__(self) -> None:
        if not 1.0 <= self.control_rate_hz <= 10000.0:
            raise ValueError(f"control rate {self.control_rate_hz!r} Hz is out of range; allowed [1, 10000]")
        period_us = 1e6 / self.control_rate_hz
        if abs(period_us - round(period_us)) > 1e-9:
            raise ValueError(f"control rate {self.control_rate_hz!r} Hz gives a period of {period_us} us; "
                             "it must be a whole number of microseconds (e.g. 100, 200, 250, 400, 500, 1000 Hz)")
        ratio = self.physics_rate_hz / self.control_rate_hz
        if ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"physics rate {self.physics_rate_hz!r} Hz must be a whole multiple of the control "
                             f"rate {self.control_rate_hz!r} Hz")

    @property
    def period_us(self) -> int:
        return round(1e6 / self.control_rate_hz)

    @property
    def substeps(self) -> int:
        return round(self.physics_rate_hz / self.control_rate_hz)

    @property
    def dt(self) -> float:
        return self.period_us * 1e-6


@inline_kernel
def _rk4_substep(x: np.ndarray, u: np.ndarray, omega_r: float, p: np.ndarray, air: np.ndarray, h: float,
                 k: np.ndarray) -> None:
    n = x.shape[0]
    derivatives(x, u, omega_r, p, air, k[0])
    for j in range(n):
        k[4, j] = x[j] + 0.5 * h * k[0, j]
    derivatives(k[4], u, omega_r, p, air, k[1])
    for j in range(n):
        k[4, j] = x[j] + 0.5 * h * k[1, j]
    derivatives(k[4], u, omega_r, p, air, k[2])
    for j in range(n):
        k[4, j] = x[j] + h * k[2, j]
    derivatives(k[4], u, omega_r, p, air, k[3])
    for j in range(n):
        x[j] = x[j] + (h / 6.0) * (k[0, j] + 2.0 * k[1, j] + 2.0 * k[2, j] + k[3, j])


@borrowing_kernel
def advance_world(x: np.ndarray, w2_cmd: np.ndarray, t0_us: float, period_us: float, n_sub: int, p: np.ndarray,
                  mix: np.ndarray, w2_max: float, fault: np.ndarray, crit: np.ndarray, status: np.ndarray,
                  w2_applied: np.ndarray, w2_cap: np.ndarray, k: np.ndarray, wv: np.ndarray,
                  wst: np.ndarray) -> None:
    """Advance one vehicle by one control period from mission time ``t0_us`` with motors ``w2_cmd`` held, in the
    world ``wv`` / ``wst`` (quadrotor.world: wind over the period, motor dynamics per substep). Call once per
    control period, in order: the turbulence and the rotor speeds carry over.

    ``status`` carries take-off and crash across calls; a crashed vehicle is frozen where it crashed.
    ``w2_applied`` / ``w2_cap`` receive the last substep's applied squared speeds and caps. ``k`` is (6, 12)
    scratch, so nothing is allocated per step.
    """
    if status[S_CRASH] != 0.0:
        return
    step = int(t0_us) // int(period_us)  # whole microseconds: exact, and no fmod per period
    air = wst[WS_AIR:WS_AIR + 3]
    wind_step(wv[WV_WIND:WV_WIND + N_WIND], wv[WV_SEED], step, t0_us, wst[WS_WIND:WS_WIND + N_WIND_STATE], air)
    mp = wv[WV_MOTOR:WV_MOTOR + N_MOTOR]
    lagged = mp[MP_ON] != 0.0
    target = k[5, 4:8]
    omega = wst[WS_OMEGA:WS_OMEGA + 4]
    sub_us = period_us / n_sub
    h = sub_us * 1e-6
    u = k[5, 0:4]
    omega_r = 0.0
    for s in range(n_sub):
        t_us = t0_us + s * sub_us
        # The motors are re-evaluated each substep (the faults may ramp or switch, the rotors lag); with neither,
        # every substep of a period gives the period's first values again.
        if lagged:
            apply_motor_limits(w2_cmd, t_us, fault, w2_max, target, w2_cap)
            motor_lag(mp, target, omega, w2_applied)
        else:
            apply_motor_limits(w2_cmd, t_us, fault, w2_max, w2_applied, w2_cap)
        apply4(mix, w2_applied, u)
        omega_r = rotor_imbalance(w2_applied)
        if status[S_TAKEN_OFF] == 0.0:
            x0, y0, psi0 = x[6], x[8], x[4]
        _rk4_substep(x, u, omega_r, p, air, h, k)
        if status[S_TAKEN_OFF] == 0.0:
            if x[10] > TAKEOFF_HEIGHT_M:
                status[S_TAKEN_OFF] = 1.0
            elif x[10] <= 0.0:
                for j in range(N_STATE):
                    x[j] = 0.0
                x[6], x[8], x[4] = x0, y0, psi0
            elif x[10] <= GROUND_CONTACT_M:
                x[6], x[8], x[4] = x0, y0, psi0
                x[7] = x[9] = x[5] = 0.0
    code = physical_crash(x, status[S_TAKEN_OFF], crit)
    if code != 0:
        status[S_CRASH] = code
        status[S_CRASH_US] = t0_us + period_us


@kernel
def advance(x: np.ndarray, w2_cmd: np.ndarray, t0_us: float, period_us: float, n_sub: int, p: np.ndarray,
            mix: np.ndarray, w2_max: float, fault: np.ndarray, crit: np.ndarray, status: np.ndarray,
            w2_applied: np.ndarray, w2_cap: np.ndarray, k: np.ndarray) -> None:
    """:func:`advance_world` in the paper's world: no wind, instant motors."""
    advance_world(x, w2_cmd, t0_us, period_us, n_sub, p, mix, w2_max, fault, crit, status, w2_applied, w2_cap, k,
                  np.zeros(N_WORLD), np.zeros(WS_EST))


Faults = Fault | tuple[Fault, ...]


def _fault_tuple(fault: Faults) -> tuple[Fault, ...]:
    return (fault,) if isinstance(fault, Fault) else tuple(fault)


@dataclass
class Vehicle:
    """One simulated quadrotor: state, motors, fault(s), world, status. The plant daemon and the lab both drive
    this."""

    airframe: Airframe
    fault: Faults = field(default_factory=Fault)
    timing: Timing = field(default_factory=Timing)
    criteria: CrashCriteria = field(default_factory=CrashCriteria)
    world: World = field(default_factory=World)

    def __post_init__(self) -> None:
        self.params = model_params(self.airframe)
        self.mix = mixer_matrix(self.airframe)
        self.x = np.zeros(N_STATE)
        self.status = np.zeros(3)
        self.w2_applied = np.zeros(4)
        self.w2_cap = np.full(4, self.airframe.w2_max)
        self._k = np.zeros((6, N_STATE))
        self._fault_vec = fault_vector(_fault_tuple(self.fault), self.world.seed)
        self._crit = self.criteria.vector()
        self._wv = self.world.vector(self.timing.period_us, self.timing.substeps, self.airframe.w2_max)
        self._wst = new_world_state()
        self._est = np.zeros(N_STATE)
        self._est_step = -1
        self.step_index = 0

    def set_fault(self, fault: Faults) -> None:
        self.fault = fault
        self._fault_vec = fault_vector(_fault_tuple(fault), self.world.seed)

    def set_world(self, world: World) -> None:
        """Change the world (the plant's SIM_WIND_* parameters); the turbulence and rotor states carry over."""
        self.world = world
        self._wv = world.vector(self.timing.period_us, self.timing.substeps, self.airframe.w2_max)
        self._fault_vec = fault_vector(_fault_tuple(self.fault), world.seed)

    def restart_clock(self) -> None:
        """Mission time 0 again, the vehicle as it is (a new mission of the plant)."""
        self.step_index = 0
        self._est_step = -1

    @property
    def faults(self) -> tuple[Fault, ...]:
        return _fault_tuple(self.fault)

    def reset(self, x0: np.ndarray | None = None) -> None:
        self.x[:] = 0.0 if x0 is None else x0
        self.status[:] = 0.0
        self.w2_applied[:] = 0.0
        self.w2_cap[:] = self.airframe.w2_max
        self._wst[:] = 0.0
        self._est_step = -1
        self.step_index = 0

    @property
    def t_us(self) -> int:
        return self.step_index * self.timing.period_us

    @property
    def air_velocity(self) -> np.ndarray:
        """The wind's ENU velocity over the last control period."""
        return self._wst[WS_AIR:WS_AIR + 3]

    def estimate(self) -> np.ndarray:
        """The state estimate published for the current step (quadrotor.estimate); the true state when the world
        has no state-estimate errors. Computed once per step, however often it is asked for."""
        if self._est_step != self.step_index:
            estimate_into(self._wv[WV_EST:WV_EST + N_ESTIMATE], self._wv[WV_SEED], self.step_index, self.x,
                          self._wst[WS_EST:WS_EST + N_ESTIMATE_STATE], self._est)
            self._est_step = self.step_index
        return self._est

    @property
    def crashed(self) -> bool:
        return self.status[S_CRASH] != 0.0

    @property
    def crash_reason(self) -> str | None:
        return CRASH_REASONS[int(self.status[S_CRASH])] if self.crashed else None

    @property
    def crash_time_s(self) -> float | None:
        return self.status[S_CRASH_US] * 1e-6 if self.crashed else None

    @property
    def taken_off(self) -> bool:
        return self.status[S_TAKEN_OFF] != 0.0

    def settle_on_ground(self) -> None:
        """A landing: at rest on the ground where it touched down, heading kept, as before take-off (readings #15)."""
        x, y, psi = self.x[6], self.x[8], self.x[4]
        self.x[:] = 0.0
        self.x[6], self.x[8], self.x[4] = x, y, psi
        self.status[:] = 0.0

    def step(self, w2_cmd: np.ndarray) -> None:
        """One control period with the squared speeds ``w2_cmd`` (paper units, not normalised)."""
        advance_world(self.x, np.asarray(w2_cmd, dtype=float), float(self.t_us), float(self.timing.period_us),
                      self.timing.substeps, self.params, self.mix, self.airframe.w2_max, self._fault_vec, self._crit,
                      self.status, self.w2_applied, self.w2_cap, self._k, self._wv, self._wst)
        self.step_index += 1
