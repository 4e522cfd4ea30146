"""Domain randomisation: an episode's scenario drawn from axes written as a campaign spec writes them.

The axes are parsed by the campaign's own parser (quadftc.lab.campaign.spec.parse_spec), so every scenario flag
is an axis and a bad one is refused with the campaign's message. Where a campaign multiplies its grid axes and
shares its sampled draws between cells, an environment draws every axis anew for each episode from its generator:
a list or grid gives one of its values (uniformly), ``{uniform: [a, b]}`` a uniform number, ``seeds: N`` a fresh
world seed (N is ignored). Only flags that a batch varies per vehicle are allowed (faults, world, plant: what
quadftc.lab.batch.same_batch lets differ), since all the vehicles of an environment share the controller's
side: the mission, the timing, the airframe the actions are scaled by.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any

import numpy as np

from quadftc.lab.batch import same_batch
from quadftc.lab.campaign.spec import NOT_AXES, Axis, SpecError, _default, build_scenario, parse_spec, scenario_flags
from quadftc.lab.scenario import Scenario
from quadrotor.airframe import load_airframe
from quadrotor.fault import FAULT_KINDS, fault_vector
from quadrotor.mixer import mixer_matrix
from quadrotor.model import model_params

LAW = "cismc"  # a scenario needs a law; the environments' actions replace it, so which one does not matter
# Flags whose draw changes only the primary fault: applied to the base scenario directly (a full build takes ms).
FAULT_FIELDS = {"gamma": "gamma", "fault_time": "onset_s", "fault_motor": "motor", "fault_kind": "kind",
                "fault_ramp": "ramp_s", "fault_level": "level"}


@dataclass(frozen=True)
class Episode:
    """One episode's scenario and the rows the kernel reads for it."""

    scenario: Scenario
    faults: np.ndarray
    world: np.ndarray
    plant_p: np.ndarray
    plant_mix: np.ndarray
    plant_w2: float
    drawn: dict[str, Any]

    @property
    def truth(self) -> tuple[int, int, float, float]:
        """The primary fault's ground truth: (kind code, motor 1-4, gamma, onset s); kind 0 is none."""
        f = self.scenario.fault
        return FAULT_KINDS.index(f.active_kind), f.motor, f.gamma, f.onset_s


class EpisodeSampler:
    def __init__(self, scenario: dict[str, Any], axes: dict[str, Any]) -> None:
        try:
            self.spec = parse_spec({"base": dict(scenario), "axes": dict(axes), "laws": [LAW]})
        except SpecError as exc:
            raise ValueError(str(exc)) from None
        flags = scenario_flags()
        self._defaults = {d: _default(a) for d, a in flags.items() if d not in NOT_AXES}
        self._flags = {**self._defaults, **self.spec.base}
        self.base = build_scenario(LAW, self._flags)
        if self.base.state_source != "standard":
            raise ValueError("state_source: the environments measure as the standard pair does; allowed: standard")
        self.axes: tuple[Axis, ...] = self.spec.axes
        for a in self.axes:  # every value a draw can give must keep the controller's side of the scenario
            for v in (a.values or ((a.uniform[0], a.uniform[1]) if a.uniform else (1,))):
                sc = self._build(((a.flag, v),))
                if not same_batch(self.base, sc):
                    raise ValueError(f"randomise.{a.name}: {v!r} changes what the vehicles share (mission, timing, "
                                     "controller); allowed: flags of the faults, the world and the plant")
        self._episode = lru_cache(maxsize=256)(self._episode_of)

    def _build(self, drawn: tuple[tuple[str, Any], ...]) -> Scenario:
        if all(k in FAULT_FIELDS for k, _ in drawn):  # as quadrotor.world_flags.primary_fault builds it
            return replace(self.base, fault=replace(self.base.fault, **{FAULT_FIELDS[k]: v for k, v in drawn}))
        return build_scenario(LAW, {**self._flags, **dict(drawn)})

    def draw(self, rng: np.random.Generator) -> Episode:
        """The next episode's scenario: each axis drawn from ``rng`` in the spec's order."""
        drawn = []
        for a in self.axes:
            if a.seeds:
                drawn.append((a.flag, int(rng.integers(0, 2**31 - 1))))
            elif a.uniform is not None:
                drawn.append((a.flag, float(rng.uniform(a.uniform[0], a.uniform[1]))))
            else:
                drawn.append((a.flag, a.values[int(rng.integers(0, len(a.values)))]))
        return self._episode(tuple(drawn))

    def _episode_of(self, drawn: tuple[tuple[str, Any], ...]) -> Episode:
        sc = self._build(drawn) if drawn else self.base
        plant = _plant_rows(sc)
        timing = sc.timing
        return Episode(scenario=sc, faults=fault_vector(sc.faults, sc.world.seed),
                       world=_world_row(sc.world, timing.period_us, timing.substeps, plant[2]),
                       plant_p=plant[0], plant_mix=plant[1], plant_w2=plant[2], drawn=dict(drawn))


@lru_cache(maxsize=64)
def _plant(sc_airframe: str, mismatch: Any) -> tuple[np.ndarray, np.ndarray, float]:
    paf = mismatch.plant(load_airframe(sc_airframe))
    return model_params(paf), mixer_matrix(paf), float(paf.w2_max)


def _plant_rows(sc: Scenario) -> tuple[np.ndarray, np.ndarray, float]:
    return _plant(sc.airframe, sc.mismatch)


@lru_cache(maxsize=256)
def _world_row_cached(world: Any, period_us: int, n_sub: int, w2_max: float) -> np.ndarray:
    return world.vector(period_us, n_sub, w2_max)


def _world_row(world: Any, period_us: int, n_sub: int, w2_max: float) -> np.ndarray:
    return _world_row_cached(world, period_us, n_sub, w2_max)
