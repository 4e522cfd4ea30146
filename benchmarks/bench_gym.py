"""Speed of the learning environments (env-steps per second, one env-step being one control period of one
vehicle, random actions), beside another project's Gymnasium quadrotor environment measured in the same run:
RotorPy's (``pip install rotorpy torch stable-baselines3 torchdiffeq roma opt-einsum``; its environment is a
batched stable-baselines3 VecEnv on torch), skipped with a note when it does not import.

    .venv/bin/python benchmarks/bench_gym.py [--vehicles 1024] [--steps 400] [--single-steps 20000]

Printed per environment: env-steps per wall second and per CPU second (on a machine shared with other work the
CPU figure is the one that carries over), the mean episode length the random policy reached. Run it from the
checkout's root with the checkout first on the path (``PYTHONPATH=.``) when quadftc is installed from elsewhere.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

import quadftc.learn  # noqa: F401 (registers the environments)

# The random policy: uniform actions drawn by numpy, CHUNK steps at a time, inside the timed loop. (Gymnasium's
# Box.sample draws one action in ~100 us, more than a step of the single environment costs.)
CHUNK = 64


def timed(run: Callable[[], int]) -> tuple[float, float, int]:
    w, c = time.perf_counter(), time.process_time()
    n = run()
    return n / (time.perf_counter() - w), n / max(time.process_time() - c, 1e-9), n


def bench_vector(n: int, steps: int, threads: bool) -> tuple[float, float, float]:
    env = gym.make_vec("quadftc/SquareFault-v0", num_envs=n, vectorization_mode="vector_entry_point",
                       threads=threads)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    ends = [0]
    rng = np.random.default_rng(0)

    def run() -> int:
        for k in range(steps):
            if k % CHUNK == 0:
                acts = rng.uniform(-1.0, 1.0, (CHUNK, n, 4))
            _, _, term, trunc, _ = env.step(acts[k % CHUNK])
            ends[0] += int(np.count_nonzero(term | trunc))
        return steps * n

    wall, cpu, total = timed(run)
    return wall, cpu, total / max(ends[0], 1)


def bench_single(steps: int) -> tuple[float, float, float]:
    env = gym.make("quadftc/SquareFault-v0")
    env.reset(seed=0)
    episodes = [0]
    rng = np.random.default_rng(0)

    def run() -> int:
        for k in range(steps):
            if k % CHUNK == 0:
                acts = rng.uniform(-1.0, 1.0, (CHUNK, 4))
            _, _, term, trunc, _ = env.step(acts[k % CHUNK])
            if term or trunc:
                episodes[0] += 1
                env.reset()
        return steps

    wall, cpu, total = timed(run)
    return wall, cpu, total / max(episodes[0], 1)


def bench_rotorpy(n: int, steps: int) -> tuple[float, float, float] | str:
    try:
        import torch
        from rotorpy.learning.quadrotor_environments import QuadrotorEnv
        from rotorpy.vehicles.crazyflie_params import quad_params
        from rotorpy.vehicles.multirotor import BatchedMultirotorParams
    except Exception as exc:  # any import failure: say which, measure the rest
        return f"not measured ({type(exc).__name__}: {exc})"
    dev = torch.device("cpu")
    params = BatchedMultirotorParams([quad_params] * n, n, dev)
    w0 = 1788.53
    init = {"x": torch.zeros(n, 3, device=dev).double(), "v": torch.zeros(n, 3, device=dev).double(),
            "q": torch.tensor([0, 0, 0, 1], device=dev).repeat(n, 1).double(),
            "w": torch.zeros(n, 3, device=dev).double(), "wind": torch.zeros(n, 3, device=dev).double(),
            "rotor_speeds": torch.tensor([w0] * 4, device=dev).repeat(n, 1).double()}
    env = QuadrotorEnv(n, initial_states=init, control_mode="cmd_motor_speeds", quad_params=params, device=dev)
    env.reset()
    rng = np.random.default_rng(0)
    ends = [0]

    def run() -> int:
        for k in range(steps):
            if k % CHUNK == 0:
                acts = rng.uniform(-1.0, 1.0, (CHUNK, n, 4))
            _, _, done, _ = env.step(acts[k % CHUNK])
            ends[0] += int(np.count_nonzero(done))
        return steps * n

    wall, cpu, total = timed(run)
    return wall, cpu, total / max(ends[0], 1)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--vehicles", type=int, default=1024)
    p.add_argument("--steps", type=int, default=400, help="vector steps to time")
    p.add_argument("--single-steps", type=int, default=20000)
    p.add_argument("--rotorpy-vehicles", type=int, default=1024)
    p.add_argument("--rotorpy-steps", type=int, default=50)
    a = p.parse_args()
    print(f"cores: {os.cpu_count()}, load average {os.getloadavg()[0]:.1f} (other work on the machine slows both)")
    rows = [(f"quadftc vector, {a.vehicles} vehicles, threads", bench_vector(a.vehicles, a.steps, True)),
            (f"quadftc vector, {a.vehicles} vehicles, one thread", bench_vector(a.vehicles, a.steps, False)),
            ("quadftc single (gymnasium.make)", bench_single(a.single_steps)),
            (f"RotorPy Quadrotor VecEnv, {a.rotorpy_vehicles} vehicles (torch, CPU)",
             bench_rotorpy(a.rotorpy_vehicles, a.rotorpy_steps))]
    print(f"{'environment':<58} {'env-steps/s':>12} {'per CPU-s':>12} {'mean episode':>13}")
    for name, r in rows:
        if isinstance(r, str):
            print(f"{name:<58} {r}")
        else:
            print(f"{name:<58} {r[0]:>12,.0f} {r[1]:>12,.0f} {r[2]:>10,.0f} st")
    print("quadftc: one step = one 250 Hz control period (4 RK4 substeps at 1 kHz, the paper's saturation filter, "
          "the verdict); RotorPy: one step = one 100 Hz period of its default simulator")


if __name__ == "__main__":
    main()
