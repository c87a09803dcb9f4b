"""Policies the evaluator can play: a trained checkpoint, or the PD-replay baseline.

A policy maps the env's observation dict to actions [E, 23]. Checkpoints say what they are through their layout's
``actor_obs`` entry: ``teacher`` (a PPO actor on the oracle observation).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

__all__ = ["load_teacher", "policy_from_checkpoint"]


def load_teacher(path: Path, env):
    """The frozen PPO teacher of a ``train/teacher.py`` checkpoint, ready to act on ``env``'s observations.

    Returns:
        The :class:`unitracker.learn.ppo.PPO` learner holding the networks and normalisers
        (use ``act_inference``).
    """
    import dataclasses

    import torch

    from unitracker.learn.checkpoint import load_checkpoint
    from unitracker.learn.models import ActorCritic, ActorCriticConfig
    from unitracker.learn.ppo import PPO, PPOConfig

    checkpoint = load_checkpoint(path, layout=teacher_layout(env), restore_global_rng=False)
    args = checkpoint.config["args"]
    model = ActorCriticConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in args["model"].items()})
    ppo_fields = {f.name for f in dataclasses.fields(PPOConfig)}
    ppo_config = PPOConfig(**{k: v for k, v in args["ppo"].items() if k in ppo_fields})
    device = env.action.device
    actor_critic = ActorCritic(env.obs_layout.teacher_size, env.obs_layout.critic_size, env.joint_count, model,
                               generator=torch.Generator().manual_seed(0), device=device)
    # The learner is rebuilt for the evaluator's env count; its rollout buffers are sized by it.
    ppo = PPO(actor_critic, env.env_count, dataclasses.replace(ppo_config, mini_batch_count=1), device=device)
    ppo.load_state_dict(checkpoint.learner)
    ppo.actor_critic.eval()
    return ppo


def teacher_layout(env) -> dict[str, str]:
    """The checkpoint layout of a teacher acting on ``env`` (see ``train/teacher.py``)."""
    import json

    from unitracker import robot

    return {"obs": json.dumps(env.obs_layout.describe(), sort_keys=True),
            "actions": ",".join(robot.ACTUATED_JOINT_NAMES), "actor_obs": "teacher", "critic_obs": "critic"}


def policy_from_checkpoint(path: Path, env) -> Callable:
    """The deterministic policy (action mean) of a checkpoint, for :func:`unitracker.eval.sweep.sweep`."""
    ppo = load_teacher(path, env)
    return ppo.act_inference
