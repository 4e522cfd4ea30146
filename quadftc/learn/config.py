"""What a learning environment flies: its scenario, the randomisation of its episodes, the action's meaning, the
observation's preview and the reward's weights."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from quadlaws.policy import ACTIONS, DEFAULT_HORIZONS, MAX_HORIZONS


@dataclass(frozen=True)
class RewardWeights:
    """The reward of one control period is the weighted sum of its named terms (quadftc.learn.kernel.T_*):

    - tracking: minus the position error |p - p_ref| after the period, in metres;
    - survival: 1 for a period that ends without a crash, 0 for the one that crashes;
    - effort: minus the mean of (w_i^2 / w2max)^2 over the four motor commands;
    - smoothness: minus the mean of (a_i - a_i,prev)^2 over the action's four components (clipped to [-1, 1]);
    - crash: -1 in the period that crashes.

    The default (tracking 1, survival 1, the others 0.1, 0.1 and 0) is ours, not the paper's, which trains nothing:
    staying up is worth as much as a metre of error, effort and jerk cost a tenth of that, a crash costs the
    survival it forgoes."""

    tracking: float = 1.0
    survival: float = 1.0
    effort: float = 0.1
    smoothness: float = 0.1
    crash: float = 0.0

    def __post_init__(self) -> None:
        for k, v in asdict(self).items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"reward weight {k} = {v!r} is not allowed; allowed: a finite number")

    def vector(self) -> np.ndarray:
        return np.array([self.tracking, self.survival, self.effort, self.smoothness, self.crash], dtype=float)

    @classmethod
    def of(cls, value: RewardWeights | dict[str, float] | None) -> RewardWeights:
        if value is None:
            return cls()
        if isinstance(value, RewardWeights):
            return value
        unknown = sorted(set(value) - set(asdict(cls())))
        if unknown:
            raise ValueError(f"reward weight {unknown[0]!r} is not known; allowed: {', '.join(asdict(cls()))}")
        return cls(**value)


@dataclass(frozen=True)
class EnvConfig:
    """``scenario``: scenario flags by their long name (``{"gamma": 0.3, "fault_time": 5, "duration": 20}``,
    campaign spec's ``base``). ``randomise``: axes in the campaign spec's syntax (``{"gamma": {"uniform": [0,
    0.6]}, "motor": [1, 2, 3, 4], "seeds": 1}``), each drawn anew per episode from the environment's seed (a list
    or a grid: one of its values, uniformly; ``uniform``: a uniform draw; ``seeds``: a fresh world seed); only the
    flags a batch may vary per vehicle (faults, world, plant) are allowed. ``action``: quadlaws.policy.ACTIONS.
    ``horizons``: the preview's look-ahead times, s."""

    scenario: dict[str, Any] = field(default_factory=dict)
    randomise: dict[str, Any] = field(default_factory=dict)
    action: str = "u"
    horizons: tuple[float, ...] = DEFAULT_HORIZONS
    reward: RewardWeights = field(default_factory=RewardWeights)

    def __post_init__(self) -> None:
        if self.action not in ACTIONS:
            raise ValueError(f"action {self.action!r} is not known; allowed: {', '.join(ACTIONS)}")
        h = tuple(float(v) for v in self.horizons)
        if len(h) > MAX_HORIZONS or not all(math.isfinite(v) and 0.0 <= v <= 60.0 for v in h):
            raise ValueError(f"horizons {self.horizons!r}: allowed at most {MAX_HORIZONS} times in [0, 60] s")
        object.__setattr__(self, "horizons", h)
        object.__setattr__(self, "reward", RewardWeights.of(self.reward))  # type: ignore[arg-type]
