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

from typing import Any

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
