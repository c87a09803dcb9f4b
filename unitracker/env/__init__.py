"""The tracking environment (Warp kernels over the Newton simulation) and its configuration."""

from unitracker.env.config import (
    NOISE_LEVELS,
    ActionConfig,
    EnvConfig,
    ObsConfig,
    RandomizationConfig,
    RewardConfig,
    TerminationConfig,
    student_env_config,
    teacher_env_config,
)
from unitracker.env.tracking_env import TrackingEnv

__all__ = [
    "NOISE_LEVELS",
    "ActionConfig",
    "EnvConfig",
    "ObsConfig",
    "RandomizationConfig",
    "RewardConfig",
    "TerminationConfig",
    "TrackingEnv",
    "student_env_config",
    "teacher_env_config",
]
