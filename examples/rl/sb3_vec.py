"""quadftc's vector environment as a stable-baselines3 VecEnv (stable-baselines3 has its own vector API, with the
same-step autoreset and the terminal observation in each vehicle's info), and a trained PPO policy exported to a
quadftc policy file."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from quadftc.learn.envs import QuadVectorEnv
from quadftc.learn.export import policy_for


class QuadSB3VecEnv(VecEnv):
    def __init__(self, num_envs: int, seed: int = 0, **config: Any) -> None:
        self.env = QuadVectorEnv(num_envs, autoreset_mode="SameStep", threads=False, **config)
        self._seed = seed
        self._actions = np.zeros((num_envs, 4))
        super().__init__(num_envs, self.env.single_observation_space, self.env.single_action_space)

    def reset(self) -> np.ndarray:
        obs, _ = self.env.reset(seed=self._seed)
        self._seed += 1
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=float)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        obs, rew, term, trunc, info = self.env.step(self._actions)
        done = term | trunc
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(done):
            infos[i] = {"terminal_observation": info["final_obs"][i], "TimeLimit.truncated": bool(trunc[i]),
                        "fault_gamma": float(info["final_info"]["fault_gamma"][i])}
        return obs, rew.astype(np.float32), done, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self.env, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any) -> list[Any]:
        return [getattr(self.env, method_name)(*args, **kwargs)] * len(self._get_indices(indices))

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False] * len(self._get_indices(indices))

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._seed = 0 if seed is None else seed
        return [seed] * self.num_envs


def export_ppo(model: Any, vecnorm: Any, env: QuadVectorEnv) -> Any:
    """The PPO actor (mlp_extractor.policy_net then action_net: the Gaussian's mean, which predict(deterministic=
    True) clips to the action space, as the policy law does) and VecNormalize's observation statistics."""
    import torch

    layers = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    layers.append(model.policy.action_net)
    acts = {type(m).__name__ for m in model.policy.mlp_extractor.policy_net if not isinstance(m, torch.nn.Linear)}
    activation = {"Tanh": "tanh", "ReLU": "relu"}[acts.pop()]
    ws = [m.weight.detach().cpu().numpy().astype(float) for m in layers]
    bs = [m.bias.detach().cpu().numpy().astype(float) for m in layers]
    mean = vecnorm.obs_rms.mean.astype(float)
    scale = np.sqrt(vecnorm.obs_rms.var.astype(float) + vecnorm.epsilon)
    return policy_for(env, ws, bs, obs_mean=mean, obs_scale=scale, obs_clip=float(vecnorm.clip_obs),
                      activation=activation)
