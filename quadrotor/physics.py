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
from quadrotor.fault import Fault, apply_motor_limits, fault_vector, limits_steady
from quadrotor.jit import borrowing_kernel, inline_kernel, kernel, vector_kernel
from quadrotor.mixer import apply4, mixer_matrix, rotor_imbalance
from quadrotor.model import N_PARAMS, N_STATE, derivatives_at, model_params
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


# The vehicles a block integrates side by side (:func:`advance_block`). A compile-time constant on purpose: with it
# every index of a block is a constant row offset plus the lane, so the compiler needs no run-time alias checks
# between the rows and vectorises the loop over the lanes (four lanes a 256-bit instruction here); with a run-time
# width it gave up ("too many memory checks"). Sixteen, not eight: LLVM does not vectorise a loop of fewer than 16
# iterations that needs any run-time check (p, the plant's parameters, came from another array at first), and a
# last block's idle lanes cost little.
BLOCK = 16
# Scratch of one vehicle (its ``k``, (6, N_STATE)): RK4's four slopes and the stage point, then the motors' values.
K_RK4 = 5 * N_STATE
K_U, K_TARGET, K_OMEGA_R = K_RK4, K_RK4 + 4, K_RK4 + 8
# Rows of a block's structure of arrays (each row BLOCK wide): the state, the inputs, the air, Omega_r, the model
# parameters (quadrotor.model's layout), RK4's scratch, the ground's hold point. One array on purpose: the compiler
# then sees every access as one object at constant distances and needs no run-time alias check.
B_U = N_STATE
B_AIR = B_U + 4
B_OMR = B_AIR + 3
B_P = B_OMR + 1
B_K = B_P + N_PARAMS
B_GROUND = B_K + K_RK4
N_BLOCK_ROWS = B_GROUND + 3


@inline_kernel
def rk4_lanes(x: np.ndarray, xo: int, u: np.ndarray, uo: int, omega_r: np.ndarray, ro: int, p: np.ndarray, po: int,
              air: np.ndarray, ao: int, k: np.ndarray, ko: int, h: float, w: int) -> None:
    """One classic RK4 step of Eq. (3) with u held, for ``w`` vehicles side by side (structure of arrays with
    offsets, as :func:`quadrotor.model.derivatives_at`; lane b's Omega_r is ``omega_r[ro + b]``, and ``k`` holds
    the four slopes and the stage point, 5 * N_STATE * w from ``ko``). Each stage is a loop over the lanes,
    innermost, and each update of the stage point one loop over all N_STATE * w elements (as two nested loops the
    compiler unrolled the lanes and gathered across the rows instead); the compiler vectorises both. w = 1 is one
    vehicle."""
    n = N_STATE
    kn = n * w
    k1, k2, k3, k4, ks = ko, ko + kn, ko + 2 * kn, ko + 3 * kn, ko + 4 * kn
    for b in range(w):
        derivatives_at(x, xo + b, u, uo + b, omega_r[ro + b], p, po + b, air, ao + b, k, k1 + b, w)
    for i in range(kn):
        k[ks + i] = x[xo + i] + 0.5 * h * k[k1 + i]
    for b in range(w):
        derivatives_at(k, ks + b, u, uo + b, omega_r[ro + b], p, po + b, air, ao + b, k, k2 + b, w)
    for i in range(kn):
        k[ks + i] = x[xo + i] + 0.5 * h * k[k2 + i]
    for b in range(w):
        derivatives_at(k, ks + b, u, uo + b, omega_r[ro + b], p, po + b, air, ao + b, k, k3 + b, w)
    for i in range(kn):
        k[ks + i] = x[xo + i] + h * k[k3 + i]
    for b in range(w):
        derivatives_at(k, ks + b, u, uo + b, omega_r[ro + b], p, po + b, air, ao + b, k, k4 + b, w)
    for i in range(kn):
        x[xo + i] = x[xo + i] + (h / 6.0) * (k[k1 + i] + 2.0 * k[k2 + i] + 2.0 * k[k3 + i] + k[k4 + i])


