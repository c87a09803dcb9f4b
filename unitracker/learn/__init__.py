"""Learners and their parts: actor-critic networks, observation normaliser, rollout storage, PPO, checkpoints,
data parallelism; the CVAE and MLP students and their online DAgger; the residual adaptation; the runner that trains
each of them.

Imports torch; ``import unitracker`` does not import this package.
"""

from unitracker.learn.checkpoint import (
    Checkpoint,
    CheckpointError,
    CheckpointKind,
    CheckpointMismatchError,
    layout_digest,
    load_checkpoint,
    read_checkpoint,
    save_checkpoint,
)
from unitracker.learn.cvae import CVAE, CVAEConfig
from unitracker.learn.dagger import DAgger, DAggerConfig
from unitracker.learn.distributed import DistributedContext, RankZeroLogger, destroy_distributed, init_distributed
from unitracker.learn.models import (
    ActorCritic,
    ActorCriticConfig,
    build_mlp,
    gaussian_entropy,
    gaussian_kl,
    gaussian_log_prob,
)
from unitracker.learn.normalizer import ObsNormalizer
from unitracker.learn.ppo import PPO, PPOConfig, Policy, VecEnv
from unitracker.learn.runner import Learner, RunConfig, Runner, start_session
from unitracker.learn.storage import RolloutStorage
from unitracker.learn.student import DeployableStudent, MLPStudent, MLPStudentConfig, StudentArch

__all__ = [
    "CVAE",
    "PPO",
    "CVAEConfig",
    "DAgger",
    "DAggerConfig",
    "DeployableStudent",
    "MLPStudent",
    "MLPStudentConfig",
    "StudentArch",
    "ActorCritic",
    "ActorCriticConfig",
    "Checkpoint",
    "CheckpointError",
    "CheckpointKind",
    "CheckpointMismatchError",
    "DistributedContext",
    "Learner",
    "ObsNormalizer",
    "PPOConfig",
    "Policy",
    "RankZeroLogger",
    "RolloutStorage",
    "RunConfig",
    "Runner",
    "VecEnv",
    "build_mlp",
    "destroy_distributed",
    "gaussian_entropy",
    "gaussian_kl",
    "gaussian_log_prob",
    "init_distributed",
    "layout_digest",
    "load_checkpoint",
    "read_checkpoint",
    "save_checkpoint",
    "start_session",
]
