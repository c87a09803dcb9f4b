"""The penalty curriculum of stage 1: the regularisation and penalty rewards start small and grow with the episodes.

A policy that starts from nothing pays the action-rate, torque and slippage penalties of random actions at every
step; at full scale they outweigh the tracking rewards and the termination penalty, and PPO learns the cheapest way
out: falling at once. The curriculum scales the penalties down while episodes are short and back up as the policy
learns to stay up (the scale acts through :meth:`unitracker.env.TrackingEnv.set_penalty_scale`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Curriculum"]


@dataclass(frozen=True)
class Curriculum:
    """Penalty curriculum: the scale of the regularisation and penalty rewards grows while episodes are long."""

    start: float = 0.1
    """Initial scale."""
    growth: float = 1.05
    """Multiplier per iteration whose mean episode length exceeds ``length_threshold``."""
    decay: float = 0.98
    """Multiplier per iteration below ``length_threshold / 2``."""
    length_threshold: float = 150.0
    """[control steps] mean episode length above which the penalties grow."""

    def next_scale(self, scale: float, episode_length_mean: float) -> float:
        """The scale after an iteration whose episodes lasted ``episode_length_mean`` control steps on average
        (NaN: no episode ended, every env ran the whole rollout, which counts as long), within ``[start, 1]``."""
        length = math.inf if math.isnan(episode_length_mean) else episode_length_mean
        if length > self.length_threshold:
            return min(1.0, scale * self.growth)
        if length < self.length_threshold / 2:
            return max(self.start, scale * self.decay)
        return scale
