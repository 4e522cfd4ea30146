"""The Gymnasium environments: one vehicle (:class:`QuadEnv`) and N vehicles in one compiled call per control
period (:class:`QuadVectorEnv`, a native ``gymnasium.vector.VectorEnv`` with next-step autoreset).

One step is one control period (4 ms at the default 250 Hz). The observation (float64, quadlaws.policy's layout,
``observation_fields`` in ``metadata``) is the measured state as the companion receives it (with the world's
estimate errors when the scenario sets them), the position error, the reference now, a kinematic preview and the
last motor commands; the action is four numbers in [-1, 1] (EnvConfig.action: the virtual control through the
paper's saturation filter, the virtual control straight to the inverse mixer, or the motors' w^2). The episode
terminates at a crash by the verdict's criteria (quadftc.lab.verdict) and is truncated at the mission's end.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from quadftc.lab.verdict import verdict_fields
from quadftc.learn.config import EnvConfig, RewardWeights
from quadftc.learn.fleet import TERM_NAMES, Fleet, observation_bounds

TERM_KEYS = tuple(f"reward_{name}" for name in TERM_NAMES)


def make_config(scenario: dict[str, Any] | None = None, randomise: dict[str, Any] | None = None, action: str = "u",
                horizons: tuple[float, ...] | None = None,
                reward: RewardWeights | dict[str, float] | None = None) -> EnvConfig:
    kw: dict[str, Any] = {"scenario": dict(scenario or {}), "randomise": dict(randomise or {}), "action": action,
                          "reward": RewardWeights.of(reward)}
    if horizons is not None:
        kw["horizons"] = tuple(horizons)
    return EnvConfig(**kw)


def _spaces(fleet: Fleet) -> tuple[spaces.Box, spaces.Box]:
    lo, hi = observation_bounds(fleet.config.horizons)
    return (spaces.Box(lo, hi, dtype=np.float64),
            spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float64))


def _metadata(fleet: Fleet) -> dict[str, Any]:
    return {"render_modes": [], "observation_fields": fleet.fields, "control_rate_hz": 1.0 / fleet.dt,
            "action": fleet.config.action, "action_low": fleet.action_lo.tolist(),
            "action_high": fleet.action_hi.tolist()}


class QuadEnv(gym.Env):
    """One vehicle. ``info`` carries the fault's ground truth (quadftc.learn.fleet.Fleet.fault_info), the reward's
    terms before their weights, the episode's drawn axes (at reset) and, when the episode ends, its verdict."""

    def __init__(self, render_mode: str | None = None, **config: Any) -> None:
        self.fleet = Fleet(1, make_config(**config), threads=False)
        self.observation_space, self.action_space = _spaces(self.fleet)
        self.metadata = _metadata(self.fleet)
        self.render_mode = render_mode
        self._action = np.zeros((1, 4))
        self._done = True

    def _info(self) -> dict[str, Any]:
        f = self.fleet
        kind, motor, gamma, onset = f.truth[0].tolist()
        t = int(f.steps[0]) * f.dt
        info: dict[str, Any] = {"fault_kind": int(kind), "fault_motor": int(motor), "fault_gamma": gamma,
                                "fault_onset_s": onset, "fault_active": kind != 0 and t >= onset - 1e-9, "t": t}
        info.update(zip(TERM_KEYS, f.terms[0].tolist(), strict=True))
        return info

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.fleet.reset(self.np_random)
        self._done = False
        info = self._info()
        ep = self.fleet.episodes[0]
        info["drawn"] = dict(ep.drawn) if ep is not None else {}
        return self.fleet.obs[0].copy(), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self._done:
            raise RuntimeError("step after the episode ended: call reset() first")
        self._action[0] = action
        f = self.fleet
        f.pending[0] = 0.0
        f._call(self._action)
        terminated = bool(f.terminated[0])
        truncated = bool(f.truncated[0])
        info = self._info()
        if terminated or truncated:
            self._done = True
            info["verdict"] = verdict_fields(f.acc[0], f.base.duration_s)
        return f.obs[0].copy(), float(f.reward[0]), terminated, truncated, info


class QuadVectorEnv(VectorEnv):
    """``num_envs`` vehicles stepped together by one compiled call a control period, each with its own scenario
    (EnvConfig.randomise, drawn per episode from the seed), Gymnasium 1.x next-step autoreset by default: the step
    after one that ended a vehicle's episode resets it (its action ignored) and returns its first observation,
    reward 0, neither flag. ``autoreset_mode="SameStep"`` resets it in the step that ends it instead (its last
    observation in ``info["final_obs"]``), as stable-baselines3's vector environments do. ``info`` holds arrays:
    the fault's ground truth and the reward's terms for every vehicle."""

    metadata: ClassVar[dict[str, Any]] = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, threads: bool = True, autoreset_mode: str | AutoresetMode = "NextStep",
                 **config: Any) -> None:
        mode = AutoresetMode(autoreset_mode)
        if mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode Disabled is not offered; allowed: NextStep (the default), SameStep")
        self.autoreset_mode = mode
        self.fleet = Fleet(num_envs, make_config(**config), threads=threads)
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = _spaces(self.fleet)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.metadata = {**_metadata(self.fleet), "autoreset_mode": mode}
        self.render_mode = None
        self._mask = np.ones(num_envs, dtype=np.bool_)

    def reset(self, *, seed: int | list[int] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        if isinstance(seed, list):  # one generator drives all the vehicles: its seed is the first
            seed = seed[0] if seed else None
        super().reset(seed=seed)
        self.fleet.reset(self.np_random)
        return self.fleet.obs.copy(), self._info()

    def _info(self) -> dict[str, Any]:
        info: dict[str, Any] = {**self.fleet.fault_info(), **self.fleet.reward_terms()}
        for k in list(info):
            info["_" + k] = self._mask
        return info

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        f = self.fleet
        f.step(actions, self.np_random)
        obs, info = f.obs.copy(), self._info()
        rew, term, trunc = f.reward.copy(), f.terminated.copy(), f.truncated.copy()
        if self.autoreset_mode == AutoresetMode.SAME_STEP and f.pending.any():
            # Gymnasium's same-step convention: the ended vehicles' last observation and info under final_obs and
            # final_info, their first of the next episode in obs
            ended = f.pending != 0.0
            final_obs = np.empty(self.num_envs, dtype=object)
            for i in np.flatnonzero(ended):
                final_obs[i] = obs[i].copy()
            final_info = {**info}
            f.reset_ended(self.np_random)
            obs[ended] = f.obs[ended]
            info = {**self._info(), **{k: v for k, v in final_info.items() if k.startswith("reward_")}}
            info.update({"final_obs": final_obs, "_final_obs": ended, "final_info": final_info,
                         "_final_info": ended})
        return obs, rew, term, trunc, info