@inline_kernel
def motors_substep(w2_cmd: np.ndarray, t_us: float, fault: np.ndarray, w2_max: float, mp: np.ndarray,
                   omega: np.ndarray, target: np.ndarray, w2_applied: np.ndarray, w2_cap: np.ndarray,
                   mix: np.ndarray, u: np.ndarray) -> float:
    """One substep of the motors: the limits and faults, the rotor lag if the world has one, the mixer (Eq. 2)
    into ``u``; returns Omega_r. The motors are re-evaluated each substep (the faults may ramp or switch, the rotors
    lag); with neither, every substep of a period gives the period's first values again."""
    if mp[MP_ON] != 0.0:
        apply_motor_limits(w2_cmd, t_us, fault, w2_max, target, w2_cap)
        motor_lag(mp, target, omega, w2_applied)
    else:
        apply_motor_limits(w2_cmd, t_us, fault, w2_max, w2_applied, w2_cap)
    apply4(mix, w2_applied, u)
    return rotor_imbalance(w2_applied)


@inline_kernel
def motors_steady(mp: np.ndarray, fault: np.ndarray, t0_us: float, sub_us: float, n_sub: int) -> bool:
    """Whether :func:`motors_substep` gives the same values at every substep of the period from ``t0_us``: the
    rotors do not lag and the faults hold still (quadrotor.fault.limits_steady). Then the first substep's values
    serve them all, the same bits at a quarter of the work."""
    return mp[MP_ON] == 0.0 and limits_steady(fault, t0_us, t0_us + (n_sub - 1) * sub_us)


@inline_kernel
def ground_rules_at(x: np.ndarray, lane: int, width: int, x0: float, y0: float, psi0: float) -> float:
    """Before take-off (readings #15), after a substep that started at (x0, y0, psi0): the ground holds the
    vehicle. Returns 1.0 once it has taken off (first z > TAKEOFF_HEIGHT_M), else 0.0."""
    w = width
    b = lane
    z = x[10 * w + b]
    if z > TAKEOFF_HEIGHT_M:
        return 1.0
    if z <= 0.0:
        for j in range(N_STATE):
            x[j * w + b] = 0.0
        x[6 * w + b] = x0
        x[8 * w + b] = y0
        x[4 * w + b] = psi0
    elif z <= GROUND_CONTACT_M:
        x[6 * w + b] = x0
        x[8 * w + b] = y0
        x[4 * w + b] = psi0
        x[7 * w + b] = 0.0
        x[9 * w + b] = 0.0
        x[5 * w + b] = 0.0
    return 0.0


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
    kf = k.reshape(k.size)
    u = kf[K_U:K_U + 4]
    target = kf[K_TARGET:K_TARGET + 4]
    omega_r = kf[K_OMEGA_R:K_OMEGA_R + 1]
    omega = wst[WS_OMEGA:WS_OMEGA + 4]
    sub_us = period_us / n_sub
    h = sub_us * 1e-6
    steady = motors_steady(mp, fault, t0_us, sub_us, n_sub)
    for s in range(n_sub):
        t_us = t0_us + s * sub_us
        if s == 0 or not steady:
            omega_r[0] = motors_substep(w2_cmd, t_us, fault, w2_max, mp, omega, target, w2_applied, w2_cap, mix, u)
        if status[S_TAKEN_OFF] == 0.0:
            x0, y0, psi0 = x[6], x[8], x[4]
        rk4_lanes(x, 0, kf, K_U, kf, K_OMEGA_R, p, 0, air, 0, kf, 0, h, 1)
        if status[S_TAKEN_OFF] == 0.0:
            status[S_TAKEN_OFF] = ground_rules_at(x, 0, 1, x0, y0, psi0)
    code = physical_crash(x, status[S_TAKEN_OFF], crit)
    if code != 0:
        status[S_CRASH] = code
        status[S_CRASH_US] = t0_us + period_us


