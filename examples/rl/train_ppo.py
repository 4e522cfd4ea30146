"""Train PPO (stable-baselines3) on motor 1 hard-over with gamma drawn in [0, 0.6] each episode, export the policy
to a quadftc policy file and check the export against the trained network.

    pip install -r examples/rl/requirements.txt        # stable-baselines3 and torch (CPU); not quadftc's own deps
    PYTHONPATH=. python examples/rl/train_ppo.py --minutes 10 --out flights/rl
    quadftc campaign examples/rl/compare.yaml --out flights/rl/campaign   # the policy beside cismc, pid, aftc

The task is quadftc/SquareFault-v0 shortened to 20 s (the square's take-off and first leg, the fault from 10 s):
the observation and action are the environments' defaults (docs/learning.md), the reward the default weights.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from sb3_vec import QuadSB3VecEnv, export_ppo
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecNormalize

from quadlaws.policy import save_policy

TASK = {"scenario": {"duration": 20.0, "fault_time": 10.0, "fault_motor": 1},
        "randomise": {"gamma": {"uniform": [0.0, 0.6]}}}


class WallClock(BaseCallback):
    """Stops training after ``seconds`` of wall time and logs the episodes' lengths and returns as they end."""

    def __init__(self, seconds: float) -> None:
        super().__init__()
        self.deadline = time.monotonic() + seconds
        self.t0 = time.monotonic()
        self.lengths: list[float] = []
        self.log: list[dict[str, float]] = []
        self._ep_len: np.ndarray | None = None

    def _on_step(self) -> bool:
        dones = self.locals["dones"]
        if self._ep_len is None:
            self._ep_len = np.zeros(len(dones))
        self._ep_len += 1
        for i in np.flatnonzero(dones):
            self.lengths.append(float(self._ep_len[i]))
            self._ep_len[i] = 0
        if self.n_calls % 200 == 0 and self.lengths:
            recent = self.lengths[-200:]
            self.log.append({"wall_s": time.monotonic() - self.t0, "timesteps": float(self.num_timesteps),
                             "mean_episode_s": float(np.mean(recent)) * 0.004})
            print(f"t={self.log[-1]['wall_s']:6.0f} s  steps={self.num_timesteps:>9,}  "
                  f"mean episode {self.log[-1]['mean_episode_s']:.2f} s of 20", flush=True)
        return time.monotonic() < self.deadline


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=10.0, help="wall-time budget for training")
    p.add_argument("--vehicles", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("flights/rl"))
    a = p.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    venv = VecNormalize(QuadSB3VecEnv(a.vehicles, seed=a.seed, **TASK), norm_obs=True, norm_reward=True,
                        clip_obs=10.0, gamma=0.995)
    model = PPO("MlpPolicy", venv, n_steps=256, batch_size=4096, n_epochs=4, learning_rate=3e-4, gamma=0.995,
                gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, policy_kwargs={"net_arch": [64, 64]},
                seed=a.seed, verbose=0, device="cpu")
    clock = WallClock(a.minutes * 60.0)
    t0 = time.monotonic()
    model.learn(total_timesteps=10**9, callback=clock)
    wall = time.monotonic() - t0
    policy = export_ppo(model, venv, venv.venv.env)
    path = save_policy(a.out / "ppo_hardover.npz", policy)
    # the export flies the network PPO trained: its action on normalised observations equals predict's
    obs = venv.venv.env.fleet.obs.copy()
    want, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
    got = np.array([policy.act(o) for o in obs]).clip(-1.0, 1.0)
    err = float(np.max(np.abs(got - want)))
    report = {"wall_s": wall, "timesteps": int(model.num_timesteps), "env_steps_per_s": model.num_timesteps / wall,
              "export_max_action_difference": err, "policy": str(path), "progress": clock.log}
    (a.out / "training.json").write_text(json.dumps(report, indent=1))
    print(f"trained {model.num_timesteps:,} steps in {wall:.0f} s; policy {path}; export vs predict {err:.2g}")


if __name__ == "__main__":
    main()
