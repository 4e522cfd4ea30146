"""Learning against quadftc: Gymnasium environments on the compiled vehicle kernels, and their policies back as
control laws (quadlaws.policy). Needs the ``learn`` extra (gymnasium); docs/learning.md.

Importing this package registers the environments:

- ``quadftc/Hover-v0``: take off and hold 2 m over home (missions/hover.waypoints), 20 s;
- ``quadftc/Square-v0``: the paper's square (missions/square.plan, Table 3), 60 s;
- ``quadftc/SquareFault-v0``: the square, 30 s, with motor 1 hard-over from 10 s, gamma drawn in [0, 0.6] each
  episode (the example's training task).

``gymnasium.make(id, **kw)`` gives the single environment; ``gymnasium.make_vec(id, num_envs=N,
vectorization_mode="vector_entry_point")`` the native vector one. Keyword arguments: ``scenario``,
``randomise``, ``action``, ``horizons``, ``reward`` (quadftc.learn.config.EnvConfig).
"""

from __future__ import annotations

import os
from typing import Any

# The vector environment spreads its vehicles over the cores with numba's OpenMP layer, whose idle threads spin by
# default between parallel calls: in a training loop, where the learner runs between two steps, they burn the CPU it
# needs, and on a shared machine a spinning thread waits for one that is descheduled. Measured
# (benchmarks/bench_gym.py, 1024 vehicles, load average 11-14 on 2 cores): 132 k env-steps per CPU-second spinning,
# 569 k passive. Only the waiting changes, never a number; a value set by the user is kept.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import gymnasium

from quadrotor.resources import missions_dir

ENVS: dict[str, dict[str, Any]] = {
    "quadftc/Hover-v0": {"scenario": {"mission": str(missions_dir() / "hover.waypoints"), "duration": 20.0}},
    "quadftc/Square-v0": {"scenario": {"duration": 60.0}},
    "quadftc/SquareFault-v0": {"scenario": {"duration": 30.0, "fault_time": 10.0, "fault_motor": 1},
                               "randomise": {"gamma": {"uniform": [0.0, 0.6]}}},
}


def register_envs() -> None:
    for env_id, kwargs in ENVS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(id=env_id, entry_point="quadftc.learn.envs:QuadEnv",
                           vector_entry_point="quadftc.learn.envs:QuadVectorEnv", kwargs=kwargs)


register_envs()