@vector_kernel
def advance_block(xs: np.ndarray, active: np.ndarray, w2_cmd: np.ndarray, t0_us: float, period_us: float,
                  n_sub: int, mix: np.ndarray, w2_max: np.ndarray, fault: np.ndarray, crit: np.ndarray,
                  status: np.ndarray, w2_applied: np.ndarray, w2_cap: np.ndarray, k: np.ndarray, wv: np.ndarray,
                  wst: np.ndarray, blk: np.ndarray, steady: np.ndarray) -> None:
    """:func:`advance_world` for the BLOCK vehicles of a block at once, each lane with its own motors, faults,
    world and plant, and the same bits as :func:`advance_world` gives each of them alone.

    Per vehicle (rows of the 2-D arguments: ``xs`` (BLOCK, 12), ``w2_cmd``, ``mix`` (BLOCK, 4, 4), ``fault``,
    ``status``, ``k``, ``wv``, ``wst``...) the wind, the motors and the ground, as one vehicle has them; the RK4
    of all lanes together on the block's structure of arrays ``blk`` (N_BLOCK_ROWS rows of BLOCK: the caller fills
    the state and model-parameter rows), where the compiler vectorises it. Every access to ``blk`` is a constant
    row plus the lane, never a view: numba clamps a slice's bounds at run time, and the compiler, no longer able
    to tell the rows apart, would not vectorise. Lanes whose ``active`` is 0 (flown to their end, or padding) are
    left alone; their columns are integrated on, unread. ``xs`` receives each active lane's state at the end of
    the period; ``steady`` (BLOCK) is scratch.
    """
    n = N_STATE
    w = BLOCK
    step = int(t0_us) // int(period_us)
    sub_us = period_us / n_sub
    h = sub_us * 1e-6
    for b in range(w):
        if active[b] == 0.0 or status[b, S_CRASH] != 0.0:
            continue
        ws = wst[b]
        air = ws[WS_AIR:WS_AIR + 3]
        wind_step(wv[b, WV_WIND:WV_WIND + N_WIND], wv[b, WV_SEED], step, t0_us, ws[WS_WIND:WS_WIND + N_WIND_STATE],
                  air)
        for j in range(3):
            blk[(B_AIR + j) * w + b] = air[j]
    for b in range(w):
        steady[b] = motors_steady(wv[b, WV_MOTOR:WV_MOTOR + N_MOTOR], fault[b], t0_us, sub_us, n_sub)
    for s in range(n_sub):
        t_us = t0_us + s * sub_us
        for b in range(w):
            if active[b] == 0.0 or status[b, S_CRASH] != 0.0 or (s > 0 and steady[b]):
                continue
            kb = k[b]
            u = kb[K_U:K_U + 4]
            blk[B_OMR * w + b] = motors_substep(w2_cmd[b], t_us, fault[b], w2_max[b],
                                                wv[b, WV_MOTOR:WV_MOTOR + N_MOTOR], wst[b, WS_OMEGA:WS_OMEGA + 4],
                                                kb[K_TARGET:K_TARGET + 4], w2_applied[b], w2_cap[b], mix[b], u)
            for j in range(4):
                blk[(B_U + j) * w + b] = u[j]
        for b in range(w):
            if active[b] != 0.0 and status[b, S_CRASH] == 0.0 and status[b, S_TAKEN_OFF] == 0.0:
                blk[B_GROUND * w + b] = blk[6 * w + b]
                blk[(B_GROUND + 1) * w + b] = blk[8 * w + b]
                blk[(B_GROUND + 2) * w + b] = blk[4 * w + b]
        rk4_lanes(blk, 0, blk, B_U * w, blk, B_OMR * w, blk, B_P * w, blk, B_AIR * w, blk, B_K * w, h, w)
        for b in range(w):
            if active[b] == 0.0 or status[b, S_CRASH] != 0.0:
                continue
            if status[b, S_TAKEN_OFF] == 0.0:
                status[b, S_TAKEN_OFF] = ground_rules_at(blk, b, w, blk[B_GROUND * w + b],
                                                         blk[(B_GROUND + 1) * w + b], blk[(B_GROUND + 2) * w + b])
    for b in range(w):
        if active[b] == 0.0 or status[b, S_CRASH] != 0.0:
            continue
        x = xs[b]
        for j in range(n):
            x[j] = blk[j * w + b]
        code = physical_crash(x, status[b, S_TAKEN_OFF], crit)
        if code != 0:
            status[b, S_CRASH] = code
            status[b, S_CRASH_US] = t0_us + period_us



@inline_kernel
def block_lane_reset(blk: np.ndarray, lane: int) -> None:
    """A lane that has flown to its end: its state, inputs and air back to zero (its model parameters kept), so the
    vector lanes it still occupies integrate a harmless free fall from the origin (no overflow, no NaN) until the
    block ends."""
    for r in range(B_P):
        blk[r * BLOCK + lane] = 0.0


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
