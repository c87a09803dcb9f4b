"""A tiny vectorised fake env for the learner tests (move a point on a line to a target), and a learner for it.

Each env has a position ``x`` and a target ``g`` in [-1, 1]. An action ``a`` moves ``x`` by ``0.25 · clip(a, -1,
1)``; the reward is ``exp(-4 (g - x)²)``. Episodes time out after ``episode_length`` steps (``truncated``) and fail
when ``|x| > 2`` (``terminated``); done envs are reset at once with a new start and target, and their pre-reset
observations go to ``info["terminal_obs"]``. Like the real env, the observation tensors are live views: the same
buffers are overwritten by every step. :meth:`TargetEnv.poison` makes chosen envs' next transition invalid: NaN
reward and terminal observation, ``valid`` false, and a reset.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import torch

from unitracker.learn import PPO, ActorCritic, ActorCriticConfig, PPOConfig

ACTOR_DIM = 2
CRITIC_DIM = 3
ACTION_DIM = 1
SMALL_NETS = ActorCriticConfig(actor_hidden_dims=(32, 32), critic_hidden_dims=(32, 32))
SMALL_PPO = PPOConfig(steps_per_env=16, epoch_count=4, mini_batch_count=4)


class TargetEnv:
    """``env_count`` independent 1-D target-reaching envs on ``device``, randomness from an owned generator; like
    the tracking env, each step's outputs are live views that the next step overwrites."""

    def __init__(self, env_count: int, *, episode_length: int = 20, seed: int = 0, device: str = "cpu") -> None:
        self.env_count = env_count
        self.episode_length = episode_length
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        self.x = torch.zeros(env_count, device=self.device)
        self.g = torch.zeros(env_count, device=self.device)
        self.t = torch.zeros(env_count, dtype=torch.long, device=self.device)
        self.obs = {"teacher": torch.zeros(env_count, ACTOR_DIM, device=self.device),
                    "critic": torch.zeros(env_count, CRITIC_DIM, device=self.device)}
        self.terminal_obs = {key: torch.zeros_like(value) for key, value in self.obs.items()}
        self.poisoned = torch.zeros(env_count, dtype=torch.bool, device=self.device)
        self.reward = torch.zeros(env_count, device=self.device)
        self.terminated, self.truncated, self.valid = (torch.zeros(env_count, dtype=torch.bool, device=self.device)
                                                       for _ in range(3))
        self._reset(torch.ones(env_count, dtype=torch.bool, device=self.device))
        # Spread the episode phases so time-outs do not all fall on one step.
        self.t.copy_(torch.randint(0, episode_length, (env_count,), generator=self.generator, device=self.device))
        self._write_obs(self.obs)

    def reset(self) -> dict[str, torch.Tensor]:
        """The current observations (the env resets itself; this only hands out the views)."""
        return self.obs

    def poison(self, env_ids: Sequence[int]) -> None:
        """Make the next transition of ``env_ids`` invalid (non-finite), as a blown-up simulation would."""
        self.poisoned[list(env_ids)] = True

    def step(self, actions: torch.Tensor) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor,
                                                   torch.Tensor, dict[str, Any]]:
        self.x.add_(0.25 * actions[:, 0].clamp(-1.0, 1.0))
        self.t.add_(1)
        self.valid.copy_(~self.poisoned)
        self.reward.copy_(torch.where(self.valid, torch.exp(-4.0 * (self.g - self.x).square()), torch.nan))
        self.terminated.copy_(self.x.abs() > 2.0)
        self.truncated.copy_(self.t >= self.episode_length)
        self._write_obs(self.terminal_obs)
        for value in self.terminal_obs.values():
            value.masked_fill_(self.poisoned.unsqueeze(-1), torch.nan)
        self._reset(self.terminated | self.truncated | self.poisoned)
        self.poisoned.zero_()
        self._write_obs(self.obs)
        return self.obs, self.reward, self.terminated, self.truncated, {"valid": self.valid,
                                                                          "terminal_obs": self.terminal_obs}

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"x": self.x.clone(), "g": self.g.clone(), "t": self.t.clone(), "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        self.x.copy_(state["x"])
        self.g.copy_(state["g"])
        self.t.copy_(state["t"])
        self.generator.set_state(state["generator"])
        self._write_obs(self.obs)

    def _reset(self, mask: torch.Tensor) -> None:
        start = torch.rand(self.env_count, generator=self.generator, device=self.device) - 0.5
        target = 2.0 * torch.rand(self.env_count, generator=self.generator, device=self.device) - 1.0
        self.x.copy_(torch.where(mask, start, self.x))
        self.g.copy_(torch.where(mask, target, self.g))
        self.t.masked_fill_(mask, 0)

    def _write_obs(self, out: dict[str, torch.Tensor]) -> None:
        error = self.g - self.x
        phase = self.t.float() / self.episode_length
        out["teacher"].copy_(torch.stack([self.x, error], -1))
        out["critic"].copy_(torch.stack([self.x, error, phase], -1))


def make_learner(env_count: int, *, init_seed: int = 0, nets: ActorCriticConfig = SMALL_NETS, device: str = "cpu",
                 **overrides) -> PPO:
    """A PPO learner for :class:`TargetEnv`; ``distributed`` and the fields of :data:`SMALL_PPO` may be overridden."""
    distributed = overrides.pop("distributed", None)
    model = ActorCritic(ACTOR_DIM, CRITIC_DIM, ACTION_DIM, nets, generator=torch.Generator().manual_seed(init_seed),
                        device=device)
    config = dataclasses.replace(SMALL_PPO, **overrides)
    kwargs = {} if distributed is None else {"distributed": distributed}
    return PPO(model, env_count, config, device=device, **kwargs)
