"""N vehicles flown by external actions: the arrays of quadftc.learn.kernel.fleet_step, the episodes' scenarios
(quadftc.learn.randomise) and the observation's description. The single and the vector environment both drive one.
"""

from __future__ import annotations

import math

import numpy as np

from quadftc.lab.verdict import N_ACC, new_accumulator
from quadftc.learn.config import EnvConfig
from quadftc.learn.kernel import N_TERMS, N_W, fleet_range, fleet_step
from quadftc.learn.randomise import Episode, EpisodeSampler
from quadlaws.law_kernels import C_LAW, N_OUT
from quadlaws.policy import N_OBS_FIXED, interface_vector, n_observation, observation_fields
from quadlaws.reference import mode_code
from quadlaws.saturation import ActuatorLimits
from quadrotor.fault import N_FAULT
from quadrotor.mixer import inverse_mixer_matrix, mixer_matrix
from quadrotor.model import N_PARAMS, N_STATE
from quadrotor.world import N_WORLD, N_WORLD_STATE

TERM_NAMES = ("tracking", "survival", "effort", "smoothness", "crash")


def observation_bounds(horizons: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of each observation component: the motors in [0, 1]; roll and pitch within +-pi (the tilt
    crash ends an episode at 90 degrees by default); everything else unbounded (positions, velocities, an
    unwrapped yaw, a preview that grows with the reference's speed)."""
    n = n_observation(len(horizons))
    lo = np.full(n, -np.inf)
    hi = np.full(n, np.inf)
    lo[[0, 2]], hi[[0, 2]] = -math.pi, math.pi
    lo[n - 4:], hi[n - 4:] = 0.0, 1.0
    return lo, hi


class Fleet:
    """``n`` vehicles; :meth:`reset` starts every one, :meth:`step` flies one control period (resetting first those
    whose episode ended in the previous call)."""

    def __init__(self, n: int, config: EnvConfig, threads: bool = True) -> None:
        if not (isinstance(n, int) and n >= 1):
            raise ValueError(f"number of vehicles {n!r}: allowed a whole number >= 1")
        self.n = n
        self.config = config
        self.threads = threads and n > 16  # one thread for a few vehicles: a parallel launch costs more
        self.sampler = EpisodeSampler(config.scenario, config.randomise)
        sc = self.base = self.sampler.base
        af = sc.load_airframe()
        sched = sc.schedule()
        self.airframe = af
        self.limits = ActuatorLimits.paper(af, sc.controller.filter_tau)
        self.minv = inverse_mixer_matrix(af)
        lo, hi = self.action_range(config.action)
        self.action_lo, self.action_hi = lo, hi
        self.iface = interface_vector(config.horizons, config.action, lo, hi, af.w2_max, self.minv)
        self.n_obs = n_observation(len(config.horizons))
        self.fields = observation_fields(config.horizons)
        self.dt = sc.timing.dt
        self.n_steps = sc.n_steps
        self._consts = (sc.n_steps, float(sc.timing.period_us), sc.timing.substeps, self.iface, mixer_matrix(af),
                        self.minv, af.w2_max, self.limits.vector(), sc.criteria.vector(), sc.timing.dt,
                        np.ascontiguousarray(sched.times, dtype=float), np.ascontiguousarray(sched.points, dtype=float),
                        np.ascontiguousarray(sched.yaw, dtype=float), mode_code(sc.controller.reference),
                        config.reward.vector())
        self.faults = np.zeros((n, N_FAULT))
        self.worlds = np.zeros((n, N_WORLD))
        self.plant_p = np.zeros((n, N_PARAMS))
        self.plant_mix = np.zeros((n, 4, 4))
        self.plant_w2 = np.zeros(n)
        self.truth = np.zeros((n, 4))  # kind code, motor, gamma, onset s
        self.episodes: list[Episode | None] = [None] * n
        self.x = np.zeros((n, N_STATE))
        self.xm = np.zeros((n, N_STATE))
        self.xs = np.zeros((n, 3 * N_STATE))
        self.wmot = np.zeros((n, N_W))
        self.k = np.zeros((n, 6, N_STATE))
        self.wst = np.zeros((n, N_WORLD_STATE))
        self.status = np.zeros((n, 3))
        self.cst = np.zeros((n, C_LAW))
        self.out = np.zeros((n, N_OUT))
        self.acc = np.tile(new_accumulator(), (n, 1)).reshape(n, N_ACC)
        self.steps = np.zeros(n, dtype=np.int64)
        self.act_prev = np.zeros((n, 4))
        self.obs = np.zeros((n, self.n_obs))
        self.reward = np.zeros(n)
        self.terms = np.zeros((n, N_TERMS))
        self.terminated = np.zeros(n, dtype=np.bool_)
        self.truncated = np.zeros(n, dtype=np.bool_)
        self.pending = np.ones(n)
        self._zero_actions = np.zeros((n, 4))

    def action_range(self, action: str) -> tuple[np.ndarray, np.ndarray]:
        """What a = -1 and a = +1 stand for: the saturation filter's position limits for u (readings #3), the motor
        range [0, w2max] for w2."""
        if action == "w2":
            return np.zeros(4), np.full(4, self.airframe.w2_max)
        return np.array(self.limits.lo, dtype=float), np.array(self.limits.hi, dtype=float)

    def _draw(self, rng: np.random.Generator, which: np.ndarray) -> None:
        for i in which:
            ep = self.sampler.draw(rng)
            self.episodes[i] = ep
            self.faults[i] = ep.faults
            self.worlds[i] = ep.world
            self.plant_p[i] = ep.plant_p
            self.plant_mix[i] = ep.plant_mix
            self.plant_w2[i] = ep.plant_w2
            self.truth[i] = ep.truth

    def _call(self, actions: np.ndarray, resets_only: bool = False) -> None:
        (n_steps, period_us, n_sub, iface, mix, minv, w2_max, lim, crit, dt, times, points, yaws, ref_mode,
         weights) = self._consts
        args = (resets_only, actions, self.pending, n_steps, period_us, n_sub, iface, mix, minv, w2_max, lim, crit,
                dt, times, points, yaws, ref_mode, weights, self.faults, self.worlds, self.plant_p, self.plant_mix,
                self.plant_w2, self.x, self.xm, self.xs, self.wmot, self.k, self.wst, self.status, self.cst,
                self.out, self.acc, self.steps, self.act_prev, self.obs, self.reward, self.terms, self.terminated,
                self.truncated)
        if self.threads:
            fleet_step(*args)
        else:
            fleet_range(0, self.n, *args)

    def reset(self, rng: np.random.Generator) -> None:
        """Start a new episode for every vehicle, each with a scenario drawn from ``rng``, observed at t = 0."""
        self._draw(rng, np.arange(self.n))
        self.pending[:] = 1.0
        self._call(self._zero_actions)

    def step(self, actions: np.ndarray, rng: np.random.Generator) -> None:
        """One control period for all (Gymnasium's next-step autoreset: a vehicle whose episode ended in the previous
        call starts a new one, from a freshly drawn scenario, and ignores its action). Without randomisation a new
        episode needs no Python at all: the kernel resets the vehicle on the rows it already has."""
        ended = np.flatnonzero(self.pending)
        if ended.size and self.sampler.axes:
            self._draw(rng, ended)
        self._call(np.ascontiguousarray(actions, dtype=float))

    def reset_ended(self, rng: np.random.Generator) -> np.ndarray:
        """Start the next episode now for the vehicles whose episode ended in the last step, leaving the others as
        they are (same-step autoreset); returns their indices."""
        ended = np.flatnonzero(self.pending)
        if ended.size:
            if self.sampler.axes:
                self._draw(rng, ended)
            self._call(self._zero_actions, resets_only=True)
        return ended

    @property
    def time_s(self) -> np.ndarray:
        return self.steps * self.dt

    def fault_info(self) -> dict[str, np.ndarray]:
        """The primary fault's ground truth per vehicle (for learning to detect it): kind (code of
        quadrotor.fault.FAULT_KINDS; 0 none), motor (1-4), gamma, onset (s), and whether it acts at the time of the
        observation returned."""
        kind = self.truth[:, 0].astype(np.int64)
        onset = self.truth[:, 3]
        return {"fault_kind": kind, "fault_motor": self.truth[:, 1].astype(np.int64),
                "fault_gamma": self.truth[:, 2].copy(), "fault_onset_s": onset.copy(),
                "fault_active": (kind != 0) & (self.time_s >= onset - 1e-9)}

    def reward_terms(self) -> dict[str, np.ndarray]:
        return {f"reward_{name}": self.terms[:, j].copy() for j, name in enumerate(TERM_NAMES)}


__all__ = ["N_OBS_FIXED", "TERM_NAMES", "Fleet", "observation_bounds"]
